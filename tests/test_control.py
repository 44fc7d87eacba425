"""Controllers: Lyapunov identity of the adaptive law, convergence, bounded
estimates under the e-modification, baselines, float32, interface."""

import dataclasses
import math
import re

import numpy as np
import pytest
from numpy.testing import assert_allclose

from cosim import plant
from firmware import trajectory as tr
from firmware.control import (REGISTRY, AdaptiveGains, Measurement, ModelParams,
                              make_controller)
from firmware.control.adaptive import literal_law, lyapunov_V2, lyapunov_V2_dot
from firmware.control.common import P_matrix


def meas_of(x):
    return Measurement(x[0:3], x[3:6], plant.wheel_speed(x))


def closed_loop(ctrl, params, x0, T, dt):
    """Sampled loop, ZOH; returns times, states, outputs."""
    x = x0
    xs, outs = [], []
    n = int(round(T / dt))
    for k in range(n):
        t = k * dt
        out = ctrl.update(meas_of(x), t)
        x = plant.step(x, out.U, t, dt, params)
        xs.append(x)
        outs.append(out)
    return np.arange(1, n + 1) * dt, np.array(xs), outs


def pos_err(ctrl, t, xs):
    ref = ctrl.reference.at(t)
    return np.hypot(xs[:, 0] - ref.pose[0], xs[:, 1] - ref.pose[1])


# ---------------------------------------------------------------------------
# Lyapunov identity (ERRATA): numerical dV2/dt of the continuous closed loop
# ---------------------------------------------------------------------------

def _polar(x):
    X, Y, th, vx, vy, om = x[:6]
    r = math.hypot(X, Y)
    Z = np.array([r, math.atan2(Y, X), th])
    Zdot = np.array([(X * vx + Y * vy) / r, (X * vy - Y * vx) / r ** 2, om])
    return Z, Zdot


def _errors(x, t, ref, gains):
    Z, Zdot = _polar(x)
    s = ref.at(t)
    Ze = Z - s.Zd
    eta = Zdot + np.asarray(gains.k1) * Ze - s.dZd
    return Ze, eta


def _closed_loop_rhs(x, est, t, ref, gains, model, p, law=literal_law):
    Z, Zdot = _polar(x)
    s = ref.at(t)
    U, est_dot, _, _ = law(Z, Zdot, x[0:3], x[3:6], s.Zd, s.dZd, s.ddZd, est, gains, model)
    return plant.f(t, x, U, p), np.asarray(est_dot)


def _printed_W_law(Z, Zdot, pose, rate, Zd, dZd, ddZd, est, gains, model, dtype=np.float64):
    """The law with the paper's printed (wrong) W."""
    U, est_dot, Ze, eta = literal_law(Z, Zdot, pose, rate, Zd, dZd, ddZd, est, gains, model)
    r, phi = Z[0], Z[1]
    rd, phid = Zdot[0], Zdot[1]
    c, s = math.cos(phi), math.sin(phi)
    G1 = -2 * rd * phid * s - r * phid ** 2 * c
    G2 = 2 * rd * phid * c - r * phid ** 2 * s
    W_ok = eta[0] * (c * G1 + s * G2) + eta[1] * (-s * G1 + c * G2) / r
    W_pr = G1 * (eta[0] * c + eta[1] * s) + G2 * (eta[0] * s + eta[1] * r * c)
    est_dot = list(est_dot)
    est_dot[0] += gains.lambda_m * (W_ok - W_pr)
    return U, est_dot, Ze, eta


def _random_case(rng, emod):
    m, J = rng.uniform(20, 50), rng.uniform(0.5, 2.0)
    model = ModelParams(alpha=rng.uniform(0.5, 1.0), beta=rng.uniform(10, 40),
                        L=rng.uniform(0.15, 0.3))
    p = plant.PlantParams(m=m, J=J, alpha=model.alpha, beta=model.beta, L=model.L,
                          friction_w=rng.uniform(0, 8), friction_t=rng.uniform(0, 8),
                          friction_model="tanh", friction_v_eps=0.3)
    gains = AdaptiveGains(k1=rng.uniform(0.5, 3, 3), k2=rng.uniform(5, 50, 3),
                          lambda_m=rng.uniform(0.1, 5), lambda_J=rng.uniform(0.1, 5),
                          lambda_c=rng.uniform(0.1, 5), boundary_layer=rng.uniform(0.5, 2.0),
                          emod_tau=rng.uniform(0.1, 1.0) if emod else 0.0)
    ref = tr.rose(rng.uniform(2, 4), rng.uniform(0.2, 1.5), rng.uniform(0.3, 3),
                  phi_rate=rng.uniform(-0.5, 0.5), phi0=rng.uniform(-1, 1),
                  theta=rng.uniform(-1, 1))
    t = rng.uniform(0, 10)
    zd = ref.at(t).Zd
    r, ph = zd[0] + rng.uniform(-0.5, 0.5), zd[1] + rng.uniform(-0.5, 0.5)
    x = plant.initial_state((r * math.cos(ph), r * math.sin(ph), rng.uniform(-2, 2)),
                            rng.uniform(-1, 1, 3), p)
    est = np.array([rng.uniform(20, 50), rng.uniform(0.5, 2), rng.uniform(0, 3)])
    return m, J, model, p, gains, ref, t, x, est


def _identity_residual(seed, emod, law=literal_law):
    rng = np.random.default_rng(seed)
    m, J, model, p, gains, ref, t, x, est = _random_case(rng, emod)
    c = 1.0
    xdot, est_dot = _closed_loop_rhs(x, est, t, ref, gains, model, p, law)

    def V(h):
        Ze, eta = _errors(x + h * xdot, t + h, ref, gains)
        return lyapunov_V2(Ze, eta, est + h * est_dot, m, J, c, gains)

    h = 1e-6
    numeric = (V(h) - V(-h)) / (2 * h)
    Ze, eta = _errors(x, t, ref, gains)
    Z, _ = _polar(x)
    phi, r = Z[1], Z[0]
    Phi_inv = np.array([[math.cos(phi), math.sin(phi), 0],
                        [-math.sin(phi) / r, math.cos(phi) / r, 0], [0, 0, 1]])
    g = Phi_inv @ plant.friction_generalized(x, p)
    analytic = lyapunov_V2_dot(Ze, eta, est, m, J, c, g, gains)
    return numeric, analytic


@pytest.mark.parametrize("emod", [False, True])
@pytest.mark.parametrize("seed", range(8))
def test_lyapunov_identity(seed, emod):
    numeric, analytic = _identity_residual(seed, emod)
    assert_allclose(numeric, analytic, rtol=1e-5, atol=1e-6 * (1 + abs(analytic)))


def test_lyapunov_identity_fails_with_printed_W():
    # the check has teeth: the paper's W (eq. 16) breaks the identity
    bad = [abs(n - a) / (1 + abs(a))
           for n, a in (_identity_residual(s, False, _printed_W_law) for s in range(8))]
    assert max(bad) > 1e-2


# ---------------------------------------------------------------------------
# closed-loop behaviour
# ---------------------------------------------------------------------------

def test_adaptive_converges_on_limacon():
    # exact model, no friction, true m = 41 kg vs m_hat(0) = 35 kg, start 0.3 m off
    p = plant.PlantParams(m=41.0, friction_w=0.0, friction_t=0.0)
    ref = tr.limacon()
    ctrl = make_controller("adaptive", ref, 2e-3, 200.0, k1=(2, 2, 2))
    x0 = plant.initial_state((3.2, 0.0, math.pi / 2 - 0.3), params=p)
    t, xs, outs = closed_loop(ctrl, p, x0, 12.0, 2e-3)
    e = pos_err(ctrl, t, xs)
    assert e[0] > 0.25
    assert e[-1] < 0.01
    assert np.max(e[t > 8]) < 0.02
    th_e = xs[:, 2] - math.pi / 2
    assert abs(th_e[-1]) < 0.01


def test_emodification_bounds_estimates():
    # persistent error (friction) makes c_hat grow without bound under law 19;
    # under 23: c_hat' = lambda_c |eta|_2 (|eta|_1/|eta|_2 - tau c_hat) keeps c_hat <= sqrt(3)/tau
    p = plant.PlantParams(friction_w=15.0, friction_t=15.0)
    ref = tr.limacon()
    x0 = plant.initial_state((3.5, 0.0, math.pi / 2), params=p)
    runs = {}
    for tau in (0.0, 1.0):
        ctrl = make_controller("adaptive", ref, 2e-3, 200.0, lambda_c=20.0, emod_tau=tau)
        _, _, outs = closed_loop(ctrl, p, x0, 6.0, 2e-3)
        runs[tau] = np.array([[o.diag.m_hat, o.diag.J_hat, o.diag.c_hat] for o in outs])
    lit, em = runs[0.0], runs[1.0]
    assert np.all(np.diff(lit[:, 2]) >= 0)            # law 19 is monotone
    assert np.max(em[:, 2]) <= math.sqrt(3) / 1.0 + 1e-6
    assert lit[-1, 2] > 2 * em[-1, 2]
    assert np.all(np.isfinite(em)) and np.all(np.abs(em[:, :2]) < 100)


@pytest.mark.parametrize("name", ["polar", "cartesian"])
def test_baseline_tracks_reference(name):
    p = plant.PlantParams()
    ref = tr.limacon()
    ctrl = make_controller(name, ref, 2e-3, 48.0)
    x0 = plant.initial_state((3.3, 0.0, math.pi / 2 + 0.2), params=p)
    t, xs, _ = closed_loop(ctrl, p, x0, 10.0, 2e-3)
    e = pos_err(ctrl, t, xs)
    assert e[0] > 0.15
    assert np.max(e[t > 6]) < 0.06
    assert np.max(np.abs(xs[t > 6, 2] - math.pi / 2)) < 0.05


@pytest.mark.parametrize("name", ["adaptive", "polar", "cartesian", "improved"])
def test_float32_agrees_with_float64(name):
    """Stated tolerance: one evaluation agrees to 1e-4 V relative to the
    voltage scale; a 3 s closed loop to 1 mm in position."""
    p = plant.PlantParams()
    ref = tr.limacon()
    x0 = plant.initial_state((3.3, 0.1, 1.4), (0.05, 0.3, 0.01), p)
    c64 = make_controller(name, ref, 2e-3, 48.0)
    c32 = make_controller(name, ref, 2e-3, 48.0, float32=True)
    o64, o32 = c64.update(meas_of(x0), 0.3), c32.update(meas_of(x0), 0.3)
    # every output and state value is single precision (tuples of numpy.float32)
    assert all(type(v) is np.float32 for v in o32.U + o32.U_demand + c32.state)
    assert all(type(v) is float for v in o64.U + o64.U_demand + c64.state)
    scale = np.max(np.abs(o64.U_demand))
    assert_allclose(o32.U_demand, o64.U_demand, atol=1e-4 * scale)
    c64.reset(), c32.reset()
    _, x64, _ = closed_loop(c64, p, x0, 3.0, 2e-3)
    _, x32, _ = closed_loop(c32, p, x0, 3.0, 2e-3)
    assert np.max(np.hypot(*(x64[:, :2] - x32[:, :2]).T)) < 1e-3


# ---------------------------------------------------------------------------
# interface and defined behaviour
# ---------------------------------------------------------------------------

def test_saturation_and_diagnostics():
    ref = tr.limacon()
    ctrl = make_controller("adaptive", ref, 1e-3, 24.0)
    x = plant.initial_state((1.0, 0.0, 0.0))
    out = ctrl.update(meas_of(x), 0.0)
    assert np.max(np.abs(out.U_demand)) > 24.0          # the 5.1 start asks for more
    assert_allclose(out.U, np.clip(out.U_demand, -24, 24))
    d = out.diag
    assert (d.m_hat, d.J_hat, d.c_hat) == (35.0, 0.93, 1.0)
    assert_allclose(d.Zd, ref.at(0.0).Zd)
    assert_allclose(d.Ze, [1.0 - 3.5, 0.0, -math.pi / 2])
    assert_allclose(d.ref_pose, [3.5, 0.0, math.pi / 2])
    # estimates advanced by forward Euler; reset restores them
    assert ctrl.state[0] != 35.0
    ctrl.reset()
    assert_allclose(ctrl.state, [35.0, 0.93, 1.0])


def test_demand_matches_eq13_by_hand():
    # at rest, on the reference radius: U = (P^T)^-1/alpha (B q' + Phi[Mh Zd'' - (K2 + Mh K1) eta - c sat])
    ref = tr.fixed_point(1.0, 0.0, 0.0)
    ctrl = make_controller("adaptive", ref, 1e-3, 1000.0, boundary_layer=0.0)
    x = plant.initial_state((1.2, 0.0, 0.0))
    out = ctrl.update(meas_of(x), 0.0)
    eta_r = 0.2                                         # K1 Ze, Ze_r = 0.2 m
    Fr = -(30 + 35 * 1) * eta_r - 1.0                   # radial force, N
    F = np.array([Fr, 0.0, 0.0])                        # phi = 0: Phi = I
    U = np.linalg.solve(P_matrix(0.0, 0.23).T, F) / 0.757
    assert_allclose(out.U_demand, U, rtol=1e-12, atol=1e-12)


def test_r_below_eps_is_clamped():
    ref = tr.fixed_point(1.0, 0.7, 0.0)
    ctrl = make_controller("adaptive", ref, 1e-3, 24.0, r_eps=0.01)
    x = plant.initial_state((0.002, 0.001, 0.0), (0.1, 0.0, 0.0))
    out = ctrl.update(meas_of(x), 0.0)
    assert out.diag.r_clamped
    assert_allclose(out.diag.Z[:2], [0.01, 0.7])        # r = r_eps, phi held (first: phi_d)
    assert np.all(np.isfinite(out.U))
    x = plant.initial_state((0.3, 0.3, 0.0))
    out = ctrl.update(meas_of(x), 0.001)
    assert not out.diag.r_clamped
    assert_allclose(out.diag.Z[1], math.pi / 4)


def test_phi_is_unwrapped_continuously():
    ref = tr.fixed_point(1.0, 3.0, 0.0)
    ctrl = make_controller("polar", ref, 1e-3, 24.0)
    for k, ang in enumerate(np.linspace(3.0, 3.6, 7)):      # crosses +pi
        out = ctrl.update(Measurement((math.cos(ang), math.sin(ang), 0.0), (0, 0, 0), (0, 0, 0)),
                          k * 1e-3)
        assert_allclose(out.diag.Z[1], ang, atol=1e-12)


def test_factory_errors():
    ref = tr.limacon()
    assert {"adaptive", "cartesian", "improved", "polar"} <= set(REGISTRY)
    with pytest.raises(ValueError, match=r"controller 'pid', expected one of "
                                         + re.escape(str(sorted(REGISTRY)))):
        make_controller("pid", ref, 1e-3, 24.0)
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['k3'\] for controller 'adaptive'"):
        make_controller("adaptive", ref, 1e-3, 24.0, k3=(1, 1, 1))
    with pytest.raises(ValueError, match=r"u_max = -1\.0, expected a voltage limit > 0 V"):
        make_controller("polar", ref, 1e-3, -1.0)
    with pytest.raises(ValueError, match=r"AdaptiveGains\.variant = 'redesigned', expected one of \['literal', 'paper'\]"):
        make_controller("adaptive", ref, 1e-3, 24.0, variant="redesigned")
    g = AdaptiveGains(lambda_m=0.5)
    c = make_controller("adaptive", ref, 1e-3, 24.0, gains=g, lambda_J=0.1)
    assert (c.gains.lambda_m, c.gains.lambda_J) == (0.5, 0.1)
    assert dataclasses.is_dataclass(c.gains)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.gains.lambda_m = 1.0
