"""Frozen copy of the numpy control laws as of main f0aef32 (before the scalar rewrite).

Used only by ``tests/test_control_legacy.py`` to quantify how far the scalar
laws of :mod:`firmware.control` are from the numpy code they replace (the
former ``@``/``dot``/``np.sum``/array-transcendental sites differ at the last
ulp, every elementwise site is bit-identical) and by ``tests/bench_control.py``
for the before/after timings.  Do not edit: it is a measurement reference,
not a controller.  The four modules are concatenated verbatim (docstrings
shortened, relative imports removed); ``make_controller`` is that of
``firmware/control/__init__.py``; ``Controller._ref`` evaluates the reference
as ``firmware/trajectory.py`` did (``_legacy_at_scalar``, the curves' numpy
methods).
"""
# flake8: noqa
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np


def _legacy_at_scalar(traj, t: float):
    """``PolarTrajectory._at_scalar`` of main f0aef32 (numpy curve methods), frozen."""
    from firmware.trajectory import RefSample
    ph, dph, ddph = (float(v) for v in (traj.phi.f(t), traj.phi.df(t), traj.phi.ddf(t)))
    th, dth, ddth = (float(v) for v in (traj.theta.f(t), traj.theta.df(t),
                                         traj.theta.ddf(t)))
    rr, dr_, ddr_ = (float(v) for v in (traj.curve.r(ph), traj.curve.dr(ph),
                                         traj.curve.ddr(ph)))
    dr_t = dr_ * dph
    ddr_t = ddr_ * dph * dph + dr_ * ddph
    c, s = math.cos(ph), math.sin(ph)
    return RefSample(np.array([rr, ph, th]), np.array([dr_t, dph, dth]),
                     np.array([ddr_t, ddph, ddth]), np.array([rr * c, rr * s, th]),
                     np.array([dr_t * c - rr * dph * s, dr_t * s + rr * dph * c, dth]))

# ======================================================================
# firmware/control/common.py
# ======================================================================






def vec3(v, name: str) -> tuple[float, float, float]:
    """Validate a 3-vector of finite numbers; return it as a tuple of floats."""
    try:
        t = tuple(float(a) for a in v)
    except TypeError:
        raise ValueError(f"{name} = {v!r}, expected 3 numbers") from None
    if len(t) != 3 or not all(math.isfinite(a) for a in t):
        raise ValueError(f"{name} = {v!r}, expected 3 finite numbers")
    return t


@dataclass(frozen=True)
class Measurement:
    """What the controller is given at a sample (all as measured).

    Attributes
    ----------
    pose : array_like, shape (3,)
        ``(x, y, theta)`` in the world frame, m, m, rad (theta continuous).
    pose_rate : array_like, shape (3,)
        ``(x', y', theta')``, m/s, m/s, rad/s.
    wheel_speed : array_like, shape (3,)
        Wheel rim speeds ``R omega_i``, m/s, in the wheel order of ``P(theta)``.
    """
    pose: np.ndarray
    pose_rate: np.ndarray
    wheel_speed: np.ndarray


@dataclass(frozen=True)
class Diagnostics:
    """Controller internals for telemetry.  Fields a controller does not have
    are NaN.

    Attributes
    ----------
    m_hat, J_hat, c_hat : float
        Adaptive estimates, kg, kg m², N (NaN for the baselines).
    Z : ndarray (3,)
        Polar state ``(r, phi, theta)`` as the controller used it.
    Zd : ndarray (3,)
        Polar reference.
    Ze : ndarray (3,)
        ``Z - Zd``.
    eta : ndarray (3,)
        Backstepping error (adaptive only).
    ref_pose : ndarray (3,)
        Cartesian reference pose ``(x_d, y_d, theta_d)``.
    v_cmd : ndarray (3,)
        Wheel-speed command of the PI loop, m/s (baselines only).
    r_clamped : bool
        True if ``r < r_eps`` at this sample (see :class:`PolarMeasure`).
    """
    m_hat: float
    J_hat: float
    c_hat: float
    Z: np.ndarray
    Zd: np.ndarray
    Ze: np.ndarray
    eta: np.ndarray
    ref_pose: np.ndarray
    v_cmd: np.ndarray
    r_clamped: bool = False


@dataclass(frozen=True)
class ControlOutput:
    """Result of one controller update.

    Attributes
    ----------
    U : ndarray (3,)
        Wheel voltages after saturation to ``[-u_max, u_max]``, V.
    U_demand : ndarray (3,)
        Unsaturated demand, V.
    diag : Diagnostics
    """
    U: np.ndarray
    U_demand: np.ndarray
    diag: Diagnostics


@dataclass(frozen=True)
class ModelParams:
    """What the controller knows of the robot (nominal, paper 5.1).

    Attributes
    ----------
    alpha : float
        Motor force per volt, N/V.
    beta : float
        Viscous coefficient at the rim, N s/m.
    L : float
        Wheel-to-centre distance, m.
    """
    alpha: float = 0.757
    beta: float = 25.74
    L: float = 0.23

    def __post_init__(self):
        for name in ("alpha", "L"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0):
                raise ValueError(f"ModelParams.{name} = {v!r}, expected a number > 0")
        if not (isinstance(self.beta, (int, float)) and self.beta >= 0):
            raise ValueError(f"ModelParams.beta = {self.beta!r}, expected a number >= 0")


@dataclass(frozen=True)
class WheelPIGains:
    """Per-wheel PI velocity loop of the two baselines:
    ``U_i = kp e_i + ki I_i + kff v_cmd_i``, ``e_i = v_cmd_i - v_i``.

    Attributes
    ----------
    kp : float
        Proportional gain, V/(m/s).
    ki : float
        Integral gain, V/m.
    kff : float
        Velocity feed-forward, V/(m/s) (0: a plain PI loop).
    anti_windup : {"conditional", "none"}
        ``conditional``: the integrator of a wheel stops while its voltage is
        on the rail and the error drives it further into saturation.
    """
    kp: float = 150.0
    ki: float = 300.0
    kff: float = 0.0
    anti_windup: str = "conditional"

    def __post_init__(self):
        for name in ("kp", "ki", "kff"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v >= 0):
                raise ValueError(f"WheelPIGains.{name} = {v!r}, expected a number >= 0")
        if self.anti_windup not in ("conditional", "none"):
            raise ValueError(f"WheelPIGains.anti_windup = {self.anti_windup!r}, "
                             "expected 'conditional' or 'none'")


def wrap_angle(a):
    """Wrap to ``[-pi, pi)``."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def P_matrix(theta, L, dtype=np.float64) -> np.ndarray:
    """``P(theta)`` of eq. 1."""
    th = dtype(theta)
    p3 = dtype(np.pi / 3)
    a, b = p3 - th, p3 + th
    L = dtype(L)
    return np.array([[-np.sin(th), np.cos(th), L],
                     [-np.sin(a), -np.cos(a), L],
                     [np.sin(b), -np.cos(b), L]], dtype=dtype)


def P_inv(theta, L, dtype=np.float64) -> np.ndarray:
    """``P^{-1}(theta)`` of eq. 1 (closed form)."""
    th = dtype(theta)
    p3 = dtype(np.pi / 3)
    a, b = p3 - th, p3 + th
    k = dtype(2.0 / 3.0)
    l3 = dtype(1.0) / (dtype(3.0) * dtype(L))
    return np.array([[-k * np.sin(th), -k * np.sin(a), k * np.sin(b)],
                     [k * np.cos(th), -k * np.cos(a), -k * np.cos(b)],
                     [l3, l3, l3]], dtype=dtype)


def Phi_matrix(r, phi, dtype=np.float64) -> np.ndarray:
    """``Phi(r, phi)`` of eq. 5 (Cartesian from polar accelerations)."""
    c, s = np.cos(dtype(phi)), np.sin(dtype(phi))
    r = dtype(r)
    z, o = dtype(0), dtype(1)
    return np.array([[c, -r * s, z], [s, r * c, z], [z, z, o]], dtype=dtype)


class PolarMeasure:
    """Cartesian measurement -> polar state ``Z = (r, phi, theta)``, ``Z'``.

    ``phi`` is kept continuous: each new ``atan2`` is unwrapped onto the branch
    nearest the previous value (the first sample: nearest the reference
    ``phi_d``).

    Behaviour for ``r < r_eps`` (the polar model, eq. 2 and ``Phi^{-1}``, is
    undefined at ``r = 0``): the controller uses ``r = r_eps``, holds ``phi``
    at its last value (``atan2`` is meaningless there), and computes
    ``r' = (x x' + y y')/r_eps``, ``phi' = (x y' - y x')/r_eps^2``.  The
    diagnostics flag the sample with ``r_clamped``.
    """

    def __init__(self, r_eps: float, dtype=np.float64):
        if not r_eps > 0:
            raise ValueError(f"r_eps = {r_eps!r}, expected > 0 m")
        self.r_eps = r_eps
        self.dtype = dtype
        self.phi_prev = None

    def reset(self):
        self.phi_prev = None

    def __call__(self, pose, pose_rate, phi_ref):
        dt_ = self.dtype
        x, y, th = (dt_(v) for v in pose)
        xd, yd, thd = (dt_(v) for v in pose_rate)
        r = np.hypot(x, y)
        clamped = bool(r < self.r_eps)
        if self.phi_prev is None:
            self.phi_prev = float(phi_ref)
        if not clamped:
            raw = float(np.arctan2(y, x))
            phi = self.phi_prev + float(wrap_angle(raw - self.phi_prev))
        else:
            phi = self.phi_prev
        self.phi_prev = phi
        re = max(r, dt_(self.r_eps))
        rdot = (x * xd + y * yd) / re
        phidot = (x * yd - y * xd) / (re * re)
        Z = np.array([re, phi, th], dtype=dt_)
        Zdot = np.array([rdot, phidot, thd], dtype=dt_)
        return Z, Zdot, clamped


def wheel_pi_law(v_cmd, v_meas, integ, gains: WheelPIGains, u_max, dtype):
    """One evaluation of the per-wheel PI loop.

    Returns
    -------
    U, U_demand, integ_dot : ndarray (3,)
    """
    e = v_cmd - v_meas
    ud = dtype(gains.kp) * e + dtype(gains.ki) * integ + dtype(gains.kff) * v_cmd
    um = dtype(u_max)
    u = np.clip(ud, -um, um)
    idot = e.copy()
    if gains.anti_windup == "conditional":
        sat = (np.abs(ud) > um) & (np.sign(e) == np.sign(ud))
        idot[sat] = 0
    return u, ud, idot


_NAN3 = np.full(3, np.nan)


class Controller:
    """Base class: holds the reference, sample period, voltage limit, state.

    Subclasses define ``name``, ``_initial_state()`` and ``law()``.
    """

    name = "base"

    def __init__(self, reference, dt: float, u_max: float, *, float32: bool = False):
        if not (isinstance(dt, (int, float)) and dt > 0):
            raise ValueError(f"dt = {dt!r}, expected a sample period > 0 s")
        if not (isinstance(u_max, (int, float)) and u_max > 0):
            raise ValueError(f"u_max = {u_max!r}, expected a voltage limit > 0 V")
        if not hasattr(reference, "at"):
            raise ValueError(f"reference = {reference!r}, expected an object with at(t)")
        self.reference = reference
        self.dt = float(dt)
        self.u_max = float(u_max)
        self.float32 = bool(float32)
        self.dtype = np.float32 if float32 else np.float64
        self.state = self._initial_state()

    def reset(self):
        """Back to the initial estimates / empty integrators."""
        self.state = self._initial_state()

    def _initial_state(self) -> np.ndarray:
        raise NotImplementedError

    def law(self, meas: Measurement, t: float, state: np.ndarray):
        """``(ControlOutput, state_dot)`` for the given internal state."""
        raise NotImplementedError

    def update(self, meas: Measurement, t: float) -> ControlOutput:
        """One sample: output from the current state, then forward-Euler
        ``state += dt * state_dot``."""
        out, sdot = self.law(meas, t, self.state)
        self.state = (self.state + self.dtype(self.dt) * sdot).astype(self.dtype)
        return out

    def _ref(self, t):
        ref = _legacy_at_scalar(self.reference, float(t))
        d = self.dtype
        return (ref.Zd.astype(d), ref.dZd.astype(d), ref.ddZd.astype(d),
                ref.pose.astype(d), ref.pose_rate.astype(d))

# ======================================================================
# firmware/control/adaptive.py
# ======================================================================







@dataclass(frozen=True)
class AdaptiveGains:
    """Gains, adaptation rates and open choices of the adaptive controller.

    Attributes
    ----------
    k1 : 3 floats
        ``K1 = diag(k11, k12, k13)``, 1/s (paper: 1, 1, 1).
    k2 : 3 floats
        ``K2 = diag(...)`` (paper: 30, 30, 30; N s/m for r, N m s/rad for
        phi and theta in the paper's loose units).  Only diagonal ``K2``.
    lambda_m : float
        Mass adaptation rate (open choice), kg per (m²/s³).
    lambda_J : float
        Inertia adaptation rate (open choice).
    lambda_c : float
        Robust-gain adaptation rate (open choice).
    m0, J0, c0 : float
        Initial estimates m_hat(0) kg, J_hat(0) kg m², c_hat(0) (paper: c = 1).
    emod_tau : float
        e-modification time constant ``tau`` of eqs. 21-23; 0 disables it
        (laws 17-19).
    boundary_layer : float or 3 floats
        Width of ``sat(eta/width)`` replacing ``sgn(eta)``; 0 is the pure sign.
        Units of eta (m/s, rad/s, rad/s).
    r_eps : float
        Smallest radius the polar model is evaluated at, m (see
        :class:`~firmware.control.common.PolarMeasure`).
    variant : str
        Key into :data:`VARIANTS` (``"literal"``: the paper's law).
    """
    k1: tuple = (1.0, 1.0, 1.0)
    k2: tuple = (30.0, 30.0, 30.0)
    lambda_m: float = 2.0
    lambda_J: float = 0.5
    lambda_c: float = 0.2
    m0: float = 35.0
    J0: float = 0.93
    c0: float = 1.0
    emod_tau: float = 0.0
    boundary_layer: object = 0.05
    r_eps: float = 1e-3
    variant: str = "literal"

    def __post_init__(self):
        k1 = vec3(self.k1, "AdaptiveGains.k1")
        k2 = vec3(self.k2, "AdaptiveGains.k2")
        if min(k1) <= 0 or min(k2) <= 0:
            raise ValueError(f"AdaptiveGains k1 = {self.k1!r}, k2 = {self.k2!r}, "
                             "expected positive diagonal entries")
        object.__setattr__(self, "k1", k1)
        object.__setattr__(self, "k2", k2)
        for name in ("lambda_m", "lambda_J", "lambda_c", "emod_tau", "c0"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v >= 0 and math.isfinite(v)):
                raise ValueError(f"AdaptiveGains.{name} = {v!r}, expected a number >= 0")
        for name in ("m0", "J0", "r_eps"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0):
                raise ValueError(f"AdaptiveGains.{name} = {v!r}, expected a number > 0")
        bl = self.boundary_layer
        bl = (float(bl),) * 3 if isinstance(bl, (int, float)) else vec3(bl, "AdaptiveGains.boundary_layer")
        if min(bl) < 0:
            raise ValueError(f"AdaptiveGains.boundary_layer = {self.boundary_layer!r}, expected >= 0")
        object.__setattr__(self, "boundary_layer", bl)
        if self.variant not in VARIANTS:
            raise ValueError(f"AdaptiveGains.variant = {self.variant!r}, "
                             f"expected one of {sorted(VARIANTS)}")


def _sgn(eta, width, dtype):
    w = np.asarray(width, dtype=dtype)
    out = np.sign(eta)
    bl = w > 0
    out[bl] = np.clip(eta[bl] / w[bl], dtype(-1), dtype(1))
    return out.astype(dtype)


def literal_law(Z, Zdot, pose, pose_rate, Zd, dZd, ddZd, est, gains: AdaptiveGains,
                model: ModelParams, dtype=np.float64):
    """The paper's adaptive law, evaluated once (continuous time).

    Parameters
    ----------
    Z, Zdot : ndarray (3,)
        Polar state and rate ``(r, phi, theta)``.
    pose, pose_rate : ndarray (3,)
        Cartesian pose and rate (``theta`` for ``P``, ``q'`` for ``B q'``).
    Zd, dZd, ddZd : ndarray (3,)
        Reference and derivatives.
    est : ndarray (3,)
        ``(m_hat, J_hat, c_hat)``.
    gains, model
    dtype : numpy float type

    Returns
    -------
    U : ndarray (3,)
        Unsaturated voltage demand, V.
    est_dot : ndarray (3,)
    Ze, eta : ndarray (3,)
    """
    d = dtype
    k1 = np.asarray(gains.k1, dtype=d)
    k2 = np.asarray(gains.k2, dtype=d)
    mh, Jh, ch = est[0], est[1], est[2]
    r, phi = Z[0], Z[1]
    rd_, phid_ = Zdot[0], Zdot[1]
    Ze = Z - Zd
    eta = Zdot + k1 * Ze - dZd
    c, s = np.cos(phi), np.sin(phi)
    G1 = d(-2) * rd_ * phid_ * s - r * phid_ * phid_ * c
    G2 = d(2) * rd_ * phid_ * c - r * phid_ * phid_ * s
    Gamma = np.array([G1, G2, 0], dtype=d)
    Mh = np.array([mh, mh, Jh], dtype=d)
    beta, L = d(model.beta), d(model.L)
    Bq = beta * np.array([d(1.5) * pose_rate[0], d(1.5) * pose_rate[1],
                          d(3) * L * L * pose_rate[2]], dtype=d)
    sg = _sgn(eta, gains.boundary_layer, d)
    inner = Mh * ddZd - (k2 + Mh * k1) * eta - ch * sg
    F = Mh * Gamma + Bq + Phi_matrix(r, phi, d) @ inner
    U = (P_inv(pose[2], model.L, d).T @ F) / d(model.alpha)
    W = eta[0] * (c * G1 + s * G2) + eta[1] * (-s * G1 + c * G2) / r
    lm, lJ, lc = d(gains.lambda_m), d(gains.lambda_J), d(gains.lambda_c)
    dm = lm * (-(eta[0] * ddZd[0] + eta[1] * ddZd[1])
               + k1[0] * eta[0] ** 2 + k1[1] * eta[1] ** 2 - W)
    dJ = lJ * (-eta[2] * ddZd[2] + k1[2] * eta[2] ** 2)
    dc = lc * np.sum(np.abs(eta))
    if gains.emod_tau > 0:
        tn = d(gains.emod_tau) * np.sqrt(np.sum(eta * eta))
        dm = dm - lm * tn * mh
        dJ = dJ - lJ * tn * Jh
        dc = dc - lc * tn * ch
    est_dot = np.array([dm, dJ, dc], dtype=d)
    return U.astype(d), est_dot, Ze, eta


#: adaptive law variants: name -> function with the signature of literal_law
#: (``"paper"`` and ``"literal"`` are the same function: the paper's law as printed,
#: kept so that its failure on the sampled loop stays reproducible; the
#: redesign is the separate controller ``"improved"``, firmware/control/improved.py)
VARIANTS: dict[str, Callable] = {"literal": literal_law, "paper": literal_law}


def lyapunov_V2(Ze, eta, est, m, J, c, gains: AdaptiveGains) -> float:
    """``V2`` of eq. 15 for true parameters ``m, J, c``."""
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
    k1 = np.asarray(gains.k1)
    k2 = np.asarray(gains.k2)
    M = np.array([m, m, J])
    sg = _sgn(np.asarray(eta, float), gains.boundary_layer, np.float64)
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
        super().__init__(reference, dt, u_max, float32=float32)
        self.polar = PolarMeasure(gains.r_eps, self.dtype)

    def _initial_state(self):
        g = self.gains
        return np.array([g.m0, g.J0, g.c0], dtype=self.dtype)

    def reset(self):
        super().reset()
        self.polar.reset()

    def law(self, meas: Measurement, t: float, state: np.ndarray):
        d = self.dtype
        Zd, dZd, ddZd, rpose, _ = self._ref(t)
        pose = np.asarray(meas.pose, dtype=d)
        rate = np.asarray(meas.pose_rate, dtype=d)
        Z, Zdot, clamped = self.polar(pose, rate, Zd[1])
        est = np.asarray(state, dtype=d)
        Ud, est_dot, Ze, eta = self._law(Z, Zdot, pose, rate, Zd, dZd, ddZd, est,
                                         self.gains, self.model, d)
        um = d(self.u_max)
        U = np.clip(Ud, -um, um)
        nan3 = np.full(3, np.nan)
        diag = Diagnostics(float(est[0]), float(est[1]), float(est[2]), Z, Zd, Ze, eta,
                           rpose, nan3, clamped)
        return ControlOutput(U, Ud, diag), est_dot

# ======================================================================
# firmware/control/baselines.py
# ======================================================================







@dataclass(frozen=True)
class PolarKinematicGains:
    """Gains of the non-adaptive polar kinematic controller [14].

    Attributes
    ----------
    k : 3 floats
        ``K = diag(k_r, k_phi, k_theta)``, 1/s (default 1, the same outer
        bandwidth as the adaptive controller's ``K1``).
    r_eps : float
        Smallest radius used, m (same convention as the adaptive controller).
    """
    k: tuple = (1.0, 1.0, 1.0)
    r_eps: float = 1e-3

    def __post_init__(self):
        k = vec3(self.k, "PolarKinematicGains.k")
        if min(k) <= 0:
            raise ValueError(f"PolarKinematicGains.k = {self.k!r}, expected positive entries")
        object.__setattr__(self, "k", k)
        if not (isinstance(self.r_eps, (int, float)) and self.r_eps > 0):
            raise ValueError(f"PolarKinematicGains.r_eps = {self.r_eps!r}, expected > 0 m")


@dataclass(frozen=True)
class CartesianPIGains:
    """Gains of the Cartesian PI controller [7].

    Attributes
    ----------
    kp : 3 floats
        Proportional gains on ``(x, y, theta)`` error, 1/s.
    ki : 3 floats
        Integral gains, 1/s².
    """
    kp: tuple = (1.0, 1.0, 1.0)
    ki: tuple = (0.2, 0.2, 0.2)

    def __post_init__(self):
        kp = vec3(self.kp, "CartesianPIGains.kp")
        ki = vec3(self.ki, "CartesianPIGains.ki")
        if min(kp) <= 0 or min(ki) < 0:
            raise ValueError(f"CartesianPIGains kp = {self.kp!r}, ki = {self.ki!r}, "
                             "expected kp > 0, ki >= 0")
        object.__setattr__(self, "kp", kp)
        object.__setattr__(self, "ki", ki)


class PolarKinematicController(Controller):
    """Non-adaptive polar-space kinematic controller of ref. [14] + wheel PI.

    Internal state: the three wheel-PI integrators (m).
    """

    name = "polar"

    def __init__(self, reference, dt, u_max, *, gains: PolarKinematicGains = PolarKinematicGains(),
                 wheel_pi: WheelPIGains = WheelPIGains(), model: ModelParams = ModelParams(),
                 float32: bool = False):
        self.gains = gains
        self.wheel_pi = wheel_pi
        self.model = model
        super().__init__(reference, dt, u_max, float32=float32)
        self.polar = PolarMeasure(gains.r_eps, self.dtype)

    def _initial_state(self):
        return np.zeros(3, dtype=self.dtype)

    def reset(self):
        super().reset()
        self.polar.reset()

    def law(self, meas: Measurement, t: float, state: np.ndarray):
        d = self.dtype
        Zd, dZd, _, rpose, _ = self._ref(t)
        pose = np.asarray(meas.pose, dtype=d)
        rate = np.asarray(meas.pose_rate, dtype=d)
        Z, _, clamped = self.polar(pose, rate, Zd[1])
        Ze = Z - Zd
        zc = dZd - np.asarray(self.gains.k, dtype=d) * Ze
        v_cmd = P_matrix(pose[2], self.model.L, d) @ (Phi_matrix(Z[0], Z[1], d) @ zc)
        U, Ud, idot = wheel_pi_law(v_cmd, np.asarray(meas.wheel_speed, dtype=d),
                                   np.asarray(state, dtype=d), self.wheel_pi, self.u_max, d)
        nan, nan3 = float("nan"), np.full(3, np.nan)
        diag = Diagnostics(nan, nan, nan, Z, Zd, Ze, nan3, rpose, v_cmd, clamped)
        return ControlOutput(U, Ud, diag), idot


class CartesianPIController(Controller):
    """Cartesian-space PI feedback controller of ref. [7] + wheel PI.

    Internal state: ``(I_x, I_y, I_theta, I_w1, I_w2, I_w3)``: the pose-error
    integrals (m s, m s, rad s) and the wheel-PI integrators (m).
    """

    name = "cartesian"

    def __init__(self, reference, dt, u_max, *, gains: CartesianPIGains = CartesianPIGains(),
                 wheel_pi: WheelPIGains = WheelPIGains(), model: ModelParams = ModelParams(),
                 r_eps: float = 1e-3, float32: bool = False):
        self.gains = gains
        self.wheel_pi = wheel_pi
        self.model = model
        super().__init__(reference, dt, u_max, float32=float32)
        self.polar = PolarMeasure(r_eps, self.dtype)   # for diagnostics only

    def _initial_state(self):
        return np.zeros(6, dtype=self.dtype)

    def reset(self):
        super().reset()
        self.polar.reset()

    def law(self, meas: Measurement, t: float, state: np.ndarray):
        d = self.dtype
        Zd, _, _, rpose, rrate = self._ref(t)
        pose = np.asarray(meas.pose, dtype=d)
        rate = np.asarray(meas.pose_rate, dtype=d)
        st = np.asarray(state, dtype=d)
        e = rpose - pose
        qc = rrate + np.asarray(self.gains.kp, dtype=d) * e + np.asarray(self.gains.ki, dtype=d) * st[:3]
        v_cmd = P_matrix(pose[2], self.model.L, d) @ qc
        U, Ud, idot = wheel_pi_law(v_cmd, np.asarray(meas.wheel_speed, dtype=d),
                                   st[3:], self.wheel_pi, self.u_max, d)
        eint = e.copy()
        if np.any(np.abs(Ud) > d(self.u_max)):
            eint[:] = 0
        Z, _, clamped = self.polar(pose, rate, Zd[1])
        nan, nan3 = float("nan"), np.full(3, np.nan)
        diag = Diagnostics(nan, nan, nan, Z, Zd, Z - Zd, nan3, rpose, v_cmd, clamped)
        return ControlOutput(U, Ud, diag), np.concatenate([eint, idot]).astype(d)

# ======================================================================
# firmware/control/improved.py
# ======================================================================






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

# ======================================================================
# firmware/control/__init__.py
# ======================================================================





#: controller name -> (class, gains dataclass)
CONTROLLERS = {
    "adaptive": (AdaptivePolarController, AdaptiveGains),
    "polar": (PolarKinematicController, PolarKinematicGains),
    "cartesian": (CartesianPIController, CartesianPIGains),
    "improved": (ImprovedAdaptiveController, ImprovedGains),
}


def make_controller(name: str, reference, dt: float, u_max: float, **params) -> Controller:
    """Build a controller by name.

    Parameters
    ----------
    name : {"adaptive", "polar", "cartesian", "improved"}
    reference : PolarTrajectory
        The reference (anything with ``at(t)``).
    dt : float
        Sample period, s.
    u_max : float
        Voltage limit, V.
    **params
        Gains fields, or ``gains=``, ``model=``, ``wheel_pi=``, ``float32=``.

    Raises
    ------
    ValueError
        Unknown name or parameter, or an invalid value.
    """
    if name not in CONTROLLERS:
        raise ValueError(f"controller {name!r}, expected one of {sorted(CONTROLLERS)}")
    cls, gcls = CONTROLLERS[name]
    extra = {"model", "float32"} | ({"wheel_pi"} if name in ("polar", "cartesian") else set())
    if name == "cartesian":
        extra.add("r_eps")
    gfields = {f.name for f in dataclasses.fields(gcls)}
    kw = {k: params.pop(k) for k in list(params) if k in extra}
    gains = params.pop("gains", None)
    unknown = sorted(set(params) - gfields)
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown!r} for controller {name!r}, "
                         f"expected some of {sorted(gfields | extra | {'gains'})}")
    if gains is None:
        gains = gcls(**params)
    elif params:
        gains = dataclasses.replace(gains, **params)
    return cls(reference, dt, u_max, gains=gains, **kw)
