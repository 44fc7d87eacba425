"""System ID driver: check that the firmware talks to the design it was built for.

Ref: the System ID core of :mod:`hdl.sysid` (``id``, ``version``,
``clock_hz``, ``scratch``).
"""

from __future__ import annotations

from typing import NamedTuple

from hdl.spec.sysid import SYSID_MAGIC

from ._base import Driver, check_int

__all__ = ["SysID", "SysIDInfo", "SysIDError", "MAGIC"]

#: The magic number the firmware expects: ASCII "OMNI" (from the register
#: description, as a C build would have it from its generated headers).
MAGIC = SYSID_MAGIC


class SysIDError(RuntimeError):
    """The hardware is not the expected design (magic, version or clock)."""


class SysIDInfo(NamedTuple):
    magic: int
    version: tuple          # (major, minor, patch)
    clock_hz: int


class SysID(Driver):
    """System ID core.

    Parameters
    ----------
    hal : firmware.hal.HAL
    name : str
    """

    kind = "sysid"

    def __init__(self, hal, name: str = "sysid", *, meter=None):
        super().__init__(hal, name, meter=meter)

    def info(self) -> SysIDInfo:
        """Read magic, version and clock (3 bus reads)."""
        self._charge()
        r = self.regs
        v = r.version.read_fields()
        return SysIDInfo(r.id.read(), (v["major"], v["minor"], v["patch"]), r.clock_hz.read())

    def check(self, *, clock_hz: int | None = None, version: int | None = None) -> SysIDInfo:
        """Check the magic number and the clock (default: the memory map's).

        ``version`` (``major << 16 | minor << 8 | patch``), if given, must match.
        Raises :class:`SysIDError` naming what differs.
        """
        want_clk = self.clock_hz if clock_hz is None else check_int(
            "clock_hz", clock_hz, 1, 2**32 - 1)
        info = self.info()
        if info.magic != MAGIC:
            raise SysIDError(f"sysid magic {info.magic:#010x}, expected {MAGIC:#010x} "
                             f"('OMNI'): not the omnisopc design")
        if info.clock_hz != want_clk:
            raise SysIDError(f"sysid clock_hz {info.clock_hz!r}, expected {want_clk!r}")
        if version is not None:
            have = info.version[0] << 16 | info.version[1] << 8 | info.version[2]
            if have != version:
                raise SysIDError(f"sysid version {have:#08x}, expected {version:#08x}")
        return info

    def scratch(self, value: int | None = None) -> int:
        """Write (if given) then read back the scratch register."""
        self._charge()
        if value is not None:
            self.regs.scratch.write(check_int("scratch value", value, 0, 2**32 - 1))
        return self.regs.scratch.read()
