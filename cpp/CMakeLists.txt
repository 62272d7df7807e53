# Warnings for every target of the C++ core.
add_library(ballu_warnings INTERFACE)
target_compile_options(ballu_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wsign-conversion)
if(BALLU_WERROR)
  target_compile_options(ballu_warnings INTERFACE -Werror)
endif()
if(BALLU_SANITIZE)
  list(JOIN BALLU_SANITIZE "," _san)
  target_compile_options(ballu_warnings INTERFACE -fsanitize=${_san} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  target_link_options(ballu_warnings INTERFACE -fsanitize=${_san})
  if("thread" IN_LIST BALLU_SANITIZE)
    # TSan does not model atomic_thread_fence (GCC warns). The seqlock's fences order only relaxed *atomic*
    # accesses (atomic_copy.hpp), which can never be reported as races, so the warning is moot here.
    target_compile_options(ballu_warnings INTERFACE -Wno-tsan)
  endif()
endif()

# The shared-memory bus: headers in include/ballu/bus (hot paths inline), the rest in src/bus.
add_library(ballu_bus STATIC
  src/bus/fault_guard.cpp
  src/bus/layout.cpp
  src/bus/process_identity.cpp
  src/bus/segment.cpp
  src/bus/bus.cpp
)
target_include_directories(ballu_bus PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(ballu_bus PUBLIC ballu_warnings)
find_library(BALLU_LIBRT rt)
if(BALLU_LIBRT)
  target_link_libraries(ballu_bus PUBLIC ${BALLU_LIBRT})  # shm_open on glibc < 2.34
endif()

# The hardware layer: the I²C bus interface and its implementations (hw/), the chips' drivers (drivers/) and
# their register-level models (emulated/), PWM outputs. Sources are listed per part; headers in include/ballu.
add_library(ballu_hw STATIC
  src/hw/emulated_i2c.cpp
  src/hw/linux_i2c.cpp
  src/hw/sysfs_pwm.cpp
  src/hw/fake_pwm_sysfs.cpp
  src/emulated/ism330dhcx.cpp
  src/emulated/vl53l0x.cpp
  src/emulated/am4096.cpp
  src/emulated/pca9685.cpp
  src/drivers/ism330dhcx.cpp
  src/drivers/vl53l0x.cpp
  src/drivers/am4096.cpp
  src/drivers/pca9685.cpp
  src/drivers/servo.cpp
)
target_include_directories(ballu_hw PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
find_package(Threads REQUIRED)
target_link_libraries(ballu_hw PUBLIC ballu_warnings Threads::Threads)

# The on-board loops (onboard/): the sensor poller, the servo bridge and the HIL feeder, which connect the
# drivers to the shared-memory bus on their own threads.
add_library(ballu_onboard STATIC
  src/onboard/sensor_poller.cpp
  src/onboard/servo_bridge.cpp
  src/onboard/hil_feeder.cpp
)
target_link_libraries(ballu_onboard PUBLIC ballu_hw ballu_bus)

# The sync link (sync/): the wire protocol — the key file, framing, the PSK-authenticated handshake and the
# encrypted channel, on libsodium (Debian: libsodium-dev) — and the data plane: messages and channel mirroring.
find_package(PkgConfig QUIET)
if(PKG_CONFIG_FOUND)
  pkg_check_modules(BALLU_SODIUM QUIET IMPORTED_TARGET libsodium)
endif()
add_library(ballu_sync STATIC
  src/sync/key.cpp
  src/sync/frame.cpp
  src/sync/handshake.cpp
  src/sync/secure_channel.cpp
  src/sync/mirror.cpp
  src/sync/daemon.cpp
  src/sync/socket_io.cpp
  src/sync/control_client.cpp
  src/sync/epoch_store.cpp
)
target_include_directories(ballu_sync PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(ballu_sync PUBLIC ballu_bus ballu_warnings)
if(BALLU_SODIUM_FOUND)
  target_link_libraries(ballu_sync PUBLIC PkgConfig::BALLU_SODIUM)
else()
  find_path(BALLU_SODIUM_INCLUDE sodium.h)
  find_library(BALLU_SODIUM_LIBRARY sodium)
  if(NOT BALLU_SODIUM_INCLUDE OR NOT BALLU_SODIUM_LIBRARY)
    message(FATAL_ERROR "libsodium not found: install it (Debian/Ubuntu: apt-get install libsodium-dev)")
  endif()
  target_include_directories(ballu_sync PUBLIC ${BALLU_SODIUM_INCLUDE})
  target_link_libraries(ballu_sync PUBLIC ${BALLU_SODIUM_LIBRARY})
endif()

# The benchmark binary, called by `ballu-rt bench bus` (built with the Python module, and with the tests).
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/bench/bench_bus.cpp)
  add_executable(ballu_bench_bus bench/bench_bus.cpp)
  target_link_libraries(ballu_bench_bus PRIVATE ballu_bus)
  set(BALLU_HAVE_BENCH ON)
endif()

# The sync daemon (launched by the supervisor; ballu_rt.nodes.syncd finds it next to the module).
add_executable(ballu-syncd tools/syncd.cpp)
target_link_libraries(ballu-syncd PRIVATE ballu_sync)
find_package(Threads REQUIRED)
target_link_libraries(ballu_sync PUBLIC Threads::Threads)

# Writer / reader processes for the multi-process tests (tests/bus), installed next to the module.
add_executable(ballu_bus_stress tools/bus_stress.cpp)
target_link_libraries(ballu_bus_stress PRIVATE ballu_bus)

if(BALLU_BUILD_PYTHON)
  find_package(Python REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
  pybind11_add_module(_core bindings/module.cpp bindings/bus_bindings.cpp bindings/hw_bindings.cpp
                      bindings/sync_bindings.cpp)
  target_link_libraries(_core PRIVATE ballu_onboard ballu_hw ballu_sync ballu_bus ballu_warnings)
  install(TARGETS _core LIBRARY DESTINATION ballu_rt)
  install(TARGETS ballu_bus_stress ballu-syncd RUNTIME DESTINATION ballu_rt/bin)
  if(BALLU_HAVE_BENCH)
    install(TARGETS ballu_bench_bus RUNTIME DESTINATION ballu_rt/bin)
  endif()
endif()

if(BALLU_BUILD_TESTS)
  enable_testing()
  foreach(test layout claim seqlock ring futex segment faults mirror)
    add_executable(test_bus_${test} tests/bus/test_${test}.cpp)
    target_link_libraries(test_bus_${test} PRIVATE ballu_bus)
    target_include_directories(test_bus_${test} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/tests)
    add_test(NAME bus.${test} COMMAND test_bus_${test})
    set_tests_properties(bus.${test} PROPERTIES TIMEOUT 300)
  endforeach()
  # One test program per hardware part (cpp/tests/hw/test_<part>.cpp).
  foreach(test emulated_bus linux_i2c ism330dhcx_emulator ism330dhcx_driver vl53l0x_emulator vl53l0x_driver
               am4096_emulator am4096_driver pca9685_emulator pca9685_driver sysfs_pwm servo onboard)
    add_executable(test_hw_${test} tests/hw/test_${test}.cpp)
    target_link_libraries(test_hw_${test} PRIVATE ballu_onboard ballu_hw ballu_bus)
    target_include_directories(test_hw_${test} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/tests)
    add_test(NAME hw.${test} COMMAND test_hw_${test})
    set_tests_properties(hw.${test} PROPERTIES TIMEOUT 300)
  endforeach()
  # One test program per part of the sync protocol (cpp/tests/sync/test_<part>.cpp).
  foreach(test key frame handshake secure_channel fuzz messages mirror daemon)
    add_executable(test_sync_${test} tests/sync/test_${test}.cpp)
    target_link_libraries(test_sync_${test} PRIVATE ballu_sync)
    target_include_directories(test_sync_${test} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/tests)
    add_test(NAME sync.${test} COMMAND test_sync_${test})
    set_tests_properties(sync.${test} PROPERTIES TIMEOUT 300)
  endforeach()
  # The ballu-syncd program, two processes with traffic (under TSan in the sanitizer build: a race fails it).
  add_executable(test_sync_syncd_process tests/sync/test_syncd_process.cpp)
  target_link_libraries(test_sync_syncd_process PRIVATE ballu_sync)
  target_include_directories(test_sync_syncd_process PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/tests)
  add_dependencies(test_sync_syncd_process ballu-syncd)
  add_test(NAME sync.syncd_process COMMAND test_sync_syncd_process)
  set_tests_properties(sync.syncd_process PROPERTIES TIMEOUT 120 ENVIRONMENT
                       "BALLU_SYNCD=$<TARGET_FILE:ballu-syncd>;TSAN_OPTIONS=halt_on_error=1;ASAN_OPTIONS=halt_on_error=1")
endif()
