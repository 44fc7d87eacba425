// The interface every native golden model of an IP core implements.
//
// Cycle semantics (the same as the RTL, tested against it):
// * `cycle` counts clock edges applied since reset.
// * read(word): what a bus read whose first cycle is the current cycle
//   returns (the state after the edges so far). Reads have no side effects
//   except where the RTL has them (e.g. a shadow latched by a read).
// * write(word, data, byteenable): a bus write whose first cycle is the
//   current cycle; it acts at the next clock edge, together with the
//   hardware update of that edge (see each core).
// * tick(n): advance n edges with the current inputs (pins, wires).
// * next_event(limit): with the inputs held, the number of edges after which
//   the core's irq, its output pins or an output wire next change by
//   themselves (1 = after the next edge), or NEVER if not within `limit`.
//   next_event_bound may answer earlier than the event (never later): the
//   caller then ticks the core to that cycle and asks again.
// * Pins and wires are addressed by their index in the core's description
//   (layout::<kind>::PIN_<NAME>, WIRE_<NAME> in the generated layout.hpp).
// * The interrupt sink of the SoPC (the core whose description says
//   irq_sink) takes the irq of every core with an IRQ number on its one
//   in-wire (set_wire; bit n = IRQ n), as the RTL's irq_in port.
// * A core's `cycle` is the SoPC's cycle it has been ticked to (all cores
//   start at 0), so pin events carry the same cycles for every core.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace omni {

inline constexpr int64_t NEVER = INT64_MAX;

// A pin change: `value` driven on input `port` from the start of cycle
// `cycle` (edge cycle + 1 is the first to sample it). `port` indexes the
// SoPC's input ports (cosim/backend.py conventions).
struct PinEvent {
    int64_t cycle;
    int32_t port;
    uint32_t value;
};

// byteenable (0..15) -> 32-bit mask of its byte lanes
inline uint32_t lane_mask(unsigned byteenable) {
    uint32_t m = 0;
    for (int i = 0; i < 4; ++i)
        if (byteenable >> i & 1) m |= 0xFFu << (8 * i);
    return m;
}

class CoreModel {
public:
    virtual ~CoreModel() = default;

    int64_t cycle = 0;

    // the word offsets of the window that hold a register (others answer SLVERR)
    virtual bool has_register(int word) const = 0;
    // The cycles of waitrequest before a transfer of word (a register or a
    // hole) whose first cycle is now samples; the caller brings the core to
    // that cycle and reads or writes there. 0 for every core whose transfers
    // take the register bank's fixed two cycles.
    virtual int64_t wait(bool /*write*/, int /*word*/) const { return 0; }
    // the most wait() ever answers
    virtual int64_t max_wait() const { return 0; }
    virtual uint32_t read(int word) = 0;
    virtual void write(int word, uint32_t data, unsigned byteenable) = 0;
    virtual void tick(int64_t n) = 0;
    virtual bool irq() const { return false; }
    virtual int64_t next_event(int64_t limit) = 0;
    virtual int64_t next_event_bound(int64_t limit) { return next_event(limit); }

    virtual void set_pin(int /*index*/, uint32_t /*value*/) {}
    virtual uint32_t pin(int /*index*/) const { return 0; }
    virtual void set_wire(int /*index*/, uint32_t /*value*/) {}
    virtual uint32_t wire(int /*index*/) const { return 0; }

    // Fast path over a run of pin events on this core's pins (optional; a
    // core that has one says so with has_pin_run). events[k..n) are
    // time-ordered, all on this core's pins (pin_of[event.port] is the pin
    // index), their cycles after `cycle` (the events of the current cycle are
    // applied already, with set_pin). It applies them and advances, as
    // set_pin and tick would, up to `limit` at most (events at `limit` are
    // not applied), and stops before anything it cannot prove leaves the
    // irq, the output pins and the output wires unchanged; they may change
    // only at the last edge it takes (the caller looks at them there).
    // Returns the first event not applied; `cycle` is where the core is (the
    // events of that cycle are not applied yet). The default takes nothing.
    virtual bool has_pin_run() const { return false; }
    virtual size_t take_pin_run(const PinEvent* /*events*/, size_t k, size_t /*n*/,
                                const int* /*pin_of*/, int64_t /*limit*/) {
        return k;
    }
    // deep copy (tests compare a model with a copy stepped another way)
    virtual CoreModel* clone() const = 0;
};

}  // namespace omni
