"""firmware.serial_bus against the UART bridge + SoPC in the Amaranth simulator.

The port is ``hdl.uart_bridge.SimSerial``: pyserial's read/write interface,
with the simulated line as its far end and timeouts in simulated seconds.
Faults are injected by wrapping it.
"""

import pytest

from firmware.hal import HAL, BusError, DECODEERROR, OKAY
from firmware.serial_bus import (BridgeError, ReplyCRCError, ReplyError, SerialBus,
                                 SerialBusError, SerialTimeout)
from hdl.spec.soc import memory_map
from hdl.uart_bridge import SimSerial, Status

MM = memory_map()
SYSID_REG = MM["sysid"].registers[0].name
PERIODL = MM.addr("timer", "periodl")
UNMAPPED = 0x8000
DIV = 4
TIMEOUT = 32 * DIV
#: reply wait in simulated seconds: longer than frame timeout + an error reply
WAIT = (TIMEOUT + 20 * 10 * DIV) / 50e6


def unmapped(address):
    return MM.describe_address(address) == "unmapped"


@pytest.fixture(scope="module")
def sim():
    s = SimSerial(divider=DIV, frame_timeout=TIMEOUT, timeout=WAIT, expect_errors=unmapped)
    yield s
    s.close()


@pytest.fixture
def port(sim):
    first = len(sim.checker.transfers)
    sim.first = first
    yield sim
    sim.run(TIMEOUT + 12 * 10 * DIV)
    sim.reset_input_buffer()


def transfers(port):
    return port.checker.transfers[port.first:]


class Faulty:
    """Wraps a port; corrupts or drops chosen writes and reads (counted from 0)."""

    def __init__(self, port, *, flip_write=(), drop_write=(), flip_read=()):
        self.port = port
        self.flip_write, self.drop_write, self.flip_read = (set(flip_write), set(drop_write),
                                                            set(flip_read))
        self.nw = self.nr = 0

    def write(self, data):
        n, self.nw = self.nw, self.nw + 1
        data = bytearray(data)
        if n in self.drop_write:
            return len(data)
        if n in self.flip_write:
            data[3] ^= 0x10                  # an address bit
        return self.port.write(data)

    def read(self, size=1):
        # A reply is read in three calls: sync byte, status + tag, the rest (CRC last).
        data = bytearray(self.port.read(size))
        n, self.nr = self.nr, self.nr + 1
        if n in self.flip_read and data:
            data[-1] ^= 0x01
        return bytes(data)

    def __getattr__(self, name):
        return getattr(self.port, name)

    def __setattr__(self, name, value):
        if name == "timeout":
            self.port.timeout = value
        else:
            super().__setattr__(name, value)


def test_firmware_hal_runs_over_the_serial_bus(port):
    bus = SerialBus(port, timeout=WAIT)
    hal = HAL(bus, MM)
    assert hal.read("sysid", SYSID_REG) == bus.read32(MM.addr("sysid", SYSID_REG))[0] != 0
    hal.write("timer", "periodl", 0x2345)
    assert hal.read("timer", "periodl") == 0x2345
    with pytest.raises(BusError, match=r"bus read at 0x8000 \(unmapped\) answered DECODEERROR"):
        hal.IORD_32DIRECT(UNMAPPED, 0)
    assert bus.write32(UNMAPPED, 1) == DECODEERROR
    assert [t[1:3] for t in transfers(port)] == [("read", MM.addr("sysid", SYSID_REG))] * 2 + [
                                                 ("write", PERIODL), ("read", PERIODL),
                                                 ("read", UNMAPPED), ("write", UNMAPPED)]
    assert bus.stats["retries"] == 0


def test_request_crc_error_is_retried(port):
    bus = SerialBus(Faulty(port, flip_write={0}), timeout=WAIT, retries=1)
    assert bus.write32(PERIODL, 0x77) == OKAY
    assert bus.stats["retries"] == 1 and bus.stats["bridge_errors"] == 1
    assert [t[1:4] for t in transfers(port)] == [("write", PERIODL, 0x77)]


def test_retries_exhausted_raise_bridge_error(port):
    bus = SerialBus(Faulty(port, flip_write={0, 1}), timeout=WAIT, retries=1)
    with pytest.raises(BridgeError, match=r"bridge rejected write at 0x0208: CRC") as e:
        bus.write32(PERIODL, 0x99)
    assert e.value.code is Status.CRC and isinstance(e.value, SerialBusError)
    assert transfers(port) == []


def test_lost_request_times_out(port):
    bus = SerialBus(Faulty(port, drop_write={0, 1}), timeout=WAIT, retries=1)
    with pytest.raises(SerialTimeout, match=r"read at 0x0208: no reply within"):
        bus.read32(PERIODL)
    assert bus.stats["timeouts"] == 2 and isinstance(SerialTimeout("x"), TimeoutError)


def test_corrupted_reply_of_a_write_is_not_retried(port):
    # The write ran; only its reply was damaged: retrying could apply it twice.
    bus = SerialBus(Faulty(port, flip_read={2}), timeout=WAIT, retries=3)
    with pytest.raises(ReplyCRCError, match=r"write at 0x0208: reply CRC"):
        bus.write32(PERIODL, 0x55)
    assert [t[1:4] for t in transfers(port)] == [("write", PERIODL, 0x55)]
    assert bus.stats["retries"] == 0


def test_corrupted_reply_of_a_read_is_retried(port):
    bus = SerialBus(Faulty(port, flip_read={2}), timeout=WAIT, retries=1)
    data, resp = bus.read32(MM.addr("sysid", SYSID_REG))
    assert resp == OKAY and bus.stats["crc_errors"] == 1 and bus.stats["retries"] == 1
    assert len(transfers(port)) == 2


def test_pipeline(port):
    bus = SerialBus(port, timeout=WAIT)
    sysid = MM.addr("sysid", SYSID_REG)
    out = bus.pipeline([("write", PERIODL, 0x31), ("read", PERIODL), ("read", UNMAPPED),
                        ("read", sysid)])
    assert out[:3] == [(0, OKAY), (0x31, OKAY), (0, DECODEERROR)]
    assert out[3] == bus.read32(sysid)
    with pytest.raises(ValueError, match=r"window must be in 1..2, not 3"):
        bus.pipeline([], window=3)


def test_argument_checks(port):
    bus = SerialBus(port, timeout=WAIT)
    with pytest.raises(ValueError, match=r"address 0x206 is not 32-bit aligned"):
        bus.read32(0x206)
    with pytest.raises(ValueError, match=r"address 65536 is outside the 16-bit bus"):
        bus.read32(0x1_0000)
    with pytest.raises(ValueError, match=r"byteenable 0 must be in 0x1..0xF"):
        bus.write32(0x200, 0, 0)
    with pytest.raises(ValueError, match=r"data -1 does not fit in 32 bits"):
        bus.write32(0x200, -1)
    with pytest.raises(ValueError, match=r"retries must be a non-negative integer, not -1"):
        SerialBus(port, retries=-1)


def test_pyserial_loopback_url_is_no_bridge():
    """Through real pyserial (``loop://`` echoes requests back): no reply sync byte
    ever comes, so the bus times out instead of misreading its own request."""
    bus = SerialBus.open("loop://", baudrate=1_000_000, timeout=0.01, retries=0)
    try:
        with pytest.raises(SerialTimeout, match=r"read at 0x0000: no reply within 0.01 s"):
            bus.read32(0)
    finally:
        bus.close()
    assert issubclass(ReplyError, SerialBusError)
