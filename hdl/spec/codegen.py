"""C++ headers generated from the core descriptions, for the native models.

``layout.hpp`` holds, per core kind (namespace ``layout::<kind>``), every
register's word offset, every field's shift/width/mask and enum values,
the event bits and the kind's integer constants, so the C++ models read the
layout from the one declaration (:mod:`hdl.spec`) and type none of it:

* ``REG``: word offset of a register; in an array ``ARRAY_MEMBER`` is the
  offset inside an element, ``ARRAY_BASE`` / ``ARRAY_STRIDE`` place the elements;
* ``REG_FIELD_SHIFT``, ``REG_FIELD_WIDTH``, ``REG_FIELD_MASK`` (unshifted),
  ``REG_FIELD_<ENUM>`` for named values; ``REG_BITS``: the bits of all the
  register's fields, in place (what a write can reach, what a read can show);
* ``EV_<SOURCE>`` (bit of the event registers), ``N_EVENTS``; ``PIN_<NAME>``,
  ``WIRE_<NAME>`` (index in the core's pin and wire lists) and their widths;
* ``N_WORDS``: words of the window; the constants of the kind's module
  (upper-case ints and floats of its ``__all__``; a dict of numbers, such as
  ``LATCH_NS``, as one ``NAME_KEY`` per entry);
* ``layout::WORD_BYTES``: bytes per bus word (byte addresses = word offsets x it).

Parameters that change widths (channel counts) are taken at their largest,
so every mask covers every build; array counts are run-time parameters.
"""

from __future__ import annotations

import inspect
import sys
from pathlib import Path

from . import soc
from .base import DATA_WIDTH

__all__ = ["cpp_layout", "write_cpp_headers"]

def _kind_lines(kind):
    describe = soc.KINDS[kind]
    mod = sys.modules[describe.__module__]      # the core's description module
    c = describe(**mod.WIDEST)
    out = [f"namespace {kind} {{", f"inline constexpr int N_WORDS = {c.span // 4};"]
    arrays = {name: (n, stride, base) for name, (n, stride, base) in c.arrays.items()}
    for name, (_, stride, base) in arrays.items():
        out.append(f"inline constexpr int {name.upper()}_BASE = {base};")
        out.append(f"inline constexpr int {name.upper()}_STRIDE = {stride};")
    seen = set()
    for r in c.registers:
        if len(r.path) > 1:
            if r.path[1] != 0:
                continue
            arr = r.path[0]
            key = arr if len(r.path) == 2 else f"{arr}_{r.path[2]}"
            off = r.offset - arrays[arr][2]
            if len(r.path) == 3:
                out.append(f"inline constexpr int {key.upper()} = {off};")
        else:
            key = r.name
            out.append(f"inline constexpr int {key.upper()} = {r.offset};")
        if key in seen:
            raise ValueError(f"layout.hpp: {kind} name {key!r} twice")
        seen.add(key)
        bits = 0
        for f in r.fields:
            bits |= f.mask
        out.append(f"inline constexpr uint32_t {key.upper()}_BITS = {bits:#x}u;")
        for f in r.fields:
            F = f"{key}_{f.name}".upper()
            out.append(f"inline constexpr int {F}_SHIFT = {f.shift}, {F}_WIDTH = {f.width};"
                       f" inline constexpr uint32_t {F}_MASK = {(1 << f.width) - 1:#x}u;")
            for en, ev in (f.enum or {}).items():
                out.append(f"inline constexpr int {F}_{en.upper()} = {ev};")
    for kind_, items in (("PIN", c.pins), ("WIRE", c.wires)):
        for i, x in enumerate(items):
            X = f"{kind_}_{x.name.upper()}"
            out.append(f"inline constexpr int {X} = {i}, {X}_WIDTH = {x.width};  "
                       f"// {x.direction}: {x.desc}")
    for i, e in enumerate(c.events):
        out.append(f"inline constexpr int EV_{e.name.upper()} = {i};")
    if c.events:
        out.append(f"inline constexpr int N_EVENTS = {len(c.events)};")
    for name in getattr(mod, "__all__", ()):
        v = getattr(mod, name)
        if not name.isupper():
            continue
        # a dict of numbers (LATCH_NS) gives one constant per key: NAME_KEY
        items = ([(f"{name}_{k.upper()}", x) for k, x in v.items()]
                 if isinstance(v, dict) and all(_is_number(x) for x in v.values())
                 else [(name, v)])
        for cname, x in items:
            if _is_number(x) and not any(f" {cname} = " in line for line in out):
                out.append(_constant(cname, x))   # (else already a layout constant: CH_BASE)
    out.append(f"}}  // namespace {kind}")
    return out


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _constant(name, v):
    """``inline constexpr`` C++ definition of an int or float constant (floats
    written with Python's shortest round-trip repr, so C++ reads the same double)."""
    if isinstance(v, float):
        return f"inline constexpr double {name} = {v!r};"
    t, sfx = (("int64_t", "LL") if abs(v) >= 1 << 32 else
              ("uint32_t", "u") if v >= 1 << 31 else ("int", ""))
    return f"inline constexpr {t} {name} = {v}{sfx};"


def cpp_layout() -> str:
    """``layout.hpp``: every register offset and field of every core kind."""
    lines = ["// Generated by hdl.spec.codegen from the core descriptions (hdl/spec). "
             "Do not edit.", "#pragma once", "#include <cstdint>", "", "namespace layout {",
             f"inline constexpr int WORD_BYTES = {DATA_WIDTH // 8};", ""]
    for kind in soc.KINDS:
        lines += _kind_lines(kind) + [""]
    lines.append("}  // namespace layout")
    return "\n".join(lines) + "\n"


def write_cpp_headers(folder) -> None:
    """Write the generated headers into ``folder`` (only when their text changes,
    so that a rebuild does not recompile for nothing)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in (("layout.hpp", cpp_layout()),):
        p = folder / name
        if not p.exists() or p.read_text() != text:
            p.write_text(text)
