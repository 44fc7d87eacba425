"""Reference co-simulation logs: record them, and compare a run against them bit for bit.

A reference is the first ``REF_SECONDS`` of one scenario (its first case)
with one controller on the model backend, the scenario as it was shipped when
R1 was recorded (``tests/data/reference/scenarios/``, so that retuning the
shipped gains does not move the references): every bus transfer (start
cycle, kind, address, data, response), every output event of the SoPC (DAC
pins and the IRQ line, with their cycles), every DAC latch (cycle, channel,
code) and every telemetry array. Each stream is stored as its length, the
SHA-256 of its canonical bytes (dtype, shape, C-order data) and the SHA-256
of each chunk of ``CHUNK`` rows, so a mismatch names the stream and the
first chunk that differs while the files stay a few kB.

The references in ``tests/data/reference/`` are R2: recorded with the C
firmware in single precision (the co-simulation's default since issue 20) and
the calibrated cost model (the control job's measured cycles, the
µC/OS-II port's RTOS figures), so every stream differs from R1's from the
first job (the jobs end at other cycles). R1 was recorded with the scalar
control laws (``firmware/control/``, issue 15). R0, recorded from commit
6d98316 (the last commit before the speed work), held the numpy laws; R1
has the same bus transfers, SoPC outputs and DAC latches as R0 in all 20
cases (their hashes unchanged), and telemetry that differs in the last
bits of U, U_demand, Ze and est (the numpy laws' vectorised sums
rounded differently; ``tests/compare_legacy_reference.py`` shows where).
They are regenerated only when a change of the firmware's or the plant's
arithmetic is intended (see ``docs/performance.md``, "Exactness"). To record::

    python -m tests.reference record [--jobs 2] [--only rose-improved ...]

To look at a difference, record the same case at the pinned commit in a
worktree and diff the raw logs (``python -m tests.reference dump NAME``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from cosim.verify import streams_of

REF_DIR = Path(__file__).parent / "data" / "reference"
#: the scenario files the references were recorded with (the shipped ones of R1):
#: retuning a shipped scenario (omnisopc tune --apply) does not move the references
SCENARIO_DIR = REF_DIR / "scenarios"
REF_SECONDS = 2.0
CHUNK = 2000
SCENARIOS = ("limacon", "rose", "point", "archimedes", "rose4")
CONTROLLERS = ("adaptive", "polar", "cartesian", "improved")


def cases():
    """Every reference name, ``scenario-controller``."""
    return [f"{s}-{c}" for s in SCENARIOS for c in CONTROLLERS]


def run_streams(name, *, backend="model", seconds=REF_SECONDS, **kw):
    """Co-simulate reference case ``name``; return its streams as arrays."""
    from cosim.run import run_case_cosim
    from cosim.scenario import load_scenario
    scen, ctrl = name.split("-")
    sc = load_scenario(SCENARIO_DIR / f"{scen}.toml")
    tel, rep = run_case_cosim(sc, sc.cases[0], ctrl, seconds, backend=backend, trace=True,
                              **kw)
    return streams_of(tel, rep)


def _sha(a):
    a = np.ascontiguousarray(a)
    h = hashlib.sha256()
    h.update(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def digest(streams):
    """Length, whole and per-chunk SHA-256 of every stream."""
    out = {}
    for k, a in streams.items():
        a = np.asarray(a)
        n = len(a) if a.ndim else 0
        out[k] = {"n": n, "dtype": a.dtype.str, "shape": list(a.shape), "sha256": _sha(a),
                  "chunks": [_sha(a[i:i + CHUNK]) for i in range(0, n, CHUNK)]}
    return out


def compare(name, streams):
    """Differences between ``streams`` and the stored reference ``name`` (empty: identical)."""
    ref = json.loads((REF_DIR / f"{name}.json").read_text())["streams"]
    got = digest(streams)
    problems = []
    for k in sorted(set(ref) | set(got)):
        if k not in got:
            problems.append(f"{name}: stream {k!r} missing")
            continue
        if k not in ref:
            problems.append(f"{name}: stream {k!r} is not in the reference")
            continue
        r, g = ref[k], got[k]
        if r["sha256"] == g["sha256"]:
            continue
        if (r["dtype"], r["shape"]) != (g["dtype"], g["shape"]):
            problems.append(f"{name}: {k} is {g['dtype']} {g['shape']}, the reference "
                            f"{r['dtype']} {r['shape']}")
        first = next((i for i, (a, b) in enumerate(zip(r["chunks"], g["chunks"])) if a != b),
                     min(len(r["chunks"]), len(g["chunks"])))
        problems.append(f"{name}: {k} differs from row {first * CHUNK} on "
                        f"(rows {first * CHUNK}..{(first + 1) * CHUNK - 1})")
    return problems


def _record(name):
    s = run_streams(name)
    doc = {"case": name, "seconds": REF_SECONDS, "backend": "model", "seed": 0,
           "streams": digest(s)}
    (REF_DIR / f"{name}.json").write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    return name, {k: v["n"] for k, v in doc["streams"].items() if not k.startswith("tel.")}


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m tests.reference", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="record the references")
    r.add_argument("--jobs", type=int, default=2)
    r.add_argument("--only", nargs="*", default=None, help="names (scenario-controller)")
    d = sub.add_parser("dump", help="write the raw streams of one case to NAME.npz")
    d.add_argument("name")
    a = p.parse_args(argv)
    if a.cmd == "record":
        names = a.only or cases()
        bad = sorted(set(names) - set(cases()))
        if bad:
            p.error(f"unknown reference names {bad}; expected some of {cases()}")
        REF_DIR.mkdir(parents=True, exist_ok=True)
        with ProcessPoolExecutor(a.jobs) as ex:
            for name, sizes in ex.map(_record, names):
                print(name, sizes, flush=True)
    else:
        np.savez_compressed(f"{a.name}.npz", **run_streams(a.name))
    return 0


if __name__ == "__main__":
    sys.exit(main())
