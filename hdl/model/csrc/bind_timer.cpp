// hdl.model._cores.IntervalTimer (hdl/model/csrc/timer.hpp).
#include "bind_core.hpp"
#include "timer.hpp"

void bind_timer(pybind11::module_& m) {
    using omni::IntervalTimer;
    omni::bind_core<IntervalTimer>(m, "IntervalTimer", "Native model of the interval timer")
        .def(pybind11::init<int64_t>(), pybind11::arg("period"))
        .def("state", [](const IntervalTimer& t) {
            pybind11::dict d;
            d["cycle"] = t.cycle;
            d["periodl"] = t.periodl;
            d["periodh"] = t.periodh;
            d["counter"] = t.counter;
            d["snapshot"] = t.snapshot;
            d["force_reload"] = t.force_reload;
            d["running"] = t.running;
            d["delayed_zero"] = t.delayed_zero;
            d["to"] = t.to;
            d["ito"] = t.ito;
            d["cont"] = t.cont;
            return d;
        }, "Every state variable (names of hdl/timer.py), for tests.");
}
