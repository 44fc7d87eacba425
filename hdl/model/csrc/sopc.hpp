// The SoPC as a composition of the native core models: the `model` backend's
// event loop (cosim/model_backend.py is its Python face), for the
// co-simulation engine in C++ and for Python.
//
// Built generically from the system description (hdl.spec.soc.system, as
// plain data: SystemDesc): one core per slot (the factory in sopc.cpp maps
// the slot's kind to its model), the host port decoded with the slots'
// windows (unmapped -> DECODEERROR, holes in a window -> SLVERR, two cycles
// per transfer as the register banks and the decoder's error responder
// take), the on-chip wires of the description's connections, the irq of
// every core with an IRQ number into the interrupt sink's in-wire (bit n =
// IRQ n) and the sink's irq to the CPU (without a sink: the OR of the
// lines), the board pins by slot and pin index. No core is named here.
//
// Event-driven and lazy: every core keeps its own cycle and is brought up to
// date only when something needs it: a bus access to it, a pin change on its
// inputs, a change of an on-chip wire into it, or its own next event (the
// cycle at which its irq, its output pins or a wire it drives change by
// themselves, from next_event_bound, which may be early: the core is then
// brought to that cycle and asked again). Between events nothing is
// computed, so a quiet stretch of any length costs O(1). A run of pin events
// on one core between the other cores' events goes through that core's fast
// path (CoreModel::take_pin_run; the QEP's takes an encoder edge in O(1)),
// which stops before anything it cannot prove leaves its outputs alone.
//
// Cycle conventions: cosim/backend.py (pin event (c, port, v): driven from the
// start of cycle c; output event (c, port, v): the output is v after edge c;
// a transfer starting in cycle c ends after edge c + cycles).
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "core.hpp"

namespace omni {

// -- the system description (plain data, from hdl.spec.soc.System.plain) -------

struct SlotDesc {
    std::string name, kind;
    uint32_t base = 0, span = 0;            // bytes
    std::vector<int> words;                 // word offsets that hold a register
    std::map<std::string, int64_t> params;  // construction parameters
    int irq = -1;                           // IRQ number, -1: none
};

// an on-chip wire: (slot, wire index) out -> (slot, wire index) in
struct WireDesc {
    int src_slot, src_wire, dst_slot, dst_wire;
};

// a board pin at the SoPC's ports: the slot and the index of the pin in its core
struct PortDesc {
    std::string name;
    int slot, pin, width;
};

// what the bus takes: cycles of a register-bank transfer and of the
// decoder's error responder; the Avalon-MM response codes
struct BusDesc {
    int transfer_cycles = 0, error_cycles = 0;
    uint32_t okay = 0, slverr = 0, decodeerror = 0;
};

struct SystemDesc {
    std::vector<SlotDesc> slots;
    std::vector<WireDesc> connections;
    int irq_sink = -1, irq_sink_wire = -1;  // the interrupt sink's slot and its in-wire
    std::vector<PortDesc> inputs, outputs;  // in port order
    BusDesc bus;
};

// The native model of a core of `kind` with `params` (the only table of kinds).
std::unique_ptr<CoreModel> make_core(const std::string& kind,
                                     const std::map<std::string, int64_t>& params);

// -- results -----------------------------------------------------------------------

enum class Stop : int { DONE = 0, IRQ = 1, OUTPUT = 2 };

struct AdvanceResult {
    int64_t cycles;     // cycles advanced
    Stop reason;
    size_t pins_used;   // pin events applied
};

struct BusResult {
    uint32_t data;      // read data (0 for a write and for an error)
    uint32_t response;
    int cycles;
    size_t pins_used;   // pin events that fell inside the transfer
};

// an output change: after edge `cycle` output `port` is `value`; port ==
// n_outputs() is the IRQ line
struct OutputEvent {
    int64_t cycle;
    int32_t port;
    uint32_t value;
};

struct Transfer {
    int64_t start;
    int cycles;
    bool write;
    uint32_t address, data, response;
};

// the fast path's use: calls, pin events taken, calls that took none
struct FastPathStats {
    int64_t calls = 0, events = 0, refused = 0;
};

// -- the SoPC --------------------------------------------------------------------------

class SoPCModel {
public:
    explicit SoPCModel(const SystemDesc& desc);

    // Run up to n cycles applying `pins` (time-ordered, cycles >= cycle());
    // stop after the first cycle in which the irq is high (stop_on_irq) or an
    // output changed (stop_on_output). Pins of the end cycle are not applied.
    AdvanceResult advance(int64_t n, const PinEvent* pins, size_t npins, bool stop_on_irq,
                          bool stop_on_output);
    // One transfer on the host port starting now; the pins that fall inside
    // it are applied on time.
    BusResult read(uint32_t address, const PinEvent* pins = nullptr, size_t npins = 0);
    BusResult write(uint32_t address, uint32_t data, unsigned byteenable,
                    const PinEvent* pins = nullptr, size_t npins = 0);
    // The same with an address of any value (outside the 32-bit space: DECODEERROR).
    BusResult transfer(bool write, int64_t address, uint32_t data, unsigned byteenable,
                       const PinEvent* pins, size_t npins);
    // What a read of `address` now returns, without bus cycles (the core is
    // brought up to now; no transfer is recorded); 0 outside every register.
    uint32_t peek(int64_t address);

    int64_t cycle() const { return cycle_; }
    bool irq() const { return irq_; }
    // the most cycles a transfer takes (a register bank's or the error responder's,
    // with the longest wait of an agent)
    int max_transfer_cycles() const {
        return std::max(desc_.bus.transfer_cycles, desc_.bus.error_cycles) + int(max_wait_);
    }
    int n_inputs() const { return int(desc_.inputs.size()); }
    int n_outputs() const { return int(desc_.outputs.size()); }
    const PortDesc& input(int port) const { return desc_.inputs[port]; }
    const PortDesc& output(int port) const { return desc_.outputs[port]; }
    uint32_t output_value(int port) const { return out_val_[port]; }
    // the output changes since the last take (moved into `into`, which is cleared first)
    void take_output_events(std::vector<OutputEvent>& into);
    const std::vector<OutputEvent>& output_events() const { return events_; }

    // Index of the first pin event that is out of order (before the previous
    // one or before now), on an unknown port, or too wide for its port;
    // npins if all are valid.
    size_t check_pins(const PinEvent* pins, size_t npins) const;

    bool fast_edges = true;     // false: the per-cycle path only (tests compare)
    bool record_transfers = false;
    std::vector<Transfer> transfers;
    FastPathStats fast_stats;

private:
    static constexpr int64_t UNKNOWN = -1;
    // next_event_bound's horizon: further than any run
    static constexpr int64_t HORIZON = int64_t(1) << 40;

    struct Core {
        std::unique_ptr<CoreModel> model;
        int64_t next = UNKNOWN;     // absolute cycle of its next own event, NEVER, UNKNOWN
        bool fast = false;          // has a pin-run fast path
    };
    struct Window {
        uint32_t base, end;
        int core;
        std::vector<bool> words;
    };

    void sync(int core, int64_t cycle);
    int64_t next_of(int core);
    int64_t earliest(int exclude = -1);
    bool cpu_irq() const;
    bool propagate(bool force);
    bool settle();
    size_t apply_pins(const PinEvent* pins, size_t npins, size_t k);
    int64_t edges(int64_t end, const PinEvent* pins, size_t npins, size_t* k);
    Stop run(int64_t end, const PinEvent* pins, size_t npins, bool stop_on_irq,
             bool stop_on_output, size_t* k);


    SystemDesc desc_;
    std::vector<Core> cores_;
    std::vector<Window> windows_;
    std::vector<std::pair<int, int>> sources_;  // (IRQ number, core), by number
    std::vector<uint32_t> wire_val_;            // last value driven on each connection
    uint32_t vector_ = 0;                       // last IRQ vector driven into the sink
    std::vector<int> in_core_, in_pin_;         // input port -> core, pin index
    std::vector<int> out_core_, out_pin_;       // output port -> core, pin index
    std::vector<uint32_t> out_val_;
    std::vector<OutputEvent> events_;
    int64_t cycle_ = 0;
    int64_t max_wait_ = 0;      // the longest wait() of any core
    bool irq_ = false;
    // the run of pin events of one core that edges() hands over: [k, run_end_)
    const PinEvent* run_pins_ = nullptr;
    size_t run_end_ = 0;
};

}  // namespace omni
