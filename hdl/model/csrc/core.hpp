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
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace omni {

inline constexpr int64_t NEVER = INT64_MAX;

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
    // deep copy (tests compare a model with a copy stepped another way)
    virtual CoreModel* clone() const = 0;
};

}  // namespace omni
