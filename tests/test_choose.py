"""The answer-selection rule (toc_cli.solve.choose) on hand-made candidates: every rule without a solve."""

from __future__ import annotations

from dataclasses import replace

import pytest

from toc_cli.candidates.evaluate import Candidate, loop_control
from toc_cli.check.necessary import NecessaryConditions
from toc_cli.model.structure import from_lists
from toc_cli.solve.choose import EARLIER, HIGHER_TIER, LOWER_TF, ONLY, Tier, choose, tier

IMPROVEMENT = 1e-9
BB = from_lists([[-1.0, 1.0]], [[1.0]], 2.0)
CONSISTENT = NecessaryConditions(checked=True, consistent=True)
REFUTED = NecessaryConditions(checked=True, consistent=False)
UNCHECKED = NecessaryConditions.unchecked("could not sweep")


def cand(tf, *, accepted=True, verified=True, nec=CONSISTENT, source="direct", structure=BB, listed=True):
    return Candidate(source=source, seed=BB, structure=structure, tf=tf, replay=None, necessary=nec,
                     accepted=accepted, reason="" if accepted else "no", seconds=0.0, verified=verified,
                     listed=listed)


def pick(pool):
    c = choose(pool, IMPROVEMENT)
    return c.index, c.reason


def replayed(loop, verified):
    """The loop's control after its replay (toc_cli.solve.pipeline replays it once chosen)."""
    return replace(loop, replay=object(), verified=verified)


def test_tiers():
    assert tier(cand(2.0), None) == Tier.PROVEN
    assert tier(cand(2.0, nec=UNCHECKED), None) == Tier.ACCEPTED
    assert tier(cand(2.0, accepted=False, nec=REFUTED), loop_control(3.0, "")) == Tier.FEASIBLE
    assert tier(cand(2.0, accepted=False, nec=REFUTED), loop_control(1.5, "")) == Tier.NONE   # slower than the loop
    assert tier(cand(2.0, accepted=False, verified=False, nec=UNCHECKED), None) == Tier.NONE
    assert tier(cand(2.0, accepted=False, nec=REFUTED, structure=None), None) == Tier.NONE   # nothing finished
    assert tier(loop_control(2.5, "why"), loop_control(2.5, "why")) == Tier.LOOP


def test_empty_and_unanswerable_pools():
    assert pick([]) == (None, None)
    assert pick([cand(2.0, accepted=False, verified=False, nec=UNCHECKED)]) == (None, None)


def test_proven_beats_unchecked_and_refuted_whatever_their_tf():
    pool = [cand(1.5, nec=UNCHECKED), cand(1.2, accepted=False, nec=REFUTED), cand(2.0)]
    assert pick([loop_control(3.0, ""), *pool]) == (3, HIGHER_TIER)


def test_lower_tf_wins_within_a_tier():
    assert pick([cand(2.0), cand(1.5)]) == (1, LOWER_TF)
    assert pick([cand(1.5), cand(2.0)]) == (0, LOWER_TF)


def test_tie_within_improvement_keeps_the_earlier():
    """Two sources that finish the same extremal: the answer does not flip on the last bits."""
    a, b = cand(2.0, source="loop"), cand(2.0 * (1 - IMPROVEMENT / 2), source="direct")
    assert pick([a, b]) == (0, EARLIER)
    c = cand(2.0 * (1 - 10 * IMPROVEMENT))
    assert pick([a, c]) == (1, LOWER_TF)


def test_refuted_but_feasible_only_when_nothing_is_accepted():
    feasible = cand(1.8, accepted=False, nec=REFUTED)
    loop = loop_control(2.0, "the finish failed")
    assert pick([loop, feasible]) == (1, HIGHER_TIER)
    assert pick([loop, feasible, cand(1.9)]) == (2, HIGHER_TIER)
    # slower than the loop's own control: not an answer while that control may reach the target
    assert pick([loop, cand(2.2, accepted=False, nec=REFUTED)]) == (0, ONLY)


def test_a_candidate_that_reached_the_target_is_never_dropped():
    """Once the loop's control is replayed and misses the target, a slower finished control
    that reaches it is the answer (refuted or slower than the loop); one that also misses
    is not, and a loop control that reaches the target stays."""
    slow = cand(2.2, accepted=False, nec=REFUTED)
    slower_unchecked = cand(2.3, accepted=False, nec=UNCHECKED)     # rejected: slower than the loop
    assert pick([replayed(loop_control(2.0, ""), False), slow]) == (1, HIGHER_TIER)
    assert pick([replayed(loop_control(2.0, ""), False), slower_unchecked]) == (1, HIGHER_TIER)
    assert pick([replayed(loop_control(2.0, ""), True), slow]) == (0, ONLY)
    missing = cand(2.2, accepted=False, verified=False, nec=UNCHECKED)
    assert pick([replayed(loop_control(2.0, ""), False), missing]) == (0, ONLY)


def test_loop_control_is_the_last_resort():
    loop = loop_control(2.0, "")
    assert pick([loop]) == (0, ONLY)
    assert pick([loop, cand(2.1)])[0] == 1      # accepted: above the loop is allowed here


def test_other_extremals_are_noted():
    """An accepted candidate more than 1e-6 away is another extremal; a start of the
    multistart (its own table) and a rejected one are not noted."""
    pool = [cand(2.0, source="loop"), cand(2.5, source="direct"), cand(2.0 + 1e-9, source="direct"),
            cand(3.0, source="start", listed=False), cand(2.7, accepted=False, verified=False, nec=UNCHECKED)]
    c = choose(pool, IMPROVEMENT)
    assert c.index == 0
    assert [(o.source, o.tf) for o in c.others] == [("direct", 2.5)]


@pytest.mark.parametrize("order", [(0, 1, 2), (2, 1, 0), (1, 0, 2)])
def test_the_lowest_proven_wins_in_any_order(order):
    tfs = [2.0, 1.7, 1.9]
    pool = [cand(tfs[k]) for k in order]
    c = choose(pool, IMPROVEMENT)
    assert pool[c.index].tf == 1.7
