"""omnisopc tune (cosim.tune): the cost, the points, one tuning run end to end,
and writing the chosen values into scenario files."""

import math
import tomllib
from concurrent.futures import ThreadPoolExecutor

import pytest

from cosim import tune as T
from cosim.scenario import load_scenario
from cosim.sweep import SweepError

ROW = {"error": None, "steady_rms_pos_err": 0.002, "steady_rms_heading_err": 0.01,
       "u_variation": 480.0, "rail_hit_fraction": 0.05}


def test_the_cost_is_the_documented_sum():
    L, u_max = 0.23, 240.0
    want = 0.002 + L * 0.01 + T.RHO_U * 480.0 / u_max + T.RHO_RAIL * 0.05
    assert T.cost(ROW, L, u_max) == pytest.approx(want, rel=1e-15)
    assert T.cost({**ROW, "error": "RuntimeError: x"}, L, u_max) == math.inf
    assert T.cost({**ROW, "steady_rms_pos_err": None}, L, u_max) == math.inf


def test_points_are_the_shipped_values_then_a_latin_hypercube():
    space = T.SPACES["adaptive"]
    pts = T._points(space, 9, seed=3)
    assert pts[0] == {} and len(pts) == 9
    for j, c in enumerate(space):
        vals = [p[c.key] for p in pts[1:]]
        assert all(c.lo <= v <= c.hi * 1.0001 for v in vals)
        # one point in each of the 8 strata of the (log) range
        u = sorted((math.log(v) - math.log(c.lo)) / (math.log(c.hi) - math.log(c.lo))
                   for v in vals)
        assert [int(x * 8 + 1e-3) for x in u] == list(range(8)) or \
            [min(7, int(x * 8)) for x in u] == list(range(8))
    assert T._points(space, 9, seed=3) == pts and T._points(space, 9, seed=4) != pts
    vec = T.SPACES["improved"][3]
    assert vec.vector and len({tuple(p[vec.key]) for p in T._points(T.SPACES["improved"],
                                                                      4, 0)[1:]}) == 3


def test_set_value_keeps_the_section_and_notes_the_old_value():
    text = ('[controller.adaptive]\nlambda_c = 0.2           # open choice\n'
            '[controller.improved]\nlambda_c = 50.0\n')
    out = T.set_value(text, "controller.adaptive.lambda_c", 5.0)
    assert "lambda_c = 5.0  # tuned (omnisopc tune; was 0.2); open choice" in out
    assert tomllib.loads(out)["controller"]["improved"]["lambda_c"] == 50.0
    again = T.set_value(out, "controller.adaptive.lambda_c", 6.0)
    assert "lambda_c = 6.0  # tuned (omnisopc tune; was 5.0); open choice" in again
    with pytest.raises(SweepError, match="controller.adaptive.k9: no such line"):
        T.set_value(text, "controller.adaptive.k9", 1.0)


def test_a_tuning_run_end_to_end(tmp_path):
    # a short scenario whose settled window fits in 0.6 s, and a budget of 3
    text = load_scenario("archimedes").raw["_text"].replace("steady_from = 20.0",
                                                            "steady_from = 0.3")
    sc = tmp_path / "short.toml"
    sc.write_text(text)
    res = T.tune("cartesian", budget=3, duration=0.6, tuning=(str(sc),), validation=(str(sc),),
                 out=tmp_path / "tune", executor=ThreadPoolExecutor(2), progress=False)
    assert res["failed_points"] == 0
    ref, ch = res["reference"], res["chosen"]
    shipped = load_scenario(sc).raw["controller"]["cartesian"]
    assert ref["values"] == {"controller.cartesian.kp": list(shipped["kp"]),
                             "controller.cartesian.ki": list(shipped["ki"])}
    assert ch["cost_mm"] <= ref["cost_mm"]
    rows = (tmp_path / "tune" / "cartesian" / "evaluations.csv").read_text().splitlines()
    assert len(rows) == 4 and rows[0].startswith("point,controller.cartesian.kp")
    v = res["validation_mm"]["archimedes"]
    assert v["reference_mm"] == pytest.approx(ref["cost_mm"], rel=1e-12)
    assert v["tuned_mm"] == pytest.approx(ch["cost_mm"], rel=1e-12)
    assert (tmp_path / "tune" / "cartesian" / "cost.png").is_file()
    # validated on the scenario it was tuned on: taken if it is not the reference
    assert res["accepted"] == (ch["point"] != 0)
    assert res["values"] == (ch["values"] if res["accepted"] else ref["values"])
    # the chosen values into a copy of the scenario: it loads with them
    T.apply(ch["values"], files=[sc])
    got = load_scenario(sc).raw["controller"]["cartesian"]
    assert list(got["kp"]) == ch["values"]["controller.cartesian.kp"]
    assert f"# tuned (omnisopc tune; was {T._fmt_toml(list(shipped['kp']))})" in sc.read_text()


def test_apply_writes_nothing_unless_every_file_takes_it(tmp_path):
    good = tmp_path / "a.toml"
    good.write_text(load_scenario("limacon").raw["_text"])
    bad = tmp_path / "b.toml"
    bad.write_text("[scenario]\nname = 'x'\n")
    before = good.read_text()
    with pytest.raises(SweepError, match="no such line"):
        T.apply({"controller.adaptive.lambda_c": 5.0}, files=[good, bad])
    assert good.read_text() == before
