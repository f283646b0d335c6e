"""One rule for every candidate answer: finish → replay → necessary conditions → accept.

Every source of a candidate solution (the strategies of toc_cli.solve.strategies:
the loop's hand-off, the final finish, the direct candidate's readings, the
multistart's seeds; a sweep point's neighbour) hands a switching structure to
:func:`evaluate`, or a structure with singular arcs whose control varies to
:func:`evaluate_singular`; both return a :class:`Candidate`, the one currency
between the stages.  The acceptance rule is written once, in :func:`_verdict`:
a candidate is accepted when

* the exact finish (toc_cli.finish.switching) converged on the original dynamics;
* its control, replayed independently (toc_cli.check.replay), reaches the target
  within ``verify.terminal_tol``;
* Pontryagin's necessary conditions (toc_cli.check.necessary) are not refuted;
* it is not worse than the loop's tf by more than ``verify.loop_tf_slack``
  when the source has a loop to compare with (but a sign() problem whose
  necessary conditions hold may end above the loop, which solved eq. 32's model).

Which candidate is the answer is decided once, by toc_cli.choose.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..arrays import sorted_union
from ..check.necessary import NecessaryConditions, safely_checked
from ..check.replay import Replay, replay_bang_bang
from ..model.flow import Flow
from ..model.problem import Problem
from ..model.structure import BangBang
from ..settings import DEFAULT, Tuning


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
        Start the eq. 32 comparison finish (toc_cli.finish.smoothed) from the finished
        control on another core, while this one replays and checks.
    minimize : bool
        Lower tf (the finish); False: only move the switch times and tf the least that
        makes the seed reach the target (toc_cli.finish.switching.feasible_near).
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
    minimize: bool = True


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
    verified : bool
        The replay reaches the target within the tolerance the evaluation used.
    comparison : Background or None
        The eq. 32 comparison finish running alongside (``.result()`` waits for it).
    kind : str
        ``bang-bang`` (``structure``), ``singular`` (``singular`` and ``control``: singular
        arcs whose control varies) or ``loop`` (the Fig. 1 loop's own control, replayed
        only when it is the answer).
    singular, control : SingularAnswer and its u(t), or None
    listed : bool
        The candidate has a row in the candidates table (the multistart's starts have
        their own table).
    start : int
        The multistart's start number (0: not a multistart start).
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
    verified: bool = False
    comparison: Any = field(default=None, compare=False)
    kind: str = "bang-bang"
    singular: Any = field(default=None, compare=False)
    control: Any = field(default=None, compare=False, repr=False)
    listed: bool = True
    start: int = 0
    #: What limited an accepted finish (see toc_cli.finish.switching.SwitchResult.note), or ''.
    note: str = ""

    @property
    def is_loop_control(self) -> bool:
        return self.kind == "loop"

    @property
    def has_control(self) -> bool:
        """A finished control (bang-bang or with singular arcs), not the loop's."""
        return self.structure is not None or self.control is not None

    @property
    def consistent(self) -> bool:
        """Not refuted by the necessary conditions (an unchecked candidate counts)."""
        return not self.necessary.refuted

    @property
    def proven(self) -> bool:
        """Accepted (it replays to the target) and meets the necessary conditions: a
        verified extremal."""
        return self.accepted and self.necessary.met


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
    """Finish ``seed`` on the original dynamics, replay it, check it, accept it or say why not.

    In floating point first; a bang-bang seed of a linear time-invariant problem that
    floating point does not accept is then evaluated again in ball arithmetic
    (:func:`_evaluate_exact`), by the same rule."""
    cand = _evaluate_float(problem, seed, policy, source, flow, tuning)
    if cand.accepted or not policy.minimize or not tuning.exact.enabled:
        return cand
    from ..finish.exact_linear import bang_bang_only
    from ..model.linear import linear_system

    ls = linear_system(problem) if bang_bang_only(problem, seed) else None
    if ls is None:
        return cand
    exact = _evaluate_exact(problem, ls, seed, policy, source, tuning)
    if exact.accepted:
        return exact
    return replace(cand, reason=f"{cand.reason}; in ball arithmetic: {exact.reason}",
                   seconds=cand.seconds + exact.seconds)


def _evaluate_exact(problem: Problem, ls, seed: BangBang, policy: Policy, source: str,
                    tuning: Tuning) -> Candidate:
    """The finish, replay and necessary conditions of a linear time-invariant problem in
    ball arithmetic (toc_cli.finish.exact_linear): the replay starts from the switch
    times as the answer gives them (``BangBang.exact``), and its miss is an upper bound."""
    from ..finish.exact_linear import conditions_exact, finish_exact, replay_exact

    t0 = time.perf_counter()
    res = finish_exact(problem, ls, seed, tuning.exact)

    bb = res.bb
    if bb is None:
        return rejected(source, seed, t0, res.reason)
    if worse_than_loop(problem, bb.tf, policy.loop_tf, None, tuning):
        return rejected(source, seed, t0, _slower(bb.tf, policy.loop_tf), bb)
    switch_text, tf_text, _ = bb.exact
    er = replay_exact(problem, ls, bb.values, switch_text, tf_text, res.prec + 64, tuning.verify.grid_points)
    rep = Replay(t=er.grid, x=er.grid_x, terminal_miss=er.terminal_miss, miss_vector=er.miss_vector,
                 grid_x=er.grid_x, grid=er.grid)
    nec = (conditions_exact(problem, ls, bb, res.prec, tuning.verify) if rep.verified(tuning.verify)
           else NecessaryConditions.unchecked("the replay misses the target"))
    reason = _verdict(problem, bb.tf, rep, nec, policy.loop_tf, tuning)
    note = (f"finished and replayed in ball arithmetic ({res.prec} bits): the switch times as given "
            f"(switch_times_exact) reach the target within {er.terminal_miss:.1e}, rounded to double "
            f"within {er.double_miss:.1e}")
    return Candidate(source=source, seed=seed, structure=bb, tf=bb.tf, replay=rep, necessary=nec,
                     accepted=not reason, reason=reason, seconds=time.perf_counter() - t0,
                     verified=rep.verified(tuning.verify), note=note)


def rejected(source: str, seed: BangBang, t0: float, reason: str, structure: BangBang | None = None) -> Candidate:
    """A candidate refused before its replay (its finish failed, or it is slower than the loop)."""
    return Candidate(source=source, seed=seed, structure=structure, tf=structure.tf if structure else seed.tf,
                     replay=None, necessary=NecessaryConditions.unchecked(reason), accepted=False, reason=reason,
                     seconds=time.perf_counter() - t0)


def _evaluate_float(problem: Problem, seed: BangBang, policy: Policy, source: str, flow: Flow | None,
                    tuning: Tuning) -> Candidate:
    """The finish, replay and necessary conditions in floating point (see :func:`evaluate`)."""
    t0 = time.perf_counter()
    flow = flow or Flow(problem, tuning.roundoff)

    bb, why, note = _finish(problem, flow, seed, policy, tuning)
    if bb is None:
        return rejected(source, seed, t0, why)
    if worse_than_loop(problem, bb.tf, policy.loop_tf, None, tuning):
        return rejected(source, seed, t0, _slower(bb.tf, policy.loop_tf), bb)
    job = _start_comparison(problem, policy, bb, tuning)
    try:
        rep = replay_bang_bang(problem, bb.values, bb.switches, bb.tf, on_grid=policy.replay_grid,
                               tune=tuning.verify)
        nec = (safely_checked(problem, flow, bb, tuning.verify) if rep.verified(tuning.verify)
               else NecessaryConditions.unchecked("the replay misses the target"))
    except BaseException:                        # an interrupt, or the flow's stop test
        if job is not None:
            job.cancel()
        raise
    reason = _verdict(problem, bb.tf, rep, nec, policy.loop_tf, tuning)
    if reason and job is not None:
        job.cancel()
        job = None
    return Candidate(source=source, seed=seed, structure=bb, tf=bb.tf, replay=rep, necessary=nec,
                     accepted=not reason, reason=reason, seconds=time.perf_counter() - t0,
                     verified=rep.verified(tuning.verify), comparison=job, note=note)


def evaluate_singular(problem: Problem, flow: Flow, start, laws: dict, *, source: str,
                      tuning: Tuning = DEFAULT) -> Candidate:
    """A structure with singular (or interior) arcs whose control varies, finished by
    shooting on the state–costate flow from ``start`` = (the structure read, e.g. by
    toc_cli.finish.singular_finish.read_varying, the costate p(0), and optionally the
    active terminal constraints as a singular_finish.Terminal), replayed and checked,
    accepted by the same rule as :func:`evaluate` (no loop to compare with)."""
    read, p0 = start[0], (start[1] if len(start) == 2 else (start[1], start[2]))
    from ..check.replay import replay
    from ..finish.singular_finish import answer_control, check_singular, solve_singular

    t0 = time.perf_counter()
    ans, why = solve_singular(problem, flow, read, p0, laws, tuning.singular)
    if ans is None:
        return Candidate(source=source, seed=None, structure=None, tf=float(read.tf), replay=None,
                         necessary=NecessaryConditions.unchecked(why), accepted=False, reason=why,
                         seconds=time.perf_counter() - t0, kind="singular")
    st, control = ans.structure, answer_control(problem, flow, laws, ans)
    breaks = ans.junctions()
    rep = replay(problem, control, st.tf, breaks=breaks, tune=tuning.verify,
                 grid=sorted_union(np.linspace(0.0, st.tf, _grid_points(ans, tuning.verify)), breaks))
    nec = check_singular(problem, flow, laws, ans, tuning.verify)
    reason = _verdict(problem, st.tf, rep, nec, None, tuning)
    return Candidate(source=source, seed=None, structure=None, tf=float(st.tf), replay=rep, necessary=nec,
                     accepted=not reason, reason=reason, seconds=time.perf_counter() - t0,
                     verified=rep.verified(tuning.verify), kind="singular", singular=ans, control=control)


#: The replay grid of an answer with boundary arcs is this many times denser: next to an
#: arc's ends a steering angle can turn fast (a rocket's, at 130 rad/s after leaving a
#: speed cap), and ``toc verify`` interpolates the stored samples there.
_RIDE_GRID = 4


def _grid_points(ans, tune) -> int:
    return tune.grid_points * (_RIDE_GRID if ans.rides else 1)


def loop_control(tf: float, reason: str) -> Candidate:
    """The Fig. 1 loop's own control as a candidate of last resort (``reason``: why the
    finish fell back to it); it is replayed only if it becomes the answer."""
    return Candidate(source="loop", seed=None, structure=None, tf=float(tf), replay=None,
                     necessary=NecessaryConditions.unchecked(""), accepted=False, reason=reason,
                     seconds=0.0, kind="loop", listed=False)


def _verdict(problem, tf: float, rep, nec, loop_tf: float | None, tuning: Tuning) -> str:
    """The acceptance rule (see the module doc): '' when accepted, else why not."""
    if not rep.verified(tuning.verify):
        return f"the finished control misses the target by {rep.miss_text()} in the replay"
    if nec.refuted:
        return "necessary conditions not met"
    if worse_than_loop(problem, tf, loop_tf, nec, tuning):
        return _slower(tf, loop_tf)
    return ""


def _slower(tf, loop_tf) -> str:
    return f"the bang-bang solution ({tf:.8g}) is worse than the loop's tf ({loop_tf:.8g})"


def _finish(problem, flow, seed: BangBang, policy: Policy, tuning: Tuning):
    """(finished BangBang, '', note) or (None, reason, '')."""
    from dataclasses import replace

    from ..finish.switching import Limits, feasible_at, feasible_near, solve_bang_bang

    tune = tuning.finish if policy.max_newton is None else replace(tuning.finish,
                                                                   max_newton=policy.max_newton)
    if not policy.minimize:
        res = feasible_near(problem, seed, flow, tune)
        return (res.bb, "", "") if res.ok else (None, res.reason, "")
    if policy.feasible_first:
        seed, miss = feasible_at(problem, flow, seed, tune)
        if not miss < tune.feasible_miss:
            return None, f"no feasible point at T = {seed.tf:.4g} (miss {miss:.1e})", ""
    limits = Limits(slsqp=policy.slsqp, tf_cap=seed.tf * (1 + policy.tf_cap), restore_miss=policy.restore_miss)
    res = solve_bang_bang(problem, seed, flow, tune=tune, limits=limits)
    if not res.ok and policy.without_guard and flow.target_zero.any():
        res = solve_bang_bang(problem, seed, flow, tune=tune, end_guard=0.0, limits=limits)
    return (res.bb, "", res.note) if res.ok else (None, res.reason, "")


def _start_comparison(problem: Problem, policy: Policy, bb: BangBang, tuning: Tuning):
    if policy.comparison is None or not problem.uses_sign:
        return None
    from ..background import Background
    from ..finish.smoothed import SmoothedComparison, finish_smoothed

    return Background(finish_smoothed, problem, policy.comparison, bb, tuning,
                      failed=SmoothedComparison.failed, timeout=tuning.verify.background_timeout)
