"""``omnisopc bench`` runs and reports (no timing is asserted: figures are for
``make bench`` to print, not for tests to check)."""

from __future__ import annotations

import json

from cosim.cli import main


def test_bench_writes_every_mode_with_min_median_max(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "archimedes", "--controllers", "improved", "--modes",
                 "ideal,sampled,model,model-tdm", "--repeats", "2", "--duration", "0.05",
                 "--out", str(out)]) == 0
    got = json.loads(out.read_text())
    (row,) = got["scenarios"]
    assert (row["scenario"], row["controller"]) == ("archimedes", "improved")
    assert set(row["modes"]) == {"ideal", "sampled", "model", "model-tdm"}
    for entry in row["modes"].values():
        assert entry["simulated_s"] == 0.05 and entry["repeats"] == 2
        r = entry["real_time_factor"]
        assert 0 < r["min"] <= r["median"] <= r["max"]
    model = row["modes"]["model"]
    # 1 ms control period: the snapshot and DAC transfers of 50 periods
    assert model["transfers_per_simulated_s"] > 50 * 10 / 0.05
    assert row["cosim_over_sampled_wall"] > 0
    table = capsys.readouterr().out
    assert table.startswith("| scenario | law | simulated s | ideal | sampled | model | "
                            "model-tdm |")
    assert "| archimedes | improved | 0.05 |" in table


def test_bench_profile_splits_each_mode_but_ideal(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "point", "--controllers", "improved", "--modes",
                 "ideal,sampled,model", "--repeats", "1", "--duration", "0.1", "--profile",
                 "--out", str(out)]) == 0
    (row,) = json.loads(out.read_text())["scenarios"]
    assert "profile_parts_s" not in row["modes"]["ideal"]
    for mode in ("sampled", "model"):
        parts = row["modes"][mode]["profile_parts_s"]
        assert set(parts) == {"native", "c_firmware", "py_firmware", "loop", "other"}
        assert parts["c_firmware"] > 0
        assert row["modes"][mode]["repeats"] == 1      # the profiled run is not timed
    assert row["modes"]["model"]["profile_parts_s"]["native"] > 0
    printed = capsys.readouterr().out
    assert "| scenario | law | mode | native | c_firmware | py_firmware | loop | other |" \
        in printed and "| point | improved | model |" in printed


def test_bench_rejects_bad_options(capsys):
    assert main(["bench", "--modes", "ideal,fast", "--out", ""]) == 2
    assert "--modes: expected comma-separated modes from ['ideal', 'sampled', 'model', " \
           "'model-tdm', 'verilator', 'pysim'], got 'ideal,fast' ('fast' unknown)" in \
        capsys.readouterr().err
    assert main(["bench", "--controllers", "pid", "--out", ""]) == 2
    assert "--controllers: expected comma-separated controllers from" in capsys.readouterr().err
    assert main(["bench", "--backends", "model,foo", "--workload", "--out", ""]) == 2
    assert "--backends: expected comma-separated backends from ['pysim', 'model', " \
           "'verilator'], got 'model,foo' ('foo' unknown)" in capsys.readouterr().err
    assert main(["bench", "--duration", "-1", "--out", ""]) == 2
    assert "--duration: expected seconds > 0 (a finite number), got '-1'" in \
        capsys.readouterr().err
    assert main(["bench", "--repeats", "0", "--out", ""]) == 2
    assert "--repeats: expected an integer >= 1, got '0'" in capsys.readouterr().err
