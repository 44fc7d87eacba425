"""Description of the Nios-style interrupt controller (behaviour: :mod:`hdl.intc`).

It is the SoPC's interrupt sink (``irq_sink``): the SoPC gathers the irq of
every core with an IRQ number into its ``irq_in`` wire (bit n = IRQ n),
and its own irq is the CPU's interrupt line.
"""

from __future__ import annotations

from .base import Field, Register, Wire, core, R, RW

__all__ = ["describe", "IRQ_IN"]

#: The interrupt sink's input vector (a wire the SoPC drives from every core's irq).
IRQ_IN = "irq_in"


def describe(*, lines=32):
    """The interrupt controller with ``lines`` IRQ lines (1..32)."""
    if isinstance(lines, bool) or not isinstance(lines, int) or not 1 <= lines <= 32:
        raise ValueError(f"InterruptController lines must be an integer in 1..32, "
                         f"not {lines!r}")
    items = [
        Register("status", "Raw level of the hardware IRQ lines",
                 [Field("raw", lines, R, desc="Raw IRQ line n")], offset=0),
        Register("enable", "Per-line interrupt enable",
                 [Field("mask", lines, RW, desc="Enable IRQ line n")], offset=1),
        Register("pending", "Pending lines: (raw | swirq) & enable",
                 [Field("mask", lines, R, desc="IRQ line n is pending")], offset=2),
        Register("swirq", "Software-forced IRQ lines (ORed into the raw lines)",
                 [Field("mask", lines, RW, desc="Force IRQ line n")], offset=3),
        Register("active", "Lowest-numbered pending line, for ISR dispatch",
                 [Field("num", 5, R, desc="Lowest pending line (0 if none)"),
                  Field("valid", 1, R, shift=31, desc="Some line is pending")], offset=4),
    ]
    return core("interrupt_controller", "Nios-style interrupt controller: status, enable, "
                "pending, software IRQs", dict(lines=lines), items, irq=True, irq_sink=True,
                wires=(Wire(IRQ_IN, lines, "in", "IRQ line n: the irq of the core with IRQ "
                            "number n (the SoPC zero-extends its vector)"),))


#: The parameters that give this core its widest register layout (the one
#: ``layout.hpp`` describes to the native models, :mod:`hdl.spec.codegen`).
WIDEST = dict(lines=32)
