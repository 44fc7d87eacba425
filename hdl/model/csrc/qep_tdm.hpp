// Golden model of the time-multiplexed QEP block (hdl/qep_tdm.py), exact to
// the cycle.
//
// The register map, the layout and the decoder are the other QEP model's
// (qep_logic.hpp); the time base is the RTL's (hdl/qep_tdm.py's docs):
// P = max(N, 2) phases, channel k stepped in the cycles c with c % P == k,
// its filters deciding in the cycle before, on the sample of the pins two
// cycles earlier (the synchronizers); the unit timer and the watchdog count P
// clocks a step, the capture prescaler one. tests/test_qep_tdm.py checks the
// model against the RTL cycle by cycle.
//
// Cycle semantics (core.hpp), with the bus waits of this block:
// * wait(write, word): the cycles of waitrequest before a transfer whose
//   first cycle is now samples: the reset's clear (4N + 2 cycles), a read of a
//   channel's word until its channel is next (0 .. P - 1), a snapshot
//   register's also while the channel's snapshot is pending, a load until the
//   channel's step cycle. The caller brings the model to the sampling cycle,
//   then calls read() or write() there (a load elsewhere is a logic_error).
// * read(): the state after the edges so far.
// * write(): flags (W1C), irq_en, irq_force act at the next edge; the
//   configuration is read back from the next cycle, and steps and filter
//   decisions use it from the second cycle on; cmd and snapshot act at the
//   channel's first step two or more cycles on; load at this cycle's step
//   (the whole word: a write with fewer byte lanes loads nothing).
// * tick(n): edge by edge while something moves (the pins' pipeline, a
//   pending write or command, the reset's clear), then arithmetically on the
//   step grid (unit timer, capture prescaler and timer, watchdog), identical
//   to stepping one by one.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <tuple>
#include <vector>

#include "core.hpp"
#include "layout.hpp"
#include "qep_logic.hpp"

namespace omni {

namespace qep_tdm {

// One channel under the RTL's names (hdl/qep_tdm.py LIVE, the memories, the
// flag flip-flops).
struct Channel {
    // configuration: the bus's copy (reads) and the datapath's (steps, filters)
    uint32_t ctrl = 0, max = 0, ut_period = 0, wd_timeout = 0;
    uint32_t dp_ctrl = 0, dp_max = 0, dp_ut_period = 0, dp_wd_timeout = 0;
    uint32_t irq_en = 0, flags = 0;
    // filters: output and count; the decision for the coming step
    uint32_t fa = 0, fa_cnt = 0, fb = 0, fb_cnt = 0, fi = 0, fi_cnt = 0;
    uint32_t ca = 0, cb = 0, ci = 0, na = 0, nb = 0, ni = 0;
    // counter, index, unit timer, capture unit, watchdog, phase errors
    uint32_t pos = 0, dir = 0, dir_known = 0, idx_seen = 0;
    uint32_t upc = 0, pre = 0, timer = 0, cdir = 0;
    uint32_t acc = 0, ut_cnt = 0, ut_delta = 0;
    uint32_t cap_period = 0, cap_povf = 0, cap_pdchg = 0;
    uint32_t wd = 0, stall = 0, perr_count = 0;
    // latched registers (0 until first latched)
    uint32_t idx_pos = 0, ut_pos = 0, snap_pos = 0, snap_delta = 0, snap_cap = 0;
    // commands pending for the channel's step, and those written in the last cycle
    uint32_t rearm_p = 0, clrp_p = 0, snap_p = 0;
    uint32_t rearm_n = 0, clrp_n = 0, snap_n = 0;

    uint32_t status() const;
    uint32_t cap_period_reg() const;
    bool pending() const { return (flags & irq_en) != 0; }
    // nothing pending and the filters at rest on pins a, b, i (with the
    // synchronizers on them too, every step is a timer step)
    bool settled(uint32_t a, uint32_t b, uint32_t i) const;
    // one step with the commands taken; the event bits
    uint32_t step(int P, bool rearm, bool clr_perr, bool snap, bool load, uint32_t load_value);
    // the filters' decision on samples a, b, i
    void decide(uint32_t a, uint32_t b, uint32_t i);
    // m settled steps (no edge, no command); the event bits
    uint32_t jump(int P, int64_t m);
    // with settled inputs: steps until one of the event `bits` fires (1: the
    // next step), NEVER if none will
    int64_t steps_to_event(int P, uint32_t bits) const;
};

}  // namespace qep_tdm

class QepTdmModel : public CoreModel {
public:
    explicit QepTdmModel(int64_t channels);

    int channels() const { return n_; }
    int phases() const { return p_; }
    // the first cycle after the reset's clear
    int64_t clear_end() const { return 4 * int64_t(n_) + 2; }
    const qep_tdm::Channel& ch(int k) const { return ch_[k]; }

    // -- CoreModel --------------------------------------------------------------
    bool has_register(int word) const override;
    int64_t wait(bool write, int word) const override;
    // the reset's clear, then a snapshot's step and the channel's turn
    int64_t max_wait() const override { return clear_end() + 2 * int64_t(p_); }
    uint32_t read(int word) override;
    void write(int word, uint32_t data, unsigned byteenable) override;
    void tick(int64_t n) override;
    bool irq() const override;
    int64_t next_event(int64_t limit) override;
    int64_t next_event_bound(int64_t limit) override;
    void set_pin(int index, uint32_t value) override;
    uint32_t pin(int index) const override;
    // A run of pin events: each applied at its cycle, the edges between them
    // ticked, as long as next_event_bound proves the irq unchanged (the SoPC's
    // event loop would do the same, one event an iteration)
    bool has_pin_run() const override { return true; }
    size_t take_pin_run(const PinEvent* events, size_t k, size_t n, const int* pin_of,
                        int64_t limit) override;
    CoreModel* clone() const override { return new QepTdmModel(*this); }

    template <class F>
    void visit_state(F&& f) const {
        f("cycle", cycle), f("a", a_), f("b", b_), f("index", index_);
        f("a_s1", s1_[0]), f("a_s2", s2_[0]), f("b_s1", s1_[1]), f("b_s2", s2_[1]);
        f("index_s1", s1_[2]), f("index_s2", s2_[2]);
        std::vector<std::tuple<int, uint32_t, unsigned>> w;
        for (const Write& x : writes_) w.emplace_back(x.word, x.data, x.byteenable);
        f("writes", w);
        std::vector<std::tuple<int64_t, int, int, uint32_t>> d;
        for (const DpWrite& x : dp_) d.emplace_back(x.at, x.k, x.reg, x.value);
        f("dp_writes", d);
        qep::visit_channels(*this, n_, f);
    }
    template <class F>
    void visit_channel(int k, F&& f) const {
        const qep_tdm::Channel& c = ch_[k];
        f("ctrl", c.ctrl), f("max", c.max), f("ut_period", c.ut_period);
        f("wd_timeout", c.wd_timeout), f("dp_ctrl", c.dp_ctrl), f("dp_max", c.dp_max);
        f("dp_ut_period", c.dp_ut_period), f("dp_wd_timeout", c.dp_wd_timeout);
        f("irq_en", c.irq_en), f("flags", c.flags);
        f("fa", c.fa), f("fa_cnt", c.fa_cnt), f("fb", c.fb), f("fb_cnt", c.fb_cnt);
        f("fi", c.fi), f("fi_cnt", c.fi_cnt), f("ca", c.ca), f("cb", c.cb), f("ci", c.ci);
        f("na", c.na), f("nb", c.nb), f("ni", c.ni);
        f("pos", c.pos), f("dir", c.dir), f("dir_known", c.dir_known);
        f("idx_seen", c.idx_seen), f("upc", c.upc), f("pre", c.pre), f("timer", c.timer);
        f("cdir", c.cdir), f("acc", c.acc), f("ut_cnt", c.ut_cnt), f("ut_delta", c.ut_delta);
        f("cap_period", c.cap_period), f("cap_povf", c.cap_povf);
        f("cap_pdchg", c.cap_pdchg), f("wd", c.wd), f("stall", c.stall), f("perr_count", c.perr_count);
        f("idx_pos", c.idx_pos), f("ut_pos", c.ut_pos), f("snap_pos", c.snap_pos);
        f("snap_delta", c.snap_delta), f("snap_cap", c.snap_cap);
        f("rearm_p", c.rearm_p), f("clrp_p", c.clrp_p), f("snap_p", c.snap_p);
    }

private:
    struct Write {
        int word;
        uint32_t data;
        unsigned byteenable;
    };
    // a configuration value for the datapath's copy from cycle `at` on
    struct DpWrite {
        int64_t at;
        int k, reg;
        uint32_t value;
    };
    void edge();                    // one clock edge
    bool quiet() const;             // every edge from now is a timer step (jump)
    // channel k's synchronizers and filters at rest on the values a, b, i, no
    // command pending
    bool at_rest_on(int k, uint32_t a, uint32_t b, uint32_t i) const;
    // at rest on its pins: its steps are timer steps
    bool idle(int k) const { return at_rest_on(k, a_ >> k & 1, b_ >> k & 1, index_ >> k & 1); }
    // the phase after q
    int next_phase(int q) const { return q + 1 == p_ ? 0 : q + 1; }
    // whether the cycles of phase q decide the filters of channel next_phase(q)
    // (one channel: the phase that steps none)
    bool decides(int q) const {
        const int j = next_phase(q);
        return j < n_ && (n_ > 1 || q >= n_);
    }
    // the step of channel k with the commands pending for it (taken)
    uint32_t step_head(int k, bool load, uint32_t load_value);
    void shift_synchronizers();
    // the cycle of the step at which channel k's next enabled time-out flag is
    // set, its timers running from `from` on undisturbed; NEVER if none
    int64_t timeout_step(int k, int64_t from) const;
    // edges while some channel is not idle (no bus write, configuration or
    // command of the last cycle pending), up to nmax; the idle channels' steps
    // paid as one jump each. Returns the edges done.
    int64_t sparse(int64_t nmax);
    // channel k's pins changed in this cycle, its inputs at rest on the old ones
    bool fresh_from_rest(int k) const {
        const qep_tdm::Channel& c = ch_[k];
        return at_rest_on(k, c.fa, c.fb, c.fi);
    }
    // steps of channel k in the cycles [from, to)
    int64_t steps_in(int k, int64_t from, int64_t to) const;
    // take_pin_run's closed form: the groups of pin events that settle before the
    // next group, each a jump and one step; 0: reached the limit, 1: stopped
    // before a group it does not take (cycle = the group's), 2: stopped where the
    // irq may change (at the last edge)
    int edge_run(const PinEvent* events, size_t* k, size_t n, const int* pin_of,
                 int64_t limit);
    void jump(int64_t n);
    int64_t first_step(int k, int64_t from) const;  // the first step cycle of k >= from
    void advance_phase(int64_t n) { ph_ = int((ph_ + n % p_) % p_); }
    int64_t quiet_event(int64_t limit) const;

    int n_, p_;
    int ph_ = 0;                    // cycle % p_, kept as the cycle moves
    uint32_t all_;
    qep_tdm::Channel ch_[layout::qep::MAX_CHANNELS];
    uint32_t a_ = 0, b_ = 0, index_ = 0;
    uint32_t s1_[3] = {0, 0, 0}, s2_[3] = {0, 0, 0};
    std::vector<Write> writes_;
    std::vector<DpWrite> dp_;
};

}  // namespace omni
