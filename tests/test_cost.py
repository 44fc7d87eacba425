"""Nios II/f cost table and CostMeter."""

import dataclasses

import pytest

from firmware.cost import NIOS2F_FPH2_50MHZ, CostMeter, CpuCost


def test_datasheet_figures():
    c = NIOS2F_FPH2_50MHZ
    # FPH2 (Nios II Custom Instruction User Guide, 683242 §6.4)
    assert (c.fadd, c.fsub, c.fmul, c.fdiv, c.fsqrt) == (5, 5, 4, 16, 8)
    assert (c.i2f, c.f2i, c.fcmp, c.fneg) == (4, 2, 1, 1)
    # Nios II/f instruction performance (683620 §5.2.8, §5.2.2.1)
    assert (c.alu, c.load, c.store, c.late_result_stall) == (1, 1, 1, 2)
    assert (c.branch_taken, c.branch_not_taken, c.branch_mispredict) == (2, 1, 4)
    assert (c.imul, c.idiv, c.wrctl, c.call_ret) == (1, 35, 4, 5)
    assert c.clock_hz == 50_000_000 and c.us(50) == pytest.approx(1.0)


def test_estimates_are_ordered_sensibly():
    c = NIOS2F_FPH2_50MHZ
    assert c.fadd < c.fdiv < c.sinf < c.sin            # hardware < libm single < soft double
    assert c.dadd > 10 * c.fadd
    # the uC/OS-II Nios II port's figures (docs/firmware.md, "RTOS figures")
    assert (c.os_ctx_sw, c.os_int_ctx_sw, c.os_int_enter, c.os_int_exit) == (100, 100, 70, 90)
    # rdctl, its late result, andi, wrctl
    assert c.os_critical == c.alu + c.late_result_stall + c.alu + c.wrctl


def test_meter_example_from_brief():
    m = CostMeter()
    m.fops(add=12, mul=20, div=2).trig(sin=4, cos=4, atan2=1).call(3)
    fp = 12 * (5 + 2) + 20 * (4 + 2) + 2 * (16 + 2)     # each with 2 dependency stalls
    libm = 4 * 300 + 4 * 300 + 264                      # atan2f: measured (make calibrate)
    assert m.pending == fp + libm + 3 * 18 == 2958
    assert m.take() == 2958
    assert m.pending == 0 and m.take() == 0 and m.total == 2958


def test_meter_other_blocks():
    c = CpuCost()
    m = CostMeter(c)
    assert m.fops(cmp=3, neg=2, sqrt=1).take() == 3 + 2 + 10
    assert m.dops(add=1, sub=1, mul=2, div=1).take() == 2 * 90 + 2 * 110 + 320
    assert m.trig(sin=1, atan2=1, double=True).take() == 4500 + 7000
    assert m.iops(alu=10, mul=2, div=1).take() == 10 + 2 + 35
    assert m.mem(load=4, store=3, stalls=2).take() == 4 + 3 + 4
    assert m.branch(taken=2, not_taken=3, mispredict=1).take() == 4 + 3 + 4
    assert m.cycles(77).take() == 77
    assert m.total == 15 + 720 + 11_500 + 47 + 11 + 11 + 77


def test_custom_model_is_used():
    slow = NIOS2F_FPH2_50MHZ.with_(fp_dep_stall=0, fmul=10)
    assert CostMeter(slow).fops(mul=3).take() == 30
    assert NIOS2F_FPH2_50MHZ.fmul == 4                  # original untouched


def test_model_is_frozen_and_validated():
    with pytest.raises(dataclasses.FrozenInstanceError):
        NIOS2F_FPH2_50MHZ.fadd = 1
    with pytest.raises(ValueError, match=r"^CpuCost\.fdiv must be >= 0, not -1$"):
        CpuCost(fdiv=-1)
    with pytest.raises(TypeError, match=r"^CpuCost\.fadd must be an int, not 2\.5$"):
        CpuCost(fadd=2.5)
    with pytest.raises(ValueError, match=r"^CpuCost\.clock_hz must be > 0, not 0$"):
        CpuCost(clock_hz=0)


def test_meter_rejects_bad_counts():
    m = CostMeter()
    with pytest.raises(ValueError, match=r"^mul must be >= 0, not -2$"):
        m.fops(mul=-2)
    with pytest.raises(TypeError, match=r"^add must be an integer count, not 1\.5$"):
        m.fops(add=1.5)
    with pytest.raises(TypeError, match=r"^n must be an integer count, not True$"):
        m.call(True)
    with pytest.raises(TypeError, match=r"^model must be a CpuCost"):
        CostMeter("nios")
    assert m.pending == 0                                # nothing half-charged


def test_meter_drives_rtos_compute():
    from firmware.rtos import Kernel

    class QuietSoPC:                                 # no interrupt ever
        clock_hz = 50_000_000
        t = 0
        def now(self): return self.t
        def irq(self): return False
        def advance(self, n):
            self.t += n
            return n

    hw = QuietSoPC()
    zero = CpuCost(**{f: 0 for f in CpuCost.__dataclass_fields__ if f != "clock_hz"})
    os = Kernel(hw, cost=zero)
    m = CostMeter()
    out = []

    def t():
        m.fops(add=12, mul=20, div=2).trig(sin=4, cos=4, atan2=1).call(3)
        yield os.compute(m.take())
        out.append(hw.now())
        yield os.OSTimeDly(1)

    os.OSTaskCreate(t, 1)
    os.OSStart()
    os.run_until(10_000)
    assert out == [2958]
