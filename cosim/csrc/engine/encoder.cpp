// EncoderBank of encoder.hpp.  The comments quote the Python each block was
// transcribed from (the solver of cosim/encoder.py before it moved here).
#include "encoder.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>

namespace cosim {

namespace {

constexpr double TAU_TOL = 1e-13;
// Python's errors for math.floor / math.ceil of NaN and infinity
constexpr const char* NAN_TO_INT = "cannot convert float NaN to integer";
constexpr const char* INF_TO_INT = "cannot convert float infinity to integer";
constexpr double LIMIT = static_cast<double>(QUARTER_LIMIT);
// (A, B) for the quarter state s mod 4 (cosim.encoder.QUAD_TABLE)
constexpr uint8_t QUAD_A[4] = {0, 1, 1, 0};
constexpr uint8_t QUAD_B[4] = {0, 0, 1, 1};

// Python's math.floor(v) (v = floor already taken) as a quarter level: the
// errors Python raises for NaN and infinity, and the int64 range bound.
int64_t level(double v) {
    if (std::isnan(v)) throw std::domain_error(NAN_TO_INT);
    if (std::isinf(v)) throw std::overflow_error(INF_TO_INT);
    if (!(std::fabs(v) <= LIMIT))
        throw std::overflow_error("encoder quarter level " + std::to_string(v) +
                                  " beyond +-2**52");
    return static_cast<int64_t>(v);
}

void check_state(int64_t s) {
    if (s > QUARTER_LIMIT || s < -QUARTER_LIMIT)
        throw std::overflow_error("encoder quarter state " + std::to_string(s) +
                                  " beyond +-2**52");
}

bool index_at(int64_t s, int64_t q) {
    // Python: q and s % q == 0 (floor-mod; only "divisible" matters, the same in C)
    return q != 0 && s % q == 0;
}

// _extrema: sorted roots in (0, 1) of m0 + 2 c2 t + 3 c3 t^2 where the sign
// changes; returns their number.
int extrema(double m0, double c2, double c3, double out[2]) {
    const double a = 3.0 * c3;
    const double b = 2.0 * c2;
    const double c = m0;
    double roots[2];
    int nr = 0;
    if (a == 0.0) {
        if (b != 0.0) roots[nr++] = -c / b;
    } else {
        const double disc = b * b - 4.0 * a * c;
        if (disc <= 0.0) return 0;  // double root or none: p' does not change sign
        const double sq = std::sqrt(disc);
        const double qq = b >= 0.0 ? -0.5 * (b + sq) : -0.5 * (b - sq);
        if (qq != 0.0) {
            const double r1 = qq / a;
            const double r2 = c / qq;
            // roots = [r1, r2] if r1 < r2 else [r2, r1]
            if (r1 < r2) {
                roots[0] = r1;
                roots[1] = r2;
            } else {
                roots[0] = r2;
                roots[1] = r1;
            }
            nr = 2;
        } else {
            roots[nr++] = 0.0;
        }
    }
    int n = 0;
    for (int i = 0; i < nr; ++i)
        if (0.0 < roots[i] && roots[i] < 1.0) out[n++] = roots[i];
    return n;
}

// _root: tau in [ta, tb] where the monotone cubic reaches the level (between
// ya and yb): Newton from the chord guess, kept in a shrinking bracket,
// bisection when Newton leaves it. For W levels at once: each lane does the
// operations of the one-level solver in its order (the same result, bit for
// bit), and the lanes' iterations are independent chains the CPU overlaps
// instead of one waiting on the division of the last.
template <int W>
void roots(const int64_t* levels, double* out, double ta, double tb, double ya, double yb,
           double y0, double m0, double c2, double c3) {
    double t[W], lo[W], hi[W], lv[W];
    bool live[W];
    const double dy = yb - ya;
    for (int i = 0; i < W; ++i) {
        lv[i] = static_cast<double>(levels[i]);  // exact: |lv| <= 2**52
        lo[i] = yb > ya ? ta : tb;               // keep p(lo) <= lv <= p(hi) in value order
        hi[i] = yb > ya ? tb : ta;
        t[i] = ta + (lv[i] - ya) / dy * (tb - ta);
        live[i] = true;
    }
    int left = W;
    for (int it = 0; it < 60 && left; ++it) {
        for (int i = 0; i < W; ++i) {
            if (!live[i]) continue;
            const double ti = t[i];
            const double f = y0 + ti * (m0 + ti * (c2 + ti * c3)) - lv[i];
            // if f > 0: hi = t / elif f < 0: lo = t / else: return t (f == 0 or NaN);
            // the sign of f is a coin toss: selects, not branches
            const bool above = f > 0.0, below = f < 0.0;
            if (!(above || below)) {
                out[i] = ti;
                live[i] = false;
                --left;
                continue;
            }
            const double h = above ? ti : hi[i], l = below ? ti : lo[i];
            hi[i] = h;
            lo[i] = l;
            const double df = m0 + ti * (2.0 * c2 + ti * 3.0 * c3);
            double tn = df != 0.0 ? ti - f / df : 0.5 * (l + h);
            if (!((l < tn && tn < h) || (h < tn && tn < l))) tn = 0.5 * (l + h);
            if (std::fabs(tn - ti) < TAU_TOL || std::fabs(h - l) < TAU_TOL) {
                out[i] = tn;
                live[i] = false;
                --left;
                continue;
            }
            t[i] = tn;
        }
    }
    for (int i = 0; i < W; ++i)
        if (live[i]) out[i] = t[i];
}

//! levels solved together in the crossing loop
constexpr int ROOT_LANES = 4;

// The crossings of one channel in time order, merged per cycle as they come:
// the cycle offsets are clamped into 1..N and kept non-decreasing, so equal
// offsets are adjacent and a group closes when the offset changes.
class Merger {
public:
    Merger(int ch, int64_t c0, int64_t N, int64_t s, int64_t q, EncoderStats& st,
           std::vector<EncoderEvent>& out)
        : ch_(ch), c0_(c0), N_(N), q_(q), s0_(s), r0_(q ? ((s % q) + q) % q : 0), prev_(s),
          i_prev_(index_at(s, q)), st_(st), out_(out) {}

    // one crossing at step fraction tau, into quarter state ``state``
    void add(double tau, int64_t state) {
        // off = ceil(tau * N), then: if off < last: off = last / elif off > N: off = N.
        // Compared as doubles: last and N are exact, like Python's int/int
        // comparisons, and a huge ceil is clamped, not converted.
        const double c = std::ceil(tau * static_cast<double>(N_));
        int64_t off;
        if (c < static_cast<double>(last_)) {
            if (std::isinf(c)) throw std::overflow_error(INF_TO_INT);
            off = last_;
        } else if (c > static_cast<double>(N_)) {
            if (std::isinf(c)) throw std::overflow_error(INF_TO_INT);
            off = N_;
        } else if (c == c) {
            off = static_cast<int64_t>(c);
        } else {
            throw std::domain_error(NAN_TO_INT);
        }
        last_ = off;
        add_run(off, 1, state);
    }

    // ``count`` crossings at offset ``off`` ending in quarter state ``state``
    void add_run(int64_t off, int64_t count, int64_t state) {
        nx_ += count;
        if (n_ && off == off_) {
            n_ += count;
        } else {
            if (n_) close();
            off_ = off;
            n_ = count;
        }
        new_ = state;
    }

    // close the last group; returns the number of crossings
    int64_t finish() {
        if (n_) close();
        st_.crossings += nx_;
        return nx_;
    }

    int64_t state() const { return prev_; }

private:
    void close() {
        const int m_old = static_cast<int>(prev_ & 3);  // two's complement: Python's s & 3
        const int m_new = static_cast<int>(new_ & 3);
        const bool i_old = i_prev_;
        const bool i_new = index(new_);
        if (m_new == m_old && i_new == i_old) {
            st_.merged += n_;
            st_.cancelled += 1;
        } else {
            out_.push_back({c0_ + off_, ch_, QUAD_A[m_new], QUAD_B[m_new],
                            static_cast<uint8_t>(i_new), n_});
            st_.events += 1;
            if (n_ > 1) {
                st_.merged += n_ - 1;
                st_.merged_events += 1;
            }
            if (((m_new - m_old) & 3) == 2) st_.illegal += 1;
        }
        prev_ = new_;
        i_prev_ = i_new;
    }

    // index_at(state, q) without a 64-bit division for the states near the
    // channel's start s0 (all but jumps of a revolution or more): with
    // r0 = s0 mod q and |state - s0| < q, r0 + state - s0 is in (-q, 2q).
    bool index(int64_t state) const {
        if (!q_) return false;
        const int64_t d = state - s0_;
        if (d > -q_ && d < q_) {
            const int64_t v = r0_ + d;
            return v == 0 || v == q_;
        }
        return index_at(state, q_);
    }

    const int ch_;
    const int64_t c0_, N_, q_;
    const int64_t s0_, r0_;  // the channel's state at the step start, and mod q
    int64_t prev_;          // state before the open group
    bool i_prev_;           // its index level
    int64_t last_ = 1;      // last offset
    int64_t off_ = 0;       // offset of the open group
    int64_t n_ = 0;         // crossings in the open group (0: none open)
    int64_t new_ = 0;       // state after the open group
    int64_t nx_ = 0;        // crossings so far
    EncoderStats& st_;
    std::vector<EncoderEvent>& out_;
};

}  // namespace

EncoderBank::EncoderBank(std::vector<EncoderChannel> channels, int64_t clock_hz)
    : ch_(std::move(channels)), clock_hz_(clock_hz) {
    if (ch_.empty() || ch_.size() > 32)
        throw std::invalid_argument("EncoderBank of " + std::to_string(ch_.size()) +
                                    " channels, expected 1..32");
    if (clock_hz_ < 1)
        throw std::invalid_argument("EncoderBank clock_hz = " + std::to_string(clock_hz_) +
                                    ", expected an integer > 0");
    s_.assign(ch_.size(), 0);
    stats_.assign(ch_.size(), EncoderStats());
    chan_end_.assign(ch_.size(), 0);
}

void EncoderBank::reset(const double* angles, int64_t cycle) {
    const int n = this->n();
    int64_t s[32];  // all or nothing, as the Python's list comprehension
    for (int c = 0; c < n; ++c) {
        // self._s = [_floor(k * a) for k, a in zip(self._k, angles)]
        s[c] = level(std::floor(ch_[c].scale * angles[c]));
        check_state(s[c]);
    }
    std::copy(s, s + n, s_.begin());
    cycle_ = cycle;
    stats_.assign(ch_.size(), EncoderStats());
}

void EncoderBank::pins(int c, int& a, int& b, int& index) const {
    const int64_t s = s_[c];
    const int m = static_cast<int>(s & 3);
    a = QUAD_A[m];
    b = QUAD_B[m];
    index = index_at(s, ch_[c].index_period) ? 1 : 0;
}

void EncoderBank::vectors(uint32_t& va, uint32_t& vb, uint32_t& vi) const {
    va = vb = vi = 0;
    for (int c = 0; c < n(); ++c) {
        int a, b, i;
        pins(c, a, b, i);
        va |= static_cast<uint32_t>(a) << c;
        vb |= static_cast<uint32_t>(b) << c;
        vi |= static_cast<uint32_t>(i) << c;
    }
}

void EncoderBank::channel(int c, int64_t c0, int64_t N, double x0, double m0, double m1,
                          double x1, bool monotone) {
    const int64_t s = s_[c];
    const double base = static_cast<double>(s);  // float(s): exact, |s| <= 2**52
    const double y0 = x0 - base;
    const double y1 = x1 - base;
    const double d = y1 - y0;
    const double c2 = 3.0 * d - 2.0 * m0 - m1;
    const double c3 = m0 + m1 - 2.0 * d;
    // The Python raised (NaN, infinity) before it touched the statistics; the
    // merger updates them as it goes: undo on the way out.
    const EncoderStats stats0 = stats_[c];
    const std::size_t events0 = chan_ev_.size();
    try {
        crossings(c, c0, N, s, y0, y1, m0, c2, c3, monotone);
    } catch (...) {
        stats_[c] = stats0;
        chan_ev_.resize(events0);
        throw;
    }
}

void EncoderBank::crossings(int c, int64_t c0, int64_t N, int64_t s, double y0, double y1,
                            double m0, double c2, double c3, bool monotone) {
    Merger g(c, c0, N, s, ch_[c].index_period, stats_[c], chan_ev_);
    // discontinuity: jump from the tracked state to y0 at tau = 0.  Every one
    // of these crossings lands on offset 1 (ceil(0.0 * N) = 0, clamped to
    // ``last`` = 1), so they are one run, not |f0| separate crossings.
    const int64_t f0 = level(std::floor(y0));
    if (f0 > 0)
        g.add_run(1, f0, s + f0);  // states s + 1 .. s + f0
    else if (f0 < 0)
        g.add_run(1, -f0, s + f0);  // states s - 1 .. s + f0
    // extrema of the cubic in (0, 1); a monotone Bezier polygon means a
    // monotone cubic: skip the search
    double cuts[2];
    const int ncuts = monotone ? 0 : extrema(m0, c2, c3, cuts);
    double ta = 0.0, ya = y0;
    for (int pi = 0; pi <= ncuts; ++pi) {
        double tb, yb;
        if (pi < ncuts) {
            tb = cuts[pi];
            yb = y0 + tb * (m0 + tb * (c2 + tb * c3));
        } else {
            tb = 1.0;
            yb = y1;
        }
        const int64_t fa = level(std::floor(ya));
        const int64_t fb = level(std::floor(yb));
        // the levels crossed, in time order, and the state each crossing enters
        const int64_t step = fb > fa ? 1 : -1;
        const int64_t first = fb > fa ? fa + 1 : fa, after = fb > fa ? fb + 1 : fb;
        const int64_t into = fb > fa ? 0 : -1;
        int64_t lv = first;
        for (; (after - lv) * step >= ROOT_LANES; lv += step * ROOT_LANES) {
            int64_t lvs[ROOT_LANES];
            double taus[ROOT_LANES];
            for (int i = 0; i < ROOT_LANES; ++i) lvs[i] = lv + step * i;
            roots<ROOT_LANES>(lvs, taus, ta, tb, ya, yb, y0, m0, c2, c3);
            for (int i = 0; i < ROOT_LANES; ++i) g.add(taus[i], s + lvs[i] + into);
        }
        for (; lv != after; lv += step) {
            double tau;
            roots<1>(&lv, &tau, ta, tb, ya, yb, y0, m0, c2, c3);
            g.add(tau, s + lv + into);
        }
        ta = tb;
        ya = yb;
    }
    if (g.finish() == 0) return;
    const int64_t s1 = g.state();
    check_state(s1);
    s_[c] = s1;
}

void EncoderBank::check_cycles(int64_t c0, int64_t c1) const {
    if (c1 <= c0)
        throw std::invalid_argument("encoder step c1 = " + std::to_string(c1) +
                                    ", expected > c0 = " + std::to_string(c0));
    if (c0 < cycle_)
        throw std::invalid_argument("encoder step c0 = " + std::to_string(c0) +
                                    ", expected >= the last step's end " +
                                    std::to_string(cycle_));
}

int EncoderBank::solve(int64_t c0, int64_t c1, const double* a0, const double* r0,
                       const double* a1, const double* r1) {
    check_cycles(c0, c1);
    const int64_t N = c1 - c0;
    // h3 = N / self.clock_hz / 3.0 (int / int: correctly rounded, as the doubles)
    const double h3 = static_cast<double>(N) / static_cast<double>(clock_hz_) / 3.0;
    const int n = this->n();
    chan_ev_.clear();
    int nonempty = 0;
    for (int c = 0; c < n; ++c) {
        const size_t before = chan_ev_.size();
        const double k = ch_[c].scale;
        const double x0 = k * a0[c];
        const double x1 = k * a1[c];
        const double kh3 = k * h3;
        const double b1 = x0 + kh3 * r0[c];
        const double b2 = x1 - kh3 * r1[c];
        const double s = static_cast<double>(s_[c]);  // exact: |s| <= 2**52
        // quick reject: the Bezier hull of the cubic stays in [s, s+1)
        double lo, hi;
        if (x0 < b1) {
            lo = x0;
            hi = b1;
        } else {
            lo = b1;
            hi = x0;
        }
        if (x1 < lo)
            lo = x1;
        else if (x1 > hi)
            hi = x1;
        if (b2 < lo)
            lo = b2;
        else if (b2 > hi)
            hi = b2;
        if (!(s <= lo && hi < s + 1.0)) {
            const bool monotone = (x0 <= b1 && b1 <= b2 && b2 <= x1) ||
                                  (x0 >= b1 && b1 >= b2 && b2 >= x1);
            channel(c, c0, N, x0, 3.0 * (b1 - x0), 3.0 * (x1 - b2), x1, monotone);
        }
        chan_end_[c] = chan_ev_.size();
        if (chan_ev_.size() > before) ++nonempty;
    }
    cycle_ = c1;
    return nonempty;
}

template <class Visit>
void EncoderBank::merge(Visit visit) const {
    // each channel's events have increasing cycles: merge them by (cycle,
    // channel), the order of the Python's sort of the event tuples
    const int n = this->n();
    size_t pos[32];
    int64_t head[32];  // cycle of each channel's next event, INT64_MAX when done
    for (int c = 0; c < n; ++c) {
        pos[c] = c == 0 ? 0 : chan_end_[c - 1];
        head[c] = pos[c] < chan_end_[c] ? chan_ev_[pos[c]].cycle : INT64_MAX;
    }
    for (size_t left = chan_ev_.size(); left > 0; --left) {
        int best = 0;
        for (int c = 1; c < n; ++c) best = head[c] < head[best] ? c : best;
        const size_t i = pos[best]++;
        visit(chan_ev_[i]);
        head[best] = pos[best] < chan_end_[best] ? chan_ev_[pos[best]].cycle : INT64_MAX;
    }
}

void EncoderBank::edges(int64_t c0, int64_t c1, const double* a0, const double* r0,
                        const double* a1, const double* r1, std::vector<EncoderEvent>& out) {
    if (solve(c0, c1, a0, r0, a1, r1) <= 1)
        out.insert(out.end(), chan_ev_.begin(), chan_ev_.end());
    else
        merge([&out](const EncoderEvent& e) { out.push_back(e); });
}

namespace {

// _fold: the events of one step, in (cycle, channel) order, as port writes:
// per cycle, the a, b, index vectors that changed.
class Folder {
public:
    Folder(uint32_t va, uint32_t vb, uint32_t vi, std::vector<PinEvent>& out)
        : va_(va), vb_(vb), vi_(vi), na_(va), nb_(vb), ni_(vi), out_(out) {}

    void add(const EncoderEvent& e) {
        if (e.cycle != cyc_) {
            flush();
            cyc_ = e.cycle;
        }
        const uint32_t m = ~(uint32_t(1) << e.channel);
        na_ = (na_ & m) | (uint32_t(e.a) << e.channel);
        nb_ = (nb_ & m) | (uint32_t(e.b) << e.channel);
        ni_ = (ni_ & m) | (uint32_t(e.index) << e.channel);
    }

    void flush() {
        if (na_ != va_) out_.push_back({cyc_, PORT_A, na_});
        if (nb_ != vb_) out_.push_back({cyc_, PORT_B, nb_});
        if (ni_ != vi_) out_.push_back({cyc_, PORT_INDEX, ni_});
        va_ = na_;
        vb_ = nb_;
        vi_ = ni_;
    }

private:
    int64_t cyc_ = INT64_MIN;
    uint32_t va_, vb_, vi_;  // vectors before the cycle being folded
    uint32_t na_, nb_, ni_;  // and with its events so far
    std::vector<PinEvent>& out_;
};

}  // namespace

void EncoderBank::pin_events(int64_t c0, int64_t c1, const double* a0, const double* r0,
                             const double* a1, const double* r1, std::vector<PinEvent>& out) {
    uint32_t va, vb, vi;
    vectors(va, vb, vi);
    Folder fold(va, vb, vi, out);
    if (solve(c0, c1, a0, r0, a1, r1) <= 1)
        for (const EncoderEvent& e : chan_ev_) fold.add(e);
    else
        merge([&fold](const EncoderEvent& e) { fold.add(e); });
    fold.flush();
}

}  // namespace cosim
