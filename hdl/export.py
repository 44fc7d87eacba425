"""Everything generated from the memory map, as free functions (after LiteX's
``export.py``).

=================  ==============================================================
:func:`system_h`   Nios II BSP-style header: ``X_BASE``/``X_SPAN``/``X_IRQ`` and,
                   in the style of Altera's ``*_regs.h``, per register
                   ``<P>_<R>_REG``, ``IOADDR_``/``IORD_``/``IOWR_<P>_<R>``,
                   ``<P>_<R>_<F>_MSK`` / ``_OFST`` (bit offset), enum values
:func:`to_json`    the memory map as JSON (:meth:`MemoryMap.to_dict`)
:func:`markdown`   the register reference
:func:`svd`        CMSIS-SVD 1.3 (device, peripherals, clusters/register arrays)
:func:`systemrdl`  SystemRDL 2.0: one ``addrmap`` per core kind and the SoPC's
:func:`hw_tcl`     Platform Designer ``_hw.tcl`` of one core's generated Verilog
=================  ==============================================================

Every function is deterministic: no timestamps, no machine paths, stable order.
Only the data model (:mod:`hdl.spec`) is read; nothing here needs Amaranth.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

from .spec.base import DATA_WIDTH
from .spec.memmap import MemoryMap

__all__ = ["system_h", "to_json", "markdown", "svd", "systemrdl", "hw_tcl",
           "ACCESS_DOC", "AVALON_TIMING"]

#: What each access action means, for the documents.
ACCESS_DOC = {"R": "read-only", "RW": "read/write", "RW1C": "write 1 to clear",
              "W1S": "write 1 to set", "W": "write-only command (reads 0)"}

#: The bus timing of every core's agent port, as the register bank implements it
#: (:mod:`hdl.regs`): word addresses, ``waitrequest`` held in the first cycle of
#: every transfer (so one wait state, read and write: ``readWaitTime`` and
#: ``writeWaitTime`` 1 describe the same timing to a host that ignores
#: ``waitrequest``), registered ``readdata`` and the read's ``response`` valid
#: when it falls, no read pipelining (``readLatency`` 0); a write's
#: ``response`` with ``writeresponsevalid`` in the cycle after it completed
#: (at most one write response pending).
AVALON_TIMING = {"addressUnits": "WORDS", "readLatency": 0, "transfer_cycles": 2,
                 "readWaitTime": 1, "writeWaitTime": 1, "setupTime": 0, "holdTime": 0,
                 "maximumPendingReadTransactions": 0, "maximumPendingWriteTransactions": 1}


def _groups(p):
    """The peripheral's registers as ``[("reg", RegisterDesc) | ("array", ArrayDesc,
    [(member name, RegisterDesc of element 0, offset in the element)])]`` in
    address order; array elements other than 0 are covered by their array."""
    arrays = {a.name: a for a in p.arrays}
    out, seen = [], set()
    for r in p.registers:
        if len(r.path) == 1:
            out.append(("reg", r))
            continue
        name, index = r.path[0], r.path[1]
        a = arrays[name]
        if name not in seen:
            seen.add(name)
            members = [(x.path[2] if len(x.path) == 3 else None, x,
                        x.offset - a.offset)
                       for x in p.registers if x.path[:2] == (name, 0)]
            out.append(("array", a, members))
        if index != 0:
            base = p[(name, 0) + r.path[2:]]
            if (r.offset - base.offset != index * a.stride or r.fields != base.fields):
                raise ValueError(f"{p.name}.{r.name}: array element {index} is not element "
                                 f"0 moved by {index} x {a.stride} bytes")
    return out


def _element_desc(p, a, r):
    """The description of array ``a``'s member ``r`` (element 0) for every element:
    the element index, where the element descriptions differ, becomes ``i``."""
    if a.count < 2:
        return r.desc
    other = p[(a.name, 1) + r.path[2:]].desc
    if other == r.desc:
        return r.desc
    n = 0
    while r.desc[n] == other[n]:
        n += 1
    m = 0
    while r.desc[-1 - m] == other[-1 - m]:
        m += 1
    return r.desc[:n] + "i" + r.desc[len(r.desc) - m:]


def _access_of(r):
    acc = {f.access for f in r.fields}
    if len(acc) == 1:
        return acc.pop()
    readable = any(a != "W" for a in acc)
    writable = any(a != "R" for a in acc)
    return "RW" if readable and writable else ("R" if readable else "W")


# -- system.h ------------------------------------------------------------------------
def _c_check(names):
    seen = set()
    for n in names:
        if n in seen:
            raise ValueError(f"system.h: macro {n!r} would be defined twice")
        seen.add(n)


def system_h(mm: MemoryMap) -> str:
    """The Nios II BSP-style ``system.h`` of ``mm``.

    Per peripheral ``P``: ``P_BASE``, ``P_SPAN``, ``P_IRQ``, ``P_TYPE`` and its
    parameters. Per register ``R`` (Altera ``altera_avalon_*_regs.h`` style):
    ``P_R_REG`` (word number, for ``IORD(base, REGNUM)``), ``IOADDR_P_R(base)``,
    ``IORD_P_R(base)``, ``IOWR_P_R(base, data)``, ``P_R_RESET``; per field ``F``
    ``P_R_F_MSK`` (mask in place) and ``P_R_F_OFST`` (bit offset), and
    ``P_R_F_<VALUE>`` for its named values (unshifted). A register array
    ``A`` gives ``P_A_COUNT``, ``P_A_STRIDE`` (bytes) and the same macros
    taking the element index: ``P_A_M_REG(i)``, ``IORD_P_A_M(base, i)``.

    ``<io.h>`` is included on a Nios II (``__nios2__``) or when
    ``OMNISOPC_USE_IO_H`` is defined; otherwise plain volatile 32-bit
    accesses stand in for ``IORD``/``IOWR``.
    """
    guard = f"{mm.name.upper()}_SYSTEM_H"
    out = [
        f"/* {mm.name} system.h: generated by omnisopc from the core descriptions "
        f"(hdl/spec). Do not edit. */",
        f"#ifndef {guard}", f"#define {guard}", "",
        "#if defined(__nios2__) || defined(OMNISOPC_USE_IO_H)",
        "#include <io.h>",
        "#endif",
        "#ifndef __IO_CALC_ADDRESS_NATIVE",
        "#define __IO_CALC_ADDRESS_NATIVE(BASE, REGNUM) \\",
        "  ((void *)(((unsigned char *)(BASE)) + ((REGNUM) * 4)))",
        "#endif",
        "#ifndef IORD",
        "#define IORD(BASE, REGNUM) \\",
        "  (*(volatile unsigned int *)__IO_CALC_ADDRESS_NATIVE((BASE), (REGNUM)))",
        "#endif",
        "#ifndef IOWR",
        "#define IOWR(BASE, REGNUM, DATA) \\",
        "  (*(volatile unsigned int *)__IO_CALC_ADDRESS_NATIVE((BASE), (REGNUM)) = (DATA))",
        "#endif", "",
        f"#define ALT_CPU_FREQ {mm.clock_hz}u",
        f"#define SYSTEM_CLOCK_HZ {mm.clock_hz}u",
        f"#define {mm.name.upper()}_VERSION 0x{mm.version:06x}u", "",
    ]
    names = []

    def define(name, value, comment=""):
        names.append(name.split("(")[0])
        out.append(f"#define {name} {value}" + (f"  /* {comment} */" if comment else ""))

    def register(P, key, r, regnum, idx, desc):
        PR = f"{P}_{key}"
        args, call = ("(i)", "(base, i)") if idx else ("", "(base)")
        wargs = "(base, i, data)" if idx else "(base, data)"
        reg = f"{PR}_REG{args}"
        define(reg, regnum, desc)
        define(f"IOADDR_{PR}{call}", f"__IO_CALC_ADDRESS_NATIVE(base, {PR}_REG{args})")
        define(f"IORD_{PR}{call}", f"IORD(base, {PR}_REG{args})")
        define(f"IOWR_{PR}{wargs}", f"IOWR(base, {PR}_REG{args}, data)")
        define(f"{PR}_RESET", f"0x{r.reset:08x}u")
        for f in r.fields:
            F = f"{PR}_{f.name.upper()}"
            sign = ", signed" if f.signed else ""
            define(f"{F}_MSK", f"(0x{f.mask:08x}u)", f"{f.access}{sign}: {f.desc}")
            define(f"{F}_OFST", f"({f.shift})")
            for en, ev in (f.enum or {}).items():
                define(f"{F}_{en.upper()}", f"({ev})")

    for p in mm.peripherals:
        P = p.name.upper()
        out.append(f"/* {p.name}: {p.desc} */")
        define(f"{P}_BASE", f"0x{p.base:08x}u")
        define(f"{P}_SPAN", f"{p.span}u")
        if p.irq is not None:
            define(f"{P}_IRQ", f"{p.irq}")
        define(f"{P}_TYPE", f'"{p.kind}"')
        for k, v in sorted(p.params.items()):
            define(f"{P}_PARAM_{k.upper()}", f"{int(v)}")
        for g in _groups(p):
            if g[0] == "reg":
                r = g[1]
                register(P, r.name.upper(), r, r.offset // 4, False, r.desc)
                continue
            _, a, members = g
            A = f"{P}_{a.name.upper()}"
            define(f"{A}_COUNT", f"{a.count}", f"register array {a.name}")
            define(f"{A}_STRIDE", f"{a.stride}u", "bytes between elements")
            for member, r, off in members:
                key = a.name.upper() + (f"_{member.upper()}" if member else "")
                regnum = f"({(a.offset + off) // 4} + (i) * {a.stride // 4})"
                register(P, key, r, regnum, True, _element_desc(p, a, r))
        out.append("")
    _c_check(names)
    out += [f"#endif /* {guard} */", ""]
    return "\n".join(out)


# -- JSON and the reference ---------------------------------------------------------------
def to_json(mm: MemoryMap) -> str:
    """The memory map as JSON (the format :meth:`MemoryMap.from_json` reads)."""
    return json.dumps(mm.to_dict(), indent=2, sort_keys=False) + "\n"


def markdown(mm: MemoryMap) -> str:
    """The register reference: one table per peripheral, one bitfield table per
    register. The reset column is what a register reads after reset (a
    read-only field shows the value its description declares)."""
    out = [f"# {mm.name} register reference", "",
           "Generated by `omnisopc generate` from the core descriptions (`hdl/spec`). "
           "Do not edit.", "",
           f"Clock: {mm.clock_hz} Hz. Host port: {mm.addr_width}-bit byte addresses, "
           f"32-bit data. Access: " +
           ", ".join(f"{k} {v}" for k, v in ACCESS_DOC.items()) + ".", "",
           "| peripheral | kind | base | span | IRQ | description |",
           "|---|---|---|---|---|---|"]
    for p in mm.peripherals:
        irq = "-" if p.irq is None else str(p.irq)
        out.append(f"| [{p.name}](#{p.name}) | {p.kind} | `0x{p.base:04x}` | {p.span} | "
                   f"{irq} | {p.desc} |")
    out.append("")
    for p in mm.peripherals:
        out += [f"## {p.name}", "", p.desc, ""]
        for a in p.arrays:
            out.append(f"Register array `{a.name}`: {a.count} elements, {a.stride} bytes "
                       f"apart from offset `0x{a.offset:03x}`.")
        if p.arrays:
            out.append("")
        out += ["| offset | register | access | reset | description |", "|---|---|---|---|---|"]
        for r in p.registers:
            out.append(f"| `0x{r.offset:03x}` | {r.name} | {_access_of(r)} | "
                       f"`0x{r.reset:08x}` | {r.desc} |")
        out.append("")
        for r in p.registers:
            out += [f"### {p.name}.{r.name} (`0x{p.base + r.offset:04x}`)", "", r.desc, "",
                    "| bits | field | access | reset | description |",
                    "|---|---|---|---|---|"]
            for f in sorted(r.fields, key=lambda f: -f.shift):
                bits = (f"{f.shift}" if f.width == 1 else f"{f.shift + f.width - 1}:{f.shift}")
                sign = " (signed)" if f.signed else ""
                values = ("; values: " + ", ".join(f"{v} {k}" for k, v in f.enum.items())
                          if f.enum else "")
                out.append(f"| {bits} | {f.name} | {f.access} | `{f.reset:#x}` | "
                           f"{f.desc}{sign}{values} |")
            out.append("")
    return "\n".join(out)


# -- CMSIS-SVD ----------------------------------------------------------------------------
#: access action -> (SVD access, modifiedWriteValues or None)
SVD_ACCESS = {"R": ("read-only", None), "RW": ("read-write", None),
              "RW1C": ("read-write", "oneToClear"), "W1S": ("read-write", "oneToSet"),
              "W": ("write-only", None)}


def _sub(parent, tag, text=None):
    e = ET.SubElement(parent, tag)
    if text is not None:
        e.text = str(text)
    return e


def _svd_register(parent, r, name, offset, dim=None, desc=None):
    e = _sub(parent, "register")
    if dim is not None:
        _sub(e, "dim", dim[0])
        _sub(e, "dimIncrement", f"0x{dim[1]:x}")
    _sub(e, "name", name)
    _sub(e, "description", desc or r.desc)
    _sub(e, "addressOffset", f"0x{offset:x}")
    _sub(e, "size", DATA_WIDTH)
    _sub(e, "access", SVD_ACCESS[_access_of(r)][0])
    _sub(e, "resetValue", f"0x{r.reset:08x}")
    _sub(e, "resetMask", "0xffffffff")
    fields = _sub(e, "fields")
    for f in r.fields:
        fe = _sub(fields, "field")
        _sub(fe, "name", f.name)
        _sub(fe, "description", f.desc + (" (signed)" if f.signed else ""))
        _sub(fe, "bitOffset", f.shift)
        _sub(fe, "bitWidth", f.width)
        access, modified = SVD_ACCESS[f.access]
        _sub(fe, "access", access)
        if modified:
            _sub(fe, "modifiedWriteValues", modified)
        if f.enum:
            ev = _sub(fe, "enumeratedValues")
            for k, v in f.enum.items():
                x = _sub(ev, "enumeratedValue")
                _sub(x, "name", k)
                _sub(x, "value", v)
    return e


def svd(mm: MemoryMap, *, vendor="omnisopc") -> str:
    """CMSIS-SVD (schema 1.3) of ``mm``.

    A register array of one register is a register with ``dim`` /
    ``dimIncrement`` named ``<array>[%s]``; a group of registers is a
    ``cluster`` the same way, its registers at offsets inside the element.
    Access: R read-only, RW read-write, RW1C read-write + ``oneToClear``,
    W1S read-write + ``oneToSet``, W write-only. The CPU is a Nios II, so
    ``cpu`` says ``other``.
    """
    dev = ET.Element("device", {
        "schemaVersion": "1.3",
        "xmlns:xs": "http://www.w3.org/2001/XMLSchema-instance",
        "xs:noNamespaceSchemaLocation": "CMSIS-SVD.xsd"})
    _sub(dev, "vendor", vendor)
    _sub(dev, "name", mm.name)
    _sub(dev, "version", f"{mm.version >> 16}.{(mm.version >> 8) & 0xFF}.{mm.version & 0xFF}")
    _sub(dev, "description", f"{mm.name}: FPGA SoPC motion controller, {mm.clock_hz} Hz, "
                             f"Avalon-MM host port ({mm.addr_width}-bit byte addresses)")
    cpu = _sub(dev, "cpu")
    for tag, text in (("name", "other"), ("revision", "r0p0"), ("endian", "little"),
                      ("mpuPresent", "false"), ("fpuPresent", "true"), ("nvicPrioBits", 0),
                      ("vendorSystickConfig", "false")):
        _sub(cpu, tag, text)
    _sub(dev, "addressUnitBits", 8)
    _sub(dev, "width", DATA_WIDTH)
    _sub(dev, "size", DATA_WIDTH)
    _sub(dev, "resetValue", "0x00000000")
    _sub(dev, "resetMask", "0xffffffff")
    periphs = _sub(dev, "peripherals")
    for p in mm.peripherals:
        pe = _sub(periphs, "peripheral")
        _sub(pe, "name", p.name)
        _sub(pe, "description", p.desc)
        _sub(pe, "groupName", p.kind)
        _sub(pe, "baseAddress", f"0x{p.base:08x}")
        block = _sub(pe, "addressBlock")
        _sub(block, "offset", "0x0")
        _sub(block, "size", f"0x{p.span:x}")
        _sub(block, "usage", "registers")
        if p.irq is not None:
            irq = _sub(pe, "interrupt")
            _sub(irq, "name", f"{p.name}_irq")
            _sub(irq, "description", f"{p.name} interrupt (interrupt controller line)")
            _sub(irq, "value", p.irq)
        regs = _sub(pe, "registers")
        for g in _groups(p):
            if g[0] == "reg":
                _svd_register(regs, g[1], g[1].name, g[1].offset)
                continue
            _, a, members = g
            if len(members) == 1 and members[0][0] is None:
                _svd_register(regs, members[0][1], f"{a.name}[%s]", a.offset,
                              dim=(a.count, a.stride),
                              desc=_element_desc(p, a, members[0][1]))
                continue
            cl = _sub(regs, "cluster")
            _sub(cl, "dim", a.count)
            _sub(cl, "dimIncrement", f"0x{a.stride:x}")
            _sub(cl, "name", f"{a.name}[%s]")
            _sub(cl, "description", f"{p.name}: register array {a.name} "
                                    f"({a.count} elements)")
            _sub(cl, "addressOffset", f"0x{a.offset:x}")
            for member, r, off in members:
                _svd_register(cl, r, member, off, desc=_element_desc(p, a, r))
    ET.indent(dev, space="  ")
    return ('<?xml version="1.0" encoding="utf-8"?>\n'
            f"<!-- {mm.name}.svd: generated by omnisopc from the core descriptions "
            "(hdl/spec). Do not edit. -->\n" + ET.tostring(dev, encoding="unicode") + "\n")


# -- SystemRDL ----------------------------------------------------------------------------
#: access action -> SystemRDL field properties
RDL_ACCESS = {"R": "sw = r; hw = w;", "RW": "sw = rw; hw = r;",
              "RW1C": "sw = rw; hw = r; onwrite = woclr; hwset;",
              "W1S": "sw = rw; hw = r; onwrite = woset; hwclr;",
              "W": "sw = w; hw = r; swmod;"}
_RDL_KEYWORDS = {
    "abstract", "accesstype", "addressingtype", "addrmap", "alias", "all", "bit", "boolean",
    "bothedge", "compact", "component", "componentwidth", "constraint", "default", "encode",
    "enum", "external", "false", "field", "fullalign", "hw", "inside", "internal", "level",
    "longint", "mem", "na", "negedge", "nonsticky", "number", "onreadtype", "onwritetype",
    "posedge", "property", "r", "rclr", "ref", "reg", "regalign", "regfile", "rset", "ruser",
    "rw", "rw1", "signal", "sw", "string", "struct", "this", "true", "type", "unsigned", "w",
    "w1", "wclr", "woclr", "woset", "wot", "wr", "wset", "wuser", "wzc", "wzs", "wzt"}


def _rdl_id(name):
    return f"\\{name}" if name in _RDL_KEYWORDS else name


def _rdl_str(text):
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _rdl_reg(out, r, inst, indent, enums, desc=None):
    pad = " " * indent
    out.append(f"{pad}reg {{")
    short = r.path[2] if len(r.path) == 3 else r.path[0]     # the name inside its array
    out.append(f"{pad}    name = {_rdl_str(short)};")
    out.append(f"{pad}    desc = {_rdl_str(desc or r.desc)};")
    for f in r.fields:
        desc = f.desc + (" (signed)" if f.signed else "")
        enc = f" encode = {enums[id(f)]};" if f.enum else ""
        out.append(f"{pad}    field {{ desc = {_rdl_str(desc)}; {RDL_ACCESS[f.access]}{enc} }} "
                   f"{_rdl_id(f.name)}[{f.shift + f.width - 1}:{f.shift}] = {f.reset:#x};")
    out.append(f"{pad}}} {inst};")


def _rdl_kind(p, name):
    out = [f"addrmap {name} {{", f"    name = {_rdl_str(p.kind)};",
           f"    desc = {_rdl_str(p.desc)};", "    default regwidth = 32;",
           "    default accesswidth = 32;"]
    enums = {}
    for r in p.registers:
        if len(r.path) > 1 and r.path[1] != 0:
            continue
        for f in r.fields:
            if f.enum:
                en = f"{'_'.join(str(x) for x in r.path if not isinstance(x, int))}_{f.name}_e"
                enums[id(f)] = en
                vals = " ".join(f"{_rdl_id(k)} = {f.width}'d{v};" for k, v in f.enum.items())
                out.append(f"    enum {en} {{ {vals} }};")
    for g in _groups(p):
        if g[0] == "reg":
            r = g[1]
            _rdl_reg(out, r, f"{_rdl_id(r.name)} @ 0x{r.offset:x}", 4, enums)
            continue
        _, a, members = g
        where = f"[{a.count}] @ 0x{a.offset:x} += 0x{a.stride:x}"
        if len(members) == 1 and members[0][0] is None:
            _rdl_reg(out, members[0][1], f"{_rdl_id(a.name)}{where}", 4, enums,
                     _element_desc(p, a, members[0][1]))
            continue
        out.append("    regfile {")
        for member, r, off in members:
            _rdl_reg(out, r, f"{_rdl_id(member)} @ 0x{off:x}", 8, enums,
                     _element_desc(p, a, r))
        out.append(f"    }} {_rdl_id(a.name)}{where};")
    out.append("};")
    return out


def systemrdl(mm: MemoryMap) -> str:
    """SystemRDL 2.0 of ``mm``: one ``addrmap`` per core kind (``<kind>_t``; a kind
    built with different layouts gets one per slot, ``<kind>_<slot>_t``), and
    the SoPC's ``addrmap`` instancing them at their base addresses.

    Fields: R ``sw = r; hw = w``, RW ``sw = rw; hw = r``, RW1C ``onwrite =
    woclr; hwset``, W1S ``onwrite = woset; hwclr``, W ``sw = w; swmod``
    (reads 0, a write strobes the logic). Arrays: ``reg ... name[count] @
    offset += stride`` (a ``regfile`` for a group of registers)."""
    out = [f"// {mm.name}.rdl: generated by omnisopc from the core descriptions (hdl/spec). "
           "Do not edit.", ""]
    layouts = {}
    for p in mm.peripherals:
        seen = layouts.setdefault(p.kind, [])
        if (p.registers, p.arrays) not in seen:
            seen.append((p.registers, p.arrays))
    types, done = {}, set()
    for p in mm.peripherals:
        name = f"{p.kind}_t" if len(layouts[p.kind]) == 1 else f"{p.kind}_{p.name}_t"
        types[p.name] = name
        if name not in done:
            done.add(name)
            out += _rdl_kind(p, name) + [""]
    out += [f"addrmap {mm.name} {{", f"    name = {_rdl_str(mm.name)};",
            f"    desc = {_rdl_str(f'SoPC at {mm.clock_hz} Hz, {mm.addr_width}-bit host port')};"]
    for p in mm.peripherals:
        out.append(f"    {types[p.name]} {_rdl_id(p.name)} @ 0x{p.base:04x};")
    out += ["};", ""]
    return "\n".join(out)


# -- Platform Designer _hw.tcl -------------------------------------------------------------
def _tcl(text):
    return "{" + text.replace("{", "(").replace("}", ")") + "}"


def hw_tcl(core, slot, *, verilog_dir="../verilog", version=None) -> str:
    """Platform Designer component (``<slot>_hw.tcl``) of the Verilog that
    ``omnisopc generate`` writes for ``slot`` (``verilog/<slot>.v``, top module
    ``<slot>``, built with the slot's parameters).

    Interfaces: ``clock`` (``clk``), ``reset`` (``rst``, active high,
    synchronous), the Avalon-MM agent ``s0`` (``bus__*``: word addresses,
    ``waitrequest``-controlled fixed 2-cycle transfers, ``readLatency`` 0,
    ``response`` for reads in the completing cycle and for writes with
    ``writeresponsevalid`` one cycle later; :data:`AVALON_TIMING`), ``irq``
    (interrupt sender) if the core has one, an interrupt receiver for the
    interrupt sink's input vector, one conduit per on-chip wire and the
    conduit ``pins`` for the board pins.
    """
    from .spec.intc import IRQ_IN
    name = slot.name
    ver = version or "1.0"
    L = [f"# {name}_hw.tcl: generated by omnisopc from the core description (hdl/spec). "
         "Do not edit.",
         f"# Core kind {core.kind!r}, parameters " +
         ", ".join(f"{k}={v!r}" for k, v in sorted(core.params.items())) +
         ": fixed in the generated Verilog.",
         "package require -exact qsys 16.1", "",
         f"set_module_property NAME omnisopc_{name}",
         f"set_module_property DISPLAY_NAME {_tcl(f'omnisopc {name} ({core.kind})')}",
         f"set_module_property DESCRIPTION {_tcl(core.desc)}",
         f"set_module_property VERSION {ver}",
         "set_module_property GROUP omnisopc",
         "set_module_property AUTHOR omnisopc",
         "set_module_property INSTANTIATE_IN_SYSTEM_MODULE true",
         "set_module_property EDITABLE false",
         "set_module_property INTERNAL false",
         "set_module_property OPAQUE_ADDRESS_MAP true", ""]
    for fs in ("QUARTUS_SYNTH", "SIM_VERILOG"):
        L += [f'add_fileset {fs} {fs} "" ""',
              f"set_fileset_property {fs} TOP_LEVEL {name}",
              f"set_fileset_property {fs} ENABLE_RELATIVE_INCLUDE_PATHS false",
              f"add_fileset_file {name}.v VERILOG PATH {verilog_dir}/{name}.v TOP_LEVEL_FILE", ""]

    def port(iface, port, role, direction, width):
        L.append(f"add_interface_port {iface} {port} {role} {direction} {width}")

    L += ["add_interface clock clock end", "set_interface_property clock clockRate 0"]
    port("clock", "clk", "clk", "Input", 1)
    L += ["", "add_interface reset reset end",
          "set_interface_property reset associatedClock clock",
          "set_interface_property reset synchronousEdges DEASSERT"]
    port("reset", "rst", "reset", "Input", 1)
    L += ["", "# Avalon-MM agent: word addresses; waitrequest is high in the first cycle of",
          "# every transfer, low in the second, with the registered readdata and a",
          "# read's response; a write's response comes with writeresponsevalid in the",
          "# cycle after. Holes answer SLVERR (reads give 0, writes change nothing)."]
    if core.kind == "qep" and core.params.get("tdm"):
        L += ["# The time-multiplexed QEP holds waitrequest longer: a read of a channel",
              "# register until its channel is next (0 .. P - 1 cycles), a load until the",
              "# channel's step; the host must honour waitrequest (readWaitTime is the",
              "# least wait)."]
    L += ["add_interface s0 avalon end"]
    props = [("addressUnits", AVALON_TIMING["addressUnits"]), ("associatedClock", "clock"),
             ("associatedReset", "reset"), ("bitsPerSymbol", 8),
             ("burstOnBurstBoundariesOnly", "false"), ("burstcountUnits", "WORDS"),
             ("explicitAddressSpan", 0), ("holdTime", AVALON_TIMING["holdTime"]),
             ("linewrapBursts", "false"),
             ("maximumPendingReadTransactions",
              AVALON_TIMING["maximumPendingReadTransactions"]),
             ("maximumPendingWriteTransactions",
              AVALON_TIMING["maximumPendingWriteTransactions"]),
             ("readLatency", AVALON_TIMING["readLatency"]),
             ("readWaitTime", AVALON_TIMING["readWaitTime"]),
             ("setupTime", AVALON_TIMING["setupTime"]), ("timingUnits", "Cycles"),
             ("writeWaitTime", AVALON_TIMING["writeWaitTime"])]
    L += [f"set_interface_property s0 {k} {v}" for k, v in props]
    aw = core.addr_width
    for p_, role, d, w in (("address", "address", "Input", aw), ("read", "read", "Input", 1),
                           ("write", "write", "Input", 1),
                           ("writedata", "writedata", "Input", DATA_WIDTH),
                           ("byteenable", "byteenable", "Input", DATA_WIDTH // 8),
                           ("readdata", "readdata", "Output", DATA_WIDTH),
                           ("waitrequest", "waitrequest", "Output", 1),
                           ("response", "response", "Output", 2),
                           ("writeresponsevalid", "writeresponsevalid", "Output", 1)):
        port("s0", f"bus__{p_}", role, d, w)
    L += ["set_interface_assignment s0 embeddedsw.configuration.isFlash 0",
          "set_interface_assignment s0 embeddedsw.configuration.isMemoryDevice 0",
          "set_interface_assignment s0 embeddedsw.configuration.isNonVolatileStorage 0",
          "set_interface_assignment s0 embeddedsw.configuration.isPrintableDevice 0"]
    if core.irq:
        L += ["", "add_interface irq interrupt end",
              "set_interface_property irq associatedAddressablePoint s0",
              "set_interface_property irq associatedClock clock",
              "set_interface_property irq associatedReset reset"]
        port("irq", "irq", "irq", "Output", 1)
    for w in core.wires:
        d = "Input" if w.direction == "in" else "Output"
        L.append("")
        if core.irq_sink and w.name == IRQ_IN:
            L += [f"# {w.desc}", f"add_interface {w.name} interrupt start",
                  f"set_interface_property {w.name} associatedAddressablePoint s0",
                  f"set_interface_property {w.name} associatedClock clock",
                  f"set_interface_property {w.name} associatedReset reset",
                  f"set_interface_property {w.name} irqScheme INDIVIDUAL_REQUESTS"]
            port(w.name, w.name, "irq", d, w.width)
            continue
        L += [f"# {w.desc}", f"add_interface {w.name} conduit end",
              f"set_interface_property {w.name} associatedClock clock",
              f"set_interface_property {w.name} associatedReset reset"]
        port(w.name, w.name, w.name, d, w.width)
    if core.pins:
        L += ["", "# board pins", "add_interface pins conduit end",
              "set_interface_property pins associatedClock clock",
              "set_interface_property pins associatedReset reset"]
        for p_ in core.pins:
            port("pins", f"pins__{p_.name}", p_.name,
                 "Input" if p_.direction == "in" else "Output", p_.width)
    return "\n".join(L) + "\n"
