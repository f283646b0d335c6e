"""``toc check``: validate a problem and show the derived PMP system."""

from __future__ import annotations

import numpy as np
import sympy as sp
from rich.console import Console

from .pmp import derive, is_affine_in_u, linearize, sign_arguments
from .problem import Problem
from .singular import NotControlAffine, SingularArc, singular_laws

#: Largest expression (sympy operations) that ``toc check`` prints in the singular-arc section.
SHOWN_MAX_OPS = 200


def describe(problem: Problem, console: Console) -> None:
    """Print the Hamiltonian, costate equations and control law (eqs 7, 9, 18–19)."""
    A, B = linearize(problem)
    vplus = {a: sp.Symbol(f"v+[{a}]") for a in sign_arguments(problem)}
    sys_ = derive(problem, vplus={a: 1.0 for a in vplus}, linear_model=(A, B))
    console.print(f"[bold]{problem.name}[/] — {problem.title}")
    console.print(f"states   {', '.join(problem.states)}")
    console.print(f"controls {', '.join(f'{c} ∈ [{lo:g}, {hi:g}]' for c, (lo, hi) in zip(problem.controls, problem.bounds))}")
    console.print(f"x0 = {list(problem.initial)}")
    console.print(f"xf = {[('free' if v is None else v) for v in problem.final]}")
    console.print(f"tf0 = {problem.solver.tf0:g}, α = {problem.solver.alpha:g}, δ0 = {problem.solver.delta:g}, "
                  f"β = {problem.solver.beta:g}, R0 = {list(problem.solver.R)}")
    console.print("\n[bold]dynamics[/] (BVP model)")
    for s, e in zip(problem.states, sys_.f_sym):
        console.print(f"  d{s}/dt = {e}")
    if vplus:
        console.print("  smoothing (eq. 32): " + "; ".join(
            f"sign({a}) ≈ (2/π)·atan(kappa_{j}·{a}), kappa_{j} = {problem.sign_k:g}·max|{a}| of the warm start"
            for j, a in enumerate(vplus)))
    console.print(f"\n[bold]Hamiltonian[/] (eqs 7, 11)\n  H = {sp.simplify(sys_.H_sym)}")
    console.print("\n[bold]costate equations[/] (eq. 9)")
    for pi, e in zip(sys_.p, sys_.pdot_sym):
        console.print(f"  d{pi}/dt = {e}")
    src = "∂f/∂u" if is_affine_in_u(problem) else "the linear model's B (f is not affine in u, §2.3)"
    console.print(f"\n[bold]control law[/] (eq. 18, B from {src}; saturated by eq. 19)")
    for c, e, (lo, hi) in zip(problem.controls, sys_.uinf_sym, problem.bounds):
        console.print(f"  {c} = clip({e}, {lo:g}, {hi:g})")
    np.set_printoptions(precision=4, suppress=True)
    console.print(f"\n[bold]linear model[/] ({'given' if problem.linear_model is not None else 'auto: Jacobian at (x0+xf)/2, u = 0'})")
    console.print(f"  A =\n{np.array2string(np.asarray(A), prefix='  ')}")
    console.print(f"  B =\n{np.array2string(np.asarray(B), prefix='  ')}")
    describe_singular(problem, console)


def describe_singular(problem: Problem, console: Console) -> None:
    """Print each control's switching function σ_i = pᵀg_i and its singular law, order and the
    generalized Legendre–Clebsch quantity (toc_cli.singular), or why there is none."""
    console.print("\n[bold]singular arcs[/] (time-optimal H = 1 + pᵀf, σ_i = ∂H/∂u_i; other controls "
                  "held constant; Kelley's generalized Legendre–Clebsch condition)")
    try:
        arcs = singular_laws(problem)
    except NotControlAffine:
        console.print("  not analysed: f is not affine in u, so σ_i = ∂H/∂u_i depends on u")
        return
    for arc in arcs:
        for line in _singular_lines(arc):
            console.print(line)


def _shown(e: sp.Expr) -> str:
    n = sp.count_ops(e)
    return str(e) if n <= SHOWN_MAX_OPS else f"(an expression of {n} operations, not shown)"


def _singular_lines(arc: SingularArc) -> list[str]:
    c = arc.control
    lines = [f"  {c}: σ = {_shown(arc.switching)}"]
    if arc.law is None or not arc.exists:
        return lines + [f"    {arc.reason}"]
    q = arc.order
    kind = " (constant: a singular arc is a fixed-value arc, like a bang arc)" if arc.constant else ""
    lines.append(f"    singular law, order {q}: {c} = {_shown(arc.law)}{kind}")
    lines.append("    on the arc: " + ", ".join(f"{_shown(e)} = 0" for e in arc.derivatives))
    lines.append(f"    GLC (−1)^{q} ∂/∂{c} d^{2 * q}σ/dt^{2 * q} = {_shown(arc.glc)}  (≥ 0 on a minimizing arc)")
    return lines
