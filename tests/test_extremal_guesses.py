"""The direct candidate's last guesses: motions of the canonical system (eqs 8–10) from
sampled costate directions (toc_cli.candidates.direct.extremal_guesses)."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from toc_cli.model.problem import load_problem, problem_from_text
from toc_cli.settings import DEFAULT

casadi = pytest.importorskip("casadi")

from toc_cli.candidates.direct import _Transcription, extremal_guesses, solve_direct  # noqa: E402
from toc_cli.solve.pipeline import solve_problem  # noqa: E402

DATA = Path(__file__).parent / "data"

#: The double well's minimum time, found independently of toc: a CasADi collocation
#: (400 intervals) from a sign(v) feedback rollout, its 13 switch times refined by a
#: switching-time NLP and Newton on the KKT conditions with scipy's DOP853, then checked
#: against the minimum principle (H constant to 5e-11, no wrong-sign switching function).
#: Two starts gave 35.05522189584062 and 35.05522189584111.
DOUBLE_WELL_TF = 35.05522189584062

DOUBLE_INTEGRATOR = """
name: double_integrator
states: [x, v]
controls: [u]
dynamics: {x: v, v: u}
bounds: {u: [-1, 1]}
initial: {x: 1, v: 0}
final: {x: 0, v: 0}
solver: {tf0: 4}
"""


def test_the_closest_motion_of_the_double_integrator_is_its_extremal():
    """From (1, 0) to rest, |u| <= 1: the optimum is u = -1 then +1, switching at t = 1, tf = 2,
    the costate direction p(0) = (1, 1)/sqrt(2) (p2 = p2(0) - p1 t changes sign at t = 1), one of
    the 32 evenly spread directions.  The closest motion must be that one: wrong signs in
    the costate equation or in the control law give other motions."""
    p = problem_from_text(DOUBLE_INTEGRATOR)
    tune = replace(DEFAULT.direct, extremal_rollouts=32)
    tr = _Transcription(p, {}, tune)
    motions = extremal_guesses(p, tr, p.solver.tf0, tune.intervals, tune)
    assert len(motions) == tune.extremal_tries
    best = motions[0]
    T = best.tf / (1 + tune.extremal_margin)
    step = tune.extremal_horizon * p.solver.tf0 / (40 * tune.intervals)     # the cut's time grid
    assert abs(T - 2.0) <= step, T
    assert best.switches == 1
    assert np.max(np.abs(best.x(np.array([1.0]))[:, 0] - [0.0, 0.0])) < 5e-3
    u = best.u(np.array([0.1, 0.4, 0.6, 0.9]))[0]
    assert np.array_equal(u, [-1.0, -1.0, 1.0, 1.0]), u
    tf, xs, ug = best.guess(tune.intervals)
    assert tf == best.tf and ug.shape == (1, tune.intervals)


def test_the_double_well_is_solved_only_through_the_extremal_guesses():
    """A double-well oscillator that must pump energy over many swings: every other guess
    of the direct candidate (straight line, its perturbation, the rollouts at the bounds)
    ends in IPOPT's local infeasibility; the extremal guesses give a solution, and the
    whole solve converges at the independent reference."""
    p = load_problem(DATA / "duffing_double_well.yaml")
    without = solve_direct(p, {}, None, replace(DEFAULT.direct, extremal_rollouts=0))
    assert not without.ok
    out = solve_problem(p)
    assert out.status == "converged", out.message
    assert abs(out.tf - DOUBLE_WELL_TF) <= 1e-9 * DOUBLE_WELL_TF, (out.tf, DOUBLE_WELL_TF)
