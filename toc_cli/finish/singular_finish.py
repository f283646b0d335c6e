"""The finish of a structure with singular arcs whose control depends on x and p.

A singular arc whose singular control is a constant (the Dubins car's u = 0)
is an arc of a fixed value, finished like a bang arc (toc_cli.finish.switching).
Where u_i^s(x, p) varies (toc_cli.model.singular), the control on the arc needs the
costate, so the finish shoots on the state–costate flow of the time-optimal
Hamiltonian H = 1 + pᵀf (Pontryagin; Bryson & Ho 1975, §8.3):

* unknowns: p(0), every junction (switch) time, tf;
* on each interval every control is at its arc's bound or, on a singular
  arc, at u_i^s(x, p, other controls); ẋ = f, ṗ = −f_xᵀp;
* conditions: x(tf) = x_f for the fixed states and p(tf) = 0 for the free
  ones (transversality); H(0) = 0 (free tf; H is constant); σ_i = 0 at every
  bang-bang switch of control i; σ_i = σ̇_i = … = σ_i^{(2q−1)} = 0 where a
  singular arc of order q begins (its law keeps d^{2q}σ_i/dt^{2q} = 0
  after), nothing where it ends.

An order-1 arc between two bang arcs adds two junctions and two conditions,
so the system stays square.  It is solved by Levenberg–Marquardt
(scipy.optimize.least_squares) from the switch times read from a sampled
control and a costate estimate (the direct candidate's multipliers).  The
answer is replayed with the states integrated anew under the control
u(t) = u^s(x(t), p(t)) of the shooting solution (toc_cli.verify.replay),
and checked: H constant, σ_i ≈ 0 on singular arcs and at bang switches,
u minimizing H on bang arcs, Kelley's generalized Legendre–Clebsch quantity
≥ 0 on singular arcs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

from ..arrays import sorted_union
from ..check.interior import interior_conditions
from ..check.necessary import NecessaryConditions, conditions
from ..model.flow import Flow
from ..model.problem import Problem
from ..model.structure import BangBang, merged_runs
from ..settings import DEFAULT, SingularTuning, StructureTuning, VerifyTuning


class _OverBudget(Exception):
    pass


@dataclass(frozen=True)
class Terminal:
    """The active terminal constraints ψ_j(x(tf)) = 0 of a shooting, as (ψ(x), ∇ψ(x))
    functions, with the guesses ``nu0`` of their multipliers; and the touch points of
    state constraints g(x) ≤ 0 (order ≥ 2), as (g(x), ∇g(x), ġ(x) = ∇g·f) functions, with
    the guesses of their times and multipliers."""

    rows: tuple = ()
    nu0: tuple = ()
    touches: tuple = ()
    touch_t0: tuple = ()
    touch_nu0: tuple = ()


def _edges(st: BangBang) -> np.ndarray:
    """0, every junction of every control, tf: the intervals of constant arc kinds."""
    return sorted_union([0.0], *st.switches, [st.tf])


def _arc_at(st: BangBang, i: int, t: float) -> int:
    return int(np.searchsorted(st.switches[i], t, side="right"))


def _with_z(st: BangBang, z) -> BangBang:
    """``st.with_z(z)`` with the switch times clipped to [0, tf] and sorted (the shooting's
    iterates may cross)."""
    tf, out, k = float(z[-1]), [], 0
    for sw in st.switches:
        out.append(np.sort(np.clip(np.asarray(z[k:k + len(sw)], float), 0.0, tf)))
        k += len(sw)
    return st.with_z(np.r_[np.concatenate(out) if out else [], tf])


@dataclass(frozen=True)
class SingularAnswer:
    """A finished structure with varying singular arcs: ``structure`` (a BangBang whose
    singular arcs have the value NaN: their control is u^s(x, p)), p(0), and the
    shooting's dense pieces [(a, b, OdeSolution of [x; p])]."""

    structure: BangBang
    p0: np.ndarray
    pieces: list
    residual: float
    #: Controls whose NaN arcs are interior arcs (u = argmin H; toc_cli.model.interior),
    #: not singular ones, and those of them that are angles (stored unwrapped).
    interior: tuple = ()
    angles: tuple = ()
    #: The multipliers of the active terminal constraints (p(tf) = Σ ν_j ∇ψ_j).
    nu: tuple = ()
    #: The touch points of state constraints: (time, multiplier) per touch.
    touches: tuple = ()

    def state_costate(self, t: float) -> np.ndarray:
        for a, b, sol in self.pieces:
            if t <= b or (a, b, sol) == self.pieces[-1]:
                return sol(min(max(t, a), b))
        raise ValueError(t)


def read_varying(problem: Problem, t, u, tf: float, singular: set, tune: StructureTuning) -> BangBang:
    """Arcs of a sampled control: at a bound, or (controls in ``singular``) inside them
    (value NaN).

    A sample within ``tune.at_bound`` of the range from a bound is at that
    bound, else inside; interior runs shorter than ``tune.min_singular_run``
    of tf (a junction's blur) join a neighbour (toc_cli.structure.merged_runs);
    a junction is at the first sample of the new run.
    """
    values, switches = [], []
    for i, (lo, hi) in enumerate(problem.bounds):
        ui, span = u[i], hi - lo
        if i in singular:
            cls = np.where(ui >= hi - tune.at_bound * span, 2, np.where(ui <= lo + tune.at_bound * span, 0,
                                                                        1))
        else:
            cls = np.where(ui > (lo + hi) / 2, 2, 0)
        runs = merged_runs(cls, t, tf, tune.min_singular_run)
        values.append(np.array([(lo, np.nan, hi)[c] for c, _, _ in runs], float))
        switches.append(np.array([float(t[a]) for _, a, _ in runs[1:]], float))
    return BangBang(values=values, switches=switches, tf=float(tf))


def read_interior(problem: Problem, t, u, tf: float, laws: dict, tune: StructureTuning) -> BangBang:
    """Arcs of a sampled control with interior arcs (``laws``: {index: InteriorLaw}): as
    :func:`read_varying`, except that an angle control is interior on the whole of
    [0, tf] (its minimizer is on the circle: it never rests at a bound)."""
    st = read_varying(problem, t, u, tf, set(laws), replace(tune, at_bound=tune.interior_at_bound))
    values, switches = list(st.values), list(st.switches)
    for i, law in laws.items():
        if law.angle:
            values[i], switches[i] = np.array([np.nan]), np.zeros(0)
    return BangBang(values=values, switches=switches, tf=st.tf)


class _Shooting:
    """The residual of the shooting system (see the module doc)."""

    def __init__(self, problem: Problem, flow: Flow, laws: dict, st: BangBang,
                 tune: SingularTuning = DEFAULT.singular, terminal=()):
        self.problem, self.flow, self.laws, self.st, self.tune = problem, flow, laws, st, tune
        self.n = problem.n
        # active terminal constraints ψ_j(x(tf)) = 0 (toc_cli.model.constraints): their
        # multipliers ν_j follow p(0) in the unknowns, and p(tf) = Σ ν_j ∇ψ_j on the states
        # not fixed at tf (Bryson & Ho eq. 2.7.12)
        self.terminal = tuple(terminal.rows if isinstance(terminal, Terminal) else terminal)
        self.k = len(self.terminal)
        # touch points of state constraints of order >= 2 (Bryson & Ho §3.11, interior
        # point constraints): unknowns t_c and ν_c after the terminal ν's; at t_c the
        # costate jumps, p(t_c+) = p(t_c−) − ν_c ∇g, and g = ġ = 0 there (ġ = ∇g·f holds no
        # control, so H is continuous and the control too)
        self.touches = tuple(terminal.touches) if isinstance(terminal, Terminal) else ()
        self.q = len(self.touches)
        self.size = 0                     # residual length, fixed by the first evaluation
        self.kinds = st.kinds(problem)    # arc values are fixed: so are the kinds
        self.lo = np.array([b[0] for b in problem.bounds], float)
        self.hi = np.array([b[1] for b in problem.bounds], float)
        # the other controls each law depends on, as indices (str() of a symbol is slow)
        self.others = {i: [problem.controls.index(str(o)) for o in law.others] for i, law in laws.items()}
        self.deadline: float | None = None   # time.perf_counter() past which an integration stops

    def controls(self, st: BangBang, t_mid: float, x, p) -> np.ndarray:
        """u on the interval containing t_mid at the point (x, p)."""
        return self._at(*self._interval(st, t_mid), x, p)

    def _interval(self, st: BangBang, t_mid: float):
        """(the arc values, the controls given by their law) on the interval containing t_mid:
        fixed along an interval, so found once per interval, not at every right-hand side."""
        arcs = [_arc_at(st, i, t_mid) for i in range(self.problem.m)]
        base = np.array([st.values[i][k] for i, k in enumerate(arcs)], float)
        return base, [(i, self.laws[i], self.others[i]) for i, k in enumerate(arcs) if self.kinds[i][k] == "singular"]

    @staticmethod
    def _at(base, varying, x, p) -> np.ndarray:
        u = base.copy()
        for i, law, others in varying:                  # in index order: a law may use an earlier one
            u[i] = float(law.law_fn(x, p, u[others]))
        return u

    def pieces(self, st: BangBang, p0, dense=False, touches=()):
        """Integrate [x; p] interval by interval; [(a, b, y(a), y(b), sol)], y(b) before
        the costate jump of a touch at b (``touches``: (t_c, ν_c) per touch)."""
        y = np.r_[np.asarray(self.problem.initial, float), p0]
        out, edges = [], _edges(st)
        jumps = {}
        for (tc, nu), (_, grad, _) in zip(touches, self.touches):
            tc = float(min(max(tc, 0.0), st.tf))
            jumps.setdefault(tc, []).append((nu, grad))
        if jumps:
            edges = sorted_union(edges, [t for t in jumps if 0.0 < t < st.tf])
        for a, b in zip(edges[:-1], edges[1:]):
            if a in jumps and a > 0.0:
                y = y.copy()
                for nu, grad in jumps[a]:
                    y[self.n:] -= nu * np.asarray(grad(*y[:self.n]), float).ravel()
            here = self._interval(st, (a + b) / 2)

            def rhs(t, yy, here=here):
                if self.deadline is not None and time.perf_counter() > self.deadline:
                    raise _OverBudget
                yl = yy.tolist()                  # Python floats once, for every compiled call
                x, p = yl[:self.n], yl[self.n:]
                fv, J = self.flow.f_fx(x, self._at(*here, x, p).tolist(), ())
                return np.concatenate((fv, -J.T @ yy[self.n:]))
            rtol = self.tune.shoot_rtol
            sol = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=rtol,
                            atol=self.tune.shoot_atol_ratio * rtol,
                            dense_output=dense)
            if not sol.success:
                raise FloatingPointError(sol.message)
            out.append((a, b, y, sol.y[:, -1], sol.sol if dense else None))
            y = sol.y[:, -1]
        return out

    def split(self, z):
        """(p(0), terminal ν's, [(t_c, ν_c)] of the touches, the structure) of the unknowns."""
        n, k, q = self.n, self.k, self.q
        tz = z[n + k:n + k + 2 * q]
        return (z[:n], z[n:n + k], list(zip(tz[:q], tz[q:])), _with_z(self.st, z[n + k + 2 * q:]))

    def residual(self, z) -> np.ndarray:
        p0, nu, touches, st = self.split(z)
        try:
            segs = self.pieces(st, p0, touches=touches)
        except (FloatingPointError, ValueError, OverflowError):
            if not self.size:
                raise
            return np.full(self.size, _FAILED_RESIDUAL)
        touch_rows = self._touch_rows(segs, touches, st)
        at = {a: ya for a, _, ya, _, _ in segs}
        at[st.tf] = segs[-1][3]
        yf = segs[-1][3]
        r = [yf[i] - v for i, v in enumerate(self.problem.final) if v is not None]
        pf = np.zeros(self.n)
        for (psi, grad), nj in zip(self.terminal, nu):
            pf += nj * np.asarray(grad(*yf[:self.n]), float).ravel()
            r.append(float(psi(*yf[:self.n])))
        r += [yf[self.n + i] - pf[i] for i, v in enumerate(self.problem.final) if v is None]
        x0 = np.asarray(self.problem.initial, float)
        r.append(1.0 + p0 @ self.flow.f(x0, self.controls(st, 0.5 * _edges(st)[1], x0, p0), ()))
        at[0.0] = np.r_[x0, p0]
        for i in range(self.problem.m):
            r += self._junctions(st, i, at)
        r += touch_rows
        self.size = self.size or len(r)
        return np.asarray(r, float)

    def _touch_rows(self, segs, touches, st: BangBang) -> list:
        """g = 0 and ġ = 0 at each touch, on the state reached before its jump."""
        ends = {b: yb for _, b, _, yb, _ in segs}
        out = []
        for (tc, _), (g, _, gdot) in zip(touches, self.touches):
            tc = float(min(max(tc, 0.0), st.tf))
            y = ends.get(tc, segs[0][2] if tc <= 0.0 else segs[-1][3])
            x = y[:self.n].tolist()
            out += [float(np.asarray(g(*x), float).ravel()[0]), float(np.asarray(gdot(*x), float).ravel()[0])]
        return out

    def _junctions(self, st: BangBang, i: int, at: dict) -> list:
        """σ_i = 0 at a bang-bang switch; σ_i and its derivatives up to 2q−1 at the start of a
        singular arc (also at t = 0); ∂H/∂u_i = 0 at the bound where an interior arc meets
        a bang arc (toc_cli.model.interior: the minimizer leaves the bound there)."""
        if getattr(self.laws.get(i), "interior", False):
            return self._interior_junctions(st, i, at)
        out, kinds = [], self.kinds[i]
        starts = [(0.0, 0)] if kinds[0] == "singular" else []
        for k, ts in enumerate(st.switches[i]):
            y = at[ts]
            if kinds[k + 1] == "singular":
                starts.append((ts, k + 1))
            elif kinds[k] != "singular":
                out.append(self._sigma(st, i, ts, y))
        for ts, k in starts:
            y = at[ts]
            law = self.laws[i]
            x, p = y[:self.n], y[self.n:]
            u = self.controls(st, ts + 1e-12 * st.tf, x, p)
            out += list(np.atleast_1d(law.derivatives_fn(x, p, u[self.others[i]])))
        return out

    def _interior_junctions(self, st: BangBang, i: int, at: dict) -> list:
        """At a junction of an interior arc of control i with a bang arc (value b): the
        unconstrained minimizer is at b, ∂H/∂u_i(x, p, u_i = b) = 0 (one condition per
        junction; none at t = 0 or tf)."""
        out, kinds, law = [], self.kinds[i], self.laws[i]
        for k, ts in enumerate(st.switches[i]):
            if kinds[k] != "singular" and kinds[k + 1] != "singular":     # bound to bound: H equal
                out.append(self._sigma(st, i, ts, at[ts]))
                continue
            x, p = at[ts][:self.n], at[ts][self.n:]
            u = self.controls(st, ts, x, p)
            bound = st.values[i][k] if kinds[k] != "singular" else st.values[i][k + 1]
            out.append(law.derivatives(x, p, bound, u[self.others[i]])[0])
        return out

    def _sigma(self, st: BangBang, i: int, ts: float, y) -> float:
        """σ_i at a switch between bounds (H equal at both), scaled by the range of u_i."""
        x, p = y[:self.n], y[self.n:]
        u = self.controls(st, ts, x, p)
        ua, ub = u.copy(), u.copy()
        ua[i], ub[i] = self.hi[i], self.lo[i]
        return p @ (self.flow.f(x, ua, ()) - self.flow.f(x, ub, ())) / (self.hi[i] - self.lo[i])



#: The residual of an unknown vector whose integration fails (after the first, which
#: fixes the residual's size): far above any converged residual, so least squares backs off.
_FAILED_RESIDUAL = 1e3
#: xtol, ftol and gtol of the least squares: at double precision's floor, so that
#: ``singular.shoot_tol`` on the residual, not a step criterion, decides convergence.
_LSQ_FLOOR = 1e-15


def solve_singular(problem: Problem, flow: Flow, st: BangBang, p0_guess, laws: dict,
                   tune: SingularTuning = DEFAULT.singular):
    """(SingularAnswer, '') or (None, reason): the shooting of the module doc, bounded by
    ``tune.shoot_max_eval`` residuals and ``tune.shoot_max_seconds``.  ``p0_guess``: p(0),
    or (p(0), :class:`Terminal`) with the active terminal constraints and their
    multipliers' guesses.  The interior-arc shooting's callers give it the budget
    ``singular.interior_shoot_seconds`` (the message names the setting)."""
    p0_guess, terminal = p0_guess if isinstance(p0_guess, tuple) else (p0_guess, Terminal())
    sh = _Shooting(problem, flow, laws, st, tune, terminal)
    z0 = np.r_[np.asarray(p0_guess, float), np.asarray(terminal.nu0, float).ravel(),
               np.asarray(terminal.touch_t0, float).ravel(), np.asarray(terminal.touch_nu0, float).ravel(), st.z()]
    sh.deadline = time.perf_counter() + tune.shoot_max_seconds
    try:
        r0 = sh.residual(z0)
        if r0.size < z0.size:
            return None, (f"the singular-arc shooting has {r0.size} conditions for {z0.size} unknowns "
                          f"(structure {st.label(problem)})")
        res = least_squares(sh.residual, z0, method="lm", xtol=_LSQ_FLOOR, ftol=_LSQ_FLOOR, gtol=_LSQ_FLOOR,
                            max_nfev=tune.shoot_max_eval)
    except (FloatingPointError, ValueError, np.linalg.LinAlgError) as exc:
        return None, f"the singular-arc shooting failed ({exc})"
    except _OverBudget:
        return None, (f"the singular-arc shooting reached its time budget of {tune.shoot_max_seconds:g} s "
                      f"({_budget_key(laws)})")
    err = float(np.max(np.abs(res.fun))) if res.fun.size else 0.0
    if not err < tune.shoot_tol:
        return None, f"the singular-arc shooting did not converge (residual {err:.1e})"
    p0, nu, touches, out = sh.split(res.x)
    sh.deadline = None
    pieces = [(a, b, sol) for a, b, _, _, sol in sh.pieces(out, p0, dense=True, touches=touches)]
    interior = tuple(i for i, law in laws.items() if getattr(law, "interior", False))
    angles = tuple(i for i in interior if laws[i].angle)
    return SingularAnswer(structure=out, p0=p0, pieces=pieces, residual=err, interior=interior,
                          angles=angles, nu=tuple(float(v) for v in nu),
                          touches=tuple((float(t), float(v)) for t, v in touches)), ""


def _budget_key(laws: dict) -> str:
    interior = any(getattr(law, "interior", False) for law in laws.values())
    return "singular.interior_shoot_seconds" if interior else "singular.shoot_max_seconds"


def answer_control(problem: Problem, flow: Flow, laws: dict, ans: SingularAnswer):
    """u(t) of the answer: bounds on bang arcs, u^s(x(t), p(t)) of the shooting on singular ones."""
    sh = _Shooting(problem, flow, laws, ans.structure)

    def control(t):
        y = ans.state_costate(float(t))
        return sh.controls(ans.structure, float(t), y[:problem.n], y[problem.n:])
    return control


def check_singular(problem: Problem, flow: Flow, laws: dict, ans: SingularAnswer,
                   tune: VerifyTuning = DEFAULT.verify) -> NecessaryConditions:
    """Pontryagin's conditions (toc_cli.necessary.conditions) on the shooting's own
    state–costate trajectory: H constant, σ at the switches and on the singular arcs,
    the minimizer on bang arcs, GLC ≥ 0."""
    st = ans.structure
    t = np.linspace(0.0, st.tf, tune.costate_points)
    Y = np.array([ans.state_costate(tk) for tk in t]).T
    control = answer_control(problem, flow, laws, ans)
    U = np.array([control(tk) for tk in t]).T
    if any(getattr(law, "interior", False) for law in laws.values()):
        return interior_conditions(problem, flow, st, (t, Y[:problem.n], Y[problem.n:], U), laws, tune)
    return conditions(problem, flow, st, (t, Y[:problem.n], Y[problem.n:], U, np.zeros((0, t.size))), tune)
