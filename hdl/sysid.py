"""System ID peripheral: lets software check it talks to the design it expects."""

from __future__ import annotations

from .peripheral import Peripheral
from .regs import Register, Field, Access

__all__ = ["SysID", "SYSID_MAGIC", "SCRATCH_RESET"]

from .spec.sysid import SYSID_MAGIC, SCRATCH_RESET


class SysID(Peripheral):
    """Read-only identification registers.

    Parameters
    ----------
    version : int
        Design version (major << 16 | minor << 8 | patch).
    clock_hz : int
        Frequency of the system clock, so firmware can derive timer periods.
    """

    kind = "sysid"
    desc = "System ID: magic number, design version and system clock frequency"

    def __init__(self, *, name="sysid", version, clock_hz):
        for what, value in (("version", version), ("clock_hz", clock_hz)):
            if not isinstance(value, int) or not 0 <= value < 2**32:
                raise ValueError(f"SysID {what} must be an integer in 0..2**32-1, "
                                 f"not {value!r}")
        self.version = version
        self.clock_hz = clock_hz
        super().__init__(name=name, registers=[
            Register("id", "Magic number 0x4F4D4E49 (ASCII 'OMNI')",
                     [Field("value", 32, Access.R, desc="Magic number")]),
            Register("version", "Design version",
                     [Field("patch", 8, Access.R, desc="Patch level"),
                      Field("minor", 8, Access.R, desc="Minor version"),
                      Field("major", 16, Access.R, desc="Major version")]),
            Register("clock_hz", "System clock frequency in Hz",
                     [Field("value", 32, Access.R, desc="Clock frequency (Hz)")]),
            Register("scratch", "Scratch register: software may store any value here",
                     [Field("value", 32, Access.RW, reset=SCRATCH_RESET,
                            desc="Free for software use")]),
        ])

    def elaborate(self, platform):
        m = super().elaborate(platform)
        r = self.bank
        m.d.comb += [
            r["id"]["value"].r_data.eq(SYSID_MAGIC),
            r["version"]["patch"].r_data.eq(self.version & 0xFF),
            r["version"]["minor"].r_data.eq((self.version >> 8) & 0xFF),
            r["version"]["major"].r_data.eq(self.version >> 16),
            r["clock_hz"]["value"].r_data.eq(self.clock_hz),
        ]
        return m
