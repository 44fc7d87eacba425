"""HAL register access over a real backend (the SoPC RTL in the Amaranth simulator)."""

import pytest

from cosim.backend import PysimBackend, BackendError, make_backend
from firmware.hal import HAL, BusError, DECODEERROR, SLVERR
from hdl.spec.soc import memory_map
from hdl.sysid import SYSID_MAGIC, SCRATCH_RESET


class BackendBus:
    def __init__(self, backend):
        self.backend = backend

    def read32(self, address):
        r = self.backend.read(address)
        return r.data, r.response

    def write32(self, address, data, byteenable=0xF):
        return self.backend.write(address, data, byteenable).response


@pytest.fixture(scope="module")
def pysim():
    be = PysimBackend()
    yield be
    be.close()


def test_iord_iowr_by_regnum_and_name(pysim):
    mm = memory_map()
    hal = HAL(BackendBus(pysim), mm)
    base = mm["sysid"].base
    assert hal.IORD(base, mm["sysid"]["id"].offset // 4) == SYSID_MAGIC
    assert hal.read("sysid", "clock_hz") == mm.clock_hz
    hal.IOWR(base, mm["sysid"]["scratch"].offset // 4, 0xFFFF_FFFF)
    hal.IOWR_32DIRECT(base, mm["sysid"]["scratch"].offset, 0x0000_00AB, byteenable=0b0001)
    assert hal.read("sysid", "scratch") == 0xFFFF_FFAB
    hal.write("sysid", "scratch", -1)           # negative ints are written two's complement
    assert hal.read("sysid", "scratch") == 0xFFFF_FFFF
    v = hal.read_fields("sysid", "version")
    assert set(v) == {"patch", "minor", "major"}
    assert hal.pack("sysid", "version", major=1, minor=2, patch=3) == 0x0001_0203


def test_bus_errors_name_the_address(pysim):
    mm = memory_map()
    hal = HAL(BackendBus(pysim), mm)
    unmapped = (1 << mm.addr_width) - 4
    with pytest.raises(BusError, match=rf"bus read at {unmapped:#06x} \(unmapped\) answered "
                                       rf"DECODEERROR") as e:
        hal.IORD_32DIRECT(unmapped, 0)
    assert e.value.response == DECODEERROR and e.value.address == unmapped
    holes = [p.base + off for p in mm.peripherals for off in range(0, p.span, 4)
             if all(r.offset != off for r in p.registers)]
    if not holes:
        pytest.skip("no peripheral window has a hole")
    hole = holes[0]
    where = mm.describe_address(hole)
    assert "+" in where                      # inside a window, no register there
    with pytest.raises(BusError, match=rf"bus write at {hole:#06x} \({where.replace('+', '.')}\) "
                                       rf"answered SLVERR") as e:
        hal.IOWR_32DIRECT(hole, 0, 1)
    assert e.value.response == SLVERR


def test_hal_argument_checks(pysim):
    hal = HAL(BackendBus(pysim), memory_map())
    with pytest.raises(ValueError, match=r"address 0x2 is not 32-bit aligned"):
        hal.IORD_32DIRECT(0, 2)
    with pytest.raises(ValueError, match=r"data 4294967296 does not fit in 32 bits"):
        hal.IOWR_32DIRECT(0, 0, 1 << 32)
    with pytest.raises(ValueError, match=r"byteenable 0 must be in 0x1\.\.0xF"):
        hal.IOWR_32DIRECT(0, 0, 0, byteenable=0)
    with pytest.raises(ValueError, match=r"sysid\.version has no field\(s\) \['nope'\]"):
        hal.pack("sysid", "version", nope=1)
    with pytest.raises(ValueError, match=r"sysid\.version\.minor = 256 does not fit in 8 bits"):
        hal.pack("sysid", "version", minor=256)
    with pytest.raises(KeyError, match=r"No peripheral 'nope' in the memory map"):
        hal.read("nope", "x")


def test_bus_transfers_take_bus_cycles(pysim):
    c0 = pysim.cycle
    res = pysim.read(pysim.memory_map.addr("sysid", "id"))
    assert res.cycles == 2 and pysim.cycle == c0 + 2
    r = pysim.advance(100)
    assert (r.cycles, r.reason) == (100, "done") and pysim.cycle == c0 + 102


def test_backend_rejects_bad_pin_events(pysim):
    with pytest.raises(BackendError, match=r"unknown input port 'nope'"):
        pysim.advance(10, [(pysim.cycle, "nope", 1)])
    with pytest.raises(ValueError, match=r"unknown backend 'fpga'; expected one of"):
        make_backend("fpga")


# ------------------------------------------------------ register objects, no hardware
class LogBus:
    """A Bus that answers reads from a dict and logs every transfer."""

    def __init__(self, values=None):
        self.values = dict(values or {})
        self.log = []

    def read32(self, address):
        self.log.append(("read", address))
        return self.values.get(address, 0), 0

    def write32(self, address, data, byteenable=0xF):
        self.log.append(("write", address, data, byteenable))
        return 0


def test_register_objects_carry_the_memory_map():
    mm = memory_map()
    bus = LogBus()
    hal = HAL(bus, mm)
    qep = hal.regs("qep")
    assert hal.regs("qep") is qep                       # built once per HAL
    assert len(qep.ch) == mm["qep"].array("ch").count == 3
    for k, ch in enumerate(qep.ch):
        assert ch.pos is qep[f"ch{k}_pos"] is qep[("ch", k, "pos")]
        assert ch.pos.address == mm.addr("qep", f"ch{k}_pos")
        assert ch.ctrl.path == ("ch", k, "ctrl")
    assert qep.snapshot.address == mm.addr("qep", "snapshot")
    assert sorted(r.name for r in qep) == sorted(r.name for r in mm["qep"].registers)
    dac = hal.regs("dac")
    assert [r.address for r in dac.ch] == [mm.addr("dac", f"ch{k}") for k in range(3)]
    assert len(dac.out) == 3 and dac.out[1].path == ("out", 1)
    # enum names where the field has one, ints elsewhere; unnamed fields take their reset
    ctrl = qep.ch[2].ctrl
    word = ctrl.pack(mode="x1", idx_rst="first", idx_edge="falling", filt=3)
    f = ctrl.unpack(word)
    assert (f["mode"], f["idx_rst"], f["idx_edge"], f["filt"], f["upps"]) == (
        mm["qep"]["ch2_ctrl"]["mode"].enum["x1"], 2, 1, 3, 0)
    ctrl.write_fields(mode="dir")
    assert bus.log[-1] == ("write", ctrl.address, 3, 0xF)
    with pytest.raises(ValueError, match=r"qep\.ch2_ctrl\.mode = 'x8': expected an integer or "
                                         r"one of \['dir', 'x1', 'x2', 'x4'\]"):
        ctrl.pack(mode="x8")
    with pytest.raises(ValueError, match=r"qep\.ch2_ctrl\.filt = 'slow': expected an integer$"):
        ctrl.pack(filt="slow")
    with pytest.raises(ValueError, match=r"write to qep\.ch0_load: data 4294967296 does not "
                                         r"fit in 32 bits"):
        qep.ch[0].load.write(1 << 32)
    qep.ch[0].load.write(-2)                            # two's complement
    assert bus.log[-1][2] == 0xFFFF_FFFE
    bus.values[qep.ch[1].pos.address] = 0xFFFF_FFFF
    assert qep.ch[1].pos.read() == 0xFFFF_FFFF and qep.ch[1].pos.read_fields() == {"value": -1}
    with pytest.raises(KeyError, match=r"Peripheral 'qep' has no register 'ch9_pos'"):
        qep["ch9_pos"]
    with pytest.raises(TypeError, match=r"expected a hdl\.spec\.memmap\.MemoryMap"):
        HAL(bus, {"qep": 0})
    # a map loaded from the JSON export (a board) gives the same register objects
    from hdl.export import to_json
    from hdl.spec.memmap import MemoryMap
    hal2 = HAL(bus, MemoryMap.from_json(to_json(mm)))
    for p in mm.peripherals:
        assert [(r.path, r.address) for r in hal2.regs(p.name)] == \
            [(r.path, r.address) for r in hal.regs(p.name)]


def test_driver_hot_paths_make_the_same_transfers():
    """snapshot, the DAC sequence, the timer ack, the intc read and the watchdog kick
    as the control loop makes them: addresses, data and decoding from the map."""
    from firmware.cost import CostMeter
    from firmware.drivers import DAC, QEP, InterruptController, IntervalTimer, Watchdog
    from firmware.drivers.qep import INDEX_RESET, MODES
    from hdl.spec import qep as qep_spec
    from hdl.spec.watchdog import KICK_KEY
    mm = memory_map()
    bus = LogBus()
    hal = HAL(bus, mm)
    meter = CostMeter()
    q = QEP(hal, meter=meter)
    assert MODES == qep_spec.MODES and set(INDEX_RESET) == {"never", "every", "first"}
    assert q.flag_names == qep_spec.FLAGS
    words = {}
    for k, (pos, delta, cap) in enumerate([(5, -3, 0x0002_0007), (-(1 << 31), 0, 0xFFFF_0000),
                                           ((1 << 31) - 1, 1, 0x0000_FFFF)]):
        words[mm.addr("qep", f"ch{k}_snap_pos")] = pos & 0xFFFF_FFFF
        words[mm.addr("qep", f"ch{k}_snap_delta")] = delta & 0xFFFF_FFFF
        words[mm.addr("qep", f"ch{k}_snap_cap")] = cap
    bus.values.update(words)
    snap = q.snapshot()
    assert snap.pos == (5, -(1 << 31), (1 << 31) - 1) and snap.delta == (-3, 0, 1)
    assert snap.cap_period == (7, 0, 0xFFFF) and snap.cap_timer == (2, 0xFFFF, 0)
    assert bus.log[0] == ("write", mm.addr("qep", "snapshot"), 1, 0xF)
    assert [a for _, a in bus.log[1:]] == [mm.addr("qep", f"ch{k}_{r}") for k in range(3)
                                           for r in ("snap_pos", "snap_delta", "snap_cap")]
    assert meter.take() == 18 + 8 * 3                   # one call + 8 ALU ops per channel
    bus.log.clear()
    dac = DAC(hal, meter=meter)
    dac.set_simultaneous(True)
    meter.take()
    bus.log.clear()
    assert dac.write_volts([1.0, -20.0, 0.0]) == [205, -2048, 0]
    assert bus.log == [("write", mm.addr("dac", "ch0"), 205, 0xF),
                       ("write", mm.addr("dac", "ch1"), 0xF800, 0xF),
                       ("write", mm.addr("dac", "ch2"), 0, 0xF),
                       ("write", mm.addr("dac", "ctrl"), 0b11, 0xF)]
    assert meter.take() == 4 * (18 + 6) + 3 * (4 + 2) + 3 * (2 + 2) + 6 * 1
    with pytest.raises(ValueError, match=r"DAC value 40000, expected an integer in "
                                         r"-32768\.\.32767"):
        dac.write_values([0, 40000, 0])
    with pytest.raises(ValueError, match=r"DAC voltage inf, expected a finite number"):
        dac.write_volts([0.0, float("inf"), 0.0])
    bus.log.clear()
    IntervalTimer(hal).ack()
    InterruptController(hal).pending()
    Watchdog(hal).kick()
    assert bus.log == [("write", mm.addr("timer", "status"), 0, 0xF),
                       ("read", mm.addr("intc", "pending")),
                       ("write", mm.addr("watchdog", "key"), KICK_KEY, 0xF)]
