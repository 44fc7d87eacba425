// What the native core models share on their bus side: the write that acts
// at the next edge, byte-lane masks of fields, and the argument checks with
// the wording of the Python API (std::invalid_argument -> ValueError).
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>

#include "core.hpp"

namespace omni {

// The bits [shift, shift + width) of the byte lanes `byteenable` enables,
// moved down to bit 0 (hdl.model.lanes): the write mask of a field.
inline uint32_t lanes(unsigned byteenable, int shift = 0, int width = 32) {
    uint32_t m = lane_mask(byteenable & 0xFu) >> shift;
    return width >= 32 ? m : m & ((1u << width) - 1u);
}

// Where a field sits in its register: layout.hpp's REG_FIELD_SHIFT, _WIDTH.
struct FieldPos {
    int shift, width;
    uint32_t mask() const { return width >= 32 ? UINT32_MAX : (1u << width) - 1u; }
};

// A bus write whose first cycle is the current one: the register bank
// (hdl/regs.py) presents it to the core at the next clock edge.
struct BusWrite {
    bool valid = false;
    int word = 0;
    uint32_t data = 0;
    unsigned byteenable = 0;

    // the write enables a byte lane of field `f`
    bool enables(FieldPos f) const { return lanes(byteenable, f.shift, f.width) != 0; }
    // the value it writes to field `f` (unshifted)
    uint32_t field(FieldPos f) const { return data >> f.shift & f.mask(); }
    // `old` (the field's value, unshifted) with the enabled lanes replaced
    uint32_t merge(uint32_t old, FieldPos f) const {
        const uint32_t m = lanes(byteenable, f.shift, f.width);
        return (old & ~m) | (data >> f.shift & m);
    }
};

// A read or write of a word outside the core's window (its holes are inside).
inline void check_window(int word, int n_words, const char* core) {
    if (word < 0 || word >= n_words)
        throw std::invalid_argument("offset " + std::to_string(word) + " outside the " + core +
                                    "'s window of " + std::to_string(n_words) + " words");
}

inline void check_tick(int64_t n) {
    if (n < 0)
        throw std::invalid_argument("tick count must be >= 0, not " + std::to_string(n));
}

}  // namespace omni
