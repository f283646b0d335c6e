"""Every case of the known-answer library (cases.py) with every strategy.

The answer is read only through ``toc_cli.summary.make_summary`` (the documented
``--json`` keys), which stays stable while toc_cli is refactored.
"""

import numpy as np
import pytest
from cases import CASES, solved

from toc_cli.io.summary import make_summary

MISS_TOL = 1e-8                         # the replay's verification level (README: tf_verified)


def _params():
    for case in CASES:
        for strategy in case.strategies:
            marks = [pytest.mark.slow] if strategy in case.slow else []
            why = dict(case.xfail).get(strategy)
            if why:
                marks.append(pytest.mark.xfail(strict=True, reason=why))
            yield pytest.param(case, strategy, marks=marks, id=f"{case.name}-{strategy}")


@pytest.mark.parametrize("case, strategy", list(_params()))
def test_case(case, strategy):
    s = make_summary(solved(case, strategy), "")
    assert s["status"] == "converged", s["message"]
    assert abs(s["tf"] - case.tf) <= case.rtol * case.tf, (s["tf"], case.tf, case.rtol_reason)
    assert s["tf_verified"] is not None, (s.get("finish"), s.get("terminal_miss"))
    assert s["terminal_miss"] <= MISS_TOL, s["terminal_miss"]
    assert s["necessary_conditions"] == "consistent", s["necessary_conditions"]
    got = {c: (s["arc_values"][c][0], len(s["switch_times"][c])) for c in s["switch_times"]
           if c not in case.free_controls}
    assert sorted(s["non_unique_controls"]) == sorted(case.free_controls)
    wants = [{a.control: (a.first, a.switches) for a in st} for st in (case.structure, *case.alternatives)]
    assert got in wants, (got, wants)
    for a in case.structure:
        assert len(s["arc_values"][a.control]) == a.switches + 1
    for control, times in case.switch_times:
        np.testing.assert_allclose(s["switch_times"][control], times, rtol=0, atol=case.switch_atol,
                                   err_msg=case.switch_reason)


def test_every_seed_problem_is_a_case():
    from cases import BY_NAME, PROBLEMS
    seeds = {p.stem for p in PROBLEMS.glob("*.yaml")}
    assert seeds and seeds <= set(BY_NAME), seeds - set(BY_NAME)
