"""Redesigned adaptive polar backstepping controller (``"improved"``) for the
real loop: 1 kHz, 12-bit DAC, ±24 V drive, encoder odometry.

Same family as the paper's law (eq. 13): polar errors ``Ze = Z - Zd``,
``eta = Z' + K1 Ze - Zd'``, a force computed in the polar frame and mapped by
``Phi``, ``U = (P^T)^-1 F / alpha``, gradient adaptation of ``m``, ``J`` and a
robust gain.  With every option off and ``m_hat = m0`` it *is* eq. 13.  The
changes, each switchable for ablations (``docs/controller.md`` gives the
reasons and the measured effect):

``dcal`` (desired-compensation regressor)
    ``m_hat`` multiplies the reference's own Cartesian acceleration
    ``a_d = Phi(Zd) Zd'' + Gamma(Zd, Zd')``; the error-dependent rest of the
    paper's ``M_hat (Gamma + Phi (Zd'' - K1 eta))`` is applied with the fixed
    nominal ``m0`` (a feedback term).  The adaptation ``m_hat' = -lambda_m
    s . a_d`` then has no ``k eta^2`` term: zero-mean velocity noise gives no
    drift (eq. 17's ``k11 eta1^2 + k12 eta2^2`` is never negative and winds
    ``m_hat`` up).
``keep_damping``
    ``B Phi Z'_r`` instead of ``B q'``: the law no longer cancels the motors'
    own back-emf damping with a delayed, quantised velocity estimate.
``friction``
    The structured part of the paper's disturbance ``g`` (Coulomb rolling and
    transverse wheel friction, ERRATA form) is compensated along the desired
    wheel velocities with adapted magnitudes ``f_w``, ``f_t`` (N): the paper's
    bound ``|g| <= c = 1`` is violated by its own 5 N friction.
``physical_robust``
    The robust term acts on the physical velocity errors (radial, tangential
    ``r eta_phi``, rim ``L eta_theta``; m/s) with one gain ``c`` (N) and one
    boundary layer ``eps`` (m/s) chosen from the sampled-loop bound
    (:func:`sampled_gain_bound`) and the velocity resolution; ``c_hat``
    adapts only outside the boundary layer (dead zone).
``projection``
    Estimates are kept in physical bounds.
``anti_windup``
    No adaptation while any wheel's demand is beyond the rail.
``governor``
    Reference governor: the pull-in velocity ``K1 Ze`` (physical units) is
    limited to what the voltage left after the feed-forward can produce.
``transient_freeze``
    No adaptation of ``m_hat``, ``J_hat`` in the pull-in transient: while the
    governor limits the pull-in or the position error exceeds
    ``adapt_radius``. The regressor ``a_d`` explains the inertial force only
    while the robot follows ``Zd``; in the transient the force error is
    dominated by ``(m - m0)(a - a_d)`` of the pull-in itself, which ``a_d``
    cannot express (without it the limaçon's pull-in drives ``m_hat`` to its
    bounds).

Internal state: ``(m_hat, J_hat, c_hat, fw_hat, ft_hat)``; diagnostics report
the first three.

Scalar code (``firmware/control/common.py``, "Arithmetic"): the wheel
geometry, ``P``, ``P^T``, ``(P^T)^-1``, ``Phi`` and ``Gamma`` come from
:mod:`firmware.kinematics`; every other expression keeps the order of
operations of the numpy law it replaces.
"""

from __future__ import annotations

import numpy as np

from firmware import kinematics as kin
from firmware.cost import NIOS2F_FPH2_50MHZ

from .common import (NAN3, POLAR_OPS, REF_OPS, Controller, ControlOutput, Diagnostics,
                     Measurement, ModelParams, PolarMeasure, ops_sum)
from .params import BOOL, BOUNDS, NUMBER, VEC3, gains_dataclass, param
from .registry import ControllerSpec

_S3, _K23 = kin.S3, kin.TWO_THIRDS
_tuple_new = tuple.__new__

__all__ = ["ImprovedGains", "ImprovedAdaptiveController", "sampled_gain_bound",
           "loop_matrix", "ABLATIONS", "CONTROLLER_SPECS"]

#: the control job's latency (release to DAC write) the co-simulation measures
#: for this law with the shipped firmware and its calibrated cost, cycles
#: (ControllerSpec.latency_cycles; tests/test_app.py ties it to the co-simulation)
LATENCY_CYCLES = 8418

#: the switchable changes (ImprovedGains boolean fields)
ABLATIONS = ("dcal", "keep_damping", "friction", "physical_robust", "projection",
             "anti_windup", "governor", "transient_freeze")


def loop_matrix(gain: float, mass: float, T: float, latency: float = 0.0,
                tau: float = 0.0) -> np.ndarray:
    """Transition matrix of one sampled velocity channel.

    ``mass v' = F`` (the motors' damping neglected: it only adds damping);
    ``F_k = -gain * y_k`` reaches the plant ``latency`` after sample ``k``
    (ZOH, the previous value before); ``y`` is the firmware's estimate: the
    count delta over the last period divided by ``T`` (the mean velocity of
    the period) through the low-pass ``y += a (vhat - y)``, ``a = T/(tau+T)``.
    State ``(v_k, y_k, F_{k-1})``.
    """
    d, m = float(latency), float(mass)
    a = T / (tau + T)
    g = float(gain)
    e = T - d
    # v_{k+1} = v_k + (d F_{k-1} + e F_k)/m,  F_k = -g y_k
    # vhat_{k+1} = v_k + (F_{k-1} (d^2/2 + d e) + F_k e^2/2)/(m T)
    cF = (d * d / 2 + d * e) / (m * T)
    cN = e * e / (2 * m * T)
    A = np.array([
        [1.0, -g * e / m, d / m],
        [a * 1.0, (1 - a) - a * g * cN, a * cF],
        [0.0, -g, 0.0]])
    return A


def sampled_gain_bound(mass: float, T: float, latency: float = 0.0, tau: float = 0.0) -> float:
    """Largest velocity-feedback gain (N s/m, or N m s/rad with an inertia)
    for which the sampled channel of :func:`loop_matrix` is stable.

    Closed form for ``latency = tau = 0``: ``2 mass / T`` (the characteristic
    polynomial is ``z^2 + (g/2 - 1) z + g/2``, ``g = gain T / mass``); else
    bisection on the spectral radius.
    """
    if not (mass > 0 and T > 0 and 0 <= latency <= T and tau >= 0):
        raise ValueError(f"sampled_gain_bound(mass={mass!r}, T={T!r}, latency={latency!r}, "
                         f"tau={tau!r}): expected mass, T > 0, 0 <= latency <= T, tau >= 0")
    rho = lambda g: max(abs(np.linalg.eigvals(loop_matrix(g, mass, T, latency, tau))))  # noqa
    lo, hi = 0.0, 2.0 * mass / T
    while rho(hi) < 1.0:
        hi *= 2
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if rho(mid) < 1.0 else (lo, mid)
    return lo


def _switch(doc):
    return param(True, BOOL, doc=doc)


@gains_dataclass
class ImprovedGains:
    """Gains and options of :class:`ImprovedAdaptiveController`; the boolean
    fields are the changes of the module docs (all True: the redesign)."""
    k1: tuple = param((3.0, 3.0, 3.0), VEC3, gt=0, unit="1/s",
                      doc="Outer-loop gains K1 on (r, phi, theta).")
    k2: tuple = param((300.0, 300.0, 20.0), VEC3, gt=0, unit="N s/m, N s/m, N m s/rad",
                      doc="Velocity-error gains (the tangential force is k2[1] r eta_phi, "
                          "as in eq. 13).")
    m0: float = param(35.0, NUMBER, gt=0, unit="kg",
                      doc="Initial m_hat, also the nominal mass of the feedback terms.")
    J0: float = param(0.93, NUMBER, gt=0, unit="kg m^2",
                      doc="Initial J_hat, also the nominal inertia of the feedback terms.")
    c0: float = param(1.0, NUMBER, ge=0, unit="N", doc="Initial robust gain.")
    fw0: float = param(0.0, NUMBER, ge=0, unit="N",
                       doc="Initial rolling-friction estimate per wheel.")
    ft0: float = param(0.0, NUMBER, ge=0, unit="N",
                       doc="Initial transverse-friction estimate per wheel.")
    lambda_m: float = param(30000.0, NUMBER, ge=0, unit="kg s/m^2",
                            doc="Mass adaptation rate (on the reference acceleration).")
    lambda_J: float = param(50.0, NUMBER, ge=0, unit="kg m^2 s/rad^2",
                            doc="Inertia adaptation rate.")
    lambda_c: float = param(50.0, NUMBER, ge=0, unit="N s/m^2",
                            doc="Robust-gain rate, per m/s outside the boundary layer.")
    lambda_f: float = param(300.0, NUMBER, ge=0, unit="N s/m",
                            doc="Friction-magnitude adaptation rate.")
    m_bounds: tuple = param((20.0, 80.0), BOUNDS, unit="kg", doc="Projection bounds of m_hat.")
    J_bounds: tuple = param((0.3, 3.0), BOUNDS, unit="kg m^2",
                            doc="Projection bounds of J_hat.")
    c_bounds: tuple = param((0.0, 10.0), BOUNDS, unit="N", doc="Projection bounds of c_hat.")
    f_bounds: tuple = param((0.0, 20.0), BOUNDS, unit="N",
                            doc="Projection bounds of the friction estimates.")
    eps: float = param(0.0, NUMBER, ge=0, unit="m/s",
                       doc="Boundary layer of the robust term; 0: chosen from the bound "
                           "(ImprovedAdaptiveController.boundary_layer).")
    bound_margin: float = param(0.5, NUMBER, gt=0, le=1,
                                doc="Fraction of the sampled-loop bound the total velocity "
                                    "gain may use.")
    bound_latency: float = param(LATENCY_CYCLES / NIOS2F_FPH2_50MHZ.clock_hz, NUMBER, ge=0,
                                 unit="s", doc="Output latency the bound is derived for "
                                               "(default: the law's co-simulated latency).")
    bound_tau: float = param(0.0, NUMBER, ge=0, unit="s",
                             doc="Velocity low-pass the bound is derived for.")
    v_resolution: float = param(0.008, NUMBER, gt=0, unit="m/s",
                                doc="Velocity resolution of the estimator (one count per "
                                    "period: 8 mm/s with the shipped encoder at 1 kHz); "
                                    "eps >= 2 v_resolution.")
    v_sigma: float = param(0.01, NUMBER, gt=0, unit="m/s",
                           doc="Velocity scale of the smooth friction direction "
                               "tanh(v / v_sigma).")
    adapt_radius: float = param(0.01, NUMBER, gt=0, unit="m",
                                doc="Position error above which transient_freeze stops the "
                                    "inertia adaptation.")
    v_pull: float = param(0.5, NUMBER, gt=0, unit="m/s",
                          doc="Largest pull-in velocity of the governor.")
    headroom: float = param(0.5, NUMBER, gt=0, le=1,
                            doc="Fraction of the voltage left after the feed-forward that the "
                                "governor may spend on pull-in.")
    r_eps: float = param(1e-3, NUMBER, gt=0, unit="m", doc="Smallest radius used.")
    dcal: bool = _switch("m_hat on the reference acceleration (desired-compensation "
                         "regressor).")
    keep_damping: bool = _switch("B Phi Z'_r instead of B q' (keep the motors' damping).")
    friction: bool = _switch("Adapted Coulomb friction compensation along the desired "
                             "wheel velocities.")
    physical_robust: bool = _switch("Robust term and dead zone on the physical velocity "
                                    "errors (m/s).")
    projection: bool = _switch("Estimates kept within their bounds.")
    anti_windup: bool = _switch("No adaptation while a wheel's demand is beyond the rail.")
    governor: bool = _switch("Pull-in speed limited to the voltage left after the "
                             "feed-forward.")
    transient_freeze: bool = _switch("No m_hat, J_hat adaptation in the pull-in transient.")

    def _validate(self):
        for name, b, x in (("m0", self.m_bounds, self.m0), ("J0", self.J_bounds, self.J0),
                           ("c0", self.c_bounds, self.c0), ("fw0", self.f_bounds, self.fw0),
                           ("ft0", self.f_bounds, self.ft0)):
            if not b[0] <= x <= b[1]:
                raise ValueError(f"ImprovedGains.{name} = {x!r}, expected within its bounds {b!r}")


def _clip(x, lo, hi):
    """``clip(x, lo, hi)`` for ``lo <= hi`` (NaN passes through, as ``numpy.clip``)."""
    return hi if x > hi else (lo if x < lo else x)


class ImprovedAdaptiveController(Controller):
    """The redesigned adaptive polar backstepping law (module docs)."""

    name = "improved"

    def __init__(self, reference, dt, u_max, *, gains: ImprovedGains = ImprovedGains(),
                 model: ModelParams = ModelParams(), float32: bool = False):
        self.gains = gains
        self.model = model
        super().__init__(reference, dt, u_max, float32=float32)
        self.polar = PolarMeasure(gains.r_eps, self.dtype)
        g = gains
        L = model.L
        lat = min(g.bound_latency, self.dt)
        #: sampled-loop bounds (N s/m translation, N m s/rad rotation)
        self.G_trans = sampled_gain_bound(g.m0, self.dt, lat, g.bound_tau)
        self.G_rot = sampled_gain_bound(g.J0, self.dt, lat, g.bound_tau)
        self.eps = g.eps if g.eps > 0 else self.boundary_layer()
        used_t = max(g.k2[0], g.k2[1]) + g.m_bounds[1] * max(g.k1[0], g.k1[1]) \
            + g.c_bounds[1] / self.eps
        used_r = g.k2[2] + g.J_bounds[1] * g.k1[2] + g.c_bounds[1] * L * L / self.eps
        #: fraction of the sampled bound used at the largest estimates
        self.bound_use = (used_t / self.G_trans, used_r / self.G_rot)
        # the law's constants, in its number type (a C port's `static const`)
        F = self.num.F
        Lf, beta = F(L), F(model.beta)
        self._k = tuple(F(v) for v in g.k1 + g.k2)
        self._geo = (Lf, F(model.alpha), beta,
                     beta * F(1.5), beta * (3 * Lf * Lf))      # B = beta diag(1.5, 1.5, 3 L^2)
        self._rates = (F(g.lambda_m), F(g.lambda_J), F(g.lambda_c), F(g.lambda_f))
        self._nominal = (F(g.m0), F(g.J0))
        self._lim = (F(g.v_sigma), F(g.v_pull), F(g.headroom), F(self.eps), F(g.adapt_radius),
                     F(0.05) * self._um, F(1.5) * beta, F(0.05))
        self._mb, self._Jb, self._cb, self._fb = (
            (F(b[0]), F(b[1])) for b in (g.m_bounds, g.J_bounds, g.c_bounds, g.f_bounds))

    def boundary_layer(self) -> float:
        """``eps`` (m/s): the smallest layer for which the total velocity gain at
        the largest estimates stays below ``bound_margin`` of the sampled bound
        in both the translation and the rotation channel, and not below twice
        the velocity resolution."""
        g, L = self.gains, self.model.L
        c = g.c_bounds[1]
        room_t = g.bound_margin * self.G_trans - max(g.k2[0], g.k2[1]) \
            - g.m_bounds[1] * max(g.k1[0], g.k1[1])
        room_r = g.bound_margin * self.G_rot - g.k2[2] - g.J_bounds[1] * g.k1[2]
        if room_t <= 0 or room_r <= 0:
            raise ValueError(f"ImprovedGains k1 = {g.k1!r}, k2 = {g.k2!r}: the feedback alone "
                             f"exceeds {g.bound_margin} of the sampled bound "
                             f"({self.G_trans:.0f} N s/m, {self.G_rot:.0f} N m s/rad)")
        return max(c / room_t, c * L * L / room_r, 2 * g.v_resolution)

    def _initial_state(self):
        g, F = self.gains, self.num.F
        return (F(g.m0), F(g.J0), F(g.c0), F(g.fw0), F(g.ft0))

    def reset(self):
        super().reset()
        self.polar.reset()

    def law(self, meas: Measurement, t: float, state):
        num = self.num
        F, cos, sin, tanh = num.F, num.cos, num.sin, num.tanh
        one, zero = num.one, num.zero
        g = self.gains
        k11, k12, k13, k21, k22, k23 = self._k
        L, alpha, beta, B1, B3 = self._geo
        vs, v_pull, headroom, eps, adapt_radius, u_floor, beta15, bl_rad = self._lim
        um = self._um
        if self.float32:
            Zd, dZd, ddZd, rpose, rrate = self._ref(t)
            pose, rate = self._meas(meas)
        else:                                              # _ref and _meas of a float law
            Zd, dZd, ddZd, rpose, rrate = self._at(float(t))
            p, q = meas.pose, meas.pose_rate
            pose = (float(p[0]), float(p[1]), float(p[2]))
            rate = (float(q[0]), float(q[1]), float(q[2]))
        Z, Zdot, clamped = self.polar.measure(*pose, *rate, Zd[1])
        mh, Jh, ch, fwh, fth = tuple(map(F, state)) if self.float32 else state
        r, phi, th = Z
        rdot, phidot, thdot = Zdot
        cp, sp = cos(phi), sin(phi)
        Ze = (r - Zd[0], phi - Zd[1], th - Zd[2])
        # h = (1, r, L): polar -> physical (m/s) scale;  w = K1 Ze: pull-in, polar units
        w1, w2, w3 = k11 * Ze[0], k12 * Ze[1], k13 * Ze[2]
        # the kinematics helpers written out (firmware.kinematics, the same expressions)
        s0, c0 = sin(th), cos(th)                          # kin.wheel_normals_sc
        c1 = -0.5 * c0 - _S3 * s0
        s1_ = -0.5 * s0 + _S3 * c0
        c2 = -0.5 * c0 + _S3 * s0
        s2_ = -0.5 * s0 - _S3 * c0
        # --- feed-forward along the reference (noise-free) -------------------
        rd, phid = Zd[0], Zd[1]
        rdd1, phid1 = dZd[0], dZd[1]
        cd, sd = cos(phid), sin(phid)
        # a_d = Phi(Zd) Zd'' + Gamma(Zd, Zd'): radial and tangential parts rotated by phi_d
        a_rad = ddZd[0] - rd * phid1 * phid1
        a_tan = rd * ddZd[1] + 2 * rdd1 * phid1
        ad1, ad2, ad3 = a_rad * cd - a_tan * sd, a_rad * sd + a_tan * cd, ddZd[2]
        qx, qy, qt = rrate                                 # q_d'
        V1 = -s0 * qx + c0 * qy + L * qt                   # V_d = P q_d' (kin.rim_speeds_n)
        V2 = -s1_ * qx + c1 * qy + L * qt
        V3 = -s2_ * qx + c2 * qy + L * qt
        f1, f2, f3 = tanh(V1 / vs), tanh(V2 / vs), tanh(V3 / vs)
        Yw1 = -s0 * f1 - s1_ * f2 - s2_ * f3               # kin.PT_apply
        Yw2 = c0 * f1 + c1 * f2 + c2 * f3
        Yw3 = L * (f1 + f2 + f3)
        t1 = c0 * qx + s0 * qy                             # n_i . v_d (kin.normal_speeds)
        t2 = c1 * qx + s1_ * qy
        t3 = c2 * qx + s2_ * qy
        a1, a2, a3 = tanh(t1 / vs), tanh(t2 / vs), tanh(t3 / vs)
        Yt1 = a1 * c0 + a2 * c1 + a3 * c2                  # kin.normals_combine
        Yt2 = a1 * s0 + a2 * s1_ + a3 * s2_
        Ff1 = mh * ad1 + B1 * qx
        Ff2 = mh * ad2 + B1 * qy
        Ff3 = Jh * ad3 + B3 * qt
        if g.friction:
            Ff1 = Ff1 + fwh * Yw1 + fth * Yt1
            Ff2 = Ff2 + fwh * Yw2 + fth * Yt2
            Ff3 = Ff3 + fwh * Yw3                          # Yt_3 = 0
        # --- governor: limit the pull-in speed to the voltage budget ----------
        kap1 = kap2 = kap3 = one
        if g.governor:
            w = Ff3 / (3.0 * L)                            # kin.P_inv_T_apply
            p1 = _K23 * (-s0 * Ff1 + c0 * Ff2) + w
            p2 = _K23 * (-s1_ * Ff1 + c1 * Ff2) + w
            p3 = _K23 * (-s2_ * Ff1 + c2 * Ff2) + w
            u_ff = max(abs(p1), abs(p2), abs(p3)) / alpha
            room = max(um - u_ff, u_floor)
            vlim = min(v_pull, headroom * room * alpha / beta15)
            wp2, wp3 = r * w2, L * w3                      # h w (h_1 = 1)
            nxy = num.sqrt(w1 * w1 + wp2 * wp2)
            if nxy > vlim:
                kap1 = kap2 = vlim / nxy
            if abs(wp3) > vlim:
                kap3 = vlim / abs(wp3)
        Zr1, Zr2, Zr3 = dZd[0] - kap1 * w1, dZd[1] - kap2 * w2, dZd[2] - kap3 * w3
        e1, e2, e3 = rdot - Zr1, phidot - Zr2, thdot - Zr3     # eta = Z' - Z'_r
        s1, s2, s3 = e1, r * e2, L * e3                    # radial, tangential, rim (m/s)
        # --- mass terms: adapted on a_d, nominal on the error-dependent rest ---
        G1 = -2.0 * rdot * phidot * sp - r * phidot * phidot * cp     # kin.Gamma
        G2 = 2.0 * rdot * phidot * cp - r * phidot * phidot * sp
        i1 = ddZd[0] - kap1 * k11 * e1                     # polar accel. (paper: Zd'' - K1 eta)
        i2 = ddZd[1] - kap2 * k12 * e2
        i3 = ddZd[2] - kap3 * k13 * e3
        as1, as2 = cp * i1 - r * sp * i2, sp * i1 + r * cp * i2       # kin.Phi_apply
        as1, as2, as3 = as1 + G1, as2 + G2, i3
        if g.dcal:
            m_n, J_n = self._nominal
            Fm1 = mh * ad1 + m_n * (as1 - ad1)
            Fm2 = mh * ad2 + m_n * (as2 - ad2)
            Fm3 = Jh * ad3 + J_n * (as3 - ad3)
            reg1, reg2, reg3 = ad1, ad2, ad3
        else:
            Fm1, Fm2, Fm3 = mh * as1, mh * as2, Jh * as3
            reg1, reg2, reg3 = as1, as2, as3
        # --- damping ---------------------------------------------------------
        if g.keep_damping:
            qr1, qr2 = cp * Zr1 - r * sp * Zr2, sp * Zr1 + r * cp * Zr2   # kin.Phi_apply
            Fb1, Fb2, Fb3 = B1 * qr1, B1 * qr2, B3 * Zr3
        else:
            Fb1, Fb2, Fb3 = B1 * rate[0], B1 * rate[1], B3 * rate[2]
        # --- feedback and robust term in the polar frame (radial, tangential, torque)
        # sat(x) = clip(x, -1, 1), written out (a call costs more than the test)
        if g.physical_robust:
            q1, q2, q3 = s1 / eps, s2 / eps, s3 / eps
        else:
            q1, q2, q3 = e1 / bl_rad, e2 / bl_rad, e3 / bl_rad
        q1 = one if q1 > one else (-one if q1 < -one else q1)
        q2 = one if q2 > one else (-one if q2 < -one else q2)
        q3 = one if q3 > one else (-one if q3 < -one else q3)
        if g.physical_robust:
            rb1, rb2, rb3 = ch * q1, ch * q2, ch * (L * q3)
        else:
            rb1, rb2, rb3 = ch * q1, ch * (r * q2), ch * q3
        fb1 = k21 * e1 + rb1
        fb2 = k22 * r * e2 + rb2
        fb3 = k23 * e3 + rb3
        Fx = Fm1 + Fb1 + -(cp * fb1 - sp * fb2)
        Fy = Fm2 + Fb2 + -(sp * fb1 + cp * fb2)
        Ft = Fm3 + Fb3 + -fb3
        if g.friction:
            Fx = Fx + fwh * Yw1 + fth * Yt1
            Fy = Fy + fwh * Yw2 + fth * Yt2
            Ft = Ft + fwh * Yw3
        w = Ft / (3.0 * L)                                 # U = (P^T)^-1 F / alpha
        u1 = (_K23 * (-s0 * Fx + c0 * Fy) + w) / alpha     # (kin.P_inv_T_apply)
        u2 = (_K23 * (-s1_ * Fx + c1 * Fy) + w) / alpha
        u3 = (_K23 * (-s2_ * Fx + c2 * Fy) + w) / alpha
        Ud = (u1, u2, u3)
        U = (um if u1 > um else (-um if u1 < -um else u1),
             um if u2 > um else (-um if u2 < -um else u2),
             um if u3 > um else (-um if u3 < -um else u3))
        # --- adaptation --------------------------------------------------------
        lm, lJ, lc, lf = self._rates
        sc1, sc2, sc3 = cp * s1 - sp * s2, sp * s1 + cp * s2, e3   # s = Phi eta (physical)
        dm = -lm * (sc1 * reg1 + sc2 * reg2)
        dJ = -lJ * sc3 * reg3
        if g.physical_robust:                              # dead zone: nothing inside the layer
            d1, d2, d3 = abs(s1) - eps, abs(s2) - eps, abs(s3) - eps
            dc = lc * ((d1 if d1 > zero else zero) + (d2 if d2 > zero else zero)
                       + (d3 if d3 > zero else zero))
        else:
            dc = lc * (abs(e1) + abs(e2) + abs(e3))
        if g.friction:
            dfw = -lf * (sc1 * Yw1 + sc2 * Yw2 + sc3 * Yw3)
            dft = -lf * (sc1 * Yt1 + sc2 * Yt2)            # Yt_3 = 0
        else:
            dfw = dft = zero
        if g.anti_windup and (abs(u1) > um or abs(u2) > um or abs(u3) > um):
            dm = dJ = dc = dfw = dft = zero
        if g.transient_freeze:
            rz = r * Ze[1]
            if ((g.governor and (kap1 < one or kap3 < one))
                    or num.sqrt(Ze[0] * Ze[0] + rz * rz) > adapt_radius
                    or abs(L * Ze[2]) > adapt_radius):
                dm = dJ = zero
        if g.projection:                                   # est + dt est' kept in [lo, hi]
            dt = self._dt
            # _clip(x, lo, hi) written out
            (mlo, mhi), (jlo, jhi), (clo, chi), (flo, fhi) = self._mb, self._Jb, self._cb, self._fb
            x = mh + dt * dm
            dm = ((mhi if x > mhi else (mlo if x < mlo else x)) - mh) / dt
            x = Jh + dt * dJ
            dJ = ((jhi if x > jhi else (jlo if x < jlo else x)) - Jh) / dt
            x = ch + dt * dc
            dc = ((chi if x > chi else (clo if x < clo else x)) - ch) / dt
            x = fwh + dt * dfw
            dfw = ((fhi if x > fhi else (flo if x < flo else x)) - fwh) / dt
            x = fth + dt * dft
            dft = ((fhi if x > fhi else (flo if x < flo else x)) - fth) / dt
        est_dot = (dm, dJ, dc, dfw, dft)
        # the NamedTuples built with tuple.__new__ (their generated __new__ does the same)
        diag = _tuple_new(Diagnostics, (float(mh), float(Jh), float(ch), Z, Zd, Ze,
                                        (e1, e2, e3), rpose, NAN3, clamped))
        return _tuple_new(ControlOutput, (U, Ud, diag)), est_dot


CONTROLLER_SPECS = (ControllerSpec(
    name="improved", cls=ImprovedAdaptiveController, gains=ImprovedGains, shared=("model",),
    # eta, governor, a_d, friction regressors (P^T tanh, 3 normals), Gamma, a_state,
    # P^-T F / alpha, clip, 5 updates, projection (5 clamps)
    ops=ops_sum(REF_OPS, POLAR_OPS, dict(add=110, mul=150, div=12, sqrt=1, cmp=30, neg=6,
                                         sin=4, cos=4, calls=12)),
    summary="the redesigned adaptive law for the sampled loop (docs/controller.md)",
    latency_cycles=LATENCY_CYCLES),)
