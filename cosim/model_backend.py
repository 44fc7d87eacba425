"""The ``model`` backend: the SoPC as a composition of the cycle-exact golden
models in :mod:`hdl.model`.

It decodes the host port with the same memory map as the RTL (unmapped →
DECODEERROR, holes in a window → SLVERR, two cycles per transfer as the
register banks and the decoder's error responder take), and wires the cores
as :mod:`hdl.sopc` does: IRQ lines into the interrupt controller, the
interrupt controller's output to the CPU, the watchdog's fault into the DAC's
safe-state input.

Event-driven and lazy: every model keeps its own cycle and is brought up to
date only when something needs it — a bus access to it, a pin change on its
inputs, a change of an on-chip wire into it, or its own next event (the cycle
at which its IRQ, its outputs or a wire it drives will change by itself,
from ``next_event``). Between events nothing is computed, so a quiet stretch
of any length costs O(1), and an encoder edge costs one QEP model update.
Runs of encoder edges between the other cores' events go through the QEP
model's fast path (``QEPModel.advance_edges``: a jump and one full step per
edge, where the per-cycle path steps the synchronizers and filters), which
stops before any edge it cannot prove leaves the irq alone.

The same stimulus gives the same bus read values, transfer cycles, IRQ
cycles and output events as the RTL (tests/test_backends.py).
"""

from __future__ import annotations

from hdl.avalon import Response
from hdl.sopc import SoPCConfig, slots, memory_map
from hdl.model.sysid import SysIDModel
from hdl.model.intc import InterruptControllerModel
from hdl.model.timer import IntervalTimerModel
from hdl.model.watchdog import WatchdogModel
from hdl.model.dac import DACModel
from hdl.model.qep import QEPModel

from .backend import HardwareBackend, AdvanceResult, BusResult, BackendError

__all__ = ["ModelBackend"]

#: cycles of one register-bank transfer (first cycle samples/acts, second completes)
TRANSFER_CYCLES = 2
#: cycles of the decoder's error responder
ERROR_CYCLES = 2
#: horizon handed to next_event
HORIZON = 1 << 40
#: the QEP model's pin vectors, by SoPC port
_QEP_PORTS = {"qep__a": 0, "qep__b": 1, "qep__index": 2}
_NEVER = float("inf")
#: core kind (hdl.spec.soc.KINDS) -> golden model class, ``cls(**slot.params)``
MODELS = {"sysid": SysIDModel, "interrupt_controller": InterruptControllerModel,
          "interval_timer": IntervalTimerModel, "watchdog": WatchdogModel, "dac": DACModel,
          "qep": QEPModel}


class _Core:
    __slots__ = ("name", "model", "at", "next", "irq_line", "bound")

    def __init__(self, name, model, irq_line):
        self.name = name
        self.model = model
        self.at = 0            # cycle the model has been ticked to
        self.next = None       # absolute cycle of its next own event; None = unknown
        self.irq_line = irq_line
        # a lower bound of the next own event is enough for the event loop
        self.bound = getattr(model, "next_event_bound", model.next_event)


class ModelBackend(HardwareBackend):
    """Golden models of every core behind one memory map.

    Parameters
    ----------
    config : hdl.sopc.SoPCConfig
    """

    name = "model"
    #: take runs of encoder edges in O(1) each (False: the per-cycle path
    #: only, which the tests compare against)
    fast_edges = True

    def __init__(self, config=None, *, fast_edges=True, **_options):
        self.fast_edges = fast_edges
        config = config or SoPCConfig()
        mm = memory_map(config)
        super().__init__(mm, config.clock_hz)
        self.cores = {}
        for s in slots(config):
            self.cores[s.name] = _Core(s.name, MODELS[s.kind](**s.params), s.irq)
        self._windows = []
        for p in mm.peripherals:
            offsets = {r.offset // 4 for r in p.registers}
            self._windows.append((p.base, p.base + p.span, self.cores[p.name], offsets))
        self._sources = sorted(((c.irq_line, c) for c in self.cores.values()
                                if c.irq_line is not None), key=lambda t: t[0])
        self._core_list = list(self.cores.values())
        self._intc = self.cores.get("intc")
        self._wdt = self.cores.get("watchdog")
        self._dac = self.cores.get("dac")
        self._qep = self.cores.get("qep")
        self._others = [c for c in self._core_list if c is not self._qep]
        # Pins, named as the SoPC's Verilog ports.
        n = self._qep.model.n if self._qep else 0
        self._in_w = {f"qep__{p}": n for p in ("a", "b", "index")} if self._qep else {}
        dac = self._dac.model if self._dac else None
        self._out_w = ({"dac__data": 12, "dac__le": dac.channels, "dac__ldac": 1}
                       if dac else {})
        self._events = []
        self._vector = 0
        self._fault = False
        self._propagate()
        self._out_val = self._read_outputs()
        self._irq = self._cpu_irq()

    # -- synchronisation -------------------------------------------------------------
    def _sync(self, core, cycle):
        n = cycle - core.at
        if n > 0:
            core.model.tick(n)
            core.at = cycle
        elif n < 0:
            raise BackendError(f"internal: core {core.name!r} is at cycle {core.at}, "
                               f"asked for {cycle}")

    def _next_of(self, core):
        if core.next is None:
            # (a model's ``next_event_bound`` may answer early, e.g. the QEP
            # while its input pipelines move: the core is then brought up to
            # that cycle and asked again)
            e = core.bound(HORIZON)
            core.next = _NEVER if e is None else core.at + e
        return core.next

    def _earliest(self, cores=None):
        best = _NEVER
        for core in self._core_list if cores is None else cores:
            e = core.next
            if e is None:
                e = self._next_of(core)
            if e < best:
                best = e
        return best

    # -- on-chip wires and pins --------------------------------------------------------
    def _cpu_irq(self):
        if self._intc is not None:
            return bool(self._intc.model.irq)
        return any(c.model.irq for _, c in self._sources)

    def _read_outputs(self):
        if self._dac is None:
            return {}
        p = self._dac.model.pins
        return {"dac__data": p["data"], "dac__le": p["le"], "dac__ldac": p["ldac"]}

    def _propagate(self):
        """Drive the wires from the sources' current outputs (valid at self.cycle)."""
        now = self.cycle
        if self._intc is not None:
            vector = 0
            for n, c in self._sources:
                if c.model.irq:
                    vector |= 1 << n
            if vector != self._vector or now == 0:
                self._sync(self._intc, now)
                self._intc.model.irq_in = vector
                self._intc.next = None
                self._vector = vector
        if self._wdt is not None and self._dac is not None:
            fault = bool(self._wdt.model.fault)
            if fault != self._fault or now == 0:
                self._sync(self._dac, now)
                self._dac.model.force_safe = fault
                self._dac.next = None
                self._fault = fault

    def _settle(self):
        """Process every core whose own event is due now; record output/IRQ changes.
        Returns True if an output pin changed."""
        now = self.cycle
        for core in self._core_list:
            e = core.next
            if e is None:
                e = self._next_of(core)
            if e <= now:
                self._sync(core, now)
                core.next = None
        for _ in range(4):          # wires can chain (watchdog -> intc, dac)
            before = (self._vector, self._fault)
            self._propagate()
            if (self._vector, self._fault) == before:
                break
        changed = False
        if self._dac is not None:
            m = self._dac.model
            out = self._out_val
            if m.data != out["dac__data"] or m.le != out["dac__le"] \
                    or m.ldac != out["dac__ldac"]:
                for k, v in self._read_outputs().items():
                    if v != out[k]:
                        out[k] = v
                        self._events.append((now, k, v))
                        changed = True
        irq = self._cpu_irq()
        if irq != self._irq:
            self._irq = irq
            self._events.append((now, "irq", int(irq)))
        return changed

    def _apply_pins(self, pins, k):
        now = self.cycle
        if k < len(pins) and pins[k][0] == now:
            q = self._qep
            self._sync(q, now)
            while k < len(pins) and pins[k][0] == now:
                _, port, value = pins[k]
                setattr(q.model, port[5:], value)       # "qep__a" -> a
                k += 1
            q.next = None
        return k

    def _edges(self, end, pins, k):
        """The QEP's fast path over a run of encoder edges up to the next event
        of any other core (:meth:`hdl.model.qep.QEPModel.advance_edges`);
        returns (pins consumed, cycle reached), the cycle unchanged if it
        could not take the next edge."""
        q = self._qep
        limit = min(end, self._earliest(self._others))
        if pins[k][0] >= limit:
            return k, self.cycle
        self._sync(q, self.cycle)
        k2, at = q.model.advance_edges(pins, k, limit, _QEP_PORTS, self.cycle - q.model.cycle)
        if at > self.cycle:
            q.at = at
            q.next = None
        return k2, at

    def _run(self, end, pins, k, stop_on_irq, stop_on_output):
        """Advance to ``end`` (or a stop); returns (pins consumed, reason)."""
        k = self._apply_pins(pins, k)
        fast = self.fast_edges and self._qep is not None
        while self.cycle < end:
            t = self.cycle
            if fast and k < len(pins) and not (stop_on_irq and self._irq):
                k, t = self._edges(end, pins, k)
            if t == self.cycle:
                t = end
                if k < len(pins) and pins[k][0] < t:
                    t = pins[k][0]
                e = self._earliest()
                if e < t:
                    t = e
                if stop_on_irq and self._irq:
                    t = self.cycle + 1
                if t <= self.cycle:
                    t = self.cycle + 1
            self.cycle = int(t)
            changed = self._settle()
            if stop_on_irq and self._irq:
                return k, "irq"
            if stop_on_output and changed:
                return k, "output"
            if self.cycle < end:        # pins of the end cycle belong to the next operation
                k = self._apply_pins(pins, k)
        return k, "done"

    # -- HardwareBackend ---------------------------------------------------------------------
    def advance(self, n, pins=(), *, stop_on_irq=False, stop_on_output=False):
        if n <= 0:
            return AdvanceResult(0, "done", 0)
        end = self._check_pins(pins, n)
        start = self.cycle
        k, reason = self._run(end, pins, 0, stop_on_irq, stop_on_output)
        return AdvanceResult(self.cycle - start, reason, k)

    def _decode(self, address):
        for base, end, core, offsets in self._windows:
            if base <= address < end:
                word = (address - base) >> 2
                return core, word, word in offsets
        return None, 0, False

    def _transfer(self, write, address, data, byteenable, pins):
        self._check_pins(pins, 0)
        start = self.cycle
        core, word, hit = self._decode(address)
        rdata = 0
        if core is None:
            resp, cycles = Response.DECODEERROR, ERROR_CYCLES
        elif not hit:
            resp, cycles = Response.SLVERR, TRANSFER_CYCLES
        else:
            resp, cycles = Response.OKAY, TRANSFER_CYCLES
            self._sync(core, start)
            if write:
                core.model.write(word, data, byteenable)
                core.next = None
            else:
                rdata = core.model.read(word)
        k, _ = self._run(start + cycles, pins, 0, False, False)
        self._record(start, "write" if write else "read", address,
                     data if write else rdata, resp)
        return BusResult(rdata, resp, cycles, k)

    def read(self, address, pins=()):
        return self._transfer(False, address, 0, 0xF, list(pins))

    def write(self, address, data, byteenable=0xF, pins=()):
        return self._transfer(True, address, data, byteenable, list(pins))

