"""The board-independent top and the board registry."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

from amaranth.build import Resource, Subsignal, Pins, Attrs
from amaranth.hdl import ClockDomain, ClockSignal, Elaboratable, Module, ResetSignal, Signal
from amaranth.lib import io

from ..spec.soc import SoPCConfig, system
from ..uart_bridge import BridgedSoPC

__all__ = ["Board", "BoardTop", "BOARDS", "get_board", "pinout", "signal_resources", "pll_domain"]

#: Default UART rate: exact at 12 MHz (divider 12) and 50 MHz (divider 50).
DEFAULT_BAUD = 1_000_000


@dataclass(frozen=True)
class Board:
    """One supported board.

    Attributes
    ----------
    name : str
        CLI name (``make bitstream BOARD=<name>``).
    family : str
        ``"ice40"`` (open flow: yosys + nextpnr + icepack) or ``"intel"``
        (a Quartus project).
    platform : callable
        ``platform() -> amaranth.build.Platform`` (an amaranth-boards class).
    clock_hz : int
        The SoPC clock on this board.
    resources : callable
        ``resources(system) -> [Resource]``: where the board pins of the
        described SoPC (:func:`hdl.spec.soc.system`) sit, built with
        :func:`signal_resources`.
    uart : tuple
        ``(resource name, number)`` of the UART to use.
    led : tuple
        ``(resource name, number)`` of the IRQ LED.
    qep_channels : int
        Encoder channels of the SoPC on this board (3 for the robot; fewer where
        the FPGA is too small).
    link : bool
        The link core on this board's SoPC (``SoPCConfig.link``). Off on every
        board so far: none has a MAC for its frame stream (its board pins would
        be unconnected and the core trimmed away); ``make synth`` gives its cost.
    qep_tdm : bool
        The time-multiplexed QEP block (``SoPCConfig.qep_tdm``, :mod:`hdl.qep_tdm`).
    nextpnr_opts : str
        Extra nextpnr options of this board's build (e.g. ``--opt-timing``).
    pll : callable or None
        ``pll(m, platform)`` makes the ``sync`` domain at ``clock_hz`` from the
        board's oscillator (a PLL, held in reset until it locks); ``None``: the
        SoPC runs on the oscillator itself (then ``clock_hz`` is its frequency).
    notes : str
    """
    name: str
    family: str
    platform: Callable
    clock_hz: int
    resources: Callable
    uart: tuple = ("uart", 0)
    led: tuple = ("led", 0)
    heartbeat_led: tuple | None = ("led", 1)
    qep_channels: int = 3
    link: bool = False
    pll: Callable | None = None
    qep_tdm: bool = False
    nextpnr_opts: str = ""
    notes: str = ""

    def config(self, **kwargs):
        kwargs = dict(qep_channels=self.qep_channels, link=self.link,
                      qep_tdm=self.qep_tdm) | kwargs
        return SoPCConfig(clock_hz=self.clock_hz, **kwargs)

    def system(self):
        """The SoPC on this board, described (:func:`hdl.spec.soc.system`)."""
        return system(self.config())

    def make_platform(self):
        plat = self.platform()
        plat.add_resources(self.resources(self.system()))
        return plat

    def pin_slots(self):
        """Names of the SoPC's slots with board pins, in the order the board's
        resources list them (each is the resource ``<slot>`` 0)."""
        sys_ = self.system()
        with_pins = {s.name for s in sys_.slots if sys_.cores[s.name].pins}
        return [r.name for r in self.resources(sys_) if r.name in with_pins]


_DIR = {"in": "i", "out": "o"}


def pll_domain(m, platform, clock, make):
    """The ``sync`` domain from a PLL on the board's oscillator ``clock`` (its
    resource name), held in reset until the PLL locks: ``make(ref, out, lock)``
    returns the PLL instance with reference clock ``ref``, output ``out`` (the
    domain's clock) and ``lock``."""
    m.submodules[f"{clock}_buf"] = buf = io.Buffer("i", platform.request(clock, 0, dir="-"))
    lock = Signal()
    m.domains.sync = ClockDomain("sync")
    m.submodules.pll = make(buf.i, ClockSignal("sync"), lock)
    m.d.comb += ResetSignal("sync").eq(~lock)


def signal_resources(system, pins, *, conn, attrs, in_attrs=None, uart=None, uart_conn=None):
    """amaranth-boards resources ``<slot>`` 0 for the board pins of every slot of
    ``system`` (and ``uart`` 1, if given).

    ``pins`` is ``{slot: {pin: connector pins}}``, one entry per slot with pins
    and per pin of its core's description, in the order the resources are to
    be listed; connector pins are space-separated numbers on ``conn``, bit 0
    first, or ``(pins, conn)`` for another connector (``conn`` ``None``: full
    ``"<conn>_<n>:<pin>"`` names). Directions and widths come from the
    description and are checked: a pin missing, unknown or of the wrong width
    is an error. Inputs take ``in_attrs`` (default ``attrs``).
    """
    in_attrs = in_attrs if in_attrs is not None else attrs
    described = {s.name: system.cores[s.name].pins for s in system.slots
                 if system.cores[s.name].pins}
    if set(pins) != set(described):
        raise ValueError(f"board pins are given for slots {sorted(pins)}, the SoPC has pins "
                         f"on {sorted(described)}")
    res = []
    for slot, assigned in pins.items():
        want = {p.name: p for p in described[slot]}
        if set(assigned) != set(want):
            raise ValueError(f"board pins of {slot!r}: given {sorted(assigned)}, the "
                             f"description has {sorted(want)}")
        subs = []
        for p in described[slot]:
            names, where = (assigned[p.name] if isinstance(assigned[p.name], tuple)
                            else (assigned[p.name], conn))
            if len(names.split()) != p.width:
                raise ValueError(f"board pin {slot}.{p.name}: {len(names.split())} connector "
                                 f"pins {names!r} for a {p.width}-bit pin")
            subs.append(Subsignal(p.name, Pins(names, dir=_DIR[p.direction], conn=where),
                                  in_attrs if p.direction == "in" else attrs))
        res.append(Resource(slot, 0, *subs))
    if uart is not None:
        rx, tx = uart
        res.append(Resource("uart", 1,
                            Subsignal("rx", Pins(rx, dir="i", conn=uart_conn or conn)),
                            Subsignal("tx", Pins(tx, dir="o", conn=uart_conn or conn)),
                            in_attrs))
    return res


class BoardTop(Elaboratable):
    """Bridge + SoPC on a board: UART, encoder inputs, DAC pins, IRQ LED.

    Parameters
    ----------
    board : Board
    baud : int
        UART rate (default 1 Mbaud).
    frame_timeout_s : float
        The bridge's frame timeout (default 10 ms).
    """

    def __init__(self, board: Board, *, baud=DEFAULT_BAUD, frame_timeout_s=10e-3):
        self.board = board
        self.soc = BridgedSoPC(board.config(), baud=baud, frame_timeout_s=frame_timeout_s)

    def elaborate(self, platform):
        m = Module()
        if self.board.pll is not None:
            self.board.pll(m, platform)
        m.submodules.soc = soc = self.soc

        def buf(name, direction, port):
            m.submodules[name] = b = io.Buffer(direction, port)
            return b

        uart = platform.request(*self.board.uart, dir="-")
        led = buf("led_irq", "o", platform.request(*self.board.led, dir="-"))
        rx, tx = buf("uart_rx", "i", uart.rx), buf("uart_tx", "o", uart.tx)
        m.d.comb += [soc.uart.rx.eq(rx.i), tx.o.eq(soc.uart.tx), led.o.eq(soc.irq)]
        # The SoPC's board pins, as its description declares them.
        cores = soc.sopc.system.cores
        for slot in self.board.pin_slots():
            res = platform.request(slot, 0, dir="-")
            for p in cores[slot].pins:
                b = buf(f"{slot}_{p.name}", _DIR[p.direction], getattr(res, p.name))
                port = getattr(getattr(soc, slot), p.name)
                m.d.comb += port.eq(b.i) if p.direction == "in" else b.o.eq(port)
        if self.board.heartbeat_led is not None:
            # a blink of 0.7..1.4 Hz: the clock runs and the bitstream is loaded (the
            # top bit of a free-running counter: no compare, no reload)
            hb = buf("led_heartbeat", "o", platform.request(*self.board.heartbeat_led, dir="-"))
            count = Signal(round(math.log2(self.board.clock_hz)))
            m.d.sync += count.eq(count + 1)
            m.d.comb += hb.o.eq(count[-1])
        return m


def _registry():
    from . import icebreaker, hx8k, ulx3s, de0nano, de10_lite
    return {b.name: b for b in (icebreaker.BOARD, icebreaker.BOARD3, hx8k.BOARD, ulx3s.BOARD,
                                de0nano.BOARD, de10_lite.BOARD)}


class _Lazy(dict):
    def _load(self):
        if not super().__len__():
            self.update(_registry())

    def __getitem__(self, k):
        self._load()
        return super().__getitem__(k)

    def __iter__(self):
        self._load()
        return super().__iter__()

    def __len__(self):
        self._load()
        return super().__len__()

    def __contains__(self, k):
        self._load()
        return super().__contains__(k)

    def keys(self):
        self._load()
        return super().keys()

    def items(self):
        self._load()
        return super().items()

    def values(self):
        self._load()
        return super().values()


#: name -> Board
BOARDS = _Lazy()


def get_board(name) -> Board:
    if name not in BOARDS:
        raise ValueError(f"unknown board {name!r}; boards are {sorted(BOARDS)}")
    return BOARDS[name]


def pinout(board: Board):
    """``[(signal, bit, FPGA pin, connector, connector pin)]`` of the board top's pins
    (connector ``"-"`` for pins of on-board parts)."""
    plat = board.make_platform()
    rows = []
    wanted = [board.uart, *((slot, 0) for slot in board.pin_slots()), board.led]
    for name, number in wanted:
        res = plat.lookup(name, number)
        # the UART's rx and tx only (a board's UART resource may list more
        # pins, such as the ULX3S's rts and dtr, which the top leaves alone)
        leaves = [(f"{name}.{sub.name}", sub.ios[0]) for sub in res.ios
                  if isinstance(sub, Subsignal)
                  and ((name, number) != board.uart or sub.name in ("rx", "tx"))] \
            or [(name, res.ios[0])]
        for label, pins in leaves:
            for bit, pin in enumerate(pins.names):
                if ":" in pin:
                    conn, conn_pin = pin.split(":")
                    rows.append((label, bit, plat._conn_pins[pin], conn, conn_pin))
                else:
                    rows.append((label, bit, pin, "-", "-"))
    return rows
