"""Fault injection (issue 19): the engine's fault stage, the firmware's fault
reactions (each test fails without its reaction), the campaign's verdict and
its CLI, the RTL check. Short windows: the faults are injected 0.3 s into a
0.7 s run of the campaign scenario (the robot is moving from about 0.1 s on);
the whole matrix is ``make faults``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cosim import faults as F
from firmware.odometry import Odometry, OdometryParams

CFG = F.CampaignConfig(at=0.3, duration=0.7)
FAULT = {f.name: f for f in F.FAULTS}


@pytest.fixture(scope="module")
def base():
    return F.run_fault(None, CFG)


_runs = {}


def run(name):
    """The run of fault ``name`` (once per test session)."""
    if name not in _runs:
        _runs[name] = F.run_fault(FAULT[name], CFG)
    return _runs[name]


def volts_after(r, cycle):
    v = r["volts"]
    return v[v[:, 0] > cycle][:, 1:]


# -- the table ------------------------------------------------------------------------------

def test_table_is_the_one_source():
    assert len(set(F.FAULT_NAMES)) == len(F.FAULTS)
    for f in F.FAULTS:
        assert f.group in F.GROUPS
        assert f.reaction in ("tolerate", "reject", "count", "stop", "hw-stop")
        assert (f.signal is None) == (f.latency_ms is None), f.name
        assert f.signal is None or f.signal in F._SIGNALS
        assert sum(map(bool, (f.pins, f.drive, f.firmware, f.plant))) <= 1 or \
            f.name == "payload_step"
    # every group of the issue is covered
    assert {f.group for f in F.FAULTS} == set(F.GROUPS)


def test_docs_matrix_is_generated_from_the_table():
    from pathlib import Path
    doc = (Path(__file__).resolve().parent.parent / "docs" / "faults.md").read_text()
    assert F.matrix_markdown() in doc, "docs/faults.md: regenerate the matrix " \
        "(python -c 'from cosim.faults import matrix_markdown; print(matrix_markdown())')"


# -- the pin stage --------------------------------------------------------------------------

def test_glitches_shorter_than_the_filter_change_nothing(base):
    r = run("glitch_short")
    assert r["stage"]["altered"] == 20          # they did reach the QEP's pins
    for k in base["tel"]:
        assert np.array_equal(base["tel"][k], r["tel"][k], equal_nan=True), k


def test_a_and_b_together_are_two_phase_errors_per_pulse():
    r = run("ab_together")
    assert r["report"]["phase_errors"] == [20, 0, 0]
    assert r["report"]["qep_flag_counts"]["perr"][0] >= 1


def test_dropped_transitions_show_as_phase_errors():
    r = run("missed_pulses")
    assert r["stage"]["dropped"] > 0
    assert r["report"]["phase_errors"][0] == r["stage"]["dropped"]


def test_a_faulted_run_is_reproducible():
    a = F.run_fault(FAULT["bounce"], CFG)
    b = run("bounce")
    assert a["stage"] == b["stage"] and a["stage"]["altered"] > 0
    for k in a["tel"]:
        assert np.array_equal(a["tel"][k], b["tel"][k], equal_nan=True), k


def test_bad_stage_entries_are_refused(base):
    from cosim.run import run_case_cosim
    from cosim.scenario import load_scenario

    class Bad:
        def arm(self, side, app, hal):
            side.set_faults([(F.XOR, 5, 1, 10, 20, 1, 1, 0)], [])

        def period(self, t):
            pass
    sc = load_scenario("point")
    with pytest.raises(ValueError, match="pin fault port 5"):
        run_case_cosim(sc, sc.cases[0], "improved", 0.002, inject=Bad())


# -- the firmware's reactions (each fails without it) --------------------------------------

def test_odometry_rejects_the_counts_of_a_flagged_channel():
    odo = Odometry(OdometryParams(), counts0=(0, 0, 0))
    odo.update((10, 20, 30))
    ref = Odometry(OdometryParams(), counts0=(0, 0, 0))
    ref.update((10, 20, 30))
    # channel 1 read 26 (a phase error lost counts): its motion is taken as the last (+20)
    got = odo.update_rejecting((21, 26, 33), 0b010)
    assert got == ref.update((21, 40, 33))
    assert odo.last_delta == (11, 20, 3) and odo.counts == (21, 26, 33)
    assert odo.update_rejecting((21, 26, 33), 0) == odo.pose


def test_samples_with_phase_errors_are_rejected():
    r = run("ab_together")
    sup = r["report"]["supervisor"]
    assert sup["rejected_samples"] == 10
    assert all(m == 1 for _, m in sup["reject_log"])
    assert 10 <= len(sup["perr_log"]) <= 20 and {ch for _, ch in sup["perr_log"]} == {0}
    # each rejected sample comes after the ISR saw its phase errors
    assert all(any(c < r for c, _ in sup["perr_log"]) for r, _ in sup["reject_log"])
    assert sup["stopped"] is None


def test_supervisor_stops_on_a_qep_watchdog_trip():
    r = run("wire_ab")
    sup = r["report"]["supervisor"]
    assert sup["stopped"][1].startswith("QEP watchdog: no edge of wheel 1")
    lat = (sup["qep_watchdog"][0] - r["at_cycle"]) / r["clock_hz"]
    assert 0.050 <= lat < 0.052               # qep_watchdog_periods = 50
    assert np.all(volts_after(r, sup["stopped"][0] + 100_000) == 0.0)


def test_a_stalled_wheel_trips_the_qep_watchdog_and_stops_the_robot():
    r = run("stalled_wheel")
    after = r["truth_t"] >= CFG.at
    psi = r["truth_x"][after, 6]
    assert np.all(psi == psi[0]) and np.all(r["truth_x"][after, 9] == 0.0)   # locked
    sup = r["report"]["supervisor"]
    assert sup["stopped"][1].startswith("QEP watchdog: no edge of wheel 1")
    lat = (sup["qep_watchdog"][0] - r["at_cycle"]) / r["clock_hz"]
    assert 0.049 <= lat < 0.052               # qep_watchdog_periods = 50
    assert np.all(volts_after(r, sup["stopped"][0] + 100_000) == 0.0)
    k = np.searchsorted(r["truth_t"], sup["stopped"][0] / r["clock_hz"])
    speed = np.hypot(r["truth_x"][k:, 3], r["truth_x"][k:, 4])
    assert speed[-1] < 0.5 * speed[0]         # braking (at rest within 10 s: make faults)


def test_supervisor_stops_on_an_implausible_speed():
    r = run("amp_saturated")
    sup = r["report"]["supervisor"]
    assert sup["implausible"] is not None      # the drive or the speed check, first to fire
    assert sup["stopped"][1] == sup["implausible"][1]
    v = volts_after(r, sup["stopped"][0] + 100_000)
    assert np.all(v[:, 1:] == 0.0) and np.all(v[:, 0] == r["u_max"])   # wheel 1 stays at its rail


def test_safety_watchdog_zeroes_the_outputs_of_a_stalled_control_task():
    r = run("task_stall")
    rep = r["report"]
    wd = rep["supervisor"]["watchdog_irq"]     # the supervisor never runs again
    lat = (wd - r["at_cycle"]) / r["clock_hz"]
    assert lat <= 0.011                        # watchdog_periods = 10, kicked every 5
    v = volts_after(r, r["at_cycle"])
    assert np.all(v[-1] == 0.0) and np.all(volts_after(r, wd + 1000) == 0.0)
    v = r["volts"]
    k = np.flatnonzero(v[:, 0] > r["at_cycle"])[0]    # the first update after the stall...
    assert np.all(v[k, 1:] == 0.0) and abs(v[k, 0] - wd) < 1000   # ...is the watchdog's 0 V
    assert np.abs(v[k - 1, 1:]).max() > 1.0           # driven until then


def test_a_crashed_control_task_stops_the_robot():
    r = run("task_crash")
    sup = r["report"]["supervisor"]
    assert sup["crash"][1] == "RuntimeError: injected fault in the control law"
    assert sup["stopped"][1].startswith("control task crashed")
    assert np.all(volts_after(r, sup["stopped"][0] + 1000) == 0.0)
    assert r["report"]["watchdog_fault"] is not None     # and the backup trips


def test_an_unmapped_access_is_a_bus_error_that_stops_the_robot():
    r = run("unmapped_access")
    sup = r["report"]["supervisor"]
    assert sup["crash"][1].startswith("BusError") and "DECODEERROR" in sup["crash"][1]
    assert sup["stopped"] is not None


def test_a_missed_tick_is_counted():
    r = run("missed_tick")
    sup = r["report"]["supervisor"]
    assert sup["late_releases"] == 1
    assert abs(sup["late_log"][0][1] - 2 * 50_000) < 1_000   # one release in two periods
    assert sup["stopped"] is None


def test_without_supervise_nothing_reacts(base):
    from cosim.run import run_case_cosim
    f = FAULT["wire_ab"]
    inj = F._Injector(f, int(CFG.at * 50e6), 240.0)
    sc = F._scenario(CFG, f)
    cfg = dict(F.APP_CONFIG, supervise=False)
    _, rep = run_case_cosim(sc, sc.cases[0], CFG.controller, CFG.duration,
                            app_config=cfg, inject=inj)
    assert "supervisor" not in rep
    assert rep["qep_flag_counts"]["wd"][0] == 1               # detected, not acted on
    v = np.asarray(inj.side.voltage_log())
    assert np.abs(v[v[:, 0] > inj.at + 5_000_000][:, 1:]).max() > 1.0


# -- the verdict, the CLI, the RTL ---------------------------------------------------------

def test_verdicts_of_a_small_matrix(base):
    rows = {n: F.judge(FAULT[n], run(n), base) for n in ("glitch_short", "ab_together",
                                                         "task_crash")}
    assert rows["glitch_short"]["pass"] and rows["glitch_short"]["latency_ms"] is None
    assert rows["ab_together"]["pass"] and 0 < rows["ab_together"]["latency_ms"] < 1.0
    crash = rows["task_crash"]
    assert crash["checks"]["detected"] and crash["checks"]["stopped"]
    # 0.4 s after the stop the robot still rolls: the verdict says so
    assert not crash["checks"]["at rest"] and not crash["pass"]
    text = F.table_markdown(list(rows.values()))
    assert text.count("\n") == 2 + 3 and "| `ab_together` |" in text


def test_cli_campaign_and_errors(tmp_path, capsys):
    from cosim.cli import main
    out = tmp_path / "f"
    assert main(["faults", "--faults", "glitch_short", "--at", "0.05", "--duration", "0.1",
                 "--out", str(out), "--no-plots", "--quiet"]) == 0
    got = json.loads((out / "faults.json").read_text())
    assert [r["fault"] for r in got["faults"]] == ["glitch_short"] and got["passed"] == 1
    assert "| `glitch_short` |" in (out / "faults.md").read_text()
    assert json.loads((out / "metrics.json").read_text())["complete"] is True
    assert "1 of 1 faults pass" in capsys.readouterr().out
    assert F.summary_markdown(out).startswith("Fault campaign")
    assert main(["faults", "--faults", "nope"]) == 2
    assert "--faults: expected comma-separated faults" in capsys.readouterr().err
    assert main(["faults", "--at", "2", "--duration", "1", "--out", str(tmp_path / "g")]) == 2
    assert "--at: expected 0 < at < duration" in capsys.readouterr().err


def test_the_faulted_window_is_the_same_on_the_rtl():
    vb = pytest.importorskip("cosim.verilator_backend")
    from cosim.backend import BackendError
    try:
        vb.find_tools()
    except BackendError as e:
        pytest.skip(str(e))
    r = F.rtl_check(window=0.012, at=0.004)
    assert r["equal"], r["differences"]
    assert r["phase_errors"][0] > 0 and r["rejected_samples"] > 0
