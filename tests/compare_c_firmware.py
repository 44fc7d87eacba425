"""Co-simulated closed loops with the C firmware (``omnisopc run --firmware c``)
and with the Python float32 laws. Not a test (the slow test
``test_firmware_c.py::test_closed_loop_with_the_targets_libm_within_tolerance``
runs a short window); this prints the agreement table of ``docs/firmware.md``.

``python tests/compare_c_firmware.py [--scenarios ...] [--controllers ...]
[--duration S] [--libm target|host]``

For each scenario (its first case) and controller: whether the charged
cycles (release, snapshot, DAC write of every period) are equal; the
periods until the first DAC code differs; the largest difference of the
true position (m), heading (rad) and tracking error (m); the largest
voltage difference (V); the whole-run RMS position error of both.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import firmware.c as fc  # noqa: E402
from cosim.run import run_case_cosim  # noqa: E402
from cosim.scenario import CONTROLLER_NAMES, load_scenario, scenario_names  # noqa: E402


def compare(scenario: str, law: str, duration: float) -> dict:
    sc = load_scenario(scenario)
    py32 = dataclasses.replace(sc, gains={**sc.gains, law: dict(sc.gains[law], float32=True)})
    dur = min(duration, sc.duration)
    a, _ = run_case_cosim(py32, py32.cases[0], law, dur, firmware="python")
    b, _ = run_case_cosim(sc, sc.cases[0], law, dur, firmware="c")
    cycles = all(np.array_equal(a[k], b[k]) for k in ("release_cycle", "snap_cycle",
                                                      "dac_cycle"))
    codes = np.any(a["dac_value"] != b["dac_value"], axis=1)
    rms = [float(np.sqrt(np.mean(t["pos_err"] ** 2))) for t in (a, b)]
    return {
        "scenario": scenario, "controller": law, "seconds": dur, "cycles_equal": cycles,
        "first_code_diff": int(np.argmax(codes)) if codes.any() else None,
        "dpos": float(np.max(np.hypot(*(a["x"][:, :2] - b["x"][:, :2]).T))),
        "dtheta": float(np.max(np.abs(a["x"][:, 2] - b["x"][:, 2]))),
        "derr": float(np.max(np.abs(a["pos_err"] - b["pos_err"]))),
        "dU": float(np.max(np.abs(a["U"] - b["U"]))),
        "rms_py": rms[0], "rms_c": rms[1],
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenarios", nargs="+", default=scenario_names())
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLER_NAMES))
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--libm", choices=("target", "host"), default="target")
    args = p.parse_args(argv)
    fc.DEFAULT_LIBM = args.libm
    print("| scenario | controller | s | cycles equal | first DAC code diff (period) | "
          "max Δpos (m) | max Δθ (rad) | max Δ pos err (m) | max ΔU (V) | RMS pos err "
          "Python / C (m) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for s in args.scenarios:
        for c in args.controllers:
            r = compare(s, c, args.duration)
            print(f"| {s} | {c} | {r['seconds']:g} | {'yes' if r['cycles_equal'] else 'NO'} | "
                  f"{r['first_code_diff'] if r['first_code_diff'] is not None else 'none'} | "
                  f"{r['dpos']:.2e} | {r['dtheta']:.2e} | {r['derr']:.2e} | {r['dU']:.2f} | "
                  f"{r['rms_py']:.5f} / {r['rms_c']:.5f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
