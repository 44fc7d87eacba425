"""``omnisopc paper``: the job plan, the report's targets and verdict logic, and
one short real run through every mode."""

import argparse
import csv
import json

import pytest

from cosim import paper
from cosim.cli import main as cli_main
from cosim.scenario import ScenarioError


def _m(steady, whole=0.5, u_var=10.0, per_case=None):
    m = {"steady": {"rms_pos_err": steady, "max_pos_err": steady}, "whole": {"rms_pos_err": whole},
         "u_variation": u_var, "peak_abs_U": 24.0, "rail_hit_fraction": 0.0}
    if per_case:
        m["per_case"] = per_case
    return m


def test_targets_absolute_per_goal_and_relative():
    res = {("point", "improved", "cosim"): _m(0.0005, per_case={"goal0": _m(0.001),
                                                                 "goal1": _m(0.0021)}),
           ("archimedes", "improved", "cosim"): _m(0.0004),
           ("limacon", "improved", "cosim"): _m(0.0001),
           ("limacon", "adaptive", "continuous"): _m(0.18)}
    lines, met = paper._targets(res, ["point", "archimedes", "limacon"],
                                {"point": True, "archimedes": True, "limacon": True})
    text = "\n".join(lines)
    assert "| point | settled RMS, goal0 | 1.00 | ≤ 2 mm | yes |" in text
    assert "| point | settled RMS, goal1 | 2.10 | ≤ 2 mm | NO |" in text
    assert "| archimedes | settled RMS | 0.40 | ≤ 2 mm | yes |" in text
    assert "| limacon | settled RMS vs the paper's law in continuous time | 0.10 | < 180.00 mm | yes |" \
        in text
    assert met == "3 of 4 targets met."
    lines, met = paper._targets(res, ["archimedes"], {"archimedes": False})
    assert "not evaluated" in lines[-1] and met == "No target evaluated."


def test_verdict_counts_scenarios_where_a_law_beats_both_baselines():
    res = {}
    for name, (ad, im, po, ca) in {"a": (0.1, 0.001, 0.03, 0.02),
                                   "b": (0.01, 0.001, 0.03, 0.02)}.items():
        for c, v in zip(("adaptive", "improved", "polar", "cartesian"), (ad, im, po, ca)):
            res[(name, c, "cosim")] = _m(v)
    assert paper._holds(res, ["a", "b"], "cosim", "adaptive") == (1, 2)
    assert paper._holds(res, ["a", "b"], "cosim", "improved") == (2, 2)
    text = "\n".join(paper._verdict(res, ["a"], "cosim"))
    assert "does NOT hold here" in text and "better than both" in text


def test_plan_has_every_mode_and_runs_longest_first(tmp_path):
    specs = paper._plan(tmp_path, ["rose4", "point"], ["adaptive", "improved"], "model", None,
                        None, None, True)
    kinds = {(s["scenario"], s["controller"], s["kind"]) for s in specs}
    assert ("rose4", "adaptive", "continuous") in kinds
    assert ("rose4", "improved", "continuous") not in kinds
    assert {k for _, _, k in kinds} == {"cosim", "ideal", "continuous", "matched", "ablation"}
    costs = [s["cost"] for s in specs]
    assert costs == sorted(costs, reverse=True)
    cos = [s for s in specs if s["kind"] == "cosim" and s["scenario"] == "point"]
    assert all(s["duration"] == 15.0 for s in cos)


def test_short_paper_run_writes_the_report(tmp_path):
    out = tmp_path / "paper"
    log = []
    report = paper.run_paper(out=out, scenarios=["rose4"], controllers=list(paper.CONTROLLER_NAMES),
                             duration=0.05, jobs=1, log=log.append)
    text = report.read_text()
    for head in ("## Targets (issue 10)", "## Equal voltage limits",
                 "## Matched feedback bandwidth", "## Ablations of the improved law",
                 "## Verdict on the paper's claim"):
        assert head in text
    assert "| rose4 | improved | cosim |" in text
    assert "| rose4 | adaptive | continuous |" in text
    assert "not evaluated" in text            # 0.05 s ends before the settled window
    data = json.loads((out / "report.json").read_text())
    co = data["rose4/improved/cosim"]
    assert co["complete"] is True and co["duration"] == 0.05
    assert "rose4/improved/ablation:friction" in data
    assert (out / "rose4-improved" / "cosim" / "metrics.json").is_file()
    assert any("[" in line and "cosim" in line for line in log)
    # an interrupted report goes on: complete runs are reused, not run again
    log.clear()
    paper.run_paper(out=out, scenarios=["rose4"], controllers=list(paper.CONTROLLER_NAMES),
                    duration=0.05, jobs=1, resume=True, log=log.append)
    done = [line for line in log if line.startswith("paper: [")]
    assert done and all("(reused)" in line for line in done)
    assert report.read_text().split("Wall time")[1].split("## Ablations")[1] == \
        text.split("Wall time")[1].split("## Ablations")[1]
    # a different duration is not the same run
    (out / "rose4-polar" / "matched" / "metrics.json").write_text('{"complete": true, "duration": 9}')
    log.clear()
    again = paper.run_paper(out=out, scenarios=["rose4"], controllers=["polar"], duration=0.05,
                            jobs=1, report_only=True, log=log.append, ablations=False)
    assert "| rose4 | polar | cosim |" in again.read_text()
    assert "| rose4 | polar | matched |" not in again.read_text()
    assert log == [f"paper: report from 2 of 3 runs in {out}"]


def test_resume_reuses_only_the_same_job(tmp_path, monkeypatch):
    """A run is reused only for the same job: the same mode, backend, cases,
    duration, scenario text and code. (Before, a complete run of the right
    duration was reused for any request: a one-goal run on the model backend
    for all eight goals on pysim, then labelled pysim.)"""
    spec = {"scenario": "rose4", "controller": "polar", "kind": "ideal", "duration": 0.02,
            "out": str(tmp_path / "run"), "resume": True}
    m = paper._job(spec)
    assert m["complete"] is True and not m.get("reused")
    assert paper._reuse(spec)["reused"] is True
    for change in ({"kind": "continuous"}, {"backend": "pysim"}, {"cases": [0]},
                   {"controller": "improved"}, {"scenario": "rose"}):
        assert paper._reuse({**spec, **change}) is None, change
    # another scenario text under the same name, or other code: not the same run
    ident = json.loads((tmp_path / "run" / paper.JOB_FILE).read_text())
    monkeypatch.setattr(paper, "_identity", lambda s: {**ident, "git_commit": "0" * 40})
    assert paper._reuse(spec) is None
    monkeypatch.setattr(paper, "_identity", lambda s: {**ident, "scenario_sha256": "x"})
    assert paper._reuse(spec) is None
    # a run folder without the job record (an older run) is not trusted
    monkeypatch.undo()
    (tmp_path / "run" / paper.JOB_FILE).unlink()
    assert paper._reuse(spec) is None


def test_a_failed_run_does_not_stop_the_others(tmp_path, monkeypatch):
    """One run that raises is a line in the report (and in report.json's
    "failed"), the other runs complete, and the command exits 1."""
    real = paper._job

    def job(spec):
        if spec["kind"] == "matched":
            raise RuntimeError("plant diverged")
        return real(spec)
    monkeypatch.setattr(paper, "_job", job)
    out = tmp_path / "paper"
    log = []
    report = paper.run_paper(out=out, scenarios=["rose4"], controllers=["polar"],
                             duration=0.02, jobs=1, ablations=False, log=log.append)
    text = report.read_text()
    assert "## Failed runs" in text
    assert "- rose4-polar matched (0.02 s): `RuntimeError: plant diverged`" in text
    data = json.loads((out / "report.json").read_text())
    assert data["failed"] == {"rose4-polar matched (0.02 s)": "RuntimeError: plant diverged"}
    assert data["rose4/polar/cosim"]["complete"] is True
    assert data["rose4/polar/ideal"]["complete"] is True
    assert any(line.startswith("paper: FAILED rose4-polar matched") for line in log)
    # the command says so and exits 1
    args = paper.add_parser(argparse.ArgumentParser().add_subparsers()).parse_args(
        ["--out", str(out), "--scenarios", "rose4", "--controllers", "polar", "--jobs", "1",
         "--duration", "0.02", "--no-ablations", "--quiet"])
    assert paper._cmd(args) == 1


def test_bad_arguments_are_refused(capsys, tmp_path):
    out = tmp_path / "never"
    with pytest.raises(ScenarioError, match=r"paper scenario 'moon', expected one of"):
        paper.run_paper(out=out, scenarios=["moon"], jobs=1)
    with pytest.raises(ScenarioError, match=r"paper jobs 0, expected an integer >= 1"):
        paper.run_paper(out=out, scenarios=["rose4"], jobs=0)
    with pytest.raises(ScenarioError, match=r"paper controller 'pid', expected one of"):
        paper.run_paper(out=out, controllers=["pid"], jobs=1)
    assert not out.exists()
    assert cli_main(["paper", "--jobs", "zero"]) == 2
    assert "--jobs: expected an integer >= 1, got 'zero'" in capsys.readouterr().err
    assert cli_main(["paper", "--duration", "-1"]) == 2
    assert "--duration: expected seconds > 0 (a finite number) or 'full', got '-1'" in \
        capsys.readouterr().err


def test_the_report_has_the_robustness_study(tmp_path):
    out = tmp_path / "paper"
    log = []
    report = paper.run_paper(out=out, scenarios=["rose4"], controllers=["improved", "polar"],
                             duration=0.05, jobs=1, ablations=False, robustness=3,
                             log=log.append, cosim_controllers=[])
    text = report.read_text()
    assert "## Robustness (Monte Carlo)" in text
    assert "| improved | 3 | 0 |" in text and "| polar | 3 | 0 |" in text
    data = json.loads((out / "report.json").read_text())["robustness"]
    assert data["draws"] == 3 and set(data["controllers"]) == {"improved", "polar"}
    # the mass estimate against the true mass and the identifiable m alpha_hat / alpha
    imp, pol = data["controllers"]["improved"], data["controllers"]["polar"]
    assert 0.0 <= imp["identifiable_within_10pct"] <= 1.0 and imp["identifiable_error_median"] >= 0
    assert pol["identifiable_within_10pct"] is None and pol["mass_within_10pct"] is None
    # the same draws for both controllers
    rows = list(csv.DictReader((out / "robustness" / "results.csv").open()))
    by = {}
    for r in rows:
        by.setdefault(r["controller"], []).append(r["param:plant.friction_w"])
    assert by["improved"] == by["polar"] and len(set(by["polar"])) == 3
    assert any("robustness done" in line for line in log)
    # --report-only takes the study as it was left
    again = paper.run_paper(out=out, scenarios=["rose4"], controllers=["improved", "polar"],
                            duration=0.05, jobs=1, ablations=False, robustness=3,
                            report_only=True, log=log.append, cosim_controllers=[])
    assert "## Robustness (Monte Carlo)" in again.read_text()
