"""Candidates beside the seed's loop (issue 10): the direct warm start where the linear
model is uncontrollable, the direct candidate where the loop ends on a worse extremal,
and the honest status of an answer that cannot be verified."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from analytic import quadratic_gain_optimum
from cases import BY_NAME, REFERENCES, solved

from toc_cli.loop.prepare import controllable
from toc_cli.model.pmp import linearize
from toc_cli.model.problem import load_problem
from toc_cli.solve.pipeline import solve_problem

pytest.importorskip("casadi")
DATA = Path(__file__).parent / "data"
PROBLEMS = Path(__file__).parents[1] / "problems"


def test_kalman_rank():
    p = load_problem(DATA / "quadratic_gain.yaml")
    ok, rank = controllable(*linearize(p))
    assert not ok and rank == 0                          # B = 0 at the midpoint x = 0
    ok, rank = controllable(*linearize(load_problem(DATA / "double_integrator.yaml")))
    assert ok and rank == 2


def _chain(n):
    A, B = np.diag(np.ones(n - 1), 1), np.zeros((n, 1))
    B[-1] = 1.0
    return A, B


def _springs(N):
    """N unit masses, unit springs, a wall on the left, the force on the last mass."""
    K = -2 * np.eye(N) + np.diag(np.ones(N - 1), 1) + np.diag(np.ones(N - 1), -1)
    K[-1, -1] = -1.0
    A = np.block([[np.zeros((N, N)), np.eye(N)], [K, np.zeros((N, N))]])
    B = np.zeros((2 * N, 1))
    B[-1] = 1.0
    return A, B


def _with_free_block(A, B, F):
    """(A, B) and a decoupled block F that no control reaches: uncontrollable."""
    n, k = A.shape[0], F.shape[0]
    A2 = np.zeros((n + k, n + k))
    A2[:n, :n], A2[n:, n:] = A, F
    return A2, np.vstack([B, np.zeros((k, B.shape[1]))])


def test_controllability_of_large_models_is_not_lost_to_the_kalman_matrix_conditioning():
    """The Kalman matrix of a 40-state chain is numerically rank deficient (its columns grow
    like ‖A‖^k); the PBH test shows these models controllable, and still finds the
    uncontrollable mode of each model with a decoupled block, a repeated eigenvalue
    included (a free double integrator beside the chain: both at λ = 0)."""
    for A, B in (_chain(24), _chain(40), _springs(10), _springs(20)):
        assert controllable(A, B) == (True, A.shape[0])
    osc = np.array([[0.0, 1.0], [-1.0, 0.0]])          # the same frequency as one spring mode or not
    for A, B, F in ((*_springs(20), osc), (*_chain(40), np.array([[0.0, 1.0], [0.0, 0.0]])),
                    (*_chain(30), np.array([[-0.5]])), (*_springs(3), np.zeros((1, 1)))):
        ok, rank = controllable(*_with_free_block(A, B, F))
        assert not ok and rank < A.shape[0] + F.shape[0]


@pytest.mark.slow
def test_uncontrollable_linear_model_gets_the_direct_warm_start():
    """The linear model at the midpoint has B = 0: the loop starts from the direct candidate
    and the answer is the closed form; the paper's loop alone (linear warm start) fails."""
    p = load_problem(DATA / "quadratic_gain.yaml")
    out = solve_problem(p)
    assert out.warm_start_source == "direct candidate"
    assert any("not controllable" in w for w in out.warnings)
    assert out.status == "converged", out.message
    exact = quadratic_gain_optimum()
    assert abs(out.tf - exact) <= 1e-9 * exact, (out.tf, exact)
    assert out.loop.best is not None                     # the loop itself ran from the direct start
    paper = solve_problem(p, strategy="paper")
    assert paper.status == "failed"


@pytest.mark.slow
def test_direct_candidate_beats_the_loops_local_extremal():
    """Two-link arm: the loop's branch ends on a worse extremal (about 5.32); the direct
    candidate's structure finishes at the independent reference.  Fails if only the loop runs.
    The loop's row is its finished structure, or (once the direct candidate is verified
    first) a yield to it, far above the reference either way."""
    p = load_problem(PROBLEMS / "two_link_arm.yaml")
    ref = REFERENCES["two_link_arm"]["tf"]
    loop_only = solve_problem(p, direct=False)
    assert loop_only.tf > ref * 1.2                      # the seed's method alone is 36% off
    out = solved(BY_NAME["two_link_arm"], "fast")          # the same solve as the case's
    assert out.status == "converged" and out.final.source == "direct"
    assert abs(out.tf - ref) <= 1e-8 * ref, (out.tf, ref)
    rows = {c.source: c for c in out.final.candidates}
    loop = rows["loop"]
    assert loop.tf > ref * 1.2
    if loop.accepted:             # the loop's structure finished before the direct candidate was verified
        assert "the seed loop's structure finishes at" in out.message
    else:                         # or the loop yielded to the verified direct candidate
        assert "above the direct candidate's verified extremal" in loop.reason, loop.reason


@pytest.mark.slow
def test_slew_against_the_literature():
    """Bilimoria & Wie 1993: 3.2430 (not the eigenaxis manoeuvre's 2·sqrt(pi) = 3.5449)."""
    out = solved(BY_NAME["spacecraft_slew"], "fast")       # the same solve as the case's
    assert out.status == "converged", out.message
    assert abs(out.tf - 3.2430) < 1e-4, out.tf
    assert out.final.verified


@pytest.mark.slow
def test_slew_with_its_degenerate_terminal_condition_is_checked_at_the_optimum():
    """q3(tf) = 1 on |q| = 1 has a vanishing gradient at the target, so ν (growing like
    1/q4(tf)) is not defined at the optimum, and its inaccuracy made the check refute the
    exact answer (H spread 0.88) and accept a finish 2e-7 above it.  The costate is then
    the least-norm one over every state: the answer is the independent reference to 1e-9,
    consistent, and the check says what it did."""
    ref = REFERENCES["spacecraft_slew"]["tf"]
    out = solved(BY_NAME["spacecraft_slew"], "fast")
    assert out.status == "converged", out.message
    assert abs(out.tf - ref) / ref < 1e-9, (out.tf, ref)
    nec = out.final.necessary
    assert nec.consistent and nec.hamiltonian_spread < 1e-8
    assert "rank-deficient" in nec.reason


@pytest.mark.slow
def test_unverified_answer_exits_1(tmp_path):
    """Without the finish the answer is the loop's smooth control: its replay misses the
    target by more than 1e-8, so the status is unverified, exit 1, and the result is written."""
    out = tmp_path / "ho.h5"
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "solve", str(PROBLEMS / "harmonic_oscillator.yaml"),
                        "--no-finish", "--json", "-o", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 1, r.stderr
    s = json.loads(r.stdout)
    assert s["status"] == "unverified" and s["tf_verified"] is None
    assert s["terminal_miss"] > 1e-8 and "misses the target" in s["message"]
    assert out.exists()


@pytest.mark.slow          # its interior-arc shooting spends its 10 s budget (singular.interior_shoot_seconds)
def test_refuted_but_feasible_finish_beats_the_loops_smooth_control():
    """F-8 from α(0) = 0.3599: the finished bang-bang control replays to the target (miss
    ~1e-12) below the loop's tf, but H, cubic in u, has its minimum inside the bounds on
    part of [0, tf], so the necessary conditions refute it.  The answer is that feasible
    control, reported unverified with the reason, not the loop's smooth control (which
    misses the target and is slower)."""
    out = solve_problem(load_problem(DATA / "f8_garrard_nonlinear_u.yaml"))
    fin = out.final
    assert out.status.value == "unverified"
    assert fin.source == "finish" and fin.bb is not None
    assert fin.verified and fin.replay.terminal_miss < 1e-8
    assert fin.necessary.checked and not fin.necessary.consistent
    assert fin.tf < out.loop.tf
    assert "another control value gives a lower H" in out.message and "nonlinear in u" in out.message


@pytest.mark.slow          # 28 BVP solves, and the interior-arc shooting spends its 10 s budget
def test_the_own_controls_are_the_feasible_answer_where_no_reading_comes_near_them():
    """F-8 (Garrard's model) to a 0.1 rad pitch angle with a 4 deg tail bound, without the
    rollout search: the loop and the direct candidate end in a local basin near 4.007 and
    ride a long stretch at u ≈ −0.055, where H, cubic in u, is nearly flat (an
    inflection), and no law describes it: the bang-bang reading finishes far slower, and
    the interior-arc shooting does not converge.  The answer must be the best of the own
    controls moved onto the target: it replays to the target, beats the bang-bang
    candidate and the direct candidate's own control, and lies within the
    piecewise-constant copy's error of the loop's last feasible tf; unverified."""
    from dataclasses import replace

    from toc_cli.settings import DEFAULT, SolveOptions

    tn = replace(DEFAULT, search=replace(DEFAULT.search, rollouts=0))
    out = solve_problem(load_problem(DATA / "f8_pitch_capture.yaml"), SolveOptions(tuning=tn))
    fin = out.final
    rows = {r.source: r for r in fin.candidates}
    assert out.status.value == "unverified"
    assert fin.source == "loop (own control)" and "direct (own control)" in rows
    assert fin.verified and fin.replay.terminal_miss < 1e-8
    assert fin.tf < rows["direct"].tf and fin.tf < rows["direct (own control)"].tf
    assert abs(fin.tf - out.loop.tf) < 1e-4 * out.loop.tf
    assert fin.necessary.checked and not fin.necessary.consistent


#: The F-8 of f8_pitch_capture.yaml: its minimum time by an independent structured
#: indirect shooting (arcs +, −, + , a 3e-5 s interior arc, −; p(0), four junction times
#: and tf; residual 7e-15), which a Radau collocation approaches from above (N = 1600:
#: 5e-7 above).
F8_PITCH_CAPTURE_TF = 3.4238778740


def test_the_rollout_search_finds_the_global_basin_where_every_guess_shares_one():
    """The same F-8 with the defaults: the linear warm start, the straight line and the
    constant-bound rollouts all end near 4.0; the direct NLP from random bang-bang
    rollouts reaches the global basin, whose finished answer converges (its 3e-5 s
    interior arc moves tf by about 1e-10, below what the finish resolves)."""
    out = solve_problem(load_problem(DATA / "f8_pitch_capture.yaml"))
    fin = out.final
    assert out.status.value == "converged" and fin.source == "direct (rollouts)"
    assert abs(fin.tf - F8_PITCH_CAPTURE_TF) < 1e-8 * F8_PITCH_CAPTURE_TF
    assert fin.verified and fin.replay.terminal_miss < 1e-8
    rows = {r.source: r for r in fin.candidates}
    assert rows["direct"].tf > 1.15 * fin.tf          # the direct candidate's own basin


def test_the_direct_candidates_own_control_as_arcs():
    """DirectSolution.own_control: one arc per run of equal interval values, values within
    direct.bound_snap of a bound at it, values past a bound clipped, interior values kept."""
    from toc_cli.candidates.direct import DirectSolution

    t = np.linspace(0.0, 2.0, 9)
    u = np.array([[1.0000001, 1.0, 0.9995, 0.3, 0.3, -0.2, -1.0, -1.0]])
    d = DirectSolution(ok=True, reason="", tf=2.0, t=t, x=np.zeros((2, 9)), u=u, p=np.zeros((2, 9)))
    bb = d.own_control([(-1.0, 1.0)])
    assert list(bb.values[0]) == [1.0, 0.3, -0.2, -1.0] and bb.tf == 2.0
    np.testing.assert_array_equal(bb.switches[0], t[[3, 5, 6]])
    assert d.off_bounds([(-1.0, 1.0)])
    bang = DirectSolution(ok=True, reason="", tf=2.0, t=t, x=np.zeros((2, 9)), u=np.sign(u - 0.5),
                          p=np.zeros((2, 9)))
    assert not bang.off_bounds([(-1.0, 1.0)])


def test_interval_means_of_a_sampled_control():
    """The mean of the samples in each interval (by hand), and an interval without a sample
    takes the first sample at or after its middle."""
    from toc_cli.model.structure import interval_means

    t = np.array([0.0, 0.1, 0.2, 0.3, 0.9, 1.0])
    u = np.array([[1.0, 3.0, 5.0, 7.0, -2.0, -4.0]])
    edges, m = interval_means(t, u, 1.0, 4)
    np.testing.assert_allclose(edges, [0.0, 0.25, 0.5, 0.75, 1.0])
    # [0, .25): 1, 3, 5; [.25, .5): 7; [.5, .75): none (the first at or after .625: t = .9); [.75, 1]: -2, -4
    np.testing.assert_allclose(m[0], [3.0, 7.0, -2.0, -3.0])


@pytest.mark.slow
def test_slew_in_the_regular_form_is_not_answered_by_a_winding_extremal():
    """The same 180-degree slew with q4(tf) = 0 fixed and q3 free: only the rollout guesses
    reach IPOPT's solution there, and held for all of tf0 they wind the body up (an
    extremal at 8.78 that meets the necessary conditions).  The answer must be the
    reference of problems/spacecraft_slew.yaml (an independent direct solve refined by
    switching-time optimization), which this well-posed form reaches to round-off."""
    ref = REFERENCES["spacecraft_slew"]["tf"]
    out = solve_problem(load_problem(DATA / "spacecraft_slew_q4.yaml"))
    assert out.status.value == "converged", out.message
    assert abs(out.final.tf - ref) / ref < 1e-9, (out.final.tf, ref)


@pytest.mark.parametrize("how", ["child", "child fails", "parent early"])
def test_the_direct_candidate_evaluated_in_its_child_equals_the_parents_evaluation(monkeypatch, how):
    """F-8: the direct candidate is the answer.  Its readings are evaluated in the direct
    job's child after the solve, and the parent takes that candidate instead of evaluating
    them itself; it equals the parent's own evaluation of the same readings.  When the
    child's evaluation fails, the parent evaluates them (the same answer).  (The first two
    with the parent's early evaluation off.)  With it on, the parent evaluates the child's
    preview, the solution before its rollouts, while the loop heads for the local
    extremal; that candidate is taken when the rollouts end on the same structure, and it
    is the same extremal as the parent's evaluation of the final readings (the finish
    starts from the preview's switch times there: equal to round-off)."""
    from toc_cli.solve import pipeline, strategies

    parent_calls, ahead = [], []
    real_first, real_ahead = strategies._first_accepted, strategies.Context.direct_ahead
    monkeypatch.setattr(strategies, "_first_accepted",
                        lambda ctx, seeds: parent_calls.append(len(seeds)) or real_first(ctx, seeds))

    def recorded(ctx):
        cand = real_ahead(ctx)
        ahead.append((ctx, cand))
        return cand

    monkeypatch.setattr(strategies.Context, "direct_ahead", recorded)
    if how != "parent early":
        monkeypatch.setattr(pipeline, "_early_evaluation", lambda *a: None)
    if how == "child fails":
        def broken(*args):
            raise RuntimeError("the child's evaluation broke")
        monkeypatch.setattr(pipeline, "_direct_evaluation", broken)
    out = solve_problem(load_problem(PROBLEMS / "f8_aircraft.yaml"))
    assert out.status == "converged" and out.final.source == "direct"
    (ctx, cand), = ahead
    if how == "child fails":
        assert cand is None and parent_calls == [len(ctx.direct_seeds[0])]
        return
    assert parent_calls == [] and cand.accepted and cand.source == "direct"
    early = ctx.direct.early
    assert (early is None) == (how == "child") and (how == "child" or cand is early[1])
    own = strategies.first_accepted(ctx.problem, ctx.direct_seeds[0], ctx.flow, ctx.tuning)
    assert own.accepted and abs(own.tf - cand.tf) <= 1e-14 * own.tf and cand.tf == out.tf
    for a, b in zip(own.structure.switches, cand.structure.switches):
        if how == "child":
            np.testing.assert_array_equal(a, b)
        else:
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * own.tf)
    if how == "child":
        assert own.replay.terminal_miss == cand.replay.terminal_miss


def test_the_direct_evaluation_ahead_is_taken_only_where_waiting_for_it_costs_nothing():
    """With sign() the child runs the eq. 32 comparison before the evaluation: the parent
    takes the evaluation only once the comparison is in (else it evaluates itself); without
    sign() it takes it at once."""
    from toc_cli.background import Background
    from toc_cli.settings import SolveOptions
    from toc_cli.solve.strategies import Context

    for name, sign in (("double_spring_mass", True), ("harmonic_oscillator", False)):
        job = Background(int, 1, then=(str, float), then_failed=lambda r: None)
        ctx = Context(problem=load_problem(PROBLEMS / f"{name}.yaml"), system=None, opts=SolveOptions(),
                      loop=None, direct=job)
        assert ctx.problem.uses_sign == sign
        if sign:
            assert ctx.direct_ahead() is None
            assert job.follow_up(0) == "1"
        assert ctx.direct_ahead() == 1.0
        job.cancel()


@pytest.mark.parametrize("name", ["f8_aircraft_garrard", "double_spring_mass", "dubins_car", "spacecraft_slew"])
def test_the_rollouts_one_compiled_rhs_equals_the_dynamics_and_its_rollout_the_flow(name):
    """The direct candidate's rollout right-hand side (one compiled function) against the
    per-state dynamics functions at random points, sign() included; and a rollout against
    a tight independent integration of those functions."""
    from scipy.integrate import solve_ivp

    from toc_cli.candidates.direct import rollout_guess
    from toc_cli.loop.prepare import dynamics_funcs
    from toc_cli.model.pmp import original_dynamics
    from toc_cli.settings import DEFAULT

    p = load_problem(Path(__file__).parents[1] / "problems" / f"{name}.yaml")
    rhs, funcs = original_dynamics(p), dynamics_funcs(p)
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = rng.uniform(-2, 2, p.n)
        u = [rng.uniform(lo, hi) for lo, hi in p.bounds]
        want = np.array([float(f(*x, *u)) for f in funcs])
        assert np.allclose(rhs(*x, *u), want, rtol=1e-13, atol=1e-13)
    tf = 0.25 * p.solver.tf0
    got = rollout_guess(p, tf, 40, 0, DEFAULT.direct, rhs)
    assert got is not None
    u = [b[0] for b in p.bounds]
    ref = solve_ivp(lambda t, x: [float(f(*x, *u)) for f in funcs], (0, tf), np.asarray(p.initial, float),
                    rtol=1e-11, atol=1e-12, dense_output=True)
    s = np.linspace(0, 1, 41)
    scale = max(1.0, float(np.abs(ref.y).max()))
    assert np.abs(got[1](s) - ref.sol(s * tf)).max() / scale < 1e-4


def test_a_bang_rollout_guess_is_the_motion_of_its_control():
    """bang_rollout_guess: the double integrator under u = +1 then −1 (switch at 1) for
    T = 2 ends at the closed form (x, v) = (1, 0), its mesh controls are the arcs', and a
    motion that leaves the state box (or the dynamics' domain) is no guess."""
    from toc_cli.candidates.direct import bang_rollout_guess
    from toc_cli.model.pmp import original_dynamics
    from toc_cli.settings import DEFAULT

    p = load_problem(DATA / "double_integrator.yaml")
    rhs = original_dynamics(p)
    x0 = np.asarray(p.initial, float)
    T, xg, ug = bang_rollout_guess(p, 2.0, 40, [[1.0, -1.0]], [np.array([1.0])], DEFAULT.direct, rhs)
    # x'' = u: at the switch (t = 1) v = v0 + 1, x = x0 + v0 + 1/2; at T = 2, x gains v - 1/2
    v1, x1 = x0[1] + 1.0, x0[0] + x0[1] + 0.5
    xe = np.array([x1 + v1 - 0.5, v1 - 1.0])
    # a guess: integrated at direct.rollout_rtol (1e-6) across the switch, not at it
    np.testing.assert_allclose(xg(1.0), xe, atol=1e-3)
    np.testing.assert_allclose(xg(0.5), [x1, v1], atol=1e-3)
    assert T == 2.0 and np.all(ug[0, :20] == 1.0) and np.all(ug[0, 20:] == -1.0)
    far = bang_rollout_guess(p, 1e4, 40, [[1.0]], [np.zeros(0)], DEFAULT.direct, rhs)
    assert far is None                                   # x grows past the state box


def test_a_rollout_solution_whose_own_control_misses_when_replayed_is_a_mesh_artefact():
    # the double integrator's direct solution replays to the target (its mesh control is
    # the motion); the same NLP point with the control reversed does not come near it
    from dataclasses import replace

    from toc_cli.candidates.direct import solve_direct
    from toc_cli.settings import DEFAULT
    from toc_cli.solve.strategies import _own_replay_miss

    p = load_problem(DATA / "double_integrator.yaml")
    d = solve_direct(p, {}, None, DEFAULT.direct)
    assert d.ok
    scale = 1 + p.boundary_max
    assert _own_replay_miss(p, d, DEFAULT) < 1e-4 * scale
    assert _own_replay_miss(p, replace(d, u=-d.u), DEFAULT) > DEFAULT.search.rollout_replay_miss * scale


def test_the_evaluation_of_readings_stops_at_its_bound():
    # with a bound of 0 s, the first integration of the finish stops it: a rejected
    # candidate that names the bound, where the same reading is accepted without it
    from dataclasses import replace

    from toc_cli.model.flow import Flow
    from toc_cli.model.structure import BangBang
    from toc_cli.settings import DEFAULT
    from toc_cli.solve.strategies import first_accepted

    p = load_problem(DATA / "double_integrator.yaml")
    lo, hi = p.bounds[0]
    seed = BangBang(values=[np.array([lo, hi])], switches=[np.array([1.0])], tf=2.5)
    free = first_accepted(p, [seed], Flow(p), DEFAULT)
    assert free.accepted
    tight = replace(DEFAULT, search=replace(DEFAULT.search, evaluation_seconds=0.0))
    flow = Flow(p)
    got = first_accepted(p, [seed], flow, tight)
    assert not got.accepted and "search.evaluation_seconds = 0 s" in got.reason
    assert flow.poll is None                      # the flow's own stop test is back
