"""Linear time-invariant problems finished, replayed and checked in ball arithmetic
(toc_cli.model.linear, toc_cli.finish.exact_linear), against closed forms and an
independent exact replay."""

import json
import subprocess

import mpmath as mp
import numpy as np
import pytest
from analytic import chain_of_integrators_exact, chain_yaml as chain_text, double_integrator_optimum, \
    harmonic_oscillator_optimum
from conftest import ROOT, toc_cmd

from toc_cli.finish.exact_linear import conditions_exact, finish_exact, replay_exact
from toc_cli.model.linear import linear_system
from toc_cli.model.problem import problem_from_text
from toc_cli.model.structure import BangBang


def chain_seed(n: int, scale: float):
    tf, sw = chain_of_integrators_exact(n)
    values = [np.array([-(-1.0) ** k for k in range(n)])]
    return BangBang(values=values, switches=[np.array([float(s) * scale for s in sw])], tf=float(tf) * scale)


def chain_replay_mp(n: int, switches, tf, digits: int = 80):
    """x(tf) of the n-chain under u = -1, +1, ... (switches as strings or doubles): the Taylor
    polynomial of each arc, exact for x⁽ⁿ⁾ = u, in mpmath (independent of arb and of
    the matrix exponential)."""
    with mp.workdps(digits):
        x = [mp.mpf(1)] + [mp.mpf(0)] * (n - 1)
        edges = [mp.mpf(0)] + [mp.mpf(s) for s in switches] + [mp.mpf(tf)]
        for k in range(len(edges) - 1):
            h, u = edges[k + 1] - edges[k], mp.mpf(-(-1) ** k)
            # x_i(t + h) = Σ_j x_{i+j} h^j / j! + u h^(n-i) / (n-i)!   (i from 0)
            x = [sum(x[i + j] * h ** j / mp.factorial(j) for j in range(n - i)) + u * h ** (n - i) / mp.factorial(n - i)
                 for i in range(n)]
        return [float(v) for v in x]


def test_linear_systems_are_read_exactly_and_nonlinear_ones_refused():
    base = ("name: p\nstates: [x, v]\ncontrols: [u]\nbounds:\n  u: [-1, 2]\ninitial:\n  x: 1\n  v: 0\n"
            "final:\n  x: 0\n  v: 0\nconstants:\n  g: 0.5\nsolver:\n  tf0: 5\n")
    ls = linear_system(problem_from_text(base + "dynamics:\n  x: v\n  v: 3*u - g - x/3\n"))
    assert ls is not None
    A, B, c = ls.floats()
    assert np.allclose(A, [[0, 1], [-1 / 3, 0]]) and np.allclose(B, [[0], [3]]) and np.allclose(c, [0, -0.5])
    assert ls.A[1][0].startswith("-0.33333333333333333333333333333")   # the rational, not its double
    for dyn in ("  x: v\n  v: u*x\n", "  x: v\n  v: sin(x) + u\n", "  x: v\n  v: u**2\n",
                "  x: v\n  v: sign(v) + u\n", "  x: v\n  v: u*t\n"):
        assert linear_system(problem_from_text(base + "dynamics:\n" + dyn)) is None, dyn


@pytest.mark.parametrize("n", [12, 24])
def test_the_chain_is_finished_to_its_closed_form_from_a_perturbed_seed(n):
    p = problem_from_text(chain_text(n))
    ls = linear_system(p)
    res = finish_exact(p, ls, chain_seed(n, 1.02))
    assert res.bb is not None, res.reason
    tf, sw = chain_of_integrators_exact(n)
    with mp.workdps(50):          # the Newton stops at a residual of exact.tol = 1e-30
        assert abs(mp.mpf(res.exact[1]) - tf) / tf < mp.mpf("1e-28")
        assert max(abs(mp.mpf(s) - t) for s, t in zip(res.exact[0][0], sw)) / tf < mp.mpf("1e-28")
    # the replay from the strings the answer gives, against an independent exact replay
    er = replay_exact(p, ls, res.bb.values, res.exact[0], res.exact[1], res.prec + 64, grid_points=11)
    assert er.terminal_miss < 1e-25
    x_mp = chain_replay_mp(n, res.exact[0][0], res.exact[1])
    assert np.max(np.abs(np.array(x_mp))) < 1e-25
    assert np.allclose(er.grid_x[:, -1], x_mp, atol=1e-25)
    # rounding the switch times to double misses (a 24-chain by far more than terminal_tol)
    x_double = chain_replay_mp(n, [float(s) for s in res.exact[0][0]], float(res.exact[1]))   # the doubles
    assert er.double_miss == pytest.approx(np.linalg.norm(x_double), rel=1e-6)
    if n == 24:
        assert er.double_miss > 1e-6
    nec = conditions_exact(p, ls, res.bb, res.prec)
    assert nec.checked and nec.consistent, nec.failures
    assert nec.hamiltonian_spread < 1e-20 and nec.wrong_minimizer_fraction == 0.0


def test_the_conditions_refute_a_wrong_costate():
    """The check can fail: the exact 12-chain answer with its multipliers negated (the
    switching function then selects the other bound on every arc)."""
    p = problem_from_text(chain_text(12))
    ls = linear_system(p)
    res = finish_exact(p, ls, chain_seed(12, 1.001))
    sw, tf, nu = res.bb.exact
    flipped = BangBang(values=res.bb.values, switches=res.bb.switches, tf=res.bb.tf,
                       exact=(sw, tf, tuple(s[1:] if s.startswith("-") else "-" + s for s in nu)))
    nec = conditions_exact(p, ls, flipped, res.prec)
    assert nec.checked and not nec.consistent
    assert nec.wrong_minimizer_fraction == 1.0


def test_a_wrong_structure_stops_the_exact_finish_at_once():
    """The 12-chain with every arc at the other bound: the Newton finds no step that lowers
    its residual of order 1 and stops there (no precision is tried beyond the first)."""
    p = problem_from_text(chain_text(12))
    s = chain_seed(12, 1.0)
    res = finish_exact(p, linear_system(p), BangBang(values=[-s.values[0]], switches=s.switches, tf=s.tf))
    assert res.bb is None and "stalled" in res.reason
    assert res.prec == 192 + 6 * 12


def test_a_free_final_state_has_no_multiplier_and_its_costate_vanishes_at_tf():
    """x'' = u from x = 1 at rest to x = 0 with v free: one arc u = -1, tf = sqrt(2); the
    costate of v is 0 at tf, where σ's ball holds 0 (which decides nothing)."""
    text = ("name: p\nstates: [x, v]\ncontrols: [u]\ndynamics:\n  x: v\n  v: u\nbounds:\n  u: [-1, 1]\n"
            "initial:\n  x: 1\n  v: 0\nfinal:\n  x: 0\nsolver:\n  tf0: 3\n")
    p = problem_from_text(text)
    ls = linear_system(p)
    res = finish_exact(p, ls, BangBang(values=[np.array([-1.0])], switches=[np.array([])], tf=1.5))
    with mp.workdps(50):
        assert abs(mp.mpf(res.exact[1]) - mp.sqrt(2)) < mp.mpf("1e-30")
    nec = conditions_exact(p, ls, res.bb, res.prec)
    assert nec.consistent, nec.failures
    # the other bound throughout cannot reach x = 0 from rest at x = 1
    assert finish_exact(p, ls, BangBang(values=[np.array([1.0])], switches=[np.array([])], tf=1.5)).bb is None


def test_a_control_that_does_not_set_tf_is_refused():
    """x' = a + b, y' = a - b to the origin from (2, 0.5): a = -1 throughout sets tf = 1.25,
    b's mean must be -0.6 (any b with that mean is optimal: its σ vanishes), so a
    bang-bang b with one switch reaches the target, and the exact conditions refuse it
    (the floating-point check handles such families)."""
    text = ("name: q\nstates: [x, y]\ncontrols: [a, b]\ndynamics:\n  x: a + b\n  y: a - b\n"
            "bounds:\n  a: [-1, 1]\n  b: [-1, 1]\ninitial:\n  x: 2\n  y: 0.5\nfinal:\n  x: 0\n  y: 0\n"
            "solver:\n  tf0: 3\n")
    p = problem_from_text(text)
    ls = linear_system(p)
    res = finish_exact(p, ls, BangBang(values=[np.array([-1.0]), np.array([-1.0, 1.0])],
                                       switches=[np.array([]), np.array([1.0])], tf=1.3))
    assert res.bb is not None and res.bb.tf == pytest.approx(1.25, rel=1e-15)
    assert not conditions_exact(p, ls, res.bb, res.prec).consistent


def test_a_drift_and_asymmetric_bounds_against_the_closed_form():
    """x'' = u - g, u in [-1, 2], g = 0.5 (the drift c): the double integrator with
    accelerations in [-1.5, 1.5]."""
    text = ("name: lift\nstates: [x, v]\ncontrols: [u]\ndynamics:\n  x: v\n  v: u - g\nconstants:\n  g: 0.5\n"
            "bounds:\n  u: [-1, 2]\ninitial:\n  x: 1\n  v: 0.3\nfinal:\n  x: 0\n  v: 0\nsolver:\n  tf0: 5\n")
    p = problem_from_text(text)
    tf, sw, first = double_integrator_optimum(1.0, 0.3, -1.5, 1.5)
    u0 = first + 0.5
    seed = BangBang(values=[np.array([u0, 2.0 if u0 < 0 else -1.0])], switches=[np.array(sw) * 1.05],
                    tf=tf * 1.05)
    res = finish_exact(p, linear_system(p), seed)
    assert res.bb is not None, res.reason
    assert res.bb.tf == pytest.approx(tf, rel=1e-14)
    assert res.bb.switches[0][0] == pytest.approx(sw[0], rel=1e-14)


def test_the_harmonic_oscillator_against_its_closed_form(problems_dir):
    from toc_cli.model.problem import load_problem

    p = load_problem(problems_dir / "harmonic_oscillator.yaml")
    tf, sw, first = harmonic_oscillator_optimum(tuple(p.initial))
    values = [np.array([first * (-1) ** k for k in range(len(sw) + 1)])]
    seed = BangBang(values=values, switches=[np.array(sw) * 1.01], tf=tf * 1.01)
    res = finish_exact(p, linear_system(p), seed)
    assert res.bb is not None, res.reason
    assert res.bb.tf == pytest.approx(tf, rel=1e-13)
    nec = conditions_exact(p, linear_system(p), res.bb, res.prec)
    assert nec.consistent, nec.failures


@pytest.mark.slow     # the closed form's search over 208 arc counts takes about 20 s
def test_a_long_oscillating_horizon_keeps_the_costate_balls_tight():
    """The harmonic oscillator from (-200, 200): 141 switches over tf = 443.9.  A ball
    stepped by exp(Aᵀh) 2000 times grows like exp(tf) (entrywise absolute values of a
    rotation); re-anchored from tf every few steps it stays tight, and the true optimum
    is not refuted by round-off."""
    a = 200.0
    text = (f"name: h\nstates: [x1, x2]\ncontrols: [u]\ndynamics:\n  x1: x2\n  x2: -x1 + u\nbounds:\n"
            f"  u: [-1, 1]\ninitial:\n  x1: {-a}\n  x2: {a}\nfinal:\n  x1: 0\n  x2: 0\nsolver:\n  tf0: 10\n")
    p = problem_from_text(text)
    ls = linear_system(p)
    tf, sw, first = harmonic_oscillator_optimum((-a, a), max_arcs=int(a) + 8)
    values = [np.array([first * (-1) ** k for k in range(len(sw) + 1)])]
    res = finish_exact(p, ls, BangBang(values=values, switches=[np.array(sw) * 1.0001], tf=tf * 1.0001))
    assert res.bb is not None and res.bb.tf == pytest.approx(tf, rel=1e-13)
    nec = conditions_exact(p, ls, res.bb, res.prec)
    assert nec.consistent, nec.failures
    assert nec.hamiltonian_spread < 1e-20


def test_the_conditions_refute_a_costate_scaled_off_h_equal_zero():
    """H = 1 + pᵀf must vanish (free tf): the exact 12-chain answer with its multipliers
    tripled keeps every sign right but has H = -2."""
    p = problem_from_text(chain_text(12))
    ls = linear_system(p)
    res = finish_exact(p, ls, chain_seed(12, 1.001))
    sw, tf, nu = res.bb.exact
    tripled = BangBang(values=res.bb.values, switches=res.bb.switches, tf=res.bb.tf,
                       exact=(sw, tf, tuple(mp.nstr(3 * mp.mpf(s), 80) for s in nu)))
    nec = conditions_exact(p, ls, tripled, res.prec)
    assert not nec.consistent and any("not 0" in f for f in nec.failures), nec.failures


@pytest.mark.slow
def test_the_18_chain_converges_and_toc_verify_replays_its_exact_switch_times(tmp_path):
    """End to end: floating point cannot replay the 18-chain's optimum to the target;
    the answer is finished in ball arithmetic, its exact switch times are in the
    summary and the result file, and ``toc verify`` replays them."""
    f = tmp_path / "chain18.yaml"
    f.write_text(chain_text(18))
    out = tmp_path / "c.h5"
    r = subprocess.run([*toc_cmd(), "solve", str(f), "--json", "-o", str(out), "--time-limit", "200"],
                       capture_output=True, text=True, cwd=ROOT, timeout=400)
    s = json.loads(r.stdout.splitlines()[-1])
    assert s["status"] == "converged", s["message"]
    tf, _ = chain_of_integrators_exact(18)
    assert abs(s["tf"] - float(tf)) / float(tf) < 1e-15
    assert float(mp.mpf(s["tf_exact"])) == s["tf"] and len(s["switch_times_exact"]["u"]) == 17
    assert s["terminal_miss"] < 1e-25 and s["necessary_conditions"] == "consistent"
    v = subprocess.run([*toc_cmd(), "verify", str(out)], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert v.returncode == 0, v.stdout + v.stderr
    line = v.stdout.strip().splitlines()[-1]
    assert "(verified)" in line and "exact switch times" in line and "ball arithmetic" in line, line
    assert float(line.split("terminal miss = ")[1].split()[0]) < 1e-25, line


def test_the_linear_flow_of_piecewise_constant_controls_is_the_matrix_exponential():
    """integrate_arcs of a linear time-invariant problem (toc_cli.model.flow._linear_arcs):
    x(tf) and its sensitivities to the switch times and tf equal DOP853's at rtol 1e-13
    (integrate_arcs with the linear route off) to that accuracy, S equals central
    differences of x(tf), the oscillator's x(tf) equals its closed-form rotation, and the
    blow-up bound is kept at the arcs' ends."""
    from toc_cli.model.flow import ArcOptions, BlownUp, Flow, integrate_arcs

    osc = problem_from_text("name: o\nstates: [x1, x2]\ncontrols: [u]\ndynamics: {x1: x2, x2: -x1 + u + 0.25}\n"
                            "bounds: {u: [-1, 1]}\ninitial: {x1: -5, x2: 5}\nfinal: {x1: 0, x2: 0}\nsolver: {tf0: 10}\n")
    two = problem_from_text("name: t\nstates: [a, b, c]\ncontrols: [u, w]\n"
                            "dynamics: {a: b - 0.3*a, b: c + w, c: u - 0.5*b}\n"
                            "bounds: {u: [-1, 1], w: [-2, 1]}\ninitial: {a: 1, b: 0, c: 0}\nfinal: {a: 0, b: 0, c: 0}\nsolver: {tf0: 8}\n")
    rng = np.random.default_rng(7)
    for p in (osc, two):
        flow = Flow(p)
        assert flow.linear is not None
        sw = [np.sort(rng.uniform(0.0, 5.0, 3)) for _ in range(p.m)]
        bb = BangBang(values=[np.array([1.0, -1.0, 1.0, -1.0])] * p.m, switches=sw, tf=5.5)
        x0 = np.asarray(p.initial, float)
        x, S, _ = integrate_arcs(flow, x0, bb, ArcOptions(sens=True))
        lin, flow._linear = flow._linear, None                  # the DOP853 route
        xd, Sd, _ = integrate_arcs(flow, x0, bb, ArcOptions(sens=True, rtol=1e-13, atol=1e-15))
        flow._linear = lin
        assert np.max(np.abs(x - xd)) < 1e-11 * (1 + np.max(np.abs(xd)))
        assert np.max(np.abs(S - Sd)) < 1e-11 * (1 + np.max(np.abs(Sd)))
        z, h = bb.z(), 1e-6
        for k in range(z.size):
            dz = np.zeros(z.size)
            dz[k] = h
            fd = (integrate_arcs(flow, x0, bb.with_z(z + dz))[0] - integrate_arcs(flow, x0, bb.with_z(z - dz))[0]) / (2 * h)
            np.testing.assert_allclose(S[:, k], fd, atol=1e-7 * (1 + np.max(np.abs(fd))))
        with pytest.raises(BlownUp):
            integrate_arcs(flow, x0, bb, ArcOptions(x_max=1e-3))
    # the oscillator under u: a rotation about (u + 0.25, 0), arc by arc
    flow = Flow(osc)
    bb = BangBang(values=[np.array([1.0, -1.0])], switches=[np.array([1.3])], tf=4.0)
    z = complex(-5.0 - 1.25, 5.0) * np.exp(-1j * 1.3) + 1.25 - (-0.75)
    z = z * np.exp(-1j * 2.7) + (-0.75)
    x, _, _ = integrate_arcs(flow, np.array([-5.0, 5.0]), bb)
    np.testing.assert_allclose(x, [z.real, z.imag], atol=1e-13)
