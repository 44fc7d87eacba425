"""The one run skeleton (cosim.runner) under the three run modes: provenance,
labelled telemetry, failed runs, progress; the sampled mode's measurement
chain against the firmware's; cheap plots and imports."""

import gc
import hashlib
import io
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cosim import ideal, run, sampled
from cosim.cli import main, version
from cosim.plots import RUN_FIGURES, envelope, plot_run, thin_path
from cosim.runner import SIGNALS, Progress, load_telemetry, signal_table
from cosim.scenario import load_scenario
from firmware.control import make_controller

ROOT = Path(__file__).resolve().parent.parent
# as tests/test_cosim.py: a slow clock keeps the co-simulated runs short
CLOCK, RATE = 4_000_000, 250


def _cosim(out, controller="polar", duration=0.04, **kw):
    return run.run_cosim("limacon", controller, duration=duration, clock_hz=CLOCK,
                         control_hz=RATE, out=out, ideal=False, plots=False, progress=False,
                         **kw)


def _ideal(out, controller="cartesian", duration=0.05):
    return ideal.run_ideal("archimedes", controller, duration=duration, out=out,
                           progress=False, plots=False)


def _sampled(out, controller="improved", duration=0.05, **kw):
    return sampled.run_sampled("archimedes", controller, duration=duration, out=out,
                               latency="sample", seed=4, progress=False, **kw)


MODES = {
    "ideal": (_ideal, {"controller": "cartesian", "duration": 0.05, "continuous": False,
                       "mode": "ideal"}),
    "sampled": (_sampled, {"controller": "improved", "duration": 0.05, "latency": "sample",
                           "seed": 4, "mode": "sampled", "velocity_tau": 0.0}),
    "cosim": (_cosim, {"controller": "polar", "duration": 0.04, "backend": "model",
                       "clock_hz": CLOCK, "control_hz": RATE, "seed": 0, "waves": None,
                       "mode": "cosim"}),
}


@pytest.mark.parametrize("mode", sorted(MODES))
def test_metrics_record_provenance_and_telemetry_its_signals(mode, tmp_path):
    fn, options = MODES[mode]
    out = tmp_path / mode
    fn(out)
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is True
    prov = m["provenance"]
    text = (out / "scenario.toml").read_bytes()
    assert prov["scenario_sha256"] == hashlib.sha256(text).hexdigest()
    assert prov["omnisopc"] == version()
    if (ROOT / ".git").exists():
        assert len(prov["git_commit"]) == 40 and isinstance(prov["git_dirty"], bool)
    for k, v in options.items():
        assert prov["options"][k] == v, k
    assert prov["options"]["cases"] == m["cases"]

    arrays, signals = load_telemetry(out / "telemetry.npz")
    keys = set(arrays) - {"labels"}
    assert keys and set(signals) == keys
    for k in keys:
        assert signals[k]["unit"], k
        cols = signals[k]["columns"]
        if arrays[k].ndim == 3:           # (case, sample, column)
            assert len(cols) == arrays[k].shape[2], k
            if isinstance(signals[k]["unit"], list):
                assert len(signals[k]["unit"]) == len(cols), k
    # a plain np.load still reads it, without pickles
    with np.load(out / "telemetry.npz", allow_pickle=False) as z:
        assert z["t"].shape == arrays["t"].shape


def test_signal_table_rejects_an_undocumented_key():
    with pytest.raises(KeyError, match=r"\['wobble'\] have no entry in cosim.runner.SIGNALS"):
        signal_table(["t", "wobble"])
    assert signal_table(["U"])["U"]["unit"] == "V"


class _Flaky:
    """A controller that raises in its ``after + 1``-th update."""

    def __init__(self, ctrl, after):
        self._ctrl, self._left = ctrl, after

    def __getattr__(self, name):
        return getattr(self._ctrl, name)

    def update(self, *a, **k):
        if self._left == 0:
            raise RuntimeError("controller fault injected by the test")
        self._left -= 1
        return self._ctrl.update(*a, **k)


def _flaky_factory(after):
    def make(*a, **k):
        return _Flaky(make_controller(*a, **k), after)
    return make


@pytest.mark.parametrize("mode", sorted(MODES))
def test_a_failing_run_leaves_the_error_and_the_periods_done(mode, tmp_path, monkeypatch):
    fn, _ = MODES[mode]
    # (the sampled mode builds its controller as the co-simulation does)
    module = {"ideal": ideal, "sampled": run, "cosim": run}[mode]
    monkeypatch.setattr(module, "make_controller", _flaky_factory(4))
    out = tmp_path / mode
    # (the fault is in the Python law: the firmware that runs it is the Python one)
    kw = {"firmware": "python"} if mode != "ideal" else {}
    with pytest.raises(RuntimeError, match="fault injected"):
        fn(out, **kw)
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is False
    assert m["error"] == "RuntimeError: controller fault injected by the test"
    assert m["provenance"]["options"]["mode"] == MODES[mode][1]["mode"]
    arrays, signals = load_telemetry(out / "telemetry.npz")
    n = arrays["t"].shape[1]
    if mode == "cosim":
        assert 1 <= n <= 4              # the firmware's records of the jobs that completed
    else:
        assert n == 4
    assert np.all(np.isfinite(arrays["x"]))
    assert set(signals) == set(arrays) - {"labels"}
    assert m["whole"]["samples"] == n


class _FakeTTY(io.StringIO):
    def isatty(self):
        return True


def test_progress_is_silent_without_a_terminal():
    s = io.StringIO()
    p = Progress("run", 2.0, stream=s)
    assert not p.active
    for t in (0.5, 1.0, 2.0):
        p(t, force=True)
    p.done()
    assert s.getvalue() == ""


def test_progress_draws_a_bar_with_eta_on_a_terminal():
    s = _FakeTTY()
    p = Progress("limacon/improved", 2.0, stream=s)
    assert p.active
    p(1.0, force=True)
    text = s.getvalue()
    p.done()
    assert "limacon/improved" in text and "1.00/2.00 s" in text and "real time" in text
    assert "<" in text                     # elapsed<remaining (the ETA)
    quiet = _FakeTTY()
    assert not Progress("x", 1.0, enabled=False, stream=quiet).active
    assert quiet.getvalue() == ""


def test_commands_print_one_line_without_a_terminal(tmp_path, capsys):
    assert main(["ideal", "archimedes", "--controller", "polar", "--duration", "0.05",
                 "--out", str(tmp_path / "i")]) == 0
    assert main(["sampled", "archimedes", "--duration", "0.05",
                 "--out", str(tmp_path / "s")]) == 0
    cap = capsys.readouterr()
    assert cap.err == ""
    lines = cap.out.splitlines()
    assert len(lines) == 2 and "rms pos err" in lines[0] and "sampled: steady rms" in lines[1]


@pytest.mark.parametrize("mode", ["run", "sampled"])
def test_profile_splits_the_loops_time_by_part(mode, tmp_path, capsys):
    """``--profile``: the loop under cProfile, its own time by part into
    profile.txt (and the stats for pstats), the groups printed."""
    import pstats
    from cosim.runner import PROFILE_GROUPS
    # (the firmware image off: its loop, the native engine's calls inside it,
    # is one C call that cProfile cannot split)
    extra = ["--no-ideal", "--quiet", "--image", "off"] if mode == "run" else ["--quiet"]
    out = tmp_path / mode
    assert main([mode, "limacon", "--duration", "0.2", "--out", str(out), "--profile",
                 *extra]) == 0
    printed = capsys.readouterr().out
    text = (out / "profile.txt").read_text()
    shares = {}
    for key, label, _ in PROFILE_GROUPS:
        assert label in printed and label in text
        shares[key] = float(text.split(label)[1].split("s")[0])
    st = pstats.Stats(str(out / "profile.pstats"))
    assert sum(shares.values()) == pytest.approx(st.total_tt, abs=0.05)
    # each part where it should be: the firmware's Python and its C in both, the
    # native engine in the co-simulation
    assert shares["c_firmware"] > 0
    if mode == "run":
        assert shares["native"] > 0 and shares["py_firmware"] > 0


def test_sampled_validate_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "v"
    assert main(["sampled", "archimedes", "--controller", "improved", "--duration", "0.05",
                 "--validate", "--quiet", "--out", str(out)]) == 0
    line = capsys.readouterr().out
    v = json.loads((out / "metrics.json").read_text())["validation"]
    # the co-simulation's last record is still in the firmware's queue at the end
    assert v["samples"] == 49 and v["case"] == 0
    assert "vs co-simulation (case 0, 49 samples): position diff rms" in line
    assert 0 <= v["pos_diff_rms"] <= v["pos_diff_max"] < 1e-4
    # the voltages: a one-count difference between the two runs' velocity
    # estimates (8 mm/s) moves the improved law's start-up voltage by ~2.6 V
    # (its velocity gain); the position, which integrates them, stays within 0.1 mm
    assert v["U_diff_rms"] < 1.0 and v["U_diff_max"] < 5.0


@pytest.mark.parametrize("firmware", ["c", "python"])
def test_sampled_measurement_chain_is_the_firmwares_sample_for_sample(firmware):
    """Same QEP counts in as the firmware on the co-simulated SoPC got: the same
    pose, pose rate, wheel speeds and DAC requests out, bit for bit, with
    either firmware (the sampled loop takes the dead reckoning of its
    controller's kind: the C's, single precision, or the Python's, double)."""
    sc = load_scenario("limacon")
    hw = replace(sc.hardware, clock_hz=CLOCK, control_hz=RATE)
    sc = replace(sc, hardware=hw)
    case = sc.cases[0]
    tel, _ = run.run_case_cosim(sc, case, "improved", 0.4, hw=hw, seed=3, firmware=firmware)
    counts = tel["counts"]
    assert np.all(np.ptp(counts, axis=0) > 100)          # the wheels turn
    ctrl = run.firmware_controller(firmware, "improved", case.reference, hw.dt, hw.u_max,
                                   sc.controller_params("improved"))
    loop = sampled.SampledLoop(sc, case, ctrl, seed=3)
    assert loop.code == firmware
    loop.odo.reset(tel["odo_pose"][0], counts[0])
    for k in range(1, len(counts)):
        meas = loop.measure_counts(counts[k])
        assert np.array_equal(meas.pose, tel["odo_pose"][k]), k
        assert np.array_equal(meas.pose_rate, tel["odo_rate"][k]), k
        assert np.array_equal(meas.wheel_speed, tel["wheel_speed_est"][k]), k
    for k in range(len(counts)):
        assert loop.dac_values(tel["U"][k]) == list(tel["dac_value"][k]), k


def test_model_backend_runs_without_amaranth_and_modules_import_no_matplotlib():
    code = ("import sys, cosim.run, cosim.ideal, cosim.sampled, cosim.plots\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('amaranth', 'matplotlib'))\n"
            "print(bad)\n")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"


@pytest.mark.parametrize("mode", ["cosim", "sampled"])
def test_simulation_loops_make_no_cyclic_garbage(mode):
    # cosim.runner.gc_paused turns the collector off in the loops: safe only
    # because they leave nothing for it (a collection in the loop frees nothing)
    sc = load_scenario("limacon")
    found = []

    def probe(t, *_):
        found.append((gc.isenabled(), gc.collect()))

    if mode == "cosim":
        run.run_case_cosim(sc, sc.cases[0], "improved", 0.05, progress=probe)
    else:
        sampled.run_case_sampled(sc, sc.cases[0], "improved", 0.5, progress=probe)
    assert len(found) >= 5
    assert found[2:] == [(False, 0)] * len(found[2:])
    assert gc.isenabled()


def _cosim_figures(out):
    return run.run_cosim("limacon", "adaptive", duration=0.04, clock_hz=CLOCK, control_hz=RATE,
                         out=out, ideal=True, plots=True, progress=False)


FIGURES = {f"{n}.png" for n in RUN_FIGURES} | {"cosim_vs_ideal.png"}


def test_the_figure_workers_draw_every_figure(tmp_path):
    _cosim_figures(tmp_path / "a")
    assert {p.name for p in (tmp_path / "a").glob("*.png")} == FIGURES


def test_a_failed_figure_worker_leaves_its_figures_to_the_run(tmp_path, monkeypatch, capsys):
    def broken(conn, names, ideal_args, parent_ends=()):
        conn.send((False, "RuntimeError: worker fault injected by the test"))
        conn.close()

    monkeypatch.setattr(run, "_figure_child", broken)
    _cosim_figures(tmp_path / "b")
    assert {p.name for p in (tmp_path / "b").glob("*.png")} == FIGURES
    err = capsys.readouterr().err
    assert "the figure worker failed (RuntimeError: worker fault injected" in err
    assert "drawing overlay, errors here" in err and "drawing path, estimates, voltages" in err


def test_plot_run_names_a_figure_it_does_not_have(tmp_path):
    with pytest.raises(ValueError, match=r"figures \['paths'\], expected names from"):
        plot_run([], tmp_path, "t", 1.0, figures=["paths"])


def test_envelope_keeps_every_peak_in_time_order():
    t = np.arange(100_000) * 1e-3
    y = np.sin(t) + 1e-3 * np.sin(977 * t)
    y[12_345], y[54_321] = 5.0, -7.0                      # one-sample spikes
    y[70_000:70_010] = np.nan
    tt, yy = envelope(t, y, 500)
    assert len(tt) <= 1000 and np.all(np.diff(tt) > 0)
    assert np.nanmax(yy) == 5.0 and np.nanmin(yy) == -7.0
    assert 12.345 in tt and 54.321 in tt
    short_t, short_y = envelope(t[:800], y[:800], 500)
    assert np.array_equal(short_y, y[:800])
    with pytest.raises(ValueError, match="bins 0, expected an integer >= 1"):
        envelope(t, y, 0)


def test_thin_path_keeps_ends_and_every_new_cell():
    s = np.linspace(0, 2 * np.pi, 40_000)
    x, y = np.cos(s), np.sin(s)
    xx, yy = thin_path(x, y, 2.0 / 1600)
    assert 1000 < len(xx) < 10_000
    assert (xx[0], yy[0], xx[-1], yy[-1]) == (x[0], y[0], x[-1], y[-1])
    # no point of the full path lies more than two cells from the thinned one
    d = np.min(np.hypot(x[::97, None] - xx[None, :], y[::97, None] - yy[None, :]), axis=1)
    assert d.max() < 2 * 2.0 / 1600


def test_every_signal_has_a_unit():
    for k, s in SIGNALS.items():
        assert s.unit and s.desc, k
        if isinstance(s.unit, tuple):
            assert len(s.unit) == len(s.columns), k
