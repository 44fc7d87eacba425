"""Description of the link core: the on-chip end of the PC network interface.

Two frame buffers (RX and TX, :data:`FRAME_BYTES` each, one block RAM of
:data:`FRAME_WORDS` 32-bit words apiece), their length and status registers,
and the event registers (one IRQ on frame received, TX done, overrun and
errors). Its outside is a byte stream of frames, in and out, on board pins:
``rx_data``/``rx_valid``/``rx_last``/``rx_err`` in, ``tx_data``/``tx_valid``/
``tx_last`` out, one byte per clock while valid, as a MAC's (G)MII side
(no back-pressure: a MAC cannot stall the wire; a frame that finds the RX
buffer full is dropped and counted as an overrun). Behaviour, cycle by
cycle: :mod:`hdl.link`; the frame format the firmware puts in the buffers:
``docs/link.md`` (a frame is at most :data:`FRAME_BYTES`).
"""

from __future__ import annotations

from .base import (DATA_WIDTH, EventSource, Field, Pin, Register, core, event_registers,
                   R, RW, W)

__all__ = ["describe", "FRAME_BYTES", "BYTE_BITS", "FRAME_WORDS", "LEN_WIDTH", "EVENTS"]

#: Bytes of one frame buffer: the longest frame the link carries.
FRAME_BYTES = 1024
#: Bits of a stream byte.
BYTE_BITS = 8
#: Bus words of one frame buffer (the depth of each block RAM).
FRAME_WORDS = FRAME_BYTES * BYTE_BITS // DATA_WIDTH
#: Bits of a frame length (0..FRAME_BYTES).
LEN_WIDTH = FRAME_BYTES.bit_length()

#: The interrupt sources, bit i of flags / irq_en / irq_force.
EVENTS = (
    EventSource("rx_frame", "a frame was received into the RX buffer"),
    EventSource("tx_done", "the last byte of the TX frame is on the stream"),
    EventSource("rx_overrun", "a frame arrived while the RX buffer was full: dropped"),
    EventSource("rx_error", f"a frame with rx_err or longer than {FRAME_BYTES} bytes: "
                "dropped"),
    EventSource("tx_error", "send or tx_data write while sending, or send with a length "
                f"outside 1..{FRAME_BYTES}: ignored"),
)


def describe():
    """The link core (no parameters: the buffers are :data:`FRAME_BYTES` each)."""
    items = [
        Register("status", "Buffer state",
                 [Field("rx_full", 1, R, desc="A received frame is held in the RX buffer "
                        "(until rx_ctrl.release)"),
                  Field("rx_busy", 1, R, desc="A frame is arriving on the RX stream"),
                  Field("tx_busy", 1, R, desc="The TX frame is being sent")], offset=0),
        Register("rx_len", "Length of the frame held in the RX buffer",
                 [Field("value", LEN_WIDTH, R, desc=f"Bytes (1..{FRAME_BYTES})")], offset=1),
        Register("rx_data", "RX buffer, 4 bytes per read, little-endian (byte 4k in bits "
                 "7:0); each read advances to the next word (the read pointer is 0 when a "
                 "frame is taken and after release; undefined while no frame is held "
                 "and in the cycle one is taken)",
                 [Field("value", 32, R, desc="Next 4 bytes of the frame")], offset=2),
        Register("rx_ctrl", "RX buffer control",
                 [Field("release", 1, W, desc="Write 1: free the RX buffer for the next "
                        "frame")], offset=3),
        Register("tx_len", "Length of the frame to send",
                 [Field("value", LEN_WIDTH, RW, desc=f"Bytes (1..{FRAME_BYTES})")], offset=4),
        Register("tx_data", "TX buffer, 4 bytes per write, little-endian; each write "
                 "advances to the next word (the write pointer is 0 from each send on); "
                 "disabled byte lanes write 0",
                 [Field("value", 32, W, desc="Next 4 bytes of the frame")], offset=5),
        Register("tx_ctrl", "TX control",
                 [Field("send", 1, W, desc="Write 1: send tx_len bytes of the TX buffer")],
                 offset=6),
        Register("geometry", "Frame buffer size",
                 [Field("frame_bytes", LEN_WIDTH, R, reset=FRAME_BYTES,
                        desc="Bytes per frame buffer")], offset=7),
        *event_registers(EVENTS, offsets=(8, 9, 10), what="link"),
    ]
    return core("link", "Frame link: RX and TX frame buffers in block RAM on a byte stream "
                "of frames (the on-chip end of the PC network interface)", {}, items,
                pins=(Pin("rx_data", BYTE_BITS, "in", "RX stream byte"),
                      Pin("rx_valid", 1, "in", "RX stream: rx_data holds a byte this cycle"),
                      Pin("rx_last", 1, "in", "RX stream: the byte is the frame's last"),
                      Pin("rx_err", 1, "in", "RX stream: the byte is bad (the frame is "
                          "dropped)"),
                      Pin("tx_data", BYTE_BITS, "out", "TX stream byte (0 while not valid)"),
                      Pin("tx_valid", 1, "out", "TX stream: tx_data holds a byte this cycle"),
                      Pin("tx_last", 1, "out", "TX stream: the byte is the frame's last")),
                irq=True, events=EVENTS,
                clock="one stream byte per system clock cycle while valid")


#: The parameters that give this core its widest register layout (the one
#: ``layout.hpp`` describes to the native models, :mod:`hdl.spec.codegen`).
WIDEST = dict()
