"""Independent replay: integrate the ORIGINAL dynamics under a given control.

The control is taken as a function of time only; the dynamics are the
problem's own expressions (true sign(), the full u² and u³ terms), not the
smoothed BVP model, and the integrator is DOP853 with tight tolerances.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..arrays import sorted_union
from ..model.ivp import solve_ivp
from ..model.pmp import original_dynamics, sign_functions
from ..model.problem import Problem
from ..settings import DEFAULT, VerifyTuning


@dataclass(frozen=True)
class Replay:
    """Replayed trajectory and terminal miss ‖x(tf) − xf‖ over the fixed states."""

    t: np.ndarray
    x: np.ndarray
    terminal_miss: float
    miss_vector: np.ndarray
    grid_x: np.ndarray | None = None
    grid: np.ndarray | None = None                 # the times of grid_x
    #: Why the integration stopped before tf ('' when it reached tf): a bound of the
    #: replay (``verify.replay_max_rhs``, ``verify.replay_max_seconds``) or a blow-up.
    stopped: str = ""
    #: Right-hand side evaluations the replay took.
    rhs_evaluations: int = 0

    def verified(self, tune: VerifyTuning = DEFAULT.verify) -> bool:
        return not self.stopped and self.terminal_miss <= tune.terminal_tol

    def miss_text(self) -> str:
        """The terminal miss for a message: the number, or why the replay did not reach tf."""
        return self.stopped if self.stopped else f"{self.terminal_miss:.1e}"


class _ReplayBound(Exception):
    """A bound of the replay was reached (the message names it)."""


def replay_bang_bang(problem: Problem, values, switches, tf: float, on_grid: bool = True,
                     tune: VerifyTuning = DEFAULT.verify) -> Replay:
    """Replay a bang-bang control (arc values and switch times per control).

    Integration restarts at every switch and the control is constant in
    between.  ``on_grid``: also store the states on ``tune.grid_points``
    uniform times plus the switch times (``Replay.grid``, ``Replay.grid_x``).
    """
    from ..model.flow import control_at

    switch_times = [float(t) for sw in switches for t in sw]
    grid = sorted_union(np.linspace(0.0, tf, tune.grid_points), switch_times) if on_grid else None
    return replay(problem, PiecewiseConstant(lambda t: control_at(values, switches, t)), tf, breaks=switch_times,
                  grid=grid, tune=tune)


def replay_tabulated(problem: Problem, control, tf: float, grid=None,
                     tune: VerifyTuning = DEFAULT.verify) -> Replay:
    """Replay a smooth (tabulated or interpolated) control with steps of at most tf / loop_steps."""
    return replay(problem, Tabulated(control), tf, grid=grid, tune=tune)


class _Control:
    """u(t) with a kind that tells :func:`replay` how to integrate it."""

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, t):
        return self.fn(t)


class PiecewiseConstant(_Control):
    """A control that is constant between the replay's breaks (bang-bang): it is evaluated
    once per segment, at its midpoint."""


class Tabulated(_Control):
    """A smooth control known on a grid (or interpolated): integrated with steps of at most
    tf / ``verify.loop_steps``, so that no detail between its samples is stepped over."""


def replay(problem: Problem, control, tf: float, breaks=(), grid=None, *,
           tune: VerifyTuning = DEFAULT.verify) -> Replay:
    """Integrate ẋ = f(x, control(t)) from x0 over [0, tf].

    Parameters
    ----------
    control : callable, PiecewiseConstant or Tabulated
        t (float) -> u, shape (m,); its kind says how it is integrated (see those classes).
    breaks : sequence of float
        Times where the control is discontinuous (switch times); integration restarts there.
    grid : array or None
        Times on which ``Replay.grid_x`` is filled.

    The replay is bounded by ``tune.replay_max_rhs`` right-hand side evaluations and
    ``tune.replay_max_seconds`` seconds (a smoothed control replayed on sign()
    dynamics can chatter on a switching surface with steps of round-off size).  At
    a bound the integration stops there: the replay is not verified and
    ``Replay.stopped`` names the bound.
    """
    constant_between_breaks = isinstance(control, PiecewiseConstant)
    kw = {"max_step": tf / tune.loop_steps} if isinstance(control, Tabulated) else {}
    run = _Replayer(problem, control, tf, grid, kw, tune)
    x = np.asarray(problem.initial, float)
    edges = [0.0, *sorted(b for b in breaks if 0.0 < b < tf), tf]
    with np.errstate(all="ignore"):
        for a, b in zip(edges[:-1], edges[1:]):
            if b - a <= 0:
                continue
            if constant_between_breaks:
                run.seg_u = np.asarray(control((a + b) / 2), float).reshape(-1).tolist()
            try:
                x = run.segment(x, a, b)
            except _ReplayBound as bound:
                x, stopped = None, str(bound)
            else:
                stopped = "" if x is not None else f"the replay blew up in [{a:.6g}, {b:.6g}]"
            if x is None:
                return Replay(t=np.concatenate(run.path[0]), x=np.hstack(run.path[1]),
                              terminal_miss=float("inf"),
                              miss_vector=np.full(problem.n,
                                                  np.inf), stopped=stopped, rhs_evaluations=run.calls)
    fixed = list(problem.fixed)
    miss = x[fixed] - np.array([problem.final[i] for i in fixed])
    return Replay(t=np.concatenate(run.path[0]), x=np.hstack(run.path[1]),
                  terminal_miss=float(np.linalg.norm(miss)),
                  miss_vector=miss, grid_x=run.gx, grid=run.grid, rhs_evaluations=run.calls)


class _Replayer:
    """One replay: the bounded right-hand side, the path so far, the grid being filled."""

    def __init__(self, problem: Problem, control, tf: float, grid, kw: dict, tune: VerifyTuning):
        # scalar (not vectorized) original dynamics: one call per right-hand side evaluation
        self.f = original_dynamics(problem)
        self.control, self.tf, self.kw, self.tune = control, tf, kw, tune
        self.seg_u = None                  # the segment's constant control, or None
        self.calls = 0
        self.deadline = time.monotonic() + tune.replay_max_seconds
        self.grid = np.asarray(grid, float) if grid is not None else None
        self.gx = np.full((problem.n, self.grid.size), np.nan) if self.grid is not None else None
        x0 = np.asarray(problem.initial, float)
        self.path = ([np.array([0.0])], [x0[:, None]])
        self.events = _sign_events(problem)

    def rhs(self, t, xs):
        self.calls += 1
        tune, tf = self.tune, self.tf
        if self.calls > tune.replay_max_rhs:
            raise _ReplayBound(f"the replay stopped at t = {t:.6g} of tf = {tf:.6g}, at its bound of "
                               f"{tune.replay_max_rhs} right-hand side evaluations (verify.replay_max_rhs)")
        if self.calls % _CLOCK_EVERY == 0 and time.monotonic() > self.deadline:
            raise _ReplayBound(f"the replay stopped at t = {t:.6g} of tf = {tf:.6g}, at its bound of "
                               f"{tune.replay_max_seconds:g} s (verify.replay_max_seconds)")
        u = self.seg_u if self.seg_u is not None else np.asarray(self.control(t), float).reshape(-1).tolist()
        return self.f(*xs.tolist(), *u)

    def segment(self, x, a, b):
        """Integrate [a, b] (one arc of the control), restarting at sign() crossings; append
        to the path and fill the grid.  Returns x(b), or None on a blow-up."""
        tune, grid = self.tune, self.grid
        scale = max(1.0, self.tf)
        t = a
        restarts = 0
        while b - t > tune.segment_eps * scale:
            # after tune.max_restarts (chattering at a zero velocity) the rest of
            # the segment is integrated without stopping at crossings
            evs = (self.events or None) if restarts <= tune.max_restarts else None
            seg = solve_ivp(self.rhs, (t, b), x, method="DOP853", rtol=tune.rtol, atol=tune.atol,
                            events=evs, dense_output=grid is not None, **self.kw)
            if seg.status == -1 or not np.all(np.isfinite(seg.y)):
                return None
            t_new = seg.t[-1]
            if seg.status == 1 and t_new - t < tune.start_event_eps * scale:
                # the event fired at the start (we sit on the surface): step past it
                seg = solve_ivp(self.rhs, (t, min(b, t + tune.step_past * scale)), x, method="DOP853",
                                rtol=tune.rtol, atol=tune.atol, dense_output=grid is not None)
                t_new = seg.t[-1]
            restarts += 1
            if grid is not None and seg.sol is not None:
                inside = (grid >= t) & (grid <= t_new)
                if inside.any():
                    self.gx[:, inside] = seg.sol(grid[inside])
            x = seg.y[:, -1]
            self.path[0].append(seg.t[1:])
            self.path[1].append(seg.y[:, 1:])
            t = t_new
        if grid is not None and t < b:
            # the loop stops within segment_eps of b (e.g. a sign() event that fires just
            # before tf, where a target velocity of 0 is reached): grid times in (t, b] take x(t)
            rest = (grid > t) & (grid <= b) & np.isnan(self.gx[0])
            self.gx[:, rest] = x[:, None]
        return x


#: Right-hand side evaluations between two looks at the clock (time.monotonic costs as
#: much as a small right-hand side).
_CLOCK_EVERY = 64


def _sign_events(problem: Problem) -> list:
    """Terminal events g_j(x) = 0 of the sign() arguments: integration restarts where
    one crosses zero, so that the discontinuity of the friction force lies on a
    segment boundary."""
    events = []
    for g in sign_functions(problem)["point"]:

        def ev(t, xs, g=g):
            return g(*xs.tolist())[0]
        ev.terminal = True
        events.append(ev)
    return events


def piecewise_cubic(t, u, breaks):
    """u(t) by a cubic spline through the samples of each piece between ``breaks`` (the
    control is smooth inside a piece and jumps at its ends; samples at a break belong to
    the piece that starts there)."""
    from scipy.interpolate import CubicSpline

    inside = np.asarray(breaks, float)
    edges = np.r_[t[0], np.unique(inside[(inside > t[0]) & (inside < t[-1])]), t[-1] + 1.0]
    splines = []
    for a, b in zip(edges[:-1], edges[1:]):
        k = (t >= a) & (t < b)
        splines.append(CubicSpline(t[k], u[k], axis=0) if k.sum() >= 4 else (lambda tt, uu=u[k][0]: uu))

    def control(tt):
        j = min(int(np.searchsorted(edges, tt, side="right")) - 1, len(splines) - 1)
        return np.asarray(splines[j](tt), float)
    return control
