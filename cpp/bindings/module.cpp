// ballu_rt._core: the C++ core exposed to Python.
#include <pybind11/pybind11.h>

PYBIND11_MODULE(_core, m) {
  m.doc() = "ballu-rt C++ core: shared-memory bus, drivers and sync daemon";
  m.attr("__version__") = "0.1.0";
}
