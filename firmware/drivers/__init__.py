"""Device drivers: one per IP core of the SoPC, over :class:`firmware.hal.HAL`.

===================== ================================ =========================
module                class                            IP (memory-map kind)
===================== ================================ =========================
:mod:`.sysid`         :class:`SysID`                   ``sysid``
:mod:`.intc`          :class:`InterruptController`     ``interrupt_controller``
:mod:`.timer`         :class:`IntervalTimer`           ``interval_timer``
:mod:`.watchdog`      :class:`Watchdog`                ``watchdog``
:mod:`.dac`           :class:`DAC`                     ``dac``
:mod:`.qep`           :class:`QEP`                     ``qep``
===================== ================================ =========================

See ``docs/firmware.md``.
"""

from .sysid import SysID, SysIDError, SysIDInfo
from .intc import InterruptController
from .timer import IntervalTimer, TimerStatus
from .watchdog import Watchdog, WatchdogStatus
from .dac import DAC, DACStatus
from .qep import QEP, QEPSnapshot, QEPStatus, Capture, unit_velocity, capture_velocity
from .link import Link, LinkError

__all__ = ["SysID", "SysIDError", "SysIDInfo", "InterruptController", "IntervalTimer",
           "TimerStatus", "Watchdog", "WatchdogStatus", "DAC", "DACStatus", "QEP",
           "QEPSnapshot", "QEPStatus", "Capture", "unit_velocity", "capture_velocity", "Link",
           "LinkError"]
