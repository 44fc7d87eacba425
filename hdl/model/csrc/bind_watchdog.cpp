// hdl.model._cores.Watchdog (hdl/model/csrc/watchdog.hpp).
#include "bind_core.hpp"
#include "watchdog.hpp"

void bind_watchdog(pybind11::module_& m) {
    using omni::Watchdog;
    omni::bind_core<Watchdog>(m, "Watchdog", "Native model of the safety watchdog")
        .def(pybind11::init<int64_t>(), pybind11::arg("timeout"))
        .def_property_readonly(
            "fault", [](const Watchdog& w) { return bool(w.wire(layout::watchdog::WIRE_FAULT)); },
            "The latched fault (out-wire to the DAC's force_safe).");
}
