"""The native models (hdl.model._cores) at their Python boundary: the
descriptions' checks and messages, copies, the window and has_register from
the description, the DAC minimums evaluated as the description does, and
the one board latch model against the DAC model's latch events."""

import copy
import random

import pytest

from hdl.model import _cores
from hdl.model.dac import DACModel, BoardLatches
from hdl.model.intc import InterruptControllerModel
from hdl.model.sysid import SysIDModel
from hdl.model.timer import IntervalTimerModel
from hdl.model.watchdog import WatchdogModel
from hdl.spec import dac, intc, sysid, timer, watchdog

#: (Python class, its parameters, the description)
CORES = [
    (SysIDModel, dict(version=0x010203, clock_hz=50_000_000), sysid.describe),
    (InterruptControllerModel, dict(lines=8), intc.describe),
    (IntervalTimerModel, dict(period=99), timer.describe),
    (WatchdogModel, dict(timeout=300), watchdog.describe),
    (DACModel, dict(channels=2, bipolar=False), dac.describe),
]


@pytest.mark.parametrize("cls, params, describe", CORES, ids=lambda x: getattr(x, "__name__", ""))
def test_window_and_registers_follow_the_description(cls, params, describe):
    m, core = cls(**params), describe(**params)
    n_words = core.span // 4
    offsets = {r.offset for r in core.registers}
    assert [w for w in range(n_words) if m.has_register(w)] == sorted(offsets)
    for w in range(n_words):
        m.read(w)
    for bad in (-1, n_words):
        with pytest.raises(ValueError, match=f"offset {bad} outside the .*'s window of "
                                             f"{n_words} words"):
            m.read(bad)
        with pytest.raises(ValueError, match="outside"):
            m.write(bad, 0)
    with pytest.raises(ValueError, match="tick count must be >= 0, not -1"):
        m.tick(-1)


@pytest.mark.parametrize("native, args, message", [
    (_cores.IntervalTimer, (2**32,), "IntervalTimer period must be an integer in 0..2**32-1, "
                                     "not 4294967296"),
    (_cores.Watchdog, (0,), "Watchdog timeout must be an integer in 1..2**32-1 cycles, not 0"),
    (_cores.InterruptController, (33,), "InterruptController lines must be an integer in "
                                        "1..32, not 33"),
    (_cores.SysID, (-1, 5), "SysID version must be an integer in 0..2**32-1, not -1"),
    (_cores.DAC, (5, True, 50_000_000), "DAC channels must be an integer in 1..4, not 5"),
    (_cores.DAC, (3, True, 0), "clock_hz must be a positive integer, not 0"),
    (_cores.DAC, (3, True, 400_000_000), "DAC clock_hz 400000000 needs settle = 412 cycles, "
                                         "more than the field holds (255)"),
    (_cores.DACBoard, (0, True), "DAC board channels must be an integer in 1..4, not 0"),
])
def test_native_checks_say_what_the_descriptions_say(native, args, message):
    with pytest.raises(ValueError) as e:
        native(*args)
    assert str(e.value) == message


def test_python_classes_check_through_the_description():
    for cls, params in ((IntervalTimerModel, dict(period=1.5)), (WatchdogModel,
                        dict(timeout=True)), (DACModel, dict(bipolar=1))):
        with pytest.raises(ValueError, match="must be"):
            cls(**params)
    with pytest.raises(ValueError) as native:
        _cores.DAC(3, True, 400_000_000)
    with pytest.raises(ValueError) as spec:
        DACModel(clock_hz=400_000_000)
    assert str(native.value) == str(spec.value)


def test_native_minimum_timing_equals_the_description():
    rng = random.Random(3)
    for clock_hz in list(range(1, 3_000_000, 7919)) + [rng.randrange(1, 3 * 10**8)
                                                        for _ in range(3000)]:
        m = dac.min_cycles(clock_hz)
        try:
            dac.describe(clock_hz=clock_hz)
        except ValueError as e:
            with pytest.raises(ValueError) as native:
                _cores.dac_min_cycles(clock_hz)
            assert str(native.value) == str(e)
            continue
        assert _cores.dac_min_cycles(clock_hz) == (m["setup"], m["pulse"], m["hold"],
                                                   m["settle"]), clock_hz


@pytest.mark.parametrize("cls, params, describe", CORES, ids=lambda x: getattr(x, "__name__", ""))
def test_copies_are_independent(cls, params, describe):
    m = cls(**params)
    m.write(1, 0b0111)
    m.tick(3)
    c = copy.deepcopy(m)
    assert type(c) is cls and c.state() == m.state() and copy.copy(m).state() == m.state()
    c.write(0, 0xFFFF)
    c.tick(10**6)
    assert m.state()["cycle"] == 3 and c.state()["cycle"] == 3 + 10**6


def test_wires_and_pins():
    c = InterruptControllerModel(lines=4)
    c.irq_in = 0xFF
    assert c.irq_in == 0xF and c.read(0) == 0xF and not c.irq
    w = WatchdogModel(timeout=5)
    w.write(4, watchdog.UNLOCK_KEY)
    w.tick(2)
    w.write(4, watchdog.KICK_KEY)
    w.tick(1)
    assert w.next_event(10) == 5 and not w.fault
    w.tick(5)
    assert w.fault and w.state()["c_timeout"]
    d = DACModel()
    d.force_safe = 1
    assert d.force_safe is True and d.next_event(10) == 1
    d.tick(100)
    assert d.pins == {"data": 2048, "le": 0, "ldac": 0}


def test_board_latches_on_the_pins_give_the_models_latch_events():
    """BoardLatches fed cycle by cycle from the pins record what DACModel reports."""
    rng = random.Random(7)
    m = DACModel()
    board = BoardLatches(channels=3)
    for _ in range(400):
        if rng.random() < 0.1:
            m.write(rng.choice([0, 1, 2, 4]), rng.randrange(1 << 16))
        m.tick(1)
        board.sample(m.cycle, m.data, m.le, m.ldac)
        if rng.random() < 0.02:
            m.force_safe = not m.force_safe
    assert board.latch_events == m.latch_events and len(board.latch_events) > 10
    assert board.codes == [m.read(8 + c) & 0xFFF for c in range(3)]
    ports = BoardLatches.PORTS
    b = BoardLatches(channels=1, bipolar=False)
    assert b.codes == [0]
    assert not b.on_pin(5, ports["data"], 77) and not b.on_pin(6, ports["le"], 1)
    assert b.staged == [77] and b.on_pin(9, ports["ldac"], 1)
    assert b.latch_events == [(9, 0, 77)] and not b.on_pin(9, 99, 1)
