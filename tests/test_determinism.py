"""Determinism: the same scenario and seed give bit-identical run folders.

The runs of :func:`runs` (co-simulation on the model backend, ideal and
sampled mode; one case and several cases, so that the seed of each case is
taken too) are made twice in this process and once in another, with another
``PYTHONHASHSEED``. ``telemetry.npz`` must be equal byte for byte in every
array (NaNs where they are), and ``metrics.json`` equal but for the keys of
:data:`cosim.runner.WALL_CLOCK_KEYS` (wall-clock time and speed; everything
else, provenance included, is a function of the scenario, the options and
the code). pysim and verilator are left out: 2 ms of pysim take over a minute
here and verilator a build of about one; ``make verify`` and
tests/test_backends.py hold them to the model backend's logs, cycle for cycle.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from cosim.runner import WALL_CLOCK_KEYS

ROOT = Path(__file__).resolve().parent.parent
SECONDS = 0.1


def runs(out):
    """Every run of the test into folder ``out``."""
    from cosim.ideal import run_ideal
    from cosim.run import run_cosim
    from cosim.sampled import run_sampled
    out = Path(out)
    run_cosim("limacon", backend="model", duration=SECONDS, seed=7, out=out / "cosim",
              plots=False, progress=False)
    run_cosim("point", backend="model", duration=SECONDS, seed=3, cases=[0, 5],
              out=out / "cosim-point", plots=False, progress=False)
    run_ideal("rose", duration=SECONDS, out=out / "ideal", plots=False, progress=False)
    run_sampled("point", duration=SECONDS, seed=11, out=out / "sampled", progress=False)


def _strip(m):
    if isinstance(m, dict):
        return {k: _strip(v) for k, v in m.items() if k not in WALL_CLOCK_KEYS}
    if isinstance(m, list):
        return [_strip(v) for v in m]
    return m


def _folder(d: Path):
    m = json.loads((d / "metrics.json").read_text())
    with np.load(d / "telemetry.npz", allow_pickle=False) as z:
        tel = {k: (z[k].dtype.str, z[k].shape, z[k].tobytes()) for k in z.files}
    return m, tel


def test_runs_are_bit_identical_in_one_process_and_across_two(tmp_path):
    runs(tmp_path / "a")
    runs(tmp_path / "b")
    env = dict(os.environ, PYTHONHASHSEED="12345")
    subprocess.run([sys.executable, "-c",
                    "import sys; sys.path.insert(0, 'tests'); import test_determinism as t; "
                    "t.runs(sys.argv[1])", str(tmp_path / "c")],
                   cwd=ROOT, env=env, check=True, timeout=300)
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == ["cosim", "cosim-point", "ideal", "sampled"]
    for name in names:
        m0, t0 = _folder(tmp_path / "a" / name)
        assert m0["complete"] is True and len(t0["t"][2]) > 0
        assert "wall_time_s" in m0                 # what is left out is there
        for other in "bc":
            m, t = _folder(tmp_path / other / name)
            assert sorted(t) == sorted(t0), name
            for k in t0:
                assert t[k] == t0[k], f"{name}: telemetry {k} differs ({other})"
            assert _strip(m) == _strip(m0), f"{name}: metrics.json differs ({other})"
