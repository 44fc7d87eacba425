// Native golden model of the interval timer (hdl/timer.py, Intel Interval
// Timer semantics): exact to the cycle for every register and the irq.
//
// The RTL, edge by edge (hdl/timer.py elaborate):
// * counter: while running (or on force_reload) it loads the period when it
//   is zero (or on force_reload), else decrements;
// * force_reload <= a write to periodl/periodh (one edge later the whole
//   period is loaded and the counter stopped, unless START comes with it);
// * running <= 1 on START, else 0 on STOP, force_reload, or zero without CONT;
// * delayed_zero <= zero; TO <= 0 on a status write, else 1 when the counter
//   *became* zero (zero & !delayed_zero); irq = TO & ITO;
// * a write to snapl/snaph copies the counter into the snapshot.
//
// tick(n) jumps over count-downs, over whole periods once TO is set in
// continuous mode, and over a stopped counter, so it is O(1) in n.
#pragma once

#include <algorithm>
#include <cstdint>

#include "bus.hpp"
#include "core.hpp"
#include "layout.hpp"

namespace omni {

namespace lay_timer = layout::interval_timer;

class IntervalTimer : public CoreModel {
    static constexpr FieldPos ITO{lay_timer::CONTROL_ITO_SHIFT, lay_timer::CONTROL_ITO_WIDTH};
    static constexpr FieldPos CONT{lay_timer::CONTROL_CONT_SHIFT, lay_timer::CONTROL_CONT_WIDTH};
    static constexpr FieldPos START{lay_timer::CONTROL_START_SHIFT,
                                    lay_timer::CONTROL_START_WIDTH};
    static constexpr FieldPos STOP{lay_timer::CONTROL_STOP_SHIFT, lay_timer::CONTROL_STOP_WIDTH};
    static constexpr FieldPos PERIODL{lay_timer::PERIODL_VALUE_SHIFT,
                                      lay_timer::PERIODL_VALUE_WIDTH};
    static constexpr FieldPos PERIODH{lay_timer::PERIODH_VALUE_SHIFT,
                                      lay_timer::PERIODH_VALUE_WIDTH};

public:
    // register and RTL state, named as in hdl/timer.py
    uint32_t periodl = 0, periodh = 0;
    uint32_t counter = 0;
    uint32_t snapshot = 0;
    bool force_reload = false, running = false, delayed_zero = false;
    bool to = false, ito = false, cont = false;
    BusWrite pending_write;

    // `period`: reset value of the period registers and the counter (cycles - 1)
    explicit IntervalTimer(int64_t period = 49'999) {
        if (period < 0 || period > int64_t(UINT32_MAX))
            throw std::invalid_argument(
                "IntervalTimer period must be an integer in 0..2**32-1, not " +
                std::to_string(period));
        periodl = uint32_t(period) & lay_timer::PERIODL_VALUE_MASK;
        periodh = uint32_t(period) >> lay_timer::PERIODL_VALUE_WIDTH;
        counter = uint32_t(period);
    }

    uint32_t load() const { return periodh << lay_timer::PERIODL_VALUE_WIDTH | periodl; }

    bool has_register(int word) const override {
        return word == lay_timer::STATUS || word == lay_timer::CONTROL ||
               word == lay_timer::PERIODL || word == lay_timer::PERIODH ||
               word == lay_timer::SNAPL || word == lay_timer::SNAPH;
    }

    uint32_t read(int word) override {
        check_window(word, lay_timer::N_WORDS, "timer");
        switch (word) {
            case lay_timer::STATUS:
                return uint32_t(to) << lay_timer::STATUS_TO_SHIFT |
                       uint32_t(running) << lay_timer::STATUS_RUN_SHIFT;
            case lay_timer::CONTROL:
                return uint32_t(ito) << lay_timer::CONTROL_ITO_SHIFT |
                       uint32_t(cont) << lay_timer::CONTROL_CONT_SHIFT;
            case lay_timer::PERIODL: return periodl;
            case lay_timer::PERIODH: return periodh;
            case lay_timer::SNAPL: return snapshot & lay_timer::SNAPL_VALUE_MASK;
            case lay_timer::SNAPH:
                return snapshot >> lay_timer::SNAPL_VALUE_WIDTH & lay_timer::SNAPH_VALUE_MASK;
            default: return 0;  // a hole
        }
    }

    void write(int word, uint32_t data, unsigned byteenable) override {
        check_window(word, lay_timer::N_WORDS, "timer");
        pending_write = {true, word, data, byteenable & 0xFu};
    }

    bool irq() const override { return to && ito; }

    void tick(int64_t n) override {
        check_tick(n);
        while (n > 0) {
            if (quiet()) {
                if (counting_down()) {
                    int64_t k = std::min<int64_t>(n, counter);
                    counter -= uint32_t(k);
                    cycle += k;
                    n -= k;
                    continue;
                }
                if (periodic()) {
                    // every load + 1 edges the state repeats: skip whole periods
                    int64_t p = int64_t(load()) + 1, skip = n / p * p;
                    if (skip > 0) {
                        cycle += skip;
                        n -= skip;
                        // delayed_zero is the previous cycle's zero, which on the
                        // cycle is set exactly when the counter holds the period
                        delayed_zero = counter == load();
                        continue;
                    }
                }
                if (at_rest()) {
                    cycle += n;
                    return;
                }
            }
            step();
            --n;
        }
    }

    // Without a bus write TO can only rise and ITO cannot change, so the irq
    // only ever rises by itself, at the next timeout with ITO set.
    int64_t next_event(int64_t limit) override {
        const bool initial = irq();
        IntervalTimer p(*this);
        int64_t done = 0;
        while (done < limit) {
            if (p.quiet()) {
                if (p.irq() || !p.ito) return NEVER;
                if (p.counting_down()) {
                    int64_t k = std::min<int64_t>(limit - done, p.counter);
                    p.counter -= uint32_t(k);
                    done += k;
                    continue;
                }
                if (p.at_rest()) return NEVER;
            }
            p.step();
            ++done;
            if (p.irq() != initial) return done;
        }
        return NEVER;
    }

    CoreModel* clone() const override { return new IntervalTimer(*this); }

    // every state variable by name (hdl/timer.py's), e.g. for tests and dumps
    template <class F>
    void visit_state(F&& f) const {
        f("cycle", cycle), f("periodl", periodl), f("periodh", periodh), f("counter", counter);
        f("snapshot", snapshot), f("force_reload", force_reload), f("running", running);
        f("delayed_zero", delayed_zero), f("to", to), f("ito", ito), f("cont", cont);
    }

    // One clock edge (hdl/timer.py elaborate).
    void step() {
        const BusWrite w = pending_write;
        pending_write.valid = false;
        const bool zero = counter == 0;
        bool start = false, stop = false, status_wr = false, snap_wr = false,
             period_wr = false;
        bool new_ito = ito, new_cont = cont;
        uint32_t new_pl = periodl, new_ph = periodh;
        if (w.valid) {
            if (w.word == lay_timer::STATUS) {
                status_wr = true;
            } else if (w.word == lay_timer::CONTROL) {
                if (w.enables(ITO)) new_ito = w.field(ITO);
                if (w.enables(CONT)) new_cont = w.field(CONT);
                start = w.enables(START) && w.field(START);
                stop = w.enables(STOP) && w.field(STOP);
            } else if (w.word == lay_timer::PERIODL) {
                period_wr = true;
                new_pl = w.merge(periodl, PERIODL);
            } else if (w.word == lay_timer::PERIODH) {
                period_wr = true;
                new_ph = w.merge(periodh, PERIODH);
            } else if (w.word == lay_timer::SNAPL || w.word == lay_timer::SNAPH) {
                snap_wr = true;
            }
        }
        const bool do_stop = stop || force_reload || (zero && !cont);
        uint32_t next_counter = counter;
        if (running || force_reload) next_counter = (zero || force_reload) ? load() : counter - 1;
        if (start)
            running = true;
        else if (do_stop)
            running = false;
        if (status_wr)
            to = false;
        else if (zero && !delayed_zero)
            to = true;
        if (snap_wr) snapshot = counter;
        counter = next_counter;
        force_reload = period_wr;
        delayed_zero = zero;
        ito = new_ito;
        cont = new_cont;
        periodl = new_pl;
        periodh = new_ph;
        ++cycle;
    }

private:
    // no write at the next edge and no reload pending: the counter runs on its own
    bool quiet() const { return !pending_write.valid && !force_reload; }
    // running towards zero: each edge only decrements the counter
    bool counting_down() const { return running && counter > 0 && !delayed_zero; }
    // running in continuous mode with TO already set: only the counter moves,
    // periodically (TO cannot rise again, nothing stops the counter)
    bool periodic() const { return running && cont && to; }
    // nothing changes any more: stopped (and zero seen), or a zero period
    // running in continuous mode
    bool at_rest() const {
        if (!running) return delayed_zero == (counter == 0);
        return cont && counter == 0 && load() == 0 && delayed_zero;
    }
};

}  // namespace omni
