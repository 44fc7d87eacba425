"""Run metrics from telemetry (shared by the ideal mode and the co-simulation).

Telemetry is a dict of arrays with a leading time axis (one case):

========== ======== =================================================
key        shape    meaning
========== ======== =================================================
t          (n,)     sample times, s
x          (n, 12)  plant state at the sample (cosim.plant layout)
U          (n, 3)   applied (saturated) voltages, V
U_demand   (n, 3)   unsaturated demand, V
est        (n, 3)   m_hat, J_hat, c_hat (NaN for the baselines)
ref_pose   (n, 3)   reference pose x_d, y_d, theta_d
========== ======== =================================================

Errors: position error ``hypot(x - x_d, y - y_d)`` (m), heading error
``wrap(theta - theta_d)`` (rad).  "Steady" metrics use ``t >= steady_from``.
Smoothness (the paper's "more smooth response"): ``u_variation`` is the mean
over the wheels of ``sum |U[k+1] - U[k]| / T`` (V/s), the total variation of
the applied voltage per second.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["errors", "compute_metrics", "combine_cases"]


def errors(tel: dict) -> tuple[np.ndarray, np.ndarray]:
    """Position error (m) and wrapped heading error (rad) per sample."""
    x, ref = np.asarray(tel["x"]), np.asarray(tel["ref_pose"])
    pe = np.hypot(x[:, 0] - ref[:, 0], x[:, 1] - ref[:, 1])
    he = (x[:, 2] - ref[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return pe, he


def _stats(pe, he) -> dict:
    if len(pe) == 0:
        return {"samples": 0, "rms_pos_err": None, "max_pos_err": None,
                "rms_heading_err": None, "max_heading_err": None}
    return {"samples": int(len(pe)),
            "rms_pos_err": float(np.sqrt(np.mean(pe ** 2))),
            "max_pos_err": float(np.max(pe)),
            "rms_heading_err": float(np.sqrt(np.mean(he ** 2))),
            "max_heading_err": float(np.max(np.abs(he)))}


def _final(v):
    v = float(v)
    return None if math.isnan(v) else v


def compute_metrics(tel: dict, u_max: float, steady_from: float) -> dict:
    """Metrics of one case.

    Returns
    -------
    dict
        ``whole`` and ``steady`` error statistics, ``peak_abs_U``,
        ``peak_abs_U_demand`` (V), ``rail_hit_fraction`` (fraction of samples
        with any wheel demand beyond ``u_max``), ``u_variation`` (V/s),
        ``final_m_hat``, ``final_J_hat``, ``final_c_hat`` (None for the
        baselines), ``t_last`` (time of the last sample, s).
    """
    t = np.asarray(tel["t"])
    pe, he = errors(tel)
    U, Ud = np.asarray(tel["U"]), np.asarray(tel["U_demand"])
    n = len(t)
    st = t >= steady_from
    out = {"whole": _stats(pe, he),
           "steady": {"t_from": float(steady_from), **_stats(pe[st], he[st])}}
    if n:
        T = max(float(t[-1] - t[0]), 1e-12)
        out.update(
            peak_abs_U=float(np.max(np.abs(U))),
            peak_abs_U_demand=float(np.max(np.abs(Ud))),
            rail_hit_fraction=float(np.mean(np.any(np.abs(Ud) >= u_max, axis=1))),
            u_variation=float(np.mean(np.sum(np.abs(np.diff(U, axis=0)), axis=0)) / T)
            if n > 1 else 0.0,
            final_m_hat=_final(tel["est"][-1, 0]), final_J_hat=_final(tel["est"][-1, 1]),
            final_c_hat=_final(tel["est"][-1, 2]), t_last=float(t[-1]))
    else:
        out.update(peak_abs_U=None, peak_abs_U_demand=None, rail_hit_fraction=None,
                   u_variation=None, final_m_hat=None, final_J_hat=None, final_c_hat=None,
                   t_last=0.0)
    return out


def run_metrics(tels: list[dict], labels: list[str], u_max: float,
                steady_from: float) -> tuple[dict, list[dict]]:
    """The metrics of a run's cases (those with samples): pooled over the cases
    (:func:`combine_cases`), with ``per_case`` by label when there are several.
    Returns ``(metrics, the telemetry of the cases with samples)``."""
    done = [(lab, t) for lab, t in zip(labels, tels) if len(t["t"])]
    if not done:
        return {}, []
    m = combine_cases([t for _, t in done], u_max, steady_from)
    if len(done) > 1:
        m["per_case"] = {lab: compute_metrics(t, u_max, steady_from) for lab, t in done}
    return m, [t for _, t in done]


def combine_cases(tels: list[dict], u_max: float, steady_from: float) -> dict:
    """Metrics over all cases of a scenario: errors pooled over every sample
    of every case; peaks are maxima; final estimates are those of the last case."""
    if len(tels) == 1:
        return compute_metrics(tels[0], u_max, steady_from)
    keys = ("t", "x", "U", "U_demand", "est", "ref_pose")
    pooled = {k: np.concatenate([np.asarray(tl[k]) for tl in tels]) for k in keys}
    m = compute_metrics(pooled, u_max, steady_from)
    per = [compute_metrics(tl, u_max, steady_from) for tl in tels]
    m["u_variation"] = float(np.mean([p["u_variation"] for p in per if p["u_variation"] is not None]))
    m["t_last"] = max(p["t_last"] for p in per)
    return m
