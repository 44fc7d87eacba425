// The link core's frame stream on the engine's path (cosim.engine.hardware_side
// with link=True): a Hardware in front of the engine's hardware that drives
// queued RX frames on the link core's stream pins, merged with the encoder
// pins the engine hands over, and keeps the output events of the TX pins for
// the host (cosim.engine.LinkPort reassembles the frames).
//
// It does what cosim.backend.HardwareBackend does for a Python backend
// (push_rx_frame, _merge_rx, _rx_used), with the same event order, so that a
// frame goes in on the same cycles whichever path carries it:
//   * a frame of n bytes pushed at cycle c (or after the frames queued before
//     it, one idle cycle apart) drives rx_valid = 1 from c0 = max(c, free),
//     byte i on rx_data at c0 + i, rx_last on c0 + n - 1, rx_valid = rx_last = 0
//     at c0 + n;
//   * in one cycle the engine's pin events come before the queued ones;
//   * the engine is told how many of *its* events the hardware used.
// Without a pushed frame every call goes straight through.
#pragma once

#include <algorithm>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine.hpp"

namespace cosim {

class LinkStream : public Hardware {
public:
    //! ``rx``: SoPC input indices of rx_data, rx_valid, rx_last; ``tx``: SoPC
    //! output indices of tx_data, tx_valid, tx_last.
    LinkStream(Hardware* inner, const int rx[3], const int tx[3]) : hw_(inner) {
        for (int i = 0; i < 3; ++i) {
            rx_[i] = rx[i];
            tx_[i] = tx[i];
        }
    }

    //! Queue ``frame`` (at least one byte); returns the cycle of its first byte.
    int64_t push(const std::string& frame) {
        if (frame.empty()) throw std::invalid_argument("push_rx_frame: a frame has at least one byte");
        const int64_t c0 = std::max(hw_->cycle(), free_);
        const int64_t n = int64_t(frame.size());
        std::vector<PinEvent> ev;
        ev.reserve(frame.size() + 4);
        ev.push_back({c0, rx_[1], 1});
        for (int64_t i = 0; i < n; ++i)
            ev.push_back({c0 + i, rx_[0], uint32_t(uint8_t(frame[std::size_t(i)]))});
        ev.push_back({c0 + n - 1, rx_[2], 1});
        ev.push_back({c0 + n, rx_[1], 0});
        ev.push_back({c0 + n, rx_[2], 0});
        // the queue stays in cycle order, insertion order within a cycle (a stable sort)
        q_.insert(q_.end(), ev.begin(), ev.end());
        std::stable_sort(q_.begin() + std::ptrdiff_t(head_), q_.end(),
                         [](const PinEvent& a, const PinEvent& b) { return a.cycle < b.cycle; });
        free_ = c0 + n + 1;
        return c0;
    }

    //! The TX pins' output events since the last call: (cycle, role 0 data /
    //! 1 valid / 2 last, value).
    std::vector<OutEvent> take_tx() {
        std::vector<OutEvent> out;
        out.swap(tx_events_);
        return out;
    }
    std::size_t queued() const { return q_.size() - head_; }

    int64_t cycle() const override { return hw_->cycle(); }
    bool irq() const override { return hw_->irq(); }
    AdvanceResult advance(int64_t n, const PinEvent* pins, std::size_t np, bool stop_on_irq,
                          bool stop_on_output) override {
        if (queued() == 0) return hw_->advance(n, pins, np, stop_on_irq, stop_on_output);
        merge(pins, np);
        AdvanceResult r = hw_->advance(n, m_.data(), m_.size(), stop_on_irq, stop_on_output);
        r.pins_used = used(r.pins_used);
        return r;
    }
    BusResult read(uint32_t address, const PinEvent* pins, std::size_t np) override {
        if (queued() == 0) return hw_->read(address, pins, np);
        merge(pins, np);
        BusResult r = hw_->read(address, m_.data(), m_.size());
        r.pins_used = used(r.pins_used);
        return r;
    }
    BusResult write(uint32_t address, uint32_t data, unsigned be, const PinEvent* pins,
                    std::size_t np) override {
        if (queued() == 0) return hw_->write(address, data, be, pins, np);
        merge(pins, np);
        BusResult r = hw_->write(address, data, be, m_.data(), m_.size());
        r.pins_used = used(r.pins_used);
        return r;
    }
    void take_outputs(std::vector<OutEvent>& out) override {
        const std::size_t from = out.size();
        hw_->take_outputs(out);
        for (std::size_t i = from; i < out.size(); ++i)
            for (int k = 0; k < 3; ++k)
                if (out[i].port == tx_[k]) tx_events_.push_back({out[i].cycle, k, out[i].value});
    }
    int64_t transfer_horizon() const override { return hw_->transfer_horizon(); }
    uint32_t peek(uint32_t address) override { return hw_->peek(address); }

private:
    // the engine's events and the queued ones in cycle order, the engine's
    // first within a cycle; tags_[i]: 1 for a queued one
    void merge(const PinEvent* pins, std::size_t np) {
        m_.clear();
        tags_.clear();
        std::size_t i = 0, j = head_;
        while (i < np || j < q_.size()) {
            if (j == q_.size() || (i < np && pins[i].cycle <= q_[j].cycle)) {
                m_.push_back(pins[i++]);
                tags_.push_back(0);
            } else {
                m_.push_back(q_[j++]);
                tags_.push_back(1);
            }
        }
    }
    // drop the queued events the hardware applied; the engine's own count
    std::size_t used(std::size_t n) {
        std::size_t taken = 0;
        for (std::size_t i = 0; i < n; ++i) taken += tags_[i];
        head_ += taken;
        if (head_ == q_.size()) {
            q_.clear();
            head_ = 0;
        }
        return n - taken;
    }

    Hardware* hw_;
    int rx_[3], tx_[3];
    std::vector<PinEvent> q_;
    std::size_t head_ = 0;
    int64_t free_ = 0;
    std::vector<PinEvent> m_;
    std::vector<uint8_t> tags_;
    std::vector<OutEvent> tx_events_;
};

}  // namespace cosim
