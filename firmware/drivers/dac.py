"""DAC-interface driver (three AD7541 behind two-rank latches, :mod:`hdl.dac`).

Codes and volts
---------------
The channel registers take a *signed request* in converter LSBs; the IP turns
it into the converter code (bipolar: offset binary, ``code = value + 2**(bits-1)``,
requests outside ``-2**(bits-1) .. 2**(bits-1)-1`` saturate; unipolar:
``0 .. 2**bits - 1``; :func:`hdl.spec.dac.to_code`). The board's bipolar
AD7541 circuit gives

    bipolar:   V = vref * value / 2**(bits-1)  = vref * (code - 2**(bits-1)) / 2**(bits-1)
    unipolar:  V = vref * value / 2**bits

so full scale is ``-vref .. vref * (1 - 2**-(bits-1))``. ``vref`` and
``bipolar`` are driver parameters (the firmware's build configuration); they
must match the board (``cosim.analog``) — the driver does not import it.
``bits`` must be the converter's (:data:`hdl.spec.dac.BITS`, the width of
``out*.code``). Volts are rounded to the nearest LSB.

Simultaneous update: in ``sim`` mode writes to the channel registers only
stage; :meth:`update` (``ctrl.update``) sends every pending channel with one
common LDAC, so all motors change in the same cycle. :meth:`write_volts`
does the whole sequence: channel writes, then one update write.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from firmware.cost import CostMeter
from hdl.spec import dac as _spec

from ._base import Driver, check_int, check_bool

__all__ = ["DAC", "DACStatus"]


class DACStatus(NamedTuple):
    busy: bool
    forced: bool            # watchdog fault: outputs forced to 0 V
    pending: int            # bit c: channel c staged, not yet sent
    saturated: int          # bit c: channel c's request saturated


class DAC(Driver):
    """AD7541 x N interface.

    Parameters
    ----------
    hal : firmware.hal.HAL
    name : str
    vref : float
        Full-scale voltage of the converter circuit, V (> 0).
    bits : int
        Converter resolution (the IP has :data:`hdl.spec.dac.BITS`).
    bipolar : bool
        Offset-binary bipolar circuit (True) or unipolar.

    Attributes
    ----------
    channels : int
        From the memory map's ``ch`` register array.
    lo, hi : int
        The converter's request range (signed LSBs).
    lsb : float
        Volts per LSB.
    zero : int
        The code of 0 V (:func:`hdl.spec.dac.zero_code`).
    """

    kind = "dac"

    def __init__(self, hal, name: str = "dac", *, vref: float = 10.0, bits: int = _spec.BITS,
                 bipolar: bool = True, meter=None):
        super().__init__(hal, name, meter=meter)
        if isinstance(vref, bool) or not isinstance(vref, (int, float)) or \
                not math.isfinite(vref) or not vref > 0:
            raise ValueError(f"DAC vref {vref!r}, expected a finite voltage > 0 V")
        r = self.regs
        width = r.out[0].field("code").width
        if check_int("DAC bits", bits, 1, 16) != width:
            raise ValueError(f"DAC bits {bits!r}, expected {width} (the converter code "
                             f"width in the memory map)")
        self.vref = float(vref)
        self.bits = bits
        self.bipolar = check_bool("DAC bipolar", bipolar)
        self.channels = n = r._desc.array("ch").count
        self.zero = _spec.zero_code(self.bipolar)
        if self.bipolar:
            self.lo, self.hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
            self.lsb = self.vref / (1 << (bits - 1))
        else:
            self.lo, self.hi = 0, (1 << bits) - 1
            self.lsb = self.vref / (1 << bits)
        self._sim = False
        # write_values(): the request field, the channel addresses, the update words
        value = r.ch[0].field("value")
        self._req_lo, self._req_hi = -(1 << (value.width - 1)), (1 << (value.width - 1)) - 1
        if not self._req_lo <= self.lo < self.hi <= self._req_hi:
            raise ValueError(f"DAC {name!r}: the request field ({value.width} bits) cannot "
                             f"hold the converter range {self.lo}..{self.hi}")
        self._req_mask, self._req_shift = (1 << value.width) - 1, value.shift
        self._ch_addrs = tuple(c.address for c in r.ch)
        self._ctrl_addr = r.ctrl.address
        self._send_addrs = self._ch_addrs + (self._ctrl_addr,)
        self._update_word = {sim: r.ctrl.pack(sim=int(sim), update=1) for sim in (False, True)}
        # one write_value() per channel, one update() in simultaneous mode
        self._values_cycles = {sim: (n + sim) * self._call_cycles for sim in (False, True)}
        # scale, round and clamp per channel
        self._volts_cycles = (0 if meter is None else
                              CostMeter(meter.model).fops(mul=n, f2i=n, cmp=2 * n).take())

    # -- conversions (pure) -------------------------------------------------------
    def volts_to_value(self, volts: float) -> int:
        """Nearest request for ``volts``, clamped to the converter range."""
        if isinstance(volts, bool) or not isinstance(volts, (int, float)) or \
                not math.isfinite(volts):
            raise ValueError(f"DAC voltage {volts!r}, expected a finite number")
        v = math.floor(volts / self.lsb + 0.5)
        return min(max(v, self.lo), self.hi)

    def value_to_volts(self, value: int) -> float:
        value = check_int("DAC value", value, self.lo, self.hi)
        return value * self.lsb

    def value_to_code(self, value: int) -> int:
        return _spec.to_code(check_int("DAC value", value, self.lo, self.hi), self.bipolar)[0]

    def code_to_volts(self, code: int) -> float:
        code = check_int("DAC code", code, 0, (1 << self.bits) - 1)
        return (code - self.zero) * self.lsb

    # -- configuration ----------------------------------------------------------------
    def _check_ch(self, ch):
        return check_int("DAC channel", ch, 0, self.channels - 1)

    def set_simultaneous(self, enabled: bool = True) -> None:
        """Simultaneous mode: channel writes stage, :meth:`update` sends."""
        self._charge()
        self._sim = check_bool("enabled", enabled)
        self.regs.ctrl.write_fields(sim=int(enabled))

    def set_timing(self, *, setup: int | None = None, pulse: int | None = None,
                   hold: int | None = None, settle: int | None = None) -> dict:
        """Strobe timing in cycles; unnamed fields keep their current value. Values
        below ``timing_min`` are clamped by the hardware. Returns the timing written."""
        self._charge()
        cur = self.timing()
        reg = self.regs.timing
        new = {}
        for k, v in (("setup", setup), ("pulse", pulse), ("hold", hold), ("settle", settle)):
            w = reg.field(k).width
            new[k] = cur[k] if v is None else check_int(f"DAC timing {k}", v, 1,
                                                         (1 << w) - 1)
        reg.write_fields(**new)
        return new

    def timing(self) -> dict:
        return self.regs.timing.read_fields()

    def timing_min(self) -> dict:
        return self.regs.timing_min.read_fields()

    # -- output -------------------------------------------------------------------------
    def _request(self, value) -> int:
        """``value`` as a request the channel register holds, or ``ValueError``."""
        if value.__class__ is int and self._req_lo <= value <= self._req_hi:
            return value
        return check_int("DAC value", value, self._req_lo, self._req_hi)

    def write_value(self, ch: int, value: int) -> None:
        """Request ``value`` (signed LSBs) on channel ``ch`` (sent now unless in
        simultaneous mode). Out-of-range requests saturate in hardware."""
        self._charge()
        ch = self._check_ch(ch)
        self._wr(self._ch_addrs[ch],
                 (self._request(value) & self._req_mask) << self._req_shift)

    def update(self) -> None:
        """Send every pending channel with one LDAC (simultaneous mode)."""
        self._charge()
        self._wr(self._ctrl_addr, self._update_word[self._sim])

    def write_values(self, values) -> list:
        """Write one request per channel, then (simultaneous mode) one update.

        Every value is checked before the first write, so a bad one writes nothing.
        """
        values = list(values)
        if len(values) != self.channels:
            raise ValueError(f"DAC values {values!r}, expected {self.channels} values")
        self._send([self._request(v) for v in values])
        return values

    def _send(self, req) -> None:
        """Write the checked requests ``req`` (one per channel), then the update."""
        m = self._meter
        if m is not None:
            m.cycles(self._values_cycles[self._sim])
        mask, shift = self._req_mask, self._req_shift
        words = [(v & mask) << shift for v in req]
        if self._sim:
            self.hal.write_many(self._send_addrs, words + [self._update_word[True]])
        else:
            self.hal.write_many(self._ch_addrs, words)

    def write_volts(self, volts) -> list:
        """Convert and write one voltage per channel (simultaneous update if
        enabled); returns the requests written (signed LSBs)."""
        volts = list(volts)
        if len(volts) != self.channels:
            raise ValueError(f"DAC voltages {volts!r}, expected {self.channels} values")
        m = self._meter
        if m is not None:
            m.cycles(self._volts_cycles)
        lsb, lo, hi, floor, finite = self.lsb, self.lo, self.hi, math.floor, math.isfinite
        out = []
        for v in volts:
            x = float(v)
            if not finite(x):
                raise ValueError(f"DAC voltage {x!r}, expected a finite number")
            q = floor(x / lsb + 0.5)          # as volts_to_value
            out.append(lo if q < lo else hi if q > hi else q)
        # converter codes always fit the request field (its width >= bits, checked above)
        self._send(out)
        return out

    def status(self) -> DACStatus:
        self._charge()
        f = self.regs.status.read_fields()
        return DACStatus(bool(f["busy"]), bool(f["forced"]), f["pending"], f["sat"])

    def code(self, ch: int) -> int:
        """Code in converter ``ch`` (after the last LDAC)."""
        self._charge()
        return self.regs.out[self._check_ch(ch)].read_fields()["code"]

    def codes(self) -> list:
        return [self.code(c) for c in range(self.channels)]

    def staged(self, ch: int) -> int:
        """Code in the first-rank latch of ``ch``."""
        self._charge()
        return self.regs.out[self._check_ch(ch)].read_fields()["staged"]
