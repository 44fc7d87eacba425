// Native golden model of the link core (hdl/link.py): exact to the cycle for
// every register, the stream pins and the irq.
//
// The RTL, edge by edge, with every value as it is before the edge:
// * the RAM output registers: rx_q <- rx_mem[rd_ptr], tx_q <- tx_mem[tx_cnt / 4]
//   (read before this edge's write: the RAMs are not transparent);
// * a read of rx_data (its first cycle before this edge) advances rd_ptr;
//   rx_ctrl.release clears rx_full and rd_ptr;
// * an RX byte (rx_valid): the first of a frame (rx_cnt == 0) drops the frame
//   if rx_full; rx_err or rx_cnt == FRAME_BYTES marks it bad; lanes 0..2 go
//   to rx_asm, the word goes to rx_mem[rx_cnt / 4] with lane 3 or the last
//   byte (lanes after it 0); the last byte ends the frame: rx_overrun if
//   dropped, else rx_error if bad, else rx_full, rx_len = rx_cnt + 1,
//   rd_ptr = 0 and rx_frame;
// * tx_data written: an error while busy, else tx_mem[wr_ptr] (the enabled
//   lanes, the others 0) and wr_ptr + 1; busy: the byte rx_cnt goes out at
//   this edge (out_valid, out_lane, out_last = tx_cnt == tx_len - 1), tx_cnt + 1,
//   and the last byte ends the frame (tx_done); tx_ctrl.send: an error while
//   busy or with tx_len outside 1..FRAME_BYTES, else busy, tx_cnt = 0, wr_ptr = 0;
// * the event registers: flags = (flags & ~cleared) | events | forced;
//   irq = (flags & irq_en) != 0.
//
// tick(n) jumps over the idle core (no pending access, no RX byte, no frame
// being sent, the RAM output registers settled), so it is O(1) in n then.
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>

#include "bus.hpp"
#include "core.hpp"
#include "layout.hpp"

namespace omni {

namespace lay_link = layout::link;

class LinkModel : public CoreModel {
    static constexpr int WORDS = lay_link::FRAME_WORDS;
    // a stream byte, the byte lanes of a word, the bits of a lane index
    static constexpr int BYTE = lay_link::BYTE_BITS;
    static constexpr uint32_t BYTE_MASK = (1u << BYTE) - 1u;
    static constexpr uint32_t LANES = 8 * layout::WORD_BYTES / BYTE;
    static constexpr int LANE_BITS = LANES == 4 ? 2 : LANES == 2 ? 1 : 0;
    static constexpr uint32_t CNT_MASK = (1u << lay_link::LEN_WIDTH) - 1u;
    static constexpr FieldPos RELEASE{lay_link::RX_CTRL_RELEASE_SHIFT,
                                      lay_link::RX_CTRL_RELEASE_WIDTH};
    static constexpr FieldPos SEND{lay_link::TX_CTRL_SEND_SHIFT, lay_link::TX_CTRL_SEND_WIDTH};
    static constexpr FieldPos TX_LEN{lay_link::TX_LEN_VALUE_SHIFT, lay_link::TX_LEN_VALUE_WIDTH};
    static constexpr FieldPos TX_DATA{lay_link::TX_DATA_VALUE_SHIFT,
                                      lay_link::TX_DATA_VALUE_WIDTH};
    static constexpr FieldPos EVENTS{0, lay_link::N_EVENTS};

public:
    // RAMs and their output registers
    std::array<uint32_t, WORDS> rx_mem{}, tx_mem{};
    uint32_t rx_q = 0, tx_q = 0;
    // RX state, named as in hdl/link.py
    bool rx_full = false, rx_drop = false, rx_bad = false;
    uint32_t rx_len = 0, rx_cnt = 0, rx_asm = 0, rd_ptr = 0;
    // TX state
    bool tx_busy = false, out_valid = false, out_last = false;
    uint32_t tx_cnt = 0, wr_ptr = 0, out_lane = 0, tx_len = 0;
    // event registers
    uint32_t flags = 0, irq_en = 0;
    // input pins
    uint32_t in_data = 0;
    bool in_valid = false, in_last = false, in_err = false;
    BusWrite pending_write;
    bool pending_read = false;

    bool has_register(int word) const override {
        switch (word) {
            case lay_link::STATUS: case lay_link::RX_LEN: case lay_link::RX_DATA:
            case lay_link::RX_CTRL: case lay_link::TX_LEN: case lay_link::TX_DATA:
            case lay_link::TX_CTRL: case lay_link::GEOMETRY: case lay_link::FLAGS:
            case lay_link::IRQ_EN: case lay_link::IRQ_FORCE:
                return true;
            default:
                return false;
        }
    }

    uint32_t read(int word) override {
        check_window(word, lay_link::N_WORDS, "link");
        switch (word) {
            case lay_link::STATUS:
                return uint32_t(rx_full) << lay_link::STATUS_RX_FULL_SHIFT |
                       uint32_t(rx_cnt != 0) << lay_link::STATUS_RX_BUSY_SHIFT |
                       uint32_t(tx_busy) << lay_link::STATUS_TX_BUSY_SHIFT;
            case lay_link::RX_LEN: return rx_len << lay_link::RX_LEN_VALUE_SHIFT;
            case lay_link::RX_DATA:
                pending_read = true;     // the pointer moves at the next edge
                return rx_q;
            case lay_link::TX_LEN: return tx_len << lay_link::TX_LEN_VALUE_SHIFT;
            case lay_link::GEOMETRY:
                return uint32_t(lay_link::FRAME_BYTES) << lay_link::GEOMETRY_FRAME_BYTES_SHIFT;
            case lay_link::FLAGS: return flags;
            case lay_link::IRQ_EN: return irq_en;
            default: return 0;  // the W registers and the holes
        }
    }

    void write(int word, uint32_t data, unsigned byteenable) override {
        check_window(word, lay_link::N_WORDS, "link");
        pending_write = {true, word, data, byteenable & 0xFu};
    }

    bool irq() const override { return (flags & irq_en) != 0; }

    void set_pin(int index, uint32_t value) override {
        switch (index) {
            case lay_link::PIN_RX_DATA: in_data = value & BYTE_MASK; break;
            case lay_link::PIN_RX_VALID: in_valid = value & 1u; break;
            case lay_link::PIN_RX_LAST: in_last = value & 1u; break;
            case lay_link::PIN_RX_ERR: in_err = value & 1u; break;
            default: break;
        }
    }

    uint32_t pin(int index) const override {
        switch (index) {
            case lay_link::PIN_RX_DATA: return in_data;
            case lay_link::PIN_RX_VALID: return in_valid;
            case lay_link::PIN_RX_LAST: return in_last;
            case lay_link::PIN_RX_ERR: return in_err;
            case lay_link::PIN_TX_DATA: return out_valid ? (tx_q >> (BYTE * out_lane)) & BYTE_MASK : 0;
            case lay_link::PIN_TX_VALID: return out_valid;
            case lay_link::PIN_TX_LAST: return out_last;
            default: return 0;
        }
    }

    // Nothing can change at the next edge (with the inputs held).
    bool idle() const {
        return !pending_write.valid && !pending_read && !in_valid && !tx_busy && !out_valid &&
               !out_last && rx_q == rx_mem[rd_ptr] && tx_q == tx_mem[tx_word()];
    }

    void tick(int64_t n) override {
        check_tick(n);
        while (n > 0) {
            if (idle()) {
                cycle += n;
                return;
            }
            step();
            --n;
        }
    }

    // Exact: a copy stepped until the irq or an output pin changes; the held
    // inputs reach a fixed state within two frames' worth of edges.
    int64_t next_event(int64_t limit) override {
        LinkModel p(*this);
        const int64_t horizon = std::min<int64_t>(limit, 4 * lay_link::FRAME_BYTES + 8);
        for (int64_t k = 1; k <= horizon; ++k) {
            if (p.idle()) return NEVER;
            p.step();
            if (p.irq() != irq() || p.outputs() != outputs()) return k;
        }
        return NEVER;
    }

    int64_t next_event_bound(int64_t limit) override {
        return idle() || limit < 1 ? NEVER : 1;
    }

    CoreModel* clone() const override { return new LinkModel(*this); }

    template <class F>
    void visit_state(F&& f) const {
        f("cycle", cycle), f("rx_q", rx_q), f("tx_q", tx_q), f("rx_full", rx_full);
        f("rx_drop", rx_drop), f("rx_bad", rx_bad), f("rx_len", rx_len), f("rx_cnt", rx_cnt);
        f("rx_asm", rx_asm), f("rd_ptr", rd_ptr), f("tx_busy", tx_busy);
        f("out_valid", out_valid), f("out_last", out_last), f("tx_cnt", tx_cnt);
        f("wr_ptr", wr_ptr), f("out_lane", out_lane), f("tx_len", tx_len), f("flags", flags);
        f("irq_en", irq_en), f("rx_mem_sum", mem_sum(rx_mem)), f("tx_mem_sum", mem_sum(tx_mem));
    }

    // One clock edge (hdl/link.py elaborate).
    void step() {
        const BusWrite w = pending_write;
        pending_write.valid = false;
        const bool rd = pending_read;
        pending_read = false;
        const uint32_t q_rx = rx_mem[rd_ptr], q_tx = tx_mem[tx_word()];
        bool release = false, send = false, tx_wr = false;
        uint32_t clear = 0, force = 0, tx_word_data = 0;
        const uint32_t len = tx_len;          // the register before this edge's write
        if (w.valid) {
            switch (w.word) {
                case lay_link::RX_CTRL: release = w.enables(RELEASE) && w.field(RELEASE); break;
                case lay_link::TX_CTRL: send = w.enables(SEND) && w.field(SEND); break;
                case lay_link::TX_LEN: tx_len = w.merge(tx_len, TX_LEN); break;
                case lay_link::TX_DATA:
                    tx_wr = w.enables(TX_DATA);
                    tx_word_data = w.data & lanes(w.byteenable);
                    break;
                case lay_link::FLAGS: clear = w.data & lanes(w.byteenable, 0, EVENTS.width); break;
                case lay_link::IRQ_EN: irq_en = w.merge(irq_en, EVENTS); break;
                case lay_link::IRQ_FORCE:
                    force = w.data & lanes(w.byteenable, 0, EVENTS.width);
                    break;
                default: break;
            }
        }
        uint32_t ev = 0;
        // RX (every condition on the values before the edge)
        const bool full = rx_full;
        if (rd) rd_ptr = (rd_ptr + 1) % WORDS;
        if (release) rx_full = false, rd_ptr = 0;
        if (in_valid) {
            const uint32_t cnt = rx_cnt;
            const bool first = cnt == 0;
            const bool drop = first ? full : rx_drop;
            const bool too_long = rx_cnt >> (lay_link::LEN_WIDTH - 1) & 1u;
            const bool bad = (!first && rx_bad) || in_err || too_long;
            const uint32_t lane = rx_cnt & (LANES - 1);
            if (!drop && !too_long && (lane == LANES - 1 || in_last)) {
                const uint32_t below = lane ? rx_asm & ((1u << (BYTE * lane)) - 1u) : 0;
                rx_mem[(rx_cnt >> LANE_BITS) % WORDS] = below | in_data << (BYTE * lane);
            }
            if (!drop && lane < LANES - 1)
                rx_asm = (rx_asm & ~(BYTE_MASK << (BYTE * lane))) | in_data << (BYTE * lane);
            if (in_last) {
                rx_cnt = 0;
                rx_drop = rx_bad = false;
                if (drop) {
                    ev |= 1u << lay_link::EV_RX_OVERRUN;
                } else if (bad) {
                    ev |= 1u << lay_link::EV_RX_ERROR;
                } else {
                    rx_full = true;
                    rx_len = cnt + 1;
                    rd_ptr = 0;
                    ev |= 1u << lay_link::EV_RX_FRAME;
                }
            } else {
                rx_drop = drop;
                rx_bad = bad;
                if (!too_long) rx_cnt = (rx_cnt + 1) & CNT_MASK;
            }
        }
        // TX
        if (tx_wr) {
            if (tx_busy) {
                ev |= 1u << lay_link::EV_TX_ERROR;
            } else {
                tx_mem[wr_ptr] = tx_word_data;
                wr_ptr = (wr_ptr + 1) % WORDS;
            }
        }
        const bool busy = tx_busy;
        out_valid = busy;
        if (busy) {
            const bool last = int64_t(tx_cnt) == int64_t(len) - 1;
            out_lane = tx_cnt & (LANES - 1);
            out_last = last;
            tx_cnt = (tx_cnt + 1) & CNT_MASK;
            if (last) {
                tx_busy = false;
                ev |= 1u << lay_link::EV_TX_DONE;
            }
        } else {
            out_last = false;
        }
        if (send) {
            if (busy || len == 0 || len > uint32_t(lay_link::FRAME_BYTES)) {
                ev |= 1u << lay_link::EV_TX_ERROR;
            } else {
                tx_busy = true;
                tx_cnt = 0;
                wr_ptr = 0;
            }
        }
        flags = (flags & ~clear) | ev | force;
        rx_q = q_rx;
        tx_q = q_tx;
        ++cycle;
    }

private:
    uint32_t tx_word() const { return (tx_cnt >> LANE_BITS) % WORDS; }

    uint64_t outputs() const {
        return uint64_t(pin(lay_link::PIN_TX_DATA)) | uint64_t(out_valid) << 8 |
               uint64_t(out_last) << 9;
    }

    static uint32_t mem_sum(const std::array<uint32_t, WORDS>& mem) {
        uint32_t h = 2166136261u;
        for (uint32_t v : mem) h = (h ^ v) * 16777619u;
        return h;
    }
};

}  // namespace omni
