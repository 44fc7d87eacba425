"""Time one ``Controller.update()`` per law: the scalar laws of
:mod:`firmware.control` against the frozen numpy laws of
:mod:`legacy_control` (the code before the scalar rewrite). Not a test.

``python tests/bench_control.py [--scenario archimedes] [--calls 2000] [--runs 5]``

Each run builds the controller afresh and calls ``update`` on ``calls``
measurements near the scenario's reference (1 mm / 1 mrad / 5 mm/s noise,
drawn once), as the firmware does: ``Measurement`` of numpy arrays at
``t = k T``. The figure is the CPU time of the process over the run
(``time.process_time``: on a shared machine wall time counts the other
jobs) divided by ``calls`` (µs); min / median / max over ``runs``; the
numpy and scalar runs of a law alternate. The reference evaluation
(``reference.at(t)``) is part of ``update`` and so of the figure.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import legacy_control  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402
from firmware import control  # noqa: E402
from firmware import kinematics as kin  # noqa: E402


def measurements(sc, n, seed=0):
    """``n`` (t, Measurement) pairs near the first case's reference."""
    rng = np.random.default_rng(seed)
    ref = sc.cases[0].reference
    T = sc.hardware.dt
    L = sc.plant.L
    out = []
    for k in range(n):
        t = k * T
        s = ref.at(t)
        pose = s.pose + rng.normal(0, [1e-3, 1e-3, 1e-3])
        rate = s.pose_rate + rng.normal(0, [5e-3, 5e-3, 5e-3])
        V = kin.rim_speeds(float(pose[2]), L, *(float(v) for v in rate))
        out.append((t, control.Measurement(np.array(pose), np.array(rate), np.array(V))))
    return out


def bench(make, name, sc, meas, runs):
    per = []
    for _ in range(runs):
        ctrl = make(name, sc.cases[0].reference, sc.hardware.dt, sc.hardware.u_max,
                    **sc.controller_params(name))
        upd = ctrl.update
        t0 = time.process_time()
        for t, m in meas:
            upd(m, t)
        per.append((time.process_time() - t0) / len(meas) * 1e6)
    return min(per), statistics.median(per), max(per)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="archimedes")
    p.add_argument("--calls", type=int, default=2000)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--laws", nargs="+", default=list(control.CONTROLLERS))
    a = p.parse_args(argv)
    sc = load_scenario(a.scenario)
    meas = measurements(sc, a.calls)
    print(f"{a.scenario}, {a.calls} calls x {a.runs} runs, µs per update (min / median / max)")
    print("| law | numpy (before) | scalar (after) | speed-up (median) |")
    print("|---|---|---|---|")
    for name in a.laws:
        old, new = [], []
        for _ in range(a.runs):
            if name in legacy_control.CONTROLLERS:
                old += bench(legacy_control.make_controller, name, sc, meas, 1)[:1]
            new += bench(control.make_controller, name, sc, meas, 1)[:1]
        old = (min(old), statistics.median(old), max(old)) if old else (math.nan,) * 3
        new = (min(new), statistics.median(new), max(new))
        f = lambda v: " / ".join(f"{x:.1f}" for x in v)  # noqa: E731
        print(f"| {name} | {f(old)} | {f(new)} | {old[1] / new[1]:.1f}x |")


if __name__ == "__main__":
    main()
