"""Hardware safety watchdog: a firmware stall cannot leave a motor running.

Once armed, firmware must write the kick key to ``key`` at least once every
``timeout`` cycles. If it does not — or writes anything else to ``key`` — the
watchdog *trips*: ``fault`` goes high, which the SoPC wires to the DAC's
``force_safe`` input, so the hardware itself drives the 0 V code to every
motor channel; the fault flag and its cause are latched, the IRQ (if enabled)
is raised, and the outputs stay safe until firmware re-arms the watchdog with
the two-write key sequence. Nothing else clears the fault, and an armed
watchdog cannot be disarmed by software (only by a fault, or a reset).

Reset state: disarmed, no fault (the DAC then follows firmware writes; its
codes reset to 0 V). Firmware arms the watchdog at start-up.

Exact timing: the write that arms or kicks loads the count with ``T =
max(timeout, 1)`` at its edge; the count decrements every cycle; ``fault``
rises exactly ``T`` cycles after that edge. A kick in the same cycle as the
trip loses (the trip wins). The ``timeout`` register may be written at any
time; the value is used at the next arm or kick.

Key protocol (writes to ``key``, all 32 bits; a partial write is a wrong key):

* armed: ``KICK_KEY`` reloads the count; any other value trips (cause BADKEY);
* disarmed (after reset or a fault): ``UNLOCK_KEY`` followed by ``KICK_KEY``
  as the *next* write to ``key`` arms (clearing fault and causes); any other
  write restarts the sequence.
"""

from __future__ import annotations

from amaranth.hdl import Signal, Mux

from .peripheral import Peripheral
from .spec import watchdog as spec
from .spec.watchdog import KICK_KEY, UNLOCK_KEY

__all__ = ["Watchdog", "KICK_KEY", "UNLOCK_KEY"]


class Watchdog(Peripheral):
    """Safety watchdog with key-protected kick and re-arm.

    Parameters
    ----------
    name : str
    **params
        Those of :func:`hdl.spec.watchdog.describe`: ``timeout``, the reset
        value of the ``timeout`` register, in cycles.

    Registers and keys: :mod:`hdl.spec.watchdog` (reference:
    ``build/registers.md``).

    Members
    -------
    fault : Out(1)
        Latched fault (the description's ``fault`` wire): the SoPC wires it to
        the DAC's ``force_safe``.
    irq : Out(1)
        fault & ien.
    """

    def __init__(self, *, name="watchdog", **params):
        super().__init__(spec.describe(**params), name=name)
        self.timeout = self.core.params["timeout"]

    def elaborate(self, platform):
        m = super().elaborate(platform)
        r = self.bank
        armed = Signal()
        fault = Signal()
        c_timeout = Signal()
        c_badkey = Signal()
        unlocked = Signal()
        tval = r["timeout"]["value"].data
        count = Signal.like(r["count"]["value"].r_data, name="count")
        t_eff = Signal.like(tval, name="t_eff", init=0)
        m.d.comb += t_eff.eq(Mux(tval == 0, 1, tval))
        key_wr = r["key"].w_stb
        key = r["key"]["value"].w_data
        with m.If(armed):
            with m.If(count == 1):
                m.d.sync += [fault.eq(1), armed.eq(0), c_timeout.eq(1), count.eq(0)]
            with m.Elif(key_wr):
                with m.If(key == KICK_KEY):
                    m.d.sync += count.eq(t_eff)
                with m.Else():
                    m.d.sync += [fault.eq(1), armed.eq(0), c_badkey.eq(1), count.eq(0)]
            with m.Else():
                m.d.sync += count.eq(count - 1)
        with m.Elif(key_wr):
            with m.If(unlocked & (key == KICK_KEY)):
                m.d.sync += [armed.eq(1), fault.eq(0), c_timeout.eq(0), c_badkey.eq(0),
                             unlocked.eq(0), count.eq(t_eff)]
            with m.Else():
                m.d.sync += unlocked.eq(key == UNLOCK_KEY)
        m.d.comb += [
            r["status"]["armed"].r_data.eq(armed),
            r["status"]["fault"].r_data.eq(fault),
            r["status"]["timeout"].r_data.eq(c_timeout),
            r["status"]["badkey"].r_data.eq(c_badkey),
            r["status"]["unlocked"].r_data.eq(unlocked),
            r["count"]["value"].r_data.eq(count),
            self.fault.eq(fault),
            self.irq.eq(fault & r["control"]["ien"].data),
        ]
        return m
