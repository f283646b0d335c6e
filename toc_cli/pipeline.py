"""The solve, stage by stage: prepare → loop → evaluate → search → result.

* prepare (toc_cli.prepare): the warm start at tf0 (eqs 13–16), doubled while
  the TPBVP has no solution there, or the direct candidate's where the linear
  model is not controllable; the PMP system (toc_cli.pmp); the direct
  candidate (toc_cli.direct) starts on the other core;
* loop (toc_cli.loop): the Fig. 1 iteration, which yields its accepted
  solutions; with the fast strategy each one (from the first failure on) is
  offered to the :class:`HandOff`, which reads its switching structure and
  evaluates it: an accepted candidate ends the loop;
* evaluate (toc_cli.evaluate): finish → replay → necessary conditions →
  accept, the one rule for every candidate;
* search: the direct candidate's structure, and with ``--multistart K`` more
  seeded structures (toc_cli.multistart), through the same ``evaluate``; the
  lowest accepted tf wins;
* result (toc_cli.result): the :class:`~toc_cli.result.Final` answer, or the
  loop's own control when no candidate was accepted.

Data flows one way: no stage calls back into the one above it.
"""

from __future__ import annotations

import time
from dataclasses import replace
from functools import partial

import numpy as np

from .deadline import TimeLimit, time_limit
from .errors import SolveError
from .evaluate import Candidate, Policy, evaluate
from .flow import Flow
from .loop import Accepted, Fig1Loop, LoopResult, sampled_control
from .necessary import NecessaryConditions
from .pmp import PMPSystem, derive, is_affine_in_u, linearize, sign_arguments
from .prepare import (check_initial, check_warm, controllable, direct_warm_start, dynamics_funcs, sign_vplus,
                      warm_start)
from .problem import Problem
from .result import CandidateRow, Final, FinishStatus, SolveOutcome, Status
from .settings import SolveOptions, Tuning
from .smoothed import SmoothedComparison, finish_smoothed
from .singular import constant_singular_values
from .structure import (interior_controls, non_unique_seeds, read_structure, with_bumps, with_short_end_arcs,
                        with_singular_middles)
from .verify import replay_tabulated

__all__ = ["solve_problem", "sign_vplus", "warm_start", "loop_control", "HandOff"]


def solve_problem(problem: Problem, options: SolveOptions | None = None, *, on_attempt=None,
                  **fields) -> SolveOutcome:
    """Solve one problem (see the module doc); ``fields`` override those of ``options``.

    ``strategy``: ``paper`` runs the verbatim Fig. 1 loop to δ <= α, then the
    finish, and nothing else; ``fast`` grows the step after successes, hands
    over to the finish as soon as a loop solution's structure is accepted, and
    evaluates the direct candidate (toc_cli.direct) beside the loop.  Without
    the finish, ``fast`` only grows the step.
    """
    opts = replace(options or SolveOptions(), **fields)
    t0 = time.perf_counter()
    limit, key = ((opts.time_limit, "--time-limit") if opts.time_limit is not None
                  else (problem.solver.time_limit, "solver.time_limit"))
    with time_limit(limit) as deadline:
        try:
            out, handed, direct_job = _prepare_and_loop(problem, opts, on_attempt)
            out.notify = on_attempt
        except TimeLimit:
            raise SolveError(f"{key}: the time limit of {limit:g} s was reached before the first feasible "
                             f"solution; raise it, or simplify the problem", status="timeout") from None
        loop = out.loop
        try:
            if loop.status != Status.INTERRUPTED:
                deferred = None               # the loop's structure, when it needs the singular shooting
                if loop.best is not None:
                    out.final, deferred = _answer(out, opts, handed, direct_job)
                out.final = _with_direct(out, opts, direct_job)
                direct_job = None
                if deferred is not None:
                    out.final = _deferred_singular(out, opts, deferred)
                if opts.multistart > 1 and out.final is not None and out.final.bb is not None:
                    out.final = global_search(out, opts)
        except KeyboardInterrupt:
            # keep what the loop found (and a finished answer, if there is one)
            loop.status = Status.INTERRUPTED
            loop.message = "interrupted after the loop; the result is the best verified so far"
        finally:
            if direct_job is not None:
                direct_job.cancel()
    if out.final is not None and out.final.replay is None:   # the loop's control, replay deferred
        out.final = replace(out.final, replay=_loop_replay(out, opts.tuning))
    _conclude(out)
    if deadline.expired:
        out.status = Status.TIMEOUT
        out.message = (f"{key}: the time limit of {limit:g} s was reached; the result is the best "
                       f"found so far" + (f" ({out.message})" if out.message else ""))
    out.seconds = time.perf_counter() - t0
    return out


def _conclude(out: SolveOutcome) -> None:
    """The status and message the user gets (see :class:`~toc_cli.result.Status`)."""
    loop, fin = out.loop, out.final
    notes = [loop.message] if loop.message else []
    if fin is not None and loop.best is None and loop.message:
        notes = [f"the seed loop found no solution ({loop.message}); the answer is the {fin.source} candidate's"]
    if loop.status == Status.INTERRUPTED:
        out.status, out.message = Status.INTERRUPTED, loop.message
        return
    if fin is None:
        out.status, out.message = Status.FAILED, loop.message
        return
    notes += _disagreements(fin)
    if fin.proven:
        out.status = Status.CONVERGED
    else:
        out.status = Status.UNVERIFIED
        if not fin.verified:
            why = f"the answer's control misses the target by {fin.replay.terminal_miss:.1e} in the replay"
        elif not fin.necessary.checked:
            why = (f"the necessary conditions could not be checked ({fin.finish}"
                   f"{': ' + fin.finish_reason if fin.finish_reason else ''})")
        else:
            why = "the answer does not satisfy the necessary conditions" + _refutation(out.problem, fin.necessary)
        notes.insert(0, f"unverified: {why}")
    out.message = "; ".join(notes)


def _refutation(problem: Problem, nec) -> str:
    """Which necessary conditions fail (toc_cli.necessary), for the message; with dynamics
    nonlinear in u, the hint that H's minimum may lie inside the bounds."""
    out = list(nec.failures)
    if nec.wrong_minimizer_fraction > 0 and not is_affine_in_u(problem):
        out[0] += (" (f is nonlinear in u, so H can have its minimum inside the bounds: the optimum may "
                   "have arcs off the bounds, and this bang-bang control is an upper bound)")
    return f": {'; '.join(out)}" if out else ""


def _disagreements(fin: Final) -> list[str]:
    """A note for every accepted candidate that ended more than 1e-6 (relative) away from
    the answer: another extremal, which the user should know about."""
    names = {"loop": "the seed loop's structure", "finish": "the seed loop's structure",
             "direct": "the direct candidate's structure"}
    out = []
    for c in fin.candidates:
        if c.accepted and abs(c.tf - fin.tf) > 1e-6 * max(1.0, fin.tf):
            out.append(f"{names.get(c.source, c.source)} finishes at {c.tf:.8g}, the answer "
                       f"({names.get(fin.source, fin.source)}) at {fin.tf:.8g}")
    return out


# ---- prepare and loop ------------------------------------------------------------------------


def _prepare_and_loop(problem: Problem, opts: SolveOptions, on_attempt):
    """Warm start, PMP system and loop (see :func:`_doubling_loops`); the direct candidate
    starts on the other core beside the loop.  Where the linear model cannot give a warm
    start (uncontrollable, or its Riccati solution fails), or the loop finds no solution
    from it, the loop starts from the direct candidate instead.
    Returns (SolveOutcome without final, the hand-off's Candidate or None, the direct job or None)."""
    tune = opts.tuning.loop
    funcs = dynamics_funcs(problem)
    check_initial(problem, funcs)
    lm = linearize(problem)
    ok, rank = controllable(*lm, opts.tuning.direct.kalman_rtol)
    why = "" if ok else (f"the linear model at the midpoint is not controllable (Kalman rank {rank} < "
                         f"{problem.n})")
    failure = None                                      # the linear warm start's SolveError
    try:
        ws, lm, notes = warm_start(problem, lm, tune)
        check_warm(problem, ws, funcs)
    except SolveError as exc:
        if why or not _direct_possible(opts):
            raise
        ws, notes, why, failure = None, [], str(exc), exc
    vplus = sign_vplus(problem, ws) if ws is not None else {a: 1.0 for a in sign_arguments(problem)}
    job = _start_direct(problem, vplus, ws, opts)
    compare = _own_comparison(problem, job)
    try:
        if why and job is not None:
            run = _from_direct(problem, vplus, lm, job, opts, on_attempt, why, failure=failure, compare=compare)
        else:
            notes += [f"{why}; no direct candidate to start from (casadi missing, or --strategy paper)"] if why else []
            run = _doubling_loops(problem, ws, lm, vplus, opts, on_attempt, funcs, notes, compare)
            if run[0].best is None and run[0].status != Status.INTERRUPTED and job is not None:
                run = _from_direct(problem, vplus, lm, job, opts, on_attempt,
                                   f"the loop found no solution from the linear warm start ({run[0].message})",
                                   earlier=run, compare=compare)
    except BaseException:
        if job is not None:
            job.cancel()
        raise
    return run[-1], run[1], job


def _doubling_loops(problem, ws, lm, vplus, opts: SolveOptions, on_attempt, funcs, notes, compare=True):
    """PMP system and loop from the linear warm start at tf0, doubling tf0 while the TPBVP
    has no solution there.  Returns (LoopResult, hand-off Candidate or None, SolveOutcome)."""
    tune = opts.tuning.loop
    earlier: list = []                                  # BVP attempts at tf0 values that failed
    growth: list[str] = []
    tf0_given = problem.solver.tf0
    for k in range(tune.max_tf0_doublings + 1):
        if k > 0:
            ws, lm, notes = warm_start(problem, lm, tune)
            check_warm(problem, ws, funcs)
            vplus = sign_vplus(problem, ws)
        system = derive(problem, vplus=vplus, linear_model=lm)
        loop, handed = _loops(problem, system, ws, opts, on_attempt, notes, compare)
        if loop.best is not None or loop.status == Status.INTERRUPTED or k == tune.max_tf0_doublings:
            break
        # no solution at tf0 itself: the target may not be reachable that fast
        tf0 = problem.solver.tf0
        growth.append(f"no solution at solver.tf0 = {tf0:g}; doubled it to {2 * tf0:g}")
        earlier += loop.attempts
        problem = replace(problem, solver=replace(problem.solver, tf0=2 * tf0))
    if earlier:
        loop.attempts = earlier + loop.attempts
        if loop.best is None and loop.status != Status.INTERRUPTED:
            loop.message = _unreachable(loop, tf0_given, problem.solver.tf0, tune.max_tf0_doublings)
    out = SolveOutcome(problem=problem, system=system, warm=ws, linear_model=lm, loop=loop,
                       seconds=0.0, warnings=growth + notes)
    return loop, handed, out


def _from_direct(problem, vplus, lm, job, opts: SolveOptions, on_attempt, why: str, earlier=None,
                 failure: SolveError | None = None, compare: bool = True):
    """The loop from the direct candidate's trajectory and costates (``why``: the reason).
    Without a direct solution: the earlier run when there is one, else a SolveError (the
    linear warm start's own ``failure`` when that was the reason)."""
    d = job.result()
    system = derive(problem, vplus=vplus, linear_model=lm)
    if not d.ok:
        if earlier is not None:
            earlier[-1].warnings.append(f"{why}; the direct candidate failed too ({d.reason})")
            return earlier
        if failure is not None:
            raise SolveError(f"{failure}; the direct candidate found no solution either ({d.reason})")
        raise SolveError(f"final: the target may be unreachable: {why}, and the direct transcription found "
                         f"no solution ({d.reason}); check final and bounds, or give linear_model")
    ws = direct_warm_start(problem, system, d, opts.tuning.direct)
    problem = replace(problem, solver=replace(problem.solver, tf0=ws.tf))
    notes = [f"{why}: the loop starts from the direct candidate (tf0 = {ws.tf:.6g})"]
    loop, handed = _loops(problem, system, ws, opts, on_attempt, notes, compare)
    if loop.best is None and failure is not None and loop.status != Status.INTERRUPTED:
        # the linear warm start's own failure comes first: it names the YAML key at fault
        loop.message = f"{failure}; from the direct candidate's warm start (tf0 = {ws.tf:.6g}) {loop.message}"
    if earlier is not None:
        loop.attempts = earlier[0].attempts + loop.attempts
    out = SolveOutcome(problem=problem, system=system, warm=ws, linear_model=lm, loop=loop, seconds=0.0,
                       warnings=notes, warm_start_source="direct candidate")
    return loop, handed, out


def _unreachable(loop: LoopResult, tf0_given: float, tf0_last: float, doublings: int) -> str:
    nan = [a.message for a in loop.attempts if a.message.startswith("non-finite")]
    return (f"solver.tf0: no solution at {tf0_given:g} nor after {doublings} doublings up to {tf0_last:g}: "
            f"the target may be unreachable with these bounds, or the warm start too far off; check final "
            f"and bounds, or try another solver.R or linear_model"
            + (f"; the last solve produced a {nan[-1]}" if nan else ""))


def _loops(problem, system, ws, opts: SolveOptions, on_attempt, notes: list, compare: bool = True):
    """The loop, with the fast strategy's hand-off; on sign() problems the fast strategy
    first runs it on a softer smoothing (``fast_kappa_scale``), and again on eq. 32's κ
    when that pass ends without an accepted hand-off."""
    tuning = opts.tuning
    with_handoff = opts.finish and opts.strategy == "fast"
    soft = with_handoff and system.kappa.size > 0
    scale = tuning.loop.fast_kappa_scale
    loop, handed = _run_loop(problem, system, ws, opts, on_attempt, with_handoff, scale if soft else 1.0, compare)
    if soft and handed is None and loop.status != Status.INTERRUPTED:
        first = loop
        loop, handed = _run_loop(problem, system, ws, opts, on_attempt, with_handoff, 1.0, compare)
        loop.attempts = first.attempts + loop.attempts
        notes.append(f"fast strategy: the loop on κ·{scale:g} ended without a finish "
                     f"({first.message}); ran it again on eq. 32's κ")
    elif soft and handed is not None:
        loop.message += f"; loop on κ·{scale:g}, the finish on the true sign()"
    return loop, handed


def _run_loop(problem, system, ws, opts: SolveOptions, on_attempt, with_handoff: bool, kappa_scale: float,
              compare: bool = True):
    """One run of the Fig. 1 loop; returns (LoopResult, the accepted hand-off or None).
    ``compare``: the hand-off starts the eq. 32 comparison itself."""
    run = Fig1Loop(problem, system, ws, strategy=opts.strategy, kappa_scale=kappa_scale,
                   on_attempt=on_attempt, tune=opts.tuning.loop)
    handoff = HandOff(problem, system, opts.tuning, compare) if with_handoff else None
    handed = None
    try:
        for acc in run:
            if handoff is not None and acc.level > 0:
                handed = handoff.offer(acc)
                if handed is not None:
                    run.hand_off(acc)
                    break
    except KeyboardInterrupt:
        run.interrupted()
        handed = None
    return run.result, handed


class HandOff:
    """The fast strategy's test of a loop solution: is its structure accepted?

    A structure read from the loop (and the structure with the short arcs that the
    control's bumps announce) is evaluated again only once the loop's tf has dropped by
    ``handoff.retry`` since its last try: a structure that fails from a loop solution
    far above the optimum (the finish's Newton stalls) often finishes from a closer one.
    A bumped try does not block the same structure read later.
    """

    def __init__(self, problem: Problem, system: PMPSystem, tuning: Tuning, compare: bool = True):
        self.problem, self.system, self.tuning, self.compare = problem, system, tuning, compare
        self.kappa = system.kappa.copy()         # eq. 32's κ (the loop may run on a softer one)
        self.tried: dict = {}                    # structure -> the loop's tf when last tried
        self.bumped: dict = {}                   # likewise, the bumped structures
        self.flow: Flow | None = None            # compiled at the first evaluation

    def offer(self, acc: Accepted) -> Candidate | None:
        """The accepted candidate from this loop solution, or None."""
        p, best, tn = self.problem, acc.solution, self.tuning
        t, u = sampled_control(acc.system, best, tn.structure.samples)
        guess, _ = read_structure(p, t, u, best.tf, max_interior=tn.handoff.max_interior, tune=tn.structure)
        if guess is None:
            return None
        for seed, bump in ((guess, False), (with_bumps(p, t, u, guess, tn.structure), True)):
            if seed is None or not self._fresh(seed, bump, best.tf):
                continue
            if self.flow is None:
                self.flow = Flow(p)
            h = tn.handoff
            policy = Policy(slsqp=False, max_newton=h.max_newton, tf_cap=h.tf_cap, restore_miss=h.restore_miss,
                            loop_tf=best.tf, comparison=self.kappa if self.compare else None)
            cand = evaluate(p, seed, policy, source="loop", flow=self.flow, tuning=tn)
            if cand.accepted:
                return cand
        return None

    def _fresh(self, seed, bump: bool, tf: float) -> bool:
        key = tuple(tuple(v) for v in seed.values)
        last = self.tried.get(key, np.inf)
        if bump:
            last = min(last, self.bumped.get(key, np.inf))
        if tf > last * (1 - self.tuning.handoff.retry):
            return False
        (self.bumped if bump else self.tried)[key] = tf
        return True


# ---- the answer ------------------------------------------------------------------------------


def _answer(out: SolveOutcome, opts: SolveOptions, handed: Candidate | None, direct_job=None):
    """The hand-off's candidate, else the final finish of the loop's solution, else the loop's control.
    ``direct_job``: the direct candidate's, whose child may carry the eq. 32 comparison.
    Returns (Final, the loop's sampled control when its varying-singular-arc shooting is
    deferred until after the direct candidate, see :func:`_deferred_singular`; else None):
    with a direct job it is deferred, without one it runs here."""
    t0 = time.perf_counter()
    p, b, tn = out.problem, out.loop.best, opts.tuning
    if not (opts.finish and out.loop.status == Status.CONVERGED):
        return _loop_answer(out, FinishStatus.OFF, "", None, t0, tn), None
    cand, guess = handed, None
    if cand is None:
        samples = sampled_control(out.system, b, tn.structure.samples)
        guess, why = read_structure(p, *samples, b.tf, tune=tn.structure)
        singular = constant_singular_values(p, interior_controls(p, *samples, b.tf, tn.structure)) if guess is None \
            else {}
        if singular:
            guess, why = read_structure(p, *samples, b.tf, tune=tn.structure, singular=singular)
        if guess is None:
            cand = _non_unique_finish(out, samples, tn)
            if cand is None:
                rows: list = []
                defer = direct_job is not None
                sing = None if defer else _loop_singular(out, samples, tn, rows)
                if sing is not None:
                    return sing, None
                # (when deferred, the loop's control is replayed only if it stays the answer)
                fallback = _loop_answer(out, FinishStatus.FALLBACK, why + _singular_note(p, samples, b.tf, tn),
                                        None, t0, tn, replayed=not defer)
                return (replace(fallback, candidates=rows) if rows else fallback), (samples if defer else None)
        else:
            own = _own_comparison(p, direct_job)
            policy = Policy(without_guard=True, loop_tf=b.tf, comparison=out.system.kappa if own else None)
            cand = evaluate(p, guess, policy, source="loop", flow=out.compiled_flow(), tuning=tn)
    smoothed = _comparison(out, cand, guess, tn, direct_job)
    rows = [CandidateRow.of(cand)]
    out.tell(rows[-1])
    if not cand.accepted and not _feasible_and_faster(cand, b.tf, tn):
        return replace(_loop_answer(out, FinishStatus.FALLBACK, cand.reason, smoothed, t0, tn), candidates=rows), None
    # accepted, or a finished control that reaches the target faster than the loop's own
    # but fails the necessary conditions: the better feasible answer, reported unverified
    return _final_of(cand, p, "finish", rows, smoothed, seconds=time.perf_counter() - t0), None


def _deferred_singular(out: SolveOutcome, opts: SolveOptions, samples) -> Final:
    """The varying-singular-arc shooting of the loop's structure (:func:`_loop_singular`),
    after the direct candidate: it integrates the state–costate flow through the singular
    laws and may take its whole budget (``singular_finish.SHOOT_MAX_SECONDS``), so it runs
    only when the direct candidate left no proven answer.  A proven answer is a verified
    extremal (its switching functions were checked, singular stretches included), and
    the loop's control off its bounds is then read as the minimum-energy smoothing of
    that answer's arcs, not as singular arcs; the candidate row says so."""
    fin, tn = out.final, opts.tuning            # (never None: at least the loop's own control)
    rows = list(fin.candidates)
    if fin.proven:
        rows.append(CandidateRow.not_evaluated(
            "loop (singular arcs)", out.loop.best.tf, 0.0,
            f"not shot: the {fin.source} candidate's answer is verified and meets the necessary conditions"))
        out.tell(rows[-1])
        return replace(fin, candidates=rows)
    sing = _loop_singular(out, samples, tn, rows)
    if sing is not None and _beats(sing.tf, fin, tn):
        return replace(sing, candidates=rows, smoothed=fin.smoothed)
    return replace(fin, candidates=rows)


def _feasible_and_faster(cand: Candidate, loop_tf: float, tn: Tuning) -> bool:
    """A finished bang-bang control that replays to the target in less than the loop's tf
    (its necessary conditions may fail: it is still the best feasible control found)."""
    return (cand.structure is not None and cand.replay is not None and cand.replay.verified(tn.verify)
            and cand.necessary.checked and cand.tf < loop_tf)


def _comparison(out: SolveOutcome, cand: Candidate, guess, tuning: Tuning, direct_job=None):
    """The eq. 32 comparison (sign() problems): the direct job's, when its child finished the
    same structure on the same κ; else from the candidate's job when it started one; else
    from its finished control (or the seed) here."""
    if not out.problem.uses_sign:
        return None
    if direct_job is not None and cand.structure is not None:
        sm, values = direct_job.follow_up()
        if (sm is not None and sm.finish == "ok" and np.array_equal(sm.kappa, out.system.kappa)
                and _same_arcs(values, cand.structure.values)):
            if cand.comparison is not None:
                cand.comparison.cancel()
            return sm
    if cand.comparison is not None:
        return cand.comparison.result()
    start = cand.structure if cand.structure is not None else (cand.seed or guess)
    return finish_smoothed(out.problem, out.system.kappa, start, tuning)


def _loop_answer(out: SolveOutcome, finish: FinishStatus, reason: str, smoothed, t0: float,
                 tuning: Tuning, replayed: bool = True) -> Final:
    """The loop's own (smooth) control as the answer, replayed on the original dynamics
    (``replayed=False``: not yet, its replay is None)."""
    b = out.loop.best
    rep = _loop_replay(out, tuning) if replayed else None
    return Final(tf=float(b.tf), source="loop", finish=finish, finish_reason=reason, bb=None, replay=rep,
                 necessary=NecessaryConditions.unchecked(""), switch_times=loop_switch_times(out, tuning),
                 seconds=time.perf_counter() - t0, smoothed=smoothed)


def _loop_replay(out: SolveOutcome, tuning: Tuning):
    """The replay of the loop's control on the original dynamics, on the verify grid and its mesh."""
    b = out.loop.best
    grid = np.union1d(np.linspace(0.0, b.tf, tuning.verify.grid_points), b.t)
    return replay_tabulated(out.problem, loop_control(out), b.tf, grid=grid, tune=tuning.verify)


# ---- the direct candidate -------------------------------------------------------------------


def _direct_possible(opts: SolveOptions) -> bool:
    """The direct candidate runs: fast strategy with the finish, ``direct`` on, casadi installed."""
    import importlib.util

    return bool(opts.direct and opts.finish and opts.strategy == "fast"
                and importlib.util.find_spec("casadi") is not None)


def _start_direct(problem: Problem, vplus: dict, ws, opts: SolveOptions):
    """The direct collocation solve (toc_cli.direct) in a child process on the other core,
    or None when it does not run (:func:`_direct_possible`)."""
    if not _direct_possible(opts):
        return None
    from .background import Background
    from .direct import DirectSolution, solve_direct

    # eq. 32's κ, softened as in the fast loop's first pass: the direct solution only has
    # to reveal the switching structure, and the finish uses the true sign()
    soft = opts.tuning.loop.fast_kappa_scale
    kappa = {a: soft * problem.sign_k * vplus[a] for a in sign_arguments(problem)}
    tn = opts.tuning
    then = None
    if problem.uses_sign:
        full = [problem.sign_k * vplus[a] for a in sign_arguments(problem)]
        then = partial(_direct_comparison, problem, full, tn)
    return Background(solve_direct, problem, kappa, ws, tn.direct, failed=DirectSolution.failed,
                      timeout=tn.direct.max_seconds + tn.verify.background_timeout / 10, then=then,
                      then_failed=lambda reason: (SmoothedComparison.failed(reason), ()))


def _own_comparison(problem: Problem, direct_job) -> bool:
    """Whether an evaluation starts the eq. 32 comparison itself: not where the direct job's
    child follows its solve with it (sign() problems with a direct candidate)."""
    return direct_job is None or not problem.uses_sign


def _direct_comparison(problem: Problem, kappa: list, tn: Tuning, d):
    """(In the direct job's child, after its solve.)  The eq. 32 comparison finished from the
    direct candidate's first structure, on eq. 32's own κ (``kappa``): the direct candidate
    solves a smoothed model, so its structure is the comparison's.  Returns
    (SmoothedComparison, that structure's arc values)."""
    seeds, why = _direct_seeds(problem, d, tn)
    if not seeds:
        return SmoothedComparison.failed(why), ()
    sm = finish_smoothed(problem, kappa, seeds[0], tn)
    return sm, tuple(tuple(float(v) for v in vals) for vals in seeds[0].values)


def _same_arcs(a, b) -> bool:
    """The same arc values, control by control."""
    return len(a) == len(b) and all(len(x) == len(y) and np.all(np.asarray(x) == np.asarray(y)) for x, y in zip(a, b))


def _with_direct(out: SolveOutcome, opts: SolveOptions, job) -> Final | None:
    """Evaluate the direct candidate's structure; it becomes the answer when it is accepted
    and faster than the answer so far (or there is no proven answer)."""
    fin, p, tn = out.final, out.problem, opts.tuning
    if job is None:
        return fin
    d = job.result()
    rows = list(fin.candidates) if fin is not None else []
    seeds, why = _direct_seeds(p, d, tn)
    if seeds and fin is not None and fin.bb is not None and _same_structure(seeds[0], fin.bb, tn):
        rows.append(CandidateRow.not_evaluated("direct", d.tf, d.seconds,
                                               f"same structure as the answer ({fin.source}); not finished again"))
        out.tell(rows[-1])
        return replace(fin, candidates=rows)
    cand = _first_accepted(out, seeds, tn)
    if cand is not None and not cand.accepted:
        # a short singular arc read as a bang arc (see structure.with_singular_middles)
        inner = [j for j, v in enumerate(seeds[0].values) if len(v) > 2]    # controls with inner arcs
        middles = with_singular_middles(p, seeds[0], constant_singular_values(p, inner)) if inner else []
        alt = _first_accepted(out, middles, tn) if middles else None
        cand = alt if alt is not None and alt.accepted else cand
    if cand is not None:
        rows.append(CandidateRow.of(cand))
        out.tell(rows[-1])
    if cand is None or not cand.accepted:
        # singular arcs whose control varies (none of the seeds can follow them)
        sing = _varying_singular(out, d, tn, rows)
        if sing is not None and _beats(sing.tf, fin, tn):
            return sing
        if cand is None and sing is None:
            rows.append(CandidateRow.not_evaluated("direct", d.tf, d.seconds, why))
            out.tell(rows[-1])
        if cand is not None and _feasible_and_faster(cand, np.inf, tn) and (fin is None or not fin.verified):
            # no verified answer, but this finished control replays to the target: the best
            # feasible control found, reported unverified with the conditions that fail
            return _final_of(cand, p, "direct", rows, fin.smoothed if fin is not None else None)
        return replace(fin, candidates=rows) if fin is not None else None
    if not _beats(cand.tf, fin, tn):
        return replace(fin, candidates=rows)
    return _final_of(cand, p, "direct", rows, fin.smoothed if fin is not None else None)


def _final_of(cand: Candidate, p: Problem, source: str, rows: list, smoothed, seconds: float | None = None) -> Final:
    """A finished candidate as the answer (``seconds``: default the candidate's own)."""
    return Final(tf=float(cand.tf), source=source, finish=FinishStatus.OK, finish_reason="", bb=cand.structure,
                 replay=cand.replay, necessary=cand.necessary, switch_times=cand.structure.switch_times(p),
                 seconds=cand.seconds if seconds is None else seconds, smoothed=smoothed, candidates=rows)


def _beats(tf: float, fin: Final | None, tn: Tuning) -> bool:
    """An accepted candidate at ``tf`` replaces the answer ``fin``: there is none, it is not
    proven, or ``tf`` is lower by more than ``verify.improvement``."""
    return fin is None or not fin.proven or tf < fin.tf * (1 - tn.verify.improvement)


def _first_accepted(out: SolveOutcome, seeds: list, tn: Tuning) -> Candidate | None:
    """The first seed whose evaluation is accepted, else the last seed's evaluation (None
    without seeds).  The first seed is tried a second time feasible first: a coarse mesh's
    switch times may put a sensitive system off the shooting map's domain."""
    p, flow, cand = out.problem, out.compiled_flow(), None
    for k, seed in enumerate(seeds):
        cand = evaluate(p, seed, Policy(without_guard=True), source="direct", flow=flow, tuning=tn)
        if not cand.accepted and k == 0:
            second = evaluate(p, seed, Policy(feasible_first=True, without_guard=True), source="direct",
                              flow=flow, tuning=tn)
            cand = second if second.accepted else cand
        if cand.accepted:
            break
    return cand


def _varying_singular(out: SolveOutcome, d, tn: Tuning, rows: list) -> Final | None:
    """The direct candidate's structure with varying singular arcs (see
    :func:`_singular_final`), from its mesh control and its costate estimates."""
    if not d.ok or d.p is None:
        return None
    return _singular_final(out, d.piecewise(tn.structure.samples), d.tf, d.p[:, 0], "direct", tn, rows)


def _loop_singular(out: SolveOutcome, samples, tn: Tuning, rows: list) -> Final | None:
    """The loop's structure with varying singular arcs (see :func:`_singular_final`); its
    minimum-energy costate, scaled to the time-optimal H(0) = 1 + pᵀf = 0, starts the shooting."""
    p, b = out.problem, out.loop.best
    y0 = b.sol(np.array([0.0]))[:, 0]
    x0, p0 = y0[:p.n], y0[p.n:]
    h = float(p0 @ out.compiled_flow().f(x0, samples[1][:, 0], ()))
    if not (np.isfinite(h) and h < 0):
        return None
    return _singular_final(out, samples, b.tf, -p0 / h, "loop", tn, rows)


def _singular_final(out: SolveOutcome, mesh, tf: float, p0, source: str, tn: Tuning, rows: list) -> Final | None:
    """A sampled control's structure with singular arcs whose control varies, finished by
    shooting on the state–costate flow (toc_cli.singular_finish) from the costate ``p0``,
    replayed and checked; a Final when accepted (``rows`` gets its candidate row either
    way), else None."""
    from .singular import cached_law
    from .singular_finish import answer_control, check_singular, read_varying, solve_singular
    from .verify import replay

    p, t0 = out.problem, time.perf_counter()
    interior = interior_controls(p, *mesh, tf, tn.structure)
    laws = {i: cached_law(p, i) for i in interior}
    if (p.uses_sign or not laws
            or not all(v is not None and v.exists and not v.constant and v.law_fn is not None for v in laws.values())):
        return None
    label = f"{source} (singular arcs)"
    flow = out.compiled_flow()
    ans, why = solve_singular(p, flow, read_varying(p, *mesh, tf, set(laws), tn.structure), p0, laws)
    if ans is None:
        rows.append(CandidateRow.not_evaluated(label, tf, time.perf_counter() - t0, why))
        out.tell(rows[-1])
        return None
    st, control = ans.structure, answer_control(p, flow, laws, ans)
    breaks = sorted(float(x) for sw in st.switches for x in sw)
    rep = replay(p, control, st.tf, breaks=breaks, tune=tn.verify,
                 grid=np.union1d(np.linspace(0.0, st.tf, tn.verify.grid_points), breaks))
    nec = check_singular(p, flow, laws, ans, tn.verify)
    reason = ("" if rep.verified(tn.verify) and nec.consistent else
              f"the replay misses the target by {rep.terminal_miss:.1e}" if not rep.verified(tn.verify)
              else "necessary conditions not met")
    rows.append(CandidateRow(source=label, tf=st.tf, verified=rep.verified(tn.verify),
                             terminal_miss=rep.terminal_miss, necessary=nec.label, accepted=not reason,
                             reason=reason, seconds=time.perf_counter() - t0))
    out.tell(rows[-1])
    if reason:
        return None
    return Final(tf=st.tf, source="finish" if source == "loop" else source, finish=FinishStatus.OK,
                 finish_reason="", bb=None, replay=rep,
                 necessary=nec, switch_times={c: [float(x) for x in sw] for c, sw in zip(p.controls, st.switches)},
                 seconds=time.perf_counter() - t0, candidates=rows, singular=ans, control=control)


def _singular_note(p: Problem, samples, tf: float, tn: Tuning) -> str:
    """Why the finish cannot follow the interior controls' singular arcs, when they have a
    law (one that depends on x and p: the finish follows constant ones only)."""
    from .singular import cached_law

    notes = []
    for i in interior_controls(p, *samples, tf, tn.structure):
        law = cached_law(p, i)
        if law is not None and law.exists and not law.constant:
            notes.append(f"{p.controls[i]} has a singular law of order {law.order} that depends on the "
                         f"state and costate; the finish follows constant singular controls only")
    return "".join(f"; {n}" for n in notes)


def _non_unique_finish(out: SolveOutcome, samples, tn: Tuning):
    """The first accepted finish of :func:`~toc_cli.structure.non_unique_seeds` of the
    loop's control (fewest switches first), or None."""
    from .singular import cached_law

    p, b = out.problem, out.loop.best
    interior = interior_controls(p, *samples, b.tf, tn.structure)
    if all((law := cached_law(p, i)) is not None and law.exists for i in interior):
        return None                        # singular arcs, not a control that does not set tf
    for seed in non_unique_seeds(p, *samples, b.tf, tn.structure, constant_singular_values(p)):
        cand = evaluate(p, seed, Policy(without_guard=True, loop_tf=b.tf), source="loop",
                        flow=out.compiled_flow(), tuning=tn)
        if cand.accepted:
            return cand
    return None


def _direct_seeds(p: Problem, d, tn: Tuning) -> tuple[list, str]:
    """Structures read from the direct candidate: its bang-bang reading (interior mesh
    values split between the bounds), then, where a control has a constant singular
    control, the reading with singular arcs at it.  Returns (seeds, why none)."""
    if not d.ok:
        return [], d.reason
    seed, why = read_structure(p, *d.sampled(tn.structure.samples, p.bounds), d.tf, tune=tn.structure)
    seeds = [seed] if seed is not None else []
    mesh = d.piecewise(tn.structure.samples)
    interior = interior_controls(p, *mesh, d.tf, tn.structure)
    if not interior:
        return seeds, why
    singular = constant_singular_values(p, interior)
    if singular:
        alt, why_alt = read_structure(p, *mesh, d.tf, tune=tn.structure, singular=singular)
        if alt is not None and alt.has_singular(p):
            seeds.append(alt)
            seeds += with_short_end_arcs(p, alt, tn.structure.min_singular_run * d.tf / 3)
        why = why if seeds else why_alt
    seeds += non_unique_seeds(p, *mesh, d.tf, tn.structure, singular)
    return seeds, why


def _same_structure(a, b, tuning: Tuning) -> bool:
    """Same arc values and switch times within ``search.same_switch`` of tf: the finish
    would end at the same extremal."""
    if not _same_arcs(a.values, b.values):
        return False
    tol = tuning.search.same_switch * max(a.tf, b.tf)
    return all(np.all(np.abs(np.asarray(x) - np.asarray(y)) <= tol) for x, y in zip(a.switches, b.switches))


def global_search(out: SolveOutcome, opts: SolveOptions) -> Final:
    """``--multistart K``: seeded structures into ``evaluate``; the best accepted one wins
    when it is faster than the answer so far (or the answer is not verified)."""
    from .multistart import best_start, multistart
    from .necessary import safely_checked
    from .structure import from_lists
    from .verify import replay_bang_bang

    fin, p, tn = out.final, out.problem, opts.tuning
    base = fin.bb
    if base is None:
        b = out.loop.best
        base, _ = read_structure(p, *sampled_control(out.system, b, tn.structure.samples), b.tf,
                                 tune=tn.structure)
        if base is None:
            return replace(fin, starts=[])
    starts = multistart(p, base, opts)
    top = best_start(starts)
    if top is None or (fin.verified and top.tf >= fin.tf - tn.verify.improvement * fin.tf):
        return replace(fin, starts=starts)
    bb = from_lists(top.values, top.switches, top.tf)
    return replace(fin, tf=bb.tf, bb=bb, starts=starts, source=f"multistart start {top.index} ({top.origin})",
                   replay=replay_bang_bang(p, bb.values, bb.switches, bb.tf, tune=tn.verify),
                   switch_times=bb.switch_times(p), necessary=safely_checked(p, out.compiled_flow(), bb, tn.verify))


# ---- the loop's control ---------------------------------------------------------------------


def loop_control(outcome: SolveOutcome):
    """The loop's saturated control as a function of physical time."""
    b = outcome.loop.best

    def u(t):
        return outcome.system.control(b.sol(np.array([t / b.tf])), b.R)[0][:, 0]

    return u


def loop_switch_times(outcome: SolveOutcome, tuning: Tuning) -> dict:
    """Approximate switch times of the loop's control (midpoint crossings)."""
    t, u = sampled_control(outcome.system, outcome.loop.best, tuning.structure.samples)
    out = {}
    for i, c in enumerate(outcome.problem.controls):
        lo, hi = outcome.problem.bounds[i]
        up = u[i] > (lo + hi) / 2
        out[c] = [float(t[j]) for j in np.flatnonzero(up[1:] != up[:-1])]
    return out
