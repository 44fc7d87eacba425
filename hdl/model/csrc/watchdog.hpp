// Native golden model of the safety watchdog (hdl/watchdog.py): exact to the
// cycle; its out-wire `fault` forces the DAC's outputs to 0 V.
//
// The RTL, edge by edge (hdl/watchdog.py elaborate), with T = max(timeout, 1)
// as the timeout register reads before the edge's write:
// * armed: count == 1 trips (fault, cause timeout, disarmed, count 0), which
//   wins over a key written at that edge; else a key write reloads T on
//   KICK_KEY and trips on any other value (cause badkey); else count - 1;
// * disarmed: a key write arms (clears fault and causes, count = T) when the
//   unlock key came before it and it is KICK_KEY; any other key write sets
//   `unlocked` to (key == UNLOCK_KEY);
// * the key is the written word masked by its byte lanes (a partial write is
//   a wrong key); control.ien and timeout are plain registers; irq = fault & ien.
//
// tick(n) jumps over the count-down (the count moves alone until 1) and over
// a disarmed watchdog (nothing moves), so it is O(1) in n.
#pragma once

#include <algorithm>
#include <cstdint>

#include "bus.hpp"
#include "core.hpp"
#include "layout.hpp"

namespace omni {

namespace lay_wdt = layout::watchdog;

class Watchdog : public CoreModel {
    static constexpr FieldPos IEN{lay_wdt::CONTROL_IEN_SHIFT, lay_wdt::CONTROL_IEN_WIDTH};
    static constexpr FieldPos TIMEOUT{lay_wdt::TIMEOUT_VALUE_SHIFT, lay_wdt::TIMEOUT_VALUE_WIDTH};
    static constexpr FieldPos KEY{lay_wdt::KEY_VALUE_SHIFT, lay_wdt::KEY_VALUE_WIDTH};

public:
    // register and RTL state, named as in hdl/watchdog.py
    uint32_t timeout = 0;
    bool armed = false, fault = false, c_timeout = false, c_badkey = false,
         unlocked = false, ien = false;
    uint32_t count = 0;
    BusWrite pending_write;

    // `timeout`: reset value of the timeout register (cycles)
    explicit Watchdog(int64_t timeout_cycles = 500'000) {
        if (timeout_cycles < 1 || timeout_cycles > int64_t(UINT32_MAX))
            throw std::invalid_argument(
                "Watchdog timeout must be an integer in 1..2**32-1 cycles, not " +
                std::to_string(timeout_cycles));
        timeout = uint32_t(timeout_cycles);
    }

    bool has_register(int word) const override {
        return word == lay_wdt::STATUS || word == lay_wdt::CONTROL ||
               word == lay_wdt::TIMEOUT || word == lay_wdt::COUNT || word == lay_wdt::KEY;
    }

    uint32_t read(int word) override {
        check_window(word, lay_wdt::N_WORDS, "watchdog");
        switch (word) {
            case lay_wdt::STATUS:
                return uint32_t(armed) << lay_wdt::STATUS_ARMED_SHIFT |
                       uint32_t(fault) << lay_wdt::STATUS_FAULT_SHIFT |
                       uint32_t(c_timeout) << lay_wdt::STATUS_TIMEOUT_SHIFT |
                       uint32_t(c_badkey) << lay_wdt::STATUS_BADKEY_SHIFT |
                       uint32_t(unlocked) << lay_wdt::STATUS_UNLOCKED_SHIFT;
            case lay_wdt::CONTROL: return uint32_t(ien) << lay_wdt::CONTROL_IEN_SHIFT;
            case lay_wdt::TIMEOUT: return timeout;
            case lay_wdt::COUNT: return count;
            default: return 0;  // key is write-only; the rest are holes
        }
    }

    void write(int word, uint32_t data, unsigned byteenable) override {
        check_window(word, lay_wdt::N_WORDS, "watchdog");
        pending_write = {true, word, data, byteenable & 0xFu};
    }

    bool irq() const override { return fault && ien; }

    uint32_t wire(int index) const override {
        return index == lay_wdt::WIRE_FAULT ? uint32_t(fault) : 0;
    }

    void tick(int64_t n) override {
        check_tick(n);
        while (n > 0) {
            if (!pending_write.valid) {
                if (!armed) {
                    cycle += n;
                    return;
                }
                if (count > 1) {
                    int64_t k = std::min<int64_t>(n, int64_t(count) - 1);
                    count -= uint32_t(k);
                    cycle += k;
                    n -= k;
                    continue;
                }
            }
            step();
            --n;
        }
    }

    // Cycles until `fault` (and with it the irq, when enabled) changes.
    int64_t next_event(int64_t limit) override {
        if (pending_write.valid) {
            Watchdog p(*this);
            p.step();
            if (p.fault != fault || p.irq() != irq()) return limit >= 1 ? 1 : NEVER;
            int64_t rest = p.next_event(limit - 1);
            return rest == NEVER ? NEVER : rest + 1;
        }
        if (armed && int64_t(count) <= limit) return count;
        return NEVER;
    }

    CoreModel* clone() const override { return new Watchdog(*this); }

    // every state variable by name (hdl/watchdog.py's), e.g. for tests and dumps
    template <class F>
    void visit_state(F&& f) const {
        f("cycle", cycle), f("timeout", timeout), f("armed", armed), f("fault", fault);
        f("c_timeout", c_timeout), f("c_badkey", c_badkey), f("unlocked", unlocked);
        f("count", count), f("ien", ien);
    }

    // One clock edge (hdl/watchdog.py elaborate).
    void step() {
        const BusWrite w = pending_write;
        pending_write.valid = false;
        const uint32_t t_eff = timeout ? timeout : 1;  // before this edge's write
        bool key_wr = false;
        uint32_t key = 0;
        if (w.valid) {
            if (w.word == lay_wdt::KEY) {
                key_wr = true;
                key = w.merge(0, KEY);  // the enabled lanes only: a partial write is wrong
            } else if (w.word == lay_wdt::CONTROL && w.enables(IEN)) {
                ien = w.field(IEN);
            } else if (w.word == lay_wdt::TIMEOUT) {
                timeout = w.merge(timeout, TIMEOUT);
            }
        }
        const uint32_t kick = lay_wdt::KICK_KEY, unlock = lay_wdt::UNLOCK_KEY;
        if (armed) {
            if (count == 1) {
                trip(c_timeout);
            } else if (key_wr) {
                if (key == kick)
                    count = t_eff;
                else
                    trip(c_badkey);
            } else {
                --count;
            }
        } else if (key_wr) {
            if (unlocked && key == kick) {
                armed = true;
                fault = c_timeout = c_badkey = unlocked = false;
                count = t_eff;
            } else {
                unlocked = key == unlock;
            }
        }
        ++cycle;
    }

private:
    void trip(bool& cause) {
        fault = true;
        armed = false;
        cause = true;
        count = 0;
    }
};

}  // namespace omni
