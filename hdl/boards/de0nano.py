"""Terasic DE0-Nano (Cyclone IV E EP4CE22F17C6, 50 MHz).

The DE0-Nano has no USB-UART (its USB is the USB-Blaster JTAG): the bridge's
UART goes to the GPIO-0 header (JP1) for a 3.3 V USB-serial adapter
(FTDI TTL-232R-3V3, CP2102, CH340 at 3.3 V; its TXD to header pin 1, its RXD to
header pin 2, GND to pin 12 or 30).

GPIO-0 (JP1) header pins; pins 1 and 3 are the FPGA's input-only
``GPIO_0_IN0``/``GPIO_0_IN1``, used for inputs. 11 = VCC5, 12 = GND,
29 = VCC3P3, 30 = GND.

* UART: rx = pin 1 (``GPIO_0_IN0``), tx = pin 2 (``GPIO_00``)
* QEP: a = pins 3, 6, 9; b = 4, 7, 10; index = 5, 8, 13 (encoders 0, 1, 2)
* DAC: data[11:0] = pins 14..25 (bit 0 first), le[2:0] = 26, 27, 28, ldac = 31
* LEDs: LED0 = SoPC ``irq``, LED1 = heartbeat.

(amaranth-boards 0.0.21's GPIO-1 and GPIO-2 connector strings lack spaces
between rows, so two of their pins merge into bogus names; GPIO-0 is correct.)
"""

from amaranth.build import Attrs
from amaranth_boards.de0nano import DE0NanoPlatform

from .top import Board, signal_resources

_IO = Attrs(io_standard="3.3-V LVCMOS")


def resources(system):
    return signal_resources(system, {
        "qep": {"a": "3 6 9", "b": "4 7 10", "index": "5 8 13"},
        "dac": {"data": " ".join(str(p) for p in range(14, 26)), "le": "26 27 28",
                "ldac": "31"},
    }, conn=("gpio", 0), attrs=_IO, uart=("1", "2"))


BOARD = Board(
    name="de0nano", family="intel", platform=DE0NanoPlatform, clock_hz=50_000_000,
    resources=resources, uart=("uart", 1), led=("led", 0), heartbeat_led=("led", 1),
    notes="UART on GPIO-0 pins 1 (rx) / 2 (tx) for a 3.3 V USB-serial adapter")
