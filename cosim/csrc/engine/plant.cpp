// cosim/plant.py's f, rk4_step and step, one IEEE operation at a time in the
// Python's order (see plant.hpp).  The comments quote the Python line each
// block transcribes.
#include "plant.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace cosim {

namespace {

// _S3 = math.sqrt(3.0) / 2.0 (sqrt is correctly rounded: the same double)
const double S3 = std::sqrt(3.0) / 2.0;

// Python's math.ceil(v) as a loop count: the errors it raises for NaN and
// infinity; counts beyond 63 bits (an interval of 2**62 sub-steps) are refused
// instead of looping for ever.
int64_t ceil_count(double v) {
    if (std::isnan(v))
        throw std::domain_error("cannot convert float NaN to integer");
    if (std::isinf(v))
        throw std::overflow_error("cannot convert float infinity to integer");
    double c = std::ceil(v);
    if (!(c < 4611686018427387904.0))  // 2**62
        throw std::overflow_error("plant step: " + std::to_string(c) +
                                  " sub-steps, expected fewer than 2**62");
    return static_cast<int64_t>(c);
}

}  // namespace

void inertia_at(double t, const PlantParams& p, double& m, double& J) {
    m = p.m;
    J = p.J;
    for (const PayloadEvent& e : p.payload) {
        if (t >= e.t) {
            m = e.m;
            J = e.has_J ? e.J : p.J;
        } else {
            break;
        }
    }
}

void enter(State& x, double t, const PlantParams& p) {
    // for s in params.stall: if t >= s.t and x[8 + s.wheel] != 0.0: x[8 + s.wheel] = 0.0
    for (const WheelStall& s : p.stall)
        if (t >= s.t && x[8 + s.wheel] != 0.0) x[8 + s.wheel] = 0.0;
}

State f(double t, const State& x, const double* u, const PlantParams& p) {
    const double th = x[2], vx = x[3], vy = x[4], om = x[5];
    const double u1 = u[0], u2 = u[1], u3 = u[2];
    double m, J;
    inertia_at(t, p, m, J);
    const double L = p.L;
    const double s0 = std::sin(th), c0 = std::cos(th);
    // c1, s1 = -0.5 * c0 - _S3 * s0, -0.5 * s0 + _S3 * c0
    const double c1 = -0.5 * c0 - S3 * s0, s1 = -0.5 * s0 + S3 * c0;
    const double c2 = -0.5 * c0 + S3 * s0, s2 = -0.5 * s0 - S3 * c0;
    // V1 = -s0 * vx + c0 * vy + L * om
    const double V1 = -s0 * vx + c0 * vy + L * om;
    const double V2 = -s1 * vx + c1 * vy + L * om;
    const double V3 = -s2 * vx + c2 * vy + L * om;
    const bool coul = p.coulomb;
    const double veps = p.friction_v_eps;
    // F * sg(v): Coulomb ``(v > 0) - (v < 0)`` (an int in Python), else tanh(v / veps)
    auto fsg = [coul, veps](double F, bool F_is_int, double v) {
        if (coul) {
            double r = F * static_cast<double>((v > 0) - (v < 0));
            return (F_is_int && r == 0.0) ? 0.0 : r;  // int * int: no -0
        }
        return F * std::tanh(v / veps);
    };
    const double ft = p.friction_t;
    const bool ft_int = p.friction_t_is_int;
    const double T1 = fsg(ft, ft_int, c0 * vx + s0 * vy);
    const double T2 = fsg(ft, ft_int, c1 * vx + s1 * vy);
    const double T3 = fsg(ft, ft_int, c2 * vx + s2 * vy);
    const double tx = T1 * c0 + T2 * c1 + T3 * c2;
    const double ty = T1 * s0 + T2 * s1 + T3 * s2;
    State dx;
    dx[0] = vx;
    dx[1] = vy;
    dx[2] = om;
    const double fw = p.friction_w;
    const bool fw_int = p.friction_w_is_int;
    if (!p.slip) {
        const double a = p.alpha, b = p.beta;
        // F1 = a * u1 - b * V1 - fw * sg(V1)
        const double F1 = a * u1 - b * V1 - fsg(fw, fw_int, V1);
        const double F2 = a * u2 - b * V2 - fsg(fw, fw_int, V2);
        const double F3 = a * u3 - b * V3 - fsg(fw, fw_int, V3);
        const double ax = (-s0 * F1 - s1 * F2 - s2 * F3 - tx) / m;
        const double ay = (c0 * F1 + c1 * F2 + c2 * F3 - ty) / m;
        const double al = L * (F1 + F2 + F3) / J;
        dx[3] = ax;
        dx[4] = ay;
        dx[5] = al;
        const double R = p.R;
        dx[6] = V1 / R;
        dx[7] = V2 / R;
        dx[8] = V3 / R;
        // dx[9] = (-c0 * vx - s0 * vy) * om - s0 * ax + c0 * ay + L * al
        dx[9] = (-c0 * vx - s0 * vy) * om - s0 * ax + c0 * ay + L * al;
        dx[10] = (-c1 * vx - s1 * vy) * om - s1 * ax + c1 * ay + L * al;
        dx[11] = (-c2 * vx - s2 * vy) * om - s2 * ax + c2 * ay + L * al;
    } else {
        const double w1 = x[9], w2 = x[10], w3 = x[11];
        const double Fmax = p.mu_traction * m * p.g / 3.0;
        const double ks = p.slip_stiffness;
        // C1 = Fmax * math.tanh(ks * (w1 - V1) / Fmax)
        const double C1 = Fmax * std::tanh(ks * (w1 - V1) / Fmax);
        const double C2 = Fmax * std::tanh(ks * (w2 - V2) / Fmax);
        const double C3 = Fmax * std::tanh(ks * (w3 - V3) / Fmax);
        dx[3] = (-s0 * C1 - s1 * C2 - s2 * C3 - tx) / m;
        dx[4] = (c0 * C1 + c1 * C2 + c2 * C3 - ty) / m;
        dx[5] = L * (C1 + C2 + C3) / J;
        const double R = p.R;
        dx[6] = w1 / R;
        dx[7] = w2 / R;
        dx[8] = w3 / R;
        const double a = p.alpha, b = p.beta, mw = p.wheel_mass;
        // dx[9] = (a * u1 - b * w1 - fw * sg(w1) - C1) / mw
        dx[9] = (a * u1 - b * w1 - fsg(fw, fw_int, w1) - C1) / mw;
        dx[10] = (a * u2 - b * w2 - fsg(fw, fw_int, w2) - C2) / mw;
        dx[11] = (a * u3 - b * w3 - fsg(fw, fw_int, w3) - C3) / mw;
        for (const WheelStall& st : p.stall)
            if (t >= st.t) dx[8 + st.wheel] = 0.0;  // locked: w_i stays 0
    }
    return dx;
}

State rk4_step(const State& x, const double* u, double t, double dt, const PlantParams& p) {
    // numpy, elementwise: x + dt / 2 * k1 is x[i] + ((dt / 2) * k1[i])
    const double h2 = dt / 2.0;
    State y;
    const State k1 = f(t, x, u, p);
    for (int i = 0; i < N_STATES; ++i) y[i] = x[i] + h2 * k1[i];
    const State k2 = f(t, y, u, p);
    for (int i = 0; i < N_STATES; ++i) y[i] = x[i] + h2 * k2[i];
    const State k3 = f(t, y, u, p);
    for (int i = 0; i < N_STATES; ++i) y[i] = x[i] + dt * k3[i];
    const State k4 = f(t, y, u, p);
    // x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    const double h6 = dt / 6.0;
    for (int i = 0; i < N_STATES; ++i)
        y[i] = x[i] + h6 * (((k1[i] + 2.0 * k2[i]) + 2.0 * k3[i]) + k4[i]);
    return y;
}

State step(const State& x0, const double* u, double t, double dt, const PlantParams& p) {
    if (!(dt > 0.0))
        throw std::invalid_argument("step dt " + std::to_string(dt) + ", expected > 0 s");
    State x = x0;
    const double t_end = t + dt;
    // cuts = [t] + [b for b in params.breakpoints if t < b < t_end] + [t_end]
    auto interval = [&](double a, double b) {
        if (!p.stall.empty()) enter(x, a, p);
        const double h = b - a;
        int64_t n = 1;
        if (p.slip) {
            // max(1, math.ceil(h / params.max_substep - 1e-9))
            n = ceil_count(h / p.max_substep - 1e-9);
            if (n < 1) n = 1;
        }
        const double hs = h / static_cast<double>(n);
        double ta = a;
        for (int64_t i = 0; i < n; ++i) {
            x = rk4_step(x, u, ta, hs, p);
            ta += hs;
        }
    };
    double a = t;
    if (p.stall.empty()) {
        for (const PayloadEvent& e : p.payload) {
            if (t < e.t && e.t < t_end) {
                interval(a, e.t);
                a = e.t;
            }
        }
    } else {
        // breakpoints = sorted({payload times} | {stall times})
        std::vector<double> cuts;
        for (const PayloadEvent& e : p.payload) cuts.push_back(e.t);
        for (const WheelStall& s : p.stall) cuts.push_back(s.t);
        std::sort(cuts.begin(), cuts.end());
        cuts.erase(std::unique(cuts.begin(), cuts.end()), cuts.end());
        for (double b : cuts) {
            if (t < b && b < t_end) {
                interval(a, b);
                a = b;
            }
        }
    }
    interval(a, t_end);
    return x;
}

}  // namespace cosim
