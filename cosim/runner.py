"""The one skeleton of every run (ideal, sampled, co-simulated): the run folder,
progress, provenance, and telemetry as labelled signals with units.

A run folder holds ``scenario.toml`` (the scenario's text), ``metrics.json``
(``"complete": false`` from the first moment until the run has ended and
every file is written, so an interrupted or failed run says so; with the
error when it failed) and ``telemetry.npz`` (written to a temporary name and
renamed, so it is never half-written). ``metrics.json["provenance"]``
records what shaped the run: the package version, the git commit when the
code runs from a checkout (and whether it had local changes), the SHA-256 of
the scenario text, and every option the caller passed.

Telemetry is a dict of arrays, one row per control period; :data:`SIGNALS`
gives each key its unit, its column labels and a description, and the npz
carries that table (``signals``, JSON) next to the arrays, so a reader needs
no key list of its own (:func:`load_telemetry`).

A run is a pure function of its scenario, options, seed and code (DESIGN.md,
decision 1): run again, in this process or another, it writes a bit-identical
``telemetry.npz`` and ``metrics.json`` but for the keys of
:data:`WALL_CLOCK_KEYS`, the wall-clock measurements of the run's speed
(tests/test_determinism.py).
"""

from __future__ import annotations

import gc
import hashlib
import json
import math
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["WALL_CLOCK_KEYS", "Signal", "SIGNALS", "signal_table", "Progress", "RunFolder", "provenance",
           "save_telemetry", "load_telemetry", "write_json", "describe_error", "profiled",
           "write_profile", "profile_parts", "PROFILE_GROUPS"]


#: the keys of ``metrics.json`` (at any depth) that measure wall-clock time or
#: speed, and so differ from run to run
WALL_CLOCK_KEYS = frozenset({"wall_time_s", "wall_s", "cycles_per_s", "real_time_factor",
                             "job_wall_s"})


@dataclass(frozen=True)
class Signal:
    """One telemetry array: its unit(s), column labels and meaning."""
    unit: str | tuple
    columns: tuple = ()
    desc: str = ""

    def as_dict(self):
        return {"unit": list(self.unit) if isinstance(self.unit, tuple) else self.unit,
                "columns": list(self.columns), "desc": self.desc}


_POSE = ("x", "y", "theta")
_POSE_U = ("m", "m", "rad")
_RATE_U = ("m/s", "m/s", "rad/s")
_WHEELS = ("wheel1", "wheel2", "wheel3")
_STATE = ("x", "y", "theta", "vx", "vy", "omega", "psi1", "psi2", "psi3", "w1", "w2", "w3")
_STATE_U = ("m", "m", "rad", "m/s", "m/s", "rad/s", "rad", "rad", "rad", "m/s", "m/s", "m/s")

#: Every telemetry key of every run mode.
SIGNALS = {
    "t": Signal("s", desc="sample time"),
    "x": Signal(_STATE_U, _STATE, "true plant state (cosim.plant.STATE_LABELS)"),
    "ref_pose": Signal(_POSE_U, _POSE, "reference pose"),
    "pos_err": Signal("m", desc="distance of the true position from the reference"),
    "heading_err": Signal("rad", desc="true heading minus the reference heading, wrapped"),
    "U": Signal("V", _WHEELS, "wheel voltages the controller commands (after its "
                              "saturation)"),
    "U_demand": Signal("V", _WHEELS, "unsaturated voltage demand"),
    "U_applied": Signal("V", _WHEELS, "motor voltages after DAC quantisation and rails "
                                      "(sampled mode)"),
    "est": Signal(("kg", "kg m^2", "N"), ("m_hat", "J_hat", "c_hat"),
                  "adaptive estimates (NaN for the baselines)"),
    "Ze": Signal(("m", "rad", "rad"), ("r", "phi", "theta"), "polar tracking error"),
    "Zd": Signal(("m", "rad", "rad"), ("r", "phi", "theta"), "polar reference (ideal mode)"),
    "eta": Signal(("m/s", "rad/s", "rad/s"), ("r", "phi", "theta"),
                  "backstepping error Z' + K1 Ze - Zd' (adaptive laws; NaN otherwise)"),
    "v_cmd": Signal("m/s", _WHEELS, "wheel-speed command of the PI loop (baselines; NaN "
                                    "otherwise)"),
    "odo_pose": Signal(_POSE_U, _POSE, "pose from the firmware's dead reckoning"),
    "odo_rate": Signal(_RATE_U, ("vx", "vy", "omega"), "pose rate the controller is given"),
    "wheel_speed_est": Signal("m/s", _WHEELS, "wheel rim speeds the controller is given"),
    "ctrl_ref_pose": Signal(_POSE_U, _POSE, "reference pose as the controller evaluated it"),
    "dac_value": Signal("LSB", _WHEELS, "signed DAC requests the firmware wrote"),
    "counts": Signal("counts", _WHEELS, "QEP positions in the snapshot"),
    "release_cycle": Signal("cycles", desc="cycle the control job was released (timer IRQ)"),
    "snap_cycle": Signal("cycles", desc="cycle of the QEP snapshot"),
    "dac_cycle": Signal("cycles", desc="cycle the DAC update was written"),
}


def signal_table(keys):
    """The :data:`SIGNALS` entries of ``keys`` (unknown keys: an error, so that a new
    telemetry key cannot go undocumented)."""
    unknown = sorted(set(keys) - set(SIGNALS) - {"labels"})
    if unknown:
        raise KeyError(f"telemetry keys {unknown} have no entry in cosim.runner.SIGNALS")
    return {k: SIGNALS[k].as_dict() for k in keys if k in SIGNALS}


def write_json(path: Path, obj: dict):
    """Strict JSON (NaN → null), written atomically."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(_clean(obj), indent=2, allow_nan=False, default=_default) + "\n")
    tmp.replace(path)


def _default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        v = float(o)
        return None if not math.isfinite(v) else v
    if isinstance(o, np.ndarray):
        return _clean(o.tolist())
    if isinstance(o, Path):
        return str(o)
    return str(o)


def _clean(obj):
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def save_telemetry(path: Path, tels: list, labels: list):
    """One npz for the cases of a run: every array stacked over the cases (cut to the
    shortest), ``labels``, and ``signals`` (the units and columns of each key).

    Stored without compression: telemetry is float64 noise to zlib (a 40 s run
    is 16 MB as it is, 10.5 MB compressed), and compressing it took a second
    of every such run."""
    path = Path(path)
    n = min(len(t["t"]) for t in tels)
    keys = sorted(set.intersection(*(set(t) for t in tels)) - {"labels"})
    arrays = {k: np.stack([np.asarray(t[k])[:n] for t in tels]) for k in keys}
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(tmp, labels=np.array(labels), signals=np.array(json.dumps(signal_table(keys))),
             **arrays)
    tmp.replace(path)


@contextmanager
def gc_paused():
    """A simulation loop without the cyclic garbage collector.

    The loops allocate a few objects per control period that live on (the
    telemetry records), which start a collection every few hundred periods
    that walks every object of the process and frees nothing: the loops make
    no cyclic garbage of their own (their objects are freed by reference
    counting). What exists before the loop is frozen (never walked again) and
    the collector is off until the loop ends, then back as it was."""
    was = gc.isenabled()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()
        gc.unfreeze()


@contextmanager
def profiled(profile):
    """``profile`` (a :class:`cProfile.Profile`) enabled inside; nothing when None."""
    if profile is None:
        yield
        return
    profile.enable()
    try:
        yield
    finally:
        profile.disable()


#: ``--profile``'s parts of the loop's own time, first match wins: a key, a
#: label and a test on a pstats key ``(file, line, function)``
PROFILE_GROUPS = (
    ("native", "native engine (hardware models, plant, encoders)",
     lambda f, fn: f == "~" and ("_engine." in fn or "_cores." in fn)),
    ("c_firmware", "C firmware (firmware/c: its ctypes calls and their wrappers; the "
                   "firmware image with the native engine it calls)",
     lambda f, fn: "/firmware/c/" in f),
    ("py_firmware", "Python firmware (RTOS, ISR, HAL, drivers, app, laws)",
     lambda f, fn: "/firmware/" in f),
    ("loop", "the run loop's Python (cosim/, hdl/)",
     lambda f, fn: "/cosim/" in f or "/hdl/" in f),
    ("other", "other (numpy, the standard library, builtins)", lambda f, fn: True),
)


def profile_parts(profile) -> dict:
    """The own time (s) of ``profile`` (a :class:`cProfile.Profile`) per part of
    :data:`PROFILE_GROUPS`, by key."""
    import pstats
    own = {key: 0.0 for key, _, _ in PROFILE_GROUPS}
    for (f, _line, fn), (_cc, _nc, tt, _ct, _callers) in pstats.Stats(profile).stats.items():
        f = f.replace("\\", "/")
        own[next(key for key, _, test in PROFILE_GROUPS if test(f, fn))] += tt
    return own


def write_profile(profile, out_dir=None, *, top=30) -> str:
    """Write ``profile.pstats`` (for ``python -m pstats``, snakeviz, ...) and
    ``profile.txt`` (the own time per part, :func:`profile_parts`, then the
    ``top`` functions by own time) into ``out_dir`` (None: no files); return
    the parts as text.

    cProfile's own cost falls on every Python-level call, so it inflates the
    Python parts (about twice their real time in these loops): the native
    share it shows is a lower bound of the real one (``perf record`` gives
    the exact split)."""
    import io
    import pstats
    own = profile_parts(profile)
    total = sum(own.values()) or 1.0
    lines = [f"the loop's own time under cProfile, {total:.2f} s (Python inflated by the "
             "profiler: the native share is a lower bound)"]
    lines += [f"  {label:<62} {own[key]:8.3f} s {100 * own[key] / total:5.1f} %"
              for key, label, _ in PROFILE_GROUPS]
    summary = "\n".join(lines)
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        pstats.Stats(profile).dump_stats(str(out_dir / "profile.pstats"))
        buf = io.StringIO()
        pstats.Stats(profile, stream=buf).sort_stats("tottime").print_stats(top)
        (out_dir / "profile.txt").write_text(summary + "\n\n" + buf.getvalue())
    return summary


def load_telemetry(path):
    """``(arrays, signals)`` of a run folder's ``telemetry.npz``."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "signals"}
        signals = json.loads(str(z["signals"])) if "signals" in z.files else {}
    return arrays, signals


# -- provenance ----------------------------------------------------------------------------

def _git(*args):
    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return None
    try:
        out = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                             timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def provenance(scenario_text: str, options: dict) -> dict:
    """What shaped a run: versions, the git commit (in a checkout), the scenario's
    hash and the options."""
    from .cli import version
    commit = _git("rev-parse", "HEAD")
    dirty = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "omnisopc": version(),
        "git_commit": commit,
        "git_dirty": bool(dirty) if commit is not None and dirty is not None else None,
        "scenario_sha256": hashlib.sha256(scenario_text.encode()).hexdigest(),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "options": dict(options),
    }


# -- progress -----------------------------------------------------------------------------

class Progress:
    """Progress of a run in simulated seconds, with the real-time factor and an ETA,
    drawn on stderr only when it is a terminal (``enabled`` and a TTY)."""

    def __init__(self, label, total, enabled=True, stream=None):
        self.stream = stream or sys.stderr
        self.enabled = bool(enabled) and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.label, self.total = label, float(total)
        self.t0 = time.perf_counter()
        self._bar = None
        if self.enabled:
            from tqdm import tqdm
            self._bar = tqdm(total=self.total, desc=label, unit="s", file=self.stream,
                             leave=False, dynamic_ncols=True,
                             bar_format="{desc}: {percentage:5.1f}% |{bar}| {n:.2f}/"
                                        "{total:.2f} s [{elapsed}<{remaining}{postfix}]")
        self._last = 0.0

    @property
    def active(self) -> bool:
        """True while a bar is drawn; callers pass ``None`` instead of an inactive
        progress, so that a run without a terminal pays nothing per sample."""
        return self._bar is not None

    def __call__(self, t, total=None, force=False):
        if self._bar is None:
            return
        now = time.perf_counter()
        if not force and now - self._last < 0.5:
            return
        self._last = now
        wall = max(now - self.t0, 1e-9)
        self._bar.n = min(float(t), self.total)
        self._bar.set_postfix_str(f"{t / wall:.2f}x real time", refresh=False)
        self._bar.refresh()

    def done(self):
        if self._bar is not None:
            self._bar.close()
            self._bar = None


# -- the run folder ----------------------------------------------------------------------------

class RunFolder:
    """A run folder from start to end (module docstring).

    Parameters
    ----------
    out : path or None
        The folder (created if missing). ``None``: nothing is written, the
        metrics (with their provenance) are only returned (``run_sampled``
        without ``out``).
    head : dict
        What ``metrics.json`` says from the start (scenario, mode, options...).
    scenario_text : str
    options : dict
        Everything that shaped the run, recorded under ``provenance``.
    """

    def __init__(self, out, head, scenario_text, options):
        from .args import check_out_folder
        self.dir = None if out is None else check_out_folder(out)
        self.head = dict(head, complete=False,
                         provenance=provenance(scenario_text, options))
        if self.dir is not None:
            self.dir.mkdir(parents=True, exist_ok=True)
            # "complete": false first, so that no state of the folder looks done
            write_json(self.dir / "metrics.json", self.head)
            (self.dir / "scenario.toml").write_text(scenario_text, encoding="utf-8")
        self.t0 = time.perf_counter()

    def finish(self, metrics: dict, tels: list, labels: list, error: str | None = None) -> dict:
        """Write the telemetry of the cases that have samples (if any) and the final
        metrics (``complete`` is ``error is None``); return the metrics."""
        m = dict(self.head)
        m.update(metrics)
        done = [t for t in tels if len(t["t"])]
        if done and self.dir is not None:
            save_telemetry(self.dir / "telemetry.npz", done, labels[:len(done)])
        m["wall_time_s"] = time.perf_counter() - self.t0
        m["complete"] = error is None
        if error:
            m["error"] = error
        if self.dir is not None:
            write_json(self.dir / "metrics.json", m)
        return m


def available_cpus() -> int:
    """The CPUs this process may run on (its affinity where the OS has one)."""
    import os
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def describe_error(e: BaseException) -> str:
    """How ``metrics.json`` records the exception that ended a run."""
    return f"{type(e).__name__}: {e}"
