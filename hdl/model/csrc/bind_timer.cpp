// hdl.model._cores.IntervalTimer (hdl/model/csrc/timer.hpp).
#include "bind_core.hpp"
#include "timer.hpp"

void bind_timer(pybind11::module_& m) {
    omni::bind_core<omni::IntervalTimer>(m, "IntervalTimer", "Native model of the interval timer")
        .def(pybind11::init<int64_t>(), pybind11::arg("period"));
}
