"""Description of the safety watchdog: registers, keys, its fault wire and IRQ.

Behaviour: :mod:`hdl.watchdog`. The keys are declared here once; the RTL,
the golden model and the firmware driver import them.
"""

from __future__ import annotations

from .base import Field, Register, Wire, core, R, RW, W

__all__ = ["describe", "KICK_KEY", "UNLOCK_KEY"]

#: Written to ``key``: reload the count (armed); second step of the arm sequence.
KICK_KEY = 0x5A5A5A5A
#: Written to ``key``: first step of the arm sequence (a fault while armed).
UNLOCK_KEY = 0xA5A5A5A5


def describe(*, timeout=500_000):
    """The watchdog; ``timeout`` is the reset value of its timeout register (cycles)."""
    if isinstance(timeout, bool) or not isinstance(timeout, int) or not 1 <= timeout < 2**32:
        raise ValueError(f"Watchdog timeout must be an integer in 1..2**32-1 cycles, "
                         f"not {timeout!r}")
    items = [
        Register("status", "Watchdog state and latched fault cause",
                 [Field("armed", 1, R, desc="Armed: firmware must kick in time"),
                  Field("fault", 1, R,
                        desc="Fault latched: DAC outputs forced to 0 V until re-armed"),
                  Field("timeout", 1, R, desc="Fault cause: not kicked in time"),
                  Field("badkey", 1, R, desc="Fault cause: wrong key while armed"),
                  Field("unlocked", 1, R, desc="Unlock key seen: the next kick key arms")],
                 offset=0),
        Register("control", "Interrupt enable",
                 [Field("ien", 1, RW, desc="IRQ enable: irq = fault & ien")], offset=1),
        Register("timeout", "Timeout in cycles (0 acts as 1); used at the next arm or kick",
                 [Field("value", 32, RW, reset=timeout, desc="Timeout (cycles)")], offset=2),
        Register("count", "Cycles left before the watchdog trips",
                 [Field("value", 32, R, desc="Remaining cycles")], offset=3),
        Register("key", f"Kick and arm keys (kick {KICK_KEY:#010X}; arm: {UNLOCK_KEY:#010X} "
                 f"then {KICK_KEY:#010X})".replace("0X", "0x"),
                 [Field("value", 32, W, desc="Key")], offset=4),
    ]
    return core("watchdog", "Safety watchdog: key-protected kick; on timeout forces the DAC "
                "to 0 V", dict(timeout=timeout), items, irq=True,
                wires=(Wire("fault", 1, "out", "latched fault: forces the DAC outputs to 0 V"),),
                clock="counts system clock cycles")


#: The parameters that give this core its widest register layout (the one
#: ``layout.hpp`` describes to the native models, :mod:`hdl.spec.codegen`).
WIDEST = dict()
