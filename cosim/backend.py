"""The hardware-backend interface of the co-simulation, and the ``pysim`` backend.

A backend holds the SoPC and its clock. The engine drives it with three
operations, all in integer clock cycles (DESIGN.md decisions 1 and 3):

``advance(n, pins)``
    run up to ``n`` cycles, applying the pin changes ``pins`` at their cycles;
    stop early after the first cycle in which the IRQ line is high
    (``stop_on_irq``) or an output pin changed (``stop_on_output``);
``read(address, pins)`` / ``write(address, data, byteenable, pins)``
    one Avalon-MM transfer on the host port, taking the cycles the bus takes
    (pin changes falling inside it are applied on time);
``irq`` / ``outputs`` / ``take_output_events()``
    the IRQ line and the output pins now, and every output change since the
    last call.

Cycle conventions (the same on every backend, and tested):

* ``cycle`` counts clock edges since reset; "cycle ``c``" is the interval
  between edge ``c`` and edge ``c + 1``.
* A pin change ``(c, port, value)`` drives ``value`` on input ``port`` from
  the start of cycle ``c``: edge ``c + 1`` is the first to sample it.
* An output event ``(c, port, value)`` says that after edge ``c`` the output
  ``port`` is ``value``; IRQ edges are output events of port ``"irq"``.
* A transfer starting in cycle ``c`` drives the controls from cycle ``c`` and
  ends after edge ``c + k``; ``k`` is returned as ``cycles``.

Pin events are tuples ``(cycle, port, value)`` with ports named as in the
Verilog (``qep__a``); inputs not mentioned keep their value.
"""

from __future__ import annotations

import queue
import threading
from abc import ABC, abstractmethod
from dataclasses import dataclass

from hdl.spec.bus import Response
from hdl.sim import BusTimeout, _transfer

__all__ = ["BusResult", "AdvanceResult", "HardwareBackend", "PysimBackend", "BackendError",
           "make_backend", "BACKENDS"]


class BackendError(RuntimeError):
    """A backend cannot do what was asked (bad pin name, pin event out of window, ...)."""


@dataclass(frozen=True)
class BusResult:
    data: int
    response: Response
    cycles: int
    pins_used: int          # how many of the given pin events fell inside the transfer


@dataclass(frozen=True)
class AdvanceResult:
    cycles: int             # cycles actually advanced
    reason: str             # "done", "irq" or "output"
    pins_used: int


class HardwareBackend(ABC):
    """What the engine needs from a simulated SoPC.

    Subclasses set ``_in_w`` / ``_out_w`` (port name -> width) and keep the
    IRQ level in ``_irq``, the output pins in ``_out_val`` and the output
    changes not yet taken in ``_events``; the accessors below read those.
    """

    name = "abstract"

    def __init__(self, memory_map, clock_hz):
        self.memory_map = memory_map
        self.clock_hz = clock_hz
        self.cycle = 0
        self.transfers = []        # (start cycle, "read"/"write", address, data, response)
        self.record_transfers = True
        self._in_w, self._out_w = {}, {}
        self._irq = False
        self._out_val = {}
        self._events = []

    @property
    def input_ports(self) -> dict:
        """Input pin ports, name -> width."""
        return self._in_w

    @property
    def output_ports(self) -> dict:
        """Output pin ports, name -> width."""
        return self._out_w

    @abstractmethod
    def advance(self, n, pins=(), *, stop_on_irq=False, stop_on_output=False) -> AdvanceResult:
        ...

    @abstractmethod
    def read(self, address, pins=()) -> BusResult: ...

    @abstractmethod
    def write(self, address, data, byteenable=0xF, pins=()) -> BusResult: ...

    @property
    def irq(self) -> bool:
        """Level of the SoPC's IRQ line now."""
        return self._irq

    @property
    def outputs(self) -> dict:
        """Output pins now, name -> value."""
        return dict(self._out_val)

    def take_output_events(self) -> list:
        """Every output change ``(cycle, port, value)`` since the last call."""
        ev, self._events = self._events, []
        return ev

    def close(self):
        pass

    # -- shared checks ---------------------------------------------------------
    def _check_pins(self, pins, n):
        end = self.cycle + n
        last = self.cycle
        ports = self.input_ports
        for c, port, value in pins:
            if port not in ports:
                raise BackendError(f"unknown input port {port!r}; inputs are {sorted(ports)}")
            if c < last:
                raise BackendError(f"pin event at cycle {c} for {port!r} is in the past or out "
                                   f"of order (now {self.cycle}, previous event {last})")
            if not 0 <= value < (1 << ports[port]):
                raise BackendError(f"value {value!r} does not fit input {port!r} "
                                   f"({ports[port]} bits)")
            last = c
        return end

    def _record(self, start, kind, address, data, response):
        if self.record_transfers:
            self.transfers.append((start, kind, address, data, int(response)))


def _ports_of(top):
    """Input and output pin ports of the SoPC (name -> (signal, width)), bus and clock excluded."""
    inputs, outputs = {}, {}
    from amaranth.lib.wiring import Flow
    for path, member, value in top.signature.flatten(top):
        if path[0] == "bus":
            continue
        name = "__".join(str(p) for p in path)
        (inputs if member.flow == Flow.In else outputs)[name] = value
    return inputs, outputs


class PysimBackend(HardwareBackend):
    """The SoPC RTL in Amaranth's own simulator: exact and slow (20–60 k cycles/s).

    The simulator runs in a worker thread that executes one command at a time
    (the engine waits for each), so the run stays deterministic.

    Parameters
    ----------
    config : hdl.sopc.SoPCConfig
    vcd : path or None
        Write a VCD of the whole run (for short runs; see the engine's waves
        window for long ones).
    """

    name = "pysim"

    def __init__(self, config=None, *, vcd=None):
        from amaranth.sim import Simulator
        from hdl.sopc import SoPC, SoPCConfig
        config = config or SoPCConfig()
        self._top = top = SoPC(config)
        super().__init__(top.memory_map(), config.clock_hz)
        ins, outs = _ports_of(top)
        self._in = {k: v for k, v in ins.items()}
        self._out = {k: v for k, v in outs.items() if k != "irq"}
        self._in_w = {k: len(v) for k, v in self._in.items()}
        self._out_w = {k: len(v) for k, v in self._out.items()}
        self._out_val = {k: 0 for k in self._out}
        self._irq = False
        self._events = []
        self._cmd = queue.Queue()
        self._res = queue.Queue()
        self._vcd = vcd
        sim = Simulator(top)
        sim.add_clock(1 / config.clock_hz)
        sim.add_testbench(self._server)
        self._sim = sim
        self._thread = threading.Thread(target=self._run, name="pysim", daemon=True)
        self._thread.start()
        self._call(("sync",))

    # -- thread plumbing ---------------------------------------------------------
    def _run(self):
        try:
            if self._vcd:
                with self._sim.write_vcd(str(self._vcd)):
                    self._sim.run()
            else:
                self._sim.run()
        except BaseException as e:       # report to the waiting caller
            self._res.put(("error", e))

    def _call(self, cmd):
        if not self._thread.is_alive():
            raise BackendError("the pysim simulator thread has stopped")
        self._cmd.put(cmd)
        kind, value = self._res.get()
        if kind == "error":
            raise value
        return value

    def close(self):
        if self._thread.is_alive():
            self._cmd.put(("stop",))
            self._thread.join(timeout=10)

    async def _server(self, ctx):
        bus = self._top.bus
        self._ctx = ctx
        while True:
            cmd = self._cmd.get()
            try:
                if cmd[0] == "stop":
                    return
                elif cmd[0] == "sync":
                    self._observe(ctx)
                    result = None
                elif cmd[0] == "advance":
                    result = await self._advance(ctx, *cmd[1:])
                elif cmd[0] == "transfer":
                    result = await self._transfer(ctx, bus, *cmd[1:])
                else:
                    raise BackendError(f"unknown command {cmd[0]!r}")
            except BaseException as e:
                self._res.put(("error", e))
                continue
            self._res.put(("ok", result))

    def _observe(self, ctx):
        changed = False
        c = self.cycle
        for name, sig in self._out.items():
            v = ctx.get(sig)
            if v != self._out_val[name]:
                self._out_val[name] = v
                self._events.append((c, name, v))
                changed = True
        irq = bool(ctx.get(self._top.irq))
        if irq != self._irq:
            self._irq = irq
            self._events.append((c, "irq", int(irq)))
        return changed

    async def _edge(self, ctx, pins, k):
        """Apply pin events of the current cycle, clock one edge; return (k, changed)."""
        k = self._apply(ctx, pins, k)
        await ctx.tick()
        self.cycle += 1
        return k, self._observe(ctx)

    async def _advance(self, ctx, n, pins, stop_on_irq, stop_on_output):
        k = 0
        done = 0
        reason = "done"
        while done < n:
            k, changed = await self._edge(ctx, pins, k)
            done += 1
            if stop_on_irq and self._irq:
                reason = "irq"
                break
            if stop_on_output and changed:
                reason = "output"
                break
        return AdvanceResult(done, reason, k)

    async def _transfer(self, ctx, bus, write, address, data, byteenable, pins):
        start = self.cycle
        k = self._apply(ctx, pins, 0)

        def on_edge(done):
            nonlocal k
            self.cycle += 1
            self._observe(ctx)
            if not done:            # pins of the cycle after the transfer are the next op's
                k = self._apply(ctx, pins, k)

        try:
            rdata, resp, cycles = await _transfer(ctx, bus, address, write=write, data=data,
                                                  byteenable=byteenable, timeout=256,
                                                  on_edge=on_edge)
        except BusTimeout:
            raise BackendError(f"transfer at {address:#x} held by waitrequest for more "
                               f"than 256 cycles") from None
        return BusResult(rdata if not write else 0, resp, cycles, k), start

    def _apply(self, ctx, pins, k):
        """Drive the pin events of the current cycle; return the next index."""
        while k < len(pins) and pins[k][0] == self.cycle:
            ctx.set(self._in[pins[k][1]], pins[k][2])
            k += 1
        return k

    # -- HardwareBackend -----------------------------------------------------------
    def advance(self, n, pins=(), *, stop_on_irq=False, stop_on_output=False):
        if n <= 0:
            return AdvanceResult(0, "done", 0)
        end = self._check_pins(pins, n)
        pins = [p for p in pins if p[0] < end]
        return self._call(("advance", n, pins, stop_on_irq, stop_on_output))

    def read(self, address, pins=()):
        self._check_pins(pins, 0)
        res, start = self._call(("transfer", False, address, 0, 0xF, list(pins)))
        self._record(start, "read", address, res.data, res.response)
        return res

    def write(self, address, data, byteenable=0xF, pins=()):
        self._check_pins(pins, 0)
        res, start = self._call(("transfer", True, address, data, byteenable, list(pins)))
        self._record(start, "write", address, data, res.response)
        return res


def _model_backend(config=None, **options):
    from .model_backend import ModelBackend
    return ModelBackend(config, **options)


#: name -> factory(config, **options)
BACKENDS = {
    "pysim": PysimBackend,
    "model": _model_backend,
    "verilator": lambda config=None, **o: __import__("cosim.verilator_backend", fromlist=["create"]).create(config, **o),
}


def make_backend(name, config=None, **options):
    """Build backend ``name`` (``pysim``, ``model``, ...)."""
    try:
        factory = BACKENDS[name]
    except KeyError:
        raise ValueError(f"unknown backend {name!r}; expected one of {sorted(BACKENDS)}") \
            from None
    return factory(config, **options)
