"""Shared plumbing of the device drivers: the HAL, the peripheral's registers
as objects and an optional :class:`~firmware.cost.CostMeter`.

Every driver takes ``hal`` (a :class:`firmware.hal.HAL`) and the instance
name of its peripheral in the memory map, and gets its registers handed over
as objects (:meth:`firmware.hal.HAL.regs`): addresses, fields and enums all
come from the register description. Bus accesses advance simulated time by
themselves (the HAL's bus is the co-simulated SoPC). The driver's *own* code
(argument checks, packing fields, conversions) is charged, when a ``meter``
is given, as one function call plus a handful of ALU operations per method:
cheap to count, and what ``-O2`` code of a C driver would roughly execute.
The caller turns the meter into time with ``yield os.compute(meter.take())``.

The methods the control loop calls every period take the addresses and the
cycle charges they need from attributes computed once at construction, as a
C driver keeps its base address and register offsets in constants.
"""

from __future__ import annotations

import operator

from firmware.cost import CostMeter

__all__ = ["Driver", "check_int", "check_bool"]


def check_int(what: str, value, lo: int, hi: int) -> int:
    """``value`` as an int in ``lo..hi`` or ``ValueError``."""
    if isinstance(value, bool):
        raise ValueError(f"{what} {value!r}, expected an integer in {lo}..{hi}")
    try:
        v = operator.index(value)
    except TypeError:
        raise ValueError(f"{what} {value!r}, expected an integer in {lo}..{hi}") from None
    if not lo <= v <= hi:
        raise ValueError(f"{what} {value!r}, expected an integer in {lo}..{hi}")
    return v


def check_bool(what: str, value) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{what} {value!r}, expected True or False")
    return value


class Driver:
    """Base of the drivers.

    Parameters
    ----------
    hal : firmware.hal.HAL
    name : str
        Instance name in the memory map.
    kind : str
        Expected ``kind`` of that peripheral (checked).
    meter : CostMeter, optional
        Charged with the driver's own CPU cycles; fixed for the driver's life
        (the per-method charges are priced with its cost table once).

    Attributes
    ----------
    regs : firmware.hal.PeripheralRegs
        The peripheral's registers.
    desc : hdl.spec.memmap.PeripheralDesc
    """

    kind = "abstract"
    #: ALU operations charged per method besides the call (packing, checks)
    ALU_PER_CALL = 6

    def __init__(self, hal, name: str, *, meter: CostMeter | None = None):
        mm = hal.mm
        if name not in mm:
            raise ValueError(f"peripheral {name!r} is not in the memory map, expected one of "
                             f"{[p.name for p in mm.peripherals]}")
        p = mm[name]
        if p.kind != self.kind:
            raise ValueError(f"peripheral {name!r} is a {p.kind!r}, expected a {self.kind!r}")
        if meter is not None and not isinstance(meter, CostMeter):
            raise ValueError(f"meter {meter!r}, expected a CostMeter or None")
        self.hal = hal
        self.name = name
        self.desc = p
        self.regs = hal.regs(name)
        self._meter = meter
        self.clock_hz = mm.clock_hz
        # the HAL's access functions, bound once (the hot paths call them directly)
        self._rd = hal.read_at
        self._wr = hal.write_at
        #: cycles of a method that charges the default (one call + ALU_PER_CALL)
        self._call_cycles = self._cost()

    @property
    def meter(self) -> CostMeter | None:
        return self._meter

    @property
    def irq(self) -> int | None:
        """IRQ line of the peripheral (memory map), or ``None``."""
        return self.desc.irq

    def _cost(self, calls: int = 1, alu: int = 0) -> int:
        """Cycles of ``calls`` function calls and ``alu`` ALU operations (default
        :attr:`ALU_PER_CALL` per call) on the meter's cost table; 0 without a meter."""
        if self._meter is None:
            return 0
        return CostMeter(self._meter.model).call(calls).iops(
            alu=alu or self.ALU_PER_CALL * calls).take()

    def _charge(self, calls: int = 1, alu: int = 0) -> None:
        if self._meter is not None:
            self._meter.cycles(self._call_cycles if calls == 1 and not alu
                               else self._cost(calls, alu))
