"""The cost model's calibration (firmware/c/calibrate.py, firmware/calibration.json).

* The timing model on hand-made instruction traces (no toolchain needed): each
  instruction its CpuCost figure, a dependent-result stall only when the next
  instructions read the result and only for the cycles not yet covered, a
  2-bit branch predictor, figures read from the table given (not typed).
* The decoder refuses what the stand-in does not model (fused multiply-add,
  double-precision FP).
* The stored table is the one of these C sources (its source hash), and its
  check subset (the first jobs of every law on the Limacon, in both builds) is
  re-derived to the cycle by cross-compiling and emulating the C again; the
  libm's argument-dependent costs too. These need the RV32 cross compiler,
  newlib's sources and unicorn, and skip with what to install without them.
"""

from __future__ import annotations

import json

import pytest

from firmware.c import calibrate as cal
from firmware.c.build import source_hash
from firmware.cost import NIOS2F_FPH2_50MHZ as C


def _r(op, rd, f3, rs1, rs2, f7):
    return f7 << 25 | rs2 << 20 | rs1 << 15 | f3 << 12 | rd << 7 | op


def _i(op, rd, f3, rs1, imm):
    return (imm & 0xFFF) << 20 | rs1 << 15 | f3 << 12 | rd << 7 | op


FMUL = lambda d, a, b: _r(0x53, d, 7, a, b, 0x08)       # noqa: E731  fmul.s fd, fa, fb
FADD = lambda d, a, b: _r(0x53, d, 7, a, b, 0x00)       # noqa: E731
ADDI = lambda d, a, k: _i(0x13, d, 0, a, k)              # noqa: E731
LW = lambda d, a: _i(0x03, d, 2, a, 0)                   # noqa: E731
ADD = lambda d, a, b: _r(0x33, d, 0, a, b, 0)            # noqa: E731
BEQ0 = _r(0x63, 0, 0, 0, 0, 0) | (8 << 7)                # beq x0, x0, +8


class _Fake:
    """A Target stand-in: instruction words at 0x1000.., one firmware function."""

    def __init__(self, words):
        self.words = {0x1000 + 4 * i: w for i, w in enumerate(words)}
        self.sym = cal.Symbol("law", 0x1000, 4 * len(words) + 64, True)

    def word(self, addr):
        return self.words[addr]

    def symbol_at(self, addr):
        return self.sym


def _price(words, cost=C, blocks=None):
    fake = _Fake(words)
    return cal.Pricer(fake, cost).price(blocks or [(0x1000, 4 * len(words))])


def test_fp_stall_only_when_the_next_instruction_reads_the_result():
    dep = _price([FMUL(1, 2, 3), FADD(4, 1, 5)])
    assert dep["cycles"] == C.fmul + C.fp_dep_stall + C.fadd
    assert dep["stalls"] == {"late": 0, "fp": C.fp_dep_stall}
    free = _price([FMUL(1, 2, 3), FADD(4, 2, 5)])
    assert free["cycles"] == C.fmul + C.fadd and free["stalls"]["fp"] == 0
    # one independent instruction in between covers one of the two cycles
    gap = _price([FMUL(1, 2, 3), ADDI(5, 5, 1), FADD(4, 1, 5)])
    assert gap["cycles"] == C.fmul + C.alu + (C.fp_dep_stall - C.alu) + C.fadd
    assert gap["counts"] == {"fmul": 1, "alu": 1, "fadd": 1}


def test_late_result_of_a_load():
    r = _price([LW(5, 6), ADD(7, 5, 5)])
    assert r["cycles"] == C.load + C.late_result_stall + C.alu
    assert r["stalls"] == {"late": C.late_result_stall, "fp": 0}


def test_figures_come_from_the_table_given():
    slow = C.with_(fmul=10, fp_dep_stall=0, fadd=7)
    assert _price([FMUL(1, 2, 3), FADD(4, 1, 5)], slow)["cycles"] == 17


def test_the_priced_figures_are_the_ones_a_cost_table_must_keep():
    # a cost table that changes a figure the Pricer uses (the instruction classes'
    # cycles and latencies, the branch outcomes) invalidates the measured jobs:
    # firmware.cost.INSTRUCTION_FIELDS must name exactly those
    from firmware.cost import INSTRUCTION_FIELDS
    used = {f for pair in cal.CLASSES.values() for f in pair if f}
    used |= {"branch_taken", "branch_not_taken", "branch_mispredict"}
    assert used == set(INSTRUCTION_FIELDS)


def test_branch_predictor_learns():
    # beq x0, x0 at 0x1000 jumps to 0x1008 (taken), twice: a cold counter
    # mispredicts, then the taken counter predicts it
    words = [BEQ0, ADDI(5, 5, 1), ADDI(5, 5, 1)]
    fake = _Fake(words)
    p = cal.Pricer(fake)
    first = p.price([(0x1000, 4), (0x1008, 4)])
    second = p.price([(0x1000, 4), (0x1008, 4)])
    assert first["branches"]["mispredict"] == 1
    assert first["cycles"] == C.branch_mispredict + C.alu
    assert second["branches"]["taken"] == 1
    assert second["cycles"] == C.branch_taken + C.alu


def test_decoder_refuses_what_it_does_not_model():
    with pytest.raises(ValueError, match="fused multiply-add"):
        cal.decode(_r(0x43, 1, 7, 2, 3, 0))             # fmadd.s
    with pytest.raises(ValueError, match="double FP"):
        cal.decode(_r(0x53, 1, 7, 2, 3, 0x01))          # fadd.d
    assert cal.decode(FADD(4, 1, 5)) == ("fadd", 36, (33, 37))


def _table():
    return json.loads(cal.CALIBRATION.read_text())


def test_table_is_of_these_sources():
    t = _table()
    assert t["source_hash"] == source_hash(), (
        "firmware/c changed since firmware/calibration.json was made: run `make calibrate`")
    laws = set(t["variants"]["c"]["laws"])
    assert laws == {"adaptive", "improved", "polar", "cartesian"}
    for v in t["variants"].values():
        for law, d in v["laws"].items():
            c = d["cycles"]
            assert 0 < c["min"] <= c["median"] <= c["max"], (law, c)


@pytest.fixture(scope="module")
def tools():
    try:
        return cal.toolchain()
    except cal.CalibrationUnavailable as e:
        pytest.skip(str(e))


def test_check_subset_rederived(tools):
    """The first jobs of each law on the Limacon, cross-compiled and emulated
    again, cost exactly the stored cycles (both builds)."""
    for (variant, law), (stored, got) in cal.check(_table()).items():
        assert got == stored, (variant, law)
        assert len(got) == cal.CHECK_JOBS


def test_libm_costs_argument_dependent(tools):
    t = _table()
    tg = cal.Target(cal.build_target("c"))
    pts = {"sinf": tuple(r["x"] for r in t["libm"]["sinf"])}
    got = cal.libm_costs(tg, cal.Pricer(tg), pts)["sinf"]
    assert got == t["libm"]["sinf"]
    cyc = {r["x"]: r["cycles"] for r in got}
    # fdlibm's sinf: a short path below pi/4, the Cody-Waite reduction up to
    # 2^7 pi/2 (201 rad), Payne-Hanek above: ten times dearer
    assert cyc[0.3] < cyc[3.0] < cyc[150.0] < cyc[202.0] / 5
