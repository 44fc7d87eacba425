"""Waveforms of a time window of a co-simulation, at the SoPC's boundary.

``omnisopc run ... --waves T0:T1`` records, for cycles in ``[T0, T1)``, every
pin the engine drives (encoder A/B/index), every output pin change (DAC data,
latch strobes, LDAC, IRQ), every bus transfer of the CPU (address, read,
write, data, response, held for the cycles the transfer took) and the motor
voltages, and writes them as a VCD that GTKWave reads. It works on every
backend (it records what crosses the SoPC's ports, which the backends agree
on to the cycle); the RTL's internal signals are what ``--backend pysim``
adds on top for short runs.
"""

from __future__ import annotations

from pathlib import Path

from amaranth.hdl import Shape

from hdl.avalon import Signature as _AvalonSignature
from hdl.spec.base import DATA_WIDTH
from hdl.spec.soc import ADDR_WIDTH

__all__ = ["WaveRecorder"]


def _bus_widths():
    """(name, width) of the host port's members that a transfer record fills,
    from the SoPC's host-port signature."""
    sig = _AvalonSignature(addr_width=ADDR_WIDTH, data_width=DATA_WIDTH)
    return [(n, Shape.cast(sig.members[n].shape).width)
            for n in ("address", "read", "write", "writedata", "readdata", "response")]


class WaveRecorder:
    """Collects boundary events in a cycle window and writes a VCD.

    Parameters
    ----------
    c0, c1 : int
        Window in cycles (``c0`` included, ``c1`` excluded).
    inputs, outputs : dict
        Port name -> width.
    clock_hz : int
    """

    def __init__(self, c0, c1, *, inputs, outputs, clock_hz):
        if not 0 <= c0 < c1:
            raise ValueError(f"wave window {c0!r}..{c1!r} cycles, expected 0 <= T0 < T1")
        self.c0, self.c1 = int(c0), int(c1)
        self.inputs, self.outputs = dict(inputs), dict(outputs)
        self.clock_hz = clock_hz
        self.changes = []          # (cycle, signal, value)
        self.initial = {}

    def inside(self, cycle):
        return self.c0 <= cycle < self.c1

    def pin(self, cycle, port, value):
        if cycle < self.c0:
            self.initial[port] = value
        elif cycle < self.c1:
            self.changes.append((cycle, port, value))

    def output(self, cycle, port, value):
        self.pin(cycle, port, value)

    def transfer(self, start, cycles, kind, address, data, response):
        if start + cycles <= self.c0 or start >= self.c1:
            return
        rd, wr = (1, 0) if kind == "read" else (0, 1)
        self.changes += [(start, "bus.address", address), (start, "bus.read", rd),
                         (start, "bus.write", wr), (start, "bus.response", response),
                         (start, "bus.readdata" if rd else "bus.writedata", data),
                         (start + cycles, "bus.read", 0), (start + cycles, "bus.write", 0)]

    def voltages(self, cycle, volts):
        for i, v in enumerate(volts):
            self.pin(cycle, f"motor.U{i + 1}", float(v))

    def write(self, path):
        from vcd import VCDWriter
        path = Path(path)
        ps = round(1e12 / self.clock_hz)
        with open(path, "w") as f, VCDWriter(f, timescale="1 ps", date="",
                                            version="omnisopc") as w:
            var = {}
            for name, width in sorted(self.inputs.items()):
                var[name] = w.register_var("sopc.pins", name, "wire", size=width,
                                           init=self.initial.get(name, 0))
            for name, width in sorted(self.outputs.items()):
                var[name] = w.register_var("sopc.pins", name, "wire", size=width,
                                           init=self.initial.get(name, 0))
            var["irq"] = w.register_var("sopc", "irq", "wire", size=1,
                                        init=self.initial.get("irq", 0))
            for name, width in _bus_widths():
                var[f"bus.{name}"] = w.register_var("sopc.bus", name, "wire", size=width,
                                                    init=0)
            for i in range(3):
                var[f"motor.U{i + 1}"] = w.register_var(
                    "plant", f"U{i + 1}", "real", init=self.initial.get(f"motor.U{i + 1}", 0.0))
            for cycle, name, value in sorted(self.changes, key=lambda c: c[0]):
                if name in var and cycle <= self.c1:
                    w.change(var[name], (cycle - self.c0) * ps, value)
        return path
