"""The PC's end of the link: a client library and ``omnisopc pc`` (``docs/pc_link.md``).

The vision PC of the paper sends the robot its goals over TCP. Here the
robot is ``omnisopc run SCENARIO --listen HOST:PORT`` (or a real robot
speaking the same protocol, :mod:`firmware.link.protocol`), and this module
is the PC:

``omnisopc pc goals FILE.csv --connect HOST:PORT [--token T] [--keepalive S]``
    load the goals of a CSV file (columns ``r, phi, theta, hold``: m, rad,
    rad, s; one goal a line) as waypoints, start them, and keep the link
    alive (a ``get_status`` every ``--keepalive`` seconds, of the robot's time
    when it runs faster than the wall clock, so that the robot's link timeout
    does not stop it) until the robot ends the connection.
``omnisopc pc record --connect HOST:PORT --rate HZ --signals t,pose,U --out FILE.csv``
    subscribe to telemetry and write every frame as a CSV row (``cycle``, then
    one column per value: ``pose[0]``...) until the robot ends the connection
    or ``--seconds`` of wall time.
``omnisopc pc watch --connect HOST:PORT [--http IP:PORT] [--goals FILE.csv] [--record FILE.csv]``
    watch the robot live in a web browser: a page on this machine (default
    http://127.0.0.1:8765/) draws the path, the tracking errors, the
    voltages, the estimates and the CPU load as they arrive, and can send a
    point goal or ``stop`` (:mod:`cosim.live`); ``--goals`` loads and starts a
    goals file first, ``--record`` writes the telemetry as ``record`` does.
    The robot takes one client at a time: this is it.
``omnisopc pc experiment3 [--goals N] [--hold S] [--settle S] [--out DIR]``
    the paper's experiment 3 over the link: the point scenario's goals sent
    one after another to ``omnisopc run point --listen``, each goal's settled
    error compared with the scenario-driven run (:mod:`cosim.pc_experiment`).

:class:`LinkClient` is the library both use: ``hello`` at connection,
requests answered by the reply of the same ``seq`` (an ``error`` raises
:class:`LinkRefused` with its code, field and message), telemetry frames
kept until read.
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import socket
import threading
import time
from collections import deque
from pathlib import Path

from firmware.link import protocol as P

from .args import UserError, nonneg_seconds, positive_float, positive_int, seconds

__all__ = ["LinkClient", "LinkClosed", "LinkRefused", "TelemetryCSV", "read_goals",
           "add_parser"]


class LinkRefused(UserError):
    """The robot answered a request with ``error``: ``code``, ``field``."""

    def __init__(self, request: str, fields: dict):
        code = {v: k for k, v in P.ERRORS.items()}.get(fields["code"], fields["code"])
        super().__init__(f"{request}: the robot refused it ({code}"
                         f"{', ' + fields['field'] if fields['field'] else ''}): "
                         f"{fields['message']}")
        self.code, self.field = code, fields["field"]


class LinkClosed(UserError):
    """A request the robot could not answer: it had closed the connection."""


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` of ``--connect``."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) <= 65535:
        raise UserError(f"--connect {text!r}: expected HOST:PORT with a port in 1..65535, "
                        "e.g. 127.0.0.1:5555")
    return host.strip("[]"), int(port)


class LinkClient:
    """A session with the robot's link (``hello`` done at construction).

    Parameters
    ----------
    address : (host, port)
    token : str
        The robot's ``--token`` ("" on loopback).
    name : str
        The client's name in the robot's log.
    timeout : float
        Seconds to wait for a reply.
    connect_wait : float
        Seconds to keep trying to connect (a robot that is still starting).
    """

    def __init__(self, address, *, token: str = "", name: str = "omnisopc pc",
                 timeout: float = 30.0, connect_wait: float = 0.0):
        self.timeout = timeout
        end = time.monotonic() + connect_wait
        while True:
            try:
                self.sock = socket.create_connection(tuple(address), timeout=timeout)
                break
            except OSError as e:
                if time.monotonic() >= end:
                    raise UserError(f"--connect {address[0]}:{address[1]}: cannot connect: "
                                    f"{e.strerror or e}") from None
                time.sleep(0.1)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.buf = bytearray()
        self.frames = deque()
        self.telemetry_frames = deque()
        self.seq = 0
        self.closed = False
        self.info = self.request("hello", version=P.PROTOCOL_VERSION, token=token,
                                 client=name[:32])
        self.signals = [(s["name"], s["width"]) for s in self.info["signals"]]

    def close(self) -> None:
        if not self.closed:
            self.sock.close()
            self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- frames --------------------------------------------------------------------
    def _read(self, timeout: float | None) -> bool:
        """Wait for more bytes; False when the robot has closed the connection."""
        self.sock.settimeout(timeout)
        try:
            data = self.sock.recv(65536)
        except (TimeoutError, socket.timeout):
            return True
        except OSError:
            data = b""
        if not data:
            self.closed = True
            return False
        self.buf += data
        try:
            for f in P.split(self.buf):
                m = P.decode(f, sender="robot")
                (self.telemetry_frames if m.name == "telemetry" else self.frames).append(m)
        except P.ProtocolError as e:
            self.close()
            raise UserError(f"the robot sent what the protocol refuses ({e}); the "
                            "connection is closed") from None
        return True

    def send(self, name: str, **fields) -> int:
        """Send a request; its ``seq``. A field the protocol refuses (its type or
        range) is a UserError naming it, and nothing is sent."""
        seq = self.seq % 0xFFFF + 1
        try:
            frame = P.encode(name, seq, **fields)
        except P.ProtocolError as e:
            raise UserError(f"{name}: {e}") from None
        self.seq = seq
        self.sock.sendall(frame)
        return seq

    def request(self, name: str, **fields) -> dict:
        """Send a request and wait for its reply: the reply's fields (``{}``
        for an ``ack``); :class:`LinkRefused` for an ``error``."""
        seq = self.send(name, **fields)
        end = time.monotonic() + self.timeout
        while True:
            for m in list(self.frames):
                if m.seq == seq:
                    self.frames.remove(m)
                    if m.name == "error":
                        raise LinkRefused(name, m.fields)
                    return m.fields
            left = end - time.monotonic()
            if left <= 0 or self.closed or not self._read(left):
                if self.closed:
                    raise LinkClosed(f"{name}: no reply from the robot (connection closed)")
                raise UserError(f"{name}: no reply from the robot (timeout)")

    # -- requests ------------------------------------------------------------------
    def set_goal(self, r, phi, theta, hold=0.0):
        return self.request("set_goal", r=r, phi=phi, theta=theta, hold=hold)

    def load_waypoints(self, points):
        return self.request("load_waypoints", points=list(points))

    def start(self):
        return self.request("start")

    def stop(self):
        return self.request("stop")

    def status(self) -> dict:
        return self.request("get_status")

    def set_gains(self, controller: str, **gains):
        return self.request("set_gains", controller=controller, gains=[
            dict(name=k, value=tuple(v) if isinstance(v, (list, tuple)) else (v,))
            for k, v in gains.items()])

    def subscribe(self, rate_hz: int, signals) -> list[str]:
        """Telemetry at ``rate_hz`` with the signals named (hello_reply's list);
        the column names of :meth:`telemetry` rows."""
        names = [n for n, _ in self.signals]
        mask, cols = 0, []
        for s in signals:
            if s not in names:
                raise UserError(f"--signals: {s!r} is not a signal of the robot, expected "
                                f"some of {names}")
            mask |= 1 << names.index(s)
        for i, (n, w) in enumerate(self.signals):
            if mask >> i & 1:
                cols += [n] if w == 1 else [f"{n}[{k}]" for k in range(w)]
        self.request("subscribe", rate_hz=rate_hz, signals=mask)
        return cols

    def telemetry(self, timeout: float | None = None):
        """The next telemetry frame ``(cycle, values)``, or None when the robot
        has closed the connection or ``timeout`` passed."""
        end = None if timeout is None else time.monotonic() + timeout
        while not self.telemetry_frames:
            left = None if end is None else end - time.monotonic()
            if self.closed or (left is not None and left <= 0) or not self._read(left):
                return None
        m = self.telemetry_frames.popleft()
        return m.fields["cycle"], m.fields["values"]

    def wait(self, seconds_: float) -> bool:
        """Read for ``seconds_``; False once the robot closed the connection."""
        end = time.monotonic() + seconds_
        while not self.closed:
            left = end - time.monotonic()
            if left <= 0:
                return True
            self._read(left)
        return False


#: the columns of a goals file
GOAL_COLUMNS = ("r", "phi", "theta", "hold")


def read_goals(path) -> list[dict]:
    """The goals of a CSV file (header ``r,phi,theta,hold``), each checked as
    the protocol checks a waypoint; UserError naming the line and the value
    (what only the robot can judge, e.g. r = 0, it refuses in its reply)."""
    path = Path(path)
    where = f"goals file {str(path)!r}"
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise UserError(f"{where}: cannot read it: {e}") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows or [c.strip() for c in rows[0]] != list(GOAL_COLUMNS):
        raise UserError(f"{where}: expected the header {','.join(GOAL_COLUMNS)}, got "
                        f"{','.join(rows[0]) if rows else ''!r}")
    goals, lines = [], []
    for n, row in enumerate(rows[1:], 2):
        if not any(c.strip() for c in row):
            continue
        if len(row) != len(GOAL_COLUMNS):
            raise UserError(f"{where} line {n}: {len(row)} values, expected "
                            f"{len(GOAL_COLUMNS)} ({','.join(GOAL_COLUMNS)})")
        g = {}
        for k, v in zip(GOAL_COLUMNS, row):
            try:
                g[k] = float(v)
            except ValueError:
                raise UserError(f"{where} line {n}: {k} = {v.strip()!r}, expected a "
                                "number") from None
        goals.append(g)
        lines.append(n)
    if not goals:
        raise UserError(f"{where}: no goals")
    try:
        P.encode("load_waypoints", 0, points=goals)
    except P.ProtocolError as e:
        m = re.match(r"points\[(\d+)\]", e.field)
        raise UserError(f"{where}{f' line {lines[int(m.group(1))]}' if m else ''}: "
                        f"{e}") from None
    return goals


# -- the command line ------------------------------------------------------------------

def _goals(args) -> int:
    goals = read_goals(args.file)
    with LinkClient(parse_address(args.connect), token=args.token or "") as c:
        c.load_waypoints(goals)
        c.start()
        print(f"omnisopc pc goals: {len(goals)} goals started on {args.connect}")
        # a get_status every --keepalive seconds of wall time, or of the
        # robot's time when it runs faster (its link timeout counts there)
        # (the first two at once and after keepalive / 8: the robot's speed)
        n, wait, last = 0, 0.0, None
        hz = c.info["clock_hz"]
        while c.wait(wait):
            try:
                st = c.status()
            except UserError:
                break
            n += 1
            if args.until_idle and st["state"] in (0, 4):
                break
            now = time.monotonic()
            if last is None:
                wait = args.keepalive / 8
            elif now > last[0]:
                speed = (st["cycle"] - last[1]) / hz / (now - last[0])
                wait = args.keepalive / max(speed, 1.0)
            last = (now, st["cycle"])
        print(f"omnisopc pc goals: link ended after {n} keepalives")
    return 0


class TelemetryCSV:
    """Telemetry written as CSV, a row per frame: ``cycle``, then one column per
    value (``pose[0]``... in the robot's signal order), each as ``repr`` of
    its float (so read back bit for bit). The path is checked at once (a
    folder that is missing or not writable is a UserError naming ``option``
    before anything is sent); the file is written from :meth:`header` on,
    once the columns are known, so a session that never starts leaves none."""

    def __init__(self, path, option: str = "--out"):
        self.path = Path(path)
        folder = self.path.parent
        why = ("is a folder" if self.path.is_dir() else
               "its folder does not exist" if not folder.is_dir() else
               "its folder is not writable" if not os.access(folder, os.W_OK) else None)
        if why:
            raise UserError(f"{option} {str(path)!r}: cannot write it: {why}")
        self.option, self.fh, self.writer, self.rows = option, None, None, 0

    def header(self, columns) -> None:
        try:
            self.fh = open(self.path, "w", newline="", encoding="utf-8")
        except OSError as e:
            raise UserError(f"{self.option} {str(self.path)!r}: cannot write it: "
                            f"{e.strerror or e}") from None
        self.writer = csv.writer(self.fh)
        self.writer.writerow(["cycle"] + list(columns))

    def add(self, cycle: int, values) -> None:
        self.writer.writerow([cycle] + [repr(v) for v in values])
        self.rows += 1

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()


def _record(args) -> int:
    sig = [s.strip() for s in args.signals.split(",") if s.strip()]
    if not sig:
        raise UserError(f"--signals {args.signals!r}: expected signal names separated by commas")
    out = TelemetryCSV(args.out)
    try:
        with LinkClient(parse_address(args.connect), token=args.token or "") as c:
            out.header(c.subscribe(args.rate, sig))
            end = None if args.seconds is None else time.monotonic() + args.seconds
            while True:
                left = None if end is None else end - time.monotonic()
                if left is not None and left <= 0:
                    break
                fr = c.telemetry(left)
                if fr is None:
                    break
                out.add(*fr)
    finally:
        out.close()
    print(f"omnisopc pc record: {out.rows} telemetry frames in {out.path}")
    return 0


def _watch(args) -> int:
    import webbrowser

    from .live import LinkWatcher, LiveServer, LiveState, parse_http
    goals = read_goals(args.goals) if args.goals else None
    http = parse_http(args.http)
    state = LiveState()
    record = TelemetryCSV(args.record, "--record") if args.record else None
    watcher = LinkWatcher(parse_address(args.connect), state, rate_hz=args.rate,
                          status_hz=args.status_hz, token=args.token or "", goals=goals,
                          connect_wait=args.wait, record=record)
    server = LiveServer(http, state, watcher)
    threading.Thread(target=server.serve_forever, daemon=True, name="omnisopc-http").start()
    print(f"omnisopc pc watch: the live view is at {server.url}"
          f"{'' if server.commands_allowed else ' (read-only: not a loopback address)'}",
          flush=True)
    watcher.start()
    if args.open:
        webbrowser.open(server.url)
    try:
        watcher.join()
        with state.lock:
            link, error, frames = state.link, state.error, state.rows.end
        print(f"omnisopc pc watch: the link is {link} after {frames} telemetry frames"
              f"{f' (in {record.path})' if record else ''}{': ' + error if error else ''}",
              flush=True)
        if link == "failed":
            raise UserError(error)
        if args.linger is None:
            print("omnisopc pc watch: the page stays up; Ctrl-C to end", flush=True)
            threading.Event().wait()
        else:
            time.sleep(args.linger)
    except KeyboardInterrupt:
        pass
    finally:
        server.shutdown()
        server.server_close()
    return 0


def _experiment3(args) -> int:
    from .pc_experiment import experiment3, table
    res = experiment3(args.out, scenario=args.scenario, goals=args.goals, hold=args.hold,
                      settle=args.settle, rate_hz=args.rate)
    print(table(res), end="")
    print(f"omnisopc pc experiment3: {args.out}/experiment3.md; "
          f"{'every goal within its band' if res['within'] else 'OUTSIDE the band'}")
    return 0 if res["within"] else 1


def add_parser(subparsers):
    p = subparsers.add_parser("pc", help="the PC's end of the link: send goals, record "
                              "telemetry", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="pc_command", metavar="PC_COMMAND")
    sub.required = True
    e = sub.add_parser("experiment3", help="the paper's experiment 3 over the link, compared "
                       "with the scenario-driven run (docs/pc_link.md)")
    e.add_argument("--scenario", default="point", help="a point scenario (default point)")
    e.add_argument("--goals", type=positive_int, default=None,
                   help="the first N goals (default all)")
    e.add_argument("--hold", type=seconds, default=None,
                   help="seconds each goal is held (default the scenario's duration)")
    e.add_argument("--settle", type=seconds, default=None,
                   help="the settled window: the last S s of each hold (default the "
                        "scenario's duration - steady_from)")
    e.add_argument("--rate", type=positive_int, default=50,
                   help="telemetry rate, Hz (default 50)")
    e.add_argument("--out", default="build/experiment3", help="folder (default build/experiment3)")
    e.set_defaults(func=_experiment3)
    for name, fn, hlp in (("goals", _goals, "load and start the goals of a CSV file"),
                          ("record", _record, "subscribe to telemetry and write it as CSV"),
                          ("watch", _watch, "watch the robot live in a web browser (and "
                                            "send it goals)")):
        q = sub.add_parser(name, help=hlp)
        q.add_argument("--connect", required=True, metavar="HOST:PORT",
                       help="the robot's link (omnisopc run --listen)")
        q.add_argument("--token", default=None, help="the robot's --token")
        q.set_defaults(func=fn)
        if name == "goals":
            q.add_argument("file", help="CSV with the header r,phi,theta,hold (m, rad, rad, s)")
            q.add_argument("--keepalive", type=seconds, default=0.1, metavar="S",
                           help="a get_status every S seconds (default 0.1), within the "
                                "robot's link timeout")
            q.add_argument("--until-idle", action="store_true",
                           help="end once the robot is idle again (the last goal's hold over)")
        elif name == "watch":
            q.add_argument("--http", default="127.0.0.1:8765", metavar="IP:PORT",
                           help="where the page is served (default 127.0.0.1:8765; port 0: "
                                "any free port); commands only on a loopback address")
            q.add_argument("--goals", default=None, metavar="FILE.csv",
                           help="load and start these goals first (as pc goals)")
            q.add_argument("--record", default=None, metavar="FILE.csv",
                           help="also write every telemetry frame to FILE.csv (as pc "
                                "record: the robot takes one client, this one)")
            q.add_argument("--rate", type=positive_int, default=20,
                           help="telemetry rate, Hz (default 20)")
            q.add_argument("--status-hz", type=positive_float, default=4.0, metavar="HZ",
                           help="status requests a second, the CPU load (default 4; also "
                                "the keepalive within the robot's link timeout)")
            q.add_argument("--open", action="store_true", help="open the page in a browser")
            q.add_argument("--wait", type=nonneg_seconds, default=0.0, metavar="S",
                           help="keep trying to connect for S seconds (a robot still "
                                "starting; default 0)")
            q.add_argument("--linger", type=seconds, default=None, metavar="S",
                           help="once the link ends, keep the page up S seconds, then exit "
                                "(default: until Ctrl-C)")
        else:
            q.add_argument("--rate", type=positive_int, default=50, help="Hz (default 50)")
            q.add_argument("--signals", default="t,pose,U",
                           help="signal names, comma-separated (default t,pose,U)")
            q.add_argument("--out", required=True, help="CSV file to write")
            q.add_argument("--seconds", type=seconds, default=None,
                           help="stop after that many wall-clock seconds")
    return p

