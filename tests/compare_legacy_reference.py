"""The co-simulation reference logs (tests/reference.py) with the scalar laws and
with the frozen numpy laws (tests/legacy_control.py). Not a test.

``python tests/compare_legacy_reference.py [--only NAME ...] [--jobs 2]``

For each reference case (first 2 s, model backend): the run with the numpy
laws is checked against the stored hashes (it must still match bit for bit:
everything around the laws is unchanged), and the run with the scalar laws
against it, stream by stream: the first row that differs, or "=" if none.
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
import reference as R  # noqa: E402
from cosim import run as cosim_run  # noqa: E402


def first_row(a, b):
    """First index at which the row arrays differ (-1: equal); a length
    difference counts from the shorter one's end."""
    a, b = np.asarray(a), np.asarray(b)
    n = min(len(a), len(b)) if a.ndim else 0
    if a.ndim == 0 or b.ndim == 0:
        return -1 if np.array_equal(a, b, equal_nan=True) else 0
    eq = (a[:n] == b[:n]) | ((a[:n] != a[:n]) & (b[:n] != b[:n]))   # NaN == NaN
    eq = eq.reshape(n, -1).all(axis=1) if eq.ndim > 1 else eq
    bad = np.nonzero(~eq)[0]
    if len(bad):
        return int(bad[0])
    return -1 if len(a) == len(b) else n


def one(name):
    make = cosim_run.make_controller
    cosim_run.make_controller = legacy_control.make_controller
    try:
        old = R.run_streams(name)
    finally:
        cosim_run.make_controller = make
    new = R.run_streams(name)
    ref_problems = R.compare(name, old)
    rows = {k: first_row(old[k], new[k]) for k in sorted(set(old) | set(new))
            if k in old and k in new}
    lens = {k: len(np.asarray(new[k])) if np.asarray(new[k]).ndim else 0 for k in new}
    return name, ref_problems, rows, lens, R.compare(name, new)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", nargs="*", default=None)
    p.add_argument("--jobs", type=int, default=2)
    a = p.parse_args(argv)
    names = a.only or R.cases()
    with ProcessPoolExecutor(a.jobs) as ex:
        for name, ref_problems, rows, lens, new_problems in ex.map(one, names):
            tag = "numpy laws = stored reference" if not ref_problems else \
                "numpy laws DIFFER from the reference: " + "; ".join(ref_problems)
            diff = {k: v for k, v in rows.items() if v >= 0}
            print(f"{name}: {tag}; scalar laws vs numpy laws: "
                  + (", ".join(f"{k} from row {v} (of {lens[k]})" for k, v in diff.items())
                     if diff else "identical")
                  + f"; test_reference: {len(new_problems)} streams differ", flush=True)


if __name__ == "__main__":
    main()
