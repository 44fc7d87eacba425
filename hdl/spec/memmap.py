"""The SoPC's memory map as plain data: what the host port sees.

Built by :func:`hdl.spec.soc.system` from the core descriptions; the
firmware, the backends and the exports (:mod:`hdl.export`) read it. Byte
addresses throughout (a register's ``offset`` is in bytes from its core's
base). JSON round trip: :meth:`MemoryMap.to_dict` (written by
:func:`hdl.export.to_json`) / :meth:`MemoryMap.from_dict`, :meth:`MemoryMap.from_json`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

__all__ = ["FieldDesc", "RegisterDesc", "ArrayDesc", "PeripheralDesc", "MemoryMap",
           "FORMAT_VERSION"]

FORMAT_VERSION = 2


@dataclass(frozen=True)
class FieldDesc:
    """A placed field: bits ``shift + width - 1 .. shift`` of its register."""
    name: str
    shift: int
    width: int
    access: str
    reset: int
    desc: str
    signed: bool = False
    enum: dict | None = None

    @property
    def mask(self):
        return ((1 << self.width) - 1) << self.shift

    def get(self, word):
        """The field's value in register value ``word`` (signed fields sign-extended)."""
        v = (word >> self.shift) & ((1 << self.width) - 1)
        if self.signed and v >> (self.width - 1):
            v -= 1 << self.width
        return v

    def put(self, value):
        """``value`` (an int or an enum name) as the field's bits in a register word;
        ``ValueError`` if it does not fit."""
        if isinstance(value, str):
            if not self.enum or value not in self.enum:
                raise ValueError(f"field {self.name!r} has no value {value!r}; values are "
                                 f"{sorted(self.enum or {})}")
            value = self.enum[value]
        if isinstance(value, bool):
            value = int(value)
        if not isinstance(value, int):
            raise ValueError(f"field {self.name!r} = {value!r}: expected an integer")
        lo = -(1 << (self.width - 1)) if self.signed else 0
        hi = (1 << (self.width - 1)) - 1 if self.signed else (1 << self.width) - 1
        if not lo <= value <= hi:
            raise ValueError(f"field {self.name!r} = {value!r} does not fit in {self.width} "
                             f"bits ({lo}..{hi})")
        return (value & ((1 << self.width) - 1)) << self.shift


@dataclass(frozen=True)
class RegisterDesc:
    """A placed register; ``offset`` in bytes from the core's base; ``path`` is
    ``(name,)`` or ``(array, index[, member])``."""
    name: str
    offset: int
    desc: str
    fields: tuple
    path: tuple = ()
    shadow_of: str | None = None

    @property
    def reset(self):
        return sum(f.reset << f.shift for f in self.fields)

    def field(self, name) -> FieldDesc:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"Register {self.name!r} has no field {name!r}; fields are "
                       f"{[f.name for f in self.fields]}")

    def __getitem__(self, name) -> FieldDesc:
        return self.field(name)

    @property
    def readable(self):
        return any(f.access != "W" for f in self.fields)


@dataclass(frozen=True)
class ArrayDesc:
    """A register array: ``count`` elements, ``stride`` bytes apart from ``offset``."""
    name: str
    count: int
    stride: int
    offset: int


@dataclass(frozen=True)
class PeripheralDesc:
    """One agent on the bus: its window, IRQ number, registers, pins and wires."""
    name: str
    kind: str
    base: int
    span: int
    irq: int | None
    desc: str
    registers: tuple
    arrays: tuple = ()
    pins: tuple = ()            # (name, width, direction, desc)
    wires: tuple = ()           # (name, width, direction, desc)
    params: dict = field(default_factory=dict)
    irq_sink: bool = False

    @classmethod
    def of(cls, name, base, irq, core):
        """From a :class:`hdl.spec.base.Core` placed at ``base``."""
        regs = tuple(
            RegisterDesc(r.name, r.offset * 4, r.desc,
                         tuple(FieldDesc(f.name, f.shift, f.width, f.access.value, f.reset,
                                         f.desc, f.signed, f.enum) for f in r.fields),
                         r.path, r.shadow_of)
            for r in core.registers)
        arrays = tuple(ArrayDesc(k, n, stride * 4, b * 4)
                       for k, (n, stride, b) in core.arrays.items())
        return cls(name, core.kind, base, core.span, irq, core.desc, regs, arrays,
                   tuple((p.name, p.width, p.direction, p.desc) for p in core.pins),
                   tuple((w.name, w.width, w.direction, w.desc) for w in core.wires),
                   dict(core.params), core.irq_sink)

    def __getitem__(self, name) -> RegisterDesc:
        if isinstance(name, tuple):
            for r in self.registers:
                if r.path == name:
                    return r
            raise KeyError(f"Peripheral {self.name!r} has no register {name!r}")
        for r in self.registers:
            if r.name == name:
                return r
        raise KeyError(f"Peripheral {self.name!r} has no register {name!r}; registers are "
                       f"{[r.name for r in self.registers]}")

    def __contains__(self, name):
        key = "path" if isinstance(name, tuple) else "name"
        return any(getattr(r, key) == name for r in self.registers)

    def addr(self, reg):
        """Byte address of register ``reg`` (a name or a path)."""
        return self.base + self[reg].offset

    def array(self, name) -> ArrayDesc:
        for a in self.arrays:
            if a.name == name:
                return a
        raise KeyError(f"Peripheral {self.name!r} has no register array {name!r}; arrays "
                       f"are {[a.name for a in self.arrays]}")


@dataclass(frozen=True)
class MemoryMap:
    """The whole SoPC seen from the host port."""
    name: str
    clock_hz: int
    addr_width: int
    peripherals: tuple
    version: int = 0

    def __getitem__(self, name) -> PeripheralDesc:
        for p in self.peripherals:
            if p.name == name:
                return p
        raise KeyError(f"No peripheral {name!r} in the memory map; peripherals are "
                       f"{[p.name for p in self.peripherals]}")

    def __contains__(self, name):
        return any(p.name == name for p in self.peripherals)

    def check(self):
        """Reject overlapping windows and windows outside the address space."""
        top = 1 << self.addr_width
        spans = sorted((p.base, p.base + p.span, p.name) for p in self.peripherals)
        for b, e, n in spans:
            if e > top:
                raise ValueError(f"Peripheral {n!r} window {b:#x}..{e - 1:#x} is outside the "
                                 f"{self.addr_width}-bit address space")
        for (b0, e0, n0), (b1, e1, n1) in zip(spans, spans[1:]):
            if b1 < e0:
                raise ValueError(f"Peripheral {n1!r} at {b1:#x} overlaps {n0!r} "
                                 f"({b0:#x}..{e0 - 1:#x})")

    def addr(self, periph, reg):
        """Byte address of ``periph.reg``."""
        return self[periph].addr(reg)

    def field(self, periph, reg, field) -> FieldDesc:
        return self[periph][reg].field(field)

    def peripheral_at(self, address):
        """The peripheral whose window holds ``address``, or ``None``."""
        for p in self.peripherals:
            if p.base <= address < p.base + p.span:
                return p
        return None

    def describe_address(self, address):
        """Human-readable ``periph.reg`` (or ``unmapped``) for error messages."""
        p = self.peripheral_at(address)
        if p is None:
            return "unmapped"
        for r in p.registers:
            if p.base + r.offset == address:
                return f"{p.name}.{r.name}"
        return f"{p.name}+{address - p.base:#x}"

    # -- JSON -------------------------------------------------------------------------
    def to_dict(self):
        return {
            "format": FORMAT_VERSION,
            "name": self.name,
            "version": self.version,
            "clock_hz": self.clock_hz,
            "addr_width": self.addr_width,
            "peripherals": [
                {
                    "name": p.name, "kind": p.kind, "base": p.base, "span": p.span,
                    "irq": p.irq, "desc": p.desc, "irq_sink": p.irq_sink,
                    "params": p.params,
                    "arrays": [{"name": a.name, "count": a.count, "stride": a.stride,
                                "offset": a.offset} for a in p.arrays],
                    "pins": [{"name": n, "width": w, "direction": d, "desc": ds}
                             for n, w, d, ds in p.pins],
                    "wires": [{"name": n, "width": w, "direction": d, "desc": ds}
                              for n, w, d, ds in p.wires],
                    "registers": [
                        {
                            "name": r.name, "offset": r.offset, "desc": r.desc,
                            "path": list(r.path), "shadow_of": r.shadow_of,
                            "reset": r.reset,
                            "fields": [
                                {"name": f.name, "shift": f.shift, "width": f.width,
                                 "access": f.access, "reset": f.reset, "desc": f.desc,
                                 "signed": f.signed, "enum": f.enum}
                                for f in r.fields],
                        } for r in p.registers],
                } for p in self.peripherals],
        }

    @classmethod
    def from_dict(cls, d):
        if not isinstance(d, dict) or d.get("format") != FORMAT_VERSION:
            got = d.get("format") if isinstance(d, dict) else type(d).__name__
            raise ValueError(f"Memory map format {got!r} is not supported, expected "
                             f"{FORMAT_VERSION}")
        periphs = []
        for p in d["peripherals"]:
            regs = tuple(
                RegisterDesc(r["name"], r["offset"], r["desc"],
                             tuple(FieldDesc(f["name"], f["shift"], f["width"], f["access"],
                                             f["reset"], f["desc"], f.get("signed", False),
                                             f.get("enum"))
                                   for f in r["fields"]),
                             tuple(r.get("path") or (r["name"],)), r.get("shadow_of"))
                for r in p["registers"])
            periphs.append(PeripheralDesc(
                p["name"], p["kind"], p["base"], p["span"], p["irq"], p["desc"], regs,
                tuple(ArrayDesc(a["name"], a["count"], a["stride"], a["offset"])
                      for a in p.get("arrays", ())),
                tuple((x["name"], x["width"], x["direction"], x.get("desc", ""))
                      for x in p.get("pins", ())),
                tuple((x["name"], x["width"], x["direction"], x.get("desc", ""))
                      for x in p.get("wires", ())),
                dict(p.get("params", {})), bool(p.get("irq_sink", False))))
        return cls(d["name"], d["clock_hz"], d["addr_width"], tuple(periphs),
                   d.get("version", 0))

    @classmethod
    def from_json(cls, text):
        return cls.from_dict(json.loads(text))
