"""The analog side of the DAC board as a pure model (no Amaranth import).

Chain per channel: 12-bit code → AD7541 with the bipolar offset circuit
(offset binary, ±VREF) → power amplifier (gain, saturation at the drive rails)
→ motor terminal voltage, with an optional first-order settling and/or slew
limit. The input is the list of latch events ``(cycle, channel, code)`` that
the DAC's golden model (:attr:`hdl.model.dac.DACModel.latch_events`) or the
RTL's pins (LDAC rising edges) give; the output is the voltage of each channel
as a function of the cycle.

Units: volts, seconds, V/s; the cycle is the FPGA clock count (``clock_hz``).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from hdl.spec.dac import BITS   # the converter's resolution, from the core's description

__all__ = ["AnalogParams", "code_to_dac_volts", "drive_volts", "AnalogOutput"]

FULL = 1 << BITS


@dataclass(frozen=True)
class AnalogParams:
    """Parameters of the DAC board and the motor drive.

    Attributes
    ----------
    vref : float
        Reference voltage of the AD7541 (V); bipolar output spans ±vref.
    bipolar : bool
        Offset-binary bipolar circuit (code 2048 = 0 V) or unipolar (0..vref).
    gain_error : float
        Relative gain error of the converter (e.g. 0.001 = +0.1 %), applied
        to the ideal output.
    inl_lsb : float
        Integral nonlinearity amplitude in LSB, as a smooth bow that is zero at
        both ends and at mid-scale (AD7541A: ±0.5 LSB max).
    amp_gain : float
        Voltage gain of the power amplifier (V/V).
    v_sat : float
        Drive saturation (V): the amplifier output is clamped to ±v_sat.
    delay_s : float
        Delay from the LDAC edge to the start of the output change (second-rank
        tpd + the DAC's propagation delay), s.
    tau_s : float
        First-order settling time constant of DAC + amplifier (s); 0 = step.
    slew_v_per_s : float
        Slew-rate limit of the amplifier output (V/s); ``math.inf`` = none.
        With both tau and slew set the slew limit applies to the first-order
        response's target approach (the slower of the two wins).
    clock_hz : int
        FPGA clock, to convert cycles to seconds.
    """
    vref: float = 10.0
    bipolar: bool = True
    gain_error: float = 0.0
    inl_lsb: float = 0.0
    amp_gain: float = 2.4
    v_sat: float = 24.0
    delay_s: float = 0.0
    tau_s: float = 0.0
    slew_v_per_s: float = math.inf
    clock_hz: int = 50_000_000

    def __post_init__(self):
        for name in ("vref", "amp_gain", "v_sat"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not v > 0 or not math.isfinite(v):
                raise ValueError(f"AnalogParams.{name} must be a positive finite number, "
                                 f"not {v!r}")
        for name in ("delay_s", "tau_s"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not v >= 0 or not math.isfinite(v):
                raise ValueError(f"AnalogParams.{name} must be a finite number >= 0, "
                                 f"not {v!r}")
        if not isinstance(self.slew_v_per_s, (int, float)) or not self.slew_v_per_s > 0:
            raise ValueError(f"AnalogParams.slew_v_per_s must be > 0 (math.inf for none), "
                             f"not {self.slew_v_per_s!r}")
        if not isinstance(self.gain_error, (int, float)) or not abs(self.gain_error) < 0.5:
            raise ValueError(f"AnalogParams.gain_error must be a fraction in (-0.5, 0.5), "
                             f"not {self.gain_error!r}")
        if not isinstance(self.inl_lsb, (int, float)) or not abs(self.inl_lsb) <= 8:
            raise ValueError(f"AnalogParams.inl_lsb must be within ±8 LSB, "
                             f"not {self.inl_lsb!r}")
        if not isinstance(self.clock_hz, int) or self.clock_hz <= 0:
            raise ValueError(f"AnalogParams.clock_hz must be a positive integer, "
                             f"not {self.clock_hz!r}")


def code_to_dac_volts(code: int, p: AnalogParams = AnalogParams()) -> float:
    """AD7541 + offset circuit output for ``code`` (V)."""
    if not isinstance(code, int) or not 0 <= code < FULL:
        raise ValueError(f"DAC code must be an integer in 0..{FULL - 1}, not {code!r}")
    x = code / FULL                                     # 0 .. 1 - 1 LSB
    bow = p.inl_lsb * math.sin(2 * math.pi * x) / FULL  # fraction of FS
    if p.bipolar:
        v = p.vref * (2 * (x + bow) - 1)
    else:
        v = p.vref * (x + bow)
    return v * (1 + p.gain_error)


def drive_volts(code: int, p: AnalogParams = AnalogParams()) -> float:
    """Steady-state motor voltage for ``code`` (V), amplifier saturated at ±v_sat."""
    v = code_to_dac_volts(code, p) * p.amp_gain
    return max(-p.v_sat, min(p.v_sat, v))


class AnalogOutput:
    """Voltage of each channel over time, from latch events.

    Parameters
    ----------
    events : iterable of (cycle, channel, code)
        Latch events in non-decreasing cycle order (several channels may share
        a cycle: a simultaneous update).
    channels : int
    params : AnalogParams
    initial_code : int or None
        Code before the first event (default: the 0 V code).
    """

    def __init__(self, events, *, channels=3, params: AnalogParams = AnalogParams(),
                 initial_code=None):
        if not isinstance(channels, int) or channels < 1:
            raise ValueError(f"channels must be a positive integer, not {channels!r}")
        self.p = params
        self.channels = channels
        init = initial_code if initial_code is not None else \
            (FULL // 2 if params.bipolar else 0)
        v0 = drive_volts(init, params)
        # Per channel: segments (t_start, v_from, v_target); v_from is the voltage
        # reached at t_start by the previous segment.
        self._segs = [[(-math.inf, v0, v0)] for _ in range(channels)]
        last = -math.inf
        for cycle, ch, code in events:
            if cycle < last:
                raise ValueError(f"latch events must be in cycle order; {cycle!r} after "
                                 f"{last!r}")
            if not 0 <= ch < channels:
                raise ValueError(f"channel {ch!r} outside 0..{channels - 1}")
            last = cycle
            t = cycle / params.clock_hz + params.delay_s
            target = drive_volts(code, params)
            segs = self._segs[ch]
            if target == segs[-1][2]:
                continue
            segs.append((t, self._eval(segs[-1], t), target))
        self._starts = [[s[0] for s in segs] for segs in self._segs]

    def _eval(self, seg, t):
        t0, v_from, target = seg
        if t0 == -math.inf or t < t0:
            return v_from if t0 != -math.inf else target
        dt = t - t0
        dv = target - v_from
        if self.p.tau_s > 0:
            v = target - dv * math.exp(-dt / self.p.tau_s)
        else:
            v = target
        if math.isfinite(self.p.slew_v_per_s):
            limit = self.p.slew_v_per_s * dt
            if abs(v - v_from) > limit:
                v = v_from + math.copysign(limit, dv)
        return v

    def voltage(self, channel: int, t: float) -> float:
        """Motor voltage of ``channel`` at time ``t`` (s)."""
        if not 0 <= channel < self.channels:
            raise ValueError(f"channel {channel!r} outside 0..{self.channels - 1}")
        i = bisect.bisect_right(self._starts[channel], t) - 1
        return self._eval(self._segs[channel][max(i, 0)], t)

    def at_cycle(self, channel: int, cycle: int) -> float:
        """Motor voltage of ``channel`` at clock ``cycle``."""
        return self.voltage(channel, cycle / self.p.clock_hz)

    def voltages(self, cycle: int):
        """All channels' voltages at ``cycle``."""
        return [self.at_cycle(c, cycle) for c in range(self.channels)]
