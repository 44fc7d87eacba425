"""The SoPC as plain data: which cores sit where, their IRQ numbers, the wires
between them, and the memory map that follows (no Amaranth).

Adding an IP core to the SoPC is one :class:`Slot` in :func:`slots` (and,
for a new kind, its description module in :data:`KINDS`); the RTL top
(:mod:`hdl.sopc`), the model backend, the pins of every backend and board
top, the wave recorder, the firmware's addresses and every export follow
from :func:`system`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from . import dac, intc, link, qep, sysid, timer, watchdog
from .memmap import MemoryMap, PeripheralDesc

__all__ = ["SoPCConfig", "Slot", "Connection", "System", "slots", "connections", "system",
           "memory_map", "KINDS", "ADDR_WIDTH", "DESIGN_VERSION"]

#: Byte-address width of the host port (64 KiB window).
ADDR_WIDTH = 16
#: major << 16 | minor << 8 | patch
DESIGN_VERSION = (0 << 16) | (1 << 8) | 0

#: core kind -> its description function ``describe(**params) -> Core``
KINDS = {
    "sysid": sysid.describe,
    "interrupt_controller": intc.describe,
    "interval_timer": timer.describe,
    "watchdog": watchdog.describe,
    "dac": dac.describe,
    "qep": qep.describe,
    "link": link.describe,
}


@dataclass(frozen=True)
class SoPCConfig:
    """Build-time parameters of the SoPC.

    Attributes
    ----------
    clock_hz : int
        System clock frequency (Hz); reported by the System ID core and used
        to derive default timer periods.
    qep_channels : int
        Number of quadrature encoder channels of the ``qep`` block (1..8).
    link : bool
        The link core (the PC network interface's frame buffers) is on the
        SoPC; a board without a MAC or the room for it leaves it out.
    qep_tdm : bool
        The QEP block with one datapath time-multiplexed over the channels
        (:mod:`hdl.qep_tdm`: a channel stepped every ``max(qep_channels, 2)``
        clocks, a third of the logic); False: a datapath per channel
        (:mod:`hdl.qep`, every channel every clock).
    """
    clock_hz: int = 50_000_000
    qep_channels: int = 3
    link: bool = True
    qep_tdm: bool = False

    def __post_init__(self):
        if isinstance(self.clock_hz, bool) or not isinstance(self.clock_hz, int) or \
                not 1_000_000 <= self.clock_hz <= 500_000_000:
            raise ValueError(f"clock_hz must be an integer in 1e6..5e8 Hz, not "
                             f"{self.clock_hz!r}")
        if (not isinstance(self.qep_channels, int) or isinstance(self.qep_channels, bool)
                or not 1 <= self.qep_channels <= qep.MAX_CHANNELS):
            raise ValueError(f"qep_channels must be an integer in 1..{qep.MAX_CHANNELS}, not "
                             f"{self.qep_channels!r}")
        if not isinstance(self.link, bool):
            raise ValueError(f"link must be a bool, not {self.link!r}")
        if not isinstance(self.qep_tdm, bool):
            raise ValueError(f"qep_tdm must be a bool, not {self.qep_tdm!r}")


@dataclass(frozen=True)
class Slot:
    """One IP core's place in the SoPC.

    Attributes
    ----------
    name : str
        Instance name (memory map, ``system.h`` prefix, pin prefix).
    base : int
        Byte base address, aligned to the core's window size.
    kind : str
        The core's kind (a key of :data:`KINDS`).
    params : dict
        Construction parameters, shared by the description, the RTL and the
        models, so they cannot be built differently.
    irq : int or None
        IRQ number (bit of the interrupt controller), or ``None``.
    """
    name: str
    base: int
    kind: str
    params: dict = field(default_factory=dict)
    irq: int | None = None

    def describe(self):
        try:
            fn = KINDS[self.kind]
        except KeyError:
            raise ValueError(f"slot {self.name!r}: unknown core kind {self.kind!r}; kinds are "
                             f"{sorted(KINDS)}") from None
        return fn(**self.params)


@dataclass(frozen=True)
class Connection:
    """An on-chip wire from ``src`` = ``(slot, wire)`` (direction out) to ``dst`` (in)."""
    src: tuple
    dst: tuple


def slots(config: SoPCConfig):
    """The SoPC's IP cores: the robot's in address order, then the link core
    (last, so that the ports and indices of the others are the same with it or
    without it)."""
    c = config
    out = [
        Slot("sysid", 0x0000, "sysid", dict(version=DESIGN_VERSION, clock_hz=c.clock_hz)),
        Slot("intc", 0x0100, "interrupt_controller", dict(lines=32)),
        # 1 kHz control tick; the Intel timer's period register holds cycles - 1.
        Slot("timer", 0x0200, "interval_timer", dict(period=c.clock_hz // 1000 - 1), irq=0),
        # Default timeout 10 ms (ten control ticks).
        Slot("watchdog", 0x0300, "watchdog", dict(timeout=c.clock_hz // 100), irq=1),
        Slot("dac", 0x0400, "dac", dict(channels=3, clock_hz=c.clock_hz)),
        Slot("qep", 0x1000, "qep", dict(channels=c.qep_channels, tdm=c.qep_tdm), irq=2),
    ]
    if c.link:
        # a free window between the DAC and the QEP block (none of the others moves)
        out.append(Slot("link", 0x0500, "link", {}, irq=3))
    return out


def connections(config: SoPCConfig):
    """The on-chip wires between cores."""
    # The watchdog's latched fault forces every DAC channel to 0 V in hardware.
    return [Connection(("watchdog", "fault"), ("dac", "force_safe"))]


@dataclass(frozen=True)
class System:
    """The SoPC described: its slots with their core descriptions, the wires,
    the memory map."""
    config: SoPCConfig
    slots: tuple
    cores: dict             # slot name -> Core
    connections: tuple
    memory_map: MemoryMap

    @property
    def irq_sink(self):
        """Name of the interrupt controller's slot, or None (irq = OR of all lines)."""
        for s in self.slots:
            if self.cores[s.name].irq_sink:
                return s.name
        return None

    def pins(self, direction):
        """``{"<slot>__<pin>": width}`` of the board pins of one direction, in slot order."""
        return {f"{s.name}__{p.name}": p.width for s in self.slots
                for p in self.cores[s.name].pins if p.direction == direction}

    def plain(self):
        """The system as plain data (dicts, lists, tuples of ints and strings), for
        the native SoPC model (``hdl/model/csrc/sopc.hpp``, ``SystemDesc``):

        * ``slots``: per slot ``name``, ``kind``, ``base`` and ``span`` (bytes),
          ``words`` (the word offsets that hold a register), ``params`` (the
          core's construction parameters, defaults included, as ints), ``irq``
          (its IRQ number or None);
        * ``connections``: ``(src slot, src wire, dst slot, dst wire)``, slots
          and wires by index;
        * ``irq_sink``: ``(slot, wire)``: the interrupt sink and its one
          in-wire, which takes the IRQ vector (bit n = IRQ n); None without one;
        * ``inputs``, ``outputs``: the board pins in port order, as
          ``("<slot>__<pin>", slot, pin index in its core, width)``.
        """
        index = {s.name: i for i, s in enumerate(self.slots)}

        def wire(slot, name):
            return [w.name for w in self.cores[slot].wires].index(name)

        def ports(direction):
            return [(f"{s.name}__{p.name}", index[s.name], i, p.width) for s in self.slots
                    for i, p in enumerate(self.cores[s.name].pins) if p.direction == direction]
        sink = self.irq_sink
        if sink is not None:
            ins = [i for i, w in enumerate(self.cores[sink].wires) if w.direction == "in"]
            if len(ins) != 1:
                raise ValueError(f"interrupt sink {sink!r}: expected one in-wire (the IRQ "
                                 f"vector), not {len(ins)}")
            sink = (index[sink], ins[0])
        return dict(
            slots=[dict(name=s.name, kind=s.kind, base=s.base, span=self.cores[s.name].span,
                        words=sorted(r.offset for r in self.cores[s.name].registers),
                        params={k: int(v) for k, v in self.cores[s.name].params.items()},
                        irq=s.irq) for s in self.slots],
            connections=[(index[c.src[0]], wire(*c.src), index[c.dst[0]], wire(*c.dst))
                         for c in self.connections],
            irq_sink=sink, inputs=ports("in"), outputs=ports("out"))


def system(config: SoPCConfig | None = None) -> System:
    """Describe the SoPC built with ``config``; every declaration is checked."""
    config = config or SoPCConfig()
    sl = tuple(slots(config))
    cores = {}
    names = set()
    for s in sl:
        if s.name in names:
            raise ValueError(f"Duplicate peripheral name {s.name!r}")
        names.add(s.name)
        c = s.describe()
        if s.irq is not None and not c.irq:
            raise ValueError(f"Peripheral {s.name!r} is given IRQ {s.irq} but has no irq output")
        cores[s.name] = c
    irqs = [s.irq for s in sl if s.irq is not None]
    if len(set(irqs)) != len(irqs):
        raise ValueError(f"Duplicate IRQ numbers in the SoPC: {sorted(irqs)}")
    sinks = [s.name for s in sl if cores[s.name].irq_sink]
    if len(sinks) > 1:
        raise ValueError(f"More than one interrupt controller in the SoPC: {sinks}")
    if sinks and irqs:
        lines = cores[sinks[0]].wire(intc.IRQ_IN).width
        if max(irqs) >= lines:
            raise ValueError(f"IRQ {max(irqs)} does not fit the {lines} lines of interrupt "
                             f"controller {sinks[0]!r}")
    conns = tuple(connections(config))
    for cn in conns:
        for (slot, wire), direction in ((cn.src, "out"), (cn.dst, "in")):
            if slot not in cores:
                raise ValueError(f"connection {cn!r}: no slot {slot!r}")
            w = cores[slot].wire(wire)
            if w.direction != direction:
                raise ValueError(f"connection {cn!r}: {slot}.{wire} is an {w.direction!r} "
                                 f"wire, expected {direction!r}")
        if cores[cn.src[0]].wire(cn.src[1]).width != cores[cn.dst[0]].wire(cn.dst[1]).width:
            raise ValueError(f"connection {cn!r}: wire widths differ")
    periphs = []
    for s in sl:
        c = cores[s.name]
        if s.base % c.span:
            raise ValueError(f"Peripheral {s.name!r}: base {s.base:#x} is not aligned to its "
                             f"window of {c.span} bytes")
        periphs.append(PeripheralDesc.of(s.name, s.base, s.irq, c))
    mm = MemoryMap("omnisopc", config.clock_hz, ADDR_WIDTH, tuple(periphs), DESIGN_VERSION)
    mm.check()
    return System(config, sl, cores, conns, mm)


def memory_map(config: SoPCConfig | None = None) -> MemoryMap:
    """The memory map of the SoPC built with ``config``."""
    return system(config).memory_map
