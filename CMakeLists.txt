cmake_minimum_required(VERSION 3.20)
project(ballu_rt LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

option(BALLU_BUILD_PYTHON "Build the pybind11 extension module ballu_rt._core" OFF)
option(BALLU_BUILD_TESTS "Build the C++ unit tests (ctest)" ON)
option(BALLU_WERROR "Treat compiler warnings as errors" OFF)
set(BALLU_SANITIZE "" CACHE STRING "Sanitizers to build with: '', 'address;undefined' or 'thread'")

add_subdirectory(cpp)

# Config files (robot parameters, ...) ship inside the wheel as ballu_rt/_config; a checkout reads config/.
if(SKBUILD)
  install(DIRECTORY config/ DESTINATION ballu_rt/_config)
endif()
