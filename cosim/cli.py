"""The ``omnisopc`` command line.

Each subcommand lives in its own module, which exposes ``add_parser(subparsers)``
returning the sub-parser with ``func`` set as its default. Only the module of
the subcommand given is imported (``omnisopc run`` does not load Amaranth);
``omnisopc --help`` and a mistyped command import them all to list them.

Errors: a :class:`cosim.args.UserError` raised by a subcommand, and every
error argparse finds in the arguments, are printed as one line on stderr
(``omnisopc run: --duration: expected seconds > 0 (a finite number), got
'-1'``) and exit with status 2; any other exception is a bug and keeps its
traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys

from .args import UserError

# numpy's OpenBLAS starts a thread per core at its first call (the controllers'
# set-up does a few eigenvalue problems) and those threads then spin for ~0.1 s
# after every call, on the core the run's worker processes (ideal mode,
# figures) need. The arrays here are tiny: one thread, unless the user says
# otherwise. Before anything imports numpy.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

#: subcommand name -> module that implements it
SUBCOMMANDS: dict[str, str] = {
    "generate": "hdl.generate",
    "ideal": "cosim.ideal",
    "compare": "cosim.compare",
    "synth": "hdl.synth",
    "lint": "hdl.lint",
    "board": "hdl.boards.build",
    "run": "cosim.run",
    "paper": "cosim.paper",
    "sampled": "cosim.sampled",
    "bench": "cosim.bench",
    "verify": "cosim.verify",
    "sweep": "cosim.sweep",
    "tune": "cosim.tune",
    "rate": "cosim.rate",
    "faults": "cosim.faults",
    "pc": "cosim.pc",
}


def version() -> str:
    """The installed package's version (``0+unknown`` when run from a bare tree)."""
    from importlib.metadata import PackageNotFoundError, version as _version
    try:
        return _version("omnisopc")
    except PackageNotFoundError:
        return "0+unknown"


class _ArgumentError(UserError):
    """An error argparse found; the message starts with the (sub)command."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are :class:`UserError` (:func:`main` prints
    them); the subcommands' parsers are of this class too."""

    def error(self, message):
        # argparse's "argument --duration: expected ..." -> "--duration: expected ..."
        message = re.sub(r"^argument ([^:]+): ", r"\1: ", message)
        raise _ArgumentError(f"{self.prog}: {message} (see {self.prog} --help)")


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with ``argv``, only the named subcommand's module is loaded."""
    parser = Parser(
        prog="omnisopc",
        description="Co-simulation of the FPGA SoPC motion controller of an "
                    "omnidirectional robot (Huang, Tsai & Lin).")
    parser.add_argument("-V", "--version", action="version", version=f"omnisopc {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    words = [a for a in (argv or []) if not a.startswith("-")]
    if words and words[0] in SUBCOMMANDS:
        names = [words[0]]
    elif not words and any(a in ("--version", "-V") for a in argv or []):
        names = []
    else:
        names = list(SUBCOMMANDS)
    for name in names:
        importlib.import_module(SUBCOMMANDS[name]).add_parser(sub)
    parser.commands = sub.choices          # name -> the subcommand's parser
    return parser


def _flag(text: str, parser: argparse.ArgumentParser) -> str:
    """A run function's message on its keyword (``duration: expected ...``) as on the
    command line's option (``--duration: expected ...``)."""
    key, sep, rest = text.partition(": ")
    for action in parser._actions:         # noqa: SLF001 - argparse has no public list
        if sep and action.dest == key and action.option_strings:
            return f"{action.option_strings[-1]}: {rest}"
    return text


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    try:
        args = parser.parse_args(argv)
        return int(args.func(args) or 0)
    except UserError as e:
        text = " ".join(str(e).splitlines())       # one line, whatever the message
        if not isinstance(e, _ArgumentError):
            text = f"omnisopc {args.command}: {_flag(text, parser.commands[args.command])}"
        print(text, file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("omnisopc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
