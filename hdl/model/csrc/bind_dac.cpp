// hdl.model._cores.DAC (the DAC core of hdl/model/csrc/dac.hpp with the board
// latches of dac_board.hpp on its pins) and hdl.model._cores.DACBoard.
#include <pybind11/stl.h>

#include <tuple>
#include <vector>

#include "bind_core.hpp"
#include "dac.hpp"
#include "dac_board.hpp"

namespace {

namespace py = pybind11;
namespace lay = layout::dac;
using omni::DAC;
using omni::DACBoard;

// The Python model's view of the DAC: the core, and the board latches fed
// with every pin change at its exact cycle (found with next_event, as the
// co-simulation finds them), so that latch_events are the board's.
class DACOnBoard : public omni::CoreModel {
public:
    DAC dac;
    DACBoard board;

    DACOnBoard(int64_t channels, bool bipolar, int64_t clock_hz)
        : dac(channels, bipolar, clock_hz), board(channels, bipolar) {}

    bool has_register(int word) const override { return dac.has_register(word); }
    uint32_t read(int word) override { return dac.read(word); }
    void write(int word, uint32_t data, unsigned be) override { dac.write(word, data, be); }
    uint32_t pin(int index) const override { return dac.pin(index); }
    void set_wire(int index, uint32_t value) override { dac.set_wire(index, value); }
    uint32_t wire(int index) const override { return dac.wire(index); }
    int64_t next_event(int64_t limit) override { return dac.next_event(limit); }
    CoreModel* clone() const override { return new DACOnBoard(*this); }

    // the core's state and the board's latch events
    template <class F>
    void visit_state(F&& f) const {
        dac.visit_state(f);
        std::vector<std::tuple<int64_t, int, uint32_t>> events;
        for (const auto& e : board.latch_events) events.emplace_back(e.cycle, e.channel, e.code);
        f("latch_events", events);
    }

    void tick(int64_t n) override {
        omni::check_tick(n);
        while (n > 0) {
            const int64_t e = dac.next_event(n);
            if (e == omni::NEVER) {
                dac.tick(n);
                break;
            }
            dac.tick(e);
            n -= e;
            board.sample(dac.cycle, dac.data, dac.le, dac.ldac);
        }
        cycle = dac.cycle;
    }
};

py::list codes_list(const uint32_t* codes, int n) {
    py::list l;
    for (int c = 0; c < n; ++c) l.append(codes[c]);
    return l;
}

py::list events_list(const DACBoard& b) {
    py::list l;
    for (const auto& e : b.latch_events) l.append(py::make_tuple(e.cycle, e.channel, e.code));
    return l;
}

}  // namespace

void bind_dac(py::module_& m) {
    omni::bind_core<DACOnBoard>(m, "DAC", "Native model of the DAC interface with its board "
                                          "latches")
        .def(py::init<int64_t, bool, int64_t>(), py::arg("channels"), py::arg("bipolar"),
             py::arg("clock_hz"))
        .def_property_readonly("channels", [](const DACOnBoard& d) { return d.dac.channels; })
        .def_property_readonly("bipolar", [](const DACOnBoard& d) { return d.dac.bipolar; })
        .def_property_readonly("data", [](const DACOnBoard& d) { return d.pin(lay::PIN_DATA); })
        .def_property_readonly("le", [](const DACOnBoard& d) { return d.pin(lay::PIN_LE); })
        .def_property_readonly("ldac", [](const DACOnBoard& d) { return d.pin(lay::PIN_LDAC); })
        .def_property(
            "force_safe", [](const DACOnBoard& d) { return bool(d.wire(lay::WIRE_FORCE_SAFE)); },
            [](DACOnBoard& d, bool v) { d.set_wire(lay::WIRE_FORCE_SAFE, v); },
            "The in-wire: while true every channel is driven to the 0 V code.")
        .def_property_readonly(
            "latch_events", [](const DACOnBoard& d) { return events_list(d.board); },
            "(cycle, channel, code) of every channel at every LDAC rising edge (a copy).")
        .def_property_readonly(
            "min_timing", [](const DACOnBoard& d) {
                return py::make_tuple(d.dac.mins.t[0], d.dac.mins.t[1], d.dac.mins.t[2],
                                      d.dac.mins.t[3]);
            }, "(setup, pulse, hold, settle) minimum cycles at this clock.");

    py::class_<DACBoard>(m, "DACBoard", "The DAC board's two-rank latches (dac_board.hpp)")
        .def(py::init<int64_t, bool>(), py::arg("channels"), py::arg("bipolar"))
        .def(py::init<const DACBoard&>(), py::arg("other"))
        .def_readonly("channels", &DACBoard::channels)
        .def_readonly("data", &DACBoard::data)
        .def_readonly("le", &DACBoard::le)
        .def_readonly("ldac", &DACBoard::ldac)
        .def("on_pin", &DACBoard::on_pin, py::arg("cycle"), py::arg("port"), py::arg("value"),
             "One pin change (port: the pin's index in the DAC's description); True at a "
             "rising edge of ldac.")
        .def("sample", &DACBoard::sample, py::arg("cycle"), py::arg("data"), py::arg("le"),
             py::arg("ldac"),
             "The pins after ``cycle`` edges (the changed ones applied in pin order); True at "
             "a rising edge of ldac.")
        .def_property_readonly(
            "staged", [](const DACBoard& b) { return codes_list(b.staged, b.channels); },
            "First-rank codes.")
        .def_property_readonly(
            "codes", [](const DACBoard& b) { return codes_list(b.codes, b.channels); },
            "Second-rank codes: the converters'.")
        .def_property_readonly("latch_events", &events_list,
                               "(cycle, channel, code) of every channel at every LDAC rising "
                               "edge (a copy).");

    m.def("dac_min_cycles", [](int64_t clock_hz) {
        const auto t = omni::dac_min_cycles(clock_hz);
        return py::make_tuple(t.t[0], t.t[1], t.t[2], t.t[3]);
    }, py::arg("clock_hz"), "(setup, pulse, hold, settle) minimum cycles of the native model.");
}
