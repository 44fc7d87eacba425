"""Shared pieces of the motion controllers: interface types, the arithmetic the
laws run in, the polar measurement, the per-wheel PI velocity loop.

Interface (what the firmware calls, DESIGN.md decision 9)::

    ctrl = make_controller(name, reference, dt, u_max, **params)
    ctrl.reset()
    out = ctrl.update(Measurement(pose, pose_rate, wheel_speed), t)
    out.U            # saturated wheel voltages, V: a tuple of 3 floats
    out.U_demand     # unsaturated demand, V
    out.diag         # Diagnostics (estimates, Ze, eta, reference pose ...)

Every controller keeps its internal state (adaptive estimates, PI
integrators) in one tuple ``ctrl.state`` and computes ``law(meas, t, state)
-> (ControlOutput, state_dot)``; :meth:`Controller.update` advances the state
by forward Euler, ``state_i += dt * state_dot_i``, after computing the output
from the current state (so the output at sample k uses the estimate of sample
k). The continuous-time ideal mode integrates ``state_dot`` with the plant
instead.

Arithmetic
----------
The laws are scalar code on Python floats, written so that a line-by-line C
translation (compiled with ``-ffp-contract=off``) computes the same bits:
every sum is evaluated left to right as written, nothing is fused,
transcendental functions are glibc's (``math.sin``, ``cos``, ``atan2``,
``tanh``, ``sqrt``; never ``math.hypot``, which CPython implements itself).
``ControlOutput``, ``Diagnostics`` and the state are tuples; the telemetry
recorders turn them into arrays. Robot kinematics (eq. 1, 2, 5) come from
:mod:`firmware.kinematics`.

``float32=True`` (a Nios II with its single-precision FPU): every input
(measurement, reference, gains, model, state, ``dt``, ``u_max``) is rounded
to ``numpy.float32`` on entry and every operation then stays in single
precision (numpy >= 2 scalar promotion: a Python constant takes the
``float32`` type of the other operand). The libm calls are
:mod:`firmware.float32`'s (the double function of the single argument
rounded, after the phase wrap for a sine or cosine; the host's ``tanhf``),
and the reference is the trajectory's single-precision evaluation
(:meth:`~firmware.trajectory.PolarTrajectory.at_float32`) where it has one.
This path is slow (numpy scalars): it is the golden model of the C firmware
(``firmware/c``), which computes the same bits fast.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from firmware import float32 as f32
from firmware import kinematics as kin

from .params import CHOICE, NUMBER, gains_dataclass, param

__all__ = [
    "Measurement", "Diagnostics", "ControlOutput", "ModelParams", "WheelPIGains",
    "PolarMeasure", "P_matrix", "P_inv", "Phi_matrix", "wrap_angle", "wheel_pi_law",
    "Controller", "vec3", "Arith", "arith", "REF_OPS", "POLAR_OPS", "ops_sum",
    "SHARED_SECTIONS", "NAN3",
]


def vec3(v, name: str) -> tuple[float, float, float]:
    """Validate a 3-vector of finite numbers; return it as a tuple of floats."""
    try:
        t = tuple(float(a) for a in v)
    except TypeError:
        raise ValueError(f"{name} = {v!r}, expected 3 numbers") from None
    if len(t) != 3 or not all(math.isfinite(a) for a in t):
        raise ValueError(f"{name} = {v!r}, expected 3 finite numbers")
    return t


# --------------------------------------------------------------------------
# interface types (tuples: cheap to build at 1 kHz, converted by the recorders)
# --------------------------------------------------------------------------

class Measurement(NamedTuple):
    """What the controller is given at a sample (all as measured).

    Attributes
    ----------
    pose : 3 floats (any sequence)
        ``(x, y, theta)`` in the world frame, m, m, rad (theta continuous).
    pose_rate : 3 floats
        ``(x', y', theta')``, m/s, m/s, rad/s.
    wheel_speed : 3 floats
        Wheel rim speeds ``R omega_i``, m/s, in the wheel order of ``P(theta)``.
    """
    pose: tuple
    pose_rate: tuple
    wheel_speed: tuple


class Diagnostics(NamedTuple):
    """Controller internals for telemetry.  Fields a controller does not have
    are NaN.

    Attributes
    ----------
    m_hat, J_hat, c_hat : float
        Adaptive estimates, kg, kg m², N (NaN for the baselines).
    Z : 3 floats
        Polar state ``(r, phi, theta)`` as the controller used it.
    Zd : 3 floats
        Polar reference.
    Ze : 3 floats
        ``Z - Zd``.
    eta : 3 floats
        Backstepping error (adaptive laws only).
    ref_pose : 3 floats
        Cartesian reference pose ``(x_d, y_d, theta_d)``.
    v_cmd : 3 floats
        Wheel-speed command of the PI loop, m/s (baselines only).
    r_clamped : bool
        True if ``r < r_eps`` at this sample (see :class:`PolarMeasure`).
    """
    m_hat: float
    J_hat: float
    c_hat: float
    Z: tuple
    Zd: tuple
    Ze: tuple
    eta: tuple
    ref_pose: tuple
    v_cmd: tuple
    r_clamped: bool = False


class ControlOutput(NamedTuple):
    """Result of one controller update.

    Attributes
    ----------
    U : 3 floats
        Wheel voltages after saturation to ``[-u_max, u_max]``, V.
    U_demand : 3 floats
        Unsaturated demand, V.
    diag : Diagnostics
    """
    U: tuple
    U_demand: tuple
    diag: Diagnostics


#: the "does not have it" value of a 3-wide diagnostic
NAN3 = (math.nan, math.nan, math.nan)


@gains_dataclass
class ModelParams:
    """What the controller knows of the robot (nominal, paper 5.1)."""
    alpha: float = param(0.757, NUMBER, gt=0, unit="N/V", doc="Motor force per volt.")
    beta: float = param(25.74, NUMBER, ge=0, unit="N s/m",
                        doc="Viscous coefficient at the rim.")
    L: float = param(0.23, NUMBER, gt=0, unit="m", doc="Wheel-to-centre distance.")


@gains_dataclass
class WheelPIGains:
    """Per-wheel PI velocity loop of the two baselines:
    ``U_i = kp e_i + ki I_i + kff v_cmd_i``, ``e_i = v_cmd_i - v_i``."""
    kp: float = param(150.0, NUMBER, ge=0, unit="V/(m/s)", doc="Proportional gain.")
    ki: float = param(300.0, NUMBER, ge=0, unit="V/m", doc="Integral gain.")
    kff: float = param(0.0, NUMBER, ge=0, unit="V/(m/s)",
                       doc="Velocity feed-forward (0: a plain PI loop).")
    anti_windup: str = param("conditional", CHOICE, choices=("conditional", "none"),
                             doc="conditional: the integrator of a wheel stops while its "
                                 "voltage is on the rail and the error drives it further "
                                 "into saturation.")


#: the shared ``[controller.*]`` sections a controller may take, by keyword
SHARED_SECTIONS = {"model": ModelParams, "wheel_pi": WheelPIGains}


# --------------------------------------------------------------------------
# the arithmetic
# --------------------------------------------------------------------------

class Arith:
    """The number type a law computes in, and its libm functions.

    ``F`` rounds a value into the type (``float``, or ``numpy.float32``);
    ``sin``, ``cos``, ``atan2``, ``tanh``, ``sqrt`` return that type.
    ``zero``, ``one`` and ``pi``, ``two_pi`` are typed constants.
    """
    __slots__ = ("F", "dtype", "sin", "cos", "atan2", "tanh", "sqrt", "zero", "one", "pi",
                 "two_pi")

    def __init__(self, F, dtype):
        self.F, self.dtype = F, dtype
        if F is float:
            self.sin, self.cos, self.atan2 = math.sin, math.cos, math.atan2
            self.tanh, self.sqrt = math.tanh, math.sqrt
        else:
            # the firmware's float32 libm (firmware.float32: the phase wrap, tanhf)
            self.sin, self.cos, self.atan2 = f32.sin, f32.cos, f32.atan2
            self.tanh, self.sqrt = f32.tanh, f32.sqrt
        self.zero, self.one = F(0.0), F(1.0)
        self.pi, self.two_pi = F(math.pi), F(2.0 * math.pi)


_F64 = Arith(float, np.float64)
_F32 = Arith(np.float32, np.float32)


def arith(float32: bool | type = False) -> Arith:
    """The :class:`Arith` of double (default) or single precision (``True`` or
    ``numpy.float32``).

    Raises
    ------
    ValueError
        Single precision with a numpy whose scalar promotion turns
        ``float32 * float`` into double (numpy < 2, before NEP 50).
    """
    if not (float32 is True or float32 is np.float32):
        return _F64
    f32.check_promotion()
    return _F32


def wrap_angle(a):
    """Wrap to ``[-pi, pi)``: ``(a + pi) mod 2 pi - pi`` with the floor modulo
    (Python's ``%``; in C ``m = fmod(a + pi, 2 pi); if (m < 0) m += 2 pi``).
    Works on floats, ``numpy.float32`` scalars (single-precision constants)
    and arrays."""
    if isinstance(a, np.float32):
        return f32.wrap_pi(a)
    return (a + math.pi) % (2 * math.pi) - math.pi


# --------------------------------------------------------------------------
# matrix forms (tests, analysis; the laws use firmware.kinematics directly)
# --------------------------------------------------------------------------

def P_matrix(theta, L, dtype=np.float64) -> np.ndarray:
    """``P(theta)`` of eq. 1 as an array (:func:`firmware.kinematics.P`)."""
    return np.array(kin.P(float(theta), float(L)), dtype=dtype)


def P_inv(theta, L, dtype=np.float64) -> np.ndarray:
    """``P^{-1}(theta)`` of eq. 1 as an array (:func:`firmware.kinematics.P_inv`)."""
    return np.array(kin.P_inv(float(theta), float(L)), dtype=dtype)


def Phi_matrix(r, phi, dtype=np.float64) -> np.ndarray:
    """``Phi(r, phi)`` of eq. 5 as an array (:func:`firmware.kinematics.Phi`)."""
    return np.array(kin.Phi(float(r), float(phi)), dtype=dtype)


# --------------------------------------------------------------------------
# polar measurement
# --------------------------------------------------------------------------

class PolarMeasure:
    """Cartesian measurement -> polar state ``Z = (r, phi, theta)``, ``Z'``.

    ``phi`` is kept continuous: each new ``atan2`` is unwrapped onto the branch
    nearest the previous value (the first sample: nearest the reference
    ``phi_d``): ``phi = phi_prev + wrap_angle(atan2(y, x) - phi_prev)``.

    Behaviour for ``r < r_eps`` (the polar model, eq. 2 and ``Phi^{-1}``, is
    undefined at ``r = 0``): the controller uses ``r = r_eps``, holds ``phi``
    at its last value (``atan2`` is meaningless there), and computes
    ``r' = (x x' + y y')/r_eps``, ``phi' = (x y' - y x')/r_eps^2``.  The
    diagnostics flag the sample with ``r_clamped``.

    ``r = sqrt(x*x + y*y)`` (not ``hypot``: see the module docs). With
    ``float32`` the unwrapped ``phi`` is single precision too.
    """

    def __init__(self, r_eps: float, dtype=np.float64):
        if not r_eps > 0:
            raise ValueError(f"r_eps = {r_eps!r}, expected > 0 m")
        self.r_eps = r_eps
        self.dtype = dtype
        self.num = arith(dtype)
        self._r_eps = self.num.F(r_eps)
        self.phi_prev = None

    def reset(self):
        self.phi_prev = None

    def measure(self, x, y, th, xd, yd, thd, phi_ref):
        """As :meth:`__call__`, from scalars already of the controller's type.

        Returns
        -------
        Z, Zdot : 3-tuples
            ``(r, phi, theta)``, ``(r', phi', theta')``.
        clamped : bool
        """
        num = self.num
        r = num.sqrt(x * x + y * y)
        clamped = bool(r < self._r_eps)
        prev = self.phi_prev
        if prev is None:
            prev = num.F(phi_ref)
        if not clamped:
            pi = num.pi                                   # wrap_angle, written out
            phi = prev + ((num.atan2(y, x) - prev + pi) % num.two_pi - pi)
        else:
            phi = prev
        self.phi_prev = phi
        re = self._r_eps if self._r_eps > r else r       # max(r, r_eps)
        rdot, phidot = kin.polar_rates(x, y, xd, yd, re)
        return (re, phi, th), (rdot, phidot, thd), clamped

    def __call__(self, pose, pose_rate, phi_ref):
        """Polar state and rate of the Cartesian ``pose`` and ``pose_rate``
        (3 numbers each); see :meth:`measure`."""
        F = self.num.F
        x, y, th = (F(v) for v in pose)
        xd, yd, thd = (F(v) for v in pose_rate)
        return self.measure(x, y, th, xd, yd, thd, phi_ref)


# --------------------------------------------------------------------------
# the baselines' wheel PI loop
# --------------------------------------------------------------------------

def wheel_pi_law(v_cmd, v_meas, integ, gains: WheelPIGains, u_max, dtype=np.float64):
    """One evaluation of the per-wheel PI velocity loop, per wheel ``i``::

        e_i   = v_cmd_i - v_i
        U_d,i = kp e_i + ki I_i + kff v_cmd_i,    U_i = clip(U_d,i, -u_max, u_max)
        I_i'  = e_i, or 0 with conditional anti-windup while |U_d,i| > u_max
                and sgn(e_i) = sgn(U_d,i)

    Parameters
    ----------
    v_cmd, v_meas, integ : 3 floats
        Command, measured rim speeds (m/s), integrators (m), of the type of ``dtype``.
    gains : WheelPIGains
    u_max : float
        Rail, V.
    dtype : numpy float type

    Returns
    -------
    U, U_demand, integ_dot : 3-tuples
    """
    num = arith(dtype)
    F = num.F
    kp, ki, kff, um = F(gains.kp), F(gains.ki), F(gains.kff), F(u_max)
    cond = gains.anti_windup == "conditional"
    zero = num.zero
    U, Ud, idot = [], [], []
    for vc, v, I in zip(v_cmd, v_meas, integ):
        e = vc - v
        ud = kp * e + ki * I + kff * vc
        U.append(um if ud > um else (-um if ud < -um else ud))
        Ud.append(ud)
        if cond and abs(ud) > um and ((e > zero and ud > zero) or (e < zero and ud < zero)):
            e = zero                       # on the rail and the error pushes further
        idot.append(e)
    return tuple(U), tuple(Ud), tuple(idot)


# --------------------------------------------------------------------------
# CPU cost of the shared parts (firmware.app charges a law's ops per sample)
# --------------------------------------------------------------------------

#: the reference evaluation (a polar curve: 2 sinf/cosf pairs for k*phi and phi)
REF_OPS = dict(add=12, mul=20, sin=2, cos=2)
#: PolarMeasure: r, atan2, unwrap, r', phi'
POLAR_OPS = dict(add=6, mul=7, div=2, sqrt=1, cmp=3, atan2=1)


def ops_sum(*parts: dict, **extra: int) -> dict:
    """Sum op-count dicts (``{"add": 12, "mul": 20, ...}``)."""
    out: dict = {}
    for p in parts + (extra,):
        for k, v in p.items():
            out[k] = out.get(k, 0) + v
    return out


# --------------------------------------------------------------------------
# the base class
# --------------------------------------------------------------------------

_REF_KEYS = ("Zd", "dZd", "ddZd", "pose", "pose_rate")


def _scalar_reference(reference):
    """``t -> (Zd, dZd, ddZd, pose, pose_rate)`` as float tuples: the
    reference's ``at_scalar`` if it has one, else its ``at`` converted."""
    f = getattr(reference, "at_scalar", None)
    if f is not None:
        return f

    def at(t):
        s = reference.at(t)
        return tuple(tuple(float(v) for v in getattr(s, k)) for k in _REF_KEYS)
    return at


class Controller:
    """Base class: holds the reference, sample period, voltage limit, state.

    Subclasses define ``name``, ``_initial_state()`` (a tuple) and ``law()``.
    ``self.num`` is the :class:`Arith` of the controller's precision and
    ``self.dtype`` its numpy type (for callers that keep the state in arrays).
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
        self.num = arith(self.float32)
        self._dt = self.num.F(self.dt)
        self._um = self.num.F(self.u_max)
        self._at = _scalar_reference(reference)
        #: the reference's own single-precision evaluation, where it has one
        self._at32 = reference.at_float32 if self.float32 and getattr(
            reference, "_float32_pieces", False) else None
        self.state = self._initial_state()

    def reset(self):
        """Back to the initial estimates / empty integrators."""
        self.state = self._initial_state()

    def _initial_state(self) -> tuple:
        raise NotImplementedError

    def law(self, meas: Measurement, t: float, state):
        """``(ControlOutput, state_dot)`` for the given internal state."""
        raise NotImplementedError

    def update(self, meas: Measurement, t: float) -> ControlOutput:
        """One sample: output from the current state, then forward-Euler
        ``state_i += dt * state_dot_i``."""
        out, sdot = self.law(meas, t, self.state)
        dt = self._dt
        self.state = tuple([s + dt * d for s, d in zip(self.state, sdot)])
        return out

    def _ref(self, t):
        """The reference at ``t`` as 3-tuples of the controller's type (in single
        precision: the reference's own float32 evaluation at ``t`` rounded,
        where it has one; else its double values rounded)."""
        if not self.float32:
            return self._at(float(t))
        if self._at32 is not None:
            return self._at32(t)
        F = self.num.F
        return tuple(tuple(F(v) for v in part) for part in self._at(float(t)))

    def _meas(self, meas: Measurement):
        """``(x, y, theta), (x', y', theta')`` of the controller's type."""
        F = self.num.F
        return _floats3(meas.pose, F), _floats3(meas.pose_rate, F)


def _floats3(v, F):
    """3 numbers (any sequence; an array through ``tolist``, 7x faster than
    iterating it) as a tuple of the type ``F``."""
    tl = getattr(v, "tolist", None)
    if tl is not None:
        v = tl()
    return (F(v[0]), F(v[1]), F(v[2]))
