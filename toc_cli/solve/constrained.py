"""The solve of a problem with path or terminal constraints.

The Fig. 1 loop's minimum-energy TPBVP has no constraint handling, so here the stages are:
the direct candidate with every constraint (toc_cli.candidates.direct), its arcs read
(:func:`read_arcs`), the junction-time finish on the original dynamics
(toc_cli.finish.constrained), the replay of the answer's control and the check of every
constraint on the whole of [0, tf] (toc_cli.check.constraints).  ``converged`` needs all of:
the replay meets the target (verify.terminal_tol) and every terminal constraint, no path
constraint is violated by more than 1e-9 of its scale, the junction-time problem's KKT
conditions hold (stationarity, the sign of every active inequality's multiplier), and the
finished tf agrees with the direct candidate's to its discretization.  Where the finish
fails, the direct candidate's own control is the answer, ``unverified``, with the reason.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from ..arrays import sorted_union
from ..check.constraints import check_constraints, worst_violation
from ..check.necessary import NecessaryConditions
from ..check.replay import PiecewiseConstant, replay
from ..errors import SolveError
from ..finish.constrained import Arc, Laws, finish_arcs
from ..loop.fig1 import LoopResult
from ..model.pmp import is_affine_in_u, sign_arguments
from ..model.problem import Problem
from ..model.structure import BangBang
from ..settings import SolveOptions
from ..status import FinishStatus, Status
from .result import CandidateRow, Final, SolveOutcome



@dataclass(frozen=True)
class ConstrainedArcsAnswer:
    """A control of bang arcs and boundary arcs (toc_cli.finish.constrained)."""

    solution: Any
    arcs: BangBang
    law: Callable = field(repr=False)
    kinds: tuple = ()
    kind = "constrained arcs"
    bang_bang = None

    @property
    def breaks(self) -> np.ndarray:
        return np.asarray(self.solution.junctions, float)

    def controls(self, t: np.ndarray) -> np.ndarray:
        return np.array([self.law(tk) for tk in t]).T

    def arc_kinds(self, problem: Problem) -> list[list[str]]:
        """Per control, the kind of each of its arcs (those of ``arcs``: between its switch
        times): upper, lower, boundary (a boundary law) or constant (a free constant inside
        the bounds that the finish chose: a non-unique control, or a singular arc's value)."""
        return [list(k) for k in self.kinds]


@dataclass(frozen=True)
class DirectAnswer:
    """The direct candidate's own control (constant on each mesh interval)."""

    d: Any = field(repr=False)
    kind = "direct"
    arcs = None
    bang_bang = None

    @property
    def breaks(self) -> np.ndarray:
        return np.asarray(self.d.t[1:-1], float)

    def arc_kinds(self, problem: Problem):
        return None

    def controls(self, t: np.ndarray) -> np.ndarray:
        k = np.clip(np.searchsorted(self.d.t, np.asarray(t), side="right") - 1, 0, self.d.u.shape[1] - 1)
        return self.d.u[:, k]


def read_arcs(problem: Problem, d, tune=None, snap: bool = False, laws: Laws | None = None,
              free: bool = False, vertex: bool = False, face: bool = False,
              pieces: int = 1) -> tuple[list[Arc], np.ndarray]:
    """The arc sequence and durations the direct solution ``d`` shows: on each mesh interval
    every control at a bound (within ``constraints.at_bound`` of its range) or off it; where
    controls are off their bounds, as many of the nearest-to-active constraints ride.  A
    state constraint held over ``constraints.held_run`` intervals or more rides there
    whatever the control looks like (a collocation may chatter between the bounds on a
    boundary arc): the control its boundary law gives is off its bound.
    Intervals whose reading is no arc (a junction inside the interval) go to their
    neighbours; equal neighbours merge.  ``snap``: a control off its bounds with no
    constraint to ride is taken at its nearer bound (a non-unique control, whose direct
    values are arbitrary, or a junction blurred over several intervals).  ``free``: such a
    control is a non-unique one, a constant on its arc that the junction-time problem
    chooses (``Arc.free``, from the mean of the direct values over the arc): a control
    whose direct values sit inside its bounds, which no bang-bang control of as few arcs
    can replace.  Snapped or free, a state constraint rides only where held.  ``laws``: the
    problem's toc_cli.finish.constrained.Laws (derived once per solve; built when not given).
    ``vertex``: each interval's control is the nearest vertex of its control polytope
    (:func:`_vertex_reads`); ``face``: the face of the polytope it is on, with free
    constants along the face (:func:`_face_reads`).  ``pieces``: each arc with free
    constants is split into that many equal arcs, each with constants of its own (a
    non-unique control on a face may have to vary along it to meet the target: one
    constant per arc is a restriction the junction-time problem can be stationary in
    above the optimum)."""
    from ..settings import DEFAULT

    tune = tune or DEFAULT.constraints
    laws = laws or Laws(problem)
    gs = [lambda *xu, j=j: float(np.atleast_1d(laws.g(*xu))[j]) for j in range(len(problem.path_constraints))]
    held = _held(problem, d, gs, laws, tune)
    if vertex or face:
        reads = (_vertex_reads if vertex else _face_reads)(problem, d, gs, held, laws, tune)
    else:
        reads = [(_interval_arc(problem, d, k, gs, held[k], tune, snap, free), float(d.t[k + 1] - d.t[k]), k)
                 for k in range(d.u.shape[1])]
    arcs, durs, pending, sums, weights = [], [], 0.0, [], []
    for arc, h, k in reads:
        if arc is None:                      # half to each neighbour
            if durs:
                durs[-1] += h / 2
            pending += h / 2 if durs else h
            continue
        if arcs and arcs[-1] == arc:
            durs[-1] += h + pending
            sums[-1] += h * d.u[:, k]
            weights[-1] += h
        else:
            sums.append(h * d.u[:, k].astype(float))
            weights.append(h)
            arcs.append(arc)
            durs.append(h + pending)
        pending = 0.0
    if durs:
        durs[-1] += pending
    if not arcs:
        raise SolveError("the direct candidate shows no arc the finish can take")
    arcs = [a.with_values([np.clip(sums[k][i] / weights[k], *problem.bounds[i]) for i in a.free]) if a.free else a
            for k, a in enumerate(arcs)]
    if pieces > 1:
        if not any(a.free for a in arcs):
            raise SolveError("no arc with free constants to split")
        split = [(a, h / pieces) for a, h in zip(arcs, durs) for _ in range(pieces if a.free else 1)]
        arcs, durs = [a for a, _ in split], [h for _, h in split]
    return arcs, np.array(durs, float)


def solve_direct_first(problem: Problem, opts: SolveOptions, t0: float, on_attempt=None) -> SolveOutcome | None:
    """The solve that starts from the direct candidate (see the module doc): always for a
    constrained problem; for an unconstrained one with an angle control (whose law the
    loop's linear-model control law cannot represent, §2.3) only where its interior-arc
    answer is proven, else None and the loop-first solve runs."""
    from ..candidates.direct import solve_direct

    tn, required = opts.tuning, problem.constrained
    if not (opts.direct and opts.finish and opts.strategy == "fast"):
        if not required:
            return None
        raise SolveError("constraints: a constrained problem is solved by the direct candidate and the "
                         "junction-time finish, which --strategy paper, --no-finish or --no-direct turn off")
    kappa = {a: problem.sign_k for a in sign_arguments(problem)}
    ct = tn.constraints
    # the finer mesh where boundary arcs are read from it; terminal constraints alone do with
    # the default mesh (their answer is finished by shooting or from bang arcs)
    # no rollouts once a guess has solved: here they would run on the solve's own core
    tune = replace(tn.direct, rollout_after=0.0)
    if required:                                 # the feasibility phase, Fig. 1's descent, exact bounds
        tune = replace(tune, max_iter=min(tn.direct.max_iter, ct.max_iter), energy_first=True, bound_relax=0.0)
    if problem.path_constraints:
        tune = replace(tune, intervals=max(tn.direct.intervals, ct.intervals))
    kept: list = []
    d = solve_direct(problem, kappa, None, tune, keep=kept)
    if not d.ok:
        if not required:
            return None
        raise SolveError(f"constraints: the direct transcription with the constraints found no solution "
                         f"({d.reason}); check that the constraints admit a motion from initial to final")
    rows = [CandidateRow(source="direct", tf=float(d.tf), verified=False, terminal_miss=float("nan"),
                         necessary="not checked", accepted=False, reason="read for its arcs",
                         seconds=float(d.seconds))]
    events = _path_events(problem, d, tn)
    final, why = _interior(problem, d, tn, rows, events)
    if required and kept and events.modeled and (final is None or final.proven):
        d, final, why = _other_side(problem, d, kept[0], tn, rows, final, why)
    if not required:
        if final is None or not final.proven:
            return None
        return _outcome(problem, final, "", t0, "the loop did not run: the direct candidate's interior arcs are "
                                               "proven (an angle control, which the loop's linear-model control "
                                               "law cannot represent)")
    worst = _violated(final) if final is not None and kept else 0.0
    if worst > ct.violation_tol:
        seeded, why = _reseeded(d, kept[0], rows, final, worst)
        final, more = _interior(problem, seeded, tn, rows) if seeded is not d else (None, "")
        if final is not None and _violated(final) > ct.violation_tol:
            rows[-1] = replace(rows[-1], accepted=False, reason="violates a path constraint")
            final = None
        d, why = seeded, "; ".join(w for w in (why, more) if w)
    final, why = _arcs(problem, d, tn, rows, final, why)
    if problem.path_constraints and kept:
        final, why = _against_direct(problem, d, kept[0], tn, rows, final, why)
    if final is None:
        final = _direct_final(problem, d, tn, rows, why)
    return _outcome(problem, final, why, t0, "the loop does not run on a constrained problem")


def _other_side(problem: Problem, d, tr, tn, rows, final: Final | None, why: str):
    """A proven answer with touch points or boundary arcs is an extremal of the homotopy
    class of the direct solution it was read from: the direct NLP's local minimum may
    pass a keep-out zone on its slower side.  The free extremal shot from the same
    direct costate (no path constraint modeled) may pass on the other: where it is
    faster and violates a constraint its motion seeds the direct NLP once more
    (:func:`_reseeded`), whose touch points and boundary arcs are shot in turn; the
    faster proven answer that holds every constraint is kept.  Where the shooting of
    the touch points and boundary arcs failed (``final`` None) the same is tried, and
    the faster of the two direct solutions goes on to the junction-time finish.
    Returns (d, final, why)."""
    ct = tn.constraints
    bar = final.tf if final is not None else d.tf
    free, _ = _interior(problem, d, tn, rows, _NO_EVENTS)
    if free is None or not free.tf < bar * (1 - ct.refute_rtol):
        if free is not None:
            _set_aside(rows, free.tf, "the free extremal is not faster than the answer")
        return d, _rows(final, rows), why
    worst = _violated(free)
    if not worst > ct.violation_tol:
        if free.proven:                    # faster, holds every constraint: the answer
            if final is not None:
                _set_aside(rows, final.tf, "slower than the free extremal, which holds every constraint")
            return d, _rows(free, rows), why
        return d, _rows(final, rows), why
    seeded, more = _reseeded(d, tr, rows, free, worst)
    if seeded is d:
        return d, _rows(final, rows), why
    other, _ = _interior(problem, seeded, tn, rows)
    if (other is not None and other.proven and not _violated(other) > ct.violation_tol
            and other.tf < bar * (1 - ct.refute_rtol)):
        if final is not None:
            _set_aside(rows, final.tf, "slower than the extremal from the free extremal's motion")
        return seeded, _rows(other, rows), why
    if other is not None:
        _set_aside(rows, other.tf, "not faster than the first answer" if other.proven else "not proven")
    if final is None:                      # the faster direct solution goes on
        return seeded, None, "; ".join(w for w in (why, more) if w)
    return d, _rows(final, rows), why


def _rows(final: Final | None, rows) -> Final | None:
    """``final`` with the candidate rows as they are now."""
    return None if final is None else replace(final, candidates=tuple(rows))


def _violated(final: Final) -> float:
    """The worst violation of a path constraint (of its scale) by ``final``'s replay."""
    return worst_violation([r for r in final.constraints if not r.final])


def _reseeded(d, tr, rows, final: Final, worst: float):
    """An interior-arc answer that violates a path constraint is no answer: shot without
    the touch points and boundary arcs of the optimum (from a direct solution that keeps
    away from the constraint, a slower local minimum of the NLP, or as the free extremal
    of :func:`_other_side`) it ends at the unconstrained extremal.  Its motion
    meets the target faster, though, and seeds the direct NLP once more (its replayed
    states, its controls at the mesh intervals' midpoints, each angle wrapped into its
    bounds).  Returns (the faster of the two direct solutions, why the answer was set aside)."""
    from types import SimpleNamespace

    from ..candidates.direct import warm_start_guess

    _set_aside(rows, final.tf, "violates a path constraint")
    why = (f"the interior-arc answer (tf = {final.tf:.10g}) violates a path constraint by {worst:.1e} of its "
           f"scale: the optimum rides or touches it where that answer does not")
    if not final.tf < d.tf or final.replay.grid_x is None:
        return d, why
    grid = np.asarray(final.replay.grid, float)
    motion = SimpleNamespace(tf=float(final.tf), t=grid, x=np.asarray(final.replay.grid_x, float),
                             u=np.atleast_2d(final.answer.controls(grid)))      # angles unwrapped
    tf, xg, ug = warm_start_guess(motion, tr.tune.intervals)
    for i in final.answer.singular.angles:                # wrapped after the interpolation
        lo = tr.problem.bounds[i][0]
        ug[i] = lo + np.mod(ug[i] - lo, 2 * np.pi)
    tr.set_guess(tf, xg, ug)
    d2 = tr.solve("the interior-arc answer's motion", time.perf_counter())
    if not d2.ok:
        return d, f"{why}; the direct NLP from its motion: {d2.reason}"
    rows.append(CandidateRow(source="direct", tf=float(d2.tf), verified=False, terminal_miss=float("nan"),
                             necessary="not checked", accepted=False,
                             reason="from the interior-arc answer's motion, read for its arcs",
                             seconds=float(d2.seconds)))
    return (d2, why) if d2.tf < d.tf * (1 - 1e-9) else (d, why)


def _arcs(problem: Problem, d, tn, rows, final, why):
    """The junction-time finish of the arcs as read, then with the controls off their
    bounds snapped to them, then with those controls free constants (non-unique); for a
    control polytope, at its vertices, then on its faces (with more constants along each
    face arc where the face reading finished but did not end the search).  A reading's
    proven answer ends the search unless its tf is above the direct candidate's (then
    :func:`_against_direct` judges it, and the next reading may do better)."""
    ct = tn.constraints
    laws = Laws(problem)
    tried = []
    readings = [({}, "as read"), ({"snap": True}, "controls snapped to their bounds"),
                ({"free": True}, "controls off their bounds free")]
    if _polytope(problem):
        readings += [({"vertex": True}, "controls at the vertices of their polytope"),
                     ({"face": True}, "controls on the faces of their polytope, free along them")]
        readings += [({"face": True, "pieces": k}, f"the same with {k} constants along each face arc")
                     for k in range(2, ct.face_pieces + 1)]
    face_finished = False                # the split face readings follow a finished face reading
    for how, name in readings:
        if final is not None and final.proven and final.tf <= d.tf * (1 + ct.refute_rtol):
            break
        if how.get("pieces", 1) > 1 and not face_finished:
            continue
        try:
            arcs, durs = read_arcs(problem, d, ct, laws=laws, **how)
            if arcs in tried:
                continue
            tried.append(arcs)
            fin = _refined(problem, finish_arcs(problem, arcs, durs * (d.tf / durs.sum()), laws, ct), laws, ct)
            why = "; ".join(w for w in (why, fin.reason and f"{name}: {fin.reason}") if w)
        except SolveError as exc:
            fin, why = None, "; ".join(w for w in (why, f"{name}: {exc}") if w)
        face_finished = face_finished or bool(how.get("face") and fin is not None and fin.ok)
        if fin is None or not fin.ok:
            continue
        if final is None or fin.solution.tf < final.tf * (1 - 1e-9):
            if final is not None:
                _set_aside(rows, final.tf, "a later reading of the arcs is faster")
            final = _finished(problem, fin, d, tn, rows)
        elif not final.proven and fin.solution.tf <= final.tf * (1 + 1e-12) and not _kkt_failures(fin, ct):
            final = _finished(problem, fin, d, tn, rows)
    return final, why


def _kkt_failures(fin, ct) -> list[str]:
    """What the junction-time finish ``fin`` fails of the KKT test an answer must pass
    (:func:`_finished`): stationarity, every active inequality's multiplier of the right
    sign, no bound lowering H where it was polished.  A reading that passes it, at the tf
    of an earlier reading that does not, replaces that one (:func:`_arcs`): on a control
    polytope the face readings end at the same optimum with different arcs, and one whose
    zero-length arcs hold a spurious bound multiplier fails the sign test there (a plane
    double integrator on the cut box u1 + u2 ≤ 1: the four-arc face reading at tf = √7.5
    to 5e-16 failed it, the five-arc reading of the same tf passed)."""
    failures = []
    if fin.kkt_residual > ct.kkt_tol:
        failures.append(f"the junction-time problem is not stationary (KKT residual {fin.kkt_residual:.1e})")
    if not fin.multipliers_ok:
        failures.append("an active inequality's multiplier has the wrong sign")
    if fin.minimizer_ok is False:
        failures.append("a bound lowers H on an arc of the polished costate (eq. 10)")
    return failures


def _polytope(problem: Problem) -> bool:
    """The vertex reading applies: f affine in u and constraints on the controls, each
    affine in them (toc_cli.model.polytope)."""
    from ..model.constraint_kit import constraint_kit
    from ..model.pmp import is_affine_in_u

    return constraint_kit(problem).affine_controls is not None and is_affine_in_u(problem)


def _refined(problem: Problem, fin, laws: Laws, ct):
    """A finished arc sequence checked against its neighbours in structure.  Where two or
    more bang controls switch at one junction, the direct mesh cannot tell that from two
    switches less than an interval apart, and the finish, held to the simultaneous
    switch, is stationary in its own structure only (two keep-out disks: 2.6e-5 above
    the optimum, the switches 0.006 apart).  So an arc for each control switching first
    is put in (length 0) and the finish runs again from there; and arcs the finish left
    at length 0 are taken out and it runs again (a zero-length arc holds a spurious
    bound multiplier).  The lower tf, or the same with fewer arcs, is kept."""
    for change in (_split_switches, _drop_empty):
        if not fin.ok:
            return fin
        sol = fin.solution
        arcs, durs = change(problem, list(sol.arcs), np.asarray(sol.durations, float))
        if arcs is None:
            continue
        try:
            again = finish_arcs(problem, arcs, durs, laws, ct)
        except SolveError:
            continue
        if again.ok and (again.solution.tf < sol.tf * (1 - 1e-9)
                         or (change is _drop_empty and again.solution.tf <= sol.tf * (1 + 1e-12))):
            fin = again
    return fin


def _split_switches(problem: Problem, arcs: list, durs: np.ndarray):
    """(arcs, durations) with a zero-length arc for each bang control that could switch
    first at each junction where several do; (None, None) where there is none."""
    out, dd, split = [arcs[0]], [durs[0]], False
    for a, b, h in zip(arcs, arcs[1:], durs[1:]):
        both = [i for i in range(problem.m) if a.fixed[i] is not None and b.fixed[i] is not None
                and i not in a.free and i not in b.free and a.fixed[i] != b.fixed[i]]
        if len(both) >= 2 and not a.riding and not b.riding:
            for i in both:
                fixed = list(a.fixed)
                fixed[i] = b.fixed[i]
                out.append(Arc(tuple(fixed), (), a.free))
                dd.append(0.0)
            split = True
        out.append(b)
        dd.append(h)
    return (out, np.array(dd, float)) if split else (None, None)


def _drop_empty(problem: Problem, arcs: list, durs: np.ndarray, tol: float = 1e-9):
    """(arcs, durations) without the arcs of length ≤ tol·tf, equal neighbours merged;
    (None, None) where there is none."""
    keep = durs > tol * max(float(np.sum(durs)), 1.0)
    if keep.all() or not keep.any():
        return None, None
    out, dd = [], []
    for a, h in zip((a for a, k in zip(arcs, keep) if k), durs[keep]):
        if out and out[-1] == a:
            dd[-1] += h
        else:
            out.append(a)
            dd.append(h)
    return out, np.array(dd, float)


def _set_aside(rows: list, tf: float, reason: str) -> None:
    """The accepted candidate row at ``tf`` no longer accepted, with ``reason``."""
    rows[:] = [replace(r, accepted=False, reason="; ".join(w for w in (r.reason, reason) if w))
               if r.accepted and r.tf == tf else r for r in rows]


def _against_direct(problem: Problem, d, tr, tn, rows, final, why: str):
    """The finished answer against a feasible control.  The junction-time problem's KKT
    conditions are necessary only: an arc sequence misread from the direct solution (a
    non-unique control taken at its bounds where the direct one sits inside them) meets
    them at a tf above the optimum.  The direct candidate's own control cuts the path
    constraints between its collocation points, so where the finished tf is above the
    direct one (or nothing finished), the direct NLP is solved again with its path
    constraints tightened (:meth:`_Transcription.tightened`; each by twice its violation
    by the control in the replay, at most ``constraints.tighten_rounds`` times and within
    ``constraints.max_seconds``, which also bounds each of those solves) until its replay
    holds every constraint and meets the target.  That control, faster than the finished
    answer, refutes it and is the answer, unverified (a mesh control, no conditions
    checked); with nothing finished it is the fallback answer in place of the direct
    candidate's violating one.  Returns (final, why)."""
    ct = tn.constraints
    if final is not None and not final.tf > d.tf * (1 + ct.refute_rtol):
        return final, why
    own = cand = _direct_final(problem, d, tn, [], "")
    d2 = d

    def unchanged():                     # with nothing finished, the direct control's own replay
        return (final if final is not None else _labelled(own, rows, why)), why
    margins = np.zeros(len(problem.path_constraints))
    t0 = time.perf_counter()
    for _ in range(ct.tighten_rounds):
        if cand.verified or time.perf_counter() - t0 > ct.max_seconds:      # bounded like the finish
            break
        # each path constraint by twice its own violation (its reports come first, in order)
        v = np.array([r.violation for r in cand.constraints if not r.final][:margins.size], float)
        margins += 2 * np.where(v > ct.violation_tol, v, 0.0)
        if not np.any(margins):
            break                            # only the target or a terminal constraint is missed
        d2 = tr.tightened(d, margins, seconds=max(ct.max_seconds - (time.perf_counter() - t0), 0.0))
        if not d2.ok:
            return unchanged()
        cand = _direct_final(problem, d2, tn, [], "", source=TIGHTENED)
    if not cand.verified:
        return unchanged()
    if d2 is d:                          # the direct control itself holds every constraint
        if final is None or not d.tf < final.tf * (1 - ct.refute_rtol):
            return unchanged()
        _set_aside(rows, final.tf, "slower than a feasible control")
        why = (f"the finished arcs end at tf = {final.tf:.10g}, slower than the direct candidate's own control "
               f"(tf = {d.tf:.10g}), which meets the target and holds every constraint in the replay: the "
               f"arcs are not the optimum's")
        return _labelled(own, rows, why), why
    margin = float(np.max(margins))
    rows.append(CandidateRow(source=TIGHTENED, tf=float(d2.tf), verified=True,
                             terminal_miss=float(cand.replay.terminal_miss), necessary="not checked",
                             accepted=False, reason=f"path constraints tightened by up to {margin:.1e} of their "
                                                    f"scale", seconds=float(d2.seconds)))
    if final is None:
        return _labelled(cand, rows, why), why
    if d2.tf < final.tf * (1 - ct.refute_rtol):
        _set_aside(rows, final.tf, "slower than a feasible control")
        why = (f"the finished arcs end at tf = {final.tf:.10g}, slower than the direct candidate's control "
               f"with the path constraints tightened by up to {margin:.1e} of their scale "
               f"(tf = {d2.tf:.10g}), which holds every constraint in the replay: the arcs are not the optimum's")
        return _labelled(cand, rows, why), why
    return final, why


def _outcome(problem: Problem, final: Final, why: str, t0: float, loop_note: str) -> SolveOutcome:
    status, message = _conclude(final, why)
    loop = LoopResult(status=Status.FAILED, message=loop_note, best=None)
    return SolveOutcome(problem=problem, system=None, warm=None, linear_model=None, loop=loop,
                        seconds=time.perf_counter() - t0, final=final, status=status, message=message,
                        warm_start_source="none")


def _held(problem: Problem, d, gs, laws: Laws, tune) -> list[dict]:
    """Per mesh interval {constraint: the one control its boundary law gives} of the state
    constraints with |g| <= ``tune.held`` × scale at both ends of ``tune.held_run`` or more
    consecutive intervals (the derivatives from ``laws``, derived once)."""
    N = d.u.shape[1]
    out = [dict() for _ in range(N)]
    for j, (g, c) in enumerate(zip(gs, problem.path_constraints)):
        if c.uses(problem.controls) or laws.orders[j] is None:
            continue
        law_controls = laws.kit.law_controls[j]
        if len(law_controls) != 1:
            continue
        on = [max(abs(g(*d.x[:, k], *d.u[:, k])), abs(g(*d.x[:, k + 1], *d.u[:, k]))) <= tune.held * c.scale
              for k in range(N)]
        k = 0
        while k < N:
            run = k
            while run < N and on[run]:
                run += 1
            if run - k >= tune.held_run:
                for q in range(k, run):
                    out[q][j] = law_controls[0]
            k = max(run, k + 1)
    return out


def _interval_arc(problem: Problem, d, k: int, gs, held: dict, tune, snap: bool, free: bool = False):
    """The arc mesh interval k shows (None: no arc, see :func:`read_arcs`; a free control's
    value is 0 here, the mean over its arc comes after)."""
    u = d.u[:, k]
    fixed = []
    for i, (lo, hi) in enumerate(problem.bounds):
        tol = tune.at_bound * (hi - lo)
        fixed.append(lo if abs(u[i] - lo) <= tol else hi if abs(u[i] - hi) <= tol else None)
    for i in held.values():
        fixed[i] = None
    off = sum(v is None for v in fixed)
    riding = tuple(sorted(held))
    if off > len(riding):
        # the constraints nearest to active ride (as many as controls are off their
        # bounds): a mixed one meets g = 0 only at a point of an interval of constant u.
        # Snapped, a state constraint rides only where held: near it for fewer intervals
        # it is touched at a point (its boundary law's denominator may vanish there, at
        # the bottom of a disk), and a control off its bounds there is non-unique
        near = sorted((_nearness(g(*d.x[:, k], *u), g(*d.x[:, k + 1], *u)) / c.scale, j)
                      for j, (g, c) in enumerate(zip(gs, problem.path_constraints))
                      if j not in held and not ((snap or free) and not c.uses(problem.controls)))
        riding = tuple(sorted(set(riding) | {j for v, j in near[:off - len(riding)] if v <= tune.active}))
    loose = ()
    if (snap or free) and off != len(riding):
        riding = tuple(sorted(held))
        if free and not riding:              # every control off its bounds is a free constant
            loose = tuple(i for i, v in enumerate(fixed) if v is None)
            fixed = [0.0 if v is None else v for v in fixed]
        else:
            # a value in the outer quarters of the range is a junction blurred over the
            # mesh and goes to its nearer bound; one in the middle half is no bang value
            # (a singular or non-unique control: the free reading's), and its interval no
            # arc (snapped, a Dubins straight at u = 0 chattered into 25 one-interval arcs)
            fixed = [v if v is not None or i in held.values()
                     else None if abs(u[i] - (lo + hi) / 2) < (hi - lo) / 4
                     else (hi if u[i] > (lo + hi) / 2 else lo)
                     for i, (v, (lo, hi)) in enumerate(zip(fixed, problem.bounds))]
    ok = sum(v is None for v in fixed) == len(riding)
    return Arc(tuple(fixed), riding, loose) if ok else None


def _vertex_reads(problem: Problem, d, gs, held: list, laws: Laws, tune) -> list:
    """Per mesh interval (the arc, its length, the interval), the arc the nearest vertex of the control
    polytope at the interval's mid-state is (toc_cli.model.polytope): where f is affine in
    u, the minimizer of H over the bounds and the constraints affine in u is a vertex
    (Bryson & Ho §3.10), and a vertex where constraints couple the controls (u1 + u2 ≤ 1)
    has controls inside their bounds that no bang reading takes.  A vertex is an arc with
    its controls at bounds fixed and the rest given by the constraints active there
    (their boundary law).  A control farther than ``vertex_snap`` of its range from every
    vertex is no arc (a face: a non-unique or singular control).  An interval where a
    state constraint is held is read as the snapped reading reads it."""
    from ..model.polytope import nearest, rows_at, vertices

    which = laws.kit.affine_controls
    if not _polytope(problem):
        raise SolveError("no vertex reading: f is not affine in u, or the constraints on the controls are not "
                         "a polytope (each affine in the controls)")
    lo, hi = (np.array(b, float) for b in zip(*problem.bounds))
    cache: dict = {}
    out = []
    for k in range(d.u.shape[1]):
        h = float(d.t[k + 1] - d.t[k])
        if held[k]:
            out.append((_interval_arc(problem, d, k, gs, held[k], tune, True), h, k))
            continue
        A, b = rows_at(laws.g, 0.5 * (d.x[:, k] + d.x[:, k + 1]), problem.m, which)
        key = (A.tobytes(), b.tobytes())
        if key not in cache:
            cache[key] = vertices(lo, hi, A, b, which)
        v, dist = nearest(cache[key], d.u[:, k], lo, hi)
        if v is None or dist > tune.vertex_snap:
            out.append((None, h, k))
            continue
        out.append((Arc(v.at_bound, v.riding), h, k))
    return out


def _face_reads(problem: Problem, d, gs, held: list, laws: Laws, tune) -> list:
    """Per mesh interval (the arc, its length, the interval), the face of the control polytope the direct
    control is on: its controls at a bound (``at_bound``) fixed there, as many of the others
    as the constraints active there (``active``, independent in those controls) given by
    them, the rest free constants that the junction-time problem chooses.  Where the
    switching function is orthogonal to a face, every control on it minimizes H: the
    direct values along it are arbitrary (a diamond |u1| + |u2| ≤ 1 moving along a
    diagonal), and a constant on it is one of the optimal controls.  An interval where a
    state constraint is held is read as the free reading reads it."""
    from ..model.polytope import rows_at

    if not _polytope(problem):
        raise SolveError("no face reading: f is not affine in u, or the constraints on the controls are not "
                         "a polytope (each affine in the controls)")
    which = laws.kit.affine_controls
    lo, hi = (np.array(b, float) for b in zip(*problem.bounds))
    out = []
    for k in range(d.u.shape[1]):
        h = float(d.t[k + 1] - d.t[k])
        if held[k]:
            out.append((_interval_arc(problem, d, k, gs, held[k], tune, False, True), h, k))
            continue
        u = d.u[:, k]
        tol = tune.at_bound * (hi - lo)
        fixed = [float(a) if abs(x - a) <= t else float(b) if abs(x - b) <= t else None
                 for x, a, b, t in zip(u, lo, hi, tol)]
        off = [i for i, v in enumerate(fixed) if v is None]
        A, _ = rows_at(laws.g, 0.5 * (d.x[:, k] + d.x[:, k + 1]), problem.m, which)
        riding, given = [], []
        for r, j in enumerate(which):
            c = problem.path_constraints[j]
            if len(given) == len(off) or _nearness(gs[j](*d.x[:, k], *u), gs[j](*d.x[:, k + 1], *u)) \
                    > tune.active * c.scale:
                continue
            left = [i for i in off if i not in given]
            i = max(left, key=lambda i: abs(A[r, i]))
            sub = A[np.ix_([which.index(q) for q in riding] + [r], given + [i])]
            if np.linalg.matrix_rank(sub, tol=1e-10 * max(1.0, float(np.max(np.abs(sub))))) == len(given) + 1:
                riding.append(j)
                given.append(i)
        loose = tuple(i for i in off if i not in given)
        fixed = [0.0 if i in loose else v for i, v in enumerate(fixed)]
        out.append((Arc(tuple(fixed), tuple(sorted(riding)), loose), h, k))
    return out


def _nearness(ga: float, gb: float) -> float:
    """How far g is from 0 on a mesh interval, from its values at the two ends (with the
    interval's control): 0 where it changes sign.  On a boundary arc of a mixed
    constraint the control is constant on each interval while the state moves, so g is 0
    at the collocation points inside and of opposite signs at the ends."""
    return 0.0 if ga * gb <= 0 else min(abs(ga), abs(gb))


def _structure(problem: Problem, sol) -> tuple[BangBang, tuple]:
    """The arcs as per-control values (NaN on a boundary arc) and switch times, and per
    control the kind of each of its arcs (:meth:`ConstrainedArcsAnswer.arc_kinds`)."""
    values, switches, kinds = [], [], []
    junctions = sol.junctions

    def kind(a, i):
        v = a.fixed[i]
        return ("constant" if i in a.free else "boundary" if v is None
                else "upper" if v == problem.bounds[i][1] else "lower")
    for i in range(problem.m):
        vals = [np.nan if a.fixed[i] is None else a.fixed[i] for a in sol.arcs]
        keep, sw, kk = [vals[0]], [], [kind(sol.arcs[0], i)]
        for k in range(1, len(vals)):
            same = (np.isnan(vals[k]) and np.isnan(keep[-1])) or vals[k] == keep[-1]
            if not same or sol.arcs[k].riding != sol.arcs[k - 1].riding:
                keep.append(vals[k])
                kk.append(kind(sol.arcs[k], i))
                sw.append(float(junctions[k - 1]))
        values.append(np.array(keep, float))
        switches.append(np.array(sw, float))
        kinds.append(tuple(kk))
    return BangBang(values=values, switches=switches, tf=sol.tf), tuple(kinds)


def _finished(problem: Problem, fin, d, tn, rows) -> Final:
    sol = fin.solution
    tf = sol.tf
    breaks = [float(x) for x in sol.junctions]
    grid = sorted_union(np.linspace(0.0, tf, tn.verify.grid_points), breaks)
    rep = replay(problem, sol.control, tf, breaks=breaks, grid=grid, tune=tn.verify)
    starts = np.r_[0.0, np.cumsum(sol.durations)]
    pieces = [(starts[k], starts[k + 1], sol.pieces[k].sol) for k in range(len(sol.arcs))]
    reports = check_constraints(problem, rep.grid, rep.grid_x, sol.control, tf, pieces)
    worst = worst_violation(reports)
    ct = tn.constraints
    agree = abs(tf - d.tf) <= ct.agree * max(tf, d.tf)
    failures = _kkt_failures(fin, ct)
    if worst > ct.violation_tol:
        failures.append(f"a constraint is violated by {worst:.1e} (relative) in the replay")
    if not agree:
        failures.append(f"the finished tf {tf:.8g} does not agree with the direct candidate's {d.tf:.8g}")
    if fin.pmp_residual is None and not is_affine_in_u(problem):
        # a constant on an arc is stationary for the junction-time problem, not for H: an
        # angle held at 1.996, π, −2.286 passed the KKT test 2 % above Zermelo's optimum
        failures.append("a control that enters f nonlinearly is held constant on its arcs, and "
                        "Pontryagin's minimum condition along them is not checked")
    nec = NecessaryConditions(
        checked=True, consistent=not failures,
        reason=("KKT of the junction-time problem (stationarity, multiplier signs), every constraint on "
                "[0, tf], agreement with the direct candidate"
                + ("; polished on Pontryagin's conditions: H(tf) = 0, σ = 0 at the switches, the minimizer on "
                   f"every arc (residual {fin.pmp_residual:.1e})" if fin.pmp_residual is not None else
                   "; H and the costates along boundary arcs are not checked")),
        hamiltonian_spread=float("nan"), sigma_at_switch=[[] for _ in range(problem.m)],
        wrong_minimizer_fraction=0.0, non_unique=[], failures=tuple(failures))
    verified = rep.verified(tn.verify) and worst <= ct.violation_tol and _terminal_ok(reports)
    st, kinds = _structure(problem, sol)
    rows.append(CandidateRow(source="direct (constrained arcs)", tf=tf, verified=verified,
                             terminal_miss=float(rep.terminal_miss), necessary=nec.label,
                             accepted=verified and not failures, reason="; ".join(failures),
                             seconds=float(fin.seconds)))
    return Final(tf=tf, source="direct (constrained arcs)", finish=FinishStatus.OK, finish_reason="",
                 answer=ConstrainedArcsAnswer(sol, st, sol.control, kinds), replay=rep, necessary=nec,
                 switch_times={c: [float(x) for x in s] for c, s in zip(problem.controls, st.switches)},
                 candidates=tuple(rows), verified=verified, proven=verified and not failures,
                 seconds=float(fin.seconds), constraints=reports)


def _path_events(problem: Problem, d, tn) -> "_Events":
    """The touch points and boundary arcs the interior-arc shooting models in ``d``
    (:func:`_touch_points`; none where f is affine in u, there are no path constraints,
    or the direct solution shows something it does not model)."""
    from ..model.interior import interior_laws
    from ..model.pmp import is_affine_in_u

    if not problem.path_constraints or is_affine_in_u(problem) or d.p is None:
        return _NO_EVENTS
    laws = interior_laws(problem)
    return (_touch_points(problem, d, tn, laws) if laws else None) or _NO_EVENTS


def _interior(problem: Problem, d, tn, rows, events: "_Events | None" = None) -> tuple[Final | None, str]:
    """Interior arcs (toc_cli.model.interior) with terminal constraints, and path
    constraints on the states touched at points: the shooting of
    toc_cli.finish.singular_finish with the active terminal constraints' multipliers ν
    among its unknowns and p(tf) = Σ ν_j ∇ψ_j on the states not fixed at tf (Bryson & Ho
    eq. 2.7.12), an active inequality ψ ≤ 0 needing ν ≥ 0; and per touch point of a
    state constraint g ≤ 0 (:func:`_touch_points`) its time and multiplier, with
    p(t_c+) = p(t_c−) − ν_c ∇g, g = ġ = 0 there and ν_c ≥ 0 (Bryson & Ho §3.11); and per
    boundary arc of an order-1 state constraint its entry, exit and ν
    (toc_cli.finish.singular_finish.Ride).
    (None, why) where it does not apply or fails.  ``events``: the touch points and boundary
    arcs (:func:`_path_events` by default; ``_NO_EVENTS`` for the free extremal from the
    direct costate, :func:`_other_side`)."""
    from ..candidates.evaluate import evaluate_singular
    from ..finish.singular_finish import read_interior
    from ..model.flow import Flow
    from ..model.interior import interior_laws
    from ..model.pmp import is_affine_in_u

    if is_affine_in_u(problem) or d.p is None:
        return None, ""
    # without touch points and boundary arcs (or where the direct solution shows what the
    # shooting does not model: an order-2 boundary arc, a mixed constraint) the shooting
    # runs without them: its answer holds the constraints only where none is active, and
    # one that violates them seeds the direct NLP again (solve_direct_first)
    laws = interior_laws(problem)
    if not laws:
        return None, ""
    touched = _path_events(problem, d, tn) if events is None else events
    active, terminal = _active_terminal(problem, d, tn)
    if touched.part is not None:
        terminal = replace(touched.part, rows=terminal.rows, nu0=terminal.nu0)
    flow = Flow(problem, tn.roundoff)
    read = read_interior(problem, *d.piecewise(tn.structure.samples), d.tf, laws, tn.structure)
    budget = replace(tn, singular=replace(tn.singular, shoot_max_seconds=tn.singular.interior_shoot_seconds))
    p0 = d.p[:, 0] if touched.p0_shift is None else d.p[:, 0] + touched.p0_shift
    cand = evaluate_singular(problem, flow, (read, p0, terminal), laws, source="direct (interior arcs)",
                             tuning=budget)
    rows.append(CandidateRow.of(cand))
    if cand.singular is None:
        return None, cand.reason
    return _interior_final(problem, cand, active, tn, rows, touched.cons, touched.ride_cons), ""


@dataclass(frozen=True)
class _Events:
    """The touch points and boundary arcs of the path constraints in a direct solution
    (:func:`_touch_points`): the shooting's toc_cli.finish.singular_finish.Terminal with
    them and their guesses (``part``: its touch and ride fields), and the constraint of
    each touch (``cons``) and of each boundary arc (``ride_cons``)."""

    cons: tuple = ()
    ride_cons: tuple = ()
    part: Any = None
    #: The shooting's p(0) − the direct costate λ(0): −μ(0)∇S of a boundary arc from t = 0
    #: (p = λ − μ∇S on the arc, :func:`_ride_nu`), else 0.
    p0_shift: Any = None

    @property
    def modeled(self) -> bool:
        """Some touch point or boundary arc is modeled."""
        return bool(self.part is not None and (self.part.touches or self.part.rides))


_NO_EVENTS = _Events()


def _touch_points(problem: Problem, d, tn, laws: dict):
    """The touch points and boundary arcs of the path constraints the direct solution
    shows (an :class:`_Events`), or None where it shows anything else: a path constraint
    on the controls, a state constraint of order 2 or more held over
    ``constraints.held_run`` intervals, or an order-1 one whose boundary control is not a
    single interior-law control's (:func:`_ride`) or that is active at an end.
    A touch is a mesh point where g is a local maximum within ``constraints.touch`` of its
    scale from 0; its time guess is that point's, its multiplier's the direct costate's
    jump across it projected on ∇g.  An order-1 constraint near 0 over a run of mesh
    points is a boundary arc from the run's first point to its last."""
    from ..model.constraint_kit import constraint_kit

    kit = constraint_kit(problem)
    cons, fns, t0s, nu0s = [], [], [], []
    ride_cons, rides, ride_z0 = [], [], []
    N = d.x.shape[1]
    shift = np.zeros(problem.n)
    last = d.u.shape[1] - 1
    for j, c in enumerate(problem.path_constraints):
        gj = kit.g_each[j]                    # at each mesh point with its interval's control
        g = np.array([float(gj(*d.x[:, k], *d.u[:, min(k, last)])) for k in range(N)]) / c.scale
        near = g >= -tn.constraints.touch
        if not near.any():
            continue
        if kit.g_x[j] is None or kit.order[j] is None:      # on the controls, or no law
            return None
        if kit.order[j] == 1:                 # order 1: boundary arcs
            got = _rides(problem, d, c, j, kit, near, laws)
            if got is None:
                return None
            for ride, z0, mu0 in got:
                ride_cons.append(c)
                rides.append(ride)
                ride_z0.append(z0)
                if mu0:
                    shift -= mu0 * np.asarray(ride.grad(*d.x[:, 0]), float).ravel()
            continue
        run = max((len(r) for r in "".join("1" if v else "0" for v in near).split("0")), default=0)
        if run > tn.constraints.held_run:
            return None                       # a boundary arc of order 2 or more: not modeled
        gfun, grad, gdot = kit.g_x[j], kit.grad[j], kit.gdot[j]
        peaks = [k for k in range(N) if near[k] and (k == 0 or g[k] >= g[k - 1]) and (k == N - 1 or g[k] >= g[k + 1])]
        for k in peaks:
            if k == 0 or k == N - 1:
                return None                   # at an end: not an interior point constraint
            gr = np.asarray(grad(*d.x[:, k]), float).ravel()
            jump = d.p[:, k + 1] - d.p[:, k - 1]
            nu = float(max(-(jump @ gr) / max(gr @ gr, 1e-300), 0.0))
            cons.append(c)
            fns.append((gfun, grad, gdot))
            t0s.append(float(d.t[k]))
            nu0s.append(nu)
    from ..finish.singular_finish import Terminal

    part = Terminal(touches=tuple(fns), touch_t0=tuple(t0s), touch_nu0=tuple(nu0s), rides=tuple(rides),
                    ride_z0=tuple(ride_z0))
    return _Events(tuple(cons), tuple(ride_cons), part, shift)


#: Runs of mesh points on a constraint that are closer than this fraction of the mesh are
#: one boundary arc (the direct NLP's control can wander off it for a point or two).
_RIDE_GAP = 0.05


def _rides(problem: Problem, d, c, j: int, kit, near, laws: dict):
    """The boundary arcs of the order-1 state constraint ``c`` (path constraint ``j``;
    toc_cli.finish.singular_finish.Ride): one per run of mesh points where g is near 0,
    [(Ride, (entry, exit, ν guess))], or None where they are not modeled: S⁽¹⁾ holds more
    than one interior-law control or none (the other controls in it are held at their arcs'
    values), or a run covers the whole of [0, tf]; a run from t = 0 or to tf is an arc that
    begins or ends there (``Ride.end``).  The boundary control's reference is the direct
    control's mean over the run (on the circle for an angle); ν's guess is :func:`_ride_nu`'s.
    The functions of S and S⁽¹⁾ come from ``kit`` (toc_cli.model.constraint_kit)."""
    from ..finish.singular_finish import Ride
    from ..model.flow import Flow

    used = [i for i in kit.law_controls[j] if i in laws]
    if len(used) != 1:
        return None
    i = used[0]
    S, grad, s1f, s1x = kit.S[j], kit.S_grad[j], kit.s1[j][i], kit.s1_x[j]
    law, flow = laws[i], Flow(problem)
    out, N = [], len(near)
    # runs of mesh points near 0; a short gap (a point or two off the arc) is no exit
    idx = np.flatnonzero(near)
    cut = np.flatnonzero(np.diff(idx) - 1 > max(_RIDE_GAP * N, 1))
    for k, l in zip(np.r_[idx[0], idx[cut + 1]], np.r_[idx[cut], idx[-1]]):
        k, l = int(k), int(l)
        if k == 0 and l == N - 1:
            return None                       # on the constraint throughout: not modeled
        if k == l and k in (0, N - 1):
            # x(0) or x(tf) on the boundary and the motion off it at once (a climb limit
            # vy <= 0.35·vx at rest): no arc; as one of zero length its exit row held the
            # free control to the boundary's root at t = 0, and the shooting did not converge
            continue
        end = "start" if k == 0 else ("end" if l == N - 1 else "")
        seg = d.u[i, k:l] if l > k else d.u[i, k:k + 1]
        ref = (float(np.angle(np.mean(np.exp(1j * seg)))) if law.angle else float(np.mean(seg)))
        ride = Ride(control=i, text=c.text, S=S, grad=grad, s1=s1f, s1x=s1x, ref=ref,
                    bounds=tuple(float(b) for b in problem.bounds[i]), angle=bool(law.angle), end=end)
        nu = _ride_nu(flow, d, k, l, grad)
        if end == "start":                    # no jump: μ(0) = ν shifts the costate's start
            out.append((ride, (0.0, float(d.t[l]), 0.0), nu))
        else:
            out.append((ride, (float(d.t[k]), float(d.t[l]), nu), 0.0))
    return out


def _ride_nu(flow, d, k: int, l: int, grad) -> float:
    """The guess of a boundary arc's ν from the direct costate λ over its mesh points k..l.
    λ is the costate of the direct-adjoining form: λ̇ = −f_xᵀλ − η∇S on the arc, and the
    shooting's p = λ − μ∇S with μ̇ = −η and μ = 0 at the exit, so ν = μ(t₁⁺) = ∫η dt
    = −(λ(t₂) − λ(t₁) + ∫f_xᵀλ dt)·∇S / |∇S|² (the trapezoidal rule on the mesh); ≥ 0."""
    acc = np.zeros(d.x.shape[0])
    for j in range(k, l):
        xm, lm = 0.5 * (d.x[:, j] + d.x[:, j + 1]), 0.5 * (d.p[:, j] + d.p[:, j + 1])
        _, J = flow.f_fx(xm.tolist(), d.u[:, j].tolist(), ())
        acc += (np.asarray(J, float).T @ lm) * float(d.t[j + 1] - d.t[j])
    gr = np.asarray(grad(*d.x[:, k]), float).ravel()
    nu = -float((d.p[:, l] - d.p[:, k] + acc) @ gr) / max(float(gr @ gr), 1e-300)
    return max(nu, 0.0) if np.isfinite(nu) else 0.0


def _active_terminal(problem: Problem, d, tn):
    """The terminal constraints active at the direct candidate's end (every equality), and
    their (ψ, ∇ψ) functions with the multipliers' least-squares guess from the direct
    costate (p(tf) ≈ Σ ν ∇ψ on the states not fixed at tf)."""
    from ..finish.singular_finish import Terminal
    from ..model.constraint_kit import constraint_kit

    xf = d.x[:, -1]
    kit = constraint_kit(problem) if problem.final_constraints else None
    active, fns = [], []
    for j, c in enumerate(problem.final_constraints):
        psi = kit.psi_each[j]
        if c.equality or abs(float(psi(*xf))) <= tn.constraints.active * 10 * c.scale:
            active.append(c)
            fns.append((psi, kit.psi_grad[j]))
    free = [i for i, v in enumerate(problem.final) if v is None]
    nu0 = np.zeros(0)
    if fns:
        G = np.array([np.asarray(g(*xf), float).ravel()[free] for _, g in fns]).T
        nu0 = np.linalg.lstsq(G, d.p[free, -1], rcond=None)[0]
    return active, Terminal(tuple(fns), tuple(float(v) for v in nu0))


def _interior_final(problem: Problem, cand, active, tn, rows, touched=(), ridden=()) -> Final:
    """The shooting's answer as the Final: the constraints on its replay, the sign of each
    active inequality's ν and of each touch point's (``touched``: its constraints), the
    boundary arcs' entries, exits and ν (``ridden``: their constraints; the sign of μ
    along them is the necessary conditions')."""
    from .result import SingularArcsAnswer

    rep, nu, touches = cand.replay, cand.singular.nu, cand.singular.touches
    reports = check_constraints(problem, rep.grid, rep.grid_x, cand.control, cand.tf)
    wrong = [c.text for c, v in zip(active, nu) if not c.equality and v < -1e-9]
    wrong += [c.text for c, (_, v) in zip(touched, touches) if v < -1e-9]
    rides, switches = cand.singular.rides, cand.singular.ride_switches
    reports = tuple(replace(r, multiplier=_ride_text(r, ridden, rides, switches) or _sign_text(r, active, nu)
                            or _touch_text(r, touched, touches)) for r in reports)
    failures = list(cand.necessary.failures) + [f"the multiplier of {w!r} is negative" for w in wrong]
    verified = (rep.verified(tn.verify) and _terminal_ok(reports)
                and worst_violation(reports) <= tn.constraints.violation_tol)
    notes = ["terminal constraints: p(tf) = Σ ν ∇ψ, ν ≥ 0 on the active inequalities"] if active else []
    if touched:
        notes.append("touch points: p(t+) = p(t−) − ν ∇g, g = ġ = 0, ν ≥ 0")
    if ridden:
        notes.append("boundary arcs: ġ(x, u) = 0 on them, g = 0 at the entry, μ ≥ 0")
    nec = replace(cand.necessary, consistent=cand.necessary.consistent and not wrong, failures=tuple(failures),
                  reason="; ".join([cand.necessary.reason, *notes] if cand.necessary.reason else notes))
    st = cand.singular.structure
    return Final(tf=float(cand.tf), source=cand.source, finish=FinishStatus.OK, finish_reason="",
                 answer=SingularArcsAnswer(cand.singular, cand.control), replay=rep, necessary=nec,
                 switch_times={u: [float(x) for x in sw] for u, sw in zip(problem.controls, st.switches)},
                 candidates=tuple(rows), verified=verified, proven=verified and nec.checked and nec.consistent,
                 seconds=float(cand.seconds), constraints=reports)


def _sign_text(report, active, nu) -> str:
    for c, v in zip(active, nu):
        if c.key == report.key and c.text == report.text and report.final:
            return f"nu = {v:.6g}" + ("" if c.equality else (" >= 0" if v >= -1e-9 else " < 0 (wrong sign)"))
    return report.multiplier


def _touch_text(report, touched, touches) -> str:
    got = [f"touch at t = {t:.6g}, nu = {v:.6g}" + (" >= 0" if v >= -1e-9 else " < 0 (wrong sign)")
           for c, (t, v) in zip(touched, touches) if c.key == report.key and c.text == report.text
           and not report.final]
    return "; ".join(got) or report.multiplier


def _ride_text(report, ridden, rides, switches=()) -> str:
    got = []
    for k, (c, (a, b, v, _)) in enumerate(zip(ridden, rides)):
        if c.key == report.key and c.text == report.text and not report.final:
            sw = switches[k] if k < len(switches) else ()
            roots = (f", its control changes root at t = {', '.join(f'{t:.6g}' for t, _ in sw)}" if sw else "")
            got.append(f"boundary arc on [{a:.6g}, {b:.6g}], nu = {v:.6g}{roots}")
    return "; ".join(got)


def _terminal_ok(reports) -> bool:
    return all(r.violation <= 1e-8 for r in reports if r.final)


def _labelled(fin: Final, rows, why: str) -> Final:
    """A :func:`_direct_final` answer with the solve's candidate rows and reason (its
    replay kept)."""
    return replace(fin, candidates=tuple(rows), finish_reason=why,
                   necessary=NecessaryConditions.unchecked(why or "no finish"))


#: The source of the answer that is the direct NLP's control re-solved with its path
#: constraints tightened (:func:`_against_direct`).
TIGHTENED = "direct (constraints tightened)"


def _direct_final(problem: Problem, d, tn, rows, why: str, source: str = "direct") -> Final:
    ans = DirectAnswer(d)
    breaks = [float(x) for x in d.t[1:-1]]
    grid = sorted_union(np.linspace(0.0, d.tf, tn.verify.grid_points), d.t)
    rep = replay(problem, PiecewiseConstant(lambda t: ans.controls(np.array([t]))[:, 0]), d.tf, breaks=breaks,
                 grid=grid, tune=tn.verify)
    reports = check_constraints(problem, rep.grid, rep.grid_x, lambda t: ans.controls(np.array([t]))[:, 0], d.tf)
    verified = (rep.verified(tn.verify) and worst_violation(reports) <= tn.constraints.violation_tol
                and _terminal_ok(reports))
    return _labelled(Final(tf=float(d.tf), source=source, finish=FinishStatus.FALLBACK, finish_reason="",
                           answer=ans, replay=rep, necessary=NecessaryConditions.unchecked("no finish"),
                           switch_times={c: [] for c in problem.controls}, candidates=(), verified=verified,
                           proven=False, seconds=float(d.seconds), constraints=reports), rows, why)


def _conclude(fin: Final, why: str) -> tuple[Status, str]:
    worst = worst_violation(fin.constraints)
    if fin.proven:
        return Status.CONVERGED, (f"every constraint holds on [0, tf] (worst {worst:.1e} of its scale)"
                                  if fin.constraints else "")
    if fin.source in ("direct", TIGHTENED):
        whose = ("direct candidate's control" if fin.source == "direct" else
                 "direct NLP's control with its path constraints tightened")
        return Status.UNVERIFIED, (f"unverified: the junction-time finish failed ({why}); the answer is the "
                                   f"{whose}, which misses the target by "
                                   f"{fin.replay.miss_text()} and violates a constraint by {worst:.1e} in the replay")
    return Status.UNVERIFIED, f"unverified: {'; '.join(fin.necessary.failures) or 'the replay misses the target'}"

