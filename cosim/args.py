"""What a user can get wrong, declared once: the exception of user errors, and
the checks of every kind of value a user gives (a command-line option or a
keyword of the public run functions).

:class:`UserError` is the one exception that :func:`cosim.cli.main` turns into
one line on stderr and exit status 2, for every subcommand; any other
exception is a bug and keeps its traceback. :class:`cosim.scenario.ScenarioError`
(a scenario key) and :class:`cosim.sweep.SweepError` (a swept key) are
UserErrors.

The argparse ``type=`` functions below raise
``argparse.ArgumentTypeError("expected WHAT, got 'TEXT'")``; argparse adds
the flag and the command line prints ``omnisopc run: --duration: expected
seconds > 0 (a finite number), got '-1'``. Each has a check of the value
itself (``check_*``, raising :class:`UserError` with the name given), which
the run functions call on their keywords, so that the command line and the
Python API refuse the same values with the same words.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

__all__ = ["UserError", "check_seconds", "check_window", "check_out_folder", "seconds",
           "seconds_or_full", "or_word", "nonneg_seconds", "positive_float", "positive_int",
           "nonneg_int", "out_folder", "out_file", "window", "names"]


class UserError(ValueError):
    """A value the user gave is wrong: the message names it (the flag, the
    scenario key or the file), the value and what was expected, on one line."""


_SECONDS = "seconds > 0 (a finite number)"


def _type(what, check):
    """An argparse type: ``check(text)`` or ``ArgumentTypeError(expected what, got text)``."""
    def conv(text):
        try:
            return check(text)
        except (ValueError, TypeError, OverflowError):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    conv.__name__ = what
    return conv


def _number(v) -> float:
    """``v`` as a finite float (a number or its text), else ValueError."""
    if isinstance(v, bool):
        raise ValueError(v)
    x = float(v)
    if not math.isfinite(x):
        raise ValueError(v)
    return x


def _positive(x: float) -> float:
    if not x > 0:
        raise ValueError(x)
    return x


def _integer(text, lo) -> int:
    x = float(text)                     # 50e6 too
    if not x.is_integer() or x < lo:
        raise ValueError(text)
    return int(x)


def check_seconds(value, name="duration", *, zero=False) -> float:
    """``value`` as seconds: a finite number > 0 (``zero``: >= 0), else :class:`UserError`."""
    try:
        x = _number(value)
    except (ValueError, TypeError, OverflowError):
        x = None
    if x is None or x < 0 or (x == 0 and not zero):
        raise UserError(f"{name}: expected {'seconds >= 0 (a finite number)' if zero else _SECONDS}"
                        f", got {value!r}")
    return x


def check_window(window, duration, name="--waves"):
    """A time window ``(t0, t1)`` in s, inside a run of ``duration`` s."""
    t0, t1 = window
    if not 0 <= t0 < t1 <= duration:
        raise UserError(f"{name}: expected a window inside the run, 0 <= T0 < T1 <= {duration:g} "
                        f"s, got {t0:g}:{t1:g}")
    return window


def _out_problem(path: Path, folder: bool) -> str | None:
    """Why ``path`` cannot become a folder (``folder``) or a file; None if it can."""
    if path.exists():
        if folder and not path.is_dir():
            return "is a file"
        if not folder and path.is_dir():
            return "is a folder"
        return None if os.access(path, os.W_OK) else "is not writable"
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        return f"is under {str(parent)!r}, a file"
    return None if os.access(parent, os.W_OK) else f"is under {str(parent)!r}, not writable"


def check_out_folder(path, name="--out") -> Path:
    """``path`` as a folder to write a run into: one that exists, or that can be made."""
    p = Path(path)
    why = _out_problem(p, folder=True)
    if why:
        raise UserError(f"{name}: expected a folder (or a path that does not exist yet), got "
                        f"{str(p)!r}, which {why}")
    return p


def _out(folder):
    what = "a folder (or a path that does not exist yet)" if folder else "a file path"

    def conv(text):
        if text == "" and not folder:
            return None                    # no file
        p = Path(text)
        why = _out_problem(p, folder) if text else "is empty"
        if why:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}, which {why}")
        return p
    conv.__name__ = what
    return conv


#: seconds > 0
seconds = _type(_SECONDS, check_seconds)
#: seconds >= 0
nonneg_seconds = _type("seconds >= 0 (a finite number)", lambda t: check_seconds(t, zero=True))
#: a finite number > 0 (a rate in Hz, a factor)
positive_float = _type("a number > 0 (finite)", lambda t: _positive(_number(t)))
#: an integer >= 1 (``50e6`` too)
positive_int = _type("an integer >= 1", lambda t: _integer(t, 1))
#: an integer >= 0 (seeds, counts)
nonneg_int = _type("an integer >= 0", lambda t: _integer(t, 0))
#: a folder to write into (exists, or can be made)
out_folder = _out(folder=True)
#: a file to write (not a folder; ``""``: none)
out_file = _out(folder=False)


def or_word(conv, word, value=None):
    """An argparse type: the word ``word`` (giving ``value``) or what ``conv`` takes."""
    what = f"{conv.__name__} or {word!r}"

    def f(text):
        if text == word:
            return value
        try:
            return conv(text)
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    f.__name__ = what
    return f


#: seconds > 0, or ``full`` (None: the whole scenario)
seconds_or_full = or_word(seconds, "full")


def _window(text):
    a, b = (_number(v) for v in text.split(":"))
    if not 0 <= a < b:
        raise ValueError(text)
    return a, b


#: ``T0:T1`` in seconds, ``0 <= T0 < T1`` (finite)
window = _type("T0:T1 in seconds with 0 <= T0 < T1 (e.g. 0.010:0.012)", _window)


def names(choices, what="names"):
    """An argparse type: a comma-separated list of some of ``choices`` (a tuple)."""
    choices = tuple(choices)

    def conv(text):
        got = tuple(v for v in text.split(",") if v)
        bad = [v for v in got if v not in choices]
        if bad or not got:
            raise argparse.ArgumentTypeError(
                f"expected comma-separated {what} from {list(choices)}, got {text!r}"
                + (f" ({', '.join(map(repr, bad))} unknown)" if bad else ""))
        return got
    conv.__name__ = what
    return conv
