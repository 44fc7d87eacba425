"""The model backend against the RTL (pysim): the same random stimulus gives
identical bus read values, responses, transfer cycles, IRQ cycles and output
events."""

import dataclasses
import random

import pytest

from cosim.backend import BackendError, PysimBackend, make_backend
from cosim.model_backend import ModelBackend
from hdl.sopc import SoPCConfig
from hdl.spec.qep import step_clocks

CONFIG = SoPCConfig(clock_hz=1_000_000)   # short timer periods keep pysim fast
#: the same with the time-multiplexed QEP (hdl.qep_tdm: its transfers wait)
TDM = dataclasses.replace(CONFIG, qep_tdm=True)


def stimulus(mm, seed, n_ops=120):
    """A reproducible list of operations touching every core."""
    rng = random.Random(seed)
    regs = [(p.name, r.name) for p in mm.peripherals for r in p.registers]
    ops = []
    q = [0, 0, 0]          # quarter states of the 3 channels
    quad = ((0, 0), (1, 0), (1, 1), (0, 1))
    a = b = idx = 0
    # Set-up writes that make things happen: timer IRQ, DAC sequence, intc, QEP flags.
    ops += [("w", "timer", "periodl", 300), ("w", "timer", "periodh", 0),
            ("w", "timer", "control", 0b0111),          # ITO | CONT | START
            ("w", "intc", "enable", 0b111),
            ("w", "qep", "ch0_irq_en", 0x3FF),
            ("w", "dac", "ch0", 100), ("w", "dac", "ch1", 0xFF00), ("w", "dac", "ch2", 5)]
    for _ in range(n_ops):
        r = rng.random()
        if r < 0.45:
            n = rng.randint(1, 200)
            pins = []
            base = None
            for off in sorted(rng.sample(range(n), k=min(n, rng.randint(0, 6)))):
                ch = rng.randrange(3)
                q[ch] += rng.choice((1, -1, 1, 2))     # 2: a deliberate phase error
                bits = [quad[s % 4] for s in q]
                a = sum(bb[0] << i for i, bb in enumerate(bits))
                b = sum(bb[1] << i for i, bb in enumerate(bits))
                if rng.random() < 0.05:
                    idx ^= 1 << ch
                pins.append((off, a, b, idx))
            ops.append(("adv", n, pins, rng.random() < 0.3, rng.random() < 0.3))
        elif r < 0.75:
            p, reg = rng.choice(regs)
            ops.append(("r", p, reg))
        elif r < 0.8:
            ops.append(("raw_r", rng.randrange(0, 1 << mm.addr_width, 4)))
        else:
            p, reg = rng.choice([("dac", "ch0"), ("dac", "ch1"), ("dac", "ctrl"),
                                 ("timer", "status"), ("timer", "snapl"), ("intc", "enable"),
                                 ("qep", "ch1_ctrl"), ("qep", "snapshot"), ("qep", "ch0_flags"),
                                 ("sysid", "scratch"), ("watchdog", "control")])
            ops.append(("w", p, reg, rng.getrandbits(32)))
    return ops


def replay(backend, ops):
    mm = backend.memory_map
    log = []
    for op in ops:
        if op[0] == "adv":
            _, n, pins, s_irq, s_out = op
            c0 = backend.cycle
            ev = []
            for off, a, b, idx in pins:
                ev += [(c0 + off, "qep__a", a), (c0 + off, "qep__b", b),
                       (c0 + off, "qep__index", idx)]
            res = backend.advance(n, ev, stop_on_irq=s_irq, stop_on_output=s_out)
            log.append(("adv", res.cycles, res.reason, res.pins_used))
        elif op[0] == "r":
            res = backend.read(mm.addr(op[1], op[2]))
            log.append(("r", op[1], op[2], res.data, int(res.response), res.cycles))
        elif op[0] == "raw_r":
            res = backend.read(op[1])
            log.append(("raw", op[1], res.data, int(res.response), res.cycles))
        else:
            res = backend.write(mm.addr(op[1], op[2]), op[3])
            log.append(("w", op[1], op[2], int(res.response), res.cycles))
        log.append(("irq", backend.cycle, backend.irq))
    return log, backend.take_output_events(), backend.cycle


@pytest.mark.parametrize("config", [CONFIG, TDM], ids=["qep", "qep_tdm"])
@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_model_matches_rtl(seed, config):
    rtl = PysimBackend(config)
    try:
        ops = stimulus(rtl.memory_map, seed)
        want = replay(rtl, ops)
    finally:
        rtl.close()
    got = replay(ModelBackend(config), ops)
    for i, (w, g) in enumerate(zip(want[0], got[0])):
        assert w == g, f"op {i}: rtl {w} != model {g} (op {ops[i // 2] if i // 2 < len(ops) else ''})"
    assert got[1] == want[1]
    assert got[2] == want[2]
    assert any(e[1] == "irq" for e in want[1]), "stimulus produced no IRQ edge"
    assert any(e[1] == "dac__ldac" for e in want[1]), "stimulus produced no DAC latch"


def test_model_backend_quiet_stretch_is_cheap():
    be = make_backend("model", CONFIG)
    res = be.advance(10**9)
    assert (res.cycles, res.reason) == (10**9, "done")
    assert be.cycle == 10**9


#: QEP interrupt enables of the sparse stimulus: one timer source alone
#: (ut, cap_ovf, wd), the error sources, index, everything
IRQ_EN_CHOICES = (1 << 5, 1 << 7, 1 << 9, 0b10011, 0b1100, 0x3FF)


def sparse_stimulus(mm, seed, n_ops=150):
    """Encoder-like stimulus for the QEP fast path: long advances with edges
    some cycles apart (now and then closer than the filters' latency, or
    both phases at once, or an index pulse), every QEP interrupt enabled,
    wrap at a small maximum, random filter lengths, and full register reads."""
    rng = random.Random(seed)
    qregs = [r.name for p in mm.peripherals if p.name == "qep" for r in p.registers]
    ops = [("w", "timer", "periodl", 40_000), ("w", "timer", "periodh", 0),
           ("w", "timer", "control", 0b0111), ("w", "intc", "enable", 0b111)]
    for ch in range(3):
        ctrl = (rng.randrange(6) << 8) | (1 << 6) | (rng.randrange(3) << 4) \
            | (rng.randrange(8) << 16) | (rng.randrange(4) << 20)
        ops += [("w", "qep", f"ch{ch}_ctrl", ctrl), ("w", "qep", f"ch{ch}_max", 37),
                ("w", "qep", f"ch{ch}_ut_period", rng.randint(500, 5000)),
                ("w", "qep", f"ch{ch}_wd_timeout", rng.randint(3000, 30000)),
                ("w", "qep", f"ch{ch}_irq_en", rng.choice(IRQ_EN_CHOICES))]
    q = [0, 0, 0]
    quad = ((0, 0), (1, 0), (1, 1), (0, 1))
    idx = 0
    for _ in range(n_ops):
        r = rng.random()
        if r < 0.6:
            n = rng.randint(1000, 30000)
            pins, off = [], rng.randint(1, 20)
            while off < n:
                ch = rng.randrange(3)
                q[ch] += rng.choice((1, 1, 1, -1, 2) if rng.random() < 0.1 else (1, -1))
                bits = [quad[s % 4] for s in q]
                a = sum(bb[0] << i for i, bb in enumerate(bits))
                b = sum(bb[1] << i for i, bb in enumerate(bits))
                if rng.random() < 0.03:
                    idx ^= 1 << ch
                pins.append((off, a, b, idx))
                off += rng.choice((1, 2, 3, 4, 5, 6, 8)) if rng.random() < 0.1 \
                    else rng.randint(7, 400)
            ops.append(("adv", n, pins, rng.random() < 0.5, rng.random() < 0.3))
        elif r < 0.75:
            ops.append(("r", "qep", rng.choice(qregs)))
        elif r < 0.9:
            ch = rng.randrange(3)
            ops.append(("w", "qep", f"ch{ch}_flags",
                        0x3FF if rng.random() < 0.8 else rng.getrandbits(10)))
        else:
            ops += [("r", "qep", name) for name in qregs]
    return ops


@pytest.mark.parametrize("config", [CONFIG, TDM], ids=["qep", "qep_tdm"])
@pytest.mark.parametrize("seed", [11, 12, 13])
def test_model_fast_edges_match_per_cycle_path(seed, config):
    """The QEP's pin-run path (the native QEP models' take_pin_run: O(1) an
    edge for hdl.qep's, the edges between the events for hdl.qep_tdm's)
    against the per-cycle path of the same model: identical reads, IRQ edges,
    stops."""
    slow = ModelBackend(config, fast_edges=False)
    ops = sparse_stimulus(slow.memory_map, seed)
    want = replay(slow, ops)
    assert slow.fast_path_stats["calls"] == 0
    fast = ModelBackend(config)
    got = replay(fast, ops)
    for i, (w, g) in enumerate(zip(want[0], got[0])):
        assert w == g, f"entry {i}: per-cycle {w} != fast {g}"
    assert len(got[0]) == len(want[0])
    assert got[1] == want[1]
    assert got[2] == want[2]
    # the stimulus must exercise both the fast path and its refusals
    stats = fast.fast_path_stats
    assert stats["events"] > 1000
    assert stats["refused"] > (5 if config.qep_tdm else 10)
    assert any(e[1] == "irq" for e in want[1])


def _restart_after_stop(be):
    """A QEP timer that has stopped (expired watchdog, saturated capture timer)
    restarted by an encoder edge, and an index edge that resets the position
    just before a counting edge, each with only that flag's interrupt enabled."""
    mm = be.memory_map

    def q(reg):
        return mm.addr("qep", reg)
    log = []

    def adv(n, pins=()):
        c = be.cycle
        r = be.advance(n, [(c + o, p, v) for o, p, v in pins], stop_on_irq=True)
        log.append((r.cycles, r.reason, be.cycle, be.irq))
    be.write(mm.addr("intc", "enable"), 0b111)
    # ch0: the watchdog expires, its flag is cleared, one A edge restarts it
    be.write(q("ch0_wd_timeout"), 50)
    be.write(q("ch0_irq_en"), F_WD)
    adv(200)
    be.write(q("ch0_flags"), 0x3FF)
    adv(500, [(5, "qep__a", 1)])
    be.write(q("ch0_irq_en"), 0)
    # ch1: the capture timer saturates (ccps 0: a tick a step); an edge's unit
    # position event restarts it
    steps = 70000 * step_clocks(**mm["qep"].params)
    be.write(q("ch1_irq_en"), F_CAP_OVF)
    adv(steps)
    be.write(q("ch1_flags"), 0x3FF)
    adv(steps, [(5, "qep__a", 0b11)])
    be.write(q("ch1_irq_en"), 0)
    # ch2: wrap at 37, filter 5, reset on every index; the index edge moves the
    # position to 0 while a down edge is in the pipeline: underflow
    be.write(q("ch2_ctrl"), (5 << 8) | (1 << 6) | (1 << 4))
    be.write(q("ch2_max"), 37)
    be.write(q("ch2_load"), 20)
    be.write(q("ch2_irq_en"), F_UNF)
    adv(20)
    adv(300, [(5, "qep__index", 0b100), (7, "qep__b", 0b100)])
    log.append(be.read(q("ch2_pos")).data)
    return log, be.take_output_events()


F_UNF, F_CAP_OVF, F_WD = 1 << 1, 1 << 7, 1 << 9


@pytest.mark.parametrize("config", [CONFIG, TDM], ids=["qep", "qep_tdm"])
def test_model_irq_after_timer_restart(config):
    """Regression: the Python model's irq bound and edge fast path took an edge
    to only postpone the QEP's timers, but it restarts a stopped one (expired
    watchdog, saturated capture timer), and its bound missed an index reset of
    the position just before a counting edge: the irq rose hundreds of cycles
    late (or, on the per-cycle path, not until the next bus access).

    The RTL here is the generated Verilog under Verilator when it is
    installed (140 k cycles: 80 s on Amaranth's simulator, under a second
    compiled; the two are tied by tests/test_verilator_backend.py), else
    Amaranth's simulator."""
    try:
        rtl = make_backend("verilator", config)
    except BackendError:
        rtl = PysimBackend(config)
    try:
        want = _restart_after_stop(rtl)
    finally:
        rtl.close()
    assert [r[1] for r in want[0][:-1]] == ["irq", "irq", "irq", "irq", "done", "irq"]
    for fast in (True, False):
        assert _restart_after_stop(ModelBackend(config, fast_edges=fast)) == want
