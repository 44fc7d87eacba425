"""The redesigned adaptive law (firmware/control/improved.py), the sampled-loop
bound it is designed against, and the implementation-faithful sampled mode.

Tolerances come from measured runs (docs/controller.md), with margins of
~2-5x, not tuned to pass.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cosim.metrics import errors
from cosim.sampled import SampledLoop, run_case_sampled
from cosim.scenario import ScenarioError, load_scenario, parse_scenario
from firmware.control import (ControlOutput, Controller, Diagnostics, ImprovedGains,
                              make_controller, sampled_gain_bound)
from firmware.control.common import P_inv

import tomllib


# ---------------------------------------------------------------- the bound

def test_bound_closed_form_and_latency():
    assert sampled_gain_bound(35.0, 1e-3) == pytest.approx(70000.0, rel=1e-6)
    assert sampled_gain_bound(0.93, 1e-3) == pytest.approx(1860.0, rel=1e-6)
    g122 = sampled_gain_bound(0.93, 1e-3, 122e-6)
    assert g122 == pytest.approx(1524.7, rel=1e-3)
    assert sampled_gain_bound(0.93, 1e-3, 1e-3) == pytest.approx(770.4, rel=1e-3)
    with pytest.raises(ValueError, match=r"expected mass, T > 0"):
        sampled_gain_bound(0.93, 1e-3, 2e-3)


class _YawRateLoop(Controller):
    """Pure yaw-rate feedback tau = -G omega_hat (the channel the bound is for)."""
    name = "yaw"

    def __init__(self, reference, dt, u_max, *, G, L=0.23, alpha=0.757):
        self.G, self.L, self.alpha = G, L, alpha
        super().__init__(reference, dt, u_max)

    def _initial_state(self):
        return np.zeros(1)

    def law(self, meas, t, state):
        tau = -self.G * float(meas.pose_rate[2])
        Ud = P_inv(float(meas.pose[2]), self.L).T @ np.array([0.0, 0.0, tau]) / self.alpha
        U = np.clip(Ud, -self.u_max, self.u_max)
        nan3 = np.full(3, np.nan)
        diag = Diagnostics(np.nan, np.nan, np.nan, nan3, nan3, nan3, nan3, nan3, nan3)
        return ControlOutput(U, Ud, diag), np.zeros(1)


def _yaw_run(G, n=400):
    sc = load_scenario("rose4")
    plant = dataclasses.replace(sc.plant, friction_w=0.0, friction_t=0.0, beta=0.0)
    # a wide (simulation-only) drive keeps the loop linear: with 24 V the yaw
    # torque saturates at 12.5 N m, below one count of yaw-rate resolution x G
    hw = dataclasses.replace(sc.hardware, u_max=3000.0)
    sc = dataclasses.replace(sc, plant=plant, hardware=hw)
    case = sc.cases[0]
    ctrl = _YawRateLoop(case.reference, 1e-3, 3000.0, G=G)
    loop = SampledLoop(sc, case, ctrl, latency=122e-6)
    loop.x[5] = 0.5                       # initial yaw rate, rad/s
    loop.x[9:12] = 0.23 * 0.5
    w = []
    for _ in range(n):
        loop.step()
        w.append(loop.x[5])
    return np.abs(np.array(w))


def test_bound_holds_in_simulation():
    """Friction and back-emf off, quantised counts, 12-bit DAC, 122 us latency: just below
    the bound the yaw rate decays, just above it it oscillates and grows to
    the rails."""
    G = sampled_gain_bound(0.93, 1e-3, 122e-6)
    below = _yaw_run(0.9 * G)
    above = _yaw_run(1.1 * G)
    # measured (400 samples from 0.5 rad/s): 0.9 G -> last 100 max 0.052 rad/s;
    # 1.1 G -> 1.47 rad/s (a limit cycle on the 3 kV rails); 0.95 / 1.05 G: 0.073 / 1.34
    assert below[-100:].max() < 0.15          # decays
    assert above[-100:].max() > 1.0           # grows: oscillation beyond the start
    assert above[:50].max() < 2.0             # ... by growing, not by a jump


# ---------------------------------------------------------------- the law

def test_gains_validation_and_scenario_keys():
    with pytest.raises(ValueError, match=r"ImprovedGains.m0 = 90.0, expected within its bounds"):
        ImprovedGains(m0=90.0)
    with pytest.raises(ValueError, match=r"ImprovedGains.m_bounds = \(5, 1\), expected \[low, high\] with 0 <= low < high"):
        ImprovedGains(m_bounds=(5, 1))
    data = tomllib.loads(load_scenario("rose4").raw["_text"])
    data["controller"]["improved"]["headroom"] = 2.0
    with pytest.raises(ScenarioError, match=r"^controller\.improved\.headroom: expected a number in"):
        parse_scenario(data)
    data["controller"]["improved"]["headroom"] = 0.5
    data["controller"]["improved"]["m_bounds"] = [50, 80]
    with pytest.raises(ScenarioError, match=r"^controller\.improved: ImprovedGains\.m0"):
        parse_scenario(data)


def test_boundary_layer_from_bound():
    sc = load_scenario("archimedes")
    c = make_controller("improved", sc.cases[0].reference, 1e-3, 24.0,
                        **sc.controller_params("improved"))
    assert c.G_rot == pytest.approx(1437.58, rel=1e-3)      # at the 168.4 us latency
    assert c.eps >= 2 * c.gains.v_resolution
    assert max(c.bound_use) <= c.gains.bound_margin
    with pytest.raises(ValueError, match=r"exceeds 0.5 of the sampled bound"):
        make_controller("improved", sc.cases[0].reference, 1e-3, 24.0, k2=(300, 300, 900))


def test_estimates_stay_in_bounds():
    sc = load_scenario("rose4")
    p = dict(lambda_m=1e6, lambda_f=1e5, lambda_c=1e5, lambda_J=1e5, transient_freeze=False)
    tel = run_case_sampled(sc, sc.cases[0], "improved", 1.5, params=p)
    g = ImprovedGains()
    est = tel["est"]
    assert np.all((est[:, 0] >= g.m_bounds[0]) & (est[:, 0] <= g.m_bounds[1]))
    assert np.all((est[:, 1] >= g.J_bounds[0]) & (est[:, 1] <= g.J_bounds[1]))
    assert np.all((est[:, 2] >= g.c_bounds[0]) & (est[:, 2] <= g.c_bounds[1]))
    assert np.ptp(est[:, 0]) > 1.0            # the huge rate did move it


# ------------------------------------------- failure and success, one experiment

@pytest.fixture(scope="module")
def archimedes_8s():
    sc = load_scenario("archimedes")
    return {c: run_case_sampled(sc, sc.cases[0], c, 8.0) for c in ("adaptive", "improved")}


def _rms_from(tel, t0):
    pe, _ = errors(tel)
    s = tel["t"] >= t0
    return float(np.sqrt(np.mean(pe[s] ** 2)))


def test_paper_law_fails_on_the_sampled_loop(archimedes_8s):
    """Measured: RMS 0.1185 m on [4, 8] s, m_hat 37.7 kg at 4 s, 48.3 kg at 8 s
    (true 35): eq. 17 winds the mass estimate up and tracking is lost."""
    tel = archimedes_8s["adaptive"]
    assert _rms_from(tel, 4.0) > 0.05
    assert tel["est"][-1, 0] > 42.0
    assert tel["est"][-1, 0] > tel["est"][4000, 0] + 5.0


def test_improved_law_tracks_on_the_sampled_loop(archimedes_8s):
    """Measured: RMS 0.0088 mm on [4, 8] s, max 0.026 mm, m_hat 34.66 kg,
    peak 18.7 V after 2 s."""
    tel = archimedes_8s["improved"]
    assert _rms_from(tel, 4.0) < 5e-5
    assert 33.5 < tel["est"][-1, 0] < 36.0
    assert np.max(np.abs(tel["U_applied"][2000:])) < 24.0


def _at(tel, t):
    return tel["est"][np.searchsorted(tel["t"], t) - 1]


def test_mass_estimate_follows_the_payload_step():
    """Rose of 5.1: 41 kg for t < 15 s, then 35 kg. Measured: m_hat 41.05 kg
    at 14.9 s, 35.29 kg at 16 s, 34.99 kg at 19.9 s; RMS 0.16 mm on [10, 20] s."""
    sc = load_scenario("rose")
    tel = run_case_sampled(sc, sc.cases[0], "improved", 20.0)
    assert abs(_at(tel, 14.9)[0] - 41.0) < 0.5
    assert abs(_at(tel, 19.9)[0] - 35.0) < 0.5
    assert _rms_from(tel, 10.0) < 1e-3            # without losing tracking


def test_transient_freeze_keeps_the_mass_off_its_bounds():
    """Limaçon pull-in (2.5 m initial error). Measured over 6 s: with the
    freeze m_hat stays at 35.0 kg until the error is under adapt_radius;
    without it m_hat runs onto its lower bound (20 kg) during the pull-in."""
    sc = load_scenario("limacon")
    on = run_case_sampled(sc, sc.cases[0], "improved", 6.0)
    off = run_case_sampled(sc, sc.cases[0], "improved", 6.0, params={"transient_freeze": False})
    lo = ImprovedGains().m_bounds[0]
    assert on["est"][:, 0].min() > lo + 10.0
    assert off["est"][:, 0].min() == pytest.approx(lo)
