"""The robot's application firmware: ISR, control, supervisor and telemetry tasks.

What runs on the Nios II of the paper, on the MicroC/OS-II model
(:mod:`firmware.rtos`) and the drivers (:mod:`firmware.drivers`); it runs on
any object that is both a :class:`firmware.rtos.Platform` and a
:class:`firmware.hal.Bus` (``cosim.engine.HardwareSide`` with the plant, or a
bare backend adapter in the tests). See ``docs/firmware.md``.

Usage (the engine)::

    kernel = Kernel(hw, cost=NIOS2F_FPH2_50MHZ, ticks_per_sec=config.control_hz)
    hal = HAL(hw, memory_map)
    app = build_app(kernel, hal, controller=ctrl, config=AppConfig.from_hardware(
        scenario.hardware, L=..., R=..., pose0=case.pose0))
    app.main()                      # start-up code, then OSStart
    kernel.run_until(end_cycle)     # in slices, as the engine likes
    tel = app.telemetry()           # dict of numpy arrays, one row per control period
    metrics = app.report()          # JSON-ready: load, overruns, faults, RTOS report

Tasks (priority 0 is the highest)
---------------------------------
========== ==== ============================ =====================================
task       prio released by                 does
========== ==== ============================ =====================================
control    2    semaphore posted by the      QEP snapshot, odometry, velocity,
                timer ISR, every tick        controller, DAC (one simultaneous
                                             update), telemetry record to a queue
supervisor 5    event flags from the ISR /   kicks the watchdog (only if the
                control task, or a timeout   control task made progress), reacts
                of ``kick_ticks``            to QEP errors, overruns, WD fault
comm       6    the link ISR's semaphore,    the PC link (``AppConfig.link`` only):
                or the telemetry rate        frames in and out (firmware.link.comm)
telemetry  8    the telemetry queue          copies each record into the ring
========== ==== ============================ =====================================

The OS tick *is* the control tick (``ticks_per_sec = control_hz``): the
interval timer fires every ``clock_hz / control_hz`` cycles, its ISR calls
``OSTimeTick`` and posts the control semaphore. If the control job of the
previous tick is still running, the ISR does not post: the release is
skipped, counted as an overrun and signalled to the supervisor.
"""

from __future__ import annotations

import math
import re
from collections import deque
from dataclasses import dataclass
from itertools import chain

import numpy as np

from firmware.control import REGISTRY, Measurement
from firmware.cost import CostMeter, measured_job_cycles
from firmware.drivers import DAC, QEP, InterruptController, IntervalTimer, SysID, Watchdog
from firmware.odometry import Odometry, OdometryParams, VelocityEstimator, pose_rate_float32, \
    pose_rate_from_wheels
from firmware.rtos import OS_FLAG_WAIT_SET_ANY, OS_ERR_TIMEOUT
from hdl.spec.dac import BITS as DAC_BITS
from hdl.spec.qep import step_clocks as qep_step_clocks

__all__ = ["AppConfig", "App", "build_app", "dead_reckoning", "CONTROLLER_OPS",
           "TELEMETRY_FIELDS", "PRIO_CONTROL", "PRIO_SUPERVISOR", "PRIO_COMM", "PRIO_TELEMETRY",
           "EV_QEP", "EV_WATCHDOG", "EV_OVERRUN", "EV_IMPLAUSIBLE", "EV_CRASH"]

PRIO_CONTROL, PRIO_SUPERVISOR, PRIO_COMM, PRIO_TELEMETRY = 2, 5, 6, 8
#: supervisor event-flag bits (the last two only with ``AppConfig.supervise``)
EV_QEP, EV_WATCHDOG, EV_OVERRUN, EV_IMPLAUSIBLE, EV_CRASH = 0x1, 0x2, 0x4, 0x8, 0x10
#: the events the supervisor pends on (any of them, consumed)
SUPERVISOR_EVENTS = EV_QEP | EV_WATCHDOG | EV_OVERRUN | EV_IMPLAUSIBLE | EV_CRASH

#: CPU cost of one evaluation of each control law, single precision on FPH2:
#: controller name -> op counts, from the registry (each law's module declares
#: them next to its code, firmware.control.registry.ControllerSpec.ops)
CONTROLLER_OPS = {name: spec.ops for name, spec in REGISTRY.items()}

#: one row per control period, in this order
TELEMETRY_FIELDS = (
    ("job", 1), ("release_cycle", 1), ("snap_cycle", 1), ("dac_cycle", 1),
    ("t", 1), ("counts", 3), ("pose", 3), ("pose_rate", 3), ("wheel_speed", 3),
    ("ref_pose", 3), ("Ze", 3), ("U", 3), ("U_demand", 3), ("dac_value", 3),
    ("est", 3), ("overruns", 1),
)
#: the integer fields of a telemetry row (the others are floats)
_INT_FIELDS = frozenset(("job", "release_cycle", "snap_cycle", "dac_cycle", "counts",
                         "dac_value", "overruns"))


def _floats(v) -> list:
    """A controller's 3-vector as Python floats (``float()`` of each element:
    ``tolist()`` does exactly that for a float ndarray, without a loop)."""
    if isinstance(v, np.ndarray) and v.dtype.kind == "f":
        return v.tolist()
    return list(map(float, v))


def _ftuple(v) -> tuple:
    """:func:`_floats` as a tuple (a tuple of Python floats is returned as is)."""
    if v.__class__ is tuple:
        for x in v:
            if x.__class__ is not float:
                return tuple(_floats(v))
        return v
    return tuple(_floats(v))


@dataclass(frozen=True)
class AppConfig:
    """Build-time configuration of the firmware.

    Attributes
    ----------
    clock_hz, control_hz : int
        FPGA clock and control (= OS tick) rate; ``control_hz`` divides ``clock_hz``.
    counts_per_rev, gear_ratio
        Encoder scale (x4 counts per motor revolution, motor revs per wheel rev).
    dac_bits, dac_vref
        Converter resolution and full scale (bipolar, ±vref).
    u_max : float
        Amplifier rail (motor volts).
    amp_gain : float or None
        Motor volts per DAC volt; default ``u_max / dac_vref`` (DAC full scale =
        the rail). Must match the board's amplifier (``cosim.analog``).
    L, R : float
        Robot geometry for odometry (m).
    pose0 : 3 floats
        Initial pose given to the dead reckoning.
    velocity, velocity_tau, upps, ccps
        Velocity estimator (:class:`firmware.odometry.VelocityEstimator`) and the
        QEP capture configuration.
    qep_step : int
        Clocks between two steps of a QEP channel (:func:`hdl.spec.qep.step_clocks`:
        1, or P for the time-multiplexed block; the capture prescaler counts
        steps). Checked against the memory map's QEP block.
    qep_filter : int
        QEP glitch filter (samples).
    qep_watchdog_periods : int
        QEP per-channel watchdog (``wd`` flag) after that many control periods
        without an edge; 0 = off (default: a standing wheel is normal).
    watchdog_periods : int
        Safety-watchdog timeout in control periods; the supervisor kicks every
        ``kick_ticks`` (default half of it).
    telemetry_len : int
        Ring-buffer length (records).
    time_origin : int
        Cycle at which the controller's time ``t`` is 0.
    supervise : bool
        The fault reactions (``docs/faults.md``): samples with a QEP phase error
        rejected, late releases counted, wheel speeds checked for plausibility,
        the robot stopped on a QEP watchdog trip, an implausible speed, too many
        phase errors or a crashed control task. They cost CPU cycles on every
        job (charged on the cost table), so they are off by default: a shipped
        run is then the same, cycle for cycle, as before they existed.
    v_max : float
        Largest plausible wheel rim speed, m/s (supervise).
    drive_k, stall_volts, stall_periods
        Drive plausibility (supervise): ``|U_i - drive_k V_i|`` (V; ``drive_k``
        V per m/s is ``beta / alpha`` of the motor) above ``stall_volts`` for
        ``stall_periods`` control periods in a row means the wheel does not
        follow its drive (stalled, encoder lost, amplifier failed);
        ``stall_volts = 0`` turns the check off.
    perr_limit : int
        Phase errors after which the encoders are not trusted and the robot
        is stopped (supervise).
    link : bool
        The PC link (``docs/pc_link.md``): the link ISR, the communication
        task and their costs; off by default, and then nothing of it exists.
    link_timeout_ms : float
        While commanded over the link, no valid frame for that long stops the
        robot (the voltages ramp to 0 V).
    link_ramp_ms : float
        Duration of the stop ramp to 0 V.
    link_token_sha256 : str
        SHA-256 (hex) of the token a ``hello`` must carry; ``""``: the empty
        token (loopback). The firmware keeps the digest, not the token.
    """
    clock_hz: int = 50_000_000
    control_hz: int = 1000
    counts_per_rev: int = 2000
    gear_ratio: float = 20.0
    dac_bits: int = DAC_BITS
    dac_vref: float = 10.0
    u_max: float = 48.0
    amp_gain: float | None = None
    L: float = 0.23
    R: float = 0.0508
    pose0: tuple = (0.0, 0.0, 0.0)
    velocity: str = "delta"
    velocity_tau: float = 0.0
    upps: int = 2
    ccps: int = 4
    qep_step: int = 1
    qep_filter: int = 2
    qep_watchdog_periods: int = 0
    watchdog_periods: int = 10
    kick_ticks: int | None = None
    telemetry_len: int = 200_000
    time_origin: int = 0
    supervise: bool = False
    v_max: float = 2.0
    drive_k: float = 34.0
    stall_volts: float = 0.0
    stall_periods: int = 100
    perr_limit: int = 100
    link: bool = False
    link_timeout_ms: float = 500.0
    link_ramp_ms: float = 200.0
    link_token_sha256: str = ""

    def __post_init__(self):
        for n in ("clock_hz", "control_hz", "counts_per_rev", "dac_bits", "watchdog_periods",
                  "telemetry_len", "stall_periods", "perr_limit", "qep_step"):
            v = getattr(self, n)
            if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                raise ValueError(f"AppConfig.{n} {v!r}, expected a positive integer")
        if self.clock_hz % self.control_hz:
            raise ValueError(f"AppConfig.control_hz {self.control_hz!r}, expected a divisor "
                             f"of clock_hz {self.clock_hz}")
        for n in ("dac_vref", "u_max", "L", "R", "gear_ratio", "v_max", "drive_k"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"AppConfig.{n} {v!r}, expected a number > 0")
        if self.amp_gain is not None and not (self.amp_gain > 0):
            raise ValueError(f"AppConfig.amp_gain {self.amp_gain!r}, expected > 0 or None")
        if not isinstance(self.supervise, bool):
            raise ValueError(f"AppConfig.supervise {self.supervise!r}, expected a bool")
        if not (isinstance(self.stall_volts, (int, float)) and math.isfinite(self.stall_volts)
                and self.stall_volts >= 0):
            raise ValueError(f"AppConfig.stall_volts {self.stall_volts!r}, expected a number "
                             f">= 0 (0: off)")
        if not isinstance(self.link, bool):
            raise ValueError(f"AppConfig.link {self.link!r}, expected a bool")
        for n in ("link_timeout_ms", "link_ramp_ms"):
            v = getattr(self, n)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)
                                           and v > 0):
                raise ValueError(f"AppConfig.{n} {v!r}, expected a number > 0 (ms)")
        t = self.link_token_sha256
        if not isinstance(t, str) or (t and not re.fullmatch(r"[0-9a-f]{64}", t)):
            raise ValueError(f"AppConfig.link_token_sha256 {t!r}, expected '' or 64 "
                             "lower-case hex digits")
        k = self.kick_ticks
        if k is not None and (not isinstance(k, int) or not 1 <= k < self.watchdog_periods):
            raise ValueError(f"AppConfig.kick_ticks {k!r}, expected an integer in "
                             f"1..{self.watchdog_periods - 1}")

    @classmethod
    def from_hardware(cls, hw, **kw) -> "AppConfig":
        """From a ``cosim.scenario.HardwareConfig``-like object (duck-typed; its
        ``sopc()`` is the SoPC, whose QEP block gives ``qep_step``)."""
        qep = hw.sopc()
        base = dict(clock_hz=hw.clock_hz, control_hz=hw.control_hz,
                    counts_per_rev=hw.counts_per_rev, gear_ratio=float(hw.gear_ratio),
                    dac_bits=hw.dac_bits, dac_vref=float(hw.dac_vref), u_max=float(hw.u_max),
                    qep_step=qep_step_clocks(channels=qep.qep_channels, tdm=qep.qep_tdm))
        base.update(kw)
        return cls(**base)

    @property
    def period_cycles(self) -> int:
        return self.clock_hz // self.control_hz

    @property
    def gain(self) -> float:
        return self.u_max / self.dac_vref if self.amp_gain is None else float(self.amp_gain)


class App:
    """The firmware; build with :func:`build_app`, start with :meth:`main`."""

    telemetry_fields = TELEMETRY_FIELDS

    def __init__(self, kernel, hal, *, controller, config: AppConfig,
                 controller_name: str | None = None, controller_ops: dict | None = None,
                 extra_cycles: int = 0, code: str = "python", rebuild=None):
        if not isinstance(config, AppConfig):
            raise ValueError(f"config {config!r}, expected an AppConfig")
        if kernel.ticks_per_sec != config.control_hz:
            raise ValueError(f"kernel ticks_per_sec {kernel.ticks_per_sec!r}, expected "
                             f"control_hz {config.control_hz} (the OS tick is the control tick)")
        if abs(controller.dt - 1.0 / config.control_hz) > 1e-12:
            raise ValueError(f"controller dt {controller.dt!r}, expected 1/control_hz = "
                             f"{1.0 / config.control_hz!r}")
        if hal.mm.clock_hz != config.clock_hz:
            raise ValueError(f"memory-map clock {hal.mm.clock_hz} Hz, expected "
                             f"config.clock_hz {config.clock_hz}")
        step = qep_step_clocks(**hal.mm["qep"].params)
        if step != config.qep_step:
            raise ValueError(f"the QEP block steps a channel every {step} clock(s) "
                             f"({hal.mm['qep'].params}), expected config.qep_step "
                             f"{config.qep_step}")
        name = controller_name or getattr(controller, "name", None)
        #: the control job's computation (odometry to voltages) as measured on the
        #: compiled C (firmware/calibration.json), or None: the hand counts
        self.job_cycles = None if controller_ops is not None or config.velocity != "delta" \
            else measured_job_cycles(name, kernel.cost)
        if controller_ops is None:
            if name not in REGISTRY:
                raise ValueError(f"controller {name!r} has no op count, expected one of "
                                 f"{sorted(REGISTRY)} or controller_ops=")
            controller_ops = REGISTRY[name].ops
        if isinstance(extra_cycles, bool) or not isinstance(extra_cycles, int) or extra_cycles < 0:
            raise ValueError(f"extra_cycles {extra_cycles!r}, expected an integer >= 0")
        if code not in ("python", "c"):
            raise ValueError(f"code {code!r}, expected 'python' or 'c' (firmware/c)")
        self.os = kernel
        self.hal = hal
        self.cfg = config
        self.ctrl = controller
        self.controller_name = name
        self.controller_ops = dict(controller_ops)
        self.extra_cycles = extra_cycles
        self.meter = CostMeter(kernel.cost)        # control task
        self.isr_meter = CostMeter(kernel.cost)
        self.sup_meter = CostMeter(kernel.cost)
        m = self.meter
        self.sysid = SysID(hal)
        self.intc = InterruptController(hal, meter=self.isr_meter)
        self.timer = IntervalTimer(hal, meter=self.isr_meter)
        self.wd = Watchdog(hal, meter=self.sup_meter)
        self.dac = DAC(hal, vref=config.dac_vref, bits=config.dac_bits, meter=m)
        self.qep = QEP(hal, meter=m)
        # the same block seen from the ISR and the supervisor (their own meters)
        self.qep_isr = QEP(hal, meter=self.isr_meter)
        self.qep_sup = QEP(hal, meter=self.sup_meter)
        self.dac_sup = DAC(hal, vref=config.dac_vref, bits=config.dac_bits, meter=self.sup_meter)
        if self.qep.channels < 3 or self.dac.channels < 3:
            raise ValueError(f"the robot needs 3 QEP and 3 DAC channels, the SoPC has "
                             f"{self.qep.channels} and {self.dac.channels}")
        self.code = code
        # (the dead reckoning of the controller's precision; the C's is single)
        self.odo, self.vel, self._pose_rate = dead_reckoning(
            config, code=code, meter=m if self.job_cycles is None else None,
            float32=bool(getattr(controller, "float32", False)))
        self._irq_timer = self.timer.irq
        self._irq_qep = self.qep.irq
        self._irq_wd = self.wd.irq
        # the constant blocks of the tasks, priced once on the cost table
        cost = kernel.cost
        o = self.controller_ops
        if self.job_cycles is not None:
            # the measured job: odometry, velocity, pose rate, reference, law
            job = CostMeter(cost).cycles(self.job_cycles)
        else:
            # pose rate (9 mul, 6 add), the control law; the odometry and the
            # velocity charge their own counts
            job = CostMeter(cost).fops(mul=9, add=6).fops(
                add=o.get("add", 0), mul=o.get("mul", 0), div=o.get("div", 0),
                sqrt=o.get("sqrt", 0), cmp=o.get("cmp", 0), neg=o.get("neg", 0)).trig(
                sin=o.get("sin", 0), cos=o.get("cos", 0), atan2=o.get("atan2", 0)).call(
                o.get("calls", 0))
        #: the job, then motor volts -> DAC volts (3 mul)
        self._law_cycles = job.cycles(extra_cycles).fops(mul=3).take()
        #: the telemetry record: one call, 8 stores
        self._record_cycles = CostMeter(cost).call(1).mem(store=8).take()
        #: the telemetry task's copy of a record: one call, a load and a store per value
        self._telemetry_cycles = cost.call + sum(w for _, w in TELEMETRY_FIELDS) * (
            cost.load + cost.store)
        #: the supervisor's pend timeout, ticks: the watchdog kicked within it
        self.kick_ticks = config.kick_ticks or max(1, config.watchdog_periods // 2)
        #: ISR and supervisor dispatch: one call, 3 / 4 taken branches
        self._isr_cycles = CostMeter(cost).call(1).branch(taken=3).take()
        self._sup_cycles = CostMeter(cost).call(1).branch(taken=4).take()
        # the PC link (config.link only)
        self.link = None
        if config.link:
            from firmware.link.comm import LinkService
            self.link = LinkService(self, rebuild)
        # RTOS objects
        self.sem = kernel.OSSemCreate(0, name="ctrl release")
        self.events = kernel.OSFlagCreate(0, name="supervisor events")
        self.tq = kernel.OSQCreate(64, name="telemetry")
        # state
        self.ring = deque(maxlen=config.telemetry_len)
        self.busy = False
        self.release_cycle = None
        self.jobs = 0
        self.overruns = 0
        self.overrun_log = deque(maxlen=1024)   # (cycle of the skipped release, job running)
        self.telemetry_dropped = 0
        self.qep_flag_counts = {n: [0] * self.qep.channels for n in self.qep.flag_names}
        self.qep_events = deque(maxlen=1024)    # (cycle, channel, frozenset of flags)
        self.phase_errors = [0] * self.qep.channels
        self.watchdog_fault = None              # cycle the fault was seen
        self.watchdog_irq = None                # cycle the ISR first saw its IRQ
        self.kicks = 0
        self.control_cycles = deque(maxlen=4096)   # job CPU+bus span: dac_cycle - release
        self.started = False
        self.start_cycle = None
        self.sysid_info = None
        self.last_record = None                 # the newest record (may still be in flight)
        self._kicked_at_job = -1
        self._prev_snap = None
        # the fault reactions (config.supervise; docs/faults.md)
        self.stopped = None                     # (cycle, reason): the supervisor stopped the robot
        self.implausible = None                 # (cycle, reason) of the first implausible sample
        self.crash = None                       # (cycle, error): the control task died
        self.qep_watchdog = None                # (cycle, channel) of the first QEP watchdog trip
        self.rejected = 0                       # samples whose counts were rejected
        self.reject_log = deque(maxlen=1024)    # (snapshot cycle, channel mask)
        self.late_releases = 0                  # releases more than 1.5 periods after the last
        self.late_log = deque(maxlen=1024)      # (release cycle, cycles since the previous one)
        self._perr_mask = 0                     # channels with a phase error since the last sample
        self.perr_log = deque(maxlen=1024)      # (cycle, channel) the ISR saw a phase error
        self._stall_n = [0, 0, 0]
        self._prev_release = None
        self._perr_bit = 1 << self.qep.flag_names.index("perr")
        if config.supervise:
            #: per job: the phase-error mask (1 load, 1 branch), the release interval
            #: (2 ALU, 1 branch), per wheel |V| > v_max and |U - k V| > stall_volts
            #: (1 mul, 1 sub, 2 abs + 2 compares, 2 branches) and its stall counter
            #: (1 ALU, 1 store)
            self._check_cycles = CostMeter(cost).iops(alu=2 + 3).mem(load=1, store=3).fops(
                mul=3, sub=3, cmp=12).branch(taken=8).take()
            #: a rejected sample: the extrapolated counts (3 ALU), a call
            self._reject_cycles = CostMeter(cost).call(1).iops(alu=6).mem(load=6, store=3).take()

    # ------------------------------------------------------------------ start-up
    def main(self) -> None:
        """Start-up code (before OSStart): check the design, configure every IP,
        create the tasks, enable the interrupts, start the timer, OSStart."""
        if self.started:
            raise RuntimeError("App.main() called twice")
        c = self.cfg
        os = self.os
        self.sysid_info = self.sysid.check(clock_hz=c.clock_hz)
        # QEP: x4, filter, capture unit for the T method, error interrupts
        wd_q = c.qep_watchdog_periods * c.period_cycles
        irq = ("perr", "ovf", "unf") + (("wd",) if wd_q else ())
        self.qep.configure_all(mode="x4", filt=c.qep_filter, upps=c.upps, ccps=c.ccps,
                               watchdog=min(wd_q, (1 << 24) - 1), irq=irq)
        for ch in range(self.qep.channels):          # every channel's IRQs are on
            self.qep.clear_flags(ch)
            self.qep.clear_phase_errors(ch)
        # the dead reckoning starts from pose0 at the counts of now (channels
        # 0..2 are the wheels; a further channel, e.g. a measuring wheel, is
        # read with them and left to other code)
        self.odo.reset(c.pose0, self.qep.snapshot().pos[:3])
        # DAC: minimum timing, simultaneous mode, all motors at 0 V
        self.dac.set_timing(**self.dac.timing_min())
        self.dac.set_simultaneous(True)
        self.dac.write_values([0, 0, 0])
        self.meter.take()
        # tasks
        os.OSTaskCreate(self._guarded_control_task if c.supervise else self._control_task,
                        PRIO_CONTROL, name="control")
        os.OSTaskCreate(self._supervisor_task, PRIO_SUPERVISOR, name="supervisor")
        os.OSTaskCreate(self._telemetry_task, PRIO_TELEMETRY, name="telemetry")
        lines = (1 << self._irq_timer) | (1 << self._irq_qep) | (1 << self._irq_wd)
        if self.link is not None:
            self.link.start(PRIO_COMM)
            lines |= 1 << self.link.irq
        os.OSIntHandlerSet(self._isr)
        # safety watchdog, then interrupts, then the tick
        self.wd.arm(c.watchdog_periods * c.period_cycles, irq=True)
        self.intc.set_enabled(lines)
        self.timer.set_period(c.period_cycles)
        self.timer.start(irq=True, continuous=True)
        self.isr_meter.take()
        self.sup_meter.take()
        self._prev_snap = None
        self.start_cycle = os.platform.now()
        self.started = True
        os.OSStart()

    # ------------------------------------------------------------------ ISR
    def _isr(self, os):
        m = self.isr_meter
        m.cycles(self._isr_cycles)
        pend = self.intc.pending()
        if pend >> self._irq_timer & 1:
            self.timer.ack()
            os.OSTimeTick()
            now = os.platform.now()
            if self.busy:
                self.overruns += 1
                self.overrun_log.append((now, self.jobs))
                self.events.post(EV_OVERRUN)
            else:
                self.release_cycle = now
                self.busy = True
                self.sem.post()
        if pend >> self._irq_qep & 1:
            q = self.qep_isr
            chans = q.irq_pending()
            for ch in range(q.channels):
                if chans >> ch & 1:
                    f = q.flags(ch)
                    q.clear_flags(ch, f)
                    self.qep_events.append((os.platform.now(), ch, q.flag_set(f)))
                    if f & self._perr_bit:
                        self._perr_mask |= 1 << ch      # the next sample rejects it (supervise)
                        self.perr_log.append((os.platform.now(), ch))
            self.events.post(EV_QEP)
        if pend >> self._irq_wd & 1:
            # the fault is latched until re-armed: mask the line, tell the supervisor
            if self.watchdog_irq is None:
                self.watchdog_irq = os.platform.now()
            self.intc.disable(self._irq_wd)
            self.events.post(EV_WATCHDOG)
        if self.link is not None and pend >> self.link.irq & 1:
            self.link.isr(os)
        yield os.compute(m.take())

    # ------------------------------------------------------------------ tasks
    def _control_task(self):
        os = self.os
        now = os.platform.now
        c = self.cfg
        clk = c.clock_hz
        origin = c.time_origin
        L = c.L
        gain = c.gain
        m = self.meter
        sem, tq = self.sem, self.tq
        qep, odo, vel, dac, ctrl = self.qep, self.odo, self.vel, self.dac, self.ctrl
        law_cycles, record_cycles = self._law_cycles, self._record_cycles
        control_cycles = self.control_cycles
        pose_rate_from = self._pose_rate
        sup = c.supervise
        lnk = self.link
        while True:
            yield sem.pend()
            if lnk is not None:             # the link may have put in a new controller
                ctrl = self.ctrl
            release = self.release_cycle
            # 1. coherent QEP snapshot (1 write + 9 reads, time passes on the bus)
            snap_cycle = now()
            snap = qep.snapshot()
            # 2. odometry and velocity (supervise: a sample with a phase error rejected)
            counts = snap.pos[:3]           # the same tuple when there are 3 channels
            if sup and self._perr_mask:
                pose = self._reject(counts, snap_cycle)
            else:
                pose = odo.update(counts)
            V = vel.update(odo.last_delta, snap.cap_period, snap.cap_timer)
            if sup:
                V = self._late(release, V)
            rate = pose_rate_from(pose[2], V, L)
            # 3. control law, charged from its op count before the DAC write
            #    (the measurement as tuples of floats: the laws take any sequence)
            t = (snap_cycle - origin) / clk
            out = ctrl.update(Measurement(pose, rate, V), t)
            U = _floats(out.U)
            if sup:
                U = self._check(release, V, U, snap_cycle)
            if lnk is not None:
                U = lnk.shape(U, snap_cycle)
            yield os.compute(m.cycles(law_cycles).take())
            # 4. DAC: three staged writes + one simultaneous update
            vals = dac.write_volts([u / gain for u in U])
            dac_cycle = now()
            self.jobs += 1
            control_cycles.append(dac_cycle - release)
            d = out.diag
            rec = (self.jobs, release, snap_cycle, dac_cycle, t, counts, pose, rate, V,
                   _ftuple(d.ref_pose), _ftuple(d.Ze), U,
                   _ftuple(out.U_demand), tuple(vals),
                   (d.m_hat, d.J_hat, d.c_hat), self.overruns)
            self.last_record = rec
            if tq.post(rec) != 0:
                self.telemetry_dropped += 1
            yield os.compute(m.cycles(record_cycles).take())
            self.busy = False

    def _guarded_control_task(self):
        """The control task under ``supervise``: an exception in it (a bug, a bus
        error) ends it, is recorded, and the supervisor stops the robot; the
        safety watchdog, no longer kicked, trips after its timeout as well."""
        try:
            yield from self._control_task()
        except Exception as e:  # noqa: BLE001 - the fault reaction itself
            self.crash = (self.os.platform.now(), f"{type(e).__name__}: {e}")
            self.events.post(EV_CRASH)

    def _reject(self, counts, cycle):
        """Odometry of a sample with a phase error on the channels of
        ``_perr_mask``: their motion is taken as the last period's (the
        decoder left their count unchanged at the illegal transition), the
        others' as counted; the next delta is from the counts read now."""
        mask, self._perr_mask = self._perr_mask, 0
        odo = self.odo
        pose = odo.update_rejecting(counts, mask)
        self.rejected += 1
        self.reject_log.append((cycle, mask))
        self.meter.cycles(self._reject_cycles)
        return pose

    def _late(self, release, V):
        """A release more than 1.5 periods after the previous one (a lost tick):
        counted, and its wheel speeds taken over the time that really passed
        (the counts moved for that long, not for one period)."""
        p = self.cfg.period_cycles
        prev, self._prev_release = self._prev_release, release
        if prev is None or release - prev <= p + p // 2:
            return V
        self.late_releases += 1
        self.late_log.append((release, release - prev))
        self.meter.fops(div=1, mul=3)
        k = p / (release - prev)
        return (V[0] * k, V[1] * k, V[2] * k)

    def _check(self, release, V, U, cycle):
        """The per-job checks of ``supervise``: wheel speed and drive
        plausibility; returns the volts to write (0 V once stopped)."""
        c = self.cfg
        self.meter.cycles(self._check_cycles)
        why = None
        for i in range(3):
            if abs(V[i]) > c.v_max:
                why = why or f"wheel {i + 1} speed {V[i]:.3f} m/s above v_max {c.v_max}"
            if c.stall_volts and abs(U[i] - c.drive_k * V[i]) > c.stall_volts:
                self._stall_n[i] += 1
                if self._stall_n[i] >= c.stall_periods:
                    why = why or (f"wheel {i + 1} does not follow its drive: U {U[i]:.1f} V, "
                                  f"speed {V[i]:.3f} m/s for {c.stall_periods} periods")
            else:
                self._stall_n[i] = 0
        if why and self.implausible is None:
            self.implausible = (cycle, why)
            self.events.post(EV_IMPLAUSIBLE)
        return [0.0, 0.0, 0.0] if self.stopped else U

    def _stop(self, reason):
        """Stop the robot: 0 V on every motor now (from the supervisor, so that a
        dead control task does not matter) and at every later job."""
        if self.stopped is not None:
            return
        self.stopped = (self.os.platform.now(), reason)
        self.dac_sup.write_volts([0.0, 0.0, 0.0])

    def _supervisor_task(self):
        os = self.os
        c = self.cfg
        kick = self.kick_ticks
        m = self.sup_meter
        while True:
            flags, err = yield self.events.pend(SUPERVISOR_EVENTS, OS_FLAG_WAIT_SET_ANY,
                                                consume=True, timeout=kick)
            m.cycles(self._sup_cycles)
            lnk = self.link
            if lnk is not None:
                lnk.check(os.platform.now())
            # kick only if the control task made progress since the last kick
            # (and, with the link, not once its stop ramp is overdue)
            if self.watchdog_fault is None and self.jobs > self._kicked_at_job and \
                    (lnk is None or not lnk.withhold):
                self.wd.kick()
                self.kicks += 1
                self._kicked_at_job = self.jobs
            if err != OS_ERR_TIMEOUT and flags:
                if flags & EV_QEP:
                    while self.qep_events:
                        at, ch, names = self.qep_events.popleft()
                        for n in names:
                            self.qep_flag_counts[n][ch] += 1
                        if "wd" in names and self.qep_watchdog is None:
                            self.qep_watchdog = (at, ch)
                    for ch in range(len(self.phase_errors)):
                        self.phase_errors[ch] = self.qep_sup.phase_errors(ch)
                    if c.supervise:
                        if self.qep_watchdog is not None:
                            self._stop(f"QEP watchdog: no edge of wheel "
                                       f"{self.qep_watchdog[1] + 1} for "
                                       f"{c.qep_watchdog_periods} periods")
                        elif sum(self.phase_errors) > c.perr_limit:
                            self._stop(f"encoders unreliable: {sum(self.phase_errors)} phase "
                                       f"errors (limit {c.perr_limit})")
                if flags & EV_WATCHDOG:
                    st = self.wd.status()
                    if st.fault and self.watchdog_fault is None:
                        self.watchdog_fault = (os.platform.now(),
                                               "timeout" if st.timeout else "badkey")
                    if c.supervise:
                        self._stop("safety watchdog tripped")
                if flags & EV_IMPLAUSIBLE:
                    self._stop(self.implausible[1])
                if flags & EV_CRASH:
                    self._stop(f"control task crashed: {self.crash[1]}")
            yield os.compute(m.take())

    def _telemetry_task(self):
        os = self.os
        cost = self._telemetry_cycles
        tq, ring = self.tq, self.ring
        while True:
            rec, err = yield tq.pend()
            ring.append(rec)
            yield os.compute(cost)

    # ------------------------------------------------------------------ results
    def telemetry(self) -> dict:
        """The ring buffer as numpy arrays (``TELEMETRY_FIELDS``; 3-wide ones (n, 3))."""
        rows = list(self.ring)
        n = len(rows)
        cols = list(zip(*rows)) if rows else [()] * len(TELEMETRY_FIELDS)
        out = {}
        for (name, w), col in zip(TELEMETRY_FIELDS, cols):
            dt = np.int64 if name in _INT_FIELDS else float
            # fromiter converts element by element as np.array(..., dtype) does
            if w == 1:
                out[name] = np.fromiter(col, dtype=dt, count=n)
            else:
                out[name] = np.fromiter(chain.from_iterable(col), dtype=dt,
                                        count=n * w).reshape(n, w)
        return out

    def report(self) -> dict:
        """JSON-ready firmware metrics."""
        cyc = list(self.control_cycles)
        clk = self.cfg.clock_hz
        return {
            "controller": self.controller_name,
            "job_cost": {"source": "hand count" if self.job_cycles is None else "calibrated",
                         "cycles": self.job_cycles},
            "control_hz": self.cfg.control_hz,
            "period_cycles": self.cfg.period_cycles,
            "jobs": self.jobs,
            "overruns": self.overruns,
            "overrun_log": [list(e) for e in self.overrun_log],
            "latency_cycles_max": max(cyc) if cyc else None,
            "latency_cycles_last": cyc[-1] if cyc else None,
            "latency_us_max": max(cyc) * 1e6 / clk if cyc else None,
            "telemetry_records": len(self.ring),
            "telemetry_dropped": self.telemetry_dropped,
            "qep_flag_counts": {k: list(v) for k, v in self.qep_flag_counts.items()},
            "phase_errors": list(self.phase_errors),
            "watchdog_kicks": self.kicks,
            "watchdog_fault": list(self.watchdog_fault) if self.watchdog_fault else None,
            "rtos": self.os.report(),
            **({"supervisor": self.supervisor_report()} if self.cfg.supervise else {}),
            **({"link": self.link.report()} if self.link is not None else {}),
        }

    def supervisor_report(self) -> dict:
        """What the fault reactions saw and did (``supervise``)."""
        def pair(v):
            return list(v) if v else None
        return {
            "stopped": pair(self.stopped),
            "implausible": pair(self.implausible),
            "crash": pair(self.crash),
            "qep_watchdog": pair(self.qep_watchdog),
            "perr_log": [list(e) for e in self.perr_log],
            "rejected_samples": self.rejected,
            "reject_log": [list(e) for e in self.reject_log],
            "late_releases": self.late_releases,
            "late_log": [list(e) for e in self.late_log],
            "watchdog_irq": self.watchdog_irq,
        }


def dead_reckoning(config: AppConfig, *, code: str = "python", meter: CostMeter | None = None,
                   float32: bool = False):
    """The firmware's odometry, velocity estimator and pose-rate function for
    ``config``: ``(odometry, velocity, pose_rate)``, computed by the Python
    (in double precision, or single with ``float32``) or, with ``code="c"``, by
    the C firmware (:mod:`firmware.c`, single precision)."""
    op = OdometryParams(L=config.L, R=config.R, counts_per_rev=config.counts_per_rev,
                        gear_ratio=config.gear_ratio)
    odo_cls, vel_cls, pose_rate = Odometry, VelocityEstimator, pose_rate_from_wheels
    kw = {}
    if code == "c":                 # the dead reckoning in C too (firmware/c)
        from firmware.c import COdometry, CPoseRate, CVelocityEstimator
        odo_cls, vel_cls, pose_rate = COdometry, CVelocityEstimator, CPoseRate()
    elif float32:
        pose_rate, kw = pose_rate_float32, dict(float32=True)
    odo = odo_cls(op, config.pose0, meter=meter, **kw)
    vel = vel_cls(op, 1.0 / config.control_hz, method=config.velocity,
                  tau=config.velocity_tau, clock_hz=config.clock_hz,
                  upps=config.upps, ccps=config.ccps, qep_step=config.qep_step, meter=meter,
                  **kw)
    return odo, vel, pose_rate


def build_app(kernel, hal, *, controller, config: AppConfig, **kw) -> App:
    """Build the application (no bus access yet; :meth:`App.main` starts it).

    Parameters
    ----------
    kernel : firmware.rtos.Kernel
        With ``ticks_per_sec == config.control_hz``.
    hal : firmware.hal.HAL
        Over the same platform as the kernel.
    controller : firmware.control.Controller
        Built with ``dt = 1 / control_hz``.
    config : AppConfig
    controller_name, controller_ops, extra_cycles
        Op-count override and extra cycles per control job (tests, what-ifs).
    code : {"python", "c"}
        ``"c"``: the odometry, velocity estimate and pose rate computed by the
        C firmware (:mod:`firmware.c`; the controller is whatever ``controller``
        is). The cost charged is the same.
    rebuild : callable, optional
        With ``config.link``: ``rebuild(reference, gains) -> controller``, the
        running law with another reference and gain overrides
        (:class:`firmware.link.comm.LinkService`).
    """
    return App(kernel, hal, controller=controller, config=config, **kw)
