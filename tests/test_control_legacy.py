"""How far the scalar laws are from the numpy laws they replaced (tests/legacy_control.py).

The scalar laws define their arithmetic (scalar, left to right, no FMA, glibc
libm); the numpy laws used OpenBLAS kernels for ``@``/``dot`` (FMA, in a
CPU-dependent order), SIMD ``tanh``/``arctan2``, ``hypot``, ``pow`` for
squares and ``sin(pi/3 -+ theta)`` for the wheel directions. Every other
(elementwise) operation is done in the same order, so the two agree to the
last bits except where those sites feed through. Measured on 20 000 random
measurements and states per law (inputs: every reference kind at random
parameters and times, the pose 0.1 mm .. 1 m and the rate 0.1 mm/s .. 1 m/s
off the reference, random estimates / integrators, random ablation switches
and rails), here, relative errors ``|new - old|_inf / |old|_inf`` over the
three wheels:

========= ======= ======= ======= ================ ================ ===============
law       median  99 %    max     max abs U_d (V)  next state max   bit-identical
========= ======= ======= ======= ================ ================ ===============
adaptive  1.9e-16 6.0e-14 1.4e-11 3.1e-12          2.0e-16          883 / 20000
improved  2.4e-16 3.3e-13 1.5e-11 4.8e-11          6.0e-14          463 / 20000
polar     1.6e-16 6.6e-15 1.9e-13 9.1e-12          3.4e-14          1886 / 20000
cartesian 1.2e-16 2.8e-15 5.8e-14 2.0e-13          2.0e-14          2705 / 20000
========= ======= ======= ======= ================ ================ ===============

(the saturated ``U`` agrees as closely; "bit-identical": ``U_demand`` and
the state derivative both equal to the last bit.)

The largest relative errors are near a point goal: there ``Ze = Z - Zd`` is
~1e-4 m from ``r`` ~ 3 m, so one ulp of ``r`` (``hypot`` vs
``sqrt(x*x + y*y)``) or ``phi`` (numpy's vs libm's ``atan2``) is 4e-12 of
``Ze``, and of the (small, ~0.05 V) output: the conditioning of the law, not
the arithmetic. "next state" is ``state + dt * state_dot`` (what the
controller carries to the next sample), relative per component. The test's
bounds are these figures with a margin of about 10x.
"""

from __future__ import annotations

import numpy as np
import pytest

import legacy_control as LC
from firmware import control as C
from firmware import kinematics as kin
from firmware import trajectory as tr
from firmware.control.improved import ABLATIONS

N = 20_000
DT = 1e-3
LAWS = ("adaptive", "improved", "polar", "cartesian")


class _SwitchRef:
    """One reference object for a cached controller; the trajectory it
    evaluates is switched per sample (legacy_control reads its pieces)."""

    def __init__(self):
        self.cur = None

    def at(self, t):
        return self.cur.at(t)

    def at_scalar(self, t):
        return self.cur.at_scalar(t)

    def __getattr__(self, name):                       # curve, phi, theta (legacy)
        if name in ("at_float32", "_float32_pieces"):
            # the legacy laws round the double reference: so must the scalar law
            # here (its float32 reference is tied to the C's in test_firmware_c)
            raise AttributeError(name)
        return getattr(self.__dict__["cur"], name)


def _reference(rng):
    k = rng.integers(5)
    ph0, rate, th = rng.uniform(-3, 3), rng.uniform(-0.5, 0.5), rng.uniform(-3, 3)
    if k == 0:
        return tr.limacon(rng.uniform(1, 3), rng.uniform(0.2, 1.5), phi_rate=rate, phi0=ph0,
                          theta=th)
    if k == 1:
        return tr.rose(rng.uniform(1, 8), rng.uniform(0.1, 1), rng.uniform(0.2, 4),
                       phi_rate=rate, phi0=ph0, theta=th)
    if k == 2:
        return tr.archimedes(rng.uniform(0.05, 0.2), rng.uniform(0.01, 0.5), phi_rate=rate,
                             phi0=ph0, theta=th)
    if k == 3:
        return tr.rose(0.16, 0.10, 4.0, phi_rate=rate, phi0=ph0, theta=th)
    return tr.fixed_point(rng.uniform(0.2, 3), ph0, th)


def _params(rng, name):
    if name == "improved":
        return {a: bool(rng.random() < 0.8) for a in ABLATIONS}
    if name == "adaptive":
        return dict(emod_tau=float(rng.choice([0.0, 0.5])),
                    boundary_layer=float(rng.choice([0.0, 0.05, 0.5])))
    return {}


def _state(rng, name):
    if name == "improved":
        return [rng.uniform(20, 80), rng.uniform(0.3, 3), rng.uniform(0, 10),
                rng.uniform(0, 20), rng.uniform(0, 20)]
    if name == "adaptive":
        return [rng.uniform(20, 80), rng.uniform(0.3, 3), rng.uniform(0, 10)]
    return list(rng.normal(0, 0.1, 3 if name == "polar" else 6))


def _samples(name, n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        ref = _reference(rng)
        t = rng.uniform(0, 60)
        s = ref.at(t)
        scale = 10 ** rng.uniform(-4, 0)
        pose = s.pose + rng.normal(0, scale, 3)
        rate = s.pose_rate + rng.normal(0, scale, 3)
        V = np.array(kin.rim_speeds(pose[2], 0.23, *rate)) + rng.normal(0, 0.01 * scale, 3)
        yield (ref, t, C.Measurement(pose, rate, V), _params(rng, name),
               np.array(_state(rng, name)), float(rng.choice([24.0, 240.0])))


def _compare(name, n, seed, float32=False):
    """Per sample: relative U_demand error, relative U error, absolute U_demand
    error, relative next-state error; and how many samples were bit-identical."""
    ctrls = {}
    out = []
    same = 0
    d = np.float32 if float32 else np.float64
    for ref, t, meas, params, state, u_max in _samples(name, n, seed):
        key = (tuple(sorted(params.items())), u_max)
        if key not in ctrls:
            ro, rn = _SwitchRef(), _SwitchRef()
            ro.cur = rn.cur = ref
            ctrls[key] = (ro, LC.make_controller(name, ro, DT, u_max, float32=float32, **params),
                          rn, C.make_controller(name, rn, DT, u_max, float32=float32, **params))
        ro, old, rn, new = ctrls[key]
        ro.cur = rn.cur = ref
        old.polar.reset()
        new.polar.reset()
        oo, osd = old.law(meas, t, state.astype(d))
        no, nsd = new.law(meas, t, tuple(d(v) for v in state))
        Uo, Un = np.asarray(oo.U_demand, float), np.asarray(no.U_demand, float)
        So, Sn = np.asarray(oo.U, float), np.asarray(no.U, float)
        sc = np.max(np.abs(Uo))
        nxt_o = state.astype(d) + d(DT) * np.asarray(osd, d)
        nxt_n = state.astype(d) + d(DT) * np.asarray(nsd, d)
        rel_next = np.max(np.abs(nxt_o.astype(float) - nxt_n) /
                          np.maximum(np.abs(nxt_o.astype(float)), 1e-300))
        out.append((np.max(np.abs(Uo - Un)) / sc if sc else 0.0,
                    np.max(np.abs(So - Sn)) / max(np.max(np.abs(So)), 1e-300),
                    np.max(np.abs(Uo - Un)), rel_next))
        same += bool(np.array_equal(Uo, Un) and np.array_equal(np.asarray(osd, float),
                                                                np.asarray(nsd, float)))
    return np.array(out), same


#: measured maxima x ~10 (module docs): relative U_demand, absolute U_demand (V), next state
BOUNDS = {"adaptive": (2e-10, 3e-11, 2e-15), "improved": (2e-10, 5e-10, 6e-13),
          "polar": (2e-12, 1e-10, 4e-13), "cartesian": (6e-13, 2e-12, 2e-13)}


@pytest.mark.slow
@pytest.mark.parametrize("name", LAWS)
def test_scalar_law_matches_numpy_law(name):
    res, same = _compare(name, N, seed=LAWS.index(name))
    rel, rel_sat, absu, nxt = res.T
    print(f"\n{name}: U_demand rel median {np.median(rel):.1e} p99 {np.quantile(rel, 0.99):.1e} "
          f"max {rel.max():.1e}; abs max {absu.max():.1e} V; U rel max {rel_sat.max():.1e}; "
          f"next state rel max {nxt.max():.1e}; bit-identical {same}/{N}")
    b_rel, b_abs, b_next = BOUNDS[name]
    assert np.median(rel) < 2e-15                      # typically within an ulp or two
    assert np.quantile(rel, 0.99) < 2e-12
    assert rel.max() < b_rel and rel_sat.max() < b_rel
    assert absu.max() < b_abs
    assert nxt.max() < b_next


@pytest.mark.parametrize("name", LAWS)
def test_float32_scalar_law_matches_numpy_float32_law(name):
    """Single precision: the same sites differ, plus the unwrapped phi (numpy
    law: in double, then rounded; scalar law: in single) and the libm calls
    (numpy's float32 kernels vs the rounded double libm result), and the
    conditioning near a goal is 2**29 times worse. Measured (2000 samples,
    float32 ulps of the output): median 0.4-2.9, 99 % 10-5400, max 50-96000
    (improved: 0.025 V absolute, two LSB of a 12-bit DAC at 24 V); next state
    99 %: <= 21 ulps. Stated bound: median < 4 ulps, 99 % of the next states
    within 100 ulps, every output within 0.1 V."""
    res, _ = _compare(name, 2000, seed=100 + LAWS.index(name), float32=True)
    rel, _, absu, nxt = res.T
    eps32 = float(np.finfo(np.float32).eps)
    print(f"\n{name} float32: U_demand rel median {np.median(rel) / eps32:.2f} ulp, "
          f"p99 {np.quantile(rel, 0.99) / eps32:.1f} ulp; abs max {absu.max():.2e} V; "
          f"next state p99 {np.quantile(nxt, 0.99) / eps32:.1f} ulp")
    assert np.median(rel) < 4 * eps32
    assert np.quantile(nxt, 0.99) < 100 * eps32
    assert absu.max() < 0.1


@pytest.mark.parametrize("name, params", [("adaptive", {}), ("improved", {"governor": False})])
def test_elementwise_sites_are_bit_identical(name, params):
    """On the x axis (``y = 0``: ``hypot`` and ``sqrt(x*x + y*y)`` agree, and both
    ``atan2`` give 0) the polar state, ``Ze`` and ``eta`` go through elementwise
    operations only (for the improved law without the governor, whose limit
    passes through ``(P^T)^-1``): they are bit-identical to the numpy law's."""
    rng = np.random.default_rng(7)
    for _ in range(500):
        ref = _reference(rng)
        t = rng.uniform(0, 60)
        if not all(np.array_equal(a, b) for a, b in zip(
                LC._legacy_at_scalar(ref, t).Zd, ref.at_scalar(t)[0])):
            pytest.skip("numpy's scalar cos/sin differ from libm's on this machine")
        pose = np.array([rng.uniform(0.5, 5), 0.0, rng.uniform(-3, 3)])
        rate = rng.normal(0, 0.3, 3)
        m = C.Measurement(pose, rate, np.zeros(3))
        old = LC.make_controller(name, ref, DT, 240.0, **params)
        new = C.make_controller(name, ref, DT, 240.0, **params)
        do, dn = old.update(m, t).diag, new.update(m, t).diag
        for f in ("Z", "Zd", "Ze", "eta", "ref_pose"):
            assert tuple(getattr(do, f)) == getattr(dn, f), f
