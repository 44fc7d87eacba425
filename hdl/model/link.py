"""Golden model of :class:`hdl.link.Link`.

Exact to the cycle for every register, the stream pins and the irq;
``tick(n)`` jumps over the idle core. Native: ``hdl/model/csrc/link.hpp``;
the layout and the buffer size are in :mod:`hdl.spec.link`.
"""

from __future__ import annotations

from hdl.spec import link as _spec

from . import NativeModel, _cores

__all__ = ["LinkModel"]


class LinkModel(NativeModel, _cores.Link):
    """Cycle-exact model of the link core.

    Attributes
    ----------
    cycle : int
    rx_data, rx_valid, rx_last, rx_err : int
        The RX stream inputs (settable; sampled at the next edge).
    tx_data, tx_valid, tx_last : int
        The TX stream outputs now.
    irq : bool

    Methods ``read``, ``write``, ``tick``, ``next_event`` and ``state()`` are
    native (a read of ``rx_data`` advances the read pointer at the next edge,
    as the RTL's).
    """

    __slots__ = ()

    def __init__(self):
        _spec.describe()
        super().__init__()
