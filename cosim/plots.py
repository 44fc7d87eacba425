"""PNG figures of runs, like the paper's (matplotlib, Agg).

Shared by the ideal, sampled and co-simulated modes; the models and
controllers never plot. Telemetry layout: see :mod:`cosim.metrics` and
:data:`cosim.runner.SIGNALS`.

What a figure costs, and what it shows
--------------------------------------
A 40 s run has 40 000 samples per line, far more than an axes has pixel
columns (about 600-700 here). Before a line is drawn it is thinned to what
the pixels can show, without losing what a reader sees:

* a line over time keeps, per bin of samples (about two bins per pixel
  column), the sample with the smallest and the one with the largest value,
  in time order (:func:`envelope`): every peak, every rail hit and the full
  vertical extent of a fast oscillation survive, and the line looks as the
  full one does at this resolution;
* a path in the plane keeps the first and last point and every point that
  enters a new cell of a grid finer than half a pixel (:func:`thin_path`).

The layout is fixed (margins chosen for these sizes, no ``bbox_inches=
"tight"``, which draws every figure twice), legends have a fixed place on
time axes, and matplotlib is imported only when a figure is drawn (the
``Figure`` class directly, no ``pyplot`` state).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .metrics import errors

__all__ = ["plot_run", "plot_compare", "plot_overlay", "plot_sweep", "plot_tune", "envelope", "thin_path",
           "warm_up", "RUN_FIGURES"]

_COLORS = {"adaptive": "C0", "polar": "C1", "cartesian": "C2", "improved": "C3"}
_DPI = 100
#: bins per inch of axes width for :func:`envelope` (two per pixel column at _DPI)
_BINS_PER_INCH = 2 * _DPI
#: grid cells per axes span for :func:`thin_path` (about 2.5 per pixel)
_PATH_CELLS = 1600
#: axes titles at a fixed height: an automatic one measures the x tick labels first
_TITLE = {"fontsize": 10, "y": 1.0, "pad": 4}


def envelope(t, y, bins: int):
    """``(t, y)`` thinned to the smallest and the largest sample of each of ``bins``
    equal bins of samples, in time order (``2 bins`` points at most; a series
    that short is returned as it is). NaN samples are skipped inside a bin; a
    bin of NaN only stays NaN (a gap)."""
    t, y = np.asarray(t), np.asarray(y, dtype=float)
    if isinstance(bins, bool) or not isinstance(bins, (int, np.integer)) or bins < 1:
        raise ValueError(f"bins {bins!r}, expected an integer >= 1")
    n = len(y)
    if len(t) != n:
        raise ValueError(f"t has {len(t)} samples and y {n}, expected the same number")
    if n <= 2 * bins:
        return t, y
    b = -(-n // bins)                      # samples per bin
    nb = -(-n // b)
    pad = nb * b - n
    yy = np.concatenate([y, np.repeat(y[-1:], pad)]) if pad else y
    Y = yy.reshape(nb, b)
    nan = np.isnan(Y)
    lo = np.where(nan, np.inf, Y).argmin(axis=1)
    hi = np.where(nan, -np.inf, Y).argmax(axis=1)
    i = np.stack([np.minimum(lo, hi), np.maximum(lo, hi)], axis=1) + (np.arange(nb) * b)[:, None]
    i = np.minimum(i.ravel(), n - 1)
    return t[i], y[i]


def thin_path(x, y, cell: float):
    """The points of the path ``(x, y)`` that enter a new square of side ``cell``
    (data units), with the first and the last point."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    n = len(x)
    if not cell > 0 or n <= 2:
        return x, y
    with np.errstate(invalid="ignore"):
        cx, cy = np.floor(x / cell), np.floor(y / cell)
    keep = np.ones(n, dtype=bool)
    keep[1:-1] = (cx[1:-1] != cx[:-2]) | (cy[1:-1] != cy[:-2])
    return x[keep], y[keep]


def _figure(w, h, nrows=1, ncols=1, *, sharex=False, left=0.1, right=0.97, bottom=0.08,
            top=0.92, hspace=0.12, wspace=0.25):
    """A pyplot-free figure with a fixed layout; returns ``(fig, axes)``."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator
    fig = Figure(figsize=(w, h), dpi=_DPI)
    axs = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    fig.subplots_adjust(left=left, right=right, bottom=bottom, top=top, hspace=hspace,
                        wspace=wspace)
    for ax in axs.flat:                    # ticks are the costliest artists: at most 6 each
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.yaxis.set_major_locator(MaxNLocator(5))
    return fig, axs


def _bins(ax):
    """Bins for :func:`envelope` on this axes: about two per pixel column."""
    fig = ax.get_figure()
    return max(100, int(ax.get_position().width * fig.get_figwidth() * _BINS_PER_INCH))


def _span(lines):
    """Cell size for :func:`thin_path` from the extent of every ``(x, y)`` in ``lines``."""
    xs = [np.asarray(a, float) for a, _ in lines]
    ys = [np.asarray(b, float) for _, b in lines]
    with np.errstate(invalid="ignore"):
        ext = [np.nanmax(v) - np.nanmin(v) for v in xs + ys if np.isfinite(v).any()]
    return max(ext, default=0.0) / _PATH_CELLS


def _line(ax, t, y, *args, **kw):
    tt, yy = envelope(t, y, _bins(ax))
    return ax.plot(tt, yy, *args, **kw)


def _save(fig, path):
    """PNG at zlib level 1: a third of the encoding time of the default 6, for
    files about a third larger."""
    path = Path(path)
    fig.savefig(path, dpi=_DPI, pil_kwargs={"compress_level": 1})
    return path


def _log_axis(ax):
    """Log y axis whose tick labels are plain text (no mathtext to lay out)."""
    from matplotlib.ticker import LogFormatter, NullLocator
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(LogFormatter(labelOnlyBase=True))
    ax.yaxis.set_minor_locator(NullLocator())


def _path(ax, tels, color="C0", label="actual", ref=True, cell=None):
    if cell is None:
        lines = [(tl["x"][:, 0], tl["x"][:, 1]) for tl in tels]
        if ref:
            lines += [(tl["ref_pose"][:, 0], tl["ref_pose"][:, 1]) for tl in tels]
        cell = _span(lines)
    for i, tl in enumerate(tels):
        x, r = np.asarray(tl["x"]), np.asarray(tl["ref_pose"])
        if ref:
            ax.plot(*thin_path(r[:, 0], r[:, 1], cell), "k--", lw=1,
                    label="desired" if i == 0 else None)
            ax.plot(r[-1, 0], r[-1, 1], "kx")
        ax.plot(*thin_path(x[:, 0], x[:, 1], cell), color=color, lw=1.2,
                label=label if i == 0 else None)
        ax.plot(x[0, 0], x[0, 1], "o", color=color, ms=3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)


#: the figures of :func:`plot_run`, by name (``<name>.png``), in the order drawn
RUN_FIGURES = ("path", "errors", "estimates", "voltages")


def warm_up() -> None:
    """Import matplotlib and load the font of the labels (what the first figure
    of a process otherwise pays for), so that a worker that will draw later can
    do it while the run goes on."""
    import io
    fig, axs = _figure(1, 1)
    axs[0, 0].set_title("warm-up", **_TITLE)
    fig.savefig(io.BytesIO(), format="png", dpi=10)


def plot_run(tels: list[dict], out_dir: Path, title: str, u_max: float,
             figures=RUN_FIGURES) -> list[Path]:
    """Write ``path.png``, ``errors.png``, ``estimates.png`` (adaptive laws only),
    ``voltages.png``, or those of them named in ``figures``.

    Parameters
    ----------
    tels : list of telemetry dicts (one per case)
    out_dir : Path
    title : str
    u_max : float
        Voltage limit drawn on the voltage plot, V.
    figures : names from :data:`RUN_FIGURES`
    """
    bad = [f for f in figures if f not in RUN_FIGURES]
    if bad:
        raise ValueError(f"figures {bad!r}, expected names from {RUN_FIGURES!r}")
    out_dir = Path(out_dir)
    draw = {"path": _run_path, "errors": _run_errors, "estimates": _run_estimates,
            "voltages": _run_voltages}
    files = []
    for name in RUN_FIGURES:
        if name in figures:
            f = draw[name](tels, out_dir, title, u_max)
            if f is not None:
                files.append(f)
    return files


def _run_path(tels, out_dir, title, u_max):
    fig, axs = _figure(6, 6, left=0.13, right=0.96, bottom=0.09, top=0.93)
    ax = axs[0, 0]
    _path(ax, tels)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{title}: path", **_TITLE)
    return _save(fig, out_dir / "path.png")


def _run_errors(tels, out_dir, title, u_max):
    fig, axs = _figure(8, 6, 2, 1, sharex=True, top=0.93)
    for tl in tels:
        pe, he = errors(tl)
        _line(axs[0, 0], tl["t"], pe, lw=1)
        _line(axs[1, 0], tl["t"], he, lw=1)
    axs[0, 0].set_ylabel("position error (m)")
    axs[1, 0].set_ylabel("heading error (rad)")
    axs[1, 0].set_xlabel("t (s)")
    for a in axs[:, 0]:
        a.grid(True, alpha=0.3)
    axs[0, 0].set_title(f"{title}: tracking errors", **_TITLE)
    return _save(fig, out_dir / "errors.png")


def _run_estimates(tels, out_dir, title, u_max):
    est = np.asarray(tels[-1]["est"])
    if not np.any(np.isfinite(est)):
        return None                        # not an adaptive law
    fig, axs = _figure(8, 7, 3, 1, sharex=True, left=0.11, top=0.94, bottom=0.07)
    for tl in tels:
        e = np.asarray(tl["est"])
        for k in range(3):
            _line(axs[k, 0], tl["t"], e[:, k], lw=1)
    for k, lab in enumerate(("m_hat (kg)", "J_hat (kg m²)", "c_hat (N)")):
        axs[k, 0].set_ylabel(lab)
        axs[k, 0].grid(True, alpha=0.3)
    axs[0, 0].set_title(f"{title}: estimates", **_TITLE)
    axs[2, 0].set_xlabel("t (s)")
    return _save(fig, out_dir / "estimates.png")


def _run_voltages(tels, out_dir, title, u_max):
    fig, axs = _figure(8, 7, 3, 1, sharex=True, top=0.94, bottom=0.07)
    for tl in tels:
        U = np.asarray(tl["U"])
        for k in range(3):
            _line(axs[k, 0], tl["t"], U[:, k], lw=0.8)
    for k in range(3):
        axs[k, 0].axhline(u_max, color="r", lw=0.6, ls=":")
        axs[k, 0].axhline(-u_max, color="r", lw=0.6, ls=":")
        axs[k, 0].set_ylabel(f"U{k + 1} (V)")
        axs[k, 0].grid(True, alpha=0.3)
    axs[0, 0].set_title(f"{title}: wheel voltages", **_TITLE)
    axs[2, 0].set_xlabel("t (s)")
    return _save(fig, out_dir / "voltages.png")


def plot_overlay(tels: list[dict], ideal_tels: list[dict] | None, path: Path,
                 title: str) -> Path:
    """Co-simulated over ideal mode (``cosim_vs_ideal.png``): path (with the
    odometry), position error, voltages of the first case, dead-reckoning drift."""
    fig, axs = _figure(12, 9, 2, 2, left=0.07, right=0.98, bottom=0.06, top=0.93,
                       hspace=0.25, wspace=0.2)
    ax = axs[0, 0]
    lines = [(t["x"][:, 0], t["x"][:, 1]) for t in tels + (ideal_tels or [])]
    lines += [(t["ref_pose"][:, 0], t["ref_pose"][:, 1]) for t in tels]
    cell = _span(lines)
    for i, t in enumerate(tels):
        ax.plot(*thin_path(t["ref_pose"][:, 0], t["ref_pose"][:, 1], cell), "k--", lw=0.8,
                label="reference" if i == 0 else None)
        ax.plot(*thin_path(t["x"][:, 0], t["x"][:, 1], cell), "C0", lw=1.2,
                label="co-simulated (true)" if i == 0 else None)
        ax.plot(*thin_path(t["odo_pose"][:, 0], t["odo_pose"][:, 1], cell), "C2:", lw=1,
                label="odometry" if i == 0 else None)
    for i, t in enumerate(ideal_tels or []):
        ax.plot(*thin_path(t["x"][:, 0], t["x"][:, 1], cell), "C1", lw=1, alpha=0.7,
                label="ideal mode" if i == 0 else None)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)"), ax.set_ylabel("y (m)"), ax.legend(fontsize=8, loc="best")
    ax.set_title("path", **_TITLE)

    ax = axs[0, 1]
    _log_axis(ax)
    for i, t in enumerate(tels):
        pe, _ = errors(t)
        _line(ax, t["t"], np.maximum(pe, 1e-6), "C0", lw=1,
              label="co-simulated" if i == 0 else None)
    for i, t in enumerate(ideal_tels or []):
        pe, _ = errors(t)
        _line(ax, t["t"], np.maximum(pe, 1e-6), "C1", lw=1, alpha=0.7,
              label="ideal" if i == 0 else None)
    ax.set_xlabel("t (s)"), ax.set_ylabel("position error (m)")
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title("tracking error", **_TITLE)

    ax = axs[1, 0]
    t = tels[0]
    for w in range(3):
        _line(ax, t["t"], t["U"][:, w], lw=0.8, label=f"U{w + 1} co-sim")
    if ideal_tels:
        _line(ax, ideal_tels[0]["t"], ideal_tels[0]["U"][:, 0], "k", lw=0.6, alpha=0.6,
              label="U1 ideal")
    ax.set_xlabel("t (s)"), ax.set_ylabel("V"), ax.legend(fontsize=8, ncol=2, loc="upper right")
    ax.set_title("wheel voltages (first case)", **_TITLE)

    ax = axs[1, 1]
    _log_axis(ax)
    for i, t in enumerate(tels):
        d = np.hypot(t["odo_pose"][:, 0] - t["x"][:, 0], t["odo_pose"][:, 1] - t["x"][:, 1])
        _line(ax, t["t"], np.maximum(d, 1e-7), lw=1)
    ax.set_xlabel("t (s)"), ax.set_ylabel("|odometry − true| (m)")
    ax.set_title("dead-reckoning drift", **_TITLE)
    fig.suptitle(title, fontsize=11)
    return _save(fig, path)


def plot_compare(runs: dict[str, list[dict]], out_path: Path, title: str, u_max: float) -> Path:
    """One figure comparing controllers: paths, errors, max |U| over the wheels.

    Parameters
    ----------
    runs : dict controller name -> list of telemetry dicts
    """
    fig, axs = _figure(12, 9, 2, 2, left=0.07, right=0.98, bottom=0.06, top=0.95,
                       hspace=0.22, wspace=0.2)
    lines = [(tl["x"][:, 0], tl["x"][:, 1]) for tels in runs.values() for tl in tels]
    cell = _span(lines)
    first = True
    for name, tels in runs.items():
        c = _COLORS.get(name, None)
        _path(axs[0, 0], tels, color=c, label=name, ref=first, cell=cell)
        first = False
        for i, tl in enumerate(tels):
            pe, he = errors(tl)
            lab = name if i == 0 else None
            _line(axs[0, 1], tl["t"], pe, color=c, lw=1, label=lab)
            _line(axs[1, 0], tl["t"], he, color=c, lw=1, label=lab)
            _line(axs[1, 1], tl["t"], np.max(np.abs(np.asarray(tl["U"])), axis=1), color=c,
                  lw=0.8, label=lab)
    axs[0, 0].legend(loc="best", fontsize=8)
    axs[0, 0].set_title(f"{title}: paths", **_TITLE)
    axs[0, 1].set_ylabel("position error (m)")
    _log_axis(axs[0, 1])
    axs[1, 0].set_ylabel("heading error (rad)")
    axs[1, 1].set_ylabel("max_i |U_i| (V)")
    axs[1, 1].axhline(u_max, color="r", lw=0.6, ls=":")
    for a in (axs[0, 1], axs[1, 0], axs[1, 1]):
        a.set_xlabel("t (s)")
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8, loc="upper right")
    return _save(fig, out_path)


def _number(v):
    return v if isinstance(v, (int, float)) and not isinstance(v, bool) and \
        math.isfinite(v) else None


def plot_sweep(rows: list[dict], keys: list[str], out_dir: Path, metric: str) -> list[Path]:
    """The figures of a sweep (:mod:`cosim.sweep`) from its rows: ``errors.png``,
    the distribution of ``metric`` (m) per controller, every run a dot over a
    box of its quartiles; ``sensitivity.png``, ``metric`` against each numeric
    swept key in ``keys``, one colour per controller. Failed runs are left
    out (the table has them)."""
    out_dir = Path(out_dir)
    ok = [r for r in rows if r.get("error") is None and _number(r.get(metric)) is not None]
    ctrls = sorted({r["controller"] for r in ok})
    files = []
    if not ctrls:
        return files
    fig, axs = _figure(max(4, 1.6 * len(ctrls) + 2), 4.5, left=0.16, bottom=0.14, top=0.9)
    ax = axs[0, 0]
    data = [[r[metric] * 1e3 for r in ok if r["controller"] == c] for c in ctrls]
    ax.boxplot(data, showfliers=False, widths=0.5, medianprops={"color": "k"})
    rng = np.random.default_rng(0)                # jitter only, the same every time
    for i, (c, d) in enumerate(zip(ctrls, data), start=1):
        ax.plot(i + rng.uniform(-0.12, 0.12, len(d)), d, "o", ms=3, alpha=0.6,
                color=_COLORS.get(c, "C0"))
    ax.set_xticks(range(1, len(ctrls) + 1), ctrls)
    if min(min(d) for d in data) > 0 and max(max(d) for d in data) > 20 * min(min(d) for d in data):
        _log_axis(ax)
    ax.set_ylabel(f"{metric} (mm)")
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{rows[0]['scenario']} ({rows[0]['mode']}): {len(ok)} runs", **_TITLE)
    files.append(_save(fig, out_dir / "errors.png"))

    num = [k for k in keys if any(_number(r.get(f"param:{k}")) is not None for r in ok)]
    if num:
        rows_, cols_ = -(-len(num) // 3), min(len(num), 3)
        fig, axs = _figure(4.5 * cols_, 3.8 * rows_, rows_, cols_, left=0.1, bottom=0.14,
                           top=0.94, hspace=0.4, wspace=0.35)
        for ax, k in zip(axs.flat, num):
            for c in ctrls:
                pts = [(r[f"param:{k}"], r[metric] * 1e3) for r in ok
                       if r["controller"] == c and _number(r.get(f"param:{k}")) is not None]
                if pts:
                    ax.plot(*zip(*sorted(pts)), "o", ms=3, alpha=0.7,
                            color=_COLORS.get(c, None), label=c)
            ax.set_xlabel(k)
            ax.set_ylabel(f"{metric} (mm)")
            ax.grid(True, alpha=0.3)
        for ax in list(axs.flat)[len(num):]:
            ax.set_visible(False)
        axs.flat[0].legend(fontsize=8, loc="best")
        files.append(_save(fig, out_dir / "sensitivity.png"))
    return files


def plot_tune(costs_mm: list[float], best: int, path: Path, title: str) -> Path:
    """``cost.png`` of :mod:`cosim.tune`: the cost of every point in the order
    evaluated (point 0 the shipped values), the chosen one marked; failed points
    (infinite cost) at the top edge."""
    fig, axs = _figure(7, 4, left=0.12, bottom=0.13, top=0.9)
    ax = axs[0, 0]
    fin = [c for c in costs_mm if math.isfinite(c)]
    top = max(fin) * 1.5 if fin else 1.0
    xs = range(len(costs_mm))
    ys = [c if math.isfinite(c) else top for c in costs_mm]
    ax.plot(xs, ys, "o", ms=4, color="C0", label="point")
    bad = [i for i, c in enumerate(costs_mm) if not math.isfinite(c)]
    if bad:
        ax.plot(bad, [top] * len(bad), "x", color="r", label="failed")
    ax.plot([0], [ys[0]], "s", ms=7, mfc="none", color="k", label="shipped values")
    ax.plot([best], [ys[best]], "*", ms=12, color="C3", label="chosen")
    if fin and min(fin) > 0 and top > 20 * min(fin):
        _log_axis(ax)
    ax.set_xlabel("evaluation")
    ax.set_ylabel("cost J (mm)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title, **_TITLE)
    return _save(fig, path)
