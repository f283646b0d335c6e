"""The minimum-time loop of the paper's Fig. 1 on scipy's ``solve_bvp``.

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
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_bvp

from .pmp import PMPSystem
from .problem import Problem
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


@dataclass
class LoopResult:
    """Outcome of the loop; ``status`` is converged, failed or interrupted."""

    status: str
    message: str
    best: BVPSolution | None
    attempts: list[Attempt] = field(default_factory=list)
    R_history: list[np.ndarray] = field(default_factory=list)
    snapshots: list[tuple[float, np.ndarray, np.ndarray]] = field(default_factory=list)
    handed_off: bool = False

    @property
    def tf(self) -> float | None:
        return None if self.best is None else self.best.tf

    @property
    def bvp_solves(self) -> int:
        return len(self.attempts)


#: A BVP iterate whose states exceed this multiple of max(|x0|, |xf|, 1) has diverged.
X_MAX_FACTOR = 1e3


class _Diverged(Exception):
    pass


class _NonFinite(Exception):
    def __init__(self, eta, y):
        self.eta, self.y = np.atleast_1d(eta), y.reshape(y.shape[0], -1)


class TPBVP:
    """Boundary conditions (4)–(5) and one ``solve_bvp`` call."""

    def __init__(self, problem: Problem, system: PMPSystem):
        n = problem.n
        self.n = n
        self.system = system
        self.x0 = np.asarray(problem.initial, float)
        self.states = problem.states
        self.x_max = X_MAX_FACTOR * max(problem.boundary_max, 1.0)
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

    def _nonfinite(self, eta, y, tf, R) -> str:
        """Name the equation and time where an iterate (eta, y) went non-finite ('' if none)."""
        with np.errstate(all="ignore"):
            bad_y = ~np.isfinite(y)
            if bad_y.any():
                k = int(np.argmax(bad_y.any(axis=0)))
                i = int(np.argmax(bad_y[:, k]))
                what = "value"
            else:
                f = self.system.rhs(y, R)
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

    def solve(self, tf: float, R, eta, y, tol: float, max_nodes: int):
        """Solve at fixed tf; return (BVPSolution or None, nodes, residual, message).

        A Newton iterate whose right-hand side is not finite ends the attempt
        at once (solve_bvp would otherwise refine the mesh up to the node cap
        around the blow-up before giving up); the message names the equation.
        """
        fun0, jac = self.system.bvp_functions(tf, R)

        def fun(eta_, y_):
            if np.max(np.abs(y_[: self.n])) > self.x_max:
                raise _Diverged()
            f = fun0(eta_, y_)
            if not np.all(np.isfinite(f)):
                raise _NonFinite(eta_, y_)
            return f

        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                res = solve_bvp(fun, self.bc, eta, y, fun_jac=jac, bc_jac=self.bc_jac, tol=tol,
                                max_nodes=max_nodes)
            except _Diverged:
                return None, int(len(eta)), float("nan"), (
                    f"Newton iterate diverged (|x| > {self.x_max:g}, {X_MAX_FACTOR:g} x the boundary values)")
            except _NonFinite as nf:
                return None, int(len(nf.eta)), float("nan"), self._nonfinite(nf.eta, nf.y, tf, R)
            except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
                return None, int(len(eta)), float("nan"), f"solver error: {exc}"
        resid = float(np.max(res.rms_residuals)) if res.rms_residuals.size else float("nan")
        ok = res.status == 0 and np.all(np.isfinite(res.y)) and np.isfinite(resid)
        if ok:
            bc_err = np.max(np.abs(self.bc(res.y[:, 0], res.y[:, -1])))
            ok = bc_err < 1e-6 * (1 + np.max(np.abs(self.x0)))
        if not ok:
            return None, int(res.x.size), resid, self._nonfinite(res.x, res.y, tf, R) or res.message
        sol = BVPSolution(tf=float(tf), R=np.array(R, float), eta=res.x, y=res.y, sol=res.sol,
                          residual=resid)
        return sol, int(res.x.size), resid, res.message


def prune_mesh(eta: np.ndarray, y: np.ndarray, rel: float = 1e-4, keep_min: int = 50):
    """Drop nodes that linear interpolation between kept neighbours reproduces.

    A node is dropped when every component of y differs from the chord of its
    kept neighbours by less than ``rel`` times the component's range.  This
    undoes the refinement of a transition that has since moved.
    """
    N = eta.size
    if N <= keep_min:
        return eta, y
    scale = np.ptp(y, axis=1)[:, None]
    scale = np.where(scale > 0, scale, 1.0)
    ys = y / scale
    keep = [0]
    for k in range(1, N - 1):
        a, b = keep[-1], k + 1
        w = (eta[k] - eta[a]) / (eta[b] - eta[a])
        chord = ys[:, a] * (1 - w) + ys[:, b] * w
        if np.max(np.abs(ys[:, k] - chord)) > rel:
            keep.append(k)
    keep.append(N - 1)
    if len(keep) < keep_min:
        return eta, y
    idx = np.array(keep)
    return eta[idx], y[:, idx]


#: Intervals of the uniform grid on which eq. 21 is evaluated.
RATE_GRID = 1000


def control_rates(system: PMPSystem, s: BVPSolution) -> np.ndarray:
    """Λ of eq. 22: max_t |u̇_i(t)|, u̇ by forward differences (eq. 21).

    The differences are taken on a uniform grid of ``RATE_GRID`` intervals
    of the interpolated solution, not on the adaptive mesh, so that Λ does
    not depend on how finely the mesh resolves a near-bang-bang transition.
    """
    eta = np.linspace(0.0, 1.0, RATE_GRID + 1)
    u, _ = system.control(s.sol(eta), s.R)
    dt = s.tf / RATE_GRID
    return np.max(np.abs(np.diff(u, axis=1)), axis=1) / dt


def interior_fraction(system: PMPSystem, s: BVPSolution, at_bound: float = 0.05) -> float:
    """Largest fraction of tf any control spends away from its bounds."""
    eta = np.linspace(0.0, 1.0, RATE_GRID + 1)
    u, _ = system.control(s.sol(eta), s.R)
    span = (system.hi - system.lo)[:, None]
    inside = (u > system.lo[:, None] + at_bound * span) & (u < system.hi[:, None] - at_bound * span)
    return float(np.max(np.mean(inside, axis=1)))


def update_R(R: np.ndarray, Lam: np.ndarray, floor: float = 1e-6) -> np.ndarray:
    """Eq. 23: R⁽ⁿ⁾ = R⁽ⁿ⁻¹⁾·diag(Λ)/max(Λ) (ratios floored to keep R > 0)."""
    top = np.max(Lam)
    if not np.isfinite(top) or top <= 0:
        return R.copy()
    return R * np.maximum(Lam / top, floor)


def run_loop(problem: Problem, system: PMPSystem, warm: WarmStart, *, on_attempt=None,
             strategy: str = "paper", handoff=None, kappa_scale: float = 1.0) -> LoopResult:
    """Fig. 1: lower tf by δ while feasible, divide δ by β on failure, stop at δ <= α.

    ``strategy="paper"`` is the verbatim loop.  ``strategy="fast"`` differs in
    two ways: within a level the step doubles after every success (and a
    failure divides the failed step by β), and from the first failure on,
    every accepted solution is offered to ``handoff(best) -> bool``; when it
    returns True (the exact finish succeeded from this solution) the loop
    stops early.

    ``kappa_scale`` < 1 runs the loop on a softer eq. 32 smoothing, κ·kappa_scale
    (the fast strategy's first pass on sign() problems, where the loop only has
    to reveal the switching structure; the finish uses the true sign()).  That
    pass takes a failed solve at its word: no κ homotopy after tf0.
    """
    cfg = problem.solver
    bvp = TPBVP(problem, system)
    result = LoopResult(status="failed", message="", best=None)
    R = np.array(cfg.R, float)

    target_kappa = system.kappa.copy()          # eq. 32's κ; Attempt.kappa_scale is relative to it
    system.kappa = target_kappa * kappa_scale
    try:
        return _run_loop(problem, system, warm, cfg, bvp, result, R, target_kappa, on_attempt,
                         strategy, handoff, homotopy=kappa_scale >= 1.0)
    finally:
        system.kappa = target_kappa


def _run_loop(problem, system, warm, cfg, bvp, result, R, target_kappa, on_attempt, strategy, handoff,
              homotopy=True):
    fast = strategy == "fast"

    def node_cap():
        # fast: an attempt may grow the mesh to NODE_GROWTH x the last accepted
        # one; an infeasible tf otherwise refines up to max_nodes before failing
        if not fast or result.best is None:
            return cfg.max_nodes
        return int(min(cfg.max_nodes, max(MIN_NODE_CAP, NODE_GROWTH * result.best.eta.size)))

    def attempt(n, i, tf, delta, R, eta, y):
        t0 = time.perf_counter()
        sol, nodes, resid, msg = bvp.solve(tf, R, eta, y, cfg.tol, node_cap())
        scale = float(system.kappa[0] / target_kappa[0]) if target_kappa.size else 1.0
        a = Attempt(n=n, i=i, tf=float(tf), delta=float(delta), success=sol is not None,
                    nodes=nodes, max_residual=resid, seconds=time.perf_counter() - t0,
                    R=tuple(float(r) for r in R), message=msg, kappa_scale=scale)
        result.attempts.append(a)
        if on_attempt is not None:
            on_attempt(a)
        return sol

    def accept(sol):
        result.best = sol
        result.R_history.append(sol.R.copy())
        u, _ = system.control(sol.y, sol.R)
        result.snapshots.append((sol.tf, sol.eta.copy(), u))

    try:
        # S⁽⁰⁾: the warm start at tf0, in normalized time.
        eta0 = warm.t / warm.tf
        y0 = np.vstack([warm.x, warm.p])
        sol = attempt(0, 0, cfg.tf0, 0.0, R, eta0, y0)
        if sol is None and system.kappa.size:
            sol = kappa_homotopy(system, lambda R_, e, y_: attempt(0, 0, cfg.tf0, 0.0, R_, e, y_),
                                 R, eta0, y0, start=0.01)
        if sol is None:
            last = result.attempts[-1].message if result.attempts else ""
            why = f" ({last})" if last.startswith("non-finite") else ""
            result.message = (f"the TPBVP has no solution at tf0 = {cfg.tf0:g} from the warm start{why}; "
                              f"try a larger solver.tf0 or a different solver.R")
            return result
        accept(sol)
        delta, i, n = cfg.delta, 0, 0
        step = delta
        while delta > cfg.alpha * (1 + 1e-9):
            step = delta
            while True:
                best = result.best
                tf = best.tf - step
                if tf <= 0:
                    break
                R_try = best.R
                if i > 0 and problem.m > 1:
                    R_try = update_R(best.R, control_rates(system, best))
                eta, y = prune_mesh(best.eta, best.y)
                n += 1
                sol = attempt(n, i, tf, step, R_try, eta, y)
                if sol is None and R_try is not best.R:
                    # A new R (eq. 23) that defeats Newton's method says nothing
                    # about feasibility: retry this tf with the last feasible R.
                    R_try = best.R
                    sol = attempt(n, i, tf, step, R_try, eta, y)
                if (sol is None and homotopy and system.kappa.size
                        and interior_fraction(system, best) > 0.2):
                    # sticking arcs (controls held inside their bounds) change
                    # topology; once the control is mostly saturated a failure
                    # is taken at its word
                    sol = kappa_homotopy(
                        system, lambda R_, e, y_: attempt(n, i, tf, step, R_, e, y_), R_try, eta, y)
                if sol is None:
                    break
                accept(sol)
                if fast and i > 0 and handoff is not None and handoff(sol):
                    result.status = "converged"
                    result.handed_off = True
                    result.message = (f"handed to the exact finish at tf = {sol.tf:.6g} "
                                      f"(level i = {i}, δ = {delta:.3g})")
                    return result
                if fast:
                    step *= 2
            delta = (step if fast else delta) / cfg.beta
            i += 1
        result.status = "converged"
        result.message = f"δ = {delta:.3g} <= α = {cfg.alpha:g}"
    except KeyboardInterrupt:
        result.status = "interrupted"
        result.message = "interrupted; the result is the last feasible tf"
    return result


#: Fast strategy: an attempt's mesh may grow to this multiple of the last accepted mesh ...
NODE_GROWTH = 2
#: ... but never below this many nodes.
MIN_NODE_CAP = 500

#: Most continuation steps in the smoothing steepness κ of one homotopy.
MAX_KAPPA_STEPS = 12


def kappa_homotopy(system: PMPSystem, solve, R, eta, y, start: float = 0.1):
    """Reach a solution at the full κ = k·v⁺ (eq. 32) by continuation in κ.

    With steep smoothing, a sticking arc (a velocity held at zero by
    friction) appearing or vanishing defeats Newton's method; at a smaller κ
    the same tf is easy.  ``solve(R, eta, y)`` is tried at κ·start, then at
    increasing κ with adaptive steps in log10 κ.  Returns None when a step
    below 1e-2 decades fails or the step budget is spent.
    """
    target = system.kappa.copy()
    done, step = np.log10(start), 0.5
    try:
        system.kappa = target * 10**done
        sol = solve(R, eta, y)
        steps = 0
        while sol is not None and done < 0 and steps < MAX_KAPPA_STEPS:
            nxt = min(done + step, 0.0)
            system.kappa = target * 10**nxt
            trial = solve(R, sol.eta, sol.y)
            steps += 1
            if trial is None:
                step /= 3
                if step < 1e-2:
                    return None
                continue
            sol, done, step = trial, nxt, min(step * 2, 1.0)
        return sol if sol is not None and done >= 0 else None
    finally:
        system.kappa = target
