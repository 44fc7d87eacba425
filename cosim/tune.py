"""``omnisopc tune CONTROLLER``: one tuning procedure for every controller.

Every controller is tuned the same way, so that a comparison between them
compares laws, not the care their gains got:

* **the same cost**, per scenario, from its sampled-mode run (the firmware's
  measurement and output chain: quantised encoders, odometry, the 12-bit DAC,
  the drive rails, the control latency; :mod:`cosim.sampled`)::

      J = e_pos + L e_head + RHO_U TV(U) / u_max + RHO_RAIL rail

  with ``e_pos`` and ``e_head`` the settled (t >= the scenario's
  ``steady_from``) RMS position (m) and heading (rad) errors, ``L`` the
  wheel-to-centre distance (a heading error as a rim displacement), ``TV(U)``
  the voltage's total variation per second (V/s, the mean over the wheels,
  :func:`cosim.metrics.compute_metrics`), ``rail`` the fraction of samples
  with a demand on the rail, ``RHO_U`` = 1e-5 m s (a voltage that chatters
  +-10 V at 1 kHz costs 0.8 mm) and ``RHO_RAIL`` = 0.01 m (1 % of samples on
  the rail costs 0.1 mm); the cost of a controller is the mean of ``J`` over
  the tuning set; a run that fails (or has no settled samples) costs
  infinity;
* **the same gate**: the best point replaces the shipped values only if its
  mean cost on the validation set is lower too (a choice that wins on the
  tuning set and loses elsewhere is fitted to the tuning set);
* **the same drive limit**: each scenario's ``hardware.drive.u_max``;
* **the same budget**: ``--budget`` evaluations (default 24), the first the
  shipped values (the reference point), the others a Latin hypercube (seeded)
  over the controller's open choices, :data:`SPACES` (log-scaled where the
  range spans decades; a vector gain is one value for its three axes);
* **the same tuning set**, :data:`TUNING_SET` (limacon, paper 5.1, and
  archimedes, paper 5.2, whole durations), validated on the other shipped
  scenarios (:data:`VALIDATION_SET`).

The two baselines share the wheel loop (``[controller.wheel_pi]``): it is
tuned with ``polar``, and ``cartesian`` is tuned on top of it (tune ``polar``
with ``--apply`` first).

Writes ``<out>/<controller>/``: ``evaluations.csv`` (every point, its values,
its cost per scenario), ``tune.json`` (the reference point, the chosen point,
the validation), ``cost.png``. ``--apply`` writes the chosen values into the
shipped scenario files (each line noting the value it replaced). The runs go
to the sweep engine (:mod:`cosim.sweep`: a local Dask cluster by default,
``--scheduler`` or ``--executor`` as there).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import time
from dataclasses import dataclass
from pathlib import Path

from .args import check_seconds, nonneg_int, out_folder, positive_int, seconds
from .scenario import CONTROLLER_NAMES, load_scenario
from .sweep import SweepError, add_engine_arguments, engine, execute, get_value, plan

__all__ = ["SPACES", "TUNING_SET", "VALIDATION_SET", "Choice", "cost", "tune", "add_parser"]

TUNING_SET = ("limacon", "archimedes")
VALIDATION_SET = ("rose", "rose4", "point")
RHO_U = 1e-5       # m s: weight of the voltage's total variation per second, per volt of rail
RHO_RAIL = 0.01    # m: weight of the rail-hit fraction


@dataclass(frozen=True)
class Choice:
    """One open choice of a controller: a scenario key, its range, log-scaled or
    not, and whether it is a 3-vector set to one value on every axis."""
    key: str
    lo: float
    hi: float
    log: bool = True
    vector: bool = False

    def value(self, u: float):
        """The value at ``u`` in [0, 1)."""
        v = math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo))) \
            if self.log else self.lo + u * (self.hi - self.lo)
        v = float(f"{v:.4g}")              # values a person can read and type again
        return [v, v, v] if self.vector else v


def _c(ctrl, name, *a, **k):
    return Choice(f"controller.{ctrl}.{name}", *a, **k)


#: each controller's open choices and their ranges (documented in docs/controller.md)
SPACES = {
    "adaptive": (_c("adaptive", "lambda_m", 0.1, 100.0), _c("adaptive", "lambda_J", 0.01, 10.0),
                 _c("adaptive", "lambda_c", 0.01, 20.0),
                 _c("adaptive", "boundary_layer", 0.002, 0.2)),
    "improved": (_c("improved", "lambda_m", 1e3, 1e5), _c("improved", "lambda_c", 1.0, 500.0),
                 _c("improved", "lambda_f", 10.0, 3000.0),
                 _c("improved", "k1", 0.5, 10.0, vector=True)),
    "polar": (_c("polar", "k", 0.2, 10.0, vector=True), _c("wheel_pi", "kp", 20.0, 600.0),
              _c("wheel_pi", "ki", 10.0, 3000.0), _c("wheel_pi", "kff", 0.0, 40.0, log=False)),
    "cartesian": (_c("cartesian", "kp", 0.2, 10.0, vector=True),
                  _c("cartesian", "ki", 0.01, 5.0, vector=True)),
}


def cost(row: dict, L: float, u_max: float) -> float:
    """``J`` of one run's row (:func:`cosim.sweep.run_point`), m (the module docs)."""
    e, h = row.get("steady_rms_pos_err"), row.get("steady_rms_heading_err")
    tv, rail = row.get("u_variation"), row.get("rail_hit_fraction")
    if row.get("error") is not None or None in (e, h, tv, rail):
        return math.inf
    j = e + L * h + RHO_U * tv / u_max + RHO_RAIL * rail
    return j if math.isfinite(j) else math.inf


def _points(space, budget: int, seed: int) -> list[dict]:
    """The reference point ({}: the shipped values) and ``budget - 1`` points of a
    Latin hypercube over ``space``."""
    import numpy as np
    n = budget - 1
    rng = np.random.default_rng([int(seed), 0x7E11E])
    pts = [{}]
    if n <= 0:
        return pts
    u = np.empty((n, len(space)))
    for j in range(len(space)):
        u[:, j] = (rng.permutation(n) + rng.uniform(size=n)) / n
    for i in range(n):
        pts.append({c.key: c.value(float(u[i, j])) for j, c in enumerate(space)})
    return pts


def _evaluate(controller, points, scenarios, *, duration, out, executor, resume, progress,
              label):
    """Cost of each point over ``scenarios``: ``(mean costs, per-scenario costs,
    scenario names)``."""
    tasks, meta = [], {}
    for name in scenarios:
        sc = load_scenario(name)
        meta[sc.name] = (sc.plant.L, sc.hardware.u_max)
        tasks += plan(sc, mode="sampled", controllers=[controller], points=points,
                      duration=duration)
    rows = execute(tasks, out / "runs", executor=executor, resume=resume, progress=progress,
                   label=label)
    per = [{} for _ in points]
    for t, r in zip(tasks, rows):
        per[t["point"]][t["scenario"]] = cost(r, *meta[t["scenario"]])
    mean = [sum(p.values()) / len(p) for p in per]
    return mean, per, list(meta)


def _fmt_toml(v) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(_fmt_toml(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else repr(v)


def set_value(text: str, key: str, value) -> str:
    """``text`` (a scenario file) with the line of dotted ``key`` (a key of a
    ``[section]`` table, e.g. ``controller.adaptive.lambda_c``) set to ``value``,
    its comment keeping the value it replaced. Raises :class:`SweepError` when
    the file has no such line."""
    section, _, name = key.rpartition(".")
    lines = text.splitlines(keepends=True)
    cur = None
    for i, ln in enumerate(lines):
        m = re.match(r"\s*\[([^\[\]]+)\]", ln)
        if m:
            cur = m.group(1).strip()
            continue
        m = re.match(rf"(\s*{re.escape(name)}\s*=\s*)([^#\n]*?)(\s*)(#.*)?$", ln.rstrip("\n"))
        if cur == section and m:
            old = m.group(2).strip()
            note = f"# tuned (omnisopc tune; was {old})"
            if m.group(4):
                note += "; " + re.sub(r"^#\s*(tuned \(omnisopc tune; was [^)]*\);?\s*)?", "",
                                      m.group(4))
            lines[i] = f"{m.group(1)}{_fmt_toml(value)}  {note.rstrip('; ')}\n"
            return "".join(lines)
    raise SweepError(f"{key}: no such line in the scenario file to set")


def apply(values: dict, files=None) -> list[Path]:
    """Write ``values`` (dotted key -> value) into the scenario ``files``
    (default: the shipped ones), all of them checked as scenarios before any
    is written."""
    import tomllib
    from importlib import resources
    from .scenario import parse_scenario, scenario_names
    if files is None:
        d = resources.files("cosim") / "scenarios"
        files = [Path(str(d / f"{n}.toml")) for n in scenario_names()]
    texts = {}
    for p in map(Path, files):
        text = p.read_text(encoding="utf-8")
        for k, v in values.items():
            text = set_value(text, k, v)
        parse_scenario(tomllib.loads(text), str(p))
        texts[p] = text
    for p, text in texts.items():                # all checked: now write them
        p.write_text(text, encoding="utf-8")
    return list(texts)


def tune(controller: str, *, budget=24, seed=0, out="build/tune", duration=None,
         tuning=TUNING_SET, validation=VALIDATION_SET, executor=None, scheduler=None,
         workers=None, resume=False, progress=True, plots=True) -> dict:
    """Tune ``controller`` (the module docs); returns ``tune.json``'s content."""
    if controller not in SPACES:
        raise SweepError(f"controller {controller!r}, expected one of {list(SPACES)}")
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise SweepError(f"budget {budget!r}, expected an integer >= 1")
    if duration is not None:
        duration = check_seconds(duration)
    space = SPACES[controller]
    out = Path(out) / controller
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    points = _points(space, budget, seed)
    with engine(executor, scheduler=scheduler, workers=workers) as ex:   # one for every run
        return _tune(controller, space, points, out, t0, budget, seed, tuning, validation,
                     plots, dict(duration=duration, out=out, executor=ex, resume=resume,
                                 progress=progress))


def _tune(controller, space, points, out, t0, budget, seed, tuning, validation, plots, kw):
    mean, per, names = _evaluate(controller, points, tuning, label=f"tune {controller}", **kw)
    best = min(range(len(points)), key=lambda i: (mean[i], i))
    ref_sc = load_scenario(tuning[0]).raw
    shipped = {c.key: _plain(get_value(ref_sc, c.key)) for c in space}
    chosen = {**shipped, **points[best]}
    with open(out / "evaluations.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["point"] + [c.key for c in space] + [f"J {s} (mm)" for s in names] +
                   ["J mean (mm)"])
        for i, p in enumerate(points):
            vals = {**shipped, **p}
            w.writerow([i] + [json.dumps(vals[c.key]) for c in space] +
                       [f"{per[i][s] * 1e3:.6g}" for s in names] + [f"{mean[i] * 1e3:.6g}"])
    val, accepted = {}, best != 0
    if validation:
        _, vper, vnames = _evaluate(controller, [{}, points[best]] if best else [{}],
                                    validation, label=f"validate {controller}", **kw)
        for s in vnames:
            val[s] = {"reference_mm": _mm(vper[0][s]), "tuned_mm": _mm(vper[-1][s])}
        # the validation is the gate: a choice that does worse than the shipped
        # values on the scenarios it was not tuned on is not taken
        ref_v, new_v = (sum(vper[i].values()) / len(vper[i]) for i in (0, -1))
        accepted = accepted and new_v < ref_v
    res = {"controller": controller, "budget": budget, "seed": seed,
           "tuning_set": list(tuning), "validation_set": list(validation),
           "cost": {"rho_u_m_s": RHO_U, "rho_rail_m": RHO_RAIL},
           "space": [{"key": c.key, "lo": c.lo, "hi": c.hi, "log": c.log, "vector": c.vector}
                     for c in space],
           "reference": {"values": shipped, "cost_mm": _mm(mean[0]),
                         "per_scenario_mm": {s: _mm(v) for s, v in per[0].items()}},
           "chosen": {"point": best, "values": chosen, "cost_mm": _mm(mean[best]),
                      "per_scenario_mm": {s: _mm(v) for s, v in per[best].items()}},
           "accepted": accepted, "values": chosen if accepted else shipped,
           "failed_points": sum(1 for m in mean if not math.isfinite(m)),
           "validation_mm": val, "wall_s": time.perf_counter() - t0}
    (out / "tune.json").write_text(json.dumps(res, indent=1) + "\n", encoding="utf-8")
    if plots:
        from .plots import plot_tune
        plot_tune([m * 1e3 for m in mean], best, out / "cost.png", f"tune {controller}")
    return res


def _mm(v: float):
    """A cost in mm for the JSON (None: infinite, a failed point)."""
    return v * 1e3 if math.isfinite(v) else None


def _plain(v):
    """A validated vector (a tuple) as the list a TOML value is."""
    return list(v) if isinstance(v, (list, tuple)) else v


def _cmd(args) -> int:
    res = tune(args.controller, budget=args.budget, seed=args.seed, out=args.out,
               duration=args.duration, executor=args.executor, scheduler=args.scheduler,
               workers=args.workers, resume=args.resume, progress=not args.quiet,
               validation=() if args.no_validation else VALIDATION_SET)
    ref, ch = res["reference"], res["chosen"]

    def mm(v):
        return "inf" if v is None else f"{v:.4g}"
    print(f"{args.out}/{args.controller}: {res['budget']} points "
          f"({res['failed_points']} failed) in {res['wall_s']:.0f} s")
    print(f"  reference (shipped): J = {mm(ref['cost_mm'])} mm  {ref['values']}")
    print(f"  chosen (point {ch['point']}): J = {mm(ch['cost_mm'])} mm  {ch['values']}")
    for s, v in res["validation_mm"].items():
        print(f"  validation {s}: J {mm(v['reference_mm'])} -> {mm(v['tuned_mm'])} mm")
    if ch["point"] == 0:
        verdict = "the shipped values are the best found"
    elif not res["accepted"]:
        verdict = "the choice does worse on the validation scenarios: the shipped values stay"
    else:
        verdict = "the choice replaces the shipped values"
    print(f"  {verdict}")
    if args.apply and res["accepted"]:
        for p in apply(res["values"]):
            print(f"  wrote {p.name}")
    return 0


def add_parser(subparsers):
    p = subparsers.add_parser("tune", help="tune a controller (the same cost, budget and "
                                           "tuning set for every controller)",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("controller", choices=[c for c in CONTROLLER_NAMES if c in SPACES])
    p.add_argument("--budget", type=positive_int, default=24,
                   help="evaluations (points), the shipped values included (default 24)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="seed of the Latin hypercube")
    p.add_argument("--duration", type=seconds,
                   help="simulated seconds per run (default: each scenario's)")
    p.add_argument("--apply", action="store_true",
                   help="write the chosen values into the shipped scenario files")
    p.add_argument("--no-validation", action="store_true",
                   help="skip the runs on the validation scenarios")
    add_engine_arguments(p)
    p.add_argument("--out", type=out_folder, default="build/tune", help="results folder")
    p.add_argument("--resume", action="store_true", help="reuse the runs whose key matches")
    p.add_argument("--quiet", action="store_true", help="no progress")
    p.set_defaults(func=_cmd)
    return p
