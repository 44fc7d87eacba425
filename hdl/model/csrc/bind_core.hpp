// The Python face every native core model shares (pybind11): the bus, time,
// irq and next-event methods of omni::CoreModel with the Python models'
// conventions (next_event gives None for "none within limit", data is taken
// modulo 2**32, byteenable defaults to all four lanes), and a copy
// constructor (copy.deepcopy of the Python classes goes through it), and
// state() from the model's visit_state.
#pragma once

#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "core.hpp"

namespace omni {

namespace py = pybind11;

inline py::object event_or_none(int64_t e) {
    return e == NEVER ? py::object(py::none()) : py::object(py::int_(e));
}

template <class T>
py::class_<T> bind_core(py::module_& m, const char* name, const char* doc) {
    py::class_<T> c(m, name, doc);
    c.def(py::init<const T&>(), py::arg("other"), "A copy of ``other`` (same state and cycle).")
        .def_property_readonly(
            "cycle", [](const T& t) { return t.cycle; }, "Clock edges applied since reset.")
        .def("has_register", &T::has_register, py::arg("offset"),
             "Whether the word ``offset`` of the window holds a register (else: a hole).")
        .def(
            "wait", [](const T& t, int offset, bool write) { return t.wait(write, offset); },
            py::arg("offset"), py::arg("write") = false,
            "Cycles of waitrequest before a transfer of word ``offset`` starting now samples "
            "(0 for a register bank's two-cycle transfer).")
        .def("read", &T::read, py::arg("offset"),
             "What a bus read of word ``offset`` starting in the current cycle returns.")
        .def(
            "write",
            [](T& t, int offset, int64_t data, int64_t byteenable) {
                t.write(offset, uint32_t(data), unsigned(byteenable) & 0xFu);
            },
            py::arg("offset"), py::arg("data"), py::arg("byteenable") = 0xF,
            "A bus write of word ``offset`` starting in the current cycle (it acts at the "
            "next edge).")
        .def("tick", &T::tick, py::arg("n") = 1, "Advance ``n`` clock edges.")
        .def_property_readonly("irq", &T::irq, "The interrupt output now.")
        .def(
            "next_event", [](T& t, int64_t limit) { return event_or_none(t.next_event(limit)); },
            py::arg("limit"),
            "Edges until the irq, an output pin or an out-wire changes by itself (1: after "
            "the next edge), or None if not within ``limit``.")
        .def(
            "next_event_bound",
            [](T& t, int64_t limit) { return event_or_none(t.next_event_bound(limit)); },
            py::arg("limit"), "next_event, or earlier (never later): tick to it and ask again.")
        .def(
            "state",
            [](const T& t) {
                py::dict d;
                t.visit_state([&d](const char* name, const auto& value) { d[name] = value; });
                return d;
            },
            "Every state variable by name (and the cycle), for tests.");
    return c;
}

}  // namespace omni
