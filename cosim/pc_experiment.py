"""The paper's experiment 3 (5.2.2, Fig. 10) driven over the PC link
(``omnisopc pc experiment3``, ``docs/pc_link.md``).

The vision PC sends the robot its goals one after another. Here:

1. the goals are those of the ``point`` scenario (its cases: one goal each,
   each held for the scenario's duration), written to ``goals.csv``
   (:func:`scenario_goals`, :func:`write_goals`) and read back as a goals file
   of ``omnisopc pc goals`` (:func:`cosim.pc.read_goals`);
2. the robot is ``omnisopc run SCENARIO --listen 127.0.0.1:0 --realtime``, a
   separate process (:class:`Robot`); its first case's start pose and goal
   are where it begins;
3. the PC (:func:`drive`, a :class:`cosim.pc.LinkClient`) subscribes to
   telemetry (written to ``telemetry.csv``), sends each goal with
   ``set_goal`` as soon as the telemetry shows that the previous one has been
   held for its time (from the first telemetry frame whose reference pose is
   that goal's), and keeps the link alive with a ``get_status`` every
   ``keepalive`` seconds of the robot's time;
4. each goal's settled error (RMS of the true position and heading error
   over the last ``settle`` seconds of its hold, :func:`settled`) is
   compared with the scenario-driven co-simulation of the same goals
   (``omnisopc run point``: every goal from the scenario's start pose, with
   the encoder seeds :data:`SEEDS`), within the tolerance of
   :func:`tolerance` (the derivation is in ``docs/pc_link.md``).
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from .args import UserError, check_seconds
from .pc import GOAL_COLUMNS, LinkClient, parse_address, read_goals
from .pc_link import LISTENING
from .runner import load_telemetry

__all__ = ["scenario_goals", "write_goals", "Robot", "drive", "settled", "tolerance",
           "compare", "analyse", "table", "experiment3", "SIGNALS", "SEEDS"]

#: the telemetry the PC subscribes to
SIGNALS = ("t", "pose", "ref_pose")


def scenario_goals(sc, *, hold: float | None = None, count: int | None = None) -> list[dict]:
    """The goals of a point scenario's cases, each held ``hold`` seconds (the
    scenario's duration by default), the first ``count`` of them."""
    if sc.raw.get("reference", {}).get("kind") != "point":
        raise UserError(f"scenario {sc.name!r}: reference.kind = "
                        f"{sc.raw.get('reference', {}).get('kind')!r}, expected 'point' "
                        "(experiment 3 sends point goals)")
    hold = sc.duration if hold is None else check_seconds(hold, "--hold")
    if count is not None and not 1 <= count <= len(sc.cases):
        raise UserError(f"--goals {count!r}: expected 1..{len(sc.cases)} (the goals of "
                        f"scenario {sc.name!r})")
    out = []
    for case in sc.cases[:count]:
        r, phi, theta = (float(v) for v in case.reference.at(0.0).Zd)
        out.append(dict(r=r, phi=phi, theta=theta, hold=float(hold)))
    return out


def write_goals(path, goals) -> Path:
    """A goals file of ``omnisopc pc goals`` (header ``r,phi,theta,hold``)."""
    path = Path(path)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(GOAL_COLUMNS)
        for g in goals:
            w.writerow([repr(g[k]) for k in GOAL_COLUMNS])
    return path


def goal_pose(g) -> tuple:
    """The Cartesian pose ``(x, y, theta)`` of a polar goal."""
    return (g["r"] * math.cos(g["phi"]), g["r"] * math.sin(g["phi"]), g["theta"])


class Robot:
    """``omnisopc run SCENARIO --listen 127.0.0.1:0 --realtime`` in a process
    of its own (``realtime=False``: as fast as it runs); :attr:`address` once
    it listens."""

    def __init__(self, scenario: str, duration: float, out: Path, *, wait_client=60.0,
                 realtime: bool = True, extra=()):
        argv = [sys.executable, "-m", "cosim.cli", "run", str(scenario), "--listen",
                "127.0.0.1:0", *(["--realtime"] if realtime else []), "--wait-client",
                str(wait_client), "--duration", repr(float(duration)), "--out", str(out),
                "--no-ideal", "--quiet", *extra]
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        self.lines = []
        for line in self.proc.stderr:
            self.lines.append(line)
            if line.startswith(LISTENING):
                self.address = parse_address(line[len(LISTENING):].strip())
                return
        self.proc.wait()
        raise UserError(f"the robot ({' '.join(argv[3:6])}) did not listen: "
                        f"{''.join(self.lines).strip()[-400:]!r}")

    def wait(self, timeout: float | None = None) -> str:
        out, err = self.proc.communicate(timeout=timeout)
        text = "".join(self.lines) + err
        if self.proc.returncode != 0:
            raise UserError(f"the robot's run failed (exit {self.proc.returncode}): "
                            f"{text.strip()[-400:]!r}")
        return out

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


def _ref_tol(v):
    """How near the firmware's reference pose comes to a goal's ``v``: its
    single-precision evaluation (the C firmware's float32 reference: the
    goal's cosine, sine and products each rounded) is within a few float ulps
    (4, 2^-21 relative), plus 1e-9 for a zero."""
    return 1e-9 + abs(v) * 2.0 ** -21


def _near(a, b) -> bool:
    return all(abs(x - y) <= _ref_tol(y) for x, y in zip(a, b))


def drive(client: LinkClient, goals, out_csv, *, rate_hz: int = 50,
          keepalive: float = 0.1) -> dict:
    """Send ``goals`` one after another over ``client`` as the vision PC
    would, recording the telemetry in ``out_csv``; returns the PC's view:
    for each goal the telemetry cycle its reference was first seen at and the
    cycle its successor was sent after."""
    cols = client.subscribe(rate_hz, SIGNALS)
    hz = client.info["clock_hz"]
    ref_at = cols.index("ref_pose[0]")
    seen, sent = [], []
    last_keep = None
    with open(out_csv, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["cycle"] + cols)

        def frame(what):
            nonlocal last_keep
            fr = client.telemetry(timeout=client.timeout)
            if fr is None:
                return None
            cycle, vals = fr
            w.writerow([cycle] + [repr(v) for v in vals])
            if last_keep is None or cycle - last_keep >= keepalive * hz:
                client.send("get_status")             # its reply is not waited for
                last_keep = cycle
            for m in list(client.frames):
                if m.name == "error":
                    raise UserError(f"{what}: the robot refused a get_status: "
                                    f"{m.fields['message']}")
            client.frames.clear()
            return cycle, vals

        for i, g in enumerate(goals):
            client.set_goal(g["r"], g["phi"], g["theta"])     # hold 0: until the next
            target, start = goal_pose(g), None
            while True:
                fr = frame(f"goal {i}")
                if fr is None:
                    raise UserError(f"goal {i}: the robot ended its run before the goal was "
                                    f"held {g['hold']} s (the run lasts the holds and a "
                                    "margin: the PC was too slow to follow it)")
                cycle, vals = fr
                if start is None and _near(vals[ref_at:ref_at + 3], target):
                    start = cycle
                if start is not None and cycle >= start + g["hold"] * hz:
                    break
            seen.append(start)
            sent.append(cycle)
        while frame("after the last goal") is not None:     # until the robot's run ends
            pass
    return {"goal_seen_cycle": seen, "hold_over_cycle": sent, "clock_hz": hz}


def settled(t, ref_pose, pos_err, heading_err, goals, hold, settle, *, t_origin=0.0):
    """Each goal's settled error: RMS of the position (m) and heading (rad)
    errors over the last ``settle`` s of its ``hold``: the samples ``t`` with
    ``hold - settle <= t - t0 < hold`` (to half a control period), ``t0`` the
    goal's start (the end of the control period before the first one whose
    reference is the goal; ``t_origin`` for a goal in force from the start,
    as a scenario's is, whose metrics' ``steady`` window is the same).
    Returns rows ``(t0, rms_pos, rms_heading, samples)``."""
    t = np.asarray(t)
    half = (t[1] - t[0]) / 2
    rows, i = [], 0
    for g in goals:
        target = np.asarray(goal_pose(g))
        hit = np.flatnonzero(np.all(np.abs(ref_pose[i:] - target) <= _ref_tol(target), axis=1))
        if not len(hit):
            raise UserError(f"goal {g!r}: its reference is not in the run's telemetry")
        i += int(hit[0])
        t0 = t_origin if i == 0 else float(t[i - 1])
        if t[-1] - t0 < hold - 3 * half:
            raise UserError(f"goal at t = {t0:.3f} s: the run ends at {t[-1]:.3f} s, before "
                            f"its hold of {hold} s is over")
        w = (t - t0 > hold - settle - half) & (t - t0 < hold - half)
        rows.append((t0, float(np.sqrt(np.mean(pos_err[w] ** 2))),
                     float(np.sqrt(np.mean(heading_err[w] ** 2))), int(w.sum())))
        i += 1
    return rows


def _run_errors(run_dir, case: int = 0):
    """``t, ref_pose, pos_err, heading_err`` of a run folder's case."""
    z, _ = load_telemetry(Path(run_dir) / "telemetry.npz")
    return z["t"][case], z["ctrl_ref_pose"][case], z["pos_err"][case], z["heading_err"][case]


def _run_pose(run_dir):
    """``t, x`` (true state) of a run folder's first case."""
    z, _ = load_telemetry(Path(run_dir) / "telemetry.npz")
    return z["t"][0], z["x"][0]


def resolution(sc) -> dict:
    """The control period (s) and what one count of one wheel moves the
    odometry's position (m) and heading (rad) by: ``2 pi R`` over the counts
    of a wheel turn, and that over ``3 L`` (the heading rate is the wheels'
    mean rim speed over L)."""
    hw = sc.hardware
    q = 2 * math.pi * sc.plant.R / (hw.counts_per_rev * hw.gear_ratio)
    return {"period": 1.0 / hw.control_hz, "q_pos": q, "q_heading": q / (3 * sc.plant.L)}


#: the scenario-driven runs' encoder seeds (the spread of count timing)
SEEDS = (0, 1, 2)


def _scenario_dir(out, seed):
    return Path(out) / ("scenario" if seed == 0 else f"scenario-seed{seed}")


def analyse(out, sc, goals, hold, settle) -> dict:
    """:func:`compare` of the run folders ``out/link`` and ``out/scenario*``."""
    out = Path(out)
    link = settled(*_run_errors(out / "link"), goals, hold, settle)
    scn = [_run_errors(_scenario_dir(out, 0), k) for k in range(len(goals))]
    ref = [[settled(*_run_errors(_scenario_dir(out, seed), k), [g], hold, settle)[0]
            for seed in SEEDS] for k, g in enumerate(goals)]
    res = compare(link, ref, goals, hold, settle, [(e[0], e[2], e[3]) for e in scn],
                  _run_pose(out / "link"), start_pose0=sc.cases[0].pose0, **resolution(sc))
    res.update(scenario=sc.name, hold_s=hold, settle_s=settle, seeds=list(SEEDS))
    return res


def experiment3(out, *, scenario: str = "point", goals: int | None = None,
                hold: float | None = None, settle: float | None = None, rate_hz: int = 50,
                keepalive: float = 0.1, margin: float = 1.0) -> dict:
    """The experiment over the link and the scenario-driven run, compared
    (see the module). Writes into ``out``: ``goals.csv``, ``telemetry.csv``
    (the PC's record), ``link/`` (the robot's run folder, with
    ``link.jsonl``), ``scenario/``, ``scenario-seed1/``... (the
    scenario-driven runs, one per seed of :data:`SEEDS`) and
    ``experiment3.json`` / ``experiment3.md`` (the table)."""
    from .run import run_cosim
    from .scenario import load_scenario
    sc = load_scenario(scenario)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plan = scenario_goals(sc, hold=hold, count=goals)
    hold = plan[0]["hold"]
    if settle is None:
        settle = sc.duration - sc.steady_from if hold == sc.duration else hold / 3
    settle = check_seconds(settle, "--settle")
    if not settle < hold:
        raise UserError(f"--settle {settle!r}: expected less than the hold of each goal "
                        f"({hold} s)")
    sent = read_goals(write_goals(out / "goals.csv", plan))     # what the PC reads
    robot = Robot(scenario, len(sent) * hold + margin, out / "link")
    try:
        with LinkClient(robot.address, name="experiment3") as client:
            pc = drive(client, sent, out / "telemetry.csv", rate_hz=rate_hz,
                       keepalive=keepalive)
        robot.wait()
    finally:
        robot.kill()
    for seed in SEEDS:
        run_cosim(sc, duration=hold, cases=list(range(len(sent))), seed=seed,
                  out=_scenario_dir(out, seed), ideal=False, plots=False, progress=False)
    res = analyse(out, sc, sent, hold, settle)
    res["pc"] = pc
    (out / "experiment3.json").write_text(json.dumps(res, indent=1) + "\n")
    (out / "experiment3.md").write_text(table(res))
    return res


def _decay_time(t, e, t0, hold, settle) -> float:
    """The time constant (s) of an error decaying over the window
    ``[t0 + hold - settle, t0 + hold)``: a least-squares line through
    ``log e`` (inf when it does not decay)."""
    half = (t[1] - t[0]) / 2
    w = (t - t0 > hold - settle - half) & (t - t0 < hold - half) & (e > 0)
    slope = np.polyfit(t[w], np.log(e[w]), 1)[0]
    return -1.0 / slope if slope < 0 else math.inf


def _catch_up(t, e, e0) -> float:
    """When the error ``e(t)`` is ``e0`` for the last time (0 when it never
    exceeds it after the start)."""
    above = np.flatnonzero(e >= e0)
    return float(t[above[-1]] - t[0] + (t[1] - t[0])) if len(above) else 0.0


def tolerance(scn, e0, *, t, pos_err, heading_err, hold, settle, period, q_pos, q_heading,
              same_start) -> dict:
    """The band the link run's settled errors of one goal must fall in
    (``docs/pc_link.md``, "Experiment 3 over the link").

    ``scn``: the scenario-driven runs' rows of the goal, one per encoder
    seed; ``t, pos_err, heading_err``: the first run's errors; ``e0``: the
    link run's position error at the goal's start.

    * Time shift: the window's errors are the tail of a decaying transient,
      ``e ~ exp(-t / tau)`` (``tau`` fitted over the window), and the link
      moves a goal's start by at most ``delta`` = 2 control periods (the frame
      delivered at a period boundary, the reference taken by the next control
      job): a factor ``exp(+-delta / tau)``.
    * Count timing: the link's cycles (the ``shape`` hook on every job, the
      link ISR on the jobs a frame interrupts) move the DAC writes by a few
      hundred cycles, which moves some encoder counts into the next control
      period; the encoder seed (each wheel's phase between two counts) moves
      them the same way, so the link run is one more draw from the
      distribution the scenario runs over the seeds are drawn from: the band
      is their 99 % prediction interval (:func:`_prediction`).
    * Resolution: one count of one wheel (``q_pos``, ``q_heading``).

    With the scenario's start pose and estimates (``same_start``) the band
    is two-sided. A goal that starts nearer its goal (``e0`` below the
    scenario's start error) is ahead of the scenario's transient: only the
    upper end holds (the estimates the goals before adapted make the link's
    errors smaller still, which no timing predicts); ``head_start_s`` (when
    the scenario's own error came down to ``e0``) and ``pos_head_start`` (the
    scenario's error shifted by it) are reported, not checked. Heading of such
    a goal: reported (it starts at its goal heading, and what is left is the
    heading's floor, not a tail)."""
    delta = 2 * period
    tau_p = _decay_time(t, pos_err, 0.0, hold, settle)
    tau_h = _decay_time(t, np.abs(heading_err), 0.0, hold, settle)
    p = [r[1] for r in scn]
    h = [r[2] for r in scn]
    s = 0.0 if same_start else _catch_up(t, pos_err, e0)
    (p_lo, p_hi), (h_lo, h_hi) = _prediction(p), _prediction(h)
    return {"delta_s": delta, "tau_pos_s": tau_p, "tau_heading_s": tau_h,
            "scenario_pos_seeds": p, "scenario_heading_seeds": h,
            "head_start_s": s, "pos_head_start": p[0] * math.exp(-s / tau_p),
            "pos_hi": p_hi * math.exp(delta / tau_p) + q_pos,
            "pos_lo": max(0.0, p_lo * math.exp(-delta / tau_p) - q_pos) if same_start
            else None,
            "heading_hi": h_hi * math.exp(delta / tau_h) + q_heading if same_start else None,
            "heading_lo": max(0.0, h_lo * math.exp(-delta / tau_h) - q_heading)
            if same_start else None}


#: the confidence of the prediction interval of the seed spread
CONFIDENCE = 0.99


def _prediction(values) -> tuple:
    """The two-sided ``CONFIDENCE`` prediction interval of one more draw from
    the distribution ``values`` were drawn from (Student's t, n - 1 degrees of
    freedom: ``mean +- t s sqrt(1 + 1/n)``)."""
    from scipy.stats import t as student
    n = len(values)
    m, sd = float(np.mean(values)), float(np.std(values, ddof=1))
    k = float(student.ppf(0.5 + CONFIDENCE / 2, n - 1)) * math.sqrt(1 + 1 / n)
    return max(0.0, m - k * sd), m + k * sd             # an RMS error is >= 0


def _within(v, lo, hi) -> bool:
    return (lo is None or v >= lo) and (hi is None or v <= hi)


def compare(link, scn, goals, hold, settle, scn_runs, link_run, *, period, q_pos,
            q_heading, start_pose0) -> dict:
    """Rows of both runs' settled errors with the band of :func:`tolerance`;
    ``scn[k]``: the scenario runs' rows of goal k (one per seed),
    ``scn_runs[k]``: the first scenario run's ``(t, pos_err, heading_err)`` of
    goal k, ``link_run``: the link run's ``(t, x)``."""
    t_l, x_l = link_run
    rows = []
    for k, (g, lr, sr) in enumerate(zip(goals, link, scn)):
        i = int(np.searchsorted(t_l, lr[0] + period / 2))
        start = (x_l[i, 0], x_l[i, 1]) if k else start_pose0[:2]
        gx, gy, _ = goal_pose(g)
        e0 = float(math.hypot(start[0] - gx, start[1] - gy))
        t, pe, he = scn_runs[k]
        tol = tolerance(sr, e0, t=t, pos_err=pe, heading_err=he, hold=hold, settle=settle,
                        period=period, q_pos=q_pos, q_heading=q_heading, same_start=k == 0)
        ok = _within(lr[1], tol["pos_lo"], tol["pos_hi"]) and \
            _within(lr[2], tol["heading_lo"], tol["heading_hi"])
        rows.append({"goal": k, **g, "start_s": lr[0], "start_error_m": e0,
                     "link_pos": lr[1], "link_heading": lr[2], "scenario_pos": sr[0][1],
                     "scenario_heading": sr[0][2], "samples": lr[3], **tol, "within": ok})
    return {"rows": rows, "within": all(r["within"] for r in rows)}


def _num(v, f="{:.3g}"):
    return "—" if v is None else f.format(v)


def table(res) -> str:
    """The comparison as a markdown table."""
    head = (f"Experiment 3 over the link ({res['scenario']}: {len(res['rows'])} goals, "
            f"each held {res['hold_s']} s, settled = its last {res['settle_s']} s)\n\n"
            "| goal | φ (rad) | start s | link pos (mm) | scenario pos (mm) | band (mm) "
            "| link heading (mrad) | scenario heading (mrad) | band (mrad) | within |\n"
            "|---:|---:|---:|---:|---:|---|---:|---:|---|---|\n")
    lines = []
    for r in res["rows"]:
        mm = lambda v: None if v is None else 1e3 * v  # noqa: E731
        lines.append(
            f"| {r['goal']} | {r['phi']:.4f} | {r['start_s']:.3f} | {1e3 * r['link_pos']:.4f} "
            f"| {1e3 * r['scenario_pos']:.4f} | {_num(mm(r['pos_lo']), '{:.4f}')} .. "
            f"{_num(mm(r['pos_hi']), '{:.4f}')} | {1e3 * r['link_heading']:.4f} "
            f"| {1e3 * r['scenario_heading']:.4f} | {_num(mm(r['heading_lo']), '{:.4f}')} .. "
            f"{_num(mm(r['heading_hi']), '{:.4f}')} | {'yes' if r['within'] else 'NO'} |")
    return head + "\n".join(lines) + "\n"
