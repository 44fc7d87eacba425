"""Golden model of :class:`hdl.sysid.SysID`: constant ID registers and a scratch
word. Native: ``hdl/model/csrc/sysid.hpp``; the constants are in
:mod:`hdl.spec.sysid`."""

from __future__ import annotations

from hdl.spec import sysid as _spec

from . import NativeModel, _cores

__all__ = ["SysIDModel"]


class SysIDModel(NativeModel, _cores.SysID):
    """Cycle-exact model of the System ID core.

    Parameters
    ----------
    version : int
        Design version (major << 16 | minor << 8 | patch).
    clock_hz : int
        System clock frequency (Hz).
    """

    __slots__ = ()

    def __init__(self, *, version, clock_hz):
        _spec.describe(version=version, clock_hz=clock_hz)
        super().__init__(version, clock_hz)
