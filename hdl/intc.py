"""Interrupt controller in the Nios II style: raw lines, enable mask, pending.

The Nios II internal interrupt controller presents ``ipending = irq &
ienable`` to the CPU; this core does the same in front of the SoPC's single
``irq`` output, plus a software-forced IRQ register (for testing ISRs and for
inter-task signalling) and a "lowest pending line" register for a fast ISR
dispatcher. It is purely combinational from the lines to ``irq``: a line that
rises is seen by the CPU in the same cycle. Interrupts are acknowledged at
their source (e.g. writing the timer's ``status``); ``swirq`` bits are cleared
by software.

Registers: :mod:`hdl.spec.intc` (reference: ``build/registers.md``).
"""

from __future__ import annotations

from amaranth.hdl import Signal

from .peripheral import Peripheral
from .spec import intc as spec

__all__ = ["InterruptController"]


class InterruptController(Peripheral):
    """Nios-style interrupt controller (the SoPC's interrupt sink).

    Parameters
    ----------
    name : str
    **params
        Those of :func:`hdl.spec.intc.describe` (``lines``: IRQ lines, bit *n*
        of every register is line *n*).

    Members
    -------
    irq_in : In(lines)
        The IRQ lines of the peripherals (the description's ``irq_in`` wire).
    irq : Out(1)
        To the CPU: any pending line (``active.valid``).
    """

    def __init__(self, *, name="intc", **params):
        super().__init__(spec.describe(**params), name=name)
        self.lines = self.core.params["lines"]

    def elaborate(self, platform):
        m = super().elaborate(platform)
        r = self.bank
        pending = Signal(self.lines)
        m.d.comb += pending.eq((self.irq_in | r["swirq"]["mask"].data) &
                               r["enable"]["mask"].data)
        num = Signal.like(r["active"]["num"].r_data, name="num")
        for n in reversed(range(self.lines)):
            with m.If(pending[n]):
                m.d.comb += num.eq(n)
        m.d.comb += [
            r["status"]["raw"].r_data.eq(self.irq_in),
            r["pending"]["mask"].r_data.eq(pending),
            r["active"]["num"].r_data.eq(num),
            r["active"]["valid"].r_data.eq(pending.any()),
            self.irq.eq(pending.any()),
        ]
        return m
