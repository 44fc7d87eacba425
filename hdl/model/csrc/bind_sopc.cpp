// Python binding of the SoPC model (hdl.model._cores.SoPC); the Python face
// is cosim/model_backend.py (ModelBackend, a HardwareBackend).
//
// Pin events cross as the backend API's (cycle, "port", value) tuples, read
// with the CPython API into a reused buffer (no allocation once it has
// grown). An invalid event makes advance/transfer return None without doing
// anything: the Python side then raises the precise BackendError.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>
#include <vector>

#include "sopc.hpp"
#include "sopc_py.hpp"

namespace py = pybind11;

namespace {

using omni::PinEvent;
using omni::SoPCModel;

struct PySoPC {
    SoPCModel model;
    std::vector<py::object> in_names;   // input port names (interned str)
    std::vector<py::object> out_names;  // output port names, then "irq"
    py::object reasons[3];              // "done", "irq", "output"
    std::vector<PinEvent> buf;
    std::vector<omni::OutputEvent> ev;

    explicit PySoPC(const omni::SystemDesc& d) : model(d) {
        for (const auto& p : d.inputs) in_names.push_back(intern(p.name));
        for (const auto& p : d.outputs) out_names.push_back(intern(p.name));
        out_names.push_back(intern("irq"));
        reasons[int(omni::Stop::DONE)] = intern("done");
        reasons[int(omni::Stop::IRQ)] = intern("irq");
        reasons[int(omni::Stop::OUTPUT)] = intern("output");
    }

    static py::object intern(const std::string& s) {
        return py::reinterpret_steal<py::object>(PyUnicode_InternFromString(s.c_str()));
    }

    int port_of(PyObject* name) const {
        const int n = int(in_names.size());
        for (int j = 0; j < n; ++j)
            if (in_names[j].ptr() == name) return j;
        if (!PyUnicode_Check(name)) return -1;
        for (int j = 0; j < n; ++j)
            if (PyUnicode_Compare(in_names[j].ptr(), name) == 0) return j;
        return -1;
    }

    // One (cycle, port, value) event; false (no Python error set) if it is
    // not one or is invalid after `last`.
    bool event(PyObject* item, int64_t last, PinEvent* out) const {
        PyObject *c, *p, *v;
        if (PyTuple_Check(item) && PyTuple_GET_SIZE(item) == 3) {
            c = PyTuple_GET_ITEM(item, 0);
            p = PyTuple_GET_ITEM(item, 1);
            v = PyTuple_GET_ITEM(item, 2);
        } else if (PyList_Check(item) && PyList_GET_SIZE(item) == 3) {
            c = PyList_GET_ITEM(item, 0);
            p = PyList_GET_ITEM(item, 1);
            v = PyList_GET_ITEM(item, 2);
        } else {
            return false;
        }
        const int port = port_of(p);
        if (port < 0) return false;
        const long long cycle = PyLong_AsLongLong(c);
        if (cycle == -1 && PyErr_Occurred()) return PyErr_Clear(), false;
        const long long value = PyLong_AsLongLong(v);
        if (value == -1 && PyErr_Occurred()) return PyErr_Clear(), false;
        const int width = model.input(port).width;
        if (cycle < last || value < 0 || (value >> width) != 0) return false;
        *out = {cycle, port, uint32_t(value)};
        return true;
    }

    // every event of `pins` into buf; false if one is invalid
    bool parse(py::handle pins) {
        buf.clear();
        PyObject* seq = PySequence_Fast(pins.ptr(), "pins");
        if (!seq) return PyErr_Clear(), false;
        const Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
        PyObject** items = PySequence_Fast_ITEMS(seq);
        int64_t last = model.cycle();
        bool ok = true;
        for (Py_ssize_t i = 0; i < n && ok; ++i) {
            PinEvent e;
            ok = event(items[i], last, &e);
            if (ok) {
                buf.push_back(e);
                last = e.cycle;
            }
        }
        Py_DECREF(seq);
        return ok;
    }

    py::object advance(int64_t n, py::handle pins, bool stop_on_irq, bool stop_on_output) {
        if (!parse(pins)) return py::none();
        const omni::AdvanceResult r =
            model.advance(n, buf.data(), buf.size(), stop_on_irq, stop_on_output);
        return py::make_tuple(r.cycles, reasons[int(r.reason)], r.pins_used, model.cycle(),
                              model.irq());
    }

    py::object transfer(bool write, int64_t address, uint32_t data, unsigned byteenable,
                        py::handle pins) {
        if (!parse(pins)) return py::none();
        const omni::BusResult r =
            model.transfer(write, address, data, byteenable, buf.data(), buf.size());
        return py::make_tuple(r.data, r.response, r.cycles, r.pins_used, model.cycle(),
                              model.irq());
    }

    py::list take_output_events() {
        model.take_output_events(ev);
        py::list out(ev.size());
        for (size_t i = 0; i < ev.size(); ++i)
            out[i] = py::make_tuple(ev[i].cycle, out_names[ev[i].port], ev[i].value);
        return out;
    }

    py::list outputs() const {
        py::list out(model.n_outputs());
        for (int p = 0; p < model.n_outputs(); ++p) out[p] = model.output_value(p);
        return out;
    }
};

}  // namespace

void bind_sopc(py::module_& m) {
    py::class_<PySoPC>(m, "SoPC", "Native SoPC model: the cores behind one host port "
                                  "(cosim/model_backend.py)")
        .def(py::init([](const py::dict& d) { return new PySoPC(omni::system_desc(d)); }),
             py::arg("description"))
        .def_property_readonly("cycle", [](const PySoPC& s) { return s.model.cycle(); })
        .def_property_readonly("irq", [](const PySoPC& s) { return s.model.irq(); })
        .def("advance", &PySoPC::advance, py::arg("n"), py::arg("pins"),
             py::arg("stop_on_irq"), py::arg("stop_on_output"),
             "(cycles, reason, pins used, cycle now, irq now), or None if a pin event is "
             "invalid")
        .def("transfer", &PySoPC::transfer, py::arg("write"), py::arg("address"),
             py::arg("data"), py::arg("byteenable"), py::arg("pins"),
             "(data, response, cycles, pins used, cycle now, irq now), or None if a pin event "
             "is invalid")
        .def("peek", [](PySoPC& s, int64_t address) { return s.model.peek(address); },
             py::arg("address"))
        .def("outputs", &PySoPC::outputs)
        .def("take_output_events", &PySoPC::take_output_events)
        .def_property(
            "fast_edges", [](const PySoPC& s) { return s.model.fast_edges; },
            [](PySoPC& s, bool v) { s.model.fast_edges = v; })
        .def_property_readonly("fast_path_stats", [](const PySoPC& s) {
            py::dict d;
            d["calls"] = s.model.fast_stats.calls;
            d["events"] = s.model.fast_stats.events;
            d["refused"] = s.model.fast_stats.refused;
            return d;
        });
}
