"""Exact bang-bang finish and replay verification against closed forms."""

import numpy as np
import pytest
from analytic import harmonic_oscillator_optimum

from toc_cli.check.replay import replay
from toc_cli.finish.switching import Limits, feasible_near, solve_bang_bang
from toc_cli.model.flow import Flow, control_at
from toc_cli.model.problem import load_problem
from toc_cli.model.structure import BangBang, read_structure

DATA = __import__("pathlib").Path(__file__).parent / "data"


def test_finish_from_rough_guess_removes_spurious_arc():
    """A guess with an extra short arc pair converges to the one-switch optimum."""
    p = load_problem(DATA / "double_integrator.yaml")
    bb = BangBang(values=[np.array([-1.0, 1.0, -1.0, 1.0])], switches=[np.array([0.9, 1.2, 1.21])], tf=2.05)
    res = solve_bang_bang(p, bb)
    assert res.ok, res.reason
    assert abs(res.bb.tf - 2.0) < 1e-9
    assert len(res.bb.switches[0]) == 1 and abs(res.bb.switches[0][0] - 1.0) < 1e-8


def test_an_arc_collapsing_in_a_failed_fit_is_removed_and_the_rest_finished():
    """The harmonic oscillator's structure read at the loop's tf = 11.76 has a fifth arc
    that the optimum does not have: the fit drives it towards zero length and stops (every
    further step reorders the switches).  The finish removes it and fits the four-arc
    structure, which ends at the closed-form optimum (its tf and switch times)."""
    p = load_problem(DATA.parent.parent / "problems" / "harmonic_oscillator.yaml")
    seed = BangBang(values=[np.array([-1.0, 1.0, -1.0, 1.0, -1.0])],
                    switches=[np.array([2.2997, 5.4412, 8.5828, 11.7244])], tf=11.7574)
    res = solve_bang_bang(p, seed, limits=Limits(slsqp=False))
    tf, sw, first = harmonic_oscillator_optimum()
    assert res.ok, res.reason
    assert res.removed_arcs >= 1 and len(res.bb.values[0]) == len(sw) + 1
    assert abs(res.bb.tf - tf) < 1e-10 * tf
    assert np.allclose(res.bb.switches[0], sw, atol=1e-8) and res.bb.values[0][0] == first


def test_refits_that_run_out_on_a_collapsing_arc_fail(monkeypatch):
    """A fit that keeps failing with an arc collapsing is refitted at most
    ``finish.max_refits`` times, and the finish then fails (it never reports the last,
    unfitted structure as fitted)."""
    from dataclasses import replace

    import toc_cli.finish.switching as S
    from toc_cli.settings import DEFAULT

    p = load_problem(DATA.parent.parent / "problems" / "harmonic_oscillator.yaml")
    calls = []

    def stuck(fit, bb):                     # fails, its last iterate with a new short last arc
        calls.append(bb)
        v = np.r_[bb.values[0], -bb.values[0][-1]]
        sw = np.r_[bb.switches[0], bb.tf * (1 - 1e-5)]
        return S.NewtonResult(None, "stub: no admissible Newton step", 0,
                              last=BangBang(values=[v], switches=[sw], tf=bb.tf))

    monkeypatch.setattr(S, "_kkt_newton", stuck)
    tune = replace(DEFAULT.finish, max_refits=3)
    fit = S._Fit.of(p, Flow(p), tune, horizon=100.0, guard=0.0)
    seed = BangBang(values=[np.array([-1.0, 1.0])], switches=[np.array([3.0])], tf=8.0)
    got = S._fit_and_refit(fit, seed, False)
    assert not got.ok and "stub" in got.reason and "collapsing" in got.reason
    assert len(calls) == 3 and got.removed_arcs == 3


def _double_integrator_end(bb):
    """x(tf) of x'' = u from (x, v) = (1, 0) under piecewise-constant u, in closed form."""
    x, v = 1.0, 0.0
    edges = np.r_[0.0, bb.switches[0], bb.tf]
    for u, h in zip(bb.values[0], np.diff(edges)):
        x, v = x + v * h + 0.5 * u * h * h, v + u * h
    return np.array([x, v])


def test_a_feasible_point_near_a_seed_reaches_the_target_without_lowering_tf():
    """feasible_near moves the switch times and tf of a seed with an interior arc value the
    least that reaches the target (closed-form end state), and does not minimize tf: the
    result is nearer to the seed than the minimum-time point of this structure (the middle
    arc of zero length at t = 1, tf = 2) is, and above its tf."""
    p = load_problem(DATA / "double_integrator.yaml")
    seed = BangBang(values=[np.array([-1.0, -0.4, 1.0])], switches=[np.array([0.8, 1.3])], tf=2.25)
    assert np.linalg.norm(_double_integrator_end(seed)) > 1e-2          # the seed misses
    res = feasible_near(p, seed)
    assert res.ok, res.reason
    assert np.linalg.norm(_double_integrator_end(res.bb)) < 1e-9
    assert list(res.bb.values[0]) == [-1.0, -0.4, 1.0]
    assert res.bb.tf > 2.0 + 1e-3
    optimum = np.array([1.0, 1.0, 2.0])
    assert np.linalg.norm(res.bb.z() - seed.z()) < np.linalg.norm(optimum - seed.z())


def test_no_feasible_point_near_a_seed_that_cannot_reach_the_target():
    """All arcs at u = +1 from rest at x = 1 never come back to the origin: a failure, with
    the miss in the reason."""
    p = load_problem(DATA / "double_integrator.yaml")
    res = feasible_near(p, BangBang(values=[np.array([1.0, 0.5])], switches=[np.array([1.0])], tf=2.0))
    assert not res.ok and "no feasible point" in res.reason


def test_read_structure():
    p = load_problem(DATA / "double_integrator.yaml")
    t = np.linspace(0, 2, 2001)
    u = np.clip(-50 * (1 - t), -1, 1)[None, :]
    bb, why = read_structure(p, (t, u), 2.0)
    assert why == "" and list(bb.values[0]) == [-1.0, 1.0]
    np.testing.assert_allclose(bb.switches[0], [1.0], atol=1e-3)
    bb, why = read_structure(p, (t, 0.3 * np.ones((1, t.size))), 2.0)
    assert bb is None and "not bang-bang" in why


def test_replay_catches_wrong_control(problems_dir):
    p = load_problem(problems_dir / "harmonic_oscillator.yaml")
    tf, switches, s1 = harmonic_oscillator_optimum()
    vals = [np.array([s1 * (-1) ** k for k in range(len(switches) + 1)])]
    good = replay(p, lambda t: control_at(vals, [np.array(switches)], t), tf, breaks=switches)
    assert good.terminal_miss < 1e-9
    bad_sw = np.array(switches) + np.array([0.0, 1e-3, 0.0])
    bad = replay(p, lambda t: control_at(vals, [bad_sw], t), tf, breaks=bad_sw)
    assert bad.terminal_miss > 1e-4
    flipped = [-vals[0]]
    assert replay(p, lambda t: control_at(flipped, [np.array(switches)], t), tf, breaks=switches).terminal_miss > 1


def test_flow_sensitivities_match_finite_differences(problems_dir):
    """∂x(tf)/∂z of the flow (with friction saltation) against central differences."""
    p = load_problem(problems_dir / "double_spring_mass.yaml")
    fl = Flow(p)
    vals = [np.array([4.0, -4.0, 4.0, -4.0]), np.array([4.0, -4.0])]
    sw = [np.array([1.04, 1.54, 1.96]), np.array([1.49])]
    from toc_cli.model.flow import ArcOptions, integrate_arcs
    x, S, _ = integrate_arcs(fl, p.initial, BangBang(values=vals, switches=sw, tf=2.11), ArcOptions(sens=True))
    z = np.concatenate([*sw, [2.11]])
    h = 1e-6
    for k in range(z.size):
        zp, zm = z.copy(), z.copy()
        zp[k] += h
        zm[k] -= h
        def term(zz):
            return integrate_arcs(fl, p.initial, BangBang(values=vals, switches=[zz[:3], zz[3:4]], tf=zz[4]))[0]
        fd = (term(zp) - term(zm)) / (2 * h)
        np.testing.assert_allclose(S[:, k], fd, rtol=1e-5, atol=1e-6)


@pytest.mark.slow
def test_costate_jumps_at_friction_events():
    """Coulomb friction: H = 1 + pᵀf is constant (= 0) only with the costate jumps."""
    from toc_cli.check.necessary import costate_at_tf, costate_trajectory, multipliers
    from toc_cli.model.flow import ArcOptions, Flow, control_at, integrate_arcs
    from toc_cli.model.problem import build_problem
    from toc_cli.solve.pipeline import solve_problem

    p = build_problem({"name": "friction", "states": ["x", "v"], "controls": ["u"],
                       "dynamics": {"x": "v", "v": "u - 0.3*sign(v)"}, "bounds": {"u": [-1, 1]},
                       "initial": {"x": 1, "v": 0.5}, "final": {"x": 0, "v": 0}, "solver": {"tf0": 6}})
    out = solve_problem(p)
    fin = out.final
    assert fin.finish == "ok" and fin.verified
    nec = fin.necessary
    assert nec.checked and nec.consistent, nec.reason
    assert nec.hamiltonian_spread < 1e-6 and abs(nec.H_mean) < 1e-6
    flow = Flow(p)
    bb = fin.bb
    _, S, segs = integrate_arcs(flow, p.initial, bb, ArcOptions(sens=True, dense=True))
    nu = multipliers(p, S[list(p.fixed)])
    t, x, pp, _ = costate_trajectory(p, flow, segs, costate_at_tf(p, nu), jumps=False)
    assert np.any(np.diff(np.sign(x[1])) != 0)               # the velocity does cross zero
    U = np.array([control_at(fin.bb.values, fin.bb.switches, tk) for tk in t]).T
    S = np.array([np.sign(flow.g(xk)) for xk in x.T]).T
    H = 1.0 + np.einsum("iN,iN->N", pp, flow.f_vec(x, U, S))
    assert np.max(H) - np.min(H) > 1e-3                      # without the jumps the check fails


def test_newton_from_a_far_seed_keeps_full_steps_by_the_second_order_correction(problems_dir):
    """The spring-mass structure read from a loop solution 13% above the optimum: the
    restoration lands on x(tf) = x_f, but the terminal map curves so much along Newton's
    (right) direction that every full step raises |c| and the line search halves it until
    Newton stalls.  The correction back onto x(tf) = x_f keeps the full steps; the finish
    then ends at the independent reference (tests/data/references.json), with Newton's
    own budget and no SLSQP (the fast strategy's hand-off settings)."""
    import json

    ref = json.loads((DATA / "references.json").read_text())["double_spring_mass"]["tf"]
    p = load_problem(problems_dir / "double_spring_mass.yaml")
    seed = BangBang(values=[np.array([4.0, -4.0, 4.0, -4.0]), np.array([4.0, -4.0])],
                    switches=[np.array([1.2151, 1.7298, 2.3372]), np.array([1.6725])], tf=2.39072)
    from dataclasses import replace

    from toc_cli.settings import DEFAULT

    res = solve_bang_bang(p, seed, tune=replace(DEFAULT.finish, max_newton=DEFAULT.handoff.max_newton),
                          limits=Limits(slsqp=False))
    assert res.ok, res.reason
    assert abs(res.bb.tf - ref) / ref < 1e-9, (res.bb.tf, ref)


def test_costate_sweep_stops_at_its_bound():
    """The sweep of the necessary conditions is bounded (verify.sweep_max_rhs): past it the
    conditions are reported not checked, with the bound named, instead of integrating on."""
    from dataclasses import replace

    from toc_cli.check.necessary import safely_checked
    from toc_cli.settings import DEFAULT

    p = load_problem(DATA / "double_integrator.yaml")
    bb = BangBang(values=[np.array([-1.0, 1.0])], switches=[np.array([1.0])], tf=2.0)
    assert safely_checked(p, Flow(p), bb).consistent
    nec = safely_checked(p, Flow(p), bb, replace(DEFAULT.verify, sweep_max_rhs=10))
    assert not nec.checked and "verify.sweep_max_rhs" in nec.reason


def test_an_slsqp_finish_cut_by_its_iteration_limit_says_so():
    """SLSQP at its iteration limit while tf still moves: the finish notes it (tf is not
    refined to round-off); converged at the limit (tf no longer moving): no note."""
    from dataclasses import replace

    from toc_cli.finish import switching as SW
    from toc_cli.settings import DEFAULT

    p = load_problem(DATA.parent.parent / "problems" / "harmonic_oscillator.yaml")
    bb = BangBang(values=[np.array([-1.0, 1, -1, 1])], switches=[np.array([2.3, 5.4, 8.6])], tf=10.7)
    flow = Flow(p)

    def run(maxiter):
        fit = SW._Fit.of(p, flow, replace(DEFAULT.finish, slsqp_maxiter=maxiter), horizon=10 * bb.tf,
                         guard=DEFAULT.finish.end_guard)
        return SW._optimize(fit, bb)

    cut = run(3)
    assert cut.bb is not None and "iteration limit (finish.slsqp_maxiter = 3)" in cut.note
    full = run(30)                            # converged by then: tf stays put to round-off
    assert full.note == "" and abs(full.bb.tf - float(harmonic_oscillator_optimum()[0])) < 1e-10


@pytest.mark.parametrize("x0, exact, seed", [
    # an arc of exactly π into the target: p2(tf) = 0, so H(tf) = p0 and p0 = 0
    ((-4.0, 0.0), 2 * np.pi, ([-1.0, 1.0], [2.9], 6.4)),        # about (-1, 0) to (2, 0), then about (1, 0)
    ((2.0, 0.0), np.pi, ([1.0], [], 3.3)),                      # one half turn about (1, 0)
    ((-1.0, 3.0), 1.5 * np.pi, ([-1.0, 1.0], [1.7], 4.9)),      # a quarter turn to (2, 0), then a half turn
])
def test_abnormal_extremals_are_finished_to_round_off(problems_dir, x0, exact, seed):
    """Harmonic oscillator from points whose optimal last arc lasts exactly π: abnormal
    extremals (p₀ = 0), where no KKT point exists.  The KKT Newton cannot converge and SLSQP
    alone stops some 1e-7 away (its ν grows without bound); the abnormal system
    (x(tf) = x_f, Sᵀν = 0, |ν| = 1) ends the finish at the closed-form tf, and the necessary
    conditions hold with p₀ = 0."""
    from toc_cli.check.necessary import check_necessary
    from toc_cli.model.problem import problem_from_text

    p = problem_from_text((problems_dir / "harmonic_oscillator.yaml").read_text(),
                          [f"initial.x1={x0[0]}", f"initial.x2={x0[1]}"])
    vals, sws, tf = seed
    res = solve_bang_bang(p, BangBang(values=[np.array(vals)], switches=[np.array(sws)], tf=tf))
    assert res.ok, res.reason
    assert abs(res.bb.tf - exact) < 1e-11 * exact, (res.bb.tf, exact)
    nec = check_necessary(p, Flow(p), res.bb)
    assert nec.consistent and nec.p0 == 0.0, nec.failures


def test_abnormal_system_needs_a_near_rank_deficient_s(problems_dir):
    """A normal optimum (the oscillator from (-5, 5): S has full rank) is not handed to the
    abnormal system; the finish's tf is the closed form's."""
    from toc_cli.finish import switching as SW
    from toc_cli.settings import DEFAULT

    p = load_problem(problems_dir / "harmonic_oscillator.yaml")
    tf, switches, s1 = harmonic_oscillator_optimum()
    bb = BangBang(values=[np.array([s1 * (-1) ** k for k in range(len(switches) + 1)])],
                  switches=[np.array(switches)], tf=tf)
    fit = SW._Fit.of(p, Flow(p), DEFAULT.finish)
    assert SW._abnormal(fit, bb) is None


def test_restoration_holds_an_arc_the_plain_step_would_shrink_away():
    """The minimum-norm restoration step with the arcs it would cut held at their length:
    the linearized terminal condition is still met and the held arc keeps its length."""
    from toc_cli.finish.switching import _held_step

    bb = BangBang(values=[np.array([1.0, -1.0])], switches=[np.array([1.0])], tf=1.1)
    z, S, c = bb.z(), np.array([[1.0, 0.0]]), np.array([-0.5])
    plain = np.linalg.lstsq(S, -c, rcond=None)[0]
    assert plain[1] - plain[0] < -0.9 * 0.1                 # it would take 90 % of the last arc
    dz = _held_step(bb, z, S, c, 0.9)
    np.testing.assert_allclose(S @ dz, -c, atol=1e-14)
    assert abs(dz[1] - dz[0]) < 1e-14                        # the last arc keeps its length


def test_newton_from_a_neighbours_structure_whose_last_arc_must_grow(problems_dir):
    """The oscillator from (2, -5), seeded with the exact solution of (1.5, -5) (same four
    arcs): the plain restoration step shrank the short last arc to the ordering bound and
    stopped with a miss of 0.18, so the KKT Newton failed; holding that arc, the finish
    (Newton only, no SLSQP) reaches the closed form."""
    from toc_cli.model.problem import problem_from_text

    src = (problems_dir / "harmonic_oscillator.yaml").read_text()
    p = problem_from_text(src, ["initial.x1=2.0", "initial.x2=-5.0"])
    tf, sw, s1 = harmonic_oscillator_optimum((1.5, -5.0))
    seed = BangBang(values=[np.array([s1 * (-1) ** k for k in range(len(sw) + 1)])], switches=[np.array(sw)], tf=tf)
    res = solve_bang_bang(p, seed, limits=Limits(slsqp=False))
    exact = harmonic_oscillator_optimum((2.0, -5.0))[0]
    assert res.ok, res.reason
    assert abs(res.bb.tf - exact) < 1e-10 * exact


def test_the_step_to_the_ordering_boundary_takes_a_vanishing_shrink_without_a_warning():
    import warnings

    from toc_cli.finish.switching import _to_boundary

    bb = BangBang(values=[np.array([1.0, -1.0])], switches=[np.array([1.0])], tf=2.0)
    z = np.array([1.0, 2.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # the first arc shrinks by 1e-308 a unit step: no limit from it
        assert _to_boundary(bb, z, np.array([-1e-308, 0.0]), 0.5) == 1.0
        # the second shrinks by 2 (its length 1): half of it may go
        assert _to_boundary(bb, z, np.array([0.0, -2.0]), 0.5) == pytest.approx(0.25)


def test_the_command_line_silences_floating_point_warnings():
    import subprocess
    import sys

    code = ("import warnings, numpy as np, sys\n"
            "import toc_cli.commands.cli as c\n"
            "c.app = lambda: None\n"
            "c.main()\n"
            "f = [x for x in warnings.filters if x[2] is RuntimeWarning]\n"
            "print(f[0][0], f[0][3])\n"
            "np.array([1e308]) * 10\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "ignore None" and "RuntimeWarning" not in res.stderr


_COUPLED_CARTS = """
name: coupled_carts
states: [x1, v1, x2, v2]
controls: [u1, u2]
dynamics: {x1: v1, v1: -(x1 - x2) + u1, x2: v2, v2: (x1 - x2) + u2}
bounds: {u1: [-1, 1], u2: [-0.5, 0.5]}
initial: {x1: 0, v1: 0, x2: 0, v2: 0}
final: {x1: 1, v1: 0, x2: 1, v2: 0}
solver: {tf0: 6}
"""


def test_two_controls_switching_at_one_time_are_checked():
    # the optimum switches u1 and u2 at the same time (1.3417): the costate sweep met a
    # piece a round-off long between them and stopped ("Nothing was done"), so the
    # answer was unverified; a collocation with N = 400 written for the check (not
    # toc's) gives 2.6834841
    from toc_cli.model.problem import problem_from_text
    from toc_cli.solve.pipeline import solve_problem

    out = solve_problem(problem_from_text(_COUPLED_CARTS))
    assert out.status.value == "converged", out.message
    assert abs(out.final.tf - 2.6834841) < 1e-5
    sw = out.final.switch_times
    assert any(abs(a - b) < 1e-9 for a in sw["u1"] for b in sw["u2"])
