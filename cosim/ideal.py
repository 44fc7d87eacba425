"""Ideal (no-hardware) mode: controller + plant, no encoders, DAC or bus.

``omnisopc ideal SCENARIO [--controller NAME] [--duration S] [--out DIR]
[--continuous] [--float32] [--quiet]``

Sampled mode (default): the controller runs at ``hardware.control_hz`` on the
exact plant state (measured pose, pose rate and wheel rim speeds = true
values); its saturated output is held (ZOH) while the plant is integrated by
RK4 (:func:`cosim.plant.step`, exact breakpoints at payload events) over one
sample period.  ``--continuous``: the continuous-time law, with the
controller's internal state (estimates, integrators) integrated together with
the plant by :func:`scipy.integrate.solve_ivp` (restarted at payload events);
telemetry is sampled on the same grid.

Output folder (default ``runs/<scenario>-<controller>-ideal/``, ``-ideal-ct``
for ``--continuous``; :class:`cosim.runner.RunFolder`): ``scenario.toml``
(copy), ``metrics.json`` (with ``provenance``), ``telemetry.npz`` (arrays
with a leading case axis, see :mod:`cosim.metrics`, and their units in
``signals``), and PNG plots.  ``metrics.json`` is written first with
``"complete": false`` and rewritten at the end; an interrupted run
(Ctrl-C, exception) leaves its partial telemetry, ``"complete": false`` and
the ``"error"``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from firmware.control import Measurement, make_controller

from . import plant as pl
from .args import check_seconds, out_folder, seconds
from .metrics import run_metrics
from .runner import Progress, RunFolder, describe_error
from .scenario import CONTROLLER_NAMES, Scenario, ScenarioError, load_scenario

__all__ = ["RunResult", "run_case", "run_ideal", "add_parser"]


@dataclass
class RunResult:
    """Outcome of :func:`run_ideal`."""
    out_dir: Path
    metrics: dict
    telemetry: list = field(default_factory=list)


def _alloc(n: int) -> dict:
    z3 = lambda: np.full((n, 3), np.nan)  # noqa: E731
    return {"t": np.full(n, np.nan), "x": np.full((n, pl.N_STATES), np.nan), "U": z3(),
            "U_demand": z3(), "est": z3(), "ref_pose": z3(), "Zd": z3(), "Ze": z3(),
            "eta": z3(), "v_cmd": z3()}


def _record(tel, k, t, x, out):
    d = out.diag
    tel["t"][k] = t
    tel["x"][k] = x
    tel["U"][k] = out.U
    tel["U_demand"][k] = out.U_demand
    tel["est"][k] = (d.m_hat, d.J_hat, d.c_hat)
    tel["ref_pose"][k] = d.ref_pose
    tel["Zd"][k] = d.Zd
    tel["Ze"][k] = d.Ze
    tel["eta"][k] = d.eta
    tel["v_cmd"][k] = d.v_cmd


def _trim(tel, n):
    return {k: v[:n] for k, v in tel.items()}


def _meas(x):
    return Measurement(x[0:3], x[3:6], pl.wheel_speed(x))


def run_case(sc: Scenario, case, controller: str, duration: float, *, continuous=False,
             float32=None, progress=None, sink=None) -> dict:
    """Run one case; return its telemetry (trimmed to the samples done).

    ``sink`` (a list) receives the telemetry dict up front, so that a caller
    can save a partial run if this function is interrupted.
    """
    dt = sc.hardware.dt
    n = int(round(duration / dt))
    kw = sc.controller_params(controller)
    if float32 is not None:
        kw["float32"] = float32
    ctrl = make_controller(controller, case.reference, dt, sc.hardware.u_max, **kw)
    x = pl.initial_state(case.pose0, params=sc.plant)
    tel = _alloc(n)
    tel["n"] = 0
    if sink is not None:
        sink.append(tel)
    if not continuous:
        step = pl.native(sc.plant).step
        for k in range(n):
            t = k * dt
            out = ctrl.update(_meas(x), t)
            _record(tel, k, t, x, out)
            tel["n"] = k + 1
            x = step(x, out.U, t, dt)
            if progress:
                progress(t, duration)
    else:
        y = np.concatenate([x, np.asarray(ctrl.state, dtype=float)])
        grid = np.arange(n) * dt
        cuts = [0.0] + [b for b in sc.plant.breakpoints if 0.0 < b < duration] + [duration]
        k0 = 0
        f = pl.native(sc.plant).f
        for a, b in zip(cuts[:-1], cuts[1:]):

            def rhs(t, yy, _a=a):
                xx, cs = yy[:pl.N_STATES], yy[pl.N_STATES:]
                out, sd = ctrl.law(_meas(xx), t, cs.astype(ctrl.dtype))
                if progress:
                    progress(t, duration)
                return np.concatenate([f(_a, xx, out.U),
                                       np.asarray(sd, dtype=float)])

            from scipy.integrate import solve_ivp
            y = np.concatenate([pl.enter(y[:pl.N_STATES], a, sc.plant), y[pl.N_STATES:]])
            sol = solve_ivp(rhs, (a, b), y, method="RK45", rtol=1e-7, atol=1e-9,
                            max_step=10 * dt, dense_output=True)
            if not sol.success:
                raise RuntimeError(f"solve_ivp failed on [{a}, {b}]: {sol.message}")
            sel = grid[(grid >= a) & (grid < b)]
            ys = sol.sol(sel).T if len(sel) else np.zeros((0, len(y)))
            for tk, yk in zip(sel, ys):
                out, _ = ctrl.law(_meas(yk[:pl.N_STATES]), tk, yk[pl.N_STATES:].astype(ctrl.dtype))
                _record(tel, k0, tk, yk[:pl.N_STATES], out)
                k0 += 1
                tel["n"] = k0
            y = sol.sol(b)
    if progress:
        progress(duration, duration, force=True)
    return _trim({k: v for k, v in tel.items() if k != "n"}, tel["n"])


def run_ideal(scenario: Scenario | str, controller: str | None = None, *,
              duration: float | None = None, out: Path | str | None = None,
              continuous: bool = False, float32: bool | None = None, plots: bool = True,
              progress: bool = True) -> RunResult:
    """Run a scenario in ideal mode and write the run folder.

    Parameters
    ----------
    scenario : Scenario or str
        A loaded scenario, a path or a shipped scenario's name.
    controller : str, optional
        ``adaptive``, ``polar`` or ``cartesian``; default: the scenario's.
    duration : float, optional
        s; default: the scenario's.
    out : path, optional
        Run folder; default ``runs/<scenario>-<controller>-ideal``.
    continuous : bool
        Continuous-time law via ``solve_ivp``.
    float32 : bool, optional
        Override the scenario's single-precision choice.
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    controller = controller or sc.controller
    if controller not in CONTROLLER_NAMES:
        raise ScenarioError(f"controller {controller!r}, expected one of {list(CONTROLLER_NAMES)}")
    duration = sc.duration if duration is None else check_seconds(duration)
    mode = "ideal-ct" if continuous else "ideal"
    out_dir = Path(out) if out else Path("runs") / f"{sc.name}-{controller}-{mode}"
    labels = [c.label or "main" for c in sc.cases]
    head = {"scenario": sc.name, "controller": controller, "mode": mode,
            "dt": sc.hardware.dt, "duration": duration, "u_max": sc.hardware.u_max,
            "steady_from": sc.steady_from, "cases": labels}
    options = {"mode": mode, "controller": controller, "duration": duration,
               "continuous": bool(continuous), "float32": float32,
               "control_hz": sc.hardware.control_hz, "cases": labels}
    folder = RunFolder(out_dir, head, sc.raw.get("_text", ""), options)
    tels: list[dict] = []
    error = None
    try:
        for i, case in enumerate(sc.cases):
            lab = f"{sc.name}/{controller}" + (f" {case.label} ({i + 1}/{len(sc.cases)})"
                                               if case.label else "")
            prog = Progress(lab, duration, enabled=progress)
            sink: list = []
            try:
                tels.append(run_case(sc, case, controller, duration, continuous=continuous,
                                     float32=float32, progress=prog if prog.active else None,
                                     sink=sink))
            except BaseException:
                if sink:
                    n = sink[0]["n"]
                    tels.append(_trim({k: v for k, v in sink[0].items() if k != "n"}, n))
                raise
            finally:
                prog.done()
    except BaseException as e:  # noqa: BLE001 - we re-raise after saving
        error = describe_error(e)
        raise
    finally:
        m, done = run_metrics(tels, labels, sc.hardware.u_max, sc.steady_from)
        m = folder.finish(m, tels, labels, error)
    if plots and done:
        from .plots import plot_run
        plot_run(done, out_dir, f"{sc.name} / {controller}", sc.hardware.u_max)
    return RunResult(out_dir, m, tels)


def _cmd(args) -> int:
    res = run_ideal(args.scenario, args.controller, duration=args.duration, out=args.out,
                    continuous=args.continuous, float32=True if args.float32 else None,
                    progress=not args.quiet)
    m = res.metrics
    w = m["whole"]
    print(f"{res.out_dir}: rms pos err {w['rms_pos_err']:.4f} m, max {w['max_pos_err']:.4f} m, "
          f"peak |U| {m['peak_abs_U']:.1f} V, wall {m['wall_time_s']:.1f} s")
    return 0


def add_parser(subparsers):
    """Register ``omnisopc ideal``."""
    p = subparsers.add_parser("ideal", help="run a scenario without hardware (ideal mode)",
                              description=__doc__.split("\n\n")[1])
    p.add_argument("scenario", help="scenario path or shipped name (e.g. limacon)")
    p.add_argument("--controller", choices=CONTROLLER_NAMES, default=None,
                   help="controller (default: the scenario's)")
    p.add_argument("--duration", type=seconds, default=None, help="run length, s")
    p.add_argument("--out", type=out_folder, default=None, help="run folder")
    p.add_argument("--continuous", action="store_true",
                   help="continuous-time law via solve_ivp instead of sampled ZOH")
    p.add_argument("--float32", action="store_true", help="controller in single precision")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=_cmd)
    return p
