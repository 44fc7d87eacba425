"""Dead reckoning against the plant's true pose (cosim.plant; no hardware)."""

import math

import numpy as np
import pytest

from cosim import plant
from firmware.control.common import P_inv
from firmware.cost import CostMeter
from firmware.odometry import (Odometry, OdometryParams, VelocityEstimator,
                               pose_rate_from_wheels)

PP = plant.PlantParams()
OP = OdometryParams(L=PP.L, R=PP.R, counts_per_rev=2000, gear_ratio=20.0)


def counts_of(x):
    """What an ideal x4 decoder reads: floor of the scaled wheel angle (cosim.encoder)."""
    return [math.floor(a / OP.rad_per_count) for a in plant.wheel_angles(x)]


def run_plant(u, pose0, seconds, dt=1e-3):
    x = plant.initial_state(pose0, params=PP)
    xs = [x]
    for k in range(round(seconds / dt)):
        x = plant.step(x, np.asarray(u, float), k * dt, dt, PP)
        xs.append(x)
    return xs


@pytest.fixture(scope="module")
def motion():
    # translation + rotation (about 1.2 rad/s) from a non-zero pose
    return run_plant((30.0, -12.0, 18.0), (1.0, 2.0, 0.3), 3.0)


def test_pinv_closed_form_matches_control_common():
    for th in (-2.0, 0.0, 0.7, 3.0):
        V = (0.3, -1.1, 0.5)
        assert np.allclose(pose_rate_from_wheels(th, V, OP.L), P_inv(th, OP.L) @ V)


def test_dead_reckoning_tracks_true_pose(motion):
    xs = motion
    odo = Odometry(OP, xs[0][:3], counts0=counts_of(xs[0]))
    err = 0.0
    for x in xs[1:]:
        pose = odo.update(counts_of(x))
        err = max(err, math.hypot(pose[0] - x[0], pose[1] - x[1]))
    true = xs[-1]
    assert abs(true[2] - xs[0][2]) > 1.0                  # it really turned
    assert math.hypot(true[0] - xs[0][0], true[1] - xs[0][1]) > 0.3
    # quantisation: 1 count = 8 um of rim travel; a few counts of drift over 3 s
    assert err < 2e-4
    assert abs(odo.theta - true[2]) < 3 * OP.m_per_count / OP.L


def test_midpoint_beats_euler_and_matches_arc(motion):
    xs = motion
    res = {}
    for integ in ("midpoint", "arc", "euler"):
        odo = Odometry(OP, xs[0][:3], counts0=counts_of(xs[0]), integration=integ)
        for x in xs[1:]:
            odo.update(counts_of(x))
        res[integ] = math.hypot(odo.x - xs[-1][0], odo.y - xs[-1][1])
    assert res["midpoint"] < res["euler"] / 5
    assert res["arc"] < 2e-4


def test_counter_wraparound_and_first_update():
    odo = Odometry(OP)
    assert odo.update((2**31 - 2, 0, 0)) == (0.0, 0.0, 0.0)     # first sample: reference
    odo.update((-(2**31) + 2, 0, 0))                            # +4 counts across the wrap
    assert odo.last_delta == (4, 0, 0)
    assert odo.theta == pytest.approx(4 * OP.m_per_count / (3 * OP.L))


def test_velocity_estimates(motion):
    xs = motion
    dt = 1e-3
    est = VelocityEstimator(OP, dt)
    lp = VelocityEstimator(OP, dt, tau=0.01)
    prev = counts_of(xs[0])
    errs, errs_lp = [], []
    for k, x in enumerate(xs[1:], 1):
        c = counts_of(x)
        d = [a - b for a, b in zip(c, prev)]
        prev = c
        v = est.update(d)
        vl = lp.update(d)
        # the period average is the speed at the middle of the period
        mid = 0.5 * (plant.wheel_speed(xs[k - 1]) + plant.wheel_speed(x))
        if k > 200:
            errs.append(np.max(np.abs(np.array(v) - mid)))
            errs_lp.append(np.max(np.abs(np.array(vl) - plant.wheel_speed(x))))
    assert max(errs) <= OP.m_per_count / dt * 1.01            # one count per period
    assert np.mean(errs_lp) < np.mean(errs)                    # the low-pass smooths


def test_capture_velocity_at_low_speed():
    clock = 50_000_000
    est = VelocityEstimator(OP, 1e-3, method="capture", clock_hz=clock, upps=2, ccps=4)
    # 4 counts every 10 ms: period in capture ticks of clock/16
    period = round(10e-3 * clock / 16)
    v = est.update((1, 0, -1), (period, period, period), (10, 10, 10))
    true = 4 * OP.m_per_count / 10e-3
    assert v[0] == pytest.approx(true) and v[2] == pytest.approx(-true)
    # no event for longer than the last period: the elapsed time bounds the speed
    v = est.update((0, 0, 0), (period, period, period), (2 * period, 0, 0xFFFF))
    assert v[0] == pytest.approx(true / 2) and v[2] == 0.0
    with pytest.raises(ValueError, match=r"needs cap_period and cap_timer"):
        est.update((0, 0, 0))
    # the time-multiplexed QEP's prescaler counts steps of 3 clocks: a tick is 3x longer
    tdm = VelocityEstimator(OP, 1e-3, method="capture", clock_hz=clock, upps=2, ccps=4,
                            qep_step=3)
    v = tdm.update((1, 0, -1), (period, period, period), (10, 10, 10))
    assert v[0] == pytest.approx(true / 3)
    with pytest.raises(ValueError, match=r"velocity method 'x', expected one of"):
        VelocityEstimator(OP, 1e-3, method="x")


def test_cost_is_charged():
    m = CostMeter()
    odo = Odometry(OP, meter=m)
    odo.update((0, 0, 0))
    c = m.take()
    assert 600 < c < 1100                       # sinf + cosf + ~40 FP ops
