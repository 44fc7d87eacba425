"""Scenarios: TOML files -> validated frozen dataclasses.

A scenario names the robot, the reference, the start pose, the controllers'
gains and every open choice of the paper, and the hardware the co-simulation
will model.  Shipped scenarios live in ``cosim/scenarios/*.toml`` and are
found by name (``load_scenario("limacon")``).

Every key is checked: an unknown key, a wrong type or an out-of-range value
raises :class:`ScenarioError` whose message starts with the key path, e.g.::

    controller.adaptive.k1: expected 3 numbers > 0, got [1, 1]
    plant.mass: unknown key, expected one of ['J', 'L', ...]

Layout (all SI units; defaults are the paper's values)::

    [scenario]       name, description, duration (s), controller, comparison
    [plant]          L, R, m, J, alpha, beta, friction_w, friction_t,
                     friction_model, friction_v_eps, slip, mu_traction,
                     wheel_mass, slip_stiffness
    [[plant.payload]] t (s), m (kg), J (kg m^2, optional)
    [[plant.stall]]  t (s), wheel (1..3): the wheel locks at t (needs slip = true)
    [initial]        r (m), phi (rad, or "goal"), theta (rad)
    [reference]      kind = limacon | rose | archimedes | point, and its
                     parameters a, b, k, phi0, phi_rate, theta, r, phi
    [controller.model]     alpha, beta, L the controllers assume (ModelParams)
    [controller.wheel_pi]  WheelPIGains fields (both baselines)
    [controller.<name>]    for every registered controller (firmware.control.REGISTRY:
                           adaptive, polar, cartesian, improved): the fields of its
                           gains dataclass + float32
    [hardware]       clock_hz (FPGA clock), control_hz (controller rate)
    [hardware.encoder] counts_per_rev (quadrature counts per motor rev),
                     gear_ratio (motor revs per wheel rev)
    [hardware.dac]   bits, vref (V, DAC full scale)
    [hardware.drive] u_max (V): the amplifier rail = the voltage limit of
                     every controller
    [hardware.qep]   tdm: the time-multiplexed QEP block (hdl.qep_tdm; false: a
                     datapath per channel, hdl.qep)
    [metrics]        steady_from (s): start of the "steady" metrics window
    [link]           enabled (the PC link's firmware task, docs/pc_link.md; also on
                     with ``omnisopc run --listen`` / ``--replay``), timeout_ms (no
                     valid frame for that long while commanded over the link: safe
                     stop), ramp_ms (the stop ramp to 0 V)

The ``[controller.*]`` tables are derived from the gains dataclasses (their
fields' metadata, :mod:`firmware.control.params`): the same checks, defaults
and "expected" texts as in Python, with TOML's types (a vector is a list).

For ``kind = "point"``, ``reference.phi`` may be a list of goal angles
(point stabilisation to several goals, paper 5.2.2); the scenario then has one
case per goal, and ``initial.phi = "goal"`` starts each case at the goal's
polar angle.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, Callable

from firmware import trajectory as tr
from hdl.spec import qep as qep_spec
from firmware.control import REGISTRY, SHARED_SECTIONS, ModelParams, controller_spec
from firmware.control.params import toml_checks

from hdl.spec.dac import BITS as DAC_BITS

from .args import UserError
from .plant import PayloadEvent, PlantParams, WheelStall

__all__ = ["ScenarioError", "Scenario", "HardwareConfig", "Case", "load_scenario",
           "scenario_names", "parse_scenario", "scenario_from_text", "with_rates", "QEP_BLOCKS",
           "key_path",
           "CONTROLLER_NAMES"]

#: the registered controllers, in registry order (firmware.control.REGISTRY)
CONTROLLER_NAMES = tuple(REGISTRY)


class ScenarioError(UserError):
    """A scenario file is invalid; the message names the key path."""


# --------------------------------------------------------------------------
# a small schema language
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class _F:
    """One key: ``check(value) -> converted`` or raise ``ValueError(expected)``."""
    check: Callable[[Any], Any]
    default: Any = None
    required: bool = False


def _finite(v) -> bool:
    """``v`` is an int or a float (not a bool), finite as a float."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:                  # an integer too large for a float
        return False


def _num(pred=lambda v: True, what="a number"):
    def check(v):
        if not _finite(v) or not pred(v):
            raise ValueError(what)
        return float(v)
    return check


def _int(pred=lambda v: True, what="an integer"):
    def check(v):
        if isinstance(v, bool) or not isinstance(v, int) or not pred(v):
            raise ValueError(what)
        return v
    return check


def _choice(*options):
    def check(v):
        if v not in options:
            raise ValueError(f"one of {list(options)!r}")
        return v
    return check


def _bool(v):
    if not isinstance(v, bool):
        raise ValueError("true or false")
    return v


def _str(v):
    if not isinstance(v, str):
        raise ValueError("a string")
    return v


POS = _num(lambda v: v > 0, "a number > 0")
NONNEG = _num(lambda v: v >= 0, "a number >= 0")
ANY = _num()

_P = PlantParams()


def _gains_table(cls, *extra) -> dict:
    """The schema of a ``[controller.*]`` table from a gains dataclass."""
    out = {k: _F(check, default) for k, (check, default) in toml_checks(cls).items()}
    for k in extra:
        out[k] = _F(_bool, False)
    return out


def _controller_schema() -> dict:
    out = {name: _gains_table(cls) for name, cls in SHARED_SECTIONS.items()}
    for name, spec in REGISTRY.items():
        out[name] = _gains_table(spec.gains, "float32")
    return out


_PAYLOAD = {"t": _F(NONNEG, required=True), "m": _F(POS, required=True), "J": _F(POS)}
_STALL = {"t": _F(NONNEG, required=True),
          "wheel": _F(_int(lambda v: v in (1, 2, 3), "1, 2 or 3"), required=True)}

_SCHEMA: dict = {
    "scenario": {
        "name": _F(_str, required=True),
        "description": _F(_str, ""),
        "duration": _F(POS, required=True),
        "controller": _F(_choice(*CONTROLLER_NAMES), "adaptive"),
        "comparison": _F(_choice(*CONTROLLER_NAMES), None),
    },
    "plant": {
        "L": _F(POS, _P.L), "R": _F(POS, _P.R), "m": _F(POS, _P.m), "J": _F(POS, _P.J),
        "alpha": _F(POS, _P.alpha), "beta": _F(NONNEG, _P.beta),
        "friction_w": _F(NONNEG, _P.friction_w), "friction_t": _F(NONNEG, _P.friction_t),
        "friction_model": _F(_choice("tanh", "coulomb"), _P.friction_model),
        "friction_v_eps": _F(POS, _P.friction_v_eps),
        "slip": _F(_bool, _P.slip), "mu_traction": _F(POS, _P.mu_traction),
        "wheel_mass": _F(POS, _P.wheel_mass), "slip_stiffness": _F(POS, _P.slip_stiffness),
        "payload": [_PAYLOAD],
        "stall": [_STALL],
    },
    "initial": {
        "r": _F(POS, required=True),
        "phi": _F(lambda v: v if v == "goal" else _num(what='a number or "goal"')(v), 0.0),
        "theta": _F(ANY, 0.0),
    },
    "reference": {
        "kind": _F(_choice("limacon", "rose", "archimedes", "point"), required=True),
        "a": _F(ANY), "b": _F(ANY), "k": _F(POS),
        "phi0": _F(ANY, 0.0), "phi_rate": _F(ANY, 0.2), "theta": _F(ANY, 0.0),
        "r": _F(POS),
        "phi": _F(lambda v: _vec_any(v) if isinstance(v, list) else ANY(v)),
    },
    "controller": _controller_schema(),
    "hardware": {
        "clock_hz": _F(_int(lambda v: v > 0, "an integer > 0"), 50_000_000),
        "control_hz": _F(_int(lambda v: 0 < v <= 100_000, "an integer in 1..100000"), 1000),
        "encoder": {
            "counts_per_rev": _F(_int(lambda v: v > 0, "an integer > 0"), 2000),
            "gear_ratio": _F(POS, 20.0),
        },
        "dac": {"bits": _F(_int(lambda v: 1 <= v <= 24, "an integer in 1..24"), DAC_BITS),
                "vref": _F(POS, 10.0)},
        "drive": {"u_max": _F(POS, 24.0)},
        "qep": {"tdm": _F(_bool, False)},
    },
    "metrics": {"steady_from": _F(NONNEG, 20.0)},
    "link": {"enabled": _F(_bool, False), "timeout_ms": _F(POS, 500.0),
             "ramp_ms": _F(POS, 200.0)},
}


def _vec_any(v):
    if not v or not all(_finite(a) for a in v):
        raise ValueError("a number or a non-empty list of numbers")
    return tuple(float(a) for a in v)


def _validate(data: Any, schema: dict, path: str) -> dict:
    if not isinstance(data, dict):
        raise ScenarioError(f"{path or '<root>'}: expected a table, got {data!r}")
    for key in data:
        if key not in schema:
            raise ScenarioError(f"{key_path(path, key)}: unknown key, expected one of "
                                f"{sorted(schema)}")
    out = {}
    for key, spec in schema.items():
        p = key_path(path, key)
        if isinstance(spec, dict):
            out[key] = _validate(data.get(key, {}), spec, p)
        elif isinstance(spec, list):
            items = data.get(key, [])
            if not isinstance(items, list):
                raise ScenarioError(f"{p}: expected an array of tables, got {items!r}")
            out[key] = [_validate(it, spec[0], key_path(p, i)) for i, it in enumerate(items)]
        elif key in data:
            try:
                out[key] = spec.check(data[key])
            except ValueError as e:
                raise ScenarioError(f"{p}: expected {e}, got {data[key]!r}") from None
        elif spec.required:
            raise ScenarioError(f"{p}: missing required key")
        else:
            out[key] = spec.default
    return out


def key_path(path: str, key) -> str:
    """The path of ``key`` in the table at ``path`` as messages name it
    (``plant.m``; an array item ``plant.payload[0]``); a key that is not a bare
    TOML key is quoted as in TOML (``plant."a b"``), so a message is one line."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    if not re.fullmatch(r"[A-Za-z0-9_-]+", key):
        key = json.dumps(key)
    return f"{path}.{key}" if path else key


# --------------------------------------------------------------------------
# the validated scenario
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class HardwareConfig:
    """What the co-simulation will model (validated now, used later).

    Attributes
    ----------
    clock_hz : int
        FPGA clock, Hz (simulated time unit, DESIGN.md decision 1).
    control_hz : int
        Controller sample rate, Hz; must divide ``clock_hz``.
    counts_per_rev : int
        Quadrature counts per motor-shaft revolution (open choice: 2000 =
        500 lines x 4).
    gear_ratio : float
        Motor revolutions per wheel revolution (open choice: 20).
    dac_bits : int
        DAC resolution (AD7541: 12).
    dac_vref : float
        DAC full-scale voltage, V (bipolar, +-vref).
    u_max : float
        Amplifier rail, V: the voltage limit of every controller.
    qep_tdm : bool
        The time-multiplexed QEP block (``hdl.sopc.SoPCConfig.qep_tdm``).
    """
    clock_hz: int
    control_hz: int
    counts_per_rev: int
    gear_ratio: float
    dac_bits: int
    dac_vref: float
    u_max: float
    qep_tdm: bool = False

    def sopc(self):
        """The SoPC this hardware is (:class:`hdl.sopc.SoPCConfig`)."""
        from hdl.spec.soc import SoPCConfig
        return SoPCConfig(clock_hz=self.clock_hz, qep_tdm=self.qep_tdm)

    @property
    def dt(self) -> float:
        """Controller sample period, s."""
        return 1.0 / self.control_hz

    @property
    def cycles_per_sample(self) -> int:
        return self.clock_hz // self.control_hz


@dataclass(frozen=True)
class Case:
    """One run of a scenario: a label, the reference and the start pose."""
    label: str
    reference: tr.PolarTrajectory
    pose0: tuple[float, float, float]


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.  ``raw`` keeps the validated tables (with
    defaults filled in) for reports."""
    name: str
    description: str
    duration: float
    controller: str
    comparison: str | None
    plant: PlantParams
    cases: tuple[Case, ...]
    model: ModelParams
    gains: dict = field(repr=False)
    hardware: HardwareConfig = None
    steady_from: float = 20.0
    link: dict = field(default_factory=dict)
    source: str = ""
    raw: dict = field(default_factory=dict, repr=False)

    def controller_params(self, name: str) -> dict:
        """Keyword parameters for ``make_controller(name, ...)``: the table's
        gains and ``float32``, and the controller's shared sections as objects
        (``model``: :attr:`model`)."""
        if name not in CONTROLLER_NAMES:
            raise ScenarioError(f"controller {name!r}, expected one of {list(CONTROLLER_NAMES)}")
        g = self.gains
        kw = dict(g[name])
        for sec in controller_spec(name).shared:
            kw[sec] = self.model if sec == "model" else SHARED_SECTIONS[sec](**g[sec])
        return kw


def _reference(ref: dict) -> list[tuple[str, tr.PolarTrajectory]]:
    kind = ref["kind"]

    def need(*keys):
        for k in keys:
            if ref[k] is None:
                raise ScenarioError(f"reference.{k}: missing required key for reference.kind = "
                                    f"{kind!r}")
    tl = dict(phi_rate=ref["phi_rate"], phi0=ref["phi0"], theta=ref["theta"])
    if kind == "limacon":
        need("a", "b")
        return [("", tr.limacon(ref["a"], ref["b"], **tl))]
    if kind == "rose":
        need("a", "b", "k")
        return [("", tr.rose(ref["a"], ref["b"], ref["k"], **tl))]
    if kind == "archimedes":
        need("a", "b")
        return [("", tr.archimedes(ref["a"], ref["b"], **tl))]
    need("r", "phi")
    phis = ref["phi"] if isinstance(ref["phi"], tuple) else (ref["phi"],)
    out = []
    for i, ph in enumerate(phis):
        label = f"goal{i}" if len(phis) > 1 else ""
        out.append((label, tr.fixed_point(ref["r"], ph, ref["theta"])))
    return out


def parse_scenario(data: dict, source: str = "<dict>") -> Scenario:
    """Validate a parsed TOML document."""
    v = _validate(data, _SCHEMA, "")
    sc, pl, ini, hw = v["scenario"], v["plant"], v["initial"], v["hardware"]
    payload = tuple(PayloadEvent(e["t"], e["m"], e["J"]) for e in pl.pop("payload"))
    times = [e.t for e in payload]
    if times != sorted(times):
        raise ScenarioError(f"plant.payload: expected events sorted by t, got times {times!r}")
    stall = tuple(WheelStall(e["t"], e["wheel"]) for e in pl.pop("stall"))
    if stall and not pl["slip"]:
        raise ScenarioError("plant.stall: expected plant.slip = true (a locked wheel slides "
                            "on the ground), got slip = false")
    plant = PlantParams(payload=payload, stall=stall, **pl)
    _check_rates(hw["clock_hz"], hw["control_hz"])
    hardware = HardwareConfig(hw["clock_hz"], hw["control_hz"], hw["encoder"]["counts_per_rev"],
                              hw["encoder"]["gear_ratio"], hw["dac"]["bits"], hw["dac"]["vref"],
                              hw["drive"]["u_max"], hw["qep"]["tdm"])
    cases = []
    for label, ref in _reference(v["reference"]):
        phi0 = ini["phi"]
        if phi0 == "goal":
            if v["reference"]["kind"] != "point":
                raise ScenarioError('initial.phi: expected a number ("goal" only with '
                                    f'reference.kind = "point"), got {phi0!r}')
            phi0 = float(ref.at(0.0).Zd[1])
        r0 = ini["r"]
        cases.append(Case(label, ref, (r0 * math.cos(phi0), r0 * math.sin(phi0), ini["theta"])))
    ctl = v["controller"]
    # each table builds its dataclass once now, for the checks across fields
    tables = [(n, c) for n, c in SHARED_SECTIONS.items()] + \
        [(n, s.gains) for n, s in REGISTRY.items()]
    for name, cls in tables:
        try:
            obj = cls(**{k: x for k, x in ctl[name].items() if k != "float32"})
        except ValueError as e:
            raise ScenarioError(f"controller.{name}: {e}") from None
        if name == "model":
            model = obj
    gains = {n: dict(ctl[n]) for n in ctl if n != "model"}
    if sc["duration"] <= 0:
        raise ScenarioError(f"scenario.duration: expected > 0, got {sc['duration']!r}")
    return Scenario(name=sc["name"], description=sc["description"], duration=sc["duration"],
                    controller=sc["controller"], comparison=sc["comparison"], plant=plant,
                    cases=tuple(cases), model=model, gains=gains, hardware=hardware,
                    steady_from=v["metrics"]["steady_from"], link=dict(v["link"]),
                    source=source, raw=v)


def _check_rates(clock_hz, control_hz):
    if clock_hz % control_hz:
        raise ScenarioError(f"hardware.control_hz: expected a divisor of hardware.clock_hz "
                            f"({clock_hz}), got {control_hz!r}")


#: the QEP blocks by name (``--qep``): ``hardware.qep.tdm``
QEP_BLOCKS = qep_spec.BLOCKS


def with_rates(sc: Scenario, clock_hz=None, control_hz=None, qep=None) -> HardwareConfig:
    """The scenario's hardware with ``hardware.clock_hz`` / ``hardware.control_hz``
    and the QEP block (``qep``: a name of :data:`QEP_BLOCKS`) replaced (None:
    kept), checked as in a scenario file."""
    hw = sc.hardware
    new = {}
    for key, v in (("clock_hz", clock_hz), ("control_hz", control_hz)):
        if v is not None:
            try:
                new[key] = _SCHEMA["hardware"][key].check(v)
            except ValueError as e:
                raise ScenarioError(f"hardware.{key}: expected {e}, got {v!r}") from None
    if qep is not None:
        if qep not in QEP_BLOCKS:
            raise ScenarioError(f"qep {qep!r}: expected one of {sorted(QEP_BLOCKS)}")
        new["qep_tdm"] = QEP_BLOCKS[qep]
    hw = replace(hw, **new)
    _check_rates(hw.clock_hz, hw.control_hz)
    return hw


def scenario_names() -> list[str]:
    """Names of the shipped scenarios."""
    d = resources.files("cosim") / "scenarios"
    return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a scenario from a path or the name of a shipped scenario.

    Raises
    ------
    ScenarioError
        Unknown name, unreadable TOML or invalid content.
    """
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if p.is_dir():
            raise ScenarioError(f"scenario {str(p)!r} is a folder, expected a scenario file "
                                f"(.toml) or one of {scenario_names()}")
        if not p.is_file():
            raise ScenarioError(f"scenario file {str(p)!r} not found")
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise ScenarioError(f"scenario file {str(p)!r}: expected a readable UTF-8 TOML "
                                f"file, got {type(e).__name__}: {e}") from None
        source = str(p)
    else:
        res = resources.files("cosim") / "scenarios" / f"{name_or_path}.toml"
        if not res.is_file():
            raise ScenarioError(f"scenario {str(name_or_path)!r} not found, expected a path or "
                                f"one of {scenario_names()}")
        text = res.read_text(encoding="utf-8")
        source = str(res)
    return scenario_from_text(text, source)


def scenario_from_text(text: str, source: str = "<text>") -> Scenario:
    """Parse and validate a scenario file's text (``raw["_text"]`` keeps it)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{source}: invalid TOML: {e}") from None
    sc = parse_scenario(data, source)
    object.__setattr__(sc, "raw", {**sc.raw, "_text": text})
    return sc
