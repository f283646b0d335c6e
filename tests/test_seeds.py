"""The seed problems through the paper's method itself: the Fig. 1 loop's own tf,
the R updates, the eq. 32 smoothed model, the F-8 control laws.

The final answers (finish, replay, structure) of every seed with both strategies
are checked in test_cases.py against the known-answer library (cases.py:
tests/data/references.json and, for the harmonic oscillator, analytic.py).
"""

import numpy as np
import pytest
from cases import BY_NAME, REFERENCES, solved

from toc_cli.check.replay import Tabulated, replay
from toc_cli.model.problem import load_problem
from toc_cli.solve.pipeline import loop_control, solve_problem


def _paper(p):
    return [e["tf"] for e in p.literature if e["method"].startswith("Paper")][0]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["harmonic_oscillator", "robot_arm"])
def test_seed_form1(name):
    """Systems of form (1): the loop gets within 1e-4 of the true optimum."""
    case = BY_NAME[name]
    out = solved(case, "paper")
    p = out.problem
    assert out.status == "converged", out.loop.message
    assert abs(out.loop.tf - case.tf) / case.tf < 1e-4, (out.loop.tf, case.tf)
    assert out.loop.tf <= _paper(p) * (1 + 1e-6)
    b = out.loop.best
    r = replay(p, Tabulated(loop_control(out)), b.tf)             # steps of at most tf / 4000
    assert r.terminal_miss < 1e-4          # the loop's control really reaches the target
    if p.m > 1:
        assert len(out.loop.R_history) > 1 and not np.allclose(out.loop.R_history[-1], p.solver.R)


@pytest.mark.slow
def test_seed_spring_mass():
    """Smoothed model (eq. 32) for the loop and its own finish; the true sign() answer
    is the case double_spring_mass in cases.py."""
    out = solved(BY_NAME["double_spring_mass"], "paper")
    p = out.problem
    assert out.status == "converged", out.loop.message
    ref_s = REFERENCES["double_spring_mass"]["smoothed_tf"]
    assert abs(out.loop.tf - ref_s) / ref_s < 1e-4
    assert out.loop.tf <= _paper(p) * (1 + 1e-4)
    sm = out.final.smoothed
    assert sm.finish == "ok" and abs(sm.tf - ref_s) / ref_s < 1e-6 and sm.terminal_miss < 1e-8


@pytest.mark.slow
def test_seed_f8():
    """F-8 as printed: the paper's control law (B of eq. 37) beats the paper's tf and
    stays above the five-switch local optimum that the finish reaches."""
    case = BY_NAME["f8_aircraft"]
    out = solved(case, "paper")
    assert out.status == "converged", out.loop.message
    assert case.tf <= out.loop.tf <= _paper(out.problem)


@pytest.mark.slow
def test_f8_secant_law_loop(problems_dir):
    """With the secant control law the loop itself lands within 1e-4 of the optimum."""
    p = load_problem(problems_dir / "f8_aircraft.yaml", ["solver.control_law=secant"])
    out = solve_problem(p, finish=False, strategy="paper")
    ref = BY_NAME["f8_aircraft"].tf
    assert abs(out.loop.tf - ref) / ref < 1e-4
    assert out.final.finish == "off" and out.final.replay.terminal_miss < 1e-4
