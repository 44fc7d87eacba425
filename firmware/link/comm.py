"""The firmware's communication task: frames between the link core and the
application (``docs/pc_link.md``).

In the paper's firmware lwIP runs under MicroC/OS-II and a task serves the
vision PC's connection. Here the link core (:class:`firmware.drivers.Link`)
is the MAC; its ISR (IRQ 3) posts a semaphore; the communication task, at a
priority below the control task's, reads the frame, charges what lwIP's
TCP/IP path would cost for it (:class:`firmware.cost.CpuCost`,
``lwip_*``), decodes it with :mod:`firmware.link.protocol` and acts on it:

* ``hello`` opens the session (the token is checked); nothing else is
  accepted before it;
* ``set_goal`` (at once), ``load_trajectory`` / ``load_waypoints`` (then
  ``start``), ``stop`` (the voltages ramp to 0 V), ``set_gains`` (checked by
  the controller's own gains dataclass), ``subscribe`` (telemetry frames at
  a rate, with a signal mask), ``get_status``;
* a malformed, unknown or out-of-range frame gets an ``error`` reply naming
  the problem and changes nothing.

A new reference or new gains take effect as a new controller object that
inherits the running one's state (the estimates), between two control jobs
(the tasks are cooperative). The control task passes its voltages through
:meth:`LinkService.shape` (the stop ramp and the idle 0 V), and the
supervisor calls :meth:`LinkService.check` for the link timeout: while the
robot is commanded over the link, no valid frame within ``timeout`` cycles
brings it to a safe stop; the hardware watchdog is the last line (the
supervisor stops kicking it when the ramp has not brought the voltages to
0 V in time).

Nothing here exists unless the run uses the link (``AppConfig.link``).
"""

from __future__ import annotations

import bisect
import hashlib
import hmac
import math
from collections import deque

from firmware import trajectory as tr
from firmware.cost import CostMeter
from firmware.drivers.link import Link, LinkError

from . import protocol as P

__all__ = ["LinkService", "Waypoints", "token_digest", "token_ok", "STATES", "IDLE", "HOLDING",
           "TRACKING", "STOPPING", "FAULT"]

#: the ``state`` of a ``status`` reply (protocol.MESSAGES["status"])
IDLE, HOLDING, TRACKING, STOPPING, FAULT = range(5)
STATES = ("idle", "holding", "tracking", "stopping", "fault")
_CURVES = {"limacon": tr.limacon, "rose": tr.rose, "archimedes": tr.archimedes}


class Waypoints:
    """Point goals held in turn from ``t0`` (s): goal *i* from the end of the
    previous one's hold; the last one stays. A reference for the controllers
    (``at``, ``at_scalar`` of a scalar time)."""

    name = "waypoints"

    def __init__(self, points, t0: float):
        self.refs, self.ends = [], []
        t = t0
        for p in points:
            self.refs.append(tr.fixed_point(p["r"], p["phi"], p["theta"]))
            t += p["hold"]
            self.ends.append(t)
        self.end = t if points and points[-1]["hold"] > 0 else None

    def _pick(self, t: float):
        return self.refs[bisect.bisect_right(self.ends, t, 0, len(self.ends) - 1)]

    def at(self, t):
        return self._pick(float(t)).at(float(t))

    def at_scalar(self, t: float) -> tuple:
        return self._pick(t).at_scalar(t)


def token_digest(token: str) -> str:
    """What ``AppConfig.link_token_sha256`` holds for ``token`` (``""`` for none)."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest() if token else ""


def token_ok(token: str, digest: str) -> bool:
    """Whether a hello's ``token`` is the one of ``digest`` (constant time)."""
    return hmac.compare_digest(token_digest(token), digest)


def _leaves(v) -> int:
    """Values of a decoded message (what its encoding or decoding touches)."""
    if isinstance(v, dict):
        return sum(_leaves(x) for x in v.values())
    if isinstance(v, (list, tuple)):
        return sum(_leaves(x) for x in v)
    return 1


class LinkService:
    """The link ISR, the communication task and the hooks of the control task
    and the supervisor (see the module).

    Parameters
    ----------
    app : firmware.app.App
        The application (its kernel, HAL, controller, telemetry record).
    rebuild : callable or None
        ``rebuild(reference, gains) -> controller``: the running law built
        with another reference and gain overrides (``None``: the link cannot
        change them, and says so).
    """

    def __init__(self, app, rebuild=None):
        self.app = app
        os, c = app.os, app.cfg
        self.os = os
        self.cost = os.cost
        self.meter = CostMeter(os.cost)
        self.link = Link(app.hal, meter=self.meter)
        self.link_isr = Link(app.hal, meter=app.isr_meter)
        self.irq = self.link.irq
        self._rx_bits = (self.link.bit("rx_frame") | self.link.bit("rx_overrun")
                         | self.link.bit("rx_error"))
        self._overrun_bit = self.link.bit("rx_overrun")
        self._error_bit = self.link.bit("rx_error")
        self.sem = os.OSSemCreate(0, name="link rx")
        self.rebuild = rebuild
        self.period = c.period_cycles
        self.timeout = int(round(c.link_timeout_ms * 1e-3 * c.clock_hz))
        self.ramp = max(1, int(round(c.link_ramp_ms * 1e-3 * c.clock_hz)))
        self.token_sha256 = c.link_token_sha256
        self.signals = tuple((n, w) for n, w in app.telemetry_fields)
        self.state = TRACKING            # the scenario's reference until told otherwise
        self.session = False
        self.commanded = False           # a goal or trajectory from the link is in force
        self.last_valid = None           # cycle of the last valid frame
        self.loaded = None               # ("trajectory", fields) / ("waypoints", points)
        self.gains = {}                  # gain overrides set over the link
        self.hold_end = None             # cycle at which the held goal ends (stop)
        self.ramp_from = None            # (start cycle, volts) of the stop ramp
        self.stop_reason = None
        self.rate = 0
        self.mask = 0
        self.due = None                  # cycle of the next telemetry frame
        self.withhold = False            # the supervisor stops kicking the watchdog
        self.u_last = [0.0, 0.0, 0.0]
        self.stats = dict(rx_frames=0, rx_bytes=0, tx_frames=0, tx_bytes=0, errors=0,
                          telemetry=0, rx_overruns=0, rx_errors=0, timeouts=0)
        self.log = deque(maxlen=1024)    # (cycle, what)
        cost = self.cost
        # per job, with the link: the ramp / hold test (3 mul, 2 compares, a call)
        self.shape_cycles = CostMeter(cost).call(1).fops(mul=3, cmp=2).take()
        # per supervisor wake: the timeout test (2 ALU, a compare, a branch)
        self.check_cycles = CostMeter(cost).iops(alu=2).branch(taken=1).take()
        self.isr_cycles = CostMeter(cost).call(1).branch(taken=1).take()

    # -- the start-up, ISR, and the hooks of the other tasks -----------------------
    def start(self, prio: int) -> None:
        """At start-up (before OSStart): the task and the core's RX IRQs."""
        self.os.OSTaskCreate(self._task, prio, name="comm")
        self.link.enable_irq("rx_frame", "rx_overrun", "rx_error")

    def isr(self, os) -> None:
        """The link's part of the ISR: acknowledge, count, post the task."""
        self.app.isr_meter.cycles(self.isr_cycles)
        f = self.link_isr.pending()
        self.link_isr.ack(f)
        if f & self._overrun_bit:
            self.stats["rx_overruns"] += 1
        if f & self._error_bit:
            self.stats["rx_errors"] += 1
        if f & self._rx_bits:
            self.sem.post()

    def shape(self, U, cycle):
        """The control task's voltages under the link's state: as computed
        while tracking or holding, a linear ramp from the voltages of the
        stop to 0 V while stopping, 0 V when idle or stopped by a fault."""
        self.app.meter.cycles(self.shape_cycles)
        st = self.state
        if st <= TRACKING and self.hold_end is not None and cycle >= self.hold_end:
            self._stop(cycle, "hold time over")
            st = self.state
        if st == STOPPING:
            t0, u0 = self.ramp_from
            k = 1.0 - (cycle - t0) / self.ramp
            if k <= 0.0:
                self.state = FAULT if self.stop_reason == "link timeout" else IDLE
                self.log.append((cycle, f"stopped ({self.stop_reason})"))
                return [0.0, 0.0, 0.0]
            return [u * k for u in u0]
        if st in (IDLE, FAULT):
            return [0.0, 0.0, 0.0]
        self.u_last = U
        return U

    def check(self, now) -> None:
        """The supervisor's link test: the timeout while commanded, and the
        ramp's deadline (past it, the watchdog is no longer kicked)."""
        self.app.sup_meter.cycles(self.check_cycles)
        if self.commanded and self.last_valid is not None and \
                now - self.last_valid > self.timeout and self.state not in (STOPPING, FAULT):
            self.stats["timeouts"] += 1
            self._stop(now, "link timeout")
        if self.state == STOPPING and now > self.ramp_from[0] + self.ramp + 2 * self.period:
            self.withhold = True

    def _stop(self, cycle, reason):
        self.state = STOPPING
        self.commanded = False
        self.hold_end = None
        self.stop_reason = reason
        self.ramp_from = (cycle, list(self.u_last))
        self.log.append((cycle, f"stop: {reason}"))

    # -- the task -------------------------------------------------------------------
    def _task(self):
        os = self.os
        now = os.platform.now
        m = self.meter
        while True:
            timeout = 0
            if self.due is not None:
                timeout = max(1, -(-(self.due - now()) // self.period))
            yield self.sem.pend(timeout)
            frame = self.link.receive()
            if frame is not None:
                self._frame(frame, now())
            if self.due is not None and now() >= self.due - self.period // 2:
                self._telemetry(now())
            yield os.compute(m.take())

    def _send(self, name, seq=0, **fields) -> None:
        frame = P.encode(name, seq, **fields)
        c = self.cost
        n = len(frame)
        self.meter.cycles(c.lwip_tx_frame + n * (c.lwip_per_byte + c.crc32_per_byte)
                          + c.proto_per_field * _leaves(fields))
        while True:
            try:
                self.link.send(frame)
                break
            except LinkError:           # the previous frame is still on the stream:
                self.link.tx_busy()     # poll the status (bus reads) until it is gone
        self.stats["tx_frames"] += 1
        self.stats["tx_bytes"] += n

    def _error(self, e: P.ProtocolError, seq: int) -> None:
        self.stats["errors"] += 1
        self.log.append((self.os.platform.now(), f"error {e.code}: {e}"))
        self._send("error", seq, code=P.ERRORS[e.code], field=e.field[:64],
                   message=str(e).encode("utf-8")[:200].decode("utf-8", "ignore"))

    def _frame(self, frame: bytes, cycle: int) -> None:
        c = self.cost
        n = len(frame)
        self.stats["rx_frames"] += 1
        self.stats["rx_bytes"] += n
        self.meter.cycles(c.lwip_rx_frame + n * (c.lwip_per_byte + c.crc32_per_byte))
        try:
            msg = P.decode(frame, sender="pc")
        except P.ProtocolError as e:
            self._error(e, e.seq)
            return
        self.meter.cycles(c.proto_per_field * _leaves(msg.fields))
        try:
            reply = self._act(msg, cycle)
        except P.ProtocolError as e:
            self._error(e, msg.seq)
            return
        self.last_valid = cycle
        if reply is None:
            self._send("ack", msg.seq)
        else:
            self._send(reply[0], msg.seq, **reply[1])

    # -- the messages -----------------------------------------------------------------
    def _act(self, msg, cycle):
        f = msg.fields
        if msg.name == "hello":
            self.meter.cycles(self.cost.sha256_block * (1 + len(f["token"].encode()) // 56))
            if not token_ok(f["token"], self.token_sha256):
                raise P.ProtocolError("auth", "hello: wrong token (expected the --token of "
                                      "the robot's link)", "token")
            self.session = True
            self.log.append((cycle, f"session: {f['client']!r}"))
            a = self.app
            return ("hello_reply", dict(
                version=P.PROTOCOL_VERSION, clock_hz=a.cfg.clock_hz, control_hz=a.cfg.control_hz,
                controller=a.controller_name or "",
                signals=[dict(name=n, width=w) for n, w in self.signals]))
        if not self.session:
            raise P.ProtocolError("state", f"{msg.name}: no session, expected hello first")
        t = (cycle - self.app.cfg.time_origin) / self.app.cfg.clock_hz
        if msg.name == "set_goal":
            ref = self._fixed(f, "")
            self._use(ref, cycle)
            self.state = HOLDING
            self.hold_end = cycle + int(round(f["hold"] * self.app.cfg.clock_hz)) \
                if f["hold"] > 0 else None
            return None
        if msg.name == "load_trajectory":
            self._trajectory(f, t)          # checked now, built again at start
            self.loaded = ("trajectory", dict(f))
            return None
        if msg.name == "load_waypoints":
            if not f["points"]:
                most = next(x.size for x in P.message_type("load_waypoints").fields
                            if x.name == "points")
                raise P.ProtocolError("field", f"points: empty, expected 1..{most} goals",
                                      "points")
            for i, p in enumerate(f["points"]):
                self._fixed(p, f"points[{i}].")
            self.loaded = ("waypoints", [dict(p) for p in f["points"]])
            return None
        if msg.name == "start":
            if self.loaded is None:
                raise P.ProtocolError("state", "start: nothing loaded, expected "
                                      "load_trajectory or load_waypoints first")
            kind, what = self.loaded
            if kind == "trajectory":
                ref, end = self._trajectory(what, t), None
            else:
                ref = Waypoints(what, t)
                end = None if ref.end is None else \
                    self.app.cfg.time_origin + int(round(ref.end * self.app.cfg.clock_hz))
            self._use(ref, cycle)
            self.state = TRACKING
            self.hold_end = end
            return None
        if msg.name == "stop":
            if self.state not in (STOPPING, IDLE, FAULT):
                self._stop(cycle, "stop")
            return None
        if msg.name == "set_gains":
            name, upd = P.gains_update(f)
            if name != self.app.controller_name:
                raise P.ProtocolError("field", f"controller = {name!r}, the robot runs "
                                      f"{self.app.controller_name!r}", "controller")
            self._rebuild(self.app.ctrl.reference, dict(self.gains, **upd))
            self.gains.update(upd)
            return None
        if msg.name == "subscribe":
            rate, mask = f["rate_hz"], f["signals"]
            hz = self.app.cfg.control_hz
            if rate > hz:
                raise P.ProtocolError("field", f"rate_hz = {rate}, expected at most the "
                                      f"control rate {hz} Hz", "rate_hz")
            if rate and not 0 < mask < 1 << len(self.signals):
                raise P.ProtocolError("field", f"signals = {mask:#x}, expected a mask of "
                                      f"1..{len(self.signals)} bits (hello_reply's list)",
                                      "signals")
            self.rate, self.mask = rate, mask
            self.due = cycle + self.app.cfg.clock_hz // rate if rate else None
            return None
        if msg.name == "get_status":
            return ("status", self._status(cycle))
        raise P.ProtocolError("type", f"message {msg.name!r} is not served")  # pragma: no cover

    def _fixed(self, f, where):
        if not f["r"] > 0:
            raise P.ProtocolError("field", f"{where}r = {f['r']!r}, expected a value > 0 m "
                                  "(the polar model is undefined at r = 0)", f"{where}r")
        return tr.fixed_point(f["r"], f["phi"], f["theta"])

    def _trajectory(self, f, t):
        """The curve of a load_trajectory, its polar angle ``phi0`` at ``t``."""
        kind = P.TRAJECTORIES[f["kind"]]
        args = (f["a"], f["b"], f["k"]) if kind == "rose" else (f["a"], f["b"])
        if kind == "rose" and not f["k"] > 0:
            raise P.ProtocolError("field", f"k = {f['k']!r}, expected a value > 0 for a rose",
                                  "k")
        return _CURVES[kind](*args, phi_rate=f["phi_rate"],
                             phi0=f["phi0"] - f["phi_rate"] * t, theta=f["theta"])

    def _use(self, ref, cycle):
        self._rebuild(ref, self.gains)
        self.commanded = True
        self.withhold = False
        self.log.append((cycle, f"reference {getattr(ref, 'name', '?')}"))

    def _rebuild(self, ref, gains):
        if self.rebuild is None:
            raise P.ProtocolError("state", "this firmware build cannot change its reference "
                                  "or gains over the link")
        try:
            new = self.rebuild(ref, gains)
        except ValueError as e:
            raise P.ProtocolError("field", f"gains: {e}", "gains") from None
        new.state = self.app.ctrl.state
        self.app.ctrl = new

    def _status(self, cycle):
        rec = self.app.last_record
        x, y, th = rec[6] if rec is not None else self.app.cfg.pose0
        clamp = lambda v, lo, hi: min(max(v, lo), hi)  # noqa: E731
        return dict(state=self.state, cycle=cycle, r=clamp(math.hypot(x, y), 0.0, 100.0),
                    phi=math.atan2(y, x), theta=clamp(th, -1e4, 1e4),
                    cpu_pct=clamp(self.os.cpu_usage(), 0.0, 100.0))

    def _telemetry(self, cycle):
        rec = self.app.last_record
        hz = self.app.cfg.clock_hz
        self.due += hz // self.rate
        if self.due <= cycle:                       # late: the next one from now
            self.due = cycle + hz // self.rate
        if rec is None:
            return
        vals = []
        for i, v in enumerate(rec):
            if self.mask >> i & 1:
                if isinstance(v, (tuple, list)):
                    vals += [float(x) for x in v]
                else:
                    vals.append(float(v))
        self.stats["telemetry"] += 1
        self._send("telemetry", 0, cycle=rec[3], values=vals[:255])

    def report(self) -> dict:
        """JSON-ready: counters, the state, the log."""
        return {"state": STATES[self.state], "session": self.session,
                "subscribed_hz": self.rate, "gains": dict(self.gains),
                "stop_reason": self.stop_reason, "watchdog_withheld": self.withhold,
                **self.stats, "log": [list(e) for e in self.log]}
