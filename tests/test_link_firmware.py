"""The firmware's PC link (firmware.link.comm, firmware.drivers.link): real
protocol frames through the link core's registers, in closed-loop runs on
the model backend inside the native engine (cosim/csrc/engine/link_stream.hpp).
"""

import math
import zlib

import numpy as np
import pytest

from cosim.engine import LinkPort, hardware_side
from cosim.model_backend import ModelBackend
from cosim.pc_link import LinkIO
from cosim.run import run_case_cosim
from cosim.scenario import load_scenario
from cosim import plant as pl
from cosim.analog import AnalogParams
from cosim.encoder import EncoderParams
from firmware.app import AppConfig, TELEMETRY_FIELDS
from firmware.cost import NIOS2F_FPH2_50MHZ
from firmware.link import protocol as P
from firmware.link.comm import token_digest
from hdl.spec.soc import SoPCConfig, memory_map

SC = load_scenario("archimedes")
PERIOD = SC.hardware.clock_hz // SC.hardware.control_hz
HELLO = P.encode("hello", 1, version=1, token="", client="test")


class Script(LinkIO):
    """Frames pushed at given control periods (each once the RX buffer is
    free), and the firmware's replies decoded."""

    def __init__(self, plan):
        super().__init__()
        self.plan = sorted(plan, key=lambda e: e[0])      # (period index, frame)
        self.k = 0

    def period(self, now):
        self.collect()
        self.k += 1
        if self.plan and self.plan[0][0] <= self.k and self.rx_free():
            self.deliver(self.plan.pop(0)[1])

    def replies(self):
        return [(c, P.decode(f, sender="robot")) for c, f in self.tx]


def run(plan, duration=0.4, **cfg):
    link = Script(plan)
    app_config = dict(link_timeout_ms=cfg.pop("timeout_ms", 500.0),
                      link_ramp_ms=cfg.pop("ramp_ms", 50.0), **cfg)
    tel, rep = run_case_cosim(SC, SC.cases[0], SC.controller, duration, link=link,
                              app_config=app_config)
    return link, tel, rep


def by_seq(link):
    return {m.seq: m for _, m in link.replies() if m.name != "telemetry"}


def test_the_engine_stream_drives_rx_bytes_on_the_cycles_of_the_python_backend():
    """The C++ LinkStream and HardwareBackend.push_rx_frame put a frame in on the
    same cycles: the rx_frame flag and the bytes read back agree."""
    config = SoPCConfig(clock_hz=SC.hardware.clock_hz)
    mm = memory_map(config)
    link = mm["link"]
    addr = {r.name: link.base + r.offset for r in link.registers}
    frame = bytes(range(7, 7 + 45))

    def side(backend, use_link):
        enc = EncoderParams(lines=500, gear_ratio=20.0)
        return hardware_side(backend=backend, config=config, plant_params=SC.plant,
                             x0=pl.initial_state((1.0, 0.0, 0.0), params=SC.plant),
                             encoders=[enc] * 3, analog=AnalogParams(clock_hz=config.clock_hz),
                             plant_step=PERIOD // 2, link=use_link)

    def session(s, push):
        s.advance_masked(100)
        first = push(frame)
        seen = None
        for _ in range(40):
            s.advance_masked(3)
            if seen is None and s.read32(addr["flags"])[0] & 1:
                seen = s.now()
        n = s.read32(addr["rx_len"])[0]
        words = [s.read32(addr["rx_data"])[0] for _ in range((n + 3) // 4)]
        return first, seen, n, b"".join(w.to_bytes(4, "little") for w in words)[:n]

    native = side("model", True)
    be = ModelBackend(config)
    python = side(be, False)
    a = session(native, LinkPort(native, config).push_rx_frame)
    b = session(python, be.push_rx_frame)
    assert a == b
    assert a[2:] == (len(frame), frame)


def test_no_link_no_comm_task():
    _tel, rep = run_case_cosim(SC, SC.cases[0], SC.controller, 0.05)
    names = [t["name"] for t in rep["rtos"]["tasks"]]
    assert "comm" not in names and "link" not in rep


def test_session_replies_and_refusals_change_nothing():
    bad_crc = bytearray(P.encode("get_status", 9))
    bad_crc[-1] ^= 0xFF
    # an unknown message type, with its CRC right
    unknown = P.encode("get_status", 10)[:3] + b"\x42" + P.encode("get_status", 10)[4:-4]
    unknown += zlib.crc32(unknown).to_bytes(4, "big")
    plan = [(2, P.encode("set_goal", 2, r=1.0, phi=0.0, theta=0.0, hold=0.0)),   # no session
            (4, P.encode("hello", 3, version=1, token="wrong", client="x")),
            (6, HELLO),
            (8, P.encode("set_goal", 4, r=0.0, phi=0.0, theta=0.0, hold=0.0)),   # r = 0
            (10, bytes(bad_crc)),
            (12, unknown),
            (14, P.encode("subscribe", 5, rate_hz=5, signals=1 << 20)),          # no signal 20
            (16, P.encode("get_status", 6)),
            (18, P.encode("start", 7)),                                          # nothing loaded
            (20, P.encode("set_gains", 8, controller="adaptive",
                          gains=[dict(name="k1", value=(-1.0, 1.0, 1.0))])),
            (22, P.encode("set_gains", 11, controller="polar",
                          gains=[dict(name="k", value=(1.0, 1.0, 1.0))]))]
    link, tel, rep = run(plan, duration=0.1)
    r = by_seq(link)
    assert r[2].name == "error" and r[2].fields["code"] == P.ERRORS["state"]
    assert "hello" in r[2].fields["message"]
    assert r[3].fields["code"] == P.ERRORS["auth"] and r[3].fields["field"] == "token"
    assert r[1].name == "hello_reply"
    hr = r[1].fields
    assert hr["controller"] == "adaptive" and hr["control_hz"] == SC.hardware.control_hz
    assert [(s["name"], s["width"]) for s in hr["signals"]] == list(TELEMETRY_FIELDS)
    assert r[4].fields["code"] == P.ERRORS["field"] and r[4].fields["field"] == "r"
    assert "0.0" in r[4].fields["message"]
    crc = [m for c, m in link.replies() if m.name == "error" and "CRC" in m.fields["message"]]
    assert len(crc) == 1 and crc[0].seq == 9
    assert r[10].fields["code"] == P.ERRORS["type"] and "0x42" in r[10].fields["message"]
    assert r[5].fields["field"] == "signals"
    st = r[6]
    assert st.name == "status" and st.fields["state"] == 2       # tracking the scenario's
    assert r[7].fields["code"] == P.ERRORS["state"]
    assert r[8].fields["field"].startswith("gains[0].value") and "-1.0" in \
        r[8].fields["message"]
    assert r[11].fields["field"] == "controller" and "adaptive" in r[11].fields["message"]
    lk = rep["link"]
    assert lk["errors"] == 9 and lk["gains"] == {} and lk["subscribed_hz"] == 0
    # nothing changed: the firmware follows the scenario's reference throughout
    ref = SC.cases[0].reference
    from firmware.c import CTrajectory                # the C firmware's reference, float32
    at = CTrajectory(ref).at_float32
    want = [at(c / SC.hardware.clock_hz)[3] for c in tel["snap_cycle"]]
    np.testing.assert_array_equal(tel["ctrl_ref_pose"], np.array(want))


@pytest.mark.parametrize("rate", [50, 200])
def test_telemetry_at_the_subscribed_rate_carries_the_records(rate):
    mask = (1 << 0) | (1 << 3) | (1 << 6)               # job, dac_cycle, pose
    link, tel, rep = run([(1, HELLO), (2, P.encode("subscribe", 2, rate_hz=rate,
                                                   signals=mask))], duration=0.3)
    frames = [(c, m) for c, m in link.replies() if m.name == "telemetry"]
    span = 0.3 - 2 * PERIOD / SC.hardware.clock_hz
    assert abs(len(frames) - rate * span) <= 2
    rows = {int(c): i for i, c in enumerate(tel["dac_cycle"])}
    for _, m in frames:
        i = rows[m.fields["cycle"]]
        job, dac, x, y, th = m.fields["values"]
        assert dac == m.fields["cycle"] and job == i + 1
        assert (x, y, th) == tuple(tel["odo_pose"][i])
    assert rep["link"]["telemetry"] == len(frames)


def test_a_busy_link_costs_cpu_and_latency():
    _, _, quiet = run([(1, HELLO)], duration=0.3)
    _, _, busy = run([(1, HELLO), (2, P.encode("subscribe", 2, rate_hz=1000,
                                               signals=(1 << len(TELEMETRY_FIELDS)) - 1))],
                     duration=0.3)
    assert busy["rtos"]["cpu_usage_pct"] > quiet["rtos"]["cpu_usage_pct"] + 5
    comm = {t["name"]: t for t in busy["rtos"]["tasks"]}["comm"]
    c = NIOS2F_FPH2_50MHZ
    assert comm["cycles"] > 250 * (c.lwip_tx_frame + 100 * (c.lwip_per_byte + c.crc32_per_byte))


def test_set_goal_then_silence_stops_the_robot_safely():
    link, tel, rep = run([(1, HELLO), (3, P.encode("set_goal", 2, r=0.4, phi=0.3, theta=0.2,
                                                   hold=0.0))],
                         duration=0.45, timeout_ms=200.0, ramp_ms=50.0)
    lk = rep["link"]
    assert lk["timeouts"] == 1 and lk["stop_reason"] == "link timeout"
    assert lk["state"] == "fault"
    goal = [i for i, p in enumerate(tel["ctrl_ref_pose"]) if
            np.allclose(p, (0.4 * math.cos(0.3), 0.4 * math.sin(0.3), 0.2))]
    assert goal and goal[0] <= 4
    t = tel["t"]
    t_goal = t[goal[0]]
    U = np.abs(tel["U"]).max(axis=1)
    # commanded until the timeout, 0 V after the 50 ms ramp, a ramp in between
    assert U[(t > t_goal + 0.05) & (t < t_goal + 0.19)].max() > 1.0
    assert U[t > t_goal + 0.2 + 0.05 + 0.003].max() == 0.0
    ramp = U[(t > t_goal + 0.201) & (t < t_goal + 0.25)]
    assert ramp.max() > 0 and np.all(np.diff(ramp) <= 1e-12 + 0.02 * ramp[:-1])
    assert rep["watchdog_fault"] is None and not lk["watchdog_withheld"]


def test_stop_ramps_to_idle_and_waypoints_follow_their_holds():
    pts = [dict(r=0.3, phi=0.0, theta=0.0, hold=0.05), dict(r=0.5, phi=1.0, theta=0.5,
                                                              hold=0.0)]
    plan = [(1, HELLO), (2, P.encode("load_waypoints", 2, points=pts)),
            (3, P.encode("start", 3)), (150, P.encode("stop", 4))]
    link, tel, rep = run(plan, duration=0.3, ramp_ms=40.0)
    r = by_seq(link)
    assert [r[s].name for s in (2, 3, 4)] == ["ack"] * 3
    ref = tel["ctrl_ref_pose"]
    t = tel["t"]
    t3 = link.rx[2][0] / SC.hardware.clock_hz
    first = (0.3, 0.0, 0.0)
    second = (0.5 * math.cos(1.0), 0.5 * math.sin(1.0), 0.5)
    assert np.allclose(ref[(t > t3 + 0.002) & (t < t3 + 0.049)], first)
    assert np.allclose(ref[(t > t3 + 0.052) & (t < t3 + 0.1)], second)
    t4 = link.rx[3][0] / SC.hardware.clock_hz
    U = np.abs(tel["U"]).max(axis=1)
    assert U[t > t4 + 0.045].max() == 0.0
    assert rep["link"]["state"] == "idle" and rep["link"]["stop_reason"] == "stop"


def test_set_gains_goes_through_the_controllers_checks():
    plan = [(1, HELLO), (2, P.encode("set_gains", 2, controller="adaptive",
                                     gains=[dict(name="lambda_m", value=(0.5,))]))]
    link, tel, rep = run(plan, duration=0.1)
    assert by_seq(link)[2].name == "ack"
    assert rep["link"]["gains"] == {"lambda_m": 0.5}


def test_configuration_errors():
    with pytest.raises(ValueError, match="link_timeout_ms 0"):
        AppConfig(link=True, link_timeout_ms=0)
    with pytest.raises(ValueError, match="link_token_sha256 'abc'"):
        AppConfig(link_token_sha256="abc")
    assert token_digest("") == "" and len(token_digest("t")) == 64


def test_the_scenario_key_runs_the_link_without_a_client(tmp_path):
    from cosim.run import run_cosim
    from cosim.scenario import scenario_from_text
    text = SC.raw["_text"] + "\n[link]\nenabled = true\ntimeout_ms = 100\n"
    res = run_cosim(scenario_from_text(text), duration=0.05, out=tmp_path / "r", ideal=False,
                    plots=False, progress=False)
    fw = res.metrics["firmware"]
    assert fw["link"]["session"] is False and fw["link"]["rx_frames"] == 0
    assert "comm" in [t["name"] for t in fw["rtos"]["tasks"]]
    assert res.metrics["provenance"]["options"]["link"]["link_timeout_ms"] == 100.0
    assert (tmp_path / "r" / "link.jsonl").read_text() == ""
