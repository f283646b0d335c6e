"""The exact finish of a problem with path and terminal constraints: a junction-time problem.

The direct candidate (collocation with every constraint at every collocation point) reveals
the arc sequence: on each arc every control is either at a bound or given by the boundary
law of the path constraints it rides.  On a boundary arc of a state constraint g(x) ≤ 0 of
order k (the k-th time derivative along f is the first that contains a control, Bryson &
Ho §3.11, eqs 3.11.3–3.11.5) the control keeps g⁽ᵏ⁾(x, u) = 0; on a mixed constraint
g(x, u) ≤ 0 (order 0) it keeps g(x, u) = 0.  These laws are derived with sympy once.  Entry
into a boundary arc of order k requires the tangency conditions g = g' = … = g⁽ᵏ⁻¹⁾ = 0 at
the junction (Bryson & Ho eq. 3.11.6).

A control off its bounds with no constraint to ride is non-unique there (H does not
depend on it, or the optimum is not isolated): on such an arc it is a constant, and that
value is an unknown too (``Arc.free``).

The unknowns are the arc durations and those values; on the original dynamics:

    minimize tf = Σ dᵢ  s.t.  x(tf) = x_f on the fixed states, ψ(x(tf)) = 0 / ≤ 0,
                               the tangency conditions at each entry,
                               g(x(t), u(t)) ≤ 0 at sample times of the arcs that do not ride g,
                               dᵢ ≥ 0, each free value inside its control's bounds,

solved by SLSQP and then, on its active set, by Newton on the equations where they fix the
durations (the usual case: a square system).  The answer's KKT conditions are those of this
finite problem (multipliers by least squares; an active inequality's multiplier must be ≥ 0).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..model.constraint_kit import NoBoundaryLaw
from ..model.problem import Problem
from ..settings import DEFAULT, ConstraintTuning


class OverBudget(Exception):
    """The junction-time problem reached ``constraints.max_seconds``."""


@dataclass(frozen=True)
class Arc:
    """One arc: per control its bound value, or None where the boundary law of the
    ``riding`` path constraints (indices into problem.path_constraints) gives it.  The
    controls in ``free`` hold the constant in ``fixed`` that the junction-time problem
    chooses (a non-unique control)."""

    fixed: tuple
    riding: tuple = ()
    free: tuple = ()

    def with_values(self, values) -> "Arc":
        """The arc with its free controls at ``values`` (in the order of ``free``)."""
        fixed = list(self.fixed)
        for i, v in zip(self.free, values):
            fixed[i] = float(v)
        return Arc(tuple(fixed), self.riding, self.free)


@dataclass
class Laws:
    """The numeric functions the finish needs, derived once per problem (its
    toc_cli.model.constraint_kit: a cached solve derives nothing).  ``f`` (scalar: called
    at one point at a time, every right-hand side of the arcs' integration), ``fx``, ``g``
    and ``psi`` of all constraints, ``psi_grad``, ``orders`` (per path constraint its
    order k, None without a boundary law) and ``tangency`` (x -> [g, …, g⁽ᵏ⁻¹⁾]) are the
    kit's."""

    problem: Problem
    _cache: dict = field(default_factory=dict)

    def __post_init__(self):
        from ..model.constraint_kit import constraint_kit

        self.kit = constraint_kit(self.problem)

    f = property(lambda self: self.kit.f)
    fx = property(lambda self: self.kit.fx)
    g = property(lambda self: self.kit.g)
    psi = property(lambda self: self.kit.psi)
    psi_grad = property(lambda self: self.kit.psi_grad)
    orders = property(lambda self: self.kit.order)
    tangency = property(lambda self: self.kit.tangency)

    def law(self, arc: Arc):
        """u(x) on ``arc``: the fixed values and the boundary law of its riding constraints,
        where the free controls' constants enter as parameters (a control on a face of its
        polytope: u1 + u2 = 1 ridden with u1 a free constant)."""
        if arc.free and not arc.riding:
            return _constant_law(arc.fixed)
        if not arc.free:
            key = (arc.fixed, arc.riding)
            if key not in self._cache:
                self._cache[key] = self._derive(arc)()
            return self._cache[key]
        key = (tuple("free" if i in arc.free else v for i, v in enumerate(arc.fixed)), arc.riding)
        if key not in self._cache:
            self._cache[key] = self._derive(arc)
        return self._cache[key](tuple(arc.fixed[i] for i in arc.free))

    def _derive(self, arc: Arc):
        """A function of the free controls' constants (in the order of ``arc.free``) that
        gives ``arc``'s law u(x); the law itself from toc_cli.model.constraint_kit.boundary_law."""
        from ..model.constraint_kit import boundary_law

        p = self.problem
        free = [i for i, v in enumerate(arc.fixed) if v is None]
        if len(free) != len(arc.riding):
            raise NoBoundaryLaw(f"{len(free)} controls off their bounds on an arc riding {len(arc.riding)} "
                                f"constraints")
        pattern = tuple("free" if i in arc.free else v for i, v in enumerate(arc.fixed))
        fn, why = boundary_law(p, pattern, tuple(arc.riding))
        if fn is None:
            raise NoBoundaryLaw(why)
        lo = np.array([p.bounds[i][0] for i in free], float)
        hi = np.array([p.bounds[i][1] for i in free], float)
        rank = np.argsort(list(arc.free))            # the law takes the constants by index

        def make(values=()):
            base = np.array([0.0 if v is None else v for v in arc.fixed], float)
            base[list(arc.free)] = values
            tail = [float(values[k]) for k in rank]
            return _boundary_law(fn, base, free, lo, hi, tail)
        return make


def _boundary_law(fn, base, free, lo, hi, tail):
    """u(x): ``base`` with the controls ``free`` given by fn(x, *tail) (held in lo..hi);
    ``raw``, ``lo``, ``hi`` attached for the junction-time problem's rows."""
    def raw(x):
        with np.errstate(all="ignore"):
            return np.asarray(fn(*np.asarray(x, float).tolist(), *tail), float).ravel()

    def u_of(x):
        # held in the bounds, so that a trial of the durations integrates; the junction-time
        # problem requires the law itself inside them (JunctionProblem)
        u = base.copy()
        if free:
            r = raw(x)
            if not np.isfinite(r).all():         # (nan_to_num on every call costs a quarter
                r = np.nan_to_num(r, nan=0.0)    # of the finish's integrations)
            u[free] = np.clip(r, lo, hi)
        return u
    u_of.raw, u_of.lo, u_of.hi = raw, lo, hi
    return u_of


def _constant_law(fixed):
    """u(x) = the arc's constant controls (no boundary law, nothing derived)."""
    base = np.array(fixed, float)

    def u_of(_x):
        return base
    u_of.raw, u_of.lo, u_of.hi = (lambda _x: np.zeros(0)), np.zeros(0), np.zeros(0)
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
    from ..model.ivp import solve_ivp

    x, t, pieces, rows = np.asarray(x0, float), 0.0, [], []
    f = laws.f
    for arc, d in zip(arcs, durations):
        law = laws.law(arc)

        def rhs(_t, y, law=law):
            return f(*y.tolist(), *law(y).tolist())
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
        #: the unknowns z = (the K durations, the free values arc by arc)
        self.K = len(self.arcs)
        self.free = [(a, i) for a, arc in enumerate(self.arcs) for i in arc.free]
        lo_hi = [problem.bounds[i] for _, i in self.free]
        self.bounds = [(0.0, None)] * self.K + [(float(lo), float(hi)) for lo, hi in lo_hi]

    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bounds of z: durations in [0, inf), free values in their bounds."""
        return (np.array([b[0] for b in self.bounds], float),
                np.array([np.inf if b[1] is None else b[1] for b in self.bounds], float))

    def start(self, durations) -> np.ndarray:
        """z from the durations and the arcs' own free values."""
        return np.r_[np.asarray(durations, float), [self.arcs[a].fixed[i] for a, i in self.free]]

    def arcs_at(self, z) -> tuple:
        """The arcs with their free controls at z's values."""
        if not self.free:
            return self.arcs
        z, out, k = np.asarray(z, float), [], self.K
        for arc in self.arcs:
            out.append(arc.with_values(z[k:k + len(arc.free)]) if arc.free else arc)
            k += len(arc.free)
        return tuple(out)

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
        arcs, d = self.arcs_at(d), d[:self.K]
        try:
            pieces, xf, rows = integrate(self.laws, arcs, d, self.x0, self.tune.rtol)
        except FloatingPointError:
            if getattr(self, "_sizes", None) is None:
                raise
            # a trial of the durations the arcs cannot be integrated over: far off every
            # equation and outside every inequality, so the optimizer backs off
            self._key, self._val = key, (np.full(self._sizes[0], 1e3), np.full(self._sizes[1], -1e3), ())
            return self._val
        p = self.p
        eq = [xf[i] - p.final[i] for i in p.fixed]
        ineq = []
        psi = np.atleast_1d(np.asarray(self.laws.psi(*xf), float))
        for c, v in zip(p.final_constraints, psi):
            (eq if c.equality else ineq).append(v if c.equality else -v)
        starts = np.r_[0.0, np.cumsum(d)]
        for a, j in self.entries:
            x_in = pieces[a].sol(starts[a]) if d[a] > 0 else pieces[a].y[:, 0]
            eq.extend(np.atleast_1d(np.asarray(self.laws.tangency[j](*x_in), float))[:self.laws.orders[j]])
        for a, (arc, t0, _, sol) in enumerate(rows):
            if not p.path_constraints:
                continue
            ineq.extend(self._arc_rows(arc, sol, t0, max(d[a], 0.0)))
        self._key, self._val = key, (np.array(eq, float), np.array(ineq, float), pieces)
        self._sizes = (len(eq), len(ineq))
        return self._val

    def _arc_rows(self, arc: Arc, sol, t0: float, d: float) -> list:
        """The path-constraint rows of one arc (≥ 0 for SLSQP), as many whatever its duration
        (SLSQP's constraint vector has a fixed size; an arc of length 0 is sampled at its one
        point): −g at ``samples`` uniform times of the arc, for every g it does not ride,
        where a sample that is a local maximum of g among them stands for the maximum of g
        between its neighbours (:func:`_peak`): a touch point inside the arc (g = 0 where
        g' = 0) is then a constraint of the junction-time problem, which samples alone let
        the trajectory cross between them.  On a boundary arc, also the boundary control
        inside its bounds at the samples.  Only a maximum whose parabola through its samples
        peaks within ``constraints.peak_margin`` of the constraint's scale from 0 is refined
        (the others are inactive rows).  The samples at the arc's ends are exact as they are:
        a maximum there is at the junction."""
        law = self.laws.law(arc)

        def g_at(x):
            return np.atleast_1d(np.asarray(self.laws.g(*x, *law(x)), float))

        ts = np.linspace(t0, t0 + d, self.tune.samples)
        xs = [sol.sol(s) for s in ts]
        G = np.array([g_at(x) for x in xs])
        rows = []
        for k in range(G.shape[1]):
            if k in arc.riding:
                continue
            gk = G[:, k].copy()
            near = -self.tune.peak_margin * self.p.path_constraints[k].scale
            for i in range(1, len(ts) - 1) if d > 0 else ():
                if _parabola_peak(*G[i - 1:i + 2, k]) > near:
                    gk[i] = max(gk[i], _peak(lambda t: float(g_at(sol.sol(t))[k]), ts[i - 1], ts[i + 1], d))
            rows.extend(-gk)
        if arc.riding:                               # the boundary control inside the bounds
            for x in xs:
                r = law.raw(x)
                rows.extend(np.nan_to_num(np.r_[r - law.lo, law.hi - r], nan=-1.0))
        return rows


def _parabola_peak(a: float, b: float, c: float) -> float:
    """The peak of the parabola through three equally spaced values whose middle one is a
    local maximum among them (−inf where it is not, or is not finite)."""
    if not (b >= a and b >= c and np.isfinite(b)):
        return -np.inf
    return b + (a - c) ** 2 / max(8 * (2 * b - a - c), 1e-300)


def _peak(g, a: float, b: float, scale: float) -> float:
    """max of g on [a, b] (bounded Brent on −g, to 1e-12 of ``scale`` in t)."""
    from scipy.optimize import minimize_scalar

    if not b > a:
        return g(a)
    r = minimize_scalar(lambda t: -g(t), bounds=(a, b), method="bounded",
                        options={"xatol": 1e-12 * max(scale, 1e-300), "maxiter": 60})
    return max(-float(r.fun), g(a), g(b))


@dataclass(frozen=True)
class ArcsFinish:
    """Outcome of :func:`finish_arcs`: the solution or why there is none, and its KKT check."""

    ok: bool
    reason: str
    solution: ArcsSolution | None = None
    kkt_residual: float = float("nan")
    multipliers_ok: bool = False
    seconds: float = 0.0
    #: Where every arc is a bang arc and no path constraint is active, the durations are
    #: polished on Pontryagin's conditions (:func:`_pmp_polish`): the residual of H(tf) = 0
    #: and σ = 0 at the switches, and whether the bounds minimize H on every arc (eq. 10)
    #: with the costate p(tf) = Σ ν ∇ψ (None: not polished).
    pmp_residual: float | None = None
    minimizer_ok: bool | None = None


def finish_arcs(problem: Problem, arcs, durations0, laws: Laws | None = None,
                tune: ConstraintTuning = DEFAULT.constraints) -> ArcsFinish:
    """The junction-time problem of ``arcs`` from ``durations0`` (the direct candidate's)."""
    t0 = time.perf_counter()
    laws = laws or Laws(problem)
    try:
        for arc in arcs:
            laws.law(arc)
    except NoBoundaryLaw as exc:
        return ArcsFinish(False, str(exc))
    jp = JunctionProblem(problem, arcs, laws, tune)
    z0 = jp.start(durations0)
    cons = [{"type": "eq", "fun": jp.equalities}]
    try:
        if len(jp.inequalities(z0)):
            cons.append({"type": "ineq", "fun": jp.inequalities})
        d = _slsqp(jp, z0, cons, t0, tune)
        eq, ineq, pieces = jp._all(d)
        if _off(eq, ineq) > tune.violation_tol:          # from a restoration onto the constraints
            d = _slsqp(jp, _restore(jp, z0, tune), cons, t0, tune)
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
                                 f"{max(worst, 0):.1e} outside its constraints",
                          seconds=time.perf_counter() - t0)
    jp.deadline = float("inf")                   # the KKT test and the polish: bounded iterations
    pol = _pmp_polish(jp, d, tune)
    if pol is not None:
        d, pieces = pol.durations, jp._all(pol.durations)[2]
    sol = ArcsSolution(arcs=jp.arcs_at(d), durations=d[:jp.K], pieces=tuple(pieces), laws=laws)
    res, mult_ok = _kkt(jp, d)
    if pol is not None:
        mult_ok = mult_ok and pol.signs_ok
    return ArcsFinish(True, "", sol, kkt_residual=res, multipliers_ok=mult_ok, seconds=time.perf_counter() - t0,
                      pmp_residual=pol.residual if pol else None, minimizer_ok=pol.minimizer_ok if pol else None)


def _slsqp(jp: JunctionProblem, d0, cons, t0: float, tune: ConstraintTuning):
    """min Σ d by SLSQP from ``d0``, then Newton on the active set where it is square.  Where
    the equations alone fix the durations (as many as there are arcs), Newton first: the
    feasible set is a point, and SLSQP, which cannot move along it, wanders until its
    iteration limit (a speed-limited cart: 128 iterations, 26 s)."""
    from scipy.optimize import minimize

    K = jp.K
    grad = np.r_[np.ones(K), np.zeros(d0.size - K)]
    if jp._all(d0)[0].size >= d0.size:
        d = _newton(jp, d0, t0, tune.max_seconds)
        eq, ineq, _ = jp._all(d)
        if _inside(jp, d) and _off(eq, ineq) <= tune.violation_tol:
            return d
    watch = _Settling(jp, tune.violation_tol)
    try:
        r = minimize(lambda d: float(np.sum(d[:K])), d0, jac=lambda d: grad, method="SLSQP", callback=watch,
                     bounds=jp.bounds, constraints=_with_jacobians(jp, cons), options={"maxiter": 200, "ftol": 1e-14})
        x = r.x
    except _Settled as got:
        x = got.z
    return _newton(jp, x, t0, tune.max_seconds)


class _Settled(Exception):
    def __init__(self, z):
        super().__init__()
        self.z = z


class _Settling:
    """SLSQP's callback: it ends the iteration where tf has stopped moving for ``SETTLED``
    iterations on the constraints (Σ d the same to 1e-12 relative; the active-set Newton
    polishes from there), or where ``STALLED`` iterations off them have not halved the
    violation (an arc sequence that cannot meet its constraints: tf drifts by 1e-6 an
    iteration at a constant violation).  SLSQP's own test, with
    ftol at 1e-14 and differenced Jacobians, can take 60–80 more iterations of seconds
    each at the same tf (a Dubins car by a wall: 30 s for each of two readings)."""

    SETTLED, STALLED = 5, 15

    def __init__(self, jp: JunctionProblem, tol: float):
        self.jp, self.tol, self.seen = jp, tol, []

    def __call__(self, z, *_):
        eq, ineq, _ = self.jp._all(np.asarray(z, float))
        self.seen.append((float(np.sum(z[:self.jp.K])), _off(eq, ineq)))
        if len(self.seen) > self.SETTLED:
            tf, off = zip(*self.seen[-self.SETTLED - 1:])
            if max(tf) - min(tf) <= 1e-12 * abs(tf[-1]) and off[-1] <= self.tol:
                raise _Settled(np.array(z, float))
        if len(self.seen) > self.STALLED:
            off = [v for _, v in self.seen[-self.STALLED - 1:]]
            if off[-1] > self.tol and off[-1] > 0.5 * off[0]:
                raise _Settled(np.array(z, float))


def _with_jacobians(jp: JunctionProblem, cons):
    """SLSQP's constraints with their Jacobians: the equalities' and the inequalities' from
    one forward-difference sweep at each point (SLSQP's own differences of each constraint
    set integrate every arc sequence twice: the cache of :meth:`JunctionProblem._all`
    holds the last point only).  Steps as scipy's (√eps·max(1, |z|))."""
    memo = {}

    def rows(z):
        eq, ineq, _ = jp._all(z)
        return np.r_[eq, ineq]

    def part(z, eq: bool):
        key = np.asarray(z, float).tobytes()
        if key not in memo:
            memo.clear()
            n_eq = jp._all(z)[0].size                # (then the sweep's first row is cached)
            memo[key] = (n_eq, _jacobian(rows, z, h=1.4901161193847656e-08))
        n_eq, J = memo[key]
        return J[:n_eq] if eq else J[n_eq:]
    return [{**c, "jac": (lambda z, eq=c["type"] == "eq": part(z, eq))} for c in cons]


def _inside(jp: JunctionProblem, z) -> bool:
    """The durations ≥ 0 and the free values inside their bounds."""
    lo, hi = jp.box()
    return bool(np.all(z >= lo) and np.all(z <= hi))


def _off(eq, ineq) -> float:
    """How far durations are off the equations and outside the inequalities."""
    return max(float(np.max(np.abs(eq))) if eq.size else 0.0, float(-np.min(ineq)) if ineq.size else 0.0)


def _restore(jp: JunctionProblem, d0, tune: ConstraintTuning):
    """Durations near ``d0`` that meet the equations and inequalities (bounded least squares
    on [equations, min(inequality, 0)], at most ``tune.restore_evaluations`` evaluations):
    the arcs read from a coarse mesh can start far enough off that SLSQP's linearized
    constraints are incompatible.  ``d0`` itself where it is already feasible."""
    from scipy.optimize import least_squares

    def resid(d):
        eq, ineq, _ = jp._all(d)
        return np.r_[eq, np.minimum(ineq, 0.0)]
    r0 = resid(d0)
    if not r0.size or np.max(np.abs(r0)) <= tune.violation_tol:
        return d0
    lo, hi = jp.box()
    res = least_squares(resid, np.clip(d0, lo, hi), bounds=(lo, hi), max_nfev=tune.restore_evaluations,
                        xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return res.x if np.max(np.abs(res.fun)) < np.max(np.abs(r0)) else d0


def _jacobian(fun, d, h=1e-7, central: bool = False):
    """Finite-difference Jacobian of ``fun`` at d (steps h·max(1, |dᵢ|)).  Forward
    differences by default: each column costs one integration of the arcs instead of two,
    and at the arcs' tolerance (``constraints.rtol`` = 1e-12) the integration's noise over
    the step, about 1e-5 relative, outweighs the O(h) truncation of the forward quotient."""
    d = np.asarray(d, float)
    f0 = None if central else np.asarray(fun(d), float)
    cols = []
    for i in range(d.size):
        e = np.zeros_like(d)
        e[i] = h * max(1.0, abs(d[i]))
        cols.append((fun(d + e) - fun(d - e)) / (2 * e[i]) if central else (fun(d + e) - f0) / e[i])
    return np.array(cols).T


def _newton(jp: JunctionProblem, d, t0: float, max_seconds: float):
    """Newton on the equalities and the active inequalities where they fix the durations
    (square, full rank); otherwise (or from where the system turns singular) SLSQP's answer
    as it is."""
    def active(dd):
        eq, ineq, _ = jp._all(dd)
        act = np.flatnonzero(np.abs(ineq) < 1e-6) if ineq.size else np.zeros(0, int)
        return eq, act

    eq, act = active(d)
    # the durations that are not 0 and the free values off their bounds move
    lo, hi = jp.box()
    pos = np.flatnonzero((d > lo + 1e-9) & (d < hi - 1e-9))
    rows = lambda dd: np.r_[jp._all(dd)[0], jp._all(dd)[1][act]]            # noqa: E731
    if rows(d).size != pos.size:
        return d
    for _ in range(20):
        F = rows(d)
        if np.max(np.abs(F)) < 1e-14 or time.perf_counter() - t0 > max_seconds:
            break
        J = _jacobian(rows, d)[:, pos]
        try:
            step = np.linalg.solve(J, -F)
        except np.linalg.LinAlgError:
            break               # a singular system (the optimum is not isolated): SLSQP's answer
        d = d.copy()
        d[pos] += step
        if np.max(np.abs(step)) < 1e-15:
            break
    return d


def _kkt(jp: JunctionProblem, d) -> tuple[float, bool]:
    """Stationarity of tf = Σ d on the active constraints: ∇tf = Jᵀλ with λ free on the
    equalities and λ ≥ 0 on the active inequalities and on the bounds met (durations at 0,
    free values at a bound of their control; the free values' own gradient is 0).  The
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
    # the bounds met: durations at 0, free values at a bound (−e_i: at the upper one)
    z_lo, z_hi = jp.box()
    bound_rows = [np.eye(K)[i] for i in np.flatnonzero(d <= z_lo + 1e-12)]
    bound_rows += [-np.eye(K)[i] for i in np.flatnonzero(d >= z_hi - 1e-12)]
    J = np.vstack(parts + bound_rows) if parts or bound_rows else np.zeros((0, K))
    grad = np.r_[np.ones(jp.K), np.zeros(K - jp.K)]
    if J.shape[0] == 0:
        return float(np.linalg.norm(grad)), False
    lo = np.r_[np.full(eq.size, -np.inf), np.zeros(J.shape[0] - eq.size)]
    signed = lsq_linear(J.T, grad, bounds=(lo, np.full(J.shape[0], np.inf)))
    free, *_ = np.linalg.lstsq(J.T, grad, rcond=None)
    res_signed = float(np.linalg.norm(J.T @ signed.x - grad) / np.linalg.norm(grad))
    res_free = float(np.linalg.norm(J.T @ free - grad) / np.linalg.norm(grad))
    return res_free, bool(res_signed <= max(10 * res_free, 1e-6))


@dataclass(frozen=True)
class _Polished:
    durations: np.ndarray
    residual: float
    minimizer_ok: bool
    signs_ok: bool


def _pmp_rows(jp: JunctionProblem, xf, ineq_active):
    """The terminal conditions active at tf as (value, gradient) functions of x(tf): the
    fixed states, the terminal equalities, the active terminal inequalities (with whether
    each is an inequality, whose ν must be ≥ 0)."""
    p, laws = jp.p, jp.laws
    rows = [(lambda x, i=i, v=v: x[i] - v, lambda x, i=i: np.eye(p.n)[i], False) for i, v in
            enumerate(p.final) if v is not None]
    psi = np.atleast_1d(np.asarray(laws.psi(*xf), float)) if p.final_constraints else []
    for j, c in enumerate(p.final_constraints):
        if c.equality or abs(psi[j]) <= ineq_active * c.scale:
            rows.append((lambda x, j=j: float(np.atleast_1d(laws.psi(*x))[j]),
                         lambda x, j=j: np.asarray(laws.psi_grad[j](*x), float).ravel(), not c.equality))
    return rows


def _pmp_residual(jp: JunctionProblem, z, rows, K: int):
    """Terminal rows, H(tf) = 0 and σ_i = 0 at every junction where control i changes, for
    z = (durations, ν); the costate integrated back from p(tf) = Σ ν_j ∇row_j."""
    from ..model.ivp import solve_ivp

    laws, arcs = jp.laws, jp.arcs
    d, nu = z[:K], z[K:]
    _, xf, _ = integrate(laws, arcs, d, jp.x0, jp.tune.rtol)
    r = [row(xf) for row, _, _ in rows]
    pf = sum((nj * grad(xf) for (_, grad, _), nj in zip(rows, nu)), np.zeros(jp.p.n))
    u_last = np.array(arcs[-1].fixed, float)
    r.append(1.0 + pf @ np.asarray(laws.f(*xf, *u_last), float))
    n, y, t = jp.p.n, np.r_[xf, pf], float(np.sum(d))
    samples = []
    for a in range(K - 1, 0, -1):
        u = np.array(arcs[a].fixed, float)

        def rhs(_t, yy, u=u):
            x, q = yy[:n], yy[n:]
            return np.r_[np.asarray(laws.f(*x, *u), float), -np.asarray(laws.fx(*x, *u), float).T @ q]
        sol = solve_ivp(rhs, (t, t - d[a]), y, method="DOP853", rtol=jp.tune.rtol, atol=jp.tune.rtol,
                        dense_output=True)
        samples.append((sol, t - d[a], t, u))
        y, t = sol.y[:, -1], t - d[a]
        x, q = y[:n], y[n:]
        prev = np.array(arcs[a - 1].fixed, float)
        for i in np.flatnonzero(prev != u):
            w = u.copy()
            w[i] = prev[i]
            span = abs(u[i] - prev[i])
            r.append(q @ (np.asarray(laws.f(*x, *u), float) - np.asarray(laws.f(*x, *w), float)) / span)
    return np.array(r, float), samples


def _pmp_polish(jp: JunctionProblem, d, tune: ConstraintTuning):
    """Newton (Gauss–Newton) on Pontryagin's conditions for a sequence of bang arcs with no
    path constraint active: unknowns the durations and the multipliers ν of the active
    terminal conditions; conditions the terminal rows, H(tf) = 0 and σ_i = 0 at every
    switch of control i (Bryson & Ho §3.8; the junction-time problem's own stationarity
    is flat in the switch times, so this fixes them to the integration's accuracy).  Then
    the minimizer test (eq. 10) on every arc.  None where it does not apply or does not
    converge (the junction-time answer stands)."""
    arcs, K = jp.arcs, len(jp.arcs)
    eq, ineq, _ = jp._all(d)
    path = ineq[sum(not c.equality for c in jp.p.final_constraints):]     # (the terminal ones come first)
    if (any(a.riding or a.free for a in arcs) or np.any(d <= 1e-9)
            or (path.size and np.min(path) < 1e-6)):
        return None
    _, xf, _ = integrate(jp.laws, arcs, d, jp.x0, tune.rtol)
    rows = _pmp_rows(jp, xf, 1e-7)
    M = len(rows)
    try:
        base, _ = _pmp_residual(jp, np.r_[d, np.zeros(M)], rows, K)
        A = np.array([_pmp_residual(jp, np.r_[d, np.eye(M)[j]], rows, K)[0] - base for j in range(M)]).T
        nu = np.linalg.lstsq(A[M:], -base[M:], rcond=None)[0]          # the residual is affine in ν
        z = np.r_[d, nu]
        for _ in range(tune.polish_iterations):
            r, _ = _pmp_residual(jp, z, rows, K)
            if np.max(np.abs(r)) < tune.polish_tol:
                break
            J = _jacobian(lambda zz: _pmp_residual(jp, zz, rows, K)[0], z, h=1e-8, central=True)
            z = z - np.linalg.lstsq(J, r, rcond=None)[0]
        r, samples = _pmp_residual(jp, z, rows, K)
    except (FloatingPointError, ValueError, np.linalg.LinAlgError):
        return None
    d_new = z[:K]
    eq2, ineq2, _ = jp._all(d_new)
    res = float(np.max(np.abs(r)))
    if (res > tune.polish_tol * 100 or np.any(d_new <= 0) or (eq2.size and np.max(np.abs(eq2)) > tune.violation_tol)
            or (ineq2.size and np.min(ineq2) < -tune.violation_tol)
            or abs(np.sum(d_new) - np.sum(d)) > 1e-6 * np.sum(d)):
        return None
    signs = all(nj >= -1e-9 for (_, _, ineq_row), nj in zip(rows, z[K:]) if ineq_row)
    return _Polished(d_new, res, _minimizer(jp, samples), signs)


def _minimizer(jp: JunctionProblem, samples, points: int = 50) -> bool:
    """Eq. 10 on the arcs the costate was integrated over: no bound of a control lowers
    pᵀf below the arc's value (the first arc is judged by its switch)."""
    laws, n = jp.laws, jp.p.n
    for sol, a, b, u in samples:
        for t in np.linspace(a, b, points):
            y = sol.sol(t)
            x, q = y[:n], y[n:]
            h = q @ np.asarray(laws.f(*x, *u), float)
            for i, (lo, hi) in enumerate(jp.p.bounds):
                for v in (lo, hi):
                    w = u.copy()
                    w[i] = v
                    if q @ np.asarray(laws.f(*x, *w), float) < h - 1e-8 * max(1.0, abs(h)):
                        return False
    return True
