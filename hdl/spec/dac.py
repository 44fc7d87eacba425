"""Description of the AD7541 DAC interface: registers, pins, the force-safe wire,
and the data-sheet timing from which its minimum strobe counts follow.

Behaviour and board circuit: :mod:`hdl.dac` and ``docs/dac.md``. The
conversions (:func:`to_code`, :func:`zero_code`) and :func:`min_cycles`
are pure functions used by the RTL, the golden model and the firmware.
"""

from __future__ import annotations

import math

from .base import Field, Register, RegisterArray, Pin, Wire, core, R, RW, W

__all__ = ["describe", "BITS", "LATCH_NS", "MARGIN_NS", "TIMING_LIMITS", "min_cycles",
           "to_code", "zero_code", "request_range", "MAX_CHANNELS"]

#: Converter resolution (AD7541: 12 bits).
BITS = 12
MAX_CHANNELS = 4

#: Timing figures in ns (worst case, VCC = 4.5 V, -40..+125 °C), see hdl/dac.py and docs/dac.md.
LATCH_NS = {
    "tsu_le": 18.0,    # 74HCT573 set-up time Dn -> LE falling
    "th_le": 9.0,      # 74HCT573 hold time Dn after LE falling
    "tw_le": 24.0,     # 74HCT573 LE pulse width HIGH
    "tpd_le_q": 53.0,  # 74HCT573 propagation LE -> Qn
    "tsu_cp": 18.0,    # 74HCT574 set-up time Dn -> CP rising
    "tw_cp": 24.0,     # 74HCT574 CP pulse width HIGH
    "tpd_cp_q": 53.0,  # 74HCT574 propagation CP -> Qn
    "ts_dac": 1000.0,  # AD7541 output settling to 0.01 % FSR (max)
}
#: FPGA output skew + board delay allowance (ns).
MARGIN_NS = 5.0
#: (shift, width) of the fields of ``timing`` / ``timing_min``.
TIMING_LIMITS = {"setup": (0, 4), "pulse": (4, 4), "hold": (8, 4), "settle": (16, 8)}


def min_cycles(clock_hz):
    """Minimum ``setup``, ``pulse``, ``hold``, ``settle`` cycle counts at ``clock_hz``.

    Returns a dict; every value is at least 1.
    """
    if isinstance(clock_hz, bool) or not isinstance(clock_hz, int) or clock_hz <= 0:
        raise ValueError(f"clock_hz must be a positive integer, not {clock_hz!r}")
    t = 1e9 / clock_hz
    L = LATCH_NS

    def cyc(ns):
        return max(1, math.ceil(ns / t - 1e-9))

    pulse = cyc(max(L["tw_le"], L["tw_cp"]) + MARGIN_NS)
    hold = cyc(L["th_le"] + MARGIN_NS)
    setup = max(1, cyc(L["tsu_le"] + MARGIN_NS) - pulse,
                cyc(L["tpd_le_q"] + L["tsu_cp"] + MARGIN_NS) - pulse - hold)
    settle = max(1, cyc(L["tpd_cp_q"] + L["ts_dac"] + MARGIN_NS) - pulse)
    return {"setup": setup, "pulse": pulse, "hold": hold, "settle": settle}


def zero_code(bipolar=True):
    """The code of 0 V: mid-scale (offset binary) when bipolar, else 0."""
    return 1 << (BITS - 1) if bipolar else 0


def request_range(bipolar=True):
    """``(lo, hi)``: the requests the converter represents without saturating
    (bipolar -2048..2047, unipolar 0..4095)."""
    return (-(1 << (BITS - 1)), (1 << (BITS - 1)) - 1) if bipolar else (0, (1 << BITS) - 1)


def to_code(value, bipolar=True):
    """Signed request → ``(code, saturated)`` as the converter expects it.

    Bipolar: offset binary, ``value`` clamped to -2048..2047, code = value +
    2048. Unipolar: ``value`` clamped to 0..4095.
    """
    lo, hi = request_range(bipolar)
    v = min(max(value, lo), hi)
    return (v - lo if bipolar else v), v != value


_TIMING_DESC = {"setup": "Data set-up cycles before LE (and before LDAC)",
                "pulse": "LE and LDAC high cycles",
                "hold": "Data hold cycles after LE falls",
                "settle": "Settling cycles after LDAC (busy)"}


def _timing_fields(access, values):
    return [Field(k, w, access, reset=values[k], shift=s, desc=_TIMING_DESC[k])
            for k, (s, w) in TIMING_LIMITS.items()]


def describe(*, channels=3, bipolar=True, clock_hz=50_000_000):
    """The DAC interface for ``channels`` converters (1..4) at ``clock_hz``."""
    if isinstance(channels, bool) or not isinstance(channels, int) or \
            not 1 <= channels <= MAX_CHANNELS:
        raise ValueError(f"DAC channels must be an integer in 1..{MAX_CHANNELS}, not "
                         f"{channels!r}")
    if not isinstance(bipolar, bool):
        raise ValueError(f"DAC bipolar must be a bool, not {bipolar!r}")
    mins = min_cycles(clock_hz)
    for k, (_, w) in TIMING_LIMITS.items():
        if mins[k] >= 1 << w:
            raise ValueError(f"DAC clock_hz {clock_hz!r} needs {k} = {mins[k]} cycles, more "
                             f"than the field holds ({(1 << w) - 1})")
    zero = zero_code(bipolar)
    items = [
        RegisterArray("ch", channels, 1, register=Register(
            "ch", "Channel {i} requested output (signed LSBs; a write sends it, or stages it "
            "in simultaneous mode)",
            [Field("value", 16, RW, signed=True, desc="Requested code, two's complement")]),
            base=0),
        Register("ctrl", "Update mode and simultaneous-update command",
                 [Field("sim", 1, RW, desc="Simultaneous mode: writes stage, update sends all"),
                  Field("update", 1, W,
                        desc="Write 1: send every pending channel with one LDAC")], offset=4),
        Register("status", "Sequencer and channel status",
                 [Field("busy", 1, R, shift=0, desc="Update sequence or settling in progress"),
                  Field("forced", 1, R, shift=1,
                        desc="force_safe active (watchdog fault): outputs at 0 V"),
                  Field("pending", channels, R, shift=4, desc="Channel written, not yet sent"),
                  Field("sat", channels, R, shift=8,
                        desc="Channel's request is out of range (saturated)")], offset=5),
        Register("timing", "Strobe timing in cycles (values below timing_min are clamped)",
                 _timing_fields(RW, mins), offset=6),
        Register("timing_min", "Minimum strobe timing at this clock (latch and DAC data-sheet "
                 "figures)", _timing_fields(R, mins), offset=7),
        RegisterArray("out", channels, 1, register=Register(
            "out", "Channel {i} codes in the board latches",
            [Field("code", BITS, R, shift=0, reset=zero,
                   desc="Code in the converter (after the last LDAC)"),
             Field("staged", BITS, R, shift=16, reset=zero,
                   desc="Code in the first-rank latch")]), base=8),
    ]
    return core("dac", "AD7541 12-bit DAC interface: two-rank latches, shared data bus, "
                "common LDAC", dict(channels=channels, bipolar=bipolar, clock_hz=clock_hz),
                items,
                pins=(Pin("data", BITS, "out", "shared data bus to the first-rank latches"),
                      Pin("le", channels, "out", "first-rank latch enable, one per channel"),
                      Pin("ldac", 1, "out", "second-rank clock, common (rising edge)")),
                wires=(Wire("force_safe", 1, "in",
                            "while high every channel is driven to the 0 V code"),),
                clock=f"strobe minimums derived at {clock_hz} Hz")


#: The parameters that give this core its widest register layout (the one
#: ``layout.hpp`` describes to the native models, :mod:`hdl.spec.codegen`).
WIDEST = dict(channels=MAX_CHANNELS)
