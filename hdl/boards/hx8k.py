"""Lattice iCE40-HX8K Breakout Board (iCE40HX8K-CT256, 12 MHz oscillator).

* Clock: the SoPC runs at 50.25 MHz from an SB_PLL40_CORE on the 12 MHz
  oscillator (DIVR 0, DIVF 66, DIVQ 4: 12 MHz x 67 / 16, the closest the PLL
  comes to 50 MHz with its 10 MHz minimum phase-detector input); the SoPC is
  held in reset until the PLL locks.
* UART: the on-board FT2232H's channel B (``uart`` 0, ``/dev/ttyUSB1``); at
  50.25 MHz 1 Mbaud is a divider of 50 (0.5 % fast, well within a UART's
  tolerance).
* QEP, three channels: header J2 pins 4-6 (channel 0 A, B, index), 9-11
  (channel 1), 12-14 (channel 2); 3.3 V inputs.
* DAC: header J3 pins 1, 3-6, 9-14, 17 (``data[11:0]``), 18-20 (``le[2:0]``),
  21 (``ldac``).
* LEDs: LED0 = SoPC ``irq``, LED1 = heartbeat.
"""

from amaranth.build import Attrs
from amaranth.hdl import Instance
from amaranth_boards.ice40_hx8k_b_evn import ICE40HX8KBEVNPlatform

from .top import Board, pll_domain, signal_resources

_IO = Attrs(IO_STANDARD="SB_LVCMOS")
#: SB_PLL40_CORE dividers: f_out = 12 MHz * (DIVF + 1) / (2**DIVQ * (DIVR + 1))
PLL = dict(DIVR=0, DIVF=66, DIVQ=4, FILTER_RANGE=1)
CLOCK_HZ = 12_000_000 * (PLL["DIVF"] + 1) // (2 ** PLL["DIVQ"] * (PLL["DIVR"] + 1))


def resources(system):
    return signal_resources(system, {
        "qep": {"a": ("4 9 12", ("j", 2)), "b": ("5 10 13", ("j", 2)),
                "index": ("6 11 14", ("j", 2))},
        "dac": {"data": "1 3 4 5 6 9 10 11 12 13 14 17", "le": "18 19 20", "ldac": "21"},
    }, conn=("j", 3), attrs=_IO)


def pll(m, platform):
    """The ``sync`` domain at :data:`CLOCK_HZ` from the 12 MHz oscillator."""
    pll_domain(m, platform, "clk12", lambda ref, out, lock: Instance(
        "SB_PLL40_CORE", p_FEEDBACK_PATH="SIMPLE", **{f"p_{k}": v for k, v in PLL.items()},
        i_REFERENCECLK=ref, i_RESETB=1, i_BYPASS=0, o_PLLOUTGLOBAL=out, o_LOCK=lock))


BOARD = Board(
    name="hx8k", family="ice40", platform=ICE40HX8KBEVNPlatform, clock_hz=CLOCK_HZ,
    resources=resources, uart=("uart", 0), led=("led", 0), heartbeat_led=("led", 1),
    # timing-driven placement: with it (and the QEP's parallel acc +- 1) 51.8 MHz
    # post-route; 48.5 MHz with neither
    pll=pll, nextpnr_opts="--opt-timing",
    notes="FT2232H channel B UART; J2 three encoders, J3 the DAC; 50.25 MHz from the PLL")
