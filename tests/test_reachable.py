"""The proof that a problem's target is unreachable in any time (toc_cli.check.reachable):
each case is decided by hand from the modal bounds of linear time-invariant dynamics or
the one-state barrier of nonlinear ones, and the reachable neighbours of every
unreachable target are not refused."""

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from toc_cli.check.reachable import unreachable
from toc_cli.commands.cli import app
from toc_cli.model.problem import load_problem, problem_from_text

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"


def _problem(dynamics, bounds, initial, final, states=("x",), controls=("u",)):
    lines = ["name: t", f"states: [{', '.join(states)}]", f"controls: [{', '.join(controls)}]",
             "dynamics: {" + ", ".join(f"{k}: {v}" for k, v in dynamics.items()) + "}",
             "bounds: {" + ", ".join(f"{k}: [{a}, {b}]" for k, (a, b) in bounds.items()) + "}",
             "initial: {" + ", ".join(f"{k}: {v}" for k, v in initial.items()) + "}",
             "final: {" + ", ".join(f"{k}: {v}" for k, v in final.items()) + "}", "solver: {tf0: 5}"]
    return problem_from_text("\n".join(lines))


@pytest.mark.parametrize("xf, refused", [(5, True), (0.0101, True), (0.0099, False), (-0.0099, False),
                                         (-0.011, True)])
def test_a_stable_mode_bounds_its_state(xf, refused):
    # x' = -x + u, |u| <= 0.01 from 0: x stays in [-0.01, 0.01]
    p = _problem({"x": "-x + u"}, {"u": (-0.01, 0.01)}, {"x": 0}, {"x": xf})
    assert bool(unreachable(p)) is refused


@pytest.mark.parametrize("x0, refused", [(2, True), (1.01, True), (0.99, False), (-0.5, False), (-1.5, True)])
def test_an_unstable_mode_from_outside_its_null_controllable_interval(x0, refused):
    # x' = x + u, |u| <= 1: the origin is reachable from |x0| < 1 only
    p = _problem({"x": "x + u"}, {"u": (-1, 1)}, {"x": x0}, {"x": 0})
    why = unreachable(p)
    assert bool(why) is refused
    assert not why or why.startswith("final: unreachable in any time")


def test_a_one_way_integrator_and_a_free_state():
    dyn, b = {"x": "u", "y": "-y + u"}, {"u": (0, 1)}
    assert unreachable(_problem(dyn, b, {"x": 1, "y": 0}, {"x": 0, "y": 0}, states=("x", "y")))
    assert not unreachable(_problem(dyn, b, {"x": 0, "y": 0}, {"x": 1, "y": 0.5}, states=("x", "y")))
    # y free at tf (y's mode bounds y to [0, 1]): x alone rises to 3, not refused
    assert not unreachable(_problem(dyn, b, {"x": 0, "y": 0}, {"x": 3}, states=("x", "y")))
    # y in [0.5, 1] for ever from 0.7 with u in [0.5, 1]: refused where y is fixed at 0, not where free
    b = {"u": (0.5, 1)}
    assert "mode y " in unreachable(_problem(dyn, b, {"x": 0, "y": 0.7}, {"x": 3, "y": 0}, states=("x", "y")))
    assert not unreachable(_problem(dyn, b, {"x": 0, "y": 0.7}, {"x": 3}, states=("x", "y")))


def test_an_eigenvalue_at_round_off_still_moves_its_mode():
    # x' = -1e-12 x + u, u in [0, 1], beside a fast mode: x falls from 1 to 0.5 with u = 0
    # (in about 7e11 s): reachable, though the rate's bound w- = 0 alone says "never falls"
    dyn, st = {"x": "-1e-12*x + u", "y": "-5*y"}, ("x", "y")
    assert not unreachable(_problem(dyn, {"u": (0, 1)}, {"x": 1, "y": 0}, {"x": 0.5, "y": 0}, states=st))
    # x' = u alone cannot fall at all
    assert unreachable(_problem({"x": "u", "y": "-5*y"}, {"u": (0, 1)}, {"x": 1, "y": 0}, {"x": 0.5, "y": 0},
                                states=st))


def test_an_oscillating_mode_bounds_its_amplitude():
    # x'' = -x - 0.2 x' + u: the amplitude of the complex mode is bounded by rho/0.1
    dyn, st = {"x": "v", "v": "-x - 0.2*v + u"}, ("x", "v")
    far = _problem(dyn, {"u": (-0.1, 0.1)}, {"x": 0, "v": 0}, {"x": 2, "v": 0}, states=st)
    assert "oscillating mode" in unreachable(far)
    # with |u| <= 1 the same target is reachable (toc solves it: not refused)
    assert not unreachable(_problem(dyn, {"u": (-1, 1)}, {"x": 0, "v": 0}, {"x": 0.9, "v": 0}, states=st))


def test_the_modal_bound_is_an_outer_bound_of_simulated_motions():
    # random bang-bang controls of the damped oscillator never leave the proven set: the
    # state's stable-mode bound holds along every sampled motion
    from scipy.integrate import solve_ivp

    rng = np.random.default_rng(3)
    A = np.array([[0.0, 1.0], [-1.0, -0.2]])
    lam, V = np.linalg.eig(A.T)
    v = V[:, np.argmax(lam.imag)]
    v = v / np.max(np.abs(v))
    rho = 0.1 * abs(v[1])
    for _ in range(20):
        sw = np.sort(rng.uniform(0, 60, 12))
        u = lambda t: 0.1 * (-1) ** np.searchsorted(sw, t)
        s = solve_ivp(lambda t, y: A @ y + np.array([0.0, u(t)]), (0, 60), [0.0, 0.0], max_step=0.05)
        assert np.max(np.abs(v @ s.y)) <= rho / 0.1 * (1 + 1e-6)


# quadratic drag v' = u − 0.1·v|v|, |u| <= 1: the speed tends to √10 = 3.1623 and never passes it
@pytest.mark.parametrize("vf, refused", [(20, True), (3.2, True), (3.1, False), (-3.1, False), (-3.2, True)])
def test_quadratic_drag_caps_the_speed(vf, refused):
    p = _problem({"x": "v", "v": "u - 0.1*v*abs(v)"}, {"u": (-1, 1)}, {"x": 0, "v": 0}, {"x": 1, "v": vf},
                 states=("x", "v"))
    why = unreachable(p)
    assert bool(why) is refused
    if refused:
        assert ("rises above" if vf > 0 else "falls below") in why and "the rate of v" in why


@pytest.mark.parametrize("xf, refused", [(5, True), (0.22, True), (0.21, False), (-0.21, False)])
def test_a_cubic_restoring_rate_caps_its_state(xf, refused):
    # x' = −x³ + u, |u| <= 0.01: x stays below 0.01^(1/3) = 0.2154
    p = _problem({"x": "-x**3 + u"}, {"u": (-0.01, 0.01)}, {"x": 0}, {"x": xf})
    assert bool(unreachable(p)) is refused


@pytest.mark.parametrize("dynamics, final", [
    ({"th": "w", "w": "-sin(th) - 0.5*w + u"}, {"th": 3.14159, "w": 0}),        # coupled: no one-state proof
    ({"th": "w", "w": "-sin(th) - 0.5*w + u*(1 + t)"}, {"th": 0, "w": 20}),    # w depends on th and t
    ({"th": "w", "w": "u**2 - 2"}, {"th": 0, "w": 5}),                         # not affine in u
])
def test_no_barrier_is_claimed_where_the_rate_has_other_states_or_is_not_affine(dynamics, final):
    p = _problem(dynamics, {"u": (-0.2, 0.2)}, {"th": 0, "w": 0}, final, states=("th", "w"))
    assert unreachable(p) == ""


def test_the_barrier_holds_along_simulated_motions():
    # random bang-bang controls of the drag car never pass the level the proof names
    from scipy.integrate import solve_ivp

    p = _problem({"x": "v", "v": "u - 0.1*v*abs(v)"}, {"u": (-1, 1)}, {"x": 0, "v": 0}, {"x": 1, "v": 20},
                 states=("x", "v"))
    level = float(unreachable(p).split("at v = ")[1].split(" ")[0])
    assert np.sqrt(10) < level < 3.3
    rng = np.random.default_rng(5)
    for _ in range(10):
        sw = np.sort(rng.uniform(0, 40, 6))
        u = lambda t: (-1) ** (np.searchsorted(sw, t) + 1)
        s = solve_ivp(lambda t, y: [y[1], u(t) - 0.1 * y[1] * abs(y[1])], (0, 40), [0.0, 0.0], max_step=0.05)
        assert np.max(np.abs(s.y[1])) < level


@pytest.mark.parametrize("path", sorted(PROBLEMS.glob("*.yaml")), ids=lambda p: p.stem)
def test_no_shipped_problem_is_refused(path):
    assert unreachable(load_problem(path)) == ""


def test_the_cli_says_so_in_one_line(tmp_path):
    f = tmp_path / "far.yaml"
    f.write_text("name: far\nstates: [x]\ncontrols: [u]\ndynamics: {x: -x + u}\nbounds: {u: [-0.01, 0.01]}\n"
                 "initial: {x: 0}\nfinal: {x: 5}\nsolver: {tf0: 10}\n")
    res = CliRunner().invoke(app, ["solve", str(f), "-o", str(tmp_path / "o.h5"), "--quiet"])
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == 1 and len(lines) == 1, res.stderr
    assert lines[0].startswith("no solution: final: unreachable in any time") and "[-0.01, 0.01]" in lines[0]
