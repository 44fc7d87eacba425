"""Generated files: deterministic, complete, free of local paths; every lint warning benign."""

import json
from collections import Counter

import pytest

from hdl.generate import generate
from hdl.lint import CLASSES, classify, lint_file
from hdl.spec.memmap import MemoryMap, FORMAT_VERSION
from hdl.sopc import memory_map
from cocotb_util import _ensure_verilator_on_path, ROOT


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    a = tmp_path_factory.mktemp("gen_a")
    b = tmp_path_factory.mktemp("gen_b")
    return generate(a), generate(b), a, b


def test_generation_is_deterministic(generated):
    files_a, files_b, a, b = generated
    assert [p.relative_to(a) for p in files_a] == [p.relative_to(b) for p in files_b]
    for pa, pb in zip(files_a, files_b):
        assert pa.read_bytes() == pb.read_bytes(), pa.name
    again = generate(a)
    assert [p.read_bytes() for p in again] == [p.read_bytes() for p in files_a]


def test_no_local_paths_or_timestamps(generated):
    files, _, _, _ = generated
    for p in files:
        text = p.read_text()
        assert str(ROOT) not in text, p.name
        assert "/tmp" not in text, p.name


def test_one_verilog_per_ip_and_expected_files(generated):
    files, _, a, _ = generated
    names = {str(p.relative_to(a)) for p in files}
    mm = memory_map()
    expected = {"verilog/sopc.v", "system.h", "memmap.json", "registers.md",
                f"{mm.name}.svd", f"{mm.name}.rdl"}
    expected |= {f"verilog/{p.name}.v" for p in mm.peripherals}
    expected |= {f"hw_tcl/{p.name}_hw.tcl" for p in mm.peripherals}
    assert names == expected
    for p in mm.peripherals:
        assert f"module {p.name}(" in (a / "verilog" / f"{p.name}.v").read_text()


def test_json_round_trip_and_exports_list_every_register(generated):
    _, _, a, _ = generated
    mm = memory_map()
    loaded = MemoryMap.from_json((a / "memmap.json").read_text())
    assert loaded == mm
    header = (a / "system.h").read_text()
    ref = (a / "registers.md").read_text()
    for p in mm.peripherals:
        P = p.name.upper()
        assert f"#define {P}_BASE 0x{p.base:08x}u" in header
        assert f"#define {P}_SPAN {p.span}u" in header
        if p.irq is not None:
            assert f"#define {P}_IRQ {p.irq}" in header
        for r in p.registers:
            assert f"### {p.name}.{r.name} (`0x{p.base + r.offset:04x}`)" in ref
            if len(r.path) > 1:          # arrays: macros taking the index (test_export.py)
                continue
            assert f"#define {P}_{r.name.upper()}_REG {r.offset // 4} " in header
            for f in r.fields:
                assert f"#define {P}_{r.name.upper()}_{f.name.upper()}_MSK (0x{f.mask:08x}u)" \
                    in header


def test_json_rejects_unknown_format():
    d = memory_map().to_dict()
    d["format"] = 99
    with pytest.raises(ValueError, match=rf"Memory map format 99 is not supported, expected "
                       rf"{FORMAT_VERSION}"):
        MemoryMap.from_dict(d)


def test_verilator_lint_every_warning_benign(generated):
    """Verilator's default warnings, none switched off: each is one of the
    benign classes of hdl.lint, and there are warnings to classify (a lint
    that saw nothing would pass vacuously)."""
    if not _ensure_verilator_on_path():
        pytest.fail("verilator is not installed: run `make setup`")
    files, _, a, _ = generated
    seen = Counter()
    for v in sorted((a / "verilog").glob("*.v")):
        warnings = lint_file(v)
        bad = [f"{w.line}: {w.code}: {w.message} | {w.source.strip()}"
               for w in warnings if w.klass is None]
        assert not bad, f"{v.name}:\n" + "\n".join(bad)
        seen.update(w.klass for w in warnings)
    assert set(seen) <= set(CLASSES) and seen["zero-extend"] > 0


@pytest.mark.parametrize("code, message, source, klass", [
    ("WIDTHEXPAND", "Operator EQ expects 7 bits on the RHS, but RHS's CONST '6'h20' generates "
     "6 bits.", "  assign ch0_ctrl__hit = bus__address == 6'h20;", "zero-extend"),
    ("WIDTHEXPAND", "Operator LTS expects 16 bits on the RHS, but RHS's SIGNED generates 12 "
     "bits.", "  assign \\$1  = $signed(a) < $signed(12'h800);", "sign-extend"),
    # a $signed operand in an unsigned expression is zero-extended: not what it says
    ("WIDTHEXPAND", "Operator SUB expects 16 bits on the RHS, but RHS's SIGNED generates 12 "
     "bits.", "  assign \\$1  = a - $signed(b);", None),
    ("WIDTHTRUNC", "Logical operator LOGNOT expects 1 bit on the LHS, but LHS's VARREF 'pos' "
     "generates 32 bits.", "  assign at_zero = ! pos;", "logic-not"),
    # a truncating assignment is never waved through
    ("WIDTHTRUNC", "Operator ASSIGNW expects 8 bits on the Assign RHS, but Assign RHS's VARREF "
     "'x' generates 9 bits.", "  assign y = x;", None),
    ("MULTIDRIVEN", "Signal has multiple driving blocks with different clocking: 'q'", "", None),
])
def test_lint_classes(code, message, source, klass):
    assert classify(code, message, source) == klass
