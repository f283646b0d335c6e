"""The solve, stage by stage: prepare → loop → search → choose → outcome.

* prepare (toc_cli.loop.prepare): the warm start at tf0 (eqs 13–16), doubled while
  the TPBVP has no solution there, or the direct candidate's where the linear
  model is not controllable; the PMP system (toc_cli.model.pmp); the direct
  candidate (toc_cli.candidates.direct) starts on the other core;
* loop (toc_cli.loop.fig1): the Fig. 1 iteration, which yields its accepted
  solutions; with the fast strategy each one (from the first failure on) is
  offered to the :class:`HandOff`, which reads its switching structure and
  evaluates it: an accepted candidate ends the loop;
* search (toc_cli.solve.strategies): every candidate source in one ordered list,
  each candidate through the one ``evaluate`` (toc_cli.candidates.evaluate);
* choose (toc_cli.solve.choose): the one rule that picks the answer;
* outcome (toc_cli.solve.result): the :class:`~toc_cli.result.SolveOutcome`, built
  once, with its status and message.

Data flows one way: no stage calls back into the one above it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from functools import partial

import numpy as np

from ..arrays import sorted_union
from ..background import Background, Later, forks
from ..candidates.evaluate import Candidate, Policy, evaluate
from ..check.necessary import NecessaryConditions
from ..check.reachable import unreachable
from ..check.replay import replay_bang_bang, replay_tabulated
from ..deadline import TimeLimit, time_limit
from ..errors import SolveError
from ..finish.smoothed import SmoothedComparison, finish_smoothed
from ..loop.fig1 import Accepted, Fig1Loop, LoopResult, handed_off, sampled_control, yielded
from ..loop.prepare import (check_initial, check_warm, controllable, direct_warm_start, dynamics_funcs,
                            sign_vplus, warm_start)
from ..model.flow import Flow
from ..model.interior import angle_controls
from ..model.linear import linear_system
from ..model.pmp import PMPSystem, derive, is_affine_in_u, linearize, sign_arguments
from ..model.problem import Problem
from ..model.structure import read_structure, with_bumps
from ..settings import SolveOptions, Tuning
from ..status import FinishStatus, Status
from .choose import Choice
from .result import BangBangAnswer, Final, LoopAnswer, SingularArcsAnswer, SolveOutcome
from .strategies import (EVALUATION_AHEAD, Context, Search, answer_source, direct_seeds, first_accepted,
                         search)

__all__ = ["solve_problem", "sign_vplus", "warm_start", "loop_control", "HandOff"]


def solve_problem(problem: Problem, options: SolveOptions | None = None, *, on_attempt=None,
                  **fields) -> SolveOutcome:
    """Solve one problem (see the module doc); ``fields`` override those of ``options``.

    ``strategy``: ``paper`` runs the verbatim Fig. 1 loop to δ <= α, then the
    finish, and nothing else; ``fast`` grows the step after successes, hands
    over to the finish as soon as a loop solution's structure is accepted, and
    evaluates the direct candidate (toc_cli.candidates.direct) beside the loop.  Without
    the finish, ``fast`` only grows the step.  ``on_attempt``: the event sink,
    called with every BVP :class:`~toc_cli.loop.Attempt` and every
    :class:`~toc_cli.result.CandidateRow` as they happen.
    """
    opts = replace(options or SolveOptions(), **fields)
    t0 = time.perf_counter()
    if problem.starts_at_target:
        return _at_target(problem, opts, t0)
    limit, key = ((opts.time_limit, "--time-limit") if opts.time_limit is not None
                  else (problem.solver.time_limit, "solver.time_limit"))
    if problem.constrained or angle_controls(problem):
        from .constrained import solve_direct_first

        with time_limit(limit):
            try:
                first = solve_direct_first(problem, opts, t0, on_attempt)
            except TimeLimit:
                raise SolveError(f"{key}: the time limit of {limit:g} s was reached before the "
                                 f"direct-first solve ended", status="timeout") from None
        if first is not None:
            return first
    with time_limit(limit) as deadline:
        try:
            stage = _prepare_and_loop(problem, opts, on_attempt)
        except TimeLimit:
            raise SolveError(f"{key}: the time limit of {limit:g} s was reached before the first feasible "
                             f"solution; raise it, or simplify the problem", status="timeout") from None
        ctx = Context(problem=stage.problem, system=stage.system, opts=opts, loop=stage.loop,
                      handed=stage.handed, direct=stage.direct, events=on_attempt)
        try:
            found = search(ctx) if stage.loop.status != Status.INTERRUPTED else Search()
        except TimeLimit:                        # expired between the stages, outside search's own guard
            found = Search(interrupted=True)
        finally:
            with deadline.held():
                if stage.direct is not None:
                    stage.direct.cancel()
    found, choice = _chosen(ctx, found)
    final = _final(ctx, found, choice)
    status, message = _conclude(ctx, final, choice, found.interrupted)
    if deadline.expired:
        status, message = Status.TIMEOUT, _timeout_message(key, limit, stage.loop, final)
    return SolveOutcome(problem=stage.problem, system=stage.system, warm=stage.warm,
                        linear_model=stage.linear_model, loop=stage.loop, seconds=time.perf_counter() - t0,
                        warnings=stage.warnings, final=final, status=status, message=message,
                        warm_start_source=stage.warm_start_source, others=choice.others)


# ---- the answer and the outcome ------------------------------------------------------------------


def _at_target(problem: Problem, opts: SolveOptions, t0: float) -> SolveOutcome:
    """x0 meets the target: tf = 0, no control acts, nothing to derive or solve.  The
    replay is the single point x0 (its miss is measured, not assumed)."""
    from ..check.replay import Replay
    from ..model.structure import BangBang

    x0 = np.asarray(problem.initial, float)
    miss_vec = np.array([x0[i] - problem.final[i] for i in problem.fixed], float)
    miss = float(np.linalg.norm(miss_vec))
    rep = Replay(t=np.zeros(1), x=x0[:, None], terminal_miss=miss, miss_vector=miss_vec,
                 grid_x=x0[:, None], grid=np.zeros(1))
    bb = BangBang(values=[np.array([hi], float) for _, hi in problem.bounds],
                  switches=[np.zeros(0) for _ in problem.bounds], tf=0.0)
    m = problem.m
    nec = NecessaryConditions(checked=True, consistent=True,
                              reason="x0 meets the target: tf = 0, no arc to check",
                              hamiltonian_spread=0.0, sigma_at_switch=[[] for _ in range(m)],
                              wrong_minimizer_fraction=0.0, t=np.zeros(1), sigma=np.zeros((m, 1)),
                              H=np.full(1, np.nan), non_unique=[])
    verified = rep.verified(opts.tuning.verify)
    final = Final(tf=0.0, source="initial state", finish=FinishStatus.OK, finish_reason="",
                  answer=BangBangAnswer(bb),
                  replay=rep,
                  necessary=nec, switch_times={c: [] for c in problem.controls}, verified=verified,
                  proven=verified)
    loop = LoopResult(status=Status.CONVERGED, message="x0 meets the target: no loop", best=None)
    return SolveOutcome(problem=problem, system=None, warm=None, linear_model=None, loop=loop,
                        seconds=time.perf_counter() - t0, final=final,
                        status=Status.CONVERGED if verified else Status.UNVERIFIED,
                        message="the initial state meets the target: tf = 0", warm_start_source="none")


def _chosen(ctx: Context, found: Search) -> tuple[Search, Choice]:
    """The choice (toc_cli.solve.choose); where it falls on the loop's own control, that
    control is replayed and the choice made again: a candidate that reached the target
    outranks a loop control that misses it."""
    choice = ctx.choice(found.pool)
    if choice.index is None or not found.pool[choice.index].is_loop_control:
        return found, choice
    rep = _loop_replay(ctx, ctx.tuning)
    verified = rep.verified(ctx.tuning.verify)
    pool = tuple(replace(c, replay=rep, verified=verified) if c.is_loop_control else c for c in found.pool)
    found = replace(found, pool=pool)
    return found, ctx.choice(pool)


def _final(ctx: Context, found: Search, choice: Choice) -> Final | None:
    """The chosen candidate as the answer (None: no candidate is one)."""
    if choice.index is None:
        return None
    c, p, tn = found.pool[choice.index], ctx.problem, ctx.tuning
    starts = _starts(p, found.pool)
    common = dict(tf=float(c.tf), source=answer_source(c), smoothed=found.comparison, starts=starts,
                  candidates=found.rows, seconds=float(c.seconds))
    if c.is_loop_control:
        rep = c.replay                                      # (replayed by _chosen)
        finish = FinishStatus.FALLBACK if ctx.loop_finished else FinishStatus.OFF
        return Final(finish=finish, finish_reason=c.reason, answer=LoopAnswer(ctx.system, ctx.loop.best),
                     replay=rep,
                     necessary=NecessaryConditions.unchecked(""), verified=rep.verified(tn.verify),
                     switch_times=loop_switch_times(ctx.problem, ctx.system, ctx.loop, tn), **common)
    rep = c.replay
    if c.structure is not None and rep.grid_x is None:         # a multistart start: replayed off the grid
        rep = replay_bang_bang(p, c.structure.values, c.structure.switches, c.structure.tf, tune=tn.verify)
    if c.structure is not None:
        switch_times = c.structure.switch_times(p)
    else:
        switch_times = {u: [float(x) for x in sw] for u, sw in zip(p.controls, c.singular.structure.switches)}
    verified = rep.verified(tn.verify)
    answer = BangBangAnswer(c.structure) if c.structure is not None else SingularArcsAnswer(c.singular,
                                                                                            c.control)
    return Final(finish=FinishStatus.OK, finish_reason=c.note, answer=answer, replay=rep, necessary=c.necessary,
                 switch_times=switch_times, verified=verified,
                 proven=verified and c.necessary.met, **common)


def _starts(p: Problem, pool) -> tuple:
    """The multistart's starts (its table rows), from their candidates (its module, and
    the process pool it imports, only where there are some)."""
    started = [c for c in pool if c.start]
    if not started:
        return ()
    from ..candidates.multistart import Start

    return tuple(Start.of(p, c) for c in started)


def _conclude(ctx: Context, fin: Final | None, choice: Choice, interrupted: bool) -> tuple[Status, str]:
    """The status and message the user gets (see :class:`~toc_cli.status.Status`)."""
    loop = ctx.loop
    if loop.status == Status.INTERRUPTED or interrupted:
        what = ("interrupted in the loop; the result is its last feasible tf" if loop.status == Status.INTERRUPTED
                else "interrupted after the loop; the result is the best answer found so far")
        return Status.INTERRUPTED, what
    if fin is None:
        return Status.FAILED, loop.message or "no candidate reached the target"
    notes = []
    if loop.best is None and loop.message:
        notes.append(f"the seed loop found no solution ({loop.message}); the answer is the {fin.source} "
                     f"candidate's")
    notes += [f"{_named(o.source)} finishes at {o.tf:.8g}, the answer ({_named(fin.source)}) at {fin.tf:.8g}"
              for o in choice.others]
    if fin.proven:
        return Status.CONVERGED, "; ".join(notes)
    if not fin.verified:
        why = f"the answer's control misses the target by {fin.replay.miss_text()} in the replay"
    elif not fin.necessary.checked:
        why = (f"the necessary conditions could not be checked ({fin.finish}"
               f"{': ' + fin.finish_reason if fin.finish_reason else ''})")
    else:
        why = "the answer does not satisfy the necessary conditions" + _refutation(ctx.problem, fin.necessary)
    return Status.UNVERIFIED, "; ".join([f"unverified: {why}"] + notes)


def _timeout_message(key: str, limit: float, loop: LoopResult, fin: Final | None) -> str:
    """What a solve stopped by its time limit has to show."""
    head = f"{key}: the time limit of {limit:g} s was reached"
    if fin is not None:
        return (f"{head} after the loop; the answer is the best candidate found by then "
                f"({'verified' if fin.proven else 'not verified'})")
    if loop.best is not None:
        return (f"{head} in the loop; the result is its last feasible tf ({loop.best.tf:.6g}, a smoothed "
                f"control, not verified); raise the limit for the exact answer")
    return f"{head} before the first feasible solution"


def _named(source: str) -> str:
    return {"loop": "the seed loop's structure", "finish": "the seed loop's structure",
            "direct": "the direct candidate's structure"}.get(source, source)


def _refutation(problem: Problem, nec) -> str:
    """Which necessary conditions fail (toc_cli.check.necessary), for the message; with dynamics
    nonlinear in u, the hint that H's minimum may lie inside the bounds."""
    out = list(nec.failures)
    if nec.wrong_minimizer_fraction > 0 and not is_affine_in_u(problem):
        out[0] += (" (f is nonlinear in u, so H can have its minimum inside the bounds: the optimum may "
                   "have arcs off the bounds, and this bang-bang control is an upper bound)")
    return f": {'; '.join(out)}" if out else ""


# ---- prepare and loop ------------------------------------------------------------------------


@dataclass(frozen=True)
class LoopStage:
    """What prepare and loop produced: the problem as solved (tf0 may have doubled), its PMP
    system, warm start and linear model, the loop's result, the hand-off's candidate, the
    direct job (or None) and the warnings for the user."""

    problem: Problem
    system: PMPSystem
    warm: object
    linear_model: tuple
    loop: LoopResult
    handed: Candidate | None
    direct: object
    warnings: tuple[str, ...] = ()
    warm_start_source: str = "linear model"


@dataclass(frozen=True)
class _Setup:
    """What every loop run of one solve shares."""

    opts: SolveOptions
    events: object                   # the event sink (on_attempt), or None
    vplus: dict
    job: object                      # the direct job, or None
    compare: bool                    # the hand-off starts the eq. 32 comparison itself


def _prepare_and_loop(problem: Problem, opts: SolveOptions, on_attempt) -> LoopStage:
    """Warm start, PMP system and loop (see :func:`_doubling_loops`); the direct candidate
    starts on the other core beside the loop.  Where the linear model cannot give a warm
    start (uncontrollable, or its Riccati solution fails), or the loop finds no solution
    from it, the loop starts from the direct candidate instead."""
    funcs = dynamics_funcs(problem)
    check_initial(problem, funcs)
    proof = unreachable(problem)
    if proof:
        raise SolveError(proof)
    lm = linearize(problem)
    k = problem.n - problem.time_varying              # the clock t (t' = 1) is no control's business
    ok, rank = controllable(lm[0][:k, :k], lm[1][:k], opts.tuning.direct.kalman_rtol)
    why = "" if ok else (f"the linear model at the midpoint is not controllable (Kalman rank {rank} < "
                         f"{k})")
    # without sign() the direct NLP does not depend on the warm start (its κ is empty), so
    # its child starts now and builds it while the warm start is computed here; the warm
    # start follows it through a pipe (toc_cli.background.Later)
    early = Later() if not problem.uses_sign and forks() and _direct_possible(opts) else None
    job = _start_direct(problem, {}, early, opts) if early is not None else None
    try:
        failure, ws, notes = None, None, []             # failure: the linear warm start's SolveError
        try:
            ws, lm, notes = warm_start(problem, lm, opts.tuning.loop, closed_form=opts.strategy == "fast")
            check_warm(problem, ws, funcs)
        except SolveError as exc:
            if why or not _direct_possible(opts):
                raise
            ws, notes, why, failure = None, [], str(exc), exc
        vplus = sign_vplus(problem, ws) if ws is not None else {a: 1.0 for a in sign_arguments(problem)}
        if early is not None:
            early.put(ws)
        else:
            job = _start_direct(problem, vplus, ws, opts)
        setup = _Setup(opts=opts, events=on_attempt, vplus=vplus, job=job,
                       compare=job is None or not problem.uses_sign)
        if why and job is not None:
            return _from_direct(problem, lm, setup, why, failure=failure)
        if why:
            notes = notes + [f"{why}; no direct candidate to start from (casadi missing, or --strategy paper)"]
        stage = _doubling_loops(problem, ws, lm, setup, funcs, tuple(notes))
        if stage.loop.best is None and stage.loop.status != Status.INTERRUPTED and job is not None:
            # (not the loop's own message: it calls the target unreachable, and the direct
            # candidate may reach it)
            tf0 = stage.problem.solver.tf0
            stage = _from_direct(problem, lm, setup, f"the loop found no solution from the linear warm start "
                                                     f"(tf0 up to {tf0:g})", earlier=stage)
        return stage
    except BaseException:
        if job is not None:
            job.cancel()
        raise


def _doubling_loops(problem, ws, lm, setup: _Setup, funcs, notes: tuple) -> LoopStage:
    """PMP system and loop from the linear warm start at tf0, doubling tf0 while the TPBVP
    has no solution there."""
    tune = setup.opts.tuning.loop
    earlier: tuple = ()                                 # BVP attempts at tf0 values that failed
    growth: list[str] = []
    tf0_given = problem.solver.tf0
    for k in range(tune.max_tf0_doublings + 1):
        if k > 0:
            ws, lm, more = warm_start(problem, lm, tune, closed_form=setup.opts.strategy == "fast")
            notes = tuple(more)
            check_warm(problem, ws, funcs)
            setup = replace(setup, vplus=sign_vplus(problem, ws))
        system = derive(problem, vplus=setup.vplus, linear_model=lm)
        loop, handed, passes = _loops(problem, system, ws, setup)
        if loop.best is not None or loop.status == Status.INTERRUPTED or k == tune.max_tf0_doublings:
            break
        # no solution at tf0 itself: the target may not be reachable that fast
        tf0 = problem.solver.tf0
        growth.append(f"no solution at solver.tf0 = {tf0:g}; doubled it to {2 * tf0:g}")
        earlier += loop.attempts
        problem = replace(problem, solver=replace(problem.solver, tf0=2 * tf0))
    if earlier:
        loop = replace(loop, attempts=earlier + loop.attempts)
        if loop.best is None and loop.status != Status.INTERRUPTED:
            loop = replace(loop, message=_unreachable(loop, tf0_given, problem.solver.tf0,
                                                      tune.max_tf0_doublings))
    return LoopStage(problem=problem, system=system, warm=ws, linear_model=lm, loop=loop, handed=handed,
                     direct=setup.job, warnings=tuple(growth) + notes + passes)


def _from_direct(problem, lm, setup: _Setup, why: str, earlier: LoopStage | None = None,
                 failure: SolveError | None = None) -> LoopStage:
    """The loop from the direct candidate's trajectory and costates (``why``: the reason).
    Without a direct solution: the earlier stage when there is one, else a SolveError (the
    linear warm start's own ``failure`` when that was the reason)."""
    d = setup.job.result()
    system = derive(problem, vplus=setup.vplus, linear_model=lm)
    if not d.ok:
        if earlier is not None:
            return replace(earlier, warnings=earlier.warnings + (f"{why}; the direct candidate failed too "
                                                                 f"({d.reason})",))
        if failure is not None:
            raise SolveError(f"{failure}; the direct candidate found no solution either ({d.reason})")
        raise SolveError(f"final: the target may be unreachable: {why}, and the direct transcription found "
                         f"no solution ({d.reason}); check final and bounds, or give linear_model")
    ws = direct_warm_start(problem, system, d, setup.opts.tuning.direct)
    problem = replace(problem, solver=replace(problem.solver, tf0=ws.tf))
    loop, handed, passes = _loops(problem, system, ws, setup)
    if loop.best is None and failure is not None and loop.status != Status.INTERRUPTED:
        # the linear warm start's own failure comes first: it names the YAML key at fault
        loop = replace(loop, message=f"{failure}; from the direct candidate's warm start (tf0 = {ws.tf:.6g}) "
                                     f"{loop.message}")
    if earlier is not None:
        loop = loop.after(earlier.loop)
    return LoopStage(problem=problem, system=system, warm=ws, linear_model=lm, loop=loop, handed=handed,
                     direct=setup.job, warm_start_source="direct candidate",
                     warnings=(f"{why}: the loop starts from the direct candidate (tf0 = {ws.tf:.6g})",) + passes)


def _unreachable(loop: LoopResult, tf0_given: float, tf0_last: float, doublings: int) -> str:
    nan = [a.message for a in loop.attempts if a.message.startswith("non-finite")]
    return (f"solver.tf0: no solution at {tf0_given:g} nor after {doublings} doublings up to {tf0_last:g}: "
            f"the target may be unreachable with these bounds, or the warm start too far off; check final "
            f"and bounds, or try another solver.R or linear_model"
            + (f"; the last solve produced a {nan[-1]}" if nan else ""))


def _loops(problem, system, ws, setup: _Setup):
    """The loop, with the fast strategy's hand-off; on sign() problems the fast strategy
    first runs it on a softer smoothing (``fast_kappa_scale``), and again on eq. 32's κ
    when that pass ends without an accepted hand-off.
    Returns (LoopResult, the accepted hand-off or None, notes)."""
    opts = setup.opts
    with_handoff = opts.finish and opts.strategy == "fast"
    soft = with_handoff and system.kappa.size > 0
    scale = opts.tuning.loop.fast_kappa_scale
    loop, handed = _run_loop(problem, system, ws, setup, scale if soft else 1.0)
    if soft and handed is None and loop.status != Status.INTERRUPTED:
        first = loop
        loop, handed = _run_loop(problem, system, ws, setup, 1.0)
        return loop.after(first), handed, (f"fast strategy: the loop on κ·{scale:g} ended without a finish "
                                           f"({first.message}); ran it again on eq. 32's κ",)
    if soft and handed is not None:
        loop = replace(loop, message=loop.message + f"; loop on κ·{scale:g}, the finish on the true sign()")
    return loop, handed, ()


def _run_loop(problem, system, ws, setup: _Setup, kappa_scale: float):
    """One run of the Fig. 1 loop; returns (LoopResult, the accepted hand-off or None)."""
    opts = setup.opts
    run = Fig1Loop(problem, system, ws, opts=opts, kappa_scale=kappa_scale, on_attempt=setup.events)
    stop = partial(_direct_far_below, problem, setup.job, tuning=opts.tuning)
    handoff = (HandOff(problem, system, opts.tuning, setup.compare, stop=stop)
               if opts.finish and opts.strategy == "fast" else None)
    early = opts.tuning.handoff.early_step_seconds
    try:
        last = time.perf_counter()
        for acc in run:
            if handoff is not None and (why := stop(acc)):
                return yielded(run.result, acc, why), None
            # from the first failure on; before it too where a loop step took longer than
            # a finish attempt takes (large systems: each BVP solve costs seconds)
            slow = time.perf_counter() - last >= early
            if handoff is not None and (acc.level > 0 or slow):
                handed = handoff.offer(acc, slow)
                if handed is not None:
                    return handed_off(run.result, acc), handed
            last = time.perf_counter()
    except Yielded as y:                         # the hand-off's finish stopped midway
        return yielded(run.result, y.at, y.reason), None
    except KeyboardInterrupt:
        run.interrupted()
    return run.result, None


class Yielded(BaseException):
    """Raised by the hand-off's flow (``Flow.poll``) when its stop test says the structure
    being finished cannot matter any more.  A BaseException, so that it passes the
    finish's handlers of failed structures and reaches :func:`_run_loop`."""

    def __init__(self, at: Accepted, reason: str):
        super().__init__(reason)
        self.at, self.reason = at, reason


def _direct_far_below(problem: Problem, job, acc: Accepted, tuning: Tuning) -> str:
    """Why the loop stops at ``acc``, or ''.  It stops once the direct job's child has
    evaluated its candidate (looked at without waiting), that candidate is a verified
    extremal (it reaches the target and meets the necessary conditions), and the loop's tf
    is more than ``handoff.yield_margin`` above it.  The fast strategy's loop ends at the
    first structure the hand-off accepts, and the hand-off finishes a structure near the
    loop's tf (at most ``handoff.tf_cap`` above it): that candidate would lose to the direct
    one, and finishing it is what the loop's last steps cost.  Not on sign() problems,
    whose eq. 32 comparison is the loop candidate's."""
    margin = tuning.handoff.yield_margin
    if job is None or problem.uses_sign or margin is None:
        return ""
    tf = acc.solution.tf
    if job.arrived(EVALUATION_AHEAD):
        d = job.follow_up(EVALUATION_AHEAD)
    else:
        d = _early_evaluation(problem, job, tf, margin, tuning)
    if d is None or not d.proven or not tf > d.tf * (1 + margin):
        return ""
    return (f"its tf is {100 * (tf / d.tf - 1):.0f}% above the direct candidate's verified extremal at tf = "
            f"{d.tf:.6g} (more than handoff.yield_margin = {margin:g})")


def _early_evaluation(problem: Problem, job, tf: float, margin: float, tuning: Tuning):
    """The direct candidate evaluated here, from the job's preview (its solution before the
    rollouts), while the child runs the rollouts: once, and only where the preview's tf is
    more than ``margin`` below the loop's ``tf`` (the loop is heading for another extremal,
    and its candidate would lose to a verified direct one); the Candidate or None.  Kept
    on the job (``early``) for :meth:`Context.direct_ahead`, which takes it when the
    rollouts found nothing lower.  The child evaluates its final solution too; this saves
    waiting for the rollouts and that evaluation one after the other."""
    early = getattr(job, "early", False)
    if early is False:                  # not a DirectJob (a test's stand-in)
        return None
    if early is not None:
        return early[1]
    d0 = job.preview()
    if d0 is None or not d0.ok or not tf > d0.tf * (1 + margin):
        return None
    seeds = []
    try:
        seeds, _ = direct_seeds(problem, d0, tuning)
        cand = first_accepted(problem, seeds, Flow(problem, tuning.roundoff), tuning) if seeds else None
    except Exception:                   # as in the child (its follow-up's failure): no candidate
        cand = None
    job.early = (d0, cand, seeds[0] if seeds else None)
    return cand


class HandOff:
    """The fast strategy's test of a loop solution: is its structure accepted?

    A structure read from the loop (and the structure with the short arcs that the
    control's bumps announce).  A loop step that took ``handoff.early_step_seconds`` or
    more offers its solution before the first failure too, and for a linear
    time-invariant problem its structure is then read whatever the control's time inside
    its bounds: the minimum-energy control −½R⁻¹Bᵀp has the form of the time-optimal
    switching function Bᵀ exp(−Aᵀt) p₀, so its sign changes place the switches before it
    saturates, and the exact finish (toc_cli.finish.exact_linear) takes it from there.
    A structure is evaluated again only once the loop's tf has dropped by
    ``handoff.retry`` since its last try: a structure that fails from a loop solution
    far above the optimum (the finish's Newton stalls) often finishes from a closer one.
    A bumped try does not block the same structure read later.
    ``stop(acc)`` (a reason or ''; e.g. :func:`_direct_far_below`) is tested before every
    integration of a finish from ``acc``: a reason ends the finish with :class:`Yielded`.
    """

    def __init__(self, problem: Problem, system: PMPSystem, tuning: Tuning, compare: bool = True,
                 stop=None):
        self.problem, self.system, self.tuning, self.compare = problem, system, tuning, compare
        self.stop = stop
        self.kappa = system.kappa.copy()         # eq. 32's κ (the loop may run on a softer one)
        self.tried: dict = {}                    # structure -> the loop's tf when last tried
        self.bumped: dict = {}                   # likewise, the bumped structures
        self.flow: Flow | None = None            # compiled at the first evaluation
        self._linear = tuning.exact.enabled and linear_system(problem) is not None

    def offer(self, acc: Accepted, slow: bool = False) -> Candidate | None:
        """The accepted candidate from this loop solution (``slow``: its step took at least
        ``handoff.early_step_seconds``), or None."""
        p, best, tn = self.problem, acc.solution, self.tuning
        t, u = sampled_control(acc.system, best, tn.structure.samples)
        max_interior = 1.0 if slow and self._linear else tn.handoff.max_interior
        guess, _ = read_structure(p, (t, u), best.tf, max_interior=max_interior, tune=tn.structure)
        if guess is None:
            return None
        for seed, bump in ((guess, False), (with_bumps(p, t, u, guess, tn.structure), True)):
            if seed is None or not self._fresh(seed, bump, best.tf):
                continue
            if self.flow is None:
                self.flow = Flow(p, tn.roundoff)
            h = tn.handoff
            policy = Policy(slsqp=False, max_newton=h.max_newton, tf_cap=h.tf_cap,
                            restore_miss=h.restore_miss,
                            loop_tf=best.tf, comparison=self.kappa if self.compare else None)
            self.flow.poll = None if self.stop is None else partial(self._poll, acc)
            try:
                cand = evaluate(p, seed, policy, source="loop", flow=self.flow, tuning=tn)
            finally:
                self.flow.poll = None
            if cand.accepted:
                return cand
        return None

    def _poll(self, acc: Accepted) -> None:
        if why := self.stop(acc):
            raise Yielded(acc, why)

    def _fresh(self, seed, bump: bool, tf: float) -> bool:
        key = tuple(tuple(v) for v in seed.values)
        last = self.tried.get(key, np.inf)
        if bump:
            last = min(last, self.bumped.get(key, np.inf))
        if tf > last * (1 - self.tuning.handoff.retry):
            return False
        (self.bumped if bump else self.tried)[key] = tf
        return True


# ---- the direct candidate -------------------------------------------------------------------


def _direct_possible(opts: SolveOptions) -> bool:
    """The direct candidate runs: fast strategy with the finish, ``direct`` on, casadi installed."""
    import importlib.util

    return bool(opts.direct and opts.finish and opts.strategy == "fast"
                and importlib.util.find_spec("casadi") is not None)


def _start_direct(problem: Problem, vplus: dict, ws, opts: SolveOptions):
    """The direct collocation solve (toc_cli.candidates.direct) in a child process on the other core,
    or None when it does not run (:func:`_direct_possible`)."""
    if not _direct_possible(opts):
        return None
    from ..candidates.direct import DirectSolution, solve_direct

    # eq. 32's κ, softened as in the fast loop's first pass: the direct solution only has
    # to reveal the switching structure, and the finish uses the true sign()
    soft = opts.tuning.loop.fast_kappa_scale
    kappa = {a: soft * problem.sign_k * vplus[a] for a in sign_arguments(problem)}
    tn = opts.tuning
    # the child's follow-ups (strategies.COMPARISON_AHEAD, EVALUATION_AHEAD): the eq. 32
    # comparison (sign() problems only), then the evaluation of the direct candidate's readings
    compare = _no_comparison
    if problem.uses_sign:
        full = [problem.sign_k * vplus[a] for a in sign_arguments(problem)]
        compare = partial(_direct_comparison, problem, full, tn)
    return DirectJob(solve_direct, problem, kappa, ws, tn.direct, failed=DirectSolution.failed,
                     timeout=tn.direct.max_seconds + tn.direct.follow_up_seconds,
                     then=(compare, partial(_direct_evaluation, problem, tn)),
                     then_failed=(lambda reason: (SmoothedComparison.failed(reason), ()), lambda reason: None),
                     preview=True)


class DirectJob(Background):
    """The direct candidate's job: its value is the lowest-tf solution (after the rollouts),
    its preview the one before them, and ``early`` (preview, its evaluated Candidate or
    None, its first reading or None) once the parent has evaluated the preview itself
    (:func:`_direct_far_below`)."""

    early: tuple | None = None


def _no_comparison(d):
    return SmoothedComparison.failed("no sign() in the dynamics"), ()


def _direct_evaluation(problem: Problem, tn: Tuning, d) -> Candidate | None:
    """(In the direct job's child, after the comparison.)  The direct candidate's readings
    evaluated as the 'direct candidate' strategy evaluates them (strategies.first_accepted),
    so that the parent finds the candidate done when it gets there; None without a reading."""
    seeds, _ = direct_seeds(problem, d, tn)
    if not seeds:
        return None
    return first_accepted(problem, seeds, Flow(problem, tn.roundoff), tn)


def _direct_comparison(problem: Problem, kappa: list, tn: Tuning, d):
    """(In the direct job's child, after its solve.)  The eq. 32 comparison finished from the
    direct candidate's first structure, on eq. 32's own κ (``kappa``): the direct candidate
    solves a smoothed model, so its structure is the comparison's.  Returns
    (SmoothedComparison, that structure's arc values)."""
    seeds, why = direct_seeds(problem, d, tn)
    if not seeds:
        return SmoothedComparison.failed(why), ()
    sm = finish_smoothed(problem, kappa, seeds[0], tn)
    return sm, tuple(tuple(float(v) for v in vals) for vals in seeds[0].values)


# ---- the loop's control ---------------------------------------------------------------------


def loop_control(outcome: SolveOutcome):
    """The loop's saturated control as a function of physical time."""
    return _loop_u(outcome.system, outcome.loop.best)


def _loop_u(system: PMPSystem, b):
    """u(t) of the loop's solution ``b`` (eq. 19), one time at a time."""
    answer = LoopAnswer(system, b)

    def u(t):
        return answer.controls(np.array([t]))[:, 0]

    return u


def _loop_replay(ctx: Context, tuning: Tuning):
    """The replay of the loop's control on the original dynamics, on the verify grid and its mesh."""
    b = ctx.loop.best
    grid = sorted_union(np.linspace(0.0, b.tf, tuning.verify.grid_points), b.t)
    return replay_tabulated(ctx.problem, _loop_u(ctx.system, b), b.tf, grid=grid, tune=tuning.verify)


def loop_switch_times(problem: Problem, system: PMPSystem, loop: LoopResult, tuning: Tuning) -> dict:
    """Approximate switch times of the loop's control (midpoint crossings)."""
    t, u = sampled_control(system, loop.best, tuning.structure.samples)
    out = {}
    for i, c in enumerate(problem.controls):
        lo, hi = problem.bounds[i]
        up = u[i] > (lo + hi) / 2
        out[c] = [float(t[j]) for j in np.flatnonzero(up[1:] != up[:-1])]
    return out
