"""Drivers against the real SoPC RTL in the Amaranth simulator (pysim).

The SoPC is built at a reduced clock (1 MHz) so that timer periods, watchdog
timeouts and DAC sequences are a few hundred cycles; pysim runs only a few
thousand cycles per second with three QEP channels.
"""

import pytest

from cosim.backend import PysimBackend
from firmware.cost import CostMeter
from firmware.drivers import (DAC, QEP, InterruptController, IntervalTimer, SysID,
                              SysIDError, Watchdog, capture_velocity, unit_velocity)
from firmware.drivers.sysid import MAGIC
from firmware.hal import HAL
from firmware.rtos import Kernel
from hdl.sopc import SoPCConfig
from hdl.spec import soc as spec
from hdl.sysid import SYSID_MAGIC

CLOCK = 1_000_000


def make_backend(clock_hz=CLOCK, vcd=None):
    """A pysim backend of the SoPC.

    Works around cosim.backend._ports_of classifying every pin as an output
    (it compares a wiring.Member with Flow.In); a no-op once that is fixed.
    """
    be = PysimBackend(SoPCConfig(clock_hz=clock_hz), vcd=vcd)
    if not be.input_ports:
        from amaranth.lib.wiring import Flow
        ins = {}
        for path, member, value in be._top.signature.flatten(be._top):
            name = "__".join(str(p) for p in path)
            if path[0] != "bus" and name != "irq" and member.flow == Flow.In:
                ins[name] = value
        for name in ins:
            be._out.pop(name, None)
            be._out_w.pop(name, None)
            be._out_val.pop(name, None)
        be._in = ins
        be._in_w = {k: len(v) for k, v in ins.items()}
    return be


def firmware_map(backend):
    """The register description the firmware is built with, for ``backend``'s SoPC."""
    return spec.memory_map(spec.SoPCConfig(clock_hz=backend.clock_hz))


class SimPlatform:
    """RTOS Platform + HAL Bus over a backend, without a plant."""

    #: a transfer is offered the pin events of this many cycles (it applies
    #: those that fall inside it and reports how many)
    MARGIN = 300

    def __init__(self, backend):
        self.backend = backend
        self.clock_hz = backend.clock_hz
        self.pins = []          # pending pin events (cycle, port, value), sorted

    def _take(self, end):
        out = [p for p in self.pins if p[0] < end]
        return out

    def _used(self, n):
        del self.pins[:n]

    def now(self):
        return self.backend.cycle

    def irq(self):
        return self.backend.irq

    def advance(self, n):
        r = self.backend.advance(n, self._take(self.backend.cycle + n), stop_on_irq=True)
        self._used(r.pins_used)
        return r.cycles

    def advance_masked(self, n):
        r = self.backend.advance(n, self._take(self.backend.cycle + n))
        self._used(r.pins_used)
        return r.cycles

    def read32(self, address):
        r = self.backend.read(address, self._take(self.backend.cycle + self.MARGIN))
        self._used(r.pins_used)
        return r.data, r.response

    def write32(self, address, data, byteenable=0xF):
        r = self.backend.write(address, data, byteenable,
                               self._take(self.backend.cycle + self.MARGIN))
        self._used(r.pins_used)
        return r.response


QUAD = ((0, 0), (1, 0), (1, 1), (0, 1))   # (A, B) of quarter state s mod 4


def quad_events(start, steps, *, gap=4, state=(0, 0, 0)):
    """Pin events moving each channel by ``steps[ch]`` quarter states (signed),
    one transition every ``gap`` cycles; returns (events, end cycle, final states)."""
    s = list(state)
    ev = []
    c = start
    todo = list(steps)
    while any(todo):
        for ch in range(len(todo)):
            if todo[ch]:
                d = 1 if todo[ch] > 0 else -1
                s[ch] += d
                todo[ch] -= d
        a = sum(QUAD[v % 4][0] << ch for ch, v in enumerate(s))
        b = sum(QUAD[v % 4][1] << ch for ch, v in enumerate(s))
        ev += [(c, "qep__a", a), (c, "qep__b", b)]
        c += gap
    return ev, c, tuple(s)


@pytest.fixture(scope="module")
def sim():
    be = make_backend()
    p = SimPlatform(be)
    yield p, HAL(p, firmware_map(be))
    be.close()


# ---------------------------------------------------------------- sysid
def test_sysid_check(sim):
    _, hal = sim
    assert MAGIC == SYSID_MAGIC
    sid = SysID(hal)
    info = sid.check()
    assert info.magic == MAGIC and info.clock_hz == CLOCK
    with pytest.raises(SysIDError, match=r"sysid clock_hz 1000000, expected 50000000"):
        sid.check(clock_hz=50_000_000)
    with pytest.raises(SysIDError, match=r"sysid version"):
        sid.check(version=0xFFFFFF)
    assert sid.scratch(0xCAFE) == 0xCAFE
    with pytest.raises(ValueError, match=r"peripheral 'timer' is a 'interval_timer', "
                                         r"expected a 'sysid'"):
        SysID(hal, "timer")


# ---------------------------------------------------------------- timer + intc
def test_timer_irq_after_period(sim):
    p, hal = sim
    be = p.backend
    tmr, intc = IntervalTimer(hal), InterruptController(hal)
    intc.enable("timer")
    tmr.set_period(150)
    assert tmr.period() == 150
    assert not tmr.status().running
    tmr.start(irq=True, continuous=True)
    t0 = be.cycle                       # the START write ended here
    waited = p.advance(400)
    assert be.irq and waited < 400
    first = be.cycle
    assert intc.pending() == 1 << tmr.irq
    assert intc.active() == tmr.irq
    assert tmr.status() == (True, True)
    tmr.ack()
    assert not be.irq and intc.pending() == 0
    p.advance(400)
    second = be.cycle
    assert second - first == 150                 # one period between timeouts
    assert 0 < first - t0 <= 150
    tmr.ack()
    c1 = tmr.snapshot()
    p.advance_masked(10)
    c2 = tmr.snapshot()
    assert 0 <= c2 < c1 < 150
    tmr.stop()
    assert tmr.status().running is False
    tmr.ack()
    with pytest.raises(ValueError, match=r"timer frequency 3000 Hz, expected a divisor of "
                                         r"the 1000000 Hz clock"):
        tmr.set_frequency(3000)
    with pytest.raises(ValueError, match=r"timer period 1, expected an integer in 2\.\."):
        tmr.set_period(1)
    assert tmr.set_frequency(5000) == 200 and tmr.period() == 200
    intc.disable("timer")
    assert intc.enabled() == 0


def test_intc_software_irq(sim):
    p, hal = sim
    intc = InterruptController(hal)
    intc.enable(5)
    intc.force(5)
    assert p.irq() and intc.pending() == 1 << 5 and intc.active() == 5
    intc.ack(5)
    assert not p.irq() and intc.active() is None
    intc.disable(5)
    with pytest.raises(ValueError, match=r"IRQ line 32, expected an integer in 0\.\.31"):
        intc.enable(32)
    with pytest.raises(ValueError, match=r"peripheral 'dac' has no IRQ line"):
        intc.enable("dac")


# ---------------------------------------------------------------- watchdog + DAC
def test_dac_codes_volts_and_simultaneous_update(sim):
    p, hal = sim
    be = p.backend
    meter = CostMeter()
    dac = DAC(hal, vref=10.0, meter=meter)
    assert dac.channels == 3 and dac.lsb == 10.0 / 2048
    assert dac.volts_to_value(1.0) == 205 and dac.volts_to_value(-20.0) == -2048
    assert dac.volts_to_value(9.999) == 2047
    assert dac.code_to_volts(2048 + 205) == pytest.approx(205 * 10 / 2048)
    dac.set_simultaneous(True)
    be.take_output_events()
    dac.write_values([100, -300, 0])
    # staged + one common LDAC
    p.advance_masked(40)
    assert dac.codes() == [2148, 1748, 2048]
    ev = be.take_output_events()
    ldac = [e for e in ev if e[1] == "dac__ldac" and e[2] == 1]
    assert len(ldac) == 1
    data = {e[2] for e in ev if e[1] == "dac__data"}
    assert {2148, 1748} <= data
    vals = dac.write_volts([2.5, -2.5, 12.0])
    assert vals == [512, -512, 2047]
    p.advance_masked(40)
    assert dac.codes() == [2560, 1536, 4095]
    assert be.outputs["dac__data"] in (2560, 1536, 4095)
    # the hardware saturates a raw request beyond the range
    dac.write_values([5000, 0, 0])
    p.advance_masked(40)
    st = dac.status()
    assert st.saturated & 1 and not st.busy and st.pending == 0
    assert dac.code(0) == 4095
    assert meter.total > 0
    with pytest.raises(ValueError, match=r"DAC voltages \[1\.0\], expected 3 values"):
        dac.write_volts([1.0])
    with pytest.raises(ValueError, match=r"DAC voltage nan, expected a finite number"):
        dac.volts_to_value(float("nan"))
    with pytest.raises(ValueError, match=r"DAC bits 10, expected 12"):
        DAC(hal, bits=10)
    t = dac.set_timing(settle=3)
    assert dac.timing()["settle"] == 3 and t["settle"] == 3


def test_watchdog_trip_forces_dac_and_rearm(sim):
    p, hal = sim
    wd, dac = Watchdog(hal), DAC(hal)
    dac.set_simultaneous(False)
    wd.arm(120, irq=False)
    st = wd.status()
    assert st.armed and not st.fault
    p.advance_masked(80)
    wd.kick()
    assert wd.remaining() > 100
    dac.write_values([700, 700, 700])
    p.advance_masked(130)
    st = wd.status()
    assert st.fault and st.timeout and not st.armed
    p.advance_masked(20)
    assert dac.status().forced and dac.codes() == [2048, 2048, 2048]
    wd.arm(5000)
    assert wd.status() == (True, False, False, False, False)
    assert not dac.status().forced
    dac.write_values([10, 10, 10])
    p.advance_masked(20)
    assert dac.codes() == [2058] * 3


# ---------------------------------------------------------------- QEP
def test_qep_counts_snapshot_and_errors(sim):
    p, hal = sim
    be = p.backend
    qep = QEP(hal)
    assert qep.channels == 3 and qep.info()["channels"] == 3
    qep.configure_all(mode="x4", unit_period=200, irq=("perr",))
    for ch in range(3):
        qep.set_position(ch, 0)
        qep.clear_flags(ch)
        qep.clear_phase_errors(ch)
    start = be.cycle + 2
    ev, end, state = quad_events(start, (12, -8, 3))
    p.pins += ev
    p.advance_masked(end - be.cycle + 6)
    snap = qep.snapshot()
    assert snap.pos == (12, -8, 3)
    assert [qep.position(ch) for ch in range(3)] == [12, -8, 3]
    assert qep.status(0).dir_up and not qep.status(1).dir_up
    # unit timer: deltas of the last complete 200-cycle period sum to the motion
    p.advance_masked(420)
    assert [qep.unit_delta(ch) for ch in range(3)] == [0, 0, 0]
    assert unit_velocity(50, 200, CLOCK) == 250_000.0
    assert capture_velocity(100, upps=2, ccps=1, clock_hz=CLOCK, up=False) == -20_000.0
    assert capture_velocity(100, upps=2, ccps=1, clock_hz=CLOCK, step=4) == 5_000.0
    assert qep.step_clocks == 1
    # phase error: A and B of channel 2 change in the same cycle
    s = state[2] % 4
    a2, b2 = QUAD[(s + 2) % 4]
    c = be.cycle + 2
    a = sum(QUAD[v % 4][0] << ch for ch, v in enumerate(state[:2])) | a2 << 2
    b = sum(QUAD[v % 4][1] << ch for ch, v in enumerate(state[:2])) | b2 << 2
    p.pins += [(c, "qep__a", a), (c, "qep__b", b)]
    p.advance_masked(10)
    assert qep.phase_errors(2) == 1
    assert "perr" in qep.flag_set(qep.flags(2))
    assert qep.irq_pending() == 1 << 2 and be.irq is False      # intc line not enabled
    qep.clear_flags(2, "perr")
    assert qep.irq_pending() == 0
    qep.clear_phase_errors(2)
    assert qep.phase_errors(2) == 0
    assert qep.snapshot().pos == (12, -8, 3)                     # unchanged by the error
    with pytest.raises(ValueError, match=r"QEP mode 'x8', expected one of"):
        qep.configure(0, mode="x8")
    with pytest.raises(ValueError, match=r"QEP channel 3, expected an integer in 0\.\.2"):
        qep.position(3)
    with pytest.raises(ValueError, match=r"QEP flag 'nope', expected one of"):
        qep.clear_flags(0, "nope")


# ---------------------------------------------------------------- RTOS tick from the timer
def test_rtos_ticks_follow_the_hardware_timer():
    be = make_backend()
    try:
        p = SimPlatform(be)
        hal = HAL(p, firmware_map(be))
        tmr, intc = IntervalTimer(hal), InterruptController(hal)
        period = 1000       # > the ISR path (~450 cycles of entry, tick, exit)
        tick_cycles = []

        def isr(os):
            if intc.pending() & (1 << tmr.irq):
                tmr.ack()
                tick_cycles.append(p.now())
                os.OSTimeTick()

        os = Kernel(p, isr=isr, ticks_per_sec=CLOCK // period)
        intc.enable("timer")
        tmr.set_period(period)
        tmr.start()
        t0 = p.now()
        os.OSStart()
        os.run_until(t0 + 10 * period + 50)
        assert os.OSTime == 10
        gaps = {b - a for a, b in zip(tick_cycles, tick_cycles[1:])}
        assert gaps == {period}
    finally:
        be.close()
