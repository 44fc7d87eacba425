// Native golden model of the Nios-style interrupt controller (hdl/intc.py).
//
// Combinational from its in-wire `irq_in` (the cores' IRQ lines, bit n = IRQ
// n) to `irq`: pending = (irq_in | swirq) & enable, irq = pending != 0, and
// `active` reads the lowest pending line. Only `enable` and `swirq` are
// state (plain registers, written at the edge that ends the write's first
// cycle). The irq never changes by itself: only through a write or irq_in.
#pragma once

#include <cstdint>

#include "bus.hpp"
#include "core.hpp"
#include "layout.hpp"

namespace omni {

namespace lay_intc = layout::interrupt_controller;

class InterruptController : public CoreModel {
public:
    int lines;
    uint32_t mask;  // the `lines` low bits
    uint32_t irq_in = 0;
    uint32_t enable = 0, swirq = 0;
    BusWrite pending_write;

    // `n_lines`: 1..32 (the widest irq_in of the description)
    explicit InterruptController(int64_t n_lines = lay_intc::WIRE_IRQ_IN_WIDTH) {
        if (n_lines < 1 || n_lines > lay_intc::WIRE_IRQ_IN_WIDTH)
            throw std::invalid_argument(
                "InterruptController lines must be an integer in 1.." +
                std::to_string(lay_intc::WIRE_IRQ_IN_WIDTH) + ", not " +
                std::to_string(n_lines));
        lines = int(n_lines);
        mask = lines == 32 ? UINT32_MAX : (1u << lines) - 1u;
    }

    uint32_t pending() const { return (irq_in | swirq) & enable; }

    bool has_register(int word) const override {
        return word == lay_intc::STATUS || word == lay_intc::ENABLE ||
               word == lay_intc::PENDING || word == lay_intc::SWIRQ ||
               word == lay_intc::ACTIVE;
    }

    uint32_t read(int word) override {
        check_window(word, lay_intc::N_WORDS, "intc");
        switch (word) {
            case lay_intc::STATUS: return irq_in;
            case lay_intc::ENABLE: return enable;
            case lay_intc::PENDING: return pending();
            case lay_intc::SWIRQ: return swirq;
            case lay_intc::ACTIVE: {
                const uint32_t p = pending();
                if (!p) return 0;
                return uint32_t(__builtin_ctz(p)) << lay_intc::ACTIVE_NUM_SHIFT |
                       1u << lay_intc::ACTIVE_VALID_SHIFT;
            }
            default: return 0;  // a hole
        }
    }

    void write(int word, uint32_t data, unsigned byteenable) override {
        check_window(word, lay_intc::N_WORDS, "intc");
        pending_write = {true, word, data, byteenable & 0xFu};
    }

    bool irq() const override { return pending() != 0; }

    void set_wire(int index, uint32_t value) override {
        if (index == lay_intc::WIRE_IRQ_IN) irq_in = value & mask;
    }
    uint32_t wire(int index) const override {
        return index == lay_intc::WIRE_IRQ_IN ? irq_in : 0;
    }

    void tick(int64_t n) override {
        check_tick(n);
        if (n == 0) return;
        const BusWrite w = pending_write;
        pending_write.valid = false;
        if (w.valid && w.word == lay_intc::ENABLE)
            enable = w.merge(enable, {lay_intc::ENABLE_MASK_SHIFT, lines});
        else if (w.valid && w.word == lay_intc::SWIRQ)
            swirq = w.merge(swirq, {lay_intc::SWIRQ_MASK_SHIFT, lines});
        cycle += n;
    }

    // Only a pending write can change the irq (at the next edge).
    int64_t next_event(int64_t limit) override {
        if (pending_write.valid && limit >= 1) {
            InterruptController p(*this);
            p.tick(1);
            if (p.irq() != irq()) return 1;
        }
        return NEVER;
    }

    CoreModel* clone() const override { return new InterruptController(*this); }

    // every state variable by name (hdl/intc.py's), e.g. for tests and dumps
    template <class F>
    void visit_state(F&& f) const {
        f("cycle", cycle), f("irq_in", irq_in), f("enable", enable), f("swirq", swirq);
    }
};

}  // namespace omni
