"""The robustness study of the paper report: Monte Carlo draws of the robot and
of what the controllers assume about it, every controller at its shipped
(tuned) choice, on the sweep engine (:mod:`cosim.sweep`).

Each draw changes, in :data:`SCENARIO`:

* the payload: the nominal mass until a time U(5, 15) s, then U(20, 60) kg;
* the rolling and transverse friction per wheel, each U(0, 10) N;
* the alpha, beta and L the controllers assume (``[controller.model]``),
  each with an error U(-20 %, +20 %) of its true value;

and every controller runs the same draws (draw i is a function of the seed
and i only). The figures: per controller, the distribution of the settled
RMS position error and of the rail-hit fraction, and for the adaptive laws
how close the final mass estimate is to the true final mass (the fraction
within 10 %), and to the mass the loop can identify: a controller that assumes
the force per volt ``alpha_hat`` while the motors give ``alpha`` tracks with
``m_hat = m alpha_hat / alpha`` (the force it commands, ``m_hat a / alpha_hat``
volts, must give ``m a``), so with a 20 % error in alpha no law can learn
the true mass to within 10 %.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["SCENARIO", "DRAWS", "study", "section"]

SCENARIO = "limacon"
#: (key, distribution) of each draw (cosim.sweep.parse_distribution's form)
DRAWS = (
    ("plant.payload", ("step", 20.0, 60.0, 5.0, 15.0)),
    ("plant.friction_w", ("uniform", 0.0, 10.0)),
    ("plant.friction_t", ("uniform", 0.0, 10.0)),
    ("controller.model.alpha", ("rel", -0.2, 0.2)),
    ("controller.model.beta", ("rel", -0.2, 0.2)),
    ("controller.model.L", ("rel", -0.2, 0.2)),
)
#: a settled mass estimate "close" to the truth: within this fraction
MASS_TOLERANCE = 0.10


def _q(v, p):
    v = sorted(v)
    return v[min(len(v) - 1, int(p * (len(v) - 1) + 0.5))] if v else None


def study(out, controllers, *, draws=200, mode="ideal", duration=25.0, seed=0, executor=None,
          resume=False, progress=True) -> dict:
    """Run the draws for every controller; returns the summary (and ``rows``)."""
    import json
    from .sweep import execute, plan, write_table
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    from .scenario import load_scenario
    alpha = load_scenario(SCENARIO).plant.alpha
    tasks = plan(SCENARIO, mode=mode, controllers=list(controllers), random=list(DRAWS),
                 samples=int(draws), seed=seed, duration=duration)
    rows = execute(tasks, out / "runs", executor=executor, resume=resume, progress=progress,
                   label=f"robustness ({mode})")
    write_table(rows, out)
    per = {}
    for t, r in zip(tasks, rows):
        d = per.setdefault(t["controller"], {"runs": 0, "failed": 0, "err": [], "rail": [],
                                             "mass": [], "ident": []})
        d["runs"] += 1
        if r.get("error") is not None:
            d["failed"] += 1
            continue
        if r.get("steady_rms_pos_err") is not None:
            d["err"].append(r["steady_rms_pos_err"])
        if r.get("rail_hit_fraction") is not None:
            d["rail"].append(r["rail_hit_fraction"])
        m_hat = r.get("final_m_hat")
        if m_hat is not None:
            m_true = t["overrides"]["plant.payload"][-1]["m"]
            d["mass"].append(abs(m_hat - m_true) / m_true)
            m_id = m_true * t["overrides"]["controller.model.alpha"] / alpha
            d["ident"].append(abs(m_hat - m_id) / m_id)
    summary = {"scenario": SCENARIO, "mode": mode, "duration": duration, "draws": int(draws),
               "seed": seed, "distributions": [[k, list(v)] for k, v in DRAWS],
               "controllers": {}}
    for c, d in per.items():
        summary["controllers"][c] = {
            "runs": d["runs"], "failed": d["failed"],
            "settled_rms_mm": {k: (None if _q(d["err"], p) is None else _q(d["err"], p) * 1e3)
                               for k, p in (("median", 0.5), ("p90", 0.9), ("max", 1.0))},
            "rail_hit": {"median": _q(d["rail"], 0.5), "max": _q(d["rail"], 1.0)},
            "mass_within_10pct": (sum(1 for x in d["mass"] if x <= MASS_TOLERANCE) /
                                  len(d["mass"])) if d["mass"] else None,
            "mass_error_median": _q(d["mass"], 0.5),
            "identifiable_within_10pct": (sum(1 for x in d["ident"] if x <= MASS_TOLERANCE) /
                                          len(d["ident"])) if d["ident"] else None,
            "identifiable_error_median": _q(d["ident"], 0.5),
        }
    from .plots import plot_sweep
    plot_sweep(rows, [k for k, _ in DRAWS], out, "steady_rms_pos_err")
    (out / "robustness.json").write_text(json.dumps(summary, indent=1) + "\n")
    return {**summary, "rows": rows}


def section(summary: dict, folder: str) -> list[str]:
    """The report's Markdown section of a :func:`study` summary (figures in ``folder``,
    relative to the report)."""
    def f(v, scale=1.0, fmt=".3f"):
        return "–" if v is None else format(v * scale, fmt)
    md = ["## Robustness (Monte Carlo)", "",
          f"{summary['draws']} draws on `{summary['scenario']}` ({summary['mode']} mode, first "
          f"{summary['duration']:g} s, settled from 20 s), the same draws for every controller at "
          "its shipped choice: a payload step (the nominal mass until U(5, 15) s, then "
          "U(20, 60) kg), rolling and transverse friction U(0, 10) N per wheel, and a U(±20 %) "
          "error in each of the α, β and L the controllers assume (`cosim/robust.py`).", "",
          "| controller | runs | failed | settled RMS median (mm) | p90 | max | rail-hit "
          "median | max | m̂ within 10 % of the true mass (median error) | of m α̂ / α "
          "(median error) |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for c, d in sorted(summary["controllers"].items()):
        s, r = d["settled_rms_mm"], d["rail_hit"]

        def share(w, e):
            return "–" if w is None else f"{w * 100:.0f} % ({e * 100:.1f} %)"
        mass = share(d["mass_within_10pct"], d.get("mass_error_median"))
        ident = share(d.get("identifiable_within_10pct"), d.get("identifiable_error_median"))
        md.append(f"| {c} | {d['runs']} | {d['failed']} | {f(s['median'])} | {f(s['p90'])} | "
                  f"{f(s['max'])} | {f(r['median'], 1, '.4f')} | {f(r['max'], 1, '.4f')} | "
                  f"{mass} | {ident} |")
    md += ["", f"![settled error per controller]({folder}/errors.png) "
               f"![sensitivity]({folder}/sensitivity.png)", ""]
    return md
