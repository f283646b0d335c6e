"""The direct NLP's derivatives assembled from one interval's (toc_cli.candidates.direct.
interval_derivatives) against CasADi's own, derived from the whole expanded NLP."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("casadi")

from conftest import PROBLEMS  # noqa: E402

from toc_cli.candidates import direct as D  # noqa: E402
from toc_cli.model.pmp import sign_arguments  # noqa: E402
from toc_cli.model.problem import load_problem  # noqa: E402
from toc_cli.settings import DEFAULT  # noqa: E402


@pytest.mark.parametrize("name", ["f8_aircraft", "robot_arm", "double_spring_mass", "dubins_car"])
def test_the_assembled_derivatives_are_casadis(name):
    import casadi as ca

    p = load_problem(PROBLEMS / f"{name}.yaml")
    kappa = {a: 10.0 for a in sign_arguments(p)}
    tr = D._Transcription(p, kappa, DEFAULT.direct)
    auto = ca.nlpsol("auto", "ipopt", tr._nlp, {"expand": True, "print_time": False, "ipopt": {"print_level": 0,
                                                                                                "sb": "yes"}})
    mine = tr._solver
    rng = np.random.default_rng(5)
    nw, ng = tr._nlp["x"].shape[0], tr._nlp["g"].shape[0]
    for _ in range(3):
        w = rng.uniform(-1.5, 1.5, nw)
        w[0] = rng.uniform(1.0, 5.0)                      # tf
        lam = rng.uniform(-2.0, 2.0, ng)
        for fn, args in (("nlp_jac_g", (w, [])), ("nlp_hess_l", (w, [], 1.0, lam)), ("nlp_grad_f", (w, []))):
            a, b = auto.get_function(fn)(*args), mine.get_function(fn)(*args)
            for x, y in zip(a if isinstance(a, (list, tuple)) else [a], b if isinstance(b, (list, tuple)) else [b]):
                x, y = np.asarray(ca.densify(x)), np.asarray(ca.densify(y))
                assert x.shape == y.shape
                np.testing.assert_allclose(y, x, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(x).max()))
