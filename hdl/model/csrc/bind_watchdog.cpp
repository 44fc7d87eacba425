// hdl.model._cores.Watchdog (hdl/model/csrc/watchdog.hpp).
#include "bind_core.hpp"
#include "watchdog.hpp"

void bind_watchdog(pybind11::module_& m) {
    using omni::Watchdog;
    omni::bind_core<Watchdog>(m, "Watchdog", "Native model of the safety watchdog")
        .def(pybind11::init<int64_t>(), pybind11::arg("timeout"))
        .def_property_readonly("fault", [](const Watchdog& w) { return w.fault; },
                               "The latched fault (out-wire to the DAC's force_safe).")
        .def("state", [](const Watchdog& w) {
            pybind11::dict d;
            d["cycle"] = w.cycle;
            d["timeout"] = w.timeout;
            d["armed"] = w.armed;
            d["fault"] = w.fault;
            d["c_timeout"] = w.c_timeout;
            d["c_badkey"] = w.c_badkey;
            d["unlocked"] = w.unlocked;
            d["count"] = w.count;
            d["ien"] = w.ien;
            return d;
        }, "Every state variable (names of hdl/watchdog.py), for tests.");
}
