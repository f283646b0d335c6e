"""``toc sweep``: one problem over a Cartesian grid of overridden YAML values.

The grid is walked in snake order (the last key fastest, every other line
reversed), so consecutive points are neighbours, and cut into contiguous
lanes of chunks; a chunk is one task on the local process pool or a Dask
worker, and a lane's next chunk starts from the solutions of the one before.
Inside a chunk each point is first tried from its neighbour's bang-bang
solution: the switch times are made feasible for the new point, the finish
lowers tf, and the answer is kept only when the replay verifies it and the
necessary conditions of the minimum principle hold.  A point none of them
reaches waits for the end of its chunk (more of its neighbours are solved by
then) and is tried again, with SLSQP as well; only then does it get the full
pipeline (warm start, Fig. 1 loop, finish).

The result is one HDF5 file (``kind = "sweep"``) holding the grid axes and,
per point, tf, status, terminal miss, BVP solves, switch count and source.
It is rewritten atomically after every chunk, so an interrupted sweep keeps
every finished point.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import replace
from itertools import product

import numpy as np

from .. import __version__
from ..candidates.evaluate import Policy, evaluate
from ..errors import InputError, TocError
from ..model.structure import BangBang, with_end_arc, without_end_arc
from ..settings import DEFAULT, SolveOptions, Tuning
from ..solve.result import Status
from .batch import Execution

#: Largest number of grid points of one sweep (an input limit, not tuning).
MAX_POINTS = 100_000
STATUSES = ("converged", "unverified", "timeout", "failed", "input error", "error", "not run")


def parse_grid(items: list[str]) -> list[tuple[str, np.ndarray]]:
    """``KEY=START:STOP:COUNT`` items → [(key, values)]."""
    if not items:
        raise InputError("--grid", "give at least one --grid KEY=START:STOP:COUNT")
    axes, seen = [], set()
    for item in items:
        if "=" not in item:
            raise InputError("--grid", f"expected KEY=START:STOP:COUNT, got {item!r}")
        key, spec = (s.strip() for s in item.split("=", 1))
        parts = spec.split(":")
        if not key or len(parts) != 3:
            raise InputError("--grid", f"expected KEY=START:STOP:COUNT, got {item!r}")
        try:
            start, stop = float(parts[0]), float(parts[1])
            count = int(parts[2])
        except ValueError:
            raise InputError("--grid", f"{key}: START and STOP must be numbers and COUNT an integer, "
                                       f"got {spec!r}") from None
        if not (math.isfinite(start) and math.isfinite(stop)):
            raise InputError("--grid", f"{key}: START and STOP must be finite")
        if count < 1:
            raise InputError("--grid", f"{key}: COUNT must be at least 1, got {count}")
        if key in seen:
            raise InputError("--grid", f"{key} is given twice")
        seen.add(key)
        axes.append((key, np.linspace(start, stop, count)))
    n = math.prod(len(v) for _, v in axes)
    if n > MAX_POINTS:
        raise InputError("--grid", f"{n} grid points (limit {MAX_POINTS})")
    return axes


def snake(shape: tuple[int, ...]) -> list[tuple[int, ...]]:
    """Grid indices in boustrophedon order: consecutive indices differ in one coordinate by one."""
    if len(shape) == 1:
        return [(i,) for i in range(shape[0])]
    out = []
    for k, head in enumerate(snake(shape[:-1])):
        tail = range(shape[-1]) if k % 2 == 0 else range(shape[-1] - 1, -1, -1)
        out += [(*head, j) for j in tail]
    return out


def lanes(order: list, workers: int, line: int) -> list[list[list]]:
    """The snake cut into ``2 × workers`` contiguous lanes, each cut into chunks (about
    four chunks per worker in all), at line boundaries when there are enough lines.

    A lane's chunks run one after the other, each seeded with the solutions of the one
    before it, which ends next to where it starts: only a lane's first chunk starts
    without solved neighbours.  Lanes run in parallel."""
    n = len(order)
    if n == 0:
        return []
    line = max(line, 1)
    n_lanes = max(1, min(2 * max(workers, 1), n))
    per_lane = 2                                         # chunks per lane: ~4 per worker in all
    unit = line if n // line >= n_lanes * per_lane else 1   # cut at whole lines when possible
    units = [order[i:i + unit] for i in range(0, n, unit)]
    bounds = np.linspace(0, len(units), n_lanes + 1).round().astype(int)
    out = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b <= a:
            continue
        cuts = np.linspace(a, b, min(per_lane, b - a) + 1).round().astype(int)
        out.append([[pt for u in units[c:d] for pt in u] for c, d in zip(cuts[:-1], cuts[1:]) if d > c])
    return out


def chunks(order: list, workers: int, line: int) -> list[list]:
    """Every chunk of :func:`lanes`, in lane order."""
    return [c for lane in lanes(order, workers, line) for c in lane]


def _override(key: str, value: float) -> str:
    return f"{key}={float(value)!r}"


# ---- worker side ---------------------------------------------------------------------------


def neighbour_seeds(problem, prev: BangBang, tuning: Tuning = DEFAULT):
    """The neighbour's structure, then the same with one end of one control edited.

    Across a switching surface of the map an end arc of the optimal structure
    appears (an arc at the other bound, :func:`toc_cli.structure.opposite`) or
    shrinks to nothing; across a curve where both happen at once (the
    harmonic oscillator's switching curve: + − on one side, − + on the other)
    one end loses its arc and the other gains one.  The seeds come in that
    order: no edit, one edit, an edit at each end.
    """
    yield "neighbour", prev
    eps = tuning.search.extra_arc * prev.tf
    for j, (vals, sws) in enumerate(zip(prev.values, prev.switches)):
        if len(vals) == 0:
            continue
        short = len(sws) and (sws[0] <= eps or sws[-1] >= prev.tf - eps)
        add = {} if short else {True: with_end_arc(problem, prev, j, True, eps),
                                False: with_end_arc(problem, prev, j, False, eps)}
        drop = {True: without_end_arc(prev, j, True), False: without_end_arc(prev, j, False)}
        for at_start, name in ((True, "first"), (False, "last")):
            if at_start in add:
                yield f"neighbour + {name} arc", add[at_start]
        for at_start, name in ((True, "first"), (False, "last")):
            if drop[at_start] is not None:
                yield f"neighbour - {name} arc", drop[at_start]
        for at_start, (name, other) in ((True, ("first", "last")), (False, ("last", "first"))):
            d = drop[at_start]
            if d is not None and not short and len(d.values[j]):
                yield f"neighbour - {name} + {other} arc", with_end_arc(problem, d, j, not at_start, eps)


#: A neighbour's structure is close to a solution: no feasibility stage, no SLSQP ...
NEIGHBOUR_POLICY = Policy(slsqp=False, replay_grid=False)
#: ... except, for a point that waited, the nearest neighbour's own structure with the
#: SLSQP fallback: the KKT Newton cannot converge where the answer is an abnormal extremal
#: (p₀ = 0, e.g. on the harmonic oscillator's switching curves), and SLSQP goes near enough
#: for the finish's abnormal system (toc_cli.finish.switching) to end it.
NEIGHBOUR_LAST = Policy(slsqp=True, replay_grid=False)


def _from_neighbour(p, flow, neighbours: list[BangBang], tuning: Tuning, slsqp: bool = True) -> dict | None:
    """Finish a point from its solved neighbours' bang-bang solutions (the previous point of
    the walk first): each one's own structure, then (``slsqp``) the first one's with SLSQP,
    then the edited ones; None when none is accepted."""
    seeds = [list(neighbour_seeds(p, bb, tuning)) for bb in neighbours]
    # every neighbour's own structure, then the edits of the two nearest (each failed
    # edit costs a Newton solve; a point that needs more waits, see sweep_chunk)
    plain = [(*s[0], NEIGHBOUR_POLICY) for s in seeds]
    edits = [(*e, NEIGHBOUR_POLICY) for s in seeds[:2] for e in s[1:]]
    # a point that waited has had its edits tried once: SLSQP before them (the points
    # that wait are mostly abnormal extremals, which no Newton from any seed finishes)
    last = [(f"{seeds[0][0][0]} (SLSQP)", seeds[0][0][1], NEIGHBOUR_LAST)] if slsqp else []
    ordered = plain + last + edits
    for origin, seed, policy in ordered:
        cand = evaluate(p, seed, policy, source=origin, flow=flow, tuning=tuning)
        if cand.accepted:
            bb = cand.structure
            return {"tf": bb.tf, "terminal_miss": cand.replay.terminal_miss, "n_switches": bb.n_switches,
                    "bvp_solves": 0, "source": origin, "status": str(Status.CONVERGED), "message": "", "bb": bb}
    return None


def grid_neighbours(index: tuple, previous: tuple | None, solved: dict, reach: int = 2) -> list[BangBang]:
    """Solutions of the solved points next to ``index`` on the grid: the walk's previous
    point first, then those one step away along any axis, then (where the point one step
    away is not solved: a trivial point at the target, or one still waiting) those up to
    ``reach`` steps away."""
    out = [solved[previous]] if previous in solved else []
    farther = []
    for axis in range(len(index)):
        for step in (-1, 1):
            for k in range(1, reach + 1):
                j = (*index[:axis], index[axis] + k * step, *index[axis + 1:])
                if j in solved:
                    if j != previous:
                        (out if k == 1 else farther).append(solved[j])
                    break
    return out + farther


def _full(p, opts: SolveOptions) -> dict:
    from ..solve.pipeline import solve_problem

    out = solve_problem(p, replace(opts, workers=1))
    fin = out.final
    rec = {"tf": out.tf, "bvp_solves": out.loop.bvp_solves, "source": "full", "status": str(out.status),
           "message": "" if out.status == Status.CONVERGED else out.message,
           "terminal_miss": fin.replay.terminal_miss if fin is not None else float("nan"),
           "n_switches": fin.answer.arcs.n_switches if (fin is not None and fin.answer.arcs is not None) else -1,
           "bb": None}
    if out.status == Status.CONVERGED and fin is not None and fin.answer.bang_bang is not None and fin.verified:
        rec["bb"] = fin.answer.bang_bang
    return rec


def sweep_chunk(source: str, base: list[str], points: list[tuple[tuple, list[str]]],
                opts: SolveOptions, seeds: dict | None = None) -> list[dict]:
    """Solve the points of one chunk in order, each warm started from its solved neighbours
    (``seeds``: index -> bang-bang solution of points solved before, e.g. by the lane's
    previous chunk).  A point that no neighbour's structure reaches by the KKT Newton waits
    for the end of the chunk: by then more of its neighbours are solved (the walk met it
    from a side where the structure changes, e.g. where an arc grows to π on the harmonic
    oscillator and the next one appears); it is tried again from all of them, then with
    SLSQP, then by the full pipeline.  Each converged bang-bang record carries its solution
    as ``bb`` (the next chunk's seeds; not stored in the sweep file)."""
    state = _ChunkState(source, base, opts, dict(seeds or {}))
    out: dict = {}
    waiting = []
    previous = None
    for index, extra in points:
        index = tuple(index)
        rec = state.point(index, extra, previous, last=False)
        if rec is None:
            waiting.append((index, extra))
        else:
            out[index] = rec
        previous = index
    for index, extra in waiting:
        out[index] = state.point(index, extra, None, last=True)
    return [out[tuple(index)] for index, _ in points]


class _ChunkState:
    """What the points of one chunk share: the flows by dynamics, the solved points' bang-bang
    solutions by index, and the time each point has taken so far."""

    def __init__(self, source, base, opts: SolveOptions, solved: dict):
        self.source, self.base, self.opts, self.solved = source, base, opts, solved
        self.flows: dict = {}
        self.spent: dict = {}

    def _flow(self, p):
        from ..model.flow import Flow

        key = (tuple(map(str, p.dynamics)), tuple(map(tuple, p.bounds)))
        if key not in self.flows:
            self.flows[key] = Flow(p, self.opts.tuning.roundoff)
        return self.flows[key].with_problem(p)

    def point(self, index: tuple, extra: list[str], previous, last: bool) -> dict | None:
        """The record of one point; None when it should wait (not ``last``, neighbours tried
        and none accepted)."""
        from ..model.problem import problem_from_text

        opts, t0 = self.opts, time.perf_counter()
        rec = {"index": list(index), "tf": float("nan"), "terminal_miss": float("nan"), "bvp_solves": -1,
               "n_switches": -1, "source": "", "status": "error", "message": ""}
        try:
            p = problem_from_text(self.source, [*self.base, *extra])
            if p.starts_at_target:
                rec.update(tf=0.0, terminal_miss=0.0, n_switches=0, bvp_solves=0, source="trivial",
                           status="converged", message="initial state meets the target")
            else:
                near = grid_neighbours(index, previous, self.solved) if opts.finish else []
                got = _from_neighbour(p, self._flow(p), near, opts.tuning, slsqp=last) if near else None
                if got is None and near and not last:
                    self.spent[index] = time.perf_counter() - t0
                    return None
                got = got or _full(p, opts)
                bb = got.pop("bb")
                if bb is not None:
                    self.solved[index] = bb
                    rec["bb"] = bb
                rec.update(got)
        except TocError as exc:
            rec.update(status="input error" if exc.exit_code == 2 else "failed", message=str(exc))
        except Exception as exc:                      # one bad point never stops the sweep
            rec.update(status="error", message=f"{type(exc).__name__}: {exc}"[:300])
        rec["seconds"] = time.perf_counter() - t0 + self.spent.pop(index, 0.0)
        return rec


# ---- client side ---------------------------------------------------------------------------


class SweepResult:
    """The grid and the per-point arrays, filled as chunks come back."""

    def __init__(self, problem, axes, base):
        self.problem = problem
        self.axes = axes
        self.base = base
        shape = tuple(len(v) for _, v in axes)
        self.shape = shape
        self.tf = np.full(shape, np.nan)
        self.terminal_miss = np.full(shape, np.nan)
        self.bvp_solves = np.full(shape, -1, dtype=np.int64)
        self.n_switches = np.full(shape, -1, dtype=np.int64)
        self.seconds = np.full(shape, np.nan)
        self.status = np.full(shape, "not run", dtype=object)
        self.source = np.full(shape, "", dtype=object)
        self.message = np.full(shape, "", dtype=object)
        self.wall = 0.0
        self.backend = ""

    def add(self, records):
        for r in records:
            i = tuple(r["index"])
            for name in ("tf", "terminal_miss", "bvp_solves", "n_switches", "seconds", "status",
                         "source", "message"):
                getattr(self, name)[i] = r[name]

    def counts(self) -> dict:
        vals, n = np.unique(self.status.astype(str), return_counts=True)
        return {str(v): int(k) for v, k in zip(vals, n)}

    def write(self, path) -> None:
        """Write the sweep file atomically: root attributes, ``/grid`` and the per-point arrays."""
        from ..io.h5meta import dataset, set_attrs
        from ..io.output import atomic_h5

        keys = [k for k, _ in self.axes]

        def fill(h5):
            set_attrs(h5, kind="sweep", problem=self.problem.name, problem_yaml=self.problem.source_text,
                      toc_version=__version__,
                      created=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                      keys=keys, overrides=json.dumps(self.base), wall_seconds=self.wall, backend=self.backend,
                      counts=json.dumps(self.counts()),
                      units=json.dumps(self.problem.units, ensure_ascii=False))
            g = h5.create_group("grid")
            for i, (k, v) in enumerate(self.axes):
                ds = dataset(g, f"axis{i}", v, (f"Values of {k} along axis {i} of the grid.", (k,)),
                             units=key_unit(self.problem, k))
                set_attrs(ds, key=k)
            for name, (text, units) in self._columns().items():
                dataset(h5, name, getattr(self, name), (text, keys), units=units)
            for name, text in POINT_TEXT.items():
                dataset(h5, name, getattr(self, name).astype(str).astype(object), (text, keys))
        atomic_h5(path, fill)

    def _columns(self) -> dict:
        """Numeric per-point arrays: name → (description, units)."""
        t = self.problem.time_unit
        return {"tf": ("Minimum time at each grid point (NaN where none was found).", t),
                "terminal_miss": ("Terminal miss of the replayed answer at each grid point.", None),
                "bvp_solves": ("BVP solves spent at each grid point (0: from the neighbour; -1: not run).",
                               None),
                "n_switches": ("Number of switches of the answer at each grid point (-1: none).", None),
                "seconds": ("Wall seconds spent at each grid point.", "s")}


#: The string arrays of a sweep file and their descriptions.
POINT_TEXT = {"status": "Status of each grid point (converged, unverified, failed, ..., not run).",
              "source": "Where each point's answer comes from (full, neighbour, ..., trivial).",
              "message": "Message of each grid point ('' when converged)."}


def key_unit(problem, key: str) -> str | None:
    """The unit of the value a ``--grid`` key sets: a state's for ``initial.<s>``/``final.<s>``,
    a control's for ``bounds.<c>...``, the time's for ``solver.tf0``; else None."""
    parts = key.split(".")
    if len(parts) == 2 and parts[0] in ("initial", "final") and parts[1] in problem.states:
        return problem.units.get(parts[1])
    if len(parts) >= 2 and parts[0] == "bounds" and parts[1] in problem.controls:
        return problem.units.get(parts[1])
    if key == "solver.tf0":
        return problem.time_unit
    return None


def run_sweep(problem_path, grid: list[str], out, *, run: Execution = Execution(),
              options: SolveOptions | None = None, report=None) -> SweepResult:
    """Solve the grid (``options.overrides``: the ``--set`` items every point starts from);
    write ``out`` after every chunk; return the result."""
    from ..io.files import check_writable
    from ..model.problem import load_problem, read_problem_text

    options = options or SolveOptions()
    base = list(options.overrides)
    workers, scheduler = run.workers, run.scheduler
    axes = parse_grid(grid)
    prob = load_problem(problem_path, base)
    # every grid value must make a valid problem: check the corners before any solving
    for corner in product(*[(v[0], v[-1]) for _, v in axes]):
        load_problem(problem_path, [*base, *[_override(k, c) for (k, _), c in zip(axes, corner)]])
    check_writable(out)
    source = read_problem_text(problem_path)
    res = SweepResult(prob, axes, base)
    workers = workers or os.cpu_count() or 1
    order = snake(res.shape)
    tasks = [[[(idx, [_override(k, v[i]) for (k, v), i in zip(axes, idx)]) for idx in chunk]
              for chunk in lane] for lane in lanes(order, workers, res.shape[-1])]
    report = report or (lambda res, recs: None)
    t0 = time.perf_counter()
    res.backend = scheduler or f"local:{workers}"

    def take(recs):
        res.add(recs)
        res.wall = time.perf_counter() - t0
        res.write(out)
        report(res, recs)

    try:
        if scheduler:
            _run_dask(scheduler, source, base, tasks, options, take)
        else:
            _run_local(workers, source, base, tasks, options, take)
    finally:
        res.wall = time.perf_counter() - t0
        res.write(out)
    return res


def _seeds(records) -> dict:
    """The solutions a chunk hands to the next chunk of its lane."""
    return {tuple(r["index"]): r["bb"] for r in records if r.get("bb") is not None}


def _failed_chunk(chunk, exc) -> list[dict]:
    return [{"index": list(idx), "tf": float("nan"), "terminal_miss": float("nan"), "bvp_solves": -1,
             "n_switches": -1, "source": "", "status": "error",
             "message": f"{type(exc).__name__}: {exc}"[:300], "seconds": float("nan")} for idx, _ in chunk]


def _run_lanes(lanes_, submit, first_done, take):
    """Run the lanes' chunks: every lane's first chunk at once, each next chunk when the one
    before it in its lane is done, seeded with its solutions.  ``submit(chunk, seeds)`` ->
    a future; ``first_done(futures)`` -> the futures that are done (at least one)."""
    running = {}
    for li, lane in enumerate(lanes_):
        if lane:
            running[submit(lane[0], {})] = (li, 0)
    while running:
        for fut in first_done(list(running)):
            li, ci = running.pop(fut)
            try:
                recs = fut.result()
            except Exception as exc:                 # a chunk whose worker kept dying
                recs = _failed_chunk(lanes_[li][ci], exc)
            take(recs)
            if ci + 1 < len(lanes_[li]):
                running[submit(lanes_[li][ci + 1], _seeds(recs))] = (li, ci + 1)


def _run_local(workers, source, base, lanes_, options, take):
    if workers == 1:
        for lane in lanes_:
            seeds: dict = {}
            for chunk in lane:
                recs = sweep_chunk(source, base, chunk, options, seeds)
                take(recs)
                seeds = _seeds(recs)
        return
    pool = ProcessPoolExecutor(max_workers=workers)

    def first_done(futs):
        done, _ = wait(futs, return_when=FIRST_COMPLETED)
        return done

    try:
        _run_lanes(lanes_, lambda chunk, seeds: pool.submit(sweep_chunk, source, base, chunk, options, seeds),
                   first_done, take)
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.kill()
        raise
    pool.shutdown()


def _run_dask(scheduler, source, base, lanes_, options, take):
    from .batch import dask_client

    client, _ = dask_client(scheduler)
    from distributed import wait as dask_wait

    def first_done(futs):
        return dask_wait(futs, return_when="FIRST_COMPLETED").done

    try:
        _run_lanes(lanes_, lambda chunk, seeds: client.submit(sweep_chunk, source, base, chunk, options, seeds,
                                                              pure=False, retries=1),
                   first_done, take)
    finally:
        client.close()


def read_sweep(path) -> dict:
    """The arrays of a sweep file (for plots and tests), strings as ``str`` (old files and new)."""
    import h5py

    from ..io.h5meta import attr_text, read_strings

    with h5py.File(path, "r") as h5:
        if attr_text(h5, "kind", None) != "sweep":
            raise InputError("", f"{path}: not a toc sweep file")
        axes = [(attr_text(h5["grid"][k], "key"), h5["grid"][k][()])
                for k in sorted(h5["grid"], key=lambda s: int(s[4:]))]
        out = {"problem": attr_text(h5, "problem"), "axes": axes,
               "wall_seconds": float(h5.attrs["wall_seconds"]), "backend": attr_text(h5, "backend")}
        for name in ("tf", "terminal_miss", "bvp_solves", "n_switches", "seconds"):
            out[name] = h5[name][()]
        for name in POINT_TEXT:
            out[name] = read_strings(h5[name])
    return out
