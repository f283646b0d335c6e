"""The exact finish of a problem with path and terminal constraints: a junction-time problem.

The direct candidate (collocation with every constraint at every collocation point) reveals
the arc sequence: on each arc every control is either at a bound or given by the boundary
law of the path constraints it rides.  On a boundary arc of a state constraint g(x) ≤ 0 of
order k (the k-th time derivative along f is the first that contains a control, Bryson &
Ho §3.11, eqs 3.11.3–3.11.5) the control keeps g⁽ᵏ⁾(x, u) = 0; on a mixed constraint
g(x, u) ≤ 0 (order 0) it keeps g(x, u) = 0.  These laws are derived with sympy once.  Entry
into a boundary arc of order k requires the tangency conditions g = g' = … = g⁽ᵏ⁻¹⁾ = 0 at
the junction (Bryson & Ho eq. 3.11.6).

The unknowns are the arc durations; on the original dynamics:

    minimize tf = Σ dᵢ  s.t.  x(tf) = x_f on the fixed states, ψ(x(tf)) = 0 / ≤ 0,
                               the tangency conditions at each entry,
                               g(x(t), u(t)) ≤ 0 at sample times of the arcs that do not ride g,
                               dᵢ ≥ 0,

solved by SLSQP and then, on its active set, by Newton on the equations where they fix the
durations (the usual case: a square system).  The answer's KKT conditions are those of this
finite problem (multipliers by least squares; an active inequality's multiplier must be ≥ 0).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from ..model.problem import Problem
from ..settings import DEFAULT, ConstraintTuning


class OverBudget(Exception):
    """The junction-time problem reached ``constraints.max_seconds``."""


class NoBoundaryLaw(ValueError):
    """A boundary arc whose control cannot be solved from its constraints."""


@dataclass(frozen=True)
class Arc:
    """One arc: per control its bound value, or None where the boundary law of the
    ``riding`` path constraints (indices into problem.path_constraints) gives it."""

    fixed: tuple
    riding: tuple = ()


def time_derivatives(problem: Problem, g: sp.Expr) -> list[sp.Expr]:
    """[g, g', …, g⁽ᵏ⁾] along f, up to the first that contains a control (k: the order).
    Raises NoBoundaryLaw when no derivative up to the n-th has a control."""
    u = set(problem.u_syms)
    out = [g]
    while not (out[-1].free_symbols & u):
        if len(out) > problem.n:
            raise NoBoundaryLaw(f"no time derivative of {g} up to order {problem.n} contains a control")
        e = out[-1]
        out.append(sp.simplify(sum(sp.diff(e, x) * f for x, f in zip(problem.x_syms, problem.dynamics))))
    return out


@dataclass
class Laws:
    """The numeric functions the finish needs, derived once per problem."""

    problem: Problem
    f: object = None
    g: object = None
    psi: object = None
    derivs: list = field(default_factory=list)      # per path constraint: [g, ..., g^(k)]
    tangency: list = field(default_factory=list)    # per path constraint: f(x) -> [g, ..., g^(k-1)]
    _cache: dict = field(default_factory=dict)

    def __post_init__(self):
        p = self.problem
        xu = [*p.x_syms, *p.u_syms]
        self.f = sp.lambdify(xu, list(p.dynamics), "numpy")
        self.g = sp.lambdify(xu, [c.g for c in p.path_constraints] or [0], "numpy")
        self.psi = sp.lambdify(list(p.x_syms), [c.g for c in p.final_constraints] or [0], "numpy")
        for c in p.path_constraints:
            try:
                d = time_derivatives(p, c.g)
            except NoBoundaryLaw:
                d = None
            self.derivs.append(d)
            self.tangency.append(sp.lambdify(list(p.x_syms), d[:-1] or [0], "numpy") if d else None)

    def law(self, arc: Arc):
        """u(x) on ``arc``: the fixed values and the boundary law of its riding constraints."""
        key = (arc.fixed, arc.riding)
        if key not in self._cache:
            self._cache[key] = self._derive(arc)
        return self._cache[key]

    def _derive(self, arc: Arc):
        p = self.problem
        free = [i for i, v in enumerate(arc.fixed) if v is None]
        if len(free) != len(arc.riding):
            raise NoBoundaryLaw(f"{len(free)} controls off their bounds on an arc riding {len(arc.riding)} "
                                f"constraints")
        fixed = {p.u_syms[i]: sp.Float(v) for i, v in enumerate(arc.fixed) if v is not None}
        eqs = []
        for j in arc.riding:
            if self.derivs[j] is None:
                raise NoBoundaryLaw(f"{p.path_constraints[j].text}: no derivative contains a control")
            eqs.append(self.derivs[j][-1].xreplace(fixed))
        unknowns = [p.u_syms[i] for i in free]
        exprs = []
        if unknowns:
            sol = sp.solve(eqs, unknowns, dict=True)
            if len(sol) != 1 or any(u not in sol[0] for u in unknowns):
                raise NoBoundaryLaw(f"the boundary control of {[p.path_constraints[j].text for j in arc.riding]} "
                                    f"is not unique in closed form ({len(sol)} solutions)")
            exprs = [sol[0][u] for u in unknowns]
        fn = sp.lambdify(list(p.x_syms), exprs or [0], "numpy")
        base = np.array([0.0 if v is None else v for v in arc.fixed], float)
        lo = np.array([p.bounds[i][0] for i in free], float)
        hi = np.array([p.bounds[i][1] for i in free], float)

        def raw(x):
            with np.errstate(all="ignore"):
                return np.asarray(fn(*x), float).ravel()

        def u_of(x):
            # held in the bounds, so that a trial of the durations integrates; the junction-time
            # problem requires the law itself inside them (JunctionProblem)
            u = base.copy()
            if free:
                u[free] = np.clip(np.nan_to_num(raw(x), nan=0.0), lo, hi)
            return u
        u_of.raw, u_of.lo, u_of.hi = raw, lo, hi
        return u_of


@dataclass(frozen=True)
class ArcsSolution:
    """The finished arc sequence: durations, junction times, the integrated arcs."""

    arcs: tuple
    durations: np.ndarray
    pieces: tuple                   # per arc: the DOP853 solution with dense output
    laws: Laws = field(repr=False)

    @property
    def tf(self) -> float:
        return float(np.sum(self.durations))

    @property
    def junctions(self) -> np.ndarray:
        return np.cumsum(self.durations)[:-1]

    def _arc_at(self, t: float) -> int:
        return int(min(np.searchsorted(self.junctions, t, side="right"), len(self.arcs) - 1))

    def state(self, t: float) -> np.ndarray:
        k = self._arc_at(t)
        return self.pieces[k].sol(t)

    def control(self, t: float) -> np.ndarray:
        k = self._arc_at(t)
        return self.laws.law(self.arcs[k])(self.pieces[k].sol(t))


def integrate(laws: Laws, arcs, durations, x0, rtol: float = DEFAULT.constraints.rtol):
    """The arcs one after the other from x0; returns (pieces, x(tf), sample rows)."""
    from scipy.integrate import solve_ivp

    x, t, pieces, rows = np.asarray(x0, float), 0.0, [], []
    for arc, d in zip(arcs, durations):
        law = laws.law(arc)

        def rhs(_t, y, law=law):
            return np.asarray(laws.f(*y, *law(y)), float)
        sol = solve_ivp(rhs, (t, t + max(d, 0.0)), x, method="DOP853", rtol=rtol, atol=rtol, dense_output=True)
        if sol.status != 0:
            raise FloatingPointError(f"the arc integration failed: {sol.message}")
        pieces.append(sol)
        rows.append((arc, t, x.copy(), sol))
        t, x = t + max(d, 0.0), sol.y[:, -1]
    return pieces, x, rows


class JunctionProblem:
    """The finite problem of the module doc for one arc sequence."""

    def __init__(self, problem: Problem, arcs, laws: Laws, tune: ConstraintTuning = DEFAULT.constraints):
        self.p, self.arcs, self.laws, self.tune = problem, tuple(arcs), laws, tune
        self.deadline = time.perf_counter() + tune.max_seconds
        self.x0 = np.asarray(problem.initial, float)
        self.entries = [(a, j) for a, arc in enumerate(self.arcs) for j in arc.riding
                        if a == 0 or j not in self.arcs[a - 1].riding]

    def equalities(self, d) -> np.ndarray:
        return self._all(d)[0]

    def inequalities(self, d) -> np.ndarray:
        """≥ 0 for SLSQP: −ψ for the terminal inequalities, −g at the samples."""
        return self._all(d)[1]

    def _all(self, d):
        d = np.asarray(d, float)
        key = d.tobytes()
        if getattr(self, "_key", None) == key:
            return self._val
        if time.perf_counter() > self.deadline:
            raise OverBudget
        pieces, xf, rows = integrate(self.laws, self.arcs, d, self.x0, self.tune.rtol)
        p = self.p
        eq = [xf[i] - p.final[i] for i in p.fixed]
        ineq = []
        psi = np.atleast_1d(np.asarray(self.laws.psi(*xf), float))
        for c, v in zip(p.final_constraints, psi):
            (eq if c.equality else ineq).append(v if c.equality else -v)
        starts = np.r_[0.0, np.cumsum(d)]
        for a, j in self.entries:
            x_in = pieces[a].sol(starts[a]) if d[a] > 0 else pieces[a].y[:, 0]
            eq.extend(np.atleast_1d(np.asarray(self.laws.tangency[j](*x_in), float))[:len(self.laws.derivs[j]) - 1])
        for a, (arc, t0, _, sol) in enumerate(rows):
            if d[a] <= 0 or not p.path_constraints:
                continue
            law = self.laws.law(arc)
            for s in np.linspace(t0, t0 + d[a], self.tune.samples):
                x = sol.sol(s)
                gv = np.atleast_1d(np.asarray(self.laws.g(*x, *law(x)), float))
                ineq.extend(-gv[k] for k in range(len(gv)) if k not in arc.riding)
                if arc.riding:                   # the boundary control inside the bounds
                    r = law.raw(x)
                    ineq.extend(np.nan_to_num(np.r_[r - law.lo, law.hi - r], nan=-1.0))
        self._key, self._val = key, (np.array(eq, float), np.array(ineq, float), pieces)
        return self._val


@dataclass(frozen=True)
class ArcsFinish:
    """Outcome of :func:`finish_arcs`: the solution or why there is none, and its KKT check."""

    ok: bool
    reason: str
    solution: ArcsSolution | None = None
    kkt_residual: float = float("nan")
    multipliers_ok: bool = False
    seconds: float = 0.0


def finish_arcs(problem: Problem, arcs, durations0, laws: Laws | None = None,
                tune: ConstraintTuning = DEFAULT.constraints) -> ArcsFinish:
    """The junction-time problem of ``arcs`` from ``durations0`` (the direct candidate's)."""
    from scipy.optimize import minimize

    t0 = time.perf_counter()
    laws = laws or Laws(problem)
    try:
        for arc in arcs:
            laws.law(arc)
    except NoBoundaryLaw as exc:
        return ArcsFinish(False, str(exc))
    jp = JunctionProblem(problem, arcs, laws, tune)
    K = len(arcs)
    cons = [{"type": "eq", "fun": jp.equalities}]
    try:
        if len(jp.inequalities(durations0)):
            cons.append({"type": "ineq", "fun": jp.inequalities})
        r = minimize(lambda d: float(np.sum(d)), np.asarray(durations0, float), jac=lambda d: np.ones(K),
                     method="SLSQP", bounds=[(0.0, None)] * K, constraints=cons,
                     options={"maxiter": 200, "ftol": 1e-14})
        d = _newton(jp, r.x, t0, tune.max_seconds)
        eq, ineq, pieces = jp._all(d)
    except (FloatingPointError, ValueError, np.linalg.LinAlgError) as exc:
        return ArcsFinish(False, f"the junction-time problem failed: {exc}", seconds=time.perf_counter() - t0)
    except OverBudget:
        return ArcsFinish(False, f"the junction-time problem reached its time budget of {tune.max_seconds:g} s "
                                 f"(constraints.max_seconds)", seconds=time.perf_counter() - t0)
    miss = float(np.max(np.abs(eq))) if eq.size else 0.0
    worst = float(-np.min(ineq)) if ineq.size else 0.0
    if miss > tune.violation_tol or worst > tune.violation_tol:
        return ArcsFinish(False, f"the junction-time problem ended {miss:.1e} off its equations and "
                                 f"{max(worst, 0):.1e} outside its constraints ({r.message})",
                          seconds=time.perf_counter() - t0)
    sol = ArcsSolution(arcs=tuple(arcs), durations=d, pieces=tuple(pieces), laws=laws)
    jp.deadline = float("inf")                   # the KKT test: 2K more integrations, bounded
    res, mult_ok = _kkt(jp, d)
    return ArcsFinish(True, "", sol, kkt_residual=res, multipliers_ok=mult_ok, seconds=time.perf_counter() - t0)


def _jacobian(fun, d, h=1e-7):
    d = np.asarray(d, float)
    cols = []
    for i in range(d.size):
        e = np.zeros_like(d)
        e[i] = h * max(1.0, abs(d[i]))
        cols.append((fun(d + e) - fun(d - e)) / (2 * e[i]))
    return np.array(cols).T


def _newton(jp: JunctionProblem, d, t0: float, max_seconds: float):
    """Newton on the equalities and the active inequalities where they fix the durations
    (square, full rank); otherwise SLSQP's answer as it is."""
    def active(dd):
        eq, ineq, _ = jp._all(dd)
        act = np.flatnonzero(np.abs(ineq) < 1e-6) if ineq.size else np.zeros(0, int)
        return eq, act

    eq, act = active(d)
    pos = np.flatnonzero(d > 1e-9)
    rows = lambda dd: np.r_[jp._all(dd)[0], jp._all(dd)[1][act]]            # noqa: E731
    if rows(d).size != pos.size:
        return d
    for _ in range(20):
        F = rows(d)
        if np.max(np.abs(F)) < 1e-14 or time.perf_counter() - t0 > max_seconds:
            break
        J = _jacobian(rows, d)[:, pos]
        step = np.linalg.solve(J, -F)
        d = d.copy()
        d[pos] += step
        if np.max(np.abs(step)) < 1e-15:
            break
    return d


def _kkt(jp: JunctionProblem, d) -> tuple[float, bool]:
    """Stationarity of tf = Σ d on the active constraints: ∇tf = Jᵀλ with λ free on the
    equalities and λ ≥ 0 on the active inequalities and the durations at 0 (bounds).  The
    multipliers are found by a bounded least squares (several active inequalities at one
    junction are linearly dependent, so only their existence with the right sign is
    asked); returns the residual relative to |∇tf| and whether it is that of the signed
    solution as well as of the free one (no sign had to be forced)."""
    from scipy.optimize import lsq_linear

    eq, ineq, _ = jp._all(d)
    act = np.flatnonzero(np.abs(ineq) < 1e-7) if ineq.size else np.zeros(0, int)
    K = d.size
    parts = []
    if eq.size:
        parts.append(_jacobian(jp.equalities, d))
    if act.size:
        parts.append(_jacobian(lambda dd: jp.inequalities(dd)[act], d))
    at_zero = np.flatnonzero(d <= 1e-12)
    J = np.vstack(parts + [np.eye(K)[at_zero]]) if parts or at_zero.size else np.zeros((0, K))
    grad = np.ones(K)
    if J.shape[0] == 0:
        return float(np.linalg.norm(grad)), False
    lo = np.r_[np.full(eq.size, -np.inf), np.zeros(J.shape[0] - eq.size)]
    signed = lsq_linear(J.T, grad, bounds=(lo, np.full(J.shape[0], np.inf)))
    free, *_ = np.linalg.lstsq(J.T, grad, rcond=None)
    res_signed = float(np.linalg.norm(J.T @ signed.x - grad) / np.linalg.norm(grad))
    res_free = float(np.linalg.norm(J.T @ free - grad) / np.linalg.norm(grad))
    return res_free, bool(res_signed <= max(10 * res_free, 1e-6))
