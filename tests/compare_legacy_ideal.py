"""Ideal-mode closed loops with the scalar laws and with the frozen numpy laws
(tests/legacy_control.py): ``omnisopc ideal SCENARIO --controller C`` both ways.
Not a test (the slow test ``test_control_legacy.py::test_ideal_mode_agrees``
runs a short window); this prints the table of ``docs/controller.md``.

``python tests/compare_legacy_ideal.py [--scenarios ...] [--controllers ...]
[--duration S] [--jobs 2]``

For each scenario and controller: the settled RMS position error (the
scenario's ``metrics.steady_from`` on, every case pooled) and the whole-run
RMS of both implementations, their relative difference, and the largest
difference of the true trajectories (m).
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import legacy_control  # noqa: E402
from cosim import ideal  # noqa: E402
from cosim.metrics import combine_cases  # noqa: E402
from cosim.scenario import CONTROLLER_NAMES, load_scenario, scenario_names  # noqa: E402


def run(scenario: str, controller: str, legacy: bool, duration=None, cases=None) -> dict:
    """Telemetry of every case and the combined metrics, one implementation."""
    sc = load_scenario(scenario)
    make = ideal.make_controller
    if legacy:
        ideal.make_controller = legacy_control.make_controller
    try:
        dur = sc.duration if duration is None else duration
        sel = sc.cases if cases is None else sc.cases[:cases]
        tels = [ideal.run_case(sc, c, controller, dur) for c in sel]
    finally:
        ideal.make_controller = make
    return {"tels": tels, "m": combine_cases(tels, sc.hardware.u_max, sc.steady_from)}


def _pair(args):
    scen, ctrl, duration, cases = args
    new = run(scen, ctrl, False, duration, cases)
    old = run(scen, ctrl, True, duration, cases)
    dx = max(float(np.max(np.abs(np.asarray(a["x"])[:, :2] - np.asarray(b["x"])[:, :2])))
             for a, b in zip(new["tels"], old["tels"]))
    first = []
    for a, b in zip(new["tels"], old["tels"]):
        ne = np.nonzero(np.any(np.asarray(a["U"]) != np.asarray(b["U"]), axis=1))[0]
        first.append(int(ne[0]) if len(ne) else -1)
    return scen, ctrl, new["m"], old["m"], dx, min(first)


def compare(scenarios, controllers, duration=None, cases=None, jobs=2):
    jobs_ = [(s, c, duration, cases) for s in scenarios for c in controllers]
    with ProcessPoolExecutor(jobs) as ex:
        return list(ex.map(_pair, jobs_))


def _rel(a, b):
    if a is None or b is None:
        return float("nan")
    return abs(a - b) / max(abs(b), 1e-300)


def table(rows) -> str:
    out = ["| scenario | controller | settled RMS scalar (m) | settled RMS numpy (m) | rel. diff "
           "| whole RMS rel. diff | max |x_scalar - x_numpy| (m) | first sample with U differing |",
           "|---|---|---|---|---|---|---|---|"]
    for scen, ctrl, mn, mo, dx, first in rows:
        sn, so = mn["steady"]["rms_pos_err"], mo["steady"]["rms_pos_err"]
        wn, wo = mn["whole"]["rms_pos_err"], mo["whole"]["rms_pos_err"]
        out.append(f"| {scen} | {ctrl} | {sn:.9g} | {so:.9g} | {_rel(sn, so):.1e} | "
                   f"{_rel(wn, wo):.1e} | {dx:.1e} | {first} |")
    return "\n".join(out)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenarios", nargs="+", default=scenario_names())
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLER_NAMES))
    p.add_argument("--duration", type=float, default=None)
    p.add_argument("--cases", type=int, default=None, help="first N cases only")
    p.add_argument("--jobs", type=int, default=2)
    a = p.parse_args(argv)
    print(table(compare(a.scenarios, a.controllers, a.duration, a.cases, a.jobs)))


if __name__ == "__main__":
    main()
