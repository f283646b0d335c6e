"""Global search (``--multistart K``): switching structures seeded into the finish.

The loop of Fig. 1 follows one homotopy path and lands on one local optimum
(for the F-8, the five-switch one near 5.73).  Other local optima belong to
other switching structures, so the multistart seeds structures straight into
the exact bang-bang finish:

* a deterministic grid first: for each control a number of switches k (the
  loop's count, then fewer and more), a first arc at either bound, a final
  time T that is a fraction (0.85, 0.7, 0.55, then 1) of the loop's tf (a
  better optimum is a shorter one), and equal arc lengths;
* beyond the grid, the same structures with arc lengths drawn at random
  from ``--seed`` (so a run is reproducible).

Each seed is made feasible at its T by bounded least squares on the switch
times (:func:`toc_cli.finish.feasible_at`), then tf is minimized by the
finish, the control is replayed and the necessary conditions are checked.
Starts run in parallel over the cores; every start's outcome is kept and the
best replay-verified one is the answer.  The loop's own result is start 0.
"""

from __future__ import annotations

import itertools
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from .finish import BangBang, check_necessary, feasible_at, solve_bang_bang
from .flow import Flow
from .problem import Problem, problem_from_text
from .verify import replay_bang_bang

#: Terminal miss below which a start counts as verified.
VERIFY_TOL = 1e-8
#: Fractions of the loop's tf tried as the seed's final time.
T_FRACTIONS = (0.85, 0.7, 0.55, 1.0)


@dataclass
class Start:
    """One start of the multistart (one row of ``/multistart``)."""

    index: int
    origin: str
    ok: bool
    tf: float
    terminal_miss: float
    consistent: bool
    n_switches: int
    structure: str
    reason: str
    seconds: float
    values: list | None = None
    switches: list | None = None


def _k_order(k0: int, kmax: int) -> list[int]:
    """k0, k0−1, k0+1, k0−2, ... within [0, kmax]."""
    out = [k0]
    for d in range(1, kmax + 1):
        for k in (k0 - d, k0 + d):
            if 0 <= k <= kmax and k not in out:
                out.append(k)
    return out


def structure_seeds(problem: Problem, base: BangBang, K: int, seed: int) -> list[tuple[str, BangBang]]:
    """K − 1 seeds: the deterministic grid, then random arc lengths (see module doc)."""
    rng = np.random.default_rng(seed)
    kmax = 2 * problem.n + 1
    per_control = []
    for i, (lo, hi) in enumerate(problem.bounds):
        k0 = len(base.switches[i])
        ks = _k_order(k0, kmax)[: (6 if problem.m == 1 else 3)]
        first0 = base.values[i][0]
        firsts = [first0, lo if first0 == hi else hi]
        per_control.append([(k, f) for k in ks for f in firsts])
    combos = list(itertools.product(*per_control))
    grid = [(frac, c) for frac in T_FRACTIONS for c in combos]
    seeds: list[tuple[str, BangBang]] = []
    j = 0
    while len(seeds) < K - 1 and grid:
        frac, combo = grid[j % len(grid)]
        T = frac * base.tf
        jitter = j >= len(grid)
        values, switches, label = [], [], []
        for i, (k, first) in enumerate(combo):
            lo, hi = problem.bounds[i]
            vals = [first if a % 2 == 0 else (lo if first == hi else hi) for a in range(k + 1)]
            w = rng.uniform(0.3, 1.7, k + 1) if jitter else np.ones(k + 1)
            sw = T * np.cumsum(w)[:-1] / np.sum(w)
            values.append(np.array(vals, float))
            switches.append(sw)
            label.append(f"{k}{'+' if first == hi else '-'}")
        origin = f"{'random' if jitter else 'grid'} k={','.join(label)} T={frac:g}*tf_loop"
        seeds.append((origin, BangBang(values=values, switches=switches, tf=T)))
        j += 1
    return seeds


# ---- worker side ---------------------------------------------------------------------------

_WORKER: dict = {}


def _init_worker(source_text: str, overrides: list[str]):
    p = problem_from_text(source_text, overrides)
    _WORKER["problem"] = p
    _WORKER["flow"] = Flow(p)


def _finish_start(args):
    index, origin, values, switches, tf = args
    p, flow = _WORKER["problem"], _WORKER["flow"]
    return finish_one(p, flow, index, origin, BangBang(values=[np.asarray(v) for v in values],
                                                        switches=[np.asarray(s) for s in switches],
                                                        tf=tf))


def finish_one(p: Problem, flow: Flow, index: int, origin: str, bb: BangBang, *,
               feasible_first: bool = True, slsqp: bool = True) -> Start:
    """Make one seed feasible, finish it, replay it, check the necessary conditions.

    ``feasible_first=False`` skips the feasibility stage, for seeds that are
    already close to a solution (a neighbouring grid point's optimum).
    """
    t0 = time.perf_counter()
    miss = 0.0
    if feasible_first:
        bb, miss = feasible_at(p, flow, bb)
    if not miss < 1e-6:
        return Start(index=index, origin=origin, ok=False, tf=float("nan"), terminal_miss=float("inf"),
                     consistent=False, n_switches=bb.n_switches, structure="|".join(bb.signs(p)),
                     reason=f"no feasible point at T = {bb.tf:.4g} (miss {miss:.1e})",
                     seconds=time.perf_counter() - t0)
    res = solve_bang_bang(p, bb, flow, slsqp=slsqp)
    if not res.ok:
        return Start(index=index, origin=origin, ok=False, tf=float("nan"), terminal_miss=float("inf"),
                     consistent=False, n_switches=bb.n_switches, structure="|".join(bb.signs(p)),
                     reason=res.reason, seconds=time.perf_counter() - t0)
    b = res.bb
    rep = replay_bang_bang(p, b.values, b.switches, b.tf, on_grid=False)
    try:
        nec = check_necessary(p, flow, b)
    except Exception as exc:  # a report, never fatal
        nec = {"checked": False, "reason": str(exc)}
    consistent = bool(nec.get("consistent", not nec.get("checked", False)))
    return Start(index=index, origin=origin, ok=rep.terminal_miss <= VERIFY_TOL, tf=b.tf,
                 terminal_miss=rep.terminal_miss, consistent=consistent, n_switches=b.n_switches,
                 structure="|".join(b.signs(p)), reason="" if consistent else "necessary conditions not met",
                 seconds=time.perf_counter() - t0, values=[v.tolist() for v in b.values],
                 switches=[s.tolist() for s in b.switches])


def multistart(problem: Problem, base: BangBang, K: int, seed: int, workers: int | None = None,
               overrides: list[str] | None = None) -> list[Start]:
    """Run K − 1 seeded starts in parallel (the loop's result is start 0)."""
    if K <= 1:
        return []
    seeds = structure_seeds(problem, base, K, seed)
    tasks = [(i + 1, origin, [v.tolist() for v in bb.values], [s.tolist() for s in bb.switches], bb.tf)
             for i, (origin, bb) in enumerate(seeds)]
    workers = max(1, min(len(tasks), workers or os.cpu_count() or 1))
    if workers == 1:
        _WORKER["problem"] = problem
        _WORKER["flow"] = Flow(problem)
        return [_finish_start(t) for t in tasks]
    with ProcessPoolExecutor(max_workers=workers, initializer=_init_worker,
                             initargs=(problem.source_text, overrides or [])) as ex:
        return list(ex.map(_finish_start, tasks))


def best_start(starts: list[Start]) -> Start | None:
    """The lowest tf among verified starts whose necessary conditions hold."""
    good = [s for s in starts if s.ok and s.consistent]
    return min(good, key=lambda s: s.tf) if good else None
