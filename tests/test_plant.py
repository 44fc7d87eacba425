"""Plant: eq. 4 with the ERRATA friction, payload events, slip; against
analytic solutions."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from cosim import plant

FRICTIONLESS = plant.PlantParams(friction_w=0.0, friction_t=0.0)


def run(x, u, params, T, dt):
    t = 0.0
    for _ in range(int(round(T / dt))):
        x = plant.step(x, u, t, dt, params)
        t += dt
    return x


def test_P_transpose_P_is_diagonal():
    for th in np.linspace(-3, 3, 7):
        P = plant.P_matrix(th, 0.23)
        assert_allclose(P.T @ P, np.diag([1.5, 1.5, 3 * 0.23 ** 2]), atol=1e-14)


def test_matches_matrix_form_of_eq4():
    p = plant.PlantParams()
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = plant.initial_state(rng.normal(size=3), rng.normal(size=3), p)
        u = rng.uniform(-24, 24, 3)
        P = plant.P_matrix(x[2], p.L)
        B = p.beta * P.T @ P
        qdd = np.linalg.solve(np.diag([p.m, p.m, p.J]),
                              p.alpha * P.T @ u - B @ x[3:6] - plant.friction_generalized(x, p))
        assert_allclose(plant.f(0.0, x, u, p)[3:6], qdd, rtol=1e-12, atol=1e-12)


def test_friction_dissipates():
    # consistent ERRATA form: fbar . q' >= 0 (friction never pushes along the motion)
    p = plant.PlantParams(friction_model="coulomb")
    rng = np.random.default_rng(4)
    for _ in range(200):
        x = plant.initial_state(rng.normal(size=3), rng.normal(size=3), p)
        assert plant.friction_generalized(x, p) @ x[3:6] >= 0.0


def test_free_deceleration_viscous_only():
    p = FRICTIONLESS
    v0 = np.array([0.5, -0.3])
    x = plant.initial_state((0.2, 0.1, 0.4), (v0[0], v0[1], 0.0), p)
    T = 2.0
    x = run(x, np.zeros(3), p, T, 1e-3)
    k = 1.5 * p.beta / p.m
    assert_allclose(x[3:5], v0 * math.exp(-k * T), rtol=1e-9)
    assert_allclose(x[0:2], np.array([0.2, 0.1]) + v0 / k * (1 - math.exp(-k * T)), rtol=1e-9)
    assert_allclose(x[2], 0.4, atol=1e-12)


def test_pure_rotation_under_equal_voltages():
    p = FRICTIONLESS
    U0 = 10.0
    x = plant.initial_state(params=p)
    T = 0.8
    x = run(x, np.full(3, U0), p, T, 1e-3)
    k = 3 * p.L ** 2 * p.beta / p.J
    w_inf = p.alpha * U0 / (p.L * p.beta)
    assert_allclose(x[5], w_inf * (1 - math.exp(-k * T)), rtol=1e-9)
    assert_allclose(x[2], w_inf * (T - (1 - math.exp(-k * T)) / k), rtol=1e-9)
    assert_allclose(x[0:2], 0.0, atol=1e-12)
    # encoders: each wheel turned by L theta / R
    assert_allclose(plant.wheel_angles(x), p.L * x[2] / p.R, rtol=1e-9)
    assert_allclose(plant.wheel_speed(x), p.L * x[5], rtol=1e-9)


def test_coulomb_rolling_friction_decelerates_rotation_linearly():
    p = plant.PlantParams(beta=0.0, friction_w=5.0, friction_t=5.0, friction_model="coulomb")
    w0 = 2.0
    x = plant.initial_state(pose_rate=(0.0, 0.0, w0), params=p)
    T = 0.05   # stops at w0 J / (3 L F_W) = 0.54 s
    x = run(x, np.zeros(3), p, T, 1e-3)
    assert_allclose(x[5], w0 - 3 * p.L * p.friction_w / p.J * T, rtol=1e-12)


def test_payload_event_splits_step_exactly():
    t_e = 0.5015   # not on the 1 ms grid
    p = plant.PlantParams(friction_w=0.0, friction_t=0.0,
                          payload=(plant.PayloadEvent(0.0, 41.0), plant.PayloadEvent(t_e, 35.0)))
    assert plant.inertia_at(0.0, p) == (41.0, 0.93)
    assert plant.inertia_at(t_e, p) == (35.0, 0.93)
    x = plant.initial_state(pose_rate=(1.0, 0.0, 0.0), params=p)
    T = 1.0
    x = run(x, np.zeros(3), p, T, 1e-3)
    k1, k2 = 1.5 * p.beta / 41.0, 1.5 * p.beta / 35.0
    assert_allclose(x[3], math.exp(-k1 * t_e - k2 * (T - t_e)), rtol=1e-9)


def test_solve_ivp_path_agrees_with_rk4():
    p = plant.PlantParams(payload=(plant.PayloadEvent(0.3, 41.0),))
    x0 = plant.initial_state((1.0, 0.0, 0.0), (0.1, 0.2, 0.3), p)
    u = np.array([12.0, -5.0, 3.0])
    t, xs = plant.simulate(x0, lambda t, x: u, (0.0, 1.0), p, t_eval=[0.5, 1.0])
    assert_allclose(t, [0.5, 1.0])
    xr = run(x0, u, p, 1.0, 1e-3)
    assert_allclose(xs[-1], xr, rtol=1e-6, atol=1e-8)


def test_wheel_speed_state_stays_on_ground_speed_without_slip():
    p = plant.PlantParams()
    x = plant.initial_state((0, 0, 0.2), (0.1, -0.2, 0.5), p)
    x = run(x, np.array([20.0, -10.0, 5.0]), p, 1.0, 1e-3)
    assert_allclose(plant.wheel_speed(x), plant.ground_wheel_speed(x, p), rtol=1e-8, atol=1e-10)


def test_stiff_traction_approaches_no_slip():
    u = np.array([10.0, -4.0, 6.0])
    p0 = plant.PlantParams()
    ps = plant.PlantParams(slip=True, mu_traction=5.0, slip_stiffness=5000.0, wheel_mass=0.05,
                           max_substep=2e-5)
    x0 = plant.initial_state(params=p0)
    a = run(x0, u, p0, 0.5, 1e-3)
    b = run(x0, u, ps, 0.5, 1e-3)
    assert_allclose(b[3:6], a[3:6], rtol=0.02, atol=2e-3)


def test_slip_under_traction_limit():
    # 100 V on a wheel with a traction limit of 0.05 m g / 3 ~ 5.7 N: the wheel
    # spins up faster than the ground moves; the encoder sees the wheel.
    p = plant.PlantParams(slip=True, mu_traction=0.05)
    x = plant.initial_state(params=p)
    x = run(x, np.array([100.0, 0.0, 0.0]), p, 0.5, 1e-3)
    w, V = plant.wheel_speed(x)[0], plant.ground_wheel_speed(x, p)[0]
    assert w > 2 * V > 0
    assert plant.wheel_angles(x)[0] > 0
    # traction bounded: body acceleration cannot exceed the three traction limits
    Fmax = p.mu_traction * p.m * p.g / 3
    acc = plant.f(0.5, x, np.array([100.0, 0, 0]), p)[3:5]
    assert np.hypot(*acc) <= (Fmax + 2 * p.friction_t) / p.m + 1e-12


def test_params_validation_messages():
    with pytest.raises(ValueError, match=r"PlantParams\.m = -1\.0, expected a number > 0"):
        plant.PlantParams(m=-1.0)
    with pytest.raises(ValueError, match=r"friction_model = 'viscous', expected 'tanh' or 'coulomb'"):
        plant.PlantParams(friction_model="viscous")
    with pytest.raises(ValueError, match=r"payload times \[2\.0, 1\.0\], expected sorted"):
        plant.PlantParams(payload=(plant.PayloadEvent(2.0, 40.0), plant.PayloadEvent(1.0, 40.0)))
    with pytest.raises(ValueError, match=r"step dt 0\.0, expected > 0 s"):
        plant.step(plant.initial_state(), np.zeros(3), 0.0, 0.0, plant.PlantParams())


def test_stalled_wheel_locks_and_the_robot_slides_over_it():
    # wheel 1 locks at 0.2 s: from then on its angle and rim speed hold, and
    # the ground drags on it: with the motors off the robot comes to rest sooner
    # than when it coasts on three free wheels
    stall = plant.WheelStall(0.2, 1)
    p = plant.PlantParams(slip=True, stall=(stall,))
    free = plant.PlantParams(slip=True)
    u = np.array([60.0, -30.0, -30.0])
    x = plant.initial_state(params=p)
    xf = x.copy()
    for k in range(200):                       # 0.2 s, the last step ends on the stall
        x = plant.step(x, u, k * 1e-3, 1e-3, p)
        xf = plant.step(xf, u, k * 1e-3, 1e-3, free)
    assert np.array_equal(x, xf)               # nothing changes before the stall
    assert plant.wheel_speed(x)[0] > 0.1
    psi = plant.wheel_angles(x)[0]
    v_before = np.hypot(*x[3:5])
    for k in range(200, 300):
        x = plant.step(x, np.zeros(3), k * 1e-3, 1e-3, p)
        xf = plant.step(xf, np.zeros(3), k * 1e-3, 1e-3, free)
        assert plant.wheel_speed(x)[0] == 0.0
        assert plant.wheel_angles(x)[0] == psi
    assert np.hypot(*x[3:5]) < 0.6 * np.hypot(*xf[3:5]) < 0.6 * v_before
    # a step that contains the stall instant: the same jump at the cut
    y = plant.initial_state(params=p)
    y[9] = 0.3
    z = plant.step(y, u, 0.1995, 1e-3, p)
    assert z[9] == 0.0
    # the continuous (solve_ivp) path restarts there too
    t, xs = plant.simulate(plant.initial_state(params=p), lambda t, x: u, (0.0, 0.3), p,
                           t_eval=np.linspace(0.0, 0.3, 31))
    assert np.all(xs[t >= 0.2, 9] == 0.0) and xs[t < 0.2, 9][-1] > 0.1


def test_stall_validation_messages():
    with pytest.raises(ValueError, match=r"stall needs slip = True"):
        plant.PlantParams(stall=(plant.WheelStall(1.0, 1),))
    with pytest.raises(ValueError, match=r"stall wheel 4, expected 1, 2 or 3"):
        plant.WheelStall(1.0, 4)
    with pytest.raises(ValueError, match=r"stall time -1.0, expected a finite number >= 0 s"):
        plant.WheelStall(-1.0, 1)
