"""One rule for every candidate answer: finish → replay → necessary conditions → accept.

Every source of a candidate solution (the loop's hand-off, the final finish,
the multistart's seeds, a sweep point's neighbour) hands a switching
structure to :func:`evaluate`, which returns a :class:`Candidate`, the one
currency between the stages.  The acceptance rule is written once, in
:func:`_verdict`: a candidate is accepted when

* the exact finish (toc_cli.switching) converged on the original dynamics;
* its control, replayed independently (toc_cli.verify), reaches the target
  within ``verify.terminal_tol``;
* Pontryagin's necessary conditions (toc_cli.necessary) are not refuted;
* it is not worse than the loop's tf by more than ``verify.loop_tf_slack``
  when the source has a loop to compare with (but a sign() problem whose
  necessary conditions hold may end above the loop, which solved eq. 32's model).

Among accepted candidates the lowest tf wins (toc_cli.pipeline).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .flow import Flow
from .necessary import NecessaryConditions, safely_checked
from .problem import Problem
from .settings import DEFAULT, Tuning
from .structure import BangBang
from .verify import Replay, replay_bang_bang


@dataclass(frozen=True)
class Policy:
    """How :func:`evaluate` finishes a seed (the acceptance rule itself is fixed).

    Attributes
    ----------
    feasible_first : bool
        Make the seed reach the target at its own tf first (a multistart seed far
        from any solution).
    slsqp : bool
        Fall back to SLSQP when the KKT Newton stalls.
    max_newton : int or None
        Iterations of the KKT Newton (default: the finish tuning's).
    without_guard : bool
        When the finish fails with the end guard, try once without it.
    tf_cap, restore_miss : float
        Give up early on a structure that needs a tf above seed.tf·(1 + tf_cap), or
        still misses the target by restore_miss (scaled) after the restoration.
    loop_tf : float or None
        The loop's tf, for the not-worse-than-the-loop rule (None: no such rule).
    replay_grid : bool
        Store the replay on the output grid (for the answer; not needed for a seed).
    comparison : ndarray (eq. 32's κ per sign argument) or None
        Start the eq. 32 comparison finish (toc_cli.smoothed) from the finished
        control on another core, while this one replays and checks.
    """

    feasible_first: bool = False
    slsqp: bool = True
    max_newton: int | None = None
    without_guard: bool = False
    tf_cap: float = np.inf
    restore_miss: float = np.inf
    loop_tf: float | None = None
    replay_grid: bool = True
    comparison: Any = None


@dataclass(frozen=True)
class Candidate:
    """A candidate answer and everything known about it.

    Attributes
    ----------
    source : str
        Where the seed came from (``loop``, ``multistart start 3 (...)``, ``neighbour``, ...).
    seed : BangBang or None
        The structure the finish started from.
    structure : BangBang or None
        The finished bang-bang control (None: the finish failed, or a tabulated control).
    tf : float
    replay : Replay or None
        The control replayed on the original dynamics.
    necessary : NecessaryConditions
    accepted : bool
    reason : str
        Why it was not accepted ('' when it was).
    seconds : float
    comparison : Background or None
        The eq. 32 comparison finish running alongside (``.result()`` waits for it).
    """

    source: str
    seed: BangBang | None
    structure: BangBang | None
    tf: float
    replay: Replay | None
    necessary: NecessaryConditions
    accepted: bool
    reason: str
    seconds: float
    comparison: Any = field(default=None, compare=False)

    @property
    def verified(self) -> bool:
        return self.replay is not None and self.replay.verified()

    @property
    def consistent(self) -> bool:
        """Not refuted by the necessary conditions (an unchecked candidate counts)."""
        return not self.necessary.refuted


def worse_than_loop(problem: Problem, tf: float, loop_tf: float | None, necessary: NecessaryConditions | None,
                    tuning: Tuning = DEFAULT) -> bool:
    """A finished tf above the loop's (by ``verify.loop_tf_slack``) is a wrong local solution.

    Not with sign() when the necessary conditions hold: the loop solved the
    eq. 32 model, whose optimum may be faster.  ``necessary=None``: not checked
    yet (then only a problem without sign() is decided).
    """
    if loop_tf is None or tf <= loop_tf * (1 + tuning.verify.loop_tf_slack):
        return False
    if not problem.uses_sign:
        return True
    return necessary is not None and necessary.refuted


def evaluate(problem: Problem, seed: BangBang, policy: Policy = Policy(), *, source: str = "",
             flow: Flow | None = None, tuning: Tuning = DEFAULT) -> Candidate:
    """Finish ``seed`` on the original dynamics, replay it, check it, accept it or say why not."""
    t0 = time.perf_counter()
    flow = flow or Flow(problem)

    def rejected(reason, structure=None, replay=None, necessary=None):
        return Candidate(source=source, seed=seed, structure=structure, tf=structure.tf if structure else seed.tf,
                         replay=replay, necessary=necessary or NecessaryConditions.unchecked(reason),
                         accepted=False, reason=reason, seconds=time.perf_counter() - t0)

    bb, why = _finish(problem, flow, seed, policy, tuning)
    if bb is None:
        return rejected(why)
    if worse_than_loop(problem, bb.tf, policy.loop_tf, None, tuning):
        return rejected(_slower(bb.tf, policy.loop_tf), bb)
    job = _start_comparison(problem, policy, bb, tuning)
    rep = replay_bang_bang(problem, bb.values, bb.switches, bb.tf, on_grid=policy.replay_grid,
                           tune=tuning.verify)
    nec = (safely_checked(problem, flow, bb, tuning.verify) if rep.verified(tuning.verify)
           else NecessaryConditions.unchecked("the replay misses the target"))
    reason = _verdict(problem, bb, rep, nec, policy, tuning)
    if reason and job is not None:
        job.cancel()
        job = None
    return Candidate(source=source, seed=seed, structure=bb, tf=bb.tf, replay=rep, necessary=nec,
                     accepted=not reason, reason=reason, seconds=time.perf_counter() - t0, comparison=job)


def _verdict(problem, bb, rep, nec, policy: Policy, tuning: Tuning) -> str:
    """The acceptance rule (see the module doc): '' when accepted, else why not."""
    if not rep.verified(tuning.verify):
        return f"the finished control misses the target by {rep.terminal_miss:.1e} in the replay"
    if nec.refuted:
        return "necessary conditions not met"
    if worse_than_loop(problem, bb.tf, policy.loop_tf, nec, tuning):
        return _slower(bb.tf, policy.loop_tf)
    return ""


def _slower(tf, loop_tf) -> str:
    return f"the bang-bang solution ({tf:.8g}) is worse than the loop's tf ({loop_tf:.8g})"


def _finish(problem, flow, seed: BangBang, policy: Policy, tuning: Tuning):
    """(finished BangBang, '') or (None, reason)."""
    from dataclasses import replace

    from .switching import feasible_at, solve_bang_bang

    tune = tuning.finish if policy.max_newton is None else replace(tuning.finish, max_newton=policy.max_newton)
    if policy.feasible_first:
        seed, miss = feasible_at(problem, flow, seed, tune)
        if not miss < tune.feasible_miss:
            return None, f"no feasible point at T = {seed.tf:.4g} (miss {miss:.1e})"
    res = solve_bang_bang(problem, seed, flow, tune=tune, slsqp=policy.slsqp,
                          tf_cap=seed.tf * (1 + policy.tf_cap), restore_miss=policy.restore_miss)
    if not res.ok and policy.without_guard and flow.target_zero.any():
        res = solve_bang_bang(problem, seed, flow, tune=tune, slsqp=policy.slsqp, end_guard=0.0,
                              tf_cap=seed.tf * (1 + policy.tf_cap), restore_miss=policy.restore_miss)
    return (res.bb, "") if res.ok else (None, res.reason)


def _start_comparison(problem: Problem, policy: Policy, bb: BangBang, tuning: Tuning):
    if policy.comparison is None or not problem.uses_sign:
        return None
    from .background import Background
    from .smoothed import SmoothedComparison, finish_smoothed

    return Background(finish_smoothed, problem, policy.comparison, bb, tuning,
                      failed=SmoothedComparison.failed, timeout=tuning.verify.background_timeout)
