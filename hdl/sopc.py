"""The SoPC top: every IP core behind one Avalon-MM host port.

The whole SoPC is described as data by :func:`hdl.spec.soc.system`: its
slots (which core kind sits at which base, with which parameters and IRQ
number), the wires between cores and the memory map. This module makes that
description RTL: one peripheral per slot from :data:`RTL` (the only place
core kinds are named on the RTL side), the decoder from the slots, the
board pins (``<slot>__<pin>`` in the Verilog) from the cores' pins, the IRQ
vector into the interrupt sink, the wires from :func:`hdl.spec.soc.connections`.

The CPU side of the co-simulation (or a UART bridge on a board) drives the
``bus`` port with byte addresses; ``irq`` is the one interrupt line to the
CPU.
"""

from __future__ import annotations

from amaranth.hdl import Module, Cat, Const, Elaboratable
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from . import avalon
from .spec.intc import IRQ_IN
from .spec.memmap import MemoryMap
from .spec.soc import (SoPCConfig, Slot, System, slots, system, memory_map, ADDR_WIDTH,
                       DESIGN_VERSION)
from .sysid import SysID
from .intc import InterruptController
from .timer import IntervalTimer
from .watchdog import Watchdog
from .dac import DAC
from .qep import QEP
from .qep_tdm import QEPTDM
from .link import Link

__all__ = ["SoPCConfig", "Slot", "SoPC", "RTL", "build", "slots", "memory_map", "silence",
           "ADDR_WIDTH", "DESIGN_VERSION"]

def qep_block(*, name="qep", tdm=False, **params):
    """The QEP block of the description's ``tdm``: :class:`hdl.qep_tdm.QEPTDM`
    (one datapath time-multiplexed) or :class:`hdl.qep.QEP` (one a channel)."""
    return (QEPTDM if tdm else QEP)(name=name, tdm=tdm, **params)


#: core kind (:data:`hdl.spec.soc.KINDS`) -> RTL class (or factory), ``cls(name=..., **params)``
RTL = {
    "sysid": SysID,
    "interrupt_controller": InterruptController,
    "interval_timer": IntervalTimer,
    "watchdog": Watchdog,
    "dac": DAC,
    "qep": qep_block,
    "link": Link,
}


def build(slot: Slot, core=None):
    """The RTL peripheral of ``slot``; checked against its description ``core``
    (``slot.describe()`` if not given)."""
    try:
        cls = RTL[slot.kind]
    except KeyError:
        raise ValueError(f"slot {slot.name!r}: no RTL for core kind {slot.kind!r}; kinds "
                         f"with RTL are {sorted(RTL)}") from None
    p = cls(name=slot.name, **slot.params)
    core = core if core is not None else slot.describe()
    if p.core != core:
        raise ValueError(f"slot {slot.name!r}: the {type(p).__name__} RTL was built from a "
                         f"description other than the slot's")
    return p


class SoPC(wiring.Component):
    """The whole system-on-programmable-chip minus the CPU.

    Parameters
    ----------
    config : SoPCConfig

    Attributes
    ----------
    system : hdl.spec.soc.System
        The description it is built from.
    peripherals : dict
        Slot name -> peripheral.
    """

    def __init__(self, config: SoPCConfig | None = None):
        self.system: System = system(config)
        self.config = self.system.config
        self.peripherals = {}
        self.decoder = avalon.Decoder(addr_width=ADDR_WIDTH)
        members = {"bus": In(avalon.Signature(addr_width=ADDR_WIDTH)), "irq": Out(1)}
        for s in self.system.slots:
            p = build(s, self.system.cores[s.name])
            self.peripherals[s.name] = p
            self.decoder.add(p.bus, name=s.name, addr=s.base)
            if "pins" in p.signature.members:
                members[s.name] = p.signature.members["pins"]
        super().__init__(members)

    def memory_map(self) -> MemoryMap:
        """The plain-data memory map of this SoPC (``system(config).memory_map``)."""
        return self.system.memory_map

    def elaborate(self, platform):
        m = Module()
        m.submodules.decoder = self.decoder
        wiring.connect(m, wiring.flipped(self.bus), self.decoder.bus)
        for s in self.system.slots:
            p = self.peripherals[s.name]
            m.submodules[s.name] = p
            if "pins" in p.signature.members:
                wiring.connect(m, wiring.flipped(getattr(self, s.name)), p.pins)
        lines = sorted((s.irq, self.peripherals[s.name].irq) for s in self.system.slots
                       if s.irq is not None)
        width = (max(n for n, _ in lines) + 1) if lines else 0
        vector = [Const(0, 1)] * width
        for n, line in lines:
            vector[n] = line
        for cn in self.system.connections:
            (src, out), (dst, into) = cn.src, cn.dst
            m.d.comb += getattr(self.peripherals[dst], into).eq(
                getattr(self.peripherals[src], out))
        sink = self.system.irq_sink
        if sink is not None:
            intc = self.peripherals[sink]
            m.d.comb += [getattr(intc, IRQ_IN).eq(Cat(*vector)), self.irq.eq(intc.irq)]
        elif vector:
            m.d.comb += self.irq.eq(Cat(*vector).any())
        return m


def silence(obj, _seen=None):
    """Mark ``obj`` and every elaboratable it holds as deliberately unused
    (a design built only to inspect it is never elaborated)."""
    seen = _seen if _seen is not None else set()
    if id(obj) in seen:
        return
    seen.add(id(obj))
    if isinstance(obj, Elaboratable):
        obj._MustUse__silence = True
    values = []
    if isinstance(obj, dict):
        values = list(obj.values())
    elif isinstance(obj, (list, tuple)):
        values = list(obj)
    elif isinstance(obj, Elaboratable):
        values = list(vars(obj).values())
    for v in values:
        if isinstance(v, (Elaboratable, dict, list, tuple)):
            silence(v, seen)
