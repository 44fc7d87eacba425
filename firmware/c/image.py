"""The firmware image: the co-simulated firmware's running in C (``image.c``).

:class:`firmware.app.App` on :class:`firmware.rtos.Kernel` is the firmware's
readable model; between two control periods it costs the co-simulation some
250 Python calls. ``image.c`` is its compiled form for the plain
configuration (no supervision, no PC link, the ``"delta"`` velocity, the
law and its reference in C, three to eight QEP channels, three DAC
channels): the ISR, the control, supervisor and telemetry tasks, their
drivers' bus accesses and the kernel's scheduling, charged the same cycles
in the same order. It calls the co-simulation engine through its
``omnifw_platform`` table (``platform.h``), not through Python.

How it is used (:func:`cosim.run.run_case_cosim` does it)::

    app.main()                          # start-up in Python: drivers, tasks, OSStart
    img = FirmwareImage(app, side)      # or why_not(app, side) says why it cannot
    cycles = img.run(start, period, k0, k1, xs)   # the runner's periods k0..k1-1
    img.close()                         # the App and the Kernel hold the state now

Every parameter is taken from the Python objects (the cost table, the
drivers' precomputed addresses, fields and cycle charges, the App's
priorities and settings), by name (``omnifw_image_int_names``); after each
:meth:`FirmwareImage.run` the image's state is written back into the App, its
odometry, the HAL and the Kernel, so that ``App.telemetry()``,
``App.report()`` and ``Kernel.report()`` are the Python's own code. What is
written back is what they and the App's logs read (counters, task states and
statistics, the switch trace, the telemetry ring, the odometry's state); the
records still in the telemetry queue, the events' wait lists and the tasks'
resume points stay in the image. The Kernel refuses
:meth:`~firmware.rtos.Kernel.run_until` once an image runs it.

The Python firmware stays the golden model: tests/test_image.py runs both on
the same cases and compares every bus transfer, IRQ, DAC latch and telemetry
array, and the stored reference runs (tests/reference.py) hold either.
"""

from __future__ import annotations

import ctypes
import math
from collections import deque

import numpy as np

from firmware import app as _app
from firmware import kinematics
from firmware import rtos as _rtos
from firmware.hal import BusError

from . import CController, COdometry, CPoseRate, CVelocityEstimator, library

__all__ = ["FirmwareImage", "ImageError", "why_not"]

_LL = ctypes.c_longlong
_P, _I = ctypes.c_void_p, ctypes.c_int
_LLp, _Dp = ctypes.POINTER(_LL), ctypes.POINTER(ctypes.c_double)
_Up = ctypes.POINTER(ctypes.c_uint)
_LOG_RECORDS, _LOG_TRACE, _LOG_CONTROL, _LOG_OVERRUN, _LOG_QEP, _LOG_PERR = range(6)
_tuple_new = tuple.__new__


def _trace_entry(values) -> _rtos.TraceEntry:
    return _tuple_new(_rtos.TraceEntry, values)

_ERR_PLATFORM, _ERR_BUS, _ERR_BAD = 1, 2, 3
#: control periods per call of the image, the App and the Kernel brought up to
#: date after each (its telemetry ring holds one call's records): 1 s at 1 kHz,
#: some 50 ms of wall time
RUN_PERIODS = 1000
#: the image's tasks in its order (image.c T_*); the idle task last
_TASKS = ("control", "supervisor", "telemetry")


class ImageError(RuntimeError):
    """The image refused a value or the platform broke a rule (the message says which)."""


def _image_lib():
    """The C library with the image's functions declared, loaded a second time
    as a :class:`ctypes.PyDLL` (the GIL held while the image runs: a Python
    backend behind the engine may be called back)."""
    lib = library()
    global _pylib
    if _pylib is None:
        d = ctypes.PyDLL(lib._name)
        S = ctypes.c_char_p
        sig = {
            "omnifw_image_int_names": (S, ()),
            "omnifw_image_real_names": (S, ()),
            "omnifw_image_counter_names": (S, ()),
            "omnifw_image_reason_names": (S, ()),
            "omnifw_image_record_len": (_I, ()),
            "omnifw_image_new": (_P, (_P, _LLp, _I, _Dp, _I, _Up, _Up, _Up, _Up,
                                      ctypes.POINTER(ctypes.c_float), _I, _P, _P, _P, _P)),
            "omnifw_image_free": (None, (_P,)),
            "omnifw_image_run": (_I, (_P, _LL, _LL, _LL, _LL, _LLp, _Dp, _I, _LLp)),
            "omnifw_image_error": (S, (_P, _LLp)),
            "omnifw_image_counters": (None, (_P, _LLp, _Dp)),
            "omnifw_image_tasks": (None, (_P, _LLp)),
            "omnifw_image_log": (_LL, (_P, _I, _LL, _P, _LL, _LLp)),
            "omnifw_image_last_record": (_I, (_P, _Dp)),
            "omnifw_image_qep_counts": (None, (_P, _LLp, _LLp)),
            "omnifw_image_dead_reckoning": (None, (_P, _Dp)),
        }
        for name, (res, args) in sig.items():
            f = getattr(d, name)
            f.restype, f.argtypes = res, args
        _pylib = d
    return _pylib


_pylib = None


def _names(fn) -> list[str]:
    return [n for n in fn().decode().split(";") if n]


def why_not(app, side) -> str | None:
    """Why ``app`` (started, not yet run) cannot run as the image on ``side``,
    or None when it can."""
    c = app.cfg
    k = app.os
    if not hasattr(side, "platform_table"):
        return f"the platform {type(side).__name__} has no omnifw_platform table"
    if not isinstance(app.ctrl, CController) or app.ctrl.reference_in != "c":
        return "the law or its reference is not the C build's"
    if app.code != "c" or not isinstance(app.odo, COdometry) or \
            not isinstance(app.vel, CVelocityEstimator) or not isinstance(app._pose_rate, CPoseRate):
        return "the dead reckoning is not the C build's"
    if c.supervise:
        return "supervise is on (the fault reactions run in Python)"
    if app.link is not None:
        return "the PC link runs in Python"
    if c.velocity != "delta":
        return f"velocity {c.velocity!r} (the image has the 'delta' estimate only)"
    if app.job_cycles is None:
        return "the job is charged its op counts, not its measured cycles"
    if not 3 <= app.qep.channels <= 8 or app.dac.channels != 3:
        return f"{app.qep.channels} QEP and {app.dac.channels} DAC channels (3..8 and 3)"
    if len(app.qep.flag_names) > 16:
        return "more than 16 QEP flags"
    tasks = [t.name for t in k._tcbs]
    if tasks != list(_TASKS) + [k._idle.name] or k._deleted:
        return f"tasks {tasks}, expected the App's {list(_TASKS)} and the idle task"
    if not k.OSRunning or k._cur is not None or k.OSTime or k.OSLockNesting or k._crit or \
            k.OSCtxSwCtr or k.OSIntCtr or k._win_idle or k._owner is not _rtos._OS or \
            any(t.runs or t.cycles or t.period or t.suspended for t in k._tcbs):
        return "the kernel is not freshly started"
    if app.sem.count or app.events.flags or len(app.tq) or app.tq.size < 1:
        return "the App's kernel objects are not fresh"
    return None


class FirmwareImage:
    """``app`` (after :meth:`firmware.app.App.main`) run by ``image.c`` on
    ``side`` (a :class:`cosim._engine.Engine`); :func:`why_not` must be None."""

    def __init__(self, app, side):
        why = why_not(app, side)
        if why is not None:
            raise ImageError(f"the firmware image cannot run this App: {why}")
        self.lib = lib = _image_lib()
        self.app, self.side, self.kernel = app, side, app.os
        ints, reals = self._params(app)
        self._int_names = _names(lib.omnifw_image_int_names)
        self._real_names = _names(lib.omnifw_image_real_names)
        for want, got, what in ((self._int_names, ints, "integer"),
                                (self._real_names, reals, "real")):
            if sorted(want) != sorted(got):
                raise ImageError(f"the image's {what} parameters {sorted(set(want) ^ set(got))} "
                                 f"are not both in image.c and image.py")
        q, d = app.qep, app.dac
        self.nch = n = q.channels
        U = ctypes.c_uint
        snap = (U * (3 * n))(*q._snap_addrs)
        flags = (U * n)(*(r.flags.address for r in q.regs.ch))
        perr = (U * n)(*(r.perr_count.address for r in q.regs.ch))
        dac = (U * 4)(*d._send_addrs)
        odo = app.odo._cp
        self._keep = (snap, flags, perr, dac)
        self.rec_len = lib.omnifw_image_record_len()
        if self.rec_len != sum(w for _, w in _app.TELEMETRY_FIELDS):
            raise ImageError(f"image.c's record has {self.rec_len} values, TELEMETRY_FIELDS "
                             f"{sum(w for _, w in _app.TELEMETRY_FIELDS)}")
        self.p = lib.omnifw_image_new(
            side.platform_table(),
            (_LL * len(ints))(*(ints[k] for k in self._int_names)), len(ints),
            (ctypes.c_double * len(reals))(*(reals[k] for k in self._real_names)), len(reals),
            snap, flags, perr, dac, odo, len(odo),
            app.odo._m, app._pose_rate._m,
            app.ctrl._p, app.ctrl._traj._p)
        if not self.p:
            raise ImageError("image.c refused the parameters (a count out of range, or memory)")
        self._counters = _names(lib.omnifw_image_counter_names)
        self._reasons = _names(lib.omnifw_image_reason_names)
        self._taken = {log: 0 for log in (_LOG_RECORDS, _LOG_TRACE, _LOG_CONTROL)}
        self._reads0, self._writes0 = app.hal.reads, app.hal.writes
        self._updates0 = app.odo.updates
        k = self.kernel
        self._tcbs = [k._tcbs[i] for i in range(len(_TASKS))] + [k._idle]
        k._driver = "the C firmware image (firmware/c/image.py)"
        #: periods per call of the image (:meth:`run` takes any number)
        self.run_periods = RUN_PERIODS

    # -- parameters ---------------------------------------------------------------
    @staticmethod
    def _params(app):
        k, c, q, d, cost = app.os, app.cfg, app.qep, app.dac, app.os.cost
        regs = q.regs
        ipend = regs.irq_pending.field("channels")
        wd = app.wd.regs.status
        names = q.flag_names
        ints = dict(
            os_call=cost.os_call, ctx_sw=cost.os_ctx_sw, int_ctx_sw=cost.os_int_ctx_sw,
            int_enter=cost.os_int_enter, int_exit=cost.os_int_exit, tick_cost=k._tick_cost,
            flag_per_waiter=cost.os_flag_per_waiter, stat_ticks=k.stat_ticks,
            sem_max=_rtos._SEM_MAX,
            prio_control=k._tcbs[0].prio, prio_supervisor=k._tcbs[1].prio,
            prio_telemetry=k._tcbs[2].prio, prio_idle=k._idle.prio,
            isr_cycles=app._isr_cycles, intc_call=app.intc._call_cycles,
            timer_call=app.timer._call_cycles, qep_call=q._call_cycles,
            wd_call=app.wd._call_cycles, snap_cycles=q._snap_cycles,
            law_cycles=app._law_cycles, volts_cycles=d._volts_cycles,
            values_cycles=d._values_cycles[d._sim], record_cycles=app._record_cycles,
            sup_cycles=app._sup_cycles,
            telemetry_cycles=app._telemetry_cycles,
            irq_timer=app._irq_timer, irq_qep=app._irq_qep, irq_wd=app._irq_wd,
            intc_pending=app.intc._pending_addr, intc_enable=app.intc.regs.enable.address,
            intc_enable_mask=app.intc._enable, timer_status=app.timer._status_addr,
            qep_channels=q.channels, qep_latch=q._latch_addr, qep_latch_word=q._latch_word,
            qep_irq_pending=regs.irq_pending.address, qep_irq_shift=ipend.shift,
            qep_irq_mask=(1 << ipend.width) - 1, qep_all_flags=q._all_flags,
            qep_perr_bit=app._perr_bit, qep_wd_bit=1 << names.index("wd"),
            pos_shift=q._x_pos[0], pos_mask=q._x_pos[1], pos_sign=q._x_pos[2],
            wd_key=app.wd._key_addr, wd_kick_word=_kick_word(), wd_status=wd.address,
            wd_fault_shift=wd.field("fault").shift, wd_timeout_shift=wd.field("timeout").shift,
            dac_lo=d.lo, dac_hi=d.hi, dac_req_mask=d._req_mask, dac_req_shift=d._req_shift,
            dac_update_word=d._update_word[True], dac_sim=int(d._sim),
            kick_ticks=app.kick_ticks, queue_size=app.tq.size,
            time_origin=c.time_origin, clock_hz=c.clock_hz,
            ev_qep=_app.EV_QEP, ev_watchdog=_app.EV_WATCHDOG, ev_overrun=_app.EV_OVERRUN,
            ev_mask=_app.SUPERVISOR_EVENTS,
            err_timeout=int(_rtos.OS_ERR_TIMEOUT), err_q_full=int(_rtos.OS_ERR_Q_FULL),
            count0=app.odo.counts[0], count1=app.odo.counts[1], count2=app.odo.counts[2],
            vel_filtered=int(bool(app.vel.tau)), os_cycles0=k.os_cycles,
            isr_cycles0=k.isr_cycles, mark0=k._mark, win_start0=k._win_start,
            # the logs: as long as the Python's deques; the records of one call
            trace_len=k.trace.maxlen, control_len=app.control_cycles.maxlen,
            overrun_len=app.overrun_log.maxlen, qep_len=app.qep_events.maxlen,
            perr_len=app.perr_log.maxlen, records_len=RUN_PERIODS + app.tq.size + 2)
        o, v = app.odo, app.vel
        reals = dict(dac_lsb=d.lsb, gain=c.gain, L=c.L, S3=kinematics.S3,
                     two_thirds=kinematics.TWO_THIRDS, vel_k=v._k, vel_a=v.a,
                     x0=o.x, y0=o.y, theta0=o.theta, v0=v.V[0], v1=v.V[1], v2=v.V[2])
        return ints, reals

    # -- running ------------------------------------------------------------------
    def run(self, start: int, period: int, k0: int, k1: int, xs: np.ndarray) -> list:
        """The runner's periods ``k0..k1-1``: run until cycle ``start + (k + 1)
        period`` each, the plant state then into ``xs[k]``; returns the cycles
        of their ends. The App and the Kernel are brought up to date after
        every :data:`RUN_PERIODS` of them."""
        out, step = [], self.run_periods
        for a in range(k0, k1, step):
            out += self._run(start, period, a, min(k1, a + step), xs)
        return out

    def _run(self, start, period, k0, k1, xs):
        n = k1 - k0
        cycles = (_LL * n)()
        rows = xs[k0:k1]
        if not rows.flags.c_contiguous or rows.dtype != np.float64 or rows.shape[0] != n:
            raise ValueError("xs: expected a C-contiguous float64 array with the periods' rows")
        done = _LL()
        err = self.lib.omnifw_image_run(self.p, start, period, k0, k1, cycles,
                                        rows.ctypes.data_as(_Dp), rows.shape[1],
                                        ctypes.byref(done))
        self.sync()
        if err:
            self._raise(err)
        return list(cycles)

    def _raise(self, err):
        info = (_LL * 3)()
        msg = self.lib.omnifw_image_error(self.p, info).decode()
        if err == _ERR_PLATFORM:
            self.side.platform_rethrow()
        if err == _ERR_BUS:
            op, address, resp = ("write" if info[0] else "read"), info[1], info[2]
            raise BusError(op, address, resp, self.app.hal.mm.describe_address(address))
        if err == _ERR_BAD and msg.startswith(("DAC voltage", "QEP flag mask")):
            raise ValueError(msg)
        if err == _ERR_BAD and msg.startswith("platform."):
            raise _rtos.PlatformError(msg)
        raise ImageError(msg)

    def _log(self, log, from_, width, ctype=_LL):
        """Entries ``from_``.. of an image log (the oldest it holds if
        ``from_`` is older): (the number of the first, an (n, width) array)."""
        first = _LL()
        n = self.lib.omnifw_image_log(self.p, log, from_, None, 0, ctypes.byref(first))
        buf = (ctype * (width * max(n, 0)))()
        if n > 0:
            n = self.lib.omnifw_image_log(self.p, log, from_, buf, n, ctypes.byref(first))
        return first.value, np.frombuffer(buf, dtype=np.dtype(ctype)).reshape(-1, width)

    # -- the state written back into the Python objects ------------------------------
    def sync(self):
        lib, app, k = self.lib, self.app, self.kernel
        vals = (_LL * len(self._counters))()
        cpu = ctypes.c_double()
        lib.omnifw_image_counters(self.p, vals, ctypes.byref(cpu))
        c = dict(zip(self._counters, vals))
        tcbs = self._tcbs
        # the kernel
        k.OSTime, k.OSCtxSwCtr, k.OSIntCtr = c["os_time"], c["ctx_sw_ctr"], c["int_ctr"]
        k.isr_cycles, k.os_cycles, k._mark = c["isr_cycles"], c["os_cycles"], c["mark"]
        k._owner = (tcbs[c["owner"]] if c["owner"] >= 0 else
                    _rtos._ISR if c["owner"] == -2 else _rtos._OS)
        k._cur = tcbs[c["cur"]] if c["cur"] >= 0 else None
        k._why, k._from_isr = self._reasons[c["why"]], bool(c["from_isr"])
        k._win_start, k._win_idle = c["win_start"], c["win_idle"]
        k.OSCPUUsage = None if math.isnan(cpu.value) else cpu.value
        tasks = (_LL * 16)()
        lib.omnifw_image_tasks(self.p, tasks)
        for i, t in enumerate(tcbs):
            state, t.runs, t.cycles, t.dly = tasks[4 * i:4 * i + 4]
            if t is not k._idle:
                t.state = _rtos._PEND if state else _rtos._READY
        k._rdy = sum(1 << t.prio for t in tcbs if t.state == _rtos._READY)
        k._rescan()
        names = [t.name for t in tcbs] + [None]       # (the previous task -1: none)
        start, tr = self._log(_LOG_TRACE, self._taken[_LOG_TRACE], 4)
        cyc, prev, nxt, why = tr.T.tolist()
        reasons = self._reasons
        k.trace.extend(map(_trace_entry, zip(cyc, [names[i] for i in prev],
                                             [names[i] for i in nxt], [reasons[i] for i in why])))
        self._taken[_LOG_TRACE] = start + len(tr)
        app.sem.count, app.events.flags = c["sem_count"], c["flags"]
        # the App
        app.jobs, app.overruns = c["jobs"], c["overruns"]
        app.telemetry_dropped, app.kicks = c["telemetry_dropped"], c["kicks"]
        app._kicked_at_job, app.busy = c["kicked_at_job"], bool(c["busy"])
        app.release_cycle = None if c["release_cycle"] < 0 else c["release_cycle"]
        app.watchdog_irq = None if c["watchdog_irq"] < 0 else c["watchdog_irq"]
        if c["watchdog_fault_cycle"] >= 0:
            app.watchdog_fault = (c["watchdog_fault_cycle"],
                                  "timeout" if c["watchdog_fault_timeout"] else "badkey")
        if c["qep_watchdog_cycle"] >= 0:
            app.qep_watchdog = (c["qep_watchdog_cycle"], c["qep_watchdog_ch"])
        app._perr_mask = c["perr_mask"]
        app.overrun_log = deque(map(tuple, self._log(_LOG_OVERRUN, 0, 2)[1].tolist()),
                                maxlen=app.overrun_log.maxlen)
        app.perr_log = deque(map(tuple, self._log(_LOG_PERR, 0, 2)[1].tolist()),
                             maxlen=app.perr_log.maxlen)
        fs = app.qep.flag_set
        app.qep_events = deque(((at, ch, fs(f)) for at, ch, f in
                                self._log(_LOG_QEP, c["qep_taken"], 3)[1].tolist()),
                               maxlen=app.qep_events.maxlen)
        n = self.nch
        flag_counts, phase = (_LL * (16 * n))(), (_LL * n)()
        lib.omnifw_image_qep_counts(self.p, flag_counts, phase)
        for b, name in enumerate(app.qep.flag_names):
            app.qep_flag_counts[name] = list(flag_counts[b * n:(b + 1) * n])
        app.phase_errors[:] = list(phase)
        start, cc = self._log(_LOG_CONTROL, self._taken[_LOG_CONTROL], 1)
        app.control_cycles.extend(cc[:, 0].tolist())
        self._taken[_LOG_CONTROL] = start + len(cc)
        start, recs = self._log(_LOG_RECORDS, self._taken[_LOG_RECORDS], self.rec_len,
                                ctypes.c_double)
        app.ring.extend(_rows(recs))
        self._taken[_LOG_RECORDS] = start + len(recs)
        last = (ctypes.c_double * self.rec_len)()
        if lib.omnifw_image_last_record(self.p, last):
            app.last_record = _rows(np.frombuffer(last).reshape(1, -1))[0]
        # the dead reckoning and the HAL
        o = app.odo
        if c["odo_updates"]:
            dr = (ctypes.c_double * 6)()
            lib.omnifw_image_dead_reckoning(self.p, dr)
            o.x, o.y, o.theta = dr[0], dr[1], dr[2]
            app.vel.V = [dr[3], dr[4], dr[5]]
            o.counts = (c["count0"], c["count1"], c["count2"])
            o.last_delta = (c["delta0"], c["delta1"], c["delta2"])
        o.updates = self._updates0 + c["odo_updates"]
        app.hal.reads = self._reads0 + c["reads"]
        app.hal.writes = self._writes0 + c["writes"]

    def close(self):
        p, self.p = getattr(self, "p", None), None
        if p:
            self.lib.omnifw_image_free(p)

    __del__ = close


def _kick_word() -> int:
    from firmware.drivers.watchdog import KICK_KEY
    return KICK_KEY


def _rows(a: np.ndarray) -> list:
    """Telemetry records (rows of doubles in TELEMETRY_FIELDS order) as the
    tuples the Python App posts: the integer fields as ints, the 3-wide ones as
    tuples but ``U``, which the control task keeps as a list."""
    cols = []
    j = 0
    for name, w in _app.TELEMETRY_FIELDS:
        block = a[:, j:j + w]
        block = block.astype(np.int64) if name in _app._INT_FIELDS else block
        lists = block.T.tolist()
        cols.append(lists[0] if w == 1 else [list(v) for v in zip(*lists)] if name == "U"
                    else list(zip(*lists)))
        j += w
    return list(zip(*cols))
