"""The link core's frame stream on every backend: frames pushed with
``push_rx_frame`` read back through the registers, frames sent through the
registers popped with ``pop_tx_frame``, and the same stimulus gives the same
bus values, cycles, IRQ and output events on the model, pysim and Verilator."""

import random

import pytest

from cosim.backend import BackendError, make_backend
from hdl.sopc import SoPCConfig
from hdl.spec import link as spec

CONFIG = SoPCConfig(clock_hz=1_000_000)


def _make(name):
    if name == "verilator":
        vb = pytest.importorskip("cosim.verilator_backend")
        try:
            vb.find_tools()
        except BackendError as e:
            pytest.skip(str(e))
    return make_backend(name, CONFIG)


class Link:
    """Driver-like access to the link core of a backend (addresses and fields
    from the memory map), logging every result."""

    def __init__(self, be):
        self.be = be
        self.p = be.memory_map["link"]
        self.log = []

    def field(self, reg, name):
        return self.p[reg].field(name).mask

    def rd(self, reg):
        r = self.be.read(self.p.addr(reg))
        self.log.append(("r", reg, r.data, int(r.response), r.cycles, self.be.cycle,
                         self.be.irq))
        return r.data

    def wr(self, reg, value, be=0xF):
        r = self.be.write(self.p.addr(reg), value, be)
        self.log.append(("w", reg, int(r.response), r.cycles, self.be.cycle, self.be.irq))

    def adv(self, n, **kw):
        r = self.be.advance(n, **kw)
        self.log.append(("adv", r.cycles, r.reason, r.pins_used, self.be.irq))
        return r

    def read_frame(self):
        n = self.rd("rx_len")
        out = b"".join(self.rd("rx_data").to_bytes(4, "little") for _ in range((n + 3) // 4))
        self.wr("rx_ctrl", self.field("rx_ctrl", "release"))
        return out[:n]

    def send(self, data):
        for k in range(0, len(data), 4):
            self.wr("tx_data", int.from_bytes(data[k:k + 4].ljust(4, b"\0"), "little"))
        self.wr("tx_len", len(data))
        self.wr("tx_ctrl", self.field("tx_ctrl", "send"))


def exchange(be):
    """Frames both ways through the registers, with the link's IRQ through the intc."""
    link = Link(be)
    mm = be.memory_map
    be.write(mm.addr("intc", "enable"), 1 << link.p.irq)
    link.wr("irq_en", link.field("irq_en", "rx_frame") | link.field("irq_en", "tx_done"))
    frames = [b"hello", bytes(range(256)) * 4, b"\x00"]
    got, sent = [], []
    c0 = be.push_rx_frame(frames[0])
    assert c0 == be.cycle
    # one RX buffer: the frame right behind it finds it full, and is dropped
    assert be.push_rx_frame(b"dropped") == c0 + len(frames[0]) + 1
    assert link.adv(10_000, stop_on_irq=True).reason == "irq"
    link.adv(20)
    assert link.rd("flags") == link.field("flags", "rx_frame") | link.field("flags", "rx_overrun")
    got.append(link.read_frame())
    link.wr("flags", 0x1F)
    be.push_rx_frame(frames[1])
    assert link.adv(10_000, stop_on_irq=True).reason == "irq"   # the second frame
    got.append(link.read_frame())
    link.wr("flags", link.field("flags", "rx_frame"))
    be.push_rx_frame(frames[2])
    link.send(b"reply, 13 B.")
    link.rd("status")                 # bytes go out during the read
    link.adv(20, stop_on_irq=True)
    link.adv(20)
    sent.append(be.pop_tx_frame())
    assert be.pop_tx_frame() is None
    got.append(link.read_frame())
    link.wr("flags", 0x1F)
    assert not be.irq
    return got, sent, link.log, be.take_output_events(), be.cycle


@pytest.mark.parametrize("name", ["model", "pysim", "verilator"])
def test_frames_both_ways(name):
    be = _make(name)
    try:
        got, sent, *_ = exchange(be)
    finally:
        be.close()
    assert got == [b"hello", bytes(range(256)) * 4, b"\x00"]
    assert sent == [b"reply, 13 B."]


def on_every_backend(session, *args):
    """``session(backend, *args)`` on each backend that can be made here, by name."""
    results = {}
    for name in ("model", "pysim", "verilator"):
        try:
            be = _make(name)
        except pytest.skip.Exception:
            continue
        try:
            results[name] = session(be, *args)
        finally:
            be.close()
    return results


def test_backends_agree_on_the_exchange():
    results = on_every_backend(exchange)
    ref = results.pop("model")
    for name, res in results.items():
        assert res == ref, name


def random_session(be, seed, n=60):
    rng = random.Random(seed)
    link = Link(be)
    regs = [r.name for r in link.p.registers]
    popped = []
    for _ in range(n):
        r = rng.random()
        if r < 0.2:
            size = rng.choice([1, 2, 5, 12, 64]) if rng.random() < 0.95 else spec.FRAME_BYTES + 1
            be.push_rx_frame(bytes(rng.randrange(256) for _ in range(size)),
                             err_at=0 if rng.random() < 0.05 else None)
        elif r < 0.4:
            link.adv(rng.randrange(1, 300), stop_on_irq=rng.random() < 0.3,
                     stop_on_output=rng.random() < 0.2)
        elif r < 0.65:
            link.rd(rng.choice(regs + ["rx_data"] * 3))
        elif r < 0.75:
            link.send(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 20))))
        else:
            reg = rng.choice(["rx_ctrl", "flags", "irq_en", "irq_force", "tx_len", "tx_ctrl"])
            link.wr(reg, rng.getrandbits(32) if reg in ("flags", "irq_en") else
                    rng.randrange(1, 3) if reg != "tx_len" else rng.randrange(0, 30))
        popped.append(be.pop_tx_frame())
    link.adv(3000)
    popped.append(be.pop_tx_frame())
    return link.log, popped, be.take_output_events(), be.transfers


@pytest.mark.parametrize("seed", [1, 2])
def test_random_stream_sessions_agree(seed):
    out = on_every_backend(random_session, seed)
    ref = out.pop("model")
    assert any(ref[1]), "no TX frame in the session"
    for name, res in out.items():
        for k, what in enumerate(("log", "tx frames", "output events", "transfers")):
            assert res[k] == ref[k], f"{name}: {what} differ"


def test_stream_errors_are_precise():
    be = make_backend("model", SoPCConfig(clock_hz=1_000_000, link=False))
    with pytest.raises(BackendError, match=r"has no link core"):
        be.push_rx_frame(b"x")
    be = make_backend("model", CONFIG)
    with pytest.raises(BackendError, match="at least one byte"):
        be.push_rx_frame(b"")
    with pytest.raises(BackendError, match="err_at 3 is not a byte of the 2-byte frame"):
        be.push_rx_frame(b"ab", err_at=3)
