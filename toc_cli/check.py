"""``toc check``: validate a problem and show the derived PMP system."""

from __future__ import annotations

import numpy as np
import sympy as sp
from rich.console import Console

from .pmp import derive, is_affine_in_u, linearize, sign_arguments
from .problem import Problem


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
    if is_affine_in_u(problem):
        src = "∂f/∂u"
    elif problem.solver.control_law == "secant":
        src = "the secant (f(U⁺) − f(U⁻))/(U⁺ − U⁻) (f is not affine in u; solver.control_law: secant)"
    else:
        src = "the linear model's B (f is not affine in u, §2.3)"
    console.print(f"\n[bold]control law[/] (eq. 18, B from {src}; saturated by eq. 19)")
    for c, e, (lo, hi) in zip(problem.controls, sys_.uinf_sym, problem.bounds):
        console.print(f"  {c} = clip({e}, {lo:g}, {hi:g})")
    np.set_printoptions(precision=4, suppress=True)
    console.print(f"\n[bold]linear model[/] ({'given' if problem.linear_model is not None else 'auto: Jacobian at (x0+xf)/2, u = 0'})")
    console.print(f"  A =\n{np.array2string(np.asarray(A), prefix='  ')}")
    console.print(f"  B =\n{np.array2string(np.asarray(B), prefix='  ')}")
