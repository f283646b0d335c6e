"""Everything toc tries after the Fig. 1 loop, in the order it tries it.

:data:`STRATEGIES` is the list; read it top to bottom.  Each entry has a name,
a rule for when it applies (a function of the solve's :class:`Context` and
of the candidates evaluated so far), what it yields, and the tuning that
bounds it.  Every candidate goes through toc_cli.candidates.evaluate (finish → replay →
necessary conditions → accept), and the answer is picked once, at the end,
by toc_cli.solve.choose from all of them.  A new kind of candidate is a new entry.

The entries, briefly (their docstrings say more):

1. the loop's hand-off (fast strategy; evaluated inside the loop, reported here);
2. the loop yielded: the fast loop stopped once the direct candidate was a verified
   extremal far below it (a row says so; nothing of the loop is finished);
3. the loop's structure, read from its control at the last accepted tf;
4. the non-unique readings of the loop's control (where no structure is read);
5. singular arcs whose control varies, shot from the loop's costate (no
   direct candidate: it runs here);
6. the eq. 32 comparison of the loop's candidate (sign() problems);
7. the loop's own control, the answer of last resort;
8. global by convexity: a verified extremal of a linear time-invariant problem is its
   global optimum, so the direct candidate is not awaited (a row says so);
9. the direct candidate's readings (toc_cli.candidates.direct, on the other core);
10. the direct structure with an inner arc made singular;
11. singular arcs whose control varies, shot from the direct candidate's costate;
12. interior arcs (a control f is not affine in, at the minimizer of H inside
    its bounds), shot from the direct candidate's costate;
13. where nothing is accepted, a global search: the direct NLP from random
    bang-bang rollouts, its lowest tf read as in 9–12;
14. the loop's singular-arc shooting deferred after the direct candidate
    (only when nothing proven is known: it may take its whole budget);
15. own controls: the loop's and the direct candidate's controls moved onto the
    target, where nothing is accepted;
16. the multistart (``--multistart K``), seeded from the answer's structure.

Every bang-bang candidate is evaluated in floating point, and one of a linear
time-invariant problem that floating point does not accept again in ball
arithmetic (toc_cli.candidates.evaluate, toc_cli.finish.exact_linear).

Data flows one way: a strategy reads the context and the candidates so far and
returns what it found (:class:`Found`); it never edits them.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any, Callable

import numpy as np

from ..candidates.evaluate import Candidate, Policy, evaluate, evaluate_singular, loop_control, rejected
from ..finish.smoothed import finish_smoothed
from ..loop.fig1 import LoopResult, sampled_control
from ..model.flow import Flow
from ..model.pmp import PMPSystem
from ..model.problem import Problem
from ..model.singular import cached_law, constant_singular_values
from ..model.structure import (interior_controls, interval_means, non_unique_seeds, own_control_off_bounds,
                               piecewise_constant, read_structure, with_short_end_arcs, with_singular_middles)
from ..settings import SolveOptions, Tuning
from .choose import Choice, choose
from .result import CandidateRow, Status

# ---- the context ------------------------------------------------------------------------------

#: The direct job's follow-ups, run in its child after the solve (pipeline._start_direct):
#: the eq. 32 comparison from its first structure, then its readings evaluated.
COMPARISON_AHEAD, EVALUATION_AHEAD = 0, 1


@dataclass(frozen=True)
class Context:
    """What every strategy may read: the problem, its PMP system, the loop's result, the
    hand-off's candidate, the direct job, the options and the event sink.  Derived values
    (the compiled flow, the loop's sampled control and its reading, the direct solution
    and its readings) are computed once, at their first use."""

    problem: Problem
    system: PMPSystem
    opts: SolveOptions
    loop: LoopResult
    handed: Candidate | None = None
    direct: Any = None                     # a toc_cli.background.Background, or None
    events: Callable | None = None         # called with each CandidateRow (the live display)

    @property
    def tuning(self) -> Tuning:
        return self.opts.tuning

    @cached_property
    def flow(self) -> Flow:
        """The original dynamics' state–costate flow, compiled once per solve."""
        return Flow(self.problem, self.tuning.roundoff)

    @property
    def loop_finished(self) -> bool:
        """The loop converged and the finish is on: its control is read for a structure
        (not where the loop yielded to the direct candidate)."""
        return bool(self.opts.finish and self.loop.status == Status.CONVERGED and self.loop.best is not None
                    and not self.loop.yielded)

    @property
    def loop_tf(self) -> float | None:
        return self.loop.tf

    @cached_property
    def own_seeds(self) -> list:
        """[(source, piecewise-constant control)] of the loop and the direct candidate (the
        "own controls" entry), those with values inside the bounds (else their readings
        are their own controls already)."""
        p, tn, out = self.problem, self.tuning, []
        if self.loop.best is not None and self.loop_finished:
            edges, means = interval_means(*self.samples, self.loop.best.tf, tn.structure.own_control_intervals)
            out.append(("loop", piecewise_constant(edges, means, p.bounds, tn.direct.bound_snap)))
        if self.direct is not None and self.direct_solution.ok:
            out.append(("direct", self.direct_solution.own_control(p.bounds)))
        return [(name, bb) for name, bb in out if own_control_off_bounds(bb, p.bounds)]

    @cached_property
    def samples(self):
        """(t, u): the loop's saturated control sampled on ``structure.samples`` times."""
        return sampled_control(self.system, self.loop.best, self.tuning.structure.samples)

    @cached_property
    def loop_reading(self):
        """(structure or None, why not): the loop's control read as bang-bang, else with
        singular arcs at the constant singular values of its interior controls."""
        p, b, st = self.problem, self.loop.best, self.tuning.structure
        guess, why = read_structure(p, self.samples, b.tf, tune=st)
        if guess is None:
            singular = constant_singular_values(p, interior_controls(p, *self.samples, b.tf, st))
            if singular:
                guess, why = read_structure(p, self.samples, b.tf, tune=st, singular=singular)
        return guess, why

    @cached_property
    def interior_laws(self) -> dict:
        """{control index: InteriorLaw} of the controls f is not affine in (toc_cli.model.interior)."""
        from ..model.interior import interior_laws

        return interior_laws(self.problem)

    @cached_property
    def direct_solution(self):
        """The direct candidate (waits for the other core)."""
        return self.direct.result()

    def direct_ahead(self) -> Candidate | None:
        """The direct candidate's readings as the direct job's child evaluated them
        (:func:`first_accepted`, on the other core while the loop ran), or None when it
        evaluated nothing or did not finish.  Also None, without waiting, where the
        job runs synchronously (the evaluation here is the same) and where its eq. 32
        comparison, which the child runs first, was not asked for: waiting for it would
        cost what evaluating here saves.  Where this process evaluated the child's preview
        already (pipeline._early_evaluation) and the rollouts found nothing lower, that
        evaluation, without waiting for the child's."""
        job = self.direct
        if not job.in_child or (self.problem.uses_sign and not job.received(COMPARISON_AHEAD)):
            return None
        early = getattr(job, "early", None)             # the parent's own evaluation of the preview
        if early is not None and early[1] is not None and not job.received(EVALUATION_AHEAD):
            d0, d = early[0], self.direct_solution
            if d.ok and (d.tf == d0.tf and d.guess == d0.guess or self._same_reading(early[2])):
                return early[1]
        return job.follow_up(EVALUATION_AHEAD)

    def _same_reading(self, first) -> bool:
        """The final direct solution's first reading is ``first`` (the preview's: same arcs,
        switch times within ``search.same_switch``): a rollout that lowered the NLP's tf on
        the same structure, whose finish ends at the same extremal."""
        seeds, _ = self.direct_seeds
        return bool(seeds and first is not None and _same_structure(seeds[0], first, self.tuning))

    @cached_property
    def direct_seeds(self) -> tuple[list, str]:
        return direct_seeds(self.problem, self.direct_solution, self.tuning)

    def answer(self, pool) -> Candidate | None:
        """The answer so far (toc_cli.solve.choose over ``pool``)."""
        c = self.choice(pool)
        return None if c.index is None else pool[c.index]

    def choice(self, pool) -> Choice:
        return choose(pool, self.tuning.verify.improvement, self.tuning.verify.other_extremal)


@dataclass(frozen=True)
class Found:
    """What one strategy found: candidates and rows of candidates it did not finish
    (``items``, in order), and the eq. 32 comparison (sign() problems) when it made one."""

    items: tuple = ()
    comparison: Any = None


@dataclass(frozen=True)
class Strategy:
    """One source of candidates: ``applies(ctx, pool)`` says whether it runs after the
    candidates ``pool``; ``run(ctx, pool)`` returns a :class:`Found`.  ``yields`` says
    what it gives, ``budget`` which tuning bounds it."""

    name: str
    applies: Callable[[Context, tuple], bool]
    run: Callable[[Context, tuple], Found]
    yields: str
    budget: str


@dataclass(frozen=True)
class Search:
    """Every strategy's findings: the evaluated candidates (``pool``, in order), the
    candidate table's rows, the eq. 32 comparison, and whether an interrupt (Ctrl-C, the
    time limit) ended the search early."""

    pool: tuple = ()
    rows: tuple = ()
    comparison: Any = None
    interrupted: bool = False


def search(ctx: Context, strategies=None) -> Search:
    """Run the applicable strategies in order; an interrupt keeps what was found."""
    pool, rows, comparison = (), (), None
    try:
        for s in (STRATEGIES if strategies is None else strategies):
            if not s.applies(ctx, pool):
                continue
            found = s.run(ctx, pool)
            for item in found.items:
                if isinstance(item, Candidate):
                    pool += (item,)
                    if not item.listed:
                        continue
                    item = CandidateRow.of(item)
                rows += (item,)
                if ctx.events is not None:
                    ctx.events(item)
            comparison = found.comparison if found.comparison is not None else comparison
    except KeyboardInterrupt:
        return Search(pool, rows, comparison, interrupted=True)
    return Search(pool, rows, comparison)


# ---- 1–6: from the loop ---------------------------------------------------------------------


def _from_loop(pool) -> list[Candidate]:
    """The bang-bang candidates finished from the loop's structure (entries 1, 3 and 4)."""
    return [c for c in pool if c.source == "loop" and c.kind == "bang-bang"]


def _hand_off(ctx: Context, pool) -> Found:
    """The fast strategy offers every loop solution from the first failure on to the
    hand-off (toc_cli.pipeline.HandOff), which evaluates its structure; an accepted one
    ended the loop.  Evaluated inside the loop: reported here."""
    return Found((ctx.handed,))


def _loop_yielded(ctx: Context, pool) -> Found:
    """The fast strategy's loop stopped once the direct candidate, evaluated on the other
    core, was a verified extremal far below it (pipeline._direct_far_below): a row that
    says so, and no structure of the loop is finished."""
    return Found((CandidateRow.not_evaluated("loop", ctx.loop_tf, 0.0, f"not finished: {ctx.loop.yielded}"),))


def _loop_structure(ctx: Context, pool) -> Found:
    """The structure read from the loop's control at its last tf (bang-bang, or with
    singular arcs at constant singular values), finished with the not-worse-than-the-loop
    rule; it starts the eq. 32 comparison itself unless the direct job's child does."""
    own = _own_comparison(ctx.problem, ctx.direct)
    policy = Policy(without_guard=True, loop_tf=ctx.loop_tf, comparison=ctx.system.kappa if own else None)
    cand = evaluate(ctx.problem, ctx.loop_reading[0], policy, source="loop", flow=ctx.flow, tuning=ctx.tuning)
    return Found((cand,))


def _loop_non_unique(ctx: Context, pool) -> Found:
    """Where no structure is read and some interior control has no singular law: the
    non-unique readings (toc_cli.structure.non_unique_seeds, fewest switches first); the
    first accepted one."""
    p, b, tn = ctx.problem, ctx.loop.best, ctx.tuning
    interior = interior_controls(p, *ctx.samples, b.tf, tn.structure)
    if all((law := cached_law(p, i)) is not None and law.exists for i in interior):
        return Found()                     # singular arcs, not a control that does not set tf
    for seed in non_unique_seeds(p, *ctx.samples, b.tf, tn.structure, constant_singular_values(p)):
        cand = evaluate(p, seed, Policy(without_guard=True, loop_tf=b.tf), source="loop", flow=ctx.flow,
                        tuning=tn)
        if cand.accepted:
            return Found((cand,))
    return Found()


def _no_loop_structure(ctx: Context, pool) -> bool:
    return ctx.loop_finished and ctx.handed is None and ctx.loop_reading[0] is None and not _from_loop(pool)


def _loop_singular(ctx: Context, pool) -> Found:
    """Singular arcs whose control varies (toc_cli.finish.singular_finish), shot from the loop's
    minimum-energy costate scaled to the time-optimal H(0) = 1 + pᵀf = 0."""
    p, b = ctx.problem, ctx.loop.best
    y0 = b.sol(np.array([0.0]))[:, 0]
    x0, p0 = y0[:p.n], y0[p.n:]
    h = float(p0 @ ctx.flow.f(x0, ctx.samples[1][:, 0], ()))
    if not (np.isfinite(h) and h < 0):
        return Found()
    return _singular(ctx, ctx.samples, b.tf, -p0 / h, "loop")


def _deferred_loop_singular(ctx: Context, pool) -> Found:
    """The loop's singular-arc shooting after the direct candidate: it may take its whole
    budget, so it runs only when nothing proven is known.  A proven answer is a verified
    extremal (its switching functions were checked, singular stretches included), and the
    loop's control off its bounds is then the minimum-energy smoothing of its arcs."""
    ans = ctx.answer(pool)
    if ans is not None and ans.proven:
        return Found((CandidateRow.not_evaluated(
            "loop (singular arcs)", ctx.loop_tf, 0.0,
            f"not shot: the {answer_source(ans)} candidate's answer is verified and meets the necessary "
            f"conditions"),))
    return _loop_singular(ctx, pool)


def _comparison(ctx: Context, pool) -> Found:
    """The eq. 32 comparison (the smoothed model solved to the same precision) of the loop's
    candidate: the direct job's, when its child finished the same structure on the same κ;
    else from the candidate's own job; else finished here from its control (or seed)."""
    cand = _from_loop(pool)[-1]
    if ctx.direct is not None and cand.structure is not None:
        sm, values = ctx.direct.follow_up(COMPARISON_AHEAD)
        if (sm is not None and sm.finish == "ok" and np.array_equal(sm.kappa, ctx.system.kappa)
                and _same_arcs(values, cand.structure.values)):
            if cand.comparison is not None:
                cand.comparison.cancel()
            return Found(comparison=sm)
    if cand.comparison is not None:
        return Found(comparison=cand.comparison.result())
    start = cand.structure if cand.structure is not None else cand.seed
    return Found(comparison=finish_smoothed(ctx.problem, ctx.system.kappa, start, ctx.tuning))


def _loop_control(ctx: Context, pool) -> Found:
    """The loop's own (smoothed) control: the answer when nothing better is found."""
    reason = ""
    if ctx.loop_finished:
        loop = _from_loop(pool)
        if loop:
            reason = loop[-1].reason
        else:
            reason = ctx.loop_reading[1] + _singular_note(ctx)
    return Found((loop_control(ctx.loop_tf, reason),))


def _singular_note(ctx: Context) -> str:
    """Why the finish cannot follow the interior controls' singular arcs, when they have a
    law that depends on x and p and no shooting of it was accepted."""
    p, tn = ctx.problem, ctx.tuning
    notes = []
    for i in interior_controls(p, *ctx.samples, ctx.loop_tf, tn.structure):
        law = cached_law(p, i)
        if law is not None and law.exists and not law.constant:
            notes.append(f"{p.controls[i]} has a singular law of order {law.order} that depends on the "
                         f"state and costate; the finish follows constant singular controls only")
    return "".join(f"; {n}" for n in notes)


# ---- 7–13: from the direct candidate ---------------------------------------------------------


def _direct_cands(pool) -> list[Candidate]:
    return [c for c in pool if c.source == "direct"]


def _proven_global(ctx: Context, pool) -> bool:
    """The answer so far is a bang-bang control that reaches the target and meets the
    necessary conditions, of a linear time-invariant problem (toc_cli.model.linear): its
    reachable sets are convex, so such an extremal is the global minimum time
    (Pontryagin et al. 1962, ch. III: for linear systems the maximum principle is also
    sufficient), and no other candidate can beat it."""
    from ..model.linear import linear_system

    ans = ctx.answer(pool)
    return bool(ans is not None and ans.proven and ans.structure is not None
                and linear_system(ctx.problem) is not None)


def _direct_wanted(ctx: Context, pool) -> bool:
    """A direct candidate runs and may still matter (:func:`_proven_global` says not)."""
    return ctx.direct is not None and not _proven_global(ctx, pool)


def _direct_not_awaited(ctx: Context, pool) -> Found:
    return Found((CandidateRow.not_evaluated(
        "direct", float("nan"), 0.0, "not awaited: the answer is a verified extremal of a linear time-invariant "
                                     "problem, the global minimum time"),))


def _direct_skipped(ctx: Context, pool) -> bool:
    """The direct structure is the answer's own (not finished again): the answer of the
    candidates before the direct candidate's."""
    seeds, _ = ctx.direct_seeds
    ans = ctx.answer(tuple(c for c in pool if not c.source.startswith("direct")))
    return bool(seeds and ans is not None and ans.structure is not None
                and _same_structure(seeds[0], ans.structure, ctx.tuning))


def _direct(ctx: Context, pool) -> Found:
    """The direct candidate's readings (:func:`_direct_seeds`), the first accepted one;
    not finished again when its first reading is the answer's structure."""
    d = ctx.direct_solution
    if _direct_skipped(ctx, pool):
        ans = ctx.answer(pool)
        return Found((CandidateRow.not_evaluated(
            "direct", d.tf, d.seconds, f"same structure as the answer ({answer_source(ans)}); not finished again"),))
    cand = ctx.direct_ahead()
    if cand is None:
        cand = _first_accepted(ctx, ctx.direct_seeds[0])
    return Found((cand,) if cand is not None else ())


def _direct_refused(ctx: Context, pool) -> bool:
    """The direct candidate ran, its structure was finished and nothing from it was accepted."""
    return (_direct_wanted(ctx, pool) and not _direct_skipped(ctx, pool)
            and not any(c.accepted for c in _direct_cands(pool)))


def _direct_middles(ctx: Context, pool) -> Found:
    """A short singular arc read as a bang arc: the direct structure with one inner arc
    made singular at its control's constant singular value (structure.with_singular_middles)."""
    first = ctx.direct_seeds[0][0]
    inner = [j for j, v in enumerate(first.values) if len(v) > 2]    # controls with inner arcs
    middles = with_singular_middles(ctx.problem, first, constant_singular_values(ctx.problem,
                                                                                 inner)) if inner else []
    alt = _first_accepted(ctx, middles) if middles else None
    return Found((alt,) if alt is not None and alt.accepted else ())


def _direct_singular(ctx: Context, pool) -> Found:
    """Singular arcs whose control varies, shot from the direct candidate's mesh control and
    costate estimates; when the direct candidate gave nothing at all, a row that says why."""
    d = ctx.direct_solution
    found = Found()
    if d.ok and d.p is not None:
        found = _singular(ctx, d.piecewise(ctx.tuning.structure.samples), d.tf, d.p[:, 0], "direct")
    if not found.items and not _direct_cands(pool):
        return Found((CandidateRow.not_evaluated("direct", d.tf, d.seconds, ctx.direct_seeds[1]),))
    return found


def _direct_interior(ctx: Context, pool) -> Found:
    """Interior arcs (toc_cli.model.interior): where f is not affine in a control, the
    minimizer of H may lie inside its bounds.  The direct candidate's control read with
    interior arcs there (an angle control: on the whole of [0, tf]), shot on the
    state–costate flow with u = argmin H from the direct candidate's costate estimates."""
    return Found((_interior_candidate(ctx, ctx.direct_solution, "direct (interior arcs)"),))


def _interior_candidate(ctx: Context, d, source: str) -> Candidate:
    """The direct solution ``d`` read with interior arcs and shot from its costate, within
    ``singular.interior_shoot_seconds``."""
    from ..finish.singular_finish import read_interior

    p, tn = ctx.problem, ctx.tuning
    read = read_interior(p, *d.piecewise(tn.structure.samples), d.tf, ctx.interior_laws, tn.structure)
    budget = replace(tn, singular=replace(tn.singular, shoot_max_seconds=tn.singular.interior_shoot_seconds))
    return evaluate_singular(p, ctx.flow, (read, d.p[:, 0]), ctx.interior_laws, source=source, tuning=budget)


def _interior_possible(ctx: Context, pool) -> bool:
    """A direct solution with costates, nothing accepted from it, and a control f is not
    affine in (its law is derived only then)."""
    if not _direct_wanted(ctx, pool) or any(c.accepted for c in _direct_cands(pool)):
        return False
    d = ctx.direct_solution
    return d.ok and d.p is not None and bool(ctx.interior_laws)


#: The source of the rollout search's candidates.
ROLLOUTS = "direct (rollouts)"


def _direct_rollouts(ctx: Context, pool) -> Found:
    """Global search where nothing is accepted: the direct NLP from random bang-bang
    rollouts (toc_cli.candidates.direct.rollout_search, T around the lowest tf so far).
    Where it finds a lower tf than the direct candidate's, that solution's readings are
    evaluated as the direct candidate's are (the bang-bang and singular readings, then
    the interior arcs where f is not affine in a control), and its own control is kept
    as an upper bound where none is accepted."""
    from ..candidates.direct import rollout_search

    p, tn, d0 = ctx.problem, ctx.tuning, ctx.direct_solution
    known = [c.tf for c in pool if c.verified and np.isfinite(c.tf)] + [d0.tf if d0.ok else np.nan]
    ref = float(np.nanmin(known)) if np.any(np.isfinite(known)) else p.solver.tf0
    d, solves = rollout_search(p, {}, tn.direct, tn.search, ref, ctx.opts.seed)
    why = ""
    if not d.ok or (d0.ok and not d.tf < d0.tf * (1 - tn.verify.improvement)):
        why = d.reason if not d.ok else f"none below the direct candidate's {d0.tf:.8g} ({d.tf:.8g})"
    elif (miss := _own_replay_miss(p, d, tn)) > tn.search.rollout_replay_miss * (1 + p.boundary_max):
        why = (f"the lowest ({d.tf:.8g}) is a mesh artefact: its own control misses the target by {miss:.3g} "
               f"when replayed on the dynamics")
    if why:
        return Found((CandidateRow.not_evaluated(ROLLOUTS, d.tf, d.seconds,
                                                 f"{solves} IPOPT solves from random bang-bang rollouts: {why}"),))
    seeds, _ = direct_seeds(p, d, tn)
    items = [first_accepted(p, seeds, ctx.flow, tn, source=ROLLOUTS)] if seeds else []
    if not any(c.accepted for c in items) and ctx.interior_laws and d.p is not None:
        items.append(_interior_candidate(ctx, d, f"{ROLLOUTS} (interior arcs)"))
    if not any(c.accepted for c in items):
        items.append(bounded_evaluate(p, d.own_control(p.bounds), Policy(minimize=False), f"{ROLLOUTS} (own control)",
                                      ctx.flow, tn))
    return Found(tuple(items))


def _own_replay_miss(p: Problem, d, tn: Tuning) -> float:
    """The terminal miss of a direct solution's own mesh control replayed on the original
    dynamics (inf where the replay fails)."""
    from ..check.replay import replay_bang_bang

    own = d.own_control(p.bounds)
    try:
        rep = replay_bang_bang(p, own.values, own.switches, own.tf, on_grid=False, tune=tn.verify)
    except Exception:                   # a motion that leaves the dynamics' domain
        return float("inf")
    return float(rep.terminal_miss) if np.isfinite(rep.terminal_miss) else float("inf")


def _rollouts_possible(ctx: Context, pool) -> bool:
    """Nothing accepted, the finish on (its readings are finished), a direct candidate ran
    (CasADi is there), no sign() (its κ), no multistart asked for (that search is the
    user's)."""
    return (ctx.opts.finish and ctx.direct is not None and not ctx.problem.uses_sign and ctx.opts.multistart <= 1
            and ctx.tuning.search.rollouts > 0 and not any(c.accepted for c in pool))


def _own_controls(ctx: Context, pool) -> Found:
    """The loop's and the direct candidate's own controls, piecewise constant with their
    interior values kept (the loop's: the means of its samples on
    ``structure.own_control_intervals`` equal intervals; the direct candidate's: its mesh
    values), each with its switch times and tf moved the least that makes it reach the
    target on the original dynamics (Policy(minimize=False)).  No extremal: feasible
    upper bounds on the minimum time, reported ``unverified``, for when no law describes
    the arcs these controls ride (a control that enters nonlinearly with a degenerate
    minimum of H, where the bang-bang readings finish far slower or not at all)."""
    return Found(tuple(bounded_evaluate(ctx.problem, seed, Policy(minimize=False), f"{name} (own control)",
                                        ctx.flow, ctx.tuning) for name, seed in ctx.own_seeds))


def _own_possible(ctx: Context, pool) -> bool:
    """Nothing accepted, and a loop or direct control with values inside the bounds."""
    return not any(c.accepted for c in pool) and bool(ctx.own_seeds)


def _first_accepted(ctx: Context, seeds: list) -> Candidate | None:
    """:func:`first_accepted` with the solve's flow and tuning."""
    return first_accepted(ctx.problem, seeds, ctx.flow, ctx.tuning)


class _OverBudget(Exception):
    """Raised by a flow's stop test (Flow.poll) once ``search.evaluation_seconds`` are spent."""


@contextmanager
def _budget(flow: Flow, tn: Tuning):
    """Within the block, every integration of ``flow`` first checks that the block has not
    run for more than ``search.evaluation_seconds`` (else :class:`_OverBudget`); the
    flow's own stop test, if any, is kept."""
    end, before = time.perf_counter() + tn.search.evaluation_seconds, flow.poll

    def poll():
        if before is not None:
            before()
        if time.perf_counter() > end:
            raise _OverBudget()
    flow.poll = poll
    try:
        yield
    finally:
        flow.poll = before


def _over_budget(source: str, seed, tn: Tuning, t0: float, done: str = "") -> Candidate:
    return rejected(source, seed, t0, f"not finished: the evaluation reached its bound of "
                                      f"search.evaluation_seconds = {tn.search.evaluation_seconds:g} s{done}")


def bounded_evaluate(p: Problem, seed, policy: Policy, source: str, flow: Flow, tn: Tuning) -> Candidate:
    """:func:`evaluate` within ``search.evaluation_seconds`` (a rejected candidate that says
    so beyond it)."""
    t0 = time.perf_counter()
    try:
        with _budget(flow, tn):
            return evaluate(p, seed, policy, source=source, flow=flow, tuning=tn)
    except _OverBudget:
        return _over_budget(source, seed, tn, t0)


def first_accepted(p: Problem, seeds: list, flow: Flow, tn: Tuning, source: str = "direct") -> Candidate | None:
    """The first seed whose evaluation is accepted, else the last seed's evaluation (None
    without seeds), all within ``search.evaluation_seconds``.  The first seed is tried a
    second time feasible first: a coarse mesh's switch times may put a sensitive system
    off the shooting map's domain."""
    cand, t0, k = None, time.perf_counter(), 0
    try:
        with _budget(flow, tn):
            for k, seed in enumerate(seeds):
                cand = evaluate(p, seed, Policy(without_guard=True), source=source, flow=flow, tuning=tn)
                if not cand.accepted and k == 0:
                    second = evaluate(p, seed, Policy(feasible_first=True, without_guard=True), source=source,
                                      flow=flow, tuning=tn)
                    cand = second if second.accepted else cand
                if cand.accepted:
                    break
    except _OverBudget:
        return _over_budget(source, seeds[k], tn, t0, f" ({k} of {len(seeds)} readings evaluated)")
    return cand


def direct_seeds(p: Problem, d, tn: Tuning) -> tuple[list, str]:
    """Structures read from the direct candidate: its bang-bang reading (interior mesh
    values split between the bounds), then, where a control has a constant singular
    control, the reading with singular arcs at it (and its short end arcs), then the
    non-unique readings.  Returns (seeds, why none)."""
    if not d.ok:
        return [], d.reason
    seed, why = read_structure(p, d.sampled(tn.structure.samples, p.bounds), d.tf, tune=tn.structure)
    seeds = [seed] if seed is not None else []
    mesh = d.piecewise(tn.structure.samples)
    interior = interior_controls(p, *mesh, d.tf, tn.structure)
    if not interior:
        return seeds, why
    singular = constant_singular_values(p, interior)
    if singular:
        alt, why_alt = read_structure(p, mesh, d.tf, tune=tn.structure, singular=singular)
        if alt is not None and alt.has_singular(p):
            seeds.append(alt)
            seeds += with_short_end_arcs(p, alt, tn.structure.short_end_arc * d.tf)
        why = why if seeds else why_alt
    seeds += non_unique_seeds(p, *mesh, d.tf, tn.structure, singular)
    return seeds, why


# ---- shared: singular shooting, structures ----------------------------------------------------


def _singular(ctx: Context, mesh, tf: float, p0, source: str) -> Found:
    """A sampled control's structure with singular arcs whose control varies, evaluated
    (toc_cli.evaluate.evaluate_singular) from the costate ``p0``; nothing where a control
    off its bounds has no varying law, or on sign() problems."""
    from ..finish.singular_finish import read_varying

    p, tn = ctx.problem, ctx.tuning
    interior = interior_controls(p, *mesh, tf, tn.structure)
    laws = {i: cached_law(p, i) for i in interior}
    if (p.uses_sign or not laws
            or not all(v is not None and v.exists and not v.constant and v.law_fn is not None for v in laws.values())):
        return Found()
    read = read_varying(p, *mesh, tf, set(laws), tn.structure)
    return Found((evaluate_singular(p, ctx.flow, (read, p0), laws, source=f"{source} (singular arcs)",
                                    tuning=tn),))


def _same_arcs(a, b) -> bool:
    """The same arc values, control by control."""
    return len(a) == len(b) and all(len(x) == len(y) and np.all(np.asarray(x) == np.asarray(y)) for x,
                                    y in zip(a, b))


def _same_structure(a, b, tuning: Tuning) -> bool:
    """Same arc values and switch times within ``search.same_switch`` of tf: the finish
    would end at the same extremal."""
    if not _same_arcs(a.values, b.values):
        return False
    tol = tuning.search.same_switch * max(a.tf, b.tf)
    return all(np.all(np.abs(np.asarray(x) - np.asarray(y)) <= tol) for x, y in zip(a.switches, b.switches))


def _own_comparison(problem: Problem, direct_job) -> bool:
    """Whether an evaluation starts the eq. 32 comparison itself: not where the direct job's
    child follows its solve with it (sign() problems with a direct candidate)."""
    return direct_job is None or not problem.uses_sign


def answer_source(c: Candidate) -> str:
    """The answer's ``source`` as the summary gives it: ``finish`` (from the loop's
    structure), ``loop`` (its own control), ``direct``, ``loop (own control)`` and ``direct (own
    control)`` (moved onto the target), ``multistart start K (...)``."""
    if c.is_loop_control:
        return "loop"
    if c.start:
        return f"multistart start {c.start} ({c.source})"
    if c.source.endswith(" (own control)"):
        return c.source
    base = c.source.removesuffix(" (singular arcs)").removesuffix(" (interior arcs)")
    return "finish" if base == "loop" else base


# ---- 14: the multistart ---------------------------------------------------------------------


def _multistart(ctx: Context, pool) -> Found:
    """``--multistart K``: K − 1 structures seeded from the answer's (toc_cli.candidates.multistart),
    each made feasible and finished by the same ``evaluate``, on every core."""
    from ..candidates.multistart import multistart

    return Found(tuple(multistart(ctx.problem, ctx.answer(pool).structure, ctx.opts)))


def _answer_is_bang_bang(ctx: Context, pool) -> bool:
    ans = ctx.answer(pool)
    return ctx.opts.multistart > 1 and ans is not None and ans.structure is not None


# ---- the list ----------------------------------------------------------------------------------


STRATEGIES: tuple[Strategy, ...] = (
    Strategy("loop hand-off",
             applies=lambda ctx, pool: ctx.handed is not None,
             run=_hand_off, yields="the accepted finish of a loop solution's structure",
             budget="handoff.max_newton, handoff.tf_cap, handoff.restore_miss"),
    Strategy("loop yielded",
             applies=lambda ctx, pool: bool(ctx.loop.yielded),
             run=_loop_yielded, yields="a row: the loop stopped below a verified direct candidate, nothing "
                                       "of it finished",
             budget="handoff.yield_margin"),
    Strategy("loop structure",
             applies=lambda ctx, pool: ctx.loop_finished and ctx.handed is None and ctx.loop_reading[0] is not None,
             run=_loop_structure, yields="the finish of the loop's structure at its last tf",
             budget="finish.max_newton"),
    Strategy("loop non-unique readings",
             applies=lambda ctx, pool: _no_loop_structure(ctx, pool),
             run=_loop_non_unique, yields="the first accepted non-unique reading of the loop's control",
             budget="finish.max_newton per reading"),
    Strategy("loop singular arcs",
             applies=lambda ctx, pool: ctx.direct is None and _no_loop_structure(ctx, pool),
             run=_loop_singular, yields="singular arcs with a varying law, shot from the loop's costate",
             budget="singular.shoot_max_seconds"),
    Strategy("eq. 32 comparison",
             applies=lambda ctx, pool: ctx.problem.uses_sign and bool(_from_loop(pool)),
             run=_comparison, yields="the loop candidate's structure finished on the smoothed model",
             budget="verify.background_timeout"),
    Strategy("loop control",
             applies=lambda ctx, pool: ctx.loop.best is not None,
             run=_loop_control, yields="the loop's own control (replayed only if it is the answer)",
             budget="verify.replay_max_rhs, verify.replay_max_seconds"),
    Strategy("global by convexity",
             applies=lambda ctx, pool: ctx.direct is not None and _proven_global(ctx, pool),
             run=_direct_not_awaited, yields="a row: the direct candidate is not awaited (a linear "
                                             "time-invariant problem's verified extremal is its global optimum)",
             budget="none"),
    Strategy("direct candidate",
             applies=_direct_wanted,
             run=_direct, yields="the first accepted reading of the direct candidate's control",
             budget="direct.max_seconds, finish.max_newton per reading, search.evaluation_seconds"),
    Strategy("direct singular middle",
             applies=lambda ctx, pool: (_direct_refused(ctx, pool) and bool(_direct_cands(pool))
                                        and bool(ctx.direct_seeds[0])),
             run=_direct_middles, yields="the direct structure with one inner arc made singular",
             budget="finish.max_newton per variant"),
    Strategy("direct singular arcs",
             applies=lambda ctx, pool: _direct_refused(ctx, pool),
             run=_direct_singular, yields="singular arcs with a varying law, shot from the direct costate",
             budget="singular.shoot_max_seconds"),
    Strategy("direct interior arcs",
             applies=_interior_possible,
             run=_direct_interior, yields="interior arcs (u = argmin H inside the bounds), shot from the direct costate",
             budget="singular.interior_shoot_seconds"),
    Strategy("direct rollouts",
             applies=_rollouts_possible,
             run=_direct_rollouts, yields="the readings of the direct NLP's lowest tf from random bang-bang rollouts",
             budget="search.rollouts, search.rollout_seconds, search.evaluation_seconds"),
    Strategy("loop singular arcs, after the direct candidate",
             applies=lambda ctx, pool: _direct_wanted(ctx, pool) and _no_loop_structure(ctx, pool),
             run=_deferred_loop_singular, yields="as 'loop singular arcs', when nothing proven is known",
             budget="singular.shoot_max_seconds"),
    Strategy("own controls",
             applies=_own_possible,
             run=_own_controls, yields="the loop's and the direct candidate's own controls, each moved the least "
                                       "that reaches the target",
             budget="structure.own_control_intervals, finish.restore_iters, finish.polish_iters, search.evaluation_seconds"),
    Strategy("multistart",
             applies=_answer_is_bang_bang,
             run=_multistart, yields="K - 1 seeded structures, finished on every core",
             budget="--multistart K, search.*"),
)
