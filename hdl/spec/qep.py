"""Description of the QEP decoder block (eQEP class, N channels): registers, pins, IRQ.

The RTL (:mod:`hdl.qep`: a datapath per channel; :mod:`hdl.qep_tdm`, with
``tdm``: one datapath time-multiplexed over the channels), the native golden
models (through the generated ``layout.hpp``), the firmware driver and the
documentation read this; see those modules for the behaviour. Both blocks
have the same registers; with ``tdm`` a channel is *stepped* every
:func:`step_clocks` clocks, and the filters, the capture clock and the
time-outs count steps (the field descriptions say so).

Channel register group: word offsets from ``CH_BASE + i * CH_STRIDE``;
global registers ``info``, ``snapshot``, ``irq_pending`` at the window start.

The layout tables below (:data:`GLOBAL_REGS`, :data:`CH_REGS`, the
``(shift, width)`` tables of the fields :data:`CTRL`, :data:`STATUS`, ...,
the ``MODE_*`` values, :func:`reg_offset`) are derived from :func:`describe`
for the RTL, the Python face of the model and the tests; the native model
reads the same layout from the generated ``layout.hpp``.
"""

from __future__ import annotations

from .base import Field, Register, RegisterArray, EventSource, event_registers, Pin, core, R, RW, W

__all__ = ["describe", "check_channels", "step_clocks", "BLOCKS", "block_name", "FLAGS", "EVENTS", "CH_BASE", "CH_STRIDE",
           "MAX_CHANNELS", "MODES", "FILT_W", "PERR_W", "WD_W", "CAP_W", "PRE_W", "UPC_W",
           "UPPS_MAX"]
# Also here, derived from the description, and left out of __all__ (the C++
# layout generator emits the __all__ integers, and it has these already):
# GLOBAL_REGS, CH_REGS, CTRL, STATUS, CMD, CAP_PERIOD, SNAP_CAP, INFO,
# MODE_X4, MODE_X2, MODE_X1, MODE_DIR, NFLAGS, CAP_MAX, PERR_MAX, reg_offset.

#: Maximum number of channels of one QEP block.
MAX_CHANNELS = 8
#: Word offset of channel 0's register group, and the stride between groups.
CH_BASE = 0x20
CH_STRIDE = 0x20
#: Widths of the internal counters that are not 32 bits. UT_W: the unit timer's
#: period and its edge sum (``ut_period``, ``ut_delta``, ``snap_delta``), 24 bits:
#: a period up to 2^24 - 1 clocks (0.34 s at 50 MHz; a unit timer is set to
#: ~1 ms), a signed sum of up to 2^23 - 1 edges in one period.
FILT_W, PERR_W, WD_W, CAP_W, PRE_W, UPC_W, UT_W = 8, 16, 24, 16, 7, 12, 24
#: Largest ``upps`` (unit position event every 2^upps edges) the UPC_W-bit counter supports.
UPPS_MAX = 11
#: Decode modes (``ctrl.mode``).
MODES = {"x4": 0, "x2": 1, "x1": 2, "dir": 3}

#: Interrupt sources of every channel, bit i of ``flags`` / ``irq_en`` / ``irq_force``.
EVENTS = (
    EventSource("ovf", "position counted up past the maximum (or past 2^31-1)"),
    EventSource("unf", "position counted down past 0 (or past -2^31)"),
    EventSource("idx", "index event"),
    EventSource("fidx", "first index event since reset or rearm"),
    EventSource("perr", "phase error: A and B changed in the same sample"),
    EventSource("ut", "unit time-out: ut_pos and ut_delta latched"),
    EventSource("cap", "unit position event: cap_period latched"),
    EventSource("cap_ovf", "capture timer reached 0xFFFF (saturated)"),
    EventSource("cap_dir", "direction changed between two unit position events"),
    EventSource("wd", "watchdog: no A/B edge within wd_timeout clocks"),
)
FLAGS = tuple(e.name for e in EVENTS)


def _channel(tdm):
    # what the time-multiplexed block's fields count: samples, clocks, steps
    sample = "samples (one a step, P clocks apart)" if tdm else "samples"
    cap_clk = "clk / (P * 2^ccps), P clocks a step" if tdm else "clk / 2^ccps"
    ut = ("unit time-out at the first step at or after every value clocks, the remainder "
          "kept (0 = off)") if tdm else "unit time-out every value clocks (0 = off)"
    wd = ("flag wd when no A/B edge for value clocks, at the first step at or after "
          "(0 = off)") if tdm else "flag wd when no A/B edge for value clocks (0 = off)"
    return [
        Register("ctrl", "Channel {i}: decoder, index, filter and capture configuration", [
            Field("mode", 2, RW, shift=0, enum=MODES,
                  desc="decode mode: 0 x4 quadrature, 1 x2 (A edges), 2 x1 (A edges with B "
                       "low), 3 clock (A rising) + direction (B)"),
            Field("inv", 1, RW, shift=2, desc="invert the counting direction"),
            Field("idx_edge", 1, RW, shift=3, enum={"rising": 0, "falling": 1},
                  desc="index event on 0 rising, 1 falling edge"),
            Field("idx_rst", 2, RW, shift=4,
                  enum={"never": 0, "every": 1, "first": 2},
                  desc="reset position on index: 0 never, 1 every index, 2 first index "
                       "only, 3 never"),
            Field("max_en", 1, RW, shift=6, desc="count 0..max and wrap (else 32-bit signed)"),
            Field("filt", FILT_W, RW, shift=8,
                  desc=f"glitch filter: accept a change after filt equal {sample} (0, 1: no "
                       "filtering)"),
            Field("ccps", 3, RW, shift=16, desc=f"capture timer clock = {cap_clk}"),
            Field("upps", 4, RW, shift=20,
                  desc=f"unit position event every 2^upps counted edges (0..{UPPS_MAX})"),
        ], offset=0),
        Register("pos", "Channel {i}: position counter",
                 [Field("value", 32, R, desc="position", signed=True)], offset=1),
        Register("load", "Channel {i}: load the position counter", [
            Field("value", 32, W, desc="new position (an edge in the same cycle is not "
                  "counted into it)", signed=True)], offset=2),
        Register("max", "Channel {i}: maximum position (max_en)", [
            Field("value", 32, RW, desc="position counts 0..max, wraps both ways")], offset=3),
        Register("idx_pos", "Channel {i}: position latched at the index event", [
            Field("value", 32, R, desc="position at the last index event (before any "
                  "reset-on-index)", signed=True)], offset=4),
        Register("status", "Channel {i}: live status", [
            Field("a", 1, R, shift=0, desc="filtered A"),
            Field("b", 1, R, shift=1, desc="filtered B"),
            Field("index", 1, R, shift=2, desc="filtered index"),
            Field("dir", 1, R, shift=3, desc="direction of the last counted edge (1 up)"),
            Field("idx_seen", 1, R, shift=4,
                  desc="an index event occurred since reset or rearm"),
            Field("stall", 1, R, shift=5, desc="watchdog expired and no A/B edge since"),
        ], offset=5),
        *event_registers(EVENTS, offsets=(6, 7, 8), what="Channel {i}"),
        Register("cmd", "Channel {i}: commands", [
            Field("rearm", 1, W, shift=0, desc="clear idx_seen: the next index is first again"),
            Field("clr_perr", 1, W, shift=1, desc="clear perr_count"),
        ], offset=9),
        Register("perr_count", "Channel {i}: phase errors counted (saturates at 0xFFFF)", [
            Field("value", PERR_W, R, desc="illegal transitions since clear")], offset=10),
        Register("ut_period", "Channel {i}: unit timer period", [
            Field("value", UT_W, RW, desc=ut)],
            offset=11),
        Register("ut_pos", "Channel {i}: position latched at the unit time-out", [
            Field("value", 32, R, desc="position at the last unit time-out", signed=True)],
            offset=12),
        Register("ut_delta", "Channel {i}: edges counted in the last unit period", [
            Field("value", UT_W, R, desc="signed sum of the counted edges of the last unit "
                  "period (high-speed velocity)", signed=True)], offset=13),
        Register("cap_period", "Channel {i}: capture unit: period between unit position "
                 "events", [
                     Field("period", CAP_W, R, shift=0,
                           desc="capture timer ticks between the last two unit position "
                                "events (low-speed velocity)"),
                     Field("ovf", 1, R, shift=16, desc="the timer saturated in that period"),
                     Field("dchg", 1, R, shift=17, desc="the direction changed in that period"),
                 ], offset=14),
        Register("wd_timeout", "Channel {i}: watchdog time-out", [
            Field("value", WD_W, RW, desc=wd)], offset=15),
        Register("snap_pos", "Channel {i}: position at the last snapshot", [
            Field("value", 32, R, desc="pos latched by snapshot", signed=True)], offset=16),
        Register("snap_delta", "Channel {i}: ut_delta at the last snapshot", [
            Field("value", UT_W, R, desc="ut_delta latched by snapshot", signed=True)],
            offset=17),
        Register("snap_cap", "Channel {i}: capture unit at the last snapshot", [
            Field("period", CAP_W, R, shift=0, desc="cap_period.period latched by snapshot"),
            Field("timer", 16, R, shift=16, desc="capture timer latched by snapshot"),
        ], offset=18),
    ]


def check_channels(channels):
    """``ValueError`` unless ``channels`` is a valid channel count (1..8)."""
    if isinstance(channels, bool) or not isinstance(channels, int) or \
            not 1 <= channels <= MAX_CHANNELS:
        raise ValueError(f"QEP channels must be an integer in 1..{MAX_CHANNELS}, not "
                         f"{channels!r}")


def check_tdm(tdm):
    """``ValueError`` unless ``tdm`` is a bool."""
    if not isinstance(tdm, bool):
        raise ValueError(f"QEP tdm must be a bool, not {tdm!r}")


#: the two QEP blocks by name (``--qep``, ``QEP=``): name -> the ``tdm`` parameter
BLOCKS = {"channel": False, "tdm": True}


def block_name(tdm):
    """The name in :data:`BLOCKS` of the block with ``tdm``."""
    return next(name for name, t in BLOCKS.items() if t == bool(tdm))


def step_clocks(*, channels=3, tdm=False):
    """Clocks between two steps of a channel: 1 (a datapath per channel), or
    ``P = max(channels, 2)`` for the time-multiplexed block (``tdm``): the unit
    of its filters and capture prescaler, and the grid of its time-outs."""
    check_channels(channels)
    check_tdm(tdm)
    return max(channels, 2) if tdm else 1


def describe(*, channels=3, tdm=False):
    """The QEP block with ``channels`` channels (1..8); ``tdm``: the
    time-multiplexed block (:mod:`hdl.qep_tdm`), the same registers."""
    check_channels(channels)
    check_tdm(tdm)
    p = step_clocks(channels=channels, tdm=tdm)
    items = [
        Register("info", "Block geometry", [
            Field("channels", 4, R, shift=0, reset=channels, desc="number of channels"),
            Field("stride", 8, R, shift=8, reset=CH_STRIDE * 4,
                  desc="bytes between channel groups"),
            Field("ch_base", 8, R, shift=16, reset=CH_BASE * 4,
                  desc="byte offset of channel 0"),
        ], offset=0),
        Register("snapshot", "Coherent snapshot of all channels", [
            Field("latch", 1, W, desc=(
                "write 1: latch pos, ut_delta and the capture unit of every channel, each "
                "at its first step two or more cycles on (a snapshot register's read waits "
                "for it)") if tdm else (
                "write 1: latch pos, ut_delta and the capture unit of every channel at the "
                "same edge"))], offset=1),
        Register("irq_pending", "Channels with an enabled flag set", [
            Field("channels", channels, R, desc="bit i: channel i interrupts")], offset=2),
        RegisterArray("ch", channels, CH_STRIDE, _channel(tdm), base=CH_BASE,
                      desc="one register group per channel"),
    ]
    clock = (f"counts one transition a step: a channel every {p} clocks, a read of its "
             f"registers waits 0..{p - 1} cycles for it") if tdm else \
        "counts one transition per clock"
    return core("qep", "Quadrature encoder decoder (eQEP-class): position, index, velocity, "
                "watchdog", dict(channels=channels, tdm=tdm), items,
                pins=(Pin("a", channels, "in", "encoder A, bit i = channel i"),
                      Pin("b", channels, "in", "encoder B, bit i = channel i"),
                      Pin("index", channels, "in", "encoder index, bit i = channel i")),
                irq=True, events=EVENTS, clock=clock)


# -- the layout as tables, derived from the description --------------------------------
def _layout():
    c = describe(channels=MAX_CHANNELS)
    glob = {r.name: r for r in c.registers if len(r.path) == 1}
    elem = {r.path[2]: r for r in c.registers if r.path[:2] == ("ch", 0)}

    def fields(r):
        return {f.name: (f.shift, f.width) for f in r.fields}
    return ({name: r.offset for name, r in glob.items()},
            {name: r.offset - CH_BASE for name, r in elem.items()},
            {name: fields(elem[name]) for name in ("ctrl", "status", "cmd", "cap_period",
                                                   "snap_cap")},
            fields(glob["info"]), elem["ctrl"].field("mode").enum)


GLOBAL_REGS, CH_REGS, _FIELDS, INFO, _MODES = _layout()
#: (shift, width) of the fields of the channel registers ctrl, status, cmd,
#: cap_period, snap_cap (INFO: of the global info register)
CTRL, STATUS, CMD, CAP_PERIOD, SNAP_CAP = (_FIELDS[r] for r in ("ctrl", "status", "cmd",
                                                               "cap_period", "snap_cap"))
MODE_X4, MODE_X2, MODE_X1, MODE_DIR = (_MODES[m] for m in ("x4", "x2", "x1", "dir"))
NFLAGS = len(FLAGS)
CAP_MAX = (1 << CAP_W) - 1
PERR_MAX = (1 << PERR_W) - 1


def reg_offset(name, channel=None):
    """Word offset of a global register (``channel=None``) or of a channel's."""
    if channel is None:
        return GLOBAL_REGS[name]
    return CH_BASE + CH_STRIDE * channel + CH_REGS[name]


#: The parameters that give this core its widest register layout (the one
#: ``layout.hpp`` describes to the native models, :mod:`hdl.spec.codegen`).
WIDEST = dict(channels=MAX_CHANNELS)
