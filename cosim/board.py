"""The DAC board between the SoPC's pins and the motors, driven by pin events.

The board circuit (docs/dac.md): one shared 12-bit data bus ``dac__data``;
per channel a transparent first-rank latch (74HCT573, ``dac__le[c]`` high =
transparent, holds on the falling edge); all second ranks (74HCT574) clock
together on the rising edge of ``dac__ldac``; each feeds an AD7541 whose
bipolar output goes through the power amplifier (:mod:`cosim.analog`).

:class:`DACBoard` turns the backend's output events ``(cycle, port, value)``
into latch events and motor voltages; the engine asks ``on_output`` for every
output change and re-reads ``voltages()`` when it returns True. The latches
are the one board model, :class:`hdl.model.dac.BoardLatches` (native); the
volts are :func:`cosim.analog.drive_volts` of the converter codes.
"""

from __future__ import annotations

from hdl.model.dac import BoardLatches

from .analog import AnalogParams, drive_volts

__all__ = ["DACBoard"]

#: SoPC output port -> latch port (the DAC slot's pins, ``dac__<pin>``)
_PORTS = {f"dac__{name}": i for name, i in BoardLatches.PORTS.items()}


class DACBoard:
    """Two-rank latches + AD7541 + amplifier for ``channels`` motors.

    Parameters
    ----------
    params : AnalogParams
        Converter reference, bipolar circuit, amplifier gain and rails. The
        settling/slew options of :class:`cosim.analog.AnalogOutput` are not
        applied here: the voltage steps at the LDAC edge (the AD7541 settles
        in about 1 µs, far below the plant's time constants).
    channels : int

    Attributes
    ----------
    latches : hdl.model.dac.BoardLatches
    """

    def __init__(self, params: AnalogParams, channels=3):
        self.p = params
        self.channels = channels
        self.latches = BoardLatches(channels=channels, bipolar=params.bipolar)
        self._volts = [drive_volts(c, params) for c in self.latches.codes]

    def on_output(self, cycle, port, value):
        """Apply one output change; True when a motor voltage may have changed."""
        i = _PORTS.get(port)
        if i is None or not self.latches.on_pin(cycle, i, value):
            return False
        self._volts = [drive_volts(c, self.p) for c in self.latches.codes]
        return True

    @property
    def latch_events(self):
        """``(cycle, channel, code)`` of every channel at every LDAC rising edge."""
        return self.latches.latch_events

    @property
    def codes(self):
        """The converters' codes (second ranks)."""
        return self.latches.codes

    def voltages(self):
        return list(self._volts)
