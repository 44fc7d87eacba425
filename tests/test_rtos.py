"""MicroC/OS-II model: scheduling, timing, IPC, statistics, errors.

The hardware is a pure-Python test double of the SoPC: a free-running
interval timer that raises its IRQ line every ``period`` cycles until the
ISR acknowledges it with a (modelled) bus write.
"""

import re

import pytest

from firmware.cost import CpuCost
from firmware.rtos import (
    OS_ERR_FLAG_NOT_RDY, OS_ERR_MBOX_FULL, OS_ERR_NONE, OS_ERR_NOT_MUTEX_OWNER,
    OS_ERR_PEND_LOCKED, OS_ERR_PRIO, OS_ERR_TASK_DEL_IDLE, OS_ERR_TASK_NOT_EXIST,
    OS_ERR_TASK_NOT_SUSPENDED, OS_ERR_TASK_RESUME_PRIO,
    OS_ERR_TASK_SUSPEND_IDLE, OS_ERR_TASK_SUSPEND_PRIO, OS_ERR_TIME_NOT_DLY, OS_PRIO_SELF,
    OS_ERR_POST_NULL_PTR, OS_ERR_PRIO_EXIST, OS_ERR_PRIO_INVALID, OS_ERR_Q_EMPTY,
    OS_ERR_Q_FULL, OS_ERR_SEM_OVF, OS_ERR_TIMEOUT, OS_FLAG_CLR, OS_FLAG_CONSUME,
    OS_FLAG_WAIT_CLR_ANY, OS_FLAG_WAIT_SET_ALL, OS_FLAG_WAIT_SET_ANY, Err, Kernel,
    OSISRError, OSPrioError, OSUsageError, Platform, PlatformError, TraceEntry,
)

#: every cost zero: exact arithmetic on the cycles the tests charge themselves
ZERO = CpuCost(**{f: 0 for f in CpuCost.__dataclass_fields__ if f != "clock_hz"})

ACK_CYCLES = 5  # the ISR's bus write that clears the timer


class FakeTimerSoPC:
    """Interval timer behind a single IRQ line; ``advance`` honours the contract."""

    clock_hz = 50_000_000

    def __init__(self, period: int, first: int | None = None) -> None:
        self.t = 0
        self.period = period
        self.next_fire = period if first is None else first
        self.line = False
        self.fired = 0
        self.lost = 0
        self.advance_calls = 0

    def now(self) -> int:
        return self.t

    def irq(self) -> bool:
        return self.line

    def _run_to(self, target: int) -> None:
        while self.next_fire <= target:
            if self.line:
                self.lost += 1
            self.line = True
            self.fired += 1
            self.next_fire += self.period
        self.t = target

    def advance(self, cycles: int) -> int:
        self.advance_calls += 1
        if cycles < 1:
            return 0
        if self.line:
            self._run_to(self.t + 1)
            return 1
        stop = min(self.t + cycles, self.next_fire)
        start = self.t
        self._run_to(stop)
        return stop - start

    def bus(self, cycles: int) -> None:
        """A synchronous bus access: time passes, nothing stops it."""
        self._run_to(self.t + cycles)

    def ack(self) -> None:
        self.bus(ACK_CYCLES)
        self.line = False


def timer_isr(hw):
    def isr(os):
        if hw.line:
            hw.ack()
            os.OSTimeTick()
    return isr


def make(period=50_000, cost=ZERO, **kw):
    hw = FakeTimerSoPC(period)
    os = Kernel(hw, cost=cost, isr=timer_isr(hw), **kw)
    return hw, os


def test_fake_satisfies_platform_protocol():
    hw = FakeTimerSoPC(100)
    assert isinstance(hw, Platform)
    assert hw.advance(150) == 100 and hw.irq()
    assert hw.advance(10) == 1  # line already high: at least one cycle, then stop


# ---------------------------------------------------------------- scheduling


def test_priority_order_at_start():
    hw, os = make()
    order = []

    def task(tag):
        order.append((tag, hw.now()))
        yield os.OSTimeDly(1000)

    for prio, tag in ((7, "c"), (2, "a"), (5, "b")):
        os.OSTaskCreate(task, prio, name=tag, args=(tag,))
    os.OSStart()
    os.run_until(1000)
    assert [t for t, _ in order] == ["a", "b", "c"]
    assert [e.to for e in os.trace] == ["a", "b", "c", "uC/OS-II Idle"]
    assert os.trace[0] == TraceEntry(0, None, "a", "start")


def test_post_preempts_immediately():
    hw, os = make()
    sem = os.OSSemCreate(0, name="go")
    log = []

    def hi():
        err = yield sem.pend()
        log.append(("hi woke", err))
        yield os.OSTimeDly(1000)

    def lo():
        yield os.compute(1000)
        log.append("lo before post")
        err = yield sem.post()
        log.append(("lo after post", err))
        yield os.OSTimeDly(1000)

    os.OSTaskCreate(hi, 3)
    os.OSTaskCreate(lo, 9)
    os.OSStart()
    os.run_until(10_000)
    assert log == ["lo before post", ("hi woke", OS_ERR_NONE), ("lo after post", OS_ERR_NONE)]
    assert list(os.trace)[:4] == [
        TraceEntry(0, None, "hi", "start"),
        TraceEntry(0, "hi", "lo", "OSSemPend"),
        TraceEntry(1000, "lo", "hi", "post"),
        TraceEntry(1000, "hi", "lo", "OSTimeDly"),
    ]


def test_post_without_yield_switches_at_next_os_call():
    hw, os = make()
    sem = os.OSSemCreate(0)
    log = []

    def hi():
        yield sem.pend()
        log.append("hi")
        yield os.OSTimeDly(1000)

    def lo():
        sem.post()              # not a scheduling point
        log.append("lo continues")
        yield os.compute(10)    # the next OS call is
        log.append("lo after compute")
        yield os.OSTimeDly(1000)

    os.OSTaskCreate(hi, 1)
    os.OSTaskCreate(lo, 2)
    os.OSStart()
    os.run_until(1000)
    assert log == ["lo continues", "hi", "lo after compute"]


def test_semaphore_goes_to_highest_priority_waiter_and_counts():
    hw, os = make()
    sem = os.OSSemCreate(0)
    got = []

    def waiter(tag):
        yield sem.pend()
        got.append(tag)
        yield os.OSTimeDly(1000)

    def poster():
        yield os.compute(1)
        for _ in range(3):
            yield sem.post()
        yield os.OSTimeDly(1000)

    os.OSTaskCreate(waiter, 6, name="w6", args=("w6",))
    os.OSTaskCreate(waiter, 4, name="w4", args=("w4",))
    os.OSTaskCreate(poster, 10)
    os.OSStart()
    os.run_until(1000)
    assert got == ["w4", "w6"]
    assert sem.count == 1 and sem.accept() == 1 and sem.accept() == 0
    s = os.OSSemCreate(0xFFFF)
    assert s.post() == OS_ERR_SEM_OVF


# --------------------------------------------------------------------- time


def test_tick_count_follows_hardware_timer_over_many_ticks():
    hw, os = make(period=20_000)

    def busy():
        while True:
            yield os.compute(7_777)

    os.OSTaskCreate(busy, 5)
    os.OSStart()
    end = 20_000 * 2000 + 10_000
    os.run_until(end)
    assert hw.fired == 2000
    assert os.OSTimeGet() == 2000 == os.OSIntCtr
    assert hw.lost == 0
    assert os.isr_cycles == 2000 * ACK_CYCLES


def test_time_dly_and_pend_timeout_exact_tick():
    period = 50_000
    hw, os = make(period=period)
    sem = os.OSSemCreate(0)
    seen = {}

    def t():
        yield os.compute(12_345)          # now between tick 0 and tick 1
        seen["pend_at"] = os.OSTimeGet()
        err = yield sem.pend(timeout=5)
        seen["err"], seen["tick"], seen["cycle"] = err, os.OSTimeGet(), hw.now()
        yield os.OSTimeDly(3)
        seen["dly_tick"], seen["dly_cycle"] = os.OSTimeGet(), hw.now()
        yield os.OSTimeDly(0)             # returns at once
        seen["dly0_tick"] = os.OSTimeGet()
        yield os.OSTimeDly(10_000)

    os.OSTaskCreate(t, 1)
    os.OSStart()
    os.run_until(20 * period)
    assert seen["pend_at"] == 0
    assert seen["err"] == OS_ERR_TIMEOUT and seen["tick"] == 5
    assert seen["cycle"] == 5 * period + ACK_CYCLES      # resumed at that ISR's exit
    assert seen["dly_tick"] == 8 and seen["dly_cycle"] == 8 * period + ACK_CYCLES
    assert seen["dly0_tick"] == 8
    assert repr(seen["err"]) == "OS_ERR_TIMEOUT" and isinstance(seen["err"], int)


def test_time_dly_hmsm_converts_with_ticks_per_sec():
    hw, os = make(period=50_000, ticks_per_sec=1000)
    marks = []

    def t():
        yield os.OSTimeDlyHMSM(0, 0, 0, 7)
        marks.append(os.OSTimeGet())
        yield os.OSTimeDlyHMSM(seconds=1)
        marks.append(os.OSTimeGet())

    os.OSTaskCreate(t, 1)
    os.OSStart()
    os.run_until(1100 * 50_000)
    assert marks == [7, 1007]


# ------------------------------------------------------------- interrupts


def test_isr_preempts_compute_with_exact_resumption():
    period = 50_000
    cost = ZERO.with_(os_int_enter=100, os_int_exit=50, os_time_tick=30,
                      os_ctx_sw=300, os_int_ctx_sw=250)
    hw, os = make(period=period, cost=cost)
    done = {}

    def hi():
        yield os.OSTimeDly(1)             # wakes at tick 1
        yield os.compute(1_000)
        done["hi"] = hw.now()
        yield os.OSTimeDly(10_000)

    def lo():
        yield os.compute(120_000)
        done["lo"] = hw.now()
        yield os.OSTimeDly(10_000)

    os.OSTaskCreate(hi, 1)
    os.OSTaskCreate(lo, 2)
    os.OSStart()
    os.run_until(400_000)
    isr = 100 + ACK_CYCLES + 30 + 50
    lo_start = 300 + 300                  # start->hi, hi->lo
    # tick 1: ISR, switch to hi, hi's 1000 cycles, switch back
    assert done["hi"] == period + isr + 250 + 1_000
    lo_run_before_tick1 = period - lo_start
    # tick 2 interrupts lo again at 100_000
    t_resume1 = done["hi"] + 300
    assert t_resume1 + (120_000 - lo_run_before_tick1) > 2 * period
    expected = t_resume1 + (120_000 - lo_run_before_tick1) + isr
    assert done["lo"] == expected
    stats = {s.name: s for s in os.task_stats()}
    assert stats["lo"].cycles == 120_000
    assert stats["hi"].cycles == 1_000
    assert os.isr_cycles == os.OSIntCtr * isr
    reasons = [(e.frm, e.to, e.reason) for e in os.trace]
    assert ("lo", "hi", "isr") in reasons and ("hi", "lo", "OSTimeDly") in reasons


def test_optional_advance_masked_gives_same_timeline_with_fewer_calls():
    def run(with_masked):
        cls = FakeTimerSoPC
        if with_masked:
            class cls(FakeTimerSoPC):
                def advance_masked(self, cycles):
                    self.advance_calls += 1
                    self._run_to(self.t + cycles)
                    return cycles
        hw = cls(10_000)
        os = Kernel(hw, cost=CpuCost(), isr=timer_isr(hw))

        def t():
            while True:
                yield os.compute(3_000)
                yield os.OSTimeDly(1)

        os.OSTaskCreate(t, 1)
        os.OSStart()
        os.run_until(200_000)
        return list(os.trace), os.report(), hw.advance_calls

    a, b = run(False), run(True)
    assert a[:2] == b[:2]
    assert b[2] * 5 < a[2]


def test_generator_isr_charges_its_compute_and_posts():
    hw, os = make(period=10_000)
    sem = os.OSSemCreate(0)
    woke = []

    def isr(k):
        if hw.line:
            hw.ack()
            k.OSTimeTick()
            yield k.compute(200)
            sem.post()

    os.OSIntHandlerSet(isr)

    def t():
        while True:
            yield sem.pend()
            woke.append(hw.now())

    os.OSTaskCreate(t, 1)
    os.OSStart()
    os.run_until(35_000)
    assert woke == [k * 10_000 + ACK_CYCLES + 200 for k in (1, 2, 3)]
    assert os.isr_cycles == 3 * (ACK_CYCLES + 200)


def test_critical_section_masks_interrupts():
    hw, os = make(period=10_000)
    seen = {}

    def t():
        yield os.compute(9_000)
        os.OS_ENTER_CRITICAL()
        yield os.compute(5_000)           # spans the tick at 10_000
        seen["tick_in_crit"] = os.OSTimeGet()
        os.OS_EXIT_CRITICAL()
        yield os.compute(1)
        seen["tick_after"] = os.OSTimeGet()
        seen["cycle_after"] = hw.now()
        yield os.OSTimeDly(100)

    os.OSTaskCreate(t, 1)
    os.OSStart()
    os.run_until(50_000)
    assert seen["tick_in_crit"] == 0
    assert seen["tick_after"] == 1
    assert seen["cycle_after"] == 14_000 + ACK_CYCLES + 1   # served right at exit


# ------------------------------------------------------------------- IPC


def test_mailbox_semantics():
    hw, os = make()
    mb = os.OSMboxCreate(name="mb")
    got = []

    def rx():
        msg, err = yield mb.pend(timeout=2)
        got.append((msg, err))
        msg, err = yield mb.pend(timeout=2)
        got.append((msg, err, os.OSTimeGet()))
        yield os.OSTimeDly(1000)

    def tx():
        assert mb.post(None) == OS_ERR_POST_NULL_PTR
        yield mb.post("a")                # rx waiting: handed over
        yield os.OSTimeDly(5)
        got.append(("posts", mb.post("b"), mb.post("c"), mb.accept(), mb.accept()))
        yield os.OSTimeDly(1000)

    os.OSTaskCreate(rx, 1)
    os.OSTaskCreate(tx, 2)
    os.OSStart()
    os.run_until(10 * 50_000)
    assert got == [("a", OS_ERR_NONE), (None, OS_ERR_TIMEOUT, 2),
                   ("posts", OS_ERR_NONE, OS_ERR_MBOX_FULL, "b", None)]


def test_queue_fifo_lifo_full_and_empty():
    hw, os = make()
    q = os.OSQCreate(3, name="q")
    assert [q.post(1), q.post(2), q.post_front(0), q.post(3)] == \
        [OS_ERR_NONE, OS_ERR_NONE, OS_ERR_NONE, OS_ERR_Q_FULL]
    assert len(q) == 3
    out = []

    def rx():
        for _ in range(4):
            out.append((yield q.pend(timeout=3)))
        yield os.OSTimeDly(1000)

    os.OSTaskCreate(rx, 1)
    os.OSStart()
    os.run_until(10 * 50_000)
    assert out == [(0, OS_ERR_NONE), (1, OS_ERR_NONE), (2, OS_ERR_NONE),
                   (None, OS_ERR_TIMEOUT)]
    assert q.accept() == (None, OS_ERR_Q_EMPTY)


def test_event_flags_any_all_consume_clear():
    hw, os = make()
    fl = os.OSFlagCreate(0, name="ev")
    got = []

    def all_waiter():
        r = yield fl.pend(0b011, OS_FLAG_WAIT_SET_ALL | OS_FLAG_CONSUME)
        got.append(("all", r, hw.now()))
        yield os.OSTimeDly(1000)

    def any_waiter():
        r = yield fl.pend(0b110, OS_FLAG_WAIT_SET_ANY)
        got.append(("any", r, hw.now()))
        r = yield fl.pend(0b1000, OS_FLAG_WAIT_CLR_ANY, timeout=1)
        got.append(("clr", r))
        yield os.OSTimeDly(1000)

    def poster():
        yield os.compute(100)
        yield fl.post(0b001)             # nobody satisfied yet
        yield os.compute(100)
        yield fl.post(0b010)             # all (prio 1) consumes 0b011 first; any sees 0b000
        got.append(("after", fl.query()))
        yield os.compute(100)
        yield fl.post(0b100)             # any satisfied, not consumed
        got.append(("left", fl.query()))
        yield os.OSTimeDly(1000)

    os.OSTaskCreate(all_waiter, 1)
    os.OSTaskCreate(any_waiter, 2)
    os.OSTaskCreate(poster, 3)
    os.OSStart()
    os.run_until(100_000)
    assert got == [("all", (0b011, OS_ERR_NONE), 200), ("after", 0),
                   ("any", (0b100, OS_ERR_NONE), 300), ("clr", (0b1000, OS_ERR_NONE)),
                   ("left", 0b100)]
    assert fl.accept(0b001, OS_FLAG_WAIT_SET_ANY) == (0, OS_ERR_FLAG_NOT_RDY)
    assert fl.post(0b100, OS_FLAG_CLR) == OS_ERR_NONE and fl.query() == 0


def test_mutex_priority_inheritance():
    hw, os = make()
    m = os.OSMutexCreate(1, name="bus")
    log = []

    def high():
        yield os.OSTimeDly(1)
        log.append(("high wants", hw.now()))
        err = yield m.pend()
        log.append(("high got", err))
        yield m.post()
        yield os.OSTimeDly(1000)

    def medium():
        yield os.OSTimeDly(1)
        log.append("medium runs")
        yield os.compute(10_000)
        log.append("medium done")
        yield os.OSTimeDly(1000)

    def low():
        yield m.pend()
        log.append("low owns")
        yield os.compute(80_000)         # tick 1 readies high and medium
        log.append(("low prio while held", os._cur.prio))
        err = yield m.post()              # high preempts here
        log.append(("low posted", err))
        yield os.OSTimeDly(1000)

    os.OSTaskCreate(high, 2)
    os.OSTaskCreate(medium, 3)
    os.OSTaskCreate(low, 4)
    os.OSStart()
    os.run_until(400_000)
    assert log == ["low owns", ("high wants", 50_000 + ACK_CYCLES),
                   ("low prio while held", 1), ("high got", OS_ERR_NONE),
                   "medium runs", "medium done", ("low posted", OS_ERR_NONE)]
    assert m.owner is None
    assert m.post() == OS_ERR_NOT_MUTEX_OWNER   # idle context does not own it
    with pytest.raises(OSPrioError, match=r"^priority 1 is already used by mutex 'bus' as its PIP$"):
        os.OSTaskCreate(high, 1)


# -------------------------------------------------------------- statistics


def test_cpu_usage_on_known_load():
    period = 50_000
    hw, os = make(period=period, ticks_per_sec=1000, stat_ticks=100)

    def load():
        while True:
            yield os.wait_period()
            yield os.compute(15_000)      # 30 % of each 1-tick period

    os.OSTaskCreate(load, 5, period=1)
    os.OSStart()
    os.run_until(300 * period + 1)
    assert os.OSCPUUsage == pytest.approx(30.0, abs=0.05)
    assert os.cpu_usage() == pytest.approx(30.0 * 299 / 300, abs=0.05)
    st = os.task_stats()[0]
    assert st.jobs == 299 and st.deadline_misses == 0
    assert st.worst_response == 15_000   # release is stamped inside the tick ISR


def test_deadline_miss_detected_for_overrun():
    period = 50_000
    hw, os = make(period=period)
    job = [0]

    def ctrl():
        while True:
            yield os.wait_period()
            job[0] += 1
            yield os.compute(250_000 if job[0] == 3 else 30_000)   # period = 2 ticks

    os.OSTaskCreate(ctrl, 3, name="ctrl", period=2)
    os.OSStart()
    os.run_until(30 * period)
    st = {s.name: s for s in os.task_stats()}["ctrl"]
    # job 2 (released at tick 6) overruns its deadline tick 8 and runs to
    # tick 11; the two releases it swallowed (ticks 8 and 10) are backlogged
    # and run late as well, so the one overrun costs three deadlines.
    assert os.deadline_miss_count == st.deadline_misses == 3
    assert [(m.task, m.job, m.deadline_tick) for m in os.deadline_misses] == \
        [("ctrl", 2, 8), ("ctrl", 3, 10), ("ctrl", 4, 12)]
    assert os.deadline_misses[0].release_cycle == 6 * period + ACK_CYCLES
    assert os.deadline_misses[0].cycle == 8 * period + ACK_CYCLES
    assert st.worst_response == 250_000 + 5 * ACK_CYCLES   # ISRs of ticks 7..11 inside
    assert st.releases == 14 and st.jobs == 14
    assert st.last_response == 30_000                      # caught up again


def test_deadline_shorter_than_period():
    hw, os = make(period=50_000)

    def t():
        while True:
            yield os.wait_period()
            yield os.compute(60_000)     # crosses the deadline tick (1 after release)

    os.OSTaskCreate(t, 3, period=4, deadline=1)
    os.OSStart()
    os.run_until(18 * 50_000)
    assert os.deadline_miss_count == 4
    assert [m.job for m in os.deadline_misses] == [0, 1, 2, 3]


def test_trace_ring_is_bounded():
    hw, os = make(period=1_000, trace_len=8)

    def t():
        while True:
            yield os.OSTimeDly(1)

    os.OSTaskCreate(t, 1)
    os.OSStart()
    os.run_until(100_000)
    assert len(os.trace) == 8 and os.OSCtxSwCtr > 100
    assert os.trace[-1].cycle <= hw.now()
    assert all(e.to in ("t", "uC/OS-II Idle") for e in os.trace)


def scenario():
    hw, os = make(period=25_000, cost=CpuCost())
    q = os.OSQCreate(4)
    sem = os.OSSemCreate(0)
    fl = os.OSFlagCreate()

    def isr(k):
        if hw.line:
            hw.ack()
            k.OSTimeTick()
            if k.OSTimeGet() % 3 == 0:
                sem.post()

    os.OSIntHandlerSet(isr)

    def ctrl():
        n = 0
        while True:
            yield os.wait_period()
            n += 1
            yield os.compute(9_000 + 1_000 * (n % 5))
            q.post(n)
            yield fl.post(1 << (n % 3))

    def logger():
        while True:
            msg, err = yield q.pend(timeout=7)
            yield os.compute(2_000)

    def watcher():
        while True:
            yield sem.pend()
            r = yield fl.pend(0b111, OS_FLAG_WAIT_SET_ALL | OS_FLAG_CONSUME, timeout=5)
            yield os.compute(500)

    os.OSTaskCreate(ctrl, 2, period=2)
    os.OSTaskCreate(watcher, 4)
    os.OSTaskCreate(logger, 6)
    os.OSStart()
    for s in range(1, 11):
        os.run_until(s * 100_000)
    return list(os.trace), os.task_stats(), os.report()


def test_determinism_two_runs_identical():
    a, b = scenario(), scenario()
    assert a == b
    assert len(a[0]) > 50 and a[2]["interrupts"] == 39  # the 40th fires at the end cycle


def test_os_services_charge_cost_model():
    cost = CpuCost()
    hw, os = make(period=10**9, cost=cost)
    sem = os.OSSemCreate(0)
    marks = []

    def t():
        marks.append(hw.now())
        yield sem.post()
        marks.append(hw.now())
        yield os.compute(0)
        marks.append(hw.now())
        yield os.OSTimeDly(1)

    os.OSTaskCreate(t, 1)
    os.OSStart()
    os.run_until(10_000)
    assert marks == [cost.os_ctx_sw, cost.os_ctx_sw + cost.os_call, cost.os_ctx_sw + cost.os_call]
    assert os.trace[1] == TraceEntry(cost.os_ctx_sw + 2 * cost.os_call, "t", "uC/OS-II Idle",
                                     "OSTimeDly")


# ------------------------------------------------------------------ errors


def test_priority_errors_are_precise():
    hw, os = make()

    def t():
        yield os.OSTimeDly(1)

    os.OSTaskCreate(t, 5, name="ctl")
    with pytest.raises(OSPrioError, match=r"^priority 5 is already used by task 'ctl'$") as ei:
        os.OSTaskCreate(t, 5)
    assert ei.value.err == OS_ERR_PRIO_EXIST and isinstance(ei.value, ValueError)
    with pytest.raises(OSPrioError, match=re.escape(
            "priority 63 is out of range 0..62 (OS_LOWEST_PRIO=63 is the idle task)")) as ei:
        os.OSTaskCreate(t, 63)
    assert ei.value.err == OS_ERR_PRIO_INVALID
    with pytest.raises(OSPrioError, match=r"^priority -1 is out of range"):
        os.OSTaskCreate(t, -1)
    with pytest.raises(OSPrioError, match=r"^priority must be an int, not 2\.0$"):
        os.OSTaskCreate(t, 2.0)
    with pytest.raises(OSUsageError, match=r"is not a generator function"):
        os.OSTaskCreate(lambda: None, 3)
    with pytest.raises(ValueError, match=r"^ticks must be >= 0 ticks, not -3$"):
        os.OSTimeDly(-3)
    with pytest.raises(ValueError, match=r"^queue size must be an int >= 1, not 0$"):
        os.OSQCreate(0)
    with pytest.raises(ValueError, match=r"^deadline=3 given without a period$"):
        os.OSTaskCreate(t, 7, deadline=3)


def test_pend_from_isr_raises():
    hw, os = make(period=1_000)
    sem = os.OSSemCreate(0, name="s")

    def isr(k):
        hw.ack()
        sem.pend()

    os.OSIntHandlerSet(isr)
    os.OSStart()
    with pytest.raises(OSISRError, match=r"^OSSemPend\(\) on 's' called from an ISR$"):
        os.run_until(5_000)


def test_delay_and_task_create_from_isr_raise():
    hw, os = make(period=1_000)

    def isr(k):
        hw.ack()
        k.OSTimeDly(1)

    os.OSIntHandlerSet(isr)
    os.OSStart()
    with pytest.raises(OSISRError, match=r"^OSTimeDly\(\) called from an ISR$"):
        os.run_until(5_000)


def test_misuse_errors():
    hw, os = make()

    def yields_junk():
        yield 42

    os.OSTaskCreate(yields_junk, 1)
    with pytest.raises(OSUsageError, match=r"^run_until\(\) before OSStart\(\)$"):
        os.run_until(10)
    os.OSStart()
    with pytest.raises(OSUsageError, match=r"^task 'yields_junk' yielded 42, which is not an OS request$"):
        os.run_until(10)

    hw, os = make()

    def forgets():
        os.OSTimeDly(3)
        yield os.compute(1)

    os.OSTaskCreate(forgets, 1)
    os.OSStart()
    with pytest.raises(OSUsageError, match=r"^<OSTimeDly request> was created but never yielded$"):
        os.run_until(10)

    hw, os = make()

    def blocks_in_critical():
        os.OS_ENTER_CRITICAL()
        yield os.OSTimeDly(1)

    os.OSTaskCreate(blocks_in_critical, 1)
    os.OSStart()
    with pytest.raises(OSUsageError, match=r"called OSTimeDly\(\) inside a critical section$"):
        os.run_until(10)
    with pytest.raises(OSUsageError, match=r"^OSStart\(\) called twice$"):
        os.OSStart()

    hw, os = make()
    with pytest.raises(OSUsageError, match=r"without a matching OS_ENTER_CRITICAL"):
        os.OS_EXIT_CRITICAL()

    def aperiodic():
        yield os.wait_period()

    os.OSTaskCreate(aperiodic, 1)
    os.OSStart()
    with pytest.raises(OSUsageError, match=r"^task 'aperiodic' called wait_period\(\) but has no period$"):
        os.run_until(10)


def test_irq_without_handler_and_broken_platform():
    hw = FakeTimerSoPC(100)
    os = Kernel(hw, cost=ZERO)
    os.OSStart()
    with pytest.raises(OSUsageError, match=r"^IRQ line is high but no interrupt handler"):
        os.run_until(1_000)

    class Broken(FakeTimerSoPC):
        def advance(self, cycles):
            return 0

    os = Kernel(Broken(100), cost=ZERO)
    os.OSStart()
    with pytest.raises(PlatformError, match=r"^platform\.advance\(50\) returned 0; expected 1\.\.50$"):
        os.run_until(50)


def test_err_codes_print_as_macro_names():
    assert repr(OS_ERR_Q_FULL) == "OS_ERR_Q_FULL" and OS_ERR_Q_FULL == 30
    assert str(OS_ERR_NONE) == "OS_ERR_NONE" and OS_ERR_NONE == 0
    assert repr(Err(99)) == "Err(99)"


# ------------------------------------------- µC/OS-II V2.9x: a timeout and a post
#
# OSTimeTick readies a task whose pend timed out (OSTCBStatPend = OS_STAT_PEND_TO)
# but leaves it on the event's wait list; the pend call removes it only when
# the task runs (OS_EventTaskRemove / OS_FlagUnlink after OS_Sched). A post
# made before that, e.g. later in the same ISR, finds it on the list and
# readies it with OS_STAT_PEND_OK: the task gets OS_ERR_NONE and the post's
# semaphore count, message or flags (OS_EventTaskRdy / OS_FlagTaskRdy).


def _run(os, until, *tasks):
    """Create the ``(task, prio)`` pairs, start, run to cycle ``until``."""
    for task, prio in tasks:
        os.OSTaskCreate(task, prio)
    os.OSStart()
    os.run_until(until)


def _tick_then_post(hw, os, post):
    """The ISR of firmware/app.py: acknowledge, OSTimeTick, then post."""
    def isr(k):
        if hw.line:
            hw.ack()
            k.OSTimeTick()
            post()
    os.OSIntHandlerSet(isr)


def test_post_in_the_isr_after_the_timeout_tick_reaches_the_waiter():
    hw, os = make(period=10_000)
    sem = os.OSSemCreate(0)
    _tick_then_post(hw, os, lambda: hw.fired == 3 and sem.post())
    got = []

    def t():
        got.append((yield sem.pend(timeout=3)))
        got.append(sem.query())

    _run(os, 50_000, (t, 1))
    assert got == [OS_ERR_NONE, 0]           # the post went to the task, not to the count


def test_pend_with_timeout_one_on_a_semaphore_posted_every_tick():
    hw, os = make(period=10_000)
    sem = os.OSSemCreate(0)
    _tick_then_post(hw, os, sem.post)
    errs = []

    def t():
        while True:
            errs.append((yield sem.pend(timeout=1)))

    _run(os, 100_000, (t, 1))
    assert len(errs) == 9 and set(errs) == {OS_ERR_NONE} and sem.query() == 0


def test_flag_post_after_the_timeout_tick_reaches_the_waiter_and_consumes():
    hw, os = make(period=10_000)
    fl = os.OSFlagCreate(0)
    _tick_then_post(hw, os, lambda: hw.fired == 2 and fl.post(0b100))
    got = []

    def t():
        got.append((yield fl.pend(0b110, OS_FLAG_WAIT_SET_ANY, consume=True, timeout=2)))
        got.append(fl.query())

    _run(os, 50_000, (t, 1))
    assert got == [(0b100, OS_ERR_NONE), 0]


def test_queue_post_after_the_timeout_tick_delivers_the_message():
    hw, os = make(period=10_000)
    q = os.OSQCreate(4)
    _tick_then_post(hw, os, lambda: hw.fired == 1 and q.post("m"))
    got = []

    def t():
        got.append((yield q.pend(timeout=1)))

    _run(os, 30_000, (t, 1))
    assert got == [("m", OS_ERR_NONE)] and len(q) == 0


def test_a_timed_out_task_that_ran_is_off_the_wait_list():
    # once it has run with OS_ERR_TIMEOUT, a later post counts up
    hw, os = make(period=10_000)
    sem = os.OSSemCreate(0)
    got = []

    def t():
        got.append((yield sem.pend(timeout=1)))
        got.append(sem.post())
        got.append(sem.query())
        yield os.OSTimeDly(100)

    _run(os, 30_000, (t, 1))
    assert got == [OS_ERR_TIMEOUT, OS_ERR_NONE, 1] and sem._waiters == []


def test_queue_takes_null_messages():
    # µC/OS-II V2.60 and later: OSQPost(pevent, (void *)0) queues a NULL message;
    # OSMboxPost still refuses one (OS_ERR_POST_NULL_PTR, test_mailbox_semantics)
    hw, os = make()
    q = os.OSQCreate(2)
    got = []

    def t():
        assert q.post(None) == OS_ERR_NONE and len(q) == 1
        got.append((yield q.pend()))
        assert q.post(None) == OS_ERR_NONE
        got.append(q.accept())
        got.append(q.accept())
        yield os.OSTimeDly(10)

    _run(os, 10_000, (t, 1))
    assert got == [(None, OS_ERR_NONE), (None, OS_ERR_NONE), (None, OS_ERR_Q_EMPTY)]


def test_flag_accept_and_pend_test_the_mask_as_ucos():
    # OSFlagAccept returns the flags of the mask that are ready even when the
    # wait is not met (OS_ERR_FLAG_NOT_RDY); a mask of 0 meets an ALL wait at
    # once and never an ANY wait (flags_rdy == flags / flags_rdy != 0)
    hw, os = make(period=10_000)
    fl = os.OSFlagCreate(0b0101)
    got = []

    def t():
        got.append(fl.accept(0b0111, OS_FLAG_WAIT_SET_ALL))
        got.append(fl.accept(0b1010, OS_FLAG_WAIT_SET_ANY))
        got.append(fl.accept(0, OS_FLAG_WAIT_SET_ALL))
        got.append(fl.accept(0, OS_FLAG_WAIT_SET_ANY))
        got.append((yield fl.pend(0, OS_FLAG_WAIT_SET_ALL, timeout=5)))
        got.append(os.OSTimeGet())
        got.append((yield fl.pend(0, OS_FLAG_WAIT_SET_ANY, timeout=5)))
        got.append(os.OSTimeGet())

    _run(os, 100_000, (t, 1))
    assert got == [(0b0101, OS_ERR_FLAG_NOT_RDY), (0, OS_ERR_FLAG_NOT_RDY),
                   (0, OS_ERR_NONE), (0, OS_ERR_FLAG_NOT_RDY),
                   (0, OS_ERR_NONE), 0, (0, OS_ERR_TIMEOUT), 5]


# ------------------------------------------- task management services (µC/OS-II V2.9x)


def test_task_suspend_and_resume():
    # OSTaskSuspend takes a task off the ready list whatever it waits for: its
    # delay still runs out (OSTimeTick) but it runs only after OSTaskResume;
    # the calling task may suspend itself (OS_PRIO_SELF); the idle task, a
    # missing task and a task that is not suspended give their error codes
    hw, os = make(period=10_000)
    log = []

    def hi():
        yield os.OSTimeDly(2)
        log.append(("hi", os.OSTimeGet()))
        yield os.OSTaskSuspend(OS_PRIO_SELF)
        log.append(("hi again", os.OSTimeGet()))
        yield os.OSTimeDly(1000)

    def lo():
        log.append(os.OSTaskSuspend(1))                 # hi is delayed: suspended too
        log.append(os.OSTaskResume(1))
        log.append(os.OSTaskResume(1))                  # not suspended any more
        log.append(os.OSTaskSuspend(1))
        yield os.OSTimeDly(5)                           # hi's delay ends at tick 2 ...
        log.append(("lo", os.OSTimeGet()))
        log.append((yield os.OSTaskResume(1)))          # ... it runs only now (tick 5)
        yield os.OSTimeDly(3)
        log.append(("lo", os.OSTimeGet()))
        log.append((yield os.OSTaskResume(1)))          # hi had suspended itself
        log.extend([os.OSTaskSuspend(os.lowest_prio), os.OSTaskSuspend(9),
                    os.OSTaskResume(9)])
        yield os.OSTimeDly(1000)

    _run(os, 200_000, (hi, 1), (lo, 2))
    assert log == [OS_ERR_NONE, OS_ERR_NONE, OS_ERR_TASK_NOT_SUSPENDED, OS_ERR_NONE,
                   ("lo", 5), ("hi", 5), OS_ERR_NONE, ("lo", 8), ("hi again", 8),
                   OS_ERR_NONE, OS_ERR_TASK_SUSPEND_IDLE, OS_ERR_TASK_SUSPEND_PRIO,
                   OS_ERR_TASK_RESUME_PRIO]


def test_time_dly_resume():
    # OSTimeDlyResume ends a delay at once; a pend with a timeout ends with
    # OS_ERR_TIMEOUT (OSTCBStatPend = OS_STAT_PEND_TO); a task that is not
    # delayed, or pends without a timeout, gives OS_ERR_TIME_NOT_DLY
    hw, os = make(period=10_000)
    sem = os.OSSemCreate(0)
    log = []

    def sleeper():
        yield os.OSTimeDly(100)
        log.append(("woke", os.OSTimeGet()))
        log.append((yield sem.pend(timeout=50)))
        log.append(("pend ended", os.OSTimeGet()))
        log.append((yield sem.pend()))

    def waker():
        yield os.OSTimeDly(3)
        log.append((yield os.OSTimeDlyResume(1)))
        yield os.OSTimeDly(4)
        log.append((yield os.OSTimeDlyResume(1)))
        yield os.OSTimeDly(1)
        log.append(os.OSTimeDlyResume(1))               # pends without a timeout
        log.append(os.OSTimeDlyResume(2))               # itself: running, not delayed
        sem.post()
        yield os.OSTimeDly(1000)

    _run(os, 200_000, (sleeper, 1), (waker, 2))
    # (a yielded OSTimeDlyResume is a scheduling point: the sleeper runs first)
    assert log == [("woke", 3), OS_ERR_NONE, OS_ERR_TIMEOUT, ("pend ended", 7), OS_ERR_NONE,
                   OS_ERR_TIME_NOT_DLY, OS_ERR_TIME_NOT_DLY, OS_ERR_NONE]


def test_sched_lock():
    # while the scheduler is locked the caller keeps the CPU: a post readies a
    # higher task that runs only after the last OSSchedUnlock; interrupts (the
    # tick) are still served; a pend that would block returns
    # OS_ERR_PEND_LOCKED and OSTimeDly returns at once
    hw, os = make(period=10_000)
    sem, other = os.OSSemCreate(0), os.OSSemCreate(0)
    log = []

    def hi():
        log.append(("hi waits", os.OSTimeGet()))
        yield sem.pend()
        log.append(("hi runs", os.OSTimeGet(), os.OSLockNesting))
        yield os.OSTimeDly(1000)

    def lo():
        os.OSSchedLock()
        os.OSSchedLock()
        log.append((yield sem.post()))                  # hi is ready, but locked out
        log.append((yield other.pend(timeout=10)))      # would block: refused
        yield os.OSTimeDly(5)                           # returns at once
        yield os.compute(35_000)                        # ticks 1..3 happen meanwhile
        log.append(("lo", os.OSTimeGet()))
        yield os.OSSchedUnlock()
        log.append(("lo still", os.OSLockNesting))
        yield os.OSSchedUnlock()                        # hi runs here
        log.append(("lo after", os.OSTimeGet()))
        yield os.OSTimeDly(1000)

    _run(os, 100_000, (hi, 1), (lo, 2))
    assert log == [("hi waits", 0), OS_ERR_NONE, OS_ERR_PEND_LOCKED, ("lo", 3),
                   ("lo still", 1), ("hi runs", 3, 0), ("lo after", 3)]
    assert os.OSSchedUnlock() == OS_ERR_NONE and os.OSLockNesting == 0


def test_task_change_prio():
    # OSTaskChangePrio moves a task to a free priority: the scheduler and the
    # wait lists use the new one at once; errors for a priority in use
    # (OS_ERR_PRIO_EXIST), no task (OS_ERR_PRIO), an invalid one
    hw, os = make(period=10_000)
    sem = os.OSSemCreate(0)
    log = []

    def a():                                    # starts at 3, below b
        log.append(("a", (yield sem.pend())))
        yield os.OSTimeDly(1000)

    def b():                                    # at 4
        log.append(("b", (yield sem.pend())))
        yield os.OSTimeDly(1000)

    def boss():
        yield os.OSTimeDly(1)
        log.extend([os.OSTaskChangePrio(3, 4), os.OSTaskChangePrio(9, 12),
                    os.OSTaskChangePrio(3, os.lowest_prio)])
        log.append(os.OSTaskChangePrio(3, 8))   # a now waits below b
        sem.post()                              # the highest waiter: b
        yield os.OSTimeDly(1)
        log.append(os.OSTaskChangePrio(OS_PRIO_SELF, 2))
        yield os.OSTimeDly(1000)

    _run(os, 50_000, (a, 3), (b, 4), (boss, 1))
    assert log == [OS_ERR_PRIO_EXIST, OS_ERR_PRIO, OS_ERR_PRIO_INVALID, OS_ERR_NONE,
                   ("b", OS_ERR_NONE), OS_ERR_NONE]
    assert [(s.name, s.prio) for s in os.task_stats()] == [
        ("boss", 2), ("b", 4), ("a", 8), ("uC/OS-II Idle", os.lowest_prio)]


def test_task_del():
    # OSTaskDel takes a task off the ready and wait lists for good (a post then
    # counts up), a periodic task's releases stop, the caller may delete
    # itself (OS_PRIO_SELF, yielded: it never runs again); the idle task and a
    # missing task give their error codes
    hw, os = make(period=10_000)
    sem = os.OSSemCreate(0)
    log = []

    def waiter():
        yield sem.pend()
        log.append("waiter ran")                # never

    def periodic():
        while True:
            yield os.wait_period()
            log.append(("tick task", os.OSTimeGet()))

    def boss():
        yield os.OSTimeDly(2)
        log.extend([os.OSTaskDel(3), os.OSTaskDel(4), os.OSTaskDel(3), os.OSTaskDel(9),
                    os.OSTaskDel(os.lowest_prio)])
        log.append(sem.post())
        log.append(sem.query())
        yield os.OSTaskDel(OS_PRIO_SELF)
        log.append("boss ran")                  # never

    os.OSTaskCreate(waiter, 3)
    os.OSTaskCreate(periodic, 4, period=1)
    os.OSTaskCreate(boss, 1)
    os.OSStart()
    os.run_until(80_000)
    # (at tick 2 the boss, higher, runs before the periodic task's second job)
    assert log == [("tick task", 1), OS_ERR_NONE, OS_ERR_NONE,
                   OS_ERR_TASK_NOT_EXIST, OS_ERR_TASK_NOT_EXIST, OS_ERR_TASK_DEL_IDLE,
                   OS_ERR_NONE, 1]
    assert {s.name: s.state for s in os.task_stats()} == {
        "boss": "deleted", "waiter": "deleted", "periodic": "deleted",
        "uC/OS-II Idle": "ready"}
    assert sem._waiters == [] and os.OSTaskCreate(waiter, 3) == OS_ERR_NONE
