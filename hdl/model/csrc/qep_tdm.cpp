// Golden model of the time-multiplexed QEP block: see qep_tdm.hpp.
#include "qep_tdm.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>

#include "bus.hpp"

namespace omni {

namespace L = layout::qep;
using namespace qep;

namespace {

constexpr uint32_t UT_MASK = L::CH_UT_DELTA_VALUE_MASK;   // UT_W bits

inline bool is_snap_reg(int r) {
    return r == L::CH_SNAP_POS || r == L::CH_SNAP_DELTA || r == L::CH_SNAP_CAP;
}

// the filter stage of one input (hdl/qep_tdm.py filt_stage): accept a change
// after filt equal samples (n_less = max(filt - 1, 0) counted before this one)
inline void filter_stage(uint32_t s, uint32_t out, uint32_t* cnt, uint32_t n_less, uint32_t* c,
                         uint32_t* n) {
    const bool accept = s != out && *cnt >= n_less;
    *c = accept;
    *n = accept ? s : out;
    *cnt = (s == out || accept) ? 0 : (*cnt + 1) & FILT_MASK;
}

inline int64_t ceil_div(int64_t a, int64_t b) { return (a + b - 1) / b; }

}  // namespace

namespace qep_tdm {

uint32_t Channel::status() const {
    return fa << L::CH_STATUS_A_SHIFT | fb << L::CH_STATUS_B_SHIFT |
           fi << L::CH_STATUS_INDEX_SHIFT | dir << L::CH_STATUS_DIR_SHIFT |
           idx_seen << L::CH_STATUS_IDX_SEEN_SHIFT | stall << L::CH_STATUS_STALL_SHIFT;
}

uint32_t Channel::cap_period_reg() const {
    return cap_period << L::CH_CAP_PERIOD_PERIOD_SHIFT |
           cap_povf << L::CH_CAP_PERIOD_OVF_SHIFT | cap_pdchg << L::CH_CAP_PERIOD_DCHG_SHIFT;
}

bool Channel::settled(uint32_t a, uint32_t b, uint32_t i) const {
    return fa == a && fb == b && fi == i && !fa_cnt && !fb_cnt && !fi_cnt && !ca && !cb &&
           !ci && !(rearm_p | clrp_p | snap_p | rearm_n | clrp_n | snap_n);
}

void Channel::decide(uint32_t a, uint32_t b, uint32_t i) {
    const uint32_t f = filt_of(dp_ctrl);
    const uint32_t n_less = f ? f - 1 : 0;
    filter_stage(a, fa, &fa_cnt, n_less, &ca, &na);
    filter_stage(b, fb, &fb_cnt, n_less, &cb, &nb);
    filter_stage(i, fi, &fi_cnt, n_less, &ci, &ni);
}

uint32_t Channel::step(int P, bool rearm, bool clr_perr, bool snap, bool load,
                       uint32_t load_value) {
    const uint32_t c = dp_ctrl;
    uint32_t ev = 0;
    // the decision made in the cycle before: outputs fa.. before, na.. after
    const uint32_t oa = na, ob = nb, oi = ni;
    const Decoded d = decode(c, oa, ob, fa, fb, &ev);
    uint32_t inc;
    const uint32_t counted = count_position(pos, dp_max, max_en_of(c), d, &inc, &ev);
    // index
    const bool idx_event = oi != fi && (idx_falling_of(c) ? (fi && !oi) : (oi && !fi));
    const bool seen = idx_seen && !rearm;
    const uint32_t rst = idx_rst_of(c);
    const bool idx_reset =
        idx_event && (rst == uint32_t(L::CH_CTRL_IDX_RST_EVERY) ||
                      (rst == uint32_t(L::CH_CTRL_IDX_RST_FIRST) && !seen));
    if (idx_event) ev |= seen ? IDX : IDX | FIDX;
    // the snapshot: the values before this step
    if (snap) {
        snap_pos = pos;
        snap_delta = ut_delta;
        snap_cap = cap_period << L::CH_SNAP_CAP_PERIOD_SHIFT | timer << L::CH_SNAP_CAP_TIMER_SHIFT;
    }
    // unit timer: P clocks a step, the clocks past the period kept
    const uint32_t utp = dp_ut_period;
    const uint32_t acc_inc = (acc + inc) & UT_MASK;
    const uint32_t ut_sum = ut_cnt + uint32_t(P);
    const bool ut_to = utp != 0 && ut_sum >= utp;
    if (ut_to) {
        const uint32_t over = ut_sum - utp;
        ev |= UT;
        ut_pos = counted;
        ut_delta = acc_inc;
        acc = 0;
        ut_cnt = (utp < uint32_t(P) || over >= uint32_t(P)) ? 0 : over;
    } else {
        acc = acc_inc;
        ut_cnt = utp == 0 ? 0 : ut_sum;
    }
    // capture unit: the prescaler counts steps
    ev |= capture_step(*this, c, d);
    // watchdog: P clocks a step
    const uint32_t wdt = dp_wd_timeout;
    const bool edge = ca || cb;
    const bool wd_run = wdt != 0 && wd < wdt;
    const uint32_t wd_sum = wd + uint32_t(P);
    if (!edge && wd_run && wd_sum >= wdt) ev |= WD;
    stall = !edge && wdt != 0 && (!wd_run || wd_sum >= wdt);
    wd = edge ? 0 : wd_run ? wd_sum : wd;
    // phase errors
    uint32_t pc = clr_perr ? 0 : perr_count;
    if ((ev & PERR) && pc != PERR_MAX) pc += 1;
    perr_count = pc;
    // position, index latch
    if (idx_event) {
        idx_pos = counted;
    }
    pos = load ? load_value : idx_reset ? 0 : counted;
    idx_seen = seen || idx_event;
    fa = oa, fb = ob, fi = oi;
    return ev;
}

uint32_t Channel::jump(int P, int64_t m) {
    uint32_t ev = 0;
    if (m <= 0) return 0;
    // unit timer
    const int64_t utp = dp_ut_period;
    if (utp == 0) {
        ut_cnt = 0;
    } else {
        int64_t left = m;
        if (utp < P || int64_t(ut_cnt) >= utp) {
            // this step times out, and its remainder is 0
            ev |= UT;
            ut_pos = pos;
                ut_delta = acc;
            acc = 0;
            ut_cnt = 0;
            left -= 1;
            if (utp < P && left > 0) ut_delta = 0;     // every step times out
        }
        if (left > 0 && utp >= P) {
            const int64_t total = int64_t(ut_cnt) + left * P;
            const int64_t outs = total < utp ? 0 : total < 2 * utp ? 1 : total / utp;
            if (outs > 0) {
                ev |= UT;
                ut_pos = pos;
                        ut_delta = (outs == 1) ? acc : 0;
                acc = 0;
            }
            ut_cnt = uint32_t(total - outs * utp);
        }
    }
    // capture prescaler and timer
    ev |= capture_run(dp_ctrl, m, &pre, &timer);
    // watchdog
    const int64_t t = dp_wd_timeout;
    if (t != 0 && int64_t(wd) < t) {
        if (int64_t(wd) + m * P < t) {
            wd = uint32_t(int64_t(wd) + m * P);
        } else {
            ev |= WD;
            wd = uint32_t(int64_t(wd) + ceil_div(t - int64_t(wd), P) * P);
        }
    }
    stall = t != 0 && int64_t(wd) >= t;
    return ev;
}

int64_t Channel::steps_to_event(int P, uint32_t bits) const {
    int64_t best = NEVER;
    const int64_t utp = dp_ut_period;
    if ((bits & UT) && utp) {
        const int64_t i = (utp < P || int64_t(ut_cnt) >= utp) ? 1
                                                                : ceil_div(utp - ut_cnt, P);
        best = std::min(best, i);
    }
    if (bits & CAP_OVF) best = std::min(best, capture_ovf_in(dp_ctrl, pre, timer));
    const int64_t t = dp_wd_timeout;
    if ((bits & WD) && t && int64_t(wd) < t) best = std::min(best, ceil_div(t - wd, P));
    return best;
}

}  // namespace qep_tdm

// -- the block --------------------------------------------------------------------

QepTdmModel::QepTdmModel(int64_t channels) : n_(int(channels)), p_(0), all_(0) {
    if (channels < 1 || channels > L::MAX_CHANNELS)
        throw std::invalid_argument("QEP channels must be an integer in 1.." +
                                    std::to_string(L::MAX_CHANNELS) + ", not " +
                                    std::to_string(channels));
    p_ = std::max(n_, 2);
    all_ = (1u << n_) - 1;
    writes_.reserve(2);
    dp_.reserve(4);
}

bool QepTdmModel::has_register(int word) const {
    int k, r;
    return decode_word(word, n_, &k, &r);
}

int64_t QepTdmModel::first_step(int k, int64_t from) const {
    const int64_t t = std::max(from, clear_end());
    // the phase of t: cycle's, moved on (t - cycle is small but for the clear)
    const int64_t d = t - cycle;
    const int ph = d >= 0 && d < p_ ? (ph_ + int(d)) % p_ : int(t % p_);
    const int off = k - ph;
    return t + (off < 0 ? off + p_ : off);
}

int64_t QepTdmModel::wait(bool write, int word) const {
    const int64_t now = cycle;
    const int64_t s0 = std::max(now, clear_end());
    const int rel = word - L::CH_BASE;
    // the channel words (registers and holes) of the channels there are
    if (rel < 0 || rel >= n_ * L::CH_STRIDE) return s0 - now;
    const int k = rel / L::CH_STRIDE, r = rel % L::CH_STRIDE;
    if (write) return r == L::CH_LOAD ? first_step(k, s0) - now : s0 - now;
    // a read samples when its channel is next: (s + 1) % P == k
    int64_t from = s0;
    const qep_tdm::Channel& c = ch_[k];
    if (is_snap_reg(r) && (c.snap_p || c.snap_n)) {
        // pending now, or from the next edge on (snap_n): taken at the channel's
        // first step from then, readable in the cycle after it
        from = std::max(from, first_step(k, c.snap_n ? now + 1 : now) + 1);
    }
    return first_step((k + p_ - 1) % p_, from) - now;
}

uint32_t QepTdmModel::read(int word) { return read_register(ch_, n_, word); }

void QepTdmModel::write(int word, uint32_t data, unsigned byteenable) {
    int k, r;
    if (decode_word(word, n_, &k, &r) && k >= 0 && r == L::CH_LOAD &&
        (cycle < clear_end() || ph_ != k))
        throw std::logic_error("QEP load of channel " + std::to_string(k) + " sampled in cycle " +
                               std::to_string(cycle) + ", not in one of its steps (wait() first)");
    writes_.push_back({word, data, byteenable & 0xF});
}

bool QepTdmModel::irq() const {
    for (int k = 0; k < n_; ++k)
        if (ch_[k].pending()) return true;
    return false;
}

void QepTdmModel::set_pin(int index, uint32_t value) {
    uint32_t* p = index == L::PIN_A ? &a_ : index == L::PIN_B ? &b_ : &index_;
    *p = value & all_;
}

uint32_t QepTdmModel::pin(int index) const {
    return index == L::PIN_A ? a_ : index == L::PIN_B ? b_ : index_;
}

void QepTdmModel::edge() {
    const int64_t c = cycle;
    // the datapath's copy of the configuration: the values written two cycles ago
    if (!dp_.empty()) {
        size_t keep = 0;
        for (const DpWrite& w : dp_) {
            if (w.at > c) {
                dp_[keep++] = w;
                continue;
            }
            qep_tdm::Channel& ch = ch_[w.k];
            uint32_t* reg = w.reg == L::CH_CTRL ? &ch.dp_ctrl : w.reg == L::CH_MAX ? &ch.dp_max
                          : w.reg == L::CH_UT_PERIOD ? &ch.dp_ut_period : &ch.dp_wd_timeout;
            *reg = w.value;
        }
        dp_.resize(keep);
    }
    // the bus write sampled in this cycle
    uint32_t clears[L::MAX_CHANNELS] = {}, force[L::MAX_CHANNELS] = {};
    uint32_t set_rearm = 0, set_clrp = 0, set_snap = 0;
    bool load = false;
    uint32_t load_value = 0;
    for (const Write& w : writes_) {
        int k, r;
        if (!decode_word(w.word, n_, &k, &r)) continue;
        const uint32_t lanes = lane_mask(w.byteenable);
        const uint32_t d = w.data & lanes;
        if (k < 0) {
            if (r == L::SNAPSHOT && (d >> L::SNAPSHOT_LATCH_SHIFT & 1)) set_snap = all_;
            continue;
        }
        qep_tdm::Channel& ch = ch_[k];
        uint32_t bits;
        switch (r) {
        case L::CH_LOAD:
            if (w.byteenable == 0xF) {
                load = true;
                load_value = w.data;
            }
            break;
        case L::CH_CMD:
            if (d >> L::CH_CMD_REARM_SHIFT & 1) set_rearm |= 1u << k;
            if (d >> L::CH_CMD_CLR_PERR_SHIFT & 1) set_clrp |= 1u << k;
            break;
        case L::CH_IRQ_FORCE: force[k] |= d & FLAG_MASK; break;
        case L::CH_FLAGS: clears[k] |= d & FLAG_MASK; break;
        default:
            if (config_bits(r, &bits)) {
                const uint32_t m = lanes & bits;
                uint32_t* reg = r == L::CH_CTRL ? &ch.ctrl : r == L::CH_MAX ? &ch.max
                              : r == L::CH_UT_PERIOD ? &ch.ut_period
                              : r == L::CH_WD_TIMEOUT ? &ch.wd_timeout : &ch.irq_en;
                *reg = (*reg & ~m) | (w.data & m);
                if (r != L::CH_IRQ_EN) dp_.push_back({c + 2, k, r, *reg});
            }
            break;
        }
    }
    // the step of the head channel and the filters' decision for the next
    int head = -1;
    uint32_t ev = 0;
    const int ph = ph_;
    const int ph_next = next_phase(ph);
    if (c >= clear_end()) {
        if (ph < n_) {
            head = ph;
            ev = step_head(ph, load, load_value);
        }
        if (decides(ph))
            ch_[ph_next].decide(s2_[0] >> ph_next & 1, s2_[1] >> ph_next & 1,
                                s2_[2] >> ph_next & 1);
    }
    for (int k = 0; k < n_; ++k) {
        qep_tdm::Channel& ch = ch_[k];
        ch.flags = (ch.flags & ~clears[k]) | (k == head ? ev : 0) | force[k];
        // the commands of the last cycle pending now (the head's taken by its step)
        ch.rearm_p |= ch.rearm_n;
        ch.clrp_p |= ch.clrp_n;
        ch.snap_p |= ch.snap_n;
        ch.rearm_n = set_rearm >> k & 1;
        ch.clrp_n = set_clrp >> k & 1;
        ch.snap_n = set_snap >> k & 1;
    }
    shift_synchronizers();
    writes_.clear();
    cycle += 1;
    ph_ = ph_next;
}

bool QepTdmModel::quiet() const {
    if (!writes_.empty() || !dp_.empty() || cycle < clear_end()) return false;
    for (int k = 0; k < n_; ++k)
        if (!idle(k)) return false;
    return true;
}

void QepTdmModel::jump(int64_t n) {
    for (int k = 0; k < n_; ++k) {
        // the step cycles t = k (mod P) in [cycle, cycle + n): the first `off` on
        const int d = k - ph_;
        const int64_t off = d < 0 ? d + p_ : d;
        const int64_t m = n > off ? (n - off - 1) / p_ + 1 : 0;
        ch_[k].flags |= ch_[k].jump(p_, m);
    }
    cycle += n;
    advance_phase(n);
}

bool QepTdmModel::at_rest_on(int k, uint32_t a, uint32_t b, uint32_t i) const {
    const uint32_t v[3] = {a, b, i};
    for (int j = 0; j < 3; ++j)
        if ((s1_[j] >> k & 1) != v[j] || (s2_[j] >> k & 1) != v[j]) return false;
    return ch_[k].settled(a, b, i);
}

uint32_t QepTdmModel::step_head(int k, bool load, uint32_t load_value) {
    qep_tdm::Channel& ch = ch_[k];
    const uint32_t ev = ch.step(p_, ch.rearm_p, ch.clrp_p, ch.snap_p, load, load_value);
    ch.rearm_p = ch.clrp_p = ch.snap_p = 0;
    return ev;
}

void QepTdmModel::shift_synchronizers() {
    const uint32_t pins[3] = {a_, b_, index_};
    for (int j = 0; j < 3; ++j) {
        s2_[j] = s1_[j];
        s1_[j] = pins[j];
    }
}

int64_t QepTdmModel::timeout_step(int k, int64_t from) const {
    const qep_tdm::Channel& c = ch_[k];
    const int64_t i = c.steps_to_event(p_, c.irq_en & ~c.flags);
    return i == NEVER ? NEVER : first_step(k, from) + (i - 1) * p_;
}

int64_t QepTdmModel::sparse(int64_t nmax) {
    int64_t lag[L::MAX_CHANNELS] = {};     // steps owed by idle channels
    uint32_t active = 0;
    for (int k = 0; k < n_; ++k)
        if (!idle(k)) active |= 1u << k;
    int64_t done = 0;
    int ph = ph_;
    while (done < nmax && active) {
        if (done >= 2) {
            // the synchronizers are on the pins: skip to the next cycle whose step or
            // decision is an active channel's (the idle channels' steps on the way owed)
            int d = 0;
            for (int q = ph;; ++d, q = next_phase(q))
                if ((q < n_ && (active >> q & 1)) ||
                    (decides(q) && (active >> next_phase(q) & 1)))
                    break;
            if (d > nmax - done) d = int(nmax - done);
            if (d > 0) {
                for (int kk = 0; kk < n_; ++kk) {
                    const int off = kk - ph;
                    if ((off < 0 ? off + p_ : off) < d) lag[kk] += 1;
                }
                cycle += d;
                done += d;
                ph = (ph + d) % p_;
                ph_ = ph;
                if (done >= nmax) break;
            }
        }
        const int k = ph;
        ph = next_phase(ph);
        if (k < n_) {
            qep_tdm::Channel& ch = ch_[k];
            if (active >> k & 1) {
                if (lag[k]) {
                    ch.flags |= ch.jump(p_, lag[k]);
                    lag[k] = 0;
                }
                ch.flags |= step_head(k, false, 0);
            } else {
                lag[k] += 1;
            }
        }
        const int j = ph;
        if (decides(k) && (active >> j & 1))
            ch_[j].decide(s2_[0] >> j & 1, s2_[1] >> j & 1, s2_[2] >> j & 1);
        shift_synchronizers();
        cycle += 1;
        ph_ = ph;
        done += 1;
        // a channel comes to rest at its step or decision, or as the synchronizers settle
        uint32_t check = done <= 2 ? active : 0;
        if (k < n_) check |= 1u << k;
        if (j < n_) check |= 1u << j;
        for (uint32_t m = active & check; m; m &= m - 1) {
            const int kk = __builtin_ctz(m);
            if (idle(kk)) active &= ~(1u << kk);
        }
    }
    for (int k = 0; k < n_; ++k)
        if (lag[k]) ch_[k].flags |= ch_[k].jump(p_, lag[k]);
    return done;
}

void QepTdmModel::tick(int64_t n) {
    check_tick(n);
    while (n > 0) {
        bool fresh = false;         // commands of the last cycle, to become pending
        for (int k = 0; k < n_; ++k)
            fresh |= (ch_[k].rearm_n | ch_[k].clrp_n | ch_[k].snap_n) != 0;
        if (!writes_.empty() || !dp_.empty() || fresh || cycle < clear_end()) {
            edge();
            n -= 1;
        } else if (quiet()) {
            jump(n);
            return;
        } else {
            n -= sparse(n);
        }
    }
}

int64_t QepTdmModel::quiet_event(int64_t limit) const {
    if (irq()) return NEVER;        // settled: hardware only sets flags, irq cannot fall
    int64_t best = NEVER;
    for (int k = 0; k < n_; ++k) {
        const int64_t t = timeout_step(k, cycle);     // the flag is set at its edge
        if (t != NEVER) best = std::min(best, t - cycle + 1);
    }
    return best > limit ? NEVER : best;
}

int64_t QepTdmModel::steps_in(int k, int64_t from, int64_t to) const {
    if (to <= from) return 0;
    const int64_t f = first_step(k, from);
    return f >= to ? 0 : (to - 1 - f) / p_ + 1;
}

// The closed form of a group of pin changes at cycle t on channels at rest
// (tests/test_backends.py compares it with the per-cycle path): the new
// samples reach the filter's decision from cycle t + 2 on (the synchronizers);
// the decision in the cycles d = k - 1 (mod P) accepts the change at the filt-th
// of them, da; the steps before da + 1 are timer steps (one jump); the step at
// da + 1 counts; the decision at da + P clears the accepted change, and the
// channel is at rest from da + P + 1 on. A group is taken when every channel of
// it is at rest again before the next group and before `stop`, and its step
// sets no enabled flag (with the irq low); the channels not in a group are
// jumped once, at the end.
int QepTdmModel::edge_run(const PinEvent* events, size_t* kp, size_t n, const int* pin_of,
                          int64_t limit) {
    const int64_t start = cycle;
    uint32_t fresh = 0;
    for (int j = 0; j < n_; ++j) {
        if (idle(j)) continue;
        if (!fresh_from_rest(j)) return 1;
        fresh |= 1u << j;
    }
    const bool watch = !irq();
    int64_t stop = limit;
    int64_t at[L::MAX_CHANNELS];        // each channel's state is that of cycle at[j]
    auto timer_stop = [&](int j, int64_t from) {
        const int64_t t = timeout_step(j, from);
        if (t != NEVER) stop = std::min(stop, t + 1);
    };
    for (int j = 0; j < n_; ++j) {
        at[j] = start;
        if (watch) timer_stop(j, start);
    }
    uint32_t vec[3] = {a_, b_, index_};
    qep_tdm::Channel saved[L::MAX_CHANNELS];
    // the group of channels `changed` (their pins now vec) at cycle t; the next at t_next
    auto group = [&](uint32_t changed, int64_t t, int64_t t_next) -> bool {
        const int64_t stop0 = stop;
        int64_t at0[L::MAX_CHANNELS];
        int64_t end_max = t;
        bool ok = true;
        for (uint32_t m = changed; m; m &= m - 1) {
            const int j = __builtin_ctz(m);
            qep_tdm::Channel& c = ch_[j];
            saved[j] = c;
            at0[j] = at[j];
            c.flags |= c.jump(p_, steps_in(j, at[j], t));
            const uint32_t pa = vec[0] >> j & 1, pb = vec[1] >> j & 1, pi = vec[2] >> j & 1;
            const uint32_t f = filt_of(c.dp_ctrl);
            const int64_t d1 = first_step(j, t + 3) - 1;        // the first new sample's
            const int64_t sa = d1 + int64_t(f > 1 ? f - 1 : 0) * p_ + 1;
            c.flags |= c.jump(p_, steps_in(j, t, sa));
            c.ca = pa != c.fa, c.cb = pb != c.fb, c.ci = pi != c.fi;
            c.na = pa, c.nb = pb, c.ni = pi;
            const uint32_t en = c.irq_en & ~c.flags;
            const uint32_t ev = c.step(p_, false, false, false, false, 0);
            c.flags |= ev;
            c.ca = c.cb = c.ci = 0;
            at[j] = sa + p_;                // the decision at sa + P - 1 cleared the change
            end_max = std::max(end_max, at[j]);
            if (watch) {
                if (ev & en) ok = false;
                timer_stop(j, at[j]);
            }
        }
        if (ok && end_max <= std::min(t_next, stop)) return true;
        for (uint32_t m = changed; m; m &= m - 1) {
            const int j = __builtin_ctz(m);
            ch_[j] = saved[j];
            at[j] = at0[j];
        }
        stop = stop0;
        return false;
    };
    size_t k = *kp;
    int status = 0;
    int64_t final_cycle = stop;
    if (fresh && !group(fresh, start, k < n ? events[k].cycle : NEVER)) return 1;
    while (k < n) {
        const int64_t t = events[k].cycle;
        if (t >= stop) break;
        size_t j = k;
        uint32_t nw[3] = {vec[0], vec[1], vec[2]};
        for (; j < n && events[j].cycle == t; ++j) nw[pin_of[events[j].port]] = events[j].value;
        const uint32_t changed = ((nw[0] ^ vec[0]) | (nw[1] ^ vec[1]) | (nw[2] ^ vec[2])) & all_;
        const uint32_t old[3] = {vec[0], vec[1], vec[2]};
        std::copy(nw, nw + 3, vec);
        if (changed && !group(changed, t, j < n ? events[j].cycle : NEVER)) {
            std::copy(old, old + 3, vec);
            status = 1;
            final_cycle = t;
            break;
        }
        k = j;
    }
    if (status == 0) {
        final_cycle = stop;
        if (stop < limit) status = 2;       // a time-out's flag at the last edge
    }
    if (final_cycle <= start) return status == 2 ? 2 : 1;
    for (int j = 0; j < n_; ++j)
        ch_[j].flags |= ch_[j].jump(p_, steps_in(j, at[j], final_cycle));
    a_ = vec[0], b_ = vec[1], index_ = vec[2];
    for (int i = 0; i < 3; ++i) s1_[i] = s2_[i] = vec[i];
    advance_phase(final_cycle - cycle);
    cycle = final_cycle;
    *kp = k;
    return status;
}

size_t QepTdmModel::take_pin_run(const PinEvent* events, size_t k, size_t n, const int* pin_of,
                                 int64_t limit) {
    if (!writes_.empty()) return k;
    while (true) {
        if (dp_.empty() && cycle >= clear_end()) {
            const int st = edge_run(events, &k, n, pin_of, limit);
            if (st == 2) return k;
            if (st == 0) return k;      // at the limit
        }
        const int64_t t = std::min(k < n ? events[k].cycle : limit, limit);
        if (t > cycle) {
            const int64_t b = next_event_bound(t - cycle);
            if (b != NEVER) {           // the irq may change at the last edge taken
                tick(b);
                return k;
            }
            tick(t - cycle);
        }
        if (k >= n || t >= limit) return k;
        for (; k < n && events[k].cycle == t; ++k) set_pin(pin_of[events[k].port], events[k].value);
    }
}

int64_t QepTdmModel::next_event_bound(int64_t limit) {
    if (!writes_.empty()) return limit >= 1 ? 1 : NEVER;   // the write acts at the next edge
    if (irq()) return NEVER;        // no bus write: hardware only sets flags
    int64_t best = NEVER;
    for (const DpWrite& w : dp_)    // a new configuration may move a time-out
        best = std::min(best, std::max<int64_t>(w.at - cycle, 0) + 1);
    for (int k = 0; k < n_; ++k) {
        const qep_tdm::Channel& c = ch_[k];
        const uint32_t en = c.irq_en & ~c.flags;
        if (!en) continue;
        // the time-outs as they run now (an edge only restarts a running timer)
        const int64_t t = timeout_step(k, cycle);
        if (t != NEVER) best = std::min(best, t - cycle + 1);
        if (idle(k)) continue;
        // what the pending changes may set (at most a few counted edges), or
        // restart (a stopped timer): then ask again at its next step
        auto moves = [&](int pin, uint32_t out, uint32_t cnt, uint32_t dec) {
            const uint32_t v = pin == 0 ? a_ : pin == 1 ? b_ : index_;
            return (((s1_[pin] ^ v) | (s2_[pin] ^ v)) >> k & 1) || (v >> k & 1) != out ||
                   cnt || dec;
        };
        const bool ma = moves(0, c.fa, c.fa_cnt, c.ca), mb = moves(1, c.fb, c.fb_cnt, c.cb);
        const bool mi = moves(2, c.fi, c.fi_cnt, c.ci);
        uint32_t may = 0;
        if (ma && mb) may |= PERR;
        if (mi) may |= IDX | FIDX;
        if (ma || mb) {
            may |= CAP | CAP_DIR;
            if (c.timer == CAP_MAX) may |= CAP_OVF;
            if (c.dp_wd_timeout && c.wd >= c.dp_wd_timeout) may |= WD;
            constexpr int64_t SLACK = 8;    // more than the counted edges a pipeline holds
            const int64_t p = c.pos, mx = c.dp_max, sp = int32_t(c.pos);
            if (max_en_of(c.dp_ctrl) ? (p <= SLACK || p + SLACK >= mx)
                                     : (sp >= INT32_MAX - SLACK || sp <= INT32_MIN + SLACK))
                may |= OVF | UNF;
        }
        if (mi && index_may_reset(c.dp_ctrl)) may |= OVF | UNF;
        if (may & en) best = std::min(best, first_step(k, cycle) - cycle + 1);   // its next step
    }
    return best > limit ? NEVER : best;
}

int64_t QepTdmModel::next_event(int64_t limit) {
    if (quiet()) return quiet_event(limit);
    const bool irq0 = irq();
    QepTdmModel sim(*this);
    int64_t k = 0;
    while (k < limit && !sim.quiet()) {
        sim.edge();
        k += 1;
        if (sim.irq() != irq0) return k;
    }
    if (k >= limit) return NEVER;
    const int64_t e = sim.quiet_event(limit - k);
    return e == NEVER ? NEVER : k + e;
}

}  // namespace omni
