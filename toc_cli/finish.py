"""Exact bang-bang finish: switch times and tf solved on the original dynamics.

The loop of Fig. 1 stops at a tf that is only as good as its collocation
tolerance, with a smoothed control.  Here the switching structure is read
from the loop's solution (the sign of each control's arc and approximate
switch times), and the bang-bang problem itself is solved:

    minimize tf  over  z = (switch times, tf)   s.t.  x(tf; z) = x_f,

by SLSQP with exact sensitivities (``flow.integrate_arcs``), then a Newton
polish of the terminal condition.  Arcs whose length goes to zero are
removed and the problem refitted.

Its KKT conditions are Pontryagin's: with multiplier ν, p(t) = Φ(tf, t)ᵀν
solves ṗ = −f_xᵀp with p(tf) = ν, ν·∂x(tf)/∂τ_k = 0 says the switching
function p·(f(u⁻) − f(u⁺)) vanishes at each switch, and ν·∂x(tf)/∂tf = −1 is
H(tf) = 1 + pᵀf = 0.  :func:`check_necessary` recomputes p and reports how
well H is constant, σ changes sign at the switches, and u minimizes H.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from .flow import Diverged, Flow, Sticking, integrate_arcs
from .problem import Problem

#: Fraction of the range from a bound within which a control counts as at the bound.
AT_BOUND = 0.05
#: Largest fraction of tf a control may spend away from its bounds to count as bang-bang.
MAX_INTERIOR = 0.1


@dataclass
class BangBang:
    """Bang-bang control: per control, arc values (k_i + 1) and switch times (k_i)."""

    values: list[np.ndarray]
    switches: list[np.ndarray]
    tf: float

    def z(self) -> np.ndarray:
        return np.concatenate([*self.switches, [self.tf]])

    def with_z(self, z) -> "BangBang":
        out, k = [], 0
        for sw in self.switches:
            out.append(np.asarray(z[k:k + len(sw)], float))
            k += len(sw)
        return BangBang(values=[v.copy() for v in self.values], switches=out, tf=float(z[-1]))

    @property
    def n_switches(self) -> int:
        return sum(len(s) for s in self.switches)

    def signs(self, problem: Problem) -> list[str]:
        out = []
        for (lo, hi), v in zip(problem.bounds, self.values):
            out.append("".join("+" if abs(val - hi) < abs(val - lo) else "-" for val in v))
        return out


@dataclass
class FinishResult:
    ok: bool
    reason: str
    bb: BangBang | None = None
    terminal_miss: float = float("nan")
    iterations: int = 0
    removed_arcs: int = 0
    necessary: dict = field(default_factory=dict)


def read_structure(problem: Problem, t: np.ndarray, u: np.ndarray, tf: float,
                   max_interior: float = MAX_INTERIOR):
    """Arc signs and switch times of a near-bang-bang control sampled on t.

    A control counts as bang-bang when it is away from its bounds for at most
    ``max_interior`` of tf.  Returns (BangBang, None) or (None, reason).
    """
    values, switches = [], []
    for i, (lo, hi) in enumerate(problem.bounds):
        ui = u[i]
        mid, span = (lo + hi) / 2, hi - lo
        inside = (ui > lo + AT_BOUND * span) & (ui < hi - AT_BOUND * span)
        frac = float(np.trapezoid(inside.astype(float), t) / tf)
        if frac > max_interior:
            return None, (f"control {problem.controls[i]} is away from its bounds for {100 * frac:.0f}% "
                          f"of tf (not bang-bang; singular arc?)")
        upper = ui > mid
        cross = np.flatnonzero(upper[1:] != upper[:-1])
        sw = []
        for k in cross:
            # linear interpolation of the crossing of the midpoint
            a, b = ui[k] - mid, ui[k + 1] - mid
            w = a / (a - b) if a != b else 0.5
            sw.append(t[k] + w * (t[k + 1] - t[k]))
        vals = [hi if upper[0] else lo]
        for _ in sw:
            vals.append(lo if vals[-1] == hi else hi)
        values.append(np.array(vals, float))
        switches.append(np.array(sw, float))
    return BangBang(values=values, switches=switches, tf=float(tf)), None


#: An excursion of a control from its bound that reaches this fraction of the way to
#: the midpoint without crossing it is read as a short opposite arc being born.
BUMP = 0.5


def with_bumps(problem: Problem, t: np.ndarray, u: np.ndarray, bb: BangBang):
    """``bb`` with a short opposite arc inserted at every bump of the control.

    As tf falls, a short arc of the opposite bound appears as an excursion of
    the saturated control away from its bound that has not yet crossed the
    midpoint (the F-8's + - + - + - structure looks like + - + - at first).
    The arc spans the part of the excursion beyond half its height.  Returns
    None when there is no such bump.
    """
    values = [list(v) for v in bb.values]
    switches = [list(s) for s in bb.switches]
    found = False
    for i, (lo, hi) in enumerate(problem.bounds):
        mid, span = (lo + hi) / 2, hi - lo
        ui = u[i]
        upper = ui > mid
        bound = np.where(upper, hi, lo)
        depth = np.abs(ui - bound) / (span / 2)          # 0 at the bound, 1 at the midpoint
        away = depth > AT_BOUND * 2
        edges = np.flatnonzero(np.diff(np.r_[0, away.astype(int), 0]))
        for a, b in zip(edges[::2], edges[1::2]):          # excursions [a, b)
            if a == 0 or b == len(t) or np.any(upper[a:b] != upper[a]):
                continue                                    # at an end, or crosses the midpoint
            k = a + int(np.argmax(depth[a:b]))
            if depth[k] < BUMP:
                continue
            half = np.flatnonzero(depth[a:b] > depth[k] / 2) + a
            t1, t2 = float(t[half[0]]), float(t[half[-1]])
            if not t2 > t1:
                continue
            arc = int(np.searchsorted(switches[i], t1))
            v = values[i][arc]
            values[i][arc:arc + 1] = [v, lo if v == hi else hi, v]
            switches[i][arc:arc] = [t1, t2]
            found = True
    return _from_lists(values, switches, bb.tf) if found else None


def _from_lists(values, switches, tf) -> BangBang:
    return BangBang(values=[np.array(v, float) for v in values],
                    switches=[np.array(s, float) for s in switches], tf=float(tf))


def _drop_arc(values: list, sw: list, k: int) -> None:
    """Remove arc k in place: an end arc with its switch, an interior one with both (its
    neighbours, which have the same value, merge)."""
    if k == 0:
        values.pop(0)
        sw.pop(0)
    elif k == len(sw):
        values.pop()
        sw.pop()
    else:
        values.pop(k)
        values.pop(k)
        sw.pop(k - 1)
        sw.pop(k - 1)


def _remove_short_arcs(bb: BangBang, min_len: float) -> tuple[BangBang, int]:
    """Merge arcs shorter than min_len (interior ones vanish with both switches)."""
    removed = 0
    values, switches = [], []
    for v, sw in zip(bb.values, bb.switches):
        v, sw = list(v), list(sw)
        while sw:
            lens = np.diff([0.0, *sw, bb.tf])
            k = int(np.argmin(lens))
            if lens[k] >= min_len:
                break
            removed += 1
            _drop_arc(v, sw, k)
        values.append(v)
        switches.append(sw)
    return _from_lists(values, switches, bb.tf), removed


def _without_arc(bb: BangBang, j: int, k: int) -> BangBang:
    values = [list(v) for v in bb.values]
    switches = [list(s) for s in bb.switches]
    _drop_arc(values[j], switches[j], k)
    return _from_lists(values, switches, bb.tf)


def _short_arcs(bb: BangBang, rel: float) -> list[tuple[float, int, int]]:
    """(length, control, arc) of every arc shorter than rel·tf, shortest first."""
    out = []
    for j, sw in enumerate(bb.switches):
        if len(sw):
            lens = np.diff([0.0, *sw, bb.tf])
            out += [(float(L), j, k) for k, L in enumerate(lens) if L < rel * bb.tf]
    return sorted(out)


#: The finish treats an iterate whose tf exceeds this multiple of its start's tf as diverged.
TF_HORIZON = 10.0

#: Events of sign arguments that vanish at the target are not applied in this last
#: fraction of tf during the finish's iterations (see :func:`toc_cli.flow.integrate_arcs`).
END_GUARD = 0.03

#: The KKT Newton accepts a full step that raises its merit by up to this factor
#: (never two such steps in a row).
NONMONOTONE = 3.0

#: The KKT Newton gives up after this many steps in a row damped to λ <= STALL_LAMBDA
#: (far from a solution of this structure: SLSQP, or the caller, takes over).
STALL_STEPS = 2
STALL_LAMBDA = 0.125

#: Arcs shorter than this fraction of tf are tried removed after convergence.
DEGENERATE_ARC = 1e-3


def solve_bang_bang(problem: Problem, bb: BangBang, flow: Flow | None = None, *, tol: float = 1e-10,
                    max_refits: int = 6, slsqp: bool = True, max_newton: int = 20,
                    end_guard: float = END_GUARD, tf_cap: float = np.inf, restore_miss: float = np.inf,
                    rtol: float = 1e-12) -> FinishResult:
    """Minimize tf over the switch times of a fixed structure (see module doc).

    Restoration steps onto x(tf) = x_f, then the KKT Newton; SLSQP (slower,
    more robust) when Newton stalls and ``slsqp`` is set.

    ``end_guard``: see :func:`toc_cli.flow.integrate_arcs` (only sign
    arguments that vanish at the target are guarded).  ``tf_cap``: give up at
    once when the restoration needs a tf above it (the structure is then most
    likely wrong); ``restore_miss``: likewise when the restoration leaves a
    terminal miss above ``restore_miss``·(1 + max|x0|, |xf|).  ``rtol``: the
    integration tolerance of the last iterations (looser ones are used while
    far off).
    An iterate with tf above TF_HORIZON times the start's tf counts as
    diverged (it would only integrate for long).
    """
    flow = flow or Flow(problem)
    old = flow.tf_limit
    flow.tf_limit = min(old, TF_HORIZON * bb.tf)
    try:
        return _solve_bang_bang(problem, bb, flow, tol, max_refits, slsqp, max_newton, end_guard,
                                tf_cap, restore_miss, rtol)
    finally:
        flow.tf_limit = old


def _solve_bang_bang(problem, bb, flow, tol, max_refits, slsqp, max_newton, end_guard, tf_cap,
                     restore_miss, rtol) -> FinishResult:
    fixed = list(problem.fixed)
    xf = np.array([problem.final[i] for i in fixed])
    x0 = np.asarray(problem.initial, float)
    removed = 0
    total_it = 0
    # restoration: a few minimum-norm steps onto x(tf; z) = x_f (loose integration)
    # before the KKT Newton, whose full steps are often damped from an infeasible start
    rb, rmiss = _restore(flow, x0, xf, fixed, bb, guard=end_guard)
    if rb is not None:
        if rb.tf > tf_cap:
            return FinishResult(ok=False, reason=f"this structure needs tf = {rb.tf:.6g} to reach the "
                                f"target, above {tf_cap:.6g}", bb=rb, terminal_miss=rmiss)
        if rmiss > restore_miss * _x_scale(flow):
            return FinishResult(ok=False, reason=f"this structure does not reach the target near "
                                f"tf = {rb.tf:.6g} (miss {rmiss:.1e} after the restoration)",
                                bb=rb, terminal_miss=rmiss)
        bb = rb
    for _ in range(max_refits):
        res = _kkt_newton(flow, x0, xf, fixed, bb, tol, max_iter=max_newton, guard=end_guard, rtol=rtol)
        if res[0] is None and len(res) > 3 and res[3] is not None:
            # Newton got close but ran out of iterations: a fresh start from there
            # (new Hessian) usually ends it in a few steps; if it stalls (e.g.
            # friction events limit its accuracy), SLSQP from there
            near = res[3]
            res = _kkt_newton(flow, x0, xf, fixed, near, tol, max_iter=max_newton, guard=end_guard,
                              rtol=rtol)
            if res[0] is None:
                res = _optimize(flow, x0, xf, fixed, near, guard=end_guard)
        elif res[0] is None and slsqp:
            res = _optimize(flow, x0, xf, fixed, bb, guard=end_guard)
        total_it += res[2]
        if res[0] is None:
            return FinishResult(ok=False, reason=res[1], iterations=total_it, removed_arcs=removed)
        bb = res[0]
        bb2, r = _remove_short_arcs(bb, 1e-7 * bb.tf)
        if r == 0:
            break
        removed += r
        bb = bb2
    bb, miss = _polish(flow, x0, xf, fixed, bb, tol, guard=end_guard, rtol=rtol)
    if not np.isfinite(miss) or miss > tol * 100:
        return FinishResult(ok=False, reason=f"terminal condition not met (miss {miss:.1e})",
                            bb=bb, terminal_miss=miss, iterations=total_it, removed_arcs=removed)
    # Degenerate optimum: an arc whose length tends to zero stalls Newton at a
    # small but finite length (tf is then off by about that length).  Try
    # each short arc removed; keep the fewer-arc solution when it is feasible
    # and not slower.
    improved = True
    while improved:
        improved = False
        for _, j, k in _short_arcs(bb, DEGENERATE_ARC):
            cand = _without_arc(bb, j, k)
            res = _kkt_newton(flow, x0, xf, fixed, cand, tol, max_iter=max_newton, guard=end_guard, rtol=rtol)
            total_it += res[2]
            if res[0] is None:
                continue
            cb, cmiss = _polish(flow, x0, xf, fixed, res[0], tol, guard=end_guard, rtol=rtol)
            if np.isfinite(cmiss) and cmiss <= tol * 100 and cb.tf <= bb.tf * (1 + 1e-12):
                bb, miss, removed, improved = cb, cmiss, removed + 1, True
                break
    if any(np.any(np.diff(np.r_[0.0, sw, bb.tf]) < -1e-12) for sw in bb.switches):
        return FinishResult(ok=False, reason="switch times out of order", bb=bb, terminal_miss=miss,
                            iterations=total_it, removed_arcs=removed)
    if end_guard and flow.ns and flow.target_zero.any():
        # the guard must not have skipped a genuine crossing before tf
        try:
            xe, _ = _terminal(flow, x0, bb, fixed, sens=False)
            true_miss = float(np.linalg.norm(xe - xf))
        except (Sticking, RuntimeError):
            true_miss = np.inf
        if not true_miss <= tol * 100:
            return FinishResult(ok=False, reason=f"with every friction event applied the control misses "
                                f"the target by {true_miss:.1e} (the end guard skipped a crossing)",
                                bb=bb, terminal_miss=true_miss, iterations=total_it, removed_arcs=removed)
    return FinishResult(ok=True, reason="", bb=bb, terminal_miss=miss, iterations=total_it,
                        removed_arcs=removed)


def _x_scale(flow) -> float:
    return 1.0 + flow.problem.boundary_max


def _x_max(flow) -> float:
    return 1e3 * max(flow.problem.boundary_max, 1.0)


def _terminal(flow, x0, bb, fixed, sens=True, rtol=1e-12, atol=1e-13, guard=0.0):
    if not bb.tf <= flow.tf_limit:
        raise Diverged(f"tf = {bb.tf:.6g} is beyond {flow.tf_limit:.6g}")
    x, S, _ = integrate_arcs(flow, x0, bb.values, bb.switches, bb.tf, sens=sens, rtol=rtol, atol=atol,
                             x_max=_x_max(flow), end_guard=guard)
    return x[fixed], (S[fixed] if sens else None)


def feasible_at(problem: Problem, flow: Flow, bb: BangBang, rtol: float = 1e-9):
    """Switch times that reach x_f at the fixed tf = bb.tf (bounded least squares).

    The multistart's first stage: from a random structure, find a feasible
    point before :func:`solve_bang_bang` lowers tf.  A blow-up of the state
    counts as a large residual.  Returns (BangBang, miss).
    """
    from scipy.optimize import least_squares

    fixed = list(problem.fixed)
    xf = np.array([problem.final[i] for i in fixed])
    x0 = np.asarray(problem.initial, float)
    T = bb.tf
    big = _x_max(flow)
    last: dict = {}

    def split(tau):
        out, k = [], 0
        for sw in bb.switches:
            out.append(np.sort(tau[k:k + len(sw)]))
            k += len(sw)
        return out

    def resid(tau):
        b = BangBang(values=bb.values, switches=split(tau), tf=T)
        try:
            xe, S = _terminal(flow, x0, b, fixed, rtol=rtol, atol=rtol * 1e-2, guard=END_GUARD)
        except (RuntimeError, Sticking):
            last["S"] = None
            return np.full(len(fixed), big)
        last["S"] = S[:, :-1]
        return xe - xf

    def jac(tau):
        r = resid(tau)
        del r
        S = last.get("S")
        return S if S is not None else np.zeros((len(fixed), len(tau)))

    tau0 = np.concatenate(bb.switches)
    if tau0.size == 0:
        r = resid(tau0)
        return bb, float(np.linalg.norm(r))
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        res = least_squares(resid, np.clip(tau0, 1e-9, T - 1e-9), jac=jac, bounds=(0.0, T),
                            method="trf", xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=40)
    out = BangBang(values=bb.values, switches=split(res.x), tf=T)
    return out, float(np.linalg.norm(res.fun))


def _optimize(flow, x0, xf, fixed, bb, guard=0.0):
    """SLSQP on (switch times, tf) with exact constraint Jacobians."""
    nz = bb.n_switches + 1
    cache: dict = {}

    def evaluate(z):
        key = z.tobytes()
        if key not in cache:
            b = bb.with_z(z)
            try:
                xe, S = _terminal(flow, x0, b, fixed, guard=guard)
            except Sticking as exc:
                raise _Abort(str(exc)) from None
            cache.clear()
            cache[key] = (xe - xf, S)
        return cache[key]

    # ordering: 0 <= tau_1 <= ... <= tau_k <= tf, per control
    rows = []
    k = 0
    for sw in bb.switches:
        prev = None
        for j in range(len(sw)):
            r = np.zeros(nz)
            r[k + j] = 1.0
            if prev is not None:
                r[prev] = -1.0
            rows.append(r)
            prev = k + j
        r = np.zeros(nz)
        r[-1] = 1.0
        if prev is not None:
            r[prev] = -1.0
        rows.append(r)
        k += len(sw)
    G = np.array(rows)
    cons = [{"type": "eq", "fun": lambda z: evaluate(z)[0], "jac": lambda z: evaluate(z)[1]},
            {"type": "ineq", "fun": lambda z: G @ z, "jac": lambda z: G}]
    obj_grad = np.zeros(nz)
    obj_grad[-1] = 1.0
    z0 = bb.z()
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            res = minimize(lambda z: z[-1], z0, jac=lambda z: obj_grad, method="SLSQP",
                           constraints=cons, options={"maxiter": 200, "ftol": 1e-15})
    except _Abort as exc:
        return None, str(exc), 0
    except (RuntimeError, ValueError, np.linalg.LinAlgError) as exc:
        return None, f"finish failed: {exc}", 0
    if not np.all(np.isfinite(res.x)) or res.x[-1] <= 0:
        return None, f"finish diverged ({res.message})", int(res.nit)
    return bb.with_z(res.x), "", int(res.nit)


class _Abort(Exception):
    pass


def _kkt_newton(flow, x0, xf, fixed, bb, tol, max_iter=20, guard=0.0, rtol=1e-12):
    """Newton's method on the KKT system of min tf s.t. x(tf; z) = x_f.

    Unknowns (z, ν); equations e_tf + S(z)ᵀν = 0 and x(tf; z) − x_f = 0.
    S is exact (sensitivities); the Hessian of νᵀx(tf; z) is taken by
    forward differences of S, then updated by SR1 after every full step
    (a damped step calls for a fresh one).  The merit is |c| + |g|; a full
    step may raise it by up to NONMONOTONE, never twice in a row.  Returns
    (None, reason, it[, near]) if it stalls (STALL_STEPS heavily damped steps)
    or runs out of iterations; ``near`` is the last iterate when it is close.
    The integration tolerance tightens from 1e-8 to ``rtol`` as it converges.
    """
    nz = bb.n_switches + 1
    nc = len(fixed)
    z = bb.z()
    e = np.zeros(nz)
    e[-1] = 1.0
    def rt_for(merit):
        # loose integration while far from the solution, tight at the end
        return max(rtol, 1e-8 if merit > 1e-3 else (1e-10 if merit > 1e-6 else 1e-12))

    def term(zz, rt):
        return _terminal(flow, x0, bb.with_z(zz), fixed, rtol=rt, atol=rt * 0.1, guard=guard)

    try:
        rt = 1e-8
        c, S = term(z, rt)
        c = c - xf
        nu = np.linalg.lstsq(S.T, -e, rcond=None)[0]
        Hl = None
        uphill_ok = True
        stalled = 0
        for it in range(1, max_iter + 1):
            g = e + S.T @ nu
            want = rt_for(np.linalg.norm(c) + np.linalg.norm(g))
            if want < rt:
                rt = want
                c, S = term(z, rt)
                c = c - xf
                g = e + S.T @ nu
            if Hl is None:
                # Hessian of νᵀx(tf; z) by forward differences of S
                h = max(1e-7, np.sqrt(rt) * 1e-1) * max(1.0, bb.tf)
                Hl = np.zeros((nz, nz))
                for k in range(nz):
                    zk = z.copy()
                    zk[k] += h
                    _, Sk = term(zk, rt)
                    Hl[:, k] = (Sk - S).T @ nu / h
                Hl = (Hl + Hl.T) / 2
            K = np.block([[Hl, S.T], [S, np.zeros((nc, nc))]])
            step = np.linalg.lstsq(K, -np.concatenate([g, c]), rcond=None)[0]
            dz, dnu = step[:nz], step[nz:]
            # damp steps that reorder switches, flip tf or make the state blow up
            merit = np.linalg.norm(c) + np.linalg.norm(g)
            # a full step may raise the merit a little, but not twice in a row (a
            # strictly monotone merit often damps Newton's steps far too much)
            slack = NONMONOTONE if uphill_ok else 1.0
            lam = 1.0
            while True:
                zt = z + lam * dz
                if _ordered(bb, zt):
                    try:
                        ct, St = term(zt, rt)
                        nut = nu + lam * dnu
                        mt = np.linalg.norm(ct - xf) + np.linalg.norm(e + St.T @ nut)
                        if mt < merit * (slack if lam == 1.0 else 1.0) or lam < 0.05:
                            break
                    except (Diverged, Sticking):
                        pass
                lam /= 2
                if lam < 1e-3:
                    raise RuntimeError("no admissible Newton step")
            if lam < 1.0:
                Hl = None                   # a damped step: take a fresh Hessian next time
            else:
                # symmetric rank-one update from the change of the Lagrangian's gradient
                s_ = zt - z
                r_ = (St - S).T @ nut - Hl @ s_
                if abs(r_ @ s_) > 1e-8 * np.linalg.norm(r_) * np.linalg.norm(s_):
                    Hl = Hl + np.outer(r_, r_) / (r_ @ s_)
            uphill_ok = mt < merit
            stalled = stalled + 1 if lam <= STALL_LAMBDA else 0
            if stalled >= STALL_STEPS:
                raise RuntimeError(f"{stalled} heavily damped steps in a row (stalled)")
            z, nu = zt, nut
            c, S = ct - xf, St
            g = e + S.T @ nu
            if (rt <= rtol and np.linalg.norm(c) < tol * 1e-2 and np.linalg.norm(g) < tol * 10
                    and np.max(np.abs(dz)) < tol * 0.1 * max(1.0, z[-1])):
                return bb.with_z(z), "", it
        if np.linalg.norm(c) < 1e-8 and np.linalg.norm(g) < 1e-6:
            return bb.with_z(z), "", max_iter      # the polish tightens the terminal condition
        near = np.linalg.norm(c) < 1e-4 and np.linalg.norm(g) < 1e-2
        return (None, f"KKT Newton did not converge (|c| = {np.linalg.norm(c):.1e}, "
                      f"|g| = {np.linalg.norm(g):.1e})", max_iter, bb.with_z(z) if near else None)
    except (Sticking, RuntimeError, np.linalg.LinAlgError) as exc:
        return None, f"KKT Newton failed: {exc}", 0


def _ordered(bb, z):
    k = 0
    for sw in bb.switches:
        seg = np.r_[0.0, z[k:k + len(sw)], z[-1]]
        if np.any(np.diff(seg) < 0):
            return False
        k += len(sw)
    return z[-1] > 0


def _restore(flow, x0, xf, fixed, bb, iters=4, guard=0.0, rtol=1e-8, max_step=0.1):
    """Safeguarded minimum-norm Newton steps towards x(tf; z) = x_f (loose integration).

    A step changes no time by more than ``max_step``·tf and goes at most 90% of
    the way to reordering the switches (it is scaled down otherwise); a step
    whose end cannot be integrated ends the restoration.  The miss may rise on
    the way (the steps are not damped: where they lead says whether the
    structure can reach the target near this tf).  Returns (BangBang, miss),
    or (None, inf) when not even the start can be evaluated.
    """
    z = bb.z()

    def miss_at(zz):
        c, S = _terminal(flow, x0, bb.with_z(zz), fixed, guard=guard, rtol=rtol, atol=rtol * 0.1)
        return c - xf, S

    try:
        c, S = miss_at(z)
    except (Sticking, RuntimeError):
        return None, np.inf
    miss = float(np.linalg.norm(c))
    for _ in range(iters):
        if miss < 1e-8:
            break
        dz = np.linalg.lstsq(S, -c, rcond=None)[0]
        big = np.max(np.abs(dz)) / (max_step * z[-1])
        dz = dz / big if big > 1 else dz
        zt = z + _to_boundary(bb, z, dz) * dz
        if not _ordered(bb, zt):
            break
        try:
            ct, St = miss_at(zt)
        except (Sticking, RuntimeError):
            break
        z, c, S, miss = zt, ct, St, float(np.linalg.norm(ct))
    return bb.with_z(z), miss


def _to_boundary(bb, z, dz, frac=0.9) -> float:
    """Largest step length <= 1 along dz that keeps ``frac`` of every arc length."""
    a, k = 1.0, 0
    for sw in bb.switches:
        idx = list(range(k, k + len(sw)))
        zs = np.r_[0.0, z[idx], z[-1]]
        ds = np.r_[0.0, dz[idx], dz[-1]]
        gap, dgap = np.diff(zs), np.diff(ds)
        shrink = dgap < 0
        if np.any(shrink):
            a = min(a, float(np.min(frac * gap[shrink] / -dgap[shrink])))
        k += len(sw)
    return max(a, 0.0)


def _polish(flow, x0, xf, fixed, bb, tol, iters=8, guard=0.0, rtol=1e-12):
    """Minimum-norm Newton steps on x(tf; z) = x_f."""
    z = bb.z()
    miss = np.inf
    for _ in range(iters):
        try:
            c, S = _terminal(flow, x0, bb.with_z(z), fixed, guard=guard, rtol=rtol, atol=rtol * 0.1)
        except (Sticking, RuntimeError):
            return bb.with_z(z), np.inf
        c = c - xf
        miss = float(np.linalg.norm(c))
        if miss < tol * 1e-2:
            break
        dz = np.linalg.lstsq(S, -c, rcond=None)[0]
        z = z + dz
    return bb.with_z(z), miss


def multipliers(problem: Problem, flow: Flow, bb: BangBang, S=None) -> np.ndarray:
    """ν from the KKT condition Sᵀν = −e_tf (least squares); ``S`` = ∂x(tf)/∂z of the
    fixed states when the caller already has it."""
    fixed = list(problem.fixed)
    if S is None:
        _, S = _terminal(flow, np.asarray(problem.initial, float), bb, fixed)
    e = np.zeros(S.shape[1])
    e[-1] = -1.0
    return np.linalg.lstsq(S.T, e, rcond=None)[0]


def costate_trajectory(problem: Problem, flow: Flow, bb: BangBang, nu: np.ndarray, num: int = 2001,
                       jumps: bool = True, signs_out: list | None = None, segs=None):
    """States and costates on a grid: p(tf) = ν (fixed states), 0 (free); ṗ = −f_xᵀp backward.

    The sweep goes backward over the pieces of the forward solution on which
    both the control and the signs s_j = sign(g_j(x)) are constant.  Where a
    sign flips (a friction event, g_j(x) = 0) the costate jumps,

        p⁻ = p⁺ + ∇g_j · p⁺ᵀ(f⁺ − f⁻) / (∇g_jᵀ f⁻),

    the adjoint of the saltation matrix of the sensitivities, which keeps H
    continuous; at a control switch p is continuous.  ``jumps=False`` omits
    the jumps (a diagnostic: H is then not constant across events).
    ``signs_out``, a list, receives the signs s_j on the grid (those of the
    piece each point lies on; sign(g_j(x)) is ambiguous where g_j = 0).
    ``segs``: the pieces of the forward run that gave ν (see check_necessary).
    """
    from scipy.integrate import solve_ivp

    n = problem.n
    x0 = np.asarray(problem.initial, float)
    if segs is None:
        _, _, segs = integrate_arcs(flow, x0, bb.values, bb.switches, bb.tf, dense=True)
    pT = np.zeros(n)
    pT[list(problem.fixed)] = nu
    piece = {"u": None, "s": None}                        # constant on the piece being swept

    def rhs(t, y):
        fv, J = flow.f_fx(y[:n], piece["u"], piece["s"])
        return np.concatenate([fv, -J.T @ y[n:]])

    t_all = np.linspace(0.0, bb.tf, num)
    Y = np.full((2 * n, num), np.nan)
    signs = np.zeros((flow.ns, num))
    p = pT.copy()
    pieces = segs                 # zero-length pieces carry sign changes (an event at tf)
    for k in range(len(pieces) - 1, -1, -1):
        sg = pieces[k]
        a, b = float(sg.t[-1]), float(sg.t[0])
        if a <= b:
            if k > 0 and flow.ns and jumps:
                p = _jump(flow, pieces[k - 1], sg, p)
            continue
        piece["u"], piece["s"] = sg.u, sg.s
        y = np.concatenate([sg.x[:, -1], p])          # the forward x at the piece's end
        mask = (t_all <= a) & (t_all >= b) & np.isnan(Y[0])
        te = t_all[mask][::-1]
        idx = np.flatnonzero(mask)[::-1]
        sol = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-12, atol=1e-13,
                        t_eval=np.r_[te, b] if (te.size == 0 or te[-1] != b) else te)
        if te.size:
            Y[:, idx] = sol.y[:, : te.size]
            signs[:, idx] = sg.s[:, None]
        p = sol.y[n:, -1]
        if k > 0 and flow.ns and jumps:
            p = _jump(flow, pieces[k - 1], sg, p)
    if signs_out is not None:
        signs_out.append(signs)
    return t_all, Y[:n], Y[n:]


def _jump(flow, prev, nxt, p):
    """Costate just before the boundary of two pieces from the one just after it."""
    for j in np.flatnonzero(prev.s != nxt.s):           # a friction event between the pieces
        x = nxt.x[:, 0]
        fm = flow.f(x, prev.u, prev.s)
        fp = flow.f(x, nxt.u, nxt.s)
        dg = flow.dg(j, x)
        p = p + dg * (p @ (fp - fm)) / (dg @ fm)
    return p


def check_necessary(problem: Problem, flow: Flow, bb: BangBang) -> dict:
    """PMP checks of a finished bang-bang solution (time-optimal H = 1 + pᵀf).

    Returns hamiltonian_spread (max − min of H over t), the switching
    function at each switch relative to its range (should be ~0), the
    fraction of time where some control does not minimize H over its box,
    and whether the structure is consistent.
    """
    from .flow import control_at

    # ν and the pieces from ONE forward run: where a velocity reaches zero exactly
    # at tf, two runs may disagree on whether that last event happens
    _, S, segs = integrate_arcs(flow, np.asarray(problem.initial, float), bb.values, bb.switches,
                                bb.tf, sens=True, dense=True, x_max=_x_max(flow))
    nu = multipliers(problem, flow, bb, S=S[list(problem.fixed)])
    box: list = []
    t, x, p = costate_trajectory(problem, flow, bb, nu, signs_out=box, segs=segs)
    n_t = t.size
    U = np.array([control_at(bb.values, bb.switches, tk) for tk in t]).T      # (m, N)
    Sg = box[0]
    H = 1.0 + np.einsum("iN,iN->N", p, flow.f_vec(x, U, Sg))
    sig = np.zeros((problem.m, n_t))
    wrong = np.zeros(n_t, bool)
    for i, (lo, hi) in enumerate(problem.bounds):
        Ua, Ub = U.copy(), U.copy()
        Ua[i], Ub[i] = hi, lo
        sig[i] = np.einsum("iN,iN->N", p, flow.f_vec(x, Ua, Sg) - flow.f_vec(x, Ub, Sg))
        for v in np.linspace(lo, hi, 21):
            Uv = U.copy()
            Uv[i] = v
            Hv = 1.0 + np.einsum("iN,iN->N", p, flow.f_vec(x, Uv, Sg))
            wrong |= Hv < H - 1e-6 * (1 + np.abs(H))
    # away from the switches, a wrong minimizer means an inconsistent structure
    near = np.zeros(n_t, bool)
    for sw in bb.switches:
        for ts in sw:
            near |= np.abs(t - ts) < 2e-3 * bb.tf
    sigma_at_switch = []
    for i, sw in enumerate(bb.switches):
        scale = max(float(np.max(np.abs(sig[i]))), 1e-300)
        sigma_at_switch.append([float(np.interp(ts, t, sig[i]) / scale) for ts in sw])
    frac_wrong = float(np.mean(wrong & ~near))
    spread = float(np.max(H) - np.min(H))
    consistent = frac_wrong == 0.0 and all(abs(s) < 1e-3 for ss in sigma_at_switch for s in ss) \
        and spread < 1e-5
    return {"checked": True, "hamiltonian_spread": spread, "H_mean": float(np.mean(H)),
            "sigma_at_switch": sigma_at_switch, "wrong_minimizer_fraction": frac_wrong,
            "consistent": bool(consistent), "t": t, "sigma": sig, "H": H, "p": p}

