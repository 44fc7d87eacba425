"""Polar references: analytic derivatives against finite differences."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from firmware import trajectory as tr

TRAJECTORIES = {
    "limacon": tr.limacon(),
    "rose_5_1": tr.rose(),
    "rose_5_2": tr.rose(0.16, 0.10, 4.0, theta=math.pi / 4),
    "archimedes": tr.archimedes(),
    "point": tr.fixed_point(1.0, math.pi / 4, math.pi / 2),
    "general": tr.general(
        r=(lambda p: 1 + 0.3 * np.sin(2 * p), lambda p: 0.6 * np.cos(2 * p),
           lambda p: -1.2 * np.sin(2 * p)),
        phi=(lambda t: 0.1 * t ** 2, lambda t: 0.2 * t, lambda t: 0.2 + 0 * t),
        theta=(lambda t: np.sin(t), lambda t: np.cos(t), lambda t: -np.sin(t))),
}


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
def test_derivatives_match_finite_differences(name):
    ref = TRAJECTORIES[name]
    t = np.linspace(0.3, 30.0, 41)
    h = 1e-5
    s, sp, sm = ref.at(t), ref.at(t + h), ref.at(t - h)
    assert_allclose(s.dZd, (sp.Zd - sm.Zd) / (2 * h), rtol=1e-6, atol=1e-8)
    assert_allclose(s.ddZd, (sp.dZd - sm.dZd) / (2 * h), rtol=1e-6, atol=1e-8)
    assert_allclose(s.pose_rate, (sp.pose - sm.pose) / (2 * h), rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
def test_scalar_and_vector_evaluation_agree(name):
    ref = TRAJECTORIES[name]
    t = np.array([0.0, 1.7, 12.5])
    vec = ref.at(t)
    for i, ti in enumerate(t):
        sc = ref.at(float(ti))
        for field in ("Zd", "dZd", "ddZd", "pose", "pose_rate"):
            assert_allclose(getattr(sc, field), getattr(vec, field)[:, i], rtol=1e-13, atol=1e-14)
        assert sc.Zd.shape == (3,)


def test_pose_is_cartesian_image_of_polar():
    s = tr.limacon().at(np.linspace(0, 40, 17))
    r, phi = s.Zd[0], s.Zd[1]
    assert_allclose(s.pose[0], r * np.cos(phi))
    assert_allclose(s.pose[1], r * np.sin(phi))
    assert_allclose(s.pose[2], math.pi / 2)


def test_paper_values():
    # 5.1.1: r_d(0) = 2 + 1.5 = 3.5 m, phi_d = 0.2 t
    s = tr.limacon().at(10.0)
    assert_allclose(s.Zd, [2 + 1.5 * math.cos(2.0), 2.0, math.pi / 2])
    # 5.1.2: r_d = 5 cos(phi/3) + 6
    assert_allclose(tr.rose().at(0.0).Zd[0], 11.0)
    # 5.2.3 spiral: r_d = 10 phi + 1 cm
    assert_allclose(tr.archimedes().at(5.0).Zd[0], 0.10 * 1.0 + 0.01)
    # 5.2.3 rose: 16 + 10 cos(4 phi) cm
    assert_allclose(tr.rose(0.16, 0.10, 4.0).at(0.0).Zd[0], 0.26)


def test_fixed_point_is_constant():
    s = tr.fixed_point(1.0, 0.5, 1.0).at(np.array([0.0, 3.0]))
    assert_allclose(s.dZd, 0.0)
    assert_allclose(s.ddZd, 0.0)
    assert_allclose(s.pose[:, 1], [math.cos(0.5), math.sin(0.5), 1.0])


def test_fixed_point_rejects_origin():
    with pytest.raises(ValueError, match=r"fixed point radius 0\.0, expected > 0"):
        tr.fixed_point(0.0, 0.0, 0.0)


def test_general_rejects_non_callables():
    with pytest.raises(ValueError, match=r"phi = .*expected a tuple of 3 callables"):
        tr.general(r=(abs, abs, abs), phi=(1, 2, 3), theta=(abs, abs, abs))


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
def test_scalar_fast_path_is_bit_identical_to_the_numpy_path(name):
    """``r3``/``f3`` (math, Python floats) give the very bits of ``r``/``dr``/``ddr``
    and ``f``/``df``/``ddf`` (numpy) at scalar arguments, so the reference the
    firmware evaluates every period did not move by an ulp."""
    ref = TRAJECTORIES[name]
    generic = tr.PolarTrajectory(
        tr.CurveFunctions(ref.curve.r, ref.curve.dr, ref.curve.ddr),
        tr.TimeFunctions(ref.phi.f, ref.phi.df, ref.phi.ddf),
        tr.TimeFunctions(ref.theta.f, ref.theta.df, ref.theta.ddf), name)
    rng = np.random.default_rng(7)
    ts = np.concatenate([rng.uniform(0.0, 60.0, 3000), np.arange(0, 3000) * 1e-3])
    for t in ts.tolist():
        a, b = ref.at(t), generic.at(t)
        for f in ("Zd", "dZd", "ddZd", "pose", "pose_rate"):
            x, y = getattr(a, f), getattr(b, f)
            assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), (name, t, f, x, y)
