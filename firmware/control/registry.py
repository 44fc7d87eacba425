"""The controller registry: every controller is one module of this package.

A module declares its controllers in a module-level tuple
``CONTROLLER_SPECS`` of :class:`ControllerSpec` (name, class, gains
dataclass, CPU op counts, shared sections); :func:`discover` imports every
module of :mod:`firmware.control` (in name order) and collects them. From the
registry come ``firmware.control.CONTROLLERS`` and ``make_controller``, the
firmware's CPU cost per law (:mod:`firmware.app`), the scenario schema of each
``[controller.<name>]`` table (:mod:`cosim.scenario`, derived from the gains
dataclass's field metadata, :mod:`firmware.control.params`) and the
controller lists of the command line, ``compare`` and ``paper``.

Adding a controller: a module ``firmware/control/<mine>.py`` with a
:class:`~firmware.control.common.Controller` subclass, a gains class made
with :func:`~firmware.control.params.gains_dataclass`, and
``CONTROLLER_SPECS = (ControllerSpec(...),)``; optionally a
``[controller.<name>]`` table in a scenario (missing keys take the gains'
defaults). Nothing else names it. It co-simulates in the Python firmware,
charged its ``ops`` (the C firmware, the co-simulation's default, runs the
laws it has a build of: ``firmware/c``, measured by ``make calibrate``).
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
from dataclasses import dataclass, field

__all__ = ["ControllerSpec", "OP_KINDS", "discover"]

#: the operation kinds a law's op count may name (``firmware.app`` charges them)
OP_KINDS = ("add", "mul", "div", "sqrt", "cmp", "neg", "sin", "cos", "atan2", "calls")


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of the registry.

    Attributes
    ----------
    name : str
        The name scenarios and the command line use (a Python identifier).
    cls : type
        The :class:`~firmware.control.common.Controller` subclass; built as
        ``cls(reference, dt, u_max, gains=..., float32=..., **shared, **options)``.
    gains : type
        Its gains dataclass (every field declared with
        :func:`~firmware.control.params.param`): the keyword parameters of
        ``make_controller`` and the keys of its ``[controller.<name>]`` table.
    ops : dict
        CPU operations of one evaluation in single precision on the Nios II
        FPU (kinds of :data:`OP_KINDS`), counted from the law's code (one C
        statement per expression, 3-vectors unrolled, zeros of sparse
        matrices skipped) for what it needs (diagnostics-only work is not
        counted), including the reference evaluation
        (:data:`~firmware.control.common.REF_OPS`) and the forward-Euler
        state update; ``calls`` are the C functions involved. ``firmware.app``
        charges them per control period.
    shared : tuple of str
        The shared sections it takes, keys of
        :data:`~firmware.control.common.SHARED_SECTIONS` (``"model"``,
        ``"wheel_pi"``): passed as keyword arguments of those names.
    options : tuple of str
        Further constructor keywords ``make_controller`` accepts (not in the
        scenario table).
    summary : str
        One line for listings.
    latency_cycles : int or None
        The control job's latency (the timer's release to the DAC write) the
        co-simulation measures for this law with the shipped firmware and its
        calibrated cost (``firmware/calibration.json``), CPU cycles; the
        sampled mode's default output delay and, for the improved law, the
        latency its sampled-loop bound is derived for. ``tests/test_app.py``
        requires it of the co-simulation to the cycle. None: not measured.
    """
    name: str
    cls: type
    gains: type
    ops: dict = field(default_factory=dict)
    shared: tuple = ("model",)
    options: tuple = ()
    summary: str = ""
    latency_cycles: int | None = None

    def __post_init__(self):
        from .common import SHARED_SECTIONS, Controller
        if not (isinstance(self.name, str) and self.name.isidentifier()) \
                or self.name in SHARED_SECTIONS:
            raise ValueError(f"ControllerSpec.name = {self.name!r}, expected an identifier "
                             f"other than the shared sections {sorted(SHARED_SECTIONS)}")
        if not (isinstance(self.cls, type) and issubclass(self.cls, Controller)):
            raise ValueError(f"controller {self.name!r}: cls = {self.cls!r}, expected a "
                             "Controller subclass")
        if not (dataclasses.is_dataclass(self.gains) and all(
                "check" in f.metadata for f in dataclasses.fields(self.gains))):
            raise ValueError(f"controller {self.name!r}: gains = {self.gains!r}, expected a "
                             "dataclass made with params.gains_dataclass")
        bad = sorted(k for k in self.ops if k not in OP_KINDS)
        if bad or not all(isinstance(v, int) and v >= 0 for v in self.ops.values()):
            raise ValueError(f"controller {self.name!r}: ops = {self.ops!r}, expected "
                             f"integers >= 0 for keys among {list(OP_KINDS)}")
        unknown = sorted(set(self.shared) - set(SHARED_SECTIONS))
        if unknown:
            raise ValueError(f"controller {self.name!r}: shared = {self.shared!r}, expected "
                             f"some of {sorted(SHARED_SECTIONS)}")
        if self.latency_cycles is not None and not (
                isinstance(self.latency_cycles, int) and self.latency_cycles > 0):
            raise ValueError(f"controller {self.name!r}: latency_cycles = "
                             f"{self.latency_cycles!r}, expected an integer > 0 or None")
        object.__setattr__(self, "ops", dict(self.ops))
        object.__setattr__(self, "shared", tuple(self.shared))
        object.__setattr__(self, "options", tuple(self.options))

    @property
    def keywords(self) -> tuple:
        """The constructor keywords beyond the gains fields."""
        return ("gains", "float32") + self.shared + self.options


def discover(package: str = __package__) -> dict:
    """Import every module of ``package`` in name order and collect their
    ``CONTROLLER_SPECS``, in declaration order.

    Raises
    ------
    ValueError
        Two modules declare the same name.
    """
    pkg = importlib.import_module(package)
    out: dict = {}
    where: dict = {}
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{package}.{info.name}")
        for spec in getattr(mod, "CONTROLLER_SPECS", ()):
            if not isinstance(spec, ControllerSpec):
                raise ValueError(f"{mod.__name__}.CONTROLLER_SPECS holds {spec!r}, expected "
                                 "ControllerSpec entries")
            if spec.name in out:
                raise ValueError(f"controller {spec.name!r} declared by both "
                                 f"{where[spec.name]} and {mod.__name__}")
            out[spec.name] = spec
            where[spec.name] = mod.__name__
    return out
