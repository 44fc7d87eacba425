"""Golden model of :class:`hdl.watchdog.Watchdog`.

Exact to the cycle; ``tick(n)`` jumps over the count-down. The output
:attr:`fault` feeds the DAC model's ``force_safe``. Native:
``hdl/model/csrc/watchdog.hpp``; the keys are in :mod:`hdl.spec.watchdog`.
"""

from __future__ import annotations

from hdl.spec import watchdog as _spec

from . import NativeModel, _cores

__all__ = ["WatchdogModel"]


class WatchdogModel(NativeModel, _cores.Watchdog):
    """Cycle-exact model of the safety watchdog.

    Parameters
    ----------
    timeout : int
        Reset value of the ``timeout`` register (cycles).

    Attributes
    ----------
    cycle : int
    fault : bool
        The latched fault (wired to the DAC's ``force_safe``).
    irq : bool
        fault & ien.

    Methods ``read``, ``write``, ``tick``, ``next_event`` (edges until
    ``fault`` or the irq changes by itself, or None) and ``state()`` are native.
    """

    __slots__ = ()

    def __init__(self, *, timeout=500_000):
        _spec.describe(timeout=timeout)
        super().__init__(timeout)
