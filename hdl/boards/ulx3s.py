"""Radiona ULX3S with the LFE5U-25F (ECP5, CABGA381, 25 MHz oscillator).

* Clock: the SoPC runs at 50 MHz from an EHXPLLL on the 25 MHz oscillator
  (CLKI_DIV 1, CLKFB_DIV 2, CLKOP_DIV 12: VCO 600 MHz; the values
  ``ecppll -i 25 -o 50`` gives); the SoPC is held in reset until it locks.
* UART: the on-board FT231X (``uart`` 0, the board's USB port).
* QEP, three channels: GPIO header pins 0+, 0-, 1+ (channel 0 A, B, index),
  1-, 2+, 2- (channel 1), 3+, 3-, 4+ (channel 2); 3.3 V inputs.
* DAC: GPIO header 4- .. 10- (``data[11:0]``: 4-, 5+, 5-, 6+, ..., 10-),
  11+, 11-, 12+ (``le[2:0]``), 12- (``ldac``).
* LEDs: LED0 = SoPC ``irq``, LED1 = heartbeat.
"""

from amaranth.build import Attrs
from amaranth.hdl import Instance
from amaranth_boards.ulx3s import ULX3S_25F_Platform

from .top import Board, pll_domain, signal_resources

_IO = Attrs(IO_TYPE="LVCMOS33")


class _Platform(ULX3S_25F_Platform):
    """amaranth-boards' ULX3S, without openFPGALoader among the tools a build
    requires: the build makes the bitstream, programming it is the user's step
    (``openFPGALoader -b ulx3s build/ulx3s/omnisopc.bit``, or fujprog)."""

    @property
    def required_tools(self):
        return [t for t in super().required_tools if t != "openFPGALoader"]
#: EHXPLLL: f_out = 25 MHz * CLKFB_DIV / CLKI_DIV, VCO = f_out * CLKOP_DIV
PLL = dict(CLKI_DIV=1, CLKFB_DIV=2, CLKOP_DIV=12, CLKOP_CPHASE=5, CLKOP_FPHASE=0)
CLOCK_HZ = 25_000_000 * PLL["CLKFB_DIV"] // PLL["CLKI_DIV"]

_GPIO = [f"{n}{s}" for n in range(14) for s in "+-"]


def resources(system):
    g = iter(_GPIO)

    def take(n):
        return " ".join(next(g) for _ in range(n))
    a0, b0, i0, a1, b1, i1, a2, b2, i2 = take(9).split()
    return signal_resources(system, {
        "qep": {"a": f"{a0} {a1} {a2}", "b": f"{b0} {b1} {b2}", "index": f"{i0} {i1} {i2}"},
        "dac": {"data": take(12), "le": take(3), "ldac": take(1)},
    }, conn=("gpio", 0), attrs=_IO)


def pll(m, platform):
    """The ``sync`` domain at :data:`CLOCK_HZ` from the 25 MHz oscillator."""
    pll_domain(m, platform, "clk25", lambda ref, out, lock: Instance(
        "EHXPLLL",
        p_PLLRST_ENA="DISABLED", p_INTFB_WAKE="DISABLED", p_STDBY_ENABLE="DISABLED",
        p_DPHASE_SOURCE="DISABLED", p_OUTDIVIDER_MUXA="DIVA", p_CLKOP_ENABLE="ENABLED",
        p_FEEDBK_PATH="CLKOP", **{f"p_{k}": v for k, v in PLL.items()},
        a_FREQUENCY_PIN_CLKI="25", a_FREQUENCY_PIN_CLKOP=str(CLOCK_HZ // 1_000_000),
        a_ICP_CURRENT="12", a_LPF_RESISTOR="8",
        i_CLKI=ref, i_CLKFB=out, i_RST=0, i_STDBY=0, i_PHASESEL0=0, i_PHASESEL1=0,
        i_PHASEDIR=1, i_PHASESTEP=1, i_PHASELOADREG=1, i_PLLWAKESYNC=0, i_ENCLKOP=0,
        o_CLKOP=out, o_LOCK=lock))


BOARD = Board(
    name="ulx3s", family="ecp5", platform=_Platform, clock_hz=CLOCK_HZ,
    resources=resources, uart=("uart", 0), led=("led", 0), heartbeat_led=("led", 1),
    pll=pll,
    notes="FT231X UART on the USB port; GPIO header: three encoders, the DAC; 50 MHz "
          "from the PLL")
