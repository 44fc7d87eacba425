"""The co-simulation engine: plant, encoder pins, SoPC, firmware and analog side
on one virtual clock of FPGA cycles (DESIGN.md decisions 1, 3 and 7).

The engine is native (``cosim/csrc/engine/engine.hpp``, where its timing
model is explained: plant windows, the encoders' exact edge cycles, the cut
at every DAC latch, the transfer margin). The firmware (Python) sees it as
its platform (``now``, ``irq``, ``advance``, ``advance_masked``) and its bus
(``read32``, ``write32``); :func:`hardware_side` builds it over a backend:

* ``model``: the native golden models, built from the system description and
  owned by the engine, so nothing but the firmware is Python;
* ``verilator``: the Verilated RTL through its batch harness's C API, called
  from C++ (the Python backend object keeps the model alive);
* any other :class:`cosim.backend.HardwareBackend` (``pysim``) through
  Python calls, exact and slow.

Which SoPC ports the robot's encoders and the DAC board connect to is the
board's wiring (:data:`ENCODER_PORTS`, :data:`DAC_PORTS`).
"""

from __future__ import annotations

from hdl.spec import dac as dac_spec

from . import _engine
from .analog import AnalogParams, drive_volts

__all__ = ["hardware_side", "fill_waves", "EngineError", "ENCODER_PORTS", "DAC_PORTS", "LinkPort"]

EngineError = _engine.EngineError

#: the board: the encoders' A, B and index lines go to these SoPC input ports
ENCODER_PORTS = ("qep__a", "qep__b", "qep__index")
#: the DAC board's data bus, first-rank latch enables and second-rank clock
DAC_PORTS = ("dac__data", "dac__le", "dac__ldac")


def _hardware(backend, config):
    """``(hardware argument of the native engine, input names, output names)``."""
    if backend == "model":
        from .model_backend import native_description
        d = native_description(config)
        d["kind"] = "model"
        return d, [p[0] for p in d["inputs"]], [p[0] for p in d["outputs"]] + ["irq"]
    native = getattr(backend, "native_hardware", None)
    if native is not None:
        d = native()
        return d, list(d["inputs"]), list(d["outputs"])
    return backend, list(backend.input_ports), list(backend.output_ports) + ["irq"]


def hardware_side(*, backend, config, plant_params, x0, encoders, analog: AnalogParams,
                  plant_step, dac_channels=3, link=False):
    """The native engine over ``backend`` (see the module docstring).

    Parameters
    ----------
    backend : "model" or cosim.backend.HardwareBackend
        ``"model"``: the native models, inside the engine; else a backend
        object (verilator: driven from C++ through its harness; others through
        their Python methods).
    config : hdl.spec.soc.SoPCConfig
    plant_params : cosim.plant.PlantParams
    x0 : ndarray (12,)
        Initial plant state.
    encoders : sequence of cosim.encoder.EncoderParams
        One per wheel.
    analog : cosim.analog.AnalogParams
        DAC board and amplifier: the motor voltage of every code.
    plant_step : int
        Plant window, cycles.
    link : bool
        Carry the link core's frame stream (``cosim/csrc/engine/link_stream.hpp``:
        :class:`LinkPort` pushes RX frames and pops TX frames). Off, the
        engine is exactly the one without it.
    """
    hw, inputs, outputs = _hardware(backend, config)
    volts = [drive_volts(c, analog) for c in range(1 << dac_spec.BITS)]
    wiring = {"inputs": inputs, "outputs": outputs, "encoder_ports": list(ENCODER_PORTS),
              "dac_ports": list(DAC_PORTS)}
    if link:
        wiring["link"] = LinkPort.ports(config)
    return _engine.Engine(
        hw, plant_params, x0, [float(p.scale) for p in encoders],
        [p.quarters_per_rev if p.index else 0 for p in encoders], dac_channels,
        bool(analog.bipolar), volts, int(plant_step), int(config.clock_hz), wiring)


def fill_waves(side, recorder):
    """Hand what the engine recorded for :meth:`set_waves` to a
    :class:`cosim.waves.WaveRecorder` (values before the window, changes,
    transfers, motor voltages)."""
    w = side.waves()
    recorder.initial.update(w["before"])
    recorder.changes.extend(w["changes"])
    for start, cycles, kind, address, data, response in w["transfers"]:
        recorder.transfer(start, cycles, kind, address, data, response)
    for cycle, *volts in w["voltages"]:
        recorder.voltages(cycle, volts)


class LinkPort:
    """The host's end of the link core's frame stream on the native engine
    (built with ``hardware_side(..., link=True)``): the same
    ``push_rx_frame`` / ``pop_tx_frame`` as every backend has
    (:class:`cosim.backend.HardwareBackend`), with the same cycles."""

    def __init__(self, side, config):
        from .backend import _TxFrames
        self.side = side
        self._ports = self.ports(config)[3:]
        self._tx = _TxFrames(self._ports)

    @staticmethod
    def ports(config) -> list:
        """The link core's stream ports: rx_data, rx_valid, rx_last, tx_data,
        tx_valid, tx_last (the slot's name from the SoPC description)."""
        from hdl.spec.soc import memory_map
        from .backend import LINK_KIND, _RX, _TX
        link = next((p for p in memory_map(config).peripherals if p.kind == LINK_KIND), None)
        if link is None:
            raise EngineError("the SoPC has no link core (SoPCConfig(link=True))")
        return [f"{link.name}__{r}" for r in _RX[:3] + _TX]

    def push_rx_frame(self, frame) -> int:
        """Queue ``frame`` for the RX stream; the cycle of its first byte."""
        return self.side.push_rx_frame(bytes(frame))

    def pop_tx_frame(self):
        """The oldest frame the core has sent and not yet popped, or None."""
        ports = self._ports
        self._tx.feed([(c, ports[r], v) for c, r, v in self.side.take_link_tx()])
        self._tx.flush(self.side.now())
        return self._tx.frames.pop(0)[1] if self._tx.frames else None
