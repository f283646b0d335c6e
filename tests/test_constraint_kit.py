"""The constraints' functions from the derivation cache (toc_cli.model.constraint_kit)
against the closed forms of their derivatives, derived and read back from disk."""

from __future__ import annotations

import numpy as np
import pytest

from toc_cli import cache
from toc_cli.model.constraint_kit import boundary_law, constraint_kit
from toc_cli.model.problem import build_problem

K = 0.3          # the drag of v' = u - K·v


def _cart():
    """x' = v, v' = u − K·v with a position limit (order 2), a speed limit (order 1), a
    power limit u·v ≤ 0.8 (on the control) and a terminal constraint x + v ≥ 0.9."""
    return build_problem({
        "name": "kit", "states": ["x", "v"], "controls": ["u"],
        "dynamics": {"x": "v", "v": f"u - {K}*v"}, "bounds": {"u": [-1, 1]},
        "initial": {"x": 0, "v": 0}, "final": {"v": 0},
        "constraints": ["x <= 2", "v <= 0.5", "u*v <= 0.8"], "final_constraints": ["x + v >= 0.9"],
        "solver": {"tf0": 5}})


def _check(kit):
    rng = np.random.default_rng(7)
    for x, v, u in rng.uniform(-1, 1, (5, 3)):
        assert kit.order == (2, 1, 0) and kit.law_controls == ((0,), (0,), (0,))
        assert kit.affine_controls == (2,)
        np.testing.assert_allclose(kit.g(x, v, u), [x - 2, v - 0.5, u * v - 0.8], rtol=1e-15)
        assert kit.g_x[2] is None and kit.grad[2] is None            # on the control
        np.testing.assert_allclose(kit.g_x[0](x, v), [x - 2], rtol=1e-15)
        np.testing.assert_allclose(kit.grad[0](x, v), [1, 0], rtol=1e-15)
        np.testing.assert_allclose(kit.gdot[0](x, v), [v], rtol=1e-15)           # g' of x <= 2
        np.testing.assert_allclose(kit.tangency[0](x, v), [x - 2, v], rtol=1e-15)
        np.testing.assert_allclose(kit.tangency[1](x, v), [v - 0.5], rtol=1e-15)
        # order 1: S⁽¹⁾ = v' = u − K·v and its derivatives
        np.testing.assert_allclose(kit.s1[1][0](x, v, u), [u - K * v, 1.0], rtol=1e-14)
        np.testing.assert_allclose(kit.s1_x[1](x, v, u), [0.0, -K], rtol=1e-14)
        np.testing.assert_allclose(kit.S[1](x, v), [v - 0.5], rtol=1e-15)
        np.testing.assert_allclose(kit.psi(x, v), [0.9 - x - v], rtol=1e-15)
        np.testing.assert_allclose(kit.psi_grad[0](x, v), [-1, -1], rtol=1e-15)
        np.testing.assert_allclose(kit.f(x, v, u), [v, u - K * v], rtol=1e-15)
        np.testing.assert_allclose(np.asarray(kit.fx(x, v, u), float), [[0, 1], [0, -K]], rtol=1e-15)
        # riding v = 0.5: u = K·v
        law, why = boundary_law(_cart(), (None,), (1,))
        assert why == "" and law(x, v)[0] == pytest.approx(K * v, rel=1e-14)


def test_the_constraint_kit_is_the_closed_form_derived_and_read_back(cold):
    p = _cart()
    _check(constraint_kit(p))
    assert cache.stats["built"] >= 2
    cache._memory.clear()
    disk = cache.stats["disk"]
    _check(constraint_kit(p))                         # from disk: no derivation
    assert cache.stats["disk"] >= disk + 2


def _squared(limit: str):
    return build_problem({
        "name": "two", "states": ["x", "v"], "controls": ["u"], "dynamics": {"x": "v", "v": "u**2 - 0.25"},
        "bounds": {"u": [-1, 1]}, "initial": {"x": 0, "v": 0}, "final": {"x": 1, "v": 0},
        "constraints": [limit], "solver": {"tf0": 5}})


def test_a_boundary_law_that_is_not_unique_says_so_in_its_own_words(cold):
    p = _squared("v <= 0.5")
    law, why = boundary_law(p, (None,), (0,))
    assert law is None and "not unique" in why and "'v <= 0.5'" in why
    cache._memory.clear()
    assert boundary_law(p, (None,), (0,)) == (None, why)            # the reason is cached too
    # the same expression written the other way shares the entry, and the reason quotes it
    law, other = boundary_law(_squared("0.5 >= v"), (None,), (0,))
    assert law is None and "'0.5 >= v'" in other and "'v <= 0.5'" not in other


def test_the_constraint_values_are_the_kits(cold):
    from toc_cli.model.constraint_kit import constraint_values

    p = _cart()
    gs, psis = constraint_values(p)
    kit = constraint_kit(p)
    for x, v, u in np.random.default_rng(2).uniform(-1, 1, (4, 3)):
        assert [float(g(x, v, u)) for g in gs] == [float(g(x, v, u)) for g in kit.g_each]
        assert [float(f(x, v)) for f in psis] == [float(f(x, v)) for f in kit.psi_each] == [0.9 - x - v]
