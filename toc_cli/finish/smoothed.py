"""The eq. 32 comparison: the bang-bang finish on the smoothed model the loop solved.

For problems with sign(), the loop of Fig. 1 solves the model with sign(v)
replaced by (2/π)·atan(κ·v), κ = k·v⁺ (eq. 32), while the finish solves the
true sign().  Both optima are reported; this module computes the first.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace

from ..lazy import sympy as sp
from ..model.pmp import sign_arguments, sign_expressions, smooth_sign
from ..model.problem import KAPPA_PREFIX, Deferred, Parametric, Problem
from ..model.structure import BangBang
from ..settings import DEFAULT, Tuning


@dataclass(frozen=True)
class SmoothedComparison:
    """The finished optimum of the eq. 32 model (``finish`` ok) or why there is none."""

    finish: str                       # a FinishStatus value: ok or fallback
    reason: str = ""
    tf: float | None = None
    terminal_miss: float = float("nan")
    switch_times: dict = field(default_factory=dict)
    kappa: tuple = ()

    @classmethod
    def failed(cls, reason: str) -> "SmoothedComparison":
        return cls(finish="fallback", reason=reason)

    def as_dict(self) -> dict:
        """The summary's ``smoothed_model`` object."""
        out = {"tf": self.tf, "finish": self.finish}
        if self.reason:
            out["finish_reason"] = self.reason
        if self.finish == "ok":
            out.update(terminal_miss=self.terminal_miss, switch_times=self.switch_times,
                       kappa=list(self.kappa))
        return out


def eq32_problem(problem: Problem, kappa) -> Problem:
    """The problem with sign(v) replaced by eq. 32's (2/π)·atan(κ_v·v); ``kappa``: sign
    argument -> κ, or the κ values in the order of :func:`~toc_cli.pmp.sign_arguments`.

    Its dynamics are :class:`~toc_cli.model.problem.Deferred`, keyed on the problem's key
    and the κ values: the smoothed expressions are built only when a derivation misses the
    cache."""
    sargs = sign_arguments(problem)
    kvals = [float(kappa[a]) for a in sargs] if isinstance(kappa, dict) else [float(k) for k in kappa]

    @functools.cache
    def full() -> Problem:
        ks = dict(zip(sign_expressions(problem), kvals))
        return replace(problem, dynamics=tuple(smooth_sign(e, ks) if e.has(sp.sign) else e
                                               for e in problem.dynamics))

    k0, states, controls = problem.cache_key
    key = (f"eq32 {kvals!r} {k0}", states, controls)
    meta = {"sign_count": 0, "sign_args": [], "linear": False}      # atan(κ v) is not linear
    return replace(problem, dynamics=Deferred(full, "dynamics", problem.n, key, meta),
                   parametric=_eq32_parametric(problem, kvals, key[0], meta))


def _eq32_parametric(problem: Problem, kvals: list[float], of: str, meta: dict) -> Parametric | None:
    """The eq. 32 model's :class:`~toc_cli.model.problem.Parametric` dynamics: the problem's
    with each κ_j a symbol too (``KAPPA_PREFIX`` + j), so that its derivations are
    cached once for every κ (v⁺ follows the warm start, hence the constants)."""
    par = problem.params
    if par is None:
        return None
    names = [f"{KAPPA_PREFIX}{j}" for j in range(len(kvals))]

    @functools.cache
    def full() -> Parametric:
        ks = {a: sp.Symbol(nm, positive=True) for a, nm in zip(sign_expressions(problem), names)}
        return replace(par, dynamics=tuple(smooth_sign(e, ks) if e.has(sp.sign) else e for e in par.dynamics))

    pkey = (f"eq32 {len(kvals)} {par.key[0]}", par.key[1], par.key[2])
    return Parametric(dynamics=Deferred(full, "dynamics", problem.n, pkey, meta), key=pkey,
                      values={**par.values, **dict(zip(names, map(float, kvals)))}, of=of)


def finish_smoothed(problem: Problem, kappa, guess: BangBang, tuning: Tuning = DEFAULT) -> SmoothedComparison:
    """Bang-bang finish on the smoothed model (eq. 32, steepness ``kappa`` in sign-argument
    order), from ``guess`` (the true-sign answer when there is one: the eq. 32 optimum is near it)."""
    return _finish_model(eq32_problem(problem, kappa), kappa, guess, tuning)


def _finish_model(ps: Problem, kappa, guess: BangBang, tuning: Tuning = DEFAULT) -> SmoothedComparison:
    """Bang-bang finish of ``guess`` on the eq. 32 model ``ps`` (steepness ``kappa``), replayed."""
    from ..check.replay import replay_bang_bang
    from .switching import solve_bang_bang

    v = tuning.verify
    # a comparison to ~1e-9: the steep atan makes tight integration of this model costly
    res = solve_bang_bang(ps, guess, tune=replace(tuning.finish, tol=v.smoothed_tol, rtol=v.smoothed_rtol,
                                                  rtol_far=max(v.smoothed_rtol_far, v.smoothed_rtol)))
    if not res.ok:
        return SmoothedComparison.failed(res.reason)
    bb = res.bb
    rep = replay_bang_bang(ps, bb.values, bb.switches, bb.tf, on_grid=False, tune=v)
    return SmoothedComparison(finish="ok", tf=bb.tf, terminal_miss=rep.terminal_miss,
                              switch_times=bb.switch_times(ps), kappa=tuple(float(k) for k in kappa))
