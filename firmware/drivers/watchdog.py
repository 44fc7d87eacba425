"""Safety-watchdog driver (:mod:`hdl.watchdog`).

Arm with the two-write key sequence, then kick at least once per timeout.
A fault (missed kick or bad key) drives every DAC channel to 0 V in
hardware; it is latched until :meth:`arm` is called again.
"""

from __future__ import annotations

from typing import NamedTuple

from hdl.spec.watchdog import KICK_KEY, UNLOCK_KEY

from ._base import Driver, check_int, check_bool

__all__ = ["Watchdog", "WatchdogStatus", "KICK_KEY", "UNLOCK_KEY"]


class WatchdogStatus(NamedTuple):
    armed: bool
    fault: bool
    timeout: bool       # fault cause: not kicked in time
    badkey: bool        # fault cause: wrong key while armed
    unlocked: bool


class Watchdog(Driver):
    """Key-protected safety watchdog.

    Parameters
    ----------
    hal : firmware.hal.HAL
    name : str
    """

    kind = "watchdog"

    def __init__(self, hal, name: str = "watchdog", *, meter=None):
        super().__init__(hal, name, meter=meter)
        self._key_addr = self.regs.key.address

    def set_timeout(self, cycles: int) -> None:
        """Timeout in cycles (1..2**32-1), used from the next arm or kick."""
        self._charge()
        reg = self.regs.timeout
        reg.write(check_int("watchdog timeout (cycles)", cycles, 1,
                            (1 << reg.field("value").width) - 1))

    def arm(self, timeout: int | None = None, *, irq: bool = True) -> None:
        """(Re-)arm: optional timeout, IRQ enable, then UNLOCK_KEY, KICK_KEY.

        Clears a latched fault and its causes.
        """
        if timeout is not None:
            self.set_timeout(timeout)
        self._charge()
        self.regs.control.write_fields(ien=int(check_bool("irq", irq)))
        self.regs.key.write(UNLOCK_KEY)
        self.regs.key.write(KICK_KEY)

    def kick(self) -> None:
        """Reload the count (one bus write)."""
        m = self._meter
        if m is not None:
            m.cycles(self._call_cycles)
        self._wr(self._key_addr, KICK_KEY)

    def status(self) -> WatchdogStatus:
        self._charge()
        f = self.regs.status.read_fields()
        return WatchdogStatus(*(bool(f[k]) for k in WatchdogStatus._fields))

    def remaining(self) -> int:
        """Cycles left before the trip (0 when disarmed)."""
        self._charge()
        return self.regs.count.read()

    def fault(self) -> bool:
        return self.status().fault
