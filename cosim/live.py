"""The live view of the robot: ``omnisopc pc watch`` (``docs/pc_link.md``).

One process holds the link session (:class:`cosim.pc.LinkClient`) and serves
a web page on this machine that draws what the robot sends, as it arrives:
the path with its reference, the law's tracking errors ``Ze`` (polar: r, φ,
θ), the wheel voltages ``U``, the law's estimates ``est`` and the CPU load
(``status.cpu_pct``). The page can also send a point goal and ``stop``.

Why a web page and not a matplotlib window: it needs no GUI toolkit or
display (the robot may run on a headless box; the page is reached through
an SSH tunnel), several people can watch one robot, and it is tested for
real, in headless Chromium (``tests/test_live.py``), not only imported.
The page is one self-contained file (``cosim/live.html``: no script from the
network, so it works offline).

Threads: the link thread owns the session (a :class:`LinkClient` is not
thread-safe): it reads telemetry, asks for a ``status`` ``status_hz`` times a
second, of wall time and of the robot's time when the robot runs faster
(which also keeps the robot's link timeout from stopping it), and
carries out the page's commands, which reach it through a queue. The HTTP
server's threads only read :class:`LiveState` under its lock.

HTTP: ``GET /`` the page; ``GET /data?since=N`` the rows from number ``N`` on
(JSON, :meth:`LiveState.snapshot`); ``POST /command`` with a JSON body
``{"name": "set_goal", "r": .., "phi": .., "theta": .., "hold": ..}`` or
``{"name": "stop"}`` answers ``{"ok": true}`` or ``{"ok": false, "error": ..}``
(a goal the robot refuses is refused with its reason and changes nothing).
Commands are taken only when the page is served on a loopback address.
"""

from __future__ import annotations

import ipaddress
import json
import math
import queue
import threading
import time
from collections import deque
from itertools import islice
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qs, urlsplit

from firmware.link import protocol as P
from firmware.link.comm import STATES

from .args import UserError
from .pc import LinkClient, LinkClosed
from .pc_link import parse_bind

__all__ = ["VIEW_SIGNALS", "LiveState", "LinkWatcher", "LiveServer", "parse_http"]

#: the telemetry signals the page draws (a subset of the robot's hello_reply list)
VIEW_SIGNALS = ("t", "pose", "ref_pose", "Ze", "U", "est")
#: the page's commands and the fields each takes: the protocol's (which checks the values)
COMMANDS = {name: tuple(f.name for f in P.message_type(name).fields)
            for name in ("set_goal", "stop")}
#: rows kept (the oldest are dropped beyond it): 1.4 h at 40 Hz
MAX_ROWS = 200_000
#: rows in one /data answer at most (the page asks again at once for the rest)
MAX_ANSWER = 20_000


def parse_http(text: str) -> tuple[str, int]:
    """``IP:PORT`` of ``--http`` (port 0: any free port; any address may be
    bound, a non-loopback one serves the page read-only)."""
    host, port, _ = parse_bind(text, "--http", "127.0.0.1:8765")
    return host, port


class _Numbered:
    """A bounded list whose entries keep the number they were added with (0,
    1, ...), the oldest dropped beyond ``maxlen``: what the page asks for
    with ``since``."""

    def __init__(self, maxlen: int):
        self.items = deque(maxlen=maxlen)
        self.first = 0                          # the number of items[0]

    def __len__(self) -> int:
        return len(self.items)

    def __iter__(self):
        return iter(self.items)

    @property
    def end(self) -> int:
        """The number the next entry gets."""
        return self.first + len(self.items)

    def append(self, item) -> None:
        if len(self.items) == self.items.maxlen:
            self.first += 1
        self.items.append(item)

    def since(self, n: int, limit: int | None = None) -> list:
        """The entries numbered ``n`` on (``limit`` at most)."""
        i = max(n - self.first, 0)
        return list(islice(self.items, i, None if limit is None else i + limit))


class LiveState:
    """What the robot has sent, for the page: telemetry rows and status
    entries (each numbered from 0 as they arrive), the session's facts, the
    command log."""

    def __init__(self):
        self.lock = threading.Lock()
        self.rows = _Numbered(MAX_ROWS)         # [cycle, value, ...]
        self.status = _Numbered(MAX_ROWS)       # [cycle, state's name, cpu_pct]
        self.session = {}                       # hello_reply's facts and the columns
        self.link = "connecting"                # connecting, open, closed, failed
        self.error = ""
        self.log = deque(maxlen=50)             # the page's commands and their results

    def add_row(self, cycle: int, values) -> None:
        """One telemetry frame; a NaN or infinite value (a faulted run's) is
        kept as None, JSON's null, which the page leaves out of its lines."""
        row = [cycle] + [v if math.isfinite(v) else None for v in values]
        with self.lock:
            self.rows.append(row)

    def add_status(self, st: dict) -> None:
        with self.lock:
            self.status.append([st["cycle"], STATES[st["state"]], st["cpu_pct"]])

    def note(self, text: str) -> None:
        with self.lock:
            self.log.append([time.time(), text])

    def snapshot(self, since: int = 0, status_since: int = 0) -> dict:
        """JSON-ready: the rows numbered ``since`` on (``MAX_ANSWER`` at most;
        ``next`` is the number to ask for next), the status entries from
        ``status_since`` on, the session, the link's state and the log."""
        with self.lock:
            rows = self.rows.since(since, MAX_ANSWER)
            end = max(since, self.rows.first) + len(rows)
            return dict(first=self.rows.first, next=end, rows=rows,
                        more=end < self.rows.end,
                        status_next=self.status.end, status=self.status.since(status_since),
                        session=self.session, link=self.link, error=self.error,
                        log=list(self.log))


class LinkWatcher(threading.Thread):
    """The link thread: the session with the robot, feeding a :class:`LiveState`.

    Parameters
    ----------
    address : (host, port)
        The robot's link (``omnisopc run --listen``).
    state : LiveState
    rate_hz : int
        Telemetry rate asked for.
    status_hz : float
        ``get_status`` requests a second (the CPU load; and the keepalive).
    token : str
    goals : list of dict, optional
        Point goals (``cosim.pc.read_goals``) loaded and started once subscribed.
    connect_wait : float
        Seconds to keep trying to connect.
    record : cosim.pc.TelemetryCSV, optional
        Where every telemetry frame is written as well (closed at the end).
    """

    def __init__(self, address, state: LiveState, *, rate_hz: int = 20,
                 status_hz: float = 4.0, token: str = "", goals=None,
                 connect_wait: float = 0.0, record=None):
        super().__init__(daemon=True, name="omnisopc-link")
        if status_hz <= 0:
            raise UserError(f"--status-hz {status_hz!r}: expected a rate > 0")
        self.address, self.state, self.rate_hz = address, state, rate_hz
        self.period = 1.0 / status_hz
        self.token, self.goals, self.connect_wait = token, goals, connect_wait
        self.record = record
        self.commands = queue.Queue()

    def command(self, name: str, fields: dict, timeout: float = 30.0) -> dict:
        """Carry out a page's command on the link thread: ``{"ok": ..}``."""
        if name not in COMMANDS:
            return dict(ok=False, error=f"command {name!r}: expected one of {sorted(COMMANDS)}")
        extra = set(fields) - set(COMMANDS[name])
        if extra:
            return dict(ok=False, error=f"{name}: unknown field(s) {sorted(extra)}, expected "
                                        f"{list(COMMANDS[name])}")
        if self.state.link != "open":
            return dict(ok=False, error=f"the link is {self.state.link}")
        done = queue.Queue(maxsize=1)
        self.commands.put((name, fields, done))
        end = time.monotonic() + timeout
        while True:
            try:
                return done.get(timeout=0.2)
            except queue.Empty:
                if not self.is_alive():     # it ended after the check above
                    return dict(ok=False, error="the link is closed")
                if time.monotonic() >= end:
                    return dict(ok=False, error=f"{name}: no answer from the link thread")

    def _carry_out(self, c: LinkClient) -> None:
        while True:
            try:
                name, fields, done = self.commands.get_nowait()
            except queue.Empty:
                return
            try:
                c.request(name, **fields)
                res = dict(ok=True)
            except UserError as e:          # the robot's refusal, or a field's type or range
                res = dict(ok=False, error=str(e))
            self.state.note(f"{name} {json.dumps(fields)}: "
                            f"{'done' if res['ok'] else res['error']}")
            done.put(res)

    def run(self):
        s = self.state
        try:
            with LinkClient(self.address, token=self.token, name="omnisopc pc watch",
                            connect_wait=self.connect_wait) as c:
                names = [n for n, _ in c.signals]
                missing = [n for n in VIEW_SIGNALS if n not in names]
                if missing:
                    raise UserError(f"the robot sends no {missing}; the view needs "
                                    f"{list(VIEW_SIGNALS)}")
                cols = c.subscribe(self.rate_hz, VIEW_SIGNALS)
                with s.lock:
                    s.session = dict(clock_hz=c.info["clock_hz"],
                                     control_hz=c.info["control_hz"],
                                     controller=c.info["controller"],
                                     address=f"{self.address[0]}:{self.address[1]}",
                                     rate_hz=self.rate_hz, columns=["cycle"] + cols)
                    s.link = "open"
                if self.record is not None:
                    self.record.header(cols)
                if self.goals:
                    c.load_waypoints(self.goals)
                    c.start()
                    s.note(f"{len(self.goals)} goals loaded and started")
                # a status every `period` of wall time, and of the robot's time
                # when it runs faster than the wall clock: the keepalive holds
                # in the robot's time, where its link timeout counts
                due, every = 0.0, round(self.period * c.info["clock_hz"])
                at = -every
                while not c.closed:
                    self._carry_out(c)
                    now = time.monotonic()
                    if now >= due:
                        due = now + self.period
                        st = c.status()
                        at = st["cycle"]
                        s.add_status(st)
                    fr = c.telemetry(timeout=max(min(due - time.monotonic(), 0.05), 0.0))
                    while fr is not None:
                        s.add_row(*fr)
                        if self.record is not None:
                            self.record.add(*fr)
                        if fr[0] - at >= every:
                            due = 0.0
                        fr = c.telemetry(timeout=0.0) if c.telemetry_frames else None
        except UserError as e:
            with s.lock:
                if s.link == "open":      # a request lost to the robot's end of the run
                    s.error = "" if isinstance(e, LinkClosed) else str(e)
                else:
                    s.link, s.error = "failed", str(e)
        finally:
            if self.record is not None:
                self.record.close()
            with s.lock:
                if s.link != "failed":
                    s.link = "closed"
            while not self.commands.empty():   # answer what will not be carried out
                _, _, done = self.commands.get_nowait()
                done.put(dict(ok=False, error="the link is closed"))


class LiveServer(ThreadingHTTPServer):
    """The page and its data on ``(host, port)``; commands through ``watcher``
    (only on a loopback address)."""

    daemon_threads = True

    def __init__(self, address, state: LiveState, watcher: LinkWatcher | None):
        self.state, self.watcher = state, watcher
        self.commands_allowed = ipaddress.ip_address(address[0]).is_loopback
        self.page = resources.files(__package__).joinpath("live.html").read_bytes()
        try:
            super().__init__(address, _Handler)
        except OSError as e:
            raise UserError(f"--http {address[0]}:{address[1]}: cannot serve on it: "
                            f"{e.strerror or e}") from None

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/"


class _Handler(BaseHTTPRequestHandler):
    server: LiveServer

    def log_message(self, *args):          # no line per request on stderr
        pass

    def _send(self, code: int, body: bytes, kind: str) -> None:
        self.send_response(code)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _json(self, code: int, obj) -> None:
        self._send(code, json.dumps(obj, allow_nan=False).encode(), "application/json")

    def do_GET(self):
        url = urlsplit(self.path)
        if url.path in ("/", "/index.html"):
            return self._send(200, self.server.page, "text/html; charset=utf-8")
        if url.path == "/data":
            q = parse_qs(url.query)
            try:
                since = int(q.get("since", ["0"])[0])
                status_since = int(q.get("status_since", ["0"])[0])
            except ValueError:
                return self._json(400, dict(error=f"/data?{url.query}: since and "
                                                  "status_since must be integers"))
            return self._json(200, self.server.state.snapshot(since, status_since))
        self._json(404, dict(error=f"{url.path}: no such page, expected / or /data"))

    def do_POST(self):
        if urlsplit(self.path).path != "/command":
            return self._json(404, dict(error=f"{self.path}: expected POST /command"))
        if not self.server.commands_allowed or self.server.watcher is None:
            return self._json(403, dict(ok=False, error="commands are taken only on a "
                                                        "loopback --http address"))
        try:
            n = int(self.headers.get("Content-Length", "0"))
            if not 0 < n <= 4096:
                raise ValueError(f"a body of {n} bytes, expected 1..4096")
            body = json.loads(self.rfile.read(n))
            if not isinstance(body, dict) or not isinstance(body.get("name"), str):
                raise ValueError("expected a JSON object with a \"name\"")
        except ValueError as e:
            return self._json(400, dict(ok=False, error=f"POST /command: {e}"))
        name = body.pop("name")
        res = self.server.watcher.command(name, body)
        self._json(200 if res["ok"] else 422, res)
