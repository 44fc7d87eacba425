"""The ``model`` backend: the SoPC as a composition of the cycle-exact golden
models, native (``hdl/model/csrc/sopc.cpp``, :class:`hdl.model._cores.SoPC`).

The native model is built from the system description
(:meth:`hdl.spec.soc.System.plain`): one core model per slot, the host port
decoded with the same memory map as the RTL (unmapped → DECODEERROR, holes in
a window → SLVERR, two cycles per transfer as the register banks and the
decoder's error responder take), the wires of the description (the IRQ lines
into the interrupt controller, its output to the CPU, the watchdog's fault
into the DAC's safe-state input), the board pins by slot.

Event-driven and lazy: every core model keeps its own cycle and is brought up
to date only when something needs it — a bus access to it, a pin change on
its inputs, a change of an on-chip wire into it, or its own next event. Runs
of encoder edges between the other cores' events go through the QEP model's
fast path (a jump and one full step per edge), which stops before any edge
it cannot prove leaves the irq alone.

This module is the Python face: port names ↔ indices, pin events as
``(cycle, "qep__a", value)`` tuples, output events with names, the transfer
log. The same stimulus gives the same bus read values, transfer cycles, IRQ
cycles and output events as the RTL (tests/test_backends.py).
"""

from __future__ import annotations

from hdl.spec.bus import Response
from hdl.model import _cores
from hdl.spec.base import DATA_WIDTH
from hdl.spec.soc import SoPCConfig, memory_map, system

from .backend import HardwareBackend, AdvanceResult, BusResult, BackendError

__all__ = ["ModelBackend", "native_description", "TRANSFER_CYCLES", "ERROR_CYCLES"]

#: cycles of one register-bank transfer (first cycle samples/acts, second completes)
TRANSFER_CYCLES = 2
#: cycles of the decoder's error responder
ERROR_CYCLES = 2
_RESPONSES = {int(r): r for r in Response}


def native_description(config: SoPCConfig | None = None) -> dict:
    """The plain-data description the native SoPC model is built from: the
    system's (:meth:`hdl.spec.soc.System.plain`) and the bus timing and
    response codes (``bus``)."""
    d = system(config or SoPCConfig()).plain()
    d["bus"] = dict(transfer_cycles=TRANSFER_CYCLES, error_cycles=ERROR_CYCLES,
                    okay=int(Response.OKAY), slverr=int(Response.SLVERR),
                    decodeerror=int(Response.DECODEERROR))
    return d


class ModelBackend(HardwareBackend):
    """Golden models of every core behind one memory map.

    Parameters
    ----------
    config : hdl.sopc.SoPCConfig
    fast_edges : bool
        Take runs of encoder edges in O(1) each (False: the per-cycle path
        only, which the tests compare against).
    """

    name = "model"

    def __init__(self, config=None, *, fast_edges=True, **_options):
        config = config or SoPCConfig()
        desc = native_description(config)
        super().__init__(memory_map(config), config.clock_hz)
        self._soc = _cores.SoPC(desc)
        self._check_windows(desc)
        self._in_w = {name: w for name, _, _, w in desc["inputs"]}
        self._out_w = {name: w for name, _, _, w in desc["outputs"]}
        self._out_names = list(self._out_w)
        self.fast_edges = fast_edges
        self.cycle, self._irq = self._soc.cycle, self._soc.irq

    def _check_windows(self, desc):
        """The RTL's memory map (the firmware's) and the description must agree."""
        have = [(s["name"], s["base"], s["span"], [DATA_WIDTH // 8 * w for w in s["words"]])
                for s in desc["slots"]]
        want = [(p.name, p.base, p.span, sorted(r.offset for r in p.registers))
                for p in self.memory_map.peripherals]
        if have != want:
            raise BackendError(f"internal: the system description's windows {have!r} differ "
                               f"from the RTL memory map's {want!r}")

    # -- state ---------------------------------------------------------------------
    # ``cycle`` and the irq level (``_irq``, read by ``irq``) are plain attributes,
    # refreshed from the native model after every operation (the engine reads
    # them all the time).
    @property
    def fast_edges(self) -> bool:
        """Whether runs of encoder edges take the QEP model's fast path."""
        return self._soc.fast_edges

    @fast_edges.setter
    def fast_edges(self, value: bool):
        self._soc.fast_edges = bool(value)

    @property
    def fast_path_stats(self) -> dict:
        """The edge fast path's use so far: ``calls``, pin ``events`` taken, and
        the calls that took none (``refused``)."""
        return self._soc.fast_path_stats

    @property
    def outputs(self) -> dict:
        return dict(zip(self._out_names, self._soc.outputs()))

    def _take_raw_events(self) -> list:
        return self._soc.take_output_events()

    def peek(self, address: int) -> int:
        """What a read of ``address`` would return now, without taking bus cycles or
        recording a transfer (0 outside every register)."""
        return self._soc.peek(address)

    # -- HardwareBackend -------------------------------------------------------------
    def _bad_pins(self, pins, n):
        self._check_pins(pins, n)           # raises the precise BackendError
        raise BackendError(f"internal: the native model refused the pin events {pins!r}")

    def _advance(self, n, pins=(), *, stop_on_irq=False, stop_on_output=False):
        if n <= 0:
            return AdvanceResult(0, "done", 0)
        r = self._soc.advance(n, pins, stop_on_irq, stop_on_output)
        if r is None:
            self._bad_pins(pins, n)
        cycles, reason, used, self.cycle, self._irq = r
        return AdvanceResult(cycles, reason, used)

    def _read(self, address, pins=()):
        start = self.cycle
        r = self._soc.transfer(False, address, 0, 0xF, pins)
        if r is None:
            self._bad_pins(pins, 0)
        data, resp, cycles, used, self.cycle, self._irq = r
        if self.record_transfers:
            self.transfers.append((start, "read", address, data, resp))
        return BusResult(data, _RESPONSES[resp], cycles, used)

    def _write(self, address, data, byteenable=0xF, pins=()):
        start = self.cycle
        r = self._soc.transfer(True, address, data & 0xFFFF_FFFF, byteenable & 0xF, pins)
        if r is None:
            self._bad_pins(pins, 0)
        _, resp, cycles, used, self.cycle, self._irq = r
        if self.record_transfers:
            self.transfers.append((start, "write", address, data, resp))
        return BusResult(0, _RESPONSES[resp], cycles, used)
