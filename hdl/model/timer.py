"""Golden model of :class:`hdl.timer.IntervalTimer` (Intel Interval Timer semantics).

Exact to the cycle for every register and the irq; ``tick(n)`` jumps over
count-downs arithmetically. Native: ``hdl/model/csrc/timer.hpp``; the
behaviour is that of :mod:`hdl.timer`.
"""

from __future__ import annotations

from hdl.spec import timer as _spec

from . import NativeModel, _cores

__all__ = ["IntervalTimerModel"]


class IntervalTimerModel(NativeModel, _cores.IntervalTimer):
    """Cycle-exact model of the interval timer.

    Parameters
    ----------
    period : int
        Reset value of the period and the counter (cycles - 1), as the RTL.

    Attributes
    ----------
    cycle : int
        Clock edges applied since reset.
    irq : bool
        TO & ITO.

    Methods ``read(offset)``, ``write(offset, data, byteenable=0xF)``,
    ``tick(n=1)``, ``next_event(limit)`` (edges until the irq changes by
    itself, or None) and ``state()`` are native.
    """

    __slots__ = ()

    def __init__(self, *, period=49_999):
        _spec.describe(period=period)          # the description's checks and messages
        super().__init__(period)
