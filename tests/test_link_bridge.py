"""``omnisopc run --listen`` / ``--replay`` (cosim.pc_link): a real TCP client
on loopback drives the firmware's link, and the replay of the recorded run
gives the same telemetry, to the last bit, with no client."""

import json
import socket
import threading

import numpy as np
import pytest

from cosim.cli import main
from cosim.pc_link import RECORD_NAME, TcpBridge, parse_listen, read_record
from cosim.args import UserError
from firmware.link import protocol as P


class Client(threading.Thread):
    """A scripted PC: connects, sends its frames, reads every reply until the
    robot closes the connection."""

    def __init__(self, address, frames):
        super().__init__(daemon=True)
        self.address, self.frames = address, frames
        self.got, self.raw = [], []
        self.error = None

    def run(self):
        try:
            s = socket.create_connection(self.address, timeout=60)
            for f in self.frames:
                s.sendall(f)
            buf = bytearray()
            while True:
                d = s.recv(65536)
                if not d:
                    break
                buf += d
                for f in P.split(buf):
                    self.raw.append(f)
                    self.got.append(P.decode(f, sender="robot"))
            s.close()
        except Exception as e:  # noqa: BLE001 - reported by the test
            self.error = e


def listen_run(tmp_path, frames, *, token=None, duration="0.5", client=Client, extra=()):
    """``omnisopc run archimedes --listen 127.0.0.1:0`` (and the options
    ``extra``) with a client thread (``client(address, frames)``) started on the
    bridge the command builds."""
    out = tmp_path / "live"
    clients = []
    real = TcpBridge.__init__

    def init(self, host, port, **kw):
        real(self, host, port, **kw)
        c = client(self.address, frames)
        c.start()
        clients.append(c)
    TcpBridge.__init__ = init
    try:
        args = ["run", "archimedes", "--duration", duration, "--listen", "127.0.0.1:0",
                "--wait-client", "30", "--out", str(out), "--no-ideal", "--quiet"]
        if token:
            args += ["--token", token]
        assert main(args + list(extra)) == 0
    finally:
        TcpBridge.__init__ = real
    clients[0].join(30)
    assert clients[0].error is None
    return out, clients[0]


HELLO = P.encode("hello", 1, version=1, token="", client="pytest")


def test_listen_run_and_its_replay_are_the_same_run(tmp_path, capsys):
    frames = [HELLO, P.encode("subscribe", 2, rate_hz=50, signals=0b1000001),
              P.encode("set_goal", 3, r=0.3, phi=0.5, theta=0.0, hold=0.0),
              P.encode("get_status", 4)]
    live, client = listen_run(tmp_path, frames)
    assert "listening on 127.0.0.1:" in capsys.readouterr().err
    names = [m.name for m in client.got]
    assert names[:3] == ["hello_reply", "ack", "ack"] and "status" in names
    assert names.count("telemetry") >= 15
    rec = read_record(live / RECORD_NAME)
    assert [f for d, c, f in rec if d == "rx"] == frames
    assert [f for d, c, f in rec if d == "tx"] == client.raw     # what the client got
    assert main(["run", "--replay", str(live), "--no-ideal", "--quiet"]) == 0
    again = tmp_path / "live-replay"
    a, b = np.load(live / "telemetry.npz"), np.load(again / "telemetry.npz")
    assert sorted(a.files) == sorted(b.files)
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert read_record(again / RECORD_NAME) == rec
    m = json.loads((again / "metrics.json").read_text())
    assert m["link_io"]["not_at_recorded_cycle"] == 0 and m["link_io"]["not_delivered"] == 0


def test_the_token_is_checked_at_hello(tmp_path):
    frames = [P.encode("hello", 1, version=1, token="nope", client="x"),
              P.encode("get_status", 2),
              P.encode("hello", 3, version=1, token="s3cret", client="x"),
              P.encode("get_status", 4)]
    live, client = listen_run(tmp_path, frames, token="s3cret", duration="0.1")
    r = {m.seq: m for m in client.got}
    assert r[1].name == "error" and r[1].fields["code"] == P.ERRORS["auth"]
    assert r[2].name == "error" and r[2].fields["code"] == P.ERRORS["state"]
    assert r[3].name == "hello_reply" and r[4].name == "status"
    text = (live / "metrics.json").read_text()
    assert "s3cret" not in text                 # the digest is recorded, not the token
    assert main(["run", "--replay", str(live), "--no-ideal", "--quiet"]) == 0
    assert read_record(tmp_path / "live-replay" / RECORD_NAME) == read_record(live /
                                                                             RECORD_NAME)


def test_a_stream_out_of_step_is_refused_and_closed(tmp_path):
    live, client = listen_run(tmp_path, [b"XX" + bytes(20) + HELLO], duration="0.1")
    assert [m.name for m in client.got] == ["error"]
    assert client.got[0].fields["code"] == P.ERRORS["frame"]
    assert "stream out of step: magic b'XX'" in client.got[0].fields["message"]
    assert read_record(live / RECORD_NAME) == []            # nothing delivered
    m = json.loads((live / "metrics.json").read_text())
    assert any("closed" in e[1] for e in m["link_io"]["connections"])


@pytest.mark.parametrize("argv, expected", [
    (["--listen", "0.0.0.0:5555"], "0.0.0.0 is not a loopback address; binding it needs "
                                   "--token"),
    (["--listen", "127.0.0.1:70000"], "port '70000', expected an integer in 0..65535"),
    (["--listen", "robot:1"], "host 'robot' is not an IP address"),
    (["--listen", "5555"], "--listen '5555': expected HOST:PORT"),
    (["--token", "x"], "--token is checked at the hello of a --listen run"),
    (["--realtime"], "--realtime and --wait-client pace a --listen run"),
])
def test_bad_link_flags(argv, expected, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", "archimedes", "--duration", "0.01", "--out", str(out), "--quiet"]
                + argv) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and expected in err, err
    assert not out.exists()


def test_bad_replay_folders(tmp_path, capsys):
    assert main(["run", "--replay", str(tmp_path / "none"), "--quiet"]) == 2
    assert "expected the folder of a run with the link" in capsys.readouterr().err
    d = tmp_path / "run"
    d.mkdir()
    opts = dict(controller="adaptive", backend="model", clock_hz=50_000_000,
                control_hz=1000, duration=0.1, seed=0, link={"link_token_sha256": ""})
    (d / "metrics.json").write_text(json.dumps({"provenance": {"options": opts}}))
    (d / "scenario.toml").write_text("")
    (d / RECORD_NAME).write_text('{"dir": "rx", "cycle": -1, "frame": "00"}\n')
    assert main(["run", "--replay", str(d), "--quiet"]) == 2
    assert "line 1: expected" in capsys.readouterr().err
    assert main(["run", "archimedes", "--replay", str(d), "--quiet"]) == 2
    assert "takes the scenario from the run folder" in capsys.readouterr().err


def test_parse_listen():
    assert parse_listen("127.0.0.1:0", None) == ("127.0.0.1", 0)
    assert parse_listen("localhost:7", None) == ("127.0.0.1", 7)
    assert parse_listen("[::1]:7", None) == ("::1", 7)
    assert parse_listen("0.0.0.0:7", "t") == ("0.0.0.0", 7)
    with pytest.raises(UserError, match="needs --token"):
        parse_listen("10.0.0.2:7", None)


def test_the_runs_forked_workers_do_not_hold_the_links_port(tmp_path):
    # The run forks its figure workers after the bridge is bound; their copies
    # of the listening socket kept the port bound (a new --listen on it: "cannot
    # bind") for as long as a worker lived after the run, here its ideal-mode runs.
    import os
    import signal
    import time
    from test_cosim import run_with_figure_workers
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    p, kids = run_with_figure_workers(["rose", "--duration", "30", "--listen",
                                       f"127.0.0.1:{port}", "--out", str(tmp_path / "run")])
    time.sleep(0.3)                       # the workers are past their start
    p.kill()
    p.wait(30)
    try:
        again = socket.socket()
        again.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        again.bind(("127.0.0.1", port))
        again.listen(1)
        again.close()
        bound = None
    except OSError as e:
        bound = e
    finally:
        for k in kids:
            try:
                os.kill(k, signal.SIGKILL)
            except ProcessLookupError:
                pass
    assert bound is None, f"port {port} still held by the run's workers: {bound}"
