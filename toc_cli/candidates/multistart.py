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

Each seed goes to :func:`toc_cli.evaluate.evaluate` (made feasible at its T
by bounded least squares on the switch times, then tf minimized by the
finish, the control replayed and the necessary conditions checked).
Starts run in parallel over the cores; every start's candidate goes to the
pool of toc_cli.solve.choose like any other.  The loop's own result is start 0.
"""

from __future__ import annotations

import itertools
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from ..model.flow import Flow
from ..model.problem import Problem, problem_from_text
from ..model.structure import BangBang, from_lists, opposite
from ..settings import DEFAULT, SolveOptions, Tuning
from .evaluate import Candidate, Policy, evaluate


@dataclass(frozen=True)
class Start:
    """One start of the multistart (one row of ``/multistart``)."""

    index: int
    origin: str
    ok: bool                 # the replay verifies it
    tf: float
    terminal_miss: float
    consistent: bool         # the necessary conditions do not refute it
    n_switches: int
    structure: str
    reason: str
    seconds: float
    values: list | None = None
    switches: list | None = None

    @property
    def accepted(self) -> bool:
        return self.ok and self.consistent

    @classmethod
    def of(cls, problem: Problem, cand: Candidate) -> "Start":
        """The table row of a start's evaluated candidate."""
        index, bb = cand.start, cand.structure
        if bb is None:
            return cls(index=index, origin=cand.source, ok=False, tf=float("nan"), terminal_miss=float("inf"),
                       consistent=False, n_switches=cand.seed.n_switches, structure=cand.seed.label(problem),
                       reason=cand.reason, seconds=cand.seconds)
        lists = bb.as_lists()
        return cls(index=index, origin=cand.source, ok=cand.verified, tf=bb.tf,
                   terminal_miss=cand.replay.terminal_miss, consistent=cand.consistent,
                   n_switches=bb.n_switches, structure=bb.label(problem), reason=cand.reason,
                   seconds=cand.seconds, values=lists["values"], switches=lists["switches"])


def _k_order(k0: int, kmax: int) -> list[int]:
    """k0, k0−1, k0+1, k0−2, ... within [0, kmax]."""
    out = [k0]
    for d in range(1, kmax + 1):
        for k in (k0 - d, k0 + d):
            if 0 <= k <= kmax and k not in out:
                out.append(k)
    return out


def _grid(problem: Problem, base: BangBang, tuning: Tuning) -> list:
    """(fraction of tf, per control (k, first value)) in the order they are tried."""
    st = tuning.search
    per_control = []
    for i, bounds in enumerate(problem.bounds):
        ks = _k_order(len(base.switches[i]),
                      2 * problem.n + 1)[: (st.k_single if problem.m == 1 else st.k_multi)]
        first0 = base.values[i][0]
        per_control.append([(k, f) for k in ks for f in (first0, opposite(bounds, first0))])
    return [(frac, c) for frac in st.t_fractions for c in itertools.product(*per_control)]


def structure_seeds(problem: Problem, base: BangBang, K: int, seed: int,
                    tuning: Tuning = DEFAULT) -> list[tuple[str, BangBang]]:
    """K − 1 seeds: the deterministic grid, then random arc lengths (see module doc)."""
    rng = np.random.default_rng(seed)
    grid = _grid(problem, base, tuning)
    seeds: list[tuple[str, BangBang]] = []
    j = 0
    while len(seeds) < K - 1 and grid:
        frac, combo = grid[j % len(grid)]
        T = frac * base.tf
        jitter = j >= len(grid)
        values, switches, label = [], [], []
        for i, (k, first) in enumerate(combo):
            other = opposite(problem.bounds[i], first)
            w = rng.uniform(*tuning.search.jitter, k + 1) if jitter else np.ones(k + 1)
            values.append([first if a % 2 == 0 else other for a in range(k + 1)])
            switches.append(T * np.cumsum(w)[:-1] / np.sum(w))
            label.append(f"{k}{'+' if first == problem.bounds[i][1] else '-'}")
        origin = f"{'random' if jitter else 'grid'} k={','.join(label)} T={frac:g}*tf_loop"
        seeds.append((origin, from_lists(values, switches, T)))
        j += 1
    return seeds


#: The multistart's policy: every seed is made feasible first, no loop to compare with.
POLICY = Policy(feasible_first=True, replay_grid=False)


# ---- worker side ---------------------------------------------------------------------------
# One problem and compiled flow per worker process, set by the pool's initializer: a keyed
# cache by design (one solve's multistart owns the pool), not state shared between solves.

_WORKER: dict = {}


def _init_worker(source_text: str, overrides: list[str], tuning: Tuning):
    p = problem_from_text(source_text, overrides)
    _WORKER.update(problem=p, flow=Flow(p, tuning.roundoff), tuning=tuning)


def _evaluate_seed(args) -> Candidate:
    index, origin, lists = args
    p = _WORKER["problem"]
    seed = from_lists(lists["values"], lists["switches"], lists["tf"])
    cand = evaluate(p, seed, POLICY, source=origin, flow=_WORKER["flow"], tuning=_WORKER["tuning"])
    return replace(cand, start=index, listed=False)


def multistart(problem: Problem, base: BangBang, opts: SolveOptions) -> list[Candidate]:
    """Evaluate K − 1 seeded starts in parallel (the loop's result is start 0)."""
    K = opts.multistart
    if K <= 1:
        return []
    seeds = structure_seeds(problem, base, K, opts.seed, opts.tuning)
    tasks = [(i + 1, origin, bb.as_lists()) for i, (origin, bb) in enumerate(seeds)]
    workers = max(1, min(len(tasks), opts.workers or os.cpu_count() or 1))
    if workers == 1:
        _WORKER.update(problem=problem, flow=Flow(problem, opts.tuning.roundoff), tuning=opts.tuning)
        return [_evaluate_seed(t) for t in tasks]
    with ProcessPoolExecutor(max_workers=workers, initializer=_init_worker,
                             initargs=(problem.source_text, list(opts.overrides), opts.tuning)) as ex:
        return list(ex.map(_evaluate_seed, tasks))
