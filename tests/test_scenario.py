"""Scenario loading and validation messages."""

import copy
import math
import re
import tomllib
from importlib import resources

import pytest

from cosim.scenario import (CONTROLLER_NAMES, ScenarioError, load_scenario, parse_scenario,
                            scenario_names)


def shipped(name):
    return tomllib.loads((resources.files("cosim") / "scenarios" / f"{name}.toml").read_text())


def test_shipped_scenarios_load():
    names = scenario_names()
    assert {"limacon", "rose", "point", "archimedes", "rose4"} <= set(names)
    for n in names:
        sc = load_scenario(n)
        assert sc.name == n
        assert sc.hardware.clock_hz % sc.hardware.control_hz == 0
        assert len(sc.cases) >= 1


def test_paper_values_in_limacon():
    sc = load_scenario("limacon")
    p = sc.plant
    assert (p.L, p.R, p.m, p.J, p.alpha, p.beta) == (0.23, 0.0508, 35.0, 0.93, 0.757, 25.74)
    assert [(e.t, e.m) for e in p.payload] == [(0.0, 41.0), (15.0, 35.0)]
    assert sc.gains["adaptive"]["k1"] == (1.0, 1.0, 1.0)
    assert sc.gains["adaptive"]["k2"] == (30.0, 30.0, 30.0)
    assert sc.comparison == "polar" and load_scenario("rose").comparison == "cartesian"
    assert sc.cases[0].pose0 == (1.0, 0.0, 0.0)
    assert sc.hardware.dt == 1e-3
    assert sc.hardware.cycles_per_sample == 50_000


def test_point_scenario_has_eight_goals_starting_at_their_angle():
    sc = load_scenario("point")
    assert len(sc.cases) == 8
    for k, case in enumerate(sc.cases):
        a = k * math.pi / 4
        x, y, th = case.pose0
        assert math.isclose(math.hypot(x, y), 0.01) and th == 0.0
        assert math.isclose(math.atan2(y, x) % (2 * math.pi), a, abs_tol=1e-12)
        zd = case.reference.at(3.0).Zd
        assert math.isclose(zd[0], 1.0) and math.isclose(zd[2], math.pi / 2)


def test_load_by_path(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text((resources.files("cosim") / "scenarios" / "limacon.toml").read_text())
    assert load_scenario(p).name == "limacon"
    assert load_scenario(str(p)).source == str(p)


def _mutated(path, value=None, delete=False):
    d = copy.deepcopy(shipped("limacon"))
    *head, last = path.split(".")
    t = d
    for k in head:
        t = t.setdefault(k, {})
    if delete:
        del t[last]
    else:
        t[last] = value
    return d


@pytest.mark.parametrize("path, value, message", [
    ("controller.adaptive.k1", [1, 1], r"^controller\.adaptive\.k1: expected 3 numbers > 0, got \[1, 1\]$"),
    ("controller.adaptive.k1", [1, -1, 1], r"^controller\.adaptive\.k1: expected 3 numbers > 0, got \[1, -1, 1\]$"),
    ("controller.adaptive.lambda_m", "fast", r"^controller\.adaptive\.lambda_m: expected a number >= 0, got 'fast'$"),
    ("plant.m", -3.0, r"^plant\.m: expected a number > 0, got -3\.0$"),
    ("plant.slip", 1, r"^plant\.slip: expected true or false, got 1$"),
    ("plant.friction_model", "stribeck", r"^plant\.friction_model: expected one of \['tanh', 'coulomb'\], got 'stribeck'$"),
    ("hardware.control_hz", 1000.0, r"^hardware\.control_hz: expected an integer in 1\.\.100000, got 1000\.0$"),
    ("hardware.control_hz", 1024, r"^hardware\.control_hz: expected a divisor of hardware\.clock_hz \(50000000\), got 1024$"),
    ("hardware.dac.bits", 40, r"^hardware\.dac\.bits: expected an integer in 1\.\.24, got 40$"),
    ("hardware.drive.u_max", 0, r"^hardware\.drive\.u_max: expected a number > 0, got 0$"),
    ("hardware.qep.tdm", "yes", r"^hardware\.qep\.tdm: expected true or false, got 'yes'$"),
    # the list is the registry's (the shipped four first), whatever else is registered
    ("scenario.controller", "pid", rf"^scenario\.controller: expected one of {re.escape(str(list(CONTROLLER_NAMES)))}, got 'pid'$"),
    ("reference.kind", "spiral", r"^reference\.kind: expected one of \['limacon', 'rose', 'archimedes', 'point'\]"),
    ("initial.phi", "goal", r'^initial\.phi: expected a number \("goal" only with reference\.kind = "point"\)'),
    ("controller.adaptive.variant", "new", r"^controller\.adaptive\.variant: expected one of \['literal', 'paper'\], got 'new'$"),
    ("controller.improved.m_bounds", [5, 1], r"^controller\.improved\.m_bounds: expected \[low, high\] with 0 <= low < high, got \[5, 1\]$"),
    ("controller.wheel_pi.anti_windup", "hard", r"^controller\.wheel_pi\.anti_windup: expected one of \['conditional', 'none'\], got 'hard'$"),
    ("controller.polar.float32", 1, r"^controller\.polar\.float32: expected true or false, got 1$"),
])
def test_bad_values_name_the_key(path, value, message):
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(_mutated(path, value))


def test_unknown_key():
    with pytest.raises(ScenarioError, match=r"^controller\.gains: unknown key, expected one of "
                                            + re.escape(str(sorted(CONTROLLER_NAMES + ("model", "wheel_pi")))) + "$"):
        parse_scenario(_mutated("controller.gains", {"k1": [1, 1, 1]}))
    with pytest.raises(ScenarioError, match=r"^plant\.mass: unknown key"):
        parse_scenario(_mutated("plant.mass", 35.0))


def test_missing_keys():
    with pytest.raises(ScenarioError, match=r"^scenario\.duration: missing required key$"):
        parse_scenario(_mutated("scenario.duration", delete=True))
    with pytest.raises(ScenarioError, match=r"^reference\.b: missing required key for reference\.kind = 'limacon'$"):
        parse_scenario(_mutated("reference.b", delete=True))


def test_payload_validation():
    d = shipped("limacon")
    d["plant"]["payload"] = [{"t": 5.0, "m": 41.0}, {"t": 1.0, "m": 35.0}]
    with pytest.raises(ScenarioError, match=r"^plant\.payload: expected events sorted by t, got times \[5\.0, 1\.0\]$"):
        parse_scenario(d)
    d["plant"]["payload"] = [{"t": 0.0, "mass": 41.0}]
    with pytest.raises(ScenarioError, match=r"^plant\.payload\[0\]\.mass: unknown key"):
        parse_scenario(d)


def test_stall_validation():
    d = shipped("limacon")
    d["plant"]["stall"] = [{"t": 5.0, "wheel": 2}]
    with pytest.raises(ScenarioError, match=r"^plant\.stall: expected plant\.slip = true"):
        parse_scenario(d)
    d["plant"]["slip"] = True
    assert [(s.t, s.wheel) for s in parse_scenario(d).plant.stall] == [(5.0, 2)]
    d["plant"]["stall"] = [{"t": 5.0, "wheel": 4}]
    with pytest.raises(ScenarioError, match=r"^plant\.stall\[0\]\.wheel: expected 1, 2 or 3"):
        parse_scenario(d)


def test_unknown_scenario_name():
    with pytest.raises(ScenarioError, match=r"scenario 'nowhere' not found, expected a path or one of \["):
        load_scenario("nowhere")


def test_error_is_value_error():
    assert issubclass(ScenarioError, ValueError)


def test_defaults_fill_in():
    d = {"scenario": {"name": "mini", "duration": 1.0},
         "initial": {"r": 1.0},
         "reference": {"kind": "limacon", "a": 2.0, "b": 1.5}}
    sc = parse_scenario(d)
    assert sc.hardware.clock_hz == 50_000_000 and sc.hardware.control_hz == 1000
    assert sc.hardware.u_max == 24.0 and sc.hardware.dac_bits == 12
    assert sc.hardware.qep_tdm is False and sc.hardware.sopc().qep_tdm is False
    assert sc.plant.m == 35.0 and sc.plant.payload == ()
    assert sc.controller == "adaptive" and sc.steady_from == 20.0


def test_the_qep_block_from_the_file_and_from_with_rates():
    from cosim.scenario import with_rates
    sc = parse_scenario(_mutated("hardware.qep.tdm", True))
    assert sc.hardware.qep_tdm and sc.hardware.sopc().qep_tdm
    assert with_rates(sc, qep="channel").qep_tdm is False
    assert with_rates(load_scenario("rose"), qep="tdm").sopc().qep_tdm is True
    with pytest.raises(ScenarioError, match=r"^qep 'fast': expected one of \['channel', 'tdm'\]$"):
        with_rates(sc, qep="fast")
