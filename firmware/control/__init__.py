"""Motion controllers: plain numeric code (DESIGN.md decision 9).

Use :func:`make_controller`::

    ctrl = make_controller("adaptive", reference, dt=1e-3, u_max=48.0,
                           k2=(30, 30, 30), lambda_m=2.0)
    out = ctrl.update(Measurement(pose, pose_rate, wheel_speed), t)

The controllers come from the registry (:mod:`firmware.control.registry`):
every module of this package that declares ``CONTROLLER_SPECS``. Shipped:
``"adaptive"`` (paper eq. 13), ``"cartesian"`` (Cartesian PI of ref. [7]),
``"polar"`` (non-adaptive polar kinematic controller of ref. [14]),
``"improved"`` (the redesigned adaptive law for the sampled loop,
:mod:`firmware.control.improved`). Keyword parameters are the fields of the
controller's gains dataclass (:class:`AdaptiveGains`,
:class:`PolarKinematicGains`, :class:`CartesianPIGains`,
:class:`ImprovedGains`), its shared sections (``model``:
:class:`ModelParams`; ``wheel_pi``: :class:`WheelPIGains`, the baselines),
its options and ``float32`` (bool). A gains dataclass may also be passed
whole as ``gains=``.

This package imports neither ``hdl`` nor ``cosim``.
"""

from __future__ import annotations

import dataclasses

from .adaptive import VARIANTS, AdaptiveGains, AdaptivePolarController
from .baselines import (CartesianPIController, CartesianPIGains, PolarKinematicController,
                        PolarKinematicGains)
from .common import (SHARED_SECTIONS, ControlOutput, Controller, Diagnostics, Measurement,
                     ModelParams, WheelPIGains)
from .improved import ImprovedAdaptiveController, ImprovedGains, sampled_gain_bound
from .registry import ControllerSpec, discover

__all__ = [
    "make_controller", "CONTROLLERS", "REGISTRY", "controller_spec", "ControllerSpec",
    "Measurement", "ControlOutput", "Diagnostics",
    "ModelParams", "WheelPIGains", "SHARED_SECTIONS", "AdaptiveGains", "PolarKinematicGains",
    "CartesianPIGains", "AdaptivePolarController", "PolarKinematicController",
    "CartesianPIController", "Controller", "VARIANTS", "ImprovedGains",
    "ImprovedAdaptiveController", "sampled_gain_bound",
]

#: controller name -> ControllerSpec, in registry order (module name, then declaration)
REGISTRY: dict[str, ControllerSpec] = discover(__name__)

#: controller name -> (class, gains dataclass)
CONTROLLERS = {name: (s.cls, s.gains) for name, s in REGISTRY.items()}


def controller_spec(name: str) -> ControllerSpec:
    """The registry entry of controller ``name``.

    Raises
    ------
    ValueError
        Unknown name (the message lists the known ones).
    """
    try:
        return REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"controller {name!r}, expected one of {sorted(REGISTRY)}") from None


def make_controller(name: str, reference, dt: float, u_max: float, **params) -> Controller:
    """Build a controller by name.

    Parameters
    ----------
    name : str
        A registry name (:data:`REGISTRY`).
    reference : PolarTrajectory
        The reference (anything with ``at(t)``).
    dt : float
        Sample period, s.
    u_max : float
        Voltage limit, V.
    **params
        Gains fields, or ``gains=``; the controller's shared sections
        (``model=``, ``wheel_pi=``), options and ``float32=``.

    Raises
    ------
    ValueError
        Unknown name or parameter, or an invalid value.
    """
    spec = controller_spec(name)
    extra = set(spec.keywords) - {"gains"}
    gfields = {f.name for f in dataclasses.fields(spec.gains)}
    kw = {k: params.pop(k) for k in list(params) if k in extra}
    gains = params.pop("gains", None)
    unknown = sorted(set(params) - gfields)
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown!r} for controller {name!r}, "
                         f"expected some of {sorted(gfields | extra | {'gains'})}")
    if gains is None:
        gains = spec.gains(**params)
    elif params:
        gains = dataclasses.replace(gains, **params)
    return spec.cls(reference, dt, u_max, gains=gains, **kw)
