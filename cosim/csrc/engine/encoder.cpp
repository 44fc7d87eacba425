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
    cur_.assign(ch_.size(), Cursor());
    next_.assign(ch_.size(), Cursor());
    ev_.assign(ch_.size(), {});
    rd_.assign(ch_.size(), 0);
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
    started_ = false;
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


// -- Merger -----------------------------------------------------------------------------

void EncoderBank::Merger::start(int ch, int64_t c0, int64_t N, int64_t s, int64_t q,
                                EncoderStats* st, std::vector<EncoderEvent>* out) {
    ch_ = ch;
    c0_ = c0;
    N_ = N;
    q_ = q;
    s0_ = s;
    r0_ = q ? ((s % q) + q) % q : 0;
    prev_ = s;
    i_prev_ = index_at(s, q);
    last_ = 1;
    off_ = n_ = new_ = nx_ = 0;
    st_ = st;
    out_ = out;
}

void EncoderBank::Merger::add(double tau, int64_t state) {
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

void EncoderBank::Merger::add_run(int64_t off, int64_t count, int64_t state) {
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

int64_t EncoderBank::Merger::finish() {
    if (n_) close();
    n_ = 0;
    st_->crossings += nx_;
    return nx_;
}

void EncoderBank::Merger::close() {
    const int m_old = static_cast<int>(prev_ & 3);  // two's complement: Python's s & 3
    const int m_new = static_cast<int>(new_ & 3);
    const bool i_old = i_prev_;
    const bool i_new = index(new_);
    if (m_new == m_old && i_new == i_old) {
        st_->merged += n_;
        st_->cancelled += 1;
    } else {
        out_->push_back({c0_ + off_, ch_, QUAD_A[m_new], QUAD_B[m_new],
                         static_cast<uint8_t>(i_new), n_});
        st_->events += 1;
        if (n_ > 1) {
            st_->merged += n_ - 1;
            st_->merged_events += 1;
        }
        if (((m_new - m_old) & 3) == 2) st_->illegal += 1;
    }
    prev_ = new_;
    i_prev_ = i_new;
}

// index_at(state, q) without a 64-bit division for the states near the
// channel's start s0 (all but jumps of a revolution or more): with
// r0 = s0 mod q and |state - s0| < q, r0 + state - s0 is in (-q, 2q).
bool EncoderBank::Merger::index(int64_t state) const {
    if (!q_) return false;
    const int64_t d = state - s0_;
    if (d > -q_ && d < q_) {
        const int64_t v = r0_ + d;
        return v == 0 || v == q_;
    }
    return index_at(state, q_);
}

// -- one step ---------------------------------------------------------------------------

void EncoderBank::check_cycles(int64_t c0, int64_t c1) const {
    if (c1 <= c0)
        throw std::invalid_argument("encoder step c1 = " + std::to_string(c1) +
                                    ", expected > c0 = " + std::to_string(c0));
    if (c0 < cycle_)
        throw std::invalid_argument("encoder step c0 = " + std::to_string(c0) +
                                    ", expected >= the last step's end " +
                                    std::to_string(cycle_));
}

void EncoderBank::begin(int64_t c0, int64_t c1, const double* a0, const double* r0,
                        const double* a1, const double* r1) {
    check_cycles(c0, c1);
    const int64_t N = c1 - c0;
    // h3 = N / self.clock_hz / 3.0 (int / int: correctly rounded, as the doubles)
    const double h3 = static_cast<double>(N) / static_cast<double>(clock_hz_) / 3.0;
    const int n = this->n();
    // every channel's cubic, pieces and levels first: whatever throws (NaN,
    // infinity, a level beyond 2**52) throws before anything changes
    // (into the bank's scratch cursors: a local array of 32 would be cleared
    // whole on every step)
    std::vector<Cursor>& next = next_;
    for (int c = 0; c < n; ++c) {
        Cursor& u = next[c];
        u = Cursor();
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
        if (s <= lo && hi < s + 1.0) continue;
        const bool monotone = (x0 <= b1 && b1 <= b2 && b2 <= x1) ||
                              (x0 >= b1 && b1 >= b2 && b2 >= x1);
        const double m0 = 3.0 * (b1 - x0), m1 = 3.0 * (x1 - b2);
        u.active = true;
        u.s = s_[c];
        u.y0 = x0 - s;
        const double y1 = x1 - s;
        const double d = y1 - u.y0;
        u.m0 = m0;
        u.c2 = 3.0 * d - 2.0 * m0 - m1;
        u.c3 = m0 + m1 - 2.0 * d;
        // discontinuity: the jump from the tracked state to y0 at tau = 0
        u.fa0 = level(std::floor(u.y0));
        // extrema of the cubic in (0, 1); a monotone Bezier polygon means a
        // monotone cubic: skip the search
        double cuts[2];
        const int ncuts = monotone ? 0 : extrema(u.m0, u.c2, u.c3, cuts);
        u.np = ncuts + 1;
        for (int pi = 0; pi < ncuts; ++pi) {
            const double tb = cuts[pi];
            u.tb[pi] = tb;
            u.yb[pi] = u.y0 + tb * (u.m0 + tb * (u.c2 + tb * u.c3));
            u.fb[pi] = level(std::floor(u.yb[pi]));
        }
        u.tb[ncuts] = 1.0;
        u.yb[ncuts] = y1;
        u.fb[ncuts] = level(std::floor(y1));
    }
    vectors(va_, vb_, vi_);     // the pins at c0
    for (int c = 0; c < n; ++c) {
        Cursor& u = cur_[c];
        u = next[c];
        ev_[c].clear();
        rd_[c] = 0;
        if (!u.active) continue;
        u.g.start(c, c0, N, u.s, ch_[c].index_period, &stats_[c], &ev_[c]);
        // every crossing of the jump lands on offset 1 (ceil(0.0 * N) = 0,
        // clamped to ``last`` = 1): one run, not |f0| separate crossings
        const int64_t f0 = u.fa0;
        if (f0 > 0)
            u.g.add_run(1, f0, u.s + f0);   // states s + 1 .. s + f0
        else if (f0 < 0)
            u.g.add_run(1, -f0, u.s + f0);  // states s - 1 .. s + f0
        u.pi = 0;
        open_piece(u);
    }
    started_ = true;
    c0_ = c0;
    cycle_ = c1;
}

void EncoderBank::open_piece(Cursor& u) {
    // the levels crossed, in time order, and the state each crossing enters
    const int64_t fa = u.pi ? u.fb[u.pi - 1] : u.fa0, fb = u.fb[u.pi];
    u.step = fb > fa ? 1 : -1;
    u.lv = fb > fa ? fa + 1 : fa;
    u.after = fb > fa ? fb + 1 : fb;
    u.into = fb > fa ? 0 : -1;
}

void EncoderBank::run(int c, int64_t k) {
    Cursor& u = cur_[c];
    while (u.active) {
        if (u.g.closed_below(k)) return;
        if (u.lv == u.after) {
            if (++u.pi < u.np) {
                open_piece(u);
                continue;
            }
            u.active = false;
            if (u.g.finish() == 0) return;
            const int64_t s1 = u.g.state();
            check_state(s1);
            s_[c] = s1;
            return;
        }
        const double ta = u.pi ? u.tb[u.pi - 1] : 0.0, ya = u.pi ? u.yb[u.pi - 1] : u.y0;
        const double tb = u.tb[u.pi], yb = u.yb[u.pi];
        if ((u.after - u.lv) * u.step >= ROOT_LANES) {
            int64_t lvs[ROOT_LANES];
            double taus[ROOT_LANES];
            for (int i = 0; i < ROOT_LANES; ++i) lvs[i] = u.lv + u.step * i;
            roots<ROOT_LANES>(lvs, taus, ta, tb, ya, yb, u.y0, u.m0, u.c2, u.c3);
            for (int i = 0; i < ROOT_LANES; ++i) u.g.add(taus[i], u.s + lvs[i] + u.into);
            u.lv += u.step * ROOT_LANES;
        } else {
            double tau = 0.0;  // roots<1> always sets it
            roots<1>(&u.lv, &tau, ta, tb, ya, yb, u.y0, u.m0, u.c2, u.c3);
            u.g.add(tau, u.s + u.lv + u.into);
            u.lv += u.step;
        }
    }
}

void EncoderBank::run_all() {
    for (int c = 0; c < n(); ++c) run(c, INT64_MAX);
}

template <class Visit>
void EncoderBank::merge(int64_t end, Visit visit) {
    // each channel's events have increasing cycles: merge them by (cycle,
    // channel), the order of the Python's sort of the event tuples
    const int n = this->n();
    int64_t head[32];  // cycle of each channel's next event, INT64_MAX when none before end
    int live = 0, only = 0;
    for (int c = 0; c < n; ++c) {
        head[c] = rd_[c] < ev_[c].size() && ev_[c][rd_[c]].cycle < end ? ev_[c][rd_[c]].cycle
                                                                       : INT64_MAX;
        if (head[c] != INT64_MAX) ++live, only = c;
    }
    if (live == 0) return;
    if (live == 1) {
        const std::vector<EncoderEvent>& v = ev_[only];
        std::size_t i = rd_[only];
        for (; i < v.size() && v[i].cycle < end; ++i) visit(v[i]);
        rd_[only] = i;
        return;
    }
    for (;;) {
        int best = 0;
        for (int c = 1; c < n; ++c) best = head[c] < head[best] ? c : best;
        if (head[best] == INT64_MAX) return;
        const std::vector<EncoderEvent>& v = ev_[best];
        visit(v[rd_[best]++]);
        const std::size_t i = rd_[best];
        head[best] = i < v.size() && v[i].cycle < end ? v[i].cycle : INT64_MAX;
    }
}

bool EncoderBank::complete() const {
    if (!started_) return true;
    for (int c = 0; c < n(); ++c)
        if (cur_[c].active || rd_[c] < ev_[c].size()) return false;
    return true;
}

void EncoderBank::edges(int64_t c0, int64_t c1, const double* a0, const double* r0,
                        const double* a1, const double* r1, std::vector<EncoderEvent>& out) {
    begin(c0, c1, a0, r0, a1, r1);
    run_all();
    merge(INT64_MAX, [&out](const EncoderEvent& e) { out.push_back(e); });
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

    // the writes of the cycle being folded; returns the vectors after it
    void flush() {
        if (na_ != va_) out_.push_back({cyc_, PORT_A, na_});
        if (nb_ != vb_) out_.push_back({cyc_, PORT_B, nb_});
        if (ni_ != vi_) out_.push_back({cyc_, PORT_INDEX, ni_});
        va_ = na_;
        vb_ = nb_;
        vi_ = ni_;
    }
    void vectors(uint32_t& va, uint32_t& vb, uint32_t& vi) const {
        va = va_;
        vb = vb_;
        vi = vi_;
    }

private:
    int64_t cyc_ = INT64_MIN;
    uint32_t va_, vb_, vi_;  // vectors before the cycle being folded
    uint32_t na_, nb_, ni_;  // and with its events so far
    std::vector<PinEvent>& out_;
};

}  // namespace

// Flattened: run, the root solver, the Merger, merge and the fold are inlined
// into the step's solve (~25 instructions a pin event fewer on the rose). Inlining
// keeps every floating-point operation and its order (no contraction, no
// fast-math), so the same bits.
[[gnu::flatten]] void EncoderBank::extend(int64_t end, std::vector<PinEvent>& out) {
    if (!started_) return;
    // offsets below k are the cycles before end; a group closes when a later
    // offset comes, so each channel solves until one comes at or after k
    const int64_t k = end - c0_;
    for (int c = 0; c < n(); ++c) run(c, k);
    // every event before end is solved: the cycles before end are whole
    Folder fold(va_, vb_, vi_, out);
    merge(end, [&fold](const EncoderEvent& e) { fold.add(e); });
    fold.flush();
    fold.vectors(va_, vb_, vi_);
}

void EncoderBank::pin_events(int64_t c0, int64_t c1, const double* a0, const double* r0,
                             const double* a1, const double* r1, std::vector<PinEvent>& out) {
    begin(c0, c1, a0, r0, a1, r1);
    extend(INT64_MAX, out);
}

}  // namespace cosim
