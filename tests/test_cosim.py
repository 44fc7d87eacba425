"""The closed loop: plant → encoder pins → QEP → bus → firmware → DAC → plant.

The same short closed-loop scenario on the RTL (pysim) and on the golden
models gives identical bus transfers (cycle, address, data, response), IRQ
cycles and DAC events; runs are bit-identical for the same seed; an
interrupted run leaves a folder that says so.
"""

import json
from dataclasses import replace

import numpy as np
import pytest

from cosim.cli import main as cli_main
from cosim.run import run_case_cosim, run_cosim
from cosim.scenario import load_scenario, ScenarioError

# A slow clock and control rate keep the RTL simulator's share short; the
# firmware's modelled cost (~7.5 k cycles per period) still fits a period.
CLOCK, RATE = 4_000_000, 250


def short(name="limacon"):
    sc = load_scenario(name)
    hw = replace(sc.hardware, clock_hz=CLOCK, control_hz=RATE)
    return sc, hw


@pytest.mark.slow
def test_pysim_and_model_agree_in_closed_loop():
    sc, hw = short()
    runs = {}
    for backend in ("model", "pysim"):
        tel, rep = run_case_cosim(sc, sc.cases[0], "adaptive", 6 / RATE, backend=backend,
                                  hw=hw, seed=3, trace=True)
        runs[backend] = (tel, rep)
    m, p = runs["model"][1]["trace"], runs["pysim"][1]["trace"]
    assert len(m["transfers"]) > 100
    assert m["transfers"] == p["transfers"]
    assert m["outputs"] == p["outputs"]
    assert m["latches"] == p["latches"]
    irq = [e for e in m["outputs"] if e[1] == "irq"]
    assert len(irq) >= 10           # timer ticks seen as IRQ edges
    np.testing.assert_array_equal(runs["model"][0]["x"], runs["pysim"][0]["x"])
    np.testing.assert_array_equal(runs["model"][0]["U"], runs["pysim"][0]["U"])


def test_same_seed_is_bit_identical_and_seed_matters():
    sc, hw = short()
    a, _ = run_case_cosim(sc, sc.cases[0], "adaptive", 0.06, hw=hw, seed=7)
    b, _ = run_case_cosim(sc, sc.cases[0], "adaptive", 0.06, hw=hw, seed=7)
    c, _ = run_case_cosim(sc, sc.cases[0], "adaptive", 0.06, hw=hw, seed=8)
    for k in ("x", "U", "odo_pose", "dac_value"):
        np.testing.assert_array_equal(a[k], b[k])
    assert not np.array_equal(a["counts"], c["counts"])


def test_closed_loop_moves_toward_reference_and_odometry_tracks_truth():
    sc, hw = short()
    tel, rep = run_case_cosim(sc, sc.cases[0], "adaptive", 0.5, hw=hw, seed=1)
    x, ref, odo = tel["x"], tel["ref_pose"], tel["odo_pose"]
    e0 = np.hypot(*(x[0, :2] - ref[0, :2]))
    e1 = np.hypot(*(x[-1, :2] - ref[-1, :2]))
    assert e1 < e0 - 0.05                        # the robot closes on the reference
    drift = np.hypot(odo[:, 0] - x[:, 0], odo[:, 1] - x[:, 1])
    assert drift.max() < 2e-3                    # dead reckoning from real counts
    assert rep["overruns"] == 0
    assert rep["engine"]["latch_events"] >= 3 * 0.5 * RATE - 6
    assert np.all(np.abs(tel["U"]) <= hw.u_max + 1e-9)


def test_run_folder_and_interrupted_run(tmp_path, monkeypatch):
    sc, hw = short()
    out = tmp_path / "ok"
    res = run_cosim(sc, "polar", duration=0.04, clock_hz=CLOCK, control_hz=RATE, out=out,
                    ideal=True, progress=False)
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is True and m["backend"] == "model"
    for key in ("whole", "peak_abs_U", "cpu_load_percent", "deadline_misses", "overruns",
                "qep_phase_errors", "real_time_factor"):
        assert key in m, key
    assert (out / "telemetry.npz").exists() and (out / "cosim_vs_ideal.png").exists()
    assert (out / "scenario.toml").read_text().startswith("#")

    # Ctrl-C in the 5th period of the Python firmware, in the image's second call
    import firmware.c.image as fimage
    import firmware.rtos as rtos
    from firmware.c.image import FirmwareImage
    monkeypatch.setattr(fimage, "RUN_PERIODS", 4)
    for cls, name, at in ((rtos.Kernel, "run_until", 5), (FirmwareImage, "run", 2)):
        calls = {"n": 0}
        orig = getattr(cls, name)

        def boom(self, *args, calls=calls, orig=orig, at=at):
            calls["n"] += 1
            if calls["n"] == at:
                raise KeyboardInterrupt
            return orig(self, *args)

        monkeypatch.setattr(cls, name, boom)
        bad = tmp_path / f"interrupted-{name}"
        with pytest.raises(KeyboardInterrupt):
            run_cosim(sc, "adaptive", duration=0.04, clock_hz=CLOCK, control_hz=RATE, out=bad,
                      progress=False, image=name == "run")
        m = json.loads((bad / "metrics.json").read_text())
        assert m["complete"] is False and "KeyboardInterrupt" in m["error"]
        assert calls["n"] == at
        monkeypatch.setattr(cls, name, orig)


def test_cli_errors_name_the_flag(capsys):
    assert cli_main(["run", "limacon", "--waves", "3"]) == 2
    assert "--waves: expected T0:T1 in seconds with 0 <= T0 < T1 (e.g. 0.010:0.012), got '3'" \
        in capsys.readouterr().err
    assert cli_main(["run", "limacon", "--backend", "fpga"]) == 2
    assert "--backend: invalid choice: 'fpga'" in capsys.readouterr().err
    assert cli_main(["run", "limacon", "--control-hz", "7", "--duration", "0.01"]) == 2
    assert "hardware.control_hz: expected a divisor of hardware.clock_hz (50000000), got 7" in \
        capsys.readouterr().err
    assert cli_main(["run", "limacon", "--clock-hz", "-5"]) == 2
    assert "--clock-hz: expected an integer >= 1, got '-5'" in capsys.readouterr().err
    assert cli_main(["run", "limacon", "--qep", "fast"]) == 2
    assert "--qep: invalid choice: 'fast' (choose from 'channel', 'tdm')" in \
        capsys.readouterr().err


def test_run_with_the_time_multiplexed_qep(tmp_path, monkeypatch):
    """``--qep tdm``: the SoPC with hdl.qep_tdm's block, in a folder of its own,
    which says so."""
    monkeypatch.chdir(tmp_path)
    assert cli_main(["run", "limacon", "--qep", "tdm", "--duration", "0.02", "--no-ideal",
                     "--quiet"]) == 0
    m = json.loads((tmp_path / "runs" / "limacon-adaptive-model-tdm" / "metrics.json")
                   .read_text())
    assert m["complete"] is True and m["qep"] == "tdm"
    assert m["provenance"]["options"]["qep"] == "tdm"


def test_qep_count_tracks_the_wheel_angle_at_every_window_cut():
    """At every plant-window cut (each DAC latch) the QEP position equals the
    encoder count of the plant's wheel angle (but for the edges still in the
    QEP's input pipeline): no crossing is lost or added when the window
    restarts. Regression: pin events at the cut cycle itself were dropped, and
    at the rose's 11 m radius (≈ 280 k counts/s per wheel) the counts drifted
    by tens of counts in seconds (measured: 8 lost on wheel 1 in 0.5 s),
    which showed as millimetres of dead-reckoning drift."""
    from cosim import plant as pm
    from cosim.run import run_case_cosim
    from hdl.spec.soc import memory_map
    sc = load_scenario("rose")
    k = sc.hardware.counts_per_rev * sc.hardware.gear_ratio / (2 * np.pi)
    mm = memory_map()
    probes = [mm.addr("qep", ("ch", c, "pos")) for c in range(3)]
    sides = []

    def configure(side):
        side.trace_cuts = True
        side.cut_probes = probes
        sides.append(side)
    run_case_cosim(sc, sc.cases[0], "improved", 0.5, configure=configure)
    cuts = sides[0].cut_states()
    assert len(cuts) > 900
    off, worst = None, 0
    for _, x, pos in cuts:
        pos = np.array([(p + 2**31) % 2**32 - 2**31 for p in pos])
        d = pos - np.floor(k * pm.wheel_angles(x))
        if off is None:
            off = d
        worst = max(worst, int(np.abs(d - off).max()))
    # an edge of the last few cycles (the cut cycle's own events, the QEP's
    # synchronizer and filter latency) is not counted yet: one count at most
    assert worst <= 1


def test_initial_pin_levels_on_the_encoder_ports():
    """Regression: the initial encoder levels were always named ``qep__*``
    whatever the encoder bank's ports; now the engine takes the board's
    encoder ports (cosim.engine.ENCODER_PORTS) for the levels and the edges
    alike. The first pin events a backend gets are the levels, on those ports."""
    from cosim.backend import make_backend
    from cosim.encoder import EncoderBank, EncoderParams
    from cosim.engine import ENCODER_PORTS, hardware_side
    from cosim.analog import AnalogParams
    from cosim import plant as pm
    from hdl.spec.soc import SoPCConfig

    class Recording:
        def __init__(self, be):
            self.be, self.pins = be, []

        def __getattr__(self, name):
            return getattr(self.be, name)

        def advance(self, n, pins=(), **kw):
            self.pins += list(pins)
            return self.be.advance(n, pins, **kw)

    sc, hw = short()
    cfg = SoPCConfig(clock_hz=CLOCK)
    rec = Recording(make_backend("pysim", cfg))
    x0 = pm.initial_state((0.1, 0.2, 0.3), params=sc.plant)
    x0[6:9] = [0.01, 0.5, 1.0]
    enc = EncoderParams(lines=500, gear_ratio=20.0)
    try:
        side = hardware_side(backend=rec, config=cfg, plant_params=sc.plant, x0=x0,
                             encoders=[enc] * 3, analog=AnalogParams(), plant_step=1000)
        side.advance(10, False)
    finally:
        rec.be.close()
    bank = EncoderBank(3, enc)
    bank.reset(pm.wheel_angles(x0))
    assert rec.pins[:3] == [(0, p, v) for p, v in zip(ENCODER_PORTS, bank.vectors())]


def test_metrics_report_the_rtos_deadline_misses(monkeypatch, tmp_path):
    """Regression: metrics.json read a key the RTOS report does not have and
    always said 0 deadline misses."""
    import firmware.rtos as rtos
    orig = rtos.Kernel.report

    def report(self):
        r = orig(self)
        r["deadline_misses"] = 3
        return r
    monkeypatch.setattr(rtos.Kernel, "report", report)
    sc, hw = short()
    res = run_cosim(sc, "polar", duration=0.01, clock_hz=CLOCK, control_hz=RATE,
                    out=tmp_path / "r", ideal=False, plots=False, progress=False)
    assert res.metrics["deadline_misses"] == 3
    assert res.metrics["firmware"]["rtos"]["deadline_misses"] == 3


def test_dac_resolution_other_than_the_hardware_is_refused():
    """The scenario's DAC resolution serves the ideal and sampled modes; the
    co-simulated SoPC has the AD7541's 12 bits (hdl.spec.dac.BITS) and a run
    that asks for another says so instead of scaling the codes wrongly."""
    from hdl.spec.dac import BITS
    sc, hw = short()
    with pytest.raises(ScenarioError, match=rf"hardware.dac.bits = 10: the co-simulated SoPC "
                                            rf"drives the AD7541, a {BITS}-bit DAC"):
        run_case_cosim(sc, sc.cases[0], "adaptive", 0.01, hw=replace(hw, dac_bits=10))


def test_engine_reports_the_pin_events_of_the_whole_run():
    """The engine counts the encoder pin events it hands the hardware over the
    whole run (the encoder statistics start again at every resync, i.e. at
    every DAC latch: a report summed from them counted only the last window)."""
    sc, hw = short()
    _, rep = run_case_cosim(sc, sc.cases[0], "adaptive", 0.2, hw=hw, seed=1)
    e = rep["engine"]
    assert e["encoder_pin_events"] > 20 * e["encoder_events_since_resync"] > 0
    assert e["encoder_pin_events"] > 1000


def _children(pid: int) -> set[int]:
    """The processes whose parent is ``pid`` (from /proc)."""
    from pathlib import Path
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rpartition(")")[2].split()[1]) == pid:
                out.add(int(d.name))
    return out


def run_with_figure_workers(args):
    """``omnisopc run ARGS`` in a process of its own, once it has forked its
    two figure workers: ``(process, worker pids)``; skips the test where it
    forks none."""
    import subprocess
    import sys
    import time
    p = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", *args],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    end = time.monotonic() + 60
    while len(kids := _children(p.pid)) < 2 and time.monotonic() < end:
        time.sleep(0.02)
    if len(kids) < 2:
        p.kill()
        pytest.skip("the run forked no figure workers here (one CPU, or no fork)")
    return p, kids


@pytest.mark.skipif(not __import__("os").path.isdir("/proc"), reason="needs /proc (Linux)")
def test_a_killed_run_leaves_no_figure_worker_behind(tmp_path):
    # The two figure workers are forked with copies of the parent's ends of
    # their pipes; unless they close them, a parent killed by SIGTERM (make
    # live's trap, a job scheduler) is no EOF to them and they block for ever.
    import os
    import signal
    import time
    p, kids = run_with_figure_workers(["point", "--duration", "15", "--no-ideal",
                                       "--out", str(tmp_path / "run")])
    p.send_signal(signal.SIGTERM)
    p.wait(30)
    end = time.monotonic() + 60
    while (alive := {k for k in kids if os.path.exists(f"/proc/{k}")
                     and "Z" not in open(f"/proc/{k}/stat").read().rpartition(")")[2][:3]}) \
            and time.monotonic() < end:
        time.sleep(0.1)
    for k in alive:
        os.kill(k, signal.SIGKILL)
    assert not alive, f"figure workers {sorted(alive)} still alive 60 s after the run was killed"
