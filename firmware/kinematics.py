"""Kinematics of the three-wheeled omnidirectional robot (paper eq. 1, 2, 5), scalar.

One definition, used by the plant (:mod:`cosim.plant`), the dead reckoning
(:mod:`firmware.odometry`) and every control law (:mod:`firmware.control`).
Pure math on Python floats, standard library only; it imports neither
``hdl``, ``cosim`` nor the rest of ``firmware`` (so the plant may import it:
DESIGN.md, "Who may import whom").

Wheel geometry
--------------
Wheel ``i`` (``i = 0, 1, 2``) sits at angle ``theta_i = theta + 2 pi i / 3``
from the body centre, at distance ``L``. Its outward radial unit vector is
``n_i = (c_i, s_i) = (cos theta_i, sin theta_i)`` and its rolling direction
``d_i = (-s_i, c_i)``. Only ``sin theta`` and ``cos theta`` are evaluated; the
other two wheels follow by angle addition with ``cos(2 pi/3) = -1/2``,
``sin(2 pi/3) = S3 = sqrt(3)/2``::

    c1 = -0.5 c0 - S3 s0        s1 = -0.5 s0 + S3 c0
    c2 = -0.5 c0 + S3 s0        s2 = -0.5 s0 - S3 c0

(the plant's formulation, :func:`wheel_normals`). Eq. 1 is then::

    P(theta) = [[-s0, c0, L],        V = P q'     (rim speeds from the pose rate)
                [-s1, c1, L],
                [-s2, c2, L]]
    P^T P    = diag(3/2, 3/2, 3 L^2)
    P^-1     = diag(2/3, 2/3, 1/(3 L^2)) P^T
             = [[-2/3 s0, -2/3 s1, -2/3 s2],
                [ 2/3 c0,  2/3 c1,  2/3 c2],
                [1/(3L),   1/(3L),  1/(3L)]]
    P^-T     = (P^-1)^T:  (P^-T F)_i = 2/3 (-s_i F_x + c_i F_y) + F_theta / (3 L)

Polar coordinates (eq. 2, 5)
----------------------------
``x = r cos phi``, ``y = r sin phi``; ``r' = (x x' + y y') / r``,
``phi' = (x y' - y x') / r^2``; Cartesian velocity and acceleration from
polar ones by ``Phi(r, phi) = [[cos phi, -r sin phi, 0], [sin phi, r cos phi,
0], [0, 0, 1]]`` and ``Gamma``: ``q'' = Phi Z'' + Gamma`` with
``Gamma_1 = -2 r' phi' sin phi - r phi'^2 cos phi``,
``Gamma_2 = 2 r' phi' cos phi - r phi'^2 sin phi``, ``Gamma_3 = 0``.

Arithmetic
----------
Every function is written as it will read in C (``-ffp-contract=off``):
scalar operations, every sum evaluated left to right as written, no fused
multiply-add, transcendental functions from ``math`` (glibc's libm:
``sin``, ``cos``, ``atan2``). ``math.hypot`` is *not* used: CPython
implements it itself (it differs from libm's ``hypot`` in the last bit for
about 0.6 % of arguments); ``r = sqrt(x*x + y*y)`` is exact IEEE arithmetic in
both languages. Functions that take sines and cosines (``*_sc``) rather
than angles let single-precision callers round the libm results first: with
``numpy.float32`` arguments (numpy >= 2 promotion) every operation here stays
in single precision.
"""

from __future__ import annotations

import math

__all__ = [
    "S3", "TWO_THIRDS",
    "wheel_normals", "wheel_normals_sc", "P", "P_from_normals", "P_inv", "P_inv_T",
    "rim_speeds", "rim_speeds_n", "pose_rate_from_wheels", "pose_rate_from_wheels_n",
    "PT_apply", "P_inv_T_apply", "normal_speeds", "normals_combine",
    "polar_from_cartesian", "polar_rates", "cartesian_from_polar", "Phi", "Phi_apply",
    "Phi_inv_apply", "Gamma",
]

#: ``sin(2 pi / 3) = sqrt(3) / 2``
S3 = math.sqrt(3.0) / 2.0
#: the ``2/3`` of ``P^-1``
TWO_THIRDS = 2.0 / 3.0


# --------------------------------------------------------------------------
# wheel geometry and eq. 1
# --------------------------------------------------------------------------

def wheel_normals_sc(s0, c0):
    """Outward unit normals of the three wheels from ``sin theta``, ``cos theta``.

    Returns
    -------
    (c0, s0, c1, s1, c2, s2)
        ``n_i = (c_i, s_i)``; the rolling direction of wheel ``i`` is
        ``(-s_i, c_i)``.
    """
    c1 = -0.5 * c0 - S3 * s0
    s1 = -0.5 * s0 + S3 * c0
    c2 = -0.5 * c0 + S3 * s0
    s2 = -0.5 * s0 - S3 * c0
    return (c0, s0, c1, s1, c2, s2)


def wheel_normals(theta):
    """:func:`wheel_normals_sc` of ``sin(theta)``, ``cos(theta)`` (rad)."""
    return wheel_normals_sc(math.sin(theta), math.cos(theta))


def P_from_normals(n, L):
    """``P(theta)`` of eq. 1 as three row tuples ``(-s_i, c_i, L)``, from the
    normals ``n`` of :func:`wheel_normals`."""
    c0, s0, c1, s1, c2, s2 = n
    return ((-s0, c0, L), (-s1, c1, L), (-s2, c2, L))


def P(theta, L):
    """``P(theta)`` of eq. 1: rows ``(-sin theta_i, cos theta_i, L)``."""
    return P_from_normals(wheel_normals(theta), L)


def P_inv(theta, L):
    """``P^-1(theta) = diag(2/3, 2/3, 1/(3 L^2)) P^T`` (closed form), row tuples."""
    c0, s0, c1, s1, c2, s2 = wheel_normals(theta)
    k = TWO_THIRDS
    l3 = 1.0 / (3.0 * L)
    return ((-k * s0, -k * s1, -k * s2), (k * c0, k * c1, k * c2), (l3, l3, l3))


def P_inv_T(theta, L):
    """``P^-T(theta) = (P^-1)^T`` (wheel voltages from generalised forces), row tuples."""
    a, b, c = P_inv(theta, L)
    return ((a[0], b[0], c[0]), (a[1], b[1], c[1]), (a[2], b[2], c[2]))


def rim_speeds_n(n, L, xd, yd, thd):
    """``V = P q'``: rim speed of each wheel along its rolling direction (m/s),
    ``V_i = -s_i x' + c_i y' + L theta'``."""
    c0, s0, c1, s1, c2, s2 = n
    return (-s0 * xd + c0 * yd + L * thd,
            -s1 * xd + c1 * yd + L * thd,
            -s2 * xd + c2 * yd + L * thd)


def rim_speeds(theta, L, xd, yd, thd):
    """``V = P(theta) q'`` (:func:`rim_speeds_n`)."""
    return rim_speeds_n(wheel_normals(theta), L, xd, yd, thd)


def pose_rate_from_wheels_n(n, L, v1, v2, v3):
    """``q' = P^-1 V``: ``x' = 2/3 (-s0 V1 - s1 V2 - s2 V3)``,
    ``y' = 2/3 (c0 V1 + c1 V2 + c2 V3)``, ``theta' = (V1 + V2 + V3) / (3 L)``."""
    c0, s0, c1, s1, c2, s2 = n
    k = TWO_THIRDS
    return (k * (-s0 * v1 - s1 * v2 - s2 * v3),
            k * (c0 * v1 + c1 * v2 + c2 * v3),
            (v1 + v2 + v3) / (3.0 * L))


def pose_rate_from_wheels(theta, V, L):
    """``q' = P^-1(theta) V`` (eq. 1), ``V`` the three rim speeds (m/s)."""
    v1, v2, v3 = V
    return pose_rate_from_wheels_n(wheel_normals(theta), L, float(v1), float(v2), float(v3))


def PT_apply(n, L, f1, f2, f3):
    """``P^T F``: the generalised force ``(F_x, F_y, torque)`` of the wheel
    forces ``F_i`` along the rolling directions:
    ``(-s0 F1 - s1 F2 - s2 F3, c0 F1 + c1 F2 + c2 F3, L (F1 + F2 + F3))``."""
    c0, s0, c1, s1, c2, s2 = n
    return (-s0 * f1 - s1 * f2 - s2 * f3,
            c0 * f1 + c1 * f2 + c2 * f3,
            L * (f1 + f2 + f3))


def P_inv_T_apply(n, L, fx, fy, ft):
    """``P^-T F``: the wheel forces that produce the generalised force
    ``(fx, fy, ft)``: ``2/3 (-s_i fx + c_i fy) + ft / (3 L)``."""
    c0, s0, c1, s1, c2, s2 = n
    k = TWO_THIRDS
    w = ft / (3.0 * L)
    return (k * (-s0 * fx + c0 * fy) + w,
            k * (-s1 * fx + c1 * fy) + w,
            k * (-s2 * fx + c2 * fy) + w)


def normal_speeds(n, vx, vy):
    """``n_i . v``: the transverse (radial) speed of each wheel contact (m/s)."""
    c0, s0, c1, s1, c2, s2 = n
    return (c0 * vx + s0 * vy, c1 * vx + s1 * vy, c2 * vx + s2 * vy)


def normals_combine(n, a1, a2, a3):
    """``sum_i a_i n_i``: the planar force of radial wheel forces ``a_i``."""
    c0, s0, c1, s1, c2, s2 = n
    return (a1 * c0 + a2 * c1 + a3 * c2, a1 * s0 + a2 * s1 + a3 * s2)


# --------------------------------------------------------------------------
# polar coordinates (eq. 2, 5)
# --------------------------------------------------------------------------

def polar_from_cartesian(x, y):
    """``(r, phi)``: ``r = sqrt(x^2 + y^2)``, ``phi = atan2(y, x)`` in ``(-pi, pi]``."""
    return (math.sqrt(x * x + y * y), math.atan2(y, x))


def polar_rates(x, y, xd, yd, r):
    """``(r', phi')`` of the point ``(x, y)`` moving at ``(x', y')``, at radius
    ``r`` (pass the clamped radius near the origin):
    ``r' = (x x' + y y') / r``, ``phi' = (x y' - y x') / (r r)``."""
    return ((x * xd + y * yd) / r, (x * yd - y * xd) / (r * r))


def cartesian_from_polar(r, phi):
    """``(x, y) = (r cos phi, r sin phi)``."""
    return (r * math.cos(phi), r * math.sin(phi))


def Phi(r, phi):
    """``Phi(r, phi)`` of eq. 5 as row tuples."""
    c, s = math.cos(phi), math.sin(phi)
    return ((c, -r * s, 0.0), (s, r * c, 0.0), (0.0, 0.0, 1.0))


def Phi_apply(c, s, r, a, b):
    """The planar part of ``Phi(r, phi) (a, b, .)`` with ``c = cos phi``,
    ``s = sin phi``: ``(c a - r s b, s a + r c b)`` (Cartesian from polar
    velocities or accelerations; the third component passes through)."""
    return (c * a - r * s * b, s * a + r * c * b)


def Phi_inv_apply(c, s, r, ax, ay):
    """The planar part of ``Phi^-1 (ax, ay, .)``: ``(c ax + s ay, (-s ax + c ay) / r)``."""
    return (c * ax + s * ay, (-s * ax + c * ay) / r)


def Gamma(c, s, r, rd, phid):
    """``(Gamma_1, Gamma_2)`` of eq. 5 (``Gamma_3 = 0``), ``c = cos phi``, ``s = sin phi``:
    ``Gamma_1 = -2 r' phi' s - r phi' phi' c``, ``Gamma_2 = 2 r' phi' c - r phi' phi' s``."""
    return (-2.0 * rd * phid * s - r * phid * phid * c,
            2.0 * rd * phid * c - r * phid * phid * s)
