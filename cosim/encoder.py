"""Incremental (quadrature) encoder pin model: wheel angles -> A/B/index edges at exact cycles.

The plant integrates a step from clock cycle ``c0`` to ``c1`` and reports, for
every wheel, the angle ``psi`` (rad) and angular rate ``psi'`` (rad/s, wheel
shaft; the plant's rim speed ``w`` gives ``psi' = w / R``) at both ends.  This
module turns those into the pin changes of one incremental encoder per wheel,
each placed at the clock cycle at which the new level is applied.

Convention
----------
``lines`` pulses per encoder revolution; the encoder shaft turns ``gear_ratio``
times per wheel revolution (``invert`` flips its sense).  The encoder angle is
``theta = sign * gear_ratio * psi`` and the quarter-cycle state is::

    s = floor(theta / (2 pi) * 4 * lines)          (an unbounded integer)

    s mod 4        0      1      2      3
    (A, B)       (0,0)  (1,0)  (1,1)  (0,1)       A leads B for theta increasing
    index = 1 while s mod (4 lines) == 0          one quarter wide, at A = B = 0

so there are ``4 * lines * gear_ratio`` counts per wheel revolution, and an
ideal x4 decoder started at ``s`` reads ``s`` at every instant.  This matches
the direction rule of :mod:`hdl.model.qep` (x4, ``inv = 0``: counts up).

Interpolation inside a step
---------------------------
Within ``[c0, c1]`` the angle is the cubic Hermite polynomial of the four
values ``(psi0, psi0', psi1, psi1')``.  The edges are *exact for this
interpolant* (it is what the model claims, not the plant's true trajectory:
the plant's RK4 step is 4th order, the Hermite cubic matches its end values
and slopes and is itself 4th-order accurate, so the two differ by O(h^4)).
Non-monotone steps (a wheel reversing) are split at the cubic's extrema into
monotone pieces; every quarter boundary a piece crosses is solved by a
safeguarded Newton iteration (bracketed, falls back to bisection) to ~1e-13
of the step, i.e. far below one cycle.  Back-and-forth crossings come out in
time order.

Exact cycle rule
----------------
With ``N = c1 - c0`` and ``tau in [0, 1]`` the step fraction of a boundary
crossing (``t - t0 = tau * N / clock_hz``)::

    cycle = c0 + ceil(tau * N),   clamped into c0 + 1 .. c1

The new level is present *from that cycle on*: the pin value at cycle ``j``
(``c0 < j <= c1``) is the quarter state of the interpolant at the instant
``t_j = t0 + (j - c0) / clock_hz`` (with the convention that a crossing landing
exactly on ``t_j`` is already applied at ``j``; rounding of ``tau * N`` is
~1e-12 cycle, so only such exact ties can go either way).  Nothing happens at
``c0`` itself: it belongs to the previous step.  Several crossings of one
channel landing in the same cycle are merged into one event carrying the net
final state and the number of crossings merged (``n > 1``: the decoder sees a
phase error (both A and B changing) or misses counts); if they cancel out the
pins do not change, no event is emitted and only the statistics record it.

Discontinuity: if ``psi0`` does not lie in the channel's current quarter state
(after :meth:`EncoderBank.reset` with other angles, or a caller that skipped a
step), the jump is treated as crossings at ``tau = 0`` (cycle ``c0 + 1``).

Output
------
:meth:`EncoderBank.edges` returns events ``(cycle, channel, a, b, index, n)``
(:data:`EVENT_FIELDS`) sorted by ``(cycle, channel)``.  :meth:`EncoderBank.pin_events`
returns the same as port writes ``(cycle, port, value)`` of the SoPC's 3-bit
vectors ``qep__a``, ``qep__b``, ``qep__index`` (bit ``i`` = channel ``i``;
prefix configurable), only for ports whose vector changes.  The ``*_batch``
variants take many consecutive plant steps in one call (same results as step
by step).

Implementation
--------------
The crossing solver is C++ (``cosim/csrc/engine/encoder.hpp``, bound as
``cosim._engine.EncoderBank``), so that the co-simulation engine can call it
in its hot loop; :class:`EncoderBank` checks the arguments and delegates.  It
keeps the quarter state in 64 bits, within ``+-2**52`` (angles of ~10**13 rad
at 512 lines): beyond that it raises :class:`OverflowError`.

This module imports nothing from ``hdl`` or ``firmware``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from . import _engine

__all__ = ["EncoderParams", "EncoderBank", "EncoderStats", "EVENT_FIELDS", "QUAD_TABLE"]

#: Fields of one event tuple returned by :meth:`EncoderBank.edges`.
EVENT_FIELDS = ("cycle", "channel", "a", "b", "index", "n")
#: (A, B) for the quarter state ``s mod 4``.
QUAD_TABLE = ((0, 0), (1, 0), (1, 1), (0, 1))
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class EncoderParams:
    """One incremental encoder.

    Attributes
    ----------
    lines : int
        Pulses (A periods) per revolution of the encoder disc, >= 1 (512).
    gear_ratio : float
        Encoder shaft revolutions per wheel revolution, > 0 (1.0: the encoder
        sits on the wheel shaft; > 1 if it sits on the motor before a gearbox).
    index : bool
        One index pulse per encoder revolution (True).
    invert : bool
        Reverse the counting direction of this channel (False).
    """
    lines: int = 512
    gear_ratio: float = 1.0
    index: bool = True
    invert: bool = False

    def __post_init__(self):
        v = self.lines
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"EncoderParams.lines = {v!r}, expected an integer >= 1")
        v = self.gear_ratio
        if (isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating))
                or not math.isfinite(v) or not v > 0):
            raise ValueError(f"EncoderParams.gear_ratio = {v!r}, expected a finite number > 0")
        for name in ("index", "invert"):
            v = getattr(self, name)
            if not isinstance(v, (bool, np.bool_)):
                raise ValueError(f"EncoderParams.{name} = {v!r}, expected True or False")

    @property
    def quarters_per_rev(self) -> int:
        """Quarter states (x4 counts) per encoder revolution, ``4 * lines``."""
        return 4 * int(self.lines)

    @property
    def counts_per_wheel_rev(self) -> float:
        """x4 counts per wheel revolution, ``4 * lines * gear_ratio``."""
        return 4 * int(self.lines) * float(self.gear_ratio)

    @property
    def scale(self) -> float:
        """Quarter states per radian of wheel angle (signed by ``invert``)."""
        k = 4 * int(self.lines) * float(self.gear_ratio) / _TWO_PI
        return -k if self.invert else k


@dataclass
class EncoderStats:
    """Counters of one channel since the last reset.

    ``crossings``: quarter boundaries crossed; ``events``: pin events emitted;
    ``merged``: crossings that did not get an event of their own (merged into
    another one of the same cycle or cancelled); ``merged_events``: events
    with ``n > 1``; ``illegal``: events where A and B change together (a QEP
    phase error); ``cancelled``: cycles whose crossings cancelled out.
    """
    crossings: int = 0
    events: int = 0
    merged: int = 0
    merged_events: int = 0
    illegal: int = 0
    cancelled: int = 0


class EncoderBank:
    """``n_channels`` encoders sampled from the plant's wheel angles.

    Parameters
    ----------
    n_channels : int
        Number of encoders (3: one per wheel), at most 32 (the port vectors
        are 32-bit).
    params : EncoderParams or sequence of EncoderParams
        Shared by all channels, or one per channel.
    clock_hz : int
        FPGA clock (50 MHz); converts step fractions to cycles.
    port_prefix : str
        Prefix of the pin ports used by :meth:`pin_events` (``"qep__"``:
        ports ``qep__a``, ``qep__b``, ``qep__index``).
    """

    #: most channels of one bank (bits of the port vectors)
    MAX_CHANNELS = 32

    def __init__(self, n_channels: int = 3, params: EncoderParams | Sequence[EncoderParams] = None,
                 clock_hz: int = 50_000_000, *, port_prefix: str = "qep__"):
        if isinstance(n_channels, bool) or not isinstance(n_channels, (int, np.integer)) \
                or n_channels < 1:
            raise ValueError(f"EncoderBank n_channels = {n_channels!r}, expected an integer >= 1")
        if n_channels > self.MAX_CHANNELS:
            raise ValueError(f"EncoderBank n_channels = {n_channels!r}, expected at most "
                             f"{self.MAX_CHANNELS} (the port vectors are 32-bit)")
        if isinstance(clock_hz, bool) or not isinstance(clock_hz, (int, np.integer)) \
                or clock_hz < 1:
            raise ValueError(f"EncoderBank clock_hz = {clock_hz!r}, expected an integer > 0")
        if not isinstance(port_prefix, str):
            raise ValueError(f"EncoderBank port_prefix = {port_prefix!r}, expected a string")
        n = int(n_channels)
        if params is None:
            params = EncoderParams()
        if isinstance(params, EncoderParams):
            plist = [params] * n
        else:
            plist = list(params)
            if len(plist) != n or not all(isinstance(p, EncoderParams) for p in plist):
                raise ValueError(f"EncoderBank params = {params!r}, expected an EncoderParams "
                                 f"or a sequence of {n} EncoderParams")
        self.n = n
        self.params = tuple(plist)
        self.clock_hz = int(clock_hz)
        self.ports = (port_prefix + "a", port_prefix + "b", port_prefix + "index")
        # index period in quarter states, 0 = no index
        self._native = _engine.EncoderBank([p.scale for p in plist],
                                           [p.quarters_per_rev if p.index else 0 for p in plist],
                                           self.clock_hz, self.ports)
        self.reset([0.0] * n)

    # -- state ------------------------------------------------------------------
    def reset(self, angles, cycle: int = 0) -> None:
        """Set each channel's quarter state from its wheel angle (rad), clear the
        statistics; ``cycle`` is the cycle of that state (steps start there or later)."""
        self._native.reset(angles, int(cycle))

    def state(self) -> list[tuple[int, int, int]]:
        """Current pin levels ``(a, b, index)`` of each channel."""
        return self._native.state()

    def counts(self) -> list[int]:
        """Current quarter state ``s`` of each channel (what an ideal x4 decoder
        started at ``s = 0`` would read)."""
        return self._native.counts()

    def vectors(self) -> tuple[int, int, int]:
        """Current port values ``(a, b, index)`` as bit vectors (bit i = channel i)."""
        return self._native.vectors()

    @property
    def cycle(self) -> int:
        """End cycle of the last step (or the reset cycle)."""
        return self._native.cycle

    @property
    def stats(self) -> list[EncoderStats]:
        """:class:`EncoderStats` of each channel since the last reset (a snapshot)."""
        return [EncoderStats(*s) for s in self._native.stats()]

    # -- one step -----------------------------------------------------------------
    def edges(self, c0: int, c1: int, angle0, rate0, angle1, rate1) -> list[tuple]:
        """Pin events of one plant step from cycle ``c0`` to ``c1`` (``c1 > c0``).

        ``angle*`` (rad) and ``rate*`` (rad/s) are per channel, wheel shaft, at
        ``c0`` and ``c1``.  Returns ``[(cycle, channel, a, b, index, n), ...]``
        sorted by ``(cycle, channel)``, with the channel's new levels and the
        number ``n`` of boundary crossings merged into the event (1 normally),
        every cycle in ``c0 + 1 .. c1``.  Advances the state to ``c1``.
        """
        if type(c0) is not int or type(c1) is not int:
            c0, c1 = _cycles(c0, c1)
        return self._native.edges(c0, c1, angle0, rate0, angle1, rate1)

    def pin_events(self, c0: int, c1: int, angle0, rate0, angle1, rate1) -> list[tuple]:
        """As :meth:`edges`, but as port writes ``(cycle, port, value)``: the
        3-bit vectors of the ports ``<prefix>a``, ``<prefix>b``, ``<prefix>index``
        (bit i = channel i), only for the ports that change, in the order
        a, b, index within a cycle."""
        if type(c0) is not int or type(c1) is not int:
            c0, c1 = _cycles(c0, c1)
        return self._native.pin_events(c0, c1, angle0, rate0, angle1, rate1)

    # -- many steps -------------------------------------------------------------
    def edges_batch(self, cycles, angles, rates) -> list[tuple]:
        """Events of ``K`` consecutive plant steps at once.

        ``cycles``: shape ``(K+1,)`` strictly increasing integers (step ``j``
        runs from ``cycles[j]`` to ``cycles[j+1]``); ``angles``, ``rates``:
        shape ``(K+1, n_channels)`` at those cycles.  Identical to calling
        :meth:`edges` step by step, in one call.
        """
        return self._native.edges_batch(*self._batch_args(cycles, angles, rates))

    def pin_events_batch(self, cycles, angles, rates) -> list[tuple]:
        """:meth:`edges_batch` as port writes ``(cycle, port, value)`` (see :meth:`pin_events`)."""
        return self._native.pin_events_batch(*self._batch_args(cycles, angles, rates))

    def _batch_args(self, cycles, angles, rates):
        cyc = np.asarray(cycles)
        if cyc.ndim != 1 or cyc.size < 2 or not np.issubdtype(cyc.dtype, np.integer):
            raise ValueError(f"edges_batch cycles of shape {cyc.shape} and dtype {cyc.dtype}, "
                             "expected K+1 >= 2 integers")
        ang = np.asarray(angles, dtype=float)
        rat = np.asarray(rates, dtype=float)
        shape = (cyc.size, self.n)
        if ang.shape != shape or rat.shape != shape:
            raise ValueError(f"edges_batch angles {ang.shape} / rates {rat.shape}, "
                             f"expected {shape}")
        dc = np.diff(cyc)
        if np.any(dc <= 0):
            j = int(np.argmax(dc <= 0))
            raise ValueError(f"edges_batch cycles[{j + 1}] = {int(cyc[j + 1])!r}, expected "
                             f"> cycles[{j}] = {int(cyc[j])}")
        return cyc.astype(np.int64), ang, rat


def _cycles(c0, c1):
    """The step's cycles as ints, or the error for a non-integer one (the
    native bank checks their order)."""
    if isinstance(c0, bool) or not isinstance(c0, (int, np.integer)):
        raise ValueError(f"encoder step c0 = {c0!r}, expected an integer cycle")
    if isinstance(c1, bool) or not isinstance(c1, (int, np.integer)):
        raise ValueError(f"encoder step c1 = {c1!r}, expected an integer cycle")
    return int(c0), int(c1)
