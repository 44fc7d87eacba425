"""System ID peripheral: lets software check it talks to the design it expects.

Registers, the magic number and the reset values: :mod:`hdl.spec.sysid`
(reference: ``build/registers.md``). The identification registers read the
values their fields declare as ``reset``.
"""

from __future__ import annotations

from .peripheral import Peripheral
from .spec import sysid as spec
from .spec.sysid import SYSID_MAGIC, SCRATCH_RESET

__all__ = ["SysID", "SYSID_MAGIC", "SCRATCH_RESET"]


class SysID(Peripheral):
    """Read-only identification registers and a scratch register.

    Parameters
    ----------
    name : str
    **params
        Those of :func:`hdl.spec.sysid.describe`: ``version`` (major << 16 |
        minor << 8 | patch) and ``clock_hz`` (so firmware can derive timer
        periods).
    """

    def __init__(self, *, name="sysid", **params):
        super().__init__(spec.describe(**params), name=name)
        self.version = self.core.params["version"]
        self.clock_hz = self.core.params["clock_hz"]

    def elaborate(self, platform):
        m = super().elaborate(platform)
        self.drive_constants(m, "id", "version", "clock_hz")
        return m
