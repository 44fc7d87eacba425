"""Bus fuzzing of the SoPC on the model backend, through the firmware's HAL.

Each example sets the SoPC up with a few random transfers, then makes one
more, the transfer under test, at a random address (a register, a register's
address plus 1-3, a hole, past the end of the address space) with random data
and byte enables (a narrower write is a write with fewer byte enables). A twin
SoPC gets the same set-up transfers and then only waits the cycles the
transfer under test took, so that registers that count with time are alike in
both. Then:

* the transfer ends within a few cycles (no hang);
* an address without a register answers SLVERR inside a peripheral's span
  (hdl/regs.py) and DECODEERROR outside every span; the HAL raises
  :class:`firmware.hal.BusError` naming the hole or ``unmapped``; a read gives
  0 and nothing changes;
* the two low address bits are ignored: ``address + k`` is ``address``'s
  register (word-addressed agents);
* a read returns what :meth:`peek` said before it and changes no register
  (no register of hdl/spec has a read side effect);
* a write changes no register outside its peripheral, the interrupt
  controller (if the peripheral has an IRQ) and the cores its wires lead to
  (:func:`hdl.spec.soc.connections`: the watchdog's fault forces the DAC).

Derandomized, no example database.
"""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings, strategies as st

from cosim.model_backend import ModelBackend
from firmware.hal import DECODEERROR, HAL, OKAY, SLVERR, BusError
from hdl.spec.soc import ADDR_WIDTH, SoPCConfig, connections, memory_map

CONFIG = SoPCConfig()
MM = memory_map(CONFIG)
#: address -> (peripheral, register) of every register
REGISTERS = {p.base + r.offset: (p, r) for p in MM.peripherals for r in p.registers}
ADDRESSES = sorted(REGISTERS)
#: peripheral -> the peripherals a write to it may change
REACH = {p.name: {p.name} | ({"intc"} if p.irq is not None else set())
         | {dst[0] for src, dst in ((c.src, c.dst) for c in connections(CONFIG))
            if src[0] == p.name}
         for p in MM.peripherals}
#: the most cycles a transfer may take (a wait state and the answer: 2 here)
MAX_CYCLES = 8


class BackendBus:
    """``read32`` / ``write32`` (firmware.hal.Bus) over a backend, keeping the
    last transfer's result."""

    def __init__(self, be):
        self.be, self.last = be, None

    def read32(self, address):
        self.last = self.be.read(address)
        return self.last.data, self.last.response.value

    def write32(self, address, data, byteenable=0xF):
        self.last = self.be.write(address, data, byteenable)
        return self.last.response.value


def _state(be):
    return {a: be.peek(a) for a in ADDRESSES}


ADDRESS = st.one_of(
    st.sampled_from(ADDRESSES),
    st.tuples(st.sampled_from(ADDRESSES), st.integers(1, 3)).map(sum),
    st.integers(0, (1 << ADDR_WIDTH) + 0x100),
    st.integers(0, 1 << 32),
)
TRANSFER = st.tuples(st.sampled_from(["read", "write"]), ADDRESS,
                     st.integers(0, (1 << 32) - 1), st.integers(0, 15))


def _do(hal, op):
    """One transfer through the HAL; the response (BusError taken)."""
    kind, address, data, be = op
    try:
        if kind == "read":
            hal.read_at(address)
        else:
            hal.write_at(address, data, be)
    except BusError as e:
        assert e.response in (SLVERR, DECODEERROR)
        return e.response, e
    return OKAY, None


@settings(max_examples=150, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
@given(st.lists(TRANSFER, max_size=6), TRANSFER)
def test_random_transfers_touch_only_their_register(setup, op):
    a, b = ModelBackend(CONFIG), ModelBackend(CONFIG)
    bus_a, bus_b = BackendBus(a), BackendBus(b)
    hal_a, hal_b = HAL(bus_a, MM), HAL(bus_b, MM)
    for s in setup:                      # the same transfers on both: the same state
        _do(hal_a, s)
        _do(hal_b, s)
        assert bus_a.last.cycles <= MAX_CYCLES
    assert a.cycle == b.cycle
    before = _state(a)
    kind, address, data, be = op
    resp, err = _do(hal_a, op)
    cycles = bus_a.last.cycles
    assert 0 < cycles <= MAX_CYCLES                      # it ended, and soon
    b.advance(cycles)
    assert a.cycle == b.cycle
    after, twin = _state(a), _state(b)
    word = address & ~3
    if word not in REGISTERS:
        # hdl/regs.py: a hole in a peripheral's span answers SLVERR; outside every
        # span the interconnect answers DECODEERROR
        hole = MM.peripheral_at(address) is not None
        assert resp == (SLVERR if hole else DECODEERROR), (hex(address), resp)
        assert str(err).endswith(f"({MM.describe_address(address)}) answered "
                                 f"{'SLVERR' if hole else 'DECODEERROR'}")
        assert bus_a.last.data == 0 and after == twin     # nothing read, nothing changed
        return
    periph, reg = REGISTERS[word]
    if kind == "read":
        assert resp == OKAY
        if twin[word] == before[word]:                    # not a register that counts
            assert bus_a.last.data == before[word]
        assert after == twin
        return
    assert resp in (OKAY, SLVERR)
    changed = {REGISTERS[x][0].name for x in ADDRESSES if after[x] != twin[x]}
    assert changed <= REACH[periph.name], (periph.name, reg.name, changed)
    if be == 0:
        assert after == twin                              # no byte written
