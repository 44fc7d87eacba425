"""Description of the interval timer (Intel Interval Timer core register map).

The register map is Intel's, so that firmware written for the Nios II HAL's
``altera_avalon_timer`` driver runs unchanged: its interrupt status (TO in
``status``, cleared by any write) and enable (ITO in ``control``) are the
Intel core's, not the event registers of :func:`hdl.spec.base.event_registers`.
Behaviour: :mod:`hdl.timer`.
"""

from __future__ import annotations

from .base import Field, Register, core, R, RW, W

__all__ = ["describe"]


def describe(*, period=49_999):
    """The timer; ``period`` is the reset value of the period registers (cycles - 1)."""
    if isinstance(period, bool) or not isinstance(period, int) or not 0 <= period < 2**32:
        raise ValueError(f"IntervalTimer period must be an integer in 0..2**32-1, "
                         f"not {period!r}")
    items = [
        Register("status", "Status: TO (timeout occurred) and RUN; any write clears TO",
                 [Field("to", 1, R, desc="Timeout occurred: the counter reached zero (write "
                        "any value to status to clear)"),
                  Field("run", 1, R, desc="The counter is running")], offset=0),
        Register("control", "Control: interrupt enable, continuous mode, start, stop",
                 [Field("ito", 1, RW, desc="IRQ enable: irq = TO & ITO"),
                  Field("cont", 1, RW,
                        desc="Continuous: reload and keep running at zero (else stop)"),
                  Field("start", 1, W,
                        desc="Write 1: start counting from the current counter value"),
                  Field("stop", 1, W, desc="Write 1: stop the counter")], offset=1),
        Register("periodl", "Timeout period - 1, bits 15:0 (a write stops the counter and "
                 "reloads it)",
                 [Field("value", 16, RW, reset=period & 0xFFFF, desc="Period - 1, bits 15:0")],
                 offset=2),
        Register("periodh", "Timeout period - 1, bits 31:16 (a write stops the counter and "
                 "reloads it)",
                 [Field("value", 16, RW, reset=period >> 16, desc="Period - 1, bits 31:16")],
                 offset=3),
        Register("snapl", "Counter snapshot bits 15:0 (write any value to take a coherent "
                 "snapshot)", [Field("value", 16, R, desc="Snapshot, bits 15:0")], offset=4),
        Register("snaph", "Counter snapshot bits 31:16 (write any value to take a coherent "
                 "snapshot)", [Field("value", 16, R, desc="Snapshot, bits 31:16")], offset=5),
    ]
    return core("interval_timer", "Interval timer (Intel Interval Timer core register map, "
                "32-bit counter)", dict(period=period), items, irq=True,
                clock="counts system clock cycles")


#: The parameters that give this core its widest register layout (the one
#: ``layout.hpp`` describes to the native models, :mod:`hdl.spec.codegen`).
WIDEST = dict()
