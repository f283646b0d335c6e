"""Linear time-invariant dynamics ẋ = A x + B u + c, read exactly from the expressions.

Where every right-hand side is affine in the states and the controls with numeric
coefficients (no sign(), no ``t`` other than as a state of its own, no
constraints), the flow of a piecewise-constant control is a product of matrix
exponentials, and toc_cli.finish.exact_linear evaluates its candidates in ball
arithmetic.  The coefficients are kept as decimal strings of :data:`DIGITS`
significant digits of the value toc holds: a rational such as x/3 exactly, a
decimal written in the file (and a constant computed from one) as its nearest
double, the number the floating-point solver uses too; the boundary values and
bounds are doubles as well.  "Exact" is relative to those numbers: a coefficient
0.1 is 0.1000000000000000055511..., which moves a tf by about 1e-17 (relative).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..lazy import sympy as sp
from .problem import Problem

#: Significant digits of each coefficient (well past any working precision's need:
#: 200 bits are about 60 digits).
DIGITS = 80


@dataclass(frozen=True)
class LinearSystem:
    """ẋ = A x + B u + c with the entries as decimal strings (shapes n×n, n×m, n)."""

    A: tuple
    B: tuple
    c: tuple

    def floats(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (np.array(self.A, dtype=float), np.array(self.B, dtype=float), np.array(self.c, dtype=float))

    def as_lists(self) -> dict:
        return {"A": [list(r) for r in self.A], "B": [list(r) for r in self.B], "c": list(self.c)}


def linear_system(problem: Problem) -> LinearSystem | None:
    """The problem's :class:`LinearSystem`, or None where the dynamics are not linear
    time-invariant (or the problem has constraints, norm bounds or sign()).  Read from the
    parse snapshot where it recorded it (no sympy then)."""
    if problem.constrained or problem.polar:
        return None
    known = problem.known("linear")
    if known is not None:
        return _from_lists(known) if known else None
    key = problem.cache_key
    if key not in _DERIVED:
        _DERIVED[key] = _derive(problem)
    return _DERIVED[key]


#: Derived systems by the problem's derivation key (the numeric dynamics and the names).
_DERIVED: dict = {}


def linear_meta(problem: Problem):
    """What the parse snapshot records: the system as plain lists, or False."""
    s = None if problem.constrained or problem.polar else _derive(problem)
    return s.as_lists() if s is not None else False


def _from_lists(d: dict) -> LinearSystem:
    return LinearSystem(A=tuple(tuple(r) for r in d["A"]), B=tuple(tuple(r) for r in d["B"]), c=tuple(d["c"]))


def _number(e) -> str | None:
    """A constant coefficient as a decimal string, or None where it is not a real number."""
    e = sp.sympify(e) if isinstance(e, (int, float)) else e
    if e.free_symbols or not e.is_real:
        return None
    try:
        v = sp.N(e, DIGITS)
    except (TypeError, ValueError):
        return None
    if not v.is_Number or not np.isfinite(float(v)):
        return None
    return str(v) if v != 0 else "0"


def _derive(problem: Problem) -> LinearSystem | None:
    dyn = list(problem.dynamics)
    if any(e.has(sp.sign) for e in dyn):
        return None
    x, u = problem.x_syms, problem.u_syms
    zero = {s: sp.Integer(0) for s in (*x, *u)}
    A, B, c = [], [], []
    for e in dyn:
        row_a, row_b = [], []
        for syms, row in ((x, row_a), (u, row_b)):
            for s in syms:
                d = sp.diff(e, s)
                if d.free_symbols & set((*x, *u)) or d.has(sp.Derivative):
                    return None
                num = _number(d)
                if num is None:
                    return None
                row.append(num)
        rest = _number(sp.expand(e).xreplace(zero)) if not e.has(sp.zoo, sp.nan) else None
        if rest is None:
            return None
        A.append(tuple(row_a))
        B.append(tuple(row_b))
        c.append(rest)
    return LinearSystem(A=tuple(A), B=tuple(B), c=tuple(c))
