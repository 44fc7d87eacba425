// hdl.model._cores: the native golden models of the IP cores.
#include <pybind11/pybind11.h>

namespace py = pybind11;

void bind_sysid(py::module_&);
void bind_intc(py::module_&);
void bind_timer(py::module_&);
void bind_watchdog(py::module_&);
void bind_dac(py::module_&);
void bind_qep(py::module_&);
void bind_link(py::module_&);
void bind_sopc(py::module_&);

PYBIND11_MODULE(_cores, m) {
    m.doc() = "Cycle-exact native golden models of the omnisopc IP cores";
    bind_sysid(m);
    bind_intc(m);
    bind_timer(m);
    bind_watchdog(m);
    bind_dac(m);
    bind_qep(m);
    bind_link(m);
    bind_sopc(m);
}
