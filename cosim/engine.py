"""The co-simulation engine: plant, encoder pins, SoPC, firmware and analog side
on one virtual clock of FPGA cycles (DESIGN.md decisions 1, 3 and 7).

How time advances
-----------------
The firmware (RTOS kernel, drivers, control law) is the only thing that
"asks for" time: a CPU compute segment (``Platform.advance``) or a bus
transfer (``Bus.read32``/``write32``). The engine serves both from the
hardware backend, and keeps the plant one *window* ahead of the hardware:

1. A window ``[w0, w1)`` (``plant_step`` cycles) is integrated with the motor
   voltages in force at ``w0`` (RK4, exact breakpoints at payload events);
   the encoder model turns the wheel angles over the window into the exact
   cycles of every A/B/index transition, queued as pin events.
2. The backend runs with those pin events applied on their cycles, and stops
   at every output change (a DAC latch strobe).
3. A DAC latch at cycle ``c`` inside the window changes a motor voltage: the
   window is cut at ``c`` — the plant state at ``c`` is integrated exactly
   from ``w0`` under the old voltages, the pin events after ``c`` are
   dropped, and a new window starts at ``c`` with the new voltages.

So a voltage acts from the cycle its latch strobe fires, edges land on the
cycle the interpolated wheel angle crosses a count boundary, and the run is
a pure function of the scenario and seed.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from cosim import plant as plant_mod

__all__ = ["EngineError", "HardwareSide"]


class EngineError(RuntimeError):
    """The co-simulation cannot continue (inconsistent configuration, backend failure)."""


class HardwareSide:
    """The physical world around the SoPC, seen from the firmware as a
    :class:`firmware.rtos.Platform` and a :class:`firmware.hal.Bus`.

    Parameters
    ----------
    backend : cosim.backend.HardwareBackend
    plant_params : cosim.plant.PlantParams
    x0 : ndarray
        Initial plant state.
    encoders : object
        Encoder pin model with ``reset(angles)`` and
        ``pin_events(c0, c1, angle0, rate0, angle1, rate1)`` returning sorted
        ``(cycle, port, value)`` events in ``(c0, c1]``.
    analog : object
        Analog model with ``on_output(cycle, port, value) -> bool`` (True when
        a motor voltage changed) and ``voltages()`` (V, shape (3,)).
    plant_step : int
        Window length in cycles.
    """

    def __init__(self, *, backend, plant_params, x0, encoders, analog, plant_step,
                 recorder=None):
        if not isinstance(plant_step, int) or plant_step < 2 * self.TRANSFER_MARGIN:
            raise ValueError(f"plant_step {plant_step!r} cycles, expected an integer >= "
                             f"{2 * self.TRANSFER_MARGIN}")
        self.backend = backend
        self.clock_hz = backend.clock_hz
        self.params = plant_params
        self.encoders = encoders
        self.analog = analog
        self.plant_step = int(plant_step)
        self._dt = 1.0 / self.clock_hz
        self.x = np.asarray(x0, dtype=float).copy()   # plant state at cycle w0
        self.w0 = backend.cycle
        self.w1 = self.w0
        self.x1 = self.x
        self.u = np.asarray(analog.voltages(), dtype=float).copy()
        self.encoders.reset(plant_mod.wheel_angles(self.x) + 0.0)
        # The encoder pins take their initial levels before the firmware starts.
        self.pins = deque(self.encoders.levels(self.w0))
        self.output_log = []        # every backend output event (cycle, port, value)
        self.voltage_log = []       # (cycle, U1, U2, U3) at every change
        self.bus_cycles = 0
        self.windows = 0
        self.cuts = 0
        self.recorder = recorder      # cosim.waves.WaveRecorder or None

    # -- the plant window -------------------------------------------------------
    def _rates(self, x):
        return plant_mod.wheel_speed(x) / self.params.R

    def _open_window(self):
        """Start the window at the current cycle (= w1 of the previous one)."""
        c0 = self.backend.cycle
        c1 = c0 + self.plant_step
        t0, dt = c0 * self._dt, self.plant_step * self._dt
        x1 = plant_mod.step(self.x, self.u, t0, dt, self.params)
        ev = self.encoders.pin_events(c0, c1, plant_mod.wheel_angles(self.x),
                                      self._rates(self.x), plant_mod.wheel_angles(x1),
                                      self._rates(x1))
        self.pins.extend(ev)       # after any pin events still due at c0 (initial levels)
        self.w0, self.w1, self.x1 = c0, c1, x1
        self.windows += 1

    def _ensure_window(self):
        now = self.backend.cycle
        if now >= self.w1:
            if now > self.w1:
                raise EngineError(f"hardware at cycle {now} ran past the plant window end "
                                  f"{self.w1}")
            if self.w1 > self.w0:
                self.x = self.x1
            self._open_window()

    def _restart_window(self, u_used):
        """End the window at the current cycle: integrate the plant from ``w0``
        to now under ``u_used`` (the voltages in force until now), drop the
        pin events after now; the next window opens from here."""
        now = self.backend.cycle
        if now > self.w0:
            self.x = plant_mod.step(self.x, u_used, self.w0 * self._dt,
                                    (now - self.w0) * self._dt, self.params)
        self.encoders.resync(now, plant_mod.wheel_angles(self.x))
        self.w0 = self.w1 = now
        self.x1 = self.x
        # An event at cycle ``now`` is a crossing in (now - 1, now]: the state
        # the encoders restart from already includes it, the hardware has not
        # seen it yet (pins of the end cycle belong to the next operation), so
        # it stays; only the crossings after now are generated again.
        pins = self.pins
        while pins and pins[-1][0] > now:
            pins.pop()
        self.cuts += 1

    def _take_pins(self, end):
        """Pin events with cycle < end (not removed)."""
        out = []
        for ev in self.pins:
            if ev[0] >= end:
                break
            out.append(ev)
        return out

    def _consume(self, n):
        rec = self.recorder
        for _ in range(n):
            ev = self.pins.popleft()
            if rec is not None:
                rec.pin(*ev)

    def _handle_outputs(self):
        changed = False
        rec = self.recorder
        for ev in self.backend.take_output_events():
            self.output_log.append(ev)
            if rec is not None:
                rec.output(*ev)
            if self.analog.on_output(*ev):
                changed = True
        if changed:
            u_old = self.u
            self.u = np.asarray(self.analog.voltages(), dtype=float).copy()
            self.voltage_log.append((self.backend.cycle, *self.u))
            if rec is not None:
                rec.voltages(self.backend.cycle, self.u)
            self._restart_window(u_old)

    # -- Platform (firmware.rtos) ---------------------------------------------------
    def now(self):
        return self.backend.cycle

    def irq(self):
        return self.backend.irq

    def advance(self, cycles, *, stop_on_irq=True):
        """Run the hardware up to ``cycles`` cycles; return early once IRQ is high."""
        done = 0
        while done < cycles:
            self._ensure_window()
            m = min(cycles - done, self.w1 - self.backend.cycle)
            pins = self._take_pins(self.backend.cycle + m)
            res = self.backend.advance(m, pins, stop_on_irq=stop_on_irq, stop_on_output=True)
            self._consume(res.pins_used)
            done += res.cycles
            self._handle_outputs()
            if res.reason == "irq" and stop_on_irq:
                break
        return done

    def advance_masked(self, cycles):
        return self.advance(cycles, stop_on_irq=False)

    # -- Bus (firmware.hal) --------------------------------------------------------------
    #: a transfer is never started closer than this to a window end, so the
    #: pin events it must apply on the way are all known
    TRANSFER_MARGIN = 64

    def _transfer(self, op, *args):
        self._ensure_window()
        if self.w1 - self.backend.cycle < self.TRANSFER_MARGIN:
            self._restart_window(self.u)
            self._ensure_window()
        pins = self._take_pins(self.w1)
        start = self.backend.cycle
        res = op(*args, pins=pins)
        self._consume(res.pins_used)
        if self.recorder is not None:
            write = op == self.backend.write
            self.recorder.transfer(start, res.cycles, "write" if write else "read", args[0],
                                   args[1] if write else res.data, int(res.response))
        self.bus_cycles += res.cycles
        if self.backend.cycle > self.w1:
            raise EngineError(f"bus transfer of {res.cycles} cycles crossed the plant window "
                              f"end at cycle {self.w1}")
        self._handle_outputs()
        return res

    def read32(self, address):
        res = self._transfer(self.backend.read, address)
        return res.data, res.response

    def write32(self, address, data, byteenable=0xF):
        return self._transfer(self.backend.write, address, data, byteenable).response

    # -- truth for telemetry ---------------------------------------------------------------
    def state_now(self):
        """Plant state at the current cycle (integrated from the window start)."""
        now = self.backend.cycle
        if now == self.w0:
            return self.x.copy()
        return plant_mod.step(self.x, self.u, self.w0 * self._dt, (now - self.w0) * self._dt,
                              self.params)

    @property
    def t(self):
        return self.backend.cycle * self._dt
