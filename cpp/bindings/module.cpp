// ballu_rt._core: the C++ core exposed to Python.
#include <pybind11/pybind11.h>

namespace py = pybind11;

void bind_bus(py::module_& m);
void bind_hw(py::module_& m);
void bind_sync(py::module_& m);

PYBIND11_MODULE(_core, m) {
  m.doc() = "ballu-rt C++ core: shared-memory bus, drivers and sync daemon";
  m.attr("__version__") = "0.1.0";
  py::module_ bus = m.def_submodule("bus", "The shared-memory bus (use ballu_rt.bus, the Python layer over it)");
  bind_bus(bus);
  py::module_ hw = m.def_submodule("hw", "The hardware layer: I²C buses, chips, drivers, PWM, servo core, on-board loops");
  bind_hw(hw);
  py::module_ sync = m.def_submodule("sync", "The sync link: the control client (ControlLink) and the protocol's parsers");
  bind_sync(sync);
}
