"""Generated files: deterministic, complete, free of local paths; Verilog lints clean."""

import json
import shutil
import subprocess

import pytest

from hdl.generate import generate
from hdl.spec.memmap import MemoryMap, FORMAT_VERSION
from hdl.sopc import memory_map
from cocotb_util import _ensure_verilator_on_path, VERILATOR_ARGS, ROOT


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


def test_verilator_lint_clean(generated, tmp_path):
    if not _ensure_verilator_on_path():
        pytest.fail("verilator is not installed: run `make setup`")
    files, _, a, _ = generated
    for v in sorted((a / "verilog").glob("*.v")):
        r = subprocess.run(["verilator", "--lint-only", "-Wno-WIDTHEXPAND", "-Wno-WIDTHTRUNC",
                            str(v)], capture_output=True, text=True, cwd=tmp_path)
        assert r.returncode == 0 and "%Warning" not in r.stderr, f"{v.name}:\n{r.stderr}"
