"""The solve pipeline: problem -> linear model -> warm start -> PMP system -> loop."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
import sympy as sp

from .errors import SolveError
from .loop import LoopResult, run_loop
from .pmp import PMPSystem, derive, linearize, sign_arguments
from .problem import Problem
from .warmstart import WarmStart, three_step

#: Warm-start controls beyond this multiple of a bound trigger a warning.
BOUND_WARN_RATIO = 2.0


#: Times ``solver.tf0`` is doubled when the TPBVP has no solution at tf0 itself.
MAX_TF0_DOUBLINGS = 4
#: Terminal miss below which a replayed control counts as verified.
VERIFY_TOL = 1e-8
#: Largest fraction of tf away from the bounds at which the fast strategy tries the finish.
HANDOFF_INTERIOR = 0.4
#: The fast strategy gives up on a hand-off whose structure needs a tf this much above the loop's ...
HANDOFF_TF_CAP = 0.02
#: ... and on one that still misses the target by this much (relative to 1 + max|x0|, |xf|)
#: after the finish's restoration steps (right structures reach ~1e-5 or less).
HANDOFF_RESTORE_MISS = 1e-3
#: A finished tf more than this fraction above the loop's is a wrong local solution (but see
#: :func:`_worse_than_loop` for sign() problems).
LOOP_TF_SLACK = 1e-3
#: Terminal tolerance and integration tolerance of the eq. 32 comparison finish.
SMOOTHED_TOL = 1e-9
SMOOTHED_RTOL = 1e-9
#: Points on which the loop's control is sampled to read its switching structure.
SAMPLES = 20001
#: A bumped structure that failed is tried again once the loop's tf is this much lower.
BUMP_RETRY = 0.01
#: The fast strategy's loop on sign() problems first runs on eq. 32's κ times this: a
#: softer smoothing has easier TPBVPs (fewer κ homotopies) and the same switching
#: structure, which is all the finish (on the true sign()) needs from the loop.
FAST_KAPPA_SCALE = 0.1


@dataclass
class Final:
    """The answer after the loop: finished bang-bang solution or the loop's own.

    Attributes
    ----------
    tf : float
        The final answer.
    source : str
        ``finish`` or ``loop``.
    finish : str
        ``ok``, ``off`` or ``fallback: <reason>``.
    bb : BangBang or None
        Arc values and switch times when the finish succeeded.
    replay : Replay
        The final control replayed through the original dynamics.
    necessary : dict
        PMP checks (``finish.check_necessary``).
    """

    tf: float
    source: str
    finish: str
    bb: object
    replay: object
    necessary: dict
    switch_times: dict
    seconds: float = 0.0
    smoothed: dict | None = None
    starts: list = field(default_factory=list)

    @property
    def verified(self) -> bool:
        return self.replay is not None and self.replay.terminal_miss <= VERIFY_TOL


@dataclass
class SolveOutcome:
    """Everything one ``toc solve`` produced."""

    problem: Problem
    system: PMPSystem
    warm: WarmStart
    linear_model: tuple[np.ndarray, np.ndarray]
    loop: LoopResult
    seconds: float
    warnings: list[str] = field(default_factory=list)
    final: Final | None = None

    @property
    def status(self) -> str:
        return self.loop.status

    @property
    def tf(self) -> float | None:
        return self.final.tf if self.final is not None else self.loop.tf


def warm_start(problem: Problem, linear_model=None) -> tuple[WarmStart, tuple, list[str]]:
    """Three-step warm start (eqs 13–16) at tf0 plus the bound check."""
    A, B = linear_model if linear_model is not None else linearize(problem)
    cfg = problem.solver
    xf = [v if v is not None else 0.0 for v in problem.final]
    fixed = [v is not None for v in problem.final]
    try:
        ws = three_step(A, B, cfg.R, problem.initial, xf, cfg.tf0, fixed=fixed)
    except RuntimeError as exc:
        raise SolveError(f"warm start failed: {exc}; try another solver.tf0") from None
    if not np.all(np.isfinite(ws.x)) or not np.all(np.isfinite(ws.p)):
        raise SolveError("warm start produced non-finite values; check linear_model and solver.tf0")
    notes = []
    lo = [b[0] for b in problem.bounds]
    hi = [b[1] for b in problem.bounds]
    ratio = ws.bound_ratio(lo, hi)
    for c, r in zip(problem.controls, ratio):
        if r > BOUND_WARN_RATIO:
            notes.append(f"warm start: control {c} reaches {r:.1f}x its bound at tf0 = {cfg.tf0:g}; "
                         f"raise solver.tf0")
    return ws, (A, B), notes


def dynamics_funcs(problem: Problem) -> list:
    """One compiled function f_i(x, u) per dynamics expression (for :func:`check_finite`)."""
    args = [*problem.x_syms, *problem.u_syms]
    return [sp.lambdify(args, e, modules="numpy") for e in problem.dynamics]


def check_finite(problem: Problem, t, X, U, where: str, funcs=None) -> None:
    """Raise a SolveError naming the first dynamics expression that is not finite.

    ``X`` (n, k) and ``U`` (m, k) are states and controls at the times ``t``
    (k,); ``where`` says what they are ("at the initial state", ...);
    ``funcs`` from :func:`dynamics_funcs` (compiled here when not given).
    """
    t = np.atleast_1d(np.asarray(t, float))
    X = np.asarray(X, float).reshape(problem.n, -1)
    U = np.asarray(U, float).reshape(problem.m, -1)
    for name, e, f in zip(problem.states, problem.dynamics, funcs or dynamics_funcs(problem)):
        with np.errstate(all="ignore"):
            try:
                v = np.broadcast_to(np.asarray(f(*X, *U), dtype=complex), t.shape)
            except (ZeroDivisionError, OverflowError, ValueError):
                v = np.full(t.shape, np.nan, dtype=complex)
        bad = ~np.isfinite(v) | (np.abs(v.imag) > 1e-12 * np.maximum(1.0, np.abs(v.real)))
        if bad.any():
            k = int(np.argmax(bad))
            xs = ", ".join(f"{a} = {b:.6g}" for a, b in zip(problem.states, X[:, k]))
            us = ", ".join(f"{a} = {b:.6g}" for a, b in zip(problem.controls, U[:, k]))
            raise SolveError(f"dynamics.{name} = {sp.sstr(e)} is not a finite real number {where}, "
                             f"t = {t[k]:.6g} ({xs}; {us}): the dynamics are singular there; "
                             f"move the initial state or regularize the expression")


def sign_vplus(problem: Problem, ws: WarmStart) -> dict:
    """v⁺ = max_t |v(t)| over the warm start for every sign(v) (eq. 32)."""
    out = {}
    for a in sign_arguments(problem):
        f = sp.lambdify(problem.x_syms, a, modules="numpy")
        v = np.broadcast_to(np.asarray(f(*ws.x), float), ws.t.shape)
        vp = float(np.max(np.abs(v)))
        out[a] = vp if vp > 0 else 1.0
    return out


def solve_problem(problem: Problem, on_attempt=None, finish: bool = True, multistart: int = 1,
                  seed: int = 0, workers: int | None = None, overrides=None,
                  strategy: str = "fast") -> SolveOutcome:
    """Warm start, PMP system, Fig. 1 loop, then the finish, multistart and replay.

    ``strategy``: ``paper`` runs the verbatim Fig. 1 loop to δ <= α, then the
    finish; ``fast`` grows the step after successes and hands over to the
    finish as soon as the loop's control is bang-bang enough for the finish
    to succeed and pass the replay (see :func:`toc_cli.loop.run_loop`).
    Without the finish, ``fast`` only grows the step.
    """
    t0 = time.perf_counter()
    earlier: list = []                                  # BVP attempts at tf0 values that failed
    growth: list[str] = []
    tf0_given = problem.solver.tf0
    lo = np.array([b[0] for b in problem.bounds])
    hi = np.array([b[1] for b in problem.bounds])
    x0 = np.asarray(problem.initial, float)
    funcs = dynamics_funcs(problem)
    check_finite(problem, np.zeros(3), np.tile(x0[:, None], 3), np.stack([lo, hi, (lo + hi) / 2], axis=1),
                 "at the initial state", funcs)
    lm = None
    for k in range(MAX_TF0_DOUBLINGS + 1):
        ws, lm, notes = warm_start(problem, lm)          # the linear model is derived once
        check_finite(problem, ws.t, ws.x, np.clip(ws.u, lo[:, None], hi[:, None]),
                     f"on the warm start at tf0 = {problem.solver.tf0:g}", funcs)
        vplus = sign_vplus(problem, ws)
        system = derive(problem, vplus=vplus, linear_model=lm)
        holder: dict = {}
        handoff = _make_handoff(problem, system, holder) if (finish and strategy == "fast") else None
        soft = handoff is not None and system.kappa.size > 0
        loop = run_loop(problem, system, ws, on_attempt=on_attempt, strategy=strategy, handoff=handoff,
                        kappa_scale=FAST_KAPPA_SCALE if soft else 1.0)
        if soft and not loop.handed_off and loop.status != "interrupted":
            # the softer smoothing did not lead to a finish: the loop again on eq. 32's κ
            first = loop
            loop = run_loop(problem, system, ws, on_attempt=on_attempt, strategy=strategy,
                            handoff=_make_handoff(problem, system, holder))
            loop.attempts = first.attempts + loop.attempts
            notes.append(f"fast strategy: the loop on κ·{FAST_KAPPA_SCALE:g} ended without a finish "
                         f"({first.message}); ran it again on eq. 32's κ")
        elif soft and loop.handed_off:
            loop.message += f"; loop on κ·{FAST_KAPPA_SCALE:g}, the finish on the true sign()"
        if loop.best is not None or loop.status == "interrupted" or k == MAX_TF0_DOUBLINGS:
            break
        # no solution at tf0 itself: the target may not be reachable that fast
        tf0 = problem.solver.tf0
        growth.append(f"no solution at solver.tf0 = {tf0:g}; doubled it to {2 * tf0:g}")
        earlier += loop.attempts
        problem = replace(problem, solver=replace(problem.solver, tf0=2 * tf0))
    if earlier:
        loop.attempts = earlier + loop.attempts
        if loop.best is None and loop.status != "interrupted":
            nan = [a.message for a in loop.attempts if a.message.startswith("non-finite")]
            loop.message = (f"solver.tf0: no solution at {tf0_given:g} nor after {MAX_TF0_DOUBLINGS} "
                            f"doublings up to {problem.solver.tf0:g}: the target may be unreachable "
                            f"with these bounds, or the warm start too far off; check final and bounds, "
                            f"or try another solver.R or linear_model"
                            + (f"; the last solve produced a {nan[-1]}" if nan else ""))
    notes = growth + notes
    out = SolveOutcome(problem=problem, system=system, warm=ws, linear_model=lm, loop=loop,
                       seconds=0.0, warnings=notes)
    if loop.best is not None and loop.status != "interrupted":
        try:
            out.final = finish_and_verify(out, finish=finish and loop.status == "converged",
                                          pre=holder.get("result") if loop.handed_off else None)
            if multistart > 1 and loop.status == "converged":
                global_search(out, multistart, seed, workers, overrides)
        except KeyboardInterrupt:
            # keep what the loop found (and a finished answer, if there is one)
            loop.status = "interrupted"
            loop.message = "interrupted after the loop; the result is the best verified so far"
    out.seconds = time.perf_counter() - t0
    return out


def global_search(outcome: SolveOutcome, K: int, seed: int, workers=None, overrides=None) -> None:
    """``--multistart K``: seeded structures into the finish; keep the best verified."""
    from .finish import BangBang, check_necessary, read_structure
    from .flow import Flow
    from .multistart import best_start, multistart
    from .verify import replay_bang_bang

    fin = outcome.final
    p = outcome.problem
    if fin.bb is not None:
        base = fin.bb
    else:
        b = outcome.loop.best
        base, _ = read_structure(p, *sampled_control(outcome.system, b), b.tf)
        if base is None:
            fin.starts = []
            return
    starts = multistart(p, base, K, seed, workers=workers, overrides=overrides)
    fin.starts = starts
    best = best_start(starts)
    if best is None or (fin.verified and best.tf >= fin.tf - 1e-9 * fin.tf):
        return
    bb = BangBang(values=[np.asarray(v) for v in best.values],
                  switches=[np.asarray(s) for s in best.switches], tf=best.tf)
    fin.replay = replay_bang_bang(p, bb.values, bb.switches, bb.tf)
    fin.bb = bb
    fin.tf = bb.tf
    fin.source = f"multistart start {best.index} ({best.origin})"
    fin.switch_times = {c: [float(t) for t in sw] for c, sw in zip(p.controls, bb.switches)}
    try:
        fin.necessary = check_necessary(p, Flow(p), bb)
    except Exception as exc:  # a report, never fatal
        fin.necessary = {"checked": False, "reason": f"check failed: {exc}"}


def sampled_control(system: PMPSystem, sol, num: int = SAMPLES):
    """(t, u): the saturated control of a loop solution on ``num`` uniform times."""
    eta = np.linspace(0.0, 1.0, num)
    u, _ = system.control(sol.sol(eta), sol.R)
    return eta * sol.tf, u


def _worse_than_loop(problem: Problem, tf: float, loop_tf: float, necessary: dict | None = None) -> bool:
    """A finished tf above the loop's (by LOOP_TF_SLACK) is a wrong local solution.

    Not with sign() when the necessary conditions hold: the loop solved the
    eq. 32 model, whose optimum may be faster.  ``necessary=None``: not checked
    yet (then only a problem without sign() is decided).
    """
    if tf <= loop_tf * (1 + LOOP_TF_SLACK):
        return False
    if not problem.uses_sign:
        return True
    return necessary is not None and not necessary.get("consistent")


@dataclass
class HandOff:
    """What the fast strategy's hand-off already did, for :func:`finish_and_verify`."""

    guess: object                  # the structure read from the loop (BangBang)
    result: object                 # finish.FinishResult
    necessary: dict
    replay: object                 # verify.Replay of the finished control
    smoothed: Background | None    # the eq. 32 comparison finish, running on another core


def loop_control(outcome: SolveOutcome):
    """The loop's saturated control as a function of physical time."""
    b = outcome.loop.best

    def u(t):
        return outcome.system.control(b.sol(np.array([t / b.tf])), b.R)[0][:, 0]

    return u


def _make_handoff(problem: Problem, system: PMPSystem, holder: dict):
    """The fast strategy's test: does the finish succeed from this loop solution?"""
    from .finish import check_necessary, read_structure, solve_bang_bang, with_bumps
    from .flow import Flow
    from .verify import replay_bang_bang

    tried: set = set()
    bumped: dict = {}                    # bumped structure -> the loop's tf when last tried
    flow_box: list = []
    kappa = system.kappa.copy()          # eq. 32's κ (the loop may run on a softer one)

    def handoff(best) -> bool:
        t, u = sampled_control(system, best)
        guess, why = read_structure(problem, t, u, best.tf, max_interior=HANDOFF_INTERIOR)
        if guess is None:
            return False
        # the structure read (each tried once), then the one with the arcs that the
        # control's bumps announce (tried again once tf has dropped by BUMP_RETRY;
        # a bumped try does not block the same structure read later)
        for cand, bump in ((guess, False), (with_bumps(problem, t, u, guess), True)):
            if cand is None:
                continue
            key = tuple(tuple(v) for v in cand.values)
            if key in tried or (bump and best.tf > bumped.get(key, np.inf) * (1 - BUMP_RETRY)):
                continue
            if bump:
                bumped[key] = best.tf
            else:
                tried.add(key)
            jobs: list = []
            ok = False
            try:
                ok = finish_from(best, cand, jobs)
            finally:
                if not ok:
                    for job in jobs:
                        job.cancel()
            if ok:
                return True
        return False

    def finish_from(best, guess, jobs) -> bool:
        if not flow_box:
            flow_box.append(Flow(problem))
        flow = flow_box[0]
        res = solve_bang_bang(problem, guess, flow, slsqp=False, max_newton=10,
                              tf_cap=best.tf * (1 + HANDOFF_TF_CAP), restore_miss=HANDOFF_RESTORE_MISS)
        # the loop's model may differ (eq. 32 smoothing, the linear model's B in
        # eq. 18), so the finish may end slightly above the loop's tf
        if not res.ok or _worse_than_loop(problem, res.bb.tf, best.tf):
            return False
        bb = res.bb
        if problem.uses_sign:
            # the eq. 32 comparison finish, from this answer (it is near), on another
            # core while this one replays and checks
            jobs.append(Background(finish_smoothed, problem, system, kappa, bb,
                                   failed={"tf": None, "finish": "fallback: the comparison finish died"}))
        rep = replay_bang_bang(problem, bb.values, bb.switches, bb.tf)
        if not rep.terminal_miss <= VERIFY_TOL:
            return False
        nec = check_necessary(problem, flow, bb)
        if (nec.get("checked") and not nec.get("consistent")) or _worse_than_loop(problem, bb.tf, best.tf, nec):
            return False
        holder["result"] = HandOff(guess=guess, result=res, necessary=nec, replay=rep,
                                   smoothed=jobs[0] if jobs else None)
        return True

    return handoff


def finish_and_verify(outcome: SolveOutcome, finish: bool = True, pre: HandOff | None = None) -> Final:
    """Exact bang-bang finish (with fallback to the loop), then the replay."""
    from .finish import check_necessary, read_structure, solve_bang_bang
    from .flow import Flow
    from .verify import replay, replay_bang_bang

    t0 = time.perf_counter()
    p = outcome.problem
    b = outcome.loop.best
    status = "off"
    bb = guess = rep = None
    necessary: dict = {}
    if finish and pre is not None:      # the fast strategy's hand-off already finished
        guess, bb, necessary, rep, status = pre.guess, pre.result.bb, pre.necessary, pre.replay, "ok"
    elif finish:
        guess, why = read_structure(p, *sampled_control(outcome.system, b), b.tf)
        if guess is None:
            status = f"fallback: {why}"
        else:
            flow = Flow(p)
            res = solve_bang_bang(p, guess, flow)
            if not res.ok and flow.target_zero.any():
                res = solve_bang_bang(p, guess, flow, end_guard=0.0)    # without the end guard
            if not res.ok:
                status = f"fallback: {res.reason}"
            else:
                try:
                    necessary = check_necessary(p, flow, res.bb)
                except Exception as exc:  # the checks are a report, never fatal
                    necessary = {"checked": False, "reason": f"check failed: {exc}"}
                if _worse_than_loop(p, res.bb.tf, b.tf, necessary):
                    status = (f"fallback: the bang-bang solution ({res.bb.tf:.8g}) is worse than "
                              f"the loop's tf ({b.tf:.8g})")
                    necessary = {}
                else:
                    bb = res.bb
                    status = "ok"
    smoothed = None
    if finish and guess is not None and p.uses_sign:
        if pre is not None and pre.smoothed is not None:
            smoothed = pre.smoothed.result()    # started by the hand-off, on another core
        else:
            # from the true-sign answer when there is one: the eq. 32 optimum is near it
            smoothed = finish_smoothed(p, outcome.system, outcome.system.kappa,
                                       bb if bb is not None else guess)
    if bb is not None:
        if rep is None:                 # (the hand-off already replayed this control)
            rep = replay_bang_bang(p, bb.values, bb.switches, bb.tf)
        tf, source = bb.tf, "finish"
        switch_times = {c: [float(t) for t in sw] for c, sw in zip(p.controls, bb.switches)}
        if not rep.terminal_miss <= VERIFY_TOL:
            # the finish converged on its own model, but the replay does not reach the target
            status = (f"fallback: the finished control misses the target by {rep.terminal_miss:.1e} "
                      f"in the replay")
            bb, necessary = None, {}
    if bb is None:
        grid = np.union1d(np.linspace(0.0, b.tf, 2001), b.t)
        rep = replay(p, loop_control(outcome), b.tf, max_step=b.tf / 4000, grid=grid)
        tf, source = b.tf, "loop"
        switch_times = loop_switch_times(outcome)
    return Final(tf=float(tf), source=source, finish=status, bb=bb, replay=rep, necessary=necessary,
                 switch_times=switch_times, seconds=time.perf_counter() - t0, smoothed=smoothed)


def smoothed_problem(problem: Problem, system: PMPSystem, kappa) -> Problem:
    """The problem with sign(v) replaced by eq. 32's (2/π)·atan(κ·v), κ = k·v⁺."""
    import dataclasses

    kap = {sp.Symbol(f"kappa_{j}", positive=True): float(k) for j, k in enumerate(kappa)}
    dyn = tuple(sp.sympify(e).xreplace(kap) for e in system.f_sym)
    return dataclasses.replace(problem, dynamics=dyn)


def finish_smoothed(problem: Problem, system: PMPSystem, kappa, guess) -> dict:
    """Bang-bang finish on the smoothed model (eq. 32, steepness ``kappa``), for
    comparison with the loop."""
    from .finish import solve_bang_bang
    from .verify import replay_bang_bang

    ps = smoothed_problem(problem, system, kappa)
    # a comparison to ~1e-9: the steep atan makes tight integration of this model costly
    res = solve_bang_bang(ps, guess, tol=SMOOTHED_TOL, rtol=SMOOTHED_RTOL)
    if not res.ok:
        return {"tf": None, "finish": f"fallback: {res.reason}"}
    bb = res.bb
    rep = replay_bang_bang(ps, bb.values, bb.switches, bb.tf, on_grid=False)
    return {"tf": bb.tf, "finish": "ok", "terminal_miss": rep.terminal_miss,
            "switch_times": {c: [float(t) for t in sw] for c, sw in zip(ps.controls, bb.switches)},
            "kappa": [float(k) for k in kappa]}


class Background:
    """``fn(*args)`` in a forked child process, so that it runs on another core.

    Runs synchronously where a child cannot be forked (no fork start method,
    or inside a daemonic worker process).  ``result()`` waits for the value;
    ``cancel()`` kills the child.  A child that dies, or does not answer within
    ``timeout`` seconds, yields ``failed``.  The child writes nothing: its
    stdout and stderr go to /dev/null (a lock that another thread of the
    parent held at the fork, e.g. the live display's, is never taken).
    """

    def __init__(self, fn, *args, failed=None, timeout: float = 600.0):
        import multiprocessing as mp
        import warnings

        self._proc = None
        self._value = None
        self._failed = failed
        self._timeout = timeout
        if "fork" not in mp.get_all_start_methods() or mp.current_process().daemon:
            self._value = fn(*args)
            return
        ctx = mp.get_context("fork")
        self._recv, send = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_child, args=(send, fn, args, failed), daemon=True)
        with warnings.catch_warnings():
            # Python >= 3.12 warns about fork() in a process with threads; see above
            warnings.simplefilter("ignore", DeprecationWarning)
            self._proc.start()
        send.close()

    def result(self):
        if self._proc is None:
            return self._value
        try:
            if not self._recv.poll(self._timeout):       # no answer in time
                self.cancel()
                return dict(self._failed or {}, reason=f"no answer within {self._timeout:g} s")
            value = self._recv.recv()
        except EOFError:                # the child died
            value = self._failed
        except BaseException:
            self.cancel()
            raise
        self._proc.join()
        self._proc = None
        self._value = value
        return value

    def cancel(self) -> None:
        if self._proc is not None:
            self._proc.kill()
            self._proc.join()
            self._proc = None


def _child(send, fn, args, failed) -> None:
    import os
    import sys
    import warnings

    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    sys.stdout = sys.stderr = open(os.devnull, "w")
    warnings.simplefilter("ignore")
    try:
        value = fn(*args)
    except Exception as exc:             # reported by the parent, never fatal
        value = dict(failed or {}, reason=f"{type(exc).__name__}: {exc}")
    try:
        send.send(value)
    finally:
        os._exit(0)                      # no atexit handlers, no flush of inherited buffers


def loop_switch_times(outcome: SolveOutcome) -> dict:
    """Approximate switch times of the loop's control (midpoint crossings)."""
    t, u = sampled_control(outcome.system, outcome.loop.best)
    out = {}
    for i, c in enumerate(outcome.problem.controls):
        lo, hi = outcome.problem.bounds[i]
        mid = (lo + hi) / 2
        up = u[i] > mid
        k = np.flatnonzero(up[1:] != up[:-1])
        out[c] = [float(t[j]) for j in k]
    return out
