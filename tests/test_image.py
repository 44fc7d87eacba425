"""The compiled firmware image (firmware/c/image.c) against its golden model,
the Python App on the Python Kernel: the same bus transfers, SoPC outputs,
DAC latches and telemetry, and the same App and Kernel state after it
(report, task switch trace, logs), on the shipped scenarios and on runs that
take its rare paths (QEP interrupts, overruns, the safety watchdog).

The stored reference runs (tests/test_reference.py) hold both as well.
"""

import numpy as np
import pytest

from cosim.cli import UserError
from cosim.run import run_case_cosim
from cosim.scenario import load_scenario, with_rates
from firmware.c import image as fimage
from firmware.hal import BusError
from firmware.rtos import OSUsageError


def _run(name, law, seconds, image, **kw):
    sc = kw.pop("sc", None) or load_scenario(name)
    sink = []
    tel, rep = run_case_cosim(sc, sc.cases[0], law, seconds, backend="model", trace=True,
                              image=image, sink=sink, **kw)
    return tel, rep, sink[1]


def _same(a, b):
    """Both runs, every log and state compared; returns the image's report."""
    (ta, ra, app_a), (tb, rb, app_b) = a, b
    assert ra["engine"].pop("firmware_image")["used"] is False
    assert rb["engine"].pop("firmware_image")["used"] is True
    for k in ("transfers", "outputs", "latches"):
        assert ra["trace"][k] == rb["trace"][k], k
    assert ta.keys() == tb.keys()
    for k in ta:
        assert np.array_equal(np.asarray(ta[k]), np.asarray(tb[k]), equal_nan=True), k
    for r in (ra, rb):
        for k in ("wall_s", "cycles_per_s", "real_time_factor"):
            r["engine"].pop(k)
    assert ra == rb
    assert list(app_a.os.trace) == list(app_b.os.trace)
    for attr in ("overrun_log", "qep_events", "perr_log", "control_cycles", "ring",
                 "last_record"):      # (repr: a law without estimates records NaN)
        assert repr(list(getattr(app_a, attr))) == repr(list(getattr(app_b, attr))), attr
    for attr in ("qep_flag_counts", "phase_errors", "watchdog_irq",
                 "watchdog_fault", "qep_watchdog", "busy", "release_cycle", "_kicked_at_job"):
        assert getattr(app_a, attr) == getattr(app_b, attr), attr
    for attr in ("x", "y", "theta", "counts", "last_delta", "updates"):
        assert getattr(app_a.odo, attr) == getattr(app_b.odo, attr), attr
    assert list(app_a.vel.V) == list(app_b.vel.V)
    assert (app_a.hal.reads, app_a.hal.writes) == (app_b.hal.reads, app_b.hal.writes)
    assert [(t.name, t.state, t.runs, t.cycles, t.dly) for t in app_a.os._tcbs] == \
        [(t.name, t.state, t.runs, t.cycles, t.dly) for t in app_b.os._tcbs]
    return rb


@pytest.mark.parametrize("name,law", [("limacon", "adaptive"), ("rose", "improved"),
                                      ("point", "polar"), ("archimedes", "cartesian"),
                                      ("rose4", "improved")])
def test_the_image_is_the_python_firmware(name, law):
    _same(_run(name, law, 0.6, False), _run(name, law, 0.6, None))


def test_qep_interrupts_and_their_supervision():
    # a QEP watchdog of one period: the wheels of the point scenario stand
    # still at its start, so the ISR's QEP path and the supervisor's count run
    kw = dict(app_config={"qep_watchdog_periods": 1})
    rep = _same(_run("point", "improved", 0.3, False, **kw),
                _run("point", "improved", 0.3, None, **kw))
    assert sum(sum(v) for v in rep["qep_flag_counts"].values()) > 0


def test_overruns():
    # 20 kHz: the job no longer fits in a period, releases are skipped
    hw = with_rates(load_scenario("limacon"), control_hz=20000)
    rep = _same(_run("limacon", "adaptive", 0.02, False, hw=hw),
                _run("limacon", "adaptive", 0.02, None, hw=hw))
    assert rep["overruns"] > 0


def test_a_tripped_safety_watchdog():
    # a kick every 1 of 2 periods' timeout with overruns: the watchdog trips
    # when the supervisor has no new job to kick for
    hw = with_rates(load_scenario("limacon"), control_hz=20000)
    kw = dict(hw=hw, app_config={"watchdog_periods": 2, "kick_ticks": 1})
    rep = _same(_run("limacon", "adaptive", 0.02, False, **kw),
                _run("limacon", "adaptive", 0.02, None, **kw))
    assert rep["watchdog_fault"] is not None


def test_where_the_image_cannot_run():
    sc = load_scenario("limacon")
    _tel, rep = run_case_cosim(sc, sc.cases[0], "adaptive", 0.01,
                               app_config={"supervise": True})
    assert rep["engine"]["firmware_image"] == {
        "used": False, "why_not": "supervise is on (the fault reactions run in Python)"}
    with pytest.raises(UserError, match="firmware image cannot run this case: supervise"):
        run_case_cosim(sc, sc.cases[0], "adaptive", 0.01, app_config={"supervise": True},
                       image=True)
    _tel, rep = run_case_cosim(sc, sc.cases[0], "adaptive", 0.01, firmware="python")
    assert rep["engine"]["firmware_image"]["why_not"] == "the Python firmware was asked"


def test_the_kernel_is_not_run_twice():
    tel, rep, app = _run("limacon", "adaptive", 0.01, True)
    with pytest.raises(OSUsageError, match="run by the C firmware image"):
        app.os.run_until(app.os.platform.now() + 10)


def test_a_bus_error_in_the_image_is_the_hals(monkeypatch):
    # the snapshot's first read moved to an unmapped address: the image's
    # transfer answers DECODEERROR and the run raises the HAL's BusError
    real = fimage.FirmwareImage.__init__

    def moved(self, app, side):
        app.qep._snap_addrs = (0xFFF0,) + app.qep._snap_addrs[1:]
        real(self, app, side)

    monkeypatch.setattr(fimage.FirmwareImage, "__init__", moved)
    with pytest.raises(BusError, match=r"bus read at 0xfff0 \(.*\) answered DECODEERROR"):
        _run("limacon", "adaptive", 0.01, True)


@pytest.mark.parametrize("seed", range(24))
def test_random_configurations(seed):
    # the image against the Python firmware on random settings the image takes:
    # a scenario and a law, the control rate, a short telemetry ring (its
    # wrap), the watchdog's timeout and kick, the QEP's watchdog and filter,
    # the velocity filter, the time origin, the encoder phases
    import random
    rng = random.Random(seed)
    name = rng.choice(["limacon", "rose", "point", "archimedes", "rose4"])
    law = rng.choice(["adaptive", "improved", "polar", "cartesian"])
    sc = load_scenario(name)
    hw = with_rates(sc, control_hz=rng.choice([500, 1000, 2000, 5000, 20000]))
    wp = rng.randint(2, 12)
    cfg = {"telemetry_len": rng.choice([1, 7, 200_000]), "watchdog_periods": wp,
           "kick_ticks": rng.choice([None, rng.randint(1, wp - 1)]),
           "qep_watchdog_periods": rng.choice([0, 1, 3]), "qep_filter": rng.randint(0, 7),
           "velocity_tau": rng.choice([0.0, 0.005]), "time_origin": rng.randint(0, 10 ** 6)}
    kw = dict(hw=hw, app_config=cfg, seed=rng.randint(0, 99))
    seconds = rng.uniform(0.03, 0.4)
    _same(_run(name, law, seconds, False, **kw), _run(name, law, seconds, None, **kw))


def test_the_c_firmware_compiles_without_a_warning(tmp_path):
    # the library's sources with the build's own flags (-Wall -Wextra), warnings
    # as errors (a warning once hid an snprintf of a buffer into itself)
    import subprocess
    from firmware.c import build as cbuild
    srcs = [str(cbuild.HERE / s) for s in cbuild.SOURCES + cbuild.IMAGE_SOURCES]
    proc = subprocess.run([cbuild.compiler(), *cbuild.CFLAGS, "-Werror", "-o",
                           str(tmp_path / "lib.so"), *srcs, "-lm"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_a_simulator_error_in_the_image_is_raised_as_itself(monkeypatch):
    # a Python backend (pysim) that fails once the image runs: the engine keeps
    # the exception, the image returns, and the run raises it with its type
    import cosim.run as crun
    made = []
    real_make = crun.make_backend

    def make(*a, **kw):
        be = real_make(*a, **kw)
        made.append(be)
        return be

    real_init = fimage.FirmwareImage.__init__

    def armed(self, app, side):
        real_init(self, app, side)

        def advance(*a, **kw):
            raise ArithmeticError("the simulator broke")

        made[0].advance = advance

    monkeypatch.setattr(crun, "make_backend", make)
    monkeypatch.setattr(fimage.FirmwareImage, "__init__", armed)
    sc = load_scenario("limacon")
    with pytest.raises(ArithmeticError, match="the simulator broke"):
        run_case_cosim(sc, sc.cases[0], "adaptive", 0.002, backend="pysim", image=True)
