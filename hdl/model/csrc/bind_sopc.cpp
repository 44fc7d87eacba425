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
        return py::make_tuple(r.cycles, reasons[int(r.reason)], r.pins_used);
    }

    py::object transfer(bool write, int64_t address, uint32_t data, unsigned byteenable,
                        py::handle pins) {
        if (!parse(pins)) return py::none();
        const omni::BusResult r =
            model.transfer(write, address, data, byteenable, buf.data(), buf.size());
        return py::make_tuple(r.data, r.response, r.cycles, r.pins_used);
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

template <class T>
T get(const py::dict& d, const char* key) {
    if (!d.contains(key))
        throw py::value_error(std::string("SoPC description: key '") + key + "' missing");
    return d[key].cast<T>();
}

std::vector<omni::PortDesc> ports(const py::list& l) {
    std::vector<omni::PortDesc> out;
    for (py::handle h : l) {
        auto t = h.cast<std::tuple<std::string, int, int, int>>();
        out.push_back({std::get<0>(t), std::get<1>(t), std::get<2>(t), std::get<3>(t)});
    }
    return out;
}

omni::SystemDesc describe(const py::dict& d) {
    omni::SystemDesc s;
    for (py::handle h : get<py::list>(d, "slots")) {
        py::dict sd = h.cast<py::dict>();
        omni::SlotDesc slot;
        slot.name = get<std::string>(sd, "name");
        slot.kind = get<std::string>(sd, "kind");
        slot.base = get<uint32_t>(sd, "base");
        slot.span = get<uint32_t>(sd, "span");
        slot.words = get<std::vector<int>>(sd, "words");
        slot.params = get<std::map<std::string, int64_t>>(sd, "params");
        py::object irq = sd.contains("irq") ? py::object(sd["irq"]) : py::object(py::none());
        slot.irq = irq.is_none() ? -1 : irq.cast<int>();
        s.slots.push_back(std::move(slot));
    }
    for (py::handle h : get<py::list>(d, "connections")) {
        auto t = h.cast<std::tuple<int, int, int, int>>();
        s.connections.push_back({std::get<0>(t), std::get<1>(t), std::get<2>(t), std::get<3>(t)});
    }
    py::object sink = d.contains("irq_sink") ? py::object(d["irq_sink"]) : py::object(py::none());
    if (!sink.is_none()) {
        auto t = sink.cast<std::tuple<int, int>>();
        s.irq_sink = std::get<0>(t);
        s.irq_sink_wire = std::get<1>(t);
    }
    s.inputs = ports(get<py::list>(d, "inputs"));
    s.outputs = ports(get<py::list>(d, "outputs"));
    py::dict bus = get<py::dict>(d, "bus");
    s.bus.transfer_cycles = get<int>(bus, "transfer_cycles");
    s.bus.error_cycles = get<int>(bus, "error_cycles");
    s.bus.okay = get<uint32_t>(bus, "okay");
    s.bus.slverr = get<uint32_t>(bus, "slverr");
    s.bus.decodeerror = get<uint32_t>(bus, "decodeerror");
    return s;
}

}  // namespace

void bind_sopc(py::module_& m) {
    py::class_<PySoPC>(m, "SoPC", "Native SoPC model: the cores behind one host port "
                                  "(cosim/model_backend.py)")
        .def(py::init([](const py::dict& d) { return new PySoPC(describe(d)); }),
             py::arg("description"))
        .def_property_readonly("cycle", [](const PySoPC& s) { return s.model.cycle(); })
        .def_property_readonly("irq", [](const PySoPC& s) { return s.model.irq(); })
        .def("advance", &PySoPC::advance, py::arg("n"), py::arg("pins"),
             py::arg("stop_on_irq"), py::arg("stop_on_output"),
             "(cycles, reason, pins used), or None if a pin event is invalid")
        .def("transfer", &PySoPC::transfer, py::arg("write"), py::arg("address"),
             py::arg("data"), py::arg("byteenable"), py::arg("pins"),
             "(data, response, cycles, pins used), or None if a pin event is invalid")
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
