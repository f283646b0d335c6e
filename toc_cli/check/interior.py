"""Pontryagin's conditions on an answer with interior arcs (toc_cli.model.interior).

On a state–costate sweep of the shooting's own solution, with H = 1 + pᵀf:

* H ≡ 0 (tf is free and f does not depend on t): its spread, and its mean;
* eq. 10 everywhere: no level of any control in its bounds lowers H (away from
  the junctions), bang arcs included;
* on control i's interior arcs ∂H/∂u_i = 0 (stationarity) and ∂²H/∂u_i² ≥ 0
  (the Legendre–Clebsch condition; Bryson & Ho 1975, §2.5).

The stationarity is absolute: H is scaled by its "1", the cost of time.
"""

from __future__ import annotations

import numpy as np

from ..model.flow import Flow
from ..model.problem import Problem
from ..model.structure import BangBang
from ..settings import DEFAULT, VerifyTuning
from .necessary import (NecessaryConditions, _near_switches, _on_singular_arcs, _switching_functions)


def interior_conditions(problem: Problem, flow: Flow, st: BangBang, sweep, laws: dict,
                        tune: VerifyTuning = DEFAULT.verify) -> NecessaryConditions:
    """The conditions of the module doc; ``sweep`` = (t, x, p, U) on the costate grid and
    ``laws`` {control index: InteriorLaw}; a control's NaN arcs in ``st`` are its
    interior arcs."""
    t, x, p, U = sweep
    H = 1.0 + np.einsum("iN,iN->N", p, flow.f_vec(x, U, ()))
    near = _near_switches(st, t, tune)
    _, wrong = _switching_functions(problem, flow, (x, p, U, ()), H, tune)       # eq. 10 at every level
    interior = _on_singular_arcs(problem, st, t) & ~near
    grad = np.zeros((problem.m, t.size))
    worst_grad, least_curv = 0.0, np.inf
    for i, law in laws.items():
        others = [problem.controls.index(str(o)) for o in law.others]
        for k in np.flatnonzero(interior[i]):
            g, c = law.derivatives(x[:, k], p[:, k], U[i, k], U[others, k])
            grad[i, k] = g
            worst_grad, least_curv = max(worst_grad, abs(g)), min(least_curv, c)
    frac_wrong = float(np.mean(wrong & ~near))
    spread = float(np.max(H) - np.min(H))
    failures = []
    if frac_wrong > 0:
        failures.append(f"on {100 * frac_wrong:.1f}% of [0, tf] another control value gives a lower H")
    if not spread < tune.hamiltonian_spread:
        failures.append(f"H varies by {spread:.1e} along the trajectory")
    if not abs(float(np.mean(H))) < tune.hamiltonian_spread:
        failures.append(f"H is {float(np.mean(H)):.1e}, not 0 (free tf)")
    if not worst_grad < tune.interior_gradient:
        failures.append(f"∂H/∂u is {worst_grad:.1e} on an interior arc, not 0")
    if np.isfinite(least_curv) and not least_curv >= -tune.glc_tol:
        failures.append(f"∂²H/∂u² is {least_curv:.2g} on an interior arc (Legendre–Clebsch needs ≥ 0)")
    return NecessaryConditions(checked=True, consistent=not failures, failures=tuple(failures),
                               hamiltonian_spread=spread, H_mean=float(np.mean(H)),
                               sigma_at_switch=[[] for _ in range(problem.m)], wrong_minimizer_fraction=frac_wrong,
                               t=t, sigma=grad, H=H, p=p, non_unique=[], interior_gradient=worst_grad,
                               legendre_clebsch=float(least_curv) if np.isfinite(least_curv) else None,
                               reason=(f"interior arcs: max |∂H/∂u| = {worst_grad:.1e}, least ∂²H/∂u² = "
                                       f"{least_curv:.3g}" if np.isfinite(least_curv) else "interior arcs"))
