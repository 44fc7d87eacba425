// hdl.model._cores.SysID (hdl/model/csrc/sysid.hpp).
#include "bind_core.hpp"
#include "sysid.hpp"

void bind_sysid(pybind11::module_& m) {
    omni::bind_core<omni::SysID>(m, "SysID", "Native model of the System ID core")
        .def(pybind11::init<int64_t, int64_t>(), pybind11::arg("version"),
             pybind11::arg("clock_hz"));
}
