// What the two QEP models share (qep.cpp: hdl/qep.py's block, one datapath a
// channel; qep_tdm.cpp: hdl/qep_tdm.py's, one datapath for all): the field
// accessors of ctrl, the event bits, the decoder and the position counter
// (hdl/qep.py decode, count_position, which both RTL blocks call), the
// register decode of a word offset and the info word. The layout is
// layout.hpp's (hdl/spec/qep.py).
#pragma once

#include <algorithm>
#include <cstdint>
#include <map>
#include <string>

#include "core.hpp"
#include "layout.hpp"

namespace omni {
namespace qep {

namespace L = layout::qep;

// field of a register value
constexpr uint32_t field(uint32_t v, int shift, uint32_t mask) { return (v >> shift) & mask; }
constexpr uint32_t bit(int event) { return 1u << event; }

constexpr uint32_t FLAG_MASK = L::CH_FLAGS_BITS;
constexpr uint32_t CAP_MAX = (1u << L::CAP_W) - 1;
constexpr uint32_t PERR_MAX = (1u << L::PERR_W) - 1;
constexpr uint32_t FILT_MASK = (1u << L::FILT_W) - 1;
constexpr uint32_t PRE_MASK = (1u << L::PRE_W) - 1;
constexpr uint32_t UPC_MASK = (1u << L::UPC_W) - 1;
// the 32-bit signed position's extremes: counting past them is an over/underflow
constexpr uint32_t POS_MAX = 0x7FFFFFFFu;
constexpr uint32_t POS_MIN = 0x80000000u;

constexpr uint32_t OVF = bit(L::EV_OVF), UNF = bit(L::EV_UNF), IDX = bit(L::EV_IDX),
                   FIDX = bit(L::EV_FIDX), PERR = bit(L::EV_PERR), UT = bit(L::EV_UT),
                   CAP = bit(L::EV_CAP), CAP_OVF = bit(L::EV_CAP_OVF),
                   CAP_DIR = bit(L::EV_CAP_DIR), WD = bit(L::EV_WD);

static_assert(L::N_EVENTS <= 32, "QEP events must fit a 32-bit flags register");
static_assert(CAP_MAX < (1u << 16) && L::CH_SNAP_CAP_TIMER_WIDTH == L::CAP_W,
              "snap_cap holds the capture timer");

inline uint32_t filt_of(uint32_t ctrl) {
    return field(ctrl, L::CH_CTRL_FILT_SHIFT, L::CH_CTRL_FILT_MASK);
}
// filter length that takes effect: 0 and 1 both mean "no filtering"
inline int64_t filt_len(uint32_t ctrl) { return std::max<int64_t>(filt_of(ctrl), 1); }
inline uint32_t ccps_of(uint32_t ctrl) {
    return field(ctrl, L::CH_CTRL_CCPS_SHIFT, L::CH_CTRL_CCPS_MASK);
}
inline uint32_t upps_of(uint32_t ctrl) {
    return field(ctrl, L::CH_CTRL_UPPS_SHIFT, L::CH_CTRL_UPPS_MASK);
}
inline bool max_en_of(uint32_t ctrl) {
    return field(ctrl, L::CH_CTRL_MAX_EN_SHIFT, L::CH_CTRL_MAX_EN_MASK) != 0;
}
inline uint32_t idx_rst_of(uint32_t ctrl) {
    return field(ctrl, L::CH_CTRL_IDX_RST_SHIFT, L::CH_CTRL_IDX_RST_MASK);
}
inline bool idx_falling_of(uint32_t ctrl) {
    return field(ctrl, L::CH_CTRL_IDX_EDGE_SHIFT, L::CH_CTRL_IDX_EDGE_MASK) ==
           uint32_t(L::CH_CTRL_IDX_EDGE_FALLING);
}
// an index event may reset the position (idx_rst every or first)
inline bool index_may_reset(uint32_t ctrl) {
    const uint32_t r = idx_rst_of(ctrl);
    return r == uint32_t(L::CH_CTRL_IDX_RST_EVERY) || r == uint32_t(L::CH_CTRL_IDX_RST_FIRST);
}

// The decoder (hdl/qep.py decode) from the filter outputs before (fa, fb) and
// after (na, nb) an edge: whether it counts, and up; PERR in *ev when A and B
// changed together in a quadrature mode.
struct Decoded {
    bool count;
    uint32_t up;
};

inline Decoded decode(uint32_t ctrl, uint32_t na, uint32_t nb, uint32_t fa, uint32_t fb,
                      uint32_t* ev) {
    const uint32_t mode = field(ctrl, L::CH_CTRL_MODE_SHIFT, L::CH_CTRL_MODE_MASK);
    const uint32_t inv = field(ctrl, L::CH_CTRL_INV_SHIFT, L::CH_CTRL_INV_MASK);
    const bool ca = na != fa, cb = nb != fb;
    if (mode == L::CH_CTRL_MODE_DIR) {
        if (ca && na) return {true, nb ^ inv};
        return {false, 0};
    }
    if (ca && cb) {
        *ev |= PERR;
        return {false, 0};
    }
    if (!ca && !cb) return {false, 0};
    const uint32_t up = (ca ? uint32_t(na != fb) : uint32_t(nb == fa)) ^ inv;
    if (mode == L::CH_CTRL_MODE_X4) return {true, up};
    if (mode == L::CH_CTRL_MODE_X2) return {ca, up};
    return {ca && fb == 0, up};
}

// The position counter (hdl/qep.py count_position): the position after a
// counted edge with the wraps of ctrl.max_en (OVF, UNF in *ev); *inc the step
// (+1, -1 as 32-bit two's complement, 0).
inline uint32_t count_position(uint32_t p0, uint32_t max, bool wrap, Decoded d, uint32_t* inc,
                               uint32_t* ev) {
    *inc = 0;
    if (!d.count) return p0;
    if (d.up) {
        *inc = 1;
        if (wrap) {
            if (p0 >= max) {
                *ev |= OVF;
                return 0;
            }
            return p0 + 1;
        }
        if (p0 == POS_MAX) *ev |= OVF;
        return p0 + 1;
    }
    *inc = 0xFFFFFFFFu;
    if (wrap) {
        if (p0 == 0) {
            *ev |= UNF;
            return max;
        }
        return p0 - 1;
    }
    if (p0 == POS_MIN) *ev |= UNF;
    return p0 - 1;
}

// The register of a word offset: channel (-1: global) and its offset in the
// group (the global registers': the word); false for a hole.
inline bool decode_word(int word, int channels, int* k, int* reg) {
    if (word == L::INFO || word == L::SNAPSHOT || word == L::IRQ_PENDING) {
        *k = -1;
        *reg = word;
        return true;
    }
    const int rel = word - L::CH_BASE;
    if (rel < 0) return false;
    const int kk = rel / L::CH_STRIDE, r = rel % L::CH_STRIDE;
    if (kk >= channels) return false;
    switch (r) {
    case L::CH_CTRL: case L::CH_POS: case L::CH_LOAD: case L::CH_MAX: case L::CH_IDX_POS:
    case L::CH_STATUS: case L::CH_FLAGS: case L::CH_IRQ_EN: case L::CH_IRQ_FORCE:
    case L::CH_CMD: case L::CH_PERR_COUNT: case L::CH_UT_PERIOD: case L::CH_UT_POS:
    case L::CH_UT_DELTA: case L::CH_CAP_PERIOD: case L::CH_WD_TIMEOUT: case L::CH_SNAP_POS:
    case L::CH_SNAP_DELTA: case L::CH_SNAP_CAP:
        *k = kk;
        *reg = r;
        return true;
    default:
        return false;
    }
}

// the info register of a block of `channels`
inline uint32_t info_word(int channels) {
    return uint32_t(channels) << L::INFO_CHANNELS_SHIFT |
           uint32_t(L::CH_STRIDE * layout::WORD_BYTES) << L::INFO_STRIDE_SHIFT |
           uint32_t(L::CH_BASE * layout::WORD_BYTES) << L::INFO_CH_BASE_SHIFT;
}

// the configuration register a channel word offset names (ctrl, max, ut_period,
// wd_timeout, irq_en), with the bits it stores; false for the others
inline bool config_bits(int reg, uint32_t* bits) {
    switch (reg) {
    case L::CH_CTRL: *bits = L::CH_CTRL_BITS; return true;
    case L::CH_MAX: *bits = L::CH_MAX_BITS; return true;
    case L::CH_UT_PERIOD: *bits = L::CH_UT_PERIOD_BITS; return true;
    case L::CH_WD_TIMEOUT: *bits = L::CH_WD_TIMEOUT_BITS; return true;
    case L::CH_IRQ_EN: *bits = L::CH_IRQ_EN_BITS; return true;
    default: return false;
    }
}

// One clock of the capture unit (the time-multiplexed block's: one step) with
// the decoder's output d: a unit position event every 2^upps counted edges
// (CAP; CAP_DIR when the direction changed since the last, which needs a known
// previous direction: none before the first counted edge after reset), the
// prescaler and the saturating timer (CAP_OVF), and the direction. Ch is either
// model's channel (the RTL's names: upc, pre, timer, cdir, cap_period,
// cap_povf, cap_pdchg, dir, dir_known). Returns the event bits.
template <class Ch>
inline uint32_t capture_step(Ch& c, uint32_t ctrl, Decoded d) {
    uint32_t ev = 0;
    const bool dchg_now = d.count && c.dir_known && d.up != c.dir;
    const bool uev = d.count && c.upc + 1 >= (1u << upps_of(ctrl));
    const uint32_t mask = (1u << ccps_of(ctrl)) - 1;
    if (uev) {
        ev |= CAP;
        const bool dd = c.cdir || dchg_now;
        if (dd) ev |= CAP_DIR;
        c.cap_period = c.timer;
        c.cap_povf = c.timer == CAP_MAX;
        c.cap_pdchg = dd;
        c.cdir = 0;
        c.timer = mask == 0;    // the event's own clock starts the new period
        c.pre = 1;
    } else {
        if (dchg_now) c.cdir = 1;
        if ((c.pre & mask) == mask && c.timer != CAP_MAX) {
            c.timer += 1;
            if (c.timer == CAP_MAX) ev |= CAP_OVF;
        }
        c.pre = (c.pre + 1) & PRE_MASK;
    }
    if (d.count) {
        c.upc = uev ? 0 : (c.upc + 1) & UPC_MASK;
        c.dir = d.up;
        c.dir_known = 1;
    }
    return ev;
}

// The capture prescaler and timer after n more ticks of the prescaler's
// clock (edges; the time-multiplexed block's: steps) with no unit position
// event; CAP_OVF if the timer saturates on the way.
inline uint32_t capture_run(uint32_t ctrl, int64_t n, uint32_t* pre, uint32_t* timer) {
    const int ccps = ccps_of(ctrl);
    const int64_t pr = *pre;
    const int64_t ticks = ((pr + n) >> ccps) - (pr >> ccps);
    *pre = uint32_t((pr + n) & PRE_MASK);
    if (*timer == CAP_MAX) return 0;
    if (int64_t(*timer) + ticks >= int64_t(CAP_MAX)) {
        *timer = CAP_MAX;
        return CAP_OVF;
    }
    *timer = uint32_t(*timer + ticks);
    return 0;
}

// The prescaler clocks until the capture timer saturates (CAP_OVF; 1: the
// next); NEVER if it has.
inline int64_t capture_ovf_in(uint32_t ctrl, uint32_t pre, uint32_t timer) {
    if (timer == CAP_MAX) return NEVER;
    const int64_t mask = (int64_t(1) << ccps_of(ctrl)) - 1;
    const int64_t first = mask - (pre & mask) + 1;
    return first + (int64_t(CAP_MAX) - timer - 1) * (mask + 1);
}

// What a read of `word` returns from a block of `n` channels `ch` (either
// model's channel: the register values under the same member names); 0 for
// holes and the write-only registers.
template <class Ch>
uint32_t read_register(const Ch* ch, int n, int word) {
    int k, r;
    if (!decode_word(word, n, &k, &r)) return 0;
    if (k < 0) {
        if (r == L::INFO) return info_word(n);
        if (r == L::IRQ_PENDING) {
            uint32_t v = 0;
            for (int j = 0; j < n; ++j)
                if (ch[j].pending()) v |= 1u << j;
            return v << L::IRQ_PENDING_CHANNELS_SHIFT;
        }
        return 0;       // snapshot: write-only
    }
    const Ch& c = ch[k];
    switch (r) {
    case L::CH_CTRL: return c.ctrl;
    case L::CH_POS: return c.pos;
    case L::CH_MAX: return c.max;
    case L::CH_IDX_POS: return c.idx_pos;
    case L::CH_STATUS: return c.status();
    case L::CH_FLAGS: return c.flags;
    case L::CH_IRQ_EN: return c.irq_en;
    case L::CH_PERR_COUNT: return c.perr_count;
    case L::CH_UT_PERIOD: return c.ut_period;
    case L::CH_UT_POS: return c.ut_pos;
    case L::CH_UT_DELTA: return c.ut_delta;
    case L::CH_CAP_PERIOD: return c.cap_period_reg();
    case L::CH_WD_TIMEOUT: return c.wd_timeout;
    case L::CH_SNAP_POS: return c.snap_pos;
    case L::CH_SNAP_DELTA: return c.snap_delta;
    case L::CH_SNAP_CAP: return c.snap_cap;
    default: return 0;  // load, irq_force, cmd: write-only
    }
}

// visit_state's channels: f("ch<k>", {name: value}) from the model's
// visit_channel(k, g)
template <class M, class F>
void visit_channels(const M& m, int n, F&& f) {
    for (int k = 0; k < n; ++k) {
        std::map<std::string, uint32_t> c;
        m.visit_channel(k, [&c](const char* name, uint32_t v) { c[name] = v; });
        f(("ch" + std::to_string(k)).c_str(), c);
    }
}

}  // namespace qep
}  // namespace omni
