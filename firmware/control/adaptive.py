"""Adaptive polar-space backstepping controller (paper eq. 13, laws 17-19,
e-modification 21-23), with the corrected ``W`` of ``paper/ERRATA.md``.

Control law (eq. 13)::

    U = (P^T)^{-1} alpha^{-1} ( Mh Gamma + B q' + Phi [ Mh Zd'' - (K2 + Mh K1) eta - c_hat sgn(eta) ] )

with ``Ze = Z - Zd``, ``eta = Z' + K1 Ze - Zd'`` (eq. 10), ``Mh = diag(m_hat,
m_hat, J_hat)``, ``B = beta P^T P = diag(1.5 beta, 1.5 beta, 3 L^2 beta)`` and
``B q'`` computed from the measured pose rate (``B P^{-1} V`` of eq. 13 with
``P^{-1} V = q'``).  Adaptation (eq. 17-19, ``+ e-mod`` terms of 21-23 when
``emod_tau > 0``)::

    m_hat' = lambda_m ( -(eta1 rd'' + eta2 phid'') + k11 eta1^2 + k12 eta2^2 - W ) - lambda_m tau |eta|_2 m_hat
    J_hat' = lambda_J ( -eta3 thetad'' + k13 eta3^2 )                        - lambda_J tau |eta|_2 J_hat
    c_hat' = lambda_c |eta|_1                                                - lambda_c tau |eta|_2 c_hat
    W      = eta1 (cos(phi) G1 + sin(phi) G2) + eta2 (-sin(phi) G1 + cos(phi) G2) / r     (ERRATA)

``sgn(eta)`` is implemented as ``sat(eta / boundary_layer)`` componentwise
(``boundary_layer = 0``: the discontinuous sign).  With a boundary layer only
ultimate boundedness holds (ERRATA).  The sampled implementation integrates
the laws by forward Euler at the controller's ``dt``.

The law is selected by ``AdaptiveGains.variant`` from :data:`VARIANTS`;
``"literal"`` is the paper's law exactly as above.  A redesigned law is added
by registering another function with the signature of :func:`literal_law`.

Scalar code (``firmware/control/common.py``, "Arithmetic"): ``Phi`` and
``(P^T)^-1`` are applied through :mod:`firmware.kinematics`; squares are
products (``eta1 * eta1``).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from firmware import kinematics as kin

from .common import (NAN3, POLAR_OPS, REF_OPS, Controller, ControlOutput, Diagnostics,
                     Measurement, ModelParams, PolarMeasure, arith, ops_sum)
from .params import CHOICE, NUMBER, NUMBER_OR_VEC3, VEC3, gains_dataclass, param
from .registry import ControllerSpec

_sqrt, _atan2, _sin, _cos = math.sqrt, math.atan2, math.sin, math.cos
_PI, _TWO_PI = math.pi, 2.0 * math.pi
_S3, _K23 = kin.S3, kin.TWO_THIRDS
_tuple_new = tuple.__new__

__all__ = ["AdaptiveGains", "AdaptivePolarController", "literal_law", "VARIANTS",
           "lyapunov_V2", "lyapunov_V2_dot", "CONTROLLER_SPECS"]


@gains_dataclass
class AdaptiveGains:
    """Gains, adaptation rates and open choices of the adaptive controller
    (paper eq. 13, laws 17-19, e-modification 21-23)."""
    k1: tuple = param((1.0, 1.0, 1.0), VEC3, gt=0, unit="1/s",
                      doc="K1 = diag(k11, k12, k13) (paper: 1, 1, 1).")
    k2: tuple = param((30.0, 30.0, 30.0), VEC3, gt=0, unit="N s/m, N m s/rad",
                      doc="K2 = diag(...) (paper: 30, 30, 30, in its loose units); "
                          "only a diagonal K2.")
    lambda_m: float = param(2.0, NUMBER, ge=0, unit="kg s^3/m^2",
                            doc="Mass adaptation rate (open choice).")
    lambda_J: float = param(0.5, NUMBER, ge=0, doc="Inertia adaptation rate (open choice).")
    lambda_c: float = param(0.2, NUMBER, ge=0, doc="Robust-gain adaptation rate (open choice).")
    m0: float = param(35.0, NUMBER, gt=0, unit="kg", doc="Initial estimate m_hat(0).")
    J0: float = param(0.93, NUMBER, gt=0, unit="kg m^2", doc="Initial estimate J_hat(0).")
    c0: float = param(1.0, NUMBER, ge=0, doc="Initial robust gain c_hat(0) (paper: c = 1).")
    emod_tau: float = param(0.0, NUMBER, ge=0,
                            doc="e-modification constant tau of eqs. 21-23; 0: laws 17-19.")
    boundary_layer: tuple = param(0.05, NUMBER_OR_VEC3, ge=0, unit="m/s, rad/s, rad/s",
                                  doc="Width of sat(eta/width) replacing sgn(eta), per "
                                      "component; 0 is the pure sign.")
    r_eps: float = param(1e-3, NUMBER, gt=0, unit="m",
                         doc="Smallest radius the polar model is evaluated at "
                             "(common.PolarMeasure).")
    variant: str = param("literal", CHOICE, choices=lambda: sorted(VARIANTS),
                         doc="Key into VARIANTS (literal: the paper's law).")


def _sgn(e, w, one, zero):
    """``sgn(e)`` through the boundary layer ``w``: ``clip(e / w, -1, 1)``, or
    the sign for ``w = 0``."""
    if w > zero:
        q = e / w
        return one if q > one else (-one if q < -one else q)
    return one if e > zero else (-one if e < zero else zero)


def literal_law(Z, Zdot, pose, pose_rate, Zd, dZd, ddZd, est, gains: AdaptiveGains,
                model: ModelParams, dtype=np.float64):
    """The paper's adaptive law, evaluated once (continuous time).

    Parameters
    ----------
    Z, Zdot : 3 floats
        Polar state and rate ``(r, phi, theta)``.
    pose, pose_rate : 3 floats
        Cartesian pose and rate (``theta`` for ``P``, ``q'`` for ``B q'``).
    Zd, dZd, ddZd : 3 floats
        Reference and derivatives.
    est : 3 floats
        ``(m_hat, J_hat, c_hat)``.
    gains, model
    dtype : numpy float type
        ``numpy.float32``: the inputs are single precision and so is every
        operation (``common.arith``).

    Returns
    -------
    U : 3-tuple
        Unsaturated voltage demand, V.
    est_dot, Ze, eta : 3-tuples
    """
    num = arith(dtype)
    F, one, zero = num.F, num.one, num.zero
    k11, k12, k13 = (F(v) for v in gains.k1)
    k21, k22, k23 = (F(v) for v in gains.k2)
    w1, w2, w3 = (F(v) for v in gains.boundary_layer)
    alpha, beta, L = F(model.alpha), F(model.beta), F(model.L)
    mh, Jh, ch = est
    r, phi, th_z = Z
    rdot, phidot, thdot = Zdot
    ze1, ze2, ze3 = r - Zd[0], phi - Zd[1], th_z - Zd[2]
    e1 = rdot + k11 * ze1 - dZd[0]                     # eta = Z' + K1 Ze - Zd' (eq. 10)
    e2 = phidot + k12 * ze2 - dZd[1]
    e3 = thdot + k13 * ze3 - dZd[2]
    a1, a2, a3 = ddZd
    c, s = num.cos(phi), num.sin(phi)
    G1, G2 = kin.Gamma(c, s, r, rdot, phidot)
    # B q' = beta P^T P q' = beta (1.5 x', 1.5 y', 3 L^2 theta')
    Bq1 = beta * (1.5 * pose_rate[0])
    Bq2 = beta * (1.5 * pose_rate[1])
    Bq3 = beta * (3.0 * L * L * pose_rate[2])
    # inner = Mh Zd'' - (K2 + Mh K1) eta - c_hat sgn(eta), Mh = diag(m_hat, m_hat, J_hat)
    i1 = mh * a1 - (k21 + mh * k11) * e1 - ch * _sgn(e1, w1, one, zero)
    i2 = mh * a2 - (k22 + mh * k12) * e2 - ch * _sgn(e2, w2, one, zero)
    i3 = Jh * a3 - (k23 + Jh * k13) * e3 - ch * _sgn(e3, w3, one, zero)
    # F = Mh Gamma + B q' + Phi inner  (Gamma_3 = 0, Phi's third row passes i3)
    p1, p2 = kin.Phi_apply(c, s, r, i1, i2)
    F1 = mh * G1 + Bq1 + p1
    F2 = mh * G2 + Bq2 + p2
    F3 = Bq3 + i3
    th = pose[2]
    n = kin.wheel_normals_sc(num.sin(th), num.cos(th))
    u1, u2, u3 = kin.P_inv_T_apply(n, L, F1, F2, F3)    # U = (P^T)^-1 F / alpha
    U = (u1 / alpha, u2 / alpha, u3 / alpha)
    W = e1 * (c * G1 + s * G2) + e2 * (-s * G1 + c * G2) / r   # ERRATA
    lm, lJ, lc = F(gains.lambda_m), F(gains.lambda_J), F(gains.lambda_c)
    dm = lm * (-(e1 * a1 + e2 * a2) + k11 * (e1 * e1) + k12 * (e2 * e2) - W)
    dJ = lJ * (-e3 * a3 + k13 * (e3 * e3))
    dc = lc * (abs(e1) + abs(e2) + abs(e3))
    if gains.emod_tau > 0:
        tn = F(gains.emod_tau) * num.sqrt(e1 * e1 + e2 * e2 + e3 * e3)
        dm = dm - lm * tn * mh
        dJ = dJ - lJ * tn * Jh
        dc = dc - lc * tn * ch
    return U, (dm, dJ, dc), (ze1, ze2, ze3), (e1, e2, e3)


#: adaptive law variants: name -> function with the signature of literal_law
#: (``"paper"`` and ``"literal"`` are the same function: the paper's law as printed,
#: kept so that its failure on the sampled loop stays reproducible; the
#: redesign is the separate controller ``"improved"``, firmware/control/improved.py)
VARIANTS: dict[str, Callable] = {"literal": literal_law, "paper": literal_law}


def _sgn_array(eta, width):
    w = np.asarray(width, dtype=float)
    out = np.sign(eta)
    bl = w > 0
    out[bl] = np.clip(eta[bl] / w[bl], -1.0, 1.0)
    return out


def lyapunov_V2(Ze, eta, est, m, J, c, gains: AdaptiveGains) -> float:
    """``V2`` of eq. 15 for true parameters ``m, J, c`` (analysis, numpy)."""
    Ze, eta = np.asarray(Ze, float), np.asarray(eta, float)
    k1 = np.asarray(gains.k1)
    M = np.array([m, m, J])
    mt, Jt, ct = m - est[0], J - est[1], c - est[2]
    v = 0.5 * Ze @ (M * k1 ** 2 * Ze) + 0.5 * eta @ (M * eta)
    for val, lam in ((mt, gains.lambda_m), (Jt, gains.lambda_J), (ct, gains.lambda_c)):
        if lam > 0:
            v += val * val / (2 * lam)
    return float(v)


def lyapunov_V2_dot(Ze, eta, est, m, J, c, g, gains: AdaptiveGains) -> float:
    """Analytic ``dV2/dt`` of the closed loop (ERRATA, laws 17-19 or 21-23)::

        -Ze^T M K1^3 Ze - eta^T K2 eta - c_hat eta^T sgn(eta) - eta^T g
        - (c - c_hat) |eta|_1 + tau |eta|_2 (m~ m_hat + J~ J_hat + c~ c_hat)

    ``g = Phi^{-1} fbar`` is the friction disturbance, ``sgn`` the boundary-layer
    sign.  With the exact sign and ``tau = 0`` the last two terms with ``c_hat``
    combine to ``-c |eta|_1``.
    """
    Ze, eta = np.asarray(Ze, float), np.asarray(eta, float)
    k1 = np.asarray(gains.k1)
    k2 = np.asarray(gains.k2)
    M = np.array([m, m, J])
    sg = _sgn_array(eta, gains.boundary_layer)
    mt, Jt, ct = m - est[0], J - est[1], c - est[2]
    v = -Ze @ (M * k1 ** 3 * Ze) - eta @ (k2 * eta) - est[2] * (eta @ sg) - eta @ g
    v -= ct * np.sum(np.abs(eta))
    if gains.emod_tau > 0:
        v += gains.emod_tau * np.linalg.norm(eta) * (mt * est[0] + Jt * est[1] + ct * est[2])
    return float(v)


class AdaptivePolarController(Controller):
    """Adaptive polar backstepping controller (paper eq. 13).

    Parameters
    ----------
    reference : PolarTrajectory
    dt : float
        Sample period, s (adaptation integrated by forward Euler with it).
    u_max : float
        Voltage limit, V (output saturated to ``[-u_max, u_max]``).
    gains : AdaptiveGains
    model : ModelParams
        Nominal ``alpha, beta, L`` the law uses.
    float32 : bool
        Compute in single precision.

    Internal state: ``(m_hat, J_hat, c_hat)``.
    """

    name = "adaptive"

    def __init__(self, reference, dt, u_max, *, gains: AdaptiveGains = AdaptiveGains(),
                 model: ModelParams = ModelParams(), float32: bool = False):
        self.gains = gains
        self.model = model
        self._law = VARIANTS[gains.variant]
        self._c = None
        super().__init__(reference, dt, u_max, float32=float32)
        self.polar = PolarMeasure(gains.r_eps, self.dtype)

    def _initial_state(self):
        g, F = self.gains, self.num.F
        return (F(g.m0), F(g.J0), F(g.c0))

    def reset(self):
        super().reset()
        self.polar.reset()

    def _constants(self):
        """The constants of :func:`literal_law` in double precision, as it
        computes them on every call (``float()`` of each gain; ``3.0 * L * L``
        is the subexpression of ``B q'``, evaluated in the same order)."""
        g, m = self.gains, self.model
        k1, k2 = tuple(map(float, g.k1)), tuple(map(float, g.k2))
        w = tuple(map(float, g.boundary_layer))
        alpha, beta, L = float(m.alpha), float(m.beta), float(m.L)
        return (k1 + k2 + w + (alpha, beta, L, float(g.lambda_m), float(g.lambda_J),
                               float(g.lambda_c), 3.0 * L * L, float(g.emod_tau)))

    def law(self, meas: Measurement, t: float, state):
        if self._law is literal_law and not self.float32:
            return self._literal_f64(meas, t, state)
        return self._law_generic(meas, t, state)

    def _literal_f64(self, meas, t, state):
        """:meth:`_law_generic` with :func:`literal_law`, in double precision,
        written out: the same operations in the same order (the same bits),
        without the per-call conversions and calls."""
        c = self._c
        if c is None:
            c = self._c = self._constants()
        (k11, k12, k13, k21, k22, k23, w1, w2, w3, alpha, beta, L, lm, lJ, lc, L3,
         emod) = c
        Zd, dZd, ddZd, rpose, _ = self._at(float(t))
        p, q = meas.pose, meas.pose_rate
        x, y, th = float(p[0]), float(p[1]), float(p[2])
        xd, yd, thdot = float(q[0]), float(q[1]), float(q[2])
        # PolarMeasure.measure
        pm = self.polar
        r = _sqrt(x * x + y * y)
        r_eps = pm._r_eps
        clamped = r < r_eps
        prev = pm.phi_prev
        if prev is None:
            prev = float(Zd[1])
        if not clamped:
            phi = prev + ((_atan2(y, x) - prev + _PI) % _TWO_PI - _PI)
        else:
            phi = prev
        pm.phi_prev = phi
        if r_eps > r:
            r = r_eps
        rdot, phidot = (x * xd + y * yd) / r, (x * yd - y * xd) / (r * r)
        Z = (r, phi, th)
        mh, Jh, ch = float(state[0]), float(state[1]), float(state[2])
        # literal_law
        ze1, ze2, ze3 = r - Zd[0], phi - Zd[1], th - Zd[2]
        e1 = rdot + k11 * ze1 - dZd[0]
        e2 = phidot + k12 * ze2 - dZd[1]
        e3 = thdot + k13 * ze3 - dZd[2]
        a1, a2, a3 = ddZd
        cp, sp = _cos(phi), _sin(phi)
        rp2 = phidot * phidot                                  # kin.Gamma, term by term
        G1 = -2.0 * rdot * phidot * sp - r * phidot * phidot * cp
        G2 = 2.0 * rdot * phidot * cp - r * phidot * phidot * sp
        del rp2
        Bq1 = beta * (1.5 * xd)
        Bq2 = beta * (1.5 * yd)
        Bq3 = beta * (L3 * thdot)
        i1 = mh * a1 - (k21 + mh * k11) * e1 - ch * _sgn(e1, w1, 1.0, 0.0)
        i2 = mh * a2 - (k22 + mh * k12) * e2 - ch * _sgn(e2, w2, 1.0, 0.0)
        i3 = Jh * a3 - (k23 + Jh * k13) * e3 - ch * _sgn(e3, w3, 1.0, 0.0)
        p1, p2 = cp * i1 - r * sp * i2, sp * i1 + r * cp * i2   # kin.Phi_apply
        F1 = mh * G1 + Bq1 + p1
        F2 = mh * G2 + Bq2 + p2
        F3 = Bq3 + i3
        c0, s0 = _cos(th), _sin(th)                             # kin.wheel_normals_sc
        c1 = -0.5 * c0 - _S3 * s0
        s1 = -0.5 * s0 + _S3 * c0
        c2 = -0.5 * c0 + _S3 * s0
        s2 = -0.5 * s0 - _S3 * c0
        w = F3 / (3.0 * L)                                      # kin.P_inv_T_apply
        u1 = (_K23 * (-s0 * F1 + c0 * F2) + w) / alpha
        u2 = (_K23 * (-s1 * F1 + c1 * F2) + w) / alpha
        u3 = (_K23 * (-s2 * F1 + c2 * F2) + w) / alpha
        W = e1 * (cp * G1 + sp * G2) + e2 * (-sp * G1 + cp * G2) / r
        dm = lm * (-(e1 * a1 + e2 * a2) + k11 * (e1 * e1) + k12 * (e2 * e2) - W)
        dJ = lJ * (-e3 * a3 + k13 * (e3 * e3))
        dc = lc * (abs(e1) + abs(e2) + abs(e3))
        if emod > 0:
            tn = emod * _sqrt(e1 * e1 + e2 * e2 + e3 * e3)
            dm = dm - lm * tn * mh
            dJ = dJ - lJ * tn * Jh
            dc = dc - lc * tn * ch
        um = self._um
        U = (um if u1 > um else (-um if u1 < -um else u1),
             um if u2 > um else (-um if u2 < -um else u2),
             um if u3 > um else (-um if u3 < -um else u3))
        # the NamedTuples built with tuple.__new__ (their generated __new__ does the same)
        diag = _tuple_new(Diagnostics, (mh, Jh, ch, Z, Zd, (ze1, ze2, ze3), (e1, e2, e3), rpose,
                                        NAN3, clamped))
        return _tuple_new(ControlOutput, (U, (u1, u2, u3), diag)), (dm, dJ, dc)

    def _law_generic(self, meas: Measurement, t: float, state):
        F = self.num.F
        Zd, dZd, ddZd, rpose, _ = self._ref(t)
        pose, rate = self._meas(meas)
        Z, Zdot, clamped = self.polar.measure(*pose, *rate, Zd[1])
        est = (F(state[0]), F(state[1]), F(state[2]))
        Ud, est_dot, Ze, eta = self._law(Z, Zdot, pose, rate, Zd, dZd, ddZd, est,
                                         self.gains, self.model, self.dtype)
        um = self._um
        U = tuple(um if u > um else (-um if u < -um else u) for u in Ud)
        diag = Diagnostics(float(est[0]), float(est[1]), float(est[2]), Z, Zd, Ze, eta,
                           rpose, NAN3, clamped)
        return ControlOutput(U, Ud, diag), est_dot


CONTROLLER_SPECS = (ControllerSpec(
    name="adaptive", cls=AdaptivePolarController, gains=AdaptiveGains, shared=("model",),
    # eq. 13 + laws 17-19: eta, Gamma, B q', sat(eta/w), inner, Phi@inner,
    # P^-T F / alpha, W, m/J/c updates, clip, Euler update (3 states)
    ops=ops_sum(REF_OPS, POLAR_OPS, dict(add=57, mul=89, div=8, cmp=12, neg=3, sin=2, cos=2,
                                         calls=10)),
    summary="the paper's adaptive polar backstepping law (eq. 13, laws 17-19)",
    latency_cycles=4760),)
