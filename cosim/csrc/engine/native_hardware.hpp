// The hardware the engine drives without Python in between, chosen by a
// description dict from cosim.engine:
//
//   {"kind": "model", ...}      the native golden models (hdl/model/csrc/sopc.hpp),
//                               built from the SoPC description and owned here;
//   {"kind": "verilator", ...}  the Verilated RTL through the batch harness's C API
//                               (cosim/csrc/harness.cpp), whose library and model
//                               handle cosim.verilator_backend.VerilatorBackend
//                               loaded and keeps alive: "functions" holds the
//                               addresses of osc_cycle/osc_advance/osc_transfer/
//                               osc_take_events/osc_outputs, "handle" the model,
//                               "n_outputs" and "irq" the output table, "pending"
//                               the output events the Python object already took.
#pragma once

#include <pybind11/pybind11.h>

#include <memory>
#include <string>
#include <vector>

#include "engine.hpp"

namespace cosim {

namespace py = pybind11;

//! The Verilated SoPC through the harness's C API (same conventions as the
//! Python VerilatorBackend, which it bypasses for speed; that object owns the
//! library and the model and must outlive this adapter).
class VerilatorHardware : public Hardware {
public:
    using cycle_fn = uint64_t (*)(void*);
    using advance_fn = int (*)(void*, uint64_t, const uint64_t*, const uint32_t*,
                               const uint64_t*, uint64_t, int, uint64_t*);
    using transfer_fn = int (*)(void*, int, uint32_t, uint64_t, uint32_t, const uint64_t*,
                                const uint32_t*, const uint64_t*, uint64_t, uint32_t, uint64_t*);
    using take_fn = uint64_t (*)(void*, uint64_t*, uint32_t*, uint64_t*, uint64_t);
    using outputs_fn = void (*)(void*, uint64_t*);

    VerilatorHardware(const py::dict& d) {
        py::dict f = d["functions"];
        cycle_ = reinterpret_cast<cycle_fn>(py::cast<uintptr_t>(f["osc_cycle"]));
        advance_ = reinterpret_cast<advance_fn>(py::cast<uintptr_t>(f["osc_advance"]));
        transfer_ = reinterpret_cast<transfer_fn>(py::cast<uintptr_t>(f["osc_transfer"]));
        take_ = reinterpret_cast<take_fn>(py::cast<uintptr_t>(f["osc_take_events"]));
        outputs_ = reinterpret_cast<outputs_fn>(py::cast<uintptr_t>(f["osc_outputs"]));
        h_ = reinterpret_cast<void*>(py::cast<uintptr_t>(d["handle"]));
        irq_index_ = py::cast<int>(d["irq"]);
        outs_.assign(py::cast<std::size_t>(d["n_outputs"]), 0);
        max_wait_ = py::cast<uint32_t>(d["max_wait"]);
        // what the Python backend had already taken from the harness (the cycle-0
        // events) and the IRQ level it saw
        for (const py::handle ev : d["pending"]) {
            py::tuple t = py::reinterpret_borrow<py::tuple>(ev);
            events_.push_back({py::cast<int64_t>(t[0]), py::cast<int32_t>(t[1]),
                               py::cast<uint32_t>(t[2])});
        }
        irq_ = py::cast<bool>(d["irq_now"]);
    }

    int64_t cycle() const override { return int64_t(cycle_(h_)); }
    bool irq() const override { return irq_; }

    AdvanceResult advance(int64_t n, const PinEvent* pins, std::size_t np, bool stop_on_irq,
                          bool stop_on_output) override {
        split(pins, np);
        uint64_t res[4];
        advance_(h_, uint64_t(n), pc_.data(), pp_.data(), pv_.data(), np,
                 (stop_on_irq ? 1 : 0) | (stop_on_output ? 2 : 0), res);
        pull();
        return {int64_t(res[0]), int(res[2]), std::size_t(res[1])};
    }
    BusResult read(uint32_t address, const PinEvent* pins, std::size_t np) override {
        return transfer(false, address, 0, 0xF, pins, np);
    }
    BusResult write(uint32_t address, uint32_t data, unsigned be, const PinEvent* pins,
                    std::size_t np) override {
        return transfer(true, address, data, be, pins, np);
    }
    void take_outputs(std::vector<OutEvent>& out) override {
        out.insert(out.end(), events_.begin(), events_.end());
        events_.clear();
    }

private:
    BusResult transfer(bool write, uint32_t address, uint32_t data, unsigned be,
                       const PinEvent* pins, std::size_t np) {
        // only the pins the transfer can reach (the engine hands over a window's worth)
        const int64_t limit = cycle() + int64_t(max_wait_) + 1;
        while (np > 0 && pins[np - 1].cycle >= limit) --np;
        split(pins, np);
        uint64_t res[4];
        if (transfer_(h_, write ? 1 : 0, address, data, be, pc_.data(), pp_.data(), pv_.data(),
                      np, max_wait_, res))
            throw EngineError("verilator: transfer at " + std::to_string(address) +
                              " held by waitrequest for more than " +
                              std::to_string(max_wait_) + " cycles");
        pull();
        return {uint32_t(res[0]), int(res[1]), int64_t(res[2]), std::size_t(res[3])};
    }
    void split(const PinEvent* pins, std::size_t np) {
        pc_.resize(np);
        pp_.resize(np);
        pv_.resize(np);
        for (std::size_t i = 0; i < np; ++i) {
            pc_[i] = uint64_t(pins[i].cycle);
            pp_[i] = uint32_t(pins[i].port);
            pv_[i] = pins[i].value;
        }
    }
    // the harness's pending output events; the IRQ level follows its events
    void pull() {
        for (;;) {
            const uint64_t n = take_(h_, ec_, ep_, ev_, CAP);
            for (uint64_t i = 0; i < n; ++i) {
                events_.push_back({int64_t(ec_[i]), int32_t(ep_[i]), uint32_t(ev_[i])});
                if (int(ep_[i]) == irq_index_) irq_ = ev_[i] != 0;
            }
            if (n < CAP) break;
        }
    }

    static constexpr uint64_t CAP = 256;
    cycle_fn cycle_;
    advance_fn advance_;
    transfer_fn transfer_;
    take_fn take_;
    outputs_fn outputs_;
    void* h_;
    int irq_index_;
    uint32_t max_wait_;
    bool irq_ = false;
    std::vector<uint64_t> outs_;
    std::vector<uint64_t> pc_, pv_;
    std::vector<uint32_t> pp_;
    std::vector<OutEvent> events_;
    uint64_t ec_[CAP], ev_[CAP];
    uint32_t ep_[CAP];
};

std::unique_ptr<Hardware> native_model(const py::dict& d);   // sopc adapter (bind_engine.cpp)

inline std::unique_ptr<Hardware> native_hardware(const py::dict& d) {
    const std::string kind = py::str(d["kind"]);
    if (kind == "verilator") return std::make_unique<VerilatorHardware>(d);
    if (kind == "model") return native_model(d);
    throw py::value_error("engine: unknown native hardware kind " + kind);
}

}  // namespace cosim
