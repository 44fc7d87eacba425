"""The controller registry and the gains metadata it and the scenario schema rest on."""

import dataclasses
import sys
import textwrap

import pytest

from cosim import scenario
from firmware import app
from firmware import control as C
from firmware.control import params as P
from firmware.control.registry import ControllerSpec, discover


def test_registry_holds_the_shipped_controllers_in_order():
    # the shipped ones first (registry order: module name, then declaration); more may follow
    assert list(C.REGISTRY)[:4] == ["adaptive", "polar", "cartesian", "improved"]
    assert C.CONTROLLERS["improved"] == (C.ImprovedAdaptiveController, C.ImprovedGains)
    assert scenario.CONTROLLER_NAMES == tuple(C.REGISTRY)
    assert app.CONTROLLER_OPS == {n: s.ops for n, s in C.REGISTRY.items()}
    assert C.REGISTRY["polar"].shared == ("model", "wheel_pi")
    assert C.REGISTRY["cartesian"].keywords == ("gains", "float32", "model", "wheel_pi", "r_eps")
    for name, spec in C.REGISTRY.items():
        assert spec.cls.name == name
        assert set(spec.ops) <= set(("add", "mul", "div", "sqrt", "cmp", "neg", "sin", "cos",
                                     "atan2", "calls"))


def test_scenario_tables_are_the_gains_fields():
    sc = scenario.load_scenario("limacon")
    for name, spec in C.REGISTRY.items():
        fields = {f.name: f.default for f in dataclasses.fields(spec.gains)}
        assert set(sc.raw["controller"][name]) == set(fields) | {"float32"}
        kw = sc.controller_params(name)
        ctrl = C.make_controller(name, sc.cases[0].reference, 1e-3, 24.0, **kw)
        assert {s: type(kw[s]) for s in spec.shared} == \
            {s: C.SHARED_SECTIONS[s] for s in spec.shared}
        assert ctrl.name == name
    d = {"scenario": {"name": "x", "duration": 1.0}, "initial": {"r": 1.0},
         "reference": {"kind": "limacon", "a": 2.0, "b": 1.5}}
    sc = scenario.parse_scenario(d)                    # every table from the defaults
    for name, spec in C.REGISTRY.items():
        assert spec.gains(**{k: v for k, v in sc.gains[name].items() if k != "float32"}) \
            == spec.gains()


def test_spec_validation_names_the_problem():
    g = C.PolarKinematicGains
    with pytest.raises(ValueError, match=r"ControllerSpec.name = 'wheel_pi', expected an identifier"):
        ControllerSpec("wheel_pi", C.PolarKinematicController, g)
    with pytest.raises(ValueError, match=r"controller 'x': cls = <class 'int'>, expected a Controller"):
        ControllerSpec("x", int, g)
    with pytest.raises(ValueError, match=r"controller 'x': ops = \{'fma': 3\}, expected integers"):
        ControllerSpec("x", C.PolarKinematicController, g, ops={"fma": 3})
    with pytest.raises(ValueError, match=r"controller 'x': shared = \('plant',\), expected some of"):
        ControllerSpec("x", C.PolarKinematicController, g, shared=("plant",))
    with pytest.raises(ValueError, match=r"controller 'x': gains = <class 'dict'>, expected a dataclass"):
        ControllerSpec("x", C.PolarKinematicController, dict)


def test_make_controller_keywords():
    ref = scenario.load_scenario("rose4").cases[0].reference
    c = C.make_controller("cartesian", ref, 1e-3, 24.0, r_eps=0.01, kp=(2, 2, 2),
                          wheel_pi=C.WheelPIGains(kp=10.0))
    assert c.polar.r_eps == 0.01 and c.gains.kp == (2.0, 2.0, 2.0) and c.wheel_pi.kp == 10.0
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['wheel_pi'\] for controller "
                                         r"'adaptive', expected some of \["):
        C.make_controller("adaptive", ref, 1e-3, 24.0, wheel_pi=C.WheelPIGains())
    with pytest.raises(ValueError, match=r"^controller 'pid', expected one of "):
        C.controller_spec("pid")


def _package(tmp_path, name, modules):
    pkg = tmp_path / name
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    for mod, text in modules.items():
        (pkg / f"{mod}.py").write_text(textwrap.dedent(text))
    sys.path.insert(0, str(tmp_path))
    return name


TOY = """
    from firmware.control.common import NAN3, Controller, ControlOutput, Diagnostics
    from firmware.control.params import NUMBER, gains_dataclass, param
    from firmware.control.registry import ControllerSpec

    @gains_dataclass
    class ToyGains:
        \"\"\"Zero output.\"\"\"
        k: float = param(1.0, NUMBER, gt=0, unit="V", doc="Unused.")

    class Toy(Controller):
        name = "{name}"

        def __init__(self, reference, dt, u_max, *, gains=ToyGains(), model=None,
                     float32=False):
            self.gains = gains
            super().__init__(reference, dt, u_max, float32=float32)

        def _initial_state(self):
            return ()

        def law(self, meas, t, state):
            z = (0.0, 0.0, 0.0)
            d = Diagnostics(*(float("nan"),) * 3, z, z, z, NAN3, z, NAN3)
            return ControlOutput(z, z, d), ()

    CONTROLLER_SPECS = (ControllerSpec("{name}", Toy, ToyGains, ops=dict(add=1)),)
"""


def test_discover_collects_modules_and_rejects_duplicates(tmp_path):
    name = _package(tmp_path, "toyctl_ok", {"b_toy": TOY.format(name="toy"),
                                            "a_other": TOY.format(name="other"),
                                            "plain": "X = 1\n"})
    try:
        reg = discover(name)
        assert list(reg) == ["other", "toy"]               # module name order
        assert reg["toy"].gains().k == 1.0
        assert "k : a number > 0 (V), default 1.0" in reg["toy"].gains.__doc__
        dup = _package(tmp_path, "toyctl_dup", {"a": TOY.format(name="toy"),
                                                "b": TOY.format(name="toy")})
        with pytest.raises(ValueError, match=r"controller 'toy' declared by both toyctl_dup\.a "
                                             r"and toyctl_dup\.b"):
            discover(dup)
    finally:
        sys.path.remove(str(tmp_path))


def test_param_checks_and_messages():
    @P.gains_dataclass
    class G:
        """Doc."""
        a: float = P.param(1.0, P.NUMBER, gt=0, le=1)
        v: tuple = P.param((1.0, 2.0, 3.0), P.VEC3, ge=0)
        w: tuple = P.param(0.5, P.NUMBER_OR_VEC3, ge=0)
        b: tuple = P.param((0.0, 1.0), P.BOUNDS)
        s: bool = P.param(True, P.BOOL)
        c: str = P.param("x", P.CHOICE, choices=("x", "y"))

    g = G(a=1, v=[0, 1, 2])
    assert g.a == 1.0 and type(g.a) is float and g.v == (0.0, 1.0, 2.0) and g.w == (0.5,) * 3
    for kw, msg in [(dict(a=0), "G.a = 0, expected a number in (0, 1]"),
                    (dict(a=True), "G.a = True, expected a number in (0, 1]"),
                    (dict(a=float("nan")), "G.a = nan, expected a number in (0, 1]"),
                    (dict(v=(1, -1, 1)), "G.v = (1, -1, 1), expected 3 numbers >= 0"),
                    (dict(v=3), "G.v = 3, expected 3 numbers >= 0"),
                    (dict(w=-1), "G.w = -1, expected a number >= 0 or 3 of them"),
                    (dict(b=(2, 1)), "G.b = (2, 1), expected [low, high] with 0 <= low < high"),
                    (dict(s=1), "G.s = 1, expected true or false"),
                    (dict(c="z"), "G.c = 'z', expected one of ['x', 'y']")]:
        with pytest.raises(ValueError) as e:
            G(**kw)
        assert str(e.value) == msg
    chk = dict(P.toml_checks(G))
    assert chk["w"][0](0.2) == 0.2 and chk["w"][1] == 0.5   # TOML keeps a number a number
    with pytest.raises(ValueError, match=r"^3 numbers >= 0$"):
        chk["v"][0]((1, 2, 3))                               # TOML: a list, not a tuple
    with pytest.raises(TypeError, match=r"H.x: declare gains fields with param\(\)"):
        @P.gains_dataclass
        class H:
            x: float = 1.0
