"""Benchmarks: ``omnisopc bench`` (``make bench``). Not a test.

**Scenarios** (the default). For every shipped scenario (its first case) and
each controller asked for (default: the improved law and the paper's law,
``improved,adaptive``), the same run in every mode:

``ideal``
    the controller on the plant with exact measurements (:mod:`cosim.ideal`);
``sampled``
    the firmware's measurement chain and the DAC, without the RTL
    (:mod:`cosim.sampled`);
``model``
    the co-simulation on the native cycle-exact models (:mod:`cosim.run`);
``verilator``
    the co-simulation on the generated Verilog compiled by Verilator;
``pysim``
    the co-simulation on Amaranth's simulator (short windows only);

each run ``--repeats`` times; the figures are min/median/max of the real-time
factor (simulated seconds per wall second), of CPU seconds, and for the
co-simulations encoder edges and bus transfers per simulated and per wall
second, and the co-simulation's wall time against the sampled mode's on the
same run. ``ideal``, ``sampled`` and ``model`` run the scenario's whole
duration (``--duration`` shortens it); ``verilator`` and ``pysim`` the first
``--verilator-seconds`` / ``--pysim-seconds`` (their factor is over that
stretch, the run's length scales with it). Wall time on a shared machine is
noisy: the median is the figure to quote, min and max say how noisy.
With ``--profile``, each mode but the ideal runs once more under cProfile,
untimed, and the table after the first says where the loop's own time went,
by part (:func:`cosim.runner.profile_parts`: the native engine, the C
firmware, the Python firmware, the run loop, the rest; ``profile_parts_s``
in ``bench.json``).

**Hardware workload** (``--workload``). For a fixed workload at 50 MHz it
measures, per backend:

``free``
    advance in plant windows of 25 000 cycles (half a 1 ms control period,
    as the engine does) with the pin schedule of three encoder channels at
    60 k edges/s each (simulated time), stopping at output changes;
``bus``
    the same plus 30 Avalon-MM transfers at the start of every 1 ms control
    period (QEP, timer and status reads; DAC writes that start latch
    sequences), each handed the pending pin schedule like the engine does;
``call``
    the cost of one ``advance(1)`` call (Python ↔ model overhead);

figures are cycles per second of wall time (and of process CPU time: other
jobs on the machine inflate wall time).

Both write ``build/bench.json`` (``--out``) and print a table.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time

__all__ = ["workload_pins", "bench_backend", "hardware_bench", "scenario_bench", "MODES",
           "add_parser"]

CLOCK_HZ = 50_000_000
PERIOD = CLOCK_HZ // 1000          # 1 ms control period
WINDOW = PERIOD // 2               # the engine's default plant window
EDGES_PER_S = 60_000               # per channel
CHANNELS = 3
TRANSFERS_PER_PERIOD = 30
QUAD = ((0, 0), (1, 0), (1, 1), (0, 1))


def workload_pins(c0, c1, state):
    """Quadrature pin events of three channels in cycles ``[c0, c1)``: each
    channel steps every ``CLOCK_HZ / EDGES_PER_S`` cycles, staggered."""
    step = CLOCK_HZ // EDGES_PER_S
    out = []
    q = state.setdefault("q", [0] * CHANNELS)
    nxt = state.setdefault("next", [c0 + ch * step // CHANNELS + 1 for ch in range(CHANNELS)])
    while True:
        ch = min(range(CHANNELS), key=lambda i: nxt[i])
        c = nxt[ch]
        if c >= c1:
            break
        q[ch] += 1
        bits = [QUAD[s % 4] for s in q]
        out.append((c, "qep__a", sum(b[0] << i for i, b in enumerate(bits))))
        out.append((c, "qep__b", sum(b[1] << i for i, b in enumerate(bits))))
        nxt[ch] = c + step
    return out


def _transfers(mm):
    reads = [mm.addr("qep", "snapshot"), mm.addr("qep", "ch0_snap_pos"),
             mm.addr("qep", "ch1_snap_pos"), mm.addr("qep", "ch2_snap_pos"),
             mm.addr("qep", "ch0_snap_delta"), mm.addr("qep", "ch1_snap_delta"),
             mm.addr("qep", "ch2_snap_delta"), mm.addr("qep", "ch0_status"),
             mm.addr("timer", "status"), mm.addr("intc", "pending"),
             mm.addr("dac", "status")]
    writes = [mm.addr("dac", "ch0"), mm.addr("dac", "ch1"), mm.addr("dac", "ch2")]
    ops = []
    for i in range(TRANSFERS_PER_PERIOD - len(writes)):
        ops.append(("r", reads[i % len(reads)]))
    ops += [("w", a) for a in writes]
    return ops


def bench_backend(be, cycles, *, bus):
    """Run the workload for ``cycles`` cycles on ``be``; return figures."""
    state = {}
    ops = _transfers(be.memory_map) if bus else []
    c_end = be.cycle + cycles
    pins = []
    wall0, cpu0 = time.perf_counter(), time.process_time()
    calls = transfers = events = 0
    value = 0
    next_period = be.cycle
    while be.cycle < c_end:
        if bus and be.cycle >= next_period:
            for kind, a in ops:
                lim = be.cycle + 300
                cut = 0
                while cut < len(pins) and pins[cut][0] < lim:
                    cut += 1
                if kind == "r":
                    res = be.read(a, pins=pins[:cut])
                else:
                    value = (value + 37) & 0x7FF
                    res = be.write(a, value, pins=pins[:cut])
                del pins[:res.pins_used]
                transfers += 1
                calls += 1
            next_period += PERIOD
        w_end = min(c_end, be.cycle + WINDOW, next_period if bus else c_end)
        if not pins or pins[-1][0] < w_end:
            start = pins[-1][0] + 1 if pins else be.cycle
            pins += workload_pins(max(start, be.cycle), w_end + WINDOW, state)
        while be.cycle < w_end:
            cut = 0
            n = len(pins)
            while cut < n and pins[cut][0] < w_end:
                cut += 1
            res = be.advance(w_end - be.cycle, pins[:cut], stop_on_output=True)
            del pins[:res.pins_used]
            calls += 1
            events += len(be.take_output_events())
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    done = be.cycle - (c_end - cycles)
    return {"cycles": done, "wall_s": round(wall, 4), "cpu_s": round(cpu, 4),
            "cycles_per_s": round(done / wall), "cycles_per_cpu_s": round(done / cpu),
            "real_time_factor": round(done / CLOCK_HZ / wall, 6), "calls": calls,
            "transfers": transfers, "output_events": events}


def _call_overhead(be, n=2000):
    t0 = time.perf_counter()
    for _ in range(n):
        be.advance(1)
    per = (time.perf_counter() - t0) / n
    return round(per * 1e6, 2)


def _make(name, **opts):
    from hdl.sopc import SoPCConfig
    from .backend import make_backend
    return make_backend(name, SoPCConfig(clock_hz=CLOCK_HZ), **opts)


def hardware_bench(*, backends=("pysim", "model", "verilator"), cycles=None, log=print):
    """The synthetic hardware workload on each backend (see the module docs)."""
    from .args import UserError
    from .backend import BACKENDS
    unknown = [b for b in backends if b not in BACKENDS]
    if unknown:
        raise UserError(f"backends {unknown!r}, expected some of {sorted(BACKENDS)}")
    cycles = dict({"pysim": 100_000, "model": 2_000_000, "verilator": 4_000_000,
                   "verilator-noskip": 2_000_000}, **(cycles or {}))
    result = {"workload": {"clock_hz": CLOCK_HZ, "window_cycles": WINDOW,
                           "edges_per_s_per_channel": EDGES_PER_S, "channels": CHANNELS,
                           "transfers_per_ms": TRANSFERS_PER_PERIOD},
              "backends": {}}
    variants = []
    for name in backends:
        variants.append((name, name, {}))
        if name == "verilator":
            variants.append(("verilator-noskip", "verilator", {"skip_ico": False}))
    for label, name, opts in variants:
        log(f"{label}: building/starting ...")
        try:
            t0 = time.perf_counter()
            be = _make(name, **opts)
            setup = time.perf_counter() - t0
        except Exception as e:
            result["backends"][label] = {"available": False, "reason": f"{e}"}
            log(f"{label}: unavailable: {e}")
            continue
        try:
            entry = {"available": True, "setup_s": round(setup, 2)}
            build = getattr(be, "build", None)
            if build is not None:
                entry["build"] = {"key": build.key, "built_now": build.built,
                                  "seconds": round(build.seconds, 1),
                                  "skip_ico": build.skip_ico, "fast_edge": build.fast_edge}
            entry["call_overhead_us"] = _call_overhead(be, 200 if name == "pysim" else 5000)
            entry["free"] = bench_backend(be, cycles[label], bus=False)
            entry["bus"] = bench_backend(be, cycles[label], bus=True)
        finally:
            be.close()
        result["backends"][label] = entry
        log(f"{label:17s} free {entry['free']['cycles_per_s']:>11,} cyc/s "
            f"(cpu {entry['free']['cycles_per_cpu_s']:>11,})   bus "
            f"{entry['bus']['cycles_per_s']:>11,} cyc/s (cpu "
            f"{entry['bus']['cycles_per_cpu_s']:>11,})   call {entry['call_overhead_us']} us")
    return result


# -- scenarios in every mode ------------------------------------------------------------
#: ``model-tdm``: the model backend with the time-multiplexed QEP block (``--qep tdm``)
MODES = ("ideal", "sampled", "model", "model-tdm", "verilator", "pysim")
DEFAULT_MODES = ("ideal", "sampled", "model", "model-tdm", "verilator")
DEFAULT_CONTROLLERS = ("improved", "adaptive")


def _one_run(sc, controller, mode, seconds, profile=None):
    """Run the first case of ``sc`` for ``seconds`` in ``mode``; return its figures
    (``profile``: a :class:`cProfile.Profile` around the loop, not the ideal mode's)."""
    case = sc.cases[0]
    wall0, cpu0 = time.perf_counter(), time.process_time()
    extra = {}
    if mode == "ideal":
        from .ideal import run_case
        run_case(sc, case, controller, seconds)
    elif mode == "sampled":
        from .sampled import run_case_sampled
        run_case_sampled(sc, case, controller, seconds, profile=profile)
    else:
        from .run import run_case_cosim
        from .scenario import with_rates
        backend, _, qep = mode.partition("-")
        _tel, rep = run_case_cosim(sc, case, controller, seconds, backend=backend,
                                   hw=with_rates(sc, qep=qep or None), profile=profile)
        e = rep["engine"]
        extra = {"loop_wall_s": e["wall_s"], "edges": e["encoder_pin_events"],
                 "transfers": e["bus_transfers"], "cycles": e["cycles"]}
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    return dict(wall_s=wall, cpu_s=cpu, **extra)


def _stats(values):
    v = sorted(values)
    return {"min": v[0], "median": statistics.median(v), "max": v[-1]}


def _summary(runs, seconds):
    out = {"simulated_s": seconds, "repeats": len(runs),
           "real_time_factor": _stats([seconds / r["wall_s"] for r in runs]),
           "wall_s": _stats([r["wall_s"] for r in runs]),
           "cpu_s": _stats([r["cpu_s"] for r in runs])}
    if "edges" in runs[0]:
        out["edges_per_simulated_s"] = runs[0]["edges"] / seconds
        out["transfers_per_simulated_s"] = runs[0]["transfers"] / seconds
        out["edges_per_wall_s"] = _stats([r["edges"] / r["wall_s"] for r in runs])
        out["transfers_per_wall_s"] = _stats([r["transfers"] / r["wall_s"] for r in runs])
    return out


def scenario_bench(scenarios=None, *, controllers=DEFAULT_CONTROLLERS, modes=DEFAULT_MODES,
                   repeats=3, duration=None, verilator_seconds=0.2, pysim_seconds=0.005,
                   profile=False, log=print):
    """Every scenario x controller x mode, ``repeats`` times (see the module docs).

    ``profile``: one more run of each mode but the ideal, under cProfile and
    not timed, whose own time per part (:func:`cosim.runner.profile_parts`)
    goes into the mode's ``"profile_parts_s"``."""
    from .scenario import CONTROLLER_NAMES, ScenarioError, load_scenario, scenario_names
    for m in modes:
        if m not in MODES:
            raise ScenarioError(f"mode {m!r}, expected some of {list(MODES)}")
    for c in controllers:
        if c not in CONTROLLER_NAMES:
            raise ScenarioError(f"controller {c!r}, expected some of {list(CONTROLLER_NAMES)}")
    if repeats < 1:
        raise ScenarioError(f"repeats {repeats!r}, expected >= 1")
    from .args import check_seconds
    for key, v in (("duration", duration), ("verilator_seconds", verilator_seconds),
                   ("pysim_seconds", pysim_seconds)):
        if v is not None:
            check_seconds(v, key)
    names = list(scenarios or scenario_names())
    loaded = {name: load_scenario(name) for name in names}     # every name checked first
    short = {"verilator": verilator_seconds, "pysim": pysim_seconds}
    table = []
    if "verilator" in modes:                    # build (or find cached) before timing
        from .backend import BackendError
        try:
            _make("verilator").close()
        except BackendError as e:
            log(f"verilator: unavailable ({e}); left out")
            modes = tuple(m for m in modes if m != "verilator")
    profiled = [m for m in modes if m != "ideal"] if profile else []
    total = len(names) * len(controllers) * (len(modes) * repeats + len(profiled))
    done = 0
    for name in names:
        sc = loaded[name]
        for ctl in controllers:
            row = {"scenario": sc.name, "controller": ctl, "duration_s": sc.duration,
                   "modes": {}}
            for mode in modes:
                seconds = min(short.get(mode, duration or sc.duration), sc.duration)
                if duration:
                    seconds = min(seconds, duration)
                runs = []
                for k in range(repeats):
                    done += 1
                    log(f"[{done}/{total}] {sc.name}/{ctl} {mode} {seconds:g} s "
                        f"(run {k + 1} of {repeats}) ...")
                    runs.append(_one_run(sc, ctl, mode, seconds))
                row["modes"][mode] = _summary(runs, seconds)
                if mode in profiled:
                    import cProfile
                    from .runner import profile_parts
                    done += 1
                    log(f"[{done}/{total}] {sc.name}/{ctl} {mode} {seconds:g} s "
                        "(under cProfile, not timed) ...")
                    prof = cProfile.Profile()
                    _one_run(sc, ctl, mode, seconds, profile=prof)
                    row["modes"][mode]["profile_parts_s"] = profile_parts(prof)
            s, m = row["modes"].get("sampled"), row["modes"].get("model")
            if s and m and s["simulated_s"] == m["simulated_s"]:
                row["cosim_over_sampled_wall"] = m["wall_s"]["median"] / s["wall_s"]["median"]
            table.append(row)
    return table


def _fmt_rtf(entry, row_s):
    """``median× (min–max)``, with ``[n s]`` when the mode ran other than ``row_s``."""
    if entry is None:
        return "—"
    r = entry["real_time_factor"]
    return (f"{r['median']:.3g}× ({r['min']:.3g}–{r['max']:.3g})"
            + ("" if entry["simulated_s"] == row_s else f" [{entry['simulated_s']:g} s]"))


def format_table(table, modes) -> str:
    """The bench as a Markdown table: median (min–max) real-time factor per mode
    (``[n s]``: that mode ran a shorter stretch); edges and transfers per
    simulated second of the co-simulation; its wall time over the sampled mode's."""
    head = ["scenario", "law", "simulated s"] + list(modes) + ["edges/s", "transfers/s", "cosim/sampled"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in table:
        m = row["modes"].get("model") or row["modes"].get("verilator") or {}
        s = m.get("simulated_s", row["duration_s"])
        cells = [row["scenario"], row["controller"], f"{s:g}"]
        cells += [_fmt_rtf(row["modes"].get(k), s) for k in modes]
        cells += [f"{m['edges_per_simulated_s']:,.0f}" if "edges_per_simulated_s" in m else "—",
                  f"{m['transfers_per_simulated_s']:,.0f}"
                  if "transfers_per_simulated_s" in m else "—",
                  f"{row['cosim_over_sampled_wall']:.2f}"
                  if "cosim_over_sampled_wall" in row else "—"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def format_profile_table(table) -> str:
    """The ``profile`` runs as a Markdown table: per scenario, law and mode, the
    share of the loop's own time under cProfile of each part
    (:data:`cosim.runner.PROFILE_GROUPS`); empty when there were none."""
    from .runner import PROFILE_GROUPS
    keys = [k for k, _, _ in PROFILE_GROUPS]
    rows = [(r, mode, e["profile_parts_s"]) for r in table for mode, e in r["modes"].items()
            if "profile_parts_s" in e]
    if not rows:
        return ""
    lines = ["where the loop's own time goes under cProfile (the Python parts inflated by "
             "the profiler; the native share is a lower bound):", "",
             "| scenario | law | mode | " + " | ".join(keys) + " |",
             "|" + "---|" * 3 + "---:|" * len(keys)]
    for r, mode, parts in rows:
        total = sum(parts.values()) or 1.0
        lines.append(f"| {r['scenario']} | {r['controller']} | {mode} | "
                     + " | ".join(f"{100 * parts[k] / total:.0f} %" for k in keys) + " |")
    return "\n".join(lines)


def _machine():
    import os
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = None
    return {"python": sys.version.split()[0], "platform": platform.platform(),
            "cpus": os.cpu_count(), "load_1min_at_start": load}


def add_parser(sub):
    from .args import names, out_file, positive_int, seconds
    from .backend import BACKENDS
    from .scenario import CONTROLLER_NAMES
    p = sub.add_parser("bench", help="real-time factors of every scenario in every mode "
                                     "(writes build/bench.json)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenarios", nargs="*", help="scenario names (default: every shipped one)")
    p.add_argument("--controllers", type=names(CONTROLLER_NAMES, "controllers"),
                   default=DEFAULT_CONTROLLERS,
                   help="comma-separated controllers (default: improved,adaptive)")
    p.add_argument("--modes", type=names(MODES, "modes"), default=DEFAULT_MODES,
                   help=f"comma-separated modes, of {','.join(MODES)} "
                        f"(default: {','.join(DEFAULT_MODES)})")
    p.add_argument("--repeats", type=positive_int, default=3, help="runs of each (default 3)")
    p.add_argument("--duration", type=seconds, default=None,
                   help="simulated seconds of each run (default: the scenario's whole duration)")
    p.add_argument("--verilator-seconds", type=seconds, default=0.2,
                   help="simulated seconds of the verilator runs (default 0.2)")
    p.add_argument("--pysim-seconds", type=seconds, default=0.005,
                   help="simulated seconds of the pysim runs (default 0.005)")
    p.add_argument("--profile", action="store_true",
                   help="one more run of each mode but ideal, under cProfile and not timed: "
                        "the loop's own time by part (native engine, C firmware, Python "
                        "firmware, the run loop, other), in the table and bench.json")
    p.add_argument("--workload", action="store_true",
                   help="also the synthetic hardware workload on each backend")
    p.add_argument("--backends", type=names(BACKENDS, "backends"),
                   default=("pysim", "model", "verilator"),
                   help="backends of the hardware workload (default: pysim,model,verilator)")
    p.add_argument("--cycles", type=positive_int, default=None,
                   help="cycles per hardware workload for every backend except pysim")
    p.add_argument("--out", type=out_file, default="build/bench.json",
                   help="the results (default build/bench.json; '': none)")
    p.set_defaults(func=_run)
    return p


def _run(args):
    log = lambda s: print(s, file=sys.stderr, flush=True)   # noqa: E731
    modes = args.modes
    result = {"machine": _machine()}
    result["scenarios"] = scenario_bench(
        args.scenarios, controllers=args.controllers, modes=modes, repeats=args.repeats,
        duration=args.duration, verilator_seconds=args.verilator_seconds,
        pysim_seconds=args.pysim_seconds, profile=args.profile, log=log)
    if args.workload:
        cycles = None
        if args.cycles:
            cycles = {"model": args.cycles, "verilator": args.cycles,
                      "verilator-noskip": args.cycles}
        result["hardware"] = hardware_bench(
            backends=args.backends, cycles=cycles, log=log)
    print(format_table(result["scenarios"], [m for m in modes
                                             if any(m in r["modes"] for r in result["scenarios"])]))
    if args.profile:
        print("\n" + format_profile_table(result["scenarios"]))
    if args.out:
        out = args.out
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=1, default=str) + "\n")
        log(f"wrote {out}")
    return 0
