// Golden model of the QEP decoder block: see qep.hpp.
#include "qep.hpp"

#include "bus.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>

namespace omni {

namespace L = layout::qep;
using namespace qep;

namespace {

// the filter's output after the next edge (hdl/qep.py _filter: a change is
// accepted once the synchronized input has differed for `n` samples)
inline uint32_t next_out(const qep::Filter& f, uint32_t n) {
    return (f.s2 != f.out && f.cnt + 1 >= n) ? f.s2 : f.out;
}

// the filter at the edge: count, output, synchronizer flops
inline void commit(qep::Filter& f, uint32_t pin, uint32_t nxt) {
    f.cnt = (f.s2 == f.out || nxt != f.out) ? 0 : (f.cnt + 1) & FILT_MASK;
    f.out = nxt;
    f.s2 = f.s1;
    f.s1 = pin;
}

inline int lowest(uint32_t m) { return __builtin_ctz(m); }

}  // namespace

namespace qep {

uint32_t Channel::status() const {
    uint32_t t = wd_timeout;
    uint32_t stall = (t != 0 && wd >= t) ? 1 : 0;
    return fa.out << L::CH_STATUS_A_SHIFT | fb.out << L::CH_STATUS_B_SHIFT |
           fi.out << L::CH_STATUS_INDEX_SHIFT | dir << L::CH_STATUS_DIR_SHIFT |
           idx_seen << L::CH_STATUS_IDX_SEEN_SHIFT | stall << L::CH_STATUS_STALL_SHIFT;
}

uint32_t Channel::cap_period_reg() const {
    return cap_period << L::CH_CAP_PERIOD_PERIOD_SHIFT |
           cap_povf << L::CH_CAP_PERIOD_OVF_SHIFT | cap_pdchg << L::CH_CAP_PERIOD_DCHG_SHIFT;
}

uint32_t Channel::step(uint32_t a, uint32_t b, uint32_t i, const Commands* cmd) {
    // filters: next outputs, then the logic behind them, then the filters' edge
    const uint32_t n = filt_of(ctrl);
    const uint32_t na = next_out(fa, n), nb = next_out(fb, n), ni = next_out(fi, n);
    const uint32_t ev = logic(na, nb, ni, cmd);
    commit(fa, a, na);
    commit(fb, b, nb);
    commit(fi, i, ni);
    return ev;
}

uint32_t Channel::logic(uint32_t na, uint32_t nb, uint32_t ni, const Commands* cmd) {
    const uint32_t c = ctrl;
    const uint32_t fa_o = fa.out, fb_o = fb.out, fi_o = fi.out;
    const bool ca = na != fa_o, cb = nb != fb_o;
    uint32_t ev = 0;
    // -- decode (x4/x2/x1 quadrature, or clock + direction) and the position counter
    const Decoded d = decode(c, na, nb, fa_o, fb_o, &ev);
    const uint32_t p0 = pos;
    uint32_t inc;       // +1 / -1 as a 32-bit two's complement step
    const uint32_t counted = count_position(p0, max, max_en_of(c), d, &inc, &ev);
    // -- index
    const bool falling = idx_falling_of(c);
    const bool idx_event = falling ? (fi_o && !ni) : (ni && !fi_o);
    bool idx_reset = false;
    if (idx_event) {
        const uint32_t idx_rst = idx_rst_of(c);
        ev |= IDX;
        if (!idx_seen) ev |= FIDX;
        idx_reset = idx_rst == uint32_t(L::CH_CTRL_IDX_RST_EVERY) ||
                    (idx_rst == uint32_t(L::CH_CTRL_IDX_RST_FIRST) && !idx_seen);
    }
    // -- snapshot (the values a read in this cycle returns)
    if (cmd && cmd->snap) {
        snap_pos = pos;
        snap_delta = ut_delta;             // both UT_W bits
        snap_cap = cap_period << L::CH_SNAP_CAP_PERIOD_SHIFT | timer << L::CH_SNAP_CAP_TIMER_SHIFT;
    }
    // -- unit timer
    const uint32_t p = ut_period;
    // the edge sum is UT_W bits (the RTL's acc wraps there)
    const uint32_t acc_inc = (acc + inc) & L::CH_UT_DELTA_VALUE_MASK;
    if (p == 0) {
        ut_cnt = 0;
        acc = acc_inc;
    } else if (int64_t(ut_cnt) + 1 >= int64_t(p)) {
        ev |= UT;
        ut_cnt = 0;
        ut_pos = counted;
        ut_delta = acc_inc;
        acc = 0;
    } else {
        ut_cnt += 1;
        acc = acc_inc;
    }
    // -- capture unit
    ev |= capture_step(*this, c, d);
    // -- watchdog
    const uint32_t t = wd_timeout;
    if (ca || cb) {
        wd = 0;
    } else if (t != 0 && wd < t) {
        wd += 1;
        if (wd == t) ev |= WD;
    }
    // -- phase-error counter
    uint32_t pc = (cmd && cmd->clr_perr) ? 0 : perr_count;
    if ((ev & PERR) && pc != PERR_MAX) pc += 1;
    perr_count = pc;
    // -- position, index latch
    if (idx_event) idx_pos = counted;
    if (cmd && cmd->load)
        pos = cmd->load_value;
    else if (idx_reset)
        pos = 0;
    else
        pos = counted;
    idx_seen = !(cmd && cmd->rearm) && (idx_seen || idx_event);
    return ev;
}

uint32_t Channel::jump(int64_t n) {
    uint32_t ev = 0;
    // unit timer
    const int64_t p = ut_period;
    if (p == 0) {
        ut_cnt = 0;
    } else {
        const int64_t e1 = std::max<int64_t>(p - 1 - int64_t(ut_cnt), 0) + 1;
        if (n >= e1) {
            ev |= UT;
            ut_pos = pos;
            ut_delta = n < e1 + p ? acc : 0;
            acc = 0;
            ut_cnt = uint32_t((n - e1) % p);
        } else {
            ut_cnt = uint32_t(int64_t(ut_cnt) + n);
        }
    }
    // capture prescaler and timer
    ev |= capture_run(ctrl, n, &pre, &timer);
    // watchdog
    const int64_t t = wd_timeout;
    if (t != 0 && int64_t(wd) < t) {
        if (int64_t(wd) + n >= t) ev |= WD;
        wd = uint32_t(std::min<int64_t>(int64_t(wd) + n, t));
    }
    return ev;
}

int64_t Channel::cycles_to_event(uint32_t bits) const {
    int64_t best = NEVER;
    if ((bits & UT) && ut_period)
        best = std::min<int64_t>(best, std::max<int64_t>(int64_t(ut_period) - 1 - ut_cnt, 0) + 1);
    if (bits & CAP_OVF) best = std::min(best, capture_ovf_in(ctrl, pre, timer));
    const uint32_t t = wd_timeout;
    if ((bits & WD) && t && wd < t) best = std::min<int64_t>(best, int64_t(t) - wd);
    return best;
}

}  // namespace qep

// -- the block --------------------------------------------------------------------

QepModel::QepModel(int64_t channels) : n_(int(channels)), all_(0) {
    if (channels < 1 || channels > L::MAX_CHANNELS)
        throw std::invalid_argument("QEP channels must be an integer in 1.." +
                                    std::to_string(L::MAX_CHANNELS) + ", not " +
                                    std::to_string(channels));
    all_ = (1u << n_) - 1;
    writes_.reserve(4);
}

bool QepModel::decode(int word, int* k, int* reg) const {
    return decode_word(word, n_, k, reg);
}

bool QepModel::has_register(int word) const {
    int k, r;
    return decode(word, &k, &r);
}

uint32_t QepModel::read(int word) { return read_register(ch_, n_, word); }

void QepModel::write(int word, uint32_t data, unsigned byteenable) {
    writes_.push_back({word, data, byteenable & 0xF});
}

bool QepModel::irq() const {
    for (int k = 0; k < n_; ++k)
        if (ch_[k].flags & ch_[k].irq_en) return true;
    return false;
}

void QepModel::pins_of(int k, uint32_t* a, uint32_t* b, uint32_t* i) const {
    *a = (a_ >> k) & 1;
    *b = (b_ >> k) & 1;
    *i = (index_ >> k) & 1;
}

void QepModel::set_pin(int index, uint32_t value) {
    uint32_t* p = index == L::PIN_A ? &a_ : index == L::PIN_B ? &b_ : &index_;
    uns_ |= (*p ^ value) & all_;
    *p = value;
}

uint32_t QepModel::pin(int index) const {
    return index == L::PIN_A ? a_ : index == L::PIN_B ? b_ : index_;
}

// The edge that takes the queued bus writes (or, without writes, one edge).
void QepModel::step_writes() {
    const bool any = !writes_.empty();
    qep::Commands cmds[L::MAX_CHANNELS];
    uint32_t clears[L::MAX_CHANNELS] = {}, force[L::MAX_CHANNELS] = {};
    bool snap = false;
    for (const Write& w : writes_) {
        int k, r;
        if (!decode(w.word, &k, &r)) continue;
        const uint32_t lanes = lane_mask(w.byteenable);
        if (k < 0) {
            if (r == L::SNAPSHOT && (lanes >> L::SNAPSHOT_LATCH_SHIFT & 1) &&
                (w.data >> L::SNAPSHOT_LATCH_SHIFT & 1))
                snap = true;
            continue;
        }
        const uint32_t d = w.data & lanes;
        switch (r) {
        case L::CH_LOAD:
            if (lanes) {
                cmds[k].load = true;
                cmds[k].load_value = d;
            }
            break;
        case L::CH_CMD:
            if (d >> L::CH_CMD_REARM_SHIFT & 1) cmds[k].rearm = true;
            if (d >> L::CH_CMD_CLR_PERR_SHIFT & 1) cmds[k].clr_perr = true;
            break;
        case L::CH_IRQ_FORCE: force[k] |= d & FLAG_MASK; break;
        case L::CH_FLAGS: clears[k] |= d & FLAG_MASK; break;
        default: break;
        }
    }
    uint32_t uns = uns_;
    for (int k = 0; k < n_; ++k) {
        qep::Channel& c = ch_[k];
        uint32_t pa, pb, pi;
        pins_of(k, &pa, &pb, &pi);
        if ((uns >> k & 1) && c.settled(pa, pb, pi)) uns &= ~(1u << k);
        if (!any && !(uns >> k & 1)) {
            // Settled inputs and no bus command: one cycle of the arithmetic
            // fast path is the same as a full step.
            c.flags |= c.jump(1);
            continue;
        }
        if (any) cmds[k].snap = snap;
        const uint32_t ev = c.step(pa, pb, pi, any ? &cmds[k] : nullptr);
        c.flags = (c.flags & ~clears[k]) | ev | force[k];
    }
    uns_ = uns;
    // RW registers: the logic uses the new value from the next cycle
    for (const Write& w : writes_) {
        int k, r;
        if (!decode(w.word, &k, &r) || k < 0) continue;
        const uint32_t lanes = lane_mask(w.byteenable);
        qep::Channel& c = ch_[k];
        uint32_t bits;
        if (!config_bits(r, &bits)) continue;
        uint32_t* reg = r == L::CH_CTRL ? &c.ctrl : r == L::CH_MAX ? &c.max
                      : r == L::CH_UT_PERIOD ? &c.ut_period
                      : r == L::CH_WD_TIMEOUT ? &c.wd_timeout : &c.irq_en;
        const uint32_t m = lanes & bits;
        *reg = (*reg & ~m) | (w.data & m);
    }
    writes_.clear();
    cycle += 1;
}

int64_t QepModel::advance_quiet(int64_t nmax, bool irq0, bool* rose_out) {
    if (!writes_.empty()) throw std::logic_error("advance_quiet with a bus write queued");
    uint32_t pa[L::MAX_CHANNELS], pb[L::MAX_CHANNELS], pi[L::MAX_CHANNELS];
    int64_t lag[L::MAX_CHANNELS], tev[L::MAX_CHANNELS];
    for (int k = 0; k < n_; ++k) {
        pins_of(k, &pa[k], &pb[k], &pi[k]);
        lag[k] = 0;
    }
    const bool watch = !irq0;
    if (watch)
        for (int k = 0; k < n_; ++k)
            tev[k] = ch_[k].cycles_to_event(ch_[k].irq_en & ~ch_[k].flags);
    uint32_t uns = uns_;
    int64_t done = 0;
    bool rose = false;
    while (done < nmax) {
        for (int k = 0; k < n_; ++k)
            if ((uns >> k & 1) && ch_[k].settled(pa[k], pb[k], pi[k])) uns &= ~(1u << k);
        if (!uns) break;
        for (int k = 0; k < n_; ++k) {
            if (!(uns >> k & 1)) {
                lag[k] += 1;
                continue;
            }
            qep::Channel& c = ch_[k];
            const uint32_t n = filt_of(c.ctrl);
            qep::Filter &qa = c.fa, &qb = c.fb, &qi = c.fi;
            if ((qa.s2 != qa.out && qa.cnt + 1 >= n) || (qb.s2 != qb.out && qb.cnt + 1 >= n) ||
                (qi.s2 != qi.out && qi.cnt + 1 >= n)) {
                // a filter output changes: the full edge, after the owed jumps
                if (lag[k]) {
                    c.flags |= c.jump(lag[k]);
                    lag[k] = 0;
                }
                c.flags |= c.step(pa[k], pb[k], pi[k]);
                if (watch) tev[k] = c.cycles_to_event(c.irq_en & ~c.flags);
            } else {
                // the filters' edge with their outputs unchanged
                commit(qa, pa[k], qa.out);
                commit(qb, pb[k], qb.out);
                commit(qi, pi[k], qi.out);
                lag[k] += 1;
            }
        }
        done += 1;
        if (watch) {
            for (int k = 0; k < n_; ++k) {
                qep::Channel& c = ch_[k];
                if (lag[k] && lag[k] >= tev[k]) {
                    c.flags |= c.jump(lag[k]);
                    lag[k] = 0;
                    tev[k] = c.cycles_to_event(c.irq_en & ~c.flags);
                }
                if (c.flags & c.irq_en) rose = true;
            }
            if (rose) break;
        }
    }
    for (int k = 0; k < n_; ++k)
        if (lag[k]) ch_[k].flags |= ch_[k].jump(lag[k]);
    uns_ = uns;
    cycle += done;
    if (rose_out) *rose_out = rose;
    return done;
}

bool QepModel::settled_now() {
    if (!writes_.empty()) return false;
    uint32_t uns = uns_;
    if (uns) {
        for (int k = 0; k < n_; ++k) {
            uint32_t pa, pb, pi;
            pins_of(k, &pa, &pb, &pi);
            if ((uns >> k & 1) && ch_[k].settled(pa, pb, pi)) uns &= ~(1u << k);
        }
        uns_ = uns;
    }
    return !uns;
}

void QepModel::tick(int64_t n) {
    check_tick(n);
    if (n > 0 && !writes_.empty()) {
        step_writes();      // the edge that takes the queued writes
        n -= 1;
    }
    if (n > 0 && uns_) n -= advance_quiet(n, true);
    if (n > 0) {
        for (int k = 0; k < n_; ++k) ch_[k].flags |= ch_[k].jump(n);
        cycle += n;
    }
}

int64_t QepModel::next_event(int64_t limit) {
    const bool irq0 = irq();
    if (settled_now()) return settled_event(*this, irq0, 0, limit);
    // the inputs move: step a copy until they have settled
    QepModel sim(*this);
    int64_t k = 0;
    while (k < limit && !sim.settled_now()) {
        sim.step_writes();
        k += 1;
        if (sim.irq() != irq0) return k;
    }
    return settled_event(sim, irq0, k, limit);
}

// next_event of model `m`, settled `k` edges from now
int64_t QepModel::settled_event(const QepModel& m, bool irq0, int64_t k, int64_t limit) {
    if (irq0 || k >= limit) return NEVER;  // settled: hardware only sets flags, irq cannot fall
    int64_t best = NEVER;
    for (int j = 0; j < m.n_; ++j) {
        const qep::Channel& c = m.ch_[j];
        best = std::min(best, c.cycles_to_event(c.irq_en & ~c.flags));
    }
    if (best == NEVER || k + best > limit) return NEVER;
    return k + best;
}

int64_t QepModel::next_event_bound(int64_t limit) {
    if (!writes_.empty()) return limit >= 1 ? 1 : NEVER;  // the write acts at the next edge
    if (irq()) return NEVER;
    int64_t best = NEVER;
    for (int k = 0; k < n_; ++k)
        best = std::min(best, ch_[k].cycles_to_event(ch_[k].irq_en & ~ch_[k].flags));
    if (!settled_now()) {
        const uint32_t uns = uns_;
        for (int k = 0; k < n_; ++k) {
            if (!(uns >> k & 1)) continue;
            uint32_t pa, pb, pi;
            pins_of(k, &pa, &pb, &pi);
            const int64_t d =
                first_irq_edge(ch_[k], pa, pb, pi, best != NEVER ? best : limit);
            best = std::min(best, d);
        }
    }
    if (best == NEVER || best > limit) return NEVER;
    return best;
}

// First edge (1 = the next) within `horizon` at which channel c's filter
// outputs change such that an enabled, clear flag could be set, now or by a
// timer the edge restarts (conservative), simulating its filters alone; NEVER
// if none. next_event_bound takes the earlier of it and the timers' events.
int64_t QepModel::first_irq_edge(const qep::Channel& c, uint32_t pa, uint32_t pb, uint32_t pi,
                                 int64_t horizon) {
    const uint32_t en = c.irq_en & ~c.flags;
    const uint32_t n = filt_of(c.ctrl);
    const bool wrap = max_en_of(c.ctrl);
    const int64_t pos = c.pos, mx = c.max;
    // What an A/B edge may restart (cycles_to_event said NEVER for it): the
    // saturated capture timer (by a unit position event) and the expired
    // watchdog; and, with wrap, an index edge may move the position to 0,
    // after which any counting edge may wrap.
    const bool cap_saturated = c.timer == CAP_MAX;
    const bool wd_expired = c.wd_timeout != 0 && c.wd >= c.wd_timeout;
    const bool may_reset = wrap && index_may_reset(c.ctrl);
    bool reset = false;
    qep::Filter f[3] = {c.fa, c.fb, c.fi};
    const uint32_t pin[3] = {pa, pb, pi};
    int64_t edges = 0;
    for (int64_t d = 0; d < horizon;) {
        if (f[0].settled(pin[0]) && f[1].settled(pin[1]) && f[2].settled(pin[2])) return NEVER;
        d += 1;
        uint32_t changed = 0;
        for (int j = 0; j < 3; ++j) {
            const uint32_t nxt = next_out(f[j], n);
            if (nxt != f[j].out) changed |= 1u << j;
            commit(f[j], pin[j], nxt);
        }
        if (!changed) continue;
        uint32_t may = 0;
        if ((changed & 3) == 3) may |= PERR;
        if (changed & 4) may |= IDX | FIDX;
        if (changed & 3) {
            edges += 1;
            may |= CAP | CAP_DIR;
            if (cap_saturated) may |= CAP_OVF;
            if (wd_expired) may |= WD;
            // the position moves by at most one per edge
            if (wrap) {
                if (reset || pos <= edges || pos + edges >= mx) may |= OVF | UNF;
            } else if (std::abs(pos - int64_t(POS_MIN)) <= edges + 1) {
                may |= OVF | UNF;
            }
        }
        if ((changed & 4) && may_reset) reset = true;
        if (may & en) return d;
    }
    return NEVER;
}

// -- the edge fast path -----------------------------------------------------------------
//
// A pin change on a settled channel reaches the filter outputs after
// D = 2 + max(filt, 1) edges (two synchronizer flops, then the filter count),
// and the channel is settled again after that edge. The D - 1 edges before it
// change no filter output, so they are one jump(); the counting edge is one
// full step(). This is taken only when no other pin event of the same
// channel comes within those D cycles (see "Clusters" below for the other
// channels' events), the counting edge lands by `stop`, and that edge cannot
// set an enabled flag (phase error, index, capture, wrap) nor restart a timer
// whose enabled flag it would set later (a saturated capture timer, an
// expired watchdog); otherwise it stops before the event, for the per-cycle
// path. It only starts with no bus write queued and
// every channel either settled or with its pins changed at the current cycle
// from a settled state. While the irq is low it never goes past the first
// cycle at which a timer could raise an enabled flag (cycles_to_event, which
// the edges taken can only postpone: they restart a running watchdog or
// capture timer, never a stopped one); a high irq stays high without bus
// writes.
//
// (The Python model before this one also refused an edge when another
// channel's pin event came within its D cycles; clusters take those.
// hdl/model/qep.py before the native model missed the restart of a stopped
// timer, here and in first_irq_edge, and the reset of the position by an
// index edge in first_irq_edge: its irq then rose late; see
// tests/test_backends.py::test_model_irq_after_timer_restart.)

bool QepModel::edges_quiet(uint32_t changed, uint32_t da, uint32_t db, uint32_t di, int64_t t,
                           int64_t horizon, bool watch) const {
    for (uint32_t m = changed; m; m &= m - 1) {
        const int kk = lowest(m);
        const qep::Channel& c = ch_[kk];
        if (t + 2 + filt_len(c.ctrl) > horizon) return false;
        const uint32_t en = watch ? c.irq_en & ~c.flags : 0;
        if (!en) continue;
        const uint32_t ca = da >> kk & 1, cb = db >> kk & 1;
        uint32_t may = 0;
        if (ca && cb) may |= PERR;
        if (di >> kk & 1) may |= IDX | FIDX;
        if (ca || cb) {
            may |= CAP | CAP_DIR;
            // the edge restarts a saturated capture timer or an expired
            // watchdog: their next flag is then not bounded by `stop`
            if (c.timer == CAP_MAX) may |= CAP_OVF;
            if (c.wd_timeout != 0 && c.wd >= c.wd_timeout) may |= WD;
            if (max_en_of(c.ctrl)) {
                if (c.pos == 0 || c.pos >= c.max) may |= OVF | UNF;
            } else if (c.pos == POS_MAX || c.pos == POS_MIN) {
                may |= OVF | UNF;
            }
        }
        if (may & en) return false;
    }
    return true;
}

void QepModel::edges_take(uint32_t changed, const uint32_t vec[3], int64_t t, int64_t at[]) {
    for (uint32_t m = changed; m; m &= m - 1) {
        const int kk = lowest(m);
        qep::Channel& c = ch_[kk];
        const uint32_t pa = vec[0] >> kk & 1, pb = vec[1] >> kk & 1, pi = vec[2] >> kk & 1;
        const int64_t n1 = filt_len(c.ctrl);
        // the edges from at[kk] up to the counting edge change no filter output
        // (jump() does not read the filters): one jump. At the counting edge
        // the filters that see a change put out the new pin (their count has
        // reached the filter length; step() would find next_out() = pin), the
        // others hold it: the logic sees the pins, and every filter is
        // settled on them after the edge (what commit() would leave).
        c.flags |= c.jump(t - at[kk] + n1 + 1);
        c.flags |= c.logic(pa, pb, pi, nullptr);
        c.fa = qep::Filter{pa, pa, pa, 0};
        c.fb = qep::Filter{pb, pb, pb, 0};
        c.fi = qep::Filter{pi, pi, pi, 0};
        at[kk] = t + n1 + 2;
    }
}

// Clusters. Channels are independent of each other (no bus write is queued,
// so no snapshot; the irq is the OR of the channels' flags, and no edge taken
// sets an enabled flag), so each channel's edges can be taken in closed form
// on their own, the other channels' pin events in between or not. A channel
// can take an edge only when settled, i.e. at least D cycles after its
// previous change. A group of pin events (those of one cycle) that comes
// while every channel is settled and is followed by no other within its D
// cycles is taken on its own (the rule above). Otherwise it starts a
// cluster: the groups that follow while some channel is still settling.
// They are taken channel by channel; if one of them cannot be (a change on a
// channel still settling, an edge that could set an enabled flag, an edge
// landing after `stop`), the whole cluster is undone and the run stops at its
// first group, where every channel is settled: the per-cycle path takes it
// from there. So the per-cycle path only ever sees what it saw before: a
// cluster is taken whole or not at all.
struct QepModel::Checkpoint {
    int64_t t;
    size_t k;
    uint32_t vec[3];
    uint32_t uns;
    int64_t at[L::MAX_CHANNELS];
    qep::Channel ch[L::MAX_CHANNELS];
};

// Flattened: the group, edges_quiet, edges_take, logic (with no bus command) and
// jump are inlined into the loop over the groups, ~65 instructions a pin event
// fewer (callgrind, the rose) than the calls; the same operations, so the same state.
[[gnu::flatten]]
size_t QepModel::take_pin_run(const PinEvent* events, size_t k, size_t nev, const int* pin_of,
                              int64_t limit) {
    const int64_t start = cycle;
    if (!writes_.empty()) return k;
    // channels whose pins changed at this cycle, not stepped yet
    uint32_t fresh = 0, da = 0, db = 0, di = 0;
    for (uint32_t uns = uns_; uns; uns &= uns - 1) {
        const int kk = lowest(uns);
        const qep::Channel& c = ch_[kk];
        uint32_t pa, pb, pi;
        pins_of(kk, &pa, &pb, &pi);
        if (c.settled(pa, pb, pi)) {
            uns_ &= ~(1u << kk);
            continue;
        }
        for (const qep::Filter* f : {&c.fa, &c.fb, &c.fi})
            if (f->cnt || f->s1 != f->out || f->s2 != f->out) return k;  // mid-pipeline
        fresh |= 1u << kk;
        da |= (c.fa.out ^ pa) << kk;
        db |= (c.fb.out ^ pb) << kk;
        di |= (c.fi.out ^ pi) << kk;
    }
    int64_t stop = limit;
    // a high irq stays high without bus writes: then nothing needs watching
    const bool watch = !irq();
    if (watch) {
        for (int j = 0; j < n_; ++j) {
            const int64_t d = ch_[j].cycles_to_event(ch_[j].irq_en & ~ch_[j].flags);
            if (d != NEVER && start + d < stop) stop = start + d;
        }
    }
    uint32_t vec[3] = {a_, b_, index_};
    int64_t at[L::MAX_CHANNELS];
    for (int j = 0; j < n_; ++j) at[j] = start;
    int64_t busy = start;           // every channel is settled from `busy` on
    bool in_cluster = false;
    // uninitialised: written only when a cluster starts (a Checkpoint's own
    // constructor would zero its channels, ~1 KB, on every call)
    union Store {
        Store() {}
        Checkpoint cp;
    } store;
    Checkpoint& cp = store.cp;
    // The changes `changed` (xa, xb, xi) to the pins `nw` at cycle t, the next
    // group at t_next: taken (true) or not (false: stop at the cluster start).
    auto group = [&](uint32_t changed, uint32_t xa, uint32_t xb, uint32_t xi, int64_t t,
                     const uint32_t nw[3], int64_t t_next, size_t k_here) -> bool {
        if (t >= busy) {
            in_cluster = false;
            if (!edges_quiet(changed, xa, xb, xi, t, std::min(stop, t_next), watch)) {
                // not alone before the next group: a cluster starts here, or a refusal
                if (!edges_quiet(changed, xa, xb, xi, t, stop, watch)) return false;
                cp.t = t;
                cp.k = k_here;
                std::copy(vec, vec + 3, cp.vec);
                cp.uns = uns_;
                std::copy(at, at + n_, cp.at);
                std::copy(ch_, ch_ + n_, cp.ch);
                in_cluster = true;
            }
        } else {
            for (uint32_t m = changed; m; m &= m - 1)
                if (at[lowest(m)] > t) return false;    // that channel is still settling
            if (!edges_quiet(changed, xa, xb, xi, t, stop, watch)) return false;
        }
        std::copy(nw, nw + 3, vec);
        edges_take(changed, nw, t, at);
        for (uint32_t m = changed; m; m &= m - 1) busy = std::max(busy, at[lowest(m)]);
        return true;
    };
    // stop at the start of the cluster (or at this group)
    auto refuse = [&](int64_t t, size_t k_here) {
        if (in_cluster) {
            stop = cp.t;
            k = cp.k;
            std::copy(cp.vec, cp.vec + 3, vec);
            uns_ = cp.uns;
            std::copy(cp.at, cp.at + n_, at);
            std::copy(cp.ch, cp.ch + n_, ch_);
        } else {
            stop = t;
            k = k_here;
        }
    };
    if (fresh) {
        const uint32_t nw[3] = {vec[0], vec[1], vec[2]};
        const int64_t t_next = k < nev ? events[k].cycle : NEVER;
        if (!group(fresh, da, db, di, start, nw, t_next, k)) return k;
        uns_ = 0;
    }
    while (k < nev) {
        const int64_t t = events[k].cycle;
        if (t >= stop) break;
        // the group's new vectors, selected without a store to an indexed slot
        // that the loads after the loop would wait on
        size_t j = k;
        uint32_t n0 = vec[0], n1 = vec[1], n2 = vec[2];
        do {
            const int pin = pin_of[events[j].port];
            const uint32_t v = events[j].value;
            n0 = pin == L::PIN_A ? v : n0;
            n1 = pin == L::PIN_B ? v : n1;
            n2 = pin == L::PIN_INDEX ? v : n2;
            ++j;
        } while (j < nev && events[j].cycle == t);
        const uint32_t nw[3] = {n0, n1, n2};
        const uint32_t xa = nw[0] ^ vec[0], xb = nw[1] ^ vec[1], xi = nw[2] ^ vec[2];
        const uint32_t changed = (xa | xb | xi) & all_;
        const int64_t t_next = j < nev ? events[j].cycle : NEVER;
        if (!group(changed, xa, xb, xi, t, nw, t_next, k)) {
            refuse(t, k);
            break;
        }
        k = j;
    }
    if (stop <= start) return k;    // the fresh group's cluster was undone: nothing taken
    for (int j = 0; j < n_; ++j)
        if (stop > at[j]) ch_[j].flags |= ch_[j].jump(stop - at[j]);
    a_ = vec[0];
    b_ = vec[1];
    index_ = vec[2];
    cycle = stop;
    return k;
}

}  // namespace omni
