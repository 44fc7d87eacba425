"""omnisopc sweep (cosim.sweep): points, draws, checks, a local Dask cluster of
two workers, failed runs as rows, pluggable executors, keyed resume."""

import csv
import json
from concurrent.futures import ThreadPoolExecutor

import pytest

from cosim import sweep
from cosim.cli import main
from cosim.scenario import load_scenario
from cosim.sweep import SweepError, parse_distribution, parse_values, plan, run_sweep

# as tests/test_cosim.py: a slow clock keeps the co-simulated runs short
SLOW = [("hardware.clock_hz", [4_000_000]), ("hardware.control_hz", [250])]


def _rows(out):
    with open(out / "results.csv", newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_values_and_distributions_parse_as_toml():
    assert parse_values("plant.m=20,40.5") == ("plant.m", [20, 40.5])
    assert parse_values("plant.payload=[{t=1.0,m=5.0}],[]") == \
        ("plant.payload", [[{"t": 1.0, "m": 5.0}], []])
    assert parse_values("plant.friction_model=coulomb,tanh") == \
        ("plant.friction_model", ["coulomb", "tanh"])
    assert parse_distribution("plant.m=uniform:20:60") == ("plant.m", ("uniform", 20.0, 60.0))
    assert parse_distribution("hardware.dac.bits=choice:10,12") == \
        ("hardware.dac.bits", ("choice", 10, 12))


@pytest.mark.parametrize("spec, msg", [
    ("plant.m", r"expected KEY=V1,V2"),
    ("plant.m=uniform:1", r"expected uniform:A:B with two finite numbers"),
    ("plant.m=uniform:5:1", r"expected LO < HI"),
    ("plant.m=gauss:0:1", r"unknown distribution 'gauss'"),
    ("plant.m=loguniform:0:1", r"expected 0 < LO"),
    ("plant.payload=step:20:60:5", r"expected step:MLO:MHI:TLO:THI with four finite"),
    ("plant.m=step:20:60:5:15", r"for plant.payload only"),
])
def test_bad_sweep_specs_name_the_value_and_what_was_expected(spec, msg):
    parse = parse_values if spec == "plant.m" else parse_distribution
    with pytest.raises(SweepError, match=msg):
        parse(spec)


def test_a_bad_key_stops_the_sweep_before_anything_runs(tmp_path):
    with pytest.raises(SweepError, match=r"plant\.mass: unknown key"):
        run_sweep("archimedes", out=tmp_path, grid=[("plant.mass", [30])],
                  executor=ThreadPoolExecutor(1))
    with pytest.raises(SweepError, match=r"plant\.m: expected a number > 0"):
        plan("archimedes", grid=[("plant.m", [30, -1])])
    assert not (tmp_path / "results.csv").exists()


def test_draws_depend_on_the_seed_and_index_only():
    rand = [("plant.friction_w", ("uniform", 0.0, 10.0)),
            ("controller.model.alpha", ("rel", -0.2, 0.2))]
    a = plan("archimedes", random=rand, samples=3, seed=7, duration=1.0)
    b = plan("archimedes", grid=[("plant.m", [30, 50])], random=rand, samples=3, seed=7,
             duration=1.0)
    draws = [t["overrides"]["plant.friction_w"] for t in a]
    assert len(set(draws)) == 3 and all(0 <= d < 10 for d in draws)
    # every grid point sees the same draws
    assert [t["overrides"]["plant.friction_w"] for t in b] == draws * 2
    alpha = load_scenario("archimedes").raw["controller"]["model"]["alpha"]
    assert all(0.8 * alpha <= t["overrides"]["controller.model.alpha"] <= 1.2 * alpha for t in a)
    assert [t["overrides"] for t in plan("archimedes", random=rand, samples=3, seed=8,
                                         duration=1.0)] != [t["overrides"] for t in a]


def test_a_payload_step_at_a_random_time():
    key, dist = parse_distribution("plant.payload=step:20:60:5:15")
    tasks = plan("limacon", random=[(key, dist)], samples=4, duration=1.0)
    m0 = load_scenario("limacon").plant.m
    for t in tasks:
        first, step = t["overrides"]["plant.payload"]
        assert first == {"t": 0.0, "m": m0}
        assert 5 <= step["t"] < 15 and 20 <= step["m"] < 60
    assert len({t["overrides"]["plant.payload"][1]["m"] for t in tasks}) == 4


def test_a_sweep_on_a_local_dask_cluster_of_two_workers(tmp_path):
    out = tmp_path / "dask"
    res = run_sweep("archimedes", out=out, mode="sampled", controllers=["improved", "polar"],
                    grid=[("plant.m", [30, 50])], duration=0.3, workers=2, progress=False)
    assert res["runs"] == 4 and res["failed"] == 0 and res["reused"] == 0
    rows = _rows(out)
    assert sorted((r["controller"], r["param:plant.m"]) for r in rows) == \
        [("improved", "30"), ("improved", "50"), ("polar", "30"), ("polar", "50")]
    for r in rows:
        assert r["error"] == "" and float(r["whole_rms_pos_err"]) > 0
        assert int(r["whole_samples"]) == 300
    # a heavier robot is tracked differently: the runs really took their overrides
    imp = {r["param:plant.m"]: r["whole_rms_pos_err"] for r in rows
           if r["controller"] == "improved"}
    assert imp["30"] != imp["50"]
    assert {"errors.png", "sensitivity.png"} <= {p.name for p in out.iterdir()}
    assert json.loads((out / "sweep.json").read_text())["metric"] == "whole_rms_pos_err"


def test_a_failed_run_is_a_row_and_any_executor_will_do(tmp_path):
    # the co-simulated SoPC drives a 12-bit DAC: the 10-bit point fails, the sweep goes on
    out = tmp_path / "fail"
    res = run_sweep("archimedes", out=out, mode="cosim", controllers=["polar"],
                    grid=SLOW + [("hardware.dac.bits", [10, 12])], duration=0.02,
                    executor=ThreadPoolExecutor(1), progress=False, plots=False)
    assert res["runs"] == 2 and res["failed"] == 1
    by = {r["param:hardware.dac.bits"]: r for r in _rows(out)}
    assert "a 12-bit DAC" in by["10"]["error"] and by["12"]["error"] == ""
    assert float(by["12"]["cpu_load_percent"]) > 0


def test_resume_reuses_a_run_only_when_its_key_matches(tmp_path):
    out = tmp_path / "resume"
    kw = dict(out=out, mode="ideal", controllers=["cartesian"], grid=[("plant.m", [30, 40])],
              executor=ThreadPoolExecutor(1), progress=False, plots=False)
    first = run_sweep("archimedes", duration=0.2, **kw)
    again = run_sweep("archimedes", duration=0.2, resume=True, **kw)
    assert again["reused"] == 2
    assert [r["whole_rms_pos_err"] for r in again["rows"]] == \
        [r["whole_rms_pos_err"] for r in first["rows"]]
    # another duration, another scenario text, another override: new runs
    assert run_sweep("archimedes", duration=0.3, resume=True, **kw)["reused"] == 0
    text = load_scenario("archimedes").raw["_text"]
    other = tmp_path / "other.toml"
    other.write_text(text.replace("duration = 60.0", "duration = 61.0"))
    assert run_sweep(str(other), duration=0.2, resume=True, **kw)["reused"] == 0
    kw["grid"] = [("plant.m", [30, 41])]
    assert run_sweep("archimedes", duration=0.2, resume=True, **kw)["reused"] == 1
    # without --resume, nothing is reused
    assert run_sweep("archimedes", duration=0.2, **kw)["reused"] == 0


def test_sweep_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "cli"
    rc = main(["sweep", "archimedes", "--mode", "ideal", "--controllers", "cartesian",
               "--grid", "plant.m=30,40", "--duration", "0.2", "--executor",
               "concurrent.futures:ThreadPoolExecutor", "--out", str(out), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "2 runs (0 reused, 0 failed)" in text and "cartesian  whole_rms_pos_err" in text
    rc = main(["sweep", "archimedes", "--grid", "plant.mass=1", "--out", str(out)])
    assert rc == 2
    assert "plant.mass: unknown key" in capsys.readouterr().err
    rc = main(["sweep", "archimedes", "--executor", "nowhere:Pool", "--out", str(out)])
    assert rc == 2
    assert "--executor 'nowhere:Pool'" in capsys.readouterr().err


def test_metric_columns_are_what_a_row_has():
    row = sweep.run_point(plan("archimedes", mode="ideal", controllers=["cartesian"],
                               duration=0.05)[0])
    assert row["error"] is None
    assert set(sweep.METRIC_COLUMNS) - set(row) == {"cpu_load_percent", "overruns",
                                                     "deadline_misses"}
