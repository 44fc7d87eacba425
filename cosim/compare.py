"""``omnisopc compare SCENARIO``: every registered controller on one scenario.

Runs every controller of the registry (``firmware.control.REGISTRY``, via
``cosim.scenario.CONTROLLER_NAMES``) -- shipped: ``adaptive`` (the paper's
law, variant ``paper``/``literal``), ``improved`` (the redesign,
:mod:`firmware.control.improved`), ``polar`` ([14]) and ``cartesian`` ([7])
-- in ideal mode (``--sampled``: the
implementation-faithful mode of :mod:`cosim.sampled`) with the same voltage
limit (``hardware.drive.u_max``); ``--matched`` first sets every controller's
feedback to the improved law's linearised bandwidth (:func:`matched_gains`).
Writes each run folder and,
in ``runs/<scenario>-compare/``, ``compare.png``, ``compare.md`` (metrics
table, feedback bandwidths, and a check of the paper's claim that the
adaptive controller is smoother than both baselines) and ``compare.json``.

Feedback bandwidths are those of the loops linearised about rest, friction
neglected, true parameters equal to the nominal ones:

* adaptive: with exact estimates the error dynamics are
  ``Ze'' + (k1 + k2/M) Ze' + (k1 k2/M + k1^2) Ze = 0`` per channel
  (``M = m`` for r, phi; ``J`` for theta);
* baselines, inner wheel-PI loop: the translation and rotation modes of
  ``V' = P M^-1 P^T (alpha U - beta V)`` have gains ``1.5/m`` and ``3 L^2/J``,
  so ``s^2 + g (beta + alpha kp) s + g alpha ki = 0``; outer loop: pole at
  ``-k`` ([14]) or roots of ``s^2 + kp s + ki`` ([7]).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from .args import check_out_folder, check_seconds, out_folder, seconds
from .ideal import run_ideal
from .scenario import CONTROLLER_NAMES, Scenario, load_scenario

__all__ = ["bandwidths", "matched_gains", "run_compare", "add_parser"]


def _slowest_fastest(coeffs_list):
    poles = np.concatenate([np.roots(c) for c in coeffs_list])
    mags = np.abs(poles)
    return float(mags.min()), float(mags.max())


def bandwidths(sc: Scenario) -> dict:
    """Linearised pole magnitudes (rad/s) of each controller's loops."""
    g = sc.gains
    m, J = sc.plant.m, sc.plant.J
    a, b, L = sc.model.alpha, sc.model.beta, sc.model.L
    ad = g["adaptive"]
    k1, k2 = ad["k1"], ad["k2"]
    chans = [[1.0, k1[i] + k2[i] / Mi, k1[i] * k2[i] / Mi + k1[i] ** 2]
             for i, Mi in enumerate((m, m, J))]
    out = {"adaptive": {"closed_loop": _slowest_fastest(chans)}}
    w = g["wheel_pi"]
    inner = [[1.0, gm * (b + a * w["kp"]), gm * a * w["ki"]] for gm in (1.5 / m, 3 * L * L / J)]
    pi = _slowest_fastest(inner)
    out["polar"] = {"outer": (min(g["polar"]["k"]), max(g["polar"]["k"])), "wheel_pi": pi}
    ca = g["cartesian"]
    outer = [[1.0, ca["kp"][i], ca["ki"][i]] for i in range(3)]
    out["cartesian"] = {"outer": _slowest_fastest(outer), "wheel_pi": pi}
    im = g.get("improved")
    if im:
        B = (1.5 * b, 1.5 * b, 3 * L * L * b)
        ch = [[1.0, im["k1"][i] + (im["k2"][i] + B[i]) / Mi,
               im["k1"][i] * (im["k2"][i] + B[i]) / Mi + im["k1"][i] ** 2]
              for i, Mi in enumerate((m, m, J))]
        out["improved"] = {"closed_loop": _slowest_fastest(ch)}
    return out


def matched_gains(sc: Scenario) -> Scenario:
    """The scenario with every controller's outer feedback at the improved
    law's slowest linearised pole ``w`` (translation): the paper's law gets
    the improved law's ``k1, k2``; [14] ``k = w``; [7] ``kp = 2 w, ki = w^2``
    (a double pole at ``-w``).  The wheel PI loops are left as they are (their
    poles are already faster)."""
    g = {k: dict(v) for k, v in sc.gains.items()}
    w = bandwidths(sc)["improved"]["closed_loop"][0]
    g["adaptive"]["k1"] = list(g["improved"]["k1"])
    g["adaptive"]["k2"] = list(g["improved"]["k2"])
    g["polar"]["k"] = [w, w, w]
    g["cartesian"]["kp"] = [2 * w] * 3
    g["cartesian"]["ki"] = [w * w] * 3
    return dataclasses.replace(sc, gains=g)


def _fmt(v, spec=".4f"):
    return "—" if v is None else format(v, spec)


def _table(rows: dict, sc: Scenario) -> str:
    head = ("| controller | RMS pos (m) | max pos (m) | RMS pos t≥{T:g} s (m) | max pos t≥{T:g} s (m) "
            "| RMS head (rad) | RMS head t≥{T:g} s (rad) | peak abs U (V) | rail-hit | "
            "U variation (V/s) | m̂ | Ĵ | ĉ | wall (s) |").format(T=sc.steady_from)
    lines = [head, "|" + "---|" * 14]
    for name, m in rows.items():
        w, s = m["whole"], m["steady"]
        lines.append(
            f"| {name} | {_fmt(w['rms_pos_err'])} | {_fmt(w['max_pos_err'])} | "
            f"{_fmt(s['rms_pos_err'])} | {_fmt(s['max_pos_err'])} | "
            f"{_fmt(w['rms_heading_err'])} | {_fmt(s['rms_heading_err'])} | "
            f"{_fmt(m['peak_abs_U'], '.1f')} | {_fmt(m['rail_hit_fraction'], '.3f')} | "
            f"{_fmt(m['u_variation'], '.1f')} | {_fmt(m['final_m_hat'], '.2f')} | "
            f"{_fmt(m['final_J_hat'], '.3f')} | {_fmt(m['final_c_hat'], '.2f')} | "
            f"{m['wall_time_s']:.1f} |")
    return "\n".join(lines)


def _claim(rows: dict, law: str = "adaptive") -> str:
    ad = rows[law]
    out = []
    for other in ("polar", "cartesian"):
        o = rows[other]
        smoother = ad["u_variation"] < o["u_variation"]
        err = ad["whole"]["rms_pos_err"] < o["whole"]["rms_pos_err"]
        st_a, st_o = ad["steady"]["rms_pos_err"], o["steady"]["rms_pos_err"]
        out.append(
            f"- {law} vs {other}: voltage variation {ad['u_variation']:.1f} vs "
            f"{o['u_variation']:.1f} V/s ({'smoother' if smoother else 'NOT smoother'}); "
            f"RMS position error {ad['whole']['rms_pos_err']:.4f} vs "
            f"{o['whole']['rms_pos_err']:.4f} m ({'lower' if err else 'NOT lower'})"
            + (f"; steady RMS {st_a:.4f} vs {st_o:.4f} m" if st_a is not None and st_o is not None
               else ""))
    return "\n".join(out)


def _verdict(rows: dict) -> str:
    """The honest verdict on the paper's claim, from the rows."""
    def st(n):
        v = rows[n]["steady"]["rms_pos_err"]
        return float("inf") if v is None else v
    best_base = min(st("polar"), st("cartesian"))
    lines = []
    lines.append(f"- paper's law: steady RMS {st('adaptive'):.4f} m vs best baseline "
                 f"{best_base:.4f} m: the claim that it outperforms both baselines "
                 + ("holds here." if st("adaptive") < best_base else "does NOT hold here."))
    lines.append(f"- improved law: steady RMS {st('improved'):.4f} m vs best baseline "
                 f"{best_base:.4f} m: " + ("better than both." if st("improved") < best_base
                                           else "NOT better than both."))
    return "\n".join(lines)


def run_compare(scenario: Scenario | str, *, duration=None, out=None, continuous=False,
                progress=True, sampled=False, matched=False) -> dict:
    """Run every registered controller and write the comparison; return the rows."""
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if matched:
        sc = matched_gains(sc)
    duration = None if duration is None else check_seconds(duration)
    base = check_out_folder(out) if out else Path("runs")
    suffix = "sampled" if sampled else ("ideal-ct" if continuous else "ideal")
    if matched:
        suffix += "-matched"
    rows, tels = {}, {}
    for name in CONTROLLER_NAMES:
        if sampled:
            from .sampled import run_sampled
            m = run_sampled(sc, name, duration=duration, out=base / f"{sc.name}-{name}-{suffix}")
            tels[name] = m.pop("telemetry")
            rows[name] = m
            continue
        res = run_ideal(sc, name, duration=duration, continuous=continuous,
                        out=base / f"{sc.name}-{name}-{suffix}", progress=progress)
        rows[name] = res.metrics
        tels[name] = res.telemetry
    cdir = base / (f"{sc.name}-compare" + ("" if suffix == "ideal" else f"-{suffix}"))
    cdir.mkdir(parents=True, exist_ok=True)
    from .plots import plot_compare
    plot_compare(tels, cdir / "compare.png", sc.name, sc.hardware.u_max)
    bw = bandwidths(sc)
    md = [f"# {sc.name}: controller comparison ({suffix})", "",
          sc.description, "",
          f"All controllers: voltage limit ±{sc.hardware.u_max:g} V, sample rate "
          f"{sc.hardware.control_hz} Hz, duration {rows['adaptive']['duration']:g} s.", "",
          _table(rows, sc), "",
          "U variation = mean over wheels of Σ|ΔU| / T (lower is smoother).", "",
          "adaptive = the paper's law (eq. 13, laws 17-19); improved = the redesign "
          "(firmware/control/improved.py, docs/controller.md).", "",
          "## The paper's claim (adaptive smoother than both baselines)", "",
          _claim(rows), "", _claim(rows, "improved"), "",
          "## Verdict (steady tracking)", "", _verdict(rows), "",
          "## Feedback bandwidths (linearised, rad/s: slowest / fastest pole)", "",
          f"- adaptive closed loop: {bw['adaptive']['closed_loop'][0]:.2f} / "
          f"{bw['adaptive']['closed_loop'][1]:.2f}",
          f"- polar [14]: outer {bw['polar']['outer'][0]:.2f} / {bw['polar']['outer'][1]:.2f}, "
          f"wheel PI {bw['polar']['wheel_pi'][0]:.2f} / {bw['polar']['wheel_pi'][1]:.2f}",
          f"- cartesian [7]: outer {bw['cartesian']['outer'][0]:.2f} / "
          f"{bw['cartesian']['outer'][1]:.2f}, wheel PI {bw['cartesian']['wheel_pi'][0]:.2f} / "
          f"{bw['cartesian']['wheel_pi'][1]:.2f}",
          f"- improved closed loop: {bw['improved']['closed_loop'][0]:.2f} / "
          f"{bw['improved']['closed_loop'][1]:.2f}", ""]
    (cdir / "compare.md").write_text("\n".join(md), encoding="utf-8")
    (cdir / "compare.json").write_text(json.dumps({"rows": rows, "bandwidths": bw}, indent=2,
                                                  default=str) + "\n")
    return rows


def _cmd(args) -> int:
    rows = run_compare(args.scenario, duration=args.duration, out=args.out,
                       continuous=args.continuous, progress=not args.quiet,
                       sampled=args.sampled, matched=args.matched)
    for name, m in rows.items():
        print(f"{name:10s} rms pos {m['whole']['rms_pos_err']:.4f} m  "
              f"u_variation {m['u_variation']:.1f} V/s  complete {m['complete']}")
    return 0


def add_parser(subparsers):
    """Register ``omnisopc compare``."""
    p = subparsers.add_parser("compare", help="run every controller on a scenario")
    p.add_argument("scenario", help="scenario path or shipped name")
    p.add_argument("--duration", type=seconds, default=None, help="run length, s")
    p.add_argument("--out", type=out_folder, default=None,
                   help="parent folder of the run folders (default: runs)")
    p.add_argument("--continuous", action="store_true", help="continuous-time laws")
    p.add_argument("--sampled", action="store_true",
                   help="implementation-faithful sampled mode (cosim.sampled)")
    p.add_argument("--matched", action="store_true",
                   help="all controllers at the improved law's feedback bandwidth")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=_cmd)
    return p
