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
``push_rx_frame(frame)`` / ``pop_tx_frame()``
    the link core's frame stream (:mod:`hdl.link`), when the SoPC has one: a
    frame queued for its RX stream goes in one byte per cycle from the next
    operation on (merged with the operations' own pin changes); a frame the
    core sent, reassembled from its TX output events.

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

import heapq
import queue
import threading
from abc import ABC, abstractmethod
from dataclasses import dataclass, replace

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


#: the kind of the link core (hdl.spec.link) and its stream pins by role
LINK_KIND = "link"
_RX = ("rx_data", "rx_valid", "rx_last", "rx_err")
_TX = ("tx_data", "tx_valid", "tx_last")


class _TxFrames:
    """The link core's TX frames, reassembled from the output events of its
    stream pins: an event ``(c, port, v)`` holds from cycle ``c`` on, and
    every cycle with ``tx_valid`` carries one byte, the frame's last with
    ``tx_last`` (one cycle: a frame is followed by at least one idle cycle)."""

    def __init__(self, ports):
        self.role = dict(zip(ports, _TX))      # port name -> role
        self.vals = dict.fromkeys(_TX, 0)
        self.at = 0                            # first cycle not yet taken
        self.current = bytearray()
        self.frames = []                       # (cycle of the last byte, bytes)

    def _take(self, until):
        """The bytes of cycles ``at .. until - 1`` under the current values."""
        n = until - self.at
        if n > 0 and self.vals["tx_valid"]:
            if self.vals["tx_last"]:
                self.current.append(self.vals["tx_data"])
                self.frames.append((self.at, bytes(self.current)))
                self.current = bytearray()
                n -= 1
                if n and self.vals["tx_valid"]:
                    self.current += bytes([self.vals["tx_data"]]) * n
            else:
                self.current += bytes([self.vals["tx_data"]]) * n
        self.at = max(self.at, until)

    def feed(self, events):
        role = self.role
        for c, port, v in events:
            r = role.get(port)
            if r is not None:
                self._take(c)
                self.vals[r] = v

    def flush(self, now):
        """Take the bytes up to and including cycle ``now`` (the outputs now)."""
        self._take(now + 1)


class HardwareBackend(ABC):
    """What the engine needs from a simulated SoPC.

    Subclasses implement ``_advance``, ``_read`` and ``_write`` (the public
    methods add the link core's queued RX stream to the pin changes they are
    given), set ``_in_w`` / ``_out_w`` (port name -> width) and keep the IRQ
    level in ``_irq``, the output pins in ``_out_val`` and the output changes
    not yet taken in ``_events`` (or override ``_take_raw_events``); the
    accessors below read those.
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
        self._rx_queue = []        # (cycle, port, value) of frames pushed, not yet driven
        self._rx_free = 0          # first cycle after the frames queued
        self._held = []            # output events drained for the TX frames, not yet taken
        self._link = next((p for p in memory_map.peripherals if p.kind == LINK_KIND), None)
        self._tx = _TxFrames(self._link_ports(_TX)) if self._link is not None else None

    @property
    def input_ports(self) -> dict:
        """Input pin ports, name -> width."""
        return self._in_w

    @property
    def output_ports(self) -> dict:
        """Output pin ports, name -> width."""
        return self._out_w

    def advance(self, n, pins=(), *, stop_on_irq=False, stop_on_output=False) -> AdvanceResult:
        """Run up to ``n`` cycles with the pin changes ``pins`` (see the module)."""
        if not self._rx_queue:
            return self._advance(n, pins, stop_on_irq=stop_on_irq,
                                 stop_on_output=stop_on_output)
        merged, tags = self._merge_rx(pins)
        r = self._advance(n, merged, stop_on_irq=stop_on_irq, stop_on_output=stop_on_output)
        return replace(r, pins_used=self._rx_used(tags, r.pins_used))

    def read(self, address, pins=()) -> BusResult:
        """One bus read of ``address`` (see the module)."""
        if not self._rx_queue:
            return self._read(address, pins)
        merged, tags = self._merge_rx(pins)
        r = self._read(address, merged)
        return replace(r, pins_used=self._rx_used(tags, r.pins_used))

    def write(self, address, data, byteenable=0xF, pins=()) -> BusResult:
        """One bus write of ``data`` to ``address`` (see the module)."""
        if not self._rx_queue:
            return self._write(address, data, byteenable, pins)
        merged, tags = self._merge_rx(pins)
        r = self._write(address, data, byteenable, merged)
        return replace(r, pins_used=self._rx_used(tags, r.pins_used))

    @abstractmethod
    def _advance(self, n, pins, *, stop_on_irq, stop_on_output) -> AdvanceResult: ...

    @abstractmethod
    def _read(self, address, pins) -> BusResult: ...

    @abstractmethod
    def _write(self, address, data, byteenable, pins) -> BusResult: ...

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
        ev = self._drain()
        if self._held:
            ev, self._held = self._held + ev, []
        return ev

    def _take_raw_events(self) -> list:
        ev, self._events = self._events, []
        return ev

    def _drain(self):
        ev = self._take_raw_events()
        if self._tx is not None:
            self._tx.feed(ev)
        return ev

    def close(self):
        pass

    # -- the link core's frame stream ---------------------------------------------
    def _link_ports(self, roles):
        if self._link is None:
            raise BackendError("the SoPC has no link core (SoPCConfig(link=True))")
        return [f"{self._link.name}__{r}" for r in roles]

    def push_rx_frame(self, frame, *, err_at=None) -> int:
        """Queue ``frame`` (1..FRAME_BYTES bytes, longer ones to test the core's
        limit) for the link core's RX stream: one byte per cycle from the
        current cycle, or from the cycle after the frames queued before it (one
        idle cycle between frames), the last with ``rx_last``; byte ``err_at``
        (if given) with ``rx_err``. The bytes go in with the next operations;
        returns the cycle of the first byte."""
        frame = bytes(frame)
        if not frame:
            raise BackendError("push_rx_frame: a frame has at least one byte")
        if err_at is not None and not 0 <= err_at < len(frame):
            raise BackendError(f"push_rx_frame: err_at {err_at!r} is not a byte of the "
                               f"{len(frame)}-byte frame")
        data, valid, last, err = self._link_ports(_RX)
        c0 = max(self.cycle, self._rx_free)
        ev = self._rx_queue
        ev.append((c0, valid, 1))
        for i, b in enumerate(frame):
            ev.append((c0 + i, data, b))
            if i == err_at:
                ev += [(c0 + i, err, 1), (c0 + i + 1, err, 0)]
        n = len(frame)
        ev += [(c0 + n - 1, last, 1), (c0 + n, valid, 0), (c0 + n, last, 0)]
        ev.sort(key=lambda e: e[0])
        self._rx_free = c0 + n + 1
        return c0

    def pop_tx_frame(self):
        """The oldest frame the link core has sent and not yet popped, as
        ``bytes`` (its last byte on the stream by the current cycle), or None."""
        self._link_ports(_TX)          # (the error without a link core)
        self._held += self._drain()
        self._tx.flush(self.cycle)
        return self._tx.frames.pop(0)[1] if self._tx.frames else None

    def _merge_rx(self, pins):
        """The caller's pin changes merged with the queued RX stream (the caller's
        first in a cycle), and the tags (0: caller's, 1: queued) in merged order."""
        merged = list(heapq.merge(((c, p, v, 0) for c, p, v in pins),
                                  ((c, p, v, 1) for c, p, v in self._rx_queue),
                                  key=lambda e: e[0]))
        return [e[:3] for e in merged], [e[3] for e in merged]

    def _rx_used(self, tags, used):
        """Drop the queued RX changes the operation used; the caller's count."""
        taken = sum(tags[:used])
        del self._rx_queue[:taken]
        return used - taken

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
                    result = await self._sim_advance(ctx, *cmd[1:])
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

    async def _sim_advance(self, ctx, n, pins, stop_on_irq, stop_on_output):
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
    def _advance(self, n, pins=(), *, stop_on_irq=False, stop_on_output=False):
        if n <= 0:
            return AdvanceResult(0, "done", 0)
        end = self._check_pins(pins, n)
        pins = [p for p in pins if p[0] < end]
        return self._call(("advance", n, pins, stop_on_irq, stop_on_output))

    def _read(self, address, pins=()):
        self._check_pins(pins, 0)
        res, start = self._call(("transfer", False, address, 0, 0xF, list(pins)))
        self._record(start, "read", address, res.data, res.response)
        return res

    def _write(self, address, data, byteenable=0xF, pins=()):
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
