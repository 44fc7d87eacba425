"""Polar-space reference trajectories with analytic derivatives.

A reference is ``Zd(t) = [r_d(t), phi_d(t), theta_d(t)]`` (m, rad, rad).  It is
built from three pieces, as in section 5 of the paper:

* a polar curve ``r(phi)`` with its first and second derivative with respect to
  ``phi`` (:class:`Limacon`, :class:`Rose`, :class:`Archimedes`,
  :class:`ConstantRadius`, or :class:`CurveFunctions` for any callables);
* a time law ``phi(t)`` (:class:`Linear`, :class:`Constant` or
  :class:`TimeFunctions`);
* a time law ``theta(t)`` (same classes).

The chain rule gives ``r_d' = r'(phi) phi'`` and
``r_d'' = r''(phi) phi'^2 + r'(phi) phi''``.  :meth:`PolarTrajectory.at`
returns a :class:`RefSample` with ``Zd``, its first two time derivatives and
the Cartesian pose ``(x_d, y_d, theta_d)`` and pose rate of the reference, for
Cartesian controllers, metrics and plots.  ``t`` may be a scalar or a 1-D
array (then every field gets a trailing time axis).

This module is plain numeric code (DESIGN.md decision 9): it imports neither
``hdl`` nor ``cosim``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Callable

import numpy as np

from firmware import float32 as f32

F32 = f32.F

__all__ = [
    "RefSample", "PolarTrajectory",
    "Limacon", "Rose", "Archimedes", "ConstantRadius", "CurveFunctions",
    "Linear", "Constant", "TimeFunctions",
    "limacon", "rose", "archimedes", "fixed_point", "general",
]


# --------------------------------------------------------------------------
# polar curves r(phi)
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class Limacon:
    """Limaçon of Pascal ``r = a + b cos(phi)``.

    Parameters
    ----------
    a : float
        Offset, m.
    b : float
        Amplitude, m.
    """
    a: float = 2.0
    b: float = 1.5

    def r(self, phi):
        return self.a + self.b * np.cos(phi)

    def dr(self, phi):
        return -self.b * np.sin(phi)

    def ddr(self, phi):
        return -self.b * np.cos(phi)

    def eval_scalar(self, phi: float) -> tuple:
        """``(r, r', r'')`` at one angle, scalar (``math``; the per-sample path)."""
        c = math.cos(phi)
        return (self.a + self.b * c, -self.b * math.sin(phi), -self.b * c)

    def eval_float32(self, phi) -> tuple:
        """``(r, r', r'')`` at a ``float32`` angle, in single precision (the
        firmware's float32 build, ``firmware/c/trajectory.c``)."""
        a, b = F32(self.a), F32(self.b)
        c = f32.cos(phi)
        return (a + b * c, -b * f32.sin(phi), -b * c)


@dataclass(frozen=True)
class Rose:
    """Rose-type curve ``r = a + b cos(k phi)``.

    Covers both rose curves of the paper: ``6 + 5 cos(phi/3)`` m (5.1.2,
    ``a=6, b=5, k=1/3``) and ``16 + 10 cos(4 phi)`` cm (5.2.3,
    ``a=0.16, b=0.10, k=4``).

    Parameters
    ----------
    a : float
        Offset, m.
    b : float
        Amplitude, m.
    k : float
        Angular frequency of the petals, dimensionless.
    """
    a: float = 6.0
    b: float = 5.0
    k: float = 1.0 / 3.0

    def r(self, phi):
        return self.a + self.b * np.cos(self.k * phi)

    def dr(self, phi):
        return -self.b * self.k * np.sin(self.k * phi)

    def ddr(self, phi):
        return -self.b * self.k ** 2 * np.cos(self.k * phi)

    def eval_scalar(self, phi: float) -> tuple:
        """``(r, r', r'')`` at one angle, scalar (``math``; the per-sample path).
        ``k ** 2`` is libm ``pow(k, 2)`` (as in :meth:`ddr`), a constant of the curve."""
        a, b, k = self.a, self.b, self.k
        kp = k * phi
        c = math.cos(kp)
        return (a + b * c, -b * k * math.sin(kp), -b * k ** 2 * c)

    def eval_float32(self, phi) -> tuple:
        """``(r, r', r'')`` at a ``float32`` angle, in single precision
        (``k ** 2`` is one multiplication here)."""
        a, b, k = F32(self.a), F32(self.b), F32(self.k)
        kp = k * phi
        c = f32.cos(kp)
        return (a + b * c, -b * k * f32.sin(kp), -b * (k * k) * c)


@dataclass(frozen=True)
class Archimedes:
    """Archimedes' spiral ``r = a phi + b``.

    Parameters
    ----------
    a : float
        Growth, m/rad (the paper's 5.2.3 spiral: 0.10 m/rad).
    b : float
        Radius at ``phi = 0``, m (paper: 0.01 m).
    """
    a: float = 0.10
    b: float = 0.01

    def r(self, phi):
        return self.a * np.asarray(phi, dtype=float) + self.b

    def dr(self, phi):
        return np.full_like(np.asarray(phi, dtype=float), self.a)

    def ddr(self, phi):
        return np.zeros_like(np.asarray(phi, dtype=float))

    def eval_scalar(self, phi: float) -> tuple:
        """``(r, r', r'')`` at one angle, scalar."""
        return (self.a * phi + self.b, float(self.a), 0.0)

    def eval_float32(self, phi) -> tuple:
        """``(r, r', r'')`` at a ``float32`` angle, in single precision."""
        a = F32(self.a)
        return (a * phi + F32(self.b), a, F32(0.0))


@dataclass(frozen=True)
class ConstantRadius:
    """Circle / point radius ``r = r0`` (m)."""
    r0: float = 1.0

    def r(self, phi):
        return np.full_like(np.asarray(phi, dtype=float), self.r0)

    def dr(self, phi):
        return np.zeros_like(np.asarray(phi, dtype=float))

    def ddr(self, phi):
        return np.zeros_like(np.asarray(phi, dtype=float))

    def eval_scalar(self, phi: float) -> tuple:
        """``(r, r', r'')`` at one angle, scalar."""
        return (float(self.r0), 0.0, 0.0)

    def eval_float32(self, phi) -> tuple:
        return (F32(self.r0), F32(0.0), F32(0.0))


@dataclass(frozen=True)
class CurveFunctions:
    """Any polar curve given by ``r(phi)``, ``r'(phi)`` and ``r''(phi)`` callables."""
    r: Callable
    dr: Callable
    ddr: Callable


# --------------------------------------------------------------------------
# time laws
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class Linear:
    """``q(t) = q0 + rate * t`` (rad, rad/s)."""
    q0: float = 0.0
    rate: float = 0.2

    def f(self, t):
        return self.q0 + self.rate * np.asarray(t, dtype=float)

    def df(self, t):
        return np.full_like(np.asarray(t, dtype=float), self.rate)

    def ddf(self, t):
        return np.zeros_like(np.asarray(t, dtype=float))

    def eval_scalar(self, t: float) -> tuple:
        """``(q, q', q'')`` at one time, scalar."""
        return (self.q0 + self.rate * t, float(self.rate), 0.0)

    def eval_float32(self, t) -> tuple:
        """``(q, q', q'')`` at a ``float32`` time, in single precision."""
        rate = F32(self.rate)
        return (F32(self.q0) + rate * t, rate, F32(0.0))


@dataclass(frozen=True)
class Constant:
    """``q(t) = q0`` (rad)."""
    q0: float = 0.0

    def f(self, t):
        return np.full_like(np.asarray(t, dtype=float), self.q0)

    def df(self, t):
        return np.zeros_like(np.asarray(t, dtype=float))

    def ddf(self, t):
        return np.zeros_like(np.asarray(t, dtype=float))

    def eval_scalar(self, t: float) -> tuple:
        """``(q, q', q'')`` at one time, scalar."""
        return (float(self.q0), 0.0, 0.0)

    def eval_float32(self, t) -> tuple:
        return (F32(self.q0), F32(0.0), F32(0.0))


@dataclass(frozen=True)
class TimeFunctions:
    """Any time law given by ``q(t)``, ``q'(t)``, ``q''(t)`` callables."""
    f: Callable
    df: Callable
    ddf: Callable


# --------------------------------------------------------------------------
# the trajectory
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class RefSample:
    """Reference at one time (or a time vector: trailing axis).

    Attributes
    ----------
    Zd, dZd, ddZd : ndarray, shape (3,) or (3, n)
        ``[r_d, phi_d, theta_d]`` (m, rad, rad) and its first and second time
        derivatives.
    pose : ndarray
        Cartesian reference pose ``[x_d, y_d, theta_d]`` (m, m, rad).
    pose_rate : ndarray
        ``[x_d', y_d', theta_d']`` (m/s, m/s, rad/s).
    """
    Zd: np.ndarray
    dZd: np.ndarray
    ddZd: np.ndarray
    pose: np.ndarray
    pose_rate: np.ndarray


@dataclass(frozen=True)
class PolarTrajectory:
    """Polar reference ``Zd(t) = [r(phi(t)), phi(t), theta(t)]``.

    Parameters
    ----------
    curve : object with ``r``, ``dr``, ``ddr`` methods of ``phi``
        Polar curve, m.
    phi : object with ``f``, ``df``, ``ddf`` methods of ``t``
        Polar-angle time law, rad.
    theta : object with ``f``, ``df``, ``ddf`` methods of ``t``
        Heading time law, rad.
    name : str
        Label for plots and reports.
    """
    curve: object
    phi: object
    theta: object
    name: str = "trajectory"

    def at(self, t) -> RefSample:
        """Evaluate the reference at time ``t`` (s), scalar or 1-D array."""
        if t.__class__ is float or np.ndim(t) == 0:
            return self._at_scalar(float(t))
        t = np.asarray(t, dtype=float)
        ph, dph, ddph = self.phi.f(t), self.phi.df(t), self.phi.ddf(t)
        th, dth, ddth = self.theta.f(t), self.theta.df(t), self.theta.ddf(t)
        rr, dr_, ddr_ = self.curve.r(ph), self.curve.dr(ph), self.curve.ddr(ph)
        r_t = rr
        dr_t = dr_ * dph
        ddr_t = ddr_ * dph ** 2 + dr_ * ddph
        c, s = np.cos(ph), np.sin(ph)
        Zd = np.stack(np.broadcast_arrays(r_t, ph, th)).astype(float)
        dZd = np.stack(np.broadcast_arrays(dr_t, dph, dth)).astype(float)
        ddZd = np.stack(np.broadcast_arrays(ddr_t, ddph, ddth)).astype(float)
        pose = np.stack(np.broadcast_arrays(r_t * c, r_t * s, th)).astype(float)
        pose_rate = np.stack(np.broadcast_arrays(
            dr_t * c - r_t * dph * s, dr_t * s + r_t * dph * c, dth)).astype(float)
        return RefSample(Zd, dZd, ddZd, pose, pose_rate)

    def at_scalar(self, t: float) -> tuple:
        """The reference at one time as tuples of Python floats: ``(Zd, dZd,
        ddZd, pose, pose_rate)``, each ``(., ., .)`` as in :class:`RefSample`.

        The controllers' per-sample path (no numpy): pieces with an
        ``eval_scalar`` method are evaluated with ``math``, others through
        their (numpy) methods. ``x_d' = r_d' cos phi_d - (r_d phi_d') sin phi_d``,
        ``y_d' = r_d' sin phi_d + (r_d phi_d') cos phi_d``.
        """
        if self._scalar_pieces:
            ph, dph, ddph = self.phi.eval_scalar(t)
            th, dth, ddth = self.theta.eval_scalar(t)
            rr, dr_, ddr_ = self.curve.eval_scalar(ph)
        else:
            ph, dph, ddph = _scalar3(self.phi, "f", "df", "ddf", t)
            th, dth, ddth = _scalar3(self.theta, "f", "df", "ddf", t)
            rr, dr_, ddr_ = _scalar3(self.curve, "r", "dr", "ddr", ph)
        return _chain(ph, dph, ddph, th, dth, rr, dr_, ddr_, ddth, math.cos(ph), math.sin(ph))

    @cached_property
    def _scalar_pieces(self) -> bool:
        """Whether the curve and both time laws have ``eval_scalar``."""
        return all(hasattr(p, "eval_scalar") for p in (self.curve, self.phi, self.theta))

    def at_float32(self, t) -> tuple:
        """The reference at time ``t`` rounded to single precision, evaluated
        in single precision as the firmware's float32 build does
        (``firmware/c/trajectory.c``): the tuples of :meth:`at_scalar`, of
        ``numpy.float32``. Every piece needs an ``eval_float32`` method
        (:attr:`_float32_pieces`); the sines and cosines are
        :mod:`firmware.float32`'s, after the phase wrap."""
        if not self._float32_pieces:
            raise ValueError(f"{self.name}: at_float32 needs pieces with eval_float32 "
                             f"(the firmware.trajectory classes), not callables")
        t = F32(t)
        ph, dph, ddph = self.phi.eval_float32(t)
        th, dth, ddth = self.theta.eval_float32(t)
        rr, dr_, ddr_ = self.curve.eval_float32(ph)
        return _chain(ph, dph, ddph, th, dth, rr, dr_, ddr_, ddth, f32.cos(ph), f32.sin(ph))

    @cached_property
    def _float32_pieces(self) -> bool:
        """Whether the curve and both time laws have ``eval_float32``."""
        return all(hasattr(p, "eval_float32") for p in (self.curve, self.phi, self.theta))

    def _at_scalar(self, t: float) -> RefSample:
        v = self.at_scalar(t)
        # one (5, 3) array, its rows the fields: the same float64 values as one
        # np.array per field (every element is a Python float)
        a = np.array(v)
        if a.dtype != np.float64 or a.shape != (5, 3):
            return RefSample(*(np.array(x) for x in v))
        return RefSample(a[0], a[1], a[2], a[3], a[4])


def _chain(ph, dph, ddph, th, dth, rr, dr_, ddr_, ddth, c, s) -> tuple:
    """The reference's tuples from the time laws' and the curve's values (the
    chain rule, the Cartesian pose and its rate), in the type they are of;
    ``c, s`` = cos, sin of ``ph``."""
    dr_t = dr_ * dph
    ddr_t = ddr_ * dph * dph + dr_ * ddph
    return ((rr, ph, th), (dr_t, dph, dth), (ddr_t, ddph, ddth), (rr * c, rr * s, th),
            (dr_t * c - rr * dph * s, dr_t * s + rr * dph * c, dth))


def _scalar3(obj, f, df, ddf, x: float) -> tuple:
    """``(value, first, second derivative)`` of a curve or time law at ``x``."""
    ev = getattr(obj, "eval_scalar", None)
    if ev is not None:
        return ev(x)
    return (float(getattr(obj, f)(x)), float(getattr(obj, df)(x)), float(getattr(obj, ddf)(x)))


def limacon(a: float = 2.0, b: float = 1.5, *, phi_rate: float = 0.2,
            phi0: float = 0.0, theta: float = math.pi / 2) -> PolarTrajectory:
    """Paper 5.1.1: ``r = 2 + 1.5 cos(phi)`` m, ``phi = 0.2 t``, ``theta = pi/2``."""
    return PolarTrajectory(Limacon(a, b), Linear(phi0, phi_rate), Constant(theta), "limacon")


def rose(a: float = 6.0, b: float = 5.0, k: float = 1.0 / 3.0, *, phi_rate: float = 0.2,
         phi0: float = 0.0, theta: float = math.pi / 2) -> PolarTrajectory:
    """Rose curve ``r = a + b cos(k phi)``; defaults are paper 5.1.2."""
    return PolarTrajectory(Rose(a, b, k), Linear(phi0, phi_rate), Constant(theta), "rose")


def archimedes(a: float = 0.10, b: float = 0.01, *, phi_rate: float = 0.2,
               phi0: float = 0.0, theta: float = 0.0) -> PolarTrajectory:
    """Paper 5.2.3: ``r = 10 phi + 1`` cm, ``theta = 0``; ``phi = 0.2 t`` (open choice)."""
    return PolarTrajectory(Archimedes(a, b), Linear(phi0, phi_rate), Constant(theta),
                           "archimedes")


def fixed_point(r: float, phi: float, theta: float) -> PolarTrajectory:
    """A fixed goal pose ``(r, phi, theta)`` for point stabilisation (Remark 1)."""
    if not r > 0.0:
        raise ValueError(f"fixed point radius {r!r}, expected > 0 (polar model undefined at r = 0)")
    return PolarTrajectory(ConstantRadius(r), Constant(phi), Constant(theta), "point")


def general(r, phi, theta, name: str = "general") -> PolarTrajectory:
    """Build a trajectory from callables.

    Parameters
    ----------
    r : tuple of 3 callables
        ``(r(phi), r'(phi), r''(phi))``, m, m/rad, m/rad².
    phi, theta : tuple of 3 callables
        ``(q(t), q'(t), q''(t))``, rad, rad/s, rad/s².
    """
    for label, v in (("r", r), ("phi", phi), ("theta", theta)):
        if len(v) != 3 or not all(callable(f) for f in v):
            raise ValueError(f"{label} = {v!r}, expected a tuple of 3 callables (value, d/d., d²/d.²)")
    return PolarTrajectory(CurveFunctions(*r), TimeFunctions(*phi), TimeFunctions(*theta), name)
