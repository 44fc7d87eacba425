"""The three-wheeled omnidirectional robot as a pure function ``f(t, x, u, params)``.

Model (paper section 2, with the corrections of ``paper/ERRATA.md``)::

    M q'' = alpha P(theta)^T U - B q' - fbar,      M = diag(m, m, J)
    B     = beta P^T P = diag(1.5 beta, 1.5 beta, 3 L^2 beta)
    fbar  = P^T F_W + [sum_i F_Ti n_i ; 0]

``q = (x, y, theta)`` is the world-frame pose.  Wheel ``i`` (``i = 1, 2, 3``)
sits at angle ``theta_i = theta + 2 pi (i-1)/3`` from the body centre at
distance ``L``; ``n_i = (cos theta_i, sin theta_i)`` is its outward radial unit
vector and ``d_i = (-sin theta_i, cos theta_i)`` its rolling direction, so that
row ``i`` of ``P(theta)`` is ``[d_i, L]`` and the rim speed is ``V = P q'``.
Rolling friction ``F_Wi = F_W sgn(V_i)`` enters eq. 3 (``F_i = alpha U_i -
beta V_i - F_Wi``); transverse friction ``F_Ti = F_T sgn(n_i . v)`` opposes the
transverse sliding velocity of the wheel and gives no torque.  ``sgn`` is either
Coulomb (``np.sign``) or smooth ``tanh(v / v_eps)``.

Payload events change ``m`` (and optionally ``J``) at given times; the
velocity is continuous across an event (the payload leaves or lands with the
robot's velocity).

A stalled wheel (``stall``, a :class:`WheelStall`; needs ``slip``): from its
time on the wheel's rotor is locked (a jammed gear or a seized bearing).  Its
rim speed is 0 from that instant (:func:`enter`: the state jumps there, as the
jam stops the rotor at once) and stays 0, whatever its motor does; the ground
still drags on the locked wheel through the traction law below, so the robot
slides over it.

Wheel slip (``slip=True``): every wheel gets its own rim-speed state ``w_i``
with an effective rim mass ``m_w`` (motor + gear + wheel inertia reflected to
the rim).  The motor drives the wheel, ``m_w w_i' = alpha U_i - beta w_i -
F_Wi(w_i) - F_ci``, and the ground transmits the traction force
``F_ci = F_max tanh(k_s (w_i - V_i) / F_max)`` to the body, with the traction
limit ``F_max = mu m g / 3``.  For ``k_s -> inf`` and ``m_w -> 0`` this tends
to the rigid no-slip model.  Without slip, ``w_i = V_i`` at all times.

State layout (``N_STATES = 12``)::

    index  0  1  2      3   4   5       6     7     8     9   10  11
    name   x  y  theta  vx  vy  omega   psi1  psi2  psi3  w1  w2  w3
    unit   m  m  rad    m/s m/s rad/s   rad   rad   rad   m/s m/s m/s

``psi_i`` is the angle of wheel ``i`` (what its encoder sees, divided by the
gear ratio), ``w_i`` its rim speed ``R psi_i'``.

This module imports neither ``hdl`` nor ``firmware``, except the pure-math leaf
:mod:`firmware.kinematics` (eq. 1 in the plant's own formulation, DESIGN.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware import kinematics as kin

__all__ = [
    "N_STATES", "STATE_LABELS", "PayloadEvent", "WheelStall", "PlantParams",
    "P_matrix", "dP_dtheta", "inertia_at", "enter", "f", "rk4_step", "step", "native",
    "simulate", "initial_state", "wheel_angles", "wheel_speed", "ground_wheel_speed",
]

N_STATES = 12
STATE_LABELS = ("x", "y", "theta", "vx", "vy", "omega",
                "psi1", "psi2", "psi3", "w1", "w2", "w3")


@dataclass(frozen=True)
class PayloadEvent:
    """From time ``t`` (s) on, the robot has mass ``m`` (kg) and, if given,
    inertia ``J`` (kg m²); ``J=None`` keeps the nominal ``PlantParams.J``."""
    t: float
    m: float
    J: float | None = None

    def __post_init__(self):
        if not (self.m > 0.0):
            raise ValueError(f"payload mass {self.m!r}, expected > 0 kg")
        if self.J is not None and not (self.J > 0.0):
            raise ValueError(f"payload inertia {self.J!r}, expected > 0 kg m^2")


@dataclass(frozen=True)
class WheelStall:
    """From time ``t`` (s) on, wheel ``wheel`` (1, 2 or 3) is locked: its rim
    speed is 0 (module docstring)."""
    t: float
    wheel: int

    def __post_init__(self):
        if not (isinstance(self.t, (int, float)) and math.isfinite(self.t) and self.t >= 0.0):
            raise ValueError(f"stall time {self.t!r}, expected a finite number >= 0 s")
        if isinstance(self.wheel, bool) or self.wheel not in (1, 2, 3):
            raise ValueError(f"stall wheel {self.wheel!r}, expected 1, 2 or 3")


@dataclass(frozen=True)
class PlantParams:
    """Robot parameters; defaults are the paper's section 5.1 values.

    Attributes
    ----------
    L : float
        Wheel-to-centre distance, m (0.23).
    R : float
        Wheel radius, m (0.0508).
    m : float
        Nominal mass, kg (35).
    J : float
        Nominal yaw inertia, kg m² (0.93).
    alpha : float
        Motor force per volt at the rim, N/V (0.757).
    beta : float
        Viscous (back-emf + bearing) coefficient at the rim, N s/m (25.74).
    friction_w : float
        Rolling friction magnitude per wheel, N (5).
    friction_t : float
        Transverse friction magnitude per wheel, N (5).
    friction_model : {"tanh", "coulomb"}
        Sign function of the friction laws.
    friction_v_eps : float
        Velocity scale of the tanh law, m/s.
    payload : tuple of PayloadEvent
        Mass changes, sorted by time.  Before the first event the nominal
        ``m``, ``J`` hold.
    g : float
        Gravity, m/s².
    slip : bool
        Enable the per-wheel traction-limited slip model.
    mu_traction : float
        Traction coefficient (``F_max = mu m g / 3`` per wheel).
    wheel_mass : float
        Effective rim mass of one wheel + gear + rotor, kg.
    slip_stiffness : float
        Traction slope ``k_s`` at zero slip, N s/m.
    max_substep : float
        Largest RK4 sub-step used by :func:`step` when ``slip`` is on, s.
    stall : tuple of WheelStall
        Wheels that lock at given times (needs ``slip``: a locked wheel slides
        on the ground).
    """
    L: float = 0.23
    R: float = 0.0508
    m: float = 35.0
    J: float = 0.93
    alpha: float = 0.757
    beta: float = 25.74
    friction_w: float = 5.0
    friction_t: float = 5.0
    friction_model: str = "tanh"
    friction_v_eps: float = 0.01
    payload: tuple[PayloadEvent, ...] = field(default_factory=tuple)
    g: float = 9.81
    slip: bool = False
    mu_traction: float = 0.6
    wheel_mass: float = 0.5
    slip_stiffness: float = 500.0
    max_substep: float = 2.5e-4
    stall: tuple[WheelStall, ...] = field(default_factory=tuple)

    def __post_init__(self):
        for name in ("L", "R", "m", "J", "alpha", "friction_v_eps", "g",
                     "wheel_mass", "slip_stiffness", "max_substep", "mu_traction"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0.0):
                raise ValueError(f"PlantParams.{name} = {v!r}, expected a number > 0")
        for name in ("beta", "friction_w", "friction_t"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v >= 0.0):
                raise ValueError(f"PlantParams.{name} = {v!r}, expected a number >= 0")
        if self.friction_model not in ("tanh", "coulomb"):
            raise ValueError(f"PlantParams.friction_model = {self.friction_model!r}, "
                             "expected 'tanh' or 'coulomb'")
        times = [e.t for e in self.payload]
        if times != sorted(times):
            raise ValueError(f"PlantParams.payload times {times!r}, expected sorted ascending")
        if self.stall and not self.slip:
            raise ValueError("PlantParams.stall needs slip = True: a locked wheel slides on "
                             "the ground through the traction law")

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Times (s) at which the dynamics change discontinuously, ascending."""
        if not self.stall:
            return tuple(e.t for e in self.payload)
        return tuple(sorted({e.t for e in self.payload} | {s.t for s in self.stall}))


def enter(x: np.ndarray, t: float, params: PlantParams) -> np.ndarray:
    """The state at the start of an interval that begins at ``t`` (s): the
    rim speed of every wheel stalled by ``t`` is 0 (a copy when that changes
    ``x``).  :func:`step`, :func:`simulate` and the continuous ideal mode call
    it at every cut."""
    for s in params.stall:
        if t >= s.t and x[8 + s.wheel] != 0.0:
            x = np.array(x, dtype=float)
            x[8 + s.wheel] = 0.0
    return x


def inertia_at(t: float, params: PlantParams) -> tuple[float, float]:
    """Mass (kg) and inertia (kg m²) in force at time ``t`` (s)."""
    m, J = params.m, params.J
    for e in params.payload:
        if t >= e.t:
            m = e.m
            J = params.J if e.J is None else e.J
        else:
            break
    return m, J


def P_matrix(theta: float, L: float) -> np.ndarray:
    """``P(theta)`` of eq. 1 (rim speeds from pose rate)."""
    a, b = math.pi / 3 - theta, math.pi / 3 + theta
    return np.array([[-math.sin(theta), math.cos(theta), L],
                     [-math.sin(a), -math.cos(a), L],
                     [math.sin(b), -math.cos(b), L]])


def dP_dtheta(theta: float) -> np.ndarray:
    """Derivative of ``P(theta)`` with respect to ``theta``."""
    a, b = math.pi / 3 - theta, math.pi / 3 + theta
    return np.array([[-math.cos(theta), -math.sin(theta), 0.0],
                     [math.cos(a), -math.sin(a), 0.0],
                     [math.cos(b), math.sin(b), 0.0]])


def _normals(theta: float) -> np.ndarray:
    """Outward radial unit vectors ``n_i`` of the three wheels, shape (3, 2)."""
    ang = theta + np.array([0.0, 2 * math.pi / 3, 4 * math.pi / 3])
    return np.stack([np.cos(ang), np.sin(ang)], axis=1)


def _sgn(v, params: PlantParams):
    if params.friction_model == "coulomb":
        return np.sign(v)
    return np.tanh(np.asarray(v) / params.friction_v_eps)


def friction_generalized(x: np.ndarray, params: PlantParams) -> np.ndarray:
    """``fbar`` (N, N, N m) of the no-slip model at state ``x`` (ERRATA form)."""
    th = x[2]
    qd = x[3:6]
    P = P_matrix(th, params.L)
    V = P @ qd
    n = _normals(th)
    vt = n @ qd[:2]
    Fw = params.friction_w * _sgn(V, params)
    Ft = params.friction_t * _sgn(vt, params)
    fb = P.T @ Fw
    fb[:2] += Ft @ n
    return fb


def f(t: float, x: np.ndarray, u: np.ndarray, params: PlantParams) -> np.ndarray:
    """State derivative of the robot.

    Parameters
    ----------
    t : float
        Time, s (selects the payload in force; ``f`` depends on ``t`` only
        through it).
    x : ndarray, shape (12,)
        State, see the module docstring.
    u : ndarray, shape (3,)
        Motor voltages, V.
    params : PlantParams

    Returns
    -------
    ndarray, shape (12,)
    """
    # scalar code (math, not numpy): this runs four times per RK4 step
    th, vx, vy, om = float(x[2]), float(x[3]), float(x[4]), float(x[5])
    u1, u2, u3 = float(u[0]), float(u[1]), float(u[2])
    m, J = inertia_at(t, params)
    L = params.L
    # wheel i at angle th + 2 pi (i-1)/3: n_i = (c_i, s_i), rolling direction (-s_i, c_i).
    # The products below are those of kinematics.rim_speeds_n, normal_speeds,
    # normals_combine and PT_apply, written out: a call costs ~0.6 us here and
    # f runs four times per RK4 step (tests/test_kinematics.py ties them bit for bit).
    c0, s0, c1, s1, c2, s2 = kin.wheel_normals(th)
    V1 = -s0 * vx + c0 * vy + L * om                         # V = P q'
    V2 = -s1 * vx + c1 * vy + L * om
    V3 = -s2 * vx + c2 * vy + L * om
    coul = params.friction_model == "coulomb"
    veps = params.friction_v_eps

    def sg(v):
        if coul:
            return (v > 0) - (v < 0)
        return math.tanh(v / veps)

    ft = params.friction_t
    T1 = ft * sg(c0 * vx + s0 * vy)                          # transverse: n_i . v
    T2 = ft * sg(c1 * vx + s1 * vy)
    T3 = ft * sg(c2 * vx + s2 * vy)
    tx = T1 * c0 + T2 * c1 + T3 * c2                         # sum_i F_Ti n_i
    ty = T1 * s0 + T2 * s1 + T3 * s2
    dx = np.empty(N_STATES)
    dx[0], dx[1], dx[2] = vx, vy, om
    fw = params.friction_w
    if not params.slip:
        a, b = params.alpha, params.beta
        F1 = a * u1 - b * V1 - fw * sg(V1)                   # eq. 3
        F2 = a * u2 - b * V2 - fw * sg(V2)
        F3 = a * u3 - b * V3 - fw * sg(V3)
        ax = (-s0 * F1 - s1 * F2 - s2 * F3 - tx) / m         # P^T F - sum F_T n
        ay = (c0 * F1 + c1 * F2 + c2 * F3 - ty) / m
        al = L * (F1 + F2 + F3) / J
        dx[3], dx[4], dx[5] = ax, ay, al
        R = params.R
        dx[6], dx[7], dx[8] = V1 / R, V2 / R, V3 / R
        # d/dt (P q'): (dP/dtheta q') omega + P q''
        dx[9] = (-c0 * vx - s0 * vy) * om - s0 * ax + c0 * ay + L * al
        dx[10] = (-c1 * vx - s1 * vy) * om - s1 * ax + c1 * ay + L * al
        dx[11] = (-c2 * vx - s2 * vy) * om - s2 * ax + c2 * ay + L * al
    else:
        w1, w2, w3 = float(x[9]), float(x[10]), float(x[11])
        Fmax = params.mu_traction * m * params.g / 3.0
        ks = params.slip_stiffness
        C1 = Fmax * math.tanh(ks * (w1 - V1) / Fmax)
        C2 = Fmax * math.tanh(ks * (w2 - V2) / Fmax)
        C3 = Fmax * math.tanh(ks * (w3 - V3) / Fmax)
        dx[3] = (-s0 * C1 - s1 * C2 - s2 * C3 - tx) / m
        dx[4] = (c0 * C1 + c1 * C2 + c2 * C3 - ty) / m
        dx[5] = L * (C1 + C2 + C3) / J
        R = params.R
        dx[6], dx[7], dx[8] = w1 / R, w2 / R, w3 / R
        a, b, mw = params.alpha, params.beta, params.wheel_mass
        dx[9] = (a * u1 - b * w1 - fw * sg(w1) - C1) / mw
        dx[10] = (a * u2 - b * w2 - fw * sg(w2) - C2) / mw
        dx[11] = (a * u3 - b * w3 - fw * sg(w3) - C3) / mw
        for st in params.stall:
            if t >= st.t:
                dx[8 + st.wheel] = 0.0                       # locked: w_i stays 0
    return dx


def rk4_step(x: np.ndarray, u: np.ndarray, t: float, dt: float,
             params: PlantParams) -> np.ndarray:
    """One classical RK4 step of length ``dt`` (s) with ``u`` held constant.

    ``f`` depends on time only through the payload schedule; all four stages
    are evaluated with the payload in force at ``t``, so a step that ends
    exactly on an event does not see the new mass.  No breakpoint splitting;
    use :func:`step`.
    """
    k1 = f(t, x, u, params)
    k2 = f(t, x + dt / 2 * k1, u, params)
    k3 = f(t, x + dt / 2 * k2, u, params)
    k4 = f(t, x + dt * k3, u, params)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def step(x: np.ndarray, u: np.ndarray, t: float, dt: float,
         params: PlantParams) -> np.ndarray:
    """Advance the state from ``t`` to ``t + dt`` (s) with ``u`` (V) held (ZOH).

    The interval is split exactly at payload events (each sub-interval is
    evaluated with the payload in force at its start, so a mass change at
    ``t_e`` acts from ``t_e`` on, not one step late) and, with ``slip``, into
    sub-steps no longer than ``params.max_substep``.

    Returns
    -------
    ndarray, shape (12,)
        The new state; read the wheel angles with :func:`wheel_angles`.
    """
    if not dt > 0.0:
        raise ValueError(f"step dt {dt!r}, expected > 0 s")
    x = np.asarray(x, dtype=float)
    t_end = t + dt
    cuts = [t] + [b for b in params.breakpoints if t < b < t_end] + [t_end]
    for a, b in zip(cuts[:-1], cuts[1:]):
        if params.stall:
            x = enter(x, a, params)
        h = b - a
        n = max(1, math.ceil(h / params.max_substep - 1e-9)) if params.slip else 1
        hs = h / n
        ta = a
        for _ in range(n):
            x = rk4_step(x, u, ta, hs, params)
            ta += hs
    return x


def native(params: PlantParams):
    """The engine's C++ plant with ``params`` bound: ``.step(x, u, t, dt)`` is
    :func:`step` and ``.f(t, x, u)`` is :func:`f`, as the co-simulation runs them.

    ``cosim._engine.Plant`` is bit-identical to both (every configuration of
    ``tests/test_native_plant.py``: payload events, slip, Coulomb friction,
    stalls) and 10-40x faster (a Python step costs 60-200 µs). The ideal and
    sampled modes use it; :func:`step` and :func:`f` stay the reference it is
    tested against. ``params`` is read once: a changed scenario needs a new one.
    """
    from ._engine import Plant
    return Plant(params)


def initial_state(pose=(0.0, 0.0, 0.0), pose_rate=(0.0, 0.0, 0.0),
                  params: PlantParams | None = None) -> np.ndarray:
    """State with the given pose (m, m, rad) and rate, wheel angles 0 and
    wheel rim speeds equal to the ground speeds (no initial slip)."""
    params = params or PlantParams()
    x = np.zeros(N_STATES)
    x[0:3] = pose
    x[3:6] = pose_rate
    x[9:12] = P_matrix(x[2], params.L) @ x[3:6]
    return x


def wheel_angles(x: np.ndarray) -> np.ndarray:
    """Wheel angles ``psi_i`` (rad) from the state (what the encoders see)."""
    return np.asarray(x)[..., 6:9]


def wheel_speed(x: np.ndarray) -> np.ndarray:
    """Wheel rim speeds ``R psi_i'`` (m/s) from the state."""
    return np.asarray(x)[..., 9:12]


def ground_wheel_speed(x: np.ndarray, params: PlantParams) -> np.ndarray:
    """Ground speed of each wheel contact along its rolling direction, ``P q'`` (m/s)."""
    return P_matrix(x[2], params.L) @ np.asarray(x)[3:6]


def simulate(x0: np.ndarray, u_of_t, t_span: tuple[float, float], params: PlantParams,
             *, t_eval=None, rtol: float = 1e-8, atol: float = 1e-10,
             method: str = "RK45", max_step: float = np.inf):
    """Integrate with :func:`scipy.integrate.solve_ivp`, restarting at payload
    events and wheel stalls.

    Parameters
    ----------
    x0 : ndarray, shape (12,)
    u_of_t : callable ``u(t, x) -> (3,)``
        Voltages as a function of time and state (continuous-time feedback).
    t_span : (float, float)
        Start and end time, s.
    params : PlantParams
    t_eval : array_like, optional
        Output times; default: the solver's own steps.

    Returns
    -------
    t : ndarray, shape (n,)
    x : ndarray, shape (n, 12)
    """
    from scipy.integrate import solve_ivp      # only here: importing scipy costs ~1 s
    t0, t1 = t_span
    cuts = [t0] + [b for b in params.breakpoints if t0 < b < t1] + [t1]
    ts, xs = [], []
    x = np.asarray(x0, dtype=float)
    t_eval = None if t_eval is None else np.asarray(t_eval, dtype=float)
    for i, (a, b) in enumerate(zip(cuts[:-1], cuts[1:])):
        te = None
        if t_eval is not None:
            last = i == len(cuts) - 2
            te = t_eval[(t_eval >= a) & ((t_eval <= b) if last else (t_eval < b))]

        def rhs(t, y, _a=a):
            # the payload in force on [a, b): f depends on t only through it
            return f(_a, y, u_of_t(t, y), params)

        x = enter(x, a, params)

        sol = solve_ivp(rhs, (a, b), x, t_eval=te, rtol=rtol, atol=atol,
                        method=method, max_step=max_step, dense_output=True)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed on [{a}, {b}]: {sol.message}")
        k0 = 1 if (te is None and i > 0) else 0   # no duplicate time at a cut
        y = np.asarray(sol.y, dtype=float).reshape(N_STATES, -1)
        ts.append(np.asarray(sol.t)[k0:])
        xs.append(y.T[k0:])
        x = sol.sol(b)
    return np.concatenate(ts), np.concatenate(xs, axis=0)
