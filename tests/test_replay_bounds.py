"""Every replay is bounded (verify.replay_max_rhs, verify.replay_max_seconds): a control
that keeps the state on a sign() surface makes the integration chatter there with
steps of round-off size, and the replay must stop, say which bound it hit and not
verify, instead of running for minutes."""

import subprocess
import sys
import time
from dataclasses import replace

import h5py
import numpy as np

from toc_cli.check.replay import replay_bang_bang, replay_tabulated
from toc_cli.model.problem import problem_from_text
from toc_cli.settings import DEFAULT

#: A block with Coulomb friction 1 pushed by |u| < 1 from rest sticks at v = 0: the
#: true sign() dynamics chatter on v = 0 for ever (v' = u - sign(v) changes sign there).
STICK = """\
name: stick
states: [x, v]
controls: [u]
dynamics: {x: v, v: u - sign(v)}
bounds: {u: [-2, 2]}
initial: {x: 0, v: 0}
final: {x: 1, v: 0}
solver: {tf0: 3}
"""


def _sticking(t):
    return np.array([0.5])


def test_replay_stops_at_its_bound_of_rhs_evaluations():
    p = problem_from_text(STICK)
    tune = replace(DEFAULT.verify, replay_max_rhs=20_000)
    t0 = time.perf_counter()
    rep = replay_tabulated(p, _sticking, 3.0, tune=tune)
    assert time.perf_counter() - t0 < 20
    assert not rep.verified(tune)
    assert rep.rhs_evaluations == 20_001
    assert "20000 right-hand side evaluations (verify.replay_max_rhs)" in rep.stopped
    assert rep.miss_text() == rep.stopped


def test_replay_stops_at_its_bound_of_seconds():
    p = problem_from_text(STICK)
    tune = replace(DEFAULT.verify, replay_max_rhs=10**12, replay_max_seconds=0.5)
    t0 = time.perf_counter()
    rep = replay_tabulated(p, _sticking, 3.0, tune=tune)
    wall = time.perf_counter() - t0
    assert 0.5 <= wall < 5
    assert not rep.verified(tune) and "0.5 s (verify.replay_max_seconds)" in rep.stopped


def test_bang_bang_replay_is_bounded_too_and_a_normal_one_is_not_stopped():
    p = problem_from_text(STICK)
    tune = replace(DEFAULT.verify, replay_max_rhs=20_000)
    rep = replay_bang_bang(p, [np.array([0.5])], [np.array([])], 3.0, on_grid=False, tune=tune)
    assert not rep.verified(tune) and "verify.replay_max_rhs" in rep.stopped
    # u = +2 then -2: from rest to rest with v > 0, v' = 1 for t1 then -3 for t1/3,
    # x(tf) = t1^2/2 + t1^2/6 = 1: t1 = sqrt(3/2).
    t1 = np.sqrt(1.5)
    rep = replay_bang_bang(p, [np.array([2.0, -2.0])], [np.array([t1])], t1 + t1 / 3, on_grid=False)
    assert rep.stopped == "" and rep.verified(), rep.terminal_miss


def _tabulated_result(path, yaml_text, t, u):
    """A result file with a tabulated control, in the layout toc solve writes."""
    with h5py.File(path, "w") as h5:
        h5.attrs["problem_yaml"] = yaml_text
        h5.attrs["settings"] = "{}"
        g = h5.create_group("trajectory")
        g["t"] = t
        g["controls"] = u


def test_verify_command_stops_at_its_time_limit(tmp_path):
    out = tmp_path / "stick.h5"
    t = np.linspace(0.0, 3.0, 301)
    _tabulated_result(out, STICK, t, np.full((t.size, 1), 0.5))
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "verify", str(out), "--time-limit", "1"],
                       capture_output=True, text=True, timeout=120)
    wall = time.perf_counter() - t0
    assert r.returncode == 1, r.stderr
    assert "NOT verified" in r.stdout and "1 s (--time-limit)" in r.stdout, r.stdout
    assert "Traceback" not in r.stderr
    assert wall < 1 + 15                     # the limit, plus start-up (sympy, scipy)


def test_a_solve_whose_replays_all_stop_goes_on_and_says_which_bound():
    """Every replay of a solve is bounded (the tuning it is given): the solve ends, the
    answer is not verified, and the summary names the bound."""
    from conftest import ROOT

    from toc_cli.io.summary import make_summary
    from toc_cli.jsonout import dumps
    from toc_cli.model.problem import load_problem
    from toc_cli.settings import SolveOptions
    from toc_cli.solve.pipeline import solve_problem

    p = load_problem(ROOT / "tests" / "data" / "double_integrator.yaml")
    bounded = replace(DEFAULT, verify=replace(DEFAULT.verify, replay_max_rhs=50))
    # floating point only (a linear problem's candidates are otherwise evaluated again in
    # ball arithmetic, whose replay counts no right-hand sides)
    opts = SolveOptions(direct=False, tuning=replace(bounded, exact=replace(DEFAULT.exact, enabled=False)))
    out = solve_problem(p, opts)
    assert str(out.status) == "unverified" and not out.final.verified
    s = make_summary(out, "unused.h5", opts)
    assert "50 right-hand side evaluations (verify.replay_max_rhs)" in s["replay_stopped"]
    assert '"terminal_miss": null' in dumps(s)
    # with the exact evaluation, the same bounds end in an exact replay of the optimum
    out = solve_problem(p, SolveOptions(direct=False, tuning=bounded))
    assert str(out.status) == "converged" and out.final.replay.terminal_miss < 1e-25
    assert "ball arithmetic" in out.final.finish_reason
