"""Reliability of the PC link (docs/pc_link.md, "Reliability"): fuzzed frames
through the link core into the running firmware, a saturated link, a client
that disconnects mid-frame, and the safe stop when the link is lost.

The tests run short versions; ``make link-reliability`` runs the long ones
(``OMNISOPC_LINK_FIGURES=1``: 10,000 fuzzed frames are the default either
way, 30 s instead of 2 s at 1,000 messages/s) and prints the figures. The
replay's determinism is tests/test_link_bridge.py's
``test_listen_run_and_its_replay_are_the_same_run``.
"""

import json
import os
import queue
import subprocess
import sys
import threading
import types

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from cosim.pc_link import LinkIO, RECORD_NAME, read_record
from cosim.run import run_case_cosim
from cosim.scenario import load_scenario
from firmware.app import AppConfig
from firmware.link import protocol as P

from test_link_bridge import HELLO, Client, listen_run
from test_link_protocol import CODES, MESSAGE, _frame, mutate

FULL = os.environ.get("OMNISOPC_LINK_FIGURES") == "1"
SC = load_scenario("archimedes")
CLOCK = SC.hardware.clock_hz
PERIOD = CLOCK // SC.hardware.control_hz
GOAL = P.encode("set_goal", 2, r=0.4, phi=0.3, theta=0.2, hold=0.0)


def figure(text):
    """A measured figure: printed (``pytest -s``, ``make link-reliability``)."""
    print(f"\nfigure: {text}")


# -- (a) fuzzed frames into the running firmware --------------------------------------

def snapshot(app) -> dict:
    """What a frame may change: the communication task's session, goal,
    trajectory, gains, subscription, stop and timeout state, and the
    controller (a new reference or gains are a new controller object). Not
    the cycle of the next telemetry frame, which the task moves as it sends."""
    s = app.link
    return {"session": s.session, "state": s.state, "commanded": s.commanded,
            "last_valid": s.last_valid, "loaded": repr(s.loaded), "gains": repr(s.gains),
            "hold_end": s.hold_end, "ramp_from": repr(s.ramp_from),
            "stop_reason": s.stop_reason, "rate": s.rate, "mask": s.mask,
            "withhold": s.withhold, "ctrl": id(app.ctrl), "reference": id(app.ctrl.reference)}


class Done(Exception):
    """The feeder has no more frames: the run ends there."""


class Feeder(LinkIO):
    """The firmware's link in a running co-simulation (its own thread), fed
    one frame at a time by the test: each frame is pushed into the link core
    at a control-period boundary, and at the boundary its reply has come back
    the test gets ``(replies, state before, state after)``."""

    def __init__(self):
        super().__init__()
        self.sink = []
        self.inbox, self.outbox = queue.Queue(), queue.Queue()
        self.current = None
        self.error = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        try:
            run_case_cosim(SC, SC.cases[0], SC.controller, 60.0, link=self, sink=self.sink,
                           app_config=dict(link_timeout_ms=500.0, link_ramp_ms=50.0))
            self.error = "the run ended before the frames did"
        except Done:
            pass
        except BaseException as e:  # noqa: BLE001 - reported by the test
            self.error = e
            self.outbox.put(None)

    @property
    def app(self):
        return self.sink[1]

    def period(self, now):
        replies = [m for m in (P.decode(f, sender="robot") for f in self.collect())
                   if m.name != "telemetry"]
        if self.current is not None:
            if not replies and now - self.current[2] < 20 * PERIOD:
                return
            self.outbox.put((replies, self.current[1], snapshot(self.app)))
            self.current = None
        frame = self.inbox.get()
        if frame is None:
            raise Done
        self.current = (frame, snapshot(self.app), now)
        self.deliver(frame)

    def send(self, frame):
        self.inbox.put(frame)
        got = self.outbox.get(timeout=120)
        if got is None:
            raise AssertionError(f"the firmware's run failed: {self.error!r}")
        return got


@st.composite
def fuzzed(draw):
    """A frame of one of three kinds: well-framed with a random type and
    payload (each reaches its message's checks), a valid message with bytes
    flipped, cut or added, or random bytes."""
    kind = draw(st.integers(0, 2))
    if kind == 0:
        return _frame(draw(CODES), draw(st.binary(max_size=96)), seq=draw(st.integers(0, 65535)))
    if kind == 1:
        m, seq, fields = draw(MESSAGE)
        return mutate(P.encode(m.name, seq, **fields), types.SimpleNamespace(draw=draw))
    return draw(st.binary(min_size=1, max_size=200))


FUZZ = {"frames": 0, "refused": 0, "accepted": 0, "kinds": {}}
BATCH, BATCHES = 40, 250                            # 10,000 frames


@pytest.fixture(scope="module")
def robot():
    f = Feeder()
    for frame in (HELLO, GOAL):
        replies, _, _ = f.send(frame)
        assert [m.name for m in replies] == [("hello_reply" if frame is HELLO else "ack")]
    yield f
    if f.thread.is_alive():
        f.inbox.put(None)
        f.thread.join(120)


def _fuzz_batch(robot, batch):
    replies, _, _ = robot.send(P.encode("get_status", 1))         # the link kept alive
    assert [m.name for m in replies] == ["status"]
    for frame in batch:
        replies, before, after = robot.send(frame)
        FUZZ["frames"] += 1
        assert len(replies) == 1, (frame.hex(), replies)           # every frame is answered
        r = replies[0]
        FUZZ["kinds"][r.name] = FUZZ["kinds"].get(r.name, 0) + 1
        if r.name == "error":
            FUZZ["refused"] += 1
            assert r.fields["code"] in P.ERRORS.values() and r.fields["message"]
            changed = {k: (before[k], after[k]) for k in before if before[k] != after[k]}
            assert not changed, (frame.hex(), r.fields, changed)
        else:
            # a valid one is acted on (it may stop the robot, start a timed hold):
            # the fixed goal again, so that nothing runs on its own before the next
            FUZZ["accepted"] += 1
            assert [m.name for m in robot.send(GOAL)[0]] == ["ack"]


def test_fuzzed_frames_into_the_running_firmware_change_nothing(robot):
    # the batches and the check of the firmware after them in one test, so
    # that the check never runs in another pytest-xdist worker than the batches
    @settings(max_examples=BATCHES, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(st.lists(fuzzed(), min_size=BATCH, max_size=BATCH))
    def batches(batch):
        _fuzz_batch(robot, batch)
    batches()
    assert FUZZ["frames"] >= BATCH * BATCHES
    app = robot.app
    robot.inbox.put(None)
    robot.thread.join(120)
    assert robot.error is None, robot.error
    rep = app.report()
    lk = rep["link"]
    jobs = len(app.telemetry()["t"])
    assert rep["rtos"]["deadline_misses"] == 0 and rep["overruns"] == 0
    assert rep["watchdog_fault"] is None
    assert lk["rx_frames"] == FUZZ["frames"] + FUZZ["accepted"] + BATCHES + 2
    assert lk["rx_overruns"] == 0
    assert lk["errors"] == FUZZ["refused"]
    figure(f"fuzz: {FUZZ['frames']} frames through the link core into the running firmware "
           f"in {jobs} control periods ({jobs / 1000:.1f} s simulated): {FUZZ['refused']} "
           f"refused with an error and nothing changed, {FUZZ['accepted']} valid and "
           f"acted on; replies {dict(sorted(FUZZ['kinds'].items()))}; 0 deadline misses, "
           "0 overruns")


# -- (b) a saturated link ---------------------------------------------------------------

def test_a_thousand_messages_per_second_none_lost_telemetry_held(tmp_path):
    seconds = 30.0 if FULL else 2.0
    n = int(1000 * seconds)
    rate = 100
    frames = [HELLO, P.encode("subscribe", 2, rate_hz=rate, signals=1 << 4)] + \
        [P.encode("get_status", 3 + i) for i in range(n)]
    live, client = listen_run(tmp_path, frames, duration=str(seconds + 0.1))
    status = [m for m in client.got if m.name == "status"]
    assert sorted(m.seq for m in status) == list(range(3, 3 + n))        # none lost
    rx = [c for d, c, f in read_record(live / RECORD_NAME) if d == "rx"]
    assert len(rx) == n + 2
    gaps = np.diff(rx[2:])
    assert set(gaps.tolist()) == {PERIOD}            # one frame at every period boundary
    lk = json.loads((live / "metrics.json").read_text())["firmware"]["link"]
    assert lk["rx_overruns"] == 0 and lk["rx_errors"] == 0 and lk["errors"] == 0
    tel = [m.fields["cycle"] for m in client.got if m.name == "telemetry"]
    span = (rx[-1] - rx[1]) / CLOCK                   # while the get_status came
    assert abs(len([c for c in tel if c <= rx[-1]]) - rate * span) <= 2
    # the rate held throughout: each frame's cycle is its control record's DAC write,
    # which the link ISR can delay by a few hundred cycles (its job's latency)
    jitter = np.abs(np.diff(tel) - CLOCK // rate).max()
    assert jitter < PERIOD // 50
    m = json.loads((live / "metrics.json").read_text())
    figure(f"throughput: {n} get_status in {(rx[-1] - rx[2]) / CLOCK:.3f} s simulated = "
           f"{(n - 1) / ((rx[-1] - rx[2]) / CLOCK):.0f} messages/s, {n - len(status)} lost, "
           f"{lk['rx_overruns']} RX overruns; telemetry {len(tel)} frames at "
           f"{(len(tel) - 1) / ((tel[-1] - tel[0]) / CLOCK):.2f} Hz (subscribed {rate} Hz, "
           f"every interval {CLOCK // rate} cycles +- {jitter}); CPU load "
           f"{m['cpu_load_percent'][0]:.1f} %, deadline misses {m['deadline_misses']}")


# -- (c), (d): a client that disconnects mid-frame; the safe stop -------------------------

#: a PC in a process of its own: connects, sends each chunk (hex) 10 ms apart, closes
#: (a client thread in the test's process would share its socket with the run's
#: forked figure worker, which would hold the connection open after the close)
PC_SCRIPT = """
import socket, sys, time
s = socket.create_connection((sys.argv[1], int(sys.argv[2])), timeout=60)
for chunk in sys.argv[3:]:
    s.sendall(bytes.fromhex(chunk))
    time.sleep(0.01)
s.close()
"""


def pc_process(*chunks):
    """A client class for ``listen_run``: :data:`PC_SCRIPT` with ``chunks``."""
    class PC(Client):
        def run(self):
            try:
                subprocess.run([sys.executable, "-c", PC_SCRIPT, self.address[0],
                                str(self.address[1]), *(c.hex() for c in chunks)],
                               check=True, timeout=60)
            except Exception as e:  # noqa: BLE001 - reported by the test
                self.error = e
    return PC


# keeps the link alive for a while, then sends half a frame and closes
HALF_FRAME = pc_process(HELLO + GOAL, *(P.encode("get_status", 10 + i) for i in range(10)),
                        P.encode("get_status", 99)[:7])


def test_a_client_that_disconnects_mid_frame_ends_in_the_safe_stop(tmp_path):
    live, _ = listen_run(tmp_path, [], duration="1.5", client=HALF_FRAME)
    m = json.loads((live / "metrics.json").read_text())
    assert m["complete"] and m["deadline_misses"] == 0
    ends = [e[1] for e in m["link_io"]["connections"] if e[1].startswith("closed")]
    assert ends and "end of the run" not in ends[0], ends    # the client went first
    rx = [(c, P.decode(f, sender="pc")) for d, c, f in read_record(live / RECORD_NAME)
          if d == "rx"]
    assert [r.seq for _, r in rx] == [1, 2] + list(range(10, 20))   # not the half frame
    lk = m["firmware"]["link"]
    assert lk["errors"] == 0 and lk["timeouts"] == 1 and lk["state"] == "fault"
    log = {what: c for c, what in lk["log"]}
    last = rx[-1][0]
    stop, stopped = log["stop: link timeout"], log["stopped (link timeout)"]
    timeout, ramp = SC.link["timeout_ms"] * 1e-3, SC.link["ramp_ms"] * 1e-3
    cfg = AppConfig()
    wake = (cfg.kick_ticks or max(1, cfg.watchdog_periods // 2)) * PERIOD   # the supervisor's
    assert 0 <= stop - last - timeout * CLOCK <= wake + PERIOD           # next wake, its job
    assert abs((stopped - stop) / CLOCK - ramp) <= 2 * PERIOD / CLOCK
    z = np.load(live / "telemetry.npz")
    t, U = z["t"][0], np.abs(z["U"][0]).max(axis=1)
    u_stop = U[t <= stop / CLOCK][-1]
    assert u_stop > 0.5 and U[t > stopped / CLOCK + PERIOD / CLOCK].max() == 0.0
    ramp_u = U[(t > stop / CLOCK) & (t <= stopped / CLOCK)]
    assert np.all(np.diff(ramp_u) <= 1e-12)                  # down, never up
    assert m["firmware"]["watchdog_fault"] is None and not lk["watchdog_withheld"]
    figure(f"link loss: the last valid frame at {last / CLOCK:.4f} s, the stop at "
           f"+{(stop - last) / CLOCK * 1e3:.1f} ms (timeout {timeout * 1e3:.0f} ms), 0 V at "
           f"+{(stopped - last) / CLOCK * 1e3:.1f} ms (ramp {ramp * 1e3:.0f} ms from "
           f"max |U| = {u_stop:.2f} V); watchdog not needed")


def test_the_frames_a_client_sent_before_it_closed_are_delivered(tmp_path):
    # a bug of cosim.pc_link: the whole frames received with the close were dropped
    live, _ = listen_run(tmp_path, [], duration="0.3", client=pc_process(HELLO + GOAL + P.encode("stop", 3)))
    rx = [P.decode(f, sender="pc").name for d, c, f in read_record(live / RECORD_NAME)
          if d == "rx"]
    assert rx == ["hello", "set_goal", "stop"]
    lk = json.loads((live / "metrics.json").read_text())["firmware"]["link"]
    assert lk["state"] == "idle" and lk["stop_reason"] == "stop" and lk["timeouts"] == 0
