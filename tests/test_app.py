"""The application firmware on the SoPC without a plant: start-up, task timing,
CPU load, overrun detection, watchdog chain, telemetry."""

import pytest

from firmware.app import AppConfig, build_app, CONTROLLER_OPS, EV_WATCHDOG, TELEMETRY_FIELDS
from firmware.control import make_controller
from firmware.control import REGISTRY
from firmware.cost import CostMeter, NIOS2F_FPH2_50MHZ, measured_job_cycles
from firmware.hal import HAL
from firmware.rtos import Kernel
from firmware.trajectory import rose
from hdl.spec.soc import SoPCConfig, memory_map

from test_drivers import SimPlatform, firmware_map, make_backend, quad_events


def make_app(backend, *, control_hz, controller="adaptive", **kw):
    p = SimPlatform(backend)
    hal = HAL(p, firmware_map(backend))
    extra = {k: kw.pop(k) for k in ("extra_cycles", "controller_ops") if k in kw}
    cfg = AppConfig(clock_hz=backend.clock_hz, control_hz=control_hz, u_max=120.0,
                    pose0=(11.0, 0.0, 0.0), **kw)
    ctrl = make_controller(controller, rose(6.0, 5.0, 1 / 3), 1.0 / control_hz, 120.0)
    os = Kernel(p, cost=NIOS2F_FPH2_50MHZ, ticks_per_sec=control_hz)
    app = build_app(os, hal, controller=ctrl, config=cfg, **extra)
    return p, os, app


def test_app_on_pysim_runs_the_control_loop():
    be = make_backend(1_000_000)
    try:
        # a cheap stand-in for the law keeps the pysim run short (the budget of
        # the real op counts is checked below)
        p, os, app = make_app(be, control_hz=250, controller_ops={"calls": 1})
        period = app.cfg.period_cycles                  # 4000 cycles
        app.main()
        t0 = p.now()
        # wheel 0 turns 40 counts forward during the first two periods
        ev, _, _ = quad_events(t0 + 300, (40, 0, 0), gap=60)
        p.pins += ev
        os.run_until(t0 + 2 * period + 2500)
        tel = app.telemetry()
        assert app.jobs == 2 and os.OSTime == 2 and app.overruns == 0
        assert set(tel) == {n for n, _ in TELEMETRY_FIELDS}
        # the newest record may still be on its way to the telemetry task
        assert len(tel["job"]) in (1, 2) and app.telemetry_dropped == 0
        assert list(tel["job"]) == list(range(1, len(tel["job"]) + 1))
        # the DAC write lands after the modelled computation
        lat = tel["dac_cycle"] - tel["release_cycle"]
        assert (lat > 1000).all() and (lat < period).all()
        last = app.last_record
        assert last[0] == 2 and last[1] - tel["release_cycle"][0] == period
        assert list(last[5]) == [40, 0, 0]                # counts of the last job
        assert last[6][2] > 0                             # wheel 0 forward turns the robot
        # the DAC holds the codes of the last job
        assert app.dac.codes() == [v + 2048 for v in last[13]]
        assert app.wd.status().armed
        r = app.report()
        assert r["jobs"] == 2 and r["overruns"] == 0 and r["watchdog_fault"] is None
    finally:
        be.close()


def test_cycle_budget_of_the_adaptive_law():
    """Firmware cycles do not depend on the clock frequency (the bus takes the
    same cycles), so a 1 MHz run gives the budget of a 50 MHz, 1 kHz one."""
    be = make_backend(1_000_000)
    try:
        p, os, app = make_app(be, control_hz=125)       # 8 000-cycle period
        period = app.cfg.period_cycles
        app.main()
        t0 = p.now()
        os.run_until(t0 + period + 7000)
        r = app.report()
        assert app.jobs == 1 and app.overruns == 0
        lat = r["latency_cycles_max"]                    # release -> DAC write
        assert lat == REGISTRY["adaptive"].latency_cycles     # the calibrated job
        busy = r["rtos"]["cycles"] - [t for t in r["rtos"]["tasks"]
                                      if t["name"] == "uC/OS-II Idle"][0]["cycles"]
        # one period's work (start-up of the tasks included) over a 1 kHz period
        load_1khz = 100.0 * busy / 50_000
        assert 8.0 < load_1khz < 14.0
    finally:
        be.close()


@pytest.mark.parametrize("firmware", ["c", "python"])
@pytest.mark.parametrize("law", sorted(REGISTRY))
def test_the_registry_latency_is_the_cosimulated_one(law, firmware):
    """Each law's ``latency_cycles`` (the sampled mode's output delay, the
    improved law's ``bound_latency``) is what the co-simulation measures, to
    the cycle, on every job, with the calibrated cost charged either way."""
    from cosim.run import run_case_cosim
    from cosim.scenario import load_scenario
    sc = load_scenario("limacon")
    tel, rep = run_case_cosim(sc, sc.cases[0], law, 0.05, firmware=firmware)
    lat = tel["dac_cycle"] - tel["release_cycle"]
    assert rep["job_cost"] == {"source": "calibrated", "cycles": measured_job_cycles(law)}
    assert set(lat.tolist()) == {REGISTRY[law].latency_cycles} and len(lat) == 49
    if law == "improved":
        from firmware.control.improved import ImprovedGains
        assert ImprovedGains().bound_latency * sc.hardware.clock_hz == pytest.approx(
            REGISTRY[law].latency_cycles, abs=1e-6)


def test_overrun_is_detected_and_reported():
    be = make_backend(1_000_000)
    try:
        # the real adaptive law (~6 000 cycles with the ISR) in a 4 000-cycle period
        p, os, app = make_app(be, control_hz=250)
        period = app.cfg.period_cycles
        app.main()
        t0 = p.now()
        os.run_until(t0 + 2 * period + 100)
        r = app.report()
        assert r["overruns"] == 1 and r["jobs"] == 0 and app.busy   # tick 2 found job 1 running
        assert r["overrun_log"][0][1] == 0
        assert len(r["overrun_log"]) == r["overruns"]
        assert r["watchdog_fault"] is None
    finally:
        be.close()


def test_stalled_control_trips_the_watchdog():
    be = make_backend(1_000_000)
    try:
        # one job longer than the watchdog timeout (2 periods): no progress, no kick;
        # the hardware forces the motors to 0 V although the CPU is busy
        p, os, app = make_app(be, control_hz=250, controller_ops={"calls": 1},
                              extra_cycles=12_000, watchdog_periods=2, kick_ticks=1)
        period = app.cfg.period_cycles
        app.main()
        t0 = p.now()
        os.run_until(t0 + 2 * period + 1000)
        assert app.jobs == 0
        st = app.wd.status()
        assert st.fault and st.timeout
        assert app.dac.status().forced and app.dac.codes() == [2048] * 3
        # the ISR saw the watchdog IRQ and masked its line; the supervisor records the
        # fault once the control task lets it run
        assert app.events.query() & EV_WATCHDOG
        assert not app.intc.enabled() >> app.wd.irq & 1
    finally:
        be.close()


def test_configuration_errors():
    mm = memory_map(SoPCConfig())

    class NoBus:
        clock_hz = 50_000_000

        def now(self): return 0
        def advance(self, n): return n
        def irq(self): return False

    p = NoBus()
    hal = HAL(p, mm)
    ctrl = make_controller("adaptive", rose(), 1e-3, 48.0)
    with pytest.raises(ValueError, match=r"kernel ticks_per_sec 500, expected control_hz 1000"):
        build_app(Kernel(p, ticks_per_sec=500), hal, controller=ctrl, config=AppConfig())
    with pytest.raises(ValueError, match=r"controller dt 0.001, expected 1/control_hz"):
        build_app(Kernel(p, ticks_per_sec=500), hal, controller=ctrl,
                  config=AppConfig(control_hz=500))
    with pytest.raises(ValueError, match=r"AppConfig.control_hz 7, expected a divisor"):
        AppConfig(control_hz=7)
    assert {"adaptive", "polar", "cartesian", "improved"} <= set(CONTROLLER_OPS)   # + any registered
    for ops in CONTROLLER_OPS.values():
        m = CostMeter()
        m.fops(add=ops["add"], mul=ops["mul"]).trig(sin=ops["sin"], cos=ops["cos"])
        assert 1_000 < m.take() < 10_000


def test_app_on_a_sopc_with_a_fourth_encoder_channel():
    """The wheels are channels 0..2; a fourth channel (a measuring wheel) is
    read with them, its flags cleared and its phase errors reported (the app
    cleared and used only three channels and broke on a 4-channel SoPC)."""
    from cosim.model_backend import ModelBackend
    cfg = SoPCConfig(clock_hz=1_000_000, qep_channels=4)
    be = ModelBackend(cfg)
    p = SimPlatform(be)
    hal = HAL(p, memory_map(cfg))
    ctrl = make_controller("adaptive", rose(6.0, 5.0, 1 / 3), 1 / 250, 120.0)
    os = Kernel(p, cost=NIOS2F_FPH2_50MHZ, ticks_per_sec=250)
    app = build_app(os, hal, controller=ctrl, controller_ops={"calls": 1},
                    config=AppConfig(clock_hz=1_000_000, control_hz=250, u_max=120.0,
                                     pose0=(11.0, 0.0, 0.0)))
    assert app.qep.channels == 4
    app.main()
    t0 = p.now()
    ev, _, _ = quad_events(t0 + 300, (40, 0, 0, 12), gap=60, state=(0, 0, 0, 0))
    p.pins += ev
    os.run_until(t0 + 2 * app.cfg.period_cycles + 2500)
    assert app.jobs == 2 and app.overruns == 0
    assert list(app.last_record[5]) == [40, 0, 0]         # the wheels' counts
    assert app.qep.snapshot().pos[3] == 12                # the fourth channel counted
    r = app.report()
    assert r["phase_errors"] == [0, 0, 0, 0]


def test_app_on_the_time_multiplexed_qep():
    """The app on the SoPC with hdl.qep_tdm's block: its configuration must say
    so (``qep_step``, the capture prescaler's clock: a step is 3 clocks), the
    reads wait for their channel, and the counts arrive."""
    from cosim.model_backend import ModelBackend
    cfg = SoPCConfig(clock_hz=1_000_000, qep_tdm=True)
    be = ModelBackend(cfg)
    p = SimPlatform(be)
    hal = HAL(p, memory_map(cfg))
    ctrl = make_controller("adaptive", rose(6.0, 5.0, 1 / 3), 1 / 250, 120.0)
    os = Kernel(p, cost=NIOS2F_FPH2_50MHZ, ticks_per_sec=250)
    config = dict(clock_hz=1_000_000, control_hz=250, u_max=120.0, pose0=(11.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"steps a channel every 3 clock\(s\) .* expected "
                                         r"config.qep_step 1"):
        build_app(os, hal, controller=ctrl, controller_ops={"calls": 1},
                  config=AppConfig(**config))
    app = build_app(os, hal, controller=ctrl, controller_ops={"calls": 1},
                    config=AppConfig(**config, qep_step=3))
    assert app.qep.step_clocks == 3
    app.main()
    t0 = p.now()
    ev, _, _ = quad_events(t0 + 300, (40, -7, 0), gap=60, state=(0, 0, 0))
    p.pins += ev
    os.run_until(t0 + 2 * app.cfg.period_cycles + 2500)
    assert app.jobs == 2 and app.overruns == 0
    assert list(app.last_record[5]) == [40, -7, 0]
