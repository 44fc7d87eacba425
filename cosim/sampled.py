"""Implementation-faithful fast mode: the firmware's measurement and output
chain without the RTL.

``omnisopc sampled SCENARIO [--controller NAME] [--firmware c|python]
[--duration S] [--latency S|law|sample] [--velocity-tau S] [--seed N]
[--out DIR] [--validate] [--quiet]`` (or ``python -m cosim.sampled``)

What the controller sees and does at every control sample ``t_k = k T``
(``T = 1 / hardware.control_hz``), built as :mod:`firmware.app` builds it
(:func:`firmware.app.dead_reckoning`, :func:`cosim.run.firmware_controller`),
by the firmware the co-simulation runs: the C build in single precision by
default, the Python one in double with ``--firmware python``
(:func:`cosim.run.resolve_firmware`):

1. **Encoder counts**: ``n_i = floor(psi_i * counts_per_wheel_rev / 2 pi)``
   from the plant's wheel angle (an ideal x4 decoder; the initial phase of
   each wheel between two counts is drawn from ``seed`` as in
   :func:`cosim.run.run_case_cosim`).
2. **Pose** by :class:`firmware.odometry.Odometry` (midpoint dead reckoning of
   the count deltas, started from the case's start pose).
3. **Velocities** by :class:`firmware.odometry.VelocityEstimator` (``delta``:
   count delta / period, optional first-order low-pass ``velocity_tau``) and
   ``q' = P^-1(theta) V`` (:func:`firmware.odometry.pose_rate_from_wheels`).
4. **Controller** ``update`` (forward-Euler state update), as on the robot.
5. **Output**: each voltage is turned into the DAC request the driver writes
   (``floor(u / gain / lsb + 0.5)`` clamped to the 12-bit range,
   :meth:`firmware.drivers.dac.DAC.volts_to_value`), converted back to motor
   volts and clamped to the drive rails (``cosim.analog``).
6. **Latency**: the new voltages reach the motors ``latency`` after ``t_k``
   (default ``"law"``: the law's co-simulated release-to-DAC latency,
   :func:`law_latency`; ``"sample"``: one full period); until then the previous
   voltages hold.  The plant is integrated by RK4 (:func:`cosim.plant.step`,
   exact payload breakpoints) on ``[t_k, t_k + latency]`` and
   ``[t_k + latency, t_{k+1}]``.

Telemetry has the keys of the ideal mode (:mod:`cosim.ideal`) plus
``odo_pose``, ``odo_rate``, ``wheel_speed_est`` (what the controller was
given) and ``U_applied`` (motor volts after DAC and rails).  ``U`` is the
controller's (saturated, unquantised) output, as in the co-simulation's
firmware record, so :func:`cosim.metrics.compute_metrics` applies unchanged.

The run folder (default ``runs/<scenario>-<controller>-sampled/`` from the
command line; :class:`cosim.runner.RunFolder`) is that of the other modes.

Validated against the co-simulation (:func:`cosim.run.run_case_cosim`, model
backend) by :func:`validate`, which ``--validate`` runs on the first case
(see ``docs/controller.md`` for the figures). Steps 2-3 and the DAC request
of step 5 are tied to the firmware's sample for sample (tests/test_runner.py:
the QEP counts of a co-simulated run in, the firmware's pose, pose rate,
wheel speeds and DAC requests out, bit for bit).
"""

from __future__ import annotations

import argparse
import cProfile
import math
import random
import sys
from pathlib import Path

import numpy as np

from firmware.app import dead_reckoning
from firmware.control import Measurement

from . import plant as pl
from .ideal import _alloc, _record
from .args import UserError, check_seconds, nonneg_int, nonneg_seconds, or_word, out_folder, \
    seconds
from .metrics import run_metrics
from .run import FIRMWARES, case_config, firmware_controller, resolve_firmware, \
    run_case_cosim
from .runner import Progress, RunFolder, describe_error, gc_paused, profiled, write_json, \
    write_profile
from .scenario import CONTROLLER_NAMES, Scenario, ScenarioError, load_scenario

__all__ = ["DEFAULT_LATENCY", "law_latency", "SampledLoop", "run_case_sampled", "run_sampled", "validate"]

#: the output delay by default: the law's release-to-DAC latency on the
#: co-simulated SoPC (its registry ``latency_cycles`` at the scenario's clock)
DEFAULT_LATENCY = "law"


def law_latency(controller: str, clock_hz: int) -> float:
    """The co-simulated latency of ``controller`` (s): its registry
    ``latency_cycles`` at ``clock_hz``; 0 for a law that has none."""
    from firmware.control import REGISTRY
    spec = REGISTRY.get(controller)
    cyc = spec.latency_cycles if spec is not None else None
    return 0.0 if cyc is None else cyc / clock_hz


def check_latency(latency, T, controller: str | None = None, clock_hz: int | None = None) -> float:
    """``latency`` (s, ``"sample"``: ``T``, or ``"law"``: :func:`law_latency` of
    ``controller`` at ``clock_hz``) as a delay in ``[0, T]``, else UserError."""
    if latency == "sample":
        return T
    if latency == "law":
        latency = law_latency(controller, clock_hz)
    if isinstance(latency, bool) or not isinstance(latency, (int, float)) or \
            not 0.0 <= latency <= T:
        raise UserError(f"latency: expected a delay in [0, {T:g}] s, 'law' or 'sample', got "
                        f"{latency!r}")
    return float(latency)


def check_validate(sc: Scenario, duration: float):
    """:func:`validate` needs two control periods."""
    if round(duration * sc.hardware.control_hz) < 2:
        raise UserError(f"duration: expected at least 2 control periods to validate "
                        f"({2 / sc.hardware.control_hz:g} s), got {duration!r} s")


class SampledLoop:
    """The firmware's measurement/output chain around one controller.

    Parameters
    ----------
    sc : Scenario
    case : Case
    ctrl : Controller
        Built with ``dt = sc.hardware.dt``.
    latency : float, "law" or "sample"
        Delay from the sample to the new voltages at the motors, s (0 <= latency <= T);
        "law": the controller's co-simulated latency (:func:`law_latency`).
    velocity_tau : float
        Low-pass of the velocity estimator, s (0: off, the firmware default).
    seed : int
        Initial encoder phase.
    quantize : bool
        False: exact pose and pose rate, unquantised output (ideal-mode
        measurements with the latency kept) -- for ablations.

    The dead reckoning is the firmware's of the controller's kind: the C's
    for a :class:`firmware.c.CController`, the Python's (of the controller's
    precision) for a Python law.
    """

    def __init__(self, sc: Scenario, case, ctrl, *, latency=DEFAULT_LATENCY,
                 velocity_tau: float = 0.0, seed: int = 0, quantize: bool = True):
        hw = sc.hardware
        self.T = hw.dt
        self.latency = check_latency(latency, self.T, getattr(ctrl, "name", None), hw.clock_hz)
        self.sc, self.ctrl, self.quantize = sc, ctrl, bool(quantize)
        self.params = sc.plant
        self._step = pl.native(sc.plant).step     # pl.step, in C++ (bit-identical)
        cfg = case_config(sc, case, velocity_tau=velocity_tau)
        self.code = _code_of(ctrl)
        self.odo, self.vel, self._pose_rate = dead_reckoning(
            cfg, code=self.code, float32=bool(getattr(ctrl, "float32", False)))
        self.cpw = self.odo.params.counts_per_wheel_rev
        self.x = pl.initial_state(case.pose0, params=sc.plant)
        rng = random.Random(seed)
        self.x[6:9] = [rng.random() * 2 * np.pi / self.cpw for _ in range(3)]
        self.odo.reset(case.pose0, self._counts())
        self.gain = hw.u_max / hw.dac_vref
        self.lsb = hw.dac_vref / (1 << (hw.dac_bits - 1))
        self.lo, self.hi = -(1 << (hw.dac_bits - 1)), (1 << (hw.dac_bits - 1)) - 1
        self.u_max = hw.u_max
        self.U_now = np.zeros(3)
        self.t = 0.0
        self.k = 0

    def _counts(self):
        return [math.floor(p * self.cpw / (2 * math.pi)) for p in self.x[6:9]]

    def measure(self) -> Measurement:
        """What the controller is given now (from the plant's wheel angles)."""
        if not self.quantize:
            return Measurement(self.x[0:3].copy(), self.x[3:6].copy(), pl.wheel_speed(self.x))
        return self.measure_counts(self._counts())

    def measure_counts(self, counts) -> Measurement:
        """Steps 2-3 of the module docstring on the QEP positions ``counts``: the
        firmware's control task (:mod:`firmware.app`) does the same calls in the
        same order on its snapshot (tests/test_runner.py ties the two sample
        for sample on a co-simulated run)."""
        pose = self.odo.update(counts)
        V = self.vel.update(self.odo.last_delta)
        rate = self._pose_rate(pose[2], V, self.sc.plant.L)
        return Measurement(np.array(pose), np.array(rate), np.array(V))

    def dac_values(self, U) -> list:
        """The signed DAC requests the firmware's driver writes for the motor
        voltages ``U`` (:meth:`firmware.drivers.dac.DAC.write_volts`)."""
        return [min(max(math.floor(float(u) / self.gain / self.lsb + 0.5), self.lo), self.hi)
                for u in U]

    def applied(self, U) -> np.ndarray:
        """Motor volts after the DAC and the drive rails."""
        if not self.quantize:
            return np.clip(np.asarray(U, float), -self.u_max, self.u_max)
        out = np.empty(3)
        for i, v in enumerate(self.dac_values(U)):
            out[i] = min(max(v * self.lsb * self.gain, -self.u_max), self.u_max)
        return out

    def step(self):
        """One control period; returns ``(t_k, x_k, meas, out, U_applied)``."""
        t, x = self.t, self.x.copy()
        meas = self.measure()
        out = self.ctrl.update(meas, t)
        Ua = self.applied(out.U)
        d = self.latency
        xx = self.x
        if d > 0:
            xx = self._step(xx, self.U_now, t, d)
        if d < self.T:
            xx = self._step(xx, Ua, t + d, self.T - d)
        self.x = xx
        self.U_now = Ua
        self.k += 1
        self.t = self.k * self.T
        return t, x, meas, out, Ua


def _code_of(ctrl) -> str:
    """``"c"`` for a controller the C firmware computes, else ``"python"``."""
    from firmware.c import CController
    return "c" if isinstance(ctrl, CController) else "python"


#: telemetry beyond the ideal mode's (:func:`cosim.ideal._alloc`)
_KEYS3 = ("odo_pose", "odo_rate", "wheel_speed_est", "U_applied")


def run_case_sampled(sc: Scenario, case, controller: str, duration: float, *,
                     latency=DEFAULT_LATENCY, velocity_tau: float = 0.0, seed: int = 0,
                     quantize: bool = True, params: dict | None = None, progress=None,
                     sink=None, firmware=None, profile=None) -> dict:
    """Run one case in sampled mode; return its telemetry.

    ``params`` overrides controller parameters (``make_controller`` keywords).
    ``firmware``: as the co-simulation's (:func:`cosim.run.resolve_firmware`;
    None: the C where it has the law).
    ``sink`` (a list) receives ``(telemetry, done)`` up front, ``done[0]`` the
    number of samples recorded, so that a caller can save a partial run.
    ``profile``: a :class:`cProfile.Profile` enabled around the loop.
    """
    dt = sc.hardware.dt
    n = int(round(duration / dt))
    kw = sc.controller_params(controller)
    kw.update(params or {})
    ctrl = firmware_controller(resolve_firmware(firmware, controller), controller,
                               case.reference, dt, sc.hardware.u_max, kw)
    loop = SampledLoop(sc, case, ctrl, latency=latency, velocity_tau=velocity_tau, seed=seed,
                       quantize=quantize)
    tel = _alloc(n)
    tel.update({k: np.full((n, 3), np.nan) for k in _KEYS3})
    done = [0]
    if sink is not None:
        sink += [tel, done]
    ref_at = case.reference.at_scalar      # reference.at(t).pose without the arrays
    with gc_paused(), profiled(profile):
        for k in range(n):
            t, x, meas, out, Ua = loop.step()
            _record(tel, k, t, x, out)
            tel["ref_pose"][k] = ref_at(t)[3]
            tel["odo_pose"][k] = meas.pose
            tel["odo_rate"][k] = meas.pose_rate
            tel["wheel_speed_est"][k] = meas.wheel_speed
            tel["U_applied"][k] = Ua
            done[0] = k + 1
            if progress and k % 100 == 0:
                progress(t, duration)
    return tel


def run_sampled(scenario: Scenario | str, controller: str | None = None, *, duration=None,
                out=None, latency=DEFAULT_LATENCY, velocity_tau: float = 0.0, seed: int = 0,
                quantize: bool = True, params: dict | None = None, cases=None,
                progress: bool = True, firmware=None, profile=False) -> dict:
    """Run a scenario (all or the selected cases) in sampled mode.

    Returns the metrics dict (as :func:`cosim.ideal.run_ideal`'s
    ``metrics.json``, with ``provenance``) with the telemetry under
    ``"telemetry"``; writes the run folder (:class:`cosim.runner.RunFolder`:
    ``scenario.toml``, ``metrics.json``, ``telemetry.npz``) to ``out`` if given.
    ``profile``: the loops run under cProfile; the summary is the result's
    ``"profile"``, and ``out`` (if given) gets ``profile.txt`` and
    ``profile.pstats``.
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    controller = controller or sc.controller
    if controller not in CONTROLLER_NAMES:
        raise ScenarioError(f"controller {controller!r}, expected one of {list(CONTROLLER_NAMES)}")
    duration = sc.duration if duration is None else check_seconds(duration)
    velocity_tau = check_seconds(velocity_tau, "velocity_tau", zero=True)
    check_latency(latency, sc.hardware.dt, controller, sc.hardware.clock_hz)
    firmware = resolve_firmware(firmware, controller)
    sel = list(sc.cases) if cases is None else [sc.cases[i] for i in cases]
    labels = [c.label or "main" for c in sel]
    head = {"scenario": sc.name, "controller": controller, "mode": "sampled",
            "latency": latency, "velocity_tau": velocity_tau, "duration": duration,
            "seed": seed, "u_max": sc.hardware.u_max, "steady_from": sc.steady_from,
            "cases": labels}
    options = {"mode": "sampled", "controller": controller, "duration": duration,
               "latency": latency, "velocity_tau": velocity_tau, "seed": seed,
               "quantize": bool(quantize), "params": dict(params or {}),
               "control_hz": sc.hardware.control_hz, "cases": labels,
               "control_code": firmware}
    head["control_code"] = firmware
    folder = RunFolder(out, head, sc.raw.get("_text", ""), options)
    tels = []
    error = None
    prof = cProfile.Profile() if profile else None
    try:
        for i, c in enumerate(sel):
            prog = Progress(f"{sc.name}/{controller} sampled"
                            + (f" {c.label} ({i + 1}/{len(sel)})" if c.label else ""),
                            duration, enabled=progress)
            sink: list = []
            try:
                tels.append(run_case_sampled(sc, c, controller, duration, latency=latency,
                                             velocity_tau=velocity_tau, seed=seed + i,
                                             quantize=quantize, params=params,
                                             progress=prog if prog.active else None,
                                             sink=sink, firmware=firmware, profile=prof))
            except BaseException:
                if sink:
                    tel, done = sink
                    tels.append({k: v[:done[0]] for k, v in tel.items()})
                raise
            finally:
                prog.done()
    except BaseException as e:  # noqa: BLE001 - re-raised after saving
        error = describe_error(e)
        raise
    finally:
        m, _ = run_metrics(tels, labels, sc.hardware.u_max, sc.steady_from)
        m = folder.finish(m, tels, labels, error)
    m["telemetry"] = tels
    if prof is not None:
        m["profile"] = write_profile(prof, out)
    return m


def _window_metrics(tel, u_max, t_from=0.0):
    from .metrics import errors
    t = np.asarray(tel["t"])
    sel = t >= t_from
    pe, he = errors(tel)
    U = np.asarray(tel["U"])[sel]
    return {"rms_pos_err": float(np.sqrt(np.mean(pe[sel] ** 2))),
            "max_pos_err": float(np.max(pe[sel])),
            "rms_heading_err": float(np.sqrt(np.mean(he[sel] ** 2))),
            "peak_abs_U": float(np.max(np.abs(U))),
            "rms_U": float(np.sqrt(np.mean(U ** 2))),
            "rail_hit_fraction": float(np.mean(np.any(
                np.abs(np.asarray(tel["U_demand"])[sel]) >= u_max, axis=1))),
            "final_est": [None if math.isnan(v) else float(v) for v in np.asarray(tel["est"])[-1]]}


def validate(sc: Scenario | str, controller: str, duration: float = 2.0, *, seed: int = 0,
             case: int = 0, latency=DEFAULT_LATENCY, velocity_tau: float = 0.0,
             cosim_tel: dict | None = None, sampled_tel: dict | None = None,
             firmware=None) -> dict:
    """Sampled mode vs the co-simulation (model backend) on one case, both
    with ``firmware`` (:func:`cosim.run.resolve_firmware`).

    Returns both sets of window metrics, and the RMS and max over the window
    of the difference of the true positions (m) and of the commanded voltages
    ``U`` (V) sample by sample. ``cosim_tel`` / ``sampled_tel``: telemetry
    already computed (with the same case, duration and seed). ``omnisopc
    sampled --validate`` calls it on the first case of its run.
    """
    sc = sc if isinstance(sc, Scenario) else load_scenario(sc)
    check_validate(sc, duration)
    if not 0 <= case < len(sc.cases):
        raise ScenarioError(f"case {case!r}, expected 0..{len(sc.cases) - 1}")
    firmware = resolve_firmware(firmware, controller)
    if cosim_tel is None:
        cosim_tel, _ = run_case_cosim(sc, sc.cases[case], controller, duration, backend="model",
                                      seed=seed, firmware=firmware)
    st = sampled_tel if sampled_tel is not None else run_case_sampled(
        sc, sc.cases[case], controller, duration, latency=latency, velocity_tau=velocity_tau,
        seed=seed, firmware=firmware)
    n = min(len(st["t"]), len(cosim_tel["t"]))
    # cosim truth row k is at the end of period k; sampled row k at its start
    xs = np.asarray(st["x"])[1:n]
    xc = np.asarray(cosim_tel["x"])[:n - 1]
    dp = np.hypot(xs[:, 0] - xc[:, 0], xs[:, 1] - xc[:, 1])
    du = np.abs(np.asarray(st["U"])[:n] - np.asarray(cosim_tel["U"])[:n])
    return {"case": case, "duration": duration, "samples": n,
            "sampled": _window_metrics(st, sc.hardware.u_max),
            "cosim": _window_metrics(cosim_tel, sc.hardware.u_max),
            "pos_diff_rms": float(np.sqrt(np.mean(dp ** 2))), "pos_diff_max": float(dp.max()),
            "U_diff_rms": float(np.sqrt(np.mean(du ** 2))), "U_diff_max": float(du.max())}


def _arguments(p):
    p.add_argument("scenario", help="scenario path or shipped name (e.g. archimedes)")
    p.add_argument("--controller", choices=CONTROLLER_NAMES, default=None,
                   help="controller (default: the scenario's)")
    p.add_argument("--firmware", choices=FIRMWARES, default=None,
                   help="the firmware's chain: its C build (single precision) or the Python "
                        "one (double) (default: the C for a law it has, as the co-simulation)")
    p.add_argument("--duration", type=seconds, default=None, help="simulated time, s")
    p.add_argument("--latency", type=or_word(or_word(nonneg_seconds, "sample", "sample"),
                                              "law", "law"),
                   default=DEFAULT_LATENCY,
                   help="computation latency, s, 'sample' or 'law' (default: law, the "
                        "law's co-simulated release-to-DAC latency)")
    p.add_argument("--velocity-tau", type=nonneg_seconds, default=0.0,
                   help="low-pass time constant of the velocity estimate, s")
    p.add_argument("--seed", type=nonneg_int, default=0, help="seed (encoder phases)")
    p.add_argument("--out", type=out_folder, default=None,
                   help="run folder (default: runs/<scenario>-<controller>-sampled)")
    p.add_argument("--validate", action="store_true",
                   help="also co-simulate the first case (model backend, same duration and "
                        "seed) and record the sample-by-sample difference under "
                        "'validation' in metrics.json")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--profile", action="store_true",
                   help="run the loop under cProfile: where the host's time goes, by part, "
                        "into the run folder's profile.txt and profile.pstats")
    return p


def _run(a) -> int:
    sc = load_scenario(a.scenario)
    controller = a.controller or sc.controller
    out = a.out or Path("runs") / f"{sc.name}-{controller}-sampled"
    if a.validate:       # its minimum length, checked before the run
        check_validate(sc, sc.duration if a.duration is None else a.duration)
    firmware = resolve_firmware(a.firmware, controller)
    m = run_sampled(sc, controller, duration=a.duration, out=out, latency=a.latency,
                    velocity_tau=a.velocity_tau, seed=a.seed, progress=not a.quiet,
                    firmware=firmware, profile=a.profile)
    tels = m.pop("telemetry")
    summary = m.pop("profile", None)
    s = m["steady"]
    line = (f"{out}: {m['scenario']}/{m['controller']} sampled: steady rms {s['rms_pos_err']} "
            f"m, max {s['max_pos_err']} m, peak |U| {m['peak_abs_U']:.1f} V, rail-hit "
            f"{m['rail_hit_fraction']:.3f}, est {m['final_m_hat']}, {m['final_J_hat']}, "
            f"{m['final_c_hat']}, wall {m['wall_time_s']:.1f} s")
    if a.validate:
        v = validate(sc, controller, m["duration"], seed=a.seed, latency=a.latency,
                     velocity_tau=a.velocity_tau, sampled_tel=tels[0], firmware=firmware)
        m["validation"] = v
        write_json(Path(out) / "metrics.json", m)
        line += (f"; vs co-simulation (case 0, {v['samples']} samples): position diff rms "
                 f"{v['pos_diff_rms']:.3g} m, max {v['pos_diff_max']:.3g} m, U diff rms "
                 f"{v['U_diff_rms']:.3g} V, max {v['U_diff_max']:.3g} V")
    print(line)
    if summary is not None:
        print(f"{summary}\n(every function: {out}/profile.txt, profile.pstats)")
    return 0


def add_parser(subparsers):
    """Register ``omnisopc sampled``."""
    p = subparsers.add_parser("sampled", help="implementation-faithful fast mode (quantised "
                                              "encoders, odometry, 12-bit DAC, rails, latency)",
                              description=__doc__.split("\n\n")[0])
    _arguments(p)
    p.set_defaults(func=_run)
    return p


def main(argv=None) -> int:
    """``python -m cosim.sampled ...`` = ``omnisopc sampled ...``."""
    from .cli import main as cli_main
    return cli_main(["sampled", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
