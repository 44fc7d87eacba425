"""Lint of the generated Verilog, every warning accounted for (``omnisopc lint``).

``make lint`` runs ``verilator --lint-only`` on each generated file with
Verilator's default warnings and *no* warning switched off. Amaranth's
Verilog (written by Yosys) leaves the width of an operand implicit where
Verilog's own rules give the width Amaranth means, and Verilator warns about
each such place. Every warning must fall into one of the classes below, each
of which is Verilog doing what the Amaranth source says; any other warning
(a truncating assignment, a latch, a multi-driven signal, ...) fails the lint.

================== ===================================================================
class              why it is benign
================== ===================================================================
``zero-extend``    WIDTHEXPAND of an unsigned operand of ``== != < <= > >= + -``: Verilog
                   zero-extends it to the operator's width, as Amaranth's unsigned
                   arithmetic and comparisons extend the narrower operand.
``sign-extend``    WIDTHEXPAND of a ``$signed(...)`` operand of a signed operator
                   (``<``, ``>``, ``-`` of two signed values: Verilator's LTS, GTS, SUB
                   on SIGNED): Verilog sign-extends it, as Amaranth's signed arithmetic.
``logic-not``      WIDTHTRUNC of ``!v`` on a vector: Verilog defines ``!v`` as
                   ``v == 0`` (Yosys writes Amaranth's ``~v.any()`` / ``v == 0`` so).
================== ===================================================================
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from hdl.toolchain import verilator_tools

__all__ = ["CLASSES", "Warning_", "classify", "lint_file", "lint", "add_parser"]

#: class -> why a warning of it is benign (the module docstring's table)
CLASSES = {
    "zero-extend": "an unsigned operand of a comparison or + - is zero-extended to the "
                   "operator's width, as Amaranth's unsigned arithmetic means",
    "sign-extend": "a $signed operand of a signed operator is sign-extended, as "
                   "Amaranth's signed arithmetic means",
    "logic-not": "!v of a vector is v == 0 (Verilog's definition)",
}

_ZERO_OPS = {"EQ", "NEQ", "LT", "LTE", "GT", "GTE", "ADD", "SUB"}
_SIGNED_OPS = {"LTS", "LTES", "GTS", "GTES", "SUB", "ADD", "EQ", "NEQ"}
_HEAD = re.compile(r"^%Warning-(?P<code>[A-Z0-9_]+): (?P<file>[^:]+):(?P<line>\d+):\d+: "
                   r"(?P<msg>.*)$")
_EXPAND = re.compile(r"^Operator (?P<op>\w+) expects \d+ bits on the (?:LHS|RHS), but "
                     r"(?:LHS|RHS)'s (?P<kind>\w+)(?: '.*')? generates \d+ bits\.$")
_LOGNOT = re.compile(r"^Logical operator LOGNOT expects 1 bit on the LHS, but LHS's \w+"
                     r"(?: '[^']*')? generates \d+ bits\.$")


@dataclass(frozen=True)
class Warning_:
    """One Verilator warning: ``code`` (WIDTHEXPAND, ...), where, the message,
    the source line it points at, and its benign class (``None``: not benign)."""
    code: str
    file: str
    line: int
    message: str
    source: str
    klass: str | None


def classify(code: str, message: str, source: str) -> str | None:
    """The benign class of one warning (see :data:`CLASSES`), or ``None``."""
    if code == "WIDTHEXPAND":
        mo = _EXPAND.match(message)
        if not mo:
            return None
        op, kind = mo["op"], mo["kind"]
        if kind == "SIGNED" or "$signed" in source:
            # a signed operator on $signed operands only: sign extension
            if op in _SIGNED_OPS and _all_signed(source):
                return "sign-extend"
            return None
        if op in _ZERO_OPS:
            return "zero-extend"
        return None
    if code == "WIDTHTRUNC" and _LOGNOT.match(message):
        return "logic-not"
    return None


def _all_signed(source: str) -> bool:
    """Whether every operand of the expression on this ``assign`` line is a
    ``$signed(...)`` (so that Verilog evaluates it signed)."""
    mo = re.match(r"\s*assign\s+\S+\s*=\s*(.*);\s*$", source)
    if not mo:
        return False
    rhs = mo[1]
    operands = [p.strip() for p in re.split(r"<=|>=|==|!=|<|>|\+|-", rhs) if p.strip()]
    return bool(operands) and all(p.startswith("$signed(") for p in operands)


def lint_file(path: Path, verilator: str | None = None) -> list[Warning_]:
    """Every warning of ``verilator --lint-only`` (default warnings, none off) on
    one file. Raises ``RuntimeError`` if Verilator reports an error."""
    path = Path(path)
    tools = verilator_tools()
    exe = verilator or tools["verilator"]
    proc = subprocess.run([exe, "--lint-only", "-Wno-fatal", str(path.name)],
                          cwd=path.parent, capture_output=True, text=True,
                          env={**os.environ, **tools["env"]})
    text = proc.stderr + proc.stdout
    if "%Error" in text:
        raise RuntimeError(f"verilator --lint-only {path}: "
                           + "\n".join(ln for ln in text.splitlines() if "%Error" in ln)[:2000])
    src = path.read_text()
    lines = src.splitlines()
    # zero extension is benign because Yosys declares no signed net (signedness
    # is only ever a $signed(...) cast on the line): check that it holds here
    signed_nets = re.search(r"^\s*(?:wire|reg|input|output)\s+signed\b", src, re.M)
    out = []
    for ln in text.splitlines():
        mo = _HEAD.match(ln)
        if not mo:
            continue
        n = int(mo["line"])
        source = lines[n - 1] if 0 < n <= len(lines) else ""
        klass = classify(mo["code"], mo["msg"], source)
        if klass == "zero-extend" and signed_nets:
            klass = None
        out.append(Warning_(mo["code"], mo["file"], n, mo["msg"], source, klass))
    return out


def lint(paths, *, log=print) -> bool:
    """Lint every file; log the warning count per class and each unexplained
    warning. True when every warning is benign."""
    ok = True
    for path in paths:
        warnings = lint_file(Path(path))
        counts = Counter(w.klass for w in warnings)
        bad = [w for w in warnings if w.klass is None]
        summary = ", ".join(f"{counts[k]} {k}" for k in CLASSES if counts[k]) or "no warnings"
        log(f"lint {Path(path).name}: {summary}" + (f", {len(bad)} NOT BENIGN" if bad else ""))
        for w in bad:
            log(f"  {w.file}:{w.line}: %Warning-{w.code}: {w.message}\n    {w.source.strip()}")
        ok = ok and not bad
    return ok


def add_parser(subparsers):
    p = subparsers.add_parser("lint", help="verilator lint of generated Verilog, every "
                              "warning classified",
                              description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("files", nargs="+", type=Path, help="Verilog files (omnisopc generate)")
    p.set_defaults(func=_cmd)
    return p


def _cmd(args) -> int:
    missing = [str(f) for f in args.files if not f.is_file()]
    if missing:
        print(f"omnisopc lint: no such file: {', '.join(missing)}", file=sys.stderr)
        return 2
    if lint(args.files):
        print("lint: every warning is one of the benign classes: "
              + "; ".join(f"{k}: {v}" for k, v in CLASSES.items()))
        return 0
    print("lint: warnings above are not benign", file=sys.stderr)
    return 1
