"""What a new user meets first: x0 = x_f, the words of a converged or timed-out solve."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from toc_cli.model.problem import load_problem
from toc_cli.solve.pipeline import solve_problem

ROOT = Path(__file__).resolve().parents[1]
HO = ROOT / "problems" / "harmonic_oscillator.yaml"


def _strict(text: str) -> dict:
    def refuse(c):
        raise ValueError(f"non-strict JSON constant {c}")
    return json.loads(text, parse_constant=refuse)


def _solve(*args, tmp_path):
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "solve", *map(str, args), "-o", str(tmp_path / "r.h5"),
                        "--json"], capture_output=True, text=True, timeout=300, cwd=ROOT)
    return r, _strict(r.stdout.strip().splitlines()[-1])


def test_start_at_the_target_is_tf_zero_at_once(tmp_path):
    """x0 = x_f: tf = 0, converged, no BVP solve (it took 26 solves to 3.7e-9 before)."""
    r, s = _solve(HO, "--set", "initial.x1=0", "--set", "initial.x2=0", tmp_path=tmp_path)
    assert r.returncode == 0, r.stderr
    assert s["status"] == "converged" and s["tf"] == 0.0 and s["bvp_solves"] == 0
    assert s["terminal_miss"] == 0.0
    v = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "verify", str(tmp_path / "r.h5")],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert v.returncode == 0, v.stdout + v.stderr


def test_free_final_states_at_the_start_count_as_met(tmp_path):
    """Only the fixed final states must match: a free one may be anything."""
    f = tmp_path / "free.yaml"
    f.write_text("name: free\nstates: [x, v]\ncontrols: [u]\ndynamics: {x: v, v: u}\nbounds: {u: [-1, 1]}\n"
                 "initial: {x: 0, v: 0.5}\nfinal: {x: 0}\nsolver: {tf0: 5}\n")
    out = solve_problem(load_problem(f))
    assert str(out.status) == "converged" and out.final.tf == 0.0


def test_a_converged_message_is_not_loop_jargon():
    out = solve_problem(load_problem(HO))
    assert str(out.status) == "converged"
    assert "handed" not in out.message and "level i" not in out.message


def test_a_timeout_in_the_loop_says_what_the_result_is(tmp_path):
    """A time limit that stops the loop: its last feasible tf is the result, and the words
    say so (not 'no solution', not 'no answer')."""
    # the verbatim Fig. 1 loop with a small step (about 1450 BVP solves, 12 s on a quiet
    # 2-core machine), so a 2 s limit falls inside the loop whatever the machine's speed
    r, s = _solve(ROOT / "problems" / "double_spring_mass.yaml", "--strategy", "paper",
                  "--set", "solver.delta=0.002", "--set", "solver.alpha=0.0001",
                  "--time-limit", "2", tmp_path=tmp_path)
    assert s["status"] == "timeout" and r.returncode == 1
    if s["tf"] is None:
        pytest.skip("the machine did not reach the first feasible solve in 2 s")
    assert "last feasible tf" in s["message"] and "not verified" in s["message"]
    assert "no solution" not in r.stderr and "no answer" not in s["message"]


ROCKET_BOUNDED_ANGLE = """name: rocket_bounded_angle
states: [x, y, vx, vy]
controls: [beta]
constants: {a: 2, g: 1}
dynamics: {x: vx, y: vy, vx: a*cos(beta), vy: a*sin(beta) - g}
bounds: {beta: [-0.9, 1.3]}
initial: {x: 0, y: 0, vx: 0, vy: 0}
final: {y: 1, vx: 1.5, vy: 0}
solver: {tf0: 3}
"""


def test_a_loop_started_from_the_direct_candidate_does_not_blame_solver_tf0():
    """The linear model is not controllable here, so the loop starts from the direct
    candidate at its own tf0 (1.1 × its tf, not the file's 3); when that TPBVP has no
    solution, the message says where tf0 came from instead of advising a larger solver.tf0."""
    from toc_cli.io.summary import make_summary
    from toc_cli.model.problem import problem_from_text

    s = make_summary(solve_problem(problem_from_text(ROCKET_BOUNDED_ANGLE)), "")
    assert s["status"] == "converged", s["message"]
    assert "solver.tf0" not in s["message"]
    if "seed loop found no solution" in s["message"]:
        assert "direct candidate's warm start" in s["message"]
