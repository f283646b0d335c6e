"""The solve pipeline: problem -> linear model -> warm start -> PMP system -> loop."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from .errors import SolveError
from .loop import LoopResult, run_loop
from .pmp import PMPSystem, derive, linearize, sign_arguments
from .problem import Problem
from .warmstart import WarmStart, three_step

#: Warm-start controls beyond this multiple of a bound trigger a warning.
BOUND_WARN_RATIO = 2.0


@dataclass
class SolveOutcome:
    """Everything one ``toc solve`` produced."""

    problem: Problem
    system: PMPSystem
    warm: WarmStart
    linear_model: tuple[np.ndarray, np.ndarray]
    loop: LoopResult
    seconds: float
    warnings: list[str] = field(default_factory=list)

    @property
    def status(self) -> str:
        return self.loop.status


def warm_start(problem: Problem, linear_model=None) -> tuple[WarmStart, tuple, list[str]]:
    """Three-step warm start (eqs 13–16) at tf0 plus the bound check."""
    A, B = linear_model if linear_model is not None else linearize(problem)
    cfg = problem.solver
    xf = [v if v is not None else 0.0 for v in problem.final]
    fixed = [v is not None for v in problem.final]
    try:
        ws = three_step(A, B, cfg.R, problem.initial, xf, cfg.tf0, fixed=fixed)
    except RuntimeError as exc:
        raise SolveError(f"warm start failed: {exc}; try another solver.tf0") from None
    if not np.all(np.isfinite(ws.x)) or not np.all(np.isfinite(ws.p)):
        raise SolveError("warm start produced non-finite values; check linear_model and solver.tf0")
    notes = []
    lo = [b[0] for b in problem.bounds]
    hi = [b[1] for b in problem.bounds]
    ratio = ws.bound_ratio(lo, hi)
    for c, r in zip(problem.controls, ratio):
        if r > BOUND_WARN_RATIO:
            notes.append(f"warm start: control {c} reaches {r:.1f}x its bound at tf0 = {cfg.tf0:g}; "
                         f"raise solver.tf0")
    return ws, (A, B), notes


def sign_vplus(problem: Problem, ws: WarmStart) -> dict:
    """v⁺ = max_t |v(t)| over the warm start for every sign(v) (eq. 32)."""
    out = {}
    for a in sign_arguments(problem):
        f = sp.lambdify(problem.x_syms, a, modules="numpy")
        v = np.broadcast_to(np.asarray(f(*ws.x), float), ws.t.shape)
        vp = float(np.max(np.abs(v)))
        out[a] = vp if vp > 0 else 1.0
    return out


def solve_problem(problem: Problem, on_attempt=None) -> SolveOutcome:
    """Run the whole pipeline of the core solver (issue 2)."""
    t0 = time.perf_counter()
    ws, lm, notes = warm_start(problem)
    vplus = sign_vplus(problem, ws)
    system = derive(problem, vplus=vplus, linear_model=lm)
    loop = run_loop(problem, system, ws, on_attempt=on_attempt)
    return SolveOutcome(problem=problem, system=system, warm=ws, linear_model=lm, loop=loop,
                        seconds=time.perf_counter() - t0, warnings=notes)
