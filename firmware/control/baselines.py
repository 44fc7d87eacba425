"""The paper's two comparison controllers, both kinematic: they compute wheel
speed commands and drive the wheels through the same per-wheel PI velocity
loop (:func:`~firmware.control.common.wheel_pi_law`).

* :class:`PolarKinematicController`, ref. [14] (Huang & Tsai): polar-space
  kinematic tracking ``Z'_cmd = Zd' - K (Z - Zd)``, wheel speeds
  ``V_cmd = T(r, theta - phi) Z'_cmd = P(theta) Phi(r, phi) Z'_cmd`` (eq. 2).
* :class:`CartesianPIController`, ref. [7] (Watanabe et al.): Cartesian PI on
  the pose error, ``q'_cmd = qd' + Kp (qd - q) + Ki int (qd - q) dt``,
  ``V_cmd = P(theta) q'_cmd`` (eq. 1).  The outer integrator is frozen while
  any wheel is on its voltage rail (anti-windup).

Neither knows ``m``, ``J``, ``alpha`` or ``beta``; the PI loop closes on the
measured wheel rim speeds.  Integrators use forward Euler at ``dt``.
Scalar code (``firmware/control/common.py``, "Arithmetic"); ``P`` and ``Phi``
are applied through :mod:`firmware.kinematics`.
"""

from __future__ import annotations

from firmware import kinematics as kin

from .common import (NAN3, POLAR_OPS, REF_OPS, Controller, ControlOutput, Diagnostics,
                     Measurement, ModelParams, PolarMeasure, WheelPIGains, _floats3, ops_sum,
                     wheel_pi_law)
from .params import NUMBER, VEC3, gains_dataclass, param
from .registry import ControllerSpec

__all__ = ["PolarKinematicGains", "PolarKinematicController",
           "CartesianPIGains", "CartesianPIController", "CONTROLLER_SPECS"]


@gains_dataclass
class PolarKinematicGains:
    """Gains of the non-adaptive polar kinematic controller [14]."""
    k: tuple = param((1.0, 1.0, 1.0), VEC3, gt=0, unit="1/s",
                     doc="K = diag(k_r, k_phi, k_theta) (default 1, the same outer "
                         "bandwidth as the adaptive controller's K1).")
    r_eps: float = param(1e-3, NUMBER, gt=0, unit="m",
                         doc="Smallest radius used (as the adaptive controller).")


@gains_dataclass
class CartesianPIGains:
    """Gains of the Cartesian PI controller [7]."""
    kp: tuple = param((1.0, 1.0, 1.0), VEC3, gt=0, unit="1/s",
                      doc="Proportional gains on the (x, y, theta) error.")
    ki: tuple = param((0.2, 0.2, 0.2), VEC3, ge=0, unit="1/s^2", doc="Integral gains.")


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
        F = self.num.F
        self._k = tuple(F(v) for v in gains.k)
        self._L = F(model.L)

    def _initial_state(self):
        z = self.num.zero
        return (z, z, z)

    def reset(self):
        super().reset()
        self.polar.reset()

    def law(self, meas: Measurement, t: float, state):
        num = self.num
        F = num.F
        Zd, dZd, _, rpose, _ = self._ref(t)
        pose, rate = self._meas(meas)
        Z, _, clamped = self.polar.measure(*pose, *rate, Zd[1])
        k1, k2, k3 = self._k
        r, phi, th = Z
        Ze = (r - Zd[0], phi - Zd[1], th - Zd[2])
        # Z'_cmd = Zd' - K Ze;  V_cmd = T(r, theta - phi) Z'_cmd = P(theta) Phi(r, phi) Z'_cmd
        z1, z2, z3 = dZd[0] - k1 * Ze[0], dZd[1] - k2 * Ze[1], dZd[2] - k3 * Ze[2]
        qx, qy = kin.Phi_apply(num.cos(phi), num.sin(phi), r, z1, z2)
        n = kin.wheel_normals_sc(num.sin(th), num.cos(th))
        v_cmd = kin.rim_speeds_n(n, self._L, qx, qy, z3)
        U, Ud, idot = wheel_pi_law(v_cmd, _floats3(meas.wheel_speed, F), _floats3(state, F),
                                   self.wheel_pi, self.u_max, self.dtype)
        nan = float("nan")
        diag = Diagnostics(nan, nan, nan, Z, Zd, Ze, NAN3, rpose, v_cmd, clamped)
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
        F = self.num.F
        self._kp = tuple(F(v) for v in gains.kp)
        self._ki = tuple(F(v) for v in gains.ki)
        self._L = F(model.L)

    def _initial_state(self):
        z = self.num.zero
        return (z,) * 6

    def reset(self):
        super().reset()
        self.polar.reset()

    def law(self, meas: Measurement, t: float, state):
        num = self.num
        F = num.F
        Zd, _, _, rpose, rrate = self._ref(t)
        pose, rate = self._meas(meas)
        st = tuple(F(v) for v in state)
        kp, ki = self._kp, self._ki
        e = (rpose[0] - pose[0], rpose[1] - pose[1], rpose[2] - pose[2])
        # q'_cmd = qd' + Kp e + Ki int e;  V_cmd = P(theta) q'_cmd
        qc = tuple(rrate[i] + kp[i] * e[i] + ki[i] * st[i] for i in range(3))
        th = pose[2]
        n = kin.wheel_normals_sc(num.sin(th), num.cos(th))
        v_cmd = kin.rim_speeds_n(n, self._L, *qc)
        U, Ud, idot = wheel_pi_law(v_cmd, _floats3(meas.wheel_speed, F), st[3:],
                                   self.wheel_pi, self.u_max, self.dtype)
        um = self._um
        eint = e
        if abs(Ud[0]) > um or abs(Ud[1]) > um or abs(Ud[2]) > um:
            eint = (num.zero,) * 3                     # outer anti-windup: any wheel on the rail
        Z, _, clamped = self.polar.measure(*pose, *rate, Zd[1])
        nan = float("nan")
        Ze = (Z[0] - Zd[0], Z[1] - Zd[1], Z[2] - Zd[2])
        diag = Diagnostics(nan, nan, nan, Z, Zd, Ze, NAN3, rpose, v_cmd, clamped)
        return ControlOutput(U, Ud, diag), eint + idot


CONTROLLER_SPECS = (
    ControllerSpec(
        name="polar", cls=PolarKinematicController, gains=PolarKinematicGains,
        shared=("model", "wheel_pi"),
        # polar kinematic [14] + wheel PI: Ze, zc, Phi@zc, P@(...), PI, clip, anti-windup
        ops=ops_sum(REF_OPS, POLAR_OPS, dict(add=24, mul=32, cmp=12, sin=2, cos=2, calls=8)),
        summary="non-adaptive polar kinematic controller [14] + wheel PI",
        latency_cycles=4308),
    ControllerSpec(
        name="cartesian", cls=CartesianPIController, gains=CartesianPIGains,
        shared=("model", "wheel_pi"), options=("r_eps",),
        # Cartesian PI [7] + wheel PI: e, qc, P@qc, PI, clip, integrators (6 states)
        ops=ops_sum(REF_OPS, dict(add=31, mul=39, cmp=12, sin=1, cos=1, calls=6)),
        summary="Cartesian PI controller [7] + wheel PI", latency_cycles=4122),
)
