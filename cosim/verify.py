"""Whole-scenario differential runs: the model backend against the RTL
(``omnisopc verify``, ``make verify``).

For every shipped scenario (its first case, its own controller unless
``--controllers`` says otherwise) the closed loop is co-simulated twice from
the same scenario and seed, once on the native golden models (``model``) and
once on the generated Verilog compiled by Verilator (``verilator``), and the
runs must be identical: every bus transfer (start cycle, kind, address, data,
response), every output and IRQ event with its cycle, every DAC latch, and
every telemetry array, bit for bit. The first difference is reported with
the stream, the row and both values.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

__all__ = ["streams_of", "first_difference", "differential", "add_parser"]

_KIND = {"read": 0, "write": 1}


def streams_of(tel: dict, report: dict) -> dict:
    """The logs of a traced co-simulation (``run_case_cosim(..., trace=True)``) as
    arrays: ``transfers`` (start, kind, address, data, response), ``outputs``
    (cycle, port index, value; ``output_ports`` names the ports), ``latches``
    (cycle, channel, code), and ``tel.<key>`` for every numeric telemetry array."""
    tr = report["trace"]
    ports = sorted({p for _, p, _ in tr["outputs"]})
    out = {
        "transfers": np.array([(c, _KIND[k], a, d, r) for c, k, a, d, r in tr["transfers"]],
                              dtype=np.int64).reshape(-1, 5),
        "outputs": np.array([(c, ports.index(p), v) for c, p, v in tr["outputs"]],
                            dtype=np.int64).reshape(-1, 3),
        "output_ports": np.array(ports),
        "latches": np.array(tr["latches"], dtype=np.int64).reshape(-1, 3),
    }
    for k, v in sorted(tel.items()):
        a = np.asarray(v)
        if a.dtype.kind in "fiub":
            out[f"tel.{k}"] = a
    return out


def first_difference(a: dict, b: dict):
    """``None`` if the two stream sets are identical (NaN equal to NaN), else a
    sentence naming the stream, the first differing row and both values."""
    for k in sorted(set(a) | set(b)):
        if k not in a or k not in b:
            return f"stream {k!r} is only in the {'first' if k in a else 'second'} run"
        x, y = np.asarray(a[k]), np.asarray(b[k])
        if x.shape != y.shape:
            n = min(len(x), len(y))
            row = _first_row(x[:n], y[:n])
            return (f"{k}: {len(x)} rows against {len(y)}" +
                    (f"; the first {n} rows agree" if row is None else
                     f"; row {row} differs: {x[row].tolist()} != {y[row].tolist()}"))
        row = _first_row(x, y)
        if row is not None:
            return f"{k}: row {row} differs: {x[row].tolist()} != {y[row].tolist()}"
    return None


def _first_row(x, y):
    if x.dtype.kind == "f" or y.dtype.kind == "f":
        eq = (x == y) | (np.isnan(x) & np.isnan(y))
    else:
        eq = x == y
    eq = eq.reshape(len(eq), -1).all(axis=1) if eq.ndim > 1 else eq
    bad = np.nonzero(~eq)[0]
    return int(bad[0]) if len(bad) else None


def differential(scenario: str, controller: str | None, seconds: float, *, seed=0,
                 backends=("model", "verilator"), qep=None) -> dict:
    """Run one scenario on two backends; return the comparison. ``qep``: the QEP
    block (:data:`cosim.scenario.QEP_BLOCKS`; None: the scenario's)."""
    from hdl.spec.qep import block_name
    from .run import run_case_cosim
    from .scenario import load_scenario, with_rates
    sc = load_scenario(scenario)
    hw = with_rates(sc, qep=qep)
    controller = controller or sc.controller
    runs, walls = [], []
    for be in backends:
        t0 = time.perf_counter()
        tel, rep = run_case_cosim(sc, sc.cases[0], controller, seconds, backend=be, seed=seed,
                                  trace=True, hw=hw)
        walls.append(time.perf_counter() - t0)
        runs.append(streams_of(tel, rep))
    diff = first_difference(*runs)
    return {"scenario": sc.name, "controller": controller, "seconds": seconds,
            "qep": block_name(hw.qep_tdm),
            "backends": list(backends), "wall_s": walls, "identical": diff is None,
            "difference": diff,
            "rows": {k: int(len(v)) for k, v in runs[0].items() if not k.startswith("tel.")}}


def _one(job):
    name, controller, seconds, seed, qep = job
    return differential(name, controller, seconds, seed=seed, qep=qep)


def _cmd(args) -> int:
    from .scenario import load_scenario, scenario_names
    names = args.scenarios or scenario_names()
    for name in names:                  # every name checked before the first run
        load_scenario(name)
    jobs = [(name, args.controller, args.seconds, args.seed, args.qep) for name in names]
    print(f"{len(jobs)} differential run(s) of {args.seconds:g} s, model vs verilator, "
          f"{args.jobs} at a time ...", file=sys.stderr, flush=True)
    results = []
    if args.jobs > 1 and len(jobs) > 1:
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(min(args.jobs, len(jobs))) as pool:
            it = pool.map(_one, jobs)
            for r in it:
                results.append(_say(r, args.seconds))
    else:
        results = [_say(_one(j), args.seconds) for j in jobs]
    if args.out:
        from .runner import write_json
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_json(args.out, {"seconds": args.seconds, "seed": args.seed,
                                    "runs": results})
        print(f"wrote {args.out}", file=sys.stderr)
    bad = sum(not r["identical"] for r in results)
    print(f"{len(results) - bad} of {len(results)} identical", flush=True)
    return 1 if bad else 0


def _say(r, seconds):
    verdict = "identical" if r["identical"] else f"DIFFERENT: {r['difference']}"
    print(f"{r['scenario']}/{r['controller']} ({r['qep']} QEP) {seconds:g} s, model vs "
          f"verilator "
          f"({r['rows']['transfers']} transfers, {r['rows']['outputs']} output events, "
          f"{r['rows']['latches']} latches; {r['wall_s'][0]:.1f} s / {r['wall_s'][1]:.1f} s "
          f"wall): {verdict}", flush=True)
    return r


def add_parser(subparsers):
    from .args import nonneg_int, out_file, positive_int, seconds
    from .scenario import CONTROLLER_NAMES, QEP_BLOCKS
    p = subparsers.add_parser("verify", help="differential runs: model backend vs the "
                                             "Verilated RTL, every log and array equal",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenarios", nargs="*", help="scenario names (default: every shipped one)")
    p.add_argument("--seconds", type=seconds, default=5.0,
                   help="simulated seconds of each run (default 5)")
    p.add_argument("--controller", choices=CONTROLLER_NAMES, default=None,
                   help="controller (default: the scenario's)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="seed (encoder phases)")
    p.add_argument("--jobs", type=positive_int, default=1,
                   help="scenarios run at once (default 1)")
    p.add_argument("--qep", choices=sorted(QEP_BLOCKS), default=None,
                   help="the QEP block (channel or tdm; default: each scenario's)")
    p.add_argument("--out", type=out_file, default=None, help="write the results as JSON here")
    p.set_defaults(func=_cmd)
    return p


if __name__ == "__main__":
    from .cli import main
    sys.exit(main(["verify", *sys.argv[1:]]))
