"""Every solve has a time limit (solver.time_limit, --time-limit): status timeout, exit 1,
the best result so far written, a one-line message naming the limit."""

import json
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import h5py
import pytest

from toc_cli.deadline import TimeLimit, time_limit
from toc_cli.model.problem import load_problem

DATA = Path(__file__).parent / "data"
PROBLEMS = Path(__file__).parents[1] / "problems"


def test_time_limit_raises_in_the_block_and_is_disarmed_after():
    t0 = time.perf_counter()
    with pytest.raises(TimeLimit):
        with time_limit(0.2) as dl:
            while True:
                sum(range(1000))
    assert dl.expired and 0.15 < time.perf_counter() - t0 < 2.0
    with time_limit(0.2) as dl:                       # ends in time: nothing fires later
        pass
    time.sleep(0.3)
    assert not dl.expired


def test_an_expiry_inside_a_held_block_is_recorded_not_raised():
    # the solve's wind-up (ending the direct job's child) runs held: a limit that expires
    # there must not escape solve_problem as an interrupt (exit 130, no result)
    with time_limit(0.05) as dl:
        with dl.held():
            t0 = time.perf_counter()
            while time.perf_counter() - t0 < 0.3:
                sum(range(1000))
        assert dl.expired
        sum(range(1000))                              # nothing pending fires after the hold
    with pytest.raises(TimeLimit):                    # and the same limit unheld raises
        with time_limit(0.05) as dl:
            with dl.held():
                pass
            while True:
                sum(range(1000))


def test_a_deferred_block_stops_on_the_limit_or_an_interrupt_and_raises_after_it():
    """Inside ``deferred`` (C code calling back into Python: IPOPT's iteration callback)
    neither the time limit nor Ctrl-C raises where the callback runs; ``stop`` says they
    came, and each is raised once the block ends."""
    import os
    import signal

    from toc_cli.deadline import deferred

    reached = []
    with pytest.raises(TimeLimit, match="time limit of 0.05 s"):
        with time_limit(0.05):
            with deferred() as held:
                t0 = time.perf_counter()
                while not held.stop and time.perf_counter() - t0 < 5:
                    sum(range(1000))
                reached.append(held.stop)
    assert reached == [True]
    with pytest.raises(KeyboardInterrupt):
        with deferred() as held:
            os.kill(os.getpid(), signal.SIGINT)
            t0 = time.perf_counter()
            while not held.stop and time.perf_counter() - t0 < 5:
                sum(range(1000))
            reached.append(held.stop)
    assert reached == [True, True]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler      # restored
    with deferred() as held:                                                  # nothing came
        pass
    assert not held.stop


def test_a_limit_that_fires_while_a_deferred_block_is_set_up_leaves_no_recorder(monkeypatch):
    """The handlers are swapped inside the block's try: a limit (or SIGTERM's handler)
    that raises between two swaps still restores the first one.  And a time limit whose
    timer cannot be set leaves no entry among the active limits."""
    import signal

    from toc_cli import deadline
    from toc_cli.deadline import deferred

    real = signal.signal
    calls = []

    def flaky(sig, handler):
        calls.append(sig)
        got = real(sig, handler)
        if len(calls) == 1:                      # the limit fires just after the first swap
            raise TimeLimit("fired during the set-up")
        return got

    monkeypatch.setattr(deadline.signal, "signal", flaky)
    with pytest.raises(TimeLimit, match="set-up"):
        with deferred():
            pass
    monkeypatch.setattr(deadline.signal, "signal", real)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    before = signal.getsignal(signal.SIGALRM)
    with pytest.raises((OverflowError, ValueError)):
        with time_limit(1e300):
            pass
    assert deadline._ACTIVE == [] and signal.getsignal(signal.SIGALRM) is before


def test_the_limit_is_raised_after_an_unconstrained_ipopt_solve_not_swallowed_in_it():
    """CasADi runs Python's signal handlers inside the IPOPT call (its interrupt check):
    the limit's exception became IPOPT's NonIpopt_Exception_Thrown, the solve returned a
    failure and the block went on without a limit.  Now it is raised after the call."""
    from toc_cli.candidates.direct import _Transcription, straight_line_guess
    from toc_cli.settings import DEFAULT

    p = load_problem(PROBLEMS / "zermelo.yaml")
    tune = replace(DEFAULT.direct, intervals=400)                 # about 0.4 s of IPOPT
    tr = _Transcription(p, {}, tune)
    assert tr._stop is None                                       # no iteration callback
    tr.set_guess(*straight_line_guess(p, p.solver.tf0, tune.intervals))
    went_on = []
    with pytest.raises(TimeLimit):
        with time_limit(0.05):
            tr.solve("straight line", time.perf_counter())
            went_on.append(True)
    assert went_on == []


def test_a_constrained_direct_solve_keeps_the_time_limit(tmp_path):
    """IPOPT on a constrained NLP runs with an iteration callback: the time limit stops it
    within an iteration and the solve ends as a timeout (the limit was swallowed by the
    callback, and the solve ran on for a minute)."""
    f = tmp_path / "unreachable_climb.yaml"
    f.write_text("name: unreachable_climb\nstates: [x, y, vx, vy]\ncontrols: [b]\n"
                 "dynamics: {x: vx, y: vy, vx: 2*cos(b), vy: 2*sin(b) - 0.5}\n"
                 "bounds: {b: [-pi, pi]}\nconstraints: ['vy <= 0.35*vx']\n"
                 "initial: {x: 0, y: 0, vx: 0, vy: 0}\nfinal: {x: 4, y: 1.5, vx: 1, vy: 0}\nsolver: {tf0: 3}\n")
    r, wall = _solve([f, "--time-limit", "4", "--json", "-o", tmp_path / "r.h5"])
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert r.returncode == 1 and s["status"] == "timeout" and "time limit of 4 s" in s["message"], s
    assert wall < 30


def _solve(args, timeout=120):
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "solve", *map(str, args)], capture_output=True,
                       text=True, timeout=timeout)
    return r, time.perf_counter() - t0


@pytest.mark.slow
def test_stiff_system_stops_at_the_time_limit(tmp_path):
    r, wall = _solve([DATA / "stiff.yaml", "-o", tmp_path / "s.h5", "--time-limit", "3"])
    assert r.returncode == 1, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("no solution: --time-limit: the time limit of 3 s"), last
    assert "Traceback" not in r.stderr
    assert wall < 3 + 10                               # the limit, plus start-up and teardown
    r, _ = _solve([DATA / "stiff.yaml", "-o", tmp_path / "s.h5", "--time-limit", "3", "--json"])
    s = json.loads(r.stdout)                           # --json readers get one object
    assert r.returncode == 1 and s["status"] == "timeout" and s["tf"] is None


@pytest.mark.slow
def test_timeout_keeps_the_best_feasible_result(tmp_path):
    """The paper's loop on a chain of 18 integrators (36 equations) takes far longer than
    7 s, and its first feasible solution comes after 1-3 s; stopped at 7 s, the loop's
    last feasible solution is written with status timeout (yaml solver.time_limit).  (The
    spring-mass's paper loop, 6-8 s since the banded collocation, is too close to it.)"""
    from analytic import chain_yaml

    f = tmp_path / "chain18.yaml"
    f.write_text(chain_yaml(18))
    out = tmp_path / "sm.h5"
    r, wall = _solve([f, "--strategy", "paper", "--set", "solver.time_limit=7", "-o", out, "--json"])
    assert r.returncode == 1, r.stderr
    s = json.loads(r.stdout)
    assert s["status"] == "timeout" and "solver.time_limit: the time limit of 7 s" in s["message"]
    assert s["tf"] is not None and s["bvp_solves"] > 1
    with h5py.File(out) as h5:
        assert h5.attrs["status"] == "timeout" and "trajectory" in h5
    assert wall < 7 + 10
