"""The paper's experiment 3 over the PC link (cosim.pc_experiment, ``omnisopc pc
experiment3``), short: two goals of the point scenario, 3 s each, sent by the
PC client over a real loopback socket to ``omnisopc run point --listen`` in a
process of its own; each goal's settled error within the band derived from
the timing difference (docs/pc_link.md). ``make link-experiment`` is the full
one (eight goals, 15 s each)."""

import csv
import json

import pytest

from cosim.args import UserError
from cosim.cli import main
from cosim.pc import read_goals
from cosim.pc_experiment import scenario_goals, experiment3
from cosim.pc_link import RECORD_NAME, read_record
from cosim.scenario import load_scenario
from firmware.link import protocol as P

SC = load_scenario("point")


def test_two_goals_over_the_link_settle_as_the_scenario_driven_run(tmp_path):
    res = experiment3(tmp_path, goals=2, hold=3.0, settle=1.0)
    rows = res["rows"]
    assert [r["goal"] for r in rows] == [0, 1]
    for r in rows:
        assert r["samples"] == 1000
        assert r["link_pos"] <= r["pos_hi"]
    g0, g1 = rows
    # the first goal starts as the scenario's does: both ends of the band hold
    assert g0["pos_lo"] <= g0["link_pos"] <= g0["pos_hi"]
    assert g0["heading_lo"] <= g0["link_heading"] <= g0["heading_hi"]
    assert g0["pos_hi"] - g0["pos_lo"] < 0.1 * g0["scenario_pos"]      # a narrow band
    # the second starts from the first goal, nearer its own: ahead of the scenario's
    assert g1["start_error_m"] < 0.8 and g1["head_start_s"] > 0.5
    assert g1["link_pos"] < g1["scenario_pos"]
    assert res["within"]
    # the goals came from the scenario, through the PC's goals file, to the robot
    goals = read_goals(tmp_path / "goals.csv")
    assert goals == scenario_goals(SC, hold=3.0, count=2)
    rx = [P.decode(f, sender="pc") for d, c, f in read_record(tmp_path / "link" / RECORD_NAME)
          if d == "rx"]
    sent = [m.fields for m in rx if m.name == "set_goal"]
    assert sent == [dict(g, hold=0.0) for g in goals]
    assert {m.name for m in rx} == {"hello", "subscribe", "set_goal", "get_status"}
    # the PC's telemetry record: 50 Hz over the run
    tel = list(csv.reader((tmp_path / "telemetry.csv").read_text().splitlines()))
    assert tel[0][:3] == ["cycle", "t", "pose[0]"]
    assert abs(len(tel) - 1 - 50 * 7.0) <= 5
    m = json.loads((tmp_path / "link" / "metrics.json").read_text())
    assert m["firmware"]["link"]["timeouts"] == 0 and m["deadline_misses"] == 0
    assert (tmp_path / "experiment3.md").read_text().count("| yes |") == 2


@pytest.mark.parametrize("kw, expected", [
    (dict(scenario="limacon"), "reference.kind = 'limacon', expected 'point'"),
    (dict(goals=9), "--goals 9: expected 1..8"),
    (dict(hold=2.0, settle=2.0), "--settle 2.0: expected less than the hold of each goal"),
    (dict(hold=-1.0), "--hold: expected seconds > 0"),
])
def test_bad_experiment_options(kw, expected, tmp_path):
    with pytest.raises(UserError) as e:
        experiment3(tmp_path, **kw)
    assert expected in str(e.value), str(e.value)
    assert not (tmp_path / "link").exists()


def test_the_command_line_refuses_a_bad_goal_count(tmp_path, capsys):
    assert main(["pc", "experiment3", "--goals", "0", "--out", str(tmp_path)]) == 2
    assert "--goals" in capsys.readouterr().err
