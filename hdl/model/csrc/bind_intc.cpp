// hdl.model._cores.InterruptController (hdl/model/csrc/intc.hpp).
#include "bind_core.hpp"
#include "intc.hpp"

void bind_intc(pybind11::module_& m) {
    using omni::InterruptController;
    namespace lay = layout::interrupt_controller;
    omni::bind_core<InterruptController>(m, "InterruptController",
                                         "Native model of the interrupt controller")
        .def(pybind11::init<int64_t>(), pybind11::arg("lines"))
        .def_property_readonly("lines", [](const InterruptController& c) { return c.lines; })
        .def_property(
            "irq_in", [](const InterruptController& c) { return c.wire(lay::WIRE_IRQ_IN); },
            [](InterruptController& c, int64_t v) { c.set_wire(lay::WIRE_IRQ_IN, uint32_t(v)); },
            "The IRQ lines (in-wire; bits above ``lines`` are dropped).")
        .def_property_readonly("pending", &InterruptController::pending,
                               "(irq_in | swirq) & enable")
        .def("state", [](const InterruptController& c) {
            pybind11::dict d;
            d["cycle"] = c.cycle;
            d["irq_in"] = c.irq_in;
            d["enable"] = c.enable;
            d["swirq"] = c.swirq;
            return d;
        }, "Every state variable (names of hdl/intc.py), for tests.");
}
