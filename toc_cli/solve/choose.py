"""The one rule that picks the answer among the evaluated candidates.

Every candidate source (the strategies of :mod:`toc_cli.solve.strategies`) hands
its evaluated :class:`~toc_cli.evaluate.Candidate` to the pool; :func:`choose`
is a pure function of that pool, in evaluation order.  Each candidate falls
in one tier (:class:`Tier`):

* ``PROVEN``: accepted (replayed to the target, not refuted, not slower than
  the loop) and the necessary conditions were checked and hold;
* ``ACCEPTED``: accepted, the necessary conditions could not be checked;
* ``FEASIBLE``: a finished control that replays to the target but is not
  accepted (refuted by the necessary conditions, or slower than the loop): the
  best feasible control found when nothing is accepted (reported
  ``unverified``); it must be faster than the loop's own control, unless that
  control was replayed and misses the target: a candidate that reached the
  target is never dropped for one that did not;
* ``LOOP``: the Fig. 1 loop's own (smoothed) control, the answer of last resort
  (it is replayed only once it is chosen, and the choice is then made again);
* ``NONE``: not an answer (the finish failed, the replay misses the target, ...).

A higher tier wins.  Within a tier the earlier candidate stays the answer
unless a later one is lower by more than ``verify.improvement`` (relative):
two sources that finish the same extremal agree to round-off, and the
answer does not flip between them on the last bits.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Sequence

from ..candidates.evaluate import Candidate


class Tier(IntEnum):
    """How far a candidate is established (see the module doc); higher is better."""

    NONE = -1
    LOOP = 0
    FEASIBLE = 1
    ACCEPTED = 2
    PROVEN = 3


class Reason(str):
    """Why the chosen candidate is the answer (typed: one of the constants below)."""


ONLY = Reason("the only candidate of its tier")
HIGHER_TIER = Reason("it is established further than every other candidate")
LOWER_TF = Reason("it has the lowest tf of its tier")
EARLIER = Reason("an earlier candidate of its tier, within verify.improvement of the lowest tf")


@dataclass(frozen=True)
class OtherExtremal:
    """An accepted candidate that ended more than ``tolerance`` (relative) away from the
    answer: another extremal, which the user should know about."""

    source: str
    tf: float


@dataclass(frozen=True)
class Choice:
    """The answer among the pool: ``index`` into it (None: no candidate is an answer)."""

    index: int | None
    tier: Tier
    reason: Reason | None
    others: tuple[OtherExtremal, ...] = ()


def tier(c: Candidate, loop: Candidate | None) -> Tier:
    """The tier of one candidate; ``loop``: the loop's own control in the pool (None: the
    loop found no solution)."""
    if c.is_loop_control:
        return Tier.LOOP
    if c.accepted:
        return Tier.PROVEN if c.proven else Tier.ACCEPTED
    beats_loop = loop is None or c.tf < loop.tf or (loop.replay is not None and not loop.verified)
    if c.has_control and c.verified and beats_loop:
        return Tier.FEASIBLE
    return Tier.NONE


def choose(pool: Sequence[Candidate], improvement: float, distinct: float = 1e-6) -> Choice:
    """The answer among ``pool`` (in evaluation order), see the module doc.

    ``improvement``: the relative margin by which a later candidate of the same tier must
    be lower to replace an earlier one.  ``distinct``: the relative tf difference beyond
    which another accepted candidate is reported as another extremal.
    """
    loop = next((c for c in pool if c.is_loop_control), None)
    tiers = [tier(c, loop) for c in pool]
    best = None
    for k, t in enumerate(tiers):
        if t == Tier.NONE:
            continue
        if best is None or t > tiers[best] or (t == tiers[best] and pool[k].tf < pool[best].tf * (1 - improvement)):
            best = k
    if best is None:
        return Choice(None, Tier.NONE, None)
    rivals = [k for k, t in enumerate(tiers) if t != Tier.NONE and k != best]
    same = [k for k in rivals if tiers[k] == tiers[best]]
    reason = (ONLY if not rivals else HIGHER_TIER if not same
              else EARLIER if any(pool[k].tf < pool[best].tf for k in same) else LOWER_TF)
    tf = pool[best].tf
    others = tuple(dict.fromkeys(OtherExtremal(c.source, float(c.tf)) for c in pool      # each once
                                 if c.accepted and c.listed and abs(c.tf - tf) > distinct * max(1.0, tf)))
    return Choice(best, tiers[best], reason, others)
