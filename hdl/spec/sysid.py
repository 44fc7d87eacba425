"""Description of the System ID core: magic number, design version, clock frequency."""

from __future__ import annotations

from .base import Field, Register, core, R, RW

__all__ = ["describe", "SYSID_MAGIC", "SCRATCH_RESET"]

#: ASCII "OMNI"
SYSID_MAGIC = 0x4F4D4E49
#: Reset value of the scratch register
SCRATCH_RESET = 0x12345678


def describe(*, version, clock_hz):
    """The System ID core of a design of ``version`` (major << 16 | minor << 8 |
    patch) clocked at ``clock_hz``."""
    for what, value in (("version", version), ("clock_hz", clock_hz)):
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 2**32:
            raise ValueError(f"SysID {what} must be an integer in 0..2**32-1, not {value!r}")
    items = [
        Register("id", f"Magic number 0x{SYSID_MAGIC:08X} (ASCII 'OMNI')",
                 [Field("value", 32, R, reset=SYSID_MAGIC, desc="Magic number")]),
        Register("version", "Design version",
                 [Field("patch", 8, R, reset=version & 0xFF, desc="Patch level"),
                  Field("minor", 8, R, reset=(version >> 8) & 0xFF, desc="Minor version"),
                  Field("major", 16, R, reset=version >> 16, desc="Major version")]),
        Register("clock_hz", "System clock frequency in Hz",
                 [Field("value", 32, R, reset=clock_hz, desc="Clock frequency (Hz)")]),
        Register("scratch", "Scratch register: software may store any value here",
                 [Field("value", 32, RW, reset=SCRATCH_RESET, desc="Free for software use")]),
    ]
    return core("sysid", "System ID: magic number, design version and system clock frequency",
                dict(version=version, clock_hz=clock_hz), items)


#: The parameters that give this core its widest register layout (the one
#: ``layout.hpp`` describes to the native models, :mod:`hdl.spec.codegen`).
WIDEST = dict(version=0, clock_hz=50_000_000)
