"""The control code in C (firmware/c/) against the Python float32 laws.

* Step by step, per controller, on random inputs (poses and rates around
  the reference, near the origin where r is clamped, random estimates and
  integrators, with every switch of the laws' options): with the host's libm
  ("host": the double function rounded to float, what the Python float32
  build calls, firmware.float32) the C's outputs and next state are
  bit-identical to the Python's; with the target's ("checked": sinf, cosf,
  atan2f, tanhf, sqrtf, each call compared with the host's) they are
  bit-identical in every step where no libm call differed, and no call
  differs by more than 1 ulp.
* The libm functions one by one, on random arguments up to 10^5 rad (the
  phase wrap first for a sine or cosine): sinf, cosf, atan2f within 1 ulp
  of ``(float) f((double) x)``, sqrtf equal to it (IEEE), tanhf the same
  function in both tables (the Python calls the host's tanhf).
* The reference trajectory and the odometry (single precision) equal to the
  Python's float32 paths (at_float32, Odometry(float32=True)) bit for bit.
* Closed loop (``omnisopc run --firmware c``), co-simulated: bit-identical to
  the Python float32 firmware with the host's libm; with the target's, the
  same cycles charged and the true pose within the tolerance of
  docs/firmware.md ("The control code in C").
* ``--firmware`` of another value, and a missing C compiler: one line, exit 2.
"""

from __future__ import annotations

import dataclasses
import math
import shutil

import numpy as np
import pytest

import firmware.c as fc
from cosim.cli import main
from cosim.run import run_case_cosim
from cosim.scenario import load_scenario
from firmware import float32 as f32
from firmware import trajectory as tr
from firmware.c import build as cbuild
from firmware.control import REGISTRY, Measurement, make_controller
from test_cli_errors import _one_line

LAWS = ("improved", "adaptive", "polar", "cartesian")
REFERENCES = {"limacon": tr.limacon(), "rose": tr.rose(), "rose4": tr.rose(0.16, 0.10, 4.0),
              "archimedes": tr.archimedes(), "point": tr.fixed_point(0.01, 0.757, 0.0)}
#: option sets per law: the defaults, then what switches every branch
OPTIONS = {
    "improved": [{}] + [{k: False} for k in ("dcal", "keep_damping", "friction",
                                               "physical_robust", "projection", "anti_windup",
                                               "governor", "transient_freeze")],
    "adaptive": [{}, {"emod_tau": 0.5}, {"boundary_layer": 0.0}],
    "polar": [{}, {"wheel_pi": None}],
    "cartesian": [{}, {"wheel_pi": None}],
}


def _python(law, ref, opts, dt=1e-3, u_max=24.0):
    opts = dict(opts)
    if opts.get("wheel_pi", 1) is None:         # the PI loop without anti-windup
        from firmware.control import WheelPIGains
        opts["wheel_pi"] = WheelPIGains(anti_windup="none", kff=10.0)
    return make_controller(law, ref, dt, u_max, float32=True, **opts)


def _bits(values) -> list:
    """float32 values as their bit patterns (NaN compared by its bits too)."""
    return np.asarray([float(v) for v in values], dtype=np.float32).view(np.int32).tolist()


def _flat(out) -> list:
    d = out.diag
    return (_bits(out.U) + _bits(out.U_demand) + _bits((d.m_hat, d.J_hat, d.c_hat)) +
            _bits(d.Z) + _bits(d.Zd) + _bits(d.Ze) + _bits(d.eta) + _bits(d.ref_pose) +
            _bits(d.v_cmd) + [bool(d.r_clamped)])


def _inputs(rng, ref, n, dt=1e-3):
    """Random measurements around the reference (some near the origin)."""
    for k in range(n):
        t = float(k * dt * 7.3)
        rpose, rrate = ref.at_scalar(t)[3:5]
        if k % 17 == 5:
            pose = rng.normal(0.0, 5e-4, 3)         # r below r_eps: the clamped path
        else:
            pose = np.array(rpose) + rng.normal(0.0, (0.05, 0.05, 0.1))
        rate = np.array(rrate) + rng.normal(0.0, 0.2, 3)
        V = rng.normal(0.0, 0.5, 3)
        yield t, Measurement(tuple(pose.tolist()), tuple(rate.tolist()), tuple(V.tolist()))


def _sync(py, c, rng, k):
    """Start a step from the same state: the C's (every 50 steps a random one)."""
    if k % 50 == 0:
        s = np.array(c.state) * rng.uniform(0.5, 1.5, len(c.state)) + rng.normal(0, 0.1)
        s = [abs(v) if i < 3 and py.name in ("improved", "adaptive") else v
             for i, v in enumerate(s.tolist())]
        c.state = s
    py.state = tuple(np.float32(v) for v in c.state)


@pytest.mark.parametrize("law", LAWS)
def test_every_parameter_comes_from_the_python_controller(law):
    py = _python(law, REFERENCES["limacon"], {})
    names = fc.param_names(law)
    vals = fc.param_values(law, py)
    assert len(names) == len(vals) == len(set(names)) > 7
    assert all(math.isfinite(v) for v in vals)
    # a gain changed in the Python dataclass reaches the C
    key = {"improved": "_k[0]", "adaptive": "gains.k1[0]", "polar": "_k[0]",
           "cartesian": "_kp[0]"}[law]
    g = {"improved": {"k1": (2.5, 3.0, 3.0)}, "adaptive": {"k1": (2.5, 1.0, 1.0)},
         "polar": {"k": (2.5, 1.0, 1.0)}, "cartesian": {"kp": (2.5, 1.0, 1.0)}}[law]
    other = fc.param_values(law, _python(law, REFERENCES["limacon"], g))
    assert other[names.index(key)] == 2.5 != vals[names.index(key)]


@pytest.mark.parametrize("law", LAWS)
def test_step_by_step_bit_identical_with_the_hosts_libm(law):
    rng = np.random.default_rng(sorted(LAWS).index(law))
    steps = 0
    for ref_name, ref in REFERENCES.items():
        for opts in OPTIONS[law]:
            py = _python(law, ref, opts)
            c = fc.CController(_python(law, ref, opts), libm="host")
            assert c.reference_in == "c"
            assert _bits(c.state) == _bits(py.state)          # the initial state
            for k, (t, m) in enumerate(_inputs(rng, ref, 60)):
                _sync(py, c, rng, k)
                a, b = py.update(m, t), c.update(m, t)
                assert _flat(b) == _flat(a), (ref_name, opts, k)
                assert _bits(c.state) == _bits(py.state), (ref_name, opts, k)
                steps += 1
            c.reset()
            py.reset()
            assert _bits(c.state) == _bits(py.state)
    assert steps >= 5 * 60 * len(OPTIONS[law])


@pytest.mark.parametrize("law", LAWS)
def test_step_by_step_with_the_targets_libm(law):
    """sinf/cosf/atan2f: identical steps unless a call differed, then <= 1 ulp per call."""
    rng = np.random.default_rng(10 + sorted(LAWS).index(law))
    same = differ = calls = 0
    for ref in REFERENCES.values():
        py = _python(law, ref, {})
        c = fc.CController(_python(law, ref, {}), libm="checked")
        fc.libm_stats()
        prev_phi = None
        for k, (t, m) in enumerate(_inputs(rng, ref, 200)):
            _sync(py, c, rng, k)
            # the unwrapped phi the C kept (an atan2 may have differed before)
            py.polar.phi_prev = None if prev_phi is None else np.float32(prev_phi)
            a, b = py.update(m, t), c.update(m, t)
            prev_phi = b.diag.Z[1]
            n, nd, worst = fc.libm_stats()
            calls += n
            assert worst <= 1, (k, worst)
            if nd == 0:
                assert _flat(b) == _flat(a), k
                same += 1
            else:
                differ += 1
    assert calls > 1000 and same > 0
    # the Python side's functions: math.sin, cos, atan2, tanh, sqrt of the float32
    # argument rounded to float32 (firmware/control/common.py Arith)
    assert differ < same


@pytest.mark.parametrize("name", sorted(fc.LIBM_FUNCTIONS))
def test_each_libm_call_within_one_ulp(name):
    rng = np.random.default_rng(5)
    n = 20000
    scale = {"sin": 1e5, "cos": 1e5, "atan2": 10.0, "tanh": 30.0, "sqrt": 1e4}[name]
    x = (rng.uniform(-1, 1, n) * scale * rng.choice([1e-3, 1.0], n)).astype(np.float32)
    y = (rng.uniform(-1, 1, n) * scale).astype(np.float32)
    if name == "sqrt":
        x = np.abs(x)
    t = np.array([fc.libm_call("target", name, float(a), float(b)) for a, b in zip(x, y)],
                 dtype=np.float32)
    h = np.array([fc.libm_call("host", name, float(a), float(b)) for a, b in zip(x, y)],
                 dtype=np.float32)
    # the host table is what the Python float32 laws compute
    want = [f32.atan2(a, b) if name == "atan2" else getattr(f32, name)(a)
            for a, b in zip(x, y)]
    assert h.view(np.int32).tolist() == np.array(want, np.float32).view(np.int32).tolist()

    def ordered(v):
        i = v.view(np.int32).astype(np.int64)
        return np.where(i < 0, np.int64(-2**31) - i, i)
    ulps = np.abs(ordered(t) - ordered(h))
    if name in ("sqrt", "tanh"):
        assert ulps.max() == 0      # sqrtf is correctly rounded; tanhf is the host's
    else:
        assert ulps.max() == 1      # they do differ, by one ulp at the most
        assert 0 < np.count_nonzero(ulps) < n // 4


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_the_c_trajectory_is_the_pythons(name):
    ref = REFERENCES[name]
    ct = fc.CTrajectory(ref, libm="host")
    for t in np.linspace(0.0, 1500.0, 997).tolist():
        assert ct.at_float32(t) == tuple(tuple(map(float, v)) for v in ref.at_float32(t)), t
    assert not fc.CTrajectory.supports(tr.general((math.cos, math.sin, math.cos),
                                                  (math.sin, math.cos, math.sin),
                                                  (math.sin, math.cos, math.sin)))


@pytest.mark.parametrize("integration", ["midpoint", "euler", "arc"])
def test_the_c_odometry_is_the_pythons(integration):
    from firmware.odometry import Odometry, OdometryParams, VelocityEstimator, \
        pose_rate_float32
    rng = np.random.default_rng(3)
    op = OdometryParams(L=0.21, R=0.05)
    py = Odometry(op, (0.3, -0.2, 1.0), counts0=(0, 2**32 - 5, 7), integration=integration,
                  float32=True)
    c = fc.COdometry(op, (0.3, -0.2, 1.0), counts0=(0, 2**32 - 5, 7), integration=integration,
                     libm="host")
    vp = VelocityEstimator(op, 1e-3, tau=0.004, float32=True)
    vc = fc.CVelocityEstimator(op, 1e-3, tau=0.004)
    pose_rate = fc.CPoseRate("host")
    counts = np.array([0, 2**32 - 5, 7], dtype=np.int64)
    for k in range(3000):
        counts = (counts + rng.integers(-60, 60, 3) * (k % 7 != 0)) % 2**32   # wraps, stops
        a, b = py.update(tuple(counts.tolist())), c.update(tuple(counts.tolist()))
        assert a == b and py.last_delta == c.last_delta, k
        Va, Vb = vp.update(py.last_delta), vc.update(c.last_delta)
        assert Va == Vb, k
        assert pose_rate_float32(a[2], Va, op.L) == pose_rate(b[2], Vb, op.L), k
    assert py.updates == c.updates == 3000
    assert max(abs(v) for v in py.pose[:2]) > 0.01


def _float32_python(sc, law):
    """The scenario with its controller table in single precision."""
    return dataclasses.replace(sc, gains={**sc.gains, law: dict(sc.gains[law], float32=True)})


#: closed-loop telemetry compared (the truth, the firmware's view, its timing)
KEYS = ("x", "odo_pose", "counts", "dac_value", "U", "U_demand", "est", "Ze", "pos_err",
        "release_cycle", "snap_cycle", "dac_cycle")


@pytest.mark.parametrize("law", ["improved", "adaptive"])
def test_closed_loop_bit_identical_with_the_hosts_libm(law, monkeypatch):
    sc = load_scenario("limacon")
    a, ra = run_case_cosim(_float32_python(sc, law), sc.cases[0], law, 0.4, firmware="python")
    monkeypatch.setattr(fc, "DEFAULT_LIBM", "host")
    b, rb = run_case_cosim(sc, sc.cases[0], law, 0.4, firmware="c")
    assert len(a["t"]) == len(b["t"]) == 399
    for k in KEYS:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert ra["rtos"]["cpu_usage_pct"] == rb["rtos"]["cpu_usage_pct"]


@pytest.mark.slow
@pytest.mark.parametrize("law", LAWS)
def test_closed_loop_with_the_targets_libm_within_tolerance(law):
    """The tolerance of docs/firmware.md: the same cycles charged; the true
    position within 1 mm, the heading within 1 mrad, the tracking error within
    1 mm of the Python float32 run, its RMS equal to 1e-4 relative (once a
    one-ulp difference moves a voltage across a DAC code the runs see
    different quantisation, and the loop keeps them a few counts apart)."""
    sc = load_scenario("limacon")
    a, ra = run_case_cosim(_float32_python(sc, law), sc.cases[0], law, 3.0,
                            firmware="python")
    b, rb = run_case_cosim(sc, sc.cases[0], law, 3.0, firmware="c")
    for k in ("release_cycle", "snap_cycle", "dac_cycle"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert ra["rtos"]["cpu_usage_pct"] == rb["rtos"]["cpu_usage_pct"]
    assert ra["overruns"] == rb["overruns"] == 0
    assert np.max(np.hypot(*(a["x"][:, :2] - b["x"][:, :2]).T)) < 1e-3
    assert np.max(np.abs(a["x"][:, 2] - b["x"][:, 2])) < 1e-3
    assert np.max(np.abs(a["pos_err"] - b["pos_err"])) < 1e-3
    rms = [np.sqrt(np.mean(t["pos_err"] ** 2)) for t in (a, b)]
    assert abs(rms[1] - rms[0]) <= 1e-4 * rms[0]
    # and it is the C that ran: its outputs are not the Python's bits
    assert not np.array_equal(a["U_demand"], b["U_demand"])


def test_an_unknown_firmware_is_one_line_and_exit_2(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "limacon", "--firmware", "fortran", "--duration", "0.01", "--out",
                 str(out), "--quiet"]) == 2
    _one_line(capsys, "omnisopc run: --firmware: invalid choice: 'fortran'", "'python'", "'c'")
    assert not out.exists()


def test_run_with_the_c_firmware_writes_its_folder(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "limacon", "--controller", "improved", "--firmware", "c", "--duration",
                 "0.05", "--out", str(out), "--quiet", "--no-ideal"]) == 0
    import json
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is True and m["control_code"] == "c"
    assert m["firmware"]["jobs"] >= 49


def test_a_missing_compiler_is_one_line(tmp_path, monkeypatch, capsys):
    # a copy of the sources without its library, and no compiler to build it
    src = tmp_path / "c"
    src.mkdir()
    for name in cbuild.SOURCES + cbuild.HEADERS + cbuild.IMAGE_SOURCES + cbuild.IMAGE_HEADERS:
        shutil.copy(cbuild.HERE / name, src / name)
    monkeypatch.setenv("CC", "no-such-cc")
    with pytest.raises(cbuild.CBuildError, match=r"^the C firmware needs a C compiler: "
                                                 r"'no-such-cc' is not on PATH"):
        cbuild.build(src, src=src)
    monkeypatch.setattr(fc, "HERE", src)
    monkeypatch.setattr(fc, "_lib", None)
    assert main(["run", "limacon", "--firmware", "c", "--duration", "0.01", "--out",
                 str(tmp_path / "run"), "--quiet", "--no-ideal"]) == 2
    _one_line(capsys, "omnisopc run: --firmware: the C firmware needs a C compiler")
    assert not (tmp_path / "run").exists()


def test_the_cost_model_charges_the_registry_ops_either_way():
    # the C controller is charged what the Python law of its name is charged
    sc = load_scenario("limacon")
    _, rp = run_case_cosim(sc, sc.cases[0], "polar", 0.05, firmware="python")
    _, rc = run_case_cosim(sc, sc.cases[0], "polar", 0.05, firmware="c")
    assert rp["latency_cycles_max"] == rc["latency_cycles_max"] > sum(
        REGISTRY["polar"].ops.values())


def test_the_default_firmware_is_the_c_where_it_has_the_law(monkeypatch, capsys, tmp_path):
    from cosim import run as R
    from cosim.args import UserError
    assert R.resolve_firmware(None, "improved") == "c"
    assert R.resolve_firmware("python", "improved") == "python"
    # a controller added in Python only: the default falls back, with a note
    monkeypatch.setattr(R, "_c_laws", lambda: ["adaptive"])
    assert R.resolve_firmware(None, "mine") == "python"
    assert "note: controller 'mine' has no C build" in capsys.readouterr().err
    with pytest.raises(UserError, match=r"^firmware: the C firmware has no build of controller "
                                        r"'mine' \(firmware/c has \['adaptive'\]\); run it "
                                        r"with --firmware python$"):
        R.resolve_firmware("c", "mine")
    # and a run of such a law says which firmware ran it
    out = tmp_path / "run"
    assert main(["run", "limacon", "--controller", "polar", "--duration", "0.01", "--out",
                 str(out), "--quiet", "--no-ideal"]) == 0
    import json
    assert json.loads((out / "metrics.json").read_text())["control_code"] == "python"
