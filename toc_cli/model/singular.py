"""Singular arcs of the time-optimal problem: switching functions, singular control laws, GLC.

For a control-affine system ẋ = f(x, u) = f0(x) + Σ_j g_j(x)·u_j the
time-optimal Hamiltonian is H = 1 + pᵀf (Pontryagin; toc_cli.check.necessary) and
the switching function of control i is σ_i = ∂H/∂u_i = pᵀg_i(x).  Where σ_i
vanishes on an interval (a singular arc) the minimum principle says nothing
about u_i; the control is found by differentiating σ_i along the canonical
flow ẋ = ∂H/∂p, ṗ = −∂H/∂x until u_i appears (Bryson & Ho 1975, §8.3; Kelley,
Kopp & Moyer 1967).  With the other controls held constant the problem is a
scalar-control one, for which the odd derivatives never contain u_i (Robbins
1967) and u_i first appears in d^{2q}σ_i/dt^{2q} = a(x, p) + b(x, p)·u_i:
q is the order of the arc and u_i^s = −a/b its law.  On the arc
σ_i = σ̇_i = … = σ_i^{(2q−1)} = 0, and the generalized Legendre–Clebsch
(Kelley) condition (−1)^q ∂/∂u_i [d^{2q}σ_i/dt^{2q}] = (−1)^q·b ≥ 0 is
necessary for a minimum (Kelley 1964; Robbins 1967; Goh 1966).

Every σ_i^{(k)} is linear and homogeneous in p, σ_i^{(k)} = pᵀv_k(x), and
v_{k+1} = [f, v_k] = v_k,x·f − f_x·v_k (a Lie bracket; Krener 1977), which is
how the derivatives are computed: vectors in x alone are smaller to simplify
than expressions in (x, p).  Along a free-tf extremal H = 0.  When some n of
the v_k span R^n at every state, σ_i^{(k)} = 0 forces p = 0 and H = 1 ≠ 0: no
singular arc is possible (the double integrator, every controllable linear
system).  That is certified only by an n×n minor that is a nonzero number;
a span at generic states is not enough, since singular arcs lie where the
rank drops.  Otherwise the arc is "not ruled out" (``exists``), nothing more.

Whether a coefficient is identically zero is decided numerically (at
singular.zero_digits digits, at sample points near the x0–x_f segment) after a bounded
symbolic simplification, so a large expression that sympy cannot reduce does
not hide a zero.

sign(v) in the dynamics is held constant (its value where v ≠ 0); the laws are
valid away from v = 0.
"""

from __future__ import annotations

import ast
import itertools
import json
import signal
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from ..deadline import TimeLimit, time_limit
from ..lazy import sympy as sp
from ..settings import DEFAULT
from .pmp import VecFunc, is_affine_in_u, scalar_from, scalar_function, scalar_item
from .problem import Problem

#: The derivation's bounds (orders, sizes, seconds, sample points): the default tuning's.
#: A law is derived once per problem and cached (:func:`cached_law`), whatever tuning the
#: solve that asks for it runs with, so the derivation does not take a tuning argument.
_T = DEFAULT.singular


class NotControlAffine(ValueError):
    """The dynamics are not affine in the controls: no switching-function analysis."""


@dataclass(frozen=True)
class SingularArc:
    """The singular law of one control (see the module docstring for the theory).

    Attributes
    ----------
    control, index : str, int
        The control u_i.
    exists : bool
        A singular arc of u_i is not ruled out: a law was found and the H = 0
        test did not exclude it.  ``reason`` says why not otherwise.
    reason : str
        Empty when ``exists``; else ``no singular law (…)`` or ``no singular
        arc possible: …``.
    switching : sympy Expr
        σ_i = pᵀg_i(x).
    derivatives : tuple of sympy Expr
        σ_i, σ̇_i, …, σ_i^{(2q−1)}: what vanishes on the arc (all derivatives
        computed when no law was found).
    order : int or None
        q: u_i first appears in d^{2q}σ_i/dt^{2q}.
    law : sympy Expr or None
        u_i^s(x, p, other controls).
    constant : bool
        The law is a number (``constant_value``): a singular arc is then an
        arc of a fixed control value, like a bang arc (Dubins: u = 0).
    glc : sympy Expr or None
        (−1)^q ∂/∂u_i [d^{2q}σ_i/dt^{2q}]; ≥ 0 on a minimizing arc.
    x, p, others : tuples of sympy Symbol
        The states, costates (``p_<state>``) and the other controls (held
        constant; they keep their names) the expressions use.
    law_fn, derivatives_fn, glc_fn : callable or None
        ``fn(x, p, w)``: x, p of shape (n, N) and w (the other controls in
        ``others`` order) of shape (m−1, N) or (m−1,); 1-D x and p are one
        point.  Return shapes (N,), (2q, N), (N,); the trailing N is dropped
        for one point.
    """

    control: str
    index: int
    exists: bool
    reason: str
    switching: sp.Expr
    derivatives: tuple
    order: int | None = None
    law: sp.Expr | None = None
    constant: bool = False
    constant_value: float | None = None
    glc: sp.Expr | None = None
    x: tuple = ()
    p: tuple = ()
    others: tuple = ()
    law_fn: Callable | None = field(default=None, repr=False, compare=False)
    derivatives_fn: Callable | None = field(default=None, repr=False, compare=False)
    glc_fn: Callable | None = field(default=None, repr=False, compare=False)

    @property
    def has_law(self) -> bool:
        return self.law is not None


# --------------------------------------------------------------------------- the canonical flow


class _Canonical:
    """Symbols, f with sign() frozen, H = 1 + pᵀf and the total time derivative d/dt."""

    def __init__(self, problem: Problem, fixed: dict | None):
        if not is_affine_in_u(problem):
            raise NotControlAffine("the dynamics are not affine in the controls, so H has no switching "
                                   "functions ∂H/∂u_i independent of u (singular-arc analysis needs "
                                   "f = f0(x) + Σ g_j(x)·u_j)")
        self.problem = problem
        self.x, self.u = problem.x_syms, problem.u_syms
        self.p = tuple(sp.Symbol(f"p_{s}", real=True) for s in problem.states)
        signs = sorted({s for e in problem.dynamics for s in e.atoms(sp.sign)}, key=sp.default_sort_key)
        self.frozen = {s: sp.Dummy(f"sign{j}", real=True) for j, s in enumerate(signs)}
        self.thaw = {d: s for s, d in self.frozen.items()}
        subs = {sp.Symbol(c, real=True): sp.Float(v) if not isinstance(v, sp.Basic) else v
                for c, v in (fixed or {}).items()}
        self.fixed = subs
        self.f = sp.Matrix([e.xreplace(self.frozen).xreplace(subs) for e in problem.dynamics])
        self.fx = self.f.jacobian(self.x)

    def bracket(self, v: sp.Matrix) -> sp.Matrix:
        """w with d/dt (pᵀv) = pᵀw along ẋ = ∂H/∂p = f, ṗ = −∂H/∂x = −f_xᵀp: w = v_x·f − f_x·v
        (the Lie bracket [f, v]; the controls constant in time), each entry simplified."""
        w = v.jacobian(self.x) * self.f - self.fx * v
        return w.applyfunc(lambda e: e.replace(sp.DiracDelta, lambda *a: sp.S.Zero))

    def g(self, i: int) -> sp.Matrix:
        """g_i = ∂f/∂u_i, so that σ_i = ∂H/∂u_i = pᵀg_i(x)."""
        return self.f.diff(self.u[i]).applyfunc(_simplify)

    def dot_p(self, v: sp.Matrix) -> sp.Expr:
        """pᵀv, simplified."""
        return _simplify(sp.Add(*[pk * vk for pk, vk in zip(self.p, v)]))

    def sigma(self, i: int) -> sp.Expr:
        """σ_i = ∂H/∂u_i = pᵀg_i(x)."""
        return self.dot_p(self.g(i))


def _simplify(e: sp.Expr) -> sp.Expr:
    """Bounded-effort simplification: sp.simplify on small expressions, cancel on mid-sized
    ones, nothing on large ones (whether a coefficient vanishes is decided numerically anyway)."""
    ops = sp.count_ops(e)
    if ops <= _T.simplify_max_ops:
        return sp.simplify(e)
    if ops <= _T.cancel_max_ops:
        return sp.cancel(e)
    return e


def switching_functions(problem: Problem) -> tuple[sp.Expr, ...]:
    """σ_i = pᵀg_i(x), one per control, costates named ``p_<state>``.

    Raises
    ------
    NotControlAffine
        When f is not affine in u.
    """
    can = _Canonical(problem, None)
    return tuple(can.sigma(i).xreplace(can.thaw) for i in range(problem.m))


# --------------------------------------------------------------------------- numerical samples


class _Samples:
    """Sample points (x near the x0–x_f segment, random p, other controls in their bounds, ±1 signs)."""

    def __init__(self, can: _Canonical):
        rng = np.random.default_rng(_T.sample_seed)
        pr = can.problem
        x0 = np.array(pr.initial, dtype=float)
        xf = np.array([a if b is None else b for a, b in zip(pr.initial, pr.final)], dtype=float)
        self.points = []
        for s in np.linspace(0.1, 0.9, _T.samples):
            xs = x0 + s * (xf - x0)
            xs = xs + _T.sample_spread * (1 + np.abs(xs)) * rng.uniform(-1, 1, xs.shape)
            pt = dict(zip(can.x, xs))
            pt.update(zip(can.p, rng.standard_normal(len(can.p))))
            for c, (lo, hi) in zip(can.u, pr.bounds):
                pt[c] = rng.uniform(lo, hi)
            pt.update({d: float(rng.choice([-1.0, 1.0])) for d in can.thaw})
            self.points.append(pt)

    def prune(self, v: sp.Matrix) -> sp.Matrix:
        """v with the entries that are numerically identically zero set to an exact 0 (their
        unsimplified forms would only swell the later brackets)."""
        return v.applyfunc(lambda e: sp.S.Zero if self.is_zero(e) else e)

    def is_zero(self, e: sp.Expr) -> bool:
        """e ≡ 0: symbolically, or numerically at every sample point where it is finite (≥ 2)."""
        if isinstance(e, sp.MatrixBase):
            return all(self.is_zero(c) for c in e)
        if e == 0:
            return True
        finite = 0
        for pt in self.points:
            v = complex(e.evalf(_T.zero_digits, subs={k: sp.Float(val, _T.zero_digits) for k,
                                                      val in pt.items()}))
            if not np.isfinite(v):
                continue
            if abs(v) > _T.zero_tol:
                return False
            finite += 1
        return finite >= 2


# --------------------------------------------------------------------------- the derivation


def _derivatives(can: _Canonical, i: int, samples: _Samples, stop: float):
    """v_0 = g_i, v_1, … with σ_i^{(k)} = pᵀv_k, until u_i appears: (vs, k, a, b, note) with
    d^kσ/dt^k = pᵀa + (pᵀb)·u_i.

    k is None when u_i never appears up to order _T.max_order or a derivative is
    identically zero (``note`` says which); b is not identically zero otherwise.
    """
    ui = can.u[i]
    vs = [can.g(i)]
    for k in range(1, 2 * _T.max_order + 1):
        if time.monotonic() > stop:
            raise TimeLimit("derivation time bound")
        size = sum(sp.count_ops(e) for e in vs[-1])
        if size > _T.max_ops:
            return vs, None, None, None, (f"d^{k - 1}σ/dt^{k - 1} grew to {size} operations (limit {_T.max_ops}) "
                                          f"before {ui} appeared")
        w = can.bracket(vs[-1])
        b = samples.prune(w.diff(ui).applyfunc(_simplify))
        a = samples.prune(w.subs(ui, 0).applyfunc(_simplify))
        if not samples.is_zero(b):
            return vs, k, a, b, ""
        if samples.is_zero(a):
            return vs, None, None, None, f"d^{k}σ/dt^{k} ≡ 0, so {ui} never appears"
        vs.append(a)
    return vs, None, None, None, f"{ui} does not appear up to d^{2 * _T.max_order}σ/dt^{2 * _T.max_order}"


def _ruled_out(can: _Canonical, i: int, vs) -> int:
    """H = 0 test (module docstring): the fewest leading derivatives r whose p-gradients v_0 … v_{r−1}
    span R^n at every state, so that σ = … = σ^{(r−1)} = 0 force p = 0 and H = 1 ≠ 0; 0 when no
    prefix is shown to.  Certified symbolically: some n×n minor is a nonzero number, whatever x (and
    at every bang combination of the other controls and every sign() value).  A span at generic x
    only is not enough: singular arcs lie on the states where the rank drops (x1' = u,
    x2' = 1 + x1²: σ = p1, σ̇ = −2·p2·x1, singular on x1 = 0 with p2 = −1)."""
    n = can.problem.n
    for r in range(n, len(vs) + 1):
        M = sp.Matrix.hstack(*vs[:r]).T
        for rows in itertools.combinations(range(r), n):
            if rows[-1] != r - 1 and r > n:
                continue                                # already tried with fewer derivatives
            sub = M.extract(list(rows), list(range(n)))
            if sum(sp.count_ops(e) for e in sub) > _T.det_max_ops or sub.has(*can.x):
                continue
            det = sub.det(method="berkowitz")
            if all(_nonzero(det.subs({**combo, **signs})) for combo in _bang_combos(can, i)
                   for signs in _sign_values(can)):
                return r
    return 0


def _nonzero(e: sp.Expr) -> bool:
    try:
        return abs(complex(e)) > _T.zero_tol
    except TypeError:                                   # still symbolic: not certified
        return False


def _sign_values(can: _Canonical) -> list[dict]:
    """Every ±1 assignment of the frozen sign() values (at most _T.max_bang_combos)."""
    out = [{}]
    for d in can.thaw:
        out = [{**o, d: v} for o in out for v in (-1, 1)][:_T.max_bang_combos]
    return out


def _bang_combos(can: _Canonical, i: int) -> list[dict]:
    """The other controls at every combination of their bounds (at most _T.max_bang_combos)."""
    others = [(c, b) for j, (c, b) in enumerate(zip(can.u,
                                                    can.problem.bounds)) if j != i and c not in can.fixed]
    combos = [{}]
    for c, (lo, hi) in others:
        combos = [{**d, c: v} for d in combos for v in (lo, hi)][:_T.max_bang_combos]
    return combos


def _impossible_reason(derivs, r: int, note: str) -> str:
    """``no singular arc possible: …`` from the r leading derivatives that rule the arc out."""
    shown = ", ".join(f"{_derivative_name(k)} = {e}" if sp.count_ops(e) <= _T.shown_max_ops else _derivative_name(k)
                      for k, e in enumerate(derivs[:r]))
    why = f"{shown} vanish together only at p = 0 (their p-gradients span R^n at every x), where H = 1 ≠ 0"
    return f"no singular arc possible: {why}{' (' + note + ')' if note else ''}"


def _derivative_name(k: int) -> str:
    return {0: "σ", 1: "σ̇", 2: "σ̈"}.get(k, f"σ^({k})")


# --------------------------------------------------------------------------- numeric functions


class _PointFunc:
    """``fn(x, p, w)`` of expressions in (x, p, other controls); see :class:`SingularArc`."""

    def __init__(self, exprs, x, p, others, scalar: bool):
        self.n, self.k, self.scalar = len(x), len(others), scalar
        exprs = list(exprs)
        self._f = VecFunc(sp.Matrix(exprs), [*x, *p, *others], (len(exprs), 1))
        self._exprs, self._args, self._point = exprs, [*x, *p, *others], None

    def _point_fn(self):
        """The math-module function, for one point (the shooting's right-hand side)."""
        if self._point is None:
            self._point = scalar_function(self._args, self._exprs)
        return self._point

    def _vec_fn(self):
        return self._f

    def __call__(self, x, p, w=()):
        x, p = np.asarray(x, dtype=float), np.asarray(p, dtype=float)
        if x.ndim == 1:
            out = self._point_fn()(*x.tolist(), *p.tolist(), *np.asarray(w, dtype=float).ravel().tolist())
            return out[0] if self.scalar else out
        N = x.shape[1]
        w = np.asarray(w, dtype=float)
        w = np.broadcast_to(w.reshape(self.k, -1) if self.k else np.zeros((0, 1)), (self.k, N))
        out = self._vec_fn()(*x, *p, *w)[:, 0, :]
        return out[0] if self.scalar else out


def _thaw_all(can: _Canonical, exprs):
    return tuple(e.xreplace(can.thaw) for e in exprs)


def _no_law(control, i, sigma, derivs, reason, can) -> SingularArc:
    return SingularArc(control=control, index=i, exists=False, reason=reason, switching=sigma,
                       derivatives=tuple(derivs), x=can.x, p=can.p, others=_others(can, i))


def _others(can: _Canonical, i: int) -> tuple:
    return tuple(c for j, c in enumerate(can.u) if j != i and c not in can.fixed)



def _time_bound(seconds: float):
    """SIGALRM bound on the sympy work when this is the main thread and no other timer runs
    (a solve's own limit is never replaced); otherwise only the checks between derivatives."""
    free = (hasattr(signal, "getitimer") and threading.current_thread() is threading.main_thread()
            and signal.getitimer(signal.ITIMER_REAL)[0] == 0)
    return time_limit(seconds if free else None)


def singular_law(problem: Problem, i: int | str, fixed: dict | None = None,
                 seconds: float = _T.check_seconds) -> SingularArc:
    """The singular control of control ``i`` with the other controls held constant.

    Parameters
    ----------
    problem : Problem
        A control-affine problem.
    i : int or str
        Index or name of the control.
    fixed : dict, optional
        Control name -> number for other controls to substitute; the others
        stay symbols (constant in time), so one law serves every combination
        of their bang values.
    seconds : float
        Time bound of the sympy work; beyond it the result says so.

    Returns
    -------
    SingularArc
        Never raises for a control-affine problem: when u_i does not appear
        up to order _T.max_order, or the time bound is exceeded, ``exists`` is
        False and ``reason`` says ``no singular law (…)``.

    Raises
    ------
    NotControlAffine
        When f is not affine in u.

    Notes
    -----
    Kelley's generalized Legendre–Clebsch condition (Bryson & Ho 1975, §8.3;
    Kelley, Kopp & Moyer 1967): (−1)^q ∂/∂u_i d^{2q}σ_i/dt^{2q} ≥ 0.
    """
    i = problem.controls.index(i) if isinstance(i, str) else int(i)
    control = problem.controls[i]
    bad = set(fixed or {}) - (set(problem.controls) - {control})
    if bad:
        raise ValueError(f"fixed: {', '.join(sorted(bad))} is not another control of the problem")
    _, read, write = _law_entry(problem, i, fixed)
    stored = read()            # kept only for a control-affine problem: NotControlAffine below
    if stored is not None:
        try:
            return attach_functions(_law_from_data(stored))
        except (ValueError, TypeError, KeyError, AttributeError):
            pass                                             # not readable: derive it again
    can = _Canonical(problem, fixed)
    sigma = can.sigma(i).xreplace(can.thaw)
    samples = _Samples(can)
    try:
        with _time_bound(seconds):
            law = _result(can, i, sigma, _derivatives(can, i, samples, time.monotonic() + seconds))
    except TimeLimit:
        return _no_law(control, i, sigma, (sigma,), f"no singular law (sympy exceeded the time bound of "
                                                    f"{seconds:g} s)", can)
    write(_law_data(law))
    return law


#: SingularArc fields kept in the derivation cache as expressions (srepr text).
_EXPR_FIELDS = ("switching", "derivatives", "law", "glc", "x", "p", "others")
_PLAIN_FIELDS = ("control", "index", "exists", "reason", "order", "constant", "constant_value")


def _law_parts(problem: Problem, i: int, fixed: dict | None) -> list[str]:
    """What a law's derivation reads (the dynamics, names, the sample segment x0–x_f, the
    control, the fixed values and the tuning of the derivation; not its time bound: a law
    that ran out of time is not kept)."""
    return ["singular", *problem.cache_key, repr(problem.initial), repr(problem.final), str(i),
            repr(sorted((fixed or {}).items())), repr(_T)]


def _law_entry(problem: Problem, i: int, fixed: dict | None):
    """The derivation cache's entry of a law (see :func:`_law_parts`)."""
    from ..cache import data_entry

    return data_entry(_law_parts(problem, i, fixed))


class _StoredExpr:
    """An expression of a law read from the cache, kept as its srepr text; sympy parses it
    (:func:`toc_cli.cache.expr_from_text`) only when it is shown."""

    def __init__(self, text: str):
        self.text = text

    def __str__(self) -> str:
        from ..cache import expr_from_text

        return str(expr_from_text(self.text))


class _StoredPointFunc(_PointFunc):
    """:class:`_PointFunc` of stored expressions (srepr ``texts``, symbols by ``names``):
    both of its functions come from the derivation cache under ``parts``, and the texts are
    parsed only on a miss."""

    def __init__(self, parts: list[str], texts: list[str], names: tuple[list, list, list], scalar: bool):
        self.parts, self.texts, self.names, self.scalar = parts, texts, names, scalar
        self.n, self.k = len(names[0]), len(names[2])
        self._f = self._point = None

    def _load(self):
        from ..cache import compiled_set, expr_from_text

        def build():
            exprs = [expr_from_text(t) for t in self.texts]
            args = [sp.Symbol(v, real=True) for v in (*self.names[0], *self.names[1], *self.names[2])]
            vf = VecFunc(sp.Matrix(exprs), args, (len(exprs), 1))
            return {"vec": (args, vf._exprs, "numpy", True, {"shape": [len(exprs), 1], "nz": vf.nz}),
                    "point": scalar_item(args, exprs)}

        funcs = compiled_set([*self.parts, "functions", json.dumps(self.texts)], build)
        meta, fn = funcs["vec"]
        self._f = VecFunc.ready(meta["shape"], meta["nz"], fn)
        self._point = scalar_from(funcs["point"])

    def _point_fn(self):
        if self._point is None:
            self._load()
        return self._point

    def _vec_fn(self):
        if self._f is None:
            self._load()
        return self._f


def _stored_law(problem: Problem, i: int) -> SingularArc | None:
    """The law of control i from the derivation cache, without sympy: plain fields, the
    expressions as :class:`_StoredExpr`, the functions as :class:`_StoredPointFunc`; None
    when the cache does not hold it (or holds it in another layout)."""
    _, read, _ = _law_entry(problem, i, None)
    d = read()
    if d is None:
        return None
    try:
        plain = {k: d[k] for k in _PLAIN_FIELDS}
        names = [_symbol_names(d[k]) for k in ("x", "p", "others")]
        if any(v is None for v in names):
            return None
        derivs = _tuple_texts(d["derivatives"])
        if derivs is None:
            return None
    except (KeyError, TypeError):
        return None
    parts = _law_parts(problem, i, None)
    arc = SingularArc(**plain, switching=_StoredExpr(d["switching"]), derivatives=tuple(map(_StoredExpr, derivs)),
                      law=None if d["law"] == "None" else _StoredExpr(d["law"]),
                      glc=None if d["glc"] == "None" else _StoredExpr(d["glc"]),
                      x=tuple(names[0]), p=tuple(names[1]), others=tuple(names[2]))
    if arc.law is None:
        return arc
    return replace(arc, law_fn=_StoredPointFunc(parts, [d["law"]], names, scalar=True),
                   derivatives_fn=_StoredPointFunc(parts, derivs, names, scalar=False),
                   glc_fn=_StoredPointFunc(parts, [d["glc"]], names, scalar=True))


def _tuple_items(text: str) -> list[ast.expr] | None:
    """The item nodes of a stored srepr tuple (``(Add(...), Symbol('x', real=True))``), or
    None when the text is not a tuple (the text is only parsed, never evaluated)."""
    try:
        node = ast.parse(text, mode="eval").body
    except SyntaxError:
        return None
    return list(node.elts) if isinstance(node, ast.Tuple) else None


def _symbol_names(text: str) -> list | None:
    """The names of a stored tuple of real symbols (``(Symbol('x', real=True), ...)``), or None."""
    items = _tuple_items(text)
    if items is None:
        return None
    names = []
    for it in items:
        ok = (isinstance(it, ast.Call) and isinstance(it.func, ast.Name) and it.func.id == "Symbol"
              and len(it.args) == 1 and isinstance(it.args[0], ast.Constant) and isinstance(it.args[0].value, str)
              and [(k.arg, getattr(k.value, "value", None)) for k in it.keywords] == [("real", True)])
        if not ok:
            return None
        names.append(it.args[0].value)
    return names


def _tuple_texts(text: str) -> list | None:
    """The srepr texts of the items of a stored tuple of expressions, or None."""
    items = _tuple_items(text)
    return None if items is None else [ast.get_source_segment(text, it) for it in items]


def _law_data(law: SingularArc) -> dict:
    from ..cache import expr_text

    return {**{k: getattr(law, k) for k in _PLAIN_FIELDS}, **{k: expr_text(getattr(law, k)) for k in _EXPR_FIELDS}}


def _law_from_data(data: dict) -> SingularArc:
    from ..cache import expr_from_text

    exprs = {k: expr_from_text(data[k]) for k in _EXPR_FIELDS}
    for k in ("derivatives", "x", "p", "others"):
        exprs[k] = tuple(exprs[k])
    return SingularArc(**{k: data[k] for k in _PLAIN_FIELDS}, **exprs)


def _result(can, i, sigma, derived) -> SingularArc:
    """The SingularArc of a finished derivation (see :func:`singular_law`); ``derived``:
    what :func:`_derivatives` returns (the derivatives of σ_i, the order k where u_i
    appears, its coefficients a + b·u_i, a note)."""
    vs, k, a, b, note = derived
    control = can.problem.controls[i]
    r = _ruled_out(can, i, vs)
    derivs = _thaw_all(can, [can.dot_p(v) for v in vs])
    if k is None:
        reason = _impossible_reason(derivs, r, note) if r else f"no singular law ({note})"
        return _no_law(control, i, sigma, derivs, reason, can)
    if k % 2:
        return _no_law(control, i, sigma, derivs,
                       f"no singular law ({can.u[i]} appears in the odd derivative d^{k}σ/dt^{k}, "
                       f"against the theory of control-affine systems: check the dynamics)", can)
    q = k // 2
    pa, pb = can.dot_p(a), can.dot_p(b)
    law, glc = _thaw_all(can, (_simplify(-pa / pb), _simplify((-1) ** q * pb)))
    constant = not law.free_symbols
    others = _others(can, i)
    reason = _impossible_reason(derivs, r, f"the formal law {control} = {law} never applies") if r else ""
    return SingularArc(
        control=control, index=i, exists=not r, reason=reason, switching=sigma,
        derivatives=derivs, order=q, law=law, constant=constant,
        constant_value=float(law) if constant else None, glc=glc, x=can.x, p=can.p, others=others,
        law_fn=_PointFunc([law], can.x, can.p, others, scalar=True),
        derivatives_fn=_PointFunc(derivs, can.x, can.p, others, scalar=False),
        glc_fn=_PointFunc([glc], can.x, can.p, others, scalar=True))


def singular_laws(problem: Problem, seconds: float = _T.check_seconds) -> tuple[SingularArc, ...]:
    """:func:`singular_law` of every control, the others kept as symbols."""
    return tuple(singular_law(problem, i, seconds=seconds) for i in range(problem.m))


#: Derived laws keyed by the problem's dynamics, bounds and the control: a keyed cache by
#: design (the same dynamics give the same law in every solve of a process: a sweep, a
#: batch worker), never stale since the key is the symbolic content itself.
_LAWS: dict = {}


def portable_law(problem: Problem, i: int, seconds: float = _T.check_seconds) -> SingularArc:
    """:func:`singular_law` without its compiled functions, so that it can cross a process
    boundary (a forked child derives it); :func:`attach_functions` gives them back."""
    return replace(singular_law(problem, i, seconds=seconds), law_fn=None, derivatives_fn=None, glc_fn=None)


def _derived(problem: Problem, i: int) -> SingularArc | None:
    """:func:`portable_law` for the solve's pipeline (``singular.solve_seconds``), or None
    when f is not affine in u."""
    try:
        return portable_law(problem, i, seconds=_T.solve_seconds)
    except NotControlAffine:
        return None


def attach_functions(arc: SingularArc | None) -> SingularArc | None:
    """``arc`` (a :func:`portable_law`, or a law read from the cache) with its numpy
    functions (see :class:`SingularArc`)."""
    if arc is None or arc.law is None:
        return arc
    return replace(arc, law_fn=_PointFunc([arc.law], arc.x, arc.p, arc.others, scalar=True),
                   derivatives_fn=_PointFunc(arc.derivatives, arc.x, arc.p, arc.others, scalar=False),
                   glc_fn=_PointFunc([arc.glc], arc.x, arc.p, arc.others, scalar=True))


def cached_law(problem: Problem, i: int) -> SingularArc | None:
    """:func:`singular_law` of control i for the solve's pipeline, cached per dynamics and
    bounds; None when f is not affine in u or the derivation did not finish.

    The sympy work runs in a child process (toc_cli.background) bounded by
    ``singular.solve_seconds``, since a solve's own time limit holds the alarm timer;
    the parent only compiles the expressions it gets back.
    """
    from ..background import Background

    key = (problem.cache_key, tuple(map(tuple, problem.bounds)), i)
    if key not in _LAWS:
        stored = _stored_law(problem, i) if is_affine_in_u(problem) else None
        if stored is None:
            job = Background(_derived, problem, i, failed=lambda reason: None, timeout=_T.solve_seconds + 1.0)
            derived = job.result()
            # the child wrote the law's entry: its functions are then compiled from the stored
            # texts, as the next solve's will be (the same functions, cold or warm)
            stored = (_stored_law(problem, i) if derived is not None else None) or attach_functions(derived)
        _LAWS[key] = stored
    return _LAWS[key]


def constant_singular_values(problem: Problem, controls=None) -> dict[int, float]:
    """{control index: value} of the controls (all, or the indices ``controls``) whose
    singular control is a constant (the Dubins car's u = 0), so that a singular arc is an
    arc of a fixed value that the bang-bang finish handles (toc_cli.model.structure)."""
    if not is_affine_in_u(problem):
        return {}
    out = {}
    for i in (range(problem.m) if controls is None else controls):
        law = cached_law(problem, int(i))
        if law is not None and law.exists and law.constant:
            out[int(i)] = law.constant_value
    return out
