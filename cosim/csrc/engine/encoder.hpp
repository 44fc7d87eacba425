// The quadrature-encoder pin model of cosim/encoder.py (EncoderBank) in C++.
//
// cosim/encoder.py documents the model (quarter state, Hermite interpolation,
// the exact cycle rule, merging, the jump at tau = 0); this is its
// implementation, with every floating-point expression in the order the
// original Python had it (one IEEE operation at a time: -ffp-contract=off, no
// fast-math), so that its events are bit-identical to the Python solver it
// replaced.  No Python in here: the bindings are in bind_encoder.cpp.
//
// Python's integers are unbounded; here the quarter state is an int64 kept
// within +-2**52 (QUARTER_LIMIT), where float(s), s + 1 and every comparison
// of s with a double are exact as in Python.  Beyond it the bank throws
// std::overflow_error instead of rounding.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "core.hpp"

namespace cosim {

//! One channel: quarter states per radian of wheel angle, signed
//! (cosim.encoder.EncoderParams.scale), and the index period in quarter states
//! (EncoderParams.quarters_per_rev, 0: no index pulse).
struct EncoderChannel {
    double scale;
    int64_t index_period;
};

//! cosim.encoder.EncoderStats: counters of one channel since the last reset.
struct EncoderStats {
    int64_t crossings = 0;
    int64_t events = 0;
    int64_t merged = 0;
    int64_t merged_events = 0;
    int64_t illegal = 0;
    int64_t cancelled = 0;
};

//! One event of EncoderBank::edges (cosim.encoder.EVENT_FIELDS): from
//! ``cycle`` on, channel ``channel`` shows levels a, b, index; ``n`` boundary
//! crossings were merged into it.
struct EncoderEvent {
    int64_t cycle;
    int32_t channel;
    uint8_t a, b, index;
    int64_t n;
};

//! The ports of EncoderBank::pin_events, in their order within a cycle.
enum EncoderPort : int { PORT_A = 0, PORT_B = 1, PORT_INDEX = 2 };

//! A port write: from ``cycle`` on, port ``port`` (EncoderPort here; the
//! engine renumbers it to the SoPC's input port) holds the vector ``value``
//! (bit i = channel i). The SoPC model's own pin event, so the engine hands
//! the queue to the hardware without copying.
using PinEvent = omni::PinEvent;

//! |quarter state| bound, 2**52 (see the header comment).
constexpr int64_t QUARTER_LIMIT = int64_t(1) << 52;

class EncoderBank {
public:
    //! ``clock_hz`` > 0; at most 32 channels (the pin vectors are 32-bit).
    //! Throws std::invalid_argument otherwise.  State: every channel at
    //! quarter 0, cycle 0.
    EncoderBank(std::vector<EncoderChannel> channels, int64_t clock_hz);

    int n() const { return static_cast<int>(ch_.size()); }
    int64_t clock_hz() const { return clock_hz_; }
    //! End cycle of the last step (or the reset cycle).
    int64_t cycle() const { return cycle_; }
    //! Quarter state of each channel.
    const std::vector<int64_t>& counts() const { return s_; }
    const std::vector<EncoderStats>& stats() const { return stats_; }

    //! Quarter states floor(scale * angle) from the wheel angles (rad, one per
    //! channel), statistics cleared, ``cycle`` the cycle of that state.
    void reset(const double* angles, int64_t cycle);

    //! Pin levels of channel ``ch``.
    void pins(int ch, int& a, int& b, int& index) const;
    //! Port vectors a, b, index (bit i = channel i).
    void vectors(uint32_t& a, uint32_t& b, uint32_t& index) const;

    //! Throws std::invalid_argument unless ``cycle() <= c0 < c1`` (the
    //! Python's messages); edges and pin_events check it first.
    void check_cycles(int64_t c0, int64_t c1) const;

    //! Events of one plant step from ``c0`` to ``c1`` (``cycle() <= c0 < c1``),
    //! appended to ``out`` sorted by (cycle, channel): angles (rad) and rates
    //! (rad/s) per channel at both ends.  Advances the state to ``c1``.
    //! Throws std::invalid_argument for bad cycles (the Python messages).
    void edges(int64_t c0, int64_t c1, const double* a0, const double* r0, const double* a1,
               const double* r1, std::vector<EncoderEvent>& out);

    //! As edges, but as port writes appended to ``out``: in each cycle with
    //! events, one write per port whose vector changes, in port order.
    void pin_events(int64_t c0, int64_t c1, const double* a0, const double* r0,
                    const double* a1, const double* r1, std::vector<PinEvent>& out);

private:
    // check the cycles, solve every channel into chan_ev_, advance to c1;
    // returns the number of channels with events
    int solve(int64_t c0, int64_t c1, const double* a0, const double* r0, const double* a1,
              const double* r1);
    // visit chan_ev_ in (cycle, channel) order
    template <class Visit>
    void merge(Visit visit) const;
    // crossings of one channel's cubic (end values x0, x1, end slopes m0, m1 in
    // quarter states per step), merged per cycle, appended to chan_ev_
    void channel(int ch, int64_t c0, int64_t N, double x0, double m0, double m1, double x1,
                 bool monotone);
    // its crossings from state s: cubic y0 + m0 t + c2 t^2 + c3 t^3 - s on [0, 1]
    void crossings(int ch, int64_t c0, int64_t N, int64_t s, double y0, double y1, double m0,
                   double c2, double c3, bool monotone);

    std::vector<EncoderChannel> ch_;
    int64_t clock_hz_;
    int64_t cycle_ = 0;
    std::vector<int64_t> s_;
    std::vector<EncoderStats> stats_;
    // scratch, kept between calls (no allocation once grown)
    std::vector<EncoderEvent> chan_ev_;  // events of every channel, channel after channel
    std::vector<std::size_t> chan_end_;  // end of each channel's run in chan_ev_
};

}  // namespace cosim
