"""The single-precision arithmetic of the firmware's float32 build.

What a Nios II/f with its single-precision FPU (FPH2) computes, in Python:
``numpy.float32`` scalars (numpy >= 2 scalar promotion keeps every operation
in single precision: a Python constant takes the type of the other operand),
and the libm functions the firmware calls, as the C firmware's ``"host"``
table has them (``firmware/c/common.c``):

* ``sin``, ``cos``: the **phase wrap** first (an argument beyond pi is taken
  back to ``[-pi, pi)`` by :func:`wrap_arg`, in single precision, so that the
  target's ``sinf``/``cosf`` keep their cheap argument reduction: fdlibm's
  Payne-Hanek path above 201 rad costs ten times as much), then the double
  function of the float argument, rounded to float: the correctly rounded
  value except for rare double-rounding cases, so it may differ from the
  target's ``sinf`` in the last bit;
* ``atan2``, ``sqrt``: the double function rounded;
* ``tanh``: the host's ``tanhf`` itself (glibc's and newlib's are fdlibm's
  algorithm, up to 2 ulp from the correctly rounded value, so the double one
  rounded would differ from the target by 2 ulp); ``math.tanh`` rounded where
  the C library has no ``tanhf``.

Used by the float32 paths of the laws (:mod:`firmware.control.common`), the
reference (:meth:`firmware.trajectory.PolarTrajectory.at_float32`) and the
odometry (:class:`firmware.odometry.Odometry` with ``float32=True``). Plain
numeric code: it imports neither ``hdl`` nor ``cosim``.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math

import numpy as np

__all__ = ["F", "PI", "TWO_PI", "wrap_pi", "wrap_arg", "sin", "cos", "atan2", "tanh", "sqrt",
           "check_promotion"]

F = np.float32
PI = F(math.pi)
TWO_PI = F(2.0 * math.pi)


def check_promotion() -> None:
    """:class:`ValueError` with a numpy whose scalar promotion turns
    ``float32 * float`` into double (numpy < 2, before NEP 50)."""
    if type(F(1.0) * 1.5) is not F:
        raise ValueError(f"float32=True needs numpy >= 2 (NEP 50 scalar promotion), "
                         f"found numpy {np.__version__}")


def wrap_pi(x):
    """``x`` (a ``float32``) wrapped to ``[-pi, pi)``: ``(x + pi) % 2 pi - pi``
    in single precision (numpy's floor modulo, the C's ``omnifw_remainder``)."""
    return (x + PI) % TWO_PI - PI


def wrap_arg(x):
    """A sine's or cosine's argument (a ``float32``) beyond pi taken back to
    ``[-pi, pi)`` (:func:`wrap_pi`); within ``[-pi, pi]`` ``x`` itself."""
    return wrap_pi(x) if abs(x) > PI else x


def sin(x):
    return F(math.sin(wrap_arg(x)))


def cos(x):
    return F(math.cos(wrap_arg(x)))


def atan2(y, x):
    return F(math.atan2(y, x))


def sqrt(x):
    return F(math.sqrt(x))


def _tanhf():
    name = ctypes.util.find_library("m")
    try:
        f = ctypes.CDLL(name).tanhf if name else None
    except (OSError, AttributeError):
        f = None
    if f is None:
        return lambda x: F(math.tanh(x))
    f.restype, f.argtypes = ctypes.c_float, (ctypes.c_float,)
    return lambda x: F(f(x))


tanh = _tanhf()
