"""Terasic DE10-Lite (MAX 10 10M50DAF484C7G, 50 MHz).

The DE10-Lite has no USB-UART either: the bridge's UART sits on the Arduino
Uno header's D0 (rx, ``ARDUINO_IO[0]`` = PIN_AB5) and D1 (tx, ``ARDUINO_IO[1]``
= PIN_AB6), where a 3.3 V USB-serial adapter (its TXD to D0, its RXD to D1)
or an Arduino-style USB-serial shield connects. (amaranth-boards' own
``uart`` 0 resource, labelled "Arduino header", names PIN_V10/PIN_W10, which
are GPIO[0]/GPIO[1] of the 2×20 GPIO header, not D0/D1.)

Encoders and DAC on the 2×20 GPIO header (JP1); ``GPIO[k]`` is header pin
k + 1 for k = 0..9, k + 3 for k = 10..25, k + 5 for k = 26..35 (11 = 5 V,
12 = GND, 29 = 3.3 V, 30 = GND):

* QEP: a = GPIO[0], [3], [6]; b = GPIO[1], [4], [7]; index = GPIO[2], [5], [8]
* DAC: data[11:0] = GPIO[10..21], le[2:0] = GPIO[22..24], ldac = GPIO[25]
* LEDs: LEDR0 = SoPC ``irq``, LEDR1 = heartbeat.
"""

from amaranth.build import Attrs
from amaranth_boards.de10_lite import DE10LitePlatform

from .top import Board, signal_resources

_IO = Attrs(io_standard="3.3-V LVTTL")


def _g(*gpio):
    # amaranth-boards numbers the DE10-Lite GPIO connector by GPIO index + 1.
    return " ".join(str(k + 1) for k in gpio)


def resources(system):
    return signal_resources(system, {
        "qep": {"a": _g(0, 3, 6), "b": _g(1, 4, 7), "index": _g(2, 5, 8)},
        "dac": {"data": _g(*range(10, 22)), "le": _g(22, 23, 24), "ldac": _g(25)},
    }, conn=("gpio", 0), attrs=_IO, uart=("1", "2"), uart_conn=("gpio", 5))


BOARD = Board(
    name="de10_lite", family="intel", platform=DE10LitePlatform, clock_hz=50_000_000,
    resources=resources, uart=("uart", 1), led=("led", 0), heartbeat_led=("led", 1),
    notes="UART on Arduino D0 (rx) / D1 (tx) for a 3.3 V USB-serial adapter")
