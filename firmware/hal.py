"""Hardware abstraction layer: 32-bit register access over the SoPC's bus.

Modelled on the Nios II HAL's ``io.h``::

    IORD(BASE, REGNUM)            IOWR(BASE, REGNUM, DATA)        # REGNUM x 4 bytes
    IORD_32DIRECT(BASE, OFFSET)   IOWR_32DIRECT(BASE, OFFSET, DATA)

The bus is anything with ``read32(address) -> (data, response)`` and
``write32(address, data, byteenable) -> response`` — a co-simulation
backend, or a serial link to a board. Addresses, fields and enums come from
the Signal-free register description only (:class:`hdl.spec.memmap.MemoryMap`,
e.g. ``hdl.spec.soc.memory_map(config)``). A transfer that ends with an
Avalon ``response`` other than OKAY raises :class:`BusError` naming the
address and what lives there.

Register objects
----------------
Drivers do not pass register names around: :meth:`HAL.regs` hands them the
registers of a peripheral as objects, built once from the memory map (after
Glasgow's applets, which get their registers handed over by the assembly)::

    qep = hal.regs("qep")
    qep.snapshot.write_fields(latch=1)
    qep.ch[1].pos.read()                       # array element, member register
    qep.ch[0].ctrl.write_fields(mode="x4", filt=2)   # enum names where the field has one
    len(qep.ch)                                # channels, from the array description
    dac = hal.regs("dac")
    dac.ch[2].write(0xFED4)                    # one-register array: the element is the register

Each :class:`Register` carries its precomputed byte address and its field
descriptions. Its methods check their arguments; the hot paths of the
drivers instead call :meth:`HAL.read_at` / :meth:`HAL.write_at` with an
address taken from a register once, which is what ``IORD(BASE, REG)`` in a
C driver compiles to: no name is looked up per access.
"""

from __future__ import annotations

from typing import Protocol

from hdl.spec.memmap import MemoryMap

__all__ = ["Bus", "BusError", "HAL", "Register", "RegisterGroup", "RegisterArray",
           "PeripheralRegs", "OKAY", "SLVERR", "DECODEERROR"]

OKAY, SLVERR, DECODEERROR = 0, 2, 3
_RESPONSE_NAMES = {0: "OKAY", 1: "RESERVED", 2: "SLVERR", 3: "DECODEERROR"}
_WORD = 0xFFFF_FFFF


class Bus(Protocol):
    def read32(self, address: int) -> tuple[int, int]: ...
    def write32(self, address: int, data: int, byteenable: int = 0xF) -> int: ...


class BusError(RuntimeError):
    """A bus transfer completed with an error response."""

    def __init__(self, op, address, response, where="unmapped"):
        self.op = op
        self.address = address
        self.response = response
        self.where = where
        super().__init__(f"bus {op} at {address:#06x} ({where}) answered "
                         f"{_RESPONSE_NAMES.get(response, response)}")


def _check_word(what, data):
    """``data`` as the unsigned 32-bit word a write sends (negative ints two's
    complement), or ``ValueError`` naming it."""
    if not isinstance(data, int) or not -(1 << 31) <= data < (1 << 32):
        raise ValueError(f"{what}: data {data!r} does not fit in 32 bits")
    return data & _WORD


def _bus_method(bus, name):
    """``bus.<name>``, or a function that says the bus has none when called (a HAL
    may be built over a platform that never makes a transfer)."""
    fn = getattr(bus, name, None)
    if callable(fn):
        return fn

    def missing(*args):
        raise TypeError(f"bus {bus!r} has no {name}() method")
    return missing


class Register:
    """One register of a peripheral: its byte address and its fields.

    Attributes
    ----------
    address : int
        Byte address on the host port (base + offset).
    name : str
        Flat name in the memory map (``"ch0_pos"``).
    path : tuple
        ``(name,)``, ``(array, index)`` or ``(array, index, member)``.
    desc : hdl.spec.memmap.RegisterDesc
    fields : tuple of hdl.spec.memmap.FieldDesc
    """

    __slots__ = ("_hal", "_where", "_limits", "address", "name", "path", "desc", "fields")

    def __init__(self, hal, periph, desc):
        self._hal = hal
        self._where = f"{periph.name}.{desc.name}"
        self.address = periph.base + desc.offset
        self.name = desc.name
        self.path = tuple(desc.path) or (desc.name,)
        self.desc = desc
        self.fields = tuple(desc.fields)
        # (field, lo, hi) of every field, for pack()
        self._limits = tuple(
            (f, -(1 << (f.width - 1)) if f.signed else 0,
             (1 << (f.width - 1)) - 1 if f.signed else (1 << f.width) - 1) for f in self.fields)

    def __repr__(self):
        return f"<Register {self._where} at {self.address:#06x}>"

    def field(self, name):
        """The :class:`~hdl.spec.memmap.FieldDesc` called ``name`` (``KeyError`` naming
        the fields if there is none)."""
        return self.desc.field(name)

    # -- access ---------------------------------------------------------------------
    def read(self) -> int:
        """Read the whole register (one bus read)."""
        return self._hal.read_at(self.address)

    def write(self, value: int) -> None:
        """Write the whole register (one bus write); negative values are written in
        two's complement."""
        self._hal.write_at(self.address, _check_word(f"write to {self._where}", value))

    def read_fields(self) -> dict:
        """Read the register and split it into its fields (:meth:`unpack`)."""
        return self.unpack(self.read())

    def write_fields(self, **values) -> None:
        """Write the register built with :meth:`pack` (one bus write)."""
        self._hal.write_at(self.address, self.pack(**values))

    # -- values ---------------------------------------------------------------------
    def unpack(self, word: int) -> dict:
        """``{field: value}`` of register value ``word`` (signed fields sign-extended,
        enum fields as their integer)."""
        return {f.name: f.get(word) for f in self.fields}

    def pack(self, **values) -> int:
        """A register value from field values; unnamed fields take their reset value.

        A value is an int (or bool), or one of the field's enum names. Raises
        ``ValueError`` for unknown fields, unknown names and values that do not fit.
        """
        names = [f.name for f in self.fields]
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise ValueError(f"{self._where} has no field(s) {unknown}; fields are "
                             f"{sorted(names)}")
        word = 0
        for f, lo, hi in self._limits:
            v = values.get(f.name, f.reset)
            if isinstance(v, str):
                if not f.enum or v not in f.enum:
                    raise ValueError(f"{self._where}.{f.name} = {v!r}: expected an integer"
                                     + (f" or one of {sorted(f.enum)}" if f.enum else ""))
                v = f.enum[v]
            elif not isinstance(v, int):
                raise ValueError(f"{self._where}.{f.name} = {v!r}: expected an integer")
            v = int(v)
            if not lo <= v <= hi:
                raise ValueError(f"{self._where}.{f.name} = {v!r} does not fit in "
                                 f"{f.width} bits ({lo}..{hi})")
            word |= (v & ((1 << f.width) - 1)) << f.shift
        return word


class RegisterGroup:
    """One element of a register array with several members: the members are
    attributes (``qep.ch[0].pos``)."""

    def __init__(self, array, index):
        self._array = array
        self._index = index

    def __repr__(self):
        return f"<RegisterGroup {self._array}[{self._index}]>"

    def __iter__(self):
        return iter(v for k, v in vars(self).items() if not k.startswith("_"))


class RegisterArray(tuple):
    """The elements of a register array, indexed by element number.

    Attributes
    ----------
    desc : hdl.spec.memmap.ArrayDesc
        ``name``, ``count``, ``stride`` (bytes), ``offset`` (bytes).
    """

    def __new__(cls, desc, elements):
        self = super().__new__(cls, elements)
        self.desc = desc
        return self

    def __repr__(self):
        return f"<RegisterArray {self.desc.name}[{len(self)}]>"


class PeripheralRegs:
    """The registers of one peripheral as objects (see the module docstring).

    A plain register is an attribute (``regs.snapshot``); an array is a
    :class:`RegisterArray` attribute (``regs.ch``). ``regs["ch0_pos"]`` and
    ``regs[("ch", 0, "pos")]`` look a register up by flat name or by path;
    iterating gives every register in address order. The description is
    ``regs._desc`` (register names are lower-case identifiers, so they never
    collide with the underscored attributes).
    """

    def __init__(self, hal, desc):
        self._desc = desc
        self._by_name = {}
        self._by_path = {}
        elements = {a.name: {} for a in desc.arrays}
        for rd in desc.registers:
            if rd.offset % 4 or not 0 <= rd.offset < desc.span:
                raise ValueError(f"register {desc.name}.{rd.name} at offset {rd.offset:#x} "
                                 f"is not a 32-bit word of the {desc.span}-byte window")
            reg = Register(hal, desc, rd)
            self._by_name[reg.name] = reg
            self._by_path[reg.path] = reg
            if len(reg.path) == 1:
                if reg.name in elements:
                    raise ValueError(f"register {desc.name}.{reg.name} has the name of a "
                                     f"register array")
                setattr(self, reg.name, reg)
                continue
            array, index = reg.path[0], reg.path[1]
            if array not in elements:
                raise ValueError(f"register {desc.name}.{reg.name}: path {reg.path!r} names "
                                 f"no register array of {desc.name!r}")
            if len(reg.path) == 2:
                elements[array][index] = reg
            else:
                group = elements[array].setdefault(index, RegisterGroup(array, index))
                setattr(group, reg.path[2], reg)
        for a in desc.arrays:
            got = elements[a.name]
            if sorted(got) != list(range(a.count)):
                raise ValueError(f"register array {desc.name}.{a.name}: elements "
                                 f"{sorted(got)}, expected 0..{a.count - 1}")
            setattr(self, a.name, RegisterArray(a, [got[i] for i in range(a.count)]))

    def __repr__(self):
        return f"<PeripheralRegs {self._desc.name!r} at {self._desc.base:#06x}>"

    def __getitem__(self, key) -> Register:
        try:
            return (self._by_path if isinstance(key, tuple) else self._by_name)[key]
        except KeyError:
            raise KeyError(f"Peripheral {self._desc.name!r} has no register {key!r}; "
                           f"registers are {list(self._by_name)}") from None

    def __contains__(self, key):
        return key in (self._by_path if isinstance(key, tuple) else self._by_name)

    def __iter__(self):
        return iter(sorted(self._by_name.values(), key=lambda r: r.address))


class HAL:
    """Register access for the firmware.

    Parameters
    ----------
    bus : Bus
        Fixed for the HAL's life (its ``read32``/``write32`` are bound once).
    memory_map : hdl.spec.memmap.MemoryMap
        The register description the firmware is built for.

    Attributes
    ----------
    reads, writes : int
        Bus transfers made so far.
    """

    def __init__(self, bus: Bus, memory_map: MemoryMap):
        if not isinstance(memory_map, MemoryMap):
            raise TypeError(f"memory_map {memory_map!r}, expected a hdl.spec.memmap.MemoryMap "
                            f"(hdl.spec.soc.memory_map(config))")
        self.bus = bus
        self.mm = memory_map
        self.reads = 0
        self.writes = 0
        # bound once: every access calls them directly
        self._read32 = _bus_method(bus, "read32")
        self._write32 = _bus_method(bus, "write32")
        # optional: the bus makes a sequence of transfers in one call (the
        # co-simulation engine), else read_many / write_many loop here
        many = getattr(bus, "read32_many", None), getattr(bus, "write32_many", None)
        self._read_many, self._write_many = (many if all(callable(f) for f in many)
                                             else (None, None))
        self._regs = {}

    # -- the access every path ends in ---------------------------------------------
    def read_at(self, address: int) -> int:
        """One bus read at ``address``, a register address the caller took from the
        memory map (aligned; not checked again)."""
        data, resp = self._read32(address)
        self.reads += 1
        if resp:
            raise BusError("read", address, resp, self.mm.describe_address(address))
        return data

    def write_at(self, address: int, word: int, byteenable: int = 0xF) -> None:
        """One bus write of ``word`` (0..2**32-1) at ``address``, a register address
        the caller took from the memory map (none of them checked again)."""
        resp = self._write32(address, word, byteenable)
        self.writes += 1
        if resp:
            raise BusError("write", address, resp, self.mm.describe_address(address))

    def read_many(self, addresses) -> list:
        """:meth:`read_at` of each address of the tuple ``addresses`` in turn
        (the same transfers, in one call when the bus offers ``read32_many``);
        the data words, or :class:`BusError` at the first error response."""
        fast = self._read_many
        if fast is None:
            rd = self.read_at
            return [rd(a) for a in addresses]
        data, resp = fast(addresses)
        self.reads += len(data)
        if resp:
            a = addresses[len(data) - 1]
            raise BusError("read", a, resp, self.mm.describe_address(a))
        return data

    def write_many(self, addresses, words) -> None:
        """:meth:`write_at` (all bytes) of each word to its address in turn (the
        same transfers, in one call when the bus offers ``write32_many``);
        :class:`BusError` at the first error response."""
        fast = self._write_many
        if fast is None:
            wr = self.write_at
            for a, w in zip(addresses, words):
                wr(a, w)
            return
        done, resp = fast(addresses, words)
        self.writes += done
        if resp:
            a = addresses[done - 1]
            raise BusError("write", a, resp, self.mm.describe_address(a))

    # -- register objects ---------------------------------------------------------------
    def regs(self, periph: str) -> PeripheralRegs:
        """The registers of peripheral ``periph`` as objects (built once per HAL)."""
        r = self._regs.get(periph)
        if r is None:
            r = self._regs[periph] = PeripheralRegs(self, self.mm[periph])
        return r

    # -- Nios II io.h ---------------------------------------------------------
    def IORD_32DIRECT(self, base: int, offset: int) -> int:
        address = base + offset
        if address % 4:
            raise ValueError(f"IORD_32DIRECT: address {address:#x} is not 32-bit aligned")
        return self.read_at(address)

    def IOWR_32DIRECT(self, base: int, offset: int, data: int, byteenable: int = 0xF) -> None:
        address = base + offset
        if address % 4:
            raise ValueError(f"IOWR_32DIRECT: address {address:#x} is not 32-bit aligned")
        word = _check_word("IOWR_32DIRECT", data)
        if not isinstance(byteenable, int) or not 0 < byteenable <= 0xF:
            raise ValueError(f"IOWR_32DIRECT: byteenable {byteenable!r} must be in 0x1..0xF")
        self.write_at(address, word, byteenable)

    def IORD(self, base: int, regnum: int) -> int:
        return self.IORD_32DIRECT(base, regnum * 4)

    def IOWR(self, base: int, regnum: int, data: int) -> None:
        self.IOWR_32DIRECT(base, regnum * 4, data)

    # -- by name (tools, tests, start-up code) -----------------------------------------
    def addr(self, periph: str, reg: str) -> int:
        return self.mm.addr(periph, reg)

    def read(self, periph: str, reg: str) -> int:
        """Read register ``periph.reg``."""
        return self.regs(periph)[reg].read()

    def write(self, periph: str, reg: str, value: int) -> None:
        """Write the whole register ``periph.reg``."""
        self.regs(periph)[reg].write(value)

    def fields(self, periph: str, reg: str, value: int) -> dict:
        """Split a register value into its fields (signed fields sign-extended)."""
        return self.regs(periph)[reg].unpack(value)

    def read_fields(self, periph: str, reg: str) -> dict:
        return self.regs(periph)[reg].read_fields()

    def pack(self, periph: str, reg: str, **values) -> int:
        """Build a register value from field values (:meth:`Register.pack`)."""
        return self.regs(periph)[reg].pack(**values)

    def write_fields(self, periph: str, reg: str, **values) -> None:
        """Write register ``periph.reg`` built with :meth:`pack`."""
        self.regs(periph)[reg].write_fields(**values)

    def mask(self, periph: str, reg: str, field: str) -> int:
        return self.mm.field(periph, reg, field).mask
