"""Every path and terminal constraint checked on the whole of [0, tf].

A path constraint g ≤ 0 is evaluated on the replay's grid (the verify grid and the
junctions) and, on every arc, its largest value is located between the grid points by a
bounded scalar search on the answer's own dense trajectory: a peer that enforces the
constraint at its mesh points only can violate it in between, and this is where that shows.
A violation is relative to the constraint's scale (toc_cli.model.constraints.Constraint).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.problem import Problem

#: |g| / scale below which a constraint counts as active (on a boundary arc, at a touch point).
ACTIVE_TOL = 1e-7


@dataclass(frozen=True)
class ConstraintReport:
    """One link of one constraint: its largest value g/scale (> 0: violated), where, and the
    intervals on which it is active (``final``: a terminal constraint, at tf)."""

    key: str
    text: str
    final: bool
    max_value: float
    where: float
    active: tuple = ()
    multiplier: str = "not checked"
    equality: bool = False

    @property
    def violation(self) -> float:
        return abs(self.max_value) if self.final and self.equality else max(self.max_value, 0.0)

    def as_dict(self) -> dict:
        return {"key": self.key, "text": self.text, "final": self.final, "max_violation": self.violation,
                "max_value": self.max_value, "where": self.where, "active": [list(a) for a in self.active],
                "multiplier": self.multiplier}


def check_constraints(problem: Problem, grid: np.ndarray, x: np.ndarray, control, tf: float,
                      pieces=None) -> tuple[ConstraintReport, ...]:
    """The reports of every constraint of ``problem`` on the trajectory ``x`` at the times
    ``grid`` (the replay's), with u = control(t); ``pieces``: [(t0, t1, state(t))] per arc for
    the search between grid points (None: the grid only)."""
    if not problem.constrained:
        return ()
    from ..model.constraint_kit import constraint_values

    gs, psis = constraint_values(problem)
    out = []
    U = np.array([control(t) for t in grid]).T if problem.path_constraints else None
    for c, g in zip(problem.path_constraints, gs):
        vals = np.array([float(g(*x[:, k], *U[:, k])) for k in range(grid.size)]) / c.scale
        k = int(np.argmax(vals))
        best, where = float(vals[k]), float(grid[k])
        if pieces:
            for t0, t1, state in pieces:
                v, w = _peak(lambda t: float(g(*state(t), *control(t))) / c.scale, t0, t1)
                if v > best:
                    best, where = v, w
        out.append(ConstraintReport(c.key, c.text, False, best, where, _active(grid, vals)))
    xf = x[:, -1]
    for c, psi in zip(problem.final_constraints, psis):
        v = float(psi(*xf)) / c.scale
        act = ((tf, tf),) if abs(v) < ACTIVE_TOL else ()
        out.append(ConstraintReport(c.key, c.text, True, v, tf, act, equality=c.equality))
    return tuple(out)


def _peak(fun, t0: float, t1: float, n: int = 64) -> tuple[float, float]:
    """The largest value of ``fun`` on [t0, t1]: a sampled scan, then a bounded search
    around the largest sample."""
    from scipy.optimize import minimize_scalar

    if t1 <= t0:
        return fun(t0), t0
    ts = np.linspace(t0, t1, n)
    vs = np.array([fun(t) for t in ts])
    k = int(np.argmax(vs))
    lo, hi = ts[max(k - 1, 0)], ts[min(k + 1, n - 1)]
    if hi > lo:
        r = minimize_scalar(lambda t: -fun(t), bounds=(lo, hi), method="bounded", options={"xatol": 1e-12})
        if -r.fun > vs[k]:
            return float(-r.fun), float(r.x)
    return float(vs[k]), float(ts[k])


def _active(t: np.ndarray, vals: np.ndarray) -> tuple:
    """The intervals of ``t`` where |g|/scale < ACTIVE_TOL (a touch point: a zero-length one)."""
    on = np.abs(vals) < ACTIVE_TOL
    out, k = [], 0
    while k < on.size:
        if on[k]:
            j = k
            while j + 1 < on.size and on[j + 1]:
                j += 1
            out.append((float(t[k]), float(t[j])))
            k = j + 1
        else:
            k += 1
    return tuple(out)


def worst_violation(reports) -> float:
    return max((r.violation for r in reports), default=0.0)
