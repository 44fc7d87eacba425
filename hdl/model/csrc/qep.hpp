// Golden model of the QEP decoder block (hdl/qep.py), exact to the cycle.
//
// The RTL is `hdl.qep.QEP`: `channels` (1..8) copies of `QEPChannel` behind
// one register bank. Every register value, flag, irq cycle and event is the
// RTL's; tests/test_qep.py and tests/cocotb/cocotb_qep.py check this model
// against the RTL cycle by cycle. The register layout (word offsets, field
// positions, widths, event bits) is read from the generated layout.hpp
// (hdl/spec/qep.py); none of it is typed here.
//
// Cycle semantics (core.hpp; the same as the RTL):
// * read() returns what a bus read whose first cycle is now returns (the state
//   after the edges so far); reads have no side effects.
// * write() is applied at the next clock edge, together with the hardware
//   update of that edge: command fields (load, cmd, snapshot, irq_force) act at
//   that edge; a new RW configuration value is used by the logic from the
//   following cycle; a RW1C clear and a hardware set of the same flag at the
//   same edge leave the flag set.
// * tick(n) advances n edges with the current pins. With the pins constant it
//   steps only until the synchronizers and filters have settled, then jumps
//   arithmetically (unit timer, capture prescaler and timer, watchdog), which
//   is identical to stepping one by one.
//
// Fast paths (docs/performance.md), all exact:
// * settledness is cached per channel (`uns_`): a settled channel stays
//   settled until one of its pins changes;
// * advance_quiet(): while the input pipelines settle after an edge only the
//   filters of the unsettled channels are stepped; the cycles in which no
//   filter output changes are owed and paid with one jump();
// * next_event_bound(): a lower bound of next_event() that never copies;
// * take_pin_run(): a run of encoder edges in O(1) each (see there).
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

namespace qep {

// Two-flop synchronizer and digital glitch filter of one input
// (hdl/qep.py QEPChannel._filter): `s1`, `s2` the synchronizer flops, `out`
// the filtered value, `cnt` the count of samples that differ from it. The RTL
// also holds the filter's next output (next_out() in qep.cpp) in a flip-flop
// `nxt`, decided a cycle ahead; it is a function of this state and ctrl.filt,
// so the model derives it instead of storing it.
struct Filter {
    uint32_t s1 = 0, s2 = 0, out = 0, cnt = 0;

    bool settled(uint32_t pin) const {
        return s1 == pin && s2 == pin && out == pin && cnt == 0;
    }
};

// The commands of a bus write that act at an edge (W fields).
struct Commands {
    bool load = false;
    uint32_t load_value = 0;
    bool snap = false, rearm = false, clr_perr = false;
};

// State of one channel (hdl/qep.py QEPChannel) under the RTL's names, and its
// next-state function.
struct Channel {
    // configuration (RW registers) and the RW1C flags
    uint32_t ctrl = 0, max = 0, ut_period = 0, wd_timeout = 0, irq_en = 0, flags = 0;
    // inputs
    Filter fa, fb, fi;
    // counter, index, unit timer, capture unit, watchdog, snapshot
    // dir_known: a counted edge since reset, so that dir is a real direction
    uint32_t pos = 0, dir = 0, dir_known = 0, idx_pos = 0, idx_seen = 0, perr_count = 0;
    uint32_t ut_cnt = 0, acc = 0, ut_pos = 0, ut_delta = 0;
    uint32_t pre = 0, timer = 0, upc = 0, cdir = 0;
    uint32_t cap_period = 0, cap_povf = 0, cap_pdchg = 0;
    uint32_t wd = 0;
    uint32_t snap_pos = 0, snap_delta = 0, snap_cap = 0;

    uint32_t status() const;
    uint32_t cap_period_reg() const;
    bool pending() const { return (flags & irq_en) != 0; }
    bool settled(uint32_t a, uint32_t b, uint32_t i) const {
        return fa.settled(a) && fb.settled(b) && fi.settled(i);
    }
    // One clock edge with pins a, b, i and the commands of a bus write at this
    // edge (nullptr: none); returns the event bits set at this edge.
    uint32_t step(uint32_t a, uint32_t b, uint32_t i, const Commands* cmd = nullptr);
    // The edge behind the filters: decoder, counters, index, timers, capture,
    // watchdog, with the filters' next outputs na, nb, ni (the filters
    // themselves as they stand before the edge, untouched); step() is the
    // filters' next outputs, this, then the filters' own edge.
    uint32_t logic(uint32_t na, uint32_t nb, uint32_t ni, const Commands* cmd);
    // n edges with settled inputs and no bus commands; the event bits set.
    uint32_t jump(int64_t n);
    // With settled inputs: edges until one of the event `bits` next fires
    // (NEVER if none of them will).
    int64_t cycles_to_event(uint32_t bits) const;
};

}  // namespace qep

class QepModel : public CoreModel {
public:
    explicit QepModel(int64_t channels);

    int channels() const { return n_; }
    qep::Channel& ch(int k) { return ch_[k]; }
    const qep::Channel& ch(int k) const { return ch_[k]; }

    // -- CoreModel --------------------------------------------------------------
    bool has_register(int word) const override;
    uint32_t read(int word) override;
    void write(int word, uint32_t data, unsigned byteenable) override;
    void tick(int64_t n) override;
    bool irq() const override;
    int64_t next_event(int64_t limit) override;
    int64_t next_event_bound(int64_t limit) override;
    void set_pin(int index, uint32_t value) override;
    uint32_t pin(int index) const override;
    bool has_pin_run() const override { return true; }
    size_t take_pin_run(const PinEvent* events, size_t k, size_t n, const int* pin_of,
                        int64_t limit) override;
    CoreModel* clone() const override { return new QepModel(*this); }

    // every state variable by name (the channels': visit_channel), for tests and dumps
    template <class F>
    void visit_state(F&& f) const {
        f("cycle", cycle), f("a", a_), f("b", b_), f("index", index_), f("uns", uns_);
        std::vector<std::tuple<int, uint32_t, unsigned>> w;
        for (const Write& x : writes_) w.emplace_back(x.word, x.data, x.byteenable);
        f("writes", w);
        qep::visit_channels(*this, n_, f);
    }
    // every state variable of channel k under the RTL's names (hdl/qep.py
    // QEPChannel), the filters' as fa_s1, fa_s2, fa_out, fa_cnt, fb_..., fi_...
    template <class F>
    void visit_channel(int k, F&& f) const {
        const qep::Channel& c = ch_[k];
        f("ctrl", c.ctrl), f("max", c.max), f("ut_period", c.ut_period);
        f("wd_timeout", c.wd_timeout), f("irq_en", c.irq_en), f("flags", c.flags);
        f("pos", c.pos), f("dir", c.dir), f("dir_known", c.dir_known), f("idx_pos", c.idx_pos);
        f("idx_seen", c.idx_seen);
        f("perr_count", c.perr_count), f("ut_cnt", c.ut_cnt), f("acc", c.acc);
        f("ut_pos", c.ut_pos), f("ut_delta", c.ut_delta), f("pre", c.pre), f("timer", c.timer);
        f("upc", c.upc), f("cdir", c.cdir), f("cap_period", c.cap_period);
        f("cap_povf", c.cap_povf), f("cap_pdchg", c.cap_pdchg), f("wd", c.wd);
        f("snap_pos", c.snap_pos), f("snap_delta", c.snap_delta), f("snap_cap", c.snap_cap);
        const qep::Filter* fs[3] = {&c.fa, &c.fb, &c.fi};
        static const char* names[3][4] = {{"fa_s1", "fa_s2", "fa_out", "fa_cnt"},
                                          {"fb_s1", "fb_s2", "fb_out", "fb_cnt"},
                                          {"fi_s1", "fi_s2", "fi_out", "fi_cnt"}};
        for (int j = 0; j < 3; ++j) {
            f(names[j][0], fs[j]->s1), f(names[j][1], fs[j]->s2);
            f(names[j][2], fs[j]->out), f(names[j][3], fs[j]->cnt);
        }
    }

    // Up to nmax edges with the pins held and no bus write queued, stopping
    // before an edge when the inputs have settled and, when `irq0` (the irq
    // now) is low, right after the edge at which the irq rises. Returns the
    // edges done; `rose` says whether the irq rose.
    int64_t advance_quiet(int64_t nmax, bool irq0, bool* rose = nullptr);

private:
    struct Checkpoint;
    struct Write {
        int word;
        uint32_t data;
        unsigned byteenable;
    };
    // register of a word offset: channel (-1: global) and register offset in
    // its group; false for a hole
    bool decode(int word, int* k, int* reg) const;
    void step_writes();
    bool settled_now();
    void pins_of(int k, uint32_t* a, uint32_t* b, uint32_t* i) const;
    bool edges_quiet(uint32_t changed, uint32_t da, uint32_t db, uint32_t di, int64_t t,
                     int64_t horizon, bool watch) const;
    void edges_take(uint32_t changed, const uint32_t vec[3], int64_t t, int64_t at[]);
    static int64_t settled_event(const QepModel& m, bool irq0, int64_t k, int64_t limit);
    static int64_t first_irq_edge(const qep::Channel& c, uint32_t pa, uint32_t pb,
                                  uint32_t pi, int64_t horizon);

    int n_;
    uint32_t all_;
    qep::Channel ch_[layout::qep::MAX_CHANNELS];
    uint32_t a_ = 0, b_ = 0, index_ = 0;
    // bit k set: channel k's inputs may not have settled (a cache of
    // Channel::settled: a settled channel stays settled until one of its pins
    // changes, so only the flagged channels are ever re-checked)
    uint32_t uns_ = 0;
    std::vector<Write> writes_;
};

}  // namespace omni
