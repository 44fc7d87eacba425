"""The fault-injection campaign: ``omnisopc faults`` (issue 19).

Every fault of :data:`FAULTS` (the one table: the CLI's help, the campaign,
``docs/faults.md`` and the tests read it) is injected at ``--at`` seconds into
a co-simulated run of the campaign scenario, with the firmware's fault
reactions on (:attr:`firmware.app.AppConfig.supervise`, :data:`APP_CONFIG`);
the same run without the fault is the baseline. Where each fault enters:

* encoder pins: the engine's fault stage (``cosim/csrc/engine/faults.hpp``)
  between the encoder model and the hardware: what the QEP IP's pins see;
* drive: the same stage at the DAC board / amplifier (a stuck converter, a lost
  latch strobe, a dead or saturated amplifier);
* mechanics: the plant's own models (the slip model, a payload event);
* firmware: the Python firmware (a control job charged extra cycles, a task
  that hangs or raises, a masked timer interrupt, a read of an unmapped
  address through the HAL).

Each fault names what must catch it and within what time, what the firmware
must then do, and the pass criterion; :func:`judge` measures all of it on the
run (nothing is assumed): the detection cycle the firmware recorded, the
reaction it took, the largest tracking error after the injection, the
distance the robot travelled after the reaction, and the motor voltages the
amplifiers actually gave (the engine's voltage log).

Output (``--out``, default ``runs/faults``): ``faults.md`` and ``faults.json``
(the table: fault, detected by, latency, reaction, max error, stop distance,
pass/fail), one ``<fault>.png`` per fault; :func:`summary_markdown` is the
summary the paper report includes. ``--backend verilator`` adds the RTL check:
one fault's first milliseconds on the Verilated RTL and on the model, every
telemetry array equal.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _engine
from .args import UserError, names, nonneg_int, out_folder, seconds

__all__ = ["Fault", "FAULTS", "FAULT_NAMES", "GROUPS", "APP_CONFIG", "CampaignConfig",
           "run_fault", "judge", "run_campaign", "rtl_check", "table_markdown",
           "summary_markdown", "matrix_markdown", "add_parser"]

# --- the engine's fault kinds (cosim/csrc/engine/faults.hpp) ------------------------------
_K = _engine.FAULT_CONSTANTS
XOR, FORCE0, FORCE1, HOLD, DROP = (_K[k] for k in ("XOR", "FORCE0", "FORCE1", "HOLD", "DROP"))
DEAD, SATURATED, STUCK, NO_STROBE = (_K[k] for k in ("DEAD", "SATURATED", "STUCK", "NO_STROBE"))
PORT_A, PORT_B, PORT_INDEX = (_K[k] for k in ("PORT_A", "PORT_B", "PORT_INDEX"))
#: the wheel the single-channel faults hit (channel 0 = wheel 1)
CHANNEL = 0

#: the firmware's fault reactions as the campaign runs them (AppConfig fields):
#: QEP stall watchdog after 50 ms without an edge, drive plausibility 60 V for 150 ms
APP_CONFIG = dict(supervise=True, qep_watchdog_periods=50, v_max=2.0, stall_volts=60.0,
                  stall_periods=150, perr_limit=200)


@dataclass(frozen=True)
class Fault:
    """One row of the fault matrix.

    Attributes
    ----------
    name, group : str
        Identifier (CLI, file names) and one of :data:`GROUPS`.
    what : str
        What is injected, in words.
    detect : str
        The flag, IRQ, watchdog or check that must catch it (``"-"``: nothing
        need, the fault is tolerated).
    signal : str or None
        Which record of the firmware report gives the detection cycle
        (:data:`_SIGNALS`); None for a tolerated fault.
    latency_ms : float or None
        Bound on the detection latency after the injection, ms.
    reaction : str
        ``"tolerate"`` (no reaction needed: bounded error), ``"reject"``
        (samples rejected), ``"count"`` (counted, the loop goes on), ``"stop"``
        (the supervisor stops the robot: 0 V) or ``"hw-stop"`` (the safety
        watchdog zeroes the DAC).
    reaction_text : str
    pins, drive : tuple
        Engine fault stage entries, relative to the injection cycle:
        ``(kind, port, mask, offset, cycles or None (to the end), every, count,
        spacing)`` (a train of ``count`` pulses) and
        ``(kind, channel, offset, cycles or None, volts or None (the rail))``.
    firmware : str or None
        Firmware fault: ``overrun``, ``stall``, ``crash``, ``missed_tick``, ``unmapped``.
    plant : dict
        Scenario overrides (dotted keys) of a mechanics fault; a value may be a
        function ``(scenario, at) -> value`` of the loaded scenario and the
        injection time (s).
    max_error_m : float
        Tolerated faults: the largest tracking error after the injection may
        exceed the baseline's by at most this much (m).
    controllable : bool
        False when the failed part is outside the firmware's reach (a driven
        channel it cannot switch off): the stop distance is then reported,
        not judged.
    """
    name: str
    group: str
    what: str
    detect: str
    signal: str | None
    latency_ms: float | None
    reaction: str
    reaction_text: str
    pins: tuple = ()
    drive: tuple = ()
    firmware: str | None = None
    plant: dict = field(default_factory=dict)
    max_error_m: float = 0.02
    controllable: bool = True


GROUPS = ("encoder", "mechanics", "drive", "firmware")
_MS = 50_000          # cycles per ms at the campaign's 50 MHz (checked in run_fault)


def _pulses(kind, port, n, width, spacing, mask=1 << CHANNEL):
    """``n`` pulses of ``width`` cycles, ``spacing`` cycles apart (one stage entry)."""
    return ((kind, port, mask, 0, width, 1, n, spacing),)


def _bursts(n, spacing):
    """Contact bounce: ``n`` bursts of five toggles of 1..4 cycles on A."""
    burst = ((0, 2), (5, 3), (9, 1), (20, 4), (26, 2))
    return tuple((XOR, PORT_A, 1 << CHANNEL, o, w, 1, n, spacing) for o, w in burst)


def _level(kind, port, cycles=None, every=1):
    """A level on wheel 1's ``port`` for ``cycles`` (None: to the end)."""
    return (kind, port, 1 << CHANNEL, 0, cycles, every, 1, 0)


_PERR = "QEP phase error: perr flag, IRQ, ISR"
_STALL = "drive plausibility: abs(U - k V) > stall_volts for stall_periods (control task)"
_TOL = "tolerated: bounded error"
_REJ = "the sample's counts rejected (the wheel's last motion kept)"
_STOP = "supervisor stops the robot: 0 V on every motor"

FAULTS: tuple[Fault, ...] = (
    # -- encoder (wheel 1's channel) --------------------------------------------------------
    Fault("glitch_short", "encoder", "20 pulses of 1 cycle on A (shorter than the 2-sample "
          "filter), 1 ms apart", "- (the QEP glitch filter removes them)", None, None,
          "tolerate", "none needed: the decoder never sees them",
          pins=_pulses(XOR, PORT_A, 20, 1, _MS), max_error_m=0.0),
    Fault("glitch_long", "encoder", "20 pulses of 8 cycles on A (longer than the filter), "
          "1 ms apart", "- (a legal back-and-forth: +1 then -1 count)", None, None,
          "tolerate", _TOL, pins=_pulses(XOR, PORT_A, 20, 8, _MS)),
    Fault("bounce", "encoder", "contact bounce: 10 bursts of 5 toggles (1-4 cycles) on A, "
          "10 ms apart", "- (filtered, or an even number of legal toggles)", None, None,
          "tolerate", _TOL, pins=_bursts(10, 10 * _MS)),
    Fault("missed_pulses", "encoder", "every 200th quadrature transition of wheel 1 lost "
          "for 100 ms (the first about 3 ms in)", _PERR, "perr", 10.0, "reject", _REJ,
          pins=(_level(DROP, PORT_A, 100 * _MS, 200),)),
    Fault("ab_together", "encoder", "A and B of wheel 1 inverted together, 10 pulses of 10 "
          "cycles 1 ms apart", _PERR, "perr", 1.0, "reject", _REJ,
          pins=_pulses(XOR, PORT_A, 10, 10, _MS) + _pulses(XOR, PORT_B, 10, 10, _MS)),
    Fault("index_jitter", "encoder", "10 spurious index pulses of 20 cycles, 5 ms apart",
          "- (dead reckoning does not use the index)", None, None, "tolerate", _TOL,
          pins=_pulses(XOR, PORT_INDEX, 10, 20, 5 * _MS), max_error_m=0.0),
    Fault("index_loss", "encoder", "index line of wheel 1 stuck low from the injection on",
          "- (dead reckoning does not use the index)", None, None, "tolerate", _TOL,
          pins=(_level(FORCE0, PORT_INDEX),), max_error_m=0.0),
    Fault("wire_a", "encoder", "broken wire: A of wheel 1 pulled high from the injection on",
          _STALL, "implausible", 400.0, "stop", _STOP,
          pins=(_level(FORCE1, PORT_A),)),
    Fault("wire_b", "encoder", "broken wire: B of wheel 1 pulled low from the injection on",
          _STALL, "implausible", 400.0, "stop", _STOP,
          pins=(_level(FORCE0, PORT_B),)),
    Fault("wire_ab", "encoder", "broken cable: A and B of wheel 1 pulled low",
          "QEP stall watchdog (wd flag, IRQ) after qep_watchdog_periods", "qep_watchdog",
          60.0, "stop", _STOP, pins=(_level(FORCE0, PORT_A), _level(FORCE0, PORT_B))),
    # -- mechanics --------------------------------------------------------------------------
    Fault("slip", "mechanics", "wheel slip: the plant's traction-limited slip model with "
          "mu = 0.3 (whole run: the plant's slip model has no time switch)",
          "- (not observable: three wheels, three degrees of freedom, no redundancy)", None,
          None, "tolerate", "none possible: dead reckoning drifts, bounded over the run",
          plant={"plant.slip": True, "plant.mu_traction": 0.3}, max_error_m=0.25),
    Fault("payload_step", "mechanics", "payload step to 100 kg (beyond the improved law's "
          "m_bounds of 20..80 kg)", "- (the adaptation saturates at its bound)", None, None,
          "tolerate", "degrade: m_hat held at its bound, tracking goes on", max_error_m=0.05,
          plant={"plant.payload": lambda sc, at: [dict(t=e.t, m=e.m) for e in sc.plant.payload
                                                  if e.t < at] + [dict(t=at, m=100.0)]}),
    Fault("stalled_wheel", "mechanics", "wheel 1 locks (a jammed gearbox): its rotor stops "
          "at once and stays stopped, the robot drags over it (the plant's slip model, "
          "mu 0.6, whole run)", "QEP stall watchdog (wd flag, IRQ) after "
          "qep_watchdog_periods", "qep_watchdog", 60.0, "stop", _STOP,
          plant={"plant.slip": True,
                 "plant.stall": lambda sc, at: [dict(t=at, wheel=CHANNEL + 1)]}),
    # -- drive (wheel 1's channel) ----------------------------------------------------------
    Fault("dac_stuck", "drive", "wheel 1's converter code stuck from the injection on",
          _STALL, "implausible", 1500.0, "stop",
          _STOP + " (wheel 1 keeps its stuck voltage)",
          drive=((STUCK, CHANNEL, 0, None, None),), controllable=False),
    Fault("lost_strobe", "drive", "latch strobe (ldac) lost for 10 ms (10 updates)",
          "- (the loop absorbs 10 ms of held voltages)", None, None, "tolerate", _TOL,
          drive=((NO_STROBE, CHANNEL, 0, 10 * _MS, None),)),
    Fault("amp_dead", "drive", "wheel 1's amplifier dead (0 V) from the injection on",
          _STALL, "implausible", 400.0, "stop", _STOP,
          drive=((DEAD, CHANNEL, 0, None, None),)),
    Fault("amp_saturated", "drive", "wheel 1's amplifier saturated at its rail",
          "drive plausibility or wheel speed above v_max (control task)", "implausible",
          300.0, "stop",
          _STOP + " (wheel 1 stays at its rail)",
          drive=((SATURATED, CHANNEL, 0, None, None),), controllable=False),
    # -- firmware ---------------------------------------------------------------------------
    Fault("overrun", "firmware", "10 control jobs take 1.5 periods each",
          "ISR: release skipped while the job runs (EV_OVERRUN)", "overrun", 2.0, "count",
          "the release is skipped and counted; the loop goes on", firmware="overrun"),
    Fault("task_stall", "firmware", "the control task hangs (a job that never ends)",
          "safety watchdog (no kick without control progress)", "watchdog", 12.0, "hw-stop",
          "the watchdog's fault forces the DAC to 0 V (hardware)", firmware="stall"),
    Fault("task_crash", "firmware", "an exception in the control task",
          "the control task's guard (EV_CRASH); safety watchdog as backup", "crash", 1.0,
          "stop", _STOP + "; the watchdog trips too", firmware="crash"),
    Fault("missed_tick", "firmware", "the timer IRQ masked for 1.5 periods: a tick lost",
          "release interval check (control task)", "late", 3.0, "count",
          "counted; that sample's wheel speeds taken over the real interval",
          firmware="missed_tick"),
    Fault("unmapped_access", "firmware", "the control task reads an unmapped address",
          "bus DECODEERROR -> BusError in the HAL -> the task's guard", "crash", 1.0, "stop",
          _STOP + "; the watchdog trips too", firmware="unmapped"),
)
FAULT_NAMES = tuple(f.name for f in FAULTS)
_BY_NAME = {f.name: f for f in FAULTS}

#: where the detection cycle of each ``Fault.signal`` is in the firmware report
_SIGNALS = {
    "perr": "QEP phase-error IRQ (ISR)",
    "qep_watchdog": "QEP watchdog IRQ (ISR)",
    "implausible": "plausibility check (control task)",
    "overrun": "overrun (timer ISR)",
    "watchdog": "safety watchdog fault (IRQ)",
    "crash": "control task guard",
    "late": "late release (control task)",
}


@dataclass(frozen=True)
class CampaignConfig:
    """The runs of the campaign: scenario, controller, injection time and length."""
    scenario: str = "limacon"
    controller: str = "improved"
    at: float = 7.0
    duration: float = 10.0
    seed: int = 0


# ------------------------------------------------------------------------------ injection

class _Injector:
    """Arms one fault in a co-simulated run (``cosim.run.run_case_cosim(inject=)``)."""

    def __init__(self, fault: Fault | None, at_cycle: int, rail: float):
        self.fault, self.at, self.rail = fault, at_cycle, rail
        self.side = self.app = self.hal = None
        self.masked_until = None
        self.done = False
        #: the true plant state after every control period (the firmware's
        #: telemetry ends when its control task does)
        self.t, self.x = [], []

    def arm(self, side, app, hal):
        self.side, self.app, self.hal = side, app, hal
        f = self.fault
        if f is None:
            return
        end = lambda off, n: (1 << 62) if n is None else self.at + off + n   # noqa: E731
        if f.pins or f.drive:
            side.set_faults(
                [(k, p, m, self.at + off, end(off, n), ev, cnt, sp)
                 for k, p, m, off, n, ev, cnt, sp in f.pins],
                [(k, ch, self.at + off, end(off, n), self.rail if v is None else v)
                 for k, ch, off, n, v in f.drive])
        if f.firmware in ("overrun", "stall", "crash", "unmapped"):
            app.ctrl = _FaultyController(app.ctrl, f.firmware, self)

    def period(self, t):
        self.t.append(t)
        self.x.append(self.side.state_now())
        f = self.fault
        if f is None or f.firmware != "missed_tick":
            return
        app, now = self.app, self.side.now()
        if not self.done and now >= self.at:
            # the next timer IRQ finds the line masked: its tick is lost
            app.intc.disable(app._irq_timer)     # noqa: SLF001 - the fault is that write
            self.masked_until = now + app.cfg.period_cycles + app.cfg.period_cycles // 2
            self.done = True
        elif self.masked_until is not None and now >= self.masked_until:
            app.intc.enable(app._irq_timer)      # noqa: SLF001
            self.masked_until = None


class _FaultyController:
    """The control law with a firmware fault from the injection cycle on."""

    def __init__(self, inner, kind, inj):
        self._inner, self._kind, self._inj, self._jobs = inner, kind, inj, 0
        self.dt = inner.dt
        self.name = getattr(inner, "name", None)

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def update(self, meas, t):
        out = self._inner.update(meas, t)
        inj = self._inj
        if inj.side.now() < inj.at:
            return out
        app = inj.app
        if self._kind == "overrun" and self._jobs < 10:
            self._jobs += 1
            app.meter.cycles(app.cfg.period_cycles * 3 // 2)
        elif self._kind == "stall" and not self._jobs:
            self._jobs = 1
            app.meter.cycles(1 << 40)            # a job that never ends
        elif self._kind == "crash":
            raise RuntimeError("injected fault in the control law")
        elif self._kind == "unmapped":
            inj.hal.IORD_32DIRECT(_unmapped(inj.hal.mm), 0)
        return out


def _unmapped(mm) -> int:
    """The first word address above every peripheral window."""
    top = max(p.base + p.span for p in mm.peripherals)
    if top >= 1 << mm.addr_width:
        raise RuntimeError("the memory map has no unmapped address above its windows")
    return top


# ------------------------------------------------------------------------------ one run

def _scenario(cfg: CampaignConfig, fault: Fault | None):
    from .scenario import load_scenario
    from .sweep import scenario_with
    sc = load_scenario(cfg.scenario)
    over = {k: v(sc, cfg.at) if callable(v) else v
            for k, v in (fault.plant.items() if fault is not None else ())}
    return scenario_with(sc.raw["_text"], over, cfg.scenario) if over else sc


def run_fault(fault: Fault | None, cfg: CampaignConfig = CampaignConfig(), *,
              backend="model", duration=None, progress=None) -> dict:
    """Co-simulate ``fault`` (None: the baseline); return the raw record.
    ``progress``: a :class:`cosim.runner.Progress` (or None)."""
    from .run import run_case_cosim
    sc = _scenario(cfg, fault)
    hw = sc.hardware
    if hw.clock_hz // 1000 != _MS:
        raise UserError(f"faults: the campaign's fault timings are in 50 MHz cycles, the "
                        f"scenario's clock is {hw.clock_hz} Hz")
    at = int(round(cfg.at * hw.clock_hz))
    inj = _Injector(fault, at, float(hw.u_max))
    tel, rep = run_case_cosim(sc, sc.cases[0], cfg.controller, duration or cfg.duration,
                              backend=backend, seed=cfg.seed, app_config=APP_CONFIG,
                              inject=inj, progress=progress)
    side = inj.side
    ref_at = sc.cases[0].reference.at_scalar
    tt, xx = np.asarray(inj.t), np.asarray(inj.x).reshape(-1, 12)
    ref = np.array([ref_at(t)[3] for t in tt]).reshape(-1, 3)
    return {"fault": fault.name if fault else None, "tel": tel, "report": rep,
            "truth_err": np.hypot(xx[:, 0] - ref[:, 0], xx[:, 1] - ref[:, 1]),
            "volts": np.asarray(side.voltage_log(), dtype=float).reshape(-1, 4),
            "truth_t": tt, "truth_x": xx,
            "stage": side.fault_stats(), "at_cycle": at, "clock_hz": hw.clock_hz,
            "u_max": float(hw.u_max), "plant": sc.plant}


# ------------------------------------------------------------------------------ verdict

def _detection(rep: dict, signal: str, at: int):
    """The first cycle at or after ``at`` the firmware recorded for ``signal``."""
    sup = rep.get("supervisor", {})
    if signal == "perr":
        return min((c for c, _ in sup.get("perr_log", []) if c >= at), default=None)
    if signal == "late":
        return min((c for c, _ in sup.get("late_log", []) if c >= at), default=None)
    if signal == "overrun":
        return min((c for c, _ in rep.get("overrun_log", []) if c >= at), default=None)
    if signal == "watchdog":
        return sup.get("watchdog_irq")
    rec = sup.get(signal)
    return rec[0] if rec else None


def _path_after(t, x, t0) -> float:
    """Distance the true robot travelled after time ``t0``, m."""
    xy = x[np.searchsorted(t, t0):, :2]
    return float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0


def judge(fault: Fault, run: dict, base: dict) -> dict:
    """The verdict of one faulted run against the baseline (module docstring)."""
    rep, clk, at = run["report"], run["clock_hz"], run["at_cycle"]
    t_at = at / clk
    # the true position against the reference after every period (the firmware's
    # telemetry ends with its control task)
    after = run["truth_t"] >= t_at
    b_after = base["truth_t"] >= t_at
    max_err = float(np.max(run["truth_err"][after])) if after.any() else float("nan")
    base_err = float(np.max(base["truth_err"][b_after])) if b_after.any() else 0.0
    checks, notes = [], []
    # detection
    latency_ms = None
    if fault.signal is not None:
        det = _detection(rep, fault.signal, at)
        if det is not None:
            latency_ms = (det - at) * 1e3 / clk
        checks.append(("detected", det is not None and latency_ms <= fault.latency_ms))
        if det is None:
            notes.append(f"not detected by {_SIGNALS[fault.signal]}")
        elif latency_ms > fault.latency_ms:
            notes.append(f"detected after {latency_ms:.2f} ms > {fault.latency_ms} ms")
    sup = rep.get("supervisor", {})
    stopped = sup.get("stopped")
    # reaction
    stop_cycle = None
    if fault.reaction == "reject":
        checks.append(("rejected", sup.get("rejected_samples", 0) > 0))
    elif fault.reaction == "count":
        n = sup.get("late_releases", 0) if fault.signal == "late" else rep.get("overruns", 0)
        checks.append(("counted", n > 0))
    elif fault.reaction == "stop":
        checks.append(("stopped", stopped is not None))
        stop_cycle = stopped[0] if stopped else None
    elif fault.reaction == "hw-stop":
        stop_cycle = sup.get("watchdog_irq")
        checks.append(("watchdog", stop_cycle is not None))
    if fault.reaction in ("tolerate", "reject", "count"):
        if stopped is not None:
            notes.append(f"stopped: {stopped[1]}")
        checks.append(("running", stopped is None))
        ok = max_err <= base_err + fault.max_error_m + 1e-12
        checks.append(("error", ok))
        if not ok:
            notes.append(f"max error {max_err:.4f} m > baseline {base_err:.4f} + "
                         f"{fault.max_error_m} m")
    # stop distance, residual speed and voltages after the reaction
    stop_m = v_react = bound_m = None
    volts_after = None
    if stop_cycle is not None:
        t_s = stop_cycle / clk
        tt, xx = run["truth_t"], run["truth_x"]
        stop_m = _path_after(tt, xx, t_s)
        k = min(np.searchsorted(tt, t_s), len(tt) - 1)
        v_react = float(np.hypot(*xx[k, 3:5]))
        p = run["plant"]
        m_max = max([p.m] + [e.m for e in p.payload])
        bound_m = v_react * m_max / (1.5 * p.beta) + 0.05
        v = run["volts"]
        late = v[v[:, 0] > stop_cycle + 2 * clk // 1000]
        volts_after = float(np.max(np.abs(late[:, 1:]))) if len(late) else 0.0
        v_end = float(np.hypot(*xx[-1, 3:5]))
        if fault.controllable:
            checks.append(("stop distance", stop_m <= bound_m))
            checks.append(("at rest", v_end < 0.01))
            checks.append(("0 V", volts_after <= 0.5))
            if stop_m > bound_m:
                notes.append(f"travelled {stop_m:.3f} m > {bound_m:.3f} m after the stop")
            if v_end >= 0.01:
                notes.append(f"still moving at {v_end:.3f} m/s at the end")
        else:
            notes.append(f"the failed channel stays driven ({volts_after:.1f} V): outside "
                         f"the firmware's reach, stop distance not judged")
    elif fault.reaction in ("stop", "hw-stop"):
        notes.append("no stop")
    # no runaway: no applied voltage beyond the rail (any fault), nothing above
    # the baseline's peak for the tolerated ones
    v = run["volts"]
    peak = float(np.max(np.abs(v[v[:, 0] >= at][:, 1:]))) if (v[:, 0] >= at).any() else 0.0
    if fault.controllable and fault.reaction in ("tolerate", "reject", "count"):
        checks.append(("voltage", peak < run["u_max"]))
    passed = all(ok for _, ok in checks)
    return {
        "fault": fault.name, "group": fault.group, "detected_by": fault.detect,
        "latency_ms": latency_ms, "latency_bound_ms": fault.latency_ms,
        "reaction": fault.reaction_text, "max_error_m": max_err, "baseline_max_error_m": base_err,
        "stop_distance_m": stop_m, "stop_bound_m": bound_m, "speed_at_stop_m_s": v_react,
        "volts_after_stop": volts_after, "peak_volts_after_injection": peak,
        "stopped": stopped, "rejected_samples": sup.get("rejected_samples", 0),
        "phase_errors": rep.get("phase_errors"), "overruns": rep.get("overruns"),
        "late_releases": sup.get("late_releases", 0), "crash": sup.get("crash"),
        "watchdog_fault": rep.get("watchdog_fault"), "watchdog_irq": sup.get("watchdog_irq"),
        "pin_stage": run["stage"],
        "checks": {n: bool(ok) for n, ok in checks}, "notes": notes, "pass": passed,
    }


# ------------------------------------------------------------------------------ output

def _fmt(v, spec=".3f", none="-"):
    return none if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def table_markdown(rows: list[dict]) -> str:
    """The verdict table (fault, detected by, latency, reaction, max error, stop
    distance, pass/fail)."""
    out = ["| fault | detected by | latency (bound), ms | reaction | max error, m "
           "(baseline) | stop distance, m (bound) | verdict |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        lat = "-" if r["latency_bound_ms"] is None else \
            f"{_fmt(r['latency_ms'], '.2f', 'none')} (≤ {r['latency_bound_ms']:g})"
        stop = "-" if r["stop_distance_m"] is None else \
            f"{r['stop_distance_m']:.3f} (≤ {_fmt(r['stop_bound_m'])})"
        verdict = "PASS" if r["pass"] else "FAIL"
        if r["notes"]:
            verdict += ": " + "; ".join(r["notes"])
        out.append(f"| `{r['fault']}` | {r['detected_by']} | {lat} | {r['reaction']} | "
                   f"{_fmt(r['max_error_m'], '.4f')} ({_fmt(r['baseline_max_error_m'], '.4f')}) "
                   f"| {stop} | {verdict} |")
    return "\n".join(out) + "\n"


def summary_markdown(folder) -> str:
    """A paragraph and the table of a campaign folder's ``faults.json``, for the
    paper report (empty string when there is none)."""
    import json
    path = Path(folder) / "faults.json"
    if not path.exists():
        return ""
    d = json.loads(path.read_text())
    rows = d["faults"]
    n_pass = sum(r["pass"] for r in rows)
    c = d["config"]
    return (f"Fault campaign (`omnisopc faults`, {c['scenario']} / {c['controller']}, "
            f"{c['backend']} backend, each fault injected at {c['at']} s of a "
            f"{c['duration']} s run): {n_pass} of {len(rows)} faults pass.\n\n"
            + table_markdown(rows))


def matrix_markdown() -> str:
    """The fault matrix of :data:`FAULTS` (``docs/faults.md``)."""
    out = ["| group | fault | injected | must be caught by | latency bound | reaction | "
           "pass criterion |", "|---|---|---|---|---|---|---|"]
    for f in FAULTS:
        if f.reaction in ("stop", "hw-stop"):
            crit = "stopped; distance after the stop ≤ v·m/(1.5β) + 5 cm; at rest; ≤ 0.5 V"
            if not f.controllable:
                crit = "detected and stop commanded (the failed channel stays driven: " \
                       "distance reported, not judged)"
        else:
            crit = (f"running; max error ≤ baseline + {f.max_error_m:g} m; "
                    f"abs(U) below the rail")
            if f.reaction == "reject":
                crit = "samples rejected; " + crit
            if f.reaction == "count":
                crit = "counted; " + crit
        lat = "-" if f.latency_ms is None else f"{f.latency_ms:g} ms"
        out.append(f"| {f.group} | `{f.name}` | {f.what} | {f.detect} | {lat} | "
                   f"{f.reaction_text} | {crit} |")
    return "\n".join(out) + "\n"


def _plot(fault: Fault, run: dict, base: dict, row: dict, path: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    btel, clk = base["tel"], run["clock_hz"]
    t_at = run["at_cycle"] / clk
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    ax[0].plot(btel["ref_pose"][:, 0], btel["ref_pose"][:, 1], "k:", lw=0.8, label="reference")
    ax[0].plot(base["truth_x"][:, 0], base["truth_x"][:, 1], color="0.6", label="baseline")
    ax[0].plot(run["truth_x"][:, 0], run["truth_x"][:, 1], "C3", label=fault.name)
    ax[0].set(xlabel="x, m", ylabel="y, m", title="path")
    ax[0].axis("equal")
    ax[0].legend(fontsize=8)
    ax[1].plot(base["truth_t"], base["truth_err"], color="0.6", label="baseline")
    ax[1].plot(run["truth_t"], run["truth_err"], "C3", label=fault.name)
    ax[1].set(xlabel="t, s", ylabel="position error, m", title="tracking error")
    v = run["volts"]
    for i in range(3):
        ax[2].step(v[:, 0] / clk, v[:, i + 1], where="post", lw=0.8, label=f"U{i + 1}")
    ax[2].set(xlabel="t, s", ylabel="V", title="motor voltages (applied)")
    ax[2].legend(fontsize=8)
    for a in ax[1:]:
        a.axvline(t_at, color="k", ls="--", lw=0.8)
        if row["stopped"]:
            a.axvline(row["stopped"][0] / clk, color="C2", ls="--", lw=0.8)
        elif row["watchdog_irq"]:
            a.axvline(row["watchdog_irq"] / clk, color="C2", ls="--", lw=0.8)
    fig.suptitle(f"{fault.name}: {'PASS' if row['pass'] else 'FAIL'} "
                 f"(dashed: injection, green: stop)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ------------------------------------------------------------------------------ campaign

def rtl_check(fault_name="ab_together", *, window=0.02, at=0.005, backend="verilator",
              scenario="limacon", controller="improved") -> dict:
    """The same faulted window on ``backend`` and on the model: every telemetry
    array and the firmware's fault records must be equal."""
    f = _BY_NAME[fault_name]
    cfg = CampaignConfig(scenario=scenario, controller=controller, at=at, duration=window)
    runs = {b: run_fault(f, cfg, backend=b) for b in ("model", backend)}
    a, b = runs["model"], runs[backend]
    diff = [k for k in a["tel"] if not np.array_equal(a["tel"][k], b["tel"][k], equal_nan=True)]
    keys = ("supervisor", "phase_errors", "qep_flag_counts", "overruns", "watchdog_fault")
    diff += [k for k in keys if a["report"].get(k) != b["report"].get(k)]
    if not np.array_equal(a["volts"], b["volts"]):
        diff.append("voltage_log")
    return {"fault": fault_name, "backend": backend, "window_s": window, "at_s": at,
            "equal": not diff, "differences": diff,
            "phase_errors": a["report"]["phase_errors"],
            "rejected_samples": a["report"]["supervisor"]["rejected_samples"]}


def run_campaign(faults=FAULT_NAMES, cfg: CampaignConfig = CampaignConfig(), *, out=None,
                 plots=True, rtl=None, progress=True) -> dict:
    """Run ``faults`` (names) and the baseline; write the run folder; return its JSON."""
    from .runner import Progress, RunFolder, write_json
    bad = [n for n in faults if n not in _BY_NAME]
    if bad or not faults:
        raise UserError(f"faults: expected names from {list(FAULT_NAMES)}, got {list(faults)!r}")
    if not (0 < cfg.at < cfg.duration):
        raise UserError(f"--at: expected 0 < at < duration ({cfg.duration} s), got {cfg.at!r}")
    out_dir = Path(out) if out else Path("runs") / "faults"
    opts = {"faults": list(faults), "scenario": cfg.scenario, "controller": cfg.controller,
            "at": cfg.at, "duration": cfg.duration, "seed": cfg.seed, "rtl": rtl}
    folder = RunFolder(out_dir, {"mode": "faults", **opts}, "", opts)

    def say(text):
        if progress:
            print(text, file=sys.stderr, flush=True)

    def bar(label):
        p = Progress(f"faults: {label}", cfg.duration, enabled=progress)
        return p, (p if p.active else None)

    t0 = time.perf_counter()
    say(f"faults: baseline ({cfg.scenario}/{cfg.controller}, {cfg.duration} s)")
    p, cb = bar("baseline")
    base = run_fault(None, cfg, progress=cb)
    p.done()
    rows = []
    for i, name in enumerate(faults):
        f = _BY_NAME[name]
        say(f"faults: [{i + 1}/{len(faults)}] {name} ({time.perf_counter() - t0:.0f} s)")
        p, cb = bar(name)
        try:
            run = run_fault(f, cfg, progress=cb)
        finally:
            p.done()
        row = judge(f, run, base)
        rows.append(row)
        say(f"faults:   {'PASS' if row['pass'] else 'FAIL'}"
            + (f" ({'; '.join(row['notes'])})" if row["notes"] else ""))
        if plots:
            _plot(f, run, base, row, out_dir / f"{name}.png")
    result = {"config": {"scenario": cfg.scenario, "controller": cfg.controller,
                         "at": cfg.at, "duration": cfg.duration, "seed": cfg.seed,
                         "backend": "model", "app_config": APP_CONFIG},
              "faults": rows, "passed": sum(r["pass"] for r in rows), "total": len(rows)}
    if rtl:
        say(f"faults: RTL check of ab_together on {rtl}")
        result["rtl_check"] = rtl_check(backend=rtl, scenario=cfg.scenario,
                                        controller=cfg.controller)
    (out_dir / "faults.md").write_text(
        f"# Fault campaign\n\n{summary_markdown_from(result)}", encoding="utf-8")
    write_json(out_dir / "faults.json", result)
    folder.finish({"passed": result["passed"], "total": result["total"]}, [], [])
    return result


def summary_markdown_from(result: dict) -> str:
    text = table_markdown(result["faults"])
    rc = result.get("rtl_check")
    if rc:
        text += (f"\nRTL check: `{rc['fault']}` over the first {rc['window_s'] * 1e3:g} ms "
                 f"(injected at {rc['at_s'] * 1e3:g} ms) on {rc['backend']} and on the model: "
                 + ("every telemetry array, the fault records and the voltage log equal."
                    if rc["equal"] else f"DIFFERENT: {rc['differences']}") + "\n")
    return text


def _cmd(args) -> int:
    cfg = CampaignConfig(scenario=args.scenario, controller=args.controller, at=args.at,
                         duration=args.duration, seed=args.seed)
    res = run_campaign(args.faults, cfg, out=args.out, plots=not args.no_plots,
                       rtl=None if args.backend == "model" else args.backend,
                       progress=not args.quiet)
    print(summary_markdown_from(res), end="")
    print(f"{res['passed']} of {res['total']} faults pass")
    return 0 if res["passed"] == res["total"] or not args.strict else 1


def add_parser(subparsers):
    from .scenario import CONTROLLER_NAMES
    lines = "\n".join(f"  {f.name:16s} {f.group:9s} {f.what}" for f in FAULTS)
    p = subparsers.add_parser("faults", help="fault-injection campaign with a verdict per fault",
                              description=__doc__ + "\nFaults:\n" + lines,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--faults", type=names(FAULT_NAMES, "faults"), default=FAULT_NAMES,
                   help="comma-separated faults (default: all)")
    p.add_argument("--scenario", default=CampaignConfig.scenario,
                   help="scenario (default: limacon)")
    p.add_argument("--controller", choices=CONTROLLER_NAMES, default=CampaignConfig.controller,
                   help="controller (default: improved)")
    p.add_argument("--at", type=seconds, default=CampaignConfig.at,
                   help="injection time, s (default 7: the tracking has settled)")
    p.add_argument("--duration", type=seconds, default=CampaignConfig.duration,
                   help="simulated time of each run, s (default 10)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="seed (encoder phases)")
    p.add_argument("--backend", choices=("model", "verilator", "pysim"), default="model",
                   help="model: the campaign; verilator/pysim: also the RTL check of one "
                        "fault's first 20 ms on that backend against the model")
    p.add_argument("--out", type=out_folder, default=None, help="run folder (runs/faults)")
    p.add_argument("--no-plots", action="store_true", help="no PNG per fault")
    p.add_argument("--strict", action="store_true", help="exit 1 unless every fault passes")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=_cmd)
    return p
