// hdl.model._cores.QEP (hdl/model/csrc/qep.hpp): the common face of the
// native models (bind_core.hpp) and the QEP's pins, channel state and fast
// paths (the Python class: hdl/model/qep.py).
#include <tuple>
#include <vector>

#include "bind_core.hpp"
#include "qep.hpp"
#include "qep_tdm.hpp"

namespace py = pybind11;

namespace {

// the pins and the channel state of either QEP model
template <class Q>
py::class_<Q>& qep_face(py::class_<Q>& c) {
    namespace L = layout::qep;
    c.def(py::init<int64_t>(), py::arg("channels"))
        .def_property_readonly("channels", &Q::channels, "Number of channels.")
        .def_property(
            "a", [](const Q& q) { return q.pin(L::PIN_A); },
            [](Q& q, uint32_t v) { q.set_pin(L::PIN_A, v); }, "Encoder A pins, bit i = channel i.")
        .def_property(
            "b", [](const Q& q) { return q.pin(L::PIN_B); },
            [](Q& q, uint32_t v) { q.set_pin(L::PIN_B, v); }, "Encoder B pins, bit i = channel i.")
        .def_property(
            "index", [](const Q& q) { return q.pin(L::PIN_INDEX); },
            [](Q& q, uint32_t v) { q.set_pin(L::PIN_INDEX, v); },
            "Encoder index pins, bit i = channel i.")
        .def(
            "channel_state",
            [](const Q& q, int k) {
                if (k < 0 || k >= q.channels())
                    throw py::index_error("QEP channel " + std::to_string(k) +
                                          " out of range 0.." + std::to_string(q.channels() - 1));
                py::dict d;
                q.visit_channel(k, [&d](const char* name, uint32_t v) { d[name] = v; });
                return d;
            },
            py::arg("k"), "Every state variable of channel ``k`` under the RTL's names, for tests.");
    return c;
}

}  // namespace

void bind_qep(py::module_& m) {
    namespace L = layout::qep;
    using omni::QepModel;
    auto qep = omni::bind_core<QepModel>(m, "QEP", "Native model of the QEP block (hdl/qep.py)");
    qep_face(qep)
        .def(
            "advance_quiet",
            [](QepModel& q, int64_t nmax, bool irq0) {
                bool rose = false;
                const int64_t done = q.advance_quiet(nmax, irq0, &rose);
                return py::make_tuple(done, rose);
            },
            py::arg("nmax"), py::arg("irq0"),
            "Up to ``nmax`` edges while the inputs settle: (edges done, irq rose).")
        .def(
            "take_pin_run",
            [](QepModel& q, const std::vector<std::tuple<int64_t, int, uint32_t>>& ev, size_t k,
               int64_t limit) {
                std::vector<omni::PinEvent> pins;
                pins.reserve(ev.size());
                for (const auto& [c, p, v] : ev) pins.push_back({c, p, v});
                // the events' ports are the pin indices themselves
                static const int identity[] = {0, 1, 2};
                static_assert(L::PIN_A < 3 && L::PIN_B < 3 && L::PIN_INDEX < 3);
                const size_t k2 = q.take_pin_run(pins.data(), k, pins.size(), identity, limit);
                return py::make_tuple(k2, q.cycle);
            },
            py::arg("events"), py::arg("k"), py::arg("limit"),
            "The edge fast path over (cycle, pin index, value) events from ``k``, up to "
            "``limit``: (first event not applied, cycle reached).");
    using omni::QepTdmModel;
    auto tdm = omni::bind_core<QepTdmModel>(
        m, "QEPTDM", "Native model of the time-multiplexed QEP block (hdl/qep_tdm.py)");
    qep_face(tdm)
        .def_property_readonly("phases", &QepTdmModel::phases,
                               "P = max(channels, 2): channel k steps when cycle % P == k.")
        .def_property_readonly("clear_end", &QepTdmModel::clear_end,
                               "The first cycle after the reset's clear of the memories.");
}
