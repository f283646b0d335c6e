"""Independent replay: integrate the ORIGINAL dynamics under a given control.

The control is taken as a function of time only; the dynamics are the
problem's own expressions (true sign(), the full u² and u³ terms), not the
smoothed BVP model, and the integrator is DOP853 with tight tolerances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .pmp import true_dynamics
from .problem import Problem


@dataclass(frozen=True)
class Replay:
    """Replayed trajectory and terminal miss ‖x(tf) − xf‖ over the fixed states."""

    t: np.ndarray
    x: np.ndarray
    terminal_miss: float
    miss_vector: np.ndarray


def replay(problem: Problem, control, tf: float, breaks=(), rtol: float = 1e-11,
           atol: float = 1e-12, max_step: float | None = None) -> Replay:
    """Integrate ẋ = f(x, control(t)) from x0 over [0, tf].

    Parameters
    ----------
    control : callable
        t (float) -> u, shape (m,).
    breaks : sequence of float
        Times where the control is discontinuous; integration restarts there.
    """
    f = true_dynamics(problem)
    x = np.asarray(problem.initial, float)

    def rhs(t, xs):
        u = np.asarray(control(t), float).reshape(-1)
        return f(*xs[:, None], *u[:, None])[:, 0, 0]

    edges = [0.0, *sorted(b for b in breaks if 0.0 < b < tf), tf]
    ts, xs = [np.array([0.0])], [x[:, None]]
    with np.errstate(all="ignore"):
        for a, b in zip(edges[:-1], edges[1:]):
            if b - a <= 0:
                continue
            kw = {"max_step": max_step} if max_step else {}
            # Evaluate the control strictly inside the segment.
            seg = solve_ivp(rhs, (a, b), x, method="DOP853", rtol=rtol, atol=atol, **kw)
            if seg.status != 0 or not np.all(np.isfinite(seg.y)):
                miss = np.full(problem.n, np.inf)
                return Replay(t=np.concatenate(ts), x=np.hstack(xs), terminal_miss=float("inf"),
                              miss_vector=miss)
            x = seg.y[:, -1]
            ts.append(seg.t[1:])
            xs.append(seg.y[:, 1:])
    fixed = list(problem.fixed)
    xf = np.array([problem.final[i] for i in fixed])
    miss = x[fixed] - xf
    return Replay(t=np.concatenate(ts), x=np.hstack(xs), terminal_miss=float(np.linalg.norm(miss)),
                  miss_vector=miss)
