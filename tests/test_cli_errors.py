"""User errors on the command line: one line on stderr naming the flag or the
scenario key, the value and what was expected; exit status 2; nothing
written. Bugs keep their traceback. (The fuzzing of the same is in
tests/test_fuzz.py.)"""

from __future__ import annotations

import pytest

from cosim import ideal
from cosim.cli import main


def _one_line(capsys, *expected):
    cap = capsys.readouterr()
    lines = cap.err.splitlines()
    assert len(lines) == 1, cap.err
    for e in expected:
        assert e in lines[0], lines[0]
    assert "Traceback" not in cap.err and cap.out == ""
    return lines[0]


@pytest.mark.parametrize("command", ["ideal", "compare", "sampled", "run"])
@pytest.mark.parametrize("value", ["-1", "0", "inf", "nan"])
def test_duration_must_be_finite_and_positive(command, value, tmp_path, capsys):
    out = tmp_path / "out"
    assert main([command, "limacon", "--duration", value, "--out", str(out), "--quiet"]) == 2
    _one_line(capsys, f"omnisopc {command}: --duration: expected seconds > 0 (a finite "
                      f"number), got '{value}'")
    assert not out.exists()                     # no half-made run folder


def test_the_run_functions_refuse_the_same_durations(tmp_path):
    from cosim.args import UserError
    with pytest.raises(UserError, match=r"^duration: expected seconds > 0 \(a finite number\), "
                                        r"got inf$"):
        ideal.run_ideal("limacon", duration=float("inf"), out=tmp_path / "x", plots=False)
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("command", ["ideal", "sampled", "run", "compare"])
def test_out_must_be_a_folder(command, tmp_path, capsys):
    f = tmp_path / "a-file"
    f.write_text("keep me")
    assert main([command, "limacon", "--duration", "0.01", "--out", str(f), "--quiet"]) == 2
    _one_line(capsys, "--out: expected a folder (or a path that does not exist yet), got",
              "which is a file")
    assert main([command, "limacon", "--duration", "0.01", "--out", str(f / "sub")]) == 2
    _one_line(capsys, "--out: expected a folder", "a file")
    assert f.read_text() == "keep me"


def test_a_folder_as_the_scenario_is_named_so(tmp_path, capsys):
    assert main(["ideal", str(tmp_path), "--duration", "0.01"]) == 2
    _one_line(capsys, f"scenario {str(tmp_path)!r} is a folder, expected a scenario file "
                      f"(.toml) or one of ['archimedes', 'limacon'")


def test_a_bad_scenario_file_names_its_key(tmp_path, capsys):
    from importlib import resources
    text = (resources.files("cosim") / "scenarios" / "limacon.toml").read_text()
    for bad, key in (("m = -1", "plant.m: expected a number > 0, got -1"),
                     ("m = 1" + "0" * 400, "plant.m: expected a number > 0, got 1000"),
                     ("m = inf", "plant.m: expected a number > 0, got inf"),
                     ("m = \"35 kg\"", "plant.m: expected a number > 0, got '35 kg'")):
        path = tmp_path / "bad.toml"
        path.write_text(text.replace("m = 35.0 ", bad + " ", 1))
        assert main(["ideal", str(path), "--out", str(tmp_path / "run")]) == 2
        _one_line(capsys, f"omnisopc ideal: {key}")
    path.write_text(text.replace("[plant]", "[plant", 1))
    assert main(["ideal", str(path)]) == 2
    _one_line(capsys, f"{path}: invalid TOML: ")
    assert not (tmp_path / "run").exists()


def test_a_list_of_goals_must_be_finite(tmp_path, capsys):
    from importlib import resources
    text = (resources.files("cosim") / "scenarios" / "point.toml").read_text()
    path = tmp_path / "bad.toml"
    path.write_text(text.replace("phi = [0.0,", "phi = [inf,", 1))
    assert main(["sampled", str(path)]) == 2
    _one_line(capsys, "reference.phi: expected a number or a non-empty list of numbers, got [inf")


def test_waves_outside_the_run_is_an_error(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "limacon", "--duration", "0.05", "--waves", "1:2", "--out", str(out),
                 "--quiet"]) == 2
    _one_line(capsys, "omnisopc run: --waves: expected a window inside the run, 0 <= T0 < T1 "
                      "<= 0.05 s, got 1:2")
    assert not out.exists()


def test_unknown_backends_are_an_error(capsys):
    assert main(["bench", "--workload", "--backends", "foo", "--out", ""]) == 2
    _one_line(capsys, "--backends: expected comma-separated backends from ['pysim', 'model', "
                      "'verilator'], got 'foo' ('foo' unknown)")


def test_a_report_from_an_empty_folder_is_an_error(tmp_path, capsys):
    assert main(["paper", "--report-only", "--out", str(tmp_path)]) == 2
    _one_line(capsys, "omnisopc paper: --report-only: expected the complete runs of an earlier "
                      "omnisopc paper in")
    assert not (tmp_path / "report.md").exists()
    assert main(["paper", "--report-only", "--out", str(tmp_path / "nowhere")]) == 2
    capsys.readouterr()
    assert not (tmp_path / "nowhere").exists()


@pytest.mark.parametrize("argv, expected", [
    (["run", "limacon", "--control-hz", "1000000"],
     "hardware.control_hz: expected an integer in 1..100000, got 1000000"),
    (["run", "limacon", "--seed", "-1"], "--seed: expected an integer >= 0, got '-1'"),
    (["sampled", "limacon", "--latency", "1"],
     "--latency: expected a delay in [0, 0.001] s, 'law' or 'sample', got 1.0"),
    (["sampled", "limacon", "--latency", "soon"],
     "--latency: expected seconds >= 0 (a finite number) or 'sample' or 'law', got 'soon'"),
    (["sampled", "limacon", "--velocity-tau", "-1"],
     "--velocity-tau: expected seconds >= 0 (a finite number), got '-1'"),
    (["sampled", "limacon", "--validate", "--duration", "0.001"],
     "--duration: expected at least 2 control periods to validate (0.002 s), got 0.001 s"),
    (["sweep", "limacon", "--controllers", "pid"],
     "--controllers: expected comma-separated controllers from"),
    (["verify", "nowhere"], "scenario 'nowhere' not found"),
    (["verify", "--controller", "pid"], "--controller: invalid choice: 'pid'"),
    (["paper", "--robustness", "-1"], "--robustness: expected an integer >= 0, got '-1'"),
    (["tune", "adaptive", "--duration", "inf"],
     "--duration: expected seconds > 0 (a finite number), got 'inf'"),
    (["frob"], "omnisopc: COMMAND: invalid choice: 'frob'"),
    (["run"], "omnisopc run: the following arguments are required: scenario"),
    (["ideal", "limacon", "--duration"], "--duration: expected one argument"),
])
def test_every_subcommand_refuses_on_one_line(argv, expected, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)                 # whatever a wrong acceptance writes
    assert main(argv) == 2
    _one_line(capsys, expected)
    assert not any(tmp_path.iterdir())


def test_python_m_sampled_is_the_same_command(capsys):
    from cosim.sampled import main as sampled_main
    assert sampled_main(["limacon", "--duration", "-1"]) == 2
    _one_line(capsys, "omnisopc sampled: --duration: expected seconds > 0")


def test_a_bug_keeps_its_traceback(monkeypatch, tmp_path):
    """Only user errors are caught: an internal ValueError is not one."""
    def broken(*a, **k):
        raise ValueError("an internal error")
    monkeypatch.setattr(ideal, "run_case", broken)
    with pytest.raises(ValueError, match="an internal error"):
        main(["ideal", "limacon", "--duration", "0.01", "--out", str(tmp_path / "r"),
              "--quiet"])
    import json
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert m["complete"] is False and m["error"] == "ValueError: an internal error"


def test_image_on_where_it_cannot_run(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", "limacon", "--firmware", "python", "--image", "on", "--duration",
                 "0.01", "--out", str(out), "--quiet"]) == 2
    _one_line(capsys, "omnisopc run: --image on: the firmware image cannot run this case: "
                      "the Python firmware was asked")
    assert not out.exists()
    assert main(["run", "limacon", "--image", "maybe"]) == 2
    _one_line(capsys, "--image: invalid choice: 'maybe' (choose from 'auto', 'off', 'on')")
