"""Avalon-MM protocol values that need no Amaranth (the ``response`` encodings).

:mod:`hdl.avalon` (the RTL signature, decoder and checker) re-exports them;
the backends and the bus helpers import them from here, so that driving the
SoPC through the golden models does not load Amaranth.
"""

from __future__ import annotations

import enum

__all__ = ["Response"]


class Response(enum.IntEnum):
    """Avalon-MM ``response`` encodings."""
    OKAY = 0b00
    RESERVED = 0b01
    SLVERR = 0b10
    DECODEERROR = 0b11
