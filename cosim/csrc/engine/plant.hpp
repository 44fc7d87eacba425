// The robot plant of cosim/plant.py in C++: f(t, x, u, params), one RK4 step and
// the breakpoint/sub-step splitting of cosim.plant.step, bit-identical to the
// Python reference.
//
// cosim/plant.py is the reference (model, state table, units: read its module
// docstring); this is a transcription for the co-simulation's hot loop.  Every
// floating-point expression keeps the Python's operation order, one IEEE
// operation at a time (the build compiles with -ffp-contract=off and without
// fast-math), and calls the same libm functions (std::sin/cos/tanh are glibc's,
// as Python's math module).  No Python in here: the bindings are in
// bind_plant.cpp.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

namespace cosim {

//! Number of plant states; layout as cosim.plant.STATE_LABELS.
constexpr int N_STATES = 12;
using State = std::array<double, N_STATES>;

//! cosim.plant.PayloadEvent: from time ``t`` (s) on, mass ``m`` (kg) and, if
//! ``has_J``, inertia ``J`` (kg m^2), else the nominal PlantParams::J.
struct PayloadEvent {
    double t;
    double m;
    double J;
    bool has_J;
};

//! cosim.plant.WheelStall: from time ``t`` (s) on, wheel ``wheel`` (1..3) is
//! locked (its rim speed 0).
struct WheelStall {
    double t;
    int wheel;
};

//! The fields of cosim.plant.PlantParams the dynamics use (SI units).  The
//! Python dataclass validates them; nothing is checked again here.
struct PlantParams {
    double L = 0.23;
    double R = 0.0508;
    double m = 35.0;
    double J = 0.93;
    double alpha = 0.757;
    double beta = 25.74;
    double friction_w = 5.0;
    double friction_t = 5.0;
    //! true: Coulomb sign law ``(v > 0) - (v < 0)``; false: ``tanh(v / friction_v_eps)``
    bool coulomb = false;
    double friction_v_eps = 0.01;
    //! sorted by time; their times are the breakpoints of step()
    std::vector<PayloadEvent> payload;
    double g = 9.81;
    bool slip = false;
    double mu_traction = 0.6;
    double wheel_mass = 0.5;
    double slip_stiffness = 500.0;
    double max_substep = 2.5e-4;
    //! needs ``slip`` (the dataclass checks it)
    std::vector<WheelStall> stall;
    //! The friction magnitude was a Python int.  Under the Coulomb law Python
    //! then multiplies two ints, ``5 * -1 == -5`` (exact, as the double
    //! product) but ``0 * -1 == 0``, a +0.0 where the double product is -0.0.
    bool friction_w_is_int = false;
    bool friction_t_is_int = false;
};

//! cosim.plant.inertia_at: mass (kg) and inertia (kg m^2) in force at ``t`` (s).
void inertia_at(double t, const PlantParams& p, double& m, double& J);

//! cosim.plant.enter: zero the rim speed of every wheel stalled by ``t`` (s).
void enter(State& x, double t, const PlantParams& p);

//! cosim.plant.f: the state derivative at ``x`` under the voltages ``u[0..2]`` (V).
State f(double t, const State& x, const double* u, const PlantParams& p);

//! cosim.plant.rk4_step: one classical RK4 step of ``dt`` (s), payload of ``t``.
State rk4_step(const State& x, const double* u, double t, double dt, const PlantParams& p);

//! cosim.plant.step: from ``t`` to ``t + dt`` (s), split exactly at payload
//! events and wheel stalls and, with slip, into sub-steps of at most ``max_substep``.
//! Throws std::invalid_argument unless ``dt > 0``, std::domain_error /
//! std::overflow_error where Python's ``math.ceil`` of the sub-step count
//! would raise (NaN / infinite interval) or the count would not fit 63 bits.
State step(const State& x, const double* u, double t, double dt, const PlantParams& p);

//! cosim.plant.wheel_angles: the wheel angles psi_1..3 (rad), states 6..8.
inline const double* wheel_angles(const State& x) { return x.data() + 6; }

//! cosim.plant.wheel_speed: the wheel rim speeds w_1..3 (m/s), states 9..11.
inline const double* wheel_speed(const State& x) { return x.data() + 9; }

}  // namespace cosim
