"""Golden model of :class:`hdl.intc.InterruptController`.

The controller is combinational from its lines to ``irq``; only ``enable``
and ``swirq`` are state. Set the hardware lines with :attr:`irq_in`.
Native: ``hdl/model/csrc/intc.hpp``.
"""

from __future__ import annotations

from hdl.spec import intc as _spec

from . import NativeModel, _cores

__all__ = ["InterruptControllerModel"]


class InterruptControllerModel(NativeModel, _cores.InterruptController):
    """Cycle-exact model of the interrupt controller.

    Parameters
    ----------
    lines : int
        Number of IRQ lines, 1..32.

    Attributes
    ----------
    irq_in : int
        The IRQ lines (settable; bits above ``lines`` are dropped).
    pending : int
        ``(irq_in | swirq) & enable``.
    irq : bool
        ``pending != 0``.
    cycle : int
    """

    __slots__ = ()

    def __init__(self, *, lines=32):
        _spec.describe(lines=lines)
        super().__init__(lines)
