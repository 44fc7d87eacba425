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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .common import (Controller, ControlOutput, Diagnostics, Measurement, ModelParams,
                     P_inv, P_matrix, PolarMeasure, vec3)

__all__ = ["ImprovedGains", "ImprovedAdaptiveController", "sampled_gain_bound",
           "loop_matrix", "ABLATIONS"]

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


def _bounds2(v, name):
    try:
        lo, hi = (float(a) for a in v)
    except (TypeError, ValueError):
        raise ValueError(f"ImprovedGains.{name} = {v!r}, expected (low, high)") from None
    if not (0 <= lo < hi and math.isfinite(hi)):
        raise ValueError(f"ImprovedGains.{name} = {v!r}, expected 0 <= low < high")
    return (lo, hi)


@dataclass(frozen=True)
class ImprovedGains:
    """Gains and options of :class:`ImprovedAdaptiveController`.

    Attributes
    ----------
    k1 : 3 floats
        Outer-loop gains ``K1`` (1/s) on ``(r, phi, theta)``.
    k2 : 3 floats
        Velocity-error gains: N s/m for the radial and tangential channels
        (the tangential force is ``k2[1] * r * eta_phi``, as in eq. 13), N m s/rad
        for theta.
    m0, J0 : float
        Initial estimates, also the nominal values of the feedback terms.
    c0 : float
        Initial robust gain, N.
    fw0, ft0 : float
        Initial rolling / transverse friction estimates, N per wheel.
    lambda_m, lambda_J, lambda_c, lambda_f : float
        Adaptation rates (kg s/m², kg m² s/rad², N s/m² (per m/s outside the layer),
        N s/m).
    m_bounds, J_bounds, c_bounds, f_bounds : (low, high)
        Projection bounds: kg, kg m², N, N.
    eps : float
        Boundary layer of the robust term, m/s; 0: chosen from the bound
        (see :meth:`ImprovedAdaptiveController.boundary_layer`).
    bound_margin : float
        Fraction of the sampled-loop bound the total velocity gain may use.
    bound_latency, bound_tau : float
        Output latency and velocity low-pass (s) the bound is derived for.
    v_resolution : float
        Velocity resolution of the estimator, m/s (one count per period:
        8 mm/s with the shipped encoder at 1 kHz); ``eps >= 2 v_resolution``.
    v_sigma : float
        Velocity scale of the smooth friction direction ``tanh(v / v_sigma)``, m/s.
    v_pull : float
        Largest pull-in velocity of the governor, m/s.
    headroom : float
        Fraction of the voltage left after the feed-forward that the governor
        may spend on pull-in.
    r_eps : float
        Smallest radius used, m.
    adapt_radius : float
        Position error (m) above which ``transient_freeze`` stops the inertia
        adaptation.
    dcal, keep_damping, friction, physical_robust, projection, anti_windup, governor, \
transient_freeze : bool
        The changes (module docs); all True by default.
    """
    k1: tuple = (3.0, 3.0, 3.0)
    k2: tuple = (300.0, 300.0, 20.0)
    m0: float = 35.0
    J0: float = 0.93
    c0: float = 1.0
    fw0: float = 0.0
    ft0: float = 0.0
    lambda_m: float = 30000.0
    lambda_J: float = 50.0
    lambda_c: float = 50.0
    lambda_f: float = 300.0
    m_bounds: tuple = (20.0, 80.0)
    J_bounds: tuple = (0.3, 3.0)
    c_bounds: tuple = (0.0, 10.0)
    f_bounds: tuple = (0.0, 20.0)
    eps: float = 0.0
    bound_margin: float = 0.5
    bound_latency: float = 122e-6
    bound_tau: float = 0.0
    v_resolution: float = 0.008
    v_sigma: float = 0.01
    adapt_radius: float = 0.01
    v_pull: float = 0.5
    headroom: float = 0.5
    r_eps: float = 1e-3
    dcal: bool = True
    keep_damping: bool = True
    friction: bool = True
    physical_robust: bool = True
    projection: bool = True
    anti_windup: bool = True
    governor: bool = True
    transient_freeze: bool = True

    def __post_init__(self):
        k1 = vec3(self.k1, "ImprovedGains.k1")
        k2 = vec3(self.k2, "ImprovedGains.k2")
        if min(k1) <= 0 or min(k2) <= 0:
            raise ValueError(f"ImprovedGains k1 = {self.k1!r}, k2 = {self.k2!r}, "
                             "expected positive entries")
        object.__setattr__(self, "k1", k1)
        object.__setattr__(self, "k2", k2)
        for name in ("m0", "J0", "v_resolution", "v_sigma", "v_pull", "r_eps", "adapt_radius"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 \
                    or not math.isfinite(v):
                raise ValueError(f"ImprovedGains.{name} = {v!r}, expected a number > 0")
        for name in ("c0", "fw0", "ft0", "lambda_m", "lambda_J", "lambda_c", "lambda_f",
                     "eps", "bound_latency", "bound_tau"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0 \
                    or not math.isfinite(v):
                raise ValueError(f"ImprovedGains.{name} = {v!r}, expected a number >= 0")
        for name in ("bound_margin", "headroom"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v <= 1:
                raise ValueError(f"ImprovedGains.{name} = {v!r}, expected a number in (0, 1]")
        for name in ("m_bounds", "J_bounds", "c_bounds", "f_bounds"):
            object.__setattr__(self, name, _bounds2(getattr(self, name), name))
        for name in ABLATIONS:
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"ImprovedGains.{name} = {getattr(self, name)!r}, "
                                 "expected true or false")
        for name, b, x in (("m0", self.m_bounds, self.m0), ("J0", self.J_bounds, self.J0),
                           ("c0", self.c_bounds, self.c0), ("fw0", self.f_bounds, self.fw0),
                           ("ft0", self.f_bounds, self.ft0)):
            if not b[0] <= x <= b[1]:
                raise ValueError(f"ImprovedGains.{name} = {x!r}, expected within its bounds {b!r}")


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
        g = self.gains
        return np.array([g.m0, g.J0, g.c0, g.fw0, g.ft0], dtype=self.dtype)

    def reset(self):
        super().reset()
        self.polar.reset()

    def law(self, meas: Measurement, t: float, state: np.ndarray):
        d = self.dtype
        g, mdl = self.gains, self.model
        Zd, dZd, ddZd, rpose, rrate = self._ref(t)
        pose = np.asarray(meas.pose, dtype=d)
        rate = np.asarray(meas.pose_rate, dtype=d)
        Z, Zdot, clamped = self.polar(pose, rate, Zd[1])
        est = np.asarray(state, dtype=d)
        mh, Jh, ch, fwh, fth = (est[i] for i in range(5))
        k1 = np.asarray(g.k1, dtype=d)
        k2 = np.asarray(g.k2, dtype=d)
        L, alpha, beta = d(mdl.L), d(mdl.alpha), d(mdl.beta)
        r, phi, th = Z[0], Z[1], pose[2]
        rdot, phidot = Zdot[0], Zdot[1]
        cp, sp = np.cos(phi), np.sin(phi)
        Ze = Z - Zd
        h = np.array([1, r, L], dtype=d)              # polar -> physical (m/s) scale
        w = k1 * Ze                                    # pull-in, polar units
        Pt_inv = P_inv(th, mdl.L, d).T                 # (P^T)^-1
        # --- feed-forward along the reference (noise-free) -------------------
        rd, phid = Zd[0], Zd[1]
        rdd1, phid1 = dZd[0], dZd[1]
        cd, sd = np.cos(phid), np.sin(phid)
        a_rad = ddZd[0] - rd * phid1 * phid1
        a_tan = rd * ddZd[1] + 2 * rdd1 * phid1
        a_d = np.array([a_rad * cd - a_tan * sd, a_rad * sd + a_tan * cd, ddZd[2]], dtype=d)
        qd_dot = np.asarray(rrate, dtype=d)
        Pm = P_matrix(th, mdl.L, d)
        Vd = Pm @ qd_dot
        ang = th + np.array([0, 2 * np.pi / 3, 4 * np.pi / 3], dtype=d)
        nrm = np.stack([np.cos(ang), np.sin(ang)], axis=1).astype(d)
        Yw = Pm.T @ np.tanh(Vd / d(g.v_sigma))
        st = np.tanh((nrm @ qd_dot[:2]) / d(g.v_sigma))
        Yt = np.array([st @ nrm[:, 0], st @ nrm[:, 1], 0], dtype=d)
        Bdiag = beta * np.array([1.5, 1.5, 3 * L * L], dtype=d)
        F_ff = mh * np.array([a_d[0], a_d[1], 0], dtype=d) + np.array([0, 0, Jh * a_d[2]], dtype=d) \
            + Bdiag * qd_dot
        if g.friction:
            F_ff = F_ff + fwh * Yw + fth * Yt
        # --- governor: limit the pull-in speed to the voltage budget ----------
        kappa = np.ones(3, dtype=d)
        if g.governor:
            u_ff = np.max(np.abs(Pt_inv @ F_ff)) / alpha
            room = max(d(self.u_max) - u_ff, d(0.05) * d(self.u_max))
            vlim = min(d(g.v_pull), d(g.headroom) * room * alpha / (d(1.5) * beta))
            wp = h * w
            nxy = np.hypot(wp[0], wp[1])
            if nxy > vlim:
                kappa[0:2] = vlim / nxy
            if abs(wp[2]) > vlim:
                kappa[2] = vlim / abs(wp[2])
        Zr_dot = dZd - kappa * w
        eta = Zdot - Zr_dot
        s_p = h * eta                                  # radial, tangential, rim (m/s)
        # --- mass terms: adapted on a_d, nominal on the error-dependent rest ---
        G1 = d(-2) * rdot * phidot * sp - r * phidot * phidot * cp
        G2 = d(2) * rdot * phidot * cp - r * phidot * phidot * sp
        inner_a = ddZd - kappa * k1 * eta              # polar accel. (paper: Zd'' - K1 eta)
        a_state = np.array([cp * inner_a[0] - r * sp * inner_a[1] + G1,
                            sp * inner_a[0] + r * cp * inner_a[1] + G2, inner_a[2]], dtype=d)
        if g.dcal:
            m_n, J_n = d(g.m0), d(g.J0)
            F_m = np.array([mh * a_d[0] + m_n * (a_state[0] - a_d[0]),
                            mh * a_d[1] + m_n * (a_state[1] - a_d[1]),
                            Jh * a_d[2] + J_n * (a_state[2] - a_d[2])], dtype=d)
            reg = a_d
        else:
            F_m = np.array([mh * a_state[0], mh * a_state[1], Jh * a_state[2]], dtype=d)
            reg = a_state
        # --- damping ---------------------------------------------------------
        if g.keep_damping:
            qr = np.array([cp * Zr_dot[0] - r * sp * Zr_dot[1],
                           sp * Zr_dot[0] + r * cp * Zr_dot[1], Zr_dot[2]], dtype=d)
            F_b = Bdiag * qr
        else:
            F_b = Bdiag * rate
        # --- feedback and robust term in the polar frame (radial, tangential, torque)
        if g.physical_robust:
            e = d(self.eps)
            sat = np.clip(s_p / e, -1, 1)
            rob = ch * np.array([sat[0], sat[1], L * sat[2]], dtype=d)
        else:
            sat = np.clip(eta / d(0.05), -1, 1)
            rob = ch * np.array([sat[0], r * sat[1], sat[2]], dtype=d)
        fb = np.array([k2[0] * eta[0], k2[1] * r * eta[1], k2[2] * eta[2]], dtype=d) + rob
        F_fb = np.array([-(cp * fb[0] - sp * fb[1]), -(sp * fb[0] + cp * fb[1]), -fb[2]], dtype=d)
        F = F_m + F_b + F_fb
        if g.friction:
            F = F + fwh * Yw + fth * Yt
        Ud = (Pt_inv @ F) / alpha
        um = d(self.u_max)
        U = np.clip(Ud, -um, um)
        # --- adaptation --------------------------------------------------------
        s_c = np.array([cp * s_p[0] - sp * s_p[1], sp * s_p[0] + cp * s_p[1], eta[2]], dtype=d)
        dm = -d(g.lambda_m) * (s_c[0] * reg[0] + s_c[1] * reg[1])
        dJ = -d(g.lambda_J) * s_c[2] * reg[2]
        if g.physical_robust:
            dz = np.maximum(np.abs(s_p) - d(self.eps), 0)
        else:
            dz = np.abs(eta)
        dc = d(g.lambda_c) * np.sum(dz)
        if g.friction:
            dfw = -d(g.lambda_f) * (s_c @ Yw)
            dft = -d(g.lambda_f) * (s_c @ Yt)
        else:
            dfw = dft = d(0)
        est_dot = np.array([dm, dJ, dc, dfw, dft], dtype=d)
        if g.anti_windup and np.any(np.abs(Ud) > um):
            est_dot[:] = 0
        if g.transient_freeze and ((g.governor and kappa.min() < 1)
                                   or math.hypot(Ze[0], r * Ze[1]) > g.adapt_radius
                                   or abs(L * Ze[2]) > g.adapt_radius):
            est_dot[:2] = 0
        if g.projection:
            lo = np.array([g.m_bounds[0], g.J_bounds[0], g.c_bounds[0], g.f_bounds[0],
                           g.f_bounds[0]], dtype=d)
            hi = np.array([g.m_bounds[1], g.J_bounds[1], g.c_bounds[1], g.f_bounds[1],
                           g.f_bounds[1]], dtype=d)
            nxt = np.clip(est + d(self.dt) * est_dot, lo, hi)
            est_dot = ((nxt - est) / d(self.dt)).astype(d)
        diag = Diagnostics(float(mh), float(Jh), float(ch), Z, Zd, Ze, eta, rpose,
                           np.full(3, np.nan), clamped)
        return ControlOutput(U.astype(d), Ud.astype(d), diag), est_dot
