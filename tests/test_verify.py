"""The differential verification (``omnisopc verify``, ``make verify``): the
short version of it, and that it finds a difference where there is one.

``make verify`` runs the first 5 s of every shipped scenario; here each
scenario runs for its first 40 ms (2 M cycles, ~650 bus transfers and the
first DAC latches), model backend against the Verilated RTL, with either QEP
block.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from cosim import verify
from cosim.backend import BackendError
from cosim.scenario import scenario_names

vb_mod = pytest.importorskip("cosim.verilator_backend")
SECONDS = 0.04


@pytest.fixture(scope="module")
def tools():
    try:
        return vb_mod.find_tools()
    except BackendError as e:
        pytest.skip(str(e))


@pytest.mark.parametrize("qep", ["channel", "tdm"])
@pytest.mark.parametrize("name", scenario_names())
def test_model_and_rtl_agree_on_every_scenario(tools, name, qep):
    r = verify.differential(name, None, SECONDS, qep=qep)
    assert r["identical"], r["difference"]
    assert r["qep"] == qep
    assert r["rows"]["transfers"] > 500 and r["rows"]["latches"] >= 3 * 30


def test_first_difference_names_stream_row_and_values():
    a = {"transfers": np.arange(15).reshape(5, 3), "tel.U": np.array([[1.0, np.nan]] * 4)}
    b = {k: v.copy() for k, v in a.items()}
    assert verify.first_difference(a, b) is None          # NaN equal to NaN
    b["tel.U"][2, 0] = np.nextafter(1.0, 2.0)             # one ulp
    msg = verify.first_difference(a, b)
    assert msg.startswith("tel.U: row 2 differs: [1.0, nan] != [1.0000000000000002, nan]")
    b = {k: v.copy() for k, v in a.items()}
    b["transfers"] = b["transfers"][:4]
    assert verify.first_difference(a, b) == "transfers: 5 rows against 4; the first 4 rows agree"
    del b["transfers"]
    assert verify.first_difference(a, b) == "stream 'transfers' is only in the first run"


def test_cli_reports_and_rejects_bad_values(tools, tmp_path, capsys, monkeypatch):
    from cosim.cli import main
    out = tmp_path / "verify.json"
    assert main(["verify", "point", "--seconds", "0.01", "--out", str(out)]) == 0
    got = json.loads(out.read_text())
    assert got["seconds"] == 0.01 and [r["identical"] for r in got["runs"]] == [True]
    assert "1 of 1 identical" in capsys.readouterr().out
    assert main(["verify", "point", "--seconds", "0"]) == 2
    assert "--seconds: expected seconds > 0 (a finite number), got '0'" in \
        capsys.readouterr().err
    assert main(["verify", "point", "--jobs", "0"]) == 2
    assert "--jobs: expected an integer >= 1, got '0'" in capsys.readouterr().err
    # a run that differs fails the command and says where
    real = verify.differential

    def tampered(*a, **k):
        r = real(*a, **k)
        return dict(r, identical=False, difference="tel.U: row 3 differs: [1.0] != [2.0]")
    monkeypatch.setattr(verify, "differential", tampered)
    assert main(["verify", "point", "--seconds", "0.01"]) == 1
    assert "DIFFERENT: tel.U: row 3 differs" in capsys.readouterr().out
