"""Property tests of the expression parser (Hypothesis).

Random strings and random expression trees either parse to an expression
equal to an independent reference evaluation, or raise the tool's own
InputError.  Never anything else.
"""

import math

import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from toc_cli.errors import InputError
from toc_cli.expr import parse_expression

x, y = sp.symbols("x y", real=True)
NAMES = {"x": x, "y": y}
POINT = {"x": 0.7, "y": -1.3}
FUNCS1 = {"sin": math.sin, "cos": math.cos, "atan": math.atan, "exp": math.exp, "tanh": math.tanh,
          "abs": abs, "sqrt": math.sqrt, "log": math.log}
FUNCS2 = {"atan2": math.atan2, "min": min, "max": max}

leaf = st.one_of(st.sampled_from(["x", "y", "pi"]),
                 st.integers(min_value=0, max_value=50).map(str),
                 st.floats(min_value=0, max_value=100, allow_nan=False).map(lambda v: f"{v:.3f}"))


def tree(children):
    return st.one_of(
        st.tuples(st.sampled_from(["+", "-", "*", "/", "**"]), children, children),
        st.tuples(st.just("neg"), children),
        st.tuples(st.sampled_from(sorted(FUNCS1)), children),
        st.tuples(st.sampled_from(sorted(FUNCS2)), children, children),
    )


trees = st.recursive(leaf, tree, max_leaves=12)


def render(t):
    if isinstance(t, str):
        return t
    op = t[0]
    if op == "neg":
        return f"(-{render(t[1])})"
    if op in FUNCS1 or op in FUNCS2:
        return f"{op}({', '.join(render(a) for a in t[1:])})"
    return f"({render(t[1])} {op} {render(t[2])})"


def reference(t):
    if isinstance(t, str):
        return math.pi if t == "pi" else POINT.get(t, None) if t in POINT else float(t)
    op = t[0]
    if op == "neg":
        return -reference(t[1])
    if op in FUNCS1:
        return float(FUNCS1[op](reference(t[1])))
    if op in FUNCS2:
        return float(FUNCS2[op](reference(t[1]), reference(t[2])))
    a, b = reference(t[1]), reference(t[2])
    return {"+": lambda: a + b, "-": lambda: a - b, "*": lambda: a * b, "/": lambda: a / b,
            "**": lambda: a ** b}[op]()


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=60))
def test_random_text_parses_or_input_error(text):
    try:
        parse_expression(text, "dynamics.x", NAMES, scope="states: x, y")
    except InputError as exc:
        assert str(exc).startswith("dynamics.x")


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(trees)
def test_random_trees_match_reference(t):
    text = render(t)
    try:
        expr = parse_expression(text, "dynamics.x", NAMES)
    except InputError:
        return                                          # the tool's own error: allowed
    try:
        ref = reference(t)
    except (ValueError, OverflowError, ZeroDivisionError, TypeError):
        return                                          # undefined at the test point
    if not isinstance(ref, float) or not math.isfinite(ref) or abs(ref) > 1e12:
        return
    got = complex(expr.subs({x: POINT["x"], y: POINT["y"]}).evalf(30))
    if abs(got.imag) > 1e-9 * max(1.0, abs(ref)):
        pytest.fail(f"{text}: complex value {got} for real reference {ref}")
    assert math.isclose(got.real, ref, rel_tol=1e-7, abs_tol=1e-9), (text, got, ref)
