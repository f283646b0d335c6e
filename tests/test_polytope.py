"""Control polytopes: constraints affine in the controls that couple them (a shared supply,
a diamond), their vertices and faces, and the answers read from them."""

import numpy as np
import pytest

from toc_cli.finish.constrained import Arc, Laws
from toc_cli.model.polytope import affine_control_constraints, nearest, vertices
from toc_cli.model.problem import problem_from_text

PLANE = """
name: {name}
states: [x, y, vx, vy]
controls: [ux, uy]
dynamics: {{x: vx, y: vy, vx: ux, vy: uy}}
bounds: {{ux: [-1, 1], uy: [-1, 1]}}
constraints: {constraints}
initial: {{x: 0, y: 0, vx: 0, vy: 0}}
final: {{x: {X}, y: {Y}, vx: 0, vy: 0}}
solver: {{tf0: 5}}
"""
DIAMOND = '["ux + uy <= 1", "ux - uy <= 1", "-ux + uy <= 1", "-ux - uy <= 1"]'


def _plane(name, constraints, X, Y):
    return problem_from_text(PLANE.format(name=name, constraints=constraints, X=X, Y=Y))


def _as_set(vs):
    return sorted(tuple(round(c, 12) for c in v.u) for v in vs)


def test_the_vertices_of_a_cut_square_and_the_constraints_that_fix_them():
    """[-1, 1]² cut by u1 + u2 <= 1: the corner (1, 1) is replaced by (1, 0) and (0, 1),
    each with one control at its bound and the other given by the constraint."""
    vs = vertices([-1, -1], [1, 1], np.array([[1.0, 1.0]]), np.array([-1.0]), (7,))
    assert _as_set(vs) == [(-1, -1), (-1, 1), (0, 1), (1, -1), (1, 0)]
    by_u = {tuple(round(c, 12) for c in v.u): v for v in vs}
    assert by_u[(1, 0)].at_bound == (1.0, None) and by_u[(1, 0)].riding == (7,)
    assert by_u[(0, 1)].at_bound == (None, 1.0) and by_u[(0, 1)].riding == (7,)
    assert by_u[(-1, -1)].at_bound == (-1.0, -1.0) and by_u[(-1, -1)].riding == ()


def test_a_vertex_inside_the_box_is_fixed_by_two_constraints():
    """u1 + 2 u2 <= 1 and 2 u1 + u2 <= 1 meet at (1/3, 1/3), inside the box: both ride."""
    A, b = np.array([[1.0, 2.0], [2.0, 1.0]]), np.array([-1.0, -1.0])
    vs = vertices([-1, -1], [1, 1], A, b, (0, 1))
    inner = [v for v in vs if np.allclose(v.u, [1 / 3, 1 / 3])]
    assert len(inner) == 1 and inner[0].at_bound == (None, None) and inner[0].riding == (0, 1)
    # each vertex meets every row, and no two are the same point
    U = np.array([v.u for v in vs])
    assert np.all(U @ A.T + b <= 1e-12) and np.all(np.abs(U) <= 1 + 1e-12)
    assert len({tuple(np.round(u, 9)) for u in U}) == len(vs)


def test_the_diamond_has_four_vertices_each_counted_once():
    """|u1| + |u2| <= 1 inside [-1, 1]²: (±1, 0) and (0, ±1); at (1, 0) two constraints and
    a bound are active (degenerate), listed once with the bound and one constraint."""
    A = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])
    vs = vertices([-1, -1], [1, 1], A, -np.ones(4), (0, 1, 2, 3))
    assert _as_set(vs) == [(-1, 0), (0, -1), (0, 1), (1, 0)]
    for v in vs:
        assert sum(a is None for a in v.at_bound) == len(v.riding) == 1
    v, dist = nearest(vs, [0.7, 0.3], [-1, -1], [1, 1])
    assert v.u == (1.0, 0.0) and dist == pytest.approx(0.15)


def test_only_constraints_affine_in_the_controls_make_a_polytope():
    assert affine_control_constraints(_plane("a", '["ux + uy <= 1 + 0.5*vx"]', 1, 1)) == (0,)
    assert affine_control_constraints(_plane("b", '["ux**2 + uy <= 1"]', 1, 1)) is None
    assert affine_control_constraints(_plane("c", '["vx <= 1"]', 1, 1)) is None      # no control in it


def test_a_law_with_a_free_constant_on_a_ridden_face():
    """On the face u1 + u2 = 1 with u1 a free constant, u2 = 1 − u1 for every value the
    junction-time problem tries (one derivation for all of them)."""
    p = _plane("face", '["ux + uy <= 1"]', 1, 0.5)
    laws = Laws(p)
    face = Arc((0.0, None), (0,), (0,))
    for c in (0.3, 0.0, 0.9):
        u = laws.law(face.with_values([c]))(np.zeros(4))
        np.testing.assert_allclose(u, [c, 1 - c], atol=1e-15)
    # outside the box the law itself says so (a row of the junction-time problem); the
    # control integrated is held in the bounds
    law = laws.law(face.with_values([-0.2]))
    np.testing.assert_allclose(law.raw(np.zeros(4)), [1.2], atol=1e-15)
    np.testing.assert_allclose(law(np.zeros(4)), [-0.2, 1.0], atol=1e-15)
    assert len(laws._cache) == 1


def _solve(p):
    from toc_cli.io.summary import make_summary
    from toc_cli.solve.pipeline import solve_problem

    return make_summary(solve_problem(p), "")


def test_a_shared_supply_is_solved_at_its_vertices():
    """ux + uy <= 1 in [-1, 1]², rest to rest over (1, 0.5).  w = x + y has w'' = ux + uy in
    [-2, 1]: at least sqrt(3·1.5) = 1.5·sqrt(2) (accelerate for sqrt(2), brake at −2 for
    sqrt(2)/2).  ux = 1 then uy = 1 for sqrt(2)/2 each, then both at −1, moves x by exactly
    1 and y by 0.5, so that is the optimum; its first two arcs are the vertices (1, 0) and
    (0, 1) of the cut square, where the direct control blurs from one to the other."""
    s = _solve(_plane("shared_supply", '["ux + uy <= 1"]', 1, 0.5))
    assert s["status"] == "converged", s["message"]
    assert s["tf"] == pytest.approx(1.5 * np.sqrt(2), rel=1e-9)
    assert s["terminal_miss"] <= 1e-8 and s["max_violation"] <= 1e-9
    np.testing.assert_allclose(s["switch_times"]["ux"][:2], [np.sqrt(2) / 2, np.sqrt(2)], atol=1e-7)


def test_a_diamond_moving_along_its_face_is_a_non_unique_optimum():
    """|ux| + |uy| <= 1, rest to rest over (1, 0.5): w = x + y has |w''| <= 1, so
    tf >= 2·sqrt(1.5) = sqrt(6), and every control on the face ux + uy = 1, then on
    ux + uy = −1, with the right split meets it: a non-unique optimum, which the face
    reading finishes with constants on each face."""
    s = _solve(_plane("diamond", DIAMOND, 1, 0.5))
    assert s["status"] == "converged", s["message"]
    assert s["tf"] == pytest.approx(np.sqrt(6), rel=1e-9)
    assert s["terminal_miss"] <= 1e-8 and s["max_violation"] <= 1e-9


def test_a_face_arc_whose_control_must_vary_along_it():
    """[-1, 1]² cut by ux + uy <= 1, moving at (0.5, −0.5) from the origin to rest at
    (1.5, 1).  s = x + y starts at rest with s'' = ux + uy in [−2, 1]: at least
    sqrt(3·2.5) = sqrt(7.5) to move it 2.5, and d = x − y has slack, so the control on the
    face ux + uy = 1 is non-unique, but no constant on it brings d to rest at 0.5 in
    time (one constant per arc finished 2.3e-3 above the optimum, and was reported
    converged).  With more constants along the face arc the finish reaches sqrt(7.5)."""
    p = problem_from_text(PLANE.format(name="halfplane", constraints='["ux + uy <= 1"]', X=1.5, Y=1)
                          .replace("vx: 0, vy: 0}\nfinal", "vx: 0.5, vy: -0.5}\nfinal"))
    assert p.initial == (0.0, 0.0, 0.5, -0.5)
    s = _solve(p)
    assert s["status"] == "converged", s["message"]
    assert s["tf"] == pytest.approx(np.sqrt(7.5), rel=1e-9)
    assert s["terminal_miss"] <= 1e-8 and s["max_violation"] <= 1e-9
