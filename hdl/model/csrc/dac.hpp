// Native golden model of the AD7541 DAC interface (hdl/dac.py): exact to the
// cycle for every register and the pins data, le, ldac; in-wire force_safe.
//
// The sequencer (hdl/dac.py elaborate), one update per start, the channels
// of the update set in index order: per channel SETUP (data on the bus)
// `setup` cycles -> PULSE (le[c] high) `pulse` -> HOLD (le low) `hold`; then
// GAP `setup` -> LDAC (ldac high) `pulse` -> SETTLE `settle` -> IDLE. Each
// phase loads cnt = its length - 1 and moves on at cnt == 0; the lengths are
// the timing register clamped to the minimums (min_cycles). In IDLE a
// sequence starts for every channel with the zero code while force_safe is
// high (once: safe_done), else for the pending channels when not in
// simultaneous mode or after an update command. The first rank (`staged`,
// the first-rank latch) takes the data bus when le falls, the second rank
// (`out`) every staged code when ldac rises.
//
// tick(n) jumps over the count-downs of the phases and over an idle
// sequencer, so a whole sequence is a handful of steps whatever its length.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "bus.hpp"
#include "core.hpp"
#include "layout.hpp"

namespace omni {

namespace lay_dac = layout::dac;

// The strobe timing in cycles, in the field order of the timing register.
enum DacTiming { T_SETUP, T_PULSE, T_HOLD, T_SETTLE, N_TIMING };

inline constexpr FieldPos DAC_TIMING_FIELDS[N_TIMING] = {
    {lay_dac::TIMING_SETUP_SHIFT, lay_dac::TIMING_SETUP_WIDTH},
    {lay_dac::TIMING_PULSE_SHIFT, lay_dac::TIMING_PULSE_WIDTH},
    {lay_dac::TIMING_HOLD_SHIFT, lay_dac::TIMING_HOLD_WIDTH},
    {lay_dac::TIMING_SETTLE_SHIFT, lay_dac::TIMING_SETTLE_WIDTH}};
inline constexpr FieldPos DAC_TIMING_MIN_FIELDS[N_TIMING] = {
    {lay_dac::TIMING_MIN_SETUP_SHIFT, lay_dac::TIMING_MIN_SETUP_WIDTH},
    {lay_dac::TIMING_MIN_PULSE_SHIFT, lay_dac::TIMING_MIN_PULSE_WIDTH},
    {lay_dac::TIMING_MIN_HOLD_SHIFT, lay_dac::TIMING_MIN_HOLD_WIDTH},
    {lay_dac::TIMING_MIN_SETTLE_SHIFT, lay_dac::TIMING_MIN_SETTLE_WIDTH}};
inline constexpr const char* DAC_TIMING_NAMES[N_TIMING] = {"setup", "pulse", "hold",
                                                          "settle"};

struct DacTimingSet {
    uint32_t t[N_TIMING] = {};
    uint32_t word(const FieldPos* fields) const {
        uint32_t w = 0;
        for (int k = 0; k < N_TIMING; ++k) w |= t[k] << fields[k].shift;
        return w;
    }
};

// Minimum setup, pulse, hold, settle cycles at `clock_hz` from the latch and
// converter data-sheet figures (hdl.spec.dac.min_cycles, evaluated the same
// way in IEEE doubles); every value is at least 1. A clock whose minimum
// does not fit its field of the timing register is refused, with the
// message of hdl.spec.dac.describe.
inline DacTimingSet dac_min_cycles(int64_t clock_hz) {
    if (clock_hz <= 0)
        throw std::invalid_argument("clock_hz must be a positive integer, not " +
                                    std::to_string(clock_hz));
    const double t = 1e9 / double(clock_hz), margin = lay_dac::MARGIN_NS;
    // cycles covering `ns`, with the same 1e-9 tolerance as the Python
    auto cyc = [t](double ns) { return std::max<int64_t>(1, int64_t(std::ceil(ns / t - 1e-9))); };
    const int64_t pulse =
        cyc(std::max(lay_dac::LATCH_NS_TW_LE, lay_dac::LATCH_NS_TW_CP) + margin);
    const int64_t hold = cyc(lay_dac::LATCH_NS_TH_LE + margin);
    const int64_t setup =
        std::max({int64_t(1), cyc(lay_dac::LATCH_NS_TSU_LE + margin) - pulse,
                  cyc(lay_dac::LATCH_NS_TPD_LE_Q + lay_dac::LATCH_NS_TSU_CP + margin) - pulse -
                      hold});
    const int64_t settle = std::max<int64_t>(
        1, cyc(lay_dac::LATCH_NS_TPD_CP_Q + lay_dac::LATCH_NS_TS_DAC + margin) - pulse);
    DacTimingSet m;
    const int64_t v[N_TIMING] = {setup, pulse, hold, settle};
    for (int k = 0; k < N_TIMING; ++k) {
        if (v[k] >= int64_t(1) << DAC_TIMING_FIELDS[k].width)
            throw std::invalid_argument(
                "DAC clock_hz " + std::to_string(clock_hz) + " needs " + DAC_TIMING_NAMES[k] +
                " = " + std::to_string(v[k]) + " cycles, more than the field holds (" +
                std::to_string((int64_t(1) << DAC_TIMING_FIELDS[k].width) - 1) + ")");
        m.t[k] = uint32_t(v[k]);
    }
    return m;
}

// The code of 0 V: mid-scale (offset binary) when bipolar, else 0 (hdl.spec.dac.zero_code).
inline uint32_t dac_zero_code(bool bipolar) { return bipolar ? 1u << (lay_dac::BITS - 1) : 0u; }

// A signed request -> the converter's code, clamped; `saturated` when clamped
// (hdl.spec.dac.to_code).
struct DacCode {
    uint32_t code;
    bool saturated;
};
inline DacCode dac_to_code(int32_t value, bool bipolar) {
    const int32_t lo = bipolar ? -(1 << (lay_dac::BITS - 1)) : 0;
    const int32_t hi = bipolar ? (1 << (lay_dac::BITS - 1)) - 1 : (1 << lay_dac::BITS) - 1;
    const int32_t v = std::min(std::max(value, lo), hi);
    return {uint32_t(bipolar ? v - lo : v), v != value};
}

class DAC : public CoreModel {
    static constexpr FieldPos VALUE{lay_dac::CH_VALUE_SHIFT, lay_dac::CH_VALUE_WIDTH};
    static constexpr FieldPos SIM{lay_dac::CTRL_SIM_SHIFT, lay_dac::CTRL_SIM_WIDTH};
    static constexpr FieldPos UPDATE{lay_dac::CTRL_UPDATE_SHIFT, lay_dac::CTRL_UPDATE_WIDTH};

public:
    enum Phase { IDLE, SETUP, PULSE, HOLD, GAP, LDAC, SETTLE };  // hdl/dac.py _Phase

    int channels;
    bool bipolar;
    DacTimingSet mins;
    // registers
    uint32_t values[lay_dac::MAX_CHANNELS] = {};  // ch<c>, 16-bit two's complement
    uint32_t sim = 0;
    DacTimingSet timing;
    // sequencer
    int phase = IDLE;
    uint32_t cnt = 0;
    int ch = 0;
    uint32_t rem = 0;  // channels still to stage after ch
    uint32_t pending = 0;
    bool update_req = false, safe_done = false, seq_forced = false;
    // pins and the board latches as the core tracks them (out<c> reads them)
    uint32_t data = 0, le = 0, ldac = 0;
    uint32_t staged[lay_dac::MAX_CHANNELS] = {}, out[lay_dac::MAX_CHANNELS] = {};
    bool force_safe = false;
    BusWrite pending_write;

    DAC(int64_t n_channels = 3, bool bipolar_ = true, int64_t clock_hz = 50'000'000)
        : channels(check_channels(n_channels)), bipolar(bipolar_), mins(dac_min_cycles(clock_hz)),
          timing(mins) {
        for (int c = 0; c < channels; ++c) staged[c] = out[c] = dac_zero_code(bipolar);
    }

    static int check_channels(int64_t n) {
        if (n < 1 || n > lay_dac::MAX_CHANNELS)
            throw std::invalid_argument("DAC channels must be an integer in 1.." +
                                        std::to_string(lay_dac::MAX_CHANNELS) + ", not " +
                                        std::to_string(n));
        return int(n);
    }

    DacCode code(int c) const {
        const int32_t v = int32_t(values[c]), sign = 1 << (lay_dac::CH_VALUE_WIDTH - 1);
        return dac_to_code(v & sign ? v - 2 * sign : v, bipolar);  // two's complement
    }
    uint32_t sat() const {
        uint32_t s = 0;
        for (int c = 0; c < channels; ++c) s |= uint32_t(code(c).saturated) << c;
        return s;
    }
    bool busy() const { return phase != IDLE; }

    // the channel whose ch<c> or out<c> register is at `word`, or -1
    int channel_at(int word, int base, int stride) const {
        const int c = (word - base) / stride;
        return word >= base && (word - base) % stride == 0 && c < channels ? c : -1;
    }

    bool has_register(int word) const override {
        return channel_at(word, lay_dac::CH_BASE, lay_dac::CH_STRIDE) >= 0 ||
               channel_at(word, lay_dac::OUT_BASE, lay_dac::OUT_STRIDE) >= 0 ||
               word == lay_dac::CTRL || word == lay_dac::STATUS || word == lay_dac::TIMING ||
               word == lay_dac::TIMING_MIN;
    }

    uint32_t read(int word) override {
        check_window(word, lay_dac::N_WORDS, "DAC");
        int c = channel_at(word, lay_dac::CH_BASE, lay_dac::CH_STRIDE);
        if (c >= 0) return values[c];
        c = channel_at(word, lay_dac::OUT_BASE, lay_dac::OUT_STRIDE);
        if (c >= 0)
            return out[c] << lay_dac::OUT_CODE_SHIFT | staged[c] << lay_dac::OUT_STAGED_SHIFT;
        switch (word) {
            case lay_dac::CTRL: return sim << lay_dac::CTRL_SIM_SHIFT;
            case lay_dac::STATUS:
                return uint32_t(busy()) << lay_dac::STATUS_BUSY_SHIFT |
                       uint32_t(force_safe) << lay_dac::STATUS_FORCED_SHIFT |
                       pending << lay_dac::STATUS_PENDING_SHIFT |
                       sat() << lay_dac::STATUS_SAT_SHIFT;
            case lay_dac::TIMING: return timing.word(DAC_TIMING_FIELDS);
            case lay_dac::TIMING_MIN: return mins.word(DAC_TIMING_MIN_FIELDS);
            default: return 0;  // a hole
        }
    }

    void write(int word, uint32_t data_, unsigned byteenable) override {
        check_window(word, lay_dac::N_WORDS, "DAC");
        pending_write = {true, word, data_, byteenable & 0xFu};
    }

    uint32_t pin(int index) const override {
        switch (index) {
            case lay_dac::PIN_DATA: return data;
            case lay_dac::PIN_LE: return le;
            case lay_dac::PIN_LDAC: return ldac;
            default: return 0;
        }
    }
    void set_wire(int index, uint32_t value) override {
        if (index == lay_dac::WIRE_FORCE_SAFE) force_safe = value != 0;
    }
    uint32_t wire(int index) const override {
        return index == lay_dac::WIRE_FORCE_SAFE ? uint32_t(force_safe) : 0;
    }

    void tick(int64_t n) override {
        check_tick(n);
        while (n > 0) n -= advance(n);
    }

    // Cycles until a pin changes by itself (the same jumps as tick).
    int64_t next_event(int64_t limit) override {
        DAC p(*this);
        for (int64_t done = 0; done < limit;) {
            const bool idle = p.phase == IDLE && !p.pending_write.valid;
            done += p.advance(limit - done);
            if (!p.same_pins(*this)) return done;
            if (idle && p.phase == IDLE) return NEVER;  // a fixed point (see advance)
        }
        return NEVER;
    }

    CoreModel* clone() const override { return new DAC(*this); }

    // every state variable by name (hdl/dac.py's), e.g. for tests and dumps;
    // per-channel registers as vectors of `channels` values
    template <class F>
    void visit_state(F&& f) const {
        auto per_channel = [this](const uint32_t* v) {
            return std::vector<uint32_t>(v, v + channels);
        };
        f("cycle", cycle), f("values", per_channel(values)), f("sim", sim);
        f("timing", std::vector<uint32_t>(timing.t, timing.t + N_TIMING));
        f("phase", phase), f("cnt", cnt), f("ch", ch), f("rem", rem), f("pending", pending);
        f("update_req", update_req), f("safe_done", safe_done), f("seq_forced", seq_forced);
        f("data", data), f("le", le), f("ldac", ldac), f("staged", per_channel(staged));
        f("out", per_channel(out)), f("force_safe", force_safe);
    }

    // One clock edge (hdl/dac.py elaborate).
    void step() {
        const int n = channels;
        const BusWrite w = pending_write;
        pending_write.valid = false;
        const uint32_t all = (1u << n) - 1u;
        uint32_t written = 0;
        bool update_cmd = false;
        uint32_t new_sim = sim;
        uint32_t new_values[lay_dac::MAX_CHANNELS];
        std::copy(values, values + lay_dac::MAX_CHANNELS, new_values);
        DacTimingSet new_timing = timing;
        if (w.valid) {
            const int c = channel_at(w.word, lay_dac::CH_BASE, lay_dac::CH_STRIDE);
            if (c >= 0) {
                if (w.enables(VALUE)) {
                    new_values[c] = w.merge(values[c], VALUE);
                    written = 1u << c;
                }
            } else if (w.word == lay_dac::CTRL) {
                if (w.enables(SIM)) new_sim = w.field(SIM);
                update_cmd = w.enables(UPDATE) && w.field(UPDATE);
            } else if (w.word == lay_dac::TIMING) {
                for (int k = 0; k < N_TIMING; ++k)
                    new_timing.t[k] = w.merge(timing.t[k], DAC_TIMING_FIELDS[k]);
            }
        }
        const bool forced = force_safe;
        bool start = false, start_forced = false;
        uint32_t start_mask = 0;
        if (phase == IDLE) {
            if (forced && !safe_done) {
                start = start_forced = true;
                start_mask = all;
            } else if (!forced && pending && (!sim || update_req)) {
                start = true;
                start_mask = pending;
            }
        }
        const uint32_t taken = (start && !start_forced) ? start_mask : 0;
        uint32_t next_pending;
        bool next_update_req;
        if (forced) {
            next_pending = 0;
            next_update_req = false;
        } else {
            next_pending = (pending & ~taken) | written;
            if (update_cmd)
                next_update_req = true;
            else if (phase == IDLE && (start || !pending || !sim))
                next_update_req = false;
            else
                next_update_req = update_req;
        }
        bool next_safe_done = forced ? safe_done : false;
        if (phase == IDLE) {
            if (start) {
                enter(SETUP, T_SETUP);
                stage_next(start_mask, forced);
                seq_forced = start_forced;
            }
        } else if (cnt != 0) {
            --cnt;
        } else if (phase == SETUP) {
            enter(PULSE, T_PULSE);
            le = 1u << ch;
        } else if (phase == PULSE) {
            enter(HOLD, T_HOLD);
            le = 0;
            staged[ch] = data;
        } else if (phase == HOLD) {
            if (rem) {
                enter(SETUP, T_SETUP);
                stage_next(rem, forced);
            } else {
                enter(GAP, T_SETUP);
            }
        } else if (phase == GAP) {
            enter(LDAC, T_PULSE);
            ldac = 1;
            std::copy(staged, staged + lay_dac::MAX_CHANNELS, out);
            if (seq_forced && forced) next_safe_done = true;
        } else if (phase == LDAC) {
            enter(SETTLE, T_SETTLE);
            ldac = 0;
        } else {  // SETTLE
            phase = IDLE;
        }
        pending = next_pending;
        update_req = next_update_req;
        safe_done = next_safe_done;
        std::copy(new_values, new_values + lay_dac::MAX_CHANNELS, values);
        sim = new_sim;
        timing = new_timing;
        ++cycle;
    }

private:
    uint32_t eff(int k) const { return std::max(timing.t[k], mins.t[k]); }

    void enter(Phase p, int length) {
        phase = p;
        cnt = eff(length) - 1;
    }

    // put the lowest channel of `mask` on the data bus; the others remain
    void stage_next(uint32_t mask, bool forced) {
        ch = __builtin_ctz(mask);
        rem = mask & ~(1u << ch);
        data = forced ? dac_zero_code(bipolar) : code(ch).code;
    }

    bool same_pins(const DAC& o) const { return data == o.data && le == o.le && ldac == o.ldac; }

    // Up to `n` edges along the fast path; returns how many were taken (>= 1).
    // Without a write, from IDLE one edge either starts a sequence or reaches
    // a fixed point (every further edge is the same); in a phase counting
    // down, after one edge only the counter moves until it reaches 0 (the
    // pins hold).
    int64_t advance(int64_t n) {
        if (pending_write.valid) {
            step();
            return 1;
        }
        if (phase == IDLE) {
            step();
            if (phase != IDLE) return 1;
            cycle += n - 1;
            return n;
        }
        if (cnt) {
            step();
            const int64_t k = std::min<int64_t>(n - 1, cnt);
            cnt -= uint32_t(k);
            cycle += k;
            return k + 1;
        }
        step();
        return 1;
    }
};

}  // namespace omni
