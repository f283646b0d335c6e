"""The switching-time optimizer of the exact bang-bang finish.

For a fixed switching structure (toc_cli.model.structure), on the ORIGINAL dynamics:

    minimize tf  over  z = (switch times, tf)   s.t.  x(tf; z) = x_f,

with exact sensitivities S = ∂x(tf)/∂z (toc_cli.flow.integrate_arcs).  The
stages run in this order: restoration steps onto x(tf) = x_f, the KKT Newton
(SLSQP when it stalls), removal of arcs that shrank to nothing and a refit,
the polish of the terminal condition, then the removal of degenerate short
arcs.  Its KKT conditions are Pontryagin's (see toc_cli.check.necessary).

Nothing here changes a shared object: the horizon (largest admissible tf) and
the end guard are fields of the :class:`_Fit` that every stage receives.
"""

from __future__ import annotations

import warnings
from collections import deque
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from ..model.flow import ArcOptions, Diverged, Flow, Sticking, integrate_arcs
from ..model.problem import Problem
from ..model.structure import BangBang, remove_short_arcs, short_arcs, without_arc
from ..settings import DEFAULT, FinishTuning


@dataclass(frozen=True)
class SwitchResult:
    """Outcome of :func:`solve_bang_bang`: the finished control or why there is none."""

    ok: bool
    reason: str
    bb: BangBang | None = None
    terminal_miss: float = float("nan")
    iterations: int = 0
    removed_arcs: int = 0
    #: What limited an ``ok`` finish (e.g. SLSQP stopped at its iteration limit), or ''.
    note: str = ""


@dataclass(frozen=True)
class NewtonResult:
    """Outcome of one KKT Newton (or SLSQP) run; ``near``: the last iterate when it is close."""

    bb: BangBang | None
    reason: str
    iterations: int
    near: BangBang | None = None
    note: str = ""
    #: The last iterate of a run that failed (where an abnormal fit may start), or None.
    last: BangBang | None = None


@dataclass(frozen=True)
class _Fit:
    """What every stage needs: the flow, the boundary values, the horizon and the tuning."""

    flow: Flow
    x0: np.ndarray
    xf: np.ndarray
    fixed: list
    horizon: float
    guard: float
    tune: FinishTuning
    #: The last few integrations (:meth:`terminal`): the restoration's last iterate is
    #: Newton's first, and the line search's last the polish's first.
    _memo: dict = field(default_factory=dict, init=False, compare=False, repr=False)

    @classmethod
    def of(cls, problem: Problem, flow: Flow, tune: FinishTuning, horizon=np.inf, guard=0.0) -> "_Fit":
        fixed = list(problem.fixed)
        return cls(flow=flow, x0=np.asarray(problem.initial, float),
                   xf=np.array([problem.final[i] for i in fixed]), fixed=fixed, horizon=horizon,
                   guard=guard, tune=tune)

    @property
    def x_scale(self) -> float:
        return 1.0 + self.flow.problem.boundary_max

    @property
    def x_max(self) -> float:
        return self.tune.x_max_factor * max(self.flow.problem.boundary_max, 1.0)

    def terminal(self, bb: BangBang, rtol: float, sens: bool = True, guard: float | None = None):
        """(x(tf) of the fixed states, S of the fixed states or None)."""
        if not bb.tf <= self.horizon:
            raise Diverged(f"tf = {bb.tf:.6g} is beyond {self.horizon:.6g}")
        g = self.guard if guard is None else guard
        key = (np.concatenate([*bb.values, bb.z()]).tobytes(), tuple(map(len, bb.values)), rtol, sens, g)
        if key in self._memo:
            c, S = self._memo[key]
            return c.copy(), (None if S is None else S.copy())
        c, S = self._terminal(bb, rtol, sens, g)
        if len(self._memo) >= 4:
            self._memo.pop(next(iter(self._memo)))
        self._memo[key] = (c.copy(), None if S is None else S.copy())
        return c, S

    def _terminal(self, bb: BangBang, rtol: float, sens: bool, guard: float):
        x, S, _ = integrate_arcs(self.flow, self.x0, bb,
                                 ArcOptions(sens=sens, rtol=rtol, atol=rtol * self.tune.atol_ratio,
                                            x_max=self.x_max,
                                            end_guard=guard, max_events=self.tune.max_events))
        return x[self.fixed], (S[self.fixed] if sens else None)

    def miss(self, bb: BangBang, rtol: float):
        """(x(tf) − x_f, S)."""
        c, S = self.terminal(bb, rtol)
        return c - self.xf, S


class Limits(NamedTuple):
    """How hard :func:`solve_bang_bang` tries: ``slsqp``: fall back to SLSQP (slower, more
    robust) when Newton stalls; ``tf_cap``: give up at once when the restoration needs a
    tf above it (the structure is then most likely wrong); ``restore_miss``: likewise when
    the restoration leaves a scaled terminal miss above it."""

    slsqp: bool = True
    tf_cap: float = np.inf
    restore_miss: float = np.inf


def solve_bang_bang(problem: Problem, bb: BangBang, flow: Flow | None = None, *,
                    tune: FinishTuning = DEFAULT.finish, end_guard: float | None = None,
                    limits: Limits = Limits()) -> SwitchResult:
    """Minimize tf over the switch times of a fixed structure (see the module doc).

    ``end_guard`` (default ``tune.end_guard``): see :class:`toc_cli.model.flow.ArcOptions`
    (only sign arguments that vanish at the target are guarded).  ``limits``: see
    :class:`Limits`.  An iterate with tf above ``tune.tf_horizon`` times the start's
    counts as diverged.
    """
    slsqp, tf_cap, restore_miss = limits
    fit = _Fit.of(problem, flow or Flow(problem), tune, horizon=tune.tf_horizon * bb.tf,
                  guard=tune.end_guard if end_guard is None else end_guard)
    rb, rmiss = _restore(fit, bb)
    if rb is not None:
        if rb.tf > tf_cap:
            return SwitchResult(ok=False, reason=f"this structure needs tf = {rb.tf:.6g} to reach the "
                                f"target, above {tf_cap:.6g}", bb=rb, terminal_miss=rmiss)
        if rmiss > restore_miss * fit.x_scale:
            return SwitchResult(ok=False, reason=f"this structure does not reach the target near "
                                f"tf = {rb.tf:.6g} (miss {rmiss:.1e} after the restoration)",
                                bb=rb, terminal_miss=rmiss)
        bb = rb
    got = _fit_and_refit(fit, bb, slsqp)
    if not got.ok:
        ab = _abnormal(fit, got.bb) if got.bb is not None else None
        if ab is None:
            return got
        return _final_checks(fit, ab[0], ab[1], got.iterations + ab[2], got.removed_arcs)
    bb, iterations, removed = got.bb, got.iterations, got.removed_arcs
    bb, miss, at_end = _polish(fit, bb)
    ab = _abnormal(fit, bb, at_end) if np.isfinite(miss) else None
    if ab is not None and abs(ab[0].tf - bb.tf) <= tune.abnormal_gap * bb.tf:
        return _final_checks(fit, ab[0], ab[1], iterations + ab[2], removed)
    if not np.isfinite(miss) or miss > tune.accept_miss:
        return SwitchResult(ok=False, reason=f"terminal condition not met (miss {miss:.1e})",
                            bb=bb, terminal_miss=miss, iterations=iterations, removed_arcs=removed)
    bb, miss, it2, r2 = _drop_degenerate_arcs(fit, bb, miss)
    out = _final_checks(fit, bb, miss, iterations + it2, removed + r2)
    return replace(out, note=got.note) if out.ok else out


def _fit_and_refit(fit: _Fit, bb: BangBang, slsqp: bool) -> SwitchResult:
    """KKT Newton (a fresh start from a close iterate, then SLSQP), refitted after
    arcs that shrank to nothing are merged, and after a failed fit whose last iterate
    has an arc collapsing (:func:`_collapsed`)."""
    removed = total = 0
    note, failed = "", ""
    for _ in range(fit.tune.max_refits):
        res = _kkt_newton(fit, bb)
        if res.bb is None and res.near is not None:
            # Newton got close but ran out of iterations: a fresh start from there
            # (new Hessian) usually ends it in a few steps; if it stalls (e.g.
            # friction events limit its accuracy), SLSQP from there
            near = res.near
            res = _kkt_newton(fit, near)
            if res.bb is None:
                res = _optimize(fit, near)
        elif res.bb is None and slsqp:
            res = _optimize(fit, bb)
        total += res.iterations
        if res.bb is None:
            fewer = _collapsed(fit, res.last)
            if fewer is not None:
                bb, removed, failed = fewer, removed + 1, res.reason
                continue
            return SwitchResult(ok=False, reason=res.reason, bb=res.last, iterations=total,
                                removed_arcs=removed)
        failed, note = "", res.note
        bb, r = remove_short_arcs(res.bb, fit.tune.merge_arc * res.bb.tf)
        if r == 0:
            break
        removed += r
    if failed:                          # the refits ran out on a structure not fitted yet
        return SwitchResult(ok=False, reason=f"{failed} (after {removed} collapsing arcs removed)", bb=bb,
                            iterations=total, removed_arcs=removed)
    return SwitchResult(ok=True, reason="", bb=bb, iterations=total, removed_arcs=removed, note=note)


def _collapsed(fit: _Fit, last: BangBang | None) -> BangBang | None:
    """The failed fit's last iterate without its shortest arc, where that arc is shorter
    than ``degenerate_arc``·tf (else None).  The seed read from a loop solution above the
    optimum can hold an arc that the optimum does not have: the fit drives its length
    towards zero and stops there, every further step reordering the switches (the
    harmonic oscillator's fifth arc read at the loop's tf = 11.76, 0.0478 long, stopped
    at 0.0072; the four-arc structure is the optimum's).  The structure with the arc
    removed is fitted from there; the finish's replay and the necessary conditions judge
    it as any other."""
    if last is None:
        return None
    arcs = short_arcs(last, fit.tune.degenerate_arc)
    if not arcs:
        return None
    _, j, k = arcs[0]
    return without_arc(last, j, k)


def _drop_degenerate_arcs(fit: _Fit, bb: BangBang, miss: float):
    """Degenerate optimum: an arc whose length tends to zero stalls Newton at a
    small but finite length (tf is then off by about that length).  Try each
    short arc removed; keep the fewer-arc solution when it is feasible and not
    slower.  Returns (bb, miss, iterations, removed)."""
    tune = fit.tune
    iterations = removed = 0
    improved = True
    while improved:
        improved = False
        for _, j, k in short_arcs(bb, tune.degenerate_arc):
            res = _kkt_newton(fit, without_arc(bb, j, k))
            iterations += res.iterations
            if res.bb is None:
                continue
            cb, cmiss, _ = _polish(fit, res.bb)
            if np.isfinite(cmiss) and cmiss <= tune.accept_miss and cb.tf <= bb.tf * (1 + tune.degenerate_slack):
                bb, miss, removed, improved = cb, cmiss, removed + 1, True
                break
    return bb, miss, iterations, removed


def _final_checks(fit: _Fit, bb: BangBang, miss: float, iterations: int, removed: int) -> SwitchResult:
    """Switches in order; with the end guard, the target reached with every event applied."""
    def fail(reason, m):
        return SwitchResult(ok=False, reason=reason, bb=bb, terminal_miss=m, iterations=iterations,
                            removed_arcs=removed)

    if any(np.any(np.diff(np.r_[0.0, sw, bb.tf]) < -fit.tune.order_slack) for sw in bb.switches):
        return fail("switch times out of order", miss)
    flow = fit.flow
    if fit.guard and flow.ns and flow.target_zero.any():
        # the guard must not have skipped a genuine crossing before tf
        try:
            xe, _ = fit.terminal(bb, fit.tune.rtol, sens=False, guard=0.0)
            true_miss = float(np.linalg.norm(xe - fit.xf))
        except (Sticking, RuntimeError):
            true_miss = np.inf
        if not true_miss <= fit.tune.accept_miss:
            return fail(f"with every friction event applied the control misses the target by "
                        f"{true_miss:.1e} (the end guard skipped a crossing)", true_miss)
    return SwitchResult(ok=True, reason="", bb=bb, terminal_miss=miss, iterations=iterations,
                        removed_arcs=removed)


# ---- restoration and polish: minimum-norm Newton steps on x(tf; z) = x_f --------------------


def _restore(fit: _Fit, bb: BangBang):
    """Safeguarded minimum-norm Newton steps towards x(tf; z) = x_f (loose integration).

    A step changes no time by more than ``restore_step``·tf and goes at most
    ``restore_frac`` of the way to reordering the switches (it is scaled down
    otherwise); a step whose end cannot be integrated ends the restoration.
    The miss may rise on the way (the steps are not damped: where they lead
    says whether the structure can reach the target near this tf).  Returns
    (BangBang, miss), or (None, inf) when not even the start can be evaluated.
    """
    tune = fit.tune
    z = bb.z()
    try:
        c, S = fit.miss(bb, tune.rtol_far)
    except (Sticking, RuntimeError):
        return None, np.inf
    miss = float(np.linalg.norm(c))
    for _ in range(tune.restore_iters):
        if miss < tune.restore_done:
            break
        dz = _held_step(bb, z, S, c, tune.restore_frac)
        big = np.max(np.abs(dz)) / (tune.restore_step * z[-1])
        dz = dz / big if big > 1 else dz
        zt = z + _to_boundary(bb, z, dz, tune.restore_frac) * dz
        if not _ordered(bb, zt):
            break
        try:
            ct, St = fit.miss(bb.with_z(zt), tune.rtol_far)
        except (Sticking, RuntimeError):
            break
        z, c, S, miss = zt, ct, St, float(np.linalg.norm(ct))
    return bb.with_z(z), miss


def _held_step(bb: BangBang, z, S, c, frac: float) -> np.ndarray:
    """The minimum-norm step onto x(tf; z) = x_f with the arcs it would shrink by more than
    ``frac`` of their length held at their length (an active set, grown until no other arc
    is cut or no freedom is left): where the plain step runs into the ordering, cutting it
    short leaves the miss; holding the arc lets the other times take up the change."""
    rows = _order_rows(bb)             # row i · z = the length of arc i
    held: list = []
    dz = np.linalg.lstsq(S, -c, rcond=None)[0]
    while len(held) + len(c) < len(z):
        cut = [i for i, r in enumerate(rows) if i not in held and r @ dz < 0 and -(r @ dz) > frac * (r @ z)]
        if not cut:
            break
        held += cut
        A = np.vstack([S, *[rows[i] for i in held]])
        dz = np.linalg.lstsq(A, np.concatenate([-c, np.zeros(len(held))]), rcond=None)[0]
    return dz


def _to_boundary(bb: BangBang, z, dz, frac: float) -> float:
    """Largest step length <= 1 along dz that keeps ``frac`` of every arc length."""
    a, k = 1.0, 0
    for sw in bb.switches:
        idx = list(range(k, k + len(sw)))
        zs = np.r_[0.0, z[idx], z[-1]]
        ds = np.r_[0.0, dz[idx], dz[-1]]
        gap, dgap = np.diff(zs), np.diff(ds)
        shrink = dgap < 0
        if np.any(shrink):
            with np.errstate(over="ignore"):         # a shrink of 1e-308: no limit (inf)
                a = min(a, float(np.min(frac * gap[shrink] / -dgap[shrink])))
        k += len(sw)
    return max(a, 0.0)


def _polish(fit: _Fit, bb: BangBang):
    """Minimum-norm Newton steps on x(tf; z) = x_f at the final integration tolerance.
    Returns (BangBang, miss, (c, S) at it, or None when the last step was not integrated)."""
    tune = fit.tune
    z = bb.z()
    miss, at_end = np.inf, None
    for _ in range(tune.polish_iters):
        try:
            c, S = fit.miss(bb.with_z(z), tune.rtol)
        except (Sticking, RuntimeError):
            return bb.with_z(z), np.inf, None
        miss = float(np.linalg.norm(c))
        if miss < tune.tol * tune.stop_c:
            at_end = (c, S)
            break
        z = z + np.linalg.lstsq(S, -c, rcond=None)[0]
    return bb.with_z(z), miss, at_end


def feasible_near(problem: Problem, bb: BangBang, flow: Flow | None = None,
                  tune: FinishTuning = DEFAULT.finish) -> SwitchResult:
    """The nearest switch times and tf (minimum-norm change) at which the fixed arc values
    of ``bb`` reach x_f: the restoration (loose integration), then the polish at the
    final tolerance; tf is not minimized.  For a control read from a discretized solution
    (the direct candidate's mesh values) that is already near its discretization's
    optimum: a feasible upper bound on the minimum time, where no extremal is found."""
    fit = _Fit.of(problem, flow or Flow(problem), tune, horizon=tune.tf_horizon * bb.tf, guard=tune.end_guard)
    rb, _ = _restore(fit, bb)
    if rb is None:
        return SwitchResult(ok=False, reason="the control cannot be integrated", bb=bb)
    out, miss, _ = _polish(fit, rb)
    if not (np.isfinite(miss) and miss <= tune.accept_miss and _ordered(out, out.z())):
        return SwitchResult(ok=False, reason=f"no feasible point near tf = {bb.tf:.6g} (miss {miss:.1e})",
                            bb=out, terminal_miss=miss)
    return SwitchResult(ok=True, reason="", bb=out, terminal_miss=miss)


def _ordered(bb: BangBang, z) -> bool:
    k = 0
    for sw in bb.switches:
        seg = np.r_[0.0, z[k:k + len(sw)], z[-1]]
        if np.any(np.diff(seg) < 0):
            return False
        k += len(sw)
    return z[-1] > 0


# ---- the KKT Newton ------------------------------------------------------------------------


class _Newton:
    """State of one KKT Newton run (see :func:`_kkt_newton`)."""

    def __init__(self, fit: _Fit, bb: BangBang):
        self.fit, self.bb, self.tune = fit, bb, fit.tune
        self.nz = bb.n_switches + 1
        self.e = np.zeros(self.nz)
        self.e[-1] = 1.0
        self.rt = self.tune.rtol_far
        self.z = bb.z()
        self.c, self.S = fit.miss(bb, self.rt)
        self.nu = np.linalg.lstsq(self.S.T, -self.e, rcond=None)[0]
        self.H = None                     # Hessian of νᵀx(tf; z); None: take a fresh one
        self.uphill_ok = True

    def eval(self, z, rt=None):
        return self.fit.miss(self.bb.with_z(z), self.rt if rt is None else rt)

    def grad(self) -> np.ndarray:
        return self.e + self.S.T @ self.nu

    def merit(self) -> float:
        return self._merit(self.c, self.S, self.nu)

    def tighten(self) -> None:
        """Loose integration while far from the solution, tight at the end."""
        t = self.tune
        m = self.merit()
        want = max(t.rtol, t.rtol_far if m > t.merit_far else (t.rtol_near if m > t.merit_near else t.rtol))
        if want < self.rt:
            self.rt = want
            self.c, self.S = self.eval(self.z)

    def hessian(self) -> None:
        """Hessian of νᵀx(tf; z) by forward differences of S."""
        if self.H is not None:
            return
        self.H = _hessian(self.fit, self.bb, self.z, self.S, self.nu, self.rt)

    def direction(self):
        nc = len(self.c)
        K = np.block([[self.H, self.S.T], [self.S, np.zeros((nc, nc))]])
        step = np.linalg.lstsq(K, -np.concatenate([self.grad(), self.c]), rcond=None)[0]
        return step[:self.nz], step[self.nz:]

    def line_search(self, dz, dnu):
        """Backtracking on the merit |c| + |g|: a full step may raise it by up to
        ``nonmonotone`` (not twice in a row; a strictly monotone merit often damps
        Newton's steps far too much).  A full step that is refused gets a
        second-order correction first: one minimum-norm step from its end back
        onto x(tf; z) = x_f, with the Jacobian there.  Far from the optimum the
        terminal map curves away from its tangent (the full step's |c| jumps
        although its direction is right), and the correction keeps the step's
        length instead of halving it.  Steps that reorder switches, flip tf or
        blow the state up are damped."""
        t = self.tune
        merit = self.merit()
        slack = t.nonmonotone if self.uphill_ok else 1.0
        lam = 1.0
        while True:
            zt = self.z + lam * dz
            if _ordered(self.bb, zt):
                try:
                    ct, St = self.eval(zt)
                    nut = self.nu + lam * dnu
                    mt = self._merit(ct, St, nut)
                    if mt < merit * (slack if lam == 1.0 else 1.0) or lam < t.lambda_accept:
                        return lam, zt, nut, ct, St, mt, merit
                    if lam == 1.0:
                        corrected = self._corrected(zt, ct, St, nut, merit * slack)
                        if corrected is not None:
                            return (1.0, *corrected, merit)
                except (Diverged, Sticking):
                    pass
            lam /= 2
            if lam < t.lambda_fail:
                raise RuntimeError("no admissible Newton step")

    def _merit(self, c, S, nu) -> float:
        return float(np.linalg.norm(c) + np.linalg.norm(self.e + S.T @ nu))

    def _corrected(self, zt, ct, St, nut, bound: float):
        """The second-order correction of the full step ending at ``zt`` (see
        :meth:`line_search`): (z, ν, c, S, merit) when its merit is below ``bound``, else None."""
        zs = zt + np.linalg.lstsq(St, -ct, rcond=None)[0]
        if not _ordered(self.bb, zs):
            return None
        cs, Ss = self.eval(zs)
        ms = self._merit(cs, Ss, nut)
        return (zs, nut, cs, Ss, ms) if ms < bound else None

    def take(self, step) -> None:
        """Move to the point of :meth:`line_search`'s ``step`` = (λ, z, ν, c, S, its merit,
        the merit it was compared with); update the Hessian after a full step."""
        lam, zt, nut, ct, St, mt, merit = step
        if lam < 1.0:
            self.H = None                 # a damped step: take a fresh Hessian next time
        else:
            # symmetric rank-one update from the change of the Lagrangian's gradient
            s = zt - self.z
            r = (St - self.S).T @ nut - self.H @ s
            if abs(r @ s) > self.tune.sr1_skip * np.linalg.norm(r) * np.linalg.norm(s):
                self.H = self.H + np.outer(r, r) / (r @ s)
        self.uphill_ok = mt < merit
        self.z, self.nu, self.c, self.S = zt, nut, ct, St

    def converged(self, dz) -> bool:
        t = self.tune
        return (self.rt <= t.rtol and np.linalg.norm(self.c) < t.tol * t.stop_c
                and np.linalg.norm(self.grad()) < t.tol * t.stop_g
                and np.max(np.abs(dz)) < t.tol * t.stop_dz * max(1.0, self.z[-1]))


def _hessian(fit: _Fit, bb: BangBang, z, S, nu, rtol: float) -> np.ndarray:
    """The Hessian of νᵀx(tf; z) at z (S there), symmetrized, by forward differences of S
    with the step max(hess_min, √rtol·hess_sqrt)·max(1, tf)."""
    t, nz = fit.tune, len(z)
    h = max(t.hess_min, np.sqrt(rtol) * t.hess_sqrt) * max(1.0, bb.tf)
    H = np.zeros((nz, nz))
    for k in range(nz):
        zk = np.array(z, float)
        zk[k] += h
        H[:, k] = (fit.miss(bb.with_z(zk), rtol)[1] - S).T @ nu / h
    return (H + H.T) / 2


def _kkt_newton(fit: _Fit, bb: BangBang) -> NewtonResult:
    """Newton's method on the KKT system of min tf s.t. x(tf; z) = x_f.

    Unknowns (z, ν); equations e_tf + S(z)ᵀν = 0 and x(tf; z) − x_f = 0.
    S is exact (sensitivities); the Hessian of νᵀx(tf; z) is taken by forward
    differences of S, then updated by SR1 after every full step (a damped step
    calls for a fresh one).  Gives up when it stalls (``stall_steps`` heavily
    damped steps) or runs out of ``max_newton`` iterations; ``near`` is then
    the last iterate when it is close.  The integration tolerance tightens from
    ``rtol_far`` to ``rtol`` as it converges.
    """
    t = fit.tune
    nw = None
    try:
        nw = _Newton(fit, bb)
        stalled = 0
        for it in range(1, t.max_newton + 1):
            nw.tighten()
            nw.hessian()
            dz, dnu = nw.direction()
            step = nw.line_search(dz, dnu)
            stalled = stalled + 1 if step[0] <= t.stall_lambda else 0
            if stalled >= t.stall_steps:
                raise RuntimeError(f"{stalled} heavily damped steps in a row (stalled)")
            nw.take(step)
            if nw.converged(dz):
                return NewtonResult(bb.with_z(nw.z), "", it)
        c, g = np.linalg.norm(nw.c), np.linalg.norm(nw.grad())
        if c < t.done_c and g < t.done_g:
            return NewtonResult(bb.with_z(nw.z), "", t.max_newton)   # the polish tightens x(tf) = x_f
        near = bb.with_z(nw.z) if (c < t.near_c and g < t.near_g) else None
        return NewtonResult(None, f"KKT Newton did not converge (|c| = {c:.1e}, |g| = {g:.1e})",
                            t.max_newton, near, last=bb.with_z(nw.z))
    except (Sticking, RuntimeError, np.linalg.LinAlgError) as exc:
        return NewtonResult(None, f"KKT Newton failed: {exc}", 0,
                            last=bb.with_z(nw.z) if nw is not None else None)


# ---- abnormal extremals --------------------------------------------------------------------


def _abnormal(fit: _Fit, bb: BangBang, at_bb=None):
    """The abnormal extremal (p₀ = 0) near ``bb``: (BangBang, miss, iterations), or None.

    Where the minimum time is reached with p₀ = 0 in H = p₀ + pᵀf (Pontryagin et al.
    1962, ch. 1; the harmonic oscillator from a point whose last arc lasts exactly π),
    the multipliers of min tf s.t. x(tf; z) = x_f satisfy the Fritz John conditions
    with p₀ = 0: Sᵀν = 0, ν ≠ 0.  No KKT point exists (e_tf is not in the row space of
    S), so the KKT Newton stalls and SLSQP creeps: both stop some √eps away, with ν
    growing like 1/|z − z*| and its sign left to round-off.  The point itself solves

        x(tf; z) − x_f = 0,   S(z)ᵀν = 0,   νᵀν = 1,

    nc + nz + 1 equations in nz + nc unknowns, which Gauss-Newton solves to round-off
    where the solution is isolated (the Jacobian, with the Hessian of νᵀx(tf; z) by
    forward differences of S, has full column rank).  Tried only from an iterate whose
    S is close to rank-deficient (singular value ratio below ``abnormal_trigger``);
    kept only when it converges and its Jacobian's condition number is below
    ``abnormal_cond`` (a manifold of solutions says nothing about where tf is least).
    A terminal condition whose gradient vanishes at the target (the 180° slew's
    q3(tf) = 1 on |q| = 1) makes S rank-deficient there too; its solution of the system
    is isolated and is the optimum (it agrees with the regular form q4(tf) = 0 to
    2e-14).  Whether ν or −ν gives a costate that minimizes H is for the necessary conditions
    (toc_cli.check.necessary) to say.  An arc shorter than ``degenerate_arc``·tf is
    first tried removed: at the harmonic oscillator's (∓4, 0) the first arc has length
    0 and the nearby solution of the system above gives it a negative one.  ``at_bb``:
    (x(tf) − x_f, S) at ``bb`` when the caller has them (the polish), so that they are
    not integrated again.
    """
    short, removed = remove_short_arcs(bb, fit.tune.degenerate_arc * bb.tf)
    for start, known in ([(short, None)] if removed else []) + [(bb, at_bb)]:
        got = _abnormal_from(fit, start, known)
        if got is not None:
            return got
    return None


def _abnormal_from(fit: _Fit, bb: BangBang, known=None):
    """:func:`_abnormal` from one structure; ``known``: (x(tf) − x_f, S) at ``bb`` when the
    caller has them at the final tolerance (the polish)."""
    tune, nz = fit.tune, bb.n_switches + 1
    try:
        c, S = known if known is not None else fit.miss(bb, tune.rtol)
    except (Sticking, RuntimeError):
        return None
    nc = len(c)
    if not 0 < nc <= nz or not np.all(np.isfinite(S)):
        return None
    U, sv, _ = np.linalg.svd(S)
    if not sv[-1] < tune.abnormal_trigger * sv[0]:
        return None
    z, nu = bb.z(), U[:, -1]
    for it in range(1, tune.abnormal_iters + 1):
        try:
            H = _hessian(fit, bb, z, S, nu, tune.rtol)
        except (Sticking, RuntimeError):
            return None
        F = np.concatenate([c, S.T @ nu, [nu @ nu - 1.0]])
        J = np.block([[S, np.zeros((nc, nc))], [H, S.T], [np.zeros((1, nz)), 2.0 * nu[None, :]]])
        if np.linalg.norm(F) < tune.tol * tune.stop_c:
            if not np.linalg.cond(J) < tune.abnormal_cond:
                return None
            out, _ = remove_short_arcs(bb.with_z(z), tune.merge_arc * z[-1])
            return out, float(np.linalg.norm(c)), it
        d = np.linalg.lstsq(J, -F, rcond=None)[0]
        lam = 1.0
        while not _ordered(bb, z + lam * d[:nz]):
            lam /= 2
            if lam < tune.lambda_fail:
                return None
        z, nu = z + lam * d[:nz], nu + lam * d[nz:]
        try:
            c, S = fit.miss(bb.with_z(z), tune.rtol)
        except (Sticking, RuntimeError):
            return None
    return None


# ---- SLSQP fallback -----------------------------------------------------------------------


class _Abort(Exception):
    pass


class _Found(Exception):
    """An abnormal extremal found from an SLSQP iterate (see :func:`_optimize`)."""

    def __init__(self, bb: BangBang):
        super().__init__("abnormal extremal")
        self.bb = bb


def _order_rows(bb: BangBang) -> np.ndarray:
    """G with G z >= 0 ⇔ 0 <= τ_1 <= ... <= τ_k <= tf for every control."""
    nz = bb.n_switches + 1
    rows, k = [], 0
    for sw in bb.switches:
        prev = None
        for j in [*range(k, k + len(sw)), nz - 1]:
            r = np.zeros(nz)
            r[j] = 1.0
            if prev is not None:
                r[prev] = -1.0
            rows.append(r)
            prev = j
        k += len(sw)
    return np.array(rows)


def _optimize(fit: _Fit, bb: BangBang) -> NewtonResult:
    """SLSQP on (switch times, tf) with exact constraint Jacobians."""
    from scipy.optimize import minimize  # (imported here: off the common path)

    t = fit.tune
    cache: dict = {}

    def evaluate(z):
        key = z.tobytes()
        if key not in cache:
            try:
                c, S = fit.miss(bb.with_z(z), t.slsqp_rtol)
            except Sticking as exc:
                raise _Abort(str(exc)) from None
            cache.clear()
            cache[key] = (c, S)
        return cache[key]

    G = _order_rows(bb)
    last: deque = deque(maxlen=2)                        # tf of the last two iterates
    tried, count = [t.abnormal_trigger], [0]

    def callback(z):
        last.append(float(z[-1]))
        count[0] += 1
        # SLSQP creeps towards an abnormal extremal (no KKT point: ν grows without bound);
        # close to one, its own system finishes it (each time S is 10× closer to rank-deficient)
        c, S = evaluate(z)
        sv = np.linalg.svd(S, compute_uv=False)
        ratio = sv[-1] / sv[0] if sv.size and sv[0] > 0 else 1.0
        if ratio < tried[0] and np.linalg.norm(c) < t.abnormal_near * fit.x_scale:
            tried[0] = ratio / 10
            got = _abnormal(fit, bb.with_z(z))
            if got is not None and got[0].tf <= z[-1] * (1 + t.abnormal_gap):   # not behind SLSQP
                raise _Found(got[0])
    cons = [{"type": "eq", "fun": lambda z: evaluate(z)[0], "jac": lambda z: evaluate(z)[1]},
            {"type": "ineq", "fun": lambda z: G @ z, "jac": lambda z: G}]
    obj_grad = np.zeros(bb.n_switches + 1)
    obj_grad[-1] = 1.0
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            res = minimize(lambda z: z[-1], bb.z(), jac=lambda z: obj_grad, method="SLSQP",
                           constraints=cons, options={"maxiter": t.slsqp_maxiter, "ftol": t.slsqp_ftol},
                           callback=callback)
    except _Found as found:
        return NewtonResult(found.bb, "", count[0])
    except _Abort as exc:
        return NewtonResult(None, str(exc), 0)
    except (RuntimeError, ValueError, np.linalg.LinAlgError) as exc:
        return NewtonResult(None, f"finish failed: {exc}", 0)
    if not np.all(np.isfinite(res.x)) or res.x[-1] <= 0:
        return NewtonResult(None, f"finish diverged ({res.message})", int(res.nit))
    note = ""
    # the iteration limit with tf still moving (far above round-off: 1e-12·tf; an iterate
    # that has converged stays put and only ftol = 1e-15 is unmet)
    if res.status == 9 and len(last) == 2 and abs(last[1] - last[0]) > 1e-12 * abs(last[1]):
        note = (f"SLSQP stopped at its iteration limit (finish.slsqp_maxiter = {t.slsqp_maxiter}) "
                f"with tf still moving by {abs(last[1] - last[0]):.1e} per iteration: tf is not refined "
                f"to round-off (slow convergence, e.g. a terminal condition whose gradient vanishes "
                f"at the target)")
    return NewtonResult(bb.with_z(res.x), "", int(res.nit), note=note)


# ---- feasibility at a fixed tf (multistart seeds) -----------------------------------------


def feasible_at(problem: Problem, flow: Flow, bb: BangBang, tune: FinishTuning = DEFAULT.finish):
    """Switch times that reach x_f at the fixed tf = bb.tf (bounded least squares).

    The multistart's first stage: from a random structure, find a feasible
    point before :func:`solve_bang_bang` lowers tf.  A blow-up of the state
    counts as a large residual.  Returns (BangBang, miss).
    """
    from scipy.optimize import least_squares  # (imported here: off the common path)

    fit = replace(_Fit.of(problem, flow, tune, guard=tune.end_guard),
                  tune=replace(tune, atol_ratio=tune.feasible_atol_ratio))
    T = bb.tf
    last: dict = {}

    def split(tau):
        out, k = [], 0
        for sw in bb.switches:
            out.append(np.sort(tau[k:k + len(sw)]))
            k += len(sw)
        return out

    def resid(tau):
        try:
            c, S = fit.miss(BangBang(values=bb.values, switches=split(tau), tf=T), tune.feasible_rtol)
        except (RuntimeError, Sticking):
            last["S"] = None
            return np.full(len(fit.fixed), fit.x_max)
        last["S"] = S[:, :-1]
        return c

    def jac(tau):
        resid(tau)
        S = last.get("S")
        return S if S is not None else np.zeros((len(fit.fixed), len(tau)))

    tau0 = np.concatenate(bb.switches)
    if tau0.size == 0:
        return bb, float(np.linalg.norm(resid(tau0)))
    eps, lsq = tune.feasible_margin, tune.feasible_lsq_tol
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        res = least_squares(resid, np.clip(tau0, eps, T - eps), jac=jac, bounds=(0.0, T), method="trf",
                            xtol=lsq, ftol=lsq, gtol=lsq, max_nfev=tune.feasible_nfev)
    return BangBang(values=bb.values, switches=split(res.x), tf=T), float(np.linalg.norm(res.fun))
