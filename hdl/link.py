"""Frame link: the on-chip end of the PC network interface (paper §4: the
SoPC talks TCP/IP to the PC; the MAC's frame buffers are what the CPU sees).

Two frame buffers of :data:`~hdl.spec.link.FRAME_BYTES` bytes, each one
block RAM of 256 x 32 bits (two SB_RAM40_4K on an iCE40, one M9K on a
Cyclone IV), sit between a byte stream of frames (the board pins, a MAC's
(G)MII side: one byte per cycle while valid, no back-pressure) and the
registers. The CPU reads and writes the buffers a word at a time, so a
1024-byte frame is 256 bus transfers and no register is wider than its
field; the read path is the register bank's (registered, one AND-OR).

Registers, fields and event sources: :mod:`hdl.spec.link` (reference:
``build/registers.md``). Edge by edge:

RX
    A byte with ``rx_valid`` is taken at the edge that samples it. The first
    byte of a frame decides its fate: if the RX buffer holds a frame
    (``status.rx_full``) the whole frame is dropped and ends with the
    ``rx_overrun`` event. Otherwise its bytes go to the buffer, assembled into
    words (lanes 0..2 in a register, the word written with lane 3 or with the
    last byte; lanes after a last byte are 0). A byte with ``rx_err``, or a
    byte beyond the 1024th, marks the frame bad: it ends with ``rx_error``
    and the buffer stays free. A good frame ends (the edge of its ``rx_last``
    byte) with ``rx_full`` set, ``rx_len`` its length, the read pointer 0
    and the ``rx_frame`` event. ``rx_ctrl.release`` frees the buffer (and
    rewinds the read pointer); a frame taken at the same edge wins.
    ``rx_data`` returns the word at the read pointer, which each read of it
    advances (wrapping after 256 words). The buffer RAM reads synchronously:
    ``rx_data`` is the RAM's output register, loaded at every edge with the
    word at the pointer (before that edge's write), so the word at a new
    pointer is readable from the second cycle after the pointer moved, which
    is when the next transfer can start at the earliest.

TX
    ``tx_data`` writes a word at the write pointer (disabled byte lanes
    write 0) and advances it. ``tx_ctrl.send`` with ``tx_len`` in
    1..1024 starts the frame and rewinds the write pointer: at the edge after
    the send's, byte 0 is on ``tx_data`` with ``tx_valid`` and one byte
    follows per cycle, the last with ``tx_last``; ``status.tx_busy`` falls and
    ``tx_done`` is flagged at the edge that puts the last byte out. A send
    with another length, a send or a ``tx_data`` write while busy, is ignored
    and flagged ``tx_error``. The TX RAM's output register is loaded at every
    edge with the word of the byte counter, whose byte the edge after puts
    out; outside a frame ``tx_data`` is 0, so the pins move only while a
    frame is sent.

Read during write
    The RAMs are simulated non-transparent (a read and a write of one word at
    one edge read the old word), and synthesised with ``no_rw_check``: the
    block RAM does what it does, with no emulation logic (on the iCE40 that
    saved 148 flip-flops and 47 LUTs). No collision is ever visible at the
    pins or in a held frame: TX writes are refused while a frame is sent and
    ``tx_data`` is 0 outside one; RX words are written only while no frame is
    held, and the edge that takes a frame rewinds the read pointer, so the
    output register holds word 0 from the next edge on. Only a read of
    ``rx_data`` while ``status.rx_full`` is 0, or in the very cycle it rises
    (which no driver can do: it learns of the frame from the flag or the
    IRQ), may differ between simulation and silicon: its value is undefined.
"""

from __future__ import annotations

from amaranth.hdl import Signal, Cat, Mux
from amaranth.lib.memory import Memory

from .peripheral import Peripheral
from .regs import EventManager
from .spec import link as spec
from .spec.base import DATA_WIDTH
from .spec.link import FRAME_BYTES, FRAME_WORDS, LEN_WIDTH, EVENTS

__all__ = ["Link"]

#: bits of a RAM word address, of a stream byte, byte lanes per word and their index bits
_WORD_BITS = (FRAME_WORDS - 1).bit_length()
_BYTE = spec.BYTE_BITS
_LANES = DATA_WIDTH // _BYTE
_LANE_BITS = (_LANES - 1).bit_length()
#: Yosys: a read and a write of one address in one cycle need not be emulated (the
#: block RAM's own behaviour is fine: see "Read during write" in the module docstring)
_RAM_ATTRS = {"no_rw_check": 1}


class Link(Peripheral):
    """The link core: RX and TX frame buffers on a byte stream of frames.

    Parameters
    ----------
    name : str

    Members
    -------
    pins : the stream (``rx_data``, ``rx_valid``, ``rx_last``, ``rx_err`` in;
        ``tx_data``, ``tx_valid``, ``tx_last`` out), from the description.
    irq : Out(1)
        ``(flags & irq_en) != 0`` over the events of :data:`hdl.spec.link.EVENTS`.
    """

    def __init__(self, *, name="link", **params):
        super().__init__(spec.describe(**params), name=name)

    def elaborate(self, platform):
        m = super().elaborate(platform)
        r = self.bank
        pins = self.pins
        self.drive_constants(m, "geometry")
        ev = {s.name: Signal(name=f"ev_{s.name}") for s in EVENTS}

        # -- RX ----------------------------------------------------------------
        m.submodules.rx_mem = rx_mem = Memory(shape=DATA_WIDTH, depth=FRAME_WORDS, init=[],
                                              attrs=_RAM_ATTRS)
        rx_wp = rx_mem.write_port()
        rx_rp = rx_mem.read_port()
        rx_full = Signal()
        rx_len = Signal(LEN_WIDTH)
        rx_cnt = Signal(LEN_WIDTH)          # bytes of the arriving frame so far (saturates)
        rx_drop = Signal()                  # the arriving frame found the buffer full
        rx_bad = Signal()                   # the arriving frame had rx_err or is too long
        rx_asm = Signal((_LANES - 1) * _BYTE)   # the lanes before the last of the word
        rd_ptr = Signal(_WORD_BITS)

        first = rx_cnt == 0
        drop = Mux(first, rx_full, rx_drop)
        too_long = rx_cnt[LEN_WIDTH - 1]    # rx_cnt == FRAME_BYTES
        bad = (~first & rx_bad) | pins.rx_err | too_long
        lane = rx_cnt[:_LANE_BITS]
        top = _LANES - 1
        byte = pins.rx_data
        word = Cat(*(Mux(lane == i, byte, Mux(lane > i, rx_asm.word_select(i, _BYTE), 0))
                     for i in range(top)), Mux(lane == top, byte, 0))
        m.d.comb += [
            rx_wp.addr.eq(rx_cnt[_LANE_BITS:_LANE_BITS + _WORD_BITS]),
            rx_wp.data.eq(word),
            rx_wp.en.eq(pins.rx_valid & ~drop & ~too_long & ((lane == top) | pins.rx_last)),
            rx_rp.addr.eq(rd_ptr),
        ]
        with m.If(r["rx_data"].r_stb):
            m.d.sync += rd_ptr.eq(rd_ptr + 1)
        release = r["rx_ctrl"]["release"]
        with m.If(release.w_stb & release.w_data):
            m.d.sync += [rx_full.eq(0), rd_ptr.eq(0)]
        with m.If(pins.rx_valid):
            with m.If(~drop):
                for i in range(top):
                    with m.If(lane == i):
                        m.d.sync += rx_asm.word_select(i, _BYTE).eq(byte)
            with m.If(pins.rx_last):
                m.d.sync += [rx_cnt.eq(0), rx_drop.eq(0), rx_bad.eq(0)]
                with m.If(drop):
                    m.d.comb += ev["rx_overrun"].eq(1)
                with m.Elif(bad):
                    m.d.comb += ev["rx_error"].eq(1)
                with m.Else():
                    m.d.sync += [rx_full.eq(1), rx_len.eq(rx_cnt + 1), rd_ptr.eq(0)]
                    m.d.comb += ev["rx_frame"].eq(1)
            with m.Else():
                m.d.sync += [rx_drop.eq(drop), rx_bad.eq(bad)]
                with m.If(~too_long):
                    m.d.sync += rx_cnt.eq(rx_cnt + 1)

        # -- TX ----------------------------------------------------------------
        m.submodules.tx_mem = tx_mem = Memory(shape=DATA_WIDTH, depth=FRAME_WORDS, init=[],
                                              attrs=_RAM_ATTRS)
        tx_wp = tx_mem.write_port()
        tx_rp = tx_mem.read_port()
        tx_busy = Signal()
        tx_cnt = Signal(LEN_WIDTH)          # the byte the next edge puts out
        wr_ptr = Signal(_WORD_BITS)
        out_valid = Signal()
        out_last = Signal()
        out_lane = Signal(_LANE_BITS)
        tx_len = r["tx_len"]["value"].data
        wdata = r["tx_data"]["value"]
        send = r["tx_ctrl"]["send"]
        m.d.comb += [
            tx_wp.addr.eq(wr_ptr),
            tx_wp.data.eq(wdata.w_data),
            tx_wp.en.eq(wdata.w_stb & ~tx_busy),
            tx_rp.addr.eq(tx_cnt[_LANE_BITS:_LANE_BITS + _WORD_BITS]),
        ]
        with m.If(wdata.w_stb):
            with m.If(tx_busy):
                m.d.comb += ev["tx_error"].eq(1)
            with m.Else():
                m.d.sync += wr_ptr.eq(wr_ptr + 1)
        m.d.sync += out_valid.eq(tx_busy)
        with m.If(tx_busy):
            m.d.sync += [out_lane.eq(tx_cnt[:_LANE_BITS]), out_last.eq(tx_cnt == tx_len - 1),
                         tx_cnt.eq(tx_cnt + 1)]
            with m.If(tx_cnt == tx_len - 1):
                m.d.sync += tx_busy.eq(0)
                m.d.comb += ev["tx_done"].eq(1)
        with m.Else():
            m.d.sync += out_last.eq(0)
        with m.If(send.w_stb & send.w_data):
            with m.If(tx_busy | (tx_len == 0) | (tx_len > FRAME_BYTES)):
                m.d.comb += ev["tx_error"].eq(1)
            with m.Else():
                m.d.sync += [tx_busy.eq(1), tx_cnt.eq(0), wr_ptr.eq(0)]
        out_byte = Signal(_BYTE)
        with m.Switch(out_lane):            # (a case per lane: no shifter)
            for i in range(_LANES):
                with m.Case(i):
                    m.d.comb += out_byte.eq(tx_rp.data.word_select(i, _BYTE))
        m.d.comb += [
            pins.tx_data.eq(Mux(out_valid, out_byte, 0)),
            pins.tx_valid.eq(out_valid),
            pins.tx_last.eq(out_last),
        ]

        # -- registers -----------------------------------------------------------
        m.d.comb += [
            r["status"]["rx_full"].r_data.eq(rx_full),
            r["status"]["rx_busy"].r_data.eq(~first),
            r["status"]["tx_busy"].r_data.eq(tx_busy),
            r["rx_len"]["value"].r_data.eq(rx_len),
            r["rx_data"]["value"].r_data.eq(rx_rp.data),
        ]
        events = EventManager(r, EVENTS)
        m.d.comb += self.irq.eq(events.elaborate(m, Cat(ev[s.name] for s in EVENTS)))
        return m
