"""Expression parser and problem validation, table-driven."""

import math
from pathlib import Path

import pytest
import sympy as sp
import yaml

from toc_cli.errors import InputError
from toc_cli.model.expr import parse_expression
from toc_cli.model.problem import build_problem, load_problem, load_yaml_text

x, y = sp.symbols("x y", real=True)
NAMES = {"x": x, "y": y}


@pytest.mark.parametrize("text, expected", [
    ("x + 2*y", x + 2 * y),
    ("-x**2 / 3", -x**2 / 3),
    ("sin(x) * cos(y)", sp.sin(x) * sp.cos(y)),
    ("atan2(y, x)", sp.atan2(y, x)),
    ("sqrt(abs(x))", sp.sqrt(sp.Abs(x))),
    ("sign(x)", sp.sign(x)),
    ("min(x, y) + max(x, 1)", sp.Min(x, y) + sp.Max(x, 1)),
    ("exp(log(x)) + tanh(y) + sinh(x) + cosh(y) + asin(x) + acos(y) + tan(x) + atan(y)",
     sp.exp(sp.log(x)) + sp.tanh(y) + sp.sinh(x) + sp.cosh(y) + sp.asin(x) + sp.acos(y) + sp.tan(x) + sp.atan(y)),
    ("2*pi/3", sp.Float(2 * math.pi / 3)),
    ("(x)", x),
    (3, sp.Integer(3)),
    (0.5, sp.Float(0.5)),
])
def test_parse_ok(text, expected):
    got = parse_expression(text, "k", NAMES)
    assert sp.simplify(got - expected) == 0


@pytest.mark.parametrize("text, match", [
    ("__import__('os').system('touch /tmp/toc_pwned')", "allowed"),
    ("__import__('os')", "unknown function '__import__'|not allowed"),
    ("x.__class__", "attribute access"),
    ("(lambda: 1)()", "only plain function calls"),
    ("[i for i in range(3)]", "comprehension"),
    ("'abc'", "string"),
    ("x[0]", "subscript"),
    ("__builtins__", "not allowed"),
    ("w + x", "unknown name 'w'"),
    ("foo(x)", "unknown function 'foo'"),
    ("sin(x, y)", "takes 1 argument"),
    ("atan2(x)", "takes 2 arguments"),
    ("x +", "syntax error"),
    ("", "empty"),
    ("9**9**9**9", "exponent|finite"),
    ("x**1000", "exponent"),
    ("x if y else 1", "conditional"),
    ("x < y", "comparison"),
    ("x % 2", "operator"),
    ("x // 2", "operator"),
    ("1/0", "division by zero"),
    ("sin(x=1)", "keyword|takes"),
    ("x" + "+x" * 3000, "characters long"),
    ("-" * 200 + "x", "nested"),
    ("sin(" * 100 + "x" + ")" * 100, "nested"),
    ("True", "boolean|bool"),
    (float("nan"), "not finite"),
    (float("inf"), "not finite"),
    ("1e400", "not finite"),
    ("max(x, atan2(0, x - x))", "undefined"),           # found by the property test
    ("x / (y - y)", "division by zero"),
    ("0**(-x**2 - 1) + x", "undefined|infinite"),
])
def test_parse_rejects(text, match):
    with pytest.raises(InputError, match=match) as ei:
        parse_expression(text, "dynamics.x2", NAMES, scope="states: x, y")
    assert str(ei.value).startswith("dynamics.x2")


def test_injection_has_no_side_effect(tmp_path):
    marker = tmp_path / "pwned"
    text = f"__import__('os').system('touch {marker}')"
    with pytest.raises(InputError):
        parse_expression(text, "k", NAMES)
    assert not marker.exists()


BASE = """
name: t
states: [x1, x2]
controls: [u]
dynamics: {x1: x2, x2: -x1 + u}
bounds: {u: [-1, 1]}
initial: {x1: -5, x2: 5}
final: {x1: 0, x2: 0}
solver: {tf0: 20}
"""


def _with(**changes):
    data = yaml.safe_load(BASE)
    for k, v in changes.items():
        node = data
        parts = k.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        if v is _DEL:
            node.pop(parts[-1])
        else:
            node[parts[-1]] = v
    return data


_DEL = object()


@pytest.mark.parametrize("changes, key, match", [
    ({"dynamics.x2": "-x1 + w"}, "dynamics.x2", r"unknown name 'w' \(states: x1, x2; controls: u; constants: none; time: t\)"),
    ({"dynamics.x2": _DEL}, "dynamics", "state 'x2' has no dynamics"),
    ({"dynamics.x3": "x1"}, "dynamics.x3", "not a state"),
    ({"bounds.u": [1, -1]}, "bounds.u", "must be below"),
    ({"bounds.u": [1, 1]}, "bounds.u", "must be below"),
    ({"bounds.u": ["a", 1]}, "bounds.u.0", "unknown name"),
    ({"bounds.u": [-1]}, "bounds.u", r"\[lower, upper\]"),
    ({"solver.tf0": 0}, "solver.tf0", "positive"),
    ({"solver.tf0": -3}, "solver.tf0", "positive"),
    ({"solver.tf0": float("nan")}, "solver.tf0", "finite"),
    ({"initial.x1": float("inf")}, "initial.x1", "finite"),
    ({"initial.x2": _DEL}, "initial", "no initial value"),
    ({"final": {}}, "final", "at least one state"),
    ({"name": _DEL}, "name", "required"),
    ({"name": "bad name!"}, "name", "must match"),
    ({"states": []}, "states", "non-empty"),
    ({"controls": ["x1"]}, "controls.0", "already used"),
    ({"constants": {"x1": 3}}, "constants.x1", "already used"),
    ({"constants": {"sin": 3}}, "constants.sin", "reserved"),
    ({"bogus": 1}, "bogus", "unknown key"),
    ({"solver.gamma": 1}, "solver.gamma", "unknown key"),
    ({"solver.R": [1, 2]}, "solver.R", "one per control"),
    ({"solver.beta": 1}, "solver.beta", "greater than 1"),
    ({"dynamics.x2": "x1"}, "dynamics", "uncontrollable"),
    ({"definitions": {"a": "b + 1", "b": "a * 2"}}, "definitions.a", "cycle: a -> b -> a"),
    ({"definitions": {"a": "a + 1"}}, "definitions.a", "cycle"),
    ({"linear_model": {"A": [[0, 1]], "B": [[0], [1]]}}, "linear_model.A", "2x2"),
    ({"smoothing": {"sign": -1}}, "smoothing.sign", "positive"),
    ({"literature": [{"method": "m", "tf": 1, "expect": "yes"}]}, "literature.0.expect", "true or false"),
    ({"literature": [{"method": "m", "tf": 1, "expect": True, "rtol": 0}]}, "literature.0.rtol", "positive"),
    ({"literature": [{"method": "a", "tf": 1, "expect": True}, {"method": "b", "tf": 2, "expect": True}]},
     "literature", "at most one entry"),
    ({"solver.time_limit": 0}, "solver.time_limit", "positive"),
    ({"solver.control_law": "exact"}, "solver.control_law", "linear_model .* or secant"),
    ({"units": {"q": "m"}}, "units.q", r"'q' is not a state, a control or t \(states: x1, x2; controls: u\)"),
    ({"units": {"x1": 5}}, "units.x1", "unit string"),
    ({"units": {"x1": True}}, "units.x1", "unit string"),
    ({"units": {"x1": None}}, "units.x1", "unit string"),
    ({"units": {"u": ["N", "m"]}}, "units.u", "unit string"),
    ({"units": {"x1": " "}}, "units.x1", "non-empty"),
    ({"units": {"x1": "m\nrad"}}, "units.x1", "one-line"),
    ({"units": {"t": "s" * 41}}, "units.t", "at most 40"),
    ({"units": ["m"]}, "units", "mapping"),
    ({"units": "SI"}, "units", "mapping"),
    ({"states": ["t", "x2"], "dynamics": {"t": "x2", "x2": "-t + u"}, "initial": {"t": 1, "x2": 0},
      "final": {"t": 0, "x2": 0}, "units": {"t": "s"}}, "units.t", "ambiguous"),
])
def test_validation_table(changes, key, match):
    with pytest.raises(InputError, match=match) as ei:
        build_problem(_with(**changes))
    assert ei.value.key == key
    assert "\n" not in str(ei.value)


def test_valid_base_and_definitions():
    p = build_problem(_with(**{"definitions": {"w": "2*k", "v": "w + x1"}, "constants": {"k": 0.5},
                                "dynamics.x2": "-v + u"}))
    x1, u = sp.Symbol("x1", real=True), sp.Symbol("u", real=True)
    assert sp.simplify(p.dynamics[1] - (-(1 + x1) + u)) == 0
    assert p.final == (0.0, 0.0)


def test_units():
    p = build_problem(_with(units={"x1": "rad", "x2": "rad/s", "u": "N m", "t": "s"}))
    assert p.units == {"x1": "rad", "x2": "rad/s", "u": "N m", "t": "s"} and p.time_unit == "s"
    assert build_problem(_with(units={"x2": "m/s²"})).units == {"x2": "m/s²"}
    assert build_problem(_with()).units == {} and build_problem(_with()).time_unit is None
    p = build_problem(_with(states=["t", "x2"], dynamics={"t": "x2", "x2": "-t + u"}, initial={"t": 1, "x2": 0},
                            final={"t": 0, "x2": 0}, units={"x2": "m"}))
    assert p.units == {"x2": "m"}                      # a state called t is fine without units.t


def test_units_override(problems_dir):
    p = load_problem(problems_dir / "harmonic_oscillator.yaml", ["units.x1=m", "units.t=s"])
    assert p.units == {"x1": "m", "t": "s"}
    with pytest.raises(InputError, match="units.w") as ei:
        load_problem(problems_dir / "harmonic_oscillator.yaml", ["units.w=m"])
    assert ei.value.key == "units.w"


@pytest.mark.parametrize("text, match", [
    ("a: [1, 2\n", "not valid YAML"),
    ("", "empty"),
    ("- 1\n- 2\n", "mapping"),
    ("just a string", "mapping"),
    ("a: &x [1]\nb: *x\n", "aliases"),
    ("a: 1\na: 2\n", "duplicate"),
])
def test_yaml_level(tmp_path, text, match):
    f = tmp_path / "p.yaml"
    f.write_text(text)
    with pytest.raises(InputError, match=match):
        load_problem(f)


def test_binary_file(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_bytes(b"\x00\x01\x02garbage")
    with pytest.raises(InputError, match="binary"):
        load_problem(f)


def test_line_numbers(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text(BASE.replace("x2: -x1 + u", "x2: -x1 + w"))
    with pytest.raises(InputError) as ei:
        load_problem(f)
    assert ei.value.line == 5
    assert str(ei.value).startswith("dynamics.x2 (line 5):")


def test_overrides(problems_dir):
    p = load_problem(problems_dir / "f8_aircraft.yaml", ["solver.tf0=12", "bounds.u.1=0.06", "solver.R=[2]"])
    assert p.solver.tf0 == 12
    assert p.bounds[0] == (-0.05236, 0.06)
    assert p.solver.R == (2.0,)


def test_seed_files_load(problems_dir):
    names = sorted(Path(f).stem for f in problems_dir.glob("*.yaml"))
    assert {"harmonic_oscillator", "robot_arm", "double_spring_mass", "f8_aircraft", "f8_aircraft_garrard"} <= set(names)
    for f in problems_dir.glob("*.yaml"):
        p = load_problem(f)
        assert p.name == f.stem


def test_yaml_lines_map():
    data, lines = load_yaml_text("a:\n  b: 1\n  c: [1, 2]\n")
    assert data == {"a": {"b": 1, "c": [1, 2]}}
    assert lines["a.b"] == 2 and lines["a.c"] == 3
