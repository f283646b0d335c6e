"""Property tests of the expression parser (Hypothesis).

Random strings and random expression trees either parse to an expression
equal to an independent reference evaluation, or raise the tool's own
InputError.  Never anything else.
"""

import math

import mpmath as mp
import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from toc_cli.errors import InputError
from toc_cli.model.expr import parse_expression

x, y = sp.symbols("x y", real=True)
NAMES = {"x": x, "y": y}
POINT = {"x": 0.7, "y": -1.3}
FUNCS1 = ["abs", "atan", "cos", "exp", "log", "sin", "sqrt", "tanh"]
FUNCS2 = ["atan2", "max", "min"]
mp.mp.dps = 60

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


def _apply(op, args, lib):
    """One node of the tree with the functions of ``lib`` (math or mpmath), real domain only."""
    a = args[0]
    b = args[1] if len(args) > 1 else None
    if op == "neg":
        return -a
    if op in ("sqrt", "log") and (a < 0 or (op == "log" and a == 0)):
        raise ValueError(op)
    if op == "atan2":
        if a == 0 and b == 0:                           # undefined; math returns 0 by convention
            raise ValueError(op)
        return lib.atan2(a, b)
    if op == "**" and a == 0 and b < 0:
        raise ZeroDivisionError("0 ** negative")
    if op == "**" and a < 0 and b != int(b):
        raise ValueError("negative base")
    table = {"+": lambda: a + b, "-": lambda: a - b, "*": lambda: a * b, "/": lambda: a / b,
             "**": lambda: a ** b, "abs": lambda: abs(a), "min": lambda: min(a, b),
             "max": lambda: max(a, b)}
    return table[op]() if op in table else getattr(lib, op)(a)


def reference(t):
    """(value, depends_on_variables) of tree ``t``, evaluated independently of sympy.

    The parser documents that constant sub-expressions are folded in float64, so
    those are evaluated with ``math``; anything that depends on x or y is
    evaluated with mpmath at 60 digits, like sympy's arbitrary-precision evalf.
    """
    if isinstance(t, str):
        if t in POINT:
            return mp.mpf(POINT[t]), True
        return (math.pi if t == "pi" else float(t)), False
    args = [reference(c) for c in t[1:]]
    if not any(dep for _, dep in args):
        return float(_apply(t[0], [v for v, _ in args], math)), False
    return _apply(t[0], [mp.mpf(v) for v, _ in args], mp), True


@settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=60))
def test_random_text_parses_or_input_error(text):
    try:
        parse_expression(text, "dynamics.x", NAMES, scope="states: x, y")
    except InputError as exc:
        assert str(exc).startswith("dynamics.x")


def _compare(t) -> bool:
    """Check tree ``t`` against the reference; False when there is nothing to compare
    (the parser's own InputError, or the reference undefined or huge at POINT)."""
    text = render(t)
    try:
        expr = parse_expression(text, "dynamics.x", NAMES)
    except InputError:
        return False                                    # the tool's own error: allowed
    try:
        ref = float(reference(t)[0])
    except (ValueError, OverflowError, ZeroDivisionError, TypeError):
        return False                                    # undefined at the test point
    if not math.isfinite(ref) or abs(ref) > 1e12:
        return False
    # the parsed expression, compiled for mpmath at the same 60 digits (sympy's own evalf
    # trips over zeros without precision, e.g. in Max(x, Max(x, 1.0) - 1.0))
    f = sp.lambdify((x, y), expr, modules="mpmath")
    try:
        got = complex(f(mp.mpf(POINT["x"]), mp.mpf(POINT["y"])))
    except (ZeroDivisionError, ValueError):
        pytest.fail(f"{text}: the parsed expression fails where the reference is {ref}")
    if abs(got.imag) > 1e-9 * max(1.0, abs(ref)):
        pytest.fail(f"{text}: complex value {got} for real reference {ref}")
    assert math.isclose(got.real, ref, rel_tol=1e-7, abs_tol=1e-9), (text, got, ref)
    return True


#: At least this fraction of the random trees must be compared with the reference
#: (the rest parse to InputError or are undefined at POINT).  Measured: 247 of the 300
#: examples of the default profile, 87.5% of the 20000 of ``make fuzz``.
MIN_COMPARED = 0.6


def test_random_trees_match_reference():
    """Random trees parse to the reference value, or raise InputError; and most of
    them really are compared (a generator drifting to undefined trees would
    otherwise pass without comparing anything)."""
    counts = {"examples": 0, "compared": 0}

    @settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(trees)
    def check(t):
        counts["examples"] += 1
        counts["compared"] += _compare(t)

    check()
    assert counts["examples"] > 0
    assert counts["compared"] >= MIN_COMPARED * counts["examples"], counts
