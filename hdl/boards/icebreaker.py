"""1BitSquared iCEBreaker v1.0 (iCE40UP5K-SG48, 12 MHz).

* UART: the FT2232H's channel B (``uart`` 0: FPGA rx pin 6, tx pin 9), the
  second serial port of the board's USB connection (``/dev/ttyUSB1`` on Linux).
* DAC: PMOD1A = ``dac.data[7:0]``, PMOD1B = ``dac.data[11:8]``, ``le[2:0]``,
  ``ldac`` (3.3 V outputs into the 74HCT573/574 latches).
* QEP: **one encoder channel only**, on PMOD2 pins 1 (A), 2 (B), 3 (index),
  internal pull-ups on. The full SoPC with three channels needs about 6,350
  logic cells after packing (6,352 ICESTORM_LC on the HX8K; 4,294 LUT4,
  2,565 FF in ``make synth``; docs/fpga.md), 120 % of the UP5K's 5,280;
  with one channel it fits (3,490, 66 %). The three-wheeled robot needs the DE0-Nano
  or DE10-Lite; the iCEBreaker build is for bring-up of the bridge, the DAC
  and one wheel, and it proves the open flow with real timing. PMOD2 carries
  the snap-off LED/button board: break it off (or unplug it) before wiring
  an encoder.
* LEDs: red (``led`` 0) = SoPC ``irq``; green (``led`` 1) = heartbeat.
* ``icebreaker3`` (:data:`BOARD3`): the same board with **three** encoder
  channels on the time-multiplexed QEP (:mod:`hdl.qep_tdm`): 70 % of
  the UP5K's logic cells (3,731), 27 of its 30 block RAMs. A and B of channels 0-2
  and the index of 0 and 1 on PMOD2, the index of channel 2 on the user
  button's pin. It runs at 22.875 MHz (:data:`PLL3`, 12 MHz x 61 / 32): the
  final netlist meets it on three placements of three (23.40 / 23.73 /
  24.02 MHz), 23.25 MHz on none (placement moves Fmax by ~2 MHz on this part;
  build it with ``SEEDS=3``). The UART's divider of 23 gives 994.6 kbaud.
  Its SoPC is co-simulated like any other (``omnisopc run ... --qep tdm
  --clock-hz 22875000``; docs/fpga.md).

Clock: the SoPC runs at :data:`CLOCK_HZ` = 24.75 MHz from the UP5K's PLL
(SB_PLL40_PAD on the 12 MHz oscillator's pin 35, the PLL pad: DIVR 0, DIVF 65,
DIVQ 5, 12 MHz x 66 / 32), held in reset until the PLL locks. That is the
highest clock the PLL makes at which this design met timing on the UP5K
(``docs/fpga.md`` has the search: 25.125 MHz, the next step, fails); the
50.25 MHz of the HX8K build is out of the UP5K's reach. At 24.75 MHz the QEP
counts up to 24.75 M edges/s, the DAC strobe timing is derived from the clock
(``hdl.dac.min_cycles``), the 1 kHz tick is 24 750 cycles, and the UART's
divider of 25 gives 990 kbaud (1 % below 1 Mbaud, within a UART's tolerance).
"""

import dataclasses

from amaranth.build import Attrs
from amaranth.hdl import ClockDomain, ClockSignal, Instance, ResetSignal, Signal
from amaranth_boards.icebreaker import ICEBreakerPlatform

from .top import Board, signal_resources

_OUT = Attrs(IO_STANDARD="SB_LVCMOS")
_IN = Attrs(IO_STANDARD="SB_LVCMOS", PULLUP=1)


#: SB_PLL40_PAD dividers: f_out = 12 MHz * (DIVF + 1) / (2**DIVQ * (DIVR + 1)),
#: with the VCO (12 MHz * (DIVF + 1)) in 533..1066 MHz and the phase detector
#: (12 MHz / (DIVR + 1)) at least 10 MHz
PLL = dict(DIVR=0, DIVF=65, DIVQ=5, FILTER_RANGE=1)
#: icebreaker3's: 12 MHz x 61 / 32 = 22.875 MHz, the highest step at which its
#: three-channel build met timing on every placement tried (docs/fpga.md)
PLL3 = dict(PLL, DIVF=60)


def pll_hz(pll):
    return 12_000_000 * (pll["DIVF"] + 1) // (2 ** pll["DIVQ"] * (pll["DIVR"] + 1))


CLOCK_HZ = pll_hz(PLL)


def make_pll(params):
    """``pll(m, platform)``: the ``sync`` domain at :func:`pll_hz` ``(params)``; the
    oscillator's pin is the UP5K's PLL pad, so the PLL takes it directly (no SB_IO
    on it)."""
    def pll(m, platform):
        pin = platform.request("clk12", 0, dir="-")
        lock = Signal()
        m.domains.sync = ClockDomain("sync")
        m.submodules.pll = Instance(
            "SB_PLL40_PAD", p_FEEDBACK_PATH="SIMPLE",
            **{f"p_{k}": v for k, v in params.items()},
            i_PACKAGEPIN=pin.io, i_RESETB=1, i_BYPASS=0, o_PLLOUTGLOBAL=ClockSignal("sync"),
            o_LOCK=lock)
        m.d.comb += ResetSignal("sync").eq(~lock)
    return pll


pll = make_pll(PLL)


def _resources(system, qep):
    # The DAC spans two PMODs: its data bus on 1A (bits 7:0) and 1B (bits 11:8).
    data = " ".join([f"pmod_0:{p}" for p in (1, 2, 3, 4, 7, 8, 9, 10)] +
                    [f"pmod_1:{p}" for p in (1, 2, 3, 4)])
    return signal_resources(system, {
        "qep": qep,
        "dac": {"data": (data, None), "le": ("7 8 9", ("pmod", 1)),
                "ldac": ("10", ("pmod", 1))},
    }, conn=("pmod", 2), attrs=_OUT, in_attrs=_IN)


def resources(system):
    return _resources(system, {"a": "1", "b": "2", "index": "3"})


BOARD = Board(
    name="icebreaker", family="ice40", platform=ICEBreakerPlatform, clock_hz=CLOCK_HZ,
    resources=resources, uart=("uart", 0), led=("led", 0), heartbeat_led=("led", 1),
    qep_channels=1, pll=pll,
    notes="FT2232H channel B UART; PMOD1A/1B DAC, PMOD2 one encoder (the UP5K is too small "
          "for three QEP channels)")


def resources3(system):
    """Three encoder channels: A and B of channels 0-2 and the index of 0 and 1 on
    PMOD2 (pins 1-4 and 7-10 are all there is), the index of channel 2 on the user
    button's pin (FPGA pin 10, BTN_N: it reads the button unless rewired)."""
    return _resources(system, {"a": "1 2 3", "b": "4 7 8",
                               "index": ("pmod_2:9 pmod_2:10 10", None)})


#: The iCEBreaker with three encoder channels on the time-multiplexed QEP
#: (:mod:`hdl.qep_tdm`), the robot's build on this board.
BOARD3 = dataclasses.replace(
    BOARD, name="icebreaker3", resources=resources3, qep_channels=3, qep_tdm=True,
    clock_hz=pll_hz(PLL3), pll=make_pll(PLL3),
    notes="as icebreaker, three encoders on the time-multiplexed QEP (hdl.qep_tdm, "
          "co-simulated with --qep tdm): PMOD2 A/B of 0-2 and index 0-1, index 2 on the button "
          "pin")
