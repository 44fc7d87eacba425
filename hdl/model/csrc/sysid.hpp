// Native golden model of the System ID core (hdl/sysid.py): constant
// identification words (magic number, design version, clock frequency) and
// a scratch register written at the edge that ends the write's first cycle.
// Nothing changes by itself: no irq, no pins, no events.
#pragma once

#include <cstdint>

#include "bus.hpp"
#include "core.hpp"
#include "layout.hpp"

namespace omni {

namespace lay_sysid = layout::sysid;

class SysID : public CoreModel {
public:
    uint32_t version, clock_hz;
    uint32_t scratch = lay_sysid::SCRATCH_RESET;
    BusWrite pending_write;

    // `version`: major << 16 | minor << 8 | patch; `clock_hz`: the system clock
    SysID(int64_t version_, int64_t clock_hz_) {
        check("version", version_);
        check("clock_hz", clock_hz_);
        version = uint32_t(version_);
        clock_hz = uint32_t(clock_hz_);
    }

    bool has_register(int word) const override {
        return word == lay_sysid::ID || word == lay_sysid::VERSION ||
               word == lay_sysid::CLOCK_HZ || word == lay_sysid::SCRATCH;
    }

    uint32_t read(int word) override {
        check_window(word, lay_sysid::N_WORDS, "sysid");
        switch (word) {
            case lay_sysid::ID: return lay_sysid::SYSID_MAGIC;
            case lay_sysid::VERSION: return version;
            case lay_sysid::CLOCK_HZ: return clock_hz;
            case lay_sysid::SCRATCH: return scratch;
            default: return 0;
        }
    }

    void write(int word, uint32_t data, unsigned byteenable) override {
        check_window(word, lay_sysid::N_WORDS, "sysid");
        pending_write = {true, word, data, byteenable & 0xFu};
    }

    void tick(int64_t n) override {
        check_tick(n);
        if (n > 0 && pending_write.valid) {
            if (pending_write.word == lay_sysid::SCRATCH)
                scratch = pending_write.merge(scratch, {lay_sysid::SCRATCH_VALUE_SHIFT,
                                                        lay_sysid::SCRATCH_VALUE_WIDTH});
            pending_write.valid = false;
        }
        cycle += n;
    }

    int64_t next_event(int64_t) override { return NEVER; }

    CoreModel* clone() const override { return new SysID(*this); }

    // every state variable by name, e.g. for tests and dumps
    template <class F>
    void visit_state(F&& f) const {
        f("cycle", cycle), f("version", version), f("clock_hz", clock_hz), f("scratch", scratch);
    }

private:
    static void check(const char* what, int64_t value) {
        if (value < 0 || value > int64_t(UINT32_MAX))
            throw std::invalid_argument(std::string("SysID ") + what +
                                        " must be an integer in 0..2**32-1, not " +
                                        std::to_string(value));
    }
};

}  // namespace omni
