"""Nothing is typed twice (DESIGN.md decision 4).

1. What the RTL uses equals the description: for every core of the SoPC, the
   register bank's placed registers, the signature (pins, wires, irq), the
   SoPC's ports and wires, the memory map; the QEP channel's field layout and
   widths; the DAC's timing minimums.
2. A scan of the RTL sources (``hdl/<core>.py``, ``regs.py``, ``peripheral.py``,
   ``sopc.py``): they construct no description (no ``Register``, ``Field``,
   ``Pin`` ... call, no ``offset=``/``shift=``), compare no bus address with a
   literal, and every integer literal other than 0 and 1, and every literal
   index or slice bound, is in :data:`ALLOWED` with the reason it is not a
   register offset, bit position, width or constant. A listed literal that is
   gone fails too, so the list stays exact.
3. The board tops and their build name no slot and no pin: those come from
   the description.
"""

import ast
import inspect
from pathlib import Path

import pytest
from amaranth.hdl import Shape

from hdl.peripheral import PinSignature
from hdl.qep import CH, QEPChannel
from hdl.sopc import SoPC, RTL, build, silence
from hdl.spec import dac as dac_spec
from hdl.spec import qep as qep_spec
from hdl.spec.base import DATA_WIDTH
from hdl.spec.soc import KINDS, SoPCConfig, system

ROOT = Path(__file__).resolve().parent.parent
#: every core's RTL module (from the RTL registry: a new core is scanned without
#: an edit here) and the modules that build them
RTL_FILES = sorted({Path(inspect.getsourcefile(cls)).relative_to(ROOT).as_posix()
                    for cls in RTL.values()}) + ["hdl/regs.py", "hdl/peripheral.py",
                                                 "hdl/sopc.py", "hdl/qep_tdm.py"]


def width(member):
    return Shape.cast(member.shape).width


CONFIGS = [SoPCConfig(), SoPCConfig(clock_hz=12_000_000, qep_channels=1),
           SoPCConfig(clock_hz=100_000_000, qep_channels=8)]

#: (file, literal) -> why it is not a layout number
ALLOWED = {
    ("hdl/dac.py", 2): "_Phase: the sequencer's state encoding (internal, no register)",
    ("hdl/dac.py", 3): "_Phase: the sequencer's state encoding; shape=3 bits of it",
    ("hdl/dac.py", 4): "_Phase: the sequencer's state encoding",
    ("hdl/dac.py", 5): "_Phase: the sequencer's state encoding",
    ("hdl/dac.py", 6): "_Phase: the sequencer's state encoding",
    ("hdl/dac.py", "[0]"): "select(): the first item of a Python list of codes",
    ("hdl/qep.py", 2): "a register path (array, index, member): the member's position",
    ("hdl/qep.py", "[2]"): "a register path (array, index, member): the member",
    ("hdl/qep.py", "[:2]"): "a register path: (array, index)",
    ("hdl/qep.py", "[0]"): "edge[0]: the 1-bit idx_edge selects by its enum values",
    ("hdl/qep.py", "[1]"): "edge[1]: the 1-bit idx_edge selects by its enum values",
    ("hdl/qep_tdm.py", 2): "the pipeline: at least 2 phases, the fetch two cycles ahead, "
                           "the 2-cycle refill after the clear",
    ("hdl/qep_tdm.py", "[0]"): "ring[0]: the head slot of the ring",
    ("hdl/qep_tdm.py", "[1]"): "ring[1]: the next slot of the ring",
}
#: (file, call) of the description's functions an RTL module may call, and why
ALLOWED_CALLS = {("hdl/regs.py", "place"): "the bank re-checks the placement it is given "
                                          "with the one placement function (no change)"}
#: constructors of the description, which RTL modules must not call
DESCRIPTION_CALLS = {"Register", "Field", "RegisterArray", "Pin", "Wire", "EventSource",
                     "event_registers", "wide", "core", "place", "Core"}


# -- 1. the RTL equals the description -------------------------------------------------------
@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: f"{c.clock_hz}-{c.qep_channels}")
def test_every_core_is_built_from_its_description(config):
    sys_ = system(config)
    assert set(RTL) == set(KINDS)
    for s in sys_.slots:
        core = sys_.cores[s.name]
        p = build(s)
        silence(p)
        assert p.core == core == KINDS[s.kind](**s.params)
        assert p.bank.registers == core.registers, s.name
        for r in core.registers:
            for f in r.fields:
                port = p.bank[r.name][f.name]
                assert port.field == f
                for sig in ("r_data", "data", "w_data", "set", "clr"):
                    if hasattr(port, sig):
                        assert len(getattr(port, sig)) == f.width
                if hasattr(port, "data"):
                    assert port.data.init == f.reset
        members = p.signature.members
        assert members["bus"].signature.addr_width == core.addr_width
        assert p.span == core.span == sys_.memory_map[s.name].span
        if core.pins:
            assert members["pins"].signature == PinSignature(core.pins)
            for pin in core.pins:
                m = members["pins"].signature.members[pin.name]
                assert (width(m), m.flow.value.lower()) == (pin.width, pin.direction)
        else:
            assert "pins" not in members
        for w in core.wires:
            assert (width(members[w.name]), members[w.name].flow.value.lower()) == \
                (w.width, w.direction)
        assert ("irq" in members) == core.irq
        assert set(members) == ({"bus", "irq"} if core.irq else {"bus"}) | \
            ({"pins"} if core.pins else set()) | {w.name for w in core.wires}


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: f"{c.clock_hz}-{c.qep_channels}")
def test_sopc_ports_wires_and_memory_map_are_the_description(config):
    top = SoPC(config)
    silence(top)
    sys_ = system(config)
    assert top.memory_map() == sys_.memory_map
    for direction in ("in", "out"):
        ports = {}
        for name, member in top.signature.members.items():
            if name in ("bus", "irq"):
                continue
            for pin, m in member.signature.members.items():
                flow = m.flow if member.flow.value == "Out" else m.flow.flip()
                if flow.value.lower() == direction:
                    ports[f"{name}__{pin}"] = width(m)
        assert ports == sys_.pins(direction)
    assert [(c.src, c.dst) for c in sys_.connections] == [
        (("watchdog", "fault"), ("dac", "force_safe"))]


def test_qep_channel_layout_is_the_description():
    core = qep_spec.describe(channels=qep_spec.MAX_CHANNELS)
    base, stride = core.arrays["ch"][2], core.arrays["ch"][1]
    for k in range(qep_spec.MAX_CHANNELS):
        for member, reg in CH.items():
            r = core.register(f"ch{k}_{member}")
            assert r.offset == base + k * stride + reg.offset - base
            assert r.fields == reg.fields
    ch = QEPChannel()
    silence(ch)
    m = ch.signature.members
    assert width(m["ctrl"]) == DATA_WIDTH
    assert width(m["events"]) == len(qep_spec.EVENTS)
    for port in ("max", "ut_period", "wd_timeout", "load_val", "pos", "idx_pos",
                 "perr_count", "ut_pos", "ut_delta", "snap_pos", "snap_delta"):
        reg = CH["load" if port == "load_val" else port]
        assert width(m[port]) == reg["value"].width, port
    for port in ("status", "cap_period", "snap_cap"):
        assert width(m[port]) == max(f.shift + f.width for f in CH[port].fields)


@pytest.mark.parametrize("clock_hz", [12_000_000, 50_000_000, 100_000_000])
def test_dac_timing_minimums_are_the_description(clock_hz):
    from hdl.dac import DAC
    d = DAC(clock_hz=clock_hz)
    silence(d)
    assert d.mins == dac_spec.min_cycles(clock_hz)


# -- 2. the RTL sources ---------------------------------------------------------------------
def _scan(path):
    """``(literal ints, literal subscripts, description calls, layout keywords,
    address comparisons)`` found in one source file, docstrings aside."""
    tree = ast.parse((ROOT / path).read_text())
    ints, subs, calls, kws, cmps = set(), set(), set(), set(), []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and type(node.value) is int and node.value > 1:
            ints.add(node.value)
        elif isinstance(node, ast.Subscript):
            sl = node.slice
            if isinstance(sl, ast.Constant) and type(sl.value) is int:
                subs.add(f"[{sl.value}]")
            elif isinstance(sl, ast.Slice):
                lo = sl.lower.value if isinstance(sl.lower, ast.Constant) else None
                hi = sl.upper.value if isinstance(sl.upper, ast.Constant) else None
                if lo is not None or hi is not None:
                    subs.add(f"[{'' if lo is None else lo}:{'' if hi is None else hi}]")
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) \
                else None
            if name in DESCRIPTION_CALLS:
                calls.add(name)
            kws |= {k.arg for k in node.keywords if k.arg in ("offset", "shift")}
        elif isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            if any(isinstance(x, ast.Attribute) and x.attr == "address" for x in sides) and \
                    any(isinstance(x, ast.Constant) for x in sides):
                cmps.append(node.lineno)
    return ints, subs, calls, kws, cmps


@pytest.mark.parametrize("path", RTL_FILES)
def test_rtl_source_types_no_layout(path):
    ints, subs, calls, kws, cmps = _scan(path)
    calls -= {c for f, c in ALLOWED_CALLS if f == path}
    assert not calls, f"{path} builds a description itself: {sorted(calls)}"
    assert not kws, f"{path} places registers or fields itself: {sorted(kws)}"
    assert not cmps, f"{path} compares a bus address with a literal (lines {cmps})"
    found = {(path, x) for x in ints | subs}
    allowed = {k for k in ALLOWED if k[0] == path}
    assert found - allowed == set(), \
        f"{path}: literals that may be layout, not in ALLOWED: {sorted(found - allowed, key=str)}"
    assert allowed - found == set(), f"{path}: ALLOWED entries no longer used: " \
        f"{sorted(allowed - found, key=str)}"


# -- 3. the board tops --------------------------------------------------------------------
def test_board_tops_name_no_slot_and_no_pin():
    sys_ = system()
    names = set()
    for s in sys_.slots:
        pins = sys_.cores[s.name].pins
        if pins:
            names.add(s.name)
            names |= {p.name for p in pins}
    for path in ("hdl/boards/top.py", "hdl/boards/build.py"):
        tree = ast.parse((ROOT / path).read_text())
        strings = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)
                   and isinstance(n.value, str)}
        found = {s for s in strings for n in names
                 if s == n or f"{n}_0" in s}
        assert not found, f"{path} names slots or pins: {sorted(found)}"
