"""The live view (cosim.live, ``omnisopc pc watch``): the page in headless
Chromium against a co-simulated robot over a real loopback link, its data
and command endpoints, and its bad input."""

import csv
import json
import os
import re
import shutil
import subprocess
import threading
import time
import urllib.error
import urllib.request

import pytest

from cosim.args import UserError
from cosim.cli import main
from cosim.live import MAX_ANSWER, VIEW_SIGNALS, LinkWatcher, LiveServer, LiveState, parse_http
from cosim.pc_experiment import Robot
from cosim.pc_link import RECORD_NAME, read_record
from firmware.link import protocol as P

from test_link_bridge import listen_run


def chromium() -> str:
    """The headless browser: ``$OMNISOPC_CHROMIUM`` or Debian's ``chromium``."""
    for name in (os.environ.get("OMNISOPC_CHROMIUM"), "chromium", "chromium-browser",
                 "google-chrome"):
        if name and shutil.which(name):
            return shutil.which(name)
    pytest.skip("no Chromium here (Debian: apt-get install chromium; or set "
                "OMNISOPC_CHROMIUM): the live page is not tested in a browser")


def dump_dom(browser, url, profile) -> str:
    """The page's DOM once its scripts have run for 2 s of virtual time."""
    r = subprocess.run([browser, "--headless=new", "--no-sandbox", "--disable-gpu",
                        "--no-first-run", f"--user-data-dir={profile}",
                        "--virtual-time-budget=2000", "--dump-dom", url],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout


def attr(dom, name) -> str:
    return re.search(rf'<body[^>]* data-{name}="([^"]*)"', dom).group(1)


def text(dom, ident) -> str:
    return re.search(rf'id="{ident}"[^>]*>([^<]*)<', dom).group(1)


def post(url, body: bytes, kind="application/json"):
    req = urllib.request.Request(url + "command", data=body, method="POST",
                                 headers={"Content-Type": kind})
    try:
        with urllib.request.urlopen(req, timeout=60) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


def get(url):
    try:
        with urllib.request.urlopen(url, timeout=60) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


class Viewer(threading.Thread):
    """``omnisopc pc watch`` as the test drives it: the link thread and the page
    on a free loopback port; ``script(url, state)`` runs while the robot runs."""

    status_hz = 10

    def __init__(self, address, script):
        super().__init__(daemon=True)
        self.state = LiveState()
        self.watcher = LinkWatcher(address, self.state, rate_hz=25, status_hz=self.status_hz)
        self.server = LiveServer(("127.0.0.1", 0), self.state, self.watcher)
        self.script, self.error, self.result = script, None, None

    def run(self):
        threading.Thread(target=self.server.serve_forever, daemon=True).start()
        try:
            self.watcher.start()
            self.result = self.script(self.server.url, self.state, self.watcher)
        except Exception as e:  # noqa: BLE001 - reported by the test
            self.error = e
        finally:
            self.server.shutdown()
            self.server.server_close()


def wait_rows(state, n, seconds=60):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        with state.lock:
            if len(state.rows) >= n:
                return
        time.sleep(0.02)
    raise AssertionError(f"fewer than {n} telemetry rows in {seconds} s")


def test_the_page_draws_the_robot_live_in_chromium(tmp_path):
    browser = chromium()

    def script(url, state, watcher):
        wait_rows(state, 5)
        during = dump_dom(browser, url, tmp_path / "profile1")
        watcher.join(120)
        after = dump_dom(browser, url, tmp_path / "profile2")
        with state.lock:
            rows, status = list(state.rows), list(state.status)
        return during, after, rows, status

    live, v = listen_run(tmp_path, script, duration="3", client=Viewer,
                         extra=["--realtime"])
    assert v.error is None, v.error
    during, after, rows, status = v.result
    tel = [m for m in (P.decode(f, sender="robot") for d, c, f in
                       read_record(live / RECORD_NAME) if d == "tx") if m.name == "telemetry"]
    # while the robot runs, the page has what had come so far
    assert attr(during, "link") in ("open", "closed")
    assert 5 <= int(attr(during, "frames")) <= len(tel)
    # once the run is over, every telemetry frame the robot sent, in the page
    assert attr(after, "link") == "closed"
    assert int(attr(after, "frames")) == len(rows) == len(tel) >= 60     # 3 s at 25 Hz
    assert [(r[0], tuple(r[1:])) for r in rows] == [
        (m.fields["cycle"], tuple(m.fields["values"])) for m in tel]
    # every plot drawn from all of it: the path twice (robot and reference),
    # three lines of errors, voltages and estimates, the CPU load once a status
    points = {m.group(1): int(m.group(2)) for m in
              re.finditer(r'<canvas id="(\w+)"[^>]* data-points="(\d+)"', after)}
    n = len(rows)
    assert points == dict(path=2 * n, errors=3 * n, voltages=3 * n, estimates=3 * n,
                          cpuload=len(status))
    assert len(status) >= 3
    cols = ["cycle"] + [c for c in v.state.session["columns"][1:]]
    last = dict(zip(cols, rows[-1]))
    assert text(after, "time") == f"{last['t']:.2f}"
    assert text(after, "pose") == (f"x {last['pose[0]']:.3f} m, y {last['pose[1]']:.3f} m, "
                                   f"θ {last['pose[2]']:.3f} rad")
    assert text(after, "cpu") == f"{status[-1][2]:.1f}"
    assert text(after, "controller") == "adaptive, 25 Hz telemetry"


def test_the_page_commands_the_robot_and_refusals_change_nothing(tmp_path):
    def script(url, state, watcher):
        wait_rows(state, 3)
        out = {}
        out["goal"] = post(url, json.dumps(dict(name="set_goal", r=0.4, phi=0.5, theta=0.1,
                                                hold=0)).encode())
        out["range"] = post(url, json.dumps(dict(name="set_goal", r=-1, phi=0, theta=0,
                                                 hold=0)).encode())
        out["robot"] = post(url, json.dumps(dict(name="set_goal", r=0, phi=0, theta=0,
                                                 hold=0)).encode())
        out["nan"] = post(url, b'{"name": "set_goal", "r": null, "phi": 0, "theta": 0, '
                               b'"hold": 0}')
        out["unknown"] = post(url, b'{"name": "reboot"}')
        out["field"] = post(url, b'{"name": "stop", "now": true}')
        out["json"] = post(url, b'{"name": ')
        out["empty"] = post(url, b"")
        out["data"] = get(url + "data?since=x")
        out["page"] = get(url + "nope")
        out["stop"] = post(url, b'{"name": "stop"}')
        watcher.join(120)
        out["closed"] = post(url, b'{"name": "stop"}')
        return out

    live, v = listen_run(tmp_path, script, duration="1.5", client=Viewer,
                         extra=["--realtime"])
    assert v.error is None, v.error
    out = v.result
    assert out["goal"] == (200, dict(ok=True))
    assert out["stop"] == (200, dict(ok=True))
    code, res = out["range"]
    assert res == dict(ok=False, error="set_goal: r = -1, expected a value in [0, 100] m")
    code, res = out["robot"]                    # what only the robot can judge
    assert code == 422 and "the robot refused it" in res["error"], res
    assert out["nan"][0] == 422 and "r" in out["nan"][1]["error"]
    assert out["unknown"] == (422, dict(ok=False, error="command 'reboot': expected one of "
                                                        "['set_goal', 'stop']"))
    assert out["field"][0] == 422 and "unknown field(s) ['now']" in out["field"][1]["error"]
    assert out["json"][0] == 400 and out["empty"][0] == 400
    assert out["data"][0] == 400 and "since" in out["data"][1]["error"]
    assert out["page"][0] == 404
    assert out["closed"] == (422, dict(ok=False, error="the link is closed"))
    # what reached the robot: hello, subscribe, get_status..., the goal, the one
    # only the robot could refuse, and the stop; nothing of the others
    rx = [P.decode(f, sender="pc").name for d, c, f in read_record(live / RECORD_NAME)
          if d == "rx"]
    assert rx[:2] == ["hello", "subscribe"]
    assert [n for n in rx if n != "get_status"] == ["hello", "subscribe", "set_goal",
                                                    "set_goal", "stop"]
    log = [t for _, t in v.state.snapshot()["log"]]
    assert log[0].startswith("set_goal") and log[0].endswith("done")
    assert len(log) == 5 and log[-1] == "stop {}: done"


def test_live_state_answers_in_pieces_and_drops_the_oldest(monkeypatch):
    import cosim.live as live
    monkeypatch.setattr(live, "MAX_ANSWER", 3)
    s = LiveState()
    s.rows = type(s.rows)(maxlen=5)
    for k in range(7):
        s.add_row(k, [float(k)])
    a = s.snapshot(0)
    assert a["first"] == 2 and [r[0] for r in a["rows"]] == [2, 3, 4] and a["more"]
    b = s.snapshot(a["next"])
    assert [r[0] for r in b["rows"]] == [5, 6] and not b["more"] and b["next"] == 7
    assert s.snapshot(7)["rows"] == []
    s.add_status(dict(cycle=10, state=2, cpu_pct=15.0))
    assert s.snapshot(7, 0)["status"] == [[10, "tracking", 15.0]]
    assert s.snapshot(7, 1)["status"] == [] and s.snapshot(7, 1)["status_next"] == 1
    assert MAX_ANSWER >= 1000 and VIEW_SIGNALS[0] == "t"
    s.add_row(8, [float("nan")])                # a faulted run's values are null in JSON
    s.add_row(9, [float("-inf")])
    assert json.loads(json.dumps(s.snapshot(7), allow_nan=False))["rows"][-2:] == [
        [8, None], [9, None]]


def test_a_non_loopback_page_is_read_only():
    s = LiveServer(("0.0.0.0", 0), LiveState(), None)
    threading.Thread(target=s.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{s.server_address[1]}/"
        assert post(url, b'{"name": "stop"}')[0] == 403
        code, d = get(url + "data")
        assert code == 200 and d["link"] == "connecting" and d["rows"] == []
        with urllib.request.urlopen(url, timeout=30) as r:
            assert b"omnisopc live view" in r.read()
    finally:
        s.shutdown()
        s.server_close()


@pytest.mark.parametrize("text, expected", [
    ("8765", "expected HOST:PORT, e.g. 127.0.0.1:8765"),
    ("host:80", "host 'host' is not an IP address"),
    ("127.0.0.1:70000", "port '70000', expected an integer in 0..65535"),
    ("127.0.0.1:", "port '', expected an integer in 0..65535")])
def test_bad_http_addresses_are_named(text, expected):
    with pytest.raises(UserError, match=re.escape(expected)) as e:
        parse_http(text)
    assert repr(text) in str(e.value)


def test_pc_watch_names_a_robot_that_is_not_there(capsys):
    import socket
    with socket.socket() as s:            # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["pc", "watch", "--connect", f"127.0.0.1:{port}", "--http", "127.0.0.1:0",
                 "--linger", "0.1"]) == 2
    err = capsys.readouterr().err
    assert f"127.0.0.1:{port}: cannot connect" in err


def test_the_keepalive_holds_in_the_robots_time_when_it_runs_fast(tmp_path):
    # not --realtime: the robot runs several times faster than the wall clock,
    # so a status every 1/3 s of wall time alone would let its 500 ms link
    # timeout stop it once it is commanded over the link (at 1.5x or faster)
    class Slow(Viewer):
        status_hz = 3

    def script(url, state, watcher):
        wait_rows(state, 3)
        res = post(url, json.dumps(dict(name="set_goal", r=0.4, phi=0.5, theta=0.0,
                                        hold=0)).encode())
        watcher.join(120)
        return res

    # the robot in a process of its own: beside the watcher in this one, the
    # GIL would delay the keepalives by more than the timeout's worth of the
    # robot's time
    live = tmp_path / "live"
    robot = Robot("archimedes", 4.0, live, realtime=False)
    try:
        v = Slow(robot.address, script)
        v.start()
        v.join(120)
        robot.wait(120)
    finally:
        robot.kill()
    assert v.error is None, v.error
    assert v.result == (200, dict(ok=True))
    m = json.loads((live / "metrics.json").read_text())
    link = m["firmware"]["link"]
    if m["real_time_factor"][0] < 1.8:
        pytest.skip(f"the robot ran at {m['real_time_factor'][0]:.2f}x here, too slowly to "
                    "tell the keepalive's time from the wall clock's")
    assert link["timeouts"] == 0 and link["stop_reason"] is None and link["state"] == "holding"
    status = v.state.snapshot()["status"]
    gaps = [b[0] - a[0] for a, b in zip(status, status[1:])]
    assert max(gaps) < 0.5 * m["clock_hz"], gaps          # within the link timeout


def test_pc_watch_records_what_it_shows(tmp_path, capsys):
    from test_link_pc import Command
    out = tmp_path / "watch.csv"
    live, cmd = listen_run(tmp_path, ["pc", "watch", "--connect", "ADDR", "--http", "127.0.0.1:0",
                                      "--rate", "50", "--record", str(out), "--linger", "0.1"],
                           duration="0.6", client=Command, extra=["--realtime"])
    assert cmd.error is None and cmd.rc == 0
    rows = list(csv.reader(out.read_text().splitlines()))
    assert rows[0][:4] == ["cycle", "t", "pose[0]", "pose[1]"] and len(rows[0]) == 17
    tel = [m for m in (P.decode(f, sender="robot") for d, c, f in
                       read_record(live / RECORD_NAME) if d == "tx") if m.name == "telemetry"]
    assert len(rows) - 1 == len(tel) >= 10
    for r, m in zip(rows[1:], tel):               # the values to the last bit
        assert int(r[0]) == m.fields["cycle"]
        assert [float(v) for v in r[1:]] == list(m.fields["values"])
    assert f"after {len(tel)} telemetry frames (in {out})" in capsys.readouterr().out


def test_pc_watch_names_an_unwritable_record_before_connecting(tmp_path, capsys):
    bad = tmp_path / "no such folder" / "t.csv"
    assert main(["pc", "watch", "--connect", "127.0.0.1:1", "--record", str(bad)]) == 2
    assert f"--record {str(bad)!r}: cannot write it: its folder does not exist" in \
        capsys.readouterr().err
