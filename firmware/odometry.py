"""Dead reckoning and wheel-speed estimation from the QEP counts.

Kinematics (paper eq. 1): the rim speeds are ``V = P(theta) q'`` with
``q = (x, y, theta)``, so ``q' = P^-1(theta) V`` and ``V_i = R psi_i'`` per
wheel. The encoder counts ``n_i`` give the wheel angle through
``psi_i = 2 pi n_i / (counts_per_rev * gear_ratio)`` (``counts_per_rev``
quadrature counts per motor revolution, ``gear_ratio`` motor revolutions per
wheel revolution), so one count is ``ds = 2 pi R / (counts_per_rev *
gear_ratio)`` of rim travel (8 um with the shipped 2000 x 20).

Integration over one sample
---------------------------
With ``dS_i = ds * dn_i`` the rim travel of the period:

* heading: ``dtheta = (dS_1 + dS_2 + dS_3) / (3 L)`` — the third row of
  ``P^-1`` does not depend on theta, so this is exact;
* position: ``[dx, dy] = P^-1(theta_mid)[0:2] . dS``
  (:func:`firmware.kinematics.pose_rate_from_wheels_n`) with the **midpoint
  heading** ``theta_mid = theta + dtheta/2`` (``integration="midpoint"``,
  the default). The first two rows of ``P^-1(theta)`` are a rotation by theta
  of a constant matrix, so if the body-frame velocity is constant over the
  period the exact displacement is the midpoint one times
  ``sinc(dtheta/2) = sin(dtheta/2)/(dtheta/2)`` (``integration="arc"``).
  At 1 kHz ``dtheta`` is below 1e-3 rad and the two differ by < 1e-7
  relative; the midpoint rule is second-order and costs no extra division.
  ``"euler"`` (heading at the start of the period) is first-order, for
  comparison.

Counts are 32-bit and wrap; deltas are taken modulo 2**32 (signed), so a
wrap of the hardware counter is harmless as long as a wheel moves less than
2**31 counts per sample.

Precision: double by default (the readable model, fast in Python). With
``float32=True`` the odometry, the velocity estimate and
:func:`pose_rate_float32` compute in single precision as the firmware's C
build does (``firmware/c/odometry.c``): the count deltas as 32-bit integers
converted to float, every operation after them a ``float32`` one, the sines
and cosines :mod:`firmware.float32`'s; the pose, rates and speeds they return
are Python floats that hold single-precision values.

Velocity estimation (an open choice of the paper)
------------------------------------------------
:class:`VelocityEstimator`:

* ``"delta"`` (default, M method): ``V_i = ds * dn_i / dt`` from the count
  delta over the control period ``dt`` — the average over the last period,
  i.e. the velocity at the middle of the period (half a period of delay).
  Resolution ``ds / dt`` = 8 mm/s at 1 kHz.
* ``"capture"`` (T method): from the QEP capture unit, the time between two
  unit position events (``2**upps`` counts): ``V = 2**upps * ds * f_cap /
  period`` with ``f_cap = clock / 2**ccps``; if the capture timer has run
  longer than the last period since the last event, that elapsed time is an
  upper bound (the wheel is slowing), and beyond the capture timer range the
  speed is 0. Sign from the count delta (or the last one). Best at low speed.
* ``"mt"``: capture below ``mt_switch`` counts per period, delta above.

Each has an optional first-order low-pass ``tau`` (s): ``y += a (x - y)``,
``a = dt / (tau + dt)`` (``tau = 0``: off, the default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware import float32 as f32
from firmware import kinematics as kin
from firmware.cost import CostMeter
from firmware.kinematics import pose_rate_from_wheels

__all__ = ["OdometryParams", "Odometry", "VelocityEstimator", "INTEGRATIONS",
           "VELOCITY_METHODS", "pose_rate_from_wheels", "pose_rate_float32"]

INTEGRATIONS = ("midpoint", "arc", "euler")
VELOCITY_METHODS = ("delta", "capture", "mt")


def _pos(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
            or not v > 0:
        raise ValueError(f"{name} {v!r}, expected a finite number > 0")
    return float(v)


@dataclass(frozen=True)
class OdometryParams:
    """Geometry and encoder scale.

    Attributes
    ----------
    L : float
        Wheel-to-centre distance, m.
    R : float
        Wheel radius, m.
    counts_per_rev : int
        Quadrature counts per motor revolution (x4).
    gear_ratio : float
        Motor revolutions per wheel revolution.
    """
    L: float = 0.23
    R: float = 0.0508
    counts_per_rev: int = 2000
    gear_ratio: float = 20.0

    def __post_init__(self):
        _pos("OdometryParams.L", self.L)
        _pos("OdometryParams.R", self.R)
        _pos("OdometryParams.gear_ratio", self.gear_ratio)
        if isinstance(self.counts_per_rev, bool) or not isinstance(self.counts_per_rev, int) \
                or self.counts_per_rev < 1:
            raise ValueError(f"OdometryParams.counts_per_rev {self.counts_per_rev!r}, "
                             f"expected an integer >= 1")

    @property
    def counts_per_wheel_rev(self) -> float:
        return self.counts_per_rev * self.gear_ratio

    @property
    def rad_per_count(self) -> float:
        """Wheel angle of one count, rad."""
        return 2.0 * math.pi / self.counts_per_wheel_rev

    @property
    def m_per_count(self) -> float:
        """Rim travel of one count, m."""
        return self.R * self.rad_per_count


_S3 = kin.S3
_K23 = kin.TWO_THIRDS
F32 = f32.F


def _normals32(theta):
    """:func:`firmware.kinematics.wheel_normals` of a ``float32`` heading in
    single precision (:mod:`firmware.float32`'s sine and cosine; the kinematics'
    constants take the type of the float32 operands), as the C's
    ``omnifw_wheel_normals``."""
    return kin.wheel_normals_sc(f32.sin(theta), f32.cos(theta))


def pose_rate_float32(theta: float, V, L: float) -> tuple:
    """:func:`pose_rate_from_wheels` in single precision (``omnifw_pose_rate``):
    ``q' = P^-1(theta) V`` of ``float32`` values, returned as Python floats."""
    q = kin.pose_rate_from_wheels_n(_normals32(F32(theta)), F32(L), F32(V[0]), F32(V[1]),
                                    F32(V[2]))
    return (float(q[0]), float(q[1]), float(q[2]))


def _wrap_delta(new, old):
    d = (int(new) - int(old)) & 0xFFFF_FFFF
    return d - (1 << 32) if d & (1 << 31) else d


class Odometry:
    """Pose from wheel-count deltas.

    Parameters
    ----------
    params : OdometryParams
    pose0 : 3 floats
        Initial pose (x, y, theta).
    counts0 : 3 ints, optional
        Counter values at ``pose0`` (default: taken from the first update,
        which then does not move the pose).
    integration : {"midpoint", "arc", "euler"}
    meter : CostMeter, optional
        Charged per update (see :data:`UPDATE_OPS`).
    float32 : bool
        Single precision (module docs).
    """

    #: per-update operation count charged to the meter: 3 count deltas (ALU),
    #: 3 int->float, 3+1 scalings, 2 adds + 1 mul for dtheta, sinf+cosf, the
    #: P^-1 rows (8 mul, 4 add for the sum formulas; 6 mul, 4 add for the
    #: products; 2 mul by 2/3), 3 accumulations; one call.
    UPDATE_OPS = dict(alu=12, i2f=3, mul=21, add=13, sin=1, cos=1)

    def __init__(self, params: OdometryParams = OdometryParams(), pose0=(0.0, 0.0, 0.0),
                 *, counts0=None, integration: str = "midpoint",
                 meter: CostMeter | None = None, float32: bool = False):
        if not isinstance(params, OdometryParams):
            raise ValueError(f"params {params!r}, expected an OdometryParams")
        if integration not in INTEGRATIONS:
            raise ValueError(f"integration {integration!r}, expected one of "
                             f"{list(INTEGRATIONS)}")
        self.params = params
        self.integration = integration
        self.meter = meter
        self.float32 = bool(float32)
        if self.float32:
            f32.check_promotion()
        # constants of the per-update path (the params are frozen)
        self._m_per_count = params.m_per_count
        self._L = params.L
        self._priced_for = None
        self._priced = 0
        self.reset(pose0, counts0)

    def reset(self, pose=(0.0, 0.0, 0.0), counts=None) -> None:
        p = tuple(float(v) for v in pose)
        if len(p) != 3 or not all(math.isfinite(v) for v in p):
            raise ValueError(f"pose {pose!r}, expected 3 finite numbers")
        if self.float32:
            p = tuple(float(F32(v)) for v in p)
        self.x, self.y, self.theta = p
        self.counts = None if counts is None else tuple(int(c) for c in counts)
        self.last_delta = (0, 0, 0)
        self.updates = 0

    @property
    def pose(self) -> tuple:
        return (self.x, self.y, self.theta)

    def _update_cost(self, meter) -> int:
        """The cycles of :data:`UPDATE_OPS` on ``meter``'s cost table (priced once per
        meter: the same total as charging the counts one by one)."""
        if meter is not self._priced_for:
            o = self.UPDATE_OPS
            self._priced = CostMeter(meter.model).call(1).iops(alu=o["alu"]).fops(
                i2f=o["i2f"], mul=o["mul"], add=o["add"]).trig(sin=o["sin"],
                                                               cos=o["cos"]).take()
            self._priced_for = meter
        return self._priced

    def update(self, counts) -> tuple:
        """Advance by the wheel motion since the last counts; returns the pose."""
        n1, n2, n3 = counts if counts.__class__ is tuple and len(counts) == 3 else \
            self._counts3(counts)
        if n1.__class__ is not int or n2.__class__ is not int or n3.__class__ is not int:
            n1, n2, n3 = int(n1), int(n2), int(n3)
        meter = self.meter
        if meter is not None:
            meter.cycles(self._update_cost(meter))
        old = self.counts
        self.counts = (n1, n2, n3)
        if old is None:
            return (self.x, self.y, self.theta)
        if self.float32:
            return self._advance_float32(old, n1, n2, n3)
        return self._advance(old, n1, n2, n3)

    def _advance_float32(self, old, n1, n2, n3) -> tuple:
        """:meth:`_advance` in single precision (``firmware/c/odometry.c``; the
        subclass in :mod:`firmware.c` computes it in C)."""
        d1, d2, d3 = _wrap_delta(n1, old[0]), _wrap_delta(n2, old[1]), _wrap_delta(n3, old[2])
        self.last_delta = (d1, d2, d3)
        self.updates += 1
        k, L = F32(self._m_per_count), F32(self._L)
        s1, s2, s3 = k * F32(d1), k * F32(d2), k * F32(d3)
        dth = (s1 + s2 + s3) / (F32(3.0) * L)
        x, y, theta = F32(self.x), F32(self.y), F32(self.theta)
        th = theta if self.integration == "euler" else theta + F32(0.5) * dth
        dx, dy, _ = kin.pose_rate_from_wheels_n(_normals32(th), L, s1, s2, s3)
        if self.integration != "midpoint":
            scale = F32(1.0)
            if self.integration == "arc" and dth != 0:
                h = F32(0.5) * dth
                scale = f32.sin(h) / h
            dx, dy = scale * dx, scale * dy
        self.x, self.y, self.theta = float(x + dx), float(y + dy), float(theta + dth)
        return (self.x, self.y, self.theta)

    def _advance(self, old, n1, n2, n3) -> tuple:
        """The pose moved by the counts ``n`` since the counts ``old`` (the
        arithmetic of :meth:`update`; ``firmware.c.COdometry`` does it in C)."""
        # deltas modulo 2**32, signed (_wrap_delta)
        d1 = (n1 - old[0]) & 0xFFFF_FFFF
        d2 = (n2 - old[1]) & 0xFFFF_FFFF
        d3 = (n3 - old[2]) & 0xFFFF_FFFF
        if d1 & 0x8000_0000:
            d1 -= 1 << 32
        if d2 & 0x8000_0000:
            d2 -= 1 << 32
        if d3 & 0x8000_0000:
            d3 -= 1 << 32
        self.last_delta = (d1, d2, d3)
        self.updates += 1
        k = self._m_per_count
        L = self._L
        s1, s2, s3 = k * d1, k * d2, k * d3
        dth = (s1 + s2 + s3) / (3.0 * L)
        integration = self.integration
        if integration == "midpoint":
            # the midpoint rule, as below with scale 1.0 (1.0 * d is d, to the bit)
            th = self.theta + 0.5 * dth
            c0, s0 = math.cos(th), math.sin(th)
            # kin.wheel_normals_sc and the first two rows of pose_rate_from_wheels_n
            c1 = -0.5 * c0 - _S3 * s0
            sn1 = -0.5 * s0 + _S3 * c0
            c2 = -0.5 * c0 + _S3 * s0
            sn2 = -0.5 * s0 - _S3 * c0
            self.x += _K23 * (-s0 * s1 - sn1 * s2 - sn2 * s3)
            self.y += _K23 * (c0 * s1 + c1 * s2 + c2 * s3)
            self.theta += dth
            return (self.x, self.y, self.theta)
        if integration == "euler":
            th = self.theta
            scale = 1.0
        else:
            th = self.theta + 0.5 * dth
            scale = 1.0
            if integration == "arc" and dth != 0.0:
                h = 0.5 * dth
                scale = math.sin(h) / h
        dx, dy, _ = kin.pose_rate_from_wheels_n(kin.wheel_normals(th), L, s1, s2, s3)
        self.x += scale * dx
        self.y += scale * dy
        self.theta += dth
        return (self.x, self.y, self.theta)

    def update_rejecting(self, counts, mask: int) -> tuple:
        """:meth:`update` with the counts of the channels in ``mask`` (bit i =
        channel i) rejected: their motion is taken as the last update's delta
        (the wheel kept its speed), and their next delta is measured from
        ``counts``. The firmware's answer to a QEP phase error (the decoder
        left the count unchanged at the illegal transition)."""
        counts = self._counts3(counts)
        old = self.counts
        if old is None or not mask:
            return self.update(counts)
        d = self.last_delta
        pose = self.update(tuple(old[i] + d[i] if mask >> i & 1 else counts[i]
                                 for i in range(3)))
        self.counts = counts
        return pose

    @staticmethod
    def _counts3(counts) -> tuple:
        counts = tuple(int(c) for c in counts)
        if len(counts) != 3:
            raise ValueError(f"counts {counts!r}, expected 3 counter values")
        return counts


class VelocityEstimator:
    """Wheel rim speeds (m/s) from the QEP data of each control period.

    Parameters
    ----------
    params : OdometryParams
    dt : float
        Control period, s.
    method : {"delta", "capture", "mt"}
    tau : float
        Low-pass time constant, s (0: off).
    clock_hz : int
        FPGA clock (capture method).
    upps, ccps : int
        The QEP capture configuration (capture method).
    qep_step : int
        Clocks a QEP channel step (1; the time-multiplexed block's P): the
        capture prescaler's input clock is ``clock_hz / qep_step``.
    mt_switch : int
        ``"mt"``: counts per period below which the capture estimate is used.
    meter : CostMeter, optional
    float32 : bool
        The ``"delta"`` method in single precision (module docs).
    """

    def __init__(self, params: OdometryParams, dt: float, *, method: str = "delta",
                 tau: float = 0.0, clock_hz: int = 50_000_000, upps: int = 2, ccps: int = 4,
                 qep_step: int = 1, mt_switch: int = 8, meter: CostMeter | None = None,
                 float32: bool = False):
        if method not in VELOCITY_METHODS:
            raise ValueError(f"velocity method {method!r}, expected one of "
                             f"{list(VELOCITY_METHODS)}")
        self.dt = _pos("dt", dt)
        if isinstance(tau, bool) or not isinstance(tau, (int, float)) or \
                not math.isfinite(tau) or tau < 0:
            raise ValueError(f"tau {tau!r}, expected a time constant >= 0 s")
        self.params = params
        self.method = method
        self.tau = float(tau)
        self.a = self.dt / (self.tau + self.dt)
        self.clock_hz = clock_hz
        self.upps, self.ccps, self.qep_step = upps, ccps, qep_step
        self.mt_switch = mt_switch
        self.meter = meter
        self.float32 = bool(float32)
        self.V = [0.0, 0.0, 0.0]
        self._sign = [1.0, 1.0, 1.0]
        # constants of the per-update path
        self._k = params.m_per_count / self.dt
        self._priced_for = None
        self._priced = 0

    def reset(self) -> None:
        self.V = [0.0, 0.0, 0.0]
        self._sign = [1.0, 1.0, 1.0]

    def _capture(self, i, delta, period, timer):
        if delta:
            self._sign[i] = 1.0 if delta > 0 else -1.0
        cap_max = 0xFFFF
        t = max(period, timer) if timer > period else period
        if t <= 0 or t >= cap_max:
            return 0.0
        f_cap = self.clock_hz / (self.qep_step << self.ccps)
        return self._sign[i] * (1 << self.upps) * self.params.m_per_count * f_cap / t

    def _update_cost(self, meter) -> int:
        """The cycles one :meth:`update` charges on ``meter`` (priced once per meter)."""
        if meter is not self._priced_for:
            m = CostMeter(meter.model).call(1).fops(i2f=3, mul=3).iops(alu=6)
            if self.method != "delta":
                m.fops(div=3, mul=3, cmp=3).branch(taken=3)
            if self.tau:
                m.fops(add=6, mul=3)
            self._priced = m.take()
            self._priced_for = meter
        return self._priced

    def update(self, delta, cap_period=None, cap_timer=None) -> tuple:
        """New estimate from the count deltas of the period (and the capture
        snapshot for ``"capture"``/``"mt"``); returns ``(V1, V2, V3)``."""
        k = self._k
        if self.float32 and self.method == "delta":
            return self._delta_float32(delta)
        if self.method == "delta":
            dn1, dn2, dn3 = delta
            out = [k * int(dn1), k * int(dn2), k * int(dn3)]
        else:
            out = []
            for i in range(3):
                dn = int(delta[i])
                if self.method == "mt" and abs(dn) >= self.mt_switch:
                    v = k * dn
                else:
                    if cap_period is None or cap_timer is None:
                        raise ValueError(f"velocity method {self.method!r} needs cap_period "
                                         f"and cap_timer")
                    v = self._capture(i, dn, int(cap_period[i]), int(cap_timer[i]))
                out.append(v)
        meter = self.meter
        if meter is not None:
            meter.cycles(self._update_cost(meter))
        if self.tau:
            a = self.a
            self.V = [y + a * (x - y) for x, y in zip(out, self.V)]
        else:
            self.V = out
        return tuple(self.V)

    def _delta_float32(self, delta) -> tuple:
        """The ``"delta"`` method in single precision (``omnifw_velocity_delta``)."""
        k, a = F32(self._k), F32(self.a)
        out = [k * F32(int(d)) for d in delta]
        meter = self.meter
        if meter is not None:
            meter.cycles(self._update_cost(meter))
        if self.tau:
            out = [F32(y) + a * (x - F32(y)) for x, y in zip(out, self.V)]
        self.V = [float(v) for v in out]
        return tuple(self.V)
