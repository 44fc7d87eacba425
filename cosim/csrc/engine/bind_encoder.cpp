// Python binding of encoder.hpp: cosim._engine.EncoderBank, the solver behind
// cosim.encoder.EncoderBank (which validates the parameters and the cycle
// types and owns the documentation).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>
#include <vector>

#include "encoder.hpp"

namespace py = pybind11;

namespace {

using cosim::EncoderEvent;
using cosim::PinEvent;
using Cycles = py::array_t<int64_t, py::array::c_style | py::array::forcecast>;
using Values = py::array_t<double, py::array::c_style | py::array::forcecast>;

// One value per channel from a list, tuple, 1-D array or other iterable
// (Python's _as_list: "encoder angle0 of length 2, expected 3").
void read_channels(const py::handle& obj, int n, const char* name, double* out) {
    auto length_error = [&](py::ssize_t len) {
        return py::value_error("encoder " + std::string(name) + " of length " +
                               std::to_string(len) + ", expected " + std::to_string(n));
    };
    if (PyList_Check(obj.ptr()) || PyTuple_Check(obj.ptr())) {
        const py::ssize_t len = PySequence_Fast_GET_SIZE(obj.ptr());
        if (len != n) throw length_error(len);
        PyObject** items = PySequence_Fast_ITEMS(obj.ptr());
        for (int i = 0; i < n; ++i) {
            const double v = PyFloat_AsDouble(items[i]);
            if (v == -1.0 && PyErr_Occurred()) throw py::error_already_set();
            out[i] = v;
        }
        return;
    }
    if (py::isinstance<py::array>(obj)) {
        auto a = Values::ensure(obj);
        if (!a) throw py::error_already_set();
        if (a.ndim() != 1) throw length_error(a.ndim() == 0 ? 0 : a.shape(0));
        if (a.shape(0) != n) throw length_error(a.shape(0));
        for (int i = 0; i < n; ++i) out[i] = a.data()[i];
        return;
    }
    read_channels(py::list(py::reinterpret_borrow<py::object>(obj)), n, name, out);
}

class Bank {
public:
    Bank(const std::vector<double>& scales, const std::vector<int64_t>& index_periods,
         int64_t clock_hz, const py::tuple& ports)
        : bank_(channels(scales, index_periods), clock_hz) {
        if (ports.size() != 3) throw py::value_error("EncoderBank ports: expected 3 names");
        for (int i = 0; i < 3; ++i) ports_[i] = py::str(ports[i]);
    }

    void reset(const py::handle& angles, int64_t cycle) {
        read_channels(angles, bank_.n(), "angles", buf_);
        bank_.reset(buf_, cycle);
    }

    py::list edges(int64_t c0, int64_t c1, const py::handle& a0, const py::handle& r0,
                   const py::handle& a1, const py::handle& r1) {
        return one(c0, c1, a0, r0, a1, r1, ev_);
    }

    py::list pin_events(int64_t c0, int64_t c1, const py::handle& a0, const py::handle& r0,
                        const py::handle& a1, const py::handle& r1) {
        return one(c0, c1, a0, r0, a1, r1, pe_);
    }

    py::list edges_batch(const Cycles& cyc, const Values& ang, const Values& rat) {
        return batch(cyc, ang, rat, ev_);
    }

    py::list pin_events_batch(const Cycles& cyc, const Values& ang, const Values& rat) {
        return batch(cyc, ang, rat, pe_);
    }

    // pin_events by begin() and extend() to each of ``ends``, then to the step's
    // end: the co-simulation's lazy path, for the tests that tie it to pin_events
    py::list pin_events_pieces(int64_t c0, int64_t c1, const py::handle& a0,
                               const py::handle& r0, const py::handle& a1, const py::handle& r1,
                               const std::vector<int64_t>& ends) {
        read_step(a0, r0, a1, r1);
        pe_.clear();
        bank_.begin(c0, c1, buf_, buf_ + 32, buf_ + 64, buf_ + 96);
        for (int64_t e : ends) bank_.extend(e, pe_);
        bank_.extend(c1 + 1, pe_);
        if (!bank_.complete()) throw std::logic_error("pin_events_pieces: step not complete");
        return to_list(pe_);
    }

    py::list counts() const { return py::cast(bank_.counts()); }

    py::list state() const {
        py::list out;
        for (int c = 0; c < bank_.n(); ++c) {
            int a, b, i;
            bank_.pins(c, a, b, i);
            out.append(py::make_tuple(a, b, i));
        }
        return out;
    }

    py::tuple vectors() const {
        uint32_t a, b, i;
        bank_.vectors(a, b, i);
        return py::make_tuple(a, b, i);
    }

    py::list stats() const {
        py::list out;
        for (const cosim::EncoderStats& s : bank_.stats())
            out.append(py::make_tuple(s.crossings, s.events, s.merged, s.merged_events,
                                      s.illegal, s.cancelled));
        return out;
    }

    int64_t cycle() const { return bank_.cycle(); }

private:
    static std::vector<cosim::EncoderChannel> channels(const std::vector<double>& scales,
                                                       const std::vector<int64_t>& periods) {
        if (scales.size() != periods.size())
            throw py::value_error("EncoderBank: " + std::to_string(scales.size()) +
                                  " scales but " + std::to_string(periods.size()) +
                                  " index periods");
        std::vector<cosim::EncoderChannel> out;
        for (size_t i = 0; i < scales.size(); ++i) out.push_back({scales[i], periods[i]});
        return out;
    }

    // one step into ``out``: edges or pin_events, by the type of the events
    void step(int64_t c0, int64_t c1, const double* a0, const double* r0, const double* a1,
              const double* r1, std::vector<EncoderEvent>& out) {
        bank_.edges(c0, c1, a0, r0, a1, r1, out);
    }

    void step(int64_t c0, int64_t c1, const double* a0, const double* r0, const double* a1,
              const double* r1, std::vector<PinEvent>& out) {
        bank_.pin_events(c0, c1, a0, r0, a1, r1, out);
    }

    // a step's angles and rates at both ends into buf_
    void read_step(const py::handle& a0, const py::handle& r0, const py::handle& a1,
                   const py::handle& r1) {
        const int n = bank_.n();
        read_channels(a0, n, "angle0", buf_);
        read_channels(r0, n, "rate0", buf_ + 32);
        read_channels(a1, n, "angle1", buf_ + 64);
        read_channels(r1, n, "rate1", buf_ + 96);
    }

    template <class Event>
    py::list one(int64_t c0, int64_t c1, const py::handle& a0, const py::handle& r0,
                 const py::handle& a1, const py::handle& r1, std::vector<Event>& out) {
        bank_.check_cycles(c0, c1);  // before the values, as the Python did
        read_step(a0, r0, a1, r1);
        out.clear();
        step(c0, c1, buf_, buf_ + 32, buf_ + 64, buf_ + 96, out);
        return to_list(out);
    }

    // K consecutive steps; cosim.encoder checks the shapes and the cycles' order
    template <class Event>
    py::list batch(const Cycles& cyc, const Values& ang, const Values& rat,
                   std::vector<Event>& out) {
        const py::ssize_t n = bank_.n();
        const py::ssize_t K1 = cyc.ndim() == 1 ? cyc.shape(0) : 0;
        if (K1 < 2 || ang.ndim() != 2 || rat.ndim() != 2 || ang.shape(0) != K1 ||
            rat.shape(0) != K1 || ang.shape(1) != n || rat.shape(1) != n)
            throw py::value_error("edges_batch: cycles (K+1,), angles and rates (K+1, " +
                                  std::to_string(n) + ") expected");
        const int64_t* c = cyc.data();
        const double* a = ang.data();
        const double* r = rat.data();
        out.clear();
        for (py::ssize_t j = 0; j + 1 < K1; ++j)
            step(c[j], c[j + 1], a + j * n, r + j * n, a + (j + 1) * n, r + (j + 1) * n, out);
        return to_list(out);
    }

    static py::list to_list(const std::vector<EncoderEvent>& ev) {
        py::list out(ev.size());
        for (size_t i = 0; i < ev.size(); ++i) {
            const EncoderEvent& e = ev[i];
            PyObject* t = PyTuple_New(6);
            if (!t) throw py::error_already_set();
            PyTuple_SET_ITEM(t, 0, PyLong_FromLongLong(e.cycle));
            PyTuple_SET_ITEM(t, 1, PyLong_FromLong(e.channel));
            PyTuple_SET_ITEM(t, 2, PyLong_FromLong(e.a));
            PyTuple_SET_ITEM(t, 3, PyLong_FromLong(e.b));
            PyTuple_SET_ITEM(t, 4, PyLong_FromLong(e.index));
            PyTuple_SET_ITEM(t, 5, PyLong_FromLongLong(e.n));
            PyList_SET_ITEM(out.ptr(), static_cast<py::ssize_t>(i), t);
        }
        return out;
    }

    py::list to_list(const std::vector<PinEvent>& pe) const {
        py::list out(pe.size());
        for (size_t i = 0; i < pe.size(); ++i) {
            const PinEvent& e = pe[i];
            PyObject* t = PyTuple_New(3);
            if (!t) throw py::error_already_set();
            PyObject* port = ports_[e.port].ptr();
            Py_INCREF(port);
            PyTuple_SET_ITEM(t, 0, PyLong_FromLongLong(e.cycle));
            PyTuple_SET_ITEM(t, 1, port);
            PyTuple_SET_ITEM(t, 2, PyLong_FromUnsignedLong(e.value));
            PyList_SET_ITEM(out.ptr(), static_cast<py::ssize_t>(i), t);
        }
        return out;
    }

    cosim::EncoderBank bank_;
    py::str ports_[3];
    double buf_[4 * 32];  // angle0, rate0, angle1, rate1 of up to 32 channels
    std::vector<EncoderEvent> ev_;
    std::vector<PinEvent> pe_;
};

}  // namespace

void bind_encoder(py::module_& m) {
    py::class_<Bank>(m, "EncoderBank", R"doc(
The crossing solver of :class:`cosim.encoder.EncoderBank` (use that class: it
validates the parameters and documents the methods).

Parameters
----------
scales : list of float
    Quarter states per radian of wheel angle of each channel (signed).
index_periods : list of int
    Index period of each channel in quarter states (0: no index).
clock_hz : int
ports : tuple of 3 str
    Names of the a, b and index ports in the pin events.
)doc")
        .def(py::init<const std::vector<double>&, const std::vector<int64_t>&, int64_t,
                      const py::tuple&>(),
             py::arg("scales"), py::arg("index_periods"), py::arg("clock_hz"), py::arg("ports"))
        .def("reset", &Bank::reset, py::arg("angles"), py::arg("cycle"))
        .def("edges", &Bank::edges)
        .def("pin_events", &Bank::pin_events)
        .def("edges_batch", &Bank::edges_batch)
        .def("pin_events_batch", &Bank::pin_events_batch)
        .def("pin_events_pieces", &Bank::pin_events_pieces)
        .def("counts", &Bank::counts)
        .def("state", &Bank::state)
        .def("vectors", &Bank::vectors)
        .def("stats", &Bank::stats, "Per channel: (crossings, events, merged, merged_events, "
                                    "illegal, cancelled).")
        .def_property_readonly("cycle", &Bank::cycle);
}
