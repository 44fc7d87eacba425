"""The vocabulary of a core description: access actions, fields, registers,
register arrays, event (IRQ) registers, pins, wires and the core itself.

Pure Python, no Amaranth: the RTL (:mod:`hdl.regs`, the cores), the native
golden models (through :mod:`hdl.spec.codegen`), the firmware, the
backends and every export read these objects, so a register, a bit, a pin,
a wire or an IRQ source is declared in exactly one place.

Access actions
--------------
Each access semantics is a small class (after amaranth-soc's ``csr.action``);
the RTL register bank picks its logic by the action's class, the exports its
name and documentation.

====== =========================================================================
R      read-only; the logic drives the value (``reset`` = what it reads after
       reset, e.g. a constant).
RW     read/write storage; the logic reads it and may watch a one-cycle write strobe.
RW1C   status flag: the logic sets bits, software clears them by writing 1;
       a set and a clear at the same edge leave the bit set.
W1S    write-1-to-set: software sets bits by writing 1, the logic clears them.
W      write-only command: a write (its byte lanes enabled) pulses a strobe with
       the written value for one cycle; reads return 0.
====== =========================================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field as dc_field, replace

__all__ = ["Action", "Access", "R", "RW", "RW1C", "W1S", "W", "Field", "Register",
           "RegisterArray", "EventSource", "event_registers", "wide", "Pin", "Wire", "Core", "core",
           "place", "window_addr_width", "DATA_WIDTH"]

DATA_WIDTH = 32


# -- access actions ------------------------------------------------------------------
class Action:
    """Access semantics of a field (singleton instances below: ``Access.R`` ...)."""
    value = "?"
    readable = True
    writable = True
    #: the value is storage software writes (it has a reset value that means something)
    storage = False
    doc = ""

    def __repr__(self):
        return f"Access.{self.value}"

    def __reduce__(self):
        return (Access.parse, (self.value,))


class _R(Action):
    value, writable = "R", False
    doc = "read-only"


class _RW(Action):
    value, storage = "RW", True
    doc = "read/write"


class _RW1C(Action):
    value, storage = "RW1C", True
    doc = "write 1 to clear"


class _W1S(Action):
    value, storage = "W1S", True
    doc = "write 1 to set"


class _W(Action):
    value, readable = "W", False
    doc = "write-only command (reads 0)"


R, RW, RW1C, W1S, W = _R(), _RW(), _RW1C(), _W1S(), _W()


class Access:
    """The access actions by name: ``Access.R``, ``Access.parse("RW1C")``."""
    R, RW, RW1C, W1S, W = R, RW, RW1C, W1S, W
    ALL = (R, RW, RW1C, W1S, W)

    @classmethod
    def parse(cls, value):
        if isinstance(value, Action):
            return value
        for a in cls.ALL:
            if a.value == value:
                return a
        raise ValueError(f"access must be one of {[a.value for a in cls.ALL]}, not {value!r}")


def _check_identifier(kind, name):
    if (not isinstance(name, str) or not name or not name[0].isalpha() or
            not all(c.isalnum() or c == "_" for c in name) or name.lower() != name):
        raise ValueError(f"{kind} name must be a lower-case identifier, not {name!r}")


# -- fields and registers -----------------------------------------------------------------
@dataclass(frozen=True)
class Field:
    """One field of a register.

    Parameters
    ----------
    name : str
        Identifier (lower case, ``[a-z][a-z0-9_]*``).
    width : int
        Width in bits, 1..32.
    access : Action or str
    reset : int
        Value after reset (storage fields), or what a read-only field reads
        after reset (a constant, say).
    desc : str
        One-line description for the reference and ``system.h``.
    shift : int or None
        Bit position of the LSB; ``None`` places it after the previous field.
    signed : bool
        The field holds a two's complement number.
    enum : dict or None
        Named values of the field (``{"x4": 0, "x2": 1}``): typed values for
        drivers, exports and documentation.
    """
    name: str
    width: int
    access: Action
    reset: int = 0
    desc: str = ""
    shift: int | None = None
    signed: bool = False
    enum: dict | None = None

    def __post_init__(self):
        try:
            object.__setattr__(self, "access", Access.parse(self.access))
        except ValueError as e:
            raise ValueError(f"Field {self.name!r}: {e}") from None
        _check_identifier("Field", self.name)
        if isinstance(self.width, bool) or not isinstance(self.width, int) or \
                not 1 <= self.width <= DATA_WIDTH:
            raise ValueError(f"Field {self.name!r}: width must be an integer in 1..32, not "
                             f"{self.width!r}")
        if isinstance(self.reset, bool) or not isinstance(self.reset, int) or \
                not 0 <= self.reset < (1 << self.width):
            raise ValueError(f"Field {self.name!r}: reset value {self.reset!r} does not fit "
                             f"in {self.width} bits")
        if self.enum is not None:
            enum = dict(self.enum)
            for k, v in enum.items():
                _check_identifier(f"Field {self.name!r} enum value", k)
                if not isinstance(v, int) or not 0 <= v < (1 << self.width):
                    raise ValueError(f"Field {self.name!r}: enum value {k}={v!r} does not fit "
                                     f"in {self.width} bits")
            if len(set(enum.values())) != len(enum):
                raise ValueError(f"Field {self.name!r}: enum values {enum!r} are not distinct")
            object.__setattr__(self, "enum", enum)

    @property
    def mask(self):
        """Mask of the field in its register (needs a placed field)."""
        return ((1 << self.width) - 1) << self.shift

    def encode(self, value):
        """A field value (int or enum name) as the bits of the field (unshifted)."""
        if isinstance(value, str):
            if not self.enum or value not in self.enum:
                raise ValueError(f"field {self.name!r} has no value {value!r}; values are "
                                 f"{sorted(self.enum or {})}")
            return self.enum[value]
        return value


@dataclass(frozen=True)
class Register:
    """A 32-bit register: a name, fields (LSB first) and a description.

    ``offset`` is the word offset in the core's window (inside an array: in
    the array element); ``None`` takes the next free word. ``shadow_of``
    names the register whose read latches this one (see :func:`wide`).
    ``path`` is set by placement: ``(name,)`` or ``(array, index, name)``.
    """
    name: str
    desc: str
    fields: tuple
    offset: int | None = None
    shadow_of: str | None = None
    path: tuple = ()

    def __init__(self, name, desc, fields, *, offset=None, shadow_of=None, path=()):
        _check_identifier("Register", name)
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "desc", desc)
        object.__setattr__(self, "fields", tuple(fields))
        object.__setattr__(self, "offset", offset)
        object.__setattr__(self, "shadow_of", shadow_of)
        object.__setattr__(self, "path", tuple(path) or (name,))
        if not self.fields:
            raise ValueError(f"Register {name!r} has no fields")
        for f in self.fields:
            if not isinstance(f, Field):
                raise TypeError(f"Register {name!r}: fields must be Field objects, not {f!r}")
        if offset is not None and (isinstance(offset, bool) or not isinstance(offset, int)
                                   or offset < 0):
            raise ValueError(f"Register {name!r}: offset must be a non-negative word index, "
                             f"not {offset!r}")

    @property
    def reset(self):
        return sum(f.reset << f.shift for f in self.fields)

    def field(self, name) -> Field:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"Register {self.name!r} has no field {name!r}; fields are "
                       f"{[f.name for f in self.fields]}")

    def __getitem__(self, name) -> Field:
        return self.field(name)


@dataclass(frozen=True)
class RegisterArray:
    """``count`` copies of a group of registers, ``stride`` words apart.

    The element's registers carry offsets relative to the element's start;
    element ``i`` starts at word ``base + i * stride``. Placement flattens
    the array into registers named ``<name><i>_<reg>`` (``<name><i>`` for a
    one-register array made with ``register=``) whose ``path`` is
    ``(name, i, reg)`` (``(name, i)``).
    """
    name: str
    count: int
    stride: int
    registers: tuple = ()
    base: int | None = None
    desc: str = ""
    register: Register | None = None

    def __post_init__(self):
        _check_identifier("RegisterArray", self.name)
        if isinstance(self.count, bool) or not isinstance(self.count, int) or self.count < 1:
            raise ValueError(f"RegisterArray {self.name!r}: count must be an integer >= 1, "
                             f"not {self.count!r}")
        if isinstance(self.stride, bool) or not isinstance(self.stride, int) or self.stride < 1:
            raise ValueError(f"RegisterArray {self.name!r}: stride must be an integer >= 1, "
                             f"not {self.stride!r}")
        if (self.register is None) == (not self.registers):
            raise ValueError(f"RegisterArray {self.name!r}: give either registers= or "
                             f"register=, not both or neither")
        object.__setattr__(self, "registers", tuple(self.registers))

    @property
    def members(self):
        return (self.register,) if self.register is not None else self.registers

    def element(self, i):
        """The registers of element ``i``, named and offset as placed (offset relative
        to the element start; the placement adds the element base)."""
        out = []
        next_free = 0
        for r in self.members:
            off = r.offset if r.offset is not None else next_free
            next_free = off + 1
            if self.register is not None:
                name, path = f"{self.name}{i}", (self.name, i)
            else:
                name, path = f"{self.name}{i}_{r.name}", (self.name, i, r.name)
            shadow = (f"{self.name}{i}_{r.shadow_of}" if r.shadow_of else None)
            out.append(Register(name, r.desc.replace("{i}", str(i)), r.fields, offset=off,
                                shadow_of=shadow, path=path))
        return out


def wide(name, desc, width, *, field_desc="", signed=False):
    """Registers ``<name>_lo`` and ``<name>_hi`` for a read-only value of
    ``width`` (33..64) bits, read coherently low word first: reading ``_lo``
    latches the upper word into a shadow, which ``_hi`` returns."""
    if not 32 < width <= 64:
        raise ValueError(f"Wide value {name!r}: width must be in 33..64, not {width!r}")
    return [
        Register(f"{name}_lo", f"{desc} (bits 31:0; reading latches the high word)",
                 [Field("value", 32, R, desc=field_desc or desc)]),
        Register(f"{name}_hi", f"{desc} (bits {width - 1}:32, as latched by the read "
                 f"of {name}_lo)",
                 [Field("value", width - 32, R, desc=field_desc or desc, signed=signed)],
                 shadow_of=f"{name}_lo"),
    ]


# -- events: the one IRQ register helper ------------------------------------------------
@dataclass(frozen=True)
class EventSource:
    """One interrupt source of a core: a flag the logic sets on an event."""
    name: str
    desc: str

    def __post_init__(self):
        _check_identifier("EventSource", self.name)


def event_registers(sources, *, prefix="", offsets=(None, None, None), what=""):
    """The event registers every core uses for its interrupt sources (after
    LiteX's ``EventManager``): ``<prefix>flags`` (RW1C, set by the logic),
    ``<prefix>irq_en`` (RW) and ``<prefix>irq_force`` (W, write 1 to set a flag);
    bit ``i`` is ``sources[i]`` in all three. The core's irq is
    ``(flags & irq_en) != 0``."""
    sources = tuple(sources)
    if not sources or len(sources) > DATA_WIDTH:
        raise ValueError(f"event_registers: 1..32 sources, not {len(sources)}")
    what = f"{what}: " if what else ""

    def fields(access, verb):
        return [Field(s.name, 1, access, desc=f"{verb}: {s.desc}", shift=i)
                for i, s in enumerate(sources)]
    return [
        Register(f"{prefix}flags", f"{what}interrupt flags (write 1 to clear)",
                 fields(RW1C, "flag"), offset=offsets[0]),
        Register(f"{prefix}irq_en", f"{what}interrupt enables", fields(RW, "enable"),
                 offset=offsets[1]),
        Register(f"{prefix}irq_force", f"{what}force interrupt flags",
                 fields(W, "write 1 to set"), offset=offsets[2]),
    ]


# -- pins and wires ------------------------------------------------------------------------
@dataclass(frozen=True)
class Pin:
    """A board pin (vector) of a core; named ``<core>__<name>`` at the SoPC's ports."""
    name: str
    width: int
    direction: str          # "in" (into the FPGA) or "out"
    desc: str = ""

    def __post_init__(self):
        _check_identifier("Pin", self.name)
        if self.direction not in ("in", "out"):
            raise ValueError(f"Pin {self.name!r}: direction must be 'in' or 'out', not "
                             f"{self.direction!r}")
        if not isinstance(self.width, int) or not 1 <= self.width <= 32:
            raise ValueError(f"Pin {self.name!r}: width must be 1..32, not {self.width!r}")


@dataclass(frozen=True)
class Wire:
    """An on-chip signal of a core to or from another core (``direction`` "out":
    the core drives it; "in": the core takes it)."""
    name: str
    width: int
    direction: str
    desc: str = ""

    def __post_init__(self):
        _check_identifier("Wire", self.name)
        if self.direction not in ("in", "out"):
            raise ValueError(f"Wire {self.name!r}: direction must be 'in' or 'out', not "
                             f"{self.direction!r}")


# -- the core ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Core:
    """Everything the rest of the system knows of one IP core, without Signals.

    Attributes
    ----------
    kind : str
        The core's type (``"qep"``); the RTL and model registries are keyed by it.
    desc : str
    params : dict
        Construction parameters (shared by the RTL and the models).
    registers : tuple of Register
        Placed: word offsets and field shifts assigned, arrays flattened.
    arrays : dict
        Array name -> (count, stride in words, base word) of the arrays placed.
    pins, wires : tuple
    irq : bool
        The core has an interrupt output.
    irq_sink : bool
        The core is the interrupt controller: the SoPC gathers every core's
        irq into its ``irq_in`` vector and its own irq goes to the CPU.
    events : tuple of EventSource
        Sources of the core's event registers (if it uses them).
    min_addr_width : int
        Word-address bits the window keeps at least (room for growth).
    clock : str
        Clock assumptions, for the documentation.
    """
    kind: str
    desc: str
    params: dict
    registers: tuple
    arrays: dict = dc_field(default_factory=dict)
    pins: tuple = ()
    wires: tuple = ()
    irq: bool = False
    irq_sink: bool = False
    events: tuple = ()
    min_addr_width: int = 0
    clock: str = ""

    @property
    def addr_width(self):
        return window_addr_width(self.registers, self.min_addr_width)

    @property
    def span(self):
        """Window size in bytes."""
        return 4 << self.addr_width

    def register(self, name) -> Register:
        for r in self.registers:
            if r.name == name:
                return r
        raise KeyError(f"Core {self.kind!r} has no register {name!r}; registers are "
                       f"{[r.name for r in self.registers]}")

    def pin(self, name) -> Pin:
        for p in self.pins:
            if p.name == name:
                return p
        raise KeyError(f"Core {self.kind!r} has no pin {name!r}; pins are "
                       f"{[p.name for p in self.pins]}")

    def wire(self, name) -> Wire:
        for w in self.wires:
            if w.name == name:
                return w
        raise KeyError(f"Core {self.kind!r} has no wire {name!r}; wires are "
                       f"{[w.name for w in self.wires]}")


def core(kind, desc, params, items, **kw) -> Core:
    """Build a :class:`Core`, placing ``items`` (registers and register arrays)."""
    regs, arrays = place(kind, items)
    return Core(kind, desc, dict(params), tuple(regs), arrays, **kw)


def place(pname, items):
    """Assign word offsets and field shifts, flatten arrays, reject every collision.

    Items are placed in order: a register without an offset takes the next
    free word after the previous item, an array without a base starts there.
    Returns ``(registers sorted by offset, arrays)``; errors name the values.
    """
    placed = []
    used = {}
    names = set()
    arrays = {}
    next_free = 0

    def put(reg, offset):
        nonlocal next_free
        if reg.name in names:
            raise ValueError(f"Peripheral {pname!r}: duplicate register name {reg.name!r}")
        names.add(reg.name)
        if offset in used:
            raise ValueError(f"Peripheral {pname!r}: register {reg.name!r} at word "
                             f"offset {offset} overlaps register {used[offset]!r}")
        used[offset] = reg.name
        next_free = offset + 1
        placed.append(Register(reg.name, reg.desc, _place_fields(pname, reg), offset=offset,
                               shadow_of=reg.shadow_of, path=reg.path))

    for item in items:
        if isinstance(item, RegisterArray):
            base = item.base if item.base is not None else next_free
            elements = [item.element(i) for i in range(item.count)]
            span = max(r.offset for r in elements[0]) + 1
            if span > item.stride:
                raise ValueError(f"Peripheral {pname!r}: array {item.name!r} element spans "
                                 f"{span} words, more than its stride {item.stride}")
            if item.name in arrays:
                raise ValueError(f"Peripheral {pname!r}: duplicate array name {item.name!r}")
            arrays[item.name] = (item.count, item.stride, base)
            for i, regs in enumerate(elements):
                for r in regs:
                    put(r, base + i * item.stride + r.offset)
            next_free = base + item.count * item.stride
        elif isinstance(item, Register):
            offset = item.offset
            if offset is None:
                offset = next_free
                while offset in used:
                    offset += 1
            put(item, offset)
        else:
            raise TypeError(f"Peripheral {pname!r}: expected Register or RegisterArray, not "
                            f"{item!r}")
    for reg in placed:
        if reg.shadow_of is not None and reg.shadow_of not in names:
            raise ValueError(f"Peripheral {pname!r}: register {reg.name!r} is a shadow of "
                             f"unknown register {reg.shadow_of!r}")
    return sorted(placed, key=lambda r: r.offset), arrays


def window_addr_width(registers, min_addr_width=0):
    """Word-address bits of the window holding placed ``registers`` (at least 1,
    at least ``min_addr_width``)."""
    n_words = max(r.offset for r in registers) + 1
    return max(min_addr_width, (n_words - 1).bit_length(), 1)


def _place_fields(pname, reg):
    shift = 0
    fields = []
    fnames = set()
    occupied = 0
    for f in reg.fields:
        if f.name in fnames:
            raise ValueError(f"Register {pname}.{reg.name}: duplicate field name {f.name!r}")
        fnames.add(f.name)
        s = f.shift if f.shift is not None else shift
        if s < 0 or s + f.width > DATA_WIDTH:
            raise ValueError(f"Register {pname}.{reg.name}: field {f.name!r} "
                             f"(bits {s + f.width - 1}:{s}) overflows the "
                             f"{DATA_WIDTH}-bit register")
        mask = ((1 << f.width) - 1) << s
        if occupied & mask:
            raise ValueError(f"Register {pname}.{reg.name}: field {f.name!r} "
                             f"(bits {s + f.width - 1}:{s}) overlaps another field")
        occupied |= mask
        fields.append(replace(f, shift=s))
        shift = s + f.width
    return fields
