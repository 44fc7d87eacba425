"""Base class of the SoPC's IP cores: a core description made RTL.

A :class:`Peripheral` is built from its :class:`hdl.spec.base.Core`: the
register bank from the core's placed registers, the signature from its
pins, wires and irq. The subclass adds only the core's logic.
"""

from __future__ import annotations

from amaranth.hdl import Module
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from . import avalon
from .regs import RegisterBank
from .spec.base import Core
from .spec.memmap import PeripheralDesc

__all__ = ["Peripheral", "PinSignature", "members_of"]

_DIRECTION = {"in": In, "out": Out}


class PinSignature(wiring.Signature):
    """The board pins of a core, from the core's view (``In`` for a pin the FPGA
    reads, ``Out`` for one it drives), one member per :class:`hdl.spec.base.Pin`."""

    def __init__(self, pins):
        self.pins = tuple(pins)
        super().__init__({p.name: _DIRECTION[p.direction](p.width) for p in self.pins})

    def __eq__(self, other):
        return isinstance(other, PinSignature) and self.pins == other.pins

    def __hash__(self):
        return hash(self.pins)

    def __repr__(self):
        return f"PinSignature({[p.name for p in self.pins]!r})"


def members_of(core: Core, extra=None):
    """Signature members of a core: ``bus``, ``pins`` (if it has pins), one
    member per wire, ``extra`` (the subclass's own, such as the interrupt
    sink's ``irq_in``), then ``irq`` (if it has one)."""
    members = {"bus": In(avalon.Signature(addr_width=core.addr_width))}
    if core.pins:
        members["pins"] = Out(PinSignature(core.pins))
    for w in core.wires:
        members[w.name] = _DIRECTION[w.direction](w.width)
    for key, member in (extra or {}).items():
        if key in members or key == "irq":
            raise ValueError(f"Peripheral {core.kind!r}: member name {key!r} is taken by the "
                             f"core's description")
        members[key] = member
    if core.irq:
        members["irq"] = Out(1)
    return members


class Peripheral(wiring.Component):
    """An IP core built from its description.

    Parameters
    ----------
    core : hdl.spec.base.Core
        The description (``hdl.spec.<core>.describe(**params)``).
    name : str
        Instance name (error messages).
    members : dict, optional
        Signature members the description does not give.

    Subclasses extend :meth:`elaborate`, which returns a module that already
    holds the bank (``self.bank``) connected to ``self.bus``; the core logic
    talks to the registers through ``self.bank[reg][field]``.
    """

    #: Whether the core's registers are a :class:`RegisterBank` (a core that
    #: implements its bus agent itself sets this False; ``self.bank`` is then None).
    uses_bank = True

    def __init__(self, core: Core, *, name, members=None):
        if not isinstance(core, Core):
            raise TypeError(f"Peripheral {name!r}: expected a hdl.spec Core, not {core!r}")
        self.core = core
        self.name = name
        self.bank = RegisterBank(name=name, registers=core.registers,
                                 addr_width=core.addr_width) if self.uses_bank else None
        super().__init__(members_of(core, members))

    @property
    def kind(self):
        return self.core.kind

    @property
    def registers(self):
        """The registers as the memory map describes them (byte offsets from the
        core's base; :class:`hdl.spec.memmap.RegisterDesc`). The placed
        description itself: ``self.core.registers``."""
        return PeripheralDesc.of(self.name, 0, None, self.core).registers

    @property
    def span(self):
        """Bytes of the core's window (word addressed, a byte-enable bit a byte)."""
        return len(self.bus.byteenable) << self.core.addr_width

    def drive_constants(self, m, *names):
        """Drive every (R) field of registers ``names`` with the value the
        description declares as the field's ``reset`` (identification and
        geometry registers)."""
        for name in names:
            reg = self.bank[name]
            for f in reg.register.fields:
                m.d.comb += reg[f.name].r_data.eq(f.reset)

    def elaborate(self, platform):
        m = Module()
        m.submodules.bank = self.bank
        wiring.connect(m, wiring.flipped(self.bus), self.bank.bus)
        return m
