"""Link-core driver (:mod:`hdl.link`, ``docs/link_core.md``): the MAC end of
the PC link, as lwIP's ``low_level_input`` / ``low_level_output`` see it.

RX: the core holds one frame; :meth:`receive` reads its length, its words
(``rx_data`` advances by itself) and releases the buffer. TX: :meth:`send`
writes the words, the length and ``send``. Every address, field and the
buffer size come from the register description (``hdl/spec/link.py``).

The driver's own work is charged on its meter: one call per method plus,
per 32-bit word, the copy loop to or from the pbuf (a load or store, two
ALU operations for the pointer and the count, a taken branch); the bus
transfers take what the bus takes.
"""

from __future__ import annotations

from ._base import Driver, check_int

__all__ = ["Link", "LinkError"]


class LinkError(RuntimeError):
    """The link core refused a frame (too long, or the TX side is busy)."""


class Link(Driver):
    """The link core: one RX and one TX frame buffer, one IRQ.

    Parameters
    ----------
    hal : firmware.hal.HAL
    name : str
    meter : CostMeter, optional
    """

    kind = "link"

    def __init__(self, hal, name: str = "link", *, meter=None):
        super().__init__(hal, name, meter=meter)
        r = self.regs
        self._status = r.status.address
        self._rx_len, self._rx_data = r.rx_len.address, r.rx_data.address
        self._rx_ctrl, self._tx_len = r.rx_ctrl.address, r.tx_len.address
        self._tx_data, self._tx_ctrl = r.tx_data.address, r.tx_ctrl.address
        self._flags = r.flags.address
        self._bit = {f.name: 1 << f.shift for f in r.flags.fields}
        st = {f.name: f for f in r.status.fields}
        self._rx_full = 1 << st["rx_full"].shift
        self._tx_busy = 1 << st["tx_busy"].shift
        self._release = r.rx_ctrl.pack(release=1)
        self._send = r.tx_ctrl.pack(send=1)
        self._len_mask = (1 << r.rx_len.field("value").width) - 1
        #: bytes of a frame buffer (the geometry register's reset value)
        self.frame_bytes = r.geometry.field("frame_bytes").reset
        self.event_names = tuple(self._bit)
        if meter is not None:
            from firmware.cost import CostMeter
            self._word_cycles = CostMeter(meter.model).mem(load=1).iops(alu=2).branch(
                taken=1).take()
        else:
            self._word_cycles = 0

    def bit(self, event: str) -> int:
        """The flags / irq_en bit of ``event`` (one of :attr:`event_names`)."""
        try:
            return self._bit[event]
        except KeyError:
            raise ValueError(f"link event {event!r}, expected one of "
                             f"{list(self._bit)}") from None

    def enable_irq(self, *events: str) -> None:
        """Enable the IRQ of ``events`` (the others off)."""
        self._charge()
        mask = 0
        for e in events:
            mask |= self.bit(e)
        self.regs.irq_en.write(mask)

    def pending(self) -> int:
        """The flags word (one bus read)."""
        self._charge()
        return self._rd(self._flags)

    def ack(self, mask: int) -> None:
        """Clear the flags of ``mask`` (RW1C, one bus write)."""
        self._charge()
        self._wr(self._flags, mask)

    def receive(self) -> bytes | None:
        """The frame held in the RX buffer, the buffer then released; None if
        there is none (one status read)."""
        self._charge()
        if not self._rd(self._status) & self._rx_full:
            return None
        n = self._rd(self._rx_len) & self._len_mask
        words = (n + 3) // 4
        data = self.hal.read_many((self._rx_data,) * words)
        self._wr(self._rx_ctrl, self._release)
        if self._meter is not None:
            self._meter.cycles(words * self._word_cycles)
        return b"".join(w.to_bytes(4, "little") for w in data)[:n]

    def tx_busy(self) -> bool:
        self._charge()
        return bool(self._rd(self._status) & self._tx_busy)

    def send(self, frame: bytes) -> None:
        """Send ``frame`` (1..frame_bytes bytes); :class:`LinkError` if the
        previous frame is still on the stream (the caller waits for
        ``tx_done``) or the frame does not fit."""
        n = len(frame)
        check_int("link frame length (bytes)", n, 1, self.frame_bytes)
        self._charge()
        if self._rd(self._status) & self._tx_busy:
            raise LinkError("link: send while the previous frame is still on the stream")
        words = (n + 3) // 4
        pad = bytes(frame) + bytes(words * 4 - n)
        self.hal.write_many((self._tx_data,) * words,
                            [int.from_bytes(pad[4 * i:4 * i + 4], "little")
                             for i in range(words)])
        self._wr(self._tx_len, n)
        self._wr(self._tx_ctrl, self._send)
        if self._meter is not None:
            self._meter.cycles(words * self._word_cycles)
