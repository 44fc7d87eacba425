"""The control code in C: the four controllers, the reference trajectory and
the odometry of ``firmware/c/*.c``, loaded with :mod:`ctypes`, in place of the
Python ones (:class:`CController`, :class:`CTrajectory`, :class:`COdometry`,
:class:`CVelocityEstimator`, :class:`CPoseRate`).

Usage (what ``omnisopc run --firmware c`` does in :mod:`cosim.run`)::

    py = make_controller("improved", reference, dt, u_max, float32=True, **params)
    ctrl = CController(py)          # the same interface: ctrl.update(meas, t)

:class:`CController` takes every gain, model parameter and derived constant
from the Python controller it is given (nothing is typed twice: each C law
lists, for each of its parameters, the path under the Python controller where
the value lives, :func:`param_values`), and the reference pieces from its
trajectory, when they are pieces the C has (the shipped ones; any other
reference is evaluated by the Python, :attr:`CController.reference_in`).

Why ctypes and not cffi: it is in the standard library (nothing to install;
cffi is not a dependency of the project), and the interface is a handful of
C functions over flat structs of doubles and floats, where ctypes needs no
declarations beyond the structs. One :meth:`CController.update` takes
~50-80 us of host time here, most of it filling the structs and building the
result's tuples: about what the Python float64 law takes, a third of the
Python float32 build (numpy scalars).

The library is built by ``make setup`` (``setup.py``'s ``build_ext``) or on
first use (:mod:`firmware.c.build`, the host's C compiler); a missing
compiler is a :class:`~firmware.c.build.CBuildError` with one line that says
so. ``libm="target"`` (default) calls ``sinf``, ``cosf``, ``atan2f``,
``tanhf``, ``sqrtf`` as the firmware would;
``libm="host"`` the double functions rounded to float, as the Python float32
build does (then the C output is bit-identical to the Python's;
``docs/firmware.md`` gives the measured differences of the two). Both take a
sine's or cosine's argument back to [-pi, pi) first (the phase wrap) and use
the host's ``tanhf``.
"""

from __future__ import annotations

import ctypes
import os
import re
import threading
from pathlib import Path

from firmware import kinematics
from firmware.control.common import ControlOutput, Diagnostics, Measurement
from firmware.odometry import Odometry, VelocityEstimator

from . import build as _build
from .build import HERE, LIBRARY, CBuildError, build_hash

__all__ = ["CController", "CTrajectory", "COdometry", "CVelocityEstimator", "CPoseRate",
           "CBuildError", "library", "param_values", "param_names", "libm_call", "libm_stats",
           "LIBM_MODES", "LIBM_FUNCTIONS", "DEFAULT_LIBM"]

#: the libm tables of the C (omnifw_libm_get; "checked": the target's, each call
#: compared with the host's, :func:`libm_stats`)
LIBM_MODES = ("target", "host", "checked")
#: the table a :class:`CController` uses unless told (the tests set "host" to
#: compare whole co-simulated runs bit for bit)
DEFAULT_LIBM = "target"
#: the libm functions the laws call, and their arity
LIBM_FUNCTIONS = {"sin": 1, "cos": 1, "atan2": 2, "tanh": 1, "sqrt": 1}

_F3 = ctypes.c_float * 3


class _Meas(ctypes.Structure):
    _fields_ = [("pose", _F3), ("pose_rate", _F3), ("wheel_speed", _F3)]


class _Ref(ctypes.Structure):
    _fields_ = [("Zd", _F3), ("dZd", _F3), ("ddZd", _F3), ("pose", _F3), ("pose_rate", _F3)]


class _Out(ctypes.Structure):
    _fields_ = [("U", _F3), ("U_demand", _F3), ("est", _F3), ("Z", _F3), ("Zd", _F3),
                ("Ze", _F3), ("eta", _F3), ("ref_pose", _F3), ("v_cmd", _F3),
                ("clamped", ctypes.c_int)]


_lock = threading.Lock()
_lib = None


def _declare(lib):
    P, D, I, S = ctypes.c_void_p, ctypes.POINTER(ctypes.c_double), ctypes.c_int, ctypes.c_char_p
    F, Fp = ctypes.c_float, ctypes.POINTER(ctypes.c_float)
    U3, I3 = ctypes.POINTER(ctypes.c_uint), ctypes.POINTER(ctypes.c_int)
    sig = {
        "omnifw_source_hash": (S, ()),
        "omnifw_controllers": (S, ()),
        "omnifw_param_names": (S, (S,)),
        "omnifw_libm_call": (ctypes.c_float, (S, S, ctypes.c_float, ctypes.c_float)),
        "omnifw_libm_stats": (None, (ctypes.POINTER(ctypes.c_long), I)),
        "omnifw_libm_get": (P, (S,)),
        "omnifw_ctrl_new": (P, (S, D, I, S)),
        "omnifw_ctrl_free": (None, (P,)),
        "omnifw_ctrl_reset": (None, (P,)),
        "omnifw_ctrl_update": (None, (P, ctypes.POINTER(_Ref), ctypes.POINTER(_Meas),
                                      ctypes.POINTER(_Out))),
        "omnifw_ctrl_state": (I, (P, D)),
        "omnifw_ctrl_set_state": (I, (P, D, I)),
        "omnifw_traj_new": (P, (S, D, I, S, D, I, S, D, I, S)),
        "omnifw_traj_free": (None, (P,)),
        "omnifw_traj_at": (None, (P, F, ctypes.POINTER(_Ref))),
        "omnifw_control_step": (None, (P, P, F, ctypes.POINTER(_Meas), ctypes.POINTER(_Out))),
        "omnifw_odometry_update": (None, (P, Fp, Fp, U3, U3, I3)),
        "omnifw_velocity_delta": (None, (F, F, I, I3, Fp)),
        "omnifw_pose_rate": (None, (P, F, Fp, F, F, F, Fp)),
    }
    for name, (res, args) in sig.items():
        f = getattr(lib, name)
        f.restype, f.argtypes = res, args
    return lib


def library():
    """The loaded C library: built first if it is missing or not built from
    the sources beside it (:func:`firmware.c.build.build_hash`).

    Raises
    ------
    CBuildError
        No C compiler, a compile error, or a stale library in a folder this
        process may not write (the message says which).
    """
    global _lib
    with _lock:
        if _lib is not None:
            return _lib
        path = HERE / LIBRARY
        want = build_hash(HERE)
        if not path.exists() or _built_from(path) != want:
            if not os.access(HERE, os.W_OK):
                raise CBuildError(f"the C firmware library {str(path)!r} is missing or stale "
                                  f"and {str(HERE)!r} is not writable; reinstall omnisopc "
                                  f"(`make setup`)")
            _build.build(HERE, src=HERE)
        lib = _declare(ctypes.CDLL(str(path)))
        got = lib.omnifw_source_hash().decode()
        if got != want:
            raise CBuildError(f"the C firmware library {str(path)!r} was built from other "
                              f"sources ({got}, expected {want})")
        _lib = lib
        return lib


def _built_from(path: Path) -> str | None:
    """The source hash a library file embeds (read without loading it)."""
    m = re.search(rb'OMNIFW_SRC=([0-9a-f]{16})', path.read_bytes())
    return m.group(1).decode() if m else None


def param_names(name: str) -> list[str]:
    """The parameter paths of a C controller or trajectory piece."""
    s = library().omnifw_param_names(name.encode())
    if s is None:
        raise ValueError(f"no C counterpart of {name!r}, expected one of "
                         f"{library().omnifw_controllers().decode().split(';')} or a "
                         f"trajectory piece")
    return [p for p in s.decode().split(";") if p]


_TOKEN = re.compile(r"\.?([A-Za-z_]\w*)|\[(\d+)\]")


def _resolve(root, path: str) -> float:
    """The value at ``path`` under ``root`` (``a.b[1]``, ``kin.S3`` for
    :mod:`firmware.kinematics`, ``x==word`` for a choice) as a float."""
    expr, _, word = path.partition("==")
    pos, obj = 0, root
    first = True
    while pos < len(expr):
        m = _TOKEN.match(expr, pos)
        if m is None:
            raise ValueError(f"C parameter path {path!r}: cannot parse at {expr[pos:]!r}")
        if m.group(1) is not None:
            obj = kinematics if first and m.group(1) == "kin" else getattr(obj, m.group(1))
        else:
            obj = obj[int(m.group(2))]
        first = False
        pos = m.end()
    if word:
        return 1.0 if obj == word else 0.0
    return float(obj)


def param_values(name: str, root) -> list[float]:
    """The values of C object ``name``'s parameters, looked up under ``root``
    (a Python controller, or a trajectory piece)."""
    return [_resolve(root, p) for p in param_names(name)]


def libm_call(mode: str, name: str, a: float, b: float = 0.0) -> float:
    """The C library's libm function ``name`` (:data:`LIBM_FUNCTIONS`) in
    ``mode`` (:data:`LIBM_MODES`) of float arguments."""
    if mode not in LIBM_MODES or name not in LIBM_FUNCTIONS:
        raise ValueError(f"libm_call({mode!r}, {name!r}): expected a mode of {LIBM_MODES} "
                         f"and a function of {sorted(LIBM_FUNCTIONS)}")
    return library().omnifw_libm_call(mode.encode(), name.encode(), a, b)


def libm_stats(reset: bool = True) -> tuple[int, int, int]:
    """The ``"checked"`` libm calls since the last reset: ``(calls, calls whose
    target and host results differ, the largest difference in ulp)``."""
    out = (ctypes.c_long * 3)()
    library().omnifw_libm_stats(out, int(reset))
    return tuple(out)


def _doubles(values):
    return (ctypes.c_double * max(1, len(values)))(*values)


def _libm_mode(mode: str | None) -> str:
    """``mode`` of :data:`LIBM_MODES` (None: :data:`DEFAULT_LIBM`, read at the
    call, so that the tests may set it), else ValueError."""
    mode = DEFAULT_LIBM if mode is None else mode
    if mode not in LIBM_MODES:
        raise ValueError(f"libm {mode!r}, expected one of {list(LIBM_MODES)}")
    return mode


def _libm_table(mode: str | None = None) -> int:
    """The address of the C's libm table ``mode`` (:func:`_libm_mode`)."""
    return library().omnifw_libm_get(_libm_mode(mode).encode())


class CTrajectory:
    """The C reference (``trajectory.c``, single precision) of a
    :class:`firmware.trajectory.PolarTrajectory` whose curve and time laws are
    pieces the C has; :meth:`supports` says whether it can be built."""

    def __init__(self, reference, *, libm: str | None = None):
        libm = _libm_mode(libm)
        if not self.supports(reference):
            raise ValueError(f"reference {reference!r}: the C trajectory has only the pieces "
                             f"of firmware.trajectory (Limacon, Rose, ...), not callables")
        lib = library()
        args = []
        for piece in (reference.curve, reference.phi, reference.theta):
            name = type(piece).__name__
            vals = param_values(name, piece)
            args += [name.encode(), _doubles(vals), len(vals)]
        self._lib = lib
        self._p = lib.omnifw_traj_new(*args, libm.encode())
        if not self._p:
            raise ValueError(f"reference {reference!r}: the C trajectory refused its pieces")
        self._ref = _Ref()

    @staticmethod
    def supports(reference) -> bool:
        """Whether every piece of ``reference`` is a ``firmware.trajectory`` class the C has."""
        pieces = [getattr(reference, k, None) for k in ("curve", "phi", "theta")]
        lib = library()
        return all(p is not None and type(p).__module__ == "firmware.trajectory"
                   and lib.omnifw_param_names(type(p).__name__.encode()) is not None
                   for p in pieces)

    def at_float32(self, t: float) -> tuple:
        """As :meth:`firmware.trajectory.PolarTrajectory.at_float32` (floats)."""
        r = self._ref
        self._lib.omnifw_traj_at(self._p, float(t), ctypes.byref(r))
        return (tuple(r.Zd), tuple(r.dZd), tuple(r.ddZd), tuple(r.pose), tuple(r.pose_rate))

    def __del__(self):
        p, self._p = getattr(self, "_p", None), None
        if p:
            self._lib.omnifw_traj_free(p)


class CController:
    """A controller computed by the C library, with the interface of
    :class:`firmware.control.common.Controller` (``update``, ``reset``,
    ``state``, ``dt``, ``u_max``, ``name``, ``reference``).

    Parameters
    ----------
    python : Controller
        The Python controller, built with ``float32=True``: the source of every
        parameter (and of the reference when the C has not its pieces).
    libm : {"target", "host"}, optional
        The C's libm table (module docs); default :data:`DEFAULT_LIBM`.
    reference : {"c", "python"}
        Who evaluates the reference: the C trajectory (if it has the pieces;
        else the Python) or always the Python.
    """

    def __init__(self, python, *, libm: str | None = None, reference: str = "c"):
        if not getattr(python, "float32", False):
            raise ValueError(f"CController({python!r}): expected a controller built with "
                             f"float32=True (the C computes in single precision)")
        libm = _libm_mode(libm)
        if reference not in ("c", "python"):
            raise ValueError(f"reference {reference!r}, expected 'c' or 'python'")
        lib = library()
        self.python = python
        self.name = python.name
        self.dt = python.dt
        self.u_max = python.u_max
        self.float32 = True
        self.reference = python.reference
        self.libm = libm
        vals = param_values(python.name, python)
        self._lib = lib
        self._p = lib.omnifw_ctrl_new(python.name.encode(), _doubles(vals), len(vals),
                                      libm.encode())
        if not self._p:
            raise ValueError(f"the C library refused controller {python.name!r} "
                             f"({len(vals)} parameters)")
        self._traj = CTrajectory(self.reference, libm=libm) if reference == "c" and \
            CTrajectory.supports(self.reference) else None
        #: who evaluates the reference: "c" or "python"
        self.reference_in = "c" if self._traj is not None else "python"
        self._at = python._ref
        self._meas = _Meas()
        self._ref = _Ref()
        self._out = _Out()
        self._nstate = lib.omnifw_ctrl_state(self._p, _doubles([0.0] * 6))

    def reset(self):
        self._lib.omnifw_ctrl_reset(self._p)

    @property
    def state(self) -> tuple:
        buf = _doubles([0.0] * 6)
        n = self._lib.omnifw_ctrl_state(self._p, buf)
        return tuple(buf[:n])

    @state.setter
    def state(self, values):
        v = [float(x) for x in values]
        if self._lib.omnifw_ctrl_set_state(self._p, _doubles(v), len(v)):
            raise ValueError(f"state {values!r}, expected {self._nstate} values")

    def update(self, meas: Measurement, t: float) -> ControlOutput:
        """One sample: the law at the current state, then the forward-Euler update."""
        m = self._meas
        m.pose[:] = _three(meas.pose)
        m.pose_rate[:] = _three(meas.pose_rate)
        m.wheel_speed[:] = _three(meas.wheel_speed)
        o = self._out
        lib = self._lib
        if self._traj is not None:
            lib.omnifw_control_step(self._p, self._traj._p, float(t), ctypes.byref(m),
                                    ctypes.byref(o))
        else:
            r = self._ref
            Zd, dZd, ddZd, pose, rate = self._at(float(t))
            r.Zd[:], r.dZd[:], r.ddZd[:] = Zd, dZd, ddZd
            r.pose[:], r.pose_rate[:] = pose, rate
            lib.omnifw_ctrl_update(self._p, ctypes.byref(r), ctypes.byref(m), ctypes.byref(o))
        est = tuple(o.est)
        diag = Diagnostics(est[0], est[1], est[2], tuple(o.Z), tuple(o.Zd), tuple(o.Ze),
                           tuple(o.eta), tuple(o.ref_pose), tuple(o.v_cmd), bool(o.clamped))
        return ControlOutput(tuple(o.U), tuple(o.U_demand), diag)

    def __del__(self):
        p, self._p = getattr(self, "_p", None), None
        if p:
            self._lib.omnifw_ctrl_free(p)


def _three(v) -> list:
    tl = getattr(v, "tolist", None)
    v = tl() if tl is not None else v
    return [float(v[0]), float(v[1]), float(v[2])]


_U3, _I3 = ctypes.c_uint * 3, ctypes.c_int * 3
_MASK32 = 0xFFFF_FFFF


class COdometry(Odometry):
    """:class:`firmware.odometry.Odometry` with its arithmetic in C
    (``odometry.c``, single precision as the Python's ``float32=True``): the
    same interface, counts, pose and cost charged (its :meth:`update` is the
    Python's up to the integration, :meth:`_advance_float32`)."""

    def __init__(self, *args, libm: str | None = None, **kw):
        super().__init__(*args, float32=True, **kw)
        self._lib = library()
        self._m = _libm_table(libm)
        vals = param_values("odometry", self)
        self._cp = (ctypes.c_float * len(vals))(*vals)
        self._pose = _F3()
        self._old, self._now, self._delta = _U3(), _U3(), _I3()

    def _advance_float32(self, old, n1, n2, n3) -> tuple:
        pose = self._pose
        pose[:] = (self.x, self.y, self.theta)
        self._old[:] = (old[0] & _MASK32, old[1] & _MASK32, old[2] & _MASK32)
        self._now[:] = (n1 & _MASK32, n2 & _MASK32, n3 & _MASK32)
        d = self._delta
        self._lib.omnifw_odometry_update(self._m, self._cp, pose, self._old, self._now, d)
        self.last_delta = (d[0], d[1], d[2])
        self.updates += 1
        self.x, self.y, self.theta = pose[0], pose[1], pose[2]
        return (self.x, self.y, self.theta)


class CVelocityEstimator(VelocityEstimator):
    """:class:`firmware.odometry.VelocityEstimator` with the ``"delta"``
    method in C, single precision (the capture methods stay the Python's)."""

    def __init__(self, *args, **kw):
        super().__init__(*args, float32=True, **kw)
        self._lib = library()
        self._dn = _I3()
        self._V = _F3()

    def update(self, delta, cap_period=None, cap_timer=None) -> tuple:
        if self.method != "delta":
            return super().update(delta, cap_period, cap_timer)
        self._dn[:] = [int(d) for d in delta]
        V = self._V
        V[:] = self.V
        self._lib.omnifw_velocity_delta(self._k, self.a, int(bool(self.tau)), self._dn, V)
        meter = self.meter
        if meter is not None:
            meter.cycles(self._update_cost(meter))
        self.V = [V[0], V[1], V[2]]
        return tuple(self.V)


class CPoseRate:
    """:func:`firmware.odometry.pose_rate_float32` in C (its buffers kept), with
    the libm table ``libm`` (default :data:`DEFAULT_LIBM` when it is made)."""

    def __init__(self, libm: str | None = None):
        lib = library()
        self._fn = lib.omnifw_pose_rate
        self._m = _libm_table(libm)
        self._v, self._out = _F3(), _F3()

    def __call__(self, theta: float, V, L: float) -> tuple:
        v, out = self._v, self._out
        v[:] = (float(V[0]), float(V[1]), float(V[2]))
        self._fn(self._m, float(theta), v, float(L), kinematics.S3, kinematics.TWO_THIRDS,
                 out)
        return (out[0], out[1], out[2])
