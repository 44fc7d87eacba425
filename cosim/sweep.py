"""Parameter sweeps on a distributed engine: ``omnisopc sweep SCENARIO ...``.

A sweep runs one scenario many times with some of its keys changed, in one
mode, for one or more controllers, and gathers one row per run (every swept
value and every metric) into one table::

    omnisopc sweep limacon --mode sampled --controllers improved,adaptive \\
        --grid plant.m=20,40,60 --random plant.friction_w=uniform:0:10 \\
        --samples 50 --duration 20 --out build/sweep

**Points.** The grid keys (``--grid KEY=V1,V2,...``) give the cartesian
product of their values; every grid point is run with ``--samples`` draws
of the random keys (``--random KEY=DIST``, Monte Carlo; a sweep without
random keys runs each grid point once). A draw is a function of ``--seed``
and its index only, so the same command draws the same values anywhere.
Every point runs with every controller. Keys are the scenario's dotted
keys (:mod:`cosim.scenario`): ``plant.m``, ``plant.friction_w``,
``plant.payload`` (a TOML array of tables, e.g. ``[{t=5.0,m=20.0}]``),
``controller.adaptive.lambda_c``, ``controller.model.alpha`` (model
mismatch), ``hardware.encoder.counts_per_rev``, ``hardware.dac.bits``,
``hardware.control_hz``, ``hardware.drive.u_max``, ... Values are TOML
values. Distributions:

=========================  ==================================================
``uniform:LO:HI``          uniform on [LO, HI)
``loguniform:LO:HI``       log-uniform on [LO, HI), 0 < LO < HI
``normal:MU:SIGMA``        normal
``int:LO:HI``              an integer, uniform on LO..HI
``choice:A,B,...``         one of the TOML values, uniformly
``rel:LO:HI``              the scenario's own value times ``1 + U(LO, HI)``
                           (``rel:-0.2:0.2``: a +-20 % error)
``step:MLO:MHI:TLO:THI``   for ``plant.payload``: the scenario's ``plant.m``
                           until a time U(TLO, THI) s, then a mass
                           U(MLO, MHI) kg (a payload step at a random time)
=========================  ==================================================

Every point's scenario is built and checked before anything runs: a bad
key or value stops the sweep with the scenario's own message, and nothing
is lost. A run that fails is a row with its error, not an aborted sweep.

**Modes**: ``ideal``, ``sampled`` (:mod:`cosim.sampled`) and ``cosim`` (the
co-simulation, ``--backend model|verilator|pysim``).

**The engine** is Dask's distributed scheduler: by default a local cluster
of ``--workers`` processes (one per core; nothing to set up);
``--scheduler tcp://HOST:PORT`` uses a running Dask cluster (its workers need
omnisopc installed, the same version). Any :class:`concurrent.futures.Executor`
will do as well: ``--executor MODULE:FACTORY`` names a callable that returns
one (e.g. ``concurrent.futures:ProcessPoolExecutor``, or a Slurm or Ray
executor), and :func:`run_sweep` takes an executor object.

**Results** in ``--out``: ``results.csv`` (and ``results.parquet`` when
pyarrow is installed), one row per run; ``sweep.json`` (the sweep, its
provenance, a summary); ``errors.png`` (the distribution of the settled
RMS position error per controller) and ``sensitivity.png`` (that error
against each numeric swept key); ``runs/<key>.json``, each run's row as
it completes.

**Resume.** A run's key is a hash of what makes it that run: mode, backend,
controller, the scenario's text, the overrides, the duration, the seed, the
cases and the code (package version and git commit). ``--resume`` takes a
run from ``runs/`` only when its key matches and it did not fail.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import importlib
import itertools
import json
import logging
import math
import sys
import time
import tomllib
from concurrent.futures import as_completed
from contextlib import contextmanager
from pathlib import Path

from .args import UserError, check_seconds, names, nonneg_int, out_folder, positive_int, seconds
from .scenario import CONTROLLER_NAMES, ScenarioError, load_scenario, parse_scenario

__all__ = ["SweepError", "MODES", "parse_values", "parse_distribution", "plan", "run_point",
           "execute", "run_sweep", "make_executor", "engine", "get_value", "scenario_with", "add_parser"]

#: the modes a sweep runs in
MODES = ("ideal", "sampled", "cosim")
#: the metric the summary and the plots show (a column of the table): the settled
#: RMS position error, or over the whole run when it ends before the settled window
METRICS = ("steady_rms_pos_err", "whole_rms_pos_err")


class SweepError(UserError):
    """A bad sweep description (keys, values, distributions, options)."""


# -- values and distributions -------------------------------------------------------------

def _split_top(text: str, sep: str = ",") -> list[str]:
    """``text`` split at the ``sep`` outside brackets, braces and quotes."""
    out, depth, quote, cur = [], 0, None, []
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == sep and depth == 0:
            out.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur))
    return [p.strip() for p in out]


def _toml_value(text: str, what: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        pass
    if text and all(c.isalnum() or c in "_-." for c in text):
        return text                        # a bare word: a string (e.g. a friction model)
    raise SweepError(f"{what}: {text!r} is not a TOML value (a number, a string, "
                     f"[an, array] or {{an = 'inline table'}})")


def parse_values(spec: str) -> tuple[str, list]:
    """``KEY=V1,V2,...`` -> ``(key, [values])`` (TOML values)."""
    key, eq, rest = spec.partition("=")
    key = key.strip()
    if not eq or not key or not rest.strip():
        raise SweepError(f"--grid {spec!r}, expected KEY=V1,V2,... (e.g. plant.m=20,40)")
    return key, [_toml_value(v, f"--grid {key}") for v in _split_top(rest)]


_DISTS = {"uniform": 2, "loguniform": 2, "normal": 2, "int": 2, "rel": 2, "step": 4}


def parse_distribution(spec: str) -> tuple[str, tuple]:
    """``KEY=DIST`` -> ``(key, (kind, *parameters))`` (the table in the module docs)."""
    key, eq, rest = spec.partition("=")
    key, rest = key.strip(), rest.strip()
    kind, _, args = rest.partition(":")
    if not eq or not key or not kind:
        raise SweepError(f"--random {spec!r}, expected KEY=DIST (e.g. "
                         f"plant.friction_w=uniform:0:10)")
    if kind == "choice":
        vals = [_toml_value(v, f"--random {key}") for v in _split_top(args)] if args else []
        if not vals:
            raise SweepError(f"--random {key}={rest}: expected choice:A,B,... with one "
                             "value or more")
        return key, ("choice", *vals)
    if kind not in _DISTS:
        raise SweepError(f"--random {key}={rest}: unknown distribution {kind!r}, expected "
                         f"one of {sorted([*_DISTS, 'choice'])}")
    parts = args.split(":") if args else []
    try:
        nums = [float(p) for p in parts]
    except ValueError:
        nums = None
    n = _DISTS[kind]
    if nums is None or len(nums) != n or not all(map(math.isfinite, nums)):
        form = "step:MLO:MHI:TLO:THI with four" if kind == "step" else f"{kind}:A:B with two"
        raise SweepError(f"--random {key}={rest}: expected {form} finite numbers")
    if kind == "step":
        if key != "plant.payload":
            raise SweepError(f"--random {key}={rest}: step is a payload step, for "
                             "plant.payload only")
        if not (0 < nums[0] < nums[1] and 0 <= nums[2] < nums[3]):
            raise SweepError(f"--random {key}={rest}: expected 0 < MLO < MHI and "
                             "0 <= TLO < THI")
        return key, ("step", *nums)
    a, b = nums
    if kind in ("uniform", "loguniform", "int", "rel") and not a < b:
        raise SweepError(f"--random {key}={rest}: expected LO < HI")
    if kind == "loguniform" and not a > 0:
        raise SweepError(f"--random {key}={rest}: expected 0 < LO")
    if kind == "normal" and not b >= 0:
        raise SweepError(f"--random {key}={rest}: expected SIGMA >= 0")
    if kind == "int" and not (a.is_integer() and b.is_integer()):
        raise SweepError(f"--random {key}={rest}: expected integer bounds")
    return key, (kind, a, b)


def _draw(rng, dist: tuple, base, doc: dict):
    kind = dist[0]
    if kind == "choice":
        return dist[1 + int(rng.integers(len(dist) - 1))]
    if kind == "step":
        mlo, mhi, tlo, thi = dist[1:]
        t, m = float(rng.uniform(tlo, thi)), float(rng.uniform(mlo, mhi))
        return [{"t": 0.0, "m": float(doc["plant"]["m"])}, {"t": t, "m": m}]
    a, b = dist[1:]
    if kind == "uniform":
        return float(rng.uniform(a, b))
    if kind == "loguniform":
        return float(math.exp(rng.uniform(math.log(a), math.log(b))))
    if kind == "normal":
        return float(rng.normal(a, b))
    if kind == "int":
        return int(rng.integers(int(a), int(b) + 1))
    # rel: a relative error of the scenario's own value
    if isinstance(base, bool) or not isinstance(base, (int, float)):
        raise SweepError(f"rel:{a}:{b} needs a number in the scenario, found {base!r}")
    return float(base) * (1.0 + float(rng.uniform(a, b)))


# -- scenarios with overrides ----------------------------------------------------------------

def get_value(doc: dict, key: str):
    """The value at dotted ``key`` of a (scenario) document, None if absent."""
    node = doc
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _set(doc: dict, key: str, value) -> None:
    parts = key.split(".")
    node = doc
    for i, part in enumerate(parts[:-1]):
        nxt = node.setdefault(part, {})
        if not isinstance(nxt, dict):
            raise SweepError(f"key {key!r}: {'.'.join(parts[:i + 1])} is a value, not a table")
        node = nxt
    node[parts[-1]] = value


def scenario_with(text: str, overrides: dict, source: str = "<sweep>"):
    """The scenario of TOML ``text`` with the dotted ``overrides`` set (checked as
    a scenario file is: :class:`cosim.scenario.ScenarioError` names the key)."""
    doc = tomllib.loads(text)
    for k, v in overrides.items():
        _set(doc, k, v)
    sc = parse_scenario(doc, source)
    object.__setattr__(sc, "raw", {**sc.raw, "_text": text})
    return sc


# -- the plan --------------------------------------------------------------------------------

def _code() -> dict:
    from .runner import provenance
    p = provenance("", {})
    return {"omnisopc": p["omnisopc"], "git_commit": p["git_commit"]}


def run_key(task: dict) -> str:
    """The hash of what makes a run that run (the module docs, Resume)."""
    ident = {k: task[k] for k in ("mode", "backend", "controller", "text", "overrides",
                                  "duration", "seed", "cases", "code")}
    blob = json.dumps(ident, sort_keys=True, default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def plan(scenario, *, mode="sampled", controllers=None, grid=(), random=(), samples=1,
         seed=0, duration=None, backend="model", cases=None, points=None) -> list[dict]:
    """The runs of a sweep as tasks for :func:`run_point` (every point's scenario
    checked first). ``grid``: ``(key, values)`` pairs; ``random``: ``(key,
    distribution)`` pairs (:func:`parse_distribution`); or ``points``: the
    override dicts themselves (point i is the i-th)."""
    import numpy as np
    sc = scenario if not isinstance(scenario, (str, Path)) else load_scenario(scenario)
    text = sc.raw.get("_text")
    if text is None:
        raise SweepError("the scenario has no text to sweep (load it with load_scenario)")
    if mode not in MODES:
        raise SweepError(f"mode {mode!r}, expected one of {list(MODES)}")
    controllers = list(controllers or [sc.controller])
    bad = [c for c in controllers if c not in CONTROLLER_NAMES]
    if bad:
        raise SweepError(f"controllers {bad!r}, expected names from {list(CONTROLLER_NAMES)}")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise SweepError(f"samples {samples!r}, expected an integer >= 1")
    duration = sc.duration if duration is None else check_seconds(duration)
    keys = [k for k, _ in grid] + [k for k, _ in random]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise SweepError(f"keys {dup!r} are swept twice")
    doc = tomllib.loads(text)
    if points is not None:
        if grid or random:
            raise SweepError("a sweep of given points takes no grid or random keys")
        todo = [(i, 0, dict(p)) for i, p in enumerate(points)]
    else:
        todo = []
        for gi, values in enumerate(itertools.product(*[v for _, v in grid])):
            for di in range(1 if not random else samples):
                # draw di of the sweep: the same values for every grid point and machine
                rng = np.random.default_rng([int(seed), di])
                over = dict(zip([k for k, _ in grid], values))
                for k, dist in random:
                    over[k] = _draw(rng, dist, get_value(doc, k), doc)
                todo.append((gi, di, over))
    code = _code()
    tasks, checked = [], {}
    for gi, di, over in todo:
        sig = json.dumps(over, sort_keys=True, default=repr)
        if sig not in checked:
            try:
                checked[sig] = scenario_with(text, over, sc.source)
            except ScenarioError as e:
                raise SweepError(f"point {over}: {e}") from None
        psc = checked[sig]
        idx = list(range(len(psc.cases))) if cases is None else list(cases)
        if any(not 0 <= i < len(psc.cases) for i in idx):
            raise SweepError(f"cases {idx!r}, expected indices below {len(psc.cases)}")
        for ctrl in controllers:
            t = {"scenario": sc.name, "source": sc.source, "text": text, "mode": mode,
                 "backend": backend if mode == "cosim" else None, "controller": ctrl,
                 "overrides": over, "duration": duration, "seed": int(seed),
                 "cases": idx, "point": gi, "draw": di, "code": code,
                 "steady_from": psc.steady_from}
            t["key"] = run_key(t)
            tasks.append(t)
    return tasks


# -- one run (on a worker) ------------------------------------------------------------------

_STATS = ("samples", "rms_pos_err", "max_pos_err", "rms_heading_err", "max_heading_err")
_SCALARS = ("peak_abs_U", "peak_abs_U_demand", "rail_hit_fraction", "u_variation",
            "final_m_hat", "final_J_hat", "final_c_hat", "t_last")
#: the metric columns of a row (the co-simulation adds the firmware's)
METRIC_COLUMNS = tuple(f"{p}_{k}" for p in ("whole", "steady") for k in _STATS) + _SCALARS + \
    ("cpu_load_percent", "overruns", "deadline_misses")


def _flat(m: dict) -> dict:
    """A run's metrics (:func:`cosim.metrics.compute_metrics`) as row columns."""
    out = {f"{p}_{k}": (m.get(p) or {}).get(k) for p in ("whole", "steady") for k in _STATS}
    out.update({k: m.get(k) for k in _SCALARS})
    return out


def run_point(task: dict) -> dict:
    """Run one task of :func:`plan`; returns its row (never raises: a failure is
    the row's ``error``). A top-level function, so that any worker can take it."""
    from .metrics import run_metrics
    from .runner import describe_error
    row = {"key": task["key"], "scenario": task["scenario"], "mode": task["mode"],
           "backend": task["backend"], "controller": task["controller"],
           "point": task["point"], "draw": task["draw"], "duration": task["duration"],
           **{f"param:{k}": (v if isinstance(v, (int, float, str, bool)) else json.dumps(v))
              for k, v in task["overrides"].items()},
           "error": None}
    t0 = time.perf_counter()
    try:
        sc = scenario_with(task["text"], task["overrides"], task["source"])
        ctrl, dur, mode = task["controller"], task["duration"], task["mode"]
        tels, extra = [], {}
        for n, i in enumerate(task["cases"]):
            case = sc.cases[i]
            seed = task["seed"] + n
            if mode == "ideal":
                from .ideal import run_case
                tels.append(run_case(sc, case, ctrl, dur))
            elif mode == "sampled":
                from .sampled import run_case_sampled
                tels.append(run_case_sampled(sc, case, ctrl, dur, seed=seed))
            else:
                from .run import run_case_cosim
                tel, rep = run_case_cosim(sc, case, ctrl, dur, backend=task["backend"],
                                          seed=seed)
                tels.append(tel)
                extra["cpu_load_percent"] = max(extra.get("cpu_load_percent", 0.0),
                                                rep["rtos"]["cpu_usage_pct"])
                extra["overruns"] = extra.get("overruns", 0) + rep["overruns"]
                extra["deadline_misses"] = extra.get("deadline_misses", 0) + \
                    rep["rtos"]["deadline_misses"]
        labels = [sc.cases[i].label or "main" for i in task["cases"]]
        m, _ = run_metrics(tels, labels, sc.hardware.u_max, sc.steady_from)
        row.update(_flat(m))
        row.update(extra)
    except Exception as e:  # noqa: BLE001 - a failed run is a row
        row["error"] = describe_error(e)
    row["wall_s"] = time.perf_counter() - t0
    return row


# -- the executor ----------------------------------------------------------------------------

def make_executor(*, scheduler=None, workers=None, executor=None):
    """``(executor, close)``: ``executor`` (``MODULE:FACTORY``) called with no
    arguments; else a Dask client of the cluster at ``scheduler``; else a
    local Dask cluster of ``workers`` processes (default: one per core)."""
    if executor is not None:
        mod, _, name = str(executor).partition(":")
        try:
            factory = getattr(importlib.import_module(mod), name) if name else None
        except (ImportError, AttributeError) as e:
            raise SweepError(f"--executor {executor!r}: {e}") from None
        if not callable(factory):
            raise SweepError(f"--executor {executor!r}, expected MODULE:FACTORY naming a "
                             "callable that returns a concurrent.futures.Executor")
        ex = factory()
        return ex, ex.shutdown
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise SweepError("the sweep's default engine is Dask: pip install 'dask[distributed]' "
                         "(make setup does), or give --executor MODULE:FACTORY") from None
    if scheduler:
        client = Client(scheduler)
        return client.get_executor(), client.close
    from .runner import available_cpus
    n = available_cpus() if workers is None else workers
    # its log: only what stops it (a worker that loses its scheduler while the
    # cluster closes logs tracebacks at ERROR; the runs' own errors are rows)
    cluster = LocalCluster(n_workers=int(n), threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=logging.CRITICAL)
    client = Client(cluster)

    def close():
        client.close()
        cluster.close()
    return client.get_executor(), close


@contextmanager
def engine(executor=None, *, scheduler=None, workers=None):
    """The executor to run on: ``executor`` itself when it is an executor object
    (left open), else one :func:`make_executor` makes, closed on the way out."""
    if executor is not None and not isinstance(executor, str):
        yield executor
        return
    ex, close = make_executor(scheduler=scheduler, workers=workers, executor=executor)
    try:
        yield ex
    finally:
        close()


# -- the sweep -------------------------------------------------------------------------------

def _columns(rows: list[dict]) -> list[str]:
    cols = []
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    # identity first, then the swept values, the metrics, the error last
    first = [c for c in cols if not c.startswith("param:") and c in
             ("key", "scenario", "mode", "backend", "controller", "point", "draw", "duration")]
    params = [c for c in cols if c.startswith("param:")]
    rest = [c for c in cols if c not in first and c not in params and c != "error"]
    return first + params + rest + ["error"]


def write_table(rows: list[dict], out: Path) -> list[Path]:
    """``results.csv`` (and ``results.parquet`` with pyarrow) of the rows."""
    out = Path(out)
    cols = _columns(rows)
    files = [out / "results.csv"]
    with open(files[0], "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({c: ("" if r.get(c) is None else r.get(c)) for c in cols})
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return files
    table = pa.table({c: [r.get(c) for r in rows] for c in cols})
    pq.write_table(table, out / "results.parquet")
    return files + [out / "results.parquet"]


class _Bar:
    """Runs done of total, with an ETA: a bar on a terminal, else a line at
    every tenth."""

    def __init__(self, total: int, label: str, enabled: bool):
        self.total, self.done, self.t0 = total, 0, time.perf_counter()
        self.enabled = enabled
        self.bar = None
        self._next = 0.1
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm
            self.bar = tqdm(total=total, desc=label, unit="run", file=sys.stderr, leave=False,
                            dynamic_ncols=True)

    def step(self, failed: int):
        self.done += 1
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix_str(f"{failed} failed", refresh=False)
        elif self.enabled and (self.done / self.total >= self._next or self.done == self.total):
            el = time.perf_counter() - self.t0
            eta = el / self.done * (self.total - self.done)
            print(f"sweep: {self.done}/{self.total} runs ({failed} failed), "
                  f"{el:.0f} s, ETA {eta:.0f} s", file=sys.stderr, flush=True)
            while self._next <= self.done / self.total:
                self._next += 0.1

    def close(self):
        if self.bar is not None:
            self.bar.close()


def execute(tasks: list[dict], runs: Path, *, executor=None, scheduler=None, workers=None,
            resume=False, progress=True, label="sweep") -> list[dict]:
    """Run the tasks of :func:`plan` (those not reused from ``runs`` with
    ``resume``) on the executor (:func:`make_executor`); returns their rows in
    task order. Each row is written to ``runs/<key>.json`` as it completes."""
    runs = Path(runs)
    runs.mkdir(parents=True, exist_ok=True)
    rows, todo = {}, []
    for t in tasks:
        f = runs / f"{t['key']}.json"
        old = None
        if resume and f.is_file():
            try:
                old = json.loads(f.read_text(encoding="utf-8"))
            except ValueError:
                old = None
        if old is not None and old.get("key") == t["key"] and old.get("error") is None:
            old["reused"] = True
            rows[t["key"]] = old
        elif t["key"] not in rows:
            rows[t["key"]] = None
            todo.append(t)
    if todo:
        with engine(executor, scheduler=scheduler, workers=workers) as ex:
            _run(ex, todo, rows, runs, label, progress)
    return [rows[t["key"]] for t in tasks]


def _run(ex, todo, rows, runs, label, progress):
    """Submit ``todo`` to ``ex``; each row into ``rows`` and ``runs/`` as it comes."""
    from .runner import describe_error, write_json
    bar = _Bar(len(todo), label, progress)
    failed = 0
    try:
        futures = {ex.submit(run_point, t): t for t in todo}
        for fut in as_completed(futures):
            t = futures[fut]
            try:
                row = fut.result()
            except Exception as e:  # noqa: BLE001 - the worker itself failed
                row = {"key": t["key"], "scenario": t["scenario"], "mode": t["mode"],
                       "controller": t["controller"], "point": t["point"],
                       "draw": t["draw"], "error": f"worker: {describe_error(e)}"}
            row["reused"] = False
            failed += row["error"] is not None
            rows[t["key"]] = row
            write_json(runs / f"{t['key']}.json", row)
            bar.step(failed)
    finally:
        bar.close()


def run_sweep(scenario, *, out="build/sweep", mode="sampled", controllers=None, grid=(),
              random=(), samples=1, seed=0, duration=None, backend="model", cases=None,
              executor=None, scheduler=None, workers=None, resume=False, plots=True,
              progress=True, metric=None) -> dict:
    """Plan, run and gather a sweep (the module docs); returns ``sweep.json``'s
    content with the rows under ``"rows"``. ``executor``: a
    :class:`concurrent.futures.Executor` object or a ``MODULE:FACTORY`` name.
    ``metric``: the column of the summary and the plots (default: the settled
    RMS position error, or the whole run's when the runs end before the
    scenario's settled window)."""
    from .runner import provenance, write_json
    if metric is not None and metric not in METRIC_COLUMNS:
        raise SweepError(f"metric {metric!r}, expected one of {list(METRIC_COLUMNS)}")
    tasks = plan(scenario, mode=mode, controllers=controllers, grid=grid, random=random,
                 samples=samples, seed=seed, duration=duration, backend=backend, cases=cases)
    out = Path(out)
    t0 = time.perf_counter()
    ordered = execute(tasks, out / "runs", executor=executor, scheduler=scheduler,
                      workers=workers, resume=resume, progress=progress,
                      label=f"sweep {tasks[0]['scenario']} ({mode})")
    files = write_table(ordered, out)
    sc0 = tasks[0]
    swept = [k for k, _ in grid] + [k for k, _ in random]
    if metric is None:
        metric = METRICS[0] if sc0["duration"] > sc0["steady_from"] else METRICS[1]
    summary = {
        "scenario": sc0["scenario"], "mode": mode, "backend": sc0["backend"],
        "controllers": sorted({t["controller"] for t in tasks}), "grid": [list(g) for g in grid],
        "random": [[k, list(d)] for k, d in random], "samples": samples, "seed": seed,
        "duration": sc0["duration"], "metric": metric, "runs": len(tasks),
        "reused": sum(1 for r in ordered if r.get("reused")),
        "failed": sum(1 for r in ordered if r.get("error") is not None),
        "wall_s": time.perf_counter() - t0,
        "provenance": provenance(sc0["text"], {"mode": mode, "swept": swept}),
        "files": [p.name for p in files],
    }
    if plots:
        from .plots import plot_sweep
        summary["files"] += [p.name for p in plot_sweep(ordered, swept, out, metric)]
    write_json(out / "sweep.json", summary)
    return {**summary, "rows": ordered}


# -- command line ----------------------------------------------------------------------------

def _cmd(args) -> int:
    grid = [parse_values(g) for g in args.grid]
    rand = [parse_distribution(r) for r in args.random]
    res = run_sweep(args.scenario, out=args.out, mode=args.mode, controllers=args.controllers,
                    grid=grid, random=rand, samples=args.samples, seed=args.seed,
                    duration=args.duration, backend=args.backend, executor=args.executor,
                    scheduler=args.scheduler, workers=args.workers, resume=args.resume,
                    progress=not args.quiet, metric=args.metric)
    ok = [r for r in res["rows"] if r.get("error") is None]
    print(f"{args.out}: {res['runs']} runs ({res['reused']} reused, {res['failed']} failed) "
          f"in {res['wall_s']:.1f} s; results.csv" +
          (", results.parquet" if "results.parquet" in res["files"] else ""))
    by, metric = {}, res["metric"]
    for r in ok:
        if isinstance(r.get(metric), (int, float)):
            by.setdefault(r["controller"], []).append(r[metric])
    for c, v in sorted(by.items()):
        v = sorted(v)
        print(f"  {c:10s} {metric}: median {v[len(v) // 2] * 1e3:.3f} mm, "
              f"min {v[0] * 1e3:.3f}, max {v[-1] * 1e3:.3f} ({len(v)} runs)")
    for r in res["rows"]:
        if r.get("error") is not None:
            print(f"  failed: {r['controller']} point {r['point']} draw {r['draw']}: "
                  f"{r['error']}")
    return 1 if res["failed"] else 0


def add_engine_arguments(p) -> None:
    """The options of the sweep engine (:func:`make_executor`), for every command
    that runs on it."""
    p.add_argument("--workers", type=positive_int,
                   help="local Dask cluster: worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="use the Dask cluster of this scheduler")
    p.add_argument("--executor", metavar="MODULE:FACTORY",
                   help="any concurrent.futures.Executor instead of Dask")


def add_parser(subparsers):
    p = subparsers.add_parser("sweep", help="parameter sweeps on Dask (grid, random, "
                                            "Monte Carlo) in any mode",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario path or shipped name (e.g. limacon)")
    p.add_argument("--mode", choices=MODES, default="sampled", help="default: sampled")
    p.add_argument("--backend", choices=("model", "verilator", "pysim"), default="model",
                   help="the co-simulation's hardware (--mode cosim; default: model)")
    p.add_argument("--controllers", type=names(CONTROLLER_NAMES, "controllers"),
                   help="comma-separated (default: the scenario's)")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="a swept key and its values (repeatable: the cartesian product)")
    p.add_argument("--random", action="append", default=[], metavar="KEY=DIST",
                   help="a key drawn at random (repeatable; distributions in the docs)")
    p.add_argument("--samples", type=positive_int, default=1,
                   help="random draws per grid point (default: 1)")
    p.add_argument("--seed", type=nonneg_int, default=0,
                   help="seed of the draws and the encoders")
    p.add_argument("--duration", type=seconds, help="simulated time per run, s "
                                                  "(default: the scenario's)")
    add_engine_arguments(p)
    p.add_argument("--metric", help="the table's column to summarise and plot (default: "
                                    "steady_rms_pos_err, or whole_rms_pos_err for runs that "
                                    "end before the settled window)")
    p.add_argument("--out", type=out_folder, default="build/sweep", help="results folder")
    p.add_argument("--resume", action="store_true",
                   help="reuse the runs in OUT/runs whose key matches")
    p.add_argument("--quiet", action="store_true", help="no progress")
    p.set_defaults(func=_cmd)
    return p
