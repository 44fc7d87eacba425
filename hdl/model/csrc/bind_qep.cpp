// Python binding of the QEP block model (hdl.model._cores.QEP); the Python
// face with its checks and docstrings is hdl/model/qep.py.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>
#include <vector>

#include "qep.hpp"

namespace py = pybind11;

namespace {

py::object optional_cycles(int64_t n) {
    return n == omni::NEVER ? py::object(py::none()) : py::object(py::int_(n));
}

void check_ticks(int64_t n) {
    if (n < 0) throw py::value_error("tick count must be a non-negative integer, not " +
                                     std::to_string(n));
}

py::dict filter_state(const omni::qep::Filter& f) {
    py::dict d;
    d["s1"] = f.s1;
    d["s2"] = f.s2;
    d["out"] = f.out;
    d["cnt"] = f.cnt;
    return d;
}

// every state variable of channel k, under the RTL's names
py::dict channel_state(const omni::QepModel& m, int k) {
    if (k < 0 || k >= m.channels())
        throw py::index_error("QEP channel " + std::to_string(k) + " out of range 0.." +
                              std::to_string(m.channels() - 1));
    const omni::qep::Channel& c = m.ch(k);
    py::dict d;
#define OMNI_QEP_STATE(x) d[#x] = c.x
    OMNI_QEP_STATE(ctrl); OMNI_QEP_STATE(max); OMNI_QEP_STATE(ut_period);
    OMNI_QEP_STATE(wd_timeout); OMNI_QEP_STATE(irq_en); OMNI_QEP_STATE(flags);
    OMNI_QEP_STATE(pos); OMNI_QEP_STATE(dir); OMNI_QEP_STATE(idx_pos);
    OMNI_QEP_STATE(idx_seen); OMNI_QEP_STATE(perr_count); OMNI_QEP_STATE(ut_cnt);
    OMNI_QEP_STATE(acc); OMNI_QEP_STATE(ut_pos); OMNI_QEP_STATE(ut_delta);
    OMNI_QEP_STATE(pre); OMNI_QEP_STATE(timer); OMNI_QEP_STATE(upc); OMNI_QEP_STATE(cdir);
    OMNI_QEP_STATE(cap_period); OMNI_QEP_STATE(cap_povf); OMNI_QEP_STATE(cap_pdchg);
    OMNI_QEP_STATE(wd); OMNI_QEP_STATE(snap_pos); OMNI_QEP_STATE(snap_delta);
    OMNI_QEP_STATE(snap_cap);
#undef OMNI_QEP_STATE
    d["fa"] = filter_state(c.fa);
    d["fb"] = filter_state(c.fb);
    d["fi"] = filter_state(c.fi);
    return d;
}

}  // namespace

void bind_qep(py::module_& m) {
    namespace L = layout::qep;
    using omni::QepModel;
    py::class_<QepModel>(m, "QEP", "Native cycle-exact model of the QEP block (hdl/qep.py)")
        .def(py::init<int>(), py::arg("channels"))
        .def_property_readonly("channels", &QepModel::channels)
        .def_readonly("cycle", &QepModel::cycle)
        .def("has_register", &QepModel::has_register, py::arg("word"))
        .def("read", &QepModel::read, py::arg("word"))
        .def("write", &QepModel::write, py::arg("word"), py::arg("data"),
             py::arg("byteenable") = 0xF)
        .def("tick", [](QepModel& q, int64_t n) { check_ticks(n); q.tick(n); },
             py::arg("n") = 1)
        .def_property_readonly("irq", &QepModel::irq)
        .def("next_event", [](QepModel& q, int64_t limit) {
            return optional_cycles(q.next_event(limit)); }, py::arg("limit"))
        .def("next_event_bound", [](QepModel& q, int64_t limit) {
            return optional_cycles(q.next_event_bound(limit)); }, py::arg("limit"))
        .def_property("a", [](const QepModel& q) { return q.pin(L::PIN_A); },
                      [](QepModel& q, uint32_t v) { q.set_pin(L::PIN_A, v); })
        .def_property("b", [](const QepModel& q) { return q.pin(L::PIN_B); },
                      [](QepModel& q, uint32_t v) { q.set_pin(L::PIN_B, v); })
        .def_property("index", [](const QepModel& q) { return q.pin(L::PIN_INDEX); },
                      [](QepModel& q, uint32_t v) { q.set_pin(L::PIN_INDEX, v); })
        .def("channel_state", &channel_state, py::arg("k"))
        .def("advance_quiet", [](QepModel& q, int64_t nmax, bool irq0) {
            bool rose = false;
            int64_t done = q.advance_quiet(nmax, irq0, &rose);
            return py::make_tuple(done, rose);
        }, py::arg("nmax"), py::arg("irq0"))
        // the edge fast path over (cycle, pin index, value) events; returns
        // (first event not applied, cycle reached)
        .def("take_pin_run", [](QepModel& q, const std::vector<std::tuple<int64_t, int, uint32_t>>& ev,
                                size_t k, int64_t limit) {
            std::vector<omni::PinEvent> pins;
            pins.reserve(ev.size());
            for (const auto& [c, p, v] : ev) pins.push_back({c, p, v});
            // the events' ports are the pin indices themselves
            static const int identity[] = {0, 1, 2};
            static_assert(L::PIN_A < 3 && L::PIN_B < 3 && L::PIN_INDEX < 3);
            size_t k2 = q.take_pin_run(pins.data(), k, pins.size(), identity, limit);
            return py::make_tuple(k2, q.cycle);
        }, py::arg("events"), py::arg("k"), py::arg("limit"))
        .def("__copy__", [](const QepModel& q) { return QepModel(q); })
        .def("__deepcopy__", [](const QepModel& q, py::dict) { return QepModel(q); },
             py::arg("memo"));
}
