// hdl.model._cores.InterruptController (hdl/model/csrc/intc.hpp).
#include "bind_core.hpp"
#include "intc.hpp"

void bind_intc(pybind11::module_& m) {
    using omni::InterruptController;
    namespace lay = layout::interrupt_controller;
    omni::bind_core<InterruptController>(m, "InterruptController",
                                         "Native model of the interrupt controller")
        .def(pybind11::init<int64_t>(), pybind11::arg("lines"))
        .def_readonly("lines", &InterruptController::lines)
        .def_property(
            "irq_in", [](const InterruptController& c) { return c.wire(lay::WIRE_IRQ_IN); },
            [](InterruptController& c, int64_t v) { c.set_wire(lay::WIRE_IRQ_IN, uint32_t(v)); },
            "The IRQ lines (in-wire; bits above ``lines`` are dropped).")
        .def_property_readonly("pending", &InterruptController::pending,
                               "(irq_in | swirq) & enable");
}
