"""A cooperative, deterministic model of MicroC/OS-II on simulated cycles.

Tasks are Python generators that ``yield`` OS-call requests; the kernel runs
them on a :class:`Platform` (the co-simulated SoPC) whose time is an integer
count of FPGA clock cycles. CPU time is charged explicitly
(``yield os.compute(n)``) and OS services charge their own cost from the
:class:`~firmware.cost.CpuCost` table. The tick comes only from the hardware
interval timer: the application's interrupt handler calls
:meth:`Kernel.OSTimeTick`.

Scheduling follows uC/OS-II: one task per priority (0 highest), the highest
ready task runs, and a switch happens only at an OS call, a post, or an ISR
exit. Nothing here reads the wall clock or iterates a set or a hash, so a run
is a pure function of its inputs. See ``docs/rtos.md``.

Two kinds of kernel service
---------------------------
*Blocking* services return a request object that the task must ``yield``;
the kernel executes it and sends the result back::

    err = yield sem.pend(timeout=10)
    msg, err = yield q.pend()
    yield os.OSTimeDly(5)
    yield os.compute(meter.take())
    yield os.wait_period()

*Non-blocking* services (posts, accepts, :meth:`Kernel.OSTimeTick`,
critical sections) act immediately, charge their cycles synchronously (with
interrupts masked, like the real critical sections) and return an
:class:`Err` code. They can be called from tasks and from the ISR. Yielding
the returned :class:`Err` (``err = yield sem.post()``) makes the call a
scheduling point, so a higher-priority task made ready by the post runs
before the next statement of the poster, as in uC/OS-II. Without the
``yield`` the switch happens at the poster's next OS call.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from types import GeneratorType
from typing import Any, Callable, Iterator, NamedTuple, Protocol, runtime_checkable

from .cost import NIOS2F_FPH2_50MHZ, CpuCost

__all__ = [
    "Platform", "Kernel", "Err", "TraceEntry", "TaskStats", "DeadlineMiss",
    "Semaphore", "Mailbox", "Queue", "FlagGroup", "Mutex",
    "UCOSError", "OSPrioError", "OSISRError", "OSUsageError", "PlatformError",
    "OS_LOWEST_PRIO",
    "OS_FLAG_WAIT_CLR_ALL", "OS_FLAG_WAIT_CLR_ANY", "OS_FLAG_WAIT_SET_ALL",
    "OS_FLAG_WAIT_SET_ANY", "OS_FLAG_CONSUME", "OS_FLAG_CLR", "OS_FLAG_SET",
]


# --------------------------------------------------------------------------
# Platform


@runtime_checkable
class Platform(Protocol):
    """What the kernel needs from the co-simulated hardware.

    ``now()``
        Current cycle (integer, monotonic).
    ``advance(cycles)``
        Let the hardware run up to ``cycles`` cycles with no CPU bus traffic.
        Returns the number actually advanced: ``cycles`` unless the SoPC's
        IRQ output line is (or becomes) high, in which case it returns as
        soon as the line is high, having advanced at least 1 cycle when
        ``cycles >= 1``. ``advance(0)`` returns 0.
    ``irq()``
        Level of the SoPC's single IRQ output line at ``now()``.
    ``clock_hz``
        Clock frequency (for reports; the kernel itself counts cycles).

    Optional: ``advance_masked(cycles) -> int`` advancing exactly ``cycles``
    without stopping on the IRQ line. If the platform has it, the kernel uses
    it for interrupt-masked stretches (OS services, ISR bodies, critical
    sections); otherwise it loops on ``advance``, which with the line high
    moves one cycle per call.
    """

    clock_hz: int

    def now(self) -> int: ...
    def advance(self, cycles: int) -> int: ...
    def irq(self) -> bool: ...


# --------------------------------------------------------------------------
# Error codes (ucos_ii.h V2.86+ numbering)


class Err(int):
    """A uC/OS-II error code; an ``int`` that prints as its macro name."""

    _names: dict[int, str] = {}

    def __repr__(self) -> str:
        return self._names.get(int(self), f"Err({int(self)})")

    __str__ = __repr__


def _err(name: str, value: int) -> Err:
    e = Err(value)
    Err._names[value] = name
    return e


OS_ERR_NONE = _err("OS_ERR_NONE", 0)
OS_ERR_EVENT_TYPE = _err("OS_ERR_EVENT_TYPE", 1)
OS_ERR_PEND_ISR = _err("OS_ERR_PEND_ISR", 2)
OS_ERR_POST_NULL_PTR = _err("OS_ERR_POST_NULL_PTR", 3)
OS_ERR_INVALID_OPT = _err("OS_ERR_INVALID_OPT", 7)
OS_ERR_TIMEOUT = _err("OS_ERR_TIMEOUT", 10)
OS_ERR_PEND_LOCKED = _err("OS_ERR_PEND_LOCKED", 13)
OS_ERR_CREATE_ISR = _err("OS_ERR_CREATE_ISR", 16)
OS_ERR_MBOX_FULL = _err("OS_ERR_MBOX_FULL", 20)
OS_ERR_Q_FULL = _err("OS_ERR_Q_FULL", 30)
OS_ERR_Q_EMPTY = _err("OS_ERR_Q_EMPTY", 31)
OS_ERR_PRIO_EXIST = _err("OS_ERR_PRIO_EXIST", 40)
OS_ERR_PRIO = _err("OS_ERR_PRIO", 41)
OS_ERR_PRIO_INVALID = _err("OS_ERR_PRIO_INVALID", 42)
OS_ERR_TASK_DEL = _err("OS_ERR_TASK_DEL", 61)
OS_ERR_TASK_DEL_IDLE = _err("OS_ERR_TASK_DEL_IDLE", 62)
OS_ERR_TASK_DEL_ISR = _err("OS_ERR_TASK_DEL_ISR", 64)
OS_ERR_TASK_NOT_EXIST = _err("OS_ERR_TASK_NOT_EXIST", 67)
OS_ERR_TASK_NOT_SUSPENDED = _err("OS_ERR_TASK_NOT_SUSPENDED", 68)
OS_ERR_TASK_RESUME_PRIO = _err("OS_ERR_TASK_RESUME_PRIO", 70)
OS_ERR_TASK_SUSPEND_IDLE = _err("OS_ERR_TASK_SUSPEND_IDLE", 71)
OS_ERR_TASK_SUSPEND_PRIO = _err("OS_ERR_TASK_SUSPEND_PRIO", 72)
OS_ERR_TIME_NOT_DLY = _err("OS_ERR_TIME_NOT_DLY", 80)
OS_ERR_SEM_OVF = _err("OS_ERR_SEM_OVF", 51)
OS_ERR_NOT_MUTEX_OWNER = _err("OS_ERR_NOT_MUTEX_OWNER", 100)
OS_ERR_FLAG_WAIT_TYPE = _err("OS_ERR_FLAG_WAIT_TYPE", 111)
OS_ERR_FLAG_NOT_RDY = _err("OS_ERR_FLAG_NOT_RDY", 112)
OS_ERR_FLAG_INVALID_OPT = _err("OS_ERR_FLAG_INVALID_OPT", 113)

__all__ += [n for n in list(globals()) if n.startswith("OS_ERR_")]

OS_LOWEST_PRIO = 63
#: ``OS_PRIO_SELF``: the calling task, for OSTaskSuspend
OS_PRIO_SELF = 0xFF
_LOCK_MAX = 255  # OSLockNesting is an INT8U

OS_FLAG_WAIT_CLR_ALL = 0
OS_FLAG_WAIT_CLR_ANY = 1
OS_FLAG_WAIT_SET_ALL = 2
OS_FLAG_WAIT_SET_ANY = 3
OS_FLAG_CONSUME = 0x80
OS_FLAG_CLR = 0
OS_FLAG_SET = 1
_FLAGS_MASK = 0xFFFF_FFFF  # OS_FLAGS_NBITS = 32

_SEM_MAX = 0xFFFF  # INT16U counter


# --------------------------------------------------------------------------
# Exceptions (programming errors; run-time conditions are Err return codes)


class UCOSError(RuntimeError):
    """Base class of kernel usage errors; ``err`` is the matching uC/OS-II code."""

    def __init__(self, message: str, err: Err | None = None) -> None:
        super().__init__(message)
        self.err = err


class OSPrioError(UCOSError, ValueError):
    """Invalid or duplicate priority."""


class OSISRError(UCOSError):
    """A service that may block (or create a task) was called from an ISR."""


class OSUsageError(UCOSError):
    """Any other misuse of the kernel API."""


class PlatformError(UCOSError):
    """The platform broke the :class:`Platform` contract."""


# --------------------------------------------------------------------------
# Records


class TraceEntry(NamedTuple):
    """One task switch: at ``cycle``, from task ``frm`` to task ``to``.

    ``reason`` is ``"start"``, ``"isr"`` (switch at ISR exit), ``"post"`` (a
    post readied a higher-priority task), ``"exit"`` (the task returned), or
    the name of the blocking call (``"OSTimeDly"``, ``"OSSemPend"``,
    ``"OSQPend"``, ``"OSMboxPend"``, ``"OSFlagPend"``, ``"OSMutexPend"``,
    ``"wait_period"``) or ``"prio"`` (priority change by a mutex).
    """

    cycle: int
    frm: str | None
    to: str
    reason: str


class DeadlineMiss(NamedTuple):
    """A job of a periodic task that was unfinished at its deadline tick."""

    cycle: int
    task: str
    job: int          # index of the job (0 = first release)
    release_cycle: int
    deadline_tick: int


@dataclass(frozen=True)
class TaskStats:
    """Snapshot of one task's statistics (cycles are CPU cycles)."""

    name: str
    prio: int
    state: str
    runs: int                   # times switched in
    cycles: int                 # CPU time, incl. its OS calls and bus accesses
    jobs: int                   # completed periodic jobs
    releases: int               # periodic releases seen
    deadline_misses: int
    worst_response: int | None  # cycles, release -> completion
    last_response: int | None


# --------------------------------------------------------------------------
# Requests (yielded by tasks)


class _Req:
    __slots__ = ("name",)
    blocking = True

    def __repr__(self) -> str:
        return f"<{self.name} request>"


class _Compute(_Req):
    __slots__ = ("cycles",)
    blocking = False

    def __init__(self, cycles: int) -> None:
        self.name = "compute"
        self.cycles = cycles


class _Delay(_Req):
    __slots__ = ("ticks",)

    def __init__(self, ticks: int) -> None:
        self.name = "OSTimeDly"
        self.ticks = ticks


class _Period(_Req):
    __slots__ = ()

    def __init__(self) -> None:
        self.name = "wait_period"


class _Pend(_Req):
    __slots__ = ("event", "timeout", "args")

    def __init__(self, name: str, event: "_Event", timeout: int, args: tuple = ()) -> None:
        self.name = name
        self.event = event
        self.timeout = timeout
        self.args = args


# --------------------------------------------------------------------------
# Task control block

_READY, _DELAYED, _PEND, _PERIOD, _DELETED = "ready", "delayed", "pend", "period-wait", "deleted"


class _TCB:
    def __init__(self, kernel: "Kernel", prio: int, name: str, gen: Iterator | None,
                 period: int | None, deadline: int | None, stk_size: int | None) -> None:
        self.prio = prio
        self.base_prio = prio
        self.name = name
        self.gen = gen
        self.state = _READY
        self.send: Any = None
        self.compute_left = 0
        self.dly = 0
        self.pend_on: _Event | None = None
        self.pend_args: tuple = ()
        self.suspended = False      # OS_STAT_SUSPEND: off the ready list whatever its state
        self.crit = 0
        self.stk_size = stk_size
        # statistics
        self.runs = 0
        self.cycles = 0
        # periodic
        self.period = period
        self.deadline = deadline
        self.next_release = (kernel.OSTime + period) if period else None
        self.releases = 0
        self.jobs = 0
        self.job_active = False
        self.job_missed = False
        self.job_index = -1
        self.job_release_cycle = 0
        self.job_deadline_tick = 0
        self.backlog: deque[tuple[int, int]] = deque()
        self.misses = 0
        self.worst_response: int | None = None
        self.last_response: int | None = None

    def __repr__(self) -> str:
        return f"<task {self.name!r} prio={self.prio} {self.state}>"


# --------------------------------------------------------------------------
# Events


class _Event:
    kind = "event"

    def __init__(self, kernel: "Kernel", name: str) -> None:
        self._k = kernel
        self.name = name
        self._waiters: list[_TCB] = []

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r}>"

    def _pend_req(self, call: str, timeout: int, args: tuple = ()) -> _Pend:
        k = self._k
        if k.OSIntNesting:
            raise OSISRError(f"{call}() on {self.name!r} called from an ISR", OS_ERR_PEND_ISR)
        if timeout.__class__ is not int or timeout < 0:
            timeout = _ticks("timeout", timeout)
        return k._new_req(_Pend(call, self, timeout, args))

    def _highest_waiter(self) -> _TCB | None:
        w = self._waiters
        if len(w) < 2:                     # the usual case: one task waits, or none
            return w[0] if w else None
        return min(w, key=lambda t: t.prio)

    # subclass hooks
    def _try(self, t: _TCB, args: tuple) -> tuple[bool, Any]:  # pragma: no cover
        raise NotImplementedError

    def _fail(self, err: Err) -> Any:
        """What a pend that ends with ``err`` (a timeout, a locked scheduler) returns."""
        return err


class Semaphore(_Event):
    """Counting semaphore (``OSSemCreate``)."""

    kind = "sem"

    def __init__(self, kernel: "Kernel", count: int, name: str) -> None:
        super().__init__(kernel, name)
        self.count = count

    def pend(self, timeout: int = 0) -> _Pend:
        """``OSSemPend``: yield it; returns ``OS_ERR_NONE`` or ``OS_ERR_TIMEOUT``.

        ``timeout`` in ticks, 0 = wait forever.
        """
        return self._pend_req("OSSemPend", timeout)

    def _try(self, t: _TCB, args: tuple) -> tuple[bool, Any]:
        if self.count > 0:
            self.count -= 1
            return True, OS_ERR_NONE
        return False, None

    def post(self) -> Err:
        """``OSSemPost``: ready the highest waiter or count up."""
        k = self._k
        k._charge(k._os_call)
        w = self._highest_waiter()
        if w is not None:
            k._wake(w, OS_ERR_NONE)
            return OS_ERR_NONE
        if self.count >= _SEM_MAX:
            return OS_ERR_SEM_OVF
        self.count += 1
        return OS_ERR_NONE

    def accept(self) -> int:
        """``OSSemAccept``: the count before decrement (0 = not available)."""
        k = self._k
        k._charge(k._os_call)
        c = self.count
        if c > 0:
            self.count -= 1
        return c

    def query(self) -> int:
        return self.count


class Mailbox(_Event):
    """One-message mailbox (``OSMboxCreate``)."""

    kind = "mbox"

    def __init__(self, kernel: "Kernel", msg: Any, name: str) -> None:
        super().__init__(kernel, name)
        self.msg = msg

    def pend(self, timeout: int = 0) -> _Pend:
        """``OSMboxPend``: yield it; returns ``(msg, err)``."""
        return self._pend_req("OSMboxPend", timeout)

    def _try(self, t: _TCB, args: tuple) -> tuple[bool, Any]:
        if self.msg is not None:
            m, self.msg = self.msg, None
            return True, (m, OS_ERR_NONE)
        return False, None

    def _fail(self, err: Err) -> Any:
        return (None, err)

    def post(self, msg: Any) -> Err:
        """``OSMboxPost``: ``OS_ERR_MBOX_FULL`` if a message is already there."""
        k = self._k
        k._charge(k._os_call)
        if msg is None:
            return OS_ERR_POST_NULL_PTR
        w = self._highest_waiter()
        if w is not None:
            k._wake(w, (msg, OS_ERR_NONE))
            return OS_ERR_NONE
        if self.msg is not None:
            return OS_ERR_MBOX_FULL
        self.msg = msg
        return OS_ERR_NONE

    def accept(self) -> Any:
        """``OSMboxAccept``: the message, or ``None``."""
        k = self._k
        k._charge(k._os_call)
        m, self.msg = self.msg, None
        return m


class Queue(_Event):
    """Fixed-size message queue (``OSQCreate``)."""

    kind = "q"

    def __init__(self, kernel: "Kernel", size: int, name: str) -> None:
        super().__init__(kernel, name)
        self.size = size
        self._msgs: deque[Any] = deque()

    def pend(self, timeout: int = 0) -> _Pend:
        """``OSQPend``: yield it; returns ``(msg, err)``."""
        return self._pend_req("OSQPend", timeout)

    def _try(self, t: _TCB, args: tuple) -> tuple[bool, Any]:
        if self._msgs:
            return True, (self._msgs.popleft(), OS_ERR_NONE)
        return False, None

    def _fail(self, err: Err) -> Any:
        return (None, err)

    def _post(self, msg: Any, front: bool) -> Err:
        # µC/OS-II has queued NULL messages since V2.60 (a mailbox still refuses them)
        k = self._k
        k._charge(k._os_call)
        w = self._highest_waiter()
        if w is not None:
            k._wake(w, (msg, OS_ERR_NONE))
            return OS_ERR_NONE
        if len(self._msgs) >= self.size:
            return OS_ERR_Q_FULL
        if front:
            self._msgs.appendleft(msg)
        else:
            self._msgs.append(msg)
        return OS_ERR_NONE

    def post(self, msg: Any) -> Err:
        """``OSQPost`` (FIFO): ``OS_ERR_Q_FULL`` when full."""
        return self._post(msg, False)

    def post_front(self, msg: Any) -> Err:
        """``OSQPostFront`` (LIFO)."""
        return self._post(msg, True)

    def accept(self) -> tuple[Any, Err]:
        """``OSQAccept``: ``(msg, OS_ERR_NONE)`` or ``(None, OS_ERR_Q_EMPTY)``."""
        k = self._k
        k._charge(k._os_call)
        if self._msgs:
            return self._msgs.popleft(), OS_ERR_NONE
        return None, OS_ERR_Q_EMPTY

    def flush(self) -> Err:
        """``OSQFlush``."""
        self._msgs.clear()
        return OS_ERR_NONE

    def __len__(self) -> int:
        return len(self._msgs)


class FlagGroup(_Event):
    """Event-flag group (``OSFlagCreate``), 32 flags."""

    kind = "flag"

    def __init__(self, kernel: "Kernel", flags: int, name: str) -> None:
        super().__init__(kernel, name)
        self.flags = flags

    @staticmethod
    def _check(flags: int, wait_type: int) -> tuple[int, int, bool]:
        if isinstance(flags, bool) or not isinstance(flags, int) or not 0 <= flags <= _FLAGS_MASK:
            raise ValueError(f"flags must be an int in 0..0x{_FLAGS_MASK:X}, not {flags!r}")
        if isinstance(wait_type, bool) or not isinstance(wait_type, int):
            raise ValueError(f"invalid wait_type {wait_type!r}")
        consume = bool(wait_type & OS_FLAG_CONSUME)
        wt = wait_type & ~OS_FLAG_CONSUME
        if wt not in (OS_FLAG_WAIT_CLR_ALL, OS_FLAG_WAIT_CLR_ANY,
                      OS_FLAG_WAIT_SET_ALL, OS_FLAG_WAIT_SET_ANY):
            raise ValueError(f"invalid wait_type {wait_type!r} (OS_ERR_FLAG_WAIT_TYPE)")
        return flags, wt, consume

    def _match(self, flags: int, wt: int) -> tuple[bool, int]:
        """``(satisfied, flags_rdy)``: the flags of ``flags`` set (or clear, for
        the CLR types) now, and whether the wait is met: all of them for the ALL
        types (so a mask of 0 is met at once), any for the ANY types (a mask of
        0 never is), as OSFlagPend and OSFlagAccept test it."""
        if wt in (OS_FLAG_WAIT_SET_ALL, OS_FLAG_WAIT_SET_ANY):
            rdy = self.flags & flags
        else:
            rdy = ~self.flags & flags & _FLAGS_MASK
        if wt in (OS_FLAG_WAIT_SET_ALL, OS_FLAG_WAIT_CLR_ALL):
            return rdy == flags, rdy
        return rdy != 0, rdy

    def _consume(self, rdy: int, wt: int) -> None:
        if wt in (OS_FLAG_WAIT_SET_ALL, OS_FLAG_WAIT_SET_ANY):
            self.flags &= ~rdy & _FLAGS_MASK
        else:
            self.flags |= rdy

    def pend(self, flags: int, wait_type: int = OS_FLAG_WAIT_SET_ANY, *,
             consume: bool = False, timeout: int = 0) -> _Pend:
        """``OSFlagPend``: yield it; returns ``(flags_ready, err)``.

        ``wait_type`` is one of ``OS_FLAG_WAIT_{SET,CLR}_{ALL,ANY}``, optionally
        ``| OS_FLAG_CONSUME`` (or pass ``consume=True``).
        """
        flags, wt, c = self._check(flags, wait_type)
        return self._pend_req("OSFlagPend", timeout, (flags, wt, c or consume))

    def _try(self, t: _TCB, args: tuple) -> tuple[bool, Any]:
        flags, wt, consume = args
        ok, rdy = self._match(flags, wt)
        if ok:
            if consume:
                self._consume(rdy, wt)
            return True, (rdy, OS_ERR_NONE)
        return False, None

    def _fail(self, err: Err) -> Any:
        return (0, err)

    def accept(self, flags: int, wait_type: int = OS_FLAG_WAIT_SET_ANY, *,
               consume: bool = False) -> tuple[int, Err]:
        """``OSFlagAccept``: ``(flags_ready, OS_ERR_NONE | OS_ERR_FLAG_NOT_RDY)``;
        when the wait is not met, the flags of the mask that are ready (some of
        an ALL wait's; 0 for an ANY wait), as µC/OS-II returns them."""
        flags, wt, c = self._check(flags, wait_type)
        k = self._k
        k._charge(k._os_call)
        ok, res = self._try(None, (flags, wt, c or consume))  # type: ignore[arg-type]
        return res if ok else (self._match(flags, wt)[1], OS_ERR_FLAG_NOT_RDY)

    def post(self, flags: int, opt: int = OS_FLAG_SET) -> Err:
        """``OSFlagPost``: set or clear ``flags``, then ready satisfied waiters.

        Waiters are examined in priority order (highest first); a consuming
        waiter's consumption is applied before the next waiter is examined.
        """
        if isinstance(flags, bool) or not isinstance(flags, int) or not 0 <= flags <= _FLAGS_MASK:
            raise ValueError(f"flags must be an int in 0..0x{_FLAGS_MASK:X}, not {flags!r}")
        if opt not in (OS_FLAG_SET, OS_FLAG_CLR):
            raise ValueError(f"invalid opt {opt!r}: use OS_FLAG_SET or OS_FLAG_CLR "
                             "(OS_ERR_FLAG_INVALID_OPT)")
        k = self._k
        k._charge(k._os_call + k._cost.os_flag_per_waiter * len(self._waiters))
        if opt == OS_FLAG_SET:
            self.flags |= flags
        else:
            self.flags &= ~flags & _FLAGS_MASK
        for w in sorted(self._waiters, key=lambda t: t.prio):
            ok, res = self._try(w, w.pend_args)
            if ok:
                k._wake(w, res)
        return OS_ERR_NONE

    def query(self) -> int:
        return self.flags


class Mutex(_Event):
    """Mutual-exclusion semaphore with a priority-inheritance priority (PIP).

    As in uC/OS-II, the mutex reserves priority ``pip`` (no task may use it).
    When a task of higher priority than the owner pends, the owner is raised
    to ``pip`` until it posts. ``pip`` must be higher (numerically lower)
    than every task that uses the mutex; if a pender is already above
    ``pip`` no raise happens (documented limitation, like uC/OS-II).
    """

    kind = "mutex"

    def __init__(self, kernel: "Kernel", pip: int, name: str) -> None:
        super().__init__(kernel, name)
        self.pip = pip
        self.owner: _TCB | None = None

    def pend(self, timeout: int = 0) -> _Pend:
        """``OSMutexPend``: yield it; returns ``OS_ERR_NONE`` or ``OS_ERR_TIMEOUT``."""
        return self._pend_req("OSMutexPend", timeout)

    def _try(self, t: _TCB, args: tuple) -> tuple[bool, Any]:
        if self.owner is None:
            self.owner = t
            return True, OS_ERR_NONE
        if self.owner is t:
            raise OSUsageError(f"task {t.name!r} pends on mutex {self.name!r} it already owns")
        o = self.owner
        if t.prio < o.prio and self.pip < o.prio:
            self._k._set_prio(o, self.pip)
        return False, None

    def post(self) -> Err:
        """``OSMutexPost``: only the owner may post."""
        k = self._k
        k._charge(k._os_call)
        cur = k._cur
        if k.OSIntNesting:
            raise OSISRError(f"OSMutexPost() on {self.name!r} called from an ISR",
                             OS_ERR_PEND_ISR)
        if self.owner is not cur:
            return OS_ERR_NOT_MUTEX_OWNER
        if cur.prio != cur.base_prio:
            k._set_prio(cur, cur.base_prio)
        w = self._highest_waiter()
        self.owner = w
        if w is not None:
            k._wake(w, OS_ERR_NONE)
        return OS_ERR_NONE

    def accept(self) -> bool:
        """``OSMutexAccept``: True if acquired."""
        k = self._k
        k._charge(k._os_call)
        if self.owner is None and not k.OSIntNesting:
            self.owner = k._cur
            return True
        return False


# --------------------------------------------------------------------------
# Validation helpers


def _ticks(name: str, v: object) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ValueError(f"{name} must be an int number of ticks, not {v!r}")
    if v < 0:
        raise ValueError(f"{name} must be >= 0 ticks, not {v!r}")
    return v


def _cycles(name: str, v: object) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        try:
            import numpy as _np  # numpy ints from cost arithmetic
            if isinstance(v, _np.integer):
                return _cycles(name, int(v))
        except ImportError:  # pragma: no cover
            pass
        raise ValueError(f"{name} must be an int number of cycles, not {v!r}")
    if v < 0:
        raise ValueError(f"{name} must be >= 0 cycles, not {v!r}")
    return v


_ISR = "ISR"
_OS = "OS"
_tuple_new = tuple.__new__


# --------------------------------------------------------------------------
# Kernel


class Kernel:
    """MicroC/OS-II model running on a :class:`Platform`.

    Parameters
    ----------
    platform : Platform
        The hardware: time, advance, IRQ line.
    cost : CpuCost
        Cycle table for OS services (default Nios II/f, 50 MHz).
    isr : callable, optional
        Top-level interrupt handler, see :meth:`OSIntHandlerSet`.
    ticks_per_sec : int
        ``OS_TICKS_PER_SEC``; must match the hardware timer period. Used by
        :meth:`OSTimeDlyHMSM` and for the statistics window.
    lowest_prio : int
        ``OS_LOWEST_PRIO``; the idle task runs there.
    stat_ticks : int, optional
        Window of :attr:`OSCPUUsage` in ticks (default ``ticks_per_sec // 10``,
        like ``OSTaskStat``).
    trace_len : int
        Size of the task-switch ring buffer :attr:`trace`.
    miss_log_len : int
        Size of the ring buffer :attr:`deadline_misses`.
    """

    def __init__(self, platform: Platform, *, cost: CpuCost = NIOS2F_FPH2_50MHZ,
                 isr: Callable[["Kernel"], Any] | None = None, ticks_per_sec: int = 1000,
                 lowest_prio: int = OS_LOWEST_PRIO, stat_ticks: int | None = None,
                 trace_len: int = 4096, miss_log_len: int = 1024) -> None:
        for meth in ("now", "advance", "irq"):
            if not callable(getattr(platform, meth, None)):
                raise TypeError(f"platform {platform!r} has no {meth}() method")
        if not isinstance(cost, CpuCost):
            raise TypeError(f"cost must be a CpuCost, not {cost!r}")
        if isinstance(ticks_per_sec, bool) or not isinstance(ticks_per_sec, int) or ticks_per_sec <= 0:
            raise ValueError(f"ticks_per_sec must be a positive int, not {ticks_per_sec!r}")
        if isinstance(lowest_prio, bool) or not isinstance(lowest_prio, int) or not 1 <= lowest_prio <= 254:
            raise ValueError(f"lowest_prio must be an int in 1..254, not {lowest_prio!r}")
        if stat_ticks is None:
            stat_ticks = max(1, ticks_per_sec // 10)
        if isinstance(stat_ticks, bool) or not isinstance(stat_ticks, int) or stat_ticks <= 0:
            raise ValueError(f"stat_ticks must be a positive int, not {stat_ticks!r}")
        for n, v in (("trace_len", trace_len), ("miss_log_len", miss_log_len)):
            if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                raise ValueError(f"{n} must be a positive int, not {v!r}")
        self.platform = platform
        masked = getattr(platform, "advance_masked", None)
        self._advance_masked = masked if callable(masked) else None
        self._cost = cost
        self._os_call = cost.os_call
        self.ticks_per_sec = ticks_per_sec
        self.lowest_prio = lowest_prio
        self.stat_ticks = stat_ticks
        self._handler: Callable[["Kernel"], Any] | None = None
        if isr is not None:
            self.OSIntHandlerSet(isr)

        self.OSTime = 0
        self.OSIntNesting = 0
        self.OSRunning = False
        self.OSCtxSwCtr = 0
        self.OSIntCtr = 0
        self.OSLockNesting = 0
        self.OSCPUUsage: float | None = None  # percent, last full window

        self.trace: deque[TraceEntry] = deque(maxlen=trace_len)
        self.deadline_misses: deque[DeadlineMiss] = deque(maxlen=miss_log_len)
        self.deadline_miss_count = 0

        self._prio: dict[int, _TCB | Mutex] = {}
        self._tcbs: list[_TCB] = []          # sorted by base priority (fixed order)
        self._deleted: list[_TCB] = []       # tasks that returned or were deleted (statistics)
        self._events: list[_Event] = []
        self._cur: _TCB | None = None
        self._crit = 0
        self._why = "sched"
        self._from_isr = False
        self._outstanding: _Req | None = None
        self._in_run = False
        #: who runs the kernel instead of run_until (firmware/c/image.py), or None
        self._driver: str | None = None

        # time accounting
        self._owner: object = _OS
        self._mark = platform.now()
        self._start_cycle = self._mark
        self.isr_cycles = 0
        self.os_cycles = 0
        self._win_start = self._mark
        self._win_idle = 0

        # The ready list as uC/OS-II keeps it (OSRdyTbl): bit p is set while the task
        # running at priority p (its base priority, or a mutex's PIP) is ready, so the
        # highest ready task is the lowest set bit; _hi caches it, updated whenever
        # the ready set or a priority changes. The idle task is always ready.
        self._idle = _TCB(self, lowest_prio, "uC/OS-II Idle", None, None, None, None)
        self._prio[lowest_prio] = self._idle
        self._tcbs.append(self._idle)
        self._at: dict[int, _TCB] = {lowest_prio: self._idle}   # current priority -> task
        self._rdy = 1 << lowest_prio
        self._hi = self._idle
        self._tick_cost = cost.os_time_tick + cost.os_time_tick_per_task

    @property
    def cost(self) -> CpuCost:
        """The cycle table (fixed for the kernel's life: its charges are priced once)."""
        return self._cost

    # ------------------------------------------------------------- set-up

    def OSIntHandlerSet(self, handler: Callable[["Kernel"], Any]) -> None:
        """Register the application's top-level interrupt handler.

        ``handler(kernel)`` is called, between OSIntEnter and OSIntExit,
        whenever the IRQ line is high and interrupts are enabled. It reads
        the interrupt controller over the bus, dispatches, clears the
        source, and may call the non-blocking services (posts,
        :meth:`OSTimeTick`...). If it is a generator function, it may also
        ``yield kernel.compute(n)`` to charge its own CPU time; blocking
        services raise :class:`OSISRError`.
        """
        if not callable(handler):
            raise TypeError(f"interrupt handler must be callable, not {handler!r}")
        self._handler = handler

    def OSTaskCreate(self, task: Callable[..., Iterator] | Iterator, prio: int, *,
                     name: str | None = None, args: tuple = (), period: int | None = None,
                     deadline: int | None = None, stk_size: int | None = None) -> Err:
        """Create a task at priority ``prio`` (0 = highest).

        ``task`` is a generator function (called as ``task(*args)``) or a
        generator. ``period`` (ticks) makes the task periodic: it must call
        ``yield os.wait_period()`` to end each job and wait for the next
        release (first release at ``OSTime + period``). ``deadline`` (ticks,
        default = ``period``) is relative to the release. ``stk_size`` is
        recorded only.
        """
        if self.OSIntNesting:
            raise OSISRError("OSTaskCreate() called from an ISR", OS_ERR_CREATE_ISR)
        if isinstance(prio, bool) or not isinstance(prio, int):
            raise OSPrioError(f"priority must be an int, not {prio!r}", OS_ERR_PRIO_INVALID)
        if not 0 <= prio < self.lowest_prio:
            raise OSPrioError(f"priority {prio!r} is out of range 0..{self.lowest_prio - 1} "
                              f"(OS_LOWEST_PRIO={self.lowest_prio} is the idle task)",
                              OS_ERR_PRIO_INVALID)
        if prio in self._prio:
            owner = self._prio[prio]
            what = (f"task {owner.name!r}" if isinstance(owner, _TCB)
                    else f"mutex {owner.name!r} as its PIP")
            raise OSPrioError(f"priority {prio} is already used by {what}", OS_ERR_PRIO_EXIST)
        if isinstance(task, GeneratorType):
            if args:
                raise OSUsageError("args given with a generator object; pass the generator "
                                   "function instead")
            gen = task
            default_name = task.__name__
        elif callable(task):
            gen = task(*args)
            if not isinstance(gen, GeneratorType):
                raise OSUsageError(f"task {getattr(task, '__name__', task)!r} is not a generator "
                                   f"function (it returned {gen!r})")
            default_name = getattr(task, "__name__", f"task{prio}")
        else:
            raise OSUsageError(f"task must be a generator function or generator, not {task!r}")
        if period is not None:
            period = _ticks("period", period)
            if period == 0:
                raise ValueError("period must be >= 1 tick, not 0")
            deadline = period if deadline is None else _ticks("deadline", deadline)
            if deadline == 0:
                raise ValueError("deadline must be >= 1 tick, not 0")
        elif deadline is not None:
            raise ValueError(f"deadline={deadline!r} given without a period")
        t = _TCB(self, prio, name if name is not None else default_name, gen,
                 period, deadline, stk_size)
        self._prio[prio] = t
        self._tcbs.append(t)
        self._at[prio] = t
        self._make_ready(t, None)
        self._task_list_changed()
        if self.OSRunning:
            self._charge(self._cost.os_call)
            self._why = "post"
        return OS_ERR_NONE

    def OSSemCreate(self, cnt: int = 0, *, name: str | None = None) -> Semaphore:
        if isinstance(cnt, bool) or not isinstance(cnt, int) or not 0 <= cnt <= _SEM_MAX:
            raise ValueError(f"semaphore count must be an int in 0..{_SEM_MAX}, not {cnt!r}")
        return self._add_event(Semaphore(self, cnt, name or f"sem{len(self._events)}"))

    def OSMboxCreate(self, msg: Any = None, *, name: str | None = None) -> Mailbox:
        return self._add_event(Mailbox(self, msg, name or f"mbox{len(self._events)}"))

    def OSQCreate(self, size: int, *, name: str | None = None) -> Queue:
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise ValueError(f"queue size must be an int >= 1, not {size!r}")
        return self._add_event(Queue(self, size, name or f"q{len(self._events)}"))

    def OSFlagCreate(self, flags: int = 0, *, name: str | None = None) -> FlagGroup:
        if isinstance(flags, bool) or not isinstance(flags, int) or not 0 <= flags <= _FLAGS_MASK:
            raise ValueError(f"flags must be an int in 0..0x{_FLAGS_MASK:X}, not {flags!r}")
        return self._add_event(FlagGroup(self, flags, name or f"flag{len(self._events)}"))

    def OSMutexCreate(self, pip: int, *, name: str | None = None) -> Mutex:
        if isinstance(pip, bool) or not isinstance(pip, int) or not 0 <= pip < self.lowest_prio:
            raise OSPrioError(f"mutex PIP {pip!r} is out of range 0..{self.lowest_prio - 1}",
                              OS_ERR_PRIO_INVALID)
        if pip in self._prio:
            owner = self._prio[pip]
            raise OSPrioError(f"mutex PIP {pip} is already used by {owner.name!r}",
                              OS_ERR_PRIO_EXIST)
        m = Mutex(self, pip, name or f"mutex{len(self._events)}")
        self._prio[pip] = m
        return self._add_event(m)

    def _add_event(self, e):
        self._events.append(e)
        return e

    # uC/OS-II-named aliases of the event methods
    @staticmethod
    def OSSemPend(sem: Semaphore, timeout: int = 0) -> _Pend: return sem.pend(timeout)
    @staticmethod
    def OSSemPost(sem: Semaphore) -> Err: return sem.post()
    @staticmethod
    def OSSemAccept(sem: Semaphore) -> int: return sem.accept()
    @staticmethod
    def OSMboxPend(mbox: Mailbox, timeout: int = 0) -> _Pend: return mbox.pend(timeout)
    @staticmethod
    def OSMboxPost(mbox: Mailbox, msg: Any) -> Err: return mbox.post(msg)
    @staticmethod
    def OSMboxAccept(mbox: Mailbox) -> Any: return mbox.accept()
    @staticmethod
    def OSQPend(q: Queue, timeout: int = 0) -> _Pend: return q.pend(timeout)
    @staticmethod
    def OSQPost(q: Queue, msg: Any) -> Err: return q.post(msg)
    @staticmethod
    def OSQPostFront(q: Queue, msg: Any) -> Err: return q.post_front(msg)
    @staticmethod
    def OSQAccept(q: Queue) -> tuple[Any, Err]: return q.accept()
    @staticmethod
    def OSFlagPend(grp: FlagGroup, flags: int, wait_type: int = OS_FLAG_WAIT_SET_ANY,
                   timeout: int = 0) -> _Pend:
        return grp.pend(flags, wait_type, timeout=timeout)
    @staticmethod
    def OSFlagPost(grp: FlagGroup, flags: int, opt: int = OS_FLAG_SET) -> Err:
        return grp.post(flags, opt)
    @staticmethod
    def OSFlagAccept(grp: FlagGroup, flags: int, wait_type: int = OS_FLAG_WAIT_SET_ANY):
        return grp.accept(flags, wait_type)
    @staticmethod
    def OSMutexPend(m: Mutex, timeout: int = 0) -> _Pend: return m.pend(timeout)
    @staticmethod
    def OSMutexPost(m: Mutex) -> Err: return m.post()

    # ---------------------------------------------------- task-side requests

    def _new_req(self, req: _Req) -> _Req:
        if self._outstanding is not None:
            bad, self._outstanding = self._outstanding, None
            raise OSUsageError(f"{bad!r} was created but never yielded")
        self._outstanding = req
        return req

    def compute(self, cycles: int) -> _Compute:
        """Charge ``cycles`` of CPU time (yield it). Interruptible by the ISR."""
        if cycles.__class__ is not int or cycles < 0:
            cycles = _cycles("cycles", cycles)
        if self._outstanding is not None:
            return self._new_req(_Compute(cycles))     # raises: the last one was not yielded
        req = self._outstanding = _Compute(cycles)
        return req

    def OSTimeDly(self, ticks: int) -> _Delay:
        """Delay the calling task ``ticks`` ticks (yield it). 0 returns at once."""
        if self.OSIntNesting:
            raise OSISRError("OSTimeDly() called from an ISR")
        return self._new_req(_Delay(_ticks("ticks", ticks)))

    time_dly = OSTimeDly

    def OSTimeDlyHMSM(self, hours: int = 0, minutes: int = 0, seconds: int = 0,
                      ms: int = 0) -> _Delay:
        """Delay by wall-clock units converted with ``ticks_per_sec`` (rounded)."""
        for n, v in (("hours", hours), ("minutes", minutes), ("seconds", seconds), ("ms", ms)):
            _ticks(n, v)
        total_ms = ((hours * 60 + minutes) * 60 + seconds) * 1000 + ms
        return self.OSTimeDly((total_ms * self.ticks_per_sec + 500) // 1000)

    def wait_period(self) -> _Period:
        """End the current job of a periodic task and wait for its next release."""
        if self.OSIntNesting:
            raise OSISRError("wait_period() called from an ISR")
        return self._new_req(_Period())

    # ------------------------------------------------ task management

    def _task_prio(self, prio: object) -> bool:
        """Whether ``prio`` is a priority a task may have (0 .. OS_LOWEST_PRIO - 1)."""
        return not isinstance(prio, bool) and isinstance(prio, int) and 0 <= prio < self.lowest_prio

    def _task_of(self, prio: object, missing: Err, reserved: Err, *,
                 self_ok: bool = True) -> "_TCB | Err":
        """The task at priority ``prio`` (``OS_PRIO_SELF``: the caller, if
        ``self_ok``), or the error code a service returns instead:
        ``OS_ERR_PRIO_INVALID``, ``missing`` (no task there) or ``reserved`` (a
        mutex's reserved priority)."""
        if self_ok and prio == OS_PRIO_SELF:
            return missing if self._cur is None else self._cur
        if not self._task_prio(prio):
            return OS_ERR_PRIO_INVALID
        t = self._at.get(prio)
        if t is None:
            t = self._prio.get(prio)
        if t is None:
            return missing
        return t if isinstance(t, _TCB) else reserved

    def OSTaskSuspend(self, prio: int = OS_PRIO_SELF) -> Err:
        """``OSTaskSuspend``: take the task at ``prio`` (``OS_PRIO_SELF``: the
        caller) off the ready list until :meth:`OSTaskResume`, whatever it waits
        for meanwhile (a delay or pend still runs out; the task is then ready
        but stays suspended). ``yield`` it to suspend the caller at once."""
        self._charge(self._os_call)
        if prio == OS_PRIO_SELF and self._cur is None:
            raise OSUsageError("OSTaskSuspend(OS_PRIO_SELF) before OSStart()")
        if prio == self.lowest_prio:
            return OS_ERR_TASK_SUSPEND_IDLE
        t = self._task_of(prio, OS_ERR_TASK_SUSPEND_PRIO, OS_ERR_TASK_NOT_EXIST)
        if t.__class__ is Err:
            return t
        if t is self._idle:
            return OS_ERR_TASK_SUSPEND_IDLE
        if not t.suspended:
            t.suspended = True
            if t.state == _READY:
                self._rdy &= ~(1 << t.prio)
                if t is self._hi:
                    self._rescan()
            self._why = "OSTaskSuspend"
        return OS_ERR_NONE

    def OSTaskResume(self, prio: int) -> Err:
        """``OSTaskResume``: undo :meth:`OSTaskSuspend`; the task is ready again
        if it no longer waits for anything. A scheduling point when yielded."""
        self._charge(self._os_call)
        t = self._task_of(prio, OS_ERR_TASK_RESUME_PRIO, OS_ERR_TASK_NOT_EXIST, self_ok=False)
        if t.__class__ is Err:
            return t
        if not t.suspended:
            return OS_ERR_TASK_NOT_SUSPENDED
        t.suspended = False
        if t.state == _READY:
            self._make_ready(t, t.send)
            if not self.OSIntNesting:
                self._why = "OSTaskResume"
        return OS_ERR_NONE

    def OSTimeDlyResume(self, prio: int) -> Err:
        """``OSTimeDlyResume``: end the delay (or the pend timeout) of the task at
        ``prio`` now. A delayed task returns from OSTimeDly; a task pending with
        a timeout gets ``OS_ERR_TIMEOUT`` (uC/OS-II V2.9x), and a post before it
        runs still reaches it."""
        self._charge(self._os_call)
        t = self._task_of(prio, OS_ERR_TASK_NOT_EXIST, OS_ERR_TASK_NOT_EXIST, self_ok=False)
        if t.__class__ is Err:
            return t
        if not t.dly:
            return OS_ERR_TIME_NOT_DLY
        t.dly = 0
        if t.state == _PEND:
            self._make_ready(t, t.pend_on._fail(OS_ERR_TIMEOUT))
        else:
            self._make_ready(t, OS_ERR_NONE)
        if not self.OSIntNesting:
            self._why = "OSTimeDlyResume"
        return OS_ERR_NONE

    def OSTaskChangePrio(self, oldprio: int, newprio: int) -> Err:
        """``OSTaskChangePrio``: move the task at ``oldprio`` (``OS_PRIO_SELF``: the
        caller) to the free priority ``newprio``, in the ready list, the wait
        lists and the tick's order. A task that runs at a mutex's PIP keeps it
        until it posts the mutex, then drops to ``newprio``."""
        self._charge(self._os_call)
        if not self._task_prio(newprio) or (oldprio != OS_PRIO_SELF
                                             and not self._task_prio(oldprio)):
            return OS_ERR_PRIO_INVALID
        if newprio in self._prio:
            return OS_ERR_PRIO_EXIST
        t = self._task_of(oldprio, OS_ERR_PRIO, OS_ERR_TASK_NOT_EXIST)
        if t.__class__ is Err:
            return t
        del self._prio[t.base_prio]
        self._prio[newprio] = t
        inherited = t.prio != t.base_prio
        t.base_prio = newprio
        if not inherited:
            self._set_prio(t, newprio)
        self._task_list_changed()
        return OS_ERR_NONE

    def OSTaskDel(self, prio: int) -> Err:
        """``OSTaskDel``: delete the task at ``prio`` (``OS_PRIO_SELF``: the caller,
        which must yield the call and never runs again): off the ready and wait
        lists, its delay and periodic releases ended. A mutex it owns stays
        owned, as in uC/OS-II (delete only tasks that hold none)."""
        if self.OSIntNesting:
            return OS_ERR_TASK_DEL_ISR
        self._charge(self._os_call)
        if prio == self.lowest_prio:
            return OS_ERR_TASK_DEL_IDLE
        t = self._task_of(prio, OS_ERR_TASK_NOT_EXIST, OS_ERR_TASK_DEL)
        if t.__class__ is Err:
            return t
        self._kill(t)
        if t is not self._cur and t.gen is not None:
            t.gen.close()                   # the caller's generator closes when it leaves
        return OS_ERR_NONE

    def OSSchedLock(self) -> Err:
        """``OSSchedLock``: no task switch until the matching :meth:`OSSchedUnlock`
        (nestable to 255); interrupts are still served, and the ISR returns to
        the locked task. A pend that would block returns ``OS_ERR_PEND_LOCKED``,
        OSTimeDly returns at once. No effect from an ISR or before OSStart."""
        if self.OSRunning and not self.OSIntNesting and self.OSLockNesting < _LOCK_MAX:
            self._charge(self._os_call)
            self.OSLockNesting += 1
        return OS_ERR_NONE

    def OSSchedUnlock(self) -> Err:
        """``OSSchedUnlock``: the last one lets the highest ready task run (yield it)."""
        if self.OSRunning and not self.OSIntNesting and self.OSLockNesting:
            self._charge(self._os_call)
            self.OSLockNesting -= 1
            if not self.OSLockNesting:
                self._why = "OSSchedUnlock"
        return OS_ERR_NONE

    # ------------------------------------------------ non-blocking services

    def OSTimeGet(self) -> int:
        return self.OSTime

    def OSTimeSet(self, ticks: int) -> None:
        self.OSTime = _ticks("ticks", ticks)

    def OS_ENTER_CRITICAL(self) -> None:
        """Disable interrupts (nestable, like ``OS_CRITICAL_METHOD 3``)."""
        self._charge(self._cost.os_critical)
        self._crit += 1

    def OS_EXIT_CRITICAL(self) -> None:
        if self._crit == 0:
            raise OSUsageError("OS_EXIT_CRITICAL() without a matching OS_ENTER_CRITICAL()")
        self._charge(self._cost.wrctl)
        self._crit -= 1

    @property
    def interrupts_enabled(self) -> bool:
        return self._crit == 0 and self.OSIntNesting == 0

    def OSTimeTick(self) -> None:
        """Process one tick: delays, pend timeouts, periodic releases, statistics.

        Called by the application's ISR when the interval timer fires.
        """
        self._charge(self._tick_cost)
        self.OSTime += 1
        now = self.platform.now()
        tick = self.OSTime
        for t in self._tcbs:  # fixed order: base priority
            if t.dly:
                t.dly -= 1
                if t.dly == 0:
                    if t.state == _DELAYED:
                        self._make_ready(t, OS_ERR_NONE)
                    elif t.state == _PEND:
                        # readied with the timeout status, but on the event's
                        # wait list until it runs (µC/OS-II's pend removes it
                        # then): a post before that reaches it, OS_ERR_NONE
                        self._make_ready(t, t.pend_on._fail(OS_ERR_TIMEOUT))
            if t.period:
                if t.job_active and not t.job_missed and tick >= t.job_deadline_tick:
                    self._miss(t, now)
                if tick == t.next_release:
                    t.next_release += t.period
                    t.releases += 1
                    if t.state == _PERIOD:
                        self._start_job(t, now, tick)
                        self._make_ready(t, OS_ERR_NONE)
                    else:
                        t.backlog.append((now, tick))
        if tick % self.stat_ticks == 0:
            self._flush()
            span = now - self._win_start
            if span > 0:
                idle = self._idle.cycles - self._win_idle
                self.OSCPUUsage = 100.0 * (1.0 - idle / span)
            self._win_start = now
            self._win_idle = self._idle.cycles

    # ----------------------------------------------------- running the OS

    def OSStart(self) -> None:
        """Start multitasking; then drive it with :meth:`run_until`."""
        if self.OSRunning:
            raise OSUsageError("OSStart() called twice")
        self.OSRunning = True
        self._flush()
        self._owner = _OS
        self._start_cycle = self._win_start = self.platform.now()
        self._win_idle = self._idle.cycles
        self._why = "start"

    def run_until(self, cycle: int) -> int:
        """Run the firmware until platform time reaches ``cycle``; returns ``now()``.

        May overshoot by the length of one uninterruptible stretch (an OS
        service, a bus access, an ISR). Call repeatedly to run in slices.
        """
        if not self.OSRunning:
            raise OSUsageError("run_until() before OSStart()")
        if self._in_run:
            raise OSUsageError("run_until() called re-entrantly (from a task or the ISR)")
        if self._driver is not None:
            raise OSUsageError(f"run_until(): this kernel is run by {self._driver}")
        end = _cycles("cycle", cycle)
        p = self.platform
        now, irq, idle = p.now, p.irq, self._idle
        self._in_run = True
        try:
            # ``c`` is the current cycle: read back after anything that may make bus
            # transfers (ISR, task code), counted on after an advance (which moves
            # time by exactly what it returns) and a charge (exactly what it charged)
            c = now()
            while c < end:
                if self._crit == 0 and irq():
                    c = self._interrupt(c)
                    continue
                t = self._hi                                # the highest ready task
                if t is not self._cur:
                    cur = self._cur
                    if not self.OSLockNesting or cur is None or cur.state == _DELETED:
                        c = self._switch(t, c)
                        continue
                    t = cur                     # OSSchedLock: the caller keeps the CPU
                if t is idle:
                    if self._owner is not t:
                        self._set_owner(t, c)
                    c += self._adv(end - c)
                elif t.compute_left:
                    if self._owner is not t:
                        self._set_owner(t, c)
                    n = t.compute_left
                    if self._crit:
                        self._charge(n)
                        t.compute_left = 0
                        c += n
                    else:
                        got = self._adv(n if n < end - c else end - c)
                        t.compute_left = n - got
                        c += got
                else:
                    self._step(t, c)
                    c = now()
        except BaseException:
            self._in_run = False
            self._flush()
            raise
        # ``c`` is exact here (the loop keeps it so): no platform call needed
        self._in_run = False
        self._flush(c)
        return c

    # -------------------------------------------------------- internals

    def _highest_ready(self) -> _TCB:
        return self._hi

    def _rescan(self) -> None:
        r = self._rdy
        self._hi = self._at[(r & -r).bit_length() - 1]

    def _make_ready(self, t: _TCB, send: Any) -> None:
        t.state = _READY
        t.send = send
        if t.suspended:                 # ready once it is resumed (OSTaskResume)
            return
        self._rdy |= 1 << t.prio
        if t.prio < self._hi.prio:
            self._hi = t

    def _block(self, t: _TCB, state: str) -> None:
        t.state = state
        self._rdy &= ~(1 << t.prio)
        if t is self._hi:
            self._rescan()

    def _set_owner(self, owner: object, now: int | None = None) -> None:
        """Give the CPU time from now on to ``owner`` (``now``: the current cycle,
        when the caller has just read it)."""
        if owner is self._owner:
            return
        self._flush(now)
        self._owner = owner

    def _flush(self, now: int | None = None) -> None:
        if now is None:
            now = self.platform.now()
        d = now - self._mark
        if d:
            o = self._owner
            if o.__class__ is _TCB:
                o.cycles += d
            elif o is _ISR:
                self.isr_cycles += d
            else:
                self.os_cycles += d
        self._mark = now

    def _adv(self, n: int) -> int:
        """Consume 1..``n`` cycles (``n`` >= 1), stopping early when the IRQ line is high."""
        got = self.platform.advance(n)
        if got.__class__ is not int or not 1 <= got <= n:
            raise PlatformError(f"platform.advance({n}) returned {got!r}; expected 1..{n}")
        return got

    def _charge(self, n: int) -> None:
        """Consume ``n`` cycles with interrupts masked (OS service, ISR body)."""
        if n > 0 and self._advance_masked is not None:
            got = self._advance_masked(n)
            if got != n:
                raise PlatformError(f"platform.advance_masked({n}) returned {got!r}; "
                                    f"expected {n}")
            return
        while n > 0:
            n -= self._adv(n)

    def _switch(self, nxt: _TCB, now: int | None = None) -> int:
        """Switch to ``nxt`` (``now``: the current cycle, if the caller knows it);
        returns the cycle after the switch."""
        prev = self._cur
        reason = "isr" if self._from_isr else self._why
        if prev is None:
            reason = "start"
        elif prev.state == _DELETED:
            reason = "exit"
            prev.gen.close()                # OSTaskDel(OS_PRIO_SELF): it never runs again
        if now is None:
            now = self.platform.now()
        # tuple.__new__ builds the same TraceEntry without the Python-level __new__
        self.trace.append(_tuple_new(TraceEntry, (now, prev.name if prev else None,
                                                  nxt.name, reason)))
        if self._owner is not _OS:
            self._flush(now)
            self._owner = _OS
        n = self._cost.os_int_ctx_sw if self._from_isr else self._cost.os_ctx_sw
        if n > 0:
            self._charge(n)            # exactly n cycles, or PlatformError
            now += n
        self._from_isr = False
        self._why = "sched"
        if prev is not None:
            prev.crit = self._crit
        self._crit = nxt.crit
        self._cur = nxt
        nxt.runs += 1
        self.OSCtxSwCtr += 1
        self._flush(now)
        self._owner = nxt
        return now

    def _step(self, t: _TCB, now: int | None = None) -> None:
        if self._owner is not t:
            self._set_owner(t, now)
        if t.pend_on is not None:         # its pend timed out: off the wait list now
            self._unlist(t)
        val, t.send = t.send, None
        try:
            req = t.gen.send(val)
        except StopIteration:
            self._outstanding = None
            self._kill(t)
            return
        if req is self._outstanding and req is not None:
            # the usual requests, checked as below in fewer tests
            cls = req.__class__
            if cls is _Compute:
                self._outstanding = None
                t.compute_left = req.cycles
                return
            if cls is _Pend and not self._crit:
                self._outstanding = None
                self._pend(t, req)
                return
        if isinstance(req, _Req):
            if req is not self._outstanding:
                self._outstanding = None
                raise OSUsageError(f"task {t.name!r} yielded {req!r}, which was not the "
                                   "last request created")
            self._outstanding = None
        elif self._outstanding is not None:
            bad, self._outstanding = self._outstanding, None
            raise OSUsageError(f"{bad!r} was created but never yielded (task {t.name!r})")
        if isinstance(req, Err):
            t.send = req  # scheduling point after a non-blocking call
            return
        if not isinstance(req, _Req):
            raise OSUsageError(f"task {t.name!r} yielded {req!r}, which is not an OS request")
        if isinstance(req, _Compute):
            t.compute_left = req.cycles
            return
        if self._crit:
            raise OSUsageError(f"task {t.name!r} called {req.name}() inside a critical section")
        if isinstance(req, _Delay):
            self._charge(self._cost.os_call)
            if req.ticks and not self.OSLockNesting:    # locked: OSTimeDly returns at once
                self._block(t, _DELAYED)
                t.dly = req.ticks
                self._why = "OSTimeDly"
            else:
                t.send = OS_ERR_NONE
        elif isinstance(req, _Period):
            if self.OSLockNesting:
                raise OSUsageError(f"task {t.name!r} called wait_period() with the scheduler "
                                   "locked (OSSchedLock)")
            self._period_wait(t)
        else:
            self._pend(t, req)

    def _pend(self, t: _TCB, req: _Pend) -> None:
        self._charge(self._cost.os_call)
        ev = req.event
        ok, res = ev._try(t, req.args)
        if ok:
            t.send = res
            return
        if self.OSLockNesting:          # uC/OS-II: a pend cannot block a locked scheduler
            t.send = ev._fail(OS_ERR_PEND_LOCKED)
            return
        self._block(t, _PEND)
        t.pend_on = ev
        t.pend_args = req.args
        t.dly = req.timeout
        ev._waiters.append(t)
        self._why = req.name

    def _unlist(self, t: _TCB) -> None:
        t.pend_on._waiters.remove(t)
        t.pend_on = None
        t.pend_args = ()

    def _wake(self, t: _TCB, result: Any) -> None:
        self._unlist(t)
        t.dly = 0
        self._make_ready(t, result)
        if not self.OSIntNesting:
            self._why = "post"

    def _set_prio(self, t: _TCB, prio: int) -> None:
        old = t.prio
        if self._at.get(old) is t:
            del self._at[old]
        self._at[prio] = t
        if t.state == _READY:
            self._rdy = (self._rdy & ~(1 << old)) | (1 << prio)
        t.prio = prio
        self._rescan()
        self._why = "prio"

    def _task_list_changed(self) -> None:
        # OSTimeTick walks the live tasks in base-priority order, at a cost per task
        self._tcbs.sort(key=lambda x: x.base_prio)
        self._tick_cost = (self._cost.os_time_tick
                           + self._cost.os_time_tick_per_task * len(self._tcbs))

    def _kill(self, t: _TCB) -> None:
        if t.pend_on is not None:
            self._unlist(t)
        t.dly = 0
        t.suspended = False
        self._block(t, _DELETED)
        if self._at.get(t.prio) is t:
            del self._at[t.prio]
        if self._prio.get(t.base_prio) is t:
            del self._prio[t.base_prio]
        self._tcbs.remove(t)
        self._deleted.append(t)
        self._task_list_changed()
        self._why = "exit"

    def _start_job(self, t: _TCB, cycle: int, tick: int) -> None:
        t.job_active = True
        t.job_missed = False
        t.job_index += 1
        t.job_release_cycle = cycle
        t.job_deadline_tick = tick + t.deadline

    def _miss(self, t: _TCB, cycle: int) -> None:
        t.job_missed = True
        t.misses += 1
        self.deadline_miss_count += 1
        self.deadline_misses.append(DeadlineMiss(cycle, t.name, t.job_index,
                                                 t.job_release_cycle, t.job_deadline_tick))

    def _period_wait(self, t: _TCB) -> None:
        if not t.period:
            raise OSUsageError(f"task {t.name!r} called wait_period() but has no period")
        self._charge(self._cost.os_call)
        now = self.platform.now()
        if t.job_active:
            resp = now - t.job_release_cycle
            t.jobs += 1
            t.last_response = resp
            if t.worst_response is None or resp > t.worst_response:
                t.worst_response = resp
            if not t.job_missed and self.OSTime >= t.job_deadline_tick:
                self._miss(t, now)
            t.job_active = False
        if t.backlog:
            cycle, tick = t.backlog.popleft()
            self._start_job(t, cycle, tick)
            t.send = OS_ERR_NONE
        else:
            self._block(t, _PERIOD)
            self._why = "wait_period"

    def _interrupt(self, now: int | None = None) -> int:
        """Take the interrupt (``now``: the current cycle, if the caller knows it);
        returns the cycle after the ISR exit."""
        if self._handler is None:
            raise OSUsageError("IRQ line is high but no interrupt handler is registered "
                               "(OSIntHandlerSet)")
        self._set_owner(_ISR, now)
        saved_crit, self._crit = self._crit, 0
        self.OSIntNesting += 1
        self.OSIntCtr += 1
        self._charge(self._cost.os_int_enter)
        res = self._handler(self)
        if res.__class__ is GeneratorType:
            val = None
            while True:
                try:
                    req = res.send(val)
                except StopIteration:
                    break
                if isinstance(req, _Req) and req is self._outstanding:
                    self._outstanding = None
                if isinstance(req, _Compute):
                    self._charge(req.cycles)
                    val = None
                elif isinstance(req, Err):
                    val = req
                else:
                    raise OSISRError(f"ISR yielded {req!r}; only compute() and "
                                     "non-blocking services are allowed")
        if self._outstanding is not None:
            bad, self._outstanding = self._outstanding, None
            raise OSUsageError(f"{bad!r} was created in the ISR but never yielded")
        if self._crit:
            raise OSUsageError("ISR returned inside a critical section")
        self._charge(self._cost.os_int_exit)
        self.OSIntNesting -= 1
        self._crit = saved_crit
        if self._cur is not None and self._hi is not self._cur and not self.OSLockNesting:
            self._from_isr = True
        now = self.platform.now()
        self._set_owner(self._cur if self._cur is not None else _OS, now)
        return now

    # ----------------------------------------------------- statistics

    def cpu_usage(self) -> float:
        """CPU usage in percent since :meth:`OSStart` (100 - idle share)."""
        self._flush()
        span = self.platform.now() - self._start_cycle
        if span <= 0:
            return 0.0
        return 100.0 * (1.0 - self._idle.cycles / span)

    def task_stats(self) -> list[TaskStats]:
        """Per-task statistics, in priority order (idle task last)."""
        self._flush()
        return [TaskStats(t.name, t.base_prio, t.state, t.runs, t.cycles, t.jobs, t.releases,
                          t.misses, t.worst_response, t.last_response)
                for t in sorted(self._tcbs + self._deleted, key=lambda x: x.base_prio)]

    def report(self) -> dict[str, Any]:
        """JSON-ready summary for run metrics."""
        return {
            "cycles": self.platform.now() - self._start_cycle,
            "os_time": self.OSTime,
            "cpu_usage_pct": self.cpu_usage(),
            "cpu_usage_window_pct": self.OSCPUUsage,
            "ctx_switches": self.OSCtxSwCtr,
            "interrupts": self.OSIntCtr,
            "isr_cycles": self.isr_cycles,
            "os_cycles": self.os_cycles,
            "deadline_misses": self.deadline_miss_count,
            "tasks": [s.__dict__.copy() for s in self.task_stats()],
        }
