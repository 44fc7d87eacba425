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
from amaranth.lib.wiring import Out

from .peripheral import Peripheral
from .regs import Register, Field, Access

from .spec.watchdog import KICK_KEY, UNLOCK_KEY

__all__ = ["Watchdog", "KICK_KEY", "UNLOCK_KEY"]


class Watchdog(Peripheral):
    """Safety watchdog with key-protected kick and re-arm.

    Parameters
    ----------
    name : str
    timeout : int
        Reset value of the ``timeout`` register, in cycles (1..2**32-1).

    Registers (word offsets)
    ------------------------
    0 ``status``  bit 0 ``armed`` (R), bit 1 ``fault`` (R; drives the DAC's
                  force_safe), bit 2 ``timeout`` (R; cause: not kicked in time),
                  bit 3 ``badkey`` (R; cause: wrong key while armed), bit 4
                  ``unlocked`` (R; UNLOCK_KEY seen, the next KICK_KEY arms).
    1 ``control`` bit 0 ``ien`` (RW, reset 0): irq = fault & ien.
    2 ``timeout`` bits 31:0 (RW): timeout in cycles (0 acts as 1), used at the
                  next arm or kick.
    3 ``count``   bits 31:0 (R): cycles left before the trip (0 when disarmed).
    4 ``key``     bits 31:0 (W): kick / arm keys (see the module docstring).

    Members
    -------
    fault : Out(1)
        Latched fault: forces the DAC outputs to 0 V.
    irq : Out(1)
    """

    kind = "watchdog"
    desc = "Safety watchdog: key-protected kick; on timeout forces the DAC to 0 V"

    def __init__(self, *, name="watchdog", timeout=500_000):
        if not isinstance(timeout, int) or not 1 <= timeout < 2**32:
            raise ValueError(f"Watchdog timeout must be an integer in 1..2**32-1 cycles, "
                             f"not {timeout!r}")
        self.timeout = timeout
        super().__init__(name=name, registers=[
            Register("status", "Watchdog state and latched fault cause",
                     [Field("armed", 1, Access.R, desc="Armed: firmware must kick in time"),
                      Field("fault", 1, Access.R,
                            desc="Fault latched: DAC outputs forced to 0 V until re-armed"),
                      Field("timeout", 1, Access.R, desc="Fault cause: not kicked in time"),
                      Field("badkey", 1, Access.R, desc="Fault cause: wrong key while armed"),
                      Field("unlocked", 1, Access.R,
                            desc="Unlock key seen: the next kick key arms")], offset=0),
            Register("control", "Interrupt enable",
                     [Field("ien", 1, Access.RW, desc="IRQ enable: irq = fault & ien")],
                     offset=1),
            Register("timeout", "Timeout in cycles (0 acts as 1); used at the next arm "
                     "or kick",
                     [Field("value", 32, Access.RW, reset=timeout, desc="Timeout (cycles)")],
                     offset=2),
            Register("count", "Cycles left before the watchdog trips",
                     [Field("value", 32, Access.R, desc="Remaining cycles")], offset=3),
            Register("key", "Kick and arm keys (kick 0x5A5A5A5A; arm: 0xA5A5A5A5 then "
                     "0x5A5A5A5A)",
                     [Field("value", 32, Access.W, desc="Key")], offset=4),
        ], members={"fault": Out(1), "irq": Out(1)})

    def elaborate(self, platform):
        m = super().elaborate(platform)
        r = self.bank
        armed = Signal()
        fault = Signal()
        c_timeout = Signal()
        c_badkey = Signal()
        unlocked = Signal()
        count = Signal(32)
        t_eff = Signal(32)
        tval = r["timeout"]["value"].data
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
