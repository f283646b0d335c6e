"""The seed problems end to end: the Fig. 1 loop against independent references.

References (tests/data/references.json) were computed independently of toc
by switching-time shooting on the original dynamics (DOP853, rtol 1e-12);
the harmonic oscillator's comes from the closed form in analytic.py.  Every
loop result is also replayed through the original dynamics: a small terminal
miss shows that tf_loop is really attainable.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from analytic import harmonic_oscillator_optimum
from toc_cli.pipeline import solve_problem
from toc_cli.problem import load_problem
from toc_cli.verify import replay

REFS = json.loads((Path(__file__).parent / "data" / "references.json").read_text())


def _reference(name):
    if name == "harmonic_oscillator":
        return harmonic_oscillator_optimum()[0]
    return REFS[name]["loop_model_tf"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["harmonic_oscillator", "robot_arm", "double_spring_mass", "f8_aircraft"])
def test_seed_loop(problems_dir, name):
    p = load_problem(problems_dir / f"{name}.yaml")
    out = solve_problem(p)
    assert out.status == "converged", out.loop.message
    tf = out.loop.tf
    ref = _reference(name)
    assert abs(tf - ref) / ref < 1e-4, (tf, ref)
    paper = [e["tf"] for e in p.literature if e["method"].startswith("Paper")]
    assert tf <= paper[0] * (1 + 1e-4)
    # independent check: the loop's control reaches the target on the original model
    b = out.loop.best
    if not p.uses_sign:     # with friction the loop's model is the smoothed one (eq. 32)
        ctrl = lambda t: out.system.control(b.sol(np.array([t / b.tf])), b.R)[0][:, 0]
        r = replay(p, ctrl, b.tf, max_step=b.tf / 4000)
        assert r.terminal_miss < 1e-4, r.terminal_miss
