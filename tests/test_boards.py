"""Board tops: elaboration to Verilog, pin tables, Quartus projects with pins and SDC."""

import re

import pytest

from hdl.boards import BOARDS, BoardTop, get_board, pinout
from hdl.boards.build import NAME, build_board, intel_constraints

ALL = sorted(BOARDS)


def test_registry():
    assert ALL == ["de0nano", "de10_lite", "hx8k", "icebreaker", "icebreaker3", "ulx3s"]
    with pytest.raises(ValueError, match=r"unknown board 'de2'; boards are \['de0nano', "):
        get_board("de2")
    # the UP5K's PLL: 12 MHz x 66 / 32
    assert get_board("icebreaker").clock_hz == 24_750_000
    # icebreaker3's: 12 MHz x 61 / 32, where its larger build meets timing
    assert get_board("icebreaker3").clock_hz == 22_875_000
    assert {get_board(b).clock_hz for b in ("de0nano", "de10_lite", "ulx3s")} == {50_000_000}
    # the HX8K's PLL: 12 MHz x 67 / 16
    assert get_board("hx8k").clock_hz == 50_250_000


@pytest.mark.parametrize("name", ALL)
def test_pinout_is_complete_and_unique(name):
    board = get_board(name)
    rows = pinout(board)
    by_signal = {}
    for signal, bit, fpga, conn, conn_pin in rows:
        by_signal.setdefault(signal, []).append(bit)
    assert sorted(by_signal["dac.data"]) == list(range(12))
    assert sorted(by_signal["dac.le"]) == [0, 1, 2] and by_signal["dac.ldac"] == [0]
    channels = list(range(board.qep_channels))
    assert sorted(by_signal["qep.a"]) == sorted(by_signal["qep.b"]) == channels
    assert sorted(by_signal["qep.index"]) == channels
    assert board.qep_channels == (1 if name == "icebreaker" else 3)
    assert by_signal["uart.rx"] == by_signal["uart.tx"] == [0]
    fpga_pins = [r[2] for r in rows]
    assert len(set(fpga_pins)) == len(fpga_pins), "an FPGA pin is used twice"


def check_verilog(path):
    verilog = path.read_text()
    assert re.search(r"^module omnisopc\(", verilog, re.M)
    for sub in ("bridge", "sopc", "decoder", "qep", "dac"):
        assert re.search(rf"\b{sub}\b", verilog), sub


@pytest.mark.parametrize("name", ["icebreaker", "icebreaker3", "hx8k"])
def test_ice40_top_elaborates(name, tmp_path):
    """The iCE40 project without the toolchain run: the flow reads RTLIL, the same
    design is written as debug Verilog; every pin is constrained; the HX8K's
    SoPC clock comes from its PLL."""
    folder = build_board(name, tmp_path, build=False)
    verilog = (folder / f"{NAME}.debug.v").read_text()
    check_verilog(folder / f"{NAME}.debug.v")
    assert (folder / f"{NAME}.il").exists()
    pcf = (folder / f"{NAME}.pcf").read_text()
    for signal, bit, fpga, _, _ in pinout(get_board(name)):
        assert re.search(rf" {fpga}$", pcf, re.M), (signal, bit, fpga)
    assert "| dac.ldac | 0 |" in (folder / "pins.md").read_text()
    assert ("SB_PLL40_CORE" in verilog) == (name == "hx8k")
    # icebreaker3: three channels on the time-multiplexed QEP (its memories)
    assert ("cfg_dp" in verilog) == (name == "icebreaker3")


def test_ecp5_top_elaborates(tmp_path):
    """The ULX3S project without the toolchain run: every pin in the LPF, the
    SoPC clock from the EHXPLLL."""
    folder = build_board("ulx3s", tmp_path, build=False)
    check_verilog(folder / f"{NAME}.debug.v")
    assert "EHXPLLL" in (folder / f"{NAME}.debug.v").read_text()
    lpf = (folder / f"{NAME}.lpf").read_text()
    for signal, bit, fpga, _, _ in pinout(get_board("ulx3s")):
        assert re.search(rf'LOCATE COMP "[^"]+" SITE "{fpga}";', lpf), (signal, bit, fpga)


@pytest.mark.parametrize("name", ["de0nano", "de10_lite"])
def test_quartus_project_has_pins_and_clock(name, tmp_path):
    board = get_board(name)
    folder = build_board(name, tmp_path)
    check_verilog(folder / f"{NAME}.v")
    assert "| dac.ldac | 0 |" in (folder / "pins.md").read_text()
    qsf = (folder / f"{NAME}.qsf").read_text()
    sdc = (folder / f"{NAME}.sdc").read_text()
    assert f"set_global_assignment -name TOP_LEVEL_ENTITY {NAME}" in qsf
    device = board.make_platform().device
    assert re.search(rf"set_global_assignment -name DEVICE {device}", qsf)
    for signal, bit, fpga, _, _ in pinout(board):
        port = signal.replace(".", "__")
        res = {"uart": f"uart_{board.uart[1]}", "qep": "qep_0", "dac": "dac_0",
               "led": f"led_{board.led[1]}"}[signal.split(".")[0]]
        rest = port.split("__", 1)[1] if "__" in port else ""
        name_re = re.escape(f"{res}__{rest}__io" if rest else f"{res}__io")
        assert re.search(rf'set_location_assignment -to "{name_re}(\\\[{bit}\])?" '
                         rf'PIN_{fpga}\n', qsf), (signal, bit, fpga)
    assert re.search(r"create_clock -name \"clk50_0__io\" -period 20\.0", sdc)
    assert "derive_clock_uncertainty" in sdc and "set_false_path -from [get_ports {qep_0__*}]" in sdc
    assert intel_constraints(board) in sdc


def test_icebreaker_clock_and_uart():
    top = BoardTop(get_board("icebreaker"))
    assert top.soc.divider == 25 and top.soc.baud == 990_000
    assert top.soc.config.clock_hz == 24_750_000 and top.soc.config.qep_channels == 1
    top = BoardTop(get_board("de0nano"), baud=115_200)
    assert top.soc.divider == 434


def test_board_builds_keep_no_rw_check():
    """Reading Amaranth's RTLIL, Yosys gave a memory with ``no_rw_check`` the
    collision logic it declines (icebreaker3: ~620 flip-flops); the board build
    marks those memories' read ports, and only theirs."""
    from amaranth.back import rtlil
    from amaranth.hdl import Cat, Module, Signal
    from amaranth.lib.memory import Memory
    from hdl.boards.build import honour_no_rw_check
    m = Module()
    m.submodules.free = free = Memory(shape=8, depth=4, init=[], attrs={"no_rw_check": 1})
    m.submodules.strict = strict = Memory(shape=8, depth=4, init=[])
    out = Signal(16)
    for mem in (free, strict):
        w, r = mem.write_port(), mem.read_port()
        m.d.comb += [w.en.eq(1), w.data.eq(out[:8])]
    m.d.comb += out.eq(Cat(free.read_ports[0].data, strict.read_ports[0].data))
    text = rtlil.convert(m, ports=[out])
    got = honour_no_rw_check(text)
    masks = dict(re.findall(r'parameter \\MEMID "\\\\(\w+)"\n(?:.*\n)*?\s*parameter '
                            r"\\COLLISION_X_MASK (\d+'[01]+)", got))
    assert masks == {"free": "1'1", "strict": "1'0"}
    assert honour_no_rw_check(got) == got
