"""Golden model of the QEP decoder block (:mod:`hdl.qep`), exact to the cycle.

The model is native (``hdl/model/csrc/qep.cpp``, :class:`hdl.model._cores.QEP`);
this module is its Python face for the tests and tools, and re-exports the
QEP register layout of :mod:`hdl.spec.qep` (word offsets, channel stride, bit
positions), from which the native model's ``layout.hpp`` is generated too.

Cycle semantics (identical to the RTL)
--------------------------------------
* :meth:`QEPModel.read` returns what a bus read whose first cycle is the
  current cycle returns: the state after the edges so far. Reads have no side
  effects.
* :meth:`QEPModel.write` is applied at the next clock edge, together with
  the hardware update of that edge: command fields (``load``, ``cmd``,
  ``snapshot``, ``irq_force``) act at that edge; a new RW configuration value
  is used by the logic from the following cycle; a RW1C clear and a hardware
  set of the same flag at the same edge leave the flag set.
* :meth:`QEPModel.tick` advances clock edges with the current pins. With the
  pins constant it steps cycle by cycle only until the synchronizers and
  filters have settled, then jumps arithmetically (unit timer, capture
  prescaler and timer, watchdog), identically to stepping one by one.
"""

from __future__ import annotations

from types import SimpleNamespace

from hdl.spec.qep import (CAP_MAX, CAP_PERIOD, CAP_W, CH_BASE, CH_REGS, CH_STRIDE, CMD, CTRL,
                          FILT_W, FLAGS, GLOBAL_REGS, INFO, MAX_CHANNELS, MODE_DIR, MODE_X1,
                          MODE_X2, MODE_X4, NFLAGS, PERR_MAX, PERR_W, PRE_W, SNAP_CAP, STATUS,
                          UPC_W, UT_W, WD_W, check_channels, reg_offset)

from . import NativeModel, _cores

__all__ = ["QEPModel", "QEPTDMModel", "QEPChannelState", "GLOBAL_REGS", "CH_REGS", "CH_BASE", "CH_STRIDE",
           "FLAGS", "NFLAGS", "CTRL", "STATUS", "CMD", "CAP_PERIOD", "SNAP_CAP", "INFO",
           "MODE_X4", "MODE_X2", "MODE_X1", "MODE_DIR", "MAX_CHANNELS", "CAP_MAX", "PERR_MAX",
           "FILT_W", "PERR_W", "WD_W", "CAP_W", "PRE_W", "UPC_W", "UT_W", "reg_offset"]

class QEPChannelState(SimpleNamespace):
    """A snapshot of one channel's state, under the RTL's names
    (:class:`hdl.qep.QEPChannel`): the configuration ``ctrl``, ``max``,
    ``ut_period``, ``wd_timeout``, ``irq_en``, the ``flags``, the counter
    (``pos``, ``dir``, ``dir_known``, ``idx_pos``, ``idx_seen``, ``perr_count``), the unit
    timer (``ut_cnt``, ``acc``, ``ut_pos``, ``ut_delta``), the capture unit
    (``pre``, ``timer``, ``upc``, ``cdir``, ``cap_period``, ``cap_povf``,
    ``cap_pdchg``), the watchdog ``wd``, the snapshot registers, and the
    input filters ``fa``, ``fb``, ``fi`` (each with ``s1``, ``s2``, ``out``,
    ``cnt``). Changing it does not change the model."""


class _Block(NativeModel):
    """What both QEP models' Python faces add: the channel count checked with
    the description's error, ``n``."""

    __slots__ = ()

    def __init__(self, *, channels=3):
        check_channels(channels)
        super().__init__(channels)

    @property
    def n(self) -> int:
        return self.channels


class QEPModel(_Block, _cores.QEP):
    """Cycle-exact model of :class:`hdl.qep.QEP` (bus-visible registers, irq).

    Parameters
    ----------
    channels : int
        Number of channels, 1..8 (as the RTL).

    Attributes
    ----------
    a, b, index : int
        Input pins as bit vectors (bit i = channel i); set them, then tick.
    n : int
        Number of channels.
    ch : list of QEPChannelState
        The channels' state now (a snapshot).
    cycle : int
        Clock edges applied since reset.
    irq : bool
        Some channel has an enabled flag set.

    Methods ``read(offset)`` (0 for holes and write-only registers; the RTL
    also answers SLVERR for holes), ``write(offset, data, byteenable=0xF)``
    (acts at the next edge), ``tick(n=1)``, ``next_event(limit)`` (cycles
    until ``irq`` next changes with the pins held, or None if not within
    ``limit``), ``next_event_bound(limit)`` (a lower bound of it, exact with
    settled inputs: what the event-driven backend asks) and ``state()`` are
    native.
    """

    __slots__ = ()

    @property
    def ch(self) -> list:
        """Every channel's state now, as :class:`QEPChannelState` snapshots."""
        out = []
        for k in range(self.channels):
            s = self.channel_state(k)
            filters = {f: SimpleNamespace(**{x: s.pop(f"{f}_{x}") for x in
                                             ("s1", "s2", "out", "cnt")})
                       for f in ("fa", "fb", "fi")}
            out.append(QEPChannelState(**s, **filters))
        return out


class QEPTDMModel(_Block, _cores.QEPTDM):
    """Cycle-exact model of :class:`hdl.qep_tdm.QEPTDM`, the time-multiplexed
    block (``hdl/model/csrc/qep_tdm.hpp`` has its cycle semantics).

    As :class:`QEPModel`, plus the bus waits: ``wait(offset, write=False)`` is
    the number of cycles of ``waitrequest`` before a transfer of ``offset``
    starting now samples; tick that many cycles, then ``read`` or ``write``.
    ``phases`` (P = max(channels, 2)) and ``clear_end`` (the first cycle after
    the reset's clear) describe its time base; ``channel_state(k)`` is every
    state variable of channel ``k`` under the RTL's names.
    """

    __slots__ = ()
