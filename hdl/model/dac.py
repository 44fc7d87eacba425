"""Golden model of :class:`hdl.dac.DAC` and its board latches.

Exact to the cycle for every register and pin (``data``, ``le``, ``ldac``).
It also reports what the board does: :attr:`DACModel.latch_events` lists
``(cycle, channel, code)`` for every channel at every LDAC rising edge (the
cycle is the number of clock edges after which ``ldac`` reads 1), which is
what :mod:`cosim.analog` takes. ``force_safe`` is an input attribute (the
watchdog model's ``fault``).

Native: the core is ``hdl/model/csrc/dac.hpp``; the board latches, fed with
the core's pin changes at their exact cycles, are ``dac_board.hpp``, the one
model of them (:class:`BoardLatches` here, which :mod:`cosim.board` and the
cocotb tests use too). The data-sheet figures and the conversions are in
:mod:`hdl.spec.dac`.
"""

from __future__ import annotations

from hdl.spec import dac as _spec

from . import NativeModel, _cores

__all__ = ["DACModel", "BoardLatches"]


class DACModel(NativeModel, _cores.DAC):
    """Cycle-exact model of the DAC interface, with the board latches on its pins.

    Parameters are those of :class:`hdl.dac.DAC`.

    Parameters
    ----------
    channels : int
        Number of converters, 1..4.
    bipolar : bool
        Offset-binary bipolar codes (True) or unipolar.
    clock_hz : int
        System clock, from which the minimum strobe timing follows.

    Attributes
    ----------
    data, le, ldac : int
        The pins now.
    force_safe : bool
        The in-wire (settable): while true every channel is driven to the 0 V code.
    latch_events : list of tuple
        ``(cycle, channel, code)`` of every channel at every LDAC rising edge
        (a copy of the board's record).
    channels, bipolar, cycle, irq
    """

    __slots__ = ()

    def __init__(self, *, channels=3, bipolar=True, clock_hz=50_000_000):
        _spec.describe(channels=channels, bipolar=bipolar, clock_hz=clock_hz)
        super().__init__(channels, bipolar, clock_hz)

    @property
    def pins(self):
        """``{"data": int, "le": int, "ldac": int}`` now."""
        return {"data": self.data, "le": self.le, "ldac": self.ldac}


class BoardLatches(NativeModel, _cores.DACBoard):
    """The DAC board's two-rank latches, driven by the DAC's pin changes.

    Per channel a transparent first rank (74HCT573) on ``le[c]``, all second
    ranks (74HCT574) clocked together on the rising edge of ``ldac``
    (``docs/dac.md``). Native: ``hdl/model/csrc/dac_board.hpp``.

    Parameters
    ----------
    channels : int
        1..4.
    bipolar : bool
        Both ranks start at the 0 V code of this coding.

    Attributes
    ----------
    staged, codes : list of int
        First-rank and converter codes.
    latch_events : list of tuple
        ``(cycle, channel, code)`` of every channel at every LDAC rising edge.
    data, le, ldac : int
        The pins as last seen.

    Notes
    -----
    ``on_pin(cycle, port, value)`` takes one pin change, ``port`` being the
    pin's index in the DAC's description (:data:`PORTS`); ``sample(cycle,
    data, le, ldac)`` takes the pins as they read after ``cycle`` edges. Both
    return True at a rising edge of ``ldac``.
    """

    __slots__ = ()

    #: pin name -> port index of ``on_pin``, from the DAC's description
    PORTS = {p.name: i for i, p in enumerate(_spec.describe().pins)}

    def __init__(self, *, channels=3, bipolar=True):
        super().__init__(channels, bipolar)
