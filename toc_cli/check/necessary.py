"""Pontryagin's necessary conditions of a finished bang-bang control (time-optimal H = 1 + pᵀf).

The KKT conditions of the finish (toc_cli.finish.switching) are Pontryagin's: with
multiplier ν of x(tf) = x_f, p(t) = Φ(tf, t)ᵀν solves ṗ = −f_xᵀp (eq. 9) with
p(tf) = ν; ν·∂x(tf)/∂τ_k = 0 says the switching function σ = p·(f(u⁺) − f(u⁻))
vanishes at each switch, and ν·∂x(tf)/∂tf = −1 is H(tf) = 1 + pᵀf = 0.
:func:`check_necessary` recomputes p independently of the finish and reports
how well H is constant, σ vanishes at the switches, and u minimizes H (eq. 10).

Where the KKT system is degenerate (a switching function vanishes at an end of
an arc, or the structure has fewer switches than generic), ν is not unique:
the multipliers form the family p₀ν̂ + Nc (N: null space of Sᵀ) of the Fritz
John conditions p₀e_tf + Sᵀν = 0, p₀ ≥ 0, (p₀, ν) ≠ 0 (John 1948), Pontryagin's
λ₀ = p₀ (Pontryagin et al. 1962, ch. 1: H = p₀ + pᵀf ≡ 0, p₀ = 0 allowed: an
abnormal extremal).  When the least-norm ν fails, :func:`_family_costate`
searches that family, by linear programming, for a member that meets eq. 10.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np
from scipy.integrate import odeint

from ..arrays import sorted_union
from ..model.flow import ArcOptions, Flow, controls_on, integrate_arcs
from ..model.problem import Problem
from ..model.structure import BangBang
from ..settings import DEFAULT, VerifyTuning


@dataclass(frozen=True)
class NecessaryConditions:
    """Result of :func:`check_necessary` (``checked=False``: not computed, see ``reason``).

    Attributes
    ----------
    hamiltonian_spread : float
        max − min of H over [0, tf] (0 for an exact extremal).
    sigma_at_switch : list over controls of list of float
        σ_i at each switch of control i, relative to max |σ_i|.
    wrong_minimizer_fraction : float
        Fraction of time, away from the switches, where some control value
        would lower H (eq. 10 violated).
    t, sigma, H, p : ndarray, shapes (N,), (m, N), (N,), (n, N)
        The costate sweep.
    sigma_on_singular : list over controls of float, or None
        max |σ_i| on the control's singular arcs, relative to max |σ_i| (0 on an
        exact singular arc; None without singular arcs).
    non_unique : list of str
        Controls whose σ vanishes on all of [0, tf] (below ``non_unique_sigma``):
        they do not set tf, and any feasible choice of them is optimal.
    glc_on_singular : list over controls of float, or None
        Least generalized Legendre–Clebsch value on each control's singular arcs
        (≥ 0 needed; NaN without a law).
    failures : tuple of str
        The conditions that fail, in words (empty when consistent).
    p0 : float
        The multiplier of the cost in H = p₀ + pᵀf: 1 for a normal extremal, 0 for an
        abnormal one (its costate is then scaled to max |σ| = 1).
    interior_gradient, legendre_clebsch : float or None
        On interior arcs: max |∂H/∂u_i| (0 on an exact one) and least ∂²H/∂u_i² (≥ 0).
    """

    checked: bool
    consistent: bool = False
    reason: str = ""
    hamiltonian_spread: float = float("nan")
    H_mean: float = float("nan")
    sigma_at_switch: list | None = None
    wrong_minimizer_fraction: float = float("nan")
    t: np.ndarray | None = None
    sigma: np.ndarray | None = None
    H: np.ndarray | None = None
    p: np.ndarray | None = None
    sigma_on_singular: list | None = None
    non_unique: list | None = None
    glc_on_singular: list | None = None
    failures: tuple = ()
    p0: float = 1.0
    #: On interior arcs (toc_cli.check.interior): max |∂H/∂u_i| and least ∂²H/∂u_i²
    #: (None without interior arcs).
    interior_gradient: float | None = None
    legendre_clebsch: float | None = None

    @classmethod
    def unchecked(cls, reason: str) -> "NecessaryConditions":
        return cls(checked=False, reason=reason)

    @property
    def label(self) -> str:
        """``consistent``, ``inconsistent`` or ``not checked: <reason>`` (the summary's value)."""
        if self.checked:
            return "consistent" if self.consistent else "inconsistent"
        return f"not checked: {self.reason or 'finish off'}"

    @property
    def refuted(self) -> bool:
        """Checked and found inconsistent (an unchecked candidate is not refuted)."""
        return self.checked and not self.consistent

    @property
    def met(self) -> bool:
        """Checked and found consistent."""
        return self.checked and self.consistent


def multipliers(problem: Problem, S: np.ndarray,
                rcond: float = DEFAULT.verify.multiplier_rcond) -> np.ndarray:
    """ν from the KKT condition Sᵀν = −e_tf: the minimum-norm least-squares solution, S = ∂x(tf)/∂z
    of the fixed states.

    Singular values of S below ``rcond`` × the largest count as zero: a terminal
    condition whose gradient vanishes at the solution (q3 = 1 on |q| = 1: q3 − 1 ≈
    −q4²/2) gets no multiplier instead of one of 1e10, which would only make the
    costate sweep crawl.
    """
    e = np.zeros(S.shape[1])
    e[-1] = -1.0
    return np.linalg.lstsq(S.T, e, rcond=rcond)[0]


def costate_at_tf(problem: Problem, nu) -> np.ndarray:
    """p(tf): ν on the fixed final states, 0 on the free ones (transversality)."""
    p = np.zeros(problem.n)
    p[list(problem.fixed)] = nu
    return p


def costate_trajectory(problem: Problem, flow: Flow, segs, p_tf: np.ndarray, *, jumps: bool = True,
                       tune: VerifyTuning = DEFAULT.verify):
    """States, costates and signs on a grid of [0, tf] from p(tf) = ``p_tf`` (see
    :func:`costate_at_tf`); ṗ = −f_xᵀp backward.

    The sweep goes backward over the pieces ``segs`` of the forward solution
    (those that gave ν) on which both the control and the signs
    s_j = sign(g_j(x)) are constant.  Where a sign flips (a friction event,
    g_j(x) = 0) the costate jumps,

        p⁻ = p⁺ + ∇g_j · p⁺ᵀ(f⁺ − f⁻) / (∇g_jᵀ f⁻),

    the adjoint of the saltation matrix of the sensitivities, which keeps H
    continuous; at a control switch p is continuous.  ``jumps=False`` omits
    the jumps (a diagnostic: H is then not constant across events).  Returns
    (t, x, p, signs): signs are those of the piece each point lies on
    (sign(g_j(x)) is ambiguous where g_j = 0).
    """
    n = problem.n
    p = np.array(p_tf, float)
    t_all = np.linspace(0.0, float(segs[-1].t[-1]), tune.costate_points)     # the forward run ends at tf
    Y = np.full((2 * n, t_all.size), np.nan)
    signs = np.zeros((flow.ns, t_all.size))
    for k in range(len(segs) - 1, -1, -1):      # zero-length pieces carry sign changes (an event at tf)
        sg = segs[k]
        a, b = float(sg.t[-1]), float(sg.t[0])
        if a > b:
            mask = (t_all <= a) & (t_all >= b) & np.isnan(Y[0])
            p = _sweep_piece(flow, sg, p, (t_all, mask, Y), tune)
            signs[:, mask] = sg.s[:, None]
        if k > 0 and flow.ns and jumps:
            p = _jump(flow, segs[k - 1], sg, p)
    return t_all, Y[:n], Y[n:], signs


def _sweep_piece(flow: Flow, sg, p, grid, tune: VerifyTuning) -> np.ndarray:
    """Integrate [x; p] backward over one piece; fill Y at the masked grid times (``grid`` =
    (t_all, mask, Y)); p at its start.

    LSODA (scipy's odeint) steps in compiled code and interpolates to the grid times itself;
    the costate only needs to be accurate to the conditions' tolerances (H constant to
    ``hamiltonian_spread``, σ = 0 at the switches to ``sigma_at_switch``), far above its rtol."""
    (t_all, mask, Y), n = grid, flow.n

    calls = [0]

    def rhs(t, y):
        calls[0] += 1
        if calls[0] > tune.sweep_max_rhs:
            raise RuntimeError(f"the costate sweep reached its bound of {tune.sweep_max_rhs} right-hand "
                               f"side evaluations on one piece (verify.sweep_max_rhs)")
        fv, J = flow.f_fx(y[:n], sg.u, sg.s)
        return np.concatenate([fv, -J.T @ y[n:]])

    a, b = float(sg.t[-1]), float(sg.t[0])
    te = t_all[mask][::-1]                        # descending, within [b, a]
    idx = np.flatnonzero(mask)[::-1]
    y = np.concatenate([sg.x[:, -1], p])          # the forward x at the piece's end
    if not a > b:                                  # a zero-length piece (an event at tf)
        Y[:, idx] = y[:, None]
        return p
    # LSODA refuses output times within round-off of each other: such times share a row
    tol = 1e-12 * max(1.0, abs(a))
    ts, at = [a], np.zeros(te.size, int)
    for k, tk in enumerate(te):
        if ts[-1] - tk > tol:
            ts.append(tk)
        at[k] = len(ts) - 1
    if ts[-1] - b > tol:
        ts.append(b)
    if len(ts) == 1:                               # a piece within round-off of zero length: two
        Y[:, idx] = y[:, None]                     # controls switching at one time, a step apart
        return p
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")            # the outcome is checked below
        sol, info = odeint(rhs, y, np.array(ts), tfirst=True, rtol=tune.necessary_rtol,
                           atol=tune.necessary_atol, mxstep=tune.sweep_max_rhs, full_output=True)
    if info["message"] != "Integration successful." or not np.all(np.isfinite(sol)):
        raise RuntimeError(f"the costate sweep failed ({info['message']})")
    if te.size:
        Y[:, idx] = sol[at].T
    return sol[-1, n:]


def _jump(flow: Flow, prev, nxt, p) -> np.ndarray:
    """Costate just before the boundary of two pieces from the one just after it."""
    for j in np.flatnonzero(prev.s != nxt.s):           # a friction event between the pieces
        x = nxt.x[:, 0]
        fm = flow.f(x, prev.u, prev.s)
        fp = flow.f(x, nxt.u, nxt.s)
        dg = flow.dg(j, x)
        p = p + dg * (p @ (fp - fm)) / (dg @ fm)
    return p


@dataclass(frozen=True)
class _Check:
    """One check of a finished structure: what every step of it shares (the forward run's
    pieces ``segs``, which gave ν)."""

    problem: Problem
    flow: Flow
    bb: BangBang
    segs: list
    tune: VerifyTuning

    def sweep(self, nu=None, p_tf=None):
        """:func:`costate_trajectory` from ν (fixed states) or from a whole p(tf)."""
        p_tf = p_tf if p_tf is not None else costate_at_tf(self.problem, nu)
        return costate_trajectory(self.problem, self.flow, self.segs, p_tf, tune=self.tune)

    def conditions_from(self, nu=None, p_tf=None, p0: float = 1.0) -> NecessaryConditions:
        """:func:`conditions` on the costate sweep from ν or from a whole p(tf)."""
        t, x, p, Sg = self.sweep(nu, p_tf)
        bb = self.bb
        U = controls_on(bb.values, bb.switches, t)      # (m, N)
        return conditions(self.problem, self.flow, bb, (t, x, p, U, Sg), self.tune, p0=p0)


def check_necessary(problem: Problem, flow: Flow, bb: BangBang,
                    tune: VerifyTuning = DEFAULT.verify) -> NecessaryConditions:
    """PMP checks of a finished bang-bang solution (see the module doc)."""
    # ν and the pieces from ONE forward run: where a velocity reaches zero exactly
    # at tf, two runs may disagree on whether that last event happens; an event within
    # round-off of tf is the arrival, not a crossing (roundoff.arrival_eps)
    x_max = DEFAULT.finish.x_max_factor * max(problem.boundary_max, 1.0)
    _, S, segs = integrate_arcs(flow, np.asarray(problem.initial, float), bb,
                                ArcOptions(sens=True, dense=True, x_max=x_max, rtol=tune.necessary_rtol,
                                           atol=tune.necessary_atol, end_guard=flow.eps.arrival_eps))
    check = _Check(problem, flow, bb, segs, tune)
    S_fixed = S[list(problem.fixed)]
    sv = np.linalg.svd(S_fixed, compute_uv=False) if S_fixed.size else np.zeros(0)
    if sv.size and not sv[-1] > tune.degenerate_ratio * sv[0] and len(problem.fixed) < problem.n:
        # a terminal condition whose gradient vanishes at the answer (q3(tf) = 1 on |q| = 1):
        # ν is not unique there (the least-squares one grows like 1/q4(tf), its inaccuracy
        # can swamp the costate, and its sweep crawls), so the least-norm costate at tf over
        # every state, which solves the same KKT condition, is tried first: PMP asks for
        # one costate that meets all the conditions
        alt = check.conditions_from(p_tf=multipliers(problem, S))
        if alt.consistent:
            return replace(alt, reason=(
                f"the fixed final states' sensitivities are rank-deficient at the answer (singular value "
                f"ratio {sv[-1] / sv[0]:.1e}: a terminal condition whose gradient vanishes there); the costate "
                f"is the least-norm one at tf over every state (the free states' p(tf) = 0 is not imposed)"))
    nu = multipliers(problem, S_fixed)
    if bb.has_singular(problem):
        nu = _singular_multipliers(check, nu, S_fixed)
    first = check.conditions_from(nu=nu)
    if first.consistent:
        return first
    # ν is not unique where the KKT system is degenerate: PMP asks for one costate of the
    # family that meets every condition, not for the least-norm one
    try:
        other = _family_costate(check, nu, S_fixed)
    except Exception as exc:  # the least-norm costate's verdict stands, saying so
        return replace(first, reason=f"the least-norm costate fails; the search of the multiplier family "
                                     f"failed: {exc}")
    return other if other is not None else first


def conditions(problem: Problem, flow: Flow, bb: BangBang, sweep,
               tune: VerifyTuning = DEFAULT.verify, p0: float = 1.0) -> NecessaryConditions:
    """Pontryagin's conditions on a state–costate sweep = (t, x, p, U, Sg) (controls U, signs Sg) of
    the structure ``bb`` (its arc kinds and switch times): H = p₀ + pᵀf constant, σ_i = 0
    at the switches and on singular arcs, u minimizing H elsewhere (eq. 10), Kelley's
    GLC ≥ 0 on singular arcs; controls with σ_i ≡ 0 are non-unique.  ``p0`` = 0: an
    abnormal extremal (the costate's scale is then free; see :func:`_family_costate`)."""
    t, x, p, U, Sg = sweep
    H = p0 + np.einsum("iN,iN->N", p, flow.f_vec(x, U, Sg))
    sig, wrong = _switching_functions(problem, flow, (x, p, U, Sg), H, tune, p0=p0)
    near = _near_switches(bb, t, tune)            # away from the switches only
    sigma_at_switch, singular = [], _on_singular_arcs(problem, bb, t)
    for i, sw in enumerate(bb.switches):
        scale = max(float(np.max(np.abs(sig[i]))), 1e-300)
        sigma_at_switch.append([float(np.interp(ts, t, sig[i]) / scale) for ts in sw])
    # a control whose σ_i vanishes on all of [0, tf] does not set tf (non-unique): any
    # feasible value is optimal, and its switches need no σ_i = 0
    non_unique = [i for i in range(problem.m) if float(np.max(np.abs(sig[i]))) < tune.non_unique_sigma]
    for i in non_unique:
        sigma_at_switch[i] = [0.0 for _ in sigma_at_switch[i]]
    # on a singular arc σ_i ≡ 0: every value of u_i minimizes H, and σ_i itself is the check
    on_arc = singular.any(axis=0)
    sigma_singular = [float(np.max(np.abs(sig[i][singular[i] & ~near]), initial=0.0)
                            / max(float(np.max(np.abs(sig[i]))), 1e-300)) for i in range(problem.m)]
    glc = _glc_on_singular(problem, singular & ~near, x, p, U) if on_arc.any() else None
    frac_wrong = float(np.mean(wrong & ~near & ~on_arc))
    spread = float(np.max(H) - np.min(H))
    failures = _failures(frac_wrong, spread, sigma_at_switch, sigma_singular, glc, tune)
    return NecessaryConditions(checked=True, consistent=not failures, failures=failures,
                               hamiltonian_spread=spread,
                               H_mean=float(np.mean(H)), sigma_at_switch=sigma_at_switch,
                               wrong_minimizer_fraction=frac_wrong, t=t, sigma=sig, H=H, p=p,
                               sigma_on_singular=sigma_singular if on_arc.any() else None,
                               non_unique=[problem.controls[i] for i in non_unique], glc_on_singular=glc,
                               p0=float(p0))


def _failures(frac_wrong, spread, sigma_at_switch, sigma_singular, glc, tune: VerifyTuning) -> tuple:
    """The conditions of :func:`conditions` that fail, in words."""
    out = []
    if not frac_wrong == 0.0:
        out.append(f"on {100 * frac_wrong:.1f}% of [0, tf] another control value gives a lower H")
    if not spread < tune.hamiltonian_spread:
        out.append(f"H varies by {spread:.1e} along the trajectory")
    bad = [abs(s) for ss in sigma_at_switch for s in ss if not abs(s) < tune.sigma_at_switch]
    if bad:
        out.append(f"a switching function is {max(bad):.1e} (relative) at a switch, not 0")
    if not all(s < tune.sigma_at_switch for s in sigma_singular):
        out.append(f"σ is {max(sigma_singular):.1e} (relative) on a singular arc, not 0")
    if glc is not None and not all(g >= -tune.glc_tol for g in glc if g == g):
        out.append(f"Kelley's condition fails on a singular arc (GLC {min(g for g in glc if g == g):.2g})")
    return tuple(out)


def _singular_multipliers(check: _Check, nu, S_fixed) -> np.ndarray:
    """ν of a structure with singular arcs: of all ν with Sᵀν = −e_tf, the one whose
    costate makes σ_i vanish on control i's singular arcs (least squares).

    When a singular arc starts at t = 0 or ends at tf, the switch times and tf
    do not fix ν (x0 lies on the singular surface: the Dubins car heading
    straight at a turn); the minimum-norm ν of :func:`multipliers` then gives
    a costate with σ ≠ 0 on the arc.  The costate is linear in ν, so σ of
    ν₀ + N·c (N: null space of Sᵀ) is fitted over c.
    """
    problem, flow, bb, tune = check.problem, check.flow, check.bb, check.tune
    _, sv, vt = np.linalg.svd(S_fixed.T)
    rank = int(np.sum(sv > tune.multiplier_rcond * (sv[0] if sv.size else 1.0)))
    null = vt[rank:]
    if not len(null):
        return nu
    t = np.linspace(0.0, float(check.segs[-1].t[-1]), tune.costate_points)   # costate_trajectory's grid
    mask = _on_singular_arcs(problem, bb, t)
    U = controls_on(bb.values, bb.switches, t)

    def sigma(v):
        _, x, p, Sg = check.sweep(v)
        out = []
        for i, (lo, hi) in enumerate(problem.bounds):
            if mask[i].any():
                Ua, Ub = U.copy(), U.copy()
                Ua[i], Ub[i] = hi, lo
                out.append(np.einsum("iN,iN->N", p, flow.f_vec(x, Ua, Sg) - flow.f_vec(x, Ub, Sg))[mask[i]])
        return np.concatenate(out)

    b = sigma(nu)
    A = np.array([sigma(nu + v) - b for v in null]).T          # linear in ν
    c = np.linalg.lstsq(A, -b, rcond=None)[0]
    return nu + null.T @ c


def _near_switches(bb: BangBang, t: np.ndarray, tune: VerifyTuning) -> np.ndarray:
    """The grid points within ``switch_window`` × tf of a switch (not checked for eq. 10)."""
    near = np.zeros(t.size, bool)
    for sw in bb.switches:
        for ts in sw:
            near |= np.abs(t - ts) < tune.switch_window * bb.tf
    return near


def _family_costate(check: _Check, nu, S_fixed) -> NecessaryConditions | None:
    """A costate of the degenerate KKT family that meets Pontryagin's conditions, or None.

    The multipliers of the finish satisfy the Fritz John conditions (John 1948)

        p₀ e_tf + Sᵀν = 0,   p₀ ≥ 0,   (p₀, ν) ≠ 0,

    S = ∂x(tf)/∂z of the fixed states (z: switch times, tf); p₀ is Pontryagin's λ₀ of
    H = p₀ + pᵀf (Pontryagin et al. 1962, ch. 1), which may be 0.  With the rows of N a
    basis of the null space of Sᵀ they are ν = p₀ν̂ + Nᵀc (ν̂ = ``nu``, Sᵀν̂ = −e_tf in the
    least-squares sense; where that is exact, every member makes σ vanish at the switches
    and H(tf) = 0).  The costate (eq. 9, with the jumps of :func:`costate_trajectory`) is
    linear in ν, hence so is

        ΔH_{i,v}(t) = p(t)ᵀ(f(x, u with u_i = v) − f(x, u)),

    and the minimum condition (eq. 10: ΔH ≥ 0 at every level v of every control, away
    from the switches and singular arcs; σ_i = 0 on control i's singular arcs) is a set
    of linear inequalities in c.  Linear programs take the member of least violation:

    * normal, p₀ = 1: the least violation, then, within it, the least |c|₁ (nearest
      the least-norm ν);
    * abnormal, p₀ = 0 (only when the normal one fails): c normalized by mean ΔH = 1
      (excludes c = 0), the costate then scaled to max |σ| = 1.  H = pᵀf ≡ 0 there: the
      harmonic oscillator's single arc of length π into the target, along which σ must
      vanish at both ends.

    Each is judged by :func:`conditions` on its own costate sweep, and must also have
    H ≡ 0 (max |H| below ``hamiltonian_spread``: tf is free).  None when ν is unique
    (the null space is empty) or no member passes.
    """
    fam = _family(check, nu, S_fixed)
    if fam is None:
        return None
    k = fam.k
    many = f"{k} null direction{'s' if k > 1 else ''}"

    def judged(v, p0, note):
        out = check.conditions_from(nu=v, p0=p0)
        if out.consistent and float(np.max(np.abs(out.H))) < check.tune.hamiltonian_spread:
            return replace(out, reason=note)
        return None

    c = _least_violation(fam, fam.G0, fam.E0, least_c=True)
    if c is not None:
        out = judged(nu + fam.null.T @ c, 1.0,
                     f"ν is not unique (the KKT conditions of the finish are degenerate: {many}); the costate "
                     f"is the member of that family nearest the least-norm one that minimizes H")
        if out is not None:
            return out
    member = _abnormal_member(check.problem, check.flow, fam)
    if member is None:
        return None
    return judged(member, 0.0,
                  f"abnormal extremal: p₀ = 0 and H = pᵀf ≡ 0 (no normal costate of the KKT family, "
                               f"{many}, minimizes H); the costate is scaled to max |σ| = 1")


#: Slack on the least violation found by the first linear program when the second one
#: minimizes |c|₁ within it: relative and absolute, the LP solver's round-off.
_LP_REL, _LP_ABS = 1e-9, 1e-15


@dataclass(frozen=True)
class _Family:
    """The multiplier family ν = p₀ν̂ + Nᵀc of :func:`_family_costate` on the costate grid:
    ΔH rows (inequalities, G0 + Gc c ≥ 0) and σ rows on singular arcs (E0 + Ec c = 0) of
    the least-norm member (…0) and of each null direction (…c, one column per row of N);
    the null directions' costates ``Pn`` and the sweep (x, U, Sg)."""

    null: np.ndarray
    G0: np.ndarray
    Gc: np.ndarray
    E0: np.ndarray
    Ec: np.ndarray
    Pn: list
    x: np.ndarray
    U: np.ndarray
    Sg: object

    @property
    def k(self) -> int:
        return len(self.null)


def _family(check: _Check, nu, S_fixed) -> _Family | None:
    """The rows of :class:`_Family`; None when ν is unique or a costate is not finite."""
    problem, flow, bb, tune = check.problem, check.flow, check.bb, check.tune
    if not S_fixed.size:
        return None
    _, sv, vt = np.linalg.svd(S_fixed.T)
    rank = int(np.sum(sv > tune.multiplier_rcond * sv[0])) if sv.size else 0
    null = vt[rank:]
    k = len(null)
    if not k:
        return None
    t, x, P0, Sg = check.sweep(nu)
    Pn = [check.sweep(v)[2] for v in null]
    if not (np.all(np.isfinite(P0)) and all(np.all(np.isfinite(P)) for P in Pn)):
        return None
    U = controls_on(bb.values, bb.switches, t)
    near, singular = _near_switches(bb, t, tune), _on_singular_arcs(problem, bb, t)
    keep = ~near & ~singular.any(axis=0)
    f_u = flow.f_vec(x, U, Sg)
    ineq, eq = [], []                                  # (direction of f (n, N), mask) blocks
    for i, (lo, hi) in enumerate(problem.bounds):
        for v in np.linspace(lo, hi, tune.minimizer_levels):
            Uv = U.copy()
            Uv[i] = v
            ineq.append((flow.f_vec(x, Uv, Sg) - f_u, keep))
    for i, d in enumerate(_sigma_directions(problem, flow, x, U, Sg)):
        if (singular[i] & ~near).any():
            eq.append((d, singular[i] & ~near))

    def rows(P, blocks):
        return np.concatenate([np.einsum("iN,iN->N", P, d)[m] for d, m in blocks] or [np.zeros(0)])

    G0, Gc = rows(P0, ineq), np.array([rows(P, ineq) for P in Pn]).T.reshape(-1, k)
    E0, Ec = rows(P0, eq), np.array([rows(P, eq) for P in Pn]).T.reshape(-1, k)
    live = np.max(np.abs(np.column_stack([G0, Gc])), axis=1) > 0      # ΔH ≡ 0 at v = u
    return _Family(null=null, G0=G0[live], Gc=Gc[live], E0=E0, Ec=Ec, Pn=Pn, x=x, U=U, Sg=Sg)


def _least_violation(fam: _Family, g0, e0, eq=None, least_c: bool = False):
    """min ε: g0 + Gc c ≥ −ε, |e0 + Ec c| ≤ ε (and ``eq`` = (a_eq, b_eq): a_eq [c, ε] = b_eq); then (``least_c``)
    the least |c|₁ at that ε.  Returns c, or None when the linear program fails."""
    k, Gc, Ec = fam.k, fam.Gc, fam.Ec
    one_g, one_e = np.ones((len(g0), 1)), np.ones((len(e0), 1))
    A = np.vstack([np.hstack([-Gc, -one_g]), np.hstack([Ec, -one_e]), np.hstack([-Ec, -one_e])])
    b = np.concatenate([g0, -e0, e0])
    x = _linprog_rows(np.r_[np.zeros(k), 1.0], A, b, [(None, None)] * k + [(0, None)], eq=eq)
    if x is None or not least_c:
        return None if x is None else x[:k]
    eps = x[-1] * (1 + _LP_REL) + _LP_ABS          # the least violation, up to the LP's round-off
    Ic, zc = np.eye(k), np.zeros((k, 1))
    x2 = _linprog_rows(np.r_[np.zeros(k + 1), np.ones(k)], np.hstack([A, np.zeros((A.shape[0], k))]), b,
                       [(None, None)] * k + [(0, eps)] + [(0, None)] * k,
                       fixed=(np.vstack([np.hstack([Ic, zc, -Ic]), np.hstack([-Ic, zc, -Ic])]),
                              np.zeros(2 * k)))                   # w ≥ |c|
    return x[:k] if x2 is None else x2[:k]


def _abnormal_member(problem: Problem, flow: Flow, fam: _Family):
    """The abnormal member (p₀ = 0) of least violation, c normalized by mean ΔH = 1 (which
    excludes c = 0), its ν scaled to max |σ| = 1; None when there is none."""
    if not fam.G0.size:
        return None
    c = _least_violation(fam, np.zeros_like(fam.G0), np.zeros_like(fam.E0),
                         eq=(np.r_[np.mean(fam.Gc, axis=0), 0.0][None], [1.0]))
    if c is None:
        return None
    sigma_dirs = _sigma_directions(problem, flow, fam.x, fam.U, fam.Sg)
    P = sum(cj * Pj for cj, Pj in zip(c, fam.Pn))
    scale = max(float(np.max(np.abs(np.einsum("iN,iN->N", P, d)))) for d in sigma_dirs)
    if not scale > 0:
        return None
    return fam.null.T @ c / scale


#: Cutting planes of :func:`_linprog_rows`: rows of the first sample, least rows added per
#: round (and a twentieth of all: at most ~20 rounds), and the violation (relative to the
#: largest coefficient) that counts, the LP solver's round-off.
_LP_SAMPLE, _LP_ADD, _LP_VIOLATION = 400, 64, 1e-12


def _linprog_rows(cost, A, b, bounds, eq=None, fixed=None):
    """min costᵀx subject to A x ≤ b (and ``eq`` = (A_eq, b_eq): A_eq x = b_eq, ``fixed`` =
    (A_fixed, b_fixed): A_fixed x ≤ b_fixed, always kept), by cutting planes: the costate
    grid gives tens of thousands of rows in a few unknowns, which HiGHS takes seconds
    over; a sample of the rows is solved and the most violated of the rest are added
    until none is violated (the same optimum).  None when an LP fails."""
    from scipy.optimize import linprog        # (imported here: only a non-unique family needs it)

    A_eq, b_eq = eq if eq is not None else (None, None)
    A_fixed, b_fixed = fixed if fixed is not None else (None, None)
    rows = (sorted_union(np.linspace(0, len(b) - 1, min(len(b), _LP_SAMPLE)).astype(int)) if len(b)
            else np.zeros(0, int))
    tol = _LP_VIOLATION * max(1.0, float(np.max(np.abs(b), initial=0.0)), float(np.max(np.abs(A), initial=0.0)))
    while True:
        Au, bu = A[rows], b[rows]
        if A_fixed is not None:
            Au, bu = np.vstack([Au, A_fixed]), np.r_[bu, b_fixed]
        lp = linprog(cost, A_ub=Au if len(bu) else None, b_ub=bu if len(bu) else None, A_eq=A_eq, b_eq=b_eq,
                     bounds=bounds, method="highs")
        if lp.status != 0:
            return None
        viol = A @ lp.x - b
        viol[rows] = -np.inf
        bad = np.flatnonzero(viol > tol)
        if not bad.size:
            return lp.x
        worst = bad[np.argsort(viol[bad])[::-1][:max(_LP_ADD, len(b) // 20)]]
        rows = sorted_union(rows, worst)


def _sigma_directions(problem, flow, x, U, Sg) -> list:
    """Per control, f(u_i = hi) − f(u_i = lo) on the grid (σ_i is pᵀ of it)."""
    out = []
    for i, (lo, hi) in enumerate(problem.bounds):
        Ua, Ub = U.copy(), U.copy()
        Ua[i], Ub[i] = hi, lo
        out.append(flow.f_vec(x, Ua, Sg) - flow.f_vec(x, Ub, Sg))
    return out


def _glc_on_singular(problem: Problem, mask: np.ndarray, x, p, U) -> list:
    """Per control, the least value on its singular arcs of Kelley's generalized
    Legendre–Clebsch quantity (−1)^q ∂/∂u_i d^{2q}σ_i/dt^{2q} (toc_cli.model.singular); it must
    be ≥ 0 on a minimizing arc.  NaN where the control has no singular arc or no law."""
    from ..model.singular import cached_law

    out = []
    for i in range(problem.m):
        law = cached_law(problem, i) if mask[i].any() else None
        if law is None or law.glc_fn is None:
            out.append(float("nan"))
            continue
        k = mask[i]
        w = np.array([U[problem.controls.index(str(o))][k] for o in law.others]) if law.others else ()
        out.append(float(np.min(law.glc_fn(x[:, k], p[:, k], w))))
    return out


def _on_singular_arcs(problem: Problem, bb: BangBang, t: np.ndarray) -> np.ndarray:
    """(m, N) mask: the grid points on a singular arc of each control."""
    mask = np.zeros((problem.m, t.size), bool)
    for i, (kinds, sw) in enumerate(zip(bb.kinds(problem), bb.switches)):
        edges = np.r_[0.0, sw, bb.tf]
        for k, kind in enumerate(kinds):
            if kind == "singular":
                mask[i] |= (t > edges[k]) & (t < edges[k + 1])
    return mask


def _switching_functions(problem, flow, sweep, H, tune: VerifyTuning, p0: float = 1.0):
    """σ_i = pᵀ(f(u_i = hi) − f(u_i = lo)) on the grid of sweep = (x, p, U, Sg), and where
    some value of a control in its box would lower H (eq. 10)."""
    x, p, U, Sg = sweep
    sig = np.zeros((problem.m, x.shape[1]))
    wrong = np.zeros(x.shape[1], bool)
    for i, (lo, hi) in enumerate(problem.bounds):
        Ua, Ub = U.copy(), U.copy()
        Ua[i], Ub[i] = hi, lo
        sig[i] = np.einsum("iN,iN->N", p, flow.f_vec(x, Ua, Sg) - flow.f_vec(x, Ub, Sg))
        for v in np.linspace(lo, hi, tune.minimizer_levels):
            Uv = U.copy()
            Uv[i] = v
            Hv = p0 + np.einsum("iN,iN->N", p, flow.f_vec(x, Uv, Sg))
            wrong |= Hv < H - tune.minimizer_tol * (1 + np.abs(H))
    return sig, wrong


def safely_checked(problem: Problem, flow: Flow, bb: BangBang,
                   tune: VerifyTuning = DEFAULT.verify) -> NecessaryConditions:
    """:func:`check_necessary`, with a failure of the check itself reported, never fatal."""
    try:
        return check_necessary(problem, flow, bb, tune)
    except Exception as exc:  # the checks are a report
        return NecessaryConditions.unchecked(f"check failed: {exc}")
