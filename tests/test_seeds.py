"""The seed problems end to end: the Fig. 1 loop, the finish and the replay.

References are in tests/data/references.json (see its _about); the harmonic
oscillator's comes from the closed form in analytic.py.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from analytic import harmonic_oscillator_optimum
from toc_cli.pipeline import loop_control, solve_problem
from toc_cli.problem import load_problem
from toc_cli.verify import replay

REFS = json.loads((Path(__file__).parent / "data" / "references.json").read_text())


def _ref(name):
    if name == "harmonic_oscillator":
        return harmonic_oscillator_optimum()[0]
    return REFS[name]["tf"]


def _paper(p):
    return [e["tf"] for e in p.literature if e["method"].startswith("Paper")][0]


def _check_final(out, ref):
    fin = out.final
    assert fin.finish == "ok", fin.finish
    assert abs(fin.tf - ref) / ref < 1e-8, (fin.tf, ref)
    assert fin.replay.terminal_miss <= 1e-8
    assert fin.verified


@pytest.mark.slow
@pytest.mark.parametrize("name", ["harmonic_oscillator", "robot_arm"])
def test_seed_form1(problems_dir, name):
    """Systems of form (1): the loop gets within 1e-4 of the true optimum."""
    p = load_problem(problems_dir / f"{name}.yaml")
    out = solve_problem(p, strategy="paper")
    assert out.status == "converged", out.loop.message
    ref = _ref(name)
    assert abs(out.loop.tf - ref) / ref < 1e-4, (out.loop.tf, ref)
    assert out.loop.tf <= _paper(p) * (1 + 1e-6)
    b = out.loop.best
    r = replay(p, loop_control(out), b.tf, max_step=b.tf / 4000)
    assert r.terminal_miss < 1e-4          # the loop's control really reaches the target
    _check_final(out, ref)
    if p.m > 1:
        assert len(out.loop.R_history) > 1 and not np.allclose(out.loop.R_history[-1], p.solver.R)


@pytest.mark.slow
def test_seed_spring_mass(problems_dir):
    """Smoothed model (eq. 32) for the loop; true sign() for the finish; both reported."""
    p = load_problem(problems_dir / "double_spring_mass.yaml")
    out = solve_problem(p, strategy="paper")
    assert out.status == "converged", out.loop.message
    ref_s = REFS["double_spring_mass"]["smoothed_tf"]
    assert abs(out.loop.tf - ref_s) / ref_s < 1e-4
    assert out.loop.tf <= _paper(p) * (1 + 1e-4)
    sm = out.final.smoothed
    assert sm["finish"] == "ok" and abs(sm["tf"] - ref_s) / ref_s < 1e-6 and sm["terminal_miss"] < 1e-8
    _check_final(out, _ref("double_spring_mass"))


@pytest.mark.slow
def test_seed_f8(problems_dir):
    """F-8 as printed: the paper's control law (B of eq. 37) beats the paper's tf; the
    finish reaches the five-switch local optimum of the true model."""
    p = load_problem(problems_dir / "f8_aircraft.yaml")
    out = solve_problem(p, strategy="paper")
    assert out.status == "converged", out.loop.message
    ref = _ref("f8_aircraft")
    assert ref <= out.loop.tf <= _paper(p)
    _check_final(out, ref)
    assert out.final.necessary["consistent"]


@pytest.mark.slow
def test_f8_secant_law_loop(problems_dir):
    """With the secant control law the loop itself lands within 1e-4 of the optimum."""
    p = load_problem(problems_dir / "f8_aircraft.yaml", ["solver.control_law=secant"])
    out = solve_problem(p, finish=False, strategy="paper")
    ref = _ref("f8_aircraft")
    assert abs(out.loop.tf - ref) / ref < 1e-4
    assert out.final.finish == "off" and out.final.replay.terminal_miss < 1e-4


@pytest.mark.slow
@pytest.mark.parametrize("name", ["robot_arm", "double_spring_mass", "f8_aircraft"])
def test_seed_fast_strategy(problems_dir, name):
    """The default strategy hands over to the finish early and gets the same answer."""
    p = load_problem(problems_dir / f"{name}.yaml")
    out = solve_problem(p)
    _check_final(out, _ref(name))
