"""Interior arcs: the control that minimizes H where f is not affine in it.

On the time-optimal Hamiltonian H = 1 + pᵀf (eq. 7 with L = 1), Pontryagin's
minimum condition (eq. 10) picks u_i* = argmin over [U_i⁻, U_i⁺] of H(x, p, u)
with the other controls held.  Where f is affine in u_i the minimum is at a
bound (bang) or undetermined (singular: toc_cli.model.singular).  Otherwise it
may lie inside the bounds, and the law is derived here once, symbolically:

* ``trig``: H = A + B cos u_i + C sin u_i (u_i only inside sin and cos: a
  steering or thrust angle) has its unconstrained minimum at
  u_i = atan2(−C, −B) (Bryson & Ho 1975, §2.7); where the bounds span 2π the
  control is an **angle** and that minimum is always admissible;
* ``polynomial``: H a polynomial in u_i (a quadratic gain, a cubic control
  effectiveness): the real roots of ∂H/∂u_i inside the bounds, and the bounds;
* ``numeric``: any other dependence, minimized pointwise (a grid of
  ``levels`` values, then a bounded scalar minimization around the best).

Where the unconstrained minimum is outside the bounds, or H is not convex in
u_i there, the candidates are the interior minimum and both bounds, and the
lowest H wins: the arc saturates.  ∂H/∂u_i and ∂²H/∂u_i² are compiled too,
for the necessary conditions (∂H/∂u_i = 0 and the Legendre–Clebsch condition
∂²H/∂u_i² ≥ 0 on an interior arc).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..lazy import sympy as sp
from ..settings import DEFAULT
from ..cache import compiled_set
from .pmp import floats, is_affine_in_u, scalar_from, scalar_item
from .problem import Problem

#: Slack on "the bounds span 2π" (the problem file's pi and 2*pi in floating point).
_TURN_SLACK = 1e-12


@dataclass(frozen=True)
class InteriorLaw:
    """u_i*(x, p, other controls) of control i (see the module doc).

    Attributes
    ----------
    index : int
    kind : str
        ``trig``, ``polynomial`` or ``numeric``.
    angle : bool
        The bounds span 2π and u_i enters through sin and cos only: the minimizer is
        taken on the circle, and crossing a bound is no discontinuity of the motion.
    others : tuple of str
        The names of the other controls the law depends on (their values are passed in
        that order).
    expression : str
        The law as text (``toc check``).
    """

    index: int
    kind: str
    angle: bool
    bounds: tuple[float, float]
    others: tuple
    expression: str
    _coef: Callable = field(repr=False, compare=False)      # (x, p, others) -> coefficients
    _H: Callable = field(repr=False, compare=False)         # (x, p, u_i, others) -> H - 1
    _dH: Callable = field(repr=False, compare=False)        # -> [∂H/∂u_i, ∂²H/∂u_i²]
    interior = True

    def law_fn(self, x, p, others=()) -> float:
        """u_i* at one point (the shooting's right-hand side calls it)."""
        args = (*floats(x), *floats(p), *floats(others))
        lo, hi = self.bounds
        if self.kind == "trig":
            B, C = self._coef(*args)
            u = _wrapped(math.atan2(-C, -B), lo, hi)
            if self.angle:
                return u
            cands = [lo, hi] + ([u] if lo <= u <= hi else [])
        elif self.kind == "polynomial":
            c = [float(v) for v in self._coef(*args)]         # highest power first
            cands = [lo, hi] + [r for r in _stationary(c) if lo <= r <= hi]
            return min(cands, key=lambda v: _horner(c, v))
        else:
            grid = np.linspace(lo, hi, DEFAULT.singular.interior_levels)
            h = [self.H(x, p, g, others) for g in grid]
            k = int(np.nanargmin(h))
            cands = [grid[k], _refine(lambda v: self.H(x, p, v, others), grid, k)]
        return min(cands, key=lambda v: self.H(x, p, v, others))

    def H(self, x, p, u, others=()) -> float:
        """H − 1 = pᵀf at u_i = u (the terms that depend on u_i)."""
        return float(self._H(*floats(x), *floats(p), float(u), *floats(others))[0])

    def derivatives(self, x, p, u, others=()) -> tuple[float, float]:
        """(∂H/∂u_i, ∂²H/∂u_i²) at u_i = u."""
        d = self._dH(*floats(x), *floats(p), float(u), *floats(others))
        return float(d[0]), float(d[1])


#: A root of ∂H/∂u_i whose imaginary part is below this is real (a double root that
#: round-off split into a complex pair).
_REAL_ROOT = 1e-12


def _horner(c: list, v: float) -> float:
    """The polynomial with coefficients ``c`` (highest power first) at v."""
    out = 0.0
    for a in c:
        out = out * v + a
    return out


def _stationary(c: list) -> list:
    """The real roots of the derivative of the polynomial ``c`` (highest power first):
    closed form up to a quadratic derivative (a cubic control effectiveness; the
    cancellation-free quadratic formula), numpy's companion matrix beyond.  Called at every
    right-hand side evaluation of an interior arc's shooting."""
    deg = len(c) - 1
    d = [a * (deg - k) for k, a in enumerate(c[:-1])]
    while d and d[0] == 0.0:
        d = d[1:]
    if len(d) <= 1:
        return []
    if len(d) == 2:
        return [-d[1] / d[0]]
    if len(d) == 3:
        a, b, q = d
        disc = b * b - 4.0 * a * q
        if disc < 0.0:
            return [-b / (2.0 * a)] if math.sqrt(-disc) / (2.0 * abs(a)) < _REAL_ROOT else []
        s = -0.5 * (b + math.copysign(math.sqrt(disc), b))
        return [s / a, q / s] if s != 0.0 else [0.0, 0.0]
    return [float(r.real) for r in np.roots(d) if abs(r.imag) < _REAL_ROOT]


def _wrapped(u: float, lo: float, hi: float) -> float:
    """u moved by a whole turn into [lo, hi] where it can be (an angle: into [lo, lo + 2π));
    else u itself (then outside the bounds)."""
    if hi - lo >= 2 * math.pi - _TURN_SLACK:
        return lo + (u - lo) % (2 * math.pi)
    return next((v for v in (u, u - 2 * math.pi, u + 2 * math.pi) if lo <= v <= hi), u)


def _refine(h, grid, k) -> float:
    """The minimum of h near grid[k], bracketed by its neighbours."""
    from scipy.optimize import minimize_scalar

    a, b = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    res = minimize_scalar(h, bounds=(a, b), method="bounded", options={"xatol": DEFAULT.singular.interior_xatol})
    return float(res.x)


def angle_controls(problem: Problem) -> tuple[int, ...]:
    """The controls that are angles: bounds spanning 2π, and in the dynamics only inside
    sin() and cos() of the control itself (a cheap test, no law derived)."""
    known = problem.known("angle_controls")
    if known is not None:
        return tuple(known)
    out = []
    for i, (lo, hi) in enumerate(problem.bounds):
        if hi - lo < 2 * math.pi - _TURN_SLACK:
            continue
        u = problem.u_syms[i]
        c, s = sp.Dummy("c"), sp.Dummy("s")
        rest = [e.subs({sp.cos(u): c, sp.sin(u): s}) for e in problem.dynamics]
        if any(e.has(c) or e.has(s) for e in rest) and not any(u in e.free_symbols for e in rest):
            out.append(i)
    return tuple(out)


def costate_symbols(problem: Problem) -> tuple:
    return tuple(sp.Symbol(f"p_{s}", real=True) for s in problem.states)


def _interior_items(problem: Problem, i: int) -> dict:
    """The law of control i as derivation-cache items (see :func:`interior_laws`): {} where
    f is affine in u_i (bang or singular arcs)."""
    u = problem.u_syms[i]
    f = list(problem.dynamics)
    if all(sp.Poly(sp.expand(e), u).degree() <= 1 if e.is_polynomial(u) else False for e in f):
        return {}
    x, p = problem.x_syms, costate_symbols(problem)
    H = sp.expand(sum(pk * fk for pk, fk in zip(p, f)))
    others = tuple(sorted((H.free_symbols & set(problem.u_syms)) - {u}, key=str))
    lo, hi = (float(b) for b in problem.bounds[i])
    coef, kind, text = _trig(H, u)
    if coef is None:
        coef, kind, text = _polynomial(H, u)
    dH = [sp.diff(H, u), sp.diff(H, u, 2)]
    angle = kind == "trig" and hi - lo >= 2 * math.pi - _TURN_SLACK
    meta = {"index": i, "kind": kind or "numeric", "angle": angle, "bounds": [lo, hi],
            "others": [str(o) for o in others], "expression": text or f"argmin over [{lo:g}, {hi:g}] of pᵀf",
            "coef": coef is not None}
    h_item = scalar_item([*x, *p, u, *others], [H])
    out = {f"H{i}": (*h_item[:4], {**h_item[4], "law": meta}),         # the law's facts ride on H
           f"dH{i}": scalar_item([*x, *p, u, *others], dH)}
    if coef is not None:
        out[f"coef{i}"] = scalar_item([*x, *p, *others], coef)
    return out


def interior_law(problem: Problem, i: int) -> InteriorLaw | None:
    """The law of control i, or None where f is affine in u_i (bang or singular arcs)."""
    return interior_laws(problem, (i,)).get(i)


def _trig(H, u):
    """(B, C) of H = A + B cos u + C sin u, or (None, '', '')."""
    c, s = sp.Dummy("c"), sp.Dummy("s")
    Ht = sp.expand(sp.expand_trig(H)).subs({sp.cos(u): c, sp.sin(u): s})
    if u in Ht.free_symbols or not Ht.is_polynomial(c, s):
        return None, "", ""
    poly = sp.Poly(Ht, c, s)
    if poly.total_degree() > 1:
        return None, "", ""
    B, C = Ht.coeff(c), Ht.coeff(s)
    return [B, C], "trig", f"{u} = atan2({sp.sstr(-C)}, {sp.sstr(-B)})"


def _polynomial(H, u):
    """H's coefficients in u, highest power first, or (None, '', '')."""
    if not H.is_polynomial(u):
        return None, "", ""
    coeffs = sp.Poly(H, u).all_coeffs()
    return coeffs, "polynomial", f"{u} = argmin over the bounds of {sp.sstr(sp.Poly(H, u).as_expr())}"


def interior_laws(problem: Problem, controls=None) -> dict[int, InteriorLaw]:
    """{control index: law} of every control f is not affine in (of ``controls``, all by
    default).  The laws' functions and facts come from the derivation cache, keyed on the
    problem's key and bounds: a cached solve derives nothing and imports no sympy."""
    if is_affine_in_u(problem):
        return {}
    wanted = tuple(range(problem.m)) if controls is None else tuple(int(i) for i in controls)

    def build():
        out = {}
        for i in wanted:
            out.update(_interior_items(problem, i))
        return out

    funcs = compiled_set(["interior", *problem.cache_key, repr([tuple(map(float, b)) for b in problem.bounds]),
                          repr(wanted)], build)
    laws = {}
    for i in wanted:
        if f"H{i}" not in funcs:
            continue
        meta = funcs[f"H{i}"][0]["law"]
        laws[i] = InteriorLaw(index=i, kind=meta["kind"], angle=meta["angle"], bounds=tuple(meta["bounds"]),
                              others=tuple(meta["others"]), expression=meta["expression"],
                              _coef=scalar_from(funcs[f"coef{i}"]) if meta["coef"] else (lambda *a: np.zeros(0)),
                              _H=scalar_from(funcs[f"H{i}"]), _dH=scalar_from(funcs[f"dH{i}"]))
    return laws
