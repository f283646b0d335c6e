"""Path and terminal constraints: the syntax, the junction-time finish, the check on [0, tf]."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from toc_cli.errors import InputError
from toc_cli.model.constraints import parse_item, split_chain
from toc_cli.model.problem import load_problem, problem_from_text
from toc_cli.settings import DEFAULT

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"
V = sp.Symbol("v", real=True)


def _parse(text, key):
    return sp.sympify(text, locals={"v": V})          # test-only: the operands of trusted test strings


def test_a_chain_splits_at_depth_zero_only():
    parts, ops = split_chain("-0.5 <= (v) <= max(0.5, 1)", "k")
    assert ops == ["<=", "<="] and [p.strip() for p in parts] == ["-0.5", "(v)", "max(0.5, 1)"]


def test_every_link_in_normal_form_with_its_scale():
    lo, hi = parse_item("-0.07 <= v <= 0.07", "constraints.0", _parse, final=False)
    assert sp.simplify(lo.g - (-0.07 - V)) == 0 and sp.simplify(hi.g - (V - 0.07)) == 0
    assert lo.scale == hi.scale == 1.0
    (big,) = parse_item("v >= 20", "constraints.1", _parse, final=False)
    assert sp.simplify(big.g - (20 - V)) == 0 and big.scale == 20.0
    (eq,) = parse_item("v == 3", "final_constraints.0", _parse, final=True)
    assert eq.equality and sp.simplify(eq.g - (V - 3)) == 0


@pytest.mark.parametrize("text, final, msg", [
    ("v == 1", False, "holds only at tf"), ("v = 1", False, "single '='"), ("v != 1", False, "'!='"),
    ("v", False, "not a comparison"), ("1 <= v >= 0", False, "one way"), ("1 <= 2", False, "no state"),
    ("0 == v == 1", True, "cannot be chained"),
])
def test_malformed_items_name_the_item(text, final, msg):
    with pytest.raises(InputError) as e:
        parse_item(text, "constraints.3", _parse, final=final)
    assert e.value.key == "constraints.3" and msg in str(e.value)


def test_the_time_in_a_constraint_adds_the_clock():
    text = (PROBLEMS / "double_integrator_speed_limit.yaml").read_text().replace('"-0.5 <= v <= 0.5"',
                                                                               '"v <= 0.5 + t"')
    assert problem_from_text(text).time_varying


def test_final_may_be_left_out_when_final_constraints_fix_the_end():
    p = load_problem(PROBLEMS / "mountain_car.yaml")
    assert p.final == (None, None) and len(p.final_constraints) == 2 and not p.starts_at_target


def test_a_start_on_the_terminal_surface_is_tf_zero():
    p = load_problem(PROBLEMS / "mountain_car.yaml", ["initial.x=0.6"])
    assert p.starts_at_target



_TARGET = """
name: target
states: [x, v]
controls: [u]
dynamics: {{x: v, v: u}}
bounds: {{u: [-1, 1]}}
initial: {initial}
final: {final}
constraints: {path}
final_constraints: {terminal}
solver: {{tf0: 5}}
"""


@pytest.mark.parametrize("path, terminal", [('["v <= 0"]', "[]"), ('["0 >= v"]', "[]"), ('["-v >= 0"]', "[]"),
                                            ("[]", '["x <= 0"]'), ('["v <= 0"]', '["v == 0"]')])
def test_a_constraint_that_is_one_state_is_checked_at_both_ends(path, terminal):
    # g is then the bare symbol v (or x), whose substitution is a number: it was a Python
    # float, and the checks asked it for sympy's is_number
    text = _TARGET.format(initial="{x: 1, v: 0}", final="{x: 0, v: 0}", path=path, terminal=terminal)
    p = problem_from_text(text)
    assert not p.starts_at_target
    at = _TARGET.format(initial="{x: 0, v: 0}", final="{x: 0, v: 0}", path=path, terminal=terminal)
    assert problem_from_text(at).starts_at_target


@pytest.mark.parametrize("path, initial, final, refused", [
    ('["u >= 1"]', "{x: 0, v: 0}", "{x: 1, v: 0}", False),                 # u = 1 meets it
    ('["u >= 1.000001"]', "{x: 0, v: 0}", "{x: 1, v: 0}", True),
    ('["u*v <= 0.5"]', "{x: 0, v: 0}", "{x: 3, v: 0}", False),             # not affine: left to the solve
    ('["u + v >= 0.5"]', "{x: 0, v: 0}", "{x: 3, v: 0}", False),           # u in [0.5, 1] at both ends
    ('["u + v >= 1.5"]', "{x: 0, v: 1}", "{x: 3, v: 0.4}", True),          # u >= 1.1 at the target
    ('["u + v >= 1.5"]', "{x: 0, v: 1}", "{x: 3}", False),                 # v free at tf
    ('["u <= 0.5", "u >= 0.5"]', "{x: 0, v: 0}", "{x: 3, v: 0}", False),   # the single point u = 0.5
    ('["u <= 0.4", "u >= 0.5"]', "{x: 0, v: 0}", "{x: 3, v: 0}", True),
])
def test_the_controls_are_refused_only_where_no_control_in_the_box_meets_the_constraints(path, initial, final,
                                                                                        refused):
    text = _TARGET.format(initial=initial, final=final, path=path, terminal="[]")
    if refused:
        with pytest.raises(InputError, match="no control within the bounds meets"):
            problem_from_text(text)
    else:
        problem_from_text(text)


@pytest.mark.parametrize("final, path, terminal, refused", [
    ("{x: 5, v: 1}", '["v <= 1"]', "[]", False),                          # on the bound: admissible
    ("{x: 5, v: 1.000001}", '["v <= 1"]', "[]", True),
    ("{x: 0.3}", "[]", '["x**2 + v**2 == 0.25"]', False),                  # v = ±0.4 meets it
    ("{x: 0.5}", "[]", '["x**2 + v**2 == 0.25"]', False),                  # v = 0 meets it
    ("{x: 0.51}", "[]", '["x**2 + v**2 == 0.25"]', True),                  # v² = −0.0101
    ("{x: 2}", '["v <= 1"]', '["x + v >= 2.5"]', False),                   # v in [0.5, 1]
    ("{x: 2}", '["x**2 + v**2 <= 1"]', "[]", True),                        # 4 + v² > 1 for every v
    ("{x: 0.5}", '["x**2 + v**2 <= 1"]', "[]", False),
    ("{x: 1}", '["v <= 0.5 + t"]', "[]", False),                           # the clock is free at tf
])
def test_a_target_is_refused_only_where_no_final_state_meets_the_constraints(final, path, terminal, refused):
    text = _TARGET.format(initial="{x: 0, v: 0}", final=final, path=path, terminal=terminal)
    if refused:
        with pytest.raises(InputError, match=r"^final.*the target violates"):
            problem_from_text(text)
    else:
        problem_from_text(text)


def test_boundary_law_of_an_order_two_constraint():
    """|v| <= 1 on x''' = j is of order 2 (v'' = j): the law on its arc is j = 0, and entry
    needs v = 1 and a = 0."""
    from toc_cli.finish.constrained import Arc, Laws
    from toc_cli.model.constraint_kit import time_derivatives

    p = load_problem(PROBLEMS / "jerk_limited_move.yaml")
    v_hi = next(k for k, c in enumerate(p.path_constraints) if c.text == "-1 <= v <= 1" and c.g.has(
        sp.Symbol("v", real=True)) and c.g.coeff(sp.Symbol("v", real=True)) == 1)
    d = time_derivatives(p, p.path_constraints[v_hi].g)
    assert len(d) == 3 and d[-1] == sp.Symbol("j", real=True)
    law = Laws(p).law(Arc((None,), (v_hi,)))
    assert law(np.array([1.0, 1.0, 0.0])) == pytest.approx([0.0])


def test_the_check_finds_a_violation_between_grid_points():
    """A path that crosses the limit between two grid samples only: the grid misses it, the
    search on the trajectory finds it, at the right time."""
    from toc_cli.check.constraints import check_constraints

    p = load_problem(PROBLEMS / "double_integrator_speed_limit.yaml")
    grid = np.linspace(0.0, 1.0, 11)

    def state(t):                                 # v peaks at 0.5 + 1e-3 at t = 0.55
        return np.array([0.0, 0.5 + 1e-3 - 0.5 * (t - 0.55) ** 2])
    x = np.array([state(t) for t in grid]).T
    on_grid = check_constraints(p, grid, x, lambda t: np.zeros(1), 1.0)
    assert max(r.violation for r in on_grid) < 1e-3 - 1e-4
    dense = check_constraints(p, grid, x, lambda t: np.zeros(1), 1.0, pieces=[(0.0, 1.0, state)])
    worst = max(dense, key=lambda r: r.violation)
    assert worst.violation == pytest.approx(1e-3, rel=1e-6) and worst.where == pytest.approx(0.55, abs=1e-6)


def _solved(name, *overrides):
    """The summary of a problems/ file's solve; without overrides the known-answer library's
    solve of it (once per session: test_cases.py checks the same solve)."""
    from cases import BY_NAME, solved

    from toc_cli.io.summary import make_summary
    from toc_cli.solve.pipeline import solve_problem

    if not overrides and name in BY_NAME:
        return make_summary(solved(BY_NAME[name], "fast"), "")
    return make_summary(solve_problem(load_problem(PROBLEMS / f"{name}.yaml", list(overrides))), "")


def _converged(s, tf, rtol=1e-9):
    assert s["status"] == "converged", s["message"]
    assert s["tf"] == pytest.approx(tf, rel=rtol)
    assert s["terminal_miss"] <= 1e-8 and s["max_violation"] <= 1e-9


def test_speed_limit_closed_form():
    """accelerate to the limit V, cruise, brake: tf = D/V + V/A, junctions at V/A and tf − V/A."""
    s = _solved("double_integrator_speed_limit")
    _converged(s, 2.5)
    assert s["arc_kinds"]["u"] == ["upper", "boundary", "lower"]
    np.testing.assert_allclose(s["switch_times"]["u"], [0.5, 2.0], atol=1e-9)
    s = _solved("double_integrator_speed_limit", "initial.x=-3")
    _converged(s, 3 / 0.5 + 0.5)


@pytest.mark.slow
def test_jerk_limited_move_seven_segments():
    s = _solved("jerk_limited_move")
    _converged(s, 5 / 1 + 1 / 1 + 1 / 2)
    assert len(s["arc_kinds"]["j"]) == 7
    np.testing.assert_allclose(s["switch_times"]["j"], [0.5, 1.0, 1.5, 5.0, 5.5, 6.0], atol=1e-9)


@pytest.mark.slow
def test_keep_out_zone_needs_no_extra_time():
    """The x axis alone needs tf = 4 (bang-bang over 4 with |ux| <= 1); a bang-bang-bang uy
    lifts the path to (0, 1) at t = 2, on the disk, outside it elsewhere: tf = 4 exactly."""
    s = _solved("keep_out")
    _converged(s, 4.0)


@pytest.mark.slow
def test_mountain_car_terminal_inequality_active():
    from analytic import mountain_car_optimum

    tf, t1, t2, resid = mountain_car_optimum()
    assert resid < 1e-12
    s = _solved("mountain_car")
    _converged(s, tf)
    np.testing.assert_allclose(s["switch_times"]["u"], [t1, t2], atol=1e-8)   # polished on eq. 10
    fin = {r["text"]: r for r in s["constraints"] if r["final"]}
    assert fin["x >= 0.5"]["active"] and abs(fin["x >= 0.5"]["max_value"]) < 1e-9


@pytest.mark.slow
def test_orbit_raising_to_a_circular_orbit_with_an_active_inequality():
    """v == 1/sqrt(r), r >= 1.5237, u(tf) = 0: the same tf as to r = 1.5237 (the independent
    shooting's), with r >= 1.5237 active and its multiplier >= 0."""
    import json

    ref = json.loads((Path(__file__).parent / "data" / "references.json").read_text())["orbit_raising"]["tf"]
    s = _solved("orbit_raising_circular")
    assert s["status"] == "converged", s["message"]
    assert s["tf"] == pytest.approx(ref, rel=1e-9) and s["interior_gradient"] < 1e-8
    fin = {r["text"]: r for r in s["constraints"]}
    assert fin["r >= 1.5237"]["active"] and fin["r >= 1.5237"]["multiplier"].endswith(">= 0")
    assert fin["v == 1/sqrt(r)"]["max_violation"] < 1e-9


def test_a_norm_bound_without_boxes_is_solved_in_polar_form():
    p = load_problem(PROBLEMS / "thrust_norm.yaml")
    assert p.controls == ("ux_uy_norm", "ux_uy_angle") and p.bounds[0] == (0.0, 1.0)
    assert p.bounds[1] == pytest.approx((-np.pi, np.pi)) and not p.path_constraints
    r, th = sp.symbols("ux_uy_norm ux_uy_angle", real=True)
    assert sp.simplify(p.dynamics[2] - r * sp.cos(th)) == 0 and sp.simplify(p.dynamics[3] - r * sp.sin(th)) == 0


def test_a_norm_bound_beside_boxes_it_implies_is_solved_in_polar_form():
    """Boxes that hold the disk add nothing (the same feasible set): polar form, as
    without them; a box that cuts the disk keeps the disk a constraint."""
    text = (PROBLEMS / "thrust_norm.yaml").read_text()
    p = problem_from_text(text.replace("bounds: {}", "bounds: {ux: [-1, 1], uy: [-2, 1.5]}"))
    assert p.controls == ("ux_uy_norm", "ux_uy_angle") and p.bounds[0] == (0.0, 1.0) and not p.path_constraints
    for box in ("{ux: [-1, 1], uy: [-0.8, 1]}", "{ux: [-1, 1], uy: [-1, 0.5]}"):
        p = problem_from_text(text.replace("bounds: {}", f"bounds: {box}"))
        assert p.controls == ("ux", "uy") and len(p.path_constraints) == 1


def test_the_radius_is_read_from_the_constraint():
    text = (PROBLEMS / "thrust_norm.yaml").read_text().replace("ux**2 + uy**2 <= 1", "4*ux**2 + 4*uy**2 <= 9")
    assert problem_from_text(text).bounds[0] == pytest.approx((0.0, 1.5))


def test_the_direct_transcription_of_a_norm_bound_is_cartesian():
    """The NLP takes u_a, u_b in the norm's and the angle's slots, f as the user wrote it
    (in (r, θ) every r = 0 is a stationary point whatever θ); its solution goes back to
    (r, θ).  A θ alone has no smooth Cartesian form."""
    from toc_cli.candidates.direct import (_cartesian_to_polar, _polar_to_cartesian, _to_cartesian,
                                           dynamics_function, polar_slots)

    p = load_problem(PROBLEMS / "thrust_norm.yaml")
    f = dynamics_function(p, {}, cartesian=True)
    x, u = [0.1, 0.2, 0.3, -0.4], [0.6, -0.7]
    np.testing.assert_allclose(np.asarray(f(x, u), float).ravel(), [0.3, -0.4, 0.6, -0.7], atol=1e-15)
    th = sp.Symbol("ux_uy_angle", real=True)
    assert _to_cartesian(p, [sp.sin(th)]) is None
    slots = polar_slots(p)
    assert slots == [(0, 1, 1.0)]
    polar = np.array([[1.0, 0.5, 1.0], [3.0, -2.0, -np.pi]])
    np.testing.assert_allclose(_cartesian_to_polar(_polar_to_cartesian(polar, slots), slots), polar, atol=1e-15)


@pytest.mark.slow
def test_a_thrust_norm_answer_whose_angle_crosses_pi():
    """From (0, 0) moving at (0, 1) to rest at (2, 0): the primer vector turns through ±π.
    The polar NLP ended on a coast (r = 0) 1.6% above the optimum; the Cartesian one finds
    the extremal, equal to the independent shooting's."""
    from analytic import thrust_norm_optimum

    tf, resid = thrust_norm_optimum((0.0, 1.0), (2.0, 0.0))
    assert resid < 1e-12
    s = _solved("thrust_norm", "initial.vy=1", "final.x=2", "final.y=0")
    assert s["status"] == "converged", s["message"]
    assert s["tf"] == pytest.approx(tf, rel=1e-9)
    assert s["arc_kinds"]["ux_uy_norm"] == ["upper"]


OSCILLATOR_TOUCH = """name: oscillator_touch
states: [x, v]
controls: [u]
dynamics: {x: v, v: -x + u}
bounds: {u: [-1, 1]}
constraints: ["x >= -0.5"]
initial: {x: 2.4, v: 0.3}
final: {x: 0, v: 0}
solver: {tf0: 5}
"""


def test_the_junction_rows_hold_the_maximum_between_samples():
    """At the closed-form durations the middle arc touches x = −0.5 between two of its
    samples (0.014 below it at the nearest); the rows hold the maximum itself, 0."""
    from analytic import oscillator_touch_optimum

    from toc_cli.finish.constrained import Arc, JunctionProblem, Laws

    p = problem_from_text(OSCILLATOR_TOUCH)
    _, d = oscillator_touch_optimum()
    jp = JunctionProblem(p, [Arc((-1.0,)), Arc((1.0,)), Arc((-1.0,))], Laws(p))
    eq, ineq, pieces = jp._all(np.array(d))
    assert np.max(np.abs(eq)) < 1e-9
    assert abs(np.min(ineq)) < 1e-9
    t = np.linspace(0.0, d[1], 24) + d[0]
    assert np.min(pieces[1].sol(t)[0]) > -0.5 + 1e-3          # the samples alone miss it
    for k in (0.99, 1.01):                  # another first arc: another circle, a dip or a gap
        dk = np.array(d) * [k, 1.0, 1.0]
        eq, ineq, pieces = jp._all(dk)
        dense = pieces[1].sol(np.linspace(dk[0], dk[0] + dk[1], 200001))[0] + 0.5
        assert abs(np.min(ineq) - np.min(dense)) < 1e-9 and abs(np.min(dense)) > 1e-4


@pytest.mark.slow
def test_a_touch_point_inside_an_arc():
    """x >= −0.5 touched once inside the middle arc of u = −1, +1, −1: the closed form of
    analytic.oscillator_touch_optimum (arcs on circles of the phase plane); the constraint
    is active (the oscillator's unconstrained optimum from the same start is lower)."""
    from analytic import harmonic_oscillator_optimum, oscillator_touch_optimum

    from toc_cli.io.summary import make_summary
    from toc_cli.solve.pipeline import solve_problem

    tf, d = oscillator_touch_optimum()
    assert harmonic_oscillator_optimum((2.4, 0.3))[0] < tf * (1 - 1e-4)
    s = make_summary(solve_problem(problem_from_text(OSCILLATOR_TOUCH)), "")
    _converged(s, tf)
    np.testing.assert_allclose(s["switch_times"]["u"], np.cumsum(d)[:2], atol=1e-8)


NORM_DISK = """name: norm_disk
states: [x, y, vx, vy]
controls: [ux, uy]
dynamics: {x: vx, y: vy, vx: ux, vy: uy}
bounds: {}
constraints: ["ux**2 + uy**2 <= 1", "x**2 + (y + 0.8)**2 >= 1"]
initial: {x: -2, y: 0, vx: 0, vy: 0}
final: {x: 2, y: 0, vx: 0, vy: 0}
solver: {tf0: 6}
"""


def test_a_turning_thrust_touches_a_keep_out_disk_at_one_point():
    """A thrust-norm bound (the angle an interior arc on all of [0, tf]) from rest at
    (−2, 0) to rest at (2, 0) around a disk that the straight line (tf = 4) would cross:
    the path touches it once, at its top (0, 0.2), at tf/2 by the problem's symmetry (x → −x
    with time reversed).  The shooting has the touch time and its multiplier as unknowns,
    the costate jumps by −ν∇g there and g = ġ = 0.  An independent Hermite–Simpson
    collocation (CasADi, the constraint at every node and midpoint) gives 4.0174270243,
    4.0174270246 and 4.0174270316 on 200, 400 and 800 intervals.  (Before: the direct
    control, unverified, 4.0175077.)"""
    from toc_cli.io.summary import make_summary
    from toc_cli.solve.pipeline import solve_problem

    out = solve_problem(problem_from_text(NORM_DISK))
    s = make_summary(out, "")
    _converged(s, 4.0174270246, rtol=3e-9)
    ((tc, nu),) = out.final.answer.singular.touches
    assert tc == pytest.approx(s["tf"] / 2, rel=1e-7) and nu > 0
    x = out.final.answer.singular.state_costate(tc)
    assert x[0] == pytest.approx(0.0, abs=1e-7) and x[1] == pytest.approx(0.2, abs=1e-7)
    # the costate jumps across the touch along ∇g = (−2x, −2(y + 0.8)): p_y only, p_v not
    before, after = (out.final.answer.singular.state_costate(tc + e) for e in (-1e-9, 1e-9))
    np.testing.assert_allclose((after - before)[4:], [0.0, 2 * nu, 0.0, 0.0], atol=1e-6 * max(1.0, nu))


ZERMELO_CEILING = """name: zermelo_ceiling
states: [x, y]
controls: [theta]
dynamics: {x: cos(theta) - y, y: sin(theta)}
bounds: {theta: [-pi, pi]}
constraints: ["y <= 0.7"]
initial: {x: 3.5, y: -1.8}
final: {x: 0, y: 0}
solver: {tf0: 10}
"""


def test_an_interior_arc_answer_that_crosses_a_constraint_seeds_the_direct_nlp_and_the_boundary_arc_is_shot(tmp_path):
    """Zermelo's ship in its shear current (problems/zermelo.yaml) kept below y = 0.7, which
    the free optimum (tests/analytic.zermelo_optimum, 5.26493) crosses, up to y = 0.91.  The
    direct NLP from its own guesses ends at 6.317 on a route below y = 0; the interior-arc
    shooting from it ends at the free optimum, which violates the constraint by 0.24: it is
    set aside, and its motion seeds the NLP again, which rides y = 0.7.  That boundary arc
    (order 1: ẏ = sin θ) is shot between the interior arcs, and the answer is exact against
    the quadrature of tests/analytic.zermelo_ceiling_optimum (5.302468295140), its entry,
    exit and ν included; an independent Hermite–Simpson collocation gave 5.3024683.
    ``toc verify`` replays the stored control, interpolated between its junctions (the
    arc's ends among them: the control has a kink there), and verifies it.
    (Before: the NLP's control, unverified, 2.3e-5 above; before that 5.26493, the
    violating extremal, as 'the replay misses the target'.)"""
    from analytic import zermelo_ceiling_optimum, zermelo_optimum

    from toc_cli.io.output import write_result
    from toc_cli.io.summary import make_summary
    from toc_cli.io.verify_file import verify_file
    from toc_cli.solve.pipeline import solve_problem

    outcome = solve_problem(problem_from_text(ZERMELO_CEILING))
    out = tmp_path / "ceiling.h5"
    s = make_summary(outcome, out)
    write_result(out, outcome, s)
    assert verify_file(out)["verified"]
    free = zermelo_optimum()[0]
    tf, t1, t2, nu = zermelo_ceiling_optimum(0.7)
    assert s["status"] == "converged", s["message"]
    assert s["max_violation"] <= 1e-9 and s["terminal_miss"] <= 1e-8
    assert s["tf"] == pytest.approx(tf, rel=1e-10)
    set_aside = [c for c in s["candidates"] if c["reason"] == "violates a path constraint"]
    assert set_aside and all(c["tf"] == pytest.approx(free, rel=1e-9) for c in set_aside)
    (con,) = s["constraints"]
    a, b = (float(v) for v in con["multiplier"].split("[")[1].split("]")[0].split(","))
    assert a == pytest.approx(t1, abs=1e-5) and b == pytest.approx(t2, abs=1e-5)
    assert float(con["multiplier"].split("nu = ")[1]) == pytest.approx(nu, rel=1e-5)


@pytest.mark.parametrize("initial, final", [("{x: 3.5, y: 0.7}", "{x: 0, y: 0}"),
                                            ("{x: 3.5, y: -1.8}", "{x: 0, y: 0.7}")],
                         ids=["arc from t = 0", "arc to tf"])
def test_a_boundary_arc_at_an_end_of_the_motion_is_shot(initial, final):
    """The same ship starting on the ceiling (the boundary arc begins at t = 0: no entry
    condition, no jump) or bound for a point on it (the arc lasts to tf: the target's row
    along ∇g is implied by the arc, and μ(tf) = 0 picks the multipliers), against the
    quadrature of tests/analytic.zermelo_ceiling_optimum."""
    from analytic import zermelo_ceiling_optimum

    from toc_cli.io.summary import make_summary
    from toc_cli.solve.pipeline import solve_problem

    text = ZERMELO_CEILING.replace("initial: {x: 3.5, y: -1.8}", f"initial: {initial}").replace(
        "final: {x: 0, y: 0}", f"final: {final}")
    x0, xf = (yaml_pair(initial), yaml_pair(final))
    tf, t1, t2, nu = zermelo_ceiling_optimum(0.7, x0, xf)
    s = make_summary(solve_problem(problem_from_text(text)), "")
    assert s["status"] == "converged", s["message"]
    assert s["max_violation"] <= 1e-9 and s["terminal_miss"] <= 1e-8
    assert s["tf"] == pytest.approx(tf, rel=1e-10)
    (con,) = s["constraints"]
    a, b = (float(v) for v in con["multiplier"].split("[")[1].split("]")[0].split(","))
    assert a == pytest.approx(t1, abs=1e-5) and b == pytest.approx(t2, abs=1e-5)
    assert float(con["multiplier"].split("nu = ")[1]) == pytest.approx(nu, rel=1e-5, abs=1e-9)


def yaml_pair(text: str) -> tuple[float, float]:
    """(x, y) of a flow mapping '{x: a, y: b}'."""
    import yaml

    d = yaml.safe_load(text)
    return float(d["x"]), float(d["y"])


ROCKET_VX_CAP = """name: rocket_vx_cap
states: [x, y, vx, vy]
controls: [b]
dynamics: {x: vx, y: vy, vx: 2*cos(b), vy: 2*sin(b) - 1}
bounds: {b: [-pi, pi]}
constraints: ["vx <= 1.2"]
initial: {x: 0, y: 0, vx: 0, vy: 0}
final: {x: 2, y: 1, vy: 0}
solver: {tf0: 4}
"""


@pytest.mark.slow
def test_a_boundary_arc_whose_control_changes_root_is_shot():
    """A thrust-steered rocket (thrust 2, gravity 1) to x = 2, y = 1, vy = 0 under vx <= 1.2.
    On the cap 2 cos b = 0 has two roots, thrust up (b = π/2) and down (b = −π/2); the
    optimum rides the cap to tf, up, then down from where the other root gives the lower
    H.  toc: 2.0724947 (the direct NLP's control: 2.0728668).  An independent
    Hermite–Simpson collocation (controls at nodes and midpoints) from toc's motion gives
    2.0724998 and 2.0724981 on 400 and 800 intervals (its control cannot jump inside an
    interval); from straight-line guesses it ends at a slower local minimum, 2.07364,
    which this answer must beat."""
    from toc_cli.io.summary import make_summary
    from toc_cli.solve.pipeline import solve_problem

    s = make_summary(solve_problem(problem_from_text(ROCKET_VX_CAP)), "")
    assert s["status"] == "converged", s["message"]
    assert s["max_violation"] <= 1e-9 and s["terminal_miss"] <= 1e-8
    assert s["tf"] < 2.0724981 and s["tf"] == pytest.approx(2.0724981, rel=5e-6)
    assert "changes root at t = " in s["constraints"][0]["multiplier"]


ZERMELO_DISK = ZERMELO_CEILING.replace("zermelo_ceiling", "zermelo_disk").replace(
    '"y <= 0.7"', '"(x - 3)**2 + (y - 0.75)**2 >= 0.09"')


@pytest.mark.slow
def test_a_boundary_arc_along_a_keep_out_disk_is_shot_and_its_other_side_tried():
    """Zermelo's ship around a disk that the free optimum crosses.  The direct NLP ends at a
    slower local minimum (5.4538 or 6.2239, with the solver's settings); the free
    extremal from its costate is faster and crosses the disk; its motion seeds the NLP,
    which passes on the other side, and that solution's boundary arc along the circle
    (the heading turns along it: the boundary control is solved at every point), shot,
    is the answer: 5.2849537, where an independent Hermite–Simpson collocation from toc's
    motion gives 5.2849544 (N = 400; its own error is about 1e-6)."""
    from toc_cli.io.summary import make_summary
    from toc_cli.solve.pipeline import solve_problem

    s = make_summary(solve_problem(problem_from_text(ZERMELO_DISK)), "")
    assert s["status"] == "converged", s["message"]
    assert s["max_violation"] <= 1e-9 and s["terminal_miss"] <= 1e-8
    assert s["tf"] == pytest.approx(5.2849544, rel=1e-6)
    assert any(c["source"] == "direct" and c["reason"].startswith("from the interior-arc answer's motion")
               for c in s["candidates"])
    assert s["candidates"][0]["tf"] > s["tf"] * (1 + 1e-3)          # the first direct solution: slower
    assert "boundary arc on" in s["constraints"][0]["multiplier"]


def test_the_direct_candidate_starts_from_a_feasible_fixed_tf_solution():
    """The fixed-tf minimum-energy NLP (eq. 11 at the guess's tf) turns the straight line,
    which contradicts the dynamics, into a start that meets the collocation equations, both
    ends and x >= -0.5 at tf0; the time-optimal NLP from it comes within the mesh's error
    of the closed form (from the straight line itself IPOPT ended infeasible after 4-11 s)."""
    import time

    import casadi as ca
    from analytic import oscillator_touch_optimum

    from toc_cli.candidates.direct import _Transcription, straight_line_guess

    p = problem_from_text(OSCILLATOR_TOUCH)
    tune = replace(DEFAULT.direct, intervals=DEFAULT.constraints.intervals, max_iter=DEFAULT.constraints.max_iter)
    tr = _Transcription(p, {}, tune)
    tr.set_guess(*straight_line_guess(p, p.solver.tf0, tune.intervals))
    g_of = ca.Function("g", [tr._nlp["x"]], [tr._nlp["g"]])
    g = np.asarray(g_of(tr.w0)).ravel()
    assert np.max(np.maximum(tr.lbg - g, g - tr.ubg)) > 0.1          # the line is far from feasible
    assert tr.feasible_start() == ""
    g = np.asarray(g_of(tr.w0)).ravel()
    assert np.max(np.maximum(tr.lbg - g, g - tr.ubg)) < 1e-7
    assert tr.w0[0] == p.solver.tf0 and np.all(tr.w0 >= tr.lbx - 1e-8) and np.all(tr.w0 <= tr.ubx + 1e-8)
    d = tr.solve("test", time.perf_counter())
    assert d.ok and abs(d.tf / oscillator_touch_optimum()[0] - 1) < 1e-3


KEEP_OUT_OFF_AXIS = """name: keep_out_off_axis
states: [x, y, vx, vy]
controls: [ux, uy]
dynamics: {x: vx, y: vy, vx: ux, vy: uy}
bounds: {ux: [-1, 1], uy: [-1, 1]}
constraints: ["(x - 0.3)**2 + (y - 0.2)**2 >= 1.96"]
initial: {x: -2, y: 0, vx: 0, vy: 0}
final: {x: 2, y: 0, vx: 0, vy: 0}
solver: {tf0: 5}
"""


@pytest.mark.slow
def test_a_keep_out_zone_passed_below_with_a_non_unique_control():
    """Around a disk whose lowest point is y = -1.2: y must dip to -1.2 and back to rest,
    which takes at least 4·sqrt(1.2) with |uy| <= 1, and x (4 in 4 s alone) has slack, so
    ux is non-unique.  A control of that tf exists (uy -1, +1, -1 at tf/4, tf/2, tf/4 with
    x at 0.3 at tf/2), so it is the optimum.  Whatever toc answers must hold the constraint
    and respect the bound; a converged answer must be the optimum.  ux is read as free
    constants where the direct control sits inside its bounds.  (Before: the answer cut
    the disk by 7e-5; with ux snapped to its bounds, the finished arcs were 'converged' at
    4.8e-4 above the optimum.)"""
    from toc_cli.io.summary import make_summary
    from toc_cli.solve.pipeline import solve_problem

    best = 4 * np.sqrt(1.2)
    s = make_summary(solve_problem(problem_from_text(KEEP_OUT_OFF_AXIS)), "")
    _converged(s, best)
    assert "constant" in s["arc_kinds"]["ux"] and set(s["arc_kinds"]["uy"]) == {"lower", "upper"}
    np.testing.assert_allclose(s["switch_times"]["uy"], [best / 4, 3 * best / 4], atol=1e-8)
    # the snapped reading's arcs were set aside: finished, but slower
    assert any(not r["accepted"] and r["tf"] > best * (1 + 1e-4) for r in s["candidates"])


def test_the_tightened_direct_nlp_holds_its_margin():
    """Tightened by a margin, every path-constraint row of the direct NLP at its collocation
    points is at least margin × scale inside its bound, and the tf does not drop."""
    import time

    import casadi as ca

    from toc_cli.candidates.direct import _Transcription, straight_line_guess

    p = problem_from_text(OSCILLATOR_TOUCH)
    tune = replace(DEFAULT.direct, intervals=DEFAULT.constraints.intervals, max_iter=DEFAULT.constraints.max_iter)
    tr = _Transcription(p, {}, tune)
    tr.set_guess(*straight_line_guess(p, p.solver.tf0, tune.intervals))
    assert tr.feasible_start() == ""
    d = tr.solve("test", time.perf_counter())
    t = tr.tightened(d, [1e-2])
    assert d.ok and t.ok and t.tf >= d.tf
    start, count = tr.path_start, len(tr.path_index)
    g = np.asarray(ca.Function("g", [tr._nlp["x"]], [tr._nlp["g"]])(t.w)).ravel()[start:start + count]
    # every mesh and collocation point but x(0) and x(tf), whose states are fixed
    assert set(tr.path_index) == {0} and count == tune.intervals * (tune.degree + 1) - 1
    assert np.max(g) <= -1e-2 * p.path_constraints[0].scale + 1e-8
    assert np.max(np.asarray(ca.Function("g", [tr._nlp["x"]], [tr._nlp["g"]])(d.w)).ravel()[start:start + count]) > -1e-6


CLIMB_LIMIT = """name: climb_limit
states: [x, y, vx, vy]
controls: [b]
dynamics: {x: vx, y: vy, vx: 2.5*cos(b), vy: 2.5*sin(b) - 1}
bounds: {b: [-pi, pi]}
constraints: ["vy <= 0.3*vx", "x <= 5"]
initial: {x: 0, y: 0, vx: 0, vy: 0}
final: {x: 5, y: 0.6, vx: 2, vy: 0}
solver: {tf0: 3}
"""


def test_no_row_of_the_direct_nlp_is_a_constant():
    """A state constraint at a mesh point whose states are all fixed is a constant row
    (checked when the file is read): vy <= 0.3·vx from rest is g = 0 there, with no
    gradient and a slack with no interior, and IPOPT spent its time limit on it (the
    flight-path limit failed after 69 s, from every guess).  Every constraint row must
    depend on a free variable: both constraints are left out at x(0) and, the target
    fixing x, vx and vy, at x(tf) as well."""
    import casadi as ca

    from toc_cli.candidates.direct import _Transcription

    p = problem_from_text(CLIMB_LIMIT)
    tune = replace(DEFAULT.direct, intervals=20, max_iter=DEFAULT.constraints.max_iter)
    tr = _Transcription(p, {}, tune)
    free = np.flatnonzero(tr.lbx < tr.ubx)
    jac = ca.jacobian(tr._nlp["g"], tr._nlp["x"]).sparsity()
    rows = np.asarray(ca.DM(jac, 1))[:, free]
    assert np.all(rows.any(axis=1))
    N, d = tune.intervals, tune.degree
    # both constraints at every mesh and collocation point except the two fixed ends
    assert len(tr.path_index) == 2 * (N * (d + 1) - 1)
    assert np.bincount(tr.path_index).tolist() == [N * (d + 1) - 1] * 2


CLIMB_FROM_REST = CLIMB_LIMIT.replace('constraints: ["vy <= 0.3*vx", "x <= 5"]', 'constraints: ["vy <= 0.3*vx"]').replace(
    "final: {x: 5, y: 0.6, vx: 2, vy: 0}", "final: {y: 0.6, vx: 2, vy: 0}")


def test_a_boundary_arc_from_the_start_that_changes_root_then_turns_through_the_seam(tmp_path):
    """A rocket from rest under a climb limit vy <= 0.3·vx, active at t = 0: it rides the
    limit accelerating, then decelerating along it (the other root of S⁽¹⁾ = 0, b = 3.04),
    and leaves it turning its thrust on through ±π to −1.66.  The answer is exact against
    tests/analytic.climb_limit_optimum (that structure minimized over its linear-tangent
    law, by quadrature: 1.562326453008), and ``toc verify`` replays it.  (Before: the
    direct NLP spent its time limit on the constant row g(x(0)) = 0, and failed; then the
    NLP's angle sat at its bound −π, 1e-3 above; then H(0) = 0 was evaluated with the
    root the arc ended on, not the one it started on, and the shooting did not converge;
    the replay of a stored answer whose arc begins at 0 raised on its empty first piece.)"""
    from analytic import climb_limit_optimum

    from toc_cli.io.output import write_result
    from toc_cli.io.summary import make_summary
    from toc_cli.io.verify_file import verify_file
    from toc_cli.solve.pipeline import solve_problem

    outcome = solve_problem(problem_from_text(CLIMB_FROM_REST))
    out = tmp_path / "climb.h5"
    s = make_summary(outcome, out)
    write_result(out, outcome, s)
    tf, t_switch, t_exit = climb_limit_optimum()
    assert s["status"] == "converged", s["message"]
    assert s["max_violation"] <= 1e-9 and s["terminal_miss"] <= 1e-8
    assert s["tf"] == pytest.approx(tf, rel=1e-10)
    assert "changes root at t = " in s["constraints"][0]["multiplier"]
    # the reference's times are fixed to about 1e-8 (tf is flat in its law's constant)
    assert s["constraints"][0]["active"] == [[0.0, pytest.approx(t_exit, abs=1e-6)]]
    assert verify_file(out)["verified"]


ZERMELO_ON_ITS_CEILING = """name: zermelo_on_its_ceiling
states: [x, y]
controls: [theta]
dynamics: {x: cos(theta) + 0.5*(1 + y), y: sin(theta)}
bounds: {theta: [-pi, pi]}
constraints: ["y <= 1"]
initial: {x: 0, y: 1}
final: {x: 5, y: 0}
solver: {tf0: 3}
"""


def test_a_ship_that_starts_on_its_ceiling_rides_it_first():
    """A ship in a current 0.5·(1 + y) starting on its ceiling y <= 1, bound downstream and
    down to (5, 0): it rides the ceiling (the fastest current) from t = 0 and leaves it.
    An independent Hermite–Simpson collocation (heading bounds ±3π, N = 400 and 800, eight
    guesses each) gives 2.857313665 (the two meshes agree to 6e-12).  (Before the direct
    NLP's changes of 0.21.0, the direct control, unverified, 2 % above.)"""
    from toc_cli.io.summary import make_summary
    from toc_cli.solve.pipeline import solve_problem

    s = make_summary(solve_problem(problem_from_text(ZERMELO_ON_ITS_CEILING)), "")
    assert s["status"] == "converged", s["message"]
    assert s["max_violation"] <= 1e-9 and s["terminal_miss"] <= 1e-8
    assert s["tf"] == pytest.approx(2.857313665, rel=1e-9)
    assert s["constraints"][0]["active"][0][0] == 0.0


CLIMB_TO_A_POINT = CLIMB_LIMIT.replace('constraints: ["vy <= 0.3*vx", "x <= 5"]', 'constraints: ["vy <= 0.35*vx"]').replace(
    "final: {x: 5, y: 0.6, vx: 2, vy: 0}", "final: {x: 4, y: 1.2, vx: 1, vy: 0}").replace(
    "2.5*cos(b), vy: 2.5*sin(b) - 1", "2*cos(b), vy: 2*sin(b) - 0.5")


def test_a_start_on_the_boundary_that_leaves_it_at_once_is_no_arc():
    """A rocket (thrust 2, gravity 0.5) from rest under vy <= 0.35·vx to x = 4, y = 1.2,
    vx = 1, vy = 0: x(0) lies on the boundary (0 <= 0), but the motion leaves it at once
    and rides it only later, on its decelerating root, after a fast turn through ±π.  The
    one mesh point at t = 0 is no boundary arc: read as one of zero length, its exit row
    held the control at t = 0 to the boundary's root, and the shooting ended at residual
    0.036 (unverified, 1.4e-5 above).  A multi-phase collocation with the root fixed on
    the arc gives 2.552691707 (1200 intervals), Hermite–Simpson 2.5526917072 (N = 800)."""
    from toc_cli.io.summary import make_summary
    from toc_cli.solve.pipeline import solve_problem

    s = make_summary(solve_problem(problem_from_text(CLIMB_TO_A_POINT)), "")
    assert s["status"] == "converged", s["message"]
    assert s["max_violation"] <= 1e-9 and s["terminal_miss"] <= 1e-8
    assert s["tf"] == pytest.approx(2.552691707, rel=2e-10)
    # active at the instant t = 0 and on the arc; the arc is the one modeled
    assert s["constraints"][0]["active"][0] == [0.0, 0.0]
    (a, b), = s["constraints"][0]["active"][1:]
    text = s["constraints"][0]["multiplier"]
    assert 1.6 < a < b < 1.9 and text.startswith("boundary arc on [")
    t1, t2 = (float(v) for v in text.split("[")[1].split("]")[0].split(","))
    assert t1 == pytest.approx(a, abs=1e-4) and t2 == pytest.approx(b, abs=1e-3)


def test_constant_arcs_of_an_angle_are_no_proof(monkeypatch):
    """The junction-time finish holds each control constant on its arcs; its KKT test is
    the arcs' problem's, not Pontryagin's.  With the interior-arc shooting taken away,
    Zermelo's ship around a disk finished on headings 1.996, π, −2.286 and passed that
    test at 5.3684, 1.6 % above the optimum 5.2849537 (its heading turns continuously):
    'converged'.  Without a costate check on such arcs, no answer of constant arcs of a
    control that enters f nonlinearly is converged."""
    import toc_cli.solve.constrained as C
    from toc_cli.io.summary import make_summary
    from toc_cli.solve.pipeline import solve_problem

    monkeypatch.setattr(C, "_interior", lambda *a, **k: (None, ""))
    s = make_summary(solve_problem(problem_from_text(ZERMELO_DISK)), "")
    assert s["status"] != "converged" or s["tf"] == pytest.approx(5.2849537, rel=1e-7)
    arcs = [c for c in s["candidates"] if c["source"] == "direct (constrained arcs)"]
    assert all(not c["accepted"] and "Pontryagin's minimum condition" in c["reason"] for c in arcs)


def test_a_free_control_value_goes_to_its_bound_when_that_is_faster():
    """An arc whose control is a free constant (Arc.free) starts at 0.5; rest to rest over
    a distance of 1 is fastest with u = +1 then -1 (tf = 2), so the finish moves the value
    to its upper bound, and the KKT test holds with that bound's row."""
    from toc_cli.finish.constrained import Arc, Laws, finish_arcs

    p = problem_from_text("""name: di
states: [x, v]
controls: [u]
dynamics: {x: v, v: u}
bounds: {u: [-1, 1]}
constraints: ["x >= -10"]
initial: {x: 0, v: 0}
final: {x: 1, v: 0}
solver: {tf0: 3}
""")
    out = finish_arcs(p, [Arc((0.5,), (), (0,)), Arc((-1.0,))], np.array([1.6, 0.8]), Laws(p))
    assert out.ok, out.reason
    assert out.solution.arcs[0].fixed[0] == pytest.approx(1.0, abs=1e-9)
    assert out.solution.tf == pytest.approx(2.0, rel=1e-9)
    assert out.kkt_residual < 1e-6 and out.multipliers_ok


POWER_THEN_SPEED = """name: power_then_speed
states: [x, v]
controls: [u]
dynamics: {x: v, v: u}
bounds: {u: [-1, 1]}
constraints: ["u*v <= 0.5", "-1 <= v <= 1"]
initial: {x: 0, v: 0}
final: {x: 3, v: 0}
solver: {tf0: 6}
"""


@pytest.mark.slow
def test_a_power_arc_then_a_speed_arc():
    """u = 1 to v = 0.5 (t = 0.5), the power arc u = 0.5/v to v = 1 (v² = v0² + (t - 0.5):
    0.75 more), the speed limit, then u = -1 for 1 to rest at 3: tf = 97/24.  The power
    arc is read where u·v - 0.5 changes sign over a mesh interval (u constant on it while
    v moves); read by its ends' distance to 0 alone it was missed, and the finish failed."""
    from toc_cli.io.summary import make_summary
    from toc_cli.solve.pipeline import solve_problem

    s = make_summary(solve_problem(problem_from_text(POWER_THEN_SPEED)), "")
    _converged(s, 97 / 24)
    assert s["arc_kinds"]["u"] == ["upper", "boundary", "boundary", "lower"]
    np.testing.assert_allclose(s["switch_times"]["u"], [0.5, 1.25, 97 / 24 - 1], atol=1e-8)


def test_the_junction_jacobians_are_those_of_the_rows():
    """The Jacobians handed to SLSQP (one forward-difference sweep for the equalities and
    the inequalities) against central differences of each set on its own."""
    from analytic import oscillator_touch_optimum

    from toc_cli.finish.constrained import Arc, JunctionProblem, Laws, _jacobian, _with_jacobians

    p = problem_from_text(OSCILLATOR_TOUCH)
    jp = JunctionProblem(p, [Arc((-1.0,)), Arc((1.0,)), Arc((-1.0,))], Laws(p))
    z = np.array(oscillator_touch_optimum()[1]) * [1.01, 0.99, 1.0]
    eq, ineq = _with_jacobians(jp, [{"type": "eq", "fun": jp.equalities}, {"type": "ineq", "fun": jp.inequalities}])
    for c, fun in ((eq, jp.equalities), (ineq, jp.inequalities)):
        J, ref = c["jac"](z), _jacobian(fun, z, h=1e-6, central=True)
        assert J.shape == ref.shape and np.max(np.abs(J - ref)) <= 1e-5 * max(1.0, np.max(np.abs(ref)))


TWO_DISKS = """name: two_disks
states: [x, y, vx, vy]
controls: [ux, uy]
dynamics: {x: vx, y: vy, vx: ux, vy: uy}
bounds: {ux: [-1, 1], uy: [-1, 1]}
constraints: ["(x+0.55)**2 + (y+0.15)**2 >= 0.16", "(x-0.45)**2 + (y-0.15)**2 >= 0.16"]
initial: {x: -1.5, y: -1.5, vx: 0, vy: 0}
final: {x: 1.5, y: 1.5, vx: 0, vy: 0}
solver: {tf0: 6}
"""


@pytest.mark.slow
def test_two_switches_closer_than_a_mesh_interval_are_told_apart():
    """Through the gap between two disks ux and uy switch 0.006 apart near t = 1.95, less
    than a mesh interval: read as one simultaneous switch, the finish was stationary in
    that structure and 'converged' 2.6e-5 above the optimum.  The answer must beat the
    tied structure's own finish and switch the two controls apart."""
    from toc_cli.finish.constrained import Arc, Laws, finish_arcs
    from toc_cli.io.summary import make_summary
    from toc_cli.solve.pipeline import solve_problem

    p = problem_from_text(TWO_DISKS)
    s = make_summary(solve_problem(p), "")
    assert s["status"] == "converged" and s["max_violation"] <= 1e-9, s["message"]
    ux, uy = s["switch_times"]["ux"], s["switch_times"]["uy"]
    tied = [a for a in ux if any(abs(a - b) < 1e-9 for b in uy)]
    assert not tied
    # the structure with the two middle switches tied, finished on its own
    assert len(ux) == len(uy) == 3
    arcs = [Arc((1.0, -1.0)), Arc((1.0, 1.0)), Arc((-1.0, 1.0)), Arc((1.0, -1.0)), Arc((-1.0, -1.0)),
            Arc((-1.0, 1.0))]
    t = sorted([0.0, *ux, *uy, s["tf"]])
    d = np.diff([t[0], t[1], t[2], (t[3] + t[4]) / 2, t[5], t[6], t[7]])
    fin = finish_arcs(p, arcs, d, Laws(p))
    assert fin.ok and s["tf"] < fin.solution.tf * (1 - 1e-5)


def _touch_at_rest_closed_form() -> float:
    """x'' = -x + u from (2.5, 0) with x >= -0.5: u = +1 (the circle about (1, 0) of radius
    1.5, which reaches (-0.5, 0) at rest at t = π) until it meets the u = -1 circle about
    (-1, 0) of radius 1 through the origin, then u = -1."""
    x = -1.25 / 4                                     # (x + 1)² + v² = 1 and (x - 1)² + v² = 2.25
    v = np.sqrt(1 - (x + 1) ** 2)
    return float(np.pi + (np.pi - np.arctan2(v, x - 1)) + np.arctan2(v, x + 1))


@pytest.mark.slow
def test_a_touch_at_rest_from_a_long_tf0():
    """From tf0 = 6 every guess of the time-optimal NLP ended infeasible or at a local
    minimum (6.03: a slower swing); Fig. 1's loop on the direct NLP (the fixed-tf
    minimum-energy NLP at a lower tf from the best motion) reaches the optimum's swing."""
    from toc_cli.io.summary import make_summary
    from toc_cli.solve.pipeline import solve_problem

    text = OSCILLATOR_TOUCH.replace("{x: 2.4, v: 0.3}", "{x: 2.5, v: 0}").replace("tf0: 5", "tf0: 6")
    s = make_summary(solve_problem(problem_from_text(text)), "")
    _converged(s, _touch_at_rest_closed_form())


def test_a_finish_that_cannot_meet_its_equations_says_so():
    """One arc of u = +1 cannot bring the double integrator to rest: a failed finish with
    its miss, not an exception."""
    from toc_cli.finish.constrained import Arc, Laws, finish_arcs

    p = load_problem(PROBLEMS / "double_integrator_speed_limit.yaml")
    out = finish_arcs(p, [Arc((1.0,))], np.array([2.0]), Laws(p))
    assert not out.ok and "off its equations" in out.reason


def test_result_file_and_figure_of_a_constrained_answer(tmp_path):
    """``/constraints`` holds every link with its violation and active intervals, toc verify
    replays the stored control, and toc plot draws the constrained quantity."""
    import h5py
    from inproc import toc

    out = tmp_path / "r.h5"
    r = toc("solve", PROBLEMS / "double_integrator_speed_limit.yaml", "-o", out, "--quiet")
    assert r.returncode == 0, r.stderr
    with h5py.File(out) as h5:
        rows = h5["constraints"][()]
    assert len(rows) == 2 and max(float(x) for x in rows["max_violation"]) <= 1e-9
    upper = next(row for row in rows if float(row["max_value"]) > -1e-6)     # v <= 0.5 rides [0.5, 2]
    a, b = (float(v) for v in upper["active"].decode().split("-"))
    assert a == pytest.approx(0.5, abs=1e-3) and b == pytest.approx(2.0, abs=1e-3)
    assert toc("verify", out).returncode == 0
    figs = toc("plot", out, "-o", tmp_path / "figs")
    assert figs.returncode == 0 and (tmp_path / "figs" / "double_integrator_speed_limit_constraints.png").exists()


class _Toy:
    """A junction-time problem by hand: minimize d1 + d2 with one inequality c(d) >= 0."""

    K = 2

    def __init__(self, c):
        self.c = c

    def box(self):
        return np.zeros(2), np.full(2, np.inf)

    def _all(self, d):
        return np.zeros(0), np.array([self.c(d)]), None

    def equalities(self, d):
        return np.zeros(0)

    def inequalities(self, d):
        return np.array([self.c(d)])


def test_kkt_accepts_a_minimum_and_refutes_a_wrong_sign():
    """At d = (1, 0): with d1 >= 1 active, ∇tf = (1, 1) = 1·∇c + 1·e2 (signs right); with
    d1 <= 1 active, the multiplier of c would be −1: not a minimum (d1 can shrink)."""
    from toc_cli.finish.constrained import _kkt

    d = np.array([1.0, 0.0])
    res, ok = _kkt(_Toy(lambda z: z[0] - 1.0), d)
    assert res < 1e-8 and ok
    res, ok = _kkt(_Toy(lambda z: 1.0 - z[0]), d)
    assert res < 1e-8 and not ok


POWER = """name: power
states: [x, v]
controls: [u]
dynamics: {x: v, v: u}
bounds: {u: [-1, 1]}
constraints: ["u*v <= P"]
constants: {P: 0.5}
initial: {x: -2, v: 0}
final: {x: 0, v: 0}
solver: {tf0: 5}
"""


@pytest.mark.slow
def test_power_limit_mixed_boundary_arc():
    """u v <= P (an engine's power): u = 1 until v = P, then u = P/v on the boundary arc (v v' =
    P), then u = −1 from the speed V down to rest; V from the distance (below), and
    tf = P + (V² − P²)/(2P) + V."""
    from scipy.optimize import brentq

    from toc_cli.io.summary import make_summary
    from toc_cli.solve.pipeline import solve_problem

    P, D = 0.5, 2.0

    def dist(V):                    # x' = v, v v' = P on the boundary arc: dx = v² dv / P
        return P ** 2 / 2 + (V ** 3 - P ** 3) / (3 * P) + V ** 2 / 2
    V = brentq(lambda V: dist(V) - D, P, 10)
    tf = P + (V ** 2 - P ** 2) / (2 * P) + V
    s = make_summary(solve_problem(problem_from_text(POWER)), "")
    _converged(s, tf)
    assert s["arc_kinds"]["u"] == ["upper", "boundary", "lower"]


def test_the_junction_time_problem_stops_at_its_budget():
    from dataclasses import replace

    from toc_cli.finish.constrained import Arc, Laws, finish_arcs
    from toc_cli.settings import DEFAULT

    p = load_problem(PROBLEMS / "double_integrator_speed_limit.yaml")
    hi = next(j for j, c in enumerate(p.path_constraints) if c.g.coeff(sp.Symbol("v", real=True)) == 1)
    arcs = [Arc((1.0,)), Arc((None,), (hi,)), Arc((-1.0,))]
    ok = finish_arcs(p, arcs, np.array([0.4, 1.6, 0.4]), Laws(p))
    assert ok.ok and ok.solution.tf == pytest.approx(2.5, rel=1e-12)
    out = finish_arcs(p, arcs, np.array([0.4, 1.6, 0.4]), Laws(p), replace(DEFAULT.constraints, max_seconds=0.0))
    assert not out.ok and "constraints.max_seconds" in out.reason


@pytest.mark.slow
def test_brachistochrone_to_a_vertical_line():
    """From rest to the line x = L (y free, a terminal equality): the cycloid that meets the
    line horizontally, tf = sqrt(pi L / g)."""
    import math

    text = (PROBLEMS / "brachistochrone.yaml").read_text()
    p = load_problem(PROBLEMS / "brachistochrone.yaml")
    L = 10.0
    start = text.index("final:")
    end = text.index("\n", start)
    text = text[:start] + f'final: {{}}\nfinal_constraints: ["x == {L}"]' + text[end:]
    from toc_cli.io.summary import make_summary
    from toc_cli.solve.pipeline import solve_problem

    s = make_summary(solve_problem(problem_from_text(text)), "")
    assert s["status"] == "converged", s["message"]
    assert s["tf"] == pytest.approx(math.sqrt(math.pi * L / p.constants["g"]), rel=1e-9)


def test_the_benchmark_peer_exports_a_constrained_problem(tmp_path):
    """`make bench` exports each problem's f, g and ψ for its CasADi peer through toc's own
    constraint functions; a constrained problem must export (and the peer meet its bound)."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).parents[1]
    peer = root / "bench" / "peer_casadi.py"
    stem = tmp_path / "p"
    subprocess.run([sys.executable, str(peer), "--export", str(root / "problems" / "double_integrator_speed_limit.yaml"),
                    str(stem)], check=True, cwd=root, capture_output=True)
    assert (tmp_path / "p.g.casadi").exists()
    out = subprocess.run([sys.executable, str(peer), str(stem), "40"], check=True, cwd=root, capture_output=True,
                         text=True).stdout.splitlines()[-1]
    got = json.loads(out)
    assert got["status"] == "ok" and abs(got["tf"] - 2.5) < 1e-3       # the speed limit's closed form


class _FakeJunctions:
    """A junction-time problem whose (equalities, inequalities) at z are given by ``off(z)``."""

    K = 2

    def __init__(self, off):
        self.off = off

    def _all(self, z):
        return np.array([self.off(z)]), np.zeros(0), ()


def _iterates(watch, zs):
    """Feed SLSQP's iterates to the callback; the index at which it stopped, or None."""
    from toc_cli.finish.constrained import _Settled

    for k, z in enumerate(zs):
        try:
            watch(np.asarray(z, float))
        except _Settled as got:
            assert np.array_equal(got.z, z)
            return k
    return None


def test_slsqp_stops_where_tf_has_settled_on_the_constraints_only():
    from toc_cli.finish.constrained import _Settling

    settled = [(1.0, 2.0 + 1e-15 * (k % 2)) for k in range(40)]
    # on the constraints and tf still: stopped after SETTLED steady iterations
    assert _iterates(_Settling(_FakeJunctions(lambda z: 0.0), 1e-9), settled) == _Settling.SETTLED
    # on the constraints but tf still falling 1e-10 relative an iteration: not stopped
    falling = [(1.0, 2.0 - 1e-10 * k) for k in range(40)]
    assert _iterates(_Settling(_FakeJunctions(lambda z: 0.0), 1e-9), falling) is None
    # tf still but off the constraints, the violation falling by a third an iteration: not stopped
    shrinking = _FakeJunctions(lambda z: 0.1 * (2 / 3) ** z[0])
    assert _iterates(_Settling(shrinking, 1e-9), [(k, 2.0) for k in range(30)]) is None
    # the violation constant while tf drifts: stopped after STALLED iterations
    stuck = _FakeJunctions(lambda z: 0.29)
    drifting = [(1.0, 2.0 + 1e-6 * k) for k in range(40)]
    assert _iterates(_Settling(stuck, 1e-9), drifting) == _Settling.STALLED


class _FakeTranscription:
    """feasible_start fails on the guesses named in ``infeasible``; solve succeeds with the
    tf given per guess name (None: fails)."""

    def __init__(self, infeasible, tfs):
        self.infeasible, self.tfs, self.solved, self.name = infeasible, tfs, [], None
        self.seconds = []

    def set_guess(self, tf, xg, ug):
        self.name = tf

    def feasible_start(self):
        return "Maximum_Iterations_Exceeded" if self.name in self.infeasible else ""

    def solve(self, name, t0, seconds=None):
        from toc_cli.candidates.direct import DirectSolution

        self.solved.append(self.name)
        self.seconds.append(seconds)
        tf = self.tfs[self.name]
        return DirectSolution.failed("no") if tf is None else DirectSolution(ok=True, reason="", tf=tf)


def test_a_guess_left_infeasible_is_solved_only_where_no_feasible_start_succeeds():
    import time

    from toc_cli.candidates.direct import _best_of

    tune = replace(DEFAULT.direct, energy_first=True)
    guesses = [("a", ("a", None, None)), ("b", ("b", None, None))]
    tr = _FakeTranscription({"a"}, {"a": 3.0, "b": 4.0})
    best, _ = _best_of(tr, guesses, time.perf_counter(), tune)
    assert tr.solved == ["b"] and best.tf == 4.0
    # the feasible-started guess fails: the infeasible one is solved after all
    tr = _FakeTranscription({"a"}, {"a": 3.0, "b": None})
    best, why = _best_of(tr, guesses, time.perf_counter(), tune)
    assert tr.solved == ["b", "a"] and best.tf == 3.0 and why == ["no"]
    # ... within its own budget (the feasible-started one has the stage's)
    assert tr.seconds == [None, tune.infeasible_start_seconds]
    # without the feasibility phase every guess is solved, in order, and the lower tf kept
    tr = _FakeTranscription({"a"}, {"a": 3.0, "b": 4.0})
    best, _ = _best_of(tr, guesses, time.perf_counter(), replace(tune, energy_first=False))
    assert tr.solved == ["a", "b"] and best.tf == 3.0


def test_a_constrained_nlp_stops_at_its_budget_and_at_the_stage_s():
    """An NLP with constraint rows is stopped by its iteration callback once its seconds
    (or what is left of the direct stage's ``max_seconds``) are spent, and says so; with
    time left the same NLP solves.  Without constraint rows there is no callback."""
    import time

    from toc_cli.candidates.direct import _Transcription, straight_line_guess

    p = load_problem(PROBLEMS / "double_integrator_speed_limit.yaml")
    tune = replace(DEFAULT.direct, intervals=40)
    tr = _Transcription(p, {}, tune)
    guess = straight_line_guess(p, p.solver.tf0, tune.intervals)
    for t0, seconds in ((time.perf_counter(), 0.0), (time.perf_counter() - tune.max_seconds, None)):
        tr.set_guess(*guess)
        got = tr.solve("straight line", t0, seconds=seconds)
        assert not got.ok and "stopped at its time budget (0 s)" in got.reason, got.reason
    tr.set_guess(*guess)
    got = tr.solve("straight line", time.perf_counter())
    assert got.ok and abs(got.tf - 2.5) < 1e-3
    free = load_problem(PROBLEMS / "harmonic_oscillator.yaml")
    assert _Transcription(free, {}, tune)._stop is None


def test_the_tightened_nlp_keeps_the_budget_it_is_given():
    """A tightened re-solve stops at the seconds it is given (the tightening rounds'
    ``constraints.max_seconds``), and solves with time left."""
    import time

    from toc_cli.candidates.direct import _Transcription, straight_line_guess

    p = load_problem(PROBLEMS / "double_integrator_speed_limit.yaml")
    tune = replace(DEFAULT.direct, intervals=40)
    tr = _Transcription(p, {}, tune)
    tr.set_guess(*straight_line_guess(p, p.solver.tf0, tune.intervals))
    d = tr.solve("straight line", time.perf_counter())
    assert d.ok
    spent = tr.tightened(d, [1e-2], seconds=0.0)
    assert not spent.ok and "stopped at its time budget (0 s)" in spent.reason, spent.reason
    assert tr.tightened(d, [1e-2]).ok


def test_the_tightening_rounds_share_their_budget(monkeypatch):
    """Each tightened re-solve of :func:`_against_direct` gets what is left of
    ``constraints.max_seconds`` (not a fresh direct-stage budget of its own)."""
    import time
    from types import SimpleNamespace

    import toc_cli.solve.constrained as C
    from toc_cli.candidates.direct import DirectSolution

    p = load_problem(PROBLEMS / "double_integrator_speed_limit.yaml")
    violating = SimpleNamespace(verified=False, constraints=[SimpleNamespace(violation=1e-3, final=False)])
    monkeypatch.setattr(C, "_direct_final", lambda *a, **k: violating)
    monkeypatch.setattr(C, "_labelled", lambda fin, rows, why: fin)
    asked = []

    class Tr:
        def tightened(self, d, margins, seconds=None):
            asked.append(seconds)
            time.sleep(0.05)
            return DirectSolution.failed("no")

    tn = replace(DEFAULT, constraints=replace(DEFAULT.constraints, max_seconds=2.0))
    d = SimpleNamespace(tf=1.0)
    got, _ = C._against_direct(p, d, Tr(), tn, [], None, "")
    assert got is violating and len(asked) == 1 and 1.5 < asked[0] <= 2.0


def test_a_reading_that_passes_the_kkt_test_replaces_an_earlier_one_of_the_same_tf(monkeypatch):
    """Of two readings of the arcs that end at the same tf, the one whose multipliers have
    the right signs is the answer, whichever came first; a slower stationary reading does
    not replace a faster one, and a later reading that fails the test changes nothing."""
    from types import SimpleNamespace

    import toc_cli.solve.constrained as C

    def fin(tf, ok_signs):
        return SimpleNamespace(ok=True, reason="", solution=SimpleNamespace(tf=tf), kkt_residual=1e-12,
                               multipliers_ok=ok_signs, minimizer_ok=None)

    def run(finishes):
        it = iter(finishes)
        monkeypatch.setattr(C, "read_arcs", lambda *a, **k: ([object()], np.ones(1)))
        monkeypatch.setattr(C, "finish_arcs", lambda *a, **k: next(it))
        monkeypatch.setattr(C, "_refined", lambda problem, f, laws, ct: f)
        monkeypatch.setattr(C, "_polytope", lambda problem: False)
        monkeypatch.setattr(C, "Laws", lambda problem: None)
        monkeypatch.setattr(C, "_finished", lambda problem, f, d, tn, rows: SimpleNamespace(
            tf=f.solution.tf, proven=f.multipliers_ok, source=id(f)))
        p = load_problem(PROBLEMS / "double_integrator_speed_limit.yaml")
        final, _ = C._arcs(p, SimpleNamespace(tf=2.0), DEFAULT, [], None, "")
        return final

    first, second = fin(2.0, False), fin(2.0, True)
    assert run([first, second, fin(2.0, False)]).source == id(second)
    slow = fin(2.0 * (1 + 1e-10), True)
    assert run([first, slow, fin(3.0, False)]).source == id(first)
    assert run([second, fin(2.0 * (1 - 1e-13), True), fin(2.0, True)]).source == id(second)


def test_a_limit_on_an_angle_control_is_read_with_the_control_of_each_interval():
    """sin(θ) ≤ 0.8 on Zermelo's heading, a constraint on the control of a problem not
    affine in it: the touch-point reading evaluates it with each interval's control (it
    evaluated it on the states alone and raised, exit 70).  No closed-form boundary law
    (θ has two roots), so the answer is the direct one, unverified, and says so; it
    holds the limit."""
    s = _solved("zermelo", 'constraints=["sin(theta) <= 0.8"]', "literature=[]")
    assert s["status"] == "unverified" and "not unique in closed form" in s["message"]
    assert s["tf"] > 5.264932065914256 and s["max_violation"] <= 1e-9
