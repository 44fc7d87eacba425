"""firmware.kinematics: every formula against its definition, and the plant's
and the odometry's inline arithmetic tied to it bit for bit."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from cosim import plant
from firmware import kinematics as kin
from firmware.control import common

RNG = np.random.default_rng(11)
THETAS = np.concatenate([RNG.uniform(-40, 40, 200), [0.0, math.pi / 3, -math.pi, 2 * math.pi]])
L = 0.23


def test_wheel_normals_are_the_wheel_angles():
    for th in THETAS:
        n = kin.wheel_normals(th)
        for i in range(3):
            a = th + 2 * math.pi * i / 3
            assert_allclose(n[2 * i:2 * i + 2], (math.cos(a), math.sin(a)), atol=4e-15)
            assert math.isclose(math.hypot(*n[2 * i:2 * i + 2]), 1.0, abs_tol=4e-16)


def test_P_inverse_and_transpose():
    for th in THETAS:
        P = np.array(kin.P(th, L))
        Pi = np.array(kin.P_inv(th, L))
        assert_allclose(P @ Pi, np.eye(3), atol=2e-15)
        assert_allclose(Pi @ P, np.eye(3), atol=2e-15)
        assert_allclose(P.T @ P, np.diag([1.5, 1.5, 3 * L * L]), atol=2e-15)   # ERRATA
        assert np.array_equal(np.array(kin.P_inv_T(th, L)), Pi.T)
        # the matrix form of eq. 1 as the paper prints it: rows (-sin, cos, L) of theta,
        # pi/3 - theta and pi/3 + theta
        a, b = math.pi / 3 - th, math.pi / 3 + th
        printed = [[-math.sin(th), math.cos(th), L], [-math.sin(a), -math.cos(a), L],
                   [math.sin(b), -math.cos(b), L]]
        assert_allclose(P, printed, atol=4e-15)
        assert_allclose(plant.P_matrix(th, L), P, atol=4e-15)   # the plant's matrix helper


def test_apply_functions_are_the_matrix_products():
    for th in THETAS:
        n = kin.wheel_normals(th)
        P = np.array(kin.P(th, L))
        Pi = np.array(kin.P_inv(th, L))
        q = RNG.normal(size=3)
        V = kin.rim_speeds_n(n, L, *q)
        assert V == kin.rim_speeds(th, L, *q)
        assert_allclose(V, P @ q, rtol=0, atol=1e-15 * np.abs(q).sum() * 2)
        assert_allclose(kin.pose_rate_from_wheels(th, V, L), q, atol=4e-15)   # round trip
        assert_allclose(kin.pose_rate_from_wheels_n(n, L, *V), Pi @ V, atol=4e-15)
        f = RNG.normal(size=3)
        assert_allclose(kin.PT_apply(n, L, *f), P.T @ f, atol=4e-15)
        assert_allclose(kin.P_inv_T_apply(n, L, *f), Pi.T @ f, atol=4e-15)
        assert_allclose(kin.P_inv_T_apply(n, L, *kin.PT_apply(n, L, *f)), f, atol=1e-14)
        N = np.array(n).reshape(3, 2)
        assert_allclose(kin.normal_speeds(n, *q[:2]), N @ q[:2], atol=4e-15)
        assert_allclose(kin.normals_combine(n, *f), N.T @ f, atol=4e-15)


def test_polar_transform_round_trips_and_derivatives():
    for _ in range(300):
        r, phi = RNG.uniform(0.01, 20), RNG.uniform(-math.pi, math.pi)
        x, y = kin.cartesian_from_polar(r, phi)
        r2, phi2 = kin.polar_from_cartesian(x, y)
        assert math.isclose(r2, r, rel_tol=4e-16) and math.isclose(phi2, phi, abs_tol=1e-15)
        rd, phid, rdd, phidd = RNG.normal(size=4)
        c, s = math.cos(phi), math.sin(phi)
        # Phi maps polar rates to Cartesian ones, Phi^-1 back
        xd, yd = kin.Phi_apply(c, s, r, rd, phid)
        assert_allclose(kin.polar_rates(x, y, xd, yd, r), (rd, phid), rtol=1e-13, atol=1e-13)
        assert_allclose(kin.Phi_inv_apply(c, s, r, xd, yd), (rd, phid), rtol=1e-13, atol=1e-13)
        assert_allclose(np.array(kin.Phi(r, phi)) @ (rd, phid, 1.0), (xd, yd, 1.0), atol=1e-14)
        # q'' = Phi Z'' + Gamma: central difference of (r cos phi, r sin phi) along
        # r(t) = r + rd t + rdd t^2/2, phi(t) likewise
        h = 1e-4

        def pos(t):
            return np.array(kin.cartesian_from_polar(r + rd * t + rdd * t * t / 2,
                                                     phi + phid * t + phidd * t * t / 2))
        num = (pos(h) - 2 * pos(0.0) + pos(-h)) / (h * h)
        acc = np.array(kin.Phi_apply(c, s, r, rdd, phidd)) + kin.Gamma(c, s, r, rd, phid)
        assert_allclose(acc, num, rtol=1e-5, atol=1e-5 * (1 + r))


def test_plant_uses_the_module_bit_for_bit():
    """The products the plant writes out (cosim/plant.py f) are the module's."""
    for k in range(400):
        slip = k % 2 == 1
        p = plant.PlantParams(L=RNG.uniform(0.1, 0.4), beta=0.0, friction_w=0.0,
                              friction_t=RNG.uniform(1, 8), slip=slip)
        x = RNG.normal(size=12)
        th, vx, vy, om = x[2], x[3], x[4], x[5]
        n = kin.wheel_normals(th)
        V = kin.rim_speeds_n(n, p.L, vx, vy, om)
        T = [p.friction_t * math.tanh(v / p.friction_v_eps)
             for v in kin.normal_speeds(n, vx, vy)]
        tx, ty = kin.normals_combine(n, *T)
        m, J = plant.inertia_at(0.0, p)
        u = RNG.uniform(-24, 24, 3)
        dx = plant.f(0.0, x, u, p)
        if not slip:
            assert tuple(dx[6:9]) == tuple(v / p.R for v in V)          # V = P q'
            # no rolling friction, beta = 0: F_i = alpha u_i - 0 V_i - 0
            F = [p.alpha * ui - 0.0 * vi - 0.0 for ui, vi in zip(u, V)]
            px, py, pt = kin.PT_apply(n, p.L, *F)
            assert (dx[3], dx[4], dx[5]) == ((px - tx) / m, (py - ty) / m, pt / J)
        else:
            Fmax = p.mu_traction * m * p.g / 3.0
            C = [Fmax * math.tanh(p.slip_stiffness * (w - v) / Fmax)
                 for w, v in zip(x[9:12], V)]
            px, py, pt = kin.PT_apply(n, p.L, *C)
            assert (dx[3], dx[4], dx[5]) == ((px - tx) / m, (py - ty) / m, pt / J)


def test_matrix_helpers_of_control_common():
    for th in THETAS[:20]:
        assert np.array_equal(common.P_matrix(th, L), np.array(kin.P(th, L)))
        assert np.array_equal(common.P_inv(th, L), np.array(kin.P_inv(th, L)))
    assert np.array_equal(common.Phi_matrix(2.0, 0.3), np.array(kin.Phi(2.0, 0.3)))


def test_single_precision_stays_single():
    f = np.float32
    n = kin.wheel_normals_sc(f(0.3), f(0.9))
    v3 = (f(1), f(2), f(3))
    out = (n + kin.rim_speeds_n(n, f(L), *v3) + kin.P_inv_T_apply(n, f(L), *v3)
           + kin.pose_rate_from_wheels_n(n, f(L), *v3) + kin.PT_apply(n, f(L), *v3)
           + kin.Gamma(f(0.9), f(0.3), f(2), f(0.1), f(0.2))
           + kin.Phi_apply(f(0.9), f(0.3), f(2), f(1), f(2))
           + kin.polar_rates(f(1), f(2), f(3), f(4), f(2.2)))
    assert all(type(v) is np.float32 for v in out)


@pytest.mark.parametrize("theta", [0.0, 1.0, -2.5])
def test_pose_rate_from_wheels_is_the_odometry_function(theta):
    from firmware import odometry
    assert odometry.pose_rate_from_wheels is kin.pose_rate_from_wheels
    V = (0.3, -1.1, 0.5)
    assert_allclose(kin.pose_rate_from_wheels(theta, V, L), np.array(kin.P_inv(theta, L)) @ V,
                    atol=4e-16)
