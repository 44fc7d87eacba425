"""Safety-watchdog driver (:mod:`hdl.watchdog`).

Arm with the two-write key sequence, then kick at least once per timeout.
A fault (missed kick or bad key) drives every DAC channel to 0 V in
hardware; it is latched until :meth:`arm` is called again.
"""

from __future__ import annotations

from typing import NamedTuple

from hdl.spec.watchdog import KICK_KEY, UNLOCK_KEY   # plain constants, no Signals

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

    def set_timeout(self, cycles: int) -> None:
        """Timeout in cycles (1..2**32-1), used from the next arm or kick."""
        self._charge()
        self._wr("timeout", check_int("watchdog timeout (cycles)", cycles, 1, 2**32 - 1))

    def arm(self, timeout: int | None = None, *, irq: bool = True) -> None:
        """(Re-)arm: optional timeout, IRQ enable, then UNLOCK_KEY, KICK_KEY.

        Clears a latched fault and its causes.
        """
        if timeout is not None:
            self.set_timeout(timeout)
        self._charge()
        self._wr("control", self._pack("control", ien=int(check_bool("irq", irq))))
        self._wr("key", UNLOCK_KEY)
        self._wr("key", KICK_KEY)

    def kick(self) -> None:
        """Reload the count (one bus write)."""
        self._charge()
        self._wr("key", KICK_KEY)

    def status(self) -> WatchdogStatus:
        self._charge()
        f = self._fields("status")
        return WatchdogStatus(*(bool(f[k]) for k in WatchdogStatus._fields))

    def remaining(self) -> int:
        """Cycles left before the trip (0 when disarmed)."""
        self._charge()
        return self._rd("count")

    def fault(self) -> bool:
        return self.status().fault
