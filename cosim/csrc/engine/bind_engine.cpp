// Python binding of engine.hpp: cosim._engine.Engine, the firmware's platform
// and bus (cosim.engine.HardwareSide builds it), over either the native SoPC
// model (no Python between the encoders and the QEP) or any Python backend
// with the cosim.backend.HardwareBackend interface (pysim, verilator).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <climits>
#include <cstdint>
#include <exception>
#include <utility>
#include <string>
#include <tuple>
#include <unordered_map>
#include <vector>

#include "bind_plant.hpp"
#include "firmware/c/platform.h"
#include "engine.hpp"
#include "link_stream.hpp"
#include "native_hardware.hpp"
#include "sopc_py.hpp"

namespace py = pybind11;

namespace {

using cosim::AdvanceResult;
using cosim::BusResult;
using cosim::OutEvent;
using cosim::PinEvent;

// A cosim.backend.HardwareBackend written in Python, seen as cosim::Hardware:
// pin events go to it as (cycle, port name, value) tuples, its output events
// come back by name. Slow (Python per call), exact: for pysim and verilator.
class PyHardware : public cosim::Hardware {
public:
    explicit PyHardware(py::object backend) : be_(std::move(backend)) {
        for (const auto& kv : py::dict(be_.attr("input_ports"))) in_.push_back(py::str(kv.first));
        int i = 0;
        for (const auto& kv : py::dict(be_.attr("output_ports")))
            out_[py::str(kv.first)] = i++;
        out_["irq"] = i;
    }
    int in_index(const std::string& name) const {
        for (std::size_t i = 0; i < in_.size(); ++i)
            if (in_[i] == name) return int(i);
        throw py::value_error("backend has no input port " + name);
    }
    int out_index(const std::string& name) const {
        auto it = out_.find(name);
        if (it == out_.end()) throw py::value_error("backend has no output port " + name);
        return it->second;
    }

    int64_t cycle() const override { return py::cast<int64_t>(be_.attr("cycle")); }
    bool irq() const override { return py::cast<bool>(be_.attr("irq")); }

    AdvanceResult advance(int64_t n, const PinEvent* pins, std::size_t np, bool stop_on_irq,
                          bool stop_on_output) override {
        py::object r = be_.attr("advance")(n, pin_list(pins, np), py::arg("stop_on_irq") = stop_on_irq,
                                           py::arg("stop_on_output") = stop_on_output);
        const std::string reason = py::str(r.attr("reason"));
        return {py::cast<int64_t>(r.attr("cycles")),
                reason == "irq" ? cosim::STOP_IRQ : reason == "output" ? cosim::STOP_OUTPUT
                                                                        : cosim::STOP_DONE,
                py::cast<std::size_t>(r.attr("pins_used"))};
    }
    BusResult read(uint32_t address, const PinEvent* pins, std::size_t np) override {
        return bus(be_.attr("read")(address, pin_list(pins, np)));
    }
    BusResult write(uint32_t address, uint32_t data, unsigned be, const PinEvent* pins,
                    std::size_t np) override {
        return bus(be_.attr("write")(address, data, be, pin_list(pins, np)));
    }
    void take_outputs(std::vector<OutEvent>& out) override {
        for (const py::handle ev : be_.attr("take_output_events")()) {
            py::tuple t = py::reinterpret_borrow<py::tuple>(ev);
            out.push_back({py::cast<int64_t>(t[0]), out_index(py::str(t[1])),
                           py::cast<uint32_t>(t[2])});
        }
    }

private:
    py::list pin_list(const PinEvent* pins, std::size_t np) const {
        py::list l(np);
        for (std::size_t i = 0; i < np; ++i)
            l[i] = py::make_tuple(pins[i].cycle, in_[pins[i].port], pins[i].value);
        return l;
    }
    static BusResult bus(const py::object& r) {
        return {py::cast<uint32_t>(r.attr("data")), py::cast<int>(r.attr("response")),
                py::cast<int64_t>(r.attr("cycles")), py::cast<std::size_t>(r.attr("pins_used"))};
    }

    py::object be_;
    std::vector<std::string> in_;
    std::unordered_map<std::string, int> out_;
};

// The native golden models (hdl/model/csrc/sopc.hpp), built from the SoPC
// description and owned by the engine: no Python between the encoders' pin
// events and the QEP.
class ModelHardware : public cosim::Hardware {
public:
    explicit ModelHardware(const py::dict& d) : m_(omni::system_desc(d)) {}
    int64_t cycle() const override { return m_.cycle(); }
    bool irq() const override { return m_.irq(); }
    AdvanceResult advance(int64_t n, const PinEvent* pins, std::size_t np, bool stop_on_irq,
                          bool stop_on_output) override {
        const omni::AdvanceResult r = m_.advance(n, pins, np, stop_on_irq, stop_on_output);
        return {r.cycles, int(r.reason), r.pins_used};
    }
    BusResult read(uint32_t address, const PinEvent* pins, std::size_t np) override {
        return bus(m_.read(address, pins, np));
    }
    BusResult write(uint32_t address, uint32_t data, unsigned be, const PinEvent* pins,
                    std::size_t np) override {
        return bus(m_.write(address, data, be, pins, np));
    }
    void take_outputs(std::vector<OutEvent>& out) override {
        ev_.clear();
        m_.take_output_events(ev_);
        for (const auto& e : ev_) out.push_back({e.cycle, e.port, e.value});
    }
    uint32_t peek(uint32_t address) override { return m_.peek(address); }
    int64_t transfer_horizon() const override { return m_.max_transfer_cycles(); }

private:
    static BusResult bus(const omni::BusResult& r) {
        return {r.data, int(r.response), int64_t(r.cycles), r.pins_used};
    }
    omni::SoPCModel m_;
    std::vector<omni::OutputEvent> ev_;
};

// The engine with what keeps its hardware alive.
struct PyEngine {
    std::unique_ptr<cosim::Hardware> owned;   // the Python adapter, if any
    std::unique_ptr<cosim::LinkStream> link;   // the link core's stream (wiring "link"), if any
    py::object hw_ref;                         // the native model or the Python backend
    std::unique_ptr<cosim::Engine> e;
    std::vector<std::string> in_names, out_names;
    int64_t clock_hz = 0;
    omnifw_platform table{};                   // platform_table(): the compiled firmware's view
    std::exception_ptr platform_error;         // what a call through it threw, until rethrown
    ~PyEngine();
};

// -- the engine as the compiled firmware's platform (firmware/c/platform.h) --------------
//
// The C firmware image (firmware/c/image.c) calls these through the table while
// the Python that started it waits (the library is loaded with the GIL held, so a
// Python backend may be called back). An exception is kept in platform_error and
// the call answers -1; the firmware then returns and the Python rethrows it
// (platform_rethrow), so its type and message are those of the direct call.
namespace platform {

template <class R, class F>
R guard(void* ctx, R bad, F&& f) noexcept {
    auto* p = static_cast<PyEngine*>(ctx);
    if (p->platform_error) return bad;
    try {
        return f(*p->e);
    } catch (...) {
        p->platform_error = std::current_exception();
        return bad;
    }
}

long long now(void* ctx) {
    return guard(ctx, -1LL, [](cosim::Engine& e) { return (long long)e.now(); });
}
int irq(void* ctx) {
    return guard(ctx, -1, [](cosim::Engine& e) { return e.irq() ? 1 : 0; });
}
long long advance(void* ctx, long long n, int stop_on_irq) {
    return guard(ctx, -1LL, [&](cosim::Engine& e) {
        return (long long)e.advance(n, stop_on_irq != 0);
    });
}
int read32(void* ctx, unsigned address, unsigned* data) {
    return guard(ctx, -1, [&](cosim::Engine& e) {
        const auto r = e.read32(address);
        *data = r.first;
        return r.second;
    });
}
int write32(void* ctx, unsigned address, unsigned data) {
    return guard(ctx, -1, [&](cosim::Engine& e) { return e.write32(address, data, 0xF); });
}
int state(void* ctx, double* out) {
    return guard(ctx, -1, [&](cosim::Engine& e) {
        const cosim::State s = e.state_now();
        for (int i = 0; i < cosim::N_STATES; ++i) out[i] = s[i];
        return 0;
    });
}

}  // namespace platform

py::list transfers_list(const std::vector<cosim::Transfer>& ts) {
    py::list l;
    for (const auto& t : ts)
        l.append(py::make_tuple(t.start, t.cycles, t.write ? "write" : "read", t.address, t.data,
                                t.response));
    return l;
}

// -- the firmware's hot path as plain CPython methods -------------------------------------
//
// now, irq, advance, advance_masked, read32 and write32 are called tens of times
// per control period; pybind11's generic dispatcher costs more than the work of
// most of them. These METH_FASTCALL methods do the same for positional integer
// arguments and hand any other call (keywords, arguments pybind11 would convert
// or reject) to the pybind11 definition (kept as ``_<name>``), so results and
// errors are those of the pybind11 methods; C++ exceptions go through pybind11's
// translators (EngineError included).
namespace fastcall {

constexpr int N_FAST = 8;
PyObject* slow[N_FAST];   // the pybind11 methods, by the order of `names`
const char* const names[N_FAST] = {"now",    "irq",     "advance",     "advance_masked",
                                   "read32", "write32", "read32_many", "write32_many"};

// the last instance looked up and its engine: the firmware calls one engine
// tens of times per control period, and pybind11's instance lookup costs more
// than most of those calls (~PyEngine forgets it, so a new object at the same
// address is looked up again)
PyObject* last_self = nullptr;
PyEngine* last_engine = nullptr;

PyObject* fallback(int which, PyObject* self, PyObject* const* args, Py_ssize_t n,
                   PyObject* kwnames) {
    PyObject* bound = PyObject_GetAttr(self, PyTuple_GET_ITEM(slow[which], 0));
    if (bound == nullptr) return nullptr;
    PyObject* r = PyObject_Vectorcall(bound, args, size_t(n), kwnames);
    Py_DECREF(bound);
    return r;
}

// the engine of `self` (a PyEngine instance), or nullptr (no exception set) if
// it is not one
cosim::Engine* engine_of(PyObject* self) {
    if (self == last_self) return last_engine->e.get();
    py::detail::make_caster<PyEngine> c;
    if (!c.load(self, false)) return nullptr;
    PyEngine* pe = py::detail::cast_op<PyEngine*>(c);
    if (pe == nullptr || !pe->e) return nullptr;
    last_self = self;
    last_engine = pe;
    return pe->e.get();
}

bool int_arg(PyObject* o, long long lo, long long hi, long long* out) {
    if (!PyLong_CheckExact(o)) return false;
    int overflow = 0;
    const long long v = PyLong_AsLongLongAndOverflow(o, &overflow);
    if (overflow || (v == -1 && PyErr_Occurred())) {
        PyErr_Clear();
        return false;
    }
    if (v < lo || v > hi) return false;
    *out = v;
    return true;
}

// the items of a list or tuple of addresses / words as exact ints in
// [0, 2**32): false (nothing converted) for anything else
bool words_arg(PyObject* o, std::vector<uint32_t>& out) {
    if (!PyList_CheckExact(o) && !PyTuple_CheckExact(o)) return false;
    const Py_ssize_t n = PySequence_Fast_GET_SIZE(o);
    PyObject** items = PySequence_Fast_ITEMS(o);
    out.resize(std::size_t(n));
    for (Py_ssize_t i = 0; i < n; ++i) {
        long long v;
        if (!int_arg(items[i], 0, 0xFFFFFFFFLL, &v)) return false;
        out[std::size_t(i)] = uint32_t(v);
    }
    return true;
}

// an exact int in [lo, hi] (no conversion: pybind11 decides the rest)
template <class F>
PyObject* guarded(F&& f) {
    try {
        return f();
    } catch (...) {
        py::detail::try_translate_exceptions();
        return nullptr;
    }
}

PyObject* now(PyObject* self, PyObject* const* args, Py_ssize_t n, PyObject* kw) {
    cosim::Engine* e = engine_of(self);
    if (e == nullptr || n != 0 || kw != nullptr) return fallback(0, self, args, n, kw);
    return guarded([&] { return PyLong_FromLongLong(e->now()); });
}

PyObject* irq(PyObject* self, PyObject* const* args, Py_ssize_t n, PyObject* kw) {
    cosim::Engine* e = engine_of(self);
    if (e == nullptr || n != 0 || kw != nullptr) return fallback(1, self, args, n, kw);
    return guarded([&] { return PyBool_FromLong(e->irq()); });
}

PyObject* advance(PyObject* self, PyObject* const* args, Py_ssize_t n, PyObject* kw) {
    cosim::Engine* e = engine_of(self);
    long long cycles;
    if (e == nullptr || kw != nullptr || n < 1 || n > 2 ||
        !int_arg(args[0], LLONG_MIN, LLONG_MAX, &cycles) ||
        (n == 2 && !PyBool_Check(args[1])))
        return fallback(2, self, args, n, kw);
    const bool stop = n == 1 || args[1] == Py_True;
    return guarded([&] { return PyLong_FromLongLong(e->advance(cycles, stop)); });
}

PyObject* advance_masked(PyObject* self, PyObject* const* args, Py_ssize_t n, PyObject* kw) {
    cosim::Engine* e = engine_of(self);
    long long cycles;
    if (e == nullptr || kw != nullptr || n != 1 || !int_arg(args[0], LLONG_MIN, LLONG_MAX, &cycles))
        return fallback(3, self, args, n, kw);
    return guarded([&] { return PyLong_FromLongLong(e->advance(cycles, false)); });
}

PyObject* read32(PyObject* self, PyObject* const* args, Py_ssize_t n, PyObject* kw) {
    cosim::Engine* e = engine_of(self);
    long long a;
    if (e == nullptr || kw != nullptr || n != 1 || !int_arg(args[0], 0, 0xFFFFFFFFLL, &a))
        return fallback(4, self, args, n, kw);
    return guarded([&]() -> PyObject* {
        const auto r = e->read32(uint32_t(a));
        return Py_BuildValue("(ki)", (unsigned long)r.first, r.second);
    });
}

PyObject* write32(PyObject* self, PyObject* const* args, Py_ssize_t n, PyObject* kw) {
    cosim::Engine* e = engine_of(self);
    long long a, d, be = 0xF;
    if (e == nullptr || kw != nullptr || n < 2 || n > 3 ||
        !int_arg(args[0], 0, 0xFFFFFFFFLL, &a) || !int_arg(args[1], 0, 0xFFFFFFFFLL, &d) ||
        (n == 3 && !int_arg(args[2], 0, 0xFFFFFFFFLL, &be)))
        return fallback(5, self, args, n, kw);
    return guarded([&] {
        return PyLong_FromLong(e->write32(uint32_t(a), uint32_t(d), unsigned(be)));
    });
}

PyObject* read32_many(PyObject* self, PyObject* const* args, Py_ssize_t n, PyObject* kw) {
    cosim::Engine* e = engine_of(self);
    std::vector<uint32_t> addr_buf;   // (local: a Python backend may call back in)
    if (e == nullptr || kw != nullptr || n != 1 || !words_arg(args[0], addr_buf))
        return fallback(6, self, args, n, kw);
    return guarded([&]() -> PyObject* {
        PyObject* data = PyList_New(0);
        if (data == nullptr) return nullptr;
        int response = 0;
        for (uint32_t a : addr_buf) {
            std::pair<uint32_t, int> r;
            try {
                r = e->read32(a);
            } catch (...) {
                Py_DECREF(data);
                throw;
            }
            PyObject* v = PyLong_FromUnsignedLong(r.first);
            if (v == nullptr || PyList_Append(data, v) < 0) {
                Py_XDECREF(v);
                Py_DECREF(data);
                return nullptr;
            }
            Py_DECREF(v);
            if (r.second) {
                response = r.second;
                break;
            }
        }
        return Py_BuildValue("(Ni)", data, response);
    });
}

PyObject* write32_many(PyObject* self, PyObject* const* args, Py_ssize_t n, PyObject* kw) {
    cosim::Engine* e = engine_of(self);
    std::vector<uint32_t> addr_buf, word_buf;
    if (e == nullptr || kw != nullptr || n != 2 || !words_arg(args[0], addr_buf) ||
        !words_arg(args[1], word_buf) || addr_buf.size() != word_buf.size())
        return fallback(7, self, args, n, kw);
    return guarded([&]() -> PyObject* {
        std::size_t done = 0;
        int response = 0;
        while (done < addr_buf.size()) {
            response = e->write32(addr_buf[done], word_buf[done], 0xF);
            ++done;
            if (response) break;
        }
        return Py_BuildValue("(ni)", Py_ssize_t(done), response);
    });
}

PyMethodDef defs[N_FAST] = {
    {"now", (PyCFunction)(void (*)())now, METH_FASTCALL | METH_KEYWORDS,
     "The current cycle."},
    {"irq", (PyCFunction)(void (*)())irq, METH_FASTCALL | METH_KEYWORDS,
     "The level of the SoPC's IRQ line."},
    {"advance", (PyCFunction)(void (*)())advance, METH_FASTCALL | METH_KEYWORDS,
     "advance(cycles, stop_on_irq=True): run up to `cycles` cycles; stop once the IRQ "
     "line is high (stop_on_irq). Returns the cycles advanced."},
    {"advance_masked", (PyCFunction)(void (*)())advance_masked, METH_FASTCALL | METH_KEYWORDS,
     "advance_masked(cycles): exactly `cycles` cycles, whatever the IRQ line."},
    {"read32", (PyCFunction)(void (*)())read32, METH_FASTCALL | METH_KEYWORDS,
     "read32(address) -> (data, response)"},
    {"write32", (PyCFunction)(void (*)())write32, METH_FASTCALL | METH_KEYWORDS,
     "write32(address, data, byteenable=0xF) -> response"},
    {"read32_many", (PyCFunction)(void (*)())read32_many, METH_FASTCALL | METH_KEYWORDS,
     "read32_many(addresses) -> (data of the reads made, response of the last): read32 of "
     "each address in turn; stops after the first error response."},
    {"write32_many", (PyCFunction)(void (*)())write32_many, METH_FASTCALL | METH_KEYWORDS,
     "write32_many(addresses, words) -> (writes made, response of the last): write32 (all "
     "bytes) of each word in turn; stops after the first error response."},
};

// Move the pybind11 methods to `_<name>` and put the fast ones in their place.
void install(py::object cls) {
    auto* type = reinterpret_cast<PyTypeObject*>(cls.ptr());
    for (int i = 0; i < N_FAST; ++i) {
        py::object m = cls.attr(names[i]);
        const std::string hidden = std::string("_") + names[i];
        cls.attr(hidden.c_str()) = m;
        slow[i] = py::make_tuple(py::str(hidden)).release().ptr();
        PyObject* d = PyDescr_NewMethod(type, &defs[i]);
        if (d == nullptr) throw py::error_already_set();
        cls.attr(names[i]) = py::reinterpret_steal<py::object>(d);
    }
}

}  // namespace fastcall

PyEngine::~PyEngine() {
    if (fastcall::last_engine == this) {
        fastcall::last_self = nullptr;
        fastcall::last_engine = nullptr;
    }
}

}  // namespace

std::unique_ptr<cosim::Hardware> cosim::native_model(const py::dict& d) {
    return std::make_unique<ModelHardware>(d);
}

void bind_engine(py::module_& m) {
    // the fault stage's kinds and the encoder's port numbers (faults.hpp,
    // encoder.hpp), for cosim.faults to build set_faults' lists from
    py::dict kinds;
    for (auto [name, v] : {std::pair<const char*, int>{"XOR", cosim::PinFault::XOR},
                           {"FORCE0", cosim::PinFault::FORCE0},
                           {"FORCE1", cosim::PinFault::FORCE1},
                           {"HOLD", cosim::PinFault::HOLD}, {"DROP", cosim::PinFault::DROP},
                           {"DEAD", cosim::DriveFault::DEAD},
                           {"SATURATED", cosim::DriveFault::SATURATED},
                           {"STUCK", cosim::DriveFault::STUCK},
                           {"NO_STROBE", cosim::DriveFault::NO_STROBE},
                           {"PORT_A", cosim::PORT_A}, {"PORT_B", cosim::PORT_B},
                           {"PORT_INDEX", cosim::PORT_INDEX}})
        kinds[name] = v;
    m.attr("FAULT_CONSTANTS") = kinds;
    py::class_<PyEngine> engine_class(m, "Engine", R"(The co-simulation engine (cosim/csrc/engine/engine.hpp).

Built by :class:`cosim.engine.HardwareSide`; the firmware sees it as its
platform (``now``, ``irq``, ``advance``, ``advance_masked``) and its bus
(``read32``, ``write32``).)");
    engine_class
        .def(py::init([](py::object hardware, py::object plant_params,
                         py::array_t<double, py::array::c_style | py::array::forcecast> x0,
                         std::vector<double> enc_scales, std::vector<int64_t> enc_index_periods,
                         int dac_channels, bool bipolar, std::vector<double> volts,
                         int64_t plant_step, int64_t clock_hz, py::dict wiring) {
                 auto pe = std::make_unique<PyEngine>();
                 // a system description (dict): the native SoPC model, owned here;
                 // anything else: a Python HardwareBackend
                 cosim::Hardware* hw = nullptr;
                 if (py::isinstance<py::dict>(hardware)) {
                     pe->owned = cosim::native_hardware(py::reinterpret_borrow<py::dict>(hardware));
                     hw = pe->owned.get();
                 } else {
                     pe->owned = std::make_unique<PyHardware>(hardware);
                     hw = pe->owned.get();
                 }
                 pe->hw_ref = hardware;
                 pe->clock_hz = clock_hz;
                 auto enc_names = py::cast<std::vector<std::string>>(wiring["encoder_ports"]);
                 pe->in_names = py::cast<std::vector<std::string>>(wiring["inputs"]);
                 pe->out_names = py::cast<std::vector<std::string>>(wiring["outputs"]);
                 auto index = [](const std::vector<std::string>& names, const std::string& n) {
                     for (std::size_t i = 0; i < names.size(); ++i)
                         if (names[i] == n) return int(i);
                     throw py::value_error("engine wiring: no port " + n);
                 };
                 if (wiring.contains("link")) {
                     // the link core's stream pins (cosim.engine.hardware_side(link=True))
                     auto names = py::cast<std::vector<std::string>>(wiring["link"]);
                     int rx[3], tx[3];
                     for (int k = 0; k < 3; ++k) {
                         rx[k] = index(pe->in_names, names.at(std::size_t(k)));
                         tx[k] = index(pe->out_names, names.at(std::size_t(k) + 3));
                     }
                     pe->link = std::make_unique<cosim::LinkStream>(hw, rx, tx);
                     hw = pe->link.get();
                 }
                 cosim::EngineWiring w{};
                 for (int k = 0; k < 3; ++k) w.enc_port[k] = index(pe->in_names, enc_names.at(k));
                 auto dac = py::cast<std::vector<std::string>>(wiring["dac_ports"]);
                 w.dac_data = index(pe->out_names, dac.at(0));
                 w.dac_le = index(pe->out_names, dac.at(1));
                 w.dac_ldac = index(pe->out_names, dac.at(2));
                 w.irq = index(pe->out_names, "irq");
                 std::vector<cosim::EncoderChannel> chans;
                 for (std::size_t i = 0; i < enc_scales.size(); ++i)
                     chans.push_back({enc_scales[i], enc_index_periods.at(i)});
                 pe->e = std::make_unique<cosim::Engine>(
                     hw, cosim::plant_params_from(plant_params), cosim::state_from(x0),
                     cosim::EncoderBank(chans, clock_hz), dac_channels, bipolar, std::move(volts),
                     plant_step, clock_hz, w);
                 return pe;
             }),
             py::arg("hardware"), py::arg("plant_params"), py::arg("x0"), py::arg("enc_scales"),
             py::arg("enc_index_periods"), py::arg("dac_channels"), py::arg("bipolar"),
             py::arg("volts"), py::arg("plant_step"), py::arg("clock_hz"), py::arg("wiring"))
        // -- the firmware's platform and bus (the hot path: keep these thin)
        .def("now", [](const PyEngine& p) { return p.e->now(); })
        .def("irq", [](const PyEngine& p) { return p.e->irq(); })
        .def("advance", [](PyEngine& p, int64_t cycles, bool stop_on_irq) {
                 return p.e->advance(cycles, stop_on_irq);
             }, py::arg("cycles"), py::arg("stop_on_irq") = true)
        .def("advance_masked", [](PyEngine& p, int64_t cycles) {
                 return p.e->advance(cycles, false);
             }, py::arg("cycles"))
        .def("read32", [](PyEngine& p, uint32_t address) { return p.e->read32(address); },
             py::arg("address"))
        .def("write32", [](PyEngine& p, uint32_t address, uint32_t data, unsigned byteenable) {
                 return p.e->write32(address, data, byteenable);
             }, py::arg("address"), py::arg("data"), py::arg("byteenable") = 0xF)
        // -- the same transfers as that many read32 / write32 calls in turn, made
        //    from C++ (a driver's fixed sequence: no Python between them, none of
        //    it takes CPU cycles); they stop after the first transfer that
        //    answers an error, where the firmware's HAL would raise
        .def("read32_many", [](PyEngine& p, const std::vector<uint32_t>& addresses) {
                 py::list data;
                 int response = 0;
                 for (uint32_t a : addresses) {
                     const auto r = p.e->read32(a);
                     data.append(r.first);
                     if (r.second) {
                         response = r.second;
                         break;
                     }
                 }
                 return py::make_tuple(data, response);
             }, py::arg("addresses"),
             "read32 of each address in turn: (data of the reads made, response of the "
             "last); stops after the first error response.")
        .def("write32_many", [](PyEngine& p, const std::vector<uint32_t>& addresses,
                                const std::vector<uint32_t>& words) {
                 if (addresses.size() != words.size())
                     throw py::value_error("write32_many: " + std::to_string(addresses.size()) +
                                           " addresses, " + std::to_string(words.size()) +
                                           " words");
                 std::size_t done = 0;
                 int response = 0;
                 for (; done < addresses.size();) {
                     response = p.e->write32(addresses[done], words[done], 0xF);
                     ++done;
                     if (response) break;
                 }
                 return py::make_tuple(done, response);
             }, py::arg("addresses"), py::arg("words"),
             "write32 (all bytes) of each word in turn: (writes made, response of the "
             "last); stops after the first error response.")
        .def("set_faults", [](PyEngine& p,
                              const std::vector<std::tuple<int, int, uint32_t, int64_t, int64_t,
                                                           int64_t, int64_t, int64_t>>& pins,
                              const std::vector<std::tuple<int, int, int64_t, int64_t, double>>&
                                  drive) {
                 // (kind, port, mask, start, end, every, count, spacing),
                 // (kind, channel, start, end, volts):
                 // cosim/faults.py builds them (faults.hpp has the kinds)
                 std::vector<cosim::PinFault> pf;
                 for (const auto& t : pins)
                     pf.push_back({std::get<0>(t), std::get<1>(t), std::get<2>(t), std::get<3>(t),
                                   std::get<4>(t), std::get<5>(t), std::get<6>(t),
                                   std::get<7>(t)});
                 std::vector<cosim::DriveFault> df;
                 for (const auto& t : drive)
                     df.push_back({std::get<0>(t), std::get<1>(t), std::get<2>(t), std::get<3>(t),
                                   std::get<4>(t)});
                 p.e->set_faults(std::make_unique<cosim::FaultStage>(
                     std::move(pf), std::move(df), p.e->plant_step()));
             }, py::arg("pins"), py::arg("drive"),
             "Inject faults (cosim/csrc/engine/faults.hpp; cosim.faults builds the lists).")
        .def("fault_stats", [](const PyEngine& p) {
                 const cosim::FaultStage* f = p.e->faults();
                 py::dict d;
                 d["altered"] = f ? f->altered : 0;
                 d["dropped"] = f ? f->dropped : 0;
                 return d;
             })
        .def("push_rx_frame", [](PyEngine& p, py::bytes frame) {
                 if (!p.link) throw py::value_error("push_rx_frame: the engine was built "
                                                    "without the link stream (link=True)");
                 return p.link->push(std::string(frame));
             }, py::arg("frame"),
             "Queue a frame for the link core's RX stream (one byte per cycle from now, "
             "or after the frames queued before it); returns the cycle of its first byte.")
        .def("take_link_tx", [](PyEngine& p) {
                 py::list l;
                 if (!p.link) return l;
                 for (const auto& e : p.link->take_tx())
                     l.append(py::make_tuple(e.cycle, e.port, e.value));
                 return l;
             }, "The link core's TX pin events since the last call: (cycle, role, value), "
                "role 0 tx_data, 1 tx_valid, 2 tx_last.")
        .def("platform_table", [](PyEngine& p) {
                 p.table = {&p, platform::now, platform::irq, platform::advance,
                            platform::read32, platform::write32, platform::state};
                 return reinterpret_cast<std::uintptr_t>(&p.table);
             }, "The address of the engine's omnifw_platform table (firmware/c/platform.h), "
                "valid while the engine lives: the compiled firmware image runs on it.")
        .def("platform_rethrow", [](PyEngine& p) {
                 if (std::exception_ptr e = std::exchange(p.platform_error, nullptr))
                     std::rethrow_exception(e);
             }, "Raise what a call through platform_table() raised, if anything (once).")
        .def("state_now", [](const PyEngine& p) { return cosim::to_array(p.e->state_now()); })
        .def("state_into", [](const PyEngine& p, py::array_t<double> out, int64_t row) {
                 // the runner's truth record: state_now() written into row `row`
                 // of a (n, N_STATES) float64 array, without a new array per period
                 if (out.ndim() != 2 || out.shape(1) != cosim::N_STATES ||
                     !(out.flags() & py::array::c_style) || !out.writeable())
                     throw py::value_error("state_into: expected a writable C-contiguous "
                                           "float64 array of shape (n, " +
                                           std::to_string(cosim::N_STATES) + ")");
                 if (row < 0 || row >= out.shape(0))
                     throw py::index_error("state_into: row " + std::to_string(row) +
                                           ", expected 0.." + std::to_string(out.shape(0) - 1));
                 const cosim::State s = p.e->state_now();
                 double* d = out.mutable_data(row);
                 for (int i = 0; i < cosim::N_STATES; ++i) d[i] = s[i];
             }, py::arg("out").noconvert(), py::arg("row"),
             "state_now() into row `row` of `out`, a C-contiguous float64 (n, 12) array.")
        .def_property_readonly("t", [](const PyEngine& p) {
            return double(p.e->now()) / double(p.clock_hz);
        })
        // -- statistics and logs
        .def_property_readonly("windows", [](const PyEngine& p) { return p.e->windows; })
        .def_property_readonly("cuts", [](const PyEngine& p) { return p.e->cuts; })
        .def_property_readonly("bus_cycles", [](const PyEngine& p) { return p.e->bus_cycles; })
        .def_property_readonly("bus_transfers", [](const PyEngine& p) { return p.e->bus_transfers; })
        .def_property_readonly("resyncs", [](const PyEngine& p) { return p.e->resyncs; })
        .def_property_readonly("pin_events", [](const PyEngine& p) { return p.e->pin_events; },
                               "Encoder pin events applied to the hardware in the whole run.")
        .def_property("trace", [](const PyEngine& p) { return p.e->trace; },
                      [](PyEngine& p, bool v) { p.e->trace = v; })
        .def_property("trace_cuts", [](const PyEngine& p) { return p.e->trace_cuts; },
                      [](PyEngine& p, bool v) { p.e->trace_cuts = v; })
        .def("set_waves", [](PyEngine& p, int64_t c0, int64_t c1) {
                 p.e->waves = cosim::WaveLog();
                 p.e->waves.c0 = c0;
                 p.e->waves.c1 = c1;
                 p.e->waves.on = true;
             }, py::arg("c0"), py::arg("c1"))
        .def("transfers", [](const PyEngine& p) { return transfers_list(p.e->transfers); },
             "Every bus transfer (with trace): (start, cycles, kind, address, data, response).")
        .def("output_log", [](const PyEngine& p) {
                 py::list l;
                 for (const auto& e : p.e->output_log)
                     l.append(py::make_tuple(e.cycle, p.out_names[e.port], e.value));
                 return l;
             }, "Every output event (with trace): (cycle, port, value).")
        .def("latch_events", [](const PyEngine& p) {
                 py::list l;
                 for (const auto& e : p.e->board().latch_events)
                     l.append(py::make_tuple(e.cycle, e.channel, e.code));
                 return l;
             }, "The DAC board's latch events: (cycle, channel, code).")
        .def("voltage_log", [](const PyEngine& p) {
                 py::list l;
                 for (const auto& v : p.e->voltage_log)
                     l.append(py::make_tuple(int64_t(v[0]), v[1], v[2], v[3]));
                 return l;
             })
        .def_property("cut_probes", [](const PyEngine& p) { return p.e->cut_probes; },
                      [](PyEngine& p, std::vector<uint32_t> v) { p.e->cut_probes = std::move(v); })
        .def("cut_states", [](const PyEngine& p) {
                 py::list l;
                 for (const auto& c : p.e->cut_states)
                     l.append(py::make_tuple(c.cycle, cosim::to_array(c.x), c.probes));
                 return l;
             }, "With trace_cuts: (cycle, plant state, probe reads) at every window cut.")
        .def("encoder_stats", [](const PyEngine& p) {
                 py::list l;
                 for (const auto& s : p.e->encoders().stats())
                     l.append(py::dict(py::arg("crossings") = s.crossings,
                                       py::arg("events") = s.events, py::arg("merged") = s.merged,
                                       py::arg("merged_events") = s.merged_events,
                                       py::arg("illegal") = s.illegal,
                                       py::arg("cancelled") = s.cancelled));
                 return l;
             }, "Encoder statistics per channel since the last resync.")
        .def("encoder_counts", [](const PyEngine& p) { return p.e->encoders().counts(); })
        .def("peek", [](PyEngine& p, uint32_t address) { return p.e->peek(address); },
             py::arg("address"),
             "What a read of ``address`` returns now, without bus cycles (model backend).")
        .def("waves", [](const PyEngine& p) {
                 const auto& w = p.e->waves;
                 py::dict before, out;
                 for (const auto& kv : w.pins_before) before[py::str(p.in_names[kv.first])] = kv.second;
                 for (const auto& kv : w.outs_before) before[py::str(p.out_names[kv.first])] = kv.second;
                 py::list changes;
                 for (const auto& e : w.pins) changes.append(py::make_tuple(e.cycle, p.in_names[e.port], e.value));
                 for (const auto& e : w.outs) changes.append(py::make_tuple(e.cycle, p.out_names[e.port], e.value));
                 py::list volts;
                 if (w.have_volts_before)
                     volts.append(py::make_tuple(int64_t(w.volts_before[0]), w.volts_before[1],
                                                 w.volts_before[2], w.volts_before[3]));
                 for (const auto& v : w.volts)
                     volts.append(py::make_tuple(int64_t(v[0]), v[1], v[2], v[3]));
                 out["before"] = before;
                 out["changes"] = changes;
                 out["voltages"] = volts;
                 out["transfers"] = transfers_list(w.transfers);
                 return out;
             }, "What set_waves recorded: values before the window, changes, voltages, transfers.");
    py::register_exception<cosim::EngineError>(m, "EngineError", PyExc_RuntimeError);
    fastcall::install(engine_class);
}
