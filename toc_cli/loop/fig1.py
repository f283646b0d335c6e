"""The minimum-time loop of the paper's Fig. 1 (its TPBVPs solved by toc_cli.loop.collocation).

Each step solves the fixed-tf minimum-energy TPBVP (eqs 8–9, 18–20) with the
boundary conditions (4)–(5) (a free final state has p_i(tf) = 0):

* the n-loop lowers tf by δ while the TPBVP still has a solution of the
  requested accuracy, each solve started from the previous solution S;
* the i-loop divides δ by β when a solve fails and restarts the n-loop from
  the last feasible tf;
* from i = 1 on (and only with more than one control) R is updated from the
  control rates of the previous solution, eqs 21–23;
* the loop stops when δ <= α.

Near the bang-bang limit the control has steep transitions, so the
collocation mesh is capped (``max_nodes``), reused from the previous solve,
and pruned of nodes that the solution no longer needs before each solve.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from ..model.pmp import PMPSystem
from ..model.problem import Problem
from ..settings import DEFAULT, LoopTuning, SolveOptions
from ..status import Status
from .collocation import solve_separated
from .warmstart import WarmStart


@dataclass(frozen=True)
class Attempt:
    """One BVP solve of the loop (one row of ``/iterations``)."""

    n: int
    i: int
    tf: float
    delta: float
    success: bool
    nodes: int
    max_residual: float
    seconds: float
    R: tuple[float, ...]
    message: str = ""
    kappa_scale: float = 1.0


@dataclass(frozen=True)
class BVPSolution:
    """A converged TPBVP solution in normalized time η ∈ [0, 1] (eq. 20).

    Attributes
    ----------
    tf : float
    R : ndarray, shape (m,)
    eta : ndarray, shape (N,)
    y : ndarray, shape (2n, N)
        [x; p] at the mesh nodes.
    sol : callable
        Cubic interpolant η -> y, shape (2n, k).
    """

    tf: float
    R: np.ndarray
    eta: np.ndarray
    y: np.ndarray
    sol: object
    residual: float

    @property
    def t(self) -> np.ndarray:
        return self.eta * self.tf


@dataclass(frozen=True)
class Accepted:
    """One accepted solution of the loop, as :class:`Fig1Loop` yields it.

    ``level`` is the i-loop index of Fig. 1 (0 until the first failure);
    ``system`` is the model it was solved on (its κ may be softer than eq. 32's).
    """

    solution: BVPSolution
    level: int
    delta: float
    system: PMPSystem


@dataclass(frozen=True)
class LoopResult:
    """Outcome of the loop; ``status`` is converged, failed or interrupted (a Status).

    Built by :class:`Fig1Loop` (:attr:`Fig1Loop.result`); the stage above derives
    its own variants with :func:`dataclasses.replace` (a hand-off, a second pass).
    """

    status: str
    message: str
    best: BVPSolution | None
    attempts: tuple[Attempt, ...] = ()
    R_history: tuple[np.ndarray, ...] = ()
    snapshots: tuple[tuple[float, np.ndarray, np.ndarray], ...] = ()
    handed_off: bool = False
    #: why the loop's consumer stopped it without a candidate of its own ('' if it did not)
    yielded: str = ""

    @property
    def tf(self) -> float | None:
        return None if self.best is None else self.best.tf

    @property
    def bvp_solves(self) -> int:
        return len(self.attempts)

    def after(self, earlier: "LoopResult") -> "LoopResult":
        """This result with ``earlier``'s BVP attempts first (a run that followed it)."""
        return replace(self, attempts=earlier.attempts + self.attempts)


class _At(NamedTuple):
    """Where in Fig. 1 a BVP attempt is: loop indices n and i, its tf, the step δ."""

    n: int
    i: int
    tf: float
    delta: float


class _Diverged(Exception):
    pass


class _Refined(Exception):
    def __init__(self, nodes):
        self.nodes = nodes


class _NonFinite(Exception):
    def __init__(self, eta, y):
        self.eta, self.y = np.atleast_1d(eta), y.reshape(y.shape[0], -1)


class TPBVP:
    """Boundary conditions (4)–(5) and one collocation solve: toc_cli.loop.collocation's
    banded one up to ``loop.banded_max_equations`` equations (2n), scipy's ``solve_bvp``
    (the same algorithm on a sparse LU) above, where the dense band costs more than the
    sparse factors of a large, sparsely coupled system."""

    def __init__(self, problem: Problem, tune: LoopTuning = DEFAULT.loop):
        n = problem.n
        self.n = n
        self.tune = tune
        self.x0 = np.asarray(problem.initial, float)
        self.states = problem.states
        self.x_max = tune.x_max_factor * max(problem.boundary_max, 1.0)
        self.fixed = np.array([v is not None for v in problem.final])
        self.xf = np.array([v if v is not None else 0.0 for v in problem.final], float)
        Ja = np.zeros((2 * n, 2 * n))
        Jb = np.zeros((2 * n, 2 * n))
        Ja[:n, :n] = np.eye(n)
        for i in range(n):
            Jb[n + i, i if self.fixed[i] else n + i] = 1.0
        self._bc_jac = (Ja, Jb)

    def bc(self, ya, yb):
        n = self.n
        end = np.where(self.fixed, yb[:n] - self.xf, yb[n:])
        return np.concatenate([ya[:n] - self.x0, end])

    def bc_jac(self, ya, yb):
        return self._bc_jac

    def _nonfinite(self, system: PMPSystem, eta, y, tf, R) -> str:
        """Name the equation and time where an iterate (eta, y) went non-finite ('' if none)."""
        with np.errstate(all="ignore"):
            bad_y = ~np.isfinite(y)
            if bad_y.any():
                k = int(np.argmax(bad_y.any(axis=0)))
                i = int(np.argmax(bad_y[:, k]))
                what = "value"
            else:
                f = system.rhs(y, R)
                bad = ~np.isfinite(f)
                if not bad.any():
                    return ""
                k = int(np.argmax(bad.any(axis=0)))
                i = int(np.argmax(bad[:, k]))
                what = "right-hand side"
        n = self.n
        name = (f"dynamics.{self.states[i]}" if i < n
                else f"the costate equation of {self.states[i - n]} (-dH/d{self.states[i - n]})")
        xs = ", ".join(f"{a} = {b:.4g}" for a, b in zip(self.states, y[:n, k]))
        return f"non-finite {what} of {name} at t = {eta[k] * tf:.6g} ({xs})"

    def solve(self, system: PMPSystem, tf: float, R, guess, limits: tuple):
        """Solve at fixed tf from ``guess`` = (eta, y) within ``limits`` = (tol, max_nodes,
        max_growth or None); return (BVPSolution or None, nodes, residual, message).

        A Newton iterate whose right-hand side is not finite ends the attempt
        at once (the collocation would otherwise refine the mesh up to the node cap
        around the blow-up before giving up); the message names the equation.
        """
        (eta, y), (tol, max_nodes, max_growth) = guess, limits
        fun0, jac = system.bvp_functions(tf, R)
        grown = np.inf if max_growth is None else max_growth * eta.size

        def fun(eta_, y_):
            if eta_.size > grown:
                raise _Refined(eta_.size)
            if np.max(np.abs(y_[: self.n])) > self.x_max:
                raise _Diverged()
            f = fun0(eta_, y_)
            if not np.all(np.isfinite(f)):
                raise _NonFinite(eta_, y_)
            return f

        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                if 2 * self.n <= self.tune.banded_max_equations:
                    res = solve_separated(fun, self.bc, eta, y, fun_jac=jac, bc_jac=self.bc_jac, na=self.n,
                                          tol=tol, max_nodes=max_nodes)
                else:
                    from scipy.integrate import solve_bvp

                    res = solve_bvp(fun, self.bc, eta, y, fun_jac=jac, bc_jac=self.bc_jac, tol=tol,
                                    max_nodes=max_nodes)
            except _Diverged:
                return None, int(len(eta)), float("nan"), (
                    f"Newton iterate diverged (|x| > {self.x_max:g}, {self.tune.x_max_factor:g} x the "
                    f"boundary values)")
            except _Refined as rf:
                return None, rf.nodes, float("nan"), (
                    f"no solution on the mesh: one refinement grew it from {eta.size} to {rf.nodes} nodes "
                    f"(more than {max_growth:g}x)")
            except _NonFinite as nf:
                return None, int(len(nf.eta)), float("nan"), self._nonfinite(system, nf.eta, nf.y, tf, R)
            except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
                return None, int(len(eta)), float("nan"), f"solver error: {exc}"
        resid = float(np.max(res.rms_residuals)) if res.rms_residuals.size else float("nan")
        ok = res.status == 0 and np.all(np.isfinite(res.y)) and np.isfinite(resid)
        if ok:
            bc_err = np.max(np.abs(self.bc(res.y[:, 0], res.y[:, -1])))
            ok = bc_err < self.tune.bc_tol * (1 + np.max(np.abs(self.x0)))
        if not ok:
            return None, int(res.x.size), resid, self._nonfinite(system, res.x, res.y, tf, R) or res.message
        sol = BVPSolution(tf=float(tf), R=np.array(R, float), eta=res.x, y=res.y, sol=res.sol,
                          residual=resid)
        return sol, int(res.x.size), resid, res.message


def prune_mesh(eta: np.ndarray, y: np.ndarray, tune: LoopTuning = DEFAULT.loop):
    """Drop nodes that linear interpolation between kept neighbours reproduces.

    A node is dropped when every component of y differs from the chord of its
    kept neighbours by less than ``tune.prune_rel`` times the component's range.
    This undoes the refinement of a transition that has since moved.
    """
    N = eta.size
    if N <= tune.prune_keep_min:
        return eta, y
    scale = np.ptp(y, axis=1)[:, None]
    scale = np.where(scale > 0, scale, 1.0)
    # the greedy pass is sequential (each chord starts at the last node kept): Python
    # floats, the same operations as numpy's elementwise ones, a few times faster on a
    # few components than an array expression per node
    ys = (y / scale).T.tolist()
    t = eta.tolist()
    rel = tune.prune_rel
    keep = [0]
    for k in range(1, N - 1):
        a, b = keep[-1], k + 1
        w = (t[k] - t[a]) / (t[b] - t[a])
        v = 1 - w
        ya, yb = ys[a], ys[b]
        if any(abs(yk - (ya[j] * v + yb[j] * w)) > rel for j, yk in enumerate(ys[k])):
            keep.append(k)
    keep.append(N - 1)
    if len(keep) < tune.prune_keep_min:
        return eta, y
    idx = np.array(keep)
    return eta[idx], y[:, idx]


def _uniform_control(system: PMPSystem, s: BVPSolution, tune: LoopTuning):
    eta = np.linspace(0.0, 1.0, tune.rate_grid + 1)
    return system.control(s.sol(eta), s.R)[0]


def control_rates(system: PMPSystem, s: BVPSolution, tune: LoopTuning = DEFAULT.loop) -> np.ndarray:
    """Λ of eq. 22: max_t |u̇_i(t)|, u̇ by forward differences (eq. 21).

    The differences are taken on a uniform grid of ``tune.rate_grid``
    intervals of the interpolated solution, not on the adaptive mesh, so that
    Λ does not depend on how finely the mesh resolves a near-bang-bang transition.
    """
    u = _uniform_control(system, s, tune)
    return np.max(np.abs(np.diff(u, axis=1)), axis=1) / (s.tf / tune.rate_grid)


def interior_fraction(system: PMPSystem, s: BVPSolution, tune: LoopTuning = DEFAULT.loop) -> float:
    """Largest fraction of tf any control spends away from its bounds."""
    u = _uniform_control(system, s, tune)
    span = (system.hi - system.lo)[:, None]
    inside = (u > system.lo[:, None] + tune.at_bound * span) & (u < system.hi[:, None] - tune.at_bound * span)
    return float(np.max(np.mean(inside, axis=1)))


def update_R(R: np.ndarray, Lam: np.ndarray, floor: float = DEFAULT.loop.r_floor) -> np.ndarray:
    """Eq. 23: R⁽ⁿ⁾ = R⁽ⁿ⁻¹⁾·diag(Λ)/max(Λ) (ratios floored to keep R > 0)."""
    top = np.max(Lam)
    if not np.isfinite(top) or top <= 0:
        return R.copy()
    return R * np.maximum(Lam / top, floor)


def sampled_control(system: PMPSystem, sol: BVPSolution, num: int = DEFAULT.structure.samples):
    """(t, u): the saturated control of a loop solution on ``num`` uniform times."""
    eta = np.linspace(0.0, 1.0, num)
    u, _ = system.control(sol.sol(eta), sol.R)
    return eta * sol.tf, u


class Fig1Loop:
    """Fig. 1: lower tf by δ while feasible, divide δ by β on failure, stop at δ <= α.

    An iterator over the accepted solutions (:class:`Accepted`); it knows
    nothing of what its consumer does with them.  The consumer may stop it
    early (``break``); :attr:`result` is the outcome either way, and
    :func:`handed_off` the outcome of a loop stopped at a hand-off.

    ``strategy="paper"`` is the verbatim loop.  ``strategy="fast"`` grows the
    step: within a level it doubles after every success, and a failure divides
    the failed step by β.  ``kappa_scale`` < 1 runs the loop on a softer
    eq. 32 smoothing, κ·kappa_scale (the fast strategy's first pass on sign()
    problems, where the loop only has to reveal the switching structure); that
    pass takes a failed solve at its word: no κ homotopy after tf0.
    """

    def __init__(self, problem: Problem, system: PMPSystem, warm: WarmStart, *,
                 opts: SolveOptions = SolveOptions(strategy="paper"), kappa_scale: float = 1.0, on_attempt=None):
        """``opts``: the solve's options (its ``strategy`` and ``tuning.loop``)."""
        tune = opts.tuning.loop
        self.problem, self.warm, self.tune = problem, warm, tune
        self.cfg = problem.solver
        self.fast = opts.strategy == "fast"
        self.target_kappa = system.kappa.copy()     # eq. 32's κ; Attempt.kappa_scale is relative to it
        self.system = system.with_kappa(self.target_kappa * kappa_scale)
        self.homotopy = kappa_scale >= 1.0
        self.on_attempt = on_attempt
        self.bvp = TPBVP(problem, tune)
        # the iteration's own state (the result is built from it)
        self._status, self._message, self._best = Status.FAILED, "", None
        self._attempts: list[Attempt] = []
        self._R_history: list[np.ndarray] = []
        self._snapshots: list = []

    @property
    def result(self) -> LoopResult:
        """The outcome so far."""
        return LoopResult(status=self._status, message=self._message, best=self._best,
                          attempts=tuple(self._attempts), R_history=tuple(self._R_history),
                          snapshots=tuple(self._snapshots))

    def __iter__(self):
        try:
            yield from self._iterate()
        except KeyboardInterrupt:
            self.interrupted()

    def interrupted(self) -> None:
        """The consumer was interrupted (Ctrl-C, the time limit): the last feasible tf stays."""
        self._status, self._message = Status.INTERRUPTED, "interrupted; the result is the last feasible tf"

    # ---- one BVP attempt, acceptance

    def _node_cap(self) -> int:
        # fast: an attempt may grow the mesh to node_growth x the last accepted
        # one; an infeasible tf otherwise refines up to max_nodes before failing
        best = self._best
        if not self.fast or best is None:
            return self.cfg.max_nodes
        return int(min(self.cfg.max_nodes, max(self.tune.min_node_cap,
                                               self.tune.node_growth * best.eta.size)))

    def _attempt(self, system, at: "_At", R, guess):
        """One BVP solve at ``at`` (loop indices n, i, tf, δ) from ``guess`` = (eta, y)."""
        t0 = time.perf_counter()
        growth = self.tune.refine_growth if self.fast and self._best is not None else None
        sol, nodes, resid, msg = self.bvp.solve(system, at.tf, R, guess, (self.cfg.tol, self._node_cap(), growth))
        tk = self.target_kappa
        scale = float(system.kappa[0] / tk[0]) if tk.size else 1.0
        a = Attempt(n=at.n, i=at.i, tf=float(at.tf), delta=float(at.delta), success=sol is not None,
                    nodes=nodes, max_residual=resid, seconds=time.perf_counter() - t0,
                    R=tuple(float(r) for r in R), message=msg, kappa_scale=scale)
        self._attempts.append(a)
        if self.on_attempt is not None:
            self.on_attempt(a)
        return sol

    def _accept(self, sol: BVPSolution, level: int, delta: float) -> Accepted:
        self._best = sol
        self._R_history.append(sol.R.copy())
        u, _ = self.system.control(sol.y, sol.R)
        self._snapshots.append((sol.tf, sol.eta.copy(), u))
        return Accepted(solution=sol, level=level, delta=delta, system=self.system)

    def _solve_with_homotopy(self, at: "_At", R, guess, start):
        def solve(system, R_, guess_):
            return self._attempt(system, at, R_, guess_)
        return kappa_homotopy(self.system, solve, R, guess, start=start, tune=self.tune)

    # ---- the two loops of Fig. 1

    def _start(self):
        """S⁽⁰⁾: the warm start at tf0, in normalized time."""
        cfg, warm = self.cfg, self.warm
        eta0 = warm.t / warm.tf
        y0 = np.vstack([warm.x, warm.p])
        R = np.array(cfg.R, float)
        at = _At(0, 0, cfg.tf0, 0.0)
        sol = self._attempt(self.system, at, R, (eta0, y0))
        if sol is None and self.system.kappa.size:
            sol = self._solve_with_homotopy(at, R, (eta0, y0), self.tune.kappa_start_tf0)
        if sol is None:
            last = self._attempts[-1].message if self._attempts else ""
            why = f" ({last})" if last.startswith("non-finite") else ""
            if warm.source == "direct":     # tf0 is the direct candidate's, not solver.tf0
                self._message = (f"the TPBVP has no solution at tf0 = {cfg.tf0:g} (the direct candidate's tf "
                                 f"with its margin) from the direct candidate's warm start{why}")
            else:
                self._message = (f"the TPBVP has no solution at tf0 = {cfg.tf0:g} from the warm start{why}; "
                                 f"try a larger solver.tf0 or a different solver.R")
        return sol

    def _step(self, n, i, step):
        """One n-loop step from the best solution: tf − step with R of eq. 23 (i > 0)."""
        best = self._best
        tf = best.tf - step
        R_try = best.R
        if i > 0 and self.problem.m > 1:
            R_try = update_R(best.R, control_rates(self.system, best, self.tune), self.tune.r_floor)
        eta, y = prune_mesh(best.eta, best.y, self.tune)
        at = _At(n, i, tf, step)
        sol = self._attempt(self.system, at, R_try, (eta, y))
        if sol is None and R_try is not best.R:
            # A new R (eq. 23) that defeats Newton's method says nothing
            # about feasibility: retry this tf with the last feasible R.
            R_try = best.R
            sol = self._attempt(self.system, at, R_try, (eta, y))
        if (sol is None and self.homotopy and self.system.kappa.size
                and interior_fraction(self.system, best, self.tune) > self.tune.homotopy_interior):
            # sticking arcs (controls held inside their bounds) change topology;
            # once the control is mostly saturated a failure is taken at its word
            sol = self._solve_with_homotopy(at, R_try, (eta, y), self.tune.kappa_start)
        return sol

    def _iterate(self):
        cfg = self.cfg
        sol = self._start()
        if sol is None:
            return
        yield self._accept(sol, 0, 0.0)
        delta, i, n = cfg.delta, 0, 0
        step = delta
        while delta > cfg.alpha * (1 + self.tune.alpha_slack):
            step = delta
            while self._best.tf - step > 0:
                n += 1
                sol = self._step(n, i, step)
                if sol is None:
                    break
                yield self._accept(sol, i, delta)
                if self.fast:
                    step *= 2
            delta = (step if self.fast else delta) / cfg.beta
            i += 1
        self._status, self._message = Status.CONVERGED, f"δ = {delta:.3g} <= α = {cfg.alpha:g}"


def handed_off(loop: LoopResult, acc: Accepted) -> LoopResult:
    """The outcome of a loop whose consumer stopped it at ``acc`` (the exact finish took over)."""
    return replace(loop, status=Status.CONVERGED, handed_off=True,
                   message=f"handed to the exact finish at tf = {acc.solution.tf:.6g} "
                           f"(level i = {acc.level}, δ = {acc.delta:.3g})")


def yielded(loop: LoopResult, acc: Accepted, why: str) -> LoopResult:
    """The outcome of a loop whose consumer stopped it at ``acc`` because its candidates
    cannot matter (``why``): no structure of it is finished."""
    return replace(loop, status=Status.CONVERGED, yielded=why,
                   message=f"stopped at tf = {acc.solution.tf:.6g} (level i = {acc.level}, δ = {acc.delta:.3g}): "
                           f"{why}")


def kappa_homotopy(system: PMPSystem, solve, R, guess, start: float = DEFAULT.loop.kappa_start,
                   tune: LoopTuning = DEFAULT.loop):
    """Reach a solution at the full κ = k·v⁺ (eq. 32) by continuation in κ.

    With steep smoothing, a sticking arc (a velocity held at zero by
    friction) appearing or vanishing defeats Newton's method; at a smaller κ
    the same tf is easy.  ``solve(system, R, (eta, y))`` is tried on the system
    with κ·start, then at increasing κ with adaptive steps in log10 κ (up to
    ``system``'s own κ).  Returns None when a step below ``tune.kappa_step_min``
    decades fails or ``tune.max_kappa_steps`` are spent.
    """
    target = system.kappa.copy()
    done, step = np.log10(start), tune.kappa_step
    sol = solve(system.with_kappa(target * 10**done), R, guess)
    steps = 0
    while sol is not None and done < 0 and steps < tune.max_kappa_steps:
        nxt = min(done + step, 0.0)
        trial = solve(system.with_kappa(target * 10**nxt), R, (sol.eta, sol.y))
        steps += 1
        if trial is None:
            step /= 3
            if step < tune.kappa_step_min:
                return None
            continue
        sol, done, step = trial, nxt, min(step * 2, tune.kappa_step_max)
    return sol if sol is not None and done >= 0 else None
