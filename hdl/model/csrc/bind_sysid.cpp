// hdl.model._cores.SysID (hdl/model/csrc/sysid.hpp).
#include "bind_core.hpp"
#include "sysid.hpp"

void bind_sysid(pybind11::module_& m) {
    using omni::SysID;
    omni::bind_core<SysID>(m, "SysID", "Native model of the System ID core")
        .def(pybind11::init<int64_t, int64_t>(), pybind11::arg("version"),
             pybind11::arg("clock_hz"))
        .def("state", [](const SysID& s) {
            pybind11::dict d;
            d["cycle"] = s.cycle;
            d["version"] = s.version;
            d["clock_hz"] = s.clock_hz;
            d["scratch"] = s.scratch;
            return d;
        }, "Every state variable, for tests.");
}
