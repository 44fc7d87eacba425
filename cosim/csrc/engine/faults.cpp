// The fault stage of faults.hpp.
#include "faults.hpp"

#include "encoder.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>

namespace cosim {

FaultStage::FaultStage(std::vector<PinFault> pins, std::vector<DriveFault> drive,
                       int64_t horizon)
    : pf_(std::move(pins)), df_(std::move(drive)), horizon_(horizon) {
    if (pf_.size() > std::size_t(MAX_PIN_FAULTS))
        throw std::invalid_argument("fault stage: at most " + std::to_string(MAX_PIN_FAULTS) +
                                    " pin faults, got " + std::to_string(pf_.size()));
    for (std::size_t f = 0; f < pf_.size(); ++f) {
        const PinFault& p = pf_[f];
        if (p.kind < PinFault::XOR || p.kind > PinFault::DROP)
            throw std::invalid_argument("pin fault kind " + std::to_string(p.kind));
        if (p.kind != PinFault::DROP && (p.port < PORT_A || p.port > PORT_INDEX))
            throw std::invalid_argument("pin fault port " + std::to_string(p.port) +
                                        ", expected 0 (a), 1 (b) or 2 (index)");
        if (p.start < 1 || p.end <= p.start)
            throw std::invalid_argument("pin fault cycles [" + std::to_string(p.start) + ", " +
                                        std::to_string(p.end) + "), expected 1 <= start < end");
        if (p.kind == PinFault::DROP && p.every < 1)
            throw std::invalid_argument("pin fault every " + std::to_string(p.every) +
                                        ", expected >= 1");
        if (p.count < 1 || (p.count > 1 && (p.kind == PinFault::DROP ||
                                            p.spacing <= p.end - p.start)))
            throw std::invalid_argument("pin fault train of " + std::to_string(p.count) +
                                        " pulses, " + std::to_string(p.spacing) +
                                        " cycles apart: expected count >= 1 and a spacing "
                                        "longer than a pulse (DROP: one interval)");
        for (int64_t k = 0; k < p.count; ++k) {
            bps_.push_back({p.start + k * p.spacing, int(f), true});
            bps_.push_back({p.end + k * p.spacing, int(f), false});
        }
    }
    for (const DriveFault& d : df_) {
        if (d.kind < DriveFault::DEAD || d.kind > DriveFault::NO_STROBE)
            throw std::invalid_argument("drive fault kind " + std::to_string(d.kind));
        if (d.channel < 0 || d.channel > 2)
            throw std::invalid_argument("drive fault channel " + std::to_string(d.channel));
        if (d.end <= d.start)
            throw std::invalid_argument("drive fault cycles, expected start < end");
    }
    // in cycle order; at one cycle the ends before the starts, then by fault
    std::stable_sort(bps_.begin(), bps_.end(), [](const Breakpoint& x, const Breakpoint& y) {
        if (x.cycle != y.cycle) return x.cycle < y.cycle;
        return !x.start && y.start;
    });
}

void FaultStage::init(uint32_t a, uint32_t b, uint32_t index) {
    s_ = State{};
    s_.tru[0] = s_.out[0] = a;
    s_.tru[1] = s_.out[1] = b;
    s_.tru[2] = s_.out[2] = index;
    base_ = s_;
    hist_.clear();
}

uint32_t FaultStage::faulted(int port, int64_t cycle) const {
    uint32_t v = s_.tru[port];
    for (std::size_t f = 0; f < pf_.size(); ++f) {
        const PinFault& p = pf_[f];
        if (p.kind == PinFault::DROP) {
            if (s_.dropping[f] && port != PORT_INDEX)
                v = (v & ~p.mask) | s_.drop_held[f][port];
            continue;
        }
        if (p.port != port || !p.active(cycle)) continue;
        switch (p.kind) {
            case PinFault::XOR: v ^= p.mask; break;
            case PinFault::FORCE0: v &= ~p.mask; break;
            case PinFault::FORCE1: v |= p.mask; break;
            case PinFault::HOLD: v = (v & ~p.mask) | s_.held[f]; break;
            default: break;
        }
    }
    return v;
}

void FaultStage::emit(int port, int64_t cycle, std::vector<PinEvent>& out) {
    const uint32_t v = faulted(port, cycle);
    if (v != s_.tru[port]) ++altered;
    if (v == s_.out[port]) return;
    s_.out[port] = v;
    out.push_back({cycle, port, v});
}

void FaultStage::on_true(const PinEvent& e, std::vector<PinEvent>& out) {
    const int p = e.port;
    const uint32_t changed = s_.tru[p] ^ e.value;
    s_.tru[p] = e.value;
    bool release = false;
    if (p != PORT_INDEX) {
        for (std::size_t f = 0; f < pf_.size(); ++f) {
            const PinFault& d = pf_[f];
            if (d.kind != PinFault::DROP || !(changed & d.mask)) continue;
            if (s_.dropping[f]) {
                s_.dropping[f] = false;          // the next transition: both show at once
                release = true;
            } else if (d.active(e.cycle) && ++s_.count[f] % d.every == 0) {
                s_.dropping[f] = true;           // this one is lost
                s_.drop_held[f][PORT_A] = s_.out[PORT_A] & d.mask;
                s_.drop_held[f][PORT_B] = s_.out[PORT_B] & d.mask;
                ++dropped;
            }
        }
    }
    if (release) {
        emit(PORT_A, e.cycle, out);
        emit(PORT_B, e.cycle, out);
    } else {
        emit(p, e.cycle, out);
    }
}

void FaultStage::on_breakpoint(const Breakpoint& b, std::vector<PinEvent>& out) {
    const PinFault& p = pf_[std::size_t(b.fault)];
    if (p.kind == PinFault::HOLD && b.start) s_.held[b.fault] = s_.tru[p.port] & p.mask;
    if (p.kind == PinFault::DROP) {
        if (!b.start && s_.dropping[b.fault]) {
            s_.dropping[b.fault] = false;
            emit(PORT_A, b.cycle, out);
            emit(PORT_B, b.cycle, out);
        }
        return;
    }
    emit(p.port, b.cycle, out);
}

void FaultStage::remember(int64_t cycle) {
    hist_.emplace_back(cycle, s_);
    if (hist_.size() < 8192) return;
    // fold what is older than a few windows into the base
    const int64_t keep = cycle - 4 * horizon_;
    std::size_t n = 0;
    while (n < hist_.size() && hist_[n].first < keep) ++n;
    if (n == 0) return;
    base_ = hist_[n - 1].second;
    hist_.erase(hist_.begin(), hist_.begin() + std::ptrdiff_t(n));
}

void FaultStage::pins(std::vector<PinEvent>& q, std::size_t from, int64_t end) {
    scratch_.clear();
    std::size_t i = from;
    while (true) {
        const bool have_pin = i < q.size();
        const bool have_bp = s_.bp < bps_.size() && bps_[s_.bp].cycle < end;
        if (!have_pin && !have_bp) break;
        // a true write first at its cycle, a breakpoint after the writes of its cycle
        if (have_pin && (!have_bp || q[i].cycle <= bps_[s_.bp].cycle)) {
            on_true(q[i], scratch_);
            remember(q[i].cycle);
            ++i;
        } else {
            const Breakpoint& b = bps_[s_.bp++];
            on_breakpoint(b, scratch_);
            remember(b.cycle);
        }
    }
    q.resize(from);
    q.insert(q.end(), scratch_.begin(), scratch_.end());
}

void FaultStage::rewind(int64_t now) {
    while (!hist_.empty() && hist_.back().first > now) hist_.pop_back();
    s_ = hist_.empty() ? base_ : hist_.back().second;
}

bool FaultStage::drop_strobe(int64_t cycle) const {
    for (const DriveFault& d : df_)
        if (d.kind == DriveFault::NO_STROBE && cycle >= d.start && cycle < d.end) return true;
    return false;
}

void FaultStage::drive(int64_t cycle, const std::array<double, 3>& before,
                       std::array<double, 3>& u) const {
    for (const DriveFault& d : df_) {
        if (cycle < d.start || cycle >= d.end) continue;
        switch (d.kind) {
            case DriveFault::DEAD: u[d.channel] = 0.0; break;
            case DriveFault::SATURATED: u[d.channel] = d.volts; break;
            case DriveFault::STUCK: u[d.channel] = before[d.channel]; break;
            default: break;
        }
    }
}

}  // namespace cosim
