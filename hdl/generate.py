"""Generate the SoPC's Verilog and every export of its description.

``omnisopc generate [--out build]`` (and ``make verilog``) writes::

    build/verilog/sopc.v           the whole SoPC (top module ``sopc``)
    build/verilog/<ip>.v           each IP core on its own (top module ``<ip>``)
    build/system.h                 Nios II BSP-style header (hdl.export.system_h)
    build/memmap.json              the memory map for tools and the firmware
    build/registers.md             the register reference
    build/omnisopc.svd             CMSIS-SVD
    build/omnisopc.rdl             SystemRDL 2.0
    build/hw_tcl/<ip>_hw.tcl       Platform Designer component of each IP's Verilog

Every file is a pure function of the design: running it twice gives
identical bytes (files are only rewritten when their content changes).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

from amaranth.back import verilog

from . import export
from .sopc import SoPC, SoPCConfig, build, slots

__all__ = ["sopc_verilog", "ip_verilog", "generate", "add_parser"]


def _clean(text):
    # Yosys writes absolute source paths into attributes; strip them so the
    # output does not depend on where the checkout lives.
    return re.sub(r'\(\* src = "[^"]*" \*\)\n?\s*', "", text)


def sopc_verilog(config: SoPCConfig | None = None, *, name="sopc"):
    top = SoPC(config)
    return _clean(verilog.convert(top, name=name, emit_src=False)), top


def ip_verilog(config: SoPCConfig | None = None):
    """``{instance name: verilog}`` of each IP core converted on its own."""
    out = {}
    for s in slots(config or SoPCConfig()):
        out[s.name] = _clean(verilog.convert(build(s), name=s.name, emit_src=False))
    return out


def _write(path: Path, text: str):
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists() and path.read_text() == text:
        return False
    path.write_text(text)
    return True


def generate(out_dir="build", config: SoPCConfig | None = None, *, per_ip=True, log=None):
    """Write all generated files below ``out_dir``; return the list of paths."""
    out = Path(out_dir)
    text, top = sopc_verilog(config)
    system = top.system
    mm = system.memory_map
    files = {
        out / "verilog" / "sopc.v": text,
        out / "system.h": export.system_h(mm),
        out / "memmap.json": export.to_json(mm),
        out / "registers.md": export.markdown(mm),
        out / f"{mm.name}.svd": export.svd(mm),
        out / f"{mm.name}.rdl": export.systemrdl(mm),
    }
    if per_ip:
        version = f"{mm.version >> 16}.{(mm.version >> 8) & 0xFF}.{mm.version & 0xFF}"
        for name, v in ip_verilog(config).items():
            files[out / "verilog" / f"{name}.v"] = v
        for s in system.slots:
            files[out / "hw_tcl" / f"{s.name}_hw.tcl"] = export.hw_tcl(
                system.cores[s.name], s, version=version)
    for path, content in files.items():
        changed = _write(path, content)
        if log:
            log(f"{'wrote' if changed else 'unchanged'} {path}")
    return list(files)


def add_parser(sub):
    p = sub.add_parser("generate", help="write Verilog, system.h, memmap.json, registers.md, SVD, SystemRDL, _hw.tcl",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="build", help="output folder (default: build)")
    p.add_argument("--clock-hz", type=int, default=SoPCConfig.clock_hz,
                   help="system clock frequency in Hz (default: 50000000)")
    p.add_argument("--no-per-ip", action="store_true", help="only the whole SoPC")
    p.set_defaults(func=_run)
    return p


def _run(args):
    try:
        config = SoPCConfig(clock_hz=args.clock_hz)
    except ValueError as e:
        print(f"omnisopc generate: --clock-hz: {e}", file=sys.stderr)
        return 2
    generate(args.out, config, per_ip=not args.no_per_ip,
             log=lambda s: print(s, file=sys.stderr))
    return 0
