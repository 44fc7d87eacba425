"""Ideal-mode runner, metrics, compare, CLI (short durations)."""

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from cosim import ideal, plant
from cosim.cli import main
from cosim.compare import bandwidths, run_compare
from cosim.metrics import compute_metrics, errors
from cosim.runner import load_telemetry
from cosim.scenario import load_scenario


def test_run_folder_and_metrics(tmp_path):
    out = tmp_path / "run"
    res = ideal.run_ideal("limacon", "adaptive", duration=0.5, out=out, progress=False)
    for f in ("scenario.toml", "metrics.json", "telemetry.npz", "path.png", "errors.png",
              "estimates.png", "voltages.png"):
        assert (out / f).is_file(), f
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is True and m["controller"] == "adaptive" and m["u_max"] == 240.0
    tel, _ = load_telemetry(out / "telemetry.npz")
    assert tel["x"].shape == (1, 500, plant.N_STATES)
    one = {k: tel[k][0] for k in ("t", "x", "U", "U_demand", "est", "ref_pose")}
    again = compute_metrics(one, 240.0, 20.0)
    assert_allclose(m["whole"]["rms_pos_err"], again["whole"]["rms_pos_err"])
    pe, _ = errors(one)
    assert_allclose(m["whole"]["max_pos_err"], pe.max())
    assert m["whole"]["max_pos_err"] == pytest.approx(2.5)          # the 5.1 start error
    assert m["steady"]["samples"] == 0 and m["steady"]["rms_pos_err"] is None
    assert m["peak_abs_U"] == pytest.approx(min(240.0, m["peak_abs_U_demand"]))
    assert (m["rail_hit_fraction"] > 0.0) == (m["peak_abs_U_demand"] > 240.0)
    assert m["rail_hit_fraction"] <= 1.0
    assert m["final_m_hat"] == pytest.approx(tel["est"][0, -1, 0])
    assert (out / "scenario.toml").read_text().startswith("# Paper 5.1.1")


def test_interrupted_run_says_incomplete(tmp_path, monkeypatch):
    calls = {"n": 0}
    real = plant.native

    class Flaky:
        def __init__(self, params):
            self._p = real(params)

        def step(self, *a):
            calls["n"] += 1
            if calls["n"] > 120:
                raise KeyboardInterrupt
            return self._p.step(*a)

    monkeypatch.setattr(ideal.pl, "native", Flaky)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        ideal.run_ideal("limacon", "polar", duration=1.0, out=out, progress=False)
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is False and "KeyboardInterrupt" in m["error"]
    tel, _ = load_telemetry(out / "telemetry.npz")
    assert tel["t"].shape == (1, 121)
    assert np.all(np.isfinite(tel["x"]))
    assert not (out / "path.png").exists()


def test_continuous_mode_agrees_with_sampled():
    sc = load_scenario("rose4")
    case = sc.cases[0]
    a = ideal.run_case(sc, case, "adaptive", 1.0)
    b = ideal.run_case(sc, case, "adaptive", 1.0, continuous=True)
    assert a["x"].shape == b["x"].shape
    assert_allclose(a["t"], b["t"])
    d = np.hypot(*(a["x"][:, :2] - b["x"][:, :2]).T)
    assert np.max(d) < 2e-3


def test_point_scenario_runs_all_goals(tmp_path):
    res = ideal.run_ideal("point", "adaptive", duration=0.3, out=tmp_path / "p",
                          progress=False, plots=False)
    tel, _ = load_telemetry(tmp_path / "p" / "telemetry.npz")
    assert tel["x"].shape[:2] == (8, 300)
    assert list(tel["labels"]) == [f"goal{k}" for k in range(8)]
    assert set(res.metrics["per_case"]) == {f"goal{k}" for k in range(8)}
    # pooled max error is the maximum over the goals
    assert res.metrics["whole"]["max_pos_err"] == pytest.approx(
        max(c["whole"]["max_pos_err"] for c in res.metrics["per_case"].values()))


def test_compare_writes_table_with_same_limit(tmp_path):
    rows = run_compare("rose4", duration=0.4, out=tmp_path, progress=False)
    assert set(rows) == {"adaptive", "polar", "cartesian", "improved"}
    assert {r["u_max"] for r in rows.values()} == {24.0}
    md = (tmp_path / "rose4-compare" / "compare.md").read_text()
    for name in rows:
        assert f"| {name} |" in md
    assert "Feedback bandwidths" in md and "smoother" in md
    assert (tmp_path / "rose4-compare" / "compare.png").is_file()


def test_bandwidths_match_hand_values():
    sc = load_scenario("limacon")
    bw = bandwidths(sc)
    # translation channel: s^2 + (1 + 30/35) s + (30/35 + 1): |poles| = sqrt(65/35)
    assert bw["adaptive"]["closed_loop"][0] == pytest.approx(1.0, rel=0.1)
    assert bw["adaptive"]["closed_loop"][1] == pytest.approx(
        max(abs(np.roots([1, 1 + 30 / 0.93, 30 / 0.93 + 1]))))
    k = sc.raw["controller"]["polar"]["k"]            # the outer pole of each axis: k_i
    assert bw["polar"]["outer"] == (min(k), max(k))


def test_cli_ideal(tmp_path, capsys):
    rc = main(["ideal", "archimedes", "--controller", "cartesian", "--duration", "0.2",
               "--out", str(tmp_path / "c"), "--quiet"])
    assert rc == 0
    assert json.loads((tmp_path / "c" / "metrics.json").read_text())["complete"] is True
    assert "rms pos err" in capsys.readouterr().out
    assert main(["ideal", "nowhere", "--quiet"]) == 2
    assert "scenario 'nowhere' not found" in capsys.readouterr().err
