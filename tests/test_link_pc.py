"""The PC's end of the link (cosim.pc): ``omnisopc pc goals`` and ``omnisopc pc
record`` against ``omnisopc run --listen``, over a real loopback socket."""

import csv
import json
import math
import threading

import numpy as np
import pytest

from cosim.args import UserError
from cosim.cli import main
from cosim.pc import LinkClient, parse_address, read_goals
from cosim.pc_experiment import Robot
from cosim.pc_link import RECORD_NAME, read_record
from firmware.link import protocol as P

from test_link_bridge import listen_run


#: The robot runs in this process, beside the client's thread, and it does not
#: wait for the client's requests: a short run at several times real time
#: could end before the client had sent them ("no reply from the robot
#: (connection closed)", seen on a fast host). Paced to the wall clock it
#: cannot.
REALTIME = ["--realtime"]


class Command(threading.Thread):
    """``omnisopc pc ...`` in a thread, given the robot's address."""

    def __init__(self, address, argv):
        super().__init__(daemon=True)
        self.argv = [a.replace("ADDR", f"{address[0]}:{address[1]}") for a in argv]
        self.rc = self.error = None

    def run(self):
        try:
            self.rc = main(self.argv)
        except Exception as e:  # noqa: BLE001 - reported by the test
            self.error = e


def test_pc_goals_loads_and_keeps_the_link_alive(tmp_path):
    goals = tmp_path / "goals.csv"
    goals.write_text("r,phi,theta,hold\n0.3,0.2,0.0,0.1\n\n0.5,1.0,0.5,0\n")
    live, cmd = listen_run(tmp_path, ["pc", "goals", str(goals), "--connect", "ADDR",
                                      "--keepalive", "0.02"], duration="0.8", client=Command,
                           extra=REALTIME)
    assert cmd.rc == 0
    rx = [P.decode(f, sender="pc") for d, c, f in read_record(live / RECORD_NAME) if d == "rx"]
    assert [m.name for m in rx[:3]] == ["hello", "load_waypoints", "start"]
    assert rx[1].fields["points"] == [dict(r=0.3, phi=0.2, theta=0.0, hold=0.1),
                                      dict(r=0.5, phi=1.0, theta=0.5, hold=0.0)]
    assert {m.name for m in rx[3:]} == {"get_status"}
    tel = np.load(live / "telemetry.npz")
    ref = tel["ctrl_ref_pose"][0][-1]
    assert np.allclose(ref, (0.5 * math.cos(1.0), 0.5 * math.sin(1.0), 0.5))
    assert np.abs(tel["U"][0][-1]).max() > 0              # kept alive: still commanded


def test_pc_goals_keeps_the_link_alive_in_the_robots_time(tmp_path):
    # not --realtime: the robot runs faster than the wall clock, and 0.2 s of
    # wall time between keepalives would be more than its 500 ms link timeout
    # at 2.5x. The robot runs in a process of its own: beside the client in
    # this one, the GIL would delay the client's keepalives by more than the
    # timeout's worth of the robot's time.
    goals = tmp_path / "goals.csv"
    goals.write_text("r,phi,theta,hold\n0.3,0.2,0.0,0\n")
    robot = Robot("archimedes", 4.0, tmp_path / "live", realtime=False)
    try:
        assert main(["pc", "goals", str(goals), "--connect",
                     f"{robot.address[0]}:{robot.address[1]}", "--keepalive", "0.2"]) == 0
        robot.wait(120)
    finally:
        robot.kill()
    m = json.loads((tmp_path / "live" / "metrics.json").read_text())
    if m["real_time_factor"][0] < 2.5:
        pytest.skip(f"the robot ran at {m['real_time_factor'][0]:.2f}x here, too slowly to "
                    "tell the keepalive's time from the wall clock's")
    link = m["firmware"]["link"]
    assert link["timeouts"] == 0 and link["stop_reason"] is None and link["state"] == "tracking"


def test_pc_record_writes_the_telemetry(tmp_path):
    out = tmp_path / "tel.csv"
    live, cmd = listen_run(tmp_path, ["pc", "record", "--connect", "ADDR", "--rate", "100",
                                      "--signals", "job,pose", "--out", str(out)],
                           duration="0.4", client=Command, extra=REALTIME)
    assert cmd.rc == 0
    rows = list(csv.reader(out.read_text().splitlines()))
    assert rows[0] == ["cycle", "job", "pose[0]", "pose[1]", "pose[2]"]
    # the subscription starts when the client's frame arrives, which depends on
    # the machine's load (the run does not wait): at most the 40 frames of 0.4 s
    # at 100 Hz, at least a quarter of them, and exactly every 10th control job
    n = len(rows) - 1
    assert 10 <= n <= 41, n
    jobs = [int(float(r[1])) for r in rows[1:]]
    assert all(b - a == 10 for a, b in zip(jobs, jobs[1:])), jobs
    tel = np.load(live / "telemetry.npz")
    at = {int(c): i for i, c in enumerate(tel["dac_cycle"][0])}
    for r in rows[1:]:
        i = at[int(r[0])]
        assert float(r[1]) == i + 1
        assert tuple(float(v) for v in r[2:]) == tuple(tel["odo_pose"][0][i])


def test_a_rate_out_of_the_protocols_range_is_named_not_a_traceback(tmp_path, capsys):
    live, cmd = listen_run(tmp_path, ["pc", "record", "--connect", "ADDR", "--rate", "5000",
                                      "--out", str(tmp_path / "t.csv")],
                           duration="0.2", client=Command, extra=REALTIME)
    assert cmd.error is None and cmd.rc == 2
    assert ("omnisopc pc: subscribe: rate_hz = 5000, expected a value in [0, 1000] Hz"
            in capsys.readouterr().err)
    rx = [P.decode(f, sender="pc").name for d, c, f in read_record(live / RECORD_NAME)
          if d == "rx"]
    assert rx == ["hello"]                       # nothing sent of the refused request


def test_goal_files_are_checked_line_by_line(tmp_path):
    f = tmp_path / "g.csv"
    for text, expected in [
            ("x,y\n1,2\n", "expected the header r,phi,theta,hold, got 'x,y'"),
            ("r,phi,theta,hold\n1,2,3\n", "line 2: 3 values, expected 4"),
            ("r,phi,theta,hold\n1,2,3,4\n1,a,3,4\n", "line 3: phi = 'a', expected a number"),
            ("r,phi,theta,hold\n1,2,3,4\n\n-1,2,3,4\n",
             "line 4: points[1].r = -1.0, expected a value in [0, 100] m"),
            ("r,phi,theta,hold\n", "no goals")]:
        f.write_text(text)
        with pytest.raises(UserError, match=None) as e:
            read_goals(f)
        assert expected in str(e.value), str(e.value)


def test_addresses_and_connections(capsys, tmp_path):
    assert parse_address("127.0.0.1:5") == ("127.0.0.1", 5)
    for bad in ("5555", "host:", "h:0", "h:70000"):
        with pytest.raises(UserError, match="expected HOST:PORT"):
            parse_address(bad)
    import socket
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()                                   # nothing listens there now
    with pytest.raises(UserError, match=f"127.0.0.1:{port}: cannot connect"):
        LinkClient(("127.0.0.1", port), timeout=2)
    out = tmp_path / "x.csv"
    assert main(["pc", "record", "--connect", f"127.0.0.1:{port}", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("omnisopc pc: --connect 127.0.0.1:") and "cannot connect" in err
    assert not out.exists()                     # no session, no file


def test_a_robot_that_sends_garbage_is_a_clear_error():
    import socket
    srv = socket.create_server(("127.0.0.1", 0))

    def robot():
        conn, _ = srv.accept()
        conn.recv(1024)
        conn.sendall(b"NOT A FRAME AT ALL, JUST BYTES")
        conn.recv(1024)                     # until the client closes
        conn.close()
    t = threading.Thread(target=robot, daemon=True)
    t.start()
    with pytest.raises(UserError, match=r"the robot sent what the protocol refuses "
                                        r"\(stream out of step: magic .*\); the connection "
                                        r"is closed"):
        LinkClient(srv.getsockname(), timeout=10)
    t.join(10)
    srv.close()
