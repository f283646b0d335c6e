"""HDF5 result files, written atomically (temporary file, flush, fsync, rename).

Layout (see README):

* root attributes ``problem, status, tf, tf_loop, toc_version, created,
  command, problem_yaml, settings`` (JSON: the paper's parameters, the
  options and the tuning), ``message``, ``units`` (JSON);
* ``/trajectory/{t, states, controls, costates}`` — t shape (N,), others
  (N, n) / (N, m), each with a ``names`` attribute;
* ``/warm_start/{t, states, controls, costates}`` — same layout;
* ``/iterations`` — compound table, one row per BVP attempt;
* ``/R_history`` — shape (k, m), R of every accepted solve;
* ``/snapshots/{tf, t_norm, controls}`` — controls of every accepted solve on
  a common normalized grid (for the iteration figures).

Every dataset carries a ``description``, dimension labels and, where the
problem file gives them, ``units``; every string is UTF-8 (``toc_cli.io.h5meta``).
"""

from __future__ import annotations

import datetime as _dt
import json
import sys
from pathlib import Path

import h5py
import numpy as np

from .. import __version__
from ..arrays import sorted_union
from ..jsonout import dumps as strict_json
from ..settings import DEFAULT
from .files import MIN_FREE_BYTES, _atomic, _remove_stale, _tmp_prefix, atomic_text, check_writable  # noqa: F401
from .h5meta import STR, as_text, attr_text, dataset, decode_table, set_attrs, unit_list

SNAPSHOT_GRID = 201


def atomic_h5(path: str | Path, write) -> None:
    """Call ``write(h5file)`` on a temporary file next to ``path``, then rename."""
    def fill(tmp):
        with h5py.File(tmp, "w") as h5:
            write(h5)
            h5.flush()
    _atomic(path, fill)


#: Uniform points added to the loop's mesh in ``/loop/trajectory`` (and an interrupted answer).
LOOP_UNIFORM_POINTS = 1001


def _group(h5, name: str, arrays, problem, what: str, grid: str):
    """A trajectory group: ``t`` (N,), ``states`` (N, n), ``controls`` (N, m), ``costates`` (N, n).

    Parameters
    ----------
    h5 : h5py.Group
        Parent.
    name : str
        Group name.
    arrays : tuple
        (t, states, controls, costates), the last three one row per quantity.
    problem : Problem
        Names and units.
    what : str
        What the trajectory is ("the final answer"), for the descriptions.
    grid : str
        What the time points are, for the description of ``t``.
    """
    t, states, controls, costates = arrays
    g = h5.create_group(name)
    u = problem.units
    dataset(g, "t", np.asarray(t, float), (f"Physical time of {what}: {grid}.", ("sample",)),
            units=problem.time_unit)
    dataset(g, "states", np.asarray(states, float).T, (f"States of {what}, one column per state.",
            ("sample", "state")), units=unit_list(u, problem.states), names=problem.states)
    dataset(g, "controls", np.asarray(controls, float).T, (f"Controls of {what}, one column per control.",
            ("sample", "control")), units=unit_list(u, problem.controls), names=problem.controls)
    dataset(g, "costates", np.asarray(costates, float).T, (f"Costates p of {what}, one column per state.",
            ("sample", "costate")), names=[f"p_{s}" for s in problem.states])
    return g


def loop_trajectory_arrays(outcome):
    """The loop's best solution on its mesh plus a uniform grid (physical time)."""
    b = outcome.loop.best
    eta = sorted_union(b.eta, np.linspace(0.0, 1.0, LOOP_UNIFORM_POINTS))
    y = b.sol(eta)
    u, _ = outcome.system.control(y, b.R)
    n = outcome.problem.n
    return eta * b.tf, y[:n], u, y[n:]


def final_trajectory_arrays(outcome):
    """The final answer on the replay grid: replayed states, controls, costates.

    Costates are the time-optimal ones of the finish (p(tf) = ν) where the
    PMP check computed them, else the loop's (minimum-energy) costates.
    """
    fin = outcome.final
    p = outcome.problem
    t = fin.replay.grid
    x = fin.replay.grid_x
    u = fin.answer.controls(t)               # right-continuous at a switch: the new arc's value
    nec = fin.necessary
    if nec.checked and nec.p is not None:
        lam = np.array([np.interp(t, nec.t, pk) for pk in nec.p])
        src = "finish: time-optimal costate, p(tf) = multiplier of x(tf) = xf, H = 1 + p.f"
    elif outcome.loop.best is not None:
        b = outcome.loop.best
        lam = b.sol(np.clip(t / b.tf, 0, 1))[p.n:]
        src = "loop: minimum-energy costate (eq. 11)"
    else:                                   # a direct answer without a loop solution or PMP check
        lam = np.full((p.n, t.size), np.nan)
        src = "none: the necessary conditions were not computed"
    return t, x, u, lam, src


def iteration_table(attempts, m):
    """``/iterations``: one row per BVP attempt of the loop (string field :data:`STR`)."""
    dt = np.dtype([("n", "i4"), ("i", "i4"), ("tf", "f8"), ("delta", "f8"), ("success", "?"),
                   ("nodes", "i4"), ("max_residual", "f8"), ("seconds", "f8"), ("R", "f8", (m,)),
                   ("kappa_scale", "f8"), ("message", STR)])
    rows = np.zeros(len(attempts), dtype=dt)
    for k, a in enumerate(attempts):
        rows[k] = (a.n, a.i, a.tf, a.delta, a.success, a.nodes, a.max_residual, a.seconds,
                   np.asarray(a.R), a.kappa_scale, a.message)
    return rows


def stored_problem(h5):
    """(Problem, settings) of an open result file: its stored YAML text with the
    stored ``--set`` overrides applied, as it was solved (old files and new); through the
    parse snapshot, so that a file whose problem was solved here needs no sympy."""
    from ..model.problem import snapshot_problem

    settings = json.loads(attr_text(h5, "settings", "{}"))
    return snapshot_problem(attr_text(h5, "problem_yaml"), settings.get("overrides") or []), settings


def settings_dict(outcome, options) -> dict:
    """The ``settings`` attribute: the paper's parameters as solved, the options, the tuning."""
    from ..settings import as_dict

    p = outcome.problem
    s = p.solver
    out = {"tf0": s.tf0, "alpha": s.alpha, "delta": s.delta, "beta": s.beta, "R0": list(s.R),
           "tol": s.tol, "max_nodes": s.max_nodes, "sign_k": p.sign_k,
           "overrides": list(options.overrides), "options": options.as_dict(), "tuning": as_dict(options.tuning)}
    if outcome.system is not None:            # (None: x0 meets the target, nothing was derived)
        out.update(vplus={str(k): v for k, v in outcome.system.vplus.items()},
                   linear_model={"A": np.asarray(outcome.linear_model[0]).tolist(),
                                 "B": np.asarray(outcome.linear_model[1]).tolist()},
                   control_law_B="dynamics" if outcome.system.affine else s.control_law)
    return out


def write_result(path, outcome, summary: dict, options=None, extra=None) -> None:
    """Write one solve's HDF5 file atomically (``options``: the SolveOptions of the solve)."""
    from ..settings import SolveOptions

    options = options or SolveOptions()

    def write(h5):
        _root_attrs(h5, outcome, summary, options)
        _trajectories(h5, outcome, options.tuning)
        _loop_history(h5, outcome)
        if extra is not None:
            extra(h5)

    atomic_h5(path, write)


def _root_attrs(h5, outcome, summary: dict, options) -> None:
    """The root attributes: what was solved, how, and the answer in brief."""
    problem = outcome.problem
    loop = outcome.loop
    set_attrs(h5, problem=problem.name, title=problem.title, status=str(outcome.status),
              message=str(outcome.message),
              tf=float(summary["tf"]) if summary.get("tf") is not None else np.nan,
              tf_loop=float(loop.tf) if loop.tf is not None else np.nan, toc_version=__version__,
              created=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
              command=" ".join(sys.argv), problem_yaml=problem.source_text,
              settings=strict_json(settings_dict(outcome, options)), summary=strict_json(summary),
              states=list(problem.states), controls=list(problem.controls),
              bounds=np.array(problem.bounds, float), units=json.dumps(problem.units, ensure_ascii=False))


def _trajectories(h5, outcome, tuning) -> None:
    """``/loop/trajectory``, ``/trajectory`` (with ``/verification``) and ``/warm_start``."""
    problem, loop = outcome.problem, outcome.loop
    loop_grid = f"the loop's mesh nodes plus {LOOP_UNIFORM_POINTS} uniform points on [0, tf]"
    if loop.best is not None:
        arrays = loop_trajectory_arrays(outcome)
        g = _group(h5.create_group("loop"), "trajectory", arrays, problem,
                   "the loop's last feasible (minimum-energy) solution", loop_grid)
        set_attrs(g, tf=loop.best.tf, R=np.asarray(loop.best.R))
        # interrupted before the finish: the loop's solution is the answer
        if outcome.final is None:
            g = _group(h5, "trajectory", arrays, problem, "the answer (the loop's solution: no finish ran)",
                       loop_grid)
            set_attrs(g, tf=loop.best.tf, source="loop")
    if outcome.final is not None:
        fin = outcome.final
        t, x, u, p, src = final_trajectory_arrays(outcome)
        n = tuning.verify.grid_points
        grid = (f"{n} uniform points on [0, tf] plus the switch times" if fin.answer.arcs is not None
                else f"{n} uniform points on [0, tf] plus the loop's mesh nodes")
        g = _group(h5, "trajectory", (t, x, u, p), problem,
                   "the final answer (states replayed on the original dynamics)", grid)
        set_attrs(g, tf=fin.tf, source=str(fin.source))
        if fin.answer.breaks is not None:
            # the junctions of varying singular arcs: toc verify interpolates the control
            # between them (it is smooth there)
            kinds = fin.answer.arc_kinds(problem)
            set_attrs(g, breaks=fin.answer.breaks,
                      arc_kinds=json.dumps(dict(zip(problem.controls, kinds)) if kinds is not None else {}))
        set_attrs(g["costates"], source=src)
        write_verification(h5, outcome)
    w = outcome.warm
    if w is None:                               # x0 meets the target: nothing was solved
        return
    grid = (f"{w.t.size} uniform points on [0, tf0]" if outcome.warm_start_source == "linear model"
            else "the direct candidate's grid stretched to tf0")
    g = _group(h5, "warm_start", (w.t, w.x, w.u, w.p), problem,
               f"the warm start at tf0 ({outcome.warm_start_source})", grid)
    set_attrs(g, tf=w.tf)


def _loop_history(h5, outcome) -> None:
    """``/iterations``, ``/R_history`` and ``/snapshots``: how the loop got there."""
    problem, loop = outcome.problem, outcome.loop
    t_unit = problem.time_unit
    dataset(h5, "iterations", iteration_table(loop.attempts, problem.m),
            ("One row per BVP attempt of the Fig. 1 loop, accepted or not.", ("attempt",)))
    dataset(h5, "R_history", np.array(loop.R_history, float).reshape(-1, problem.m),
            ("Diagonal of R (eq. 11) of every accepted solve, one row per accepted solve.",
            ("iteration", "control")), names=problem.controls)
    if not loop.snapshots:
        return
    grid = np.linspace(0.0, 1.0, SNAPSHOT_GRID)
    g = h5.create_group("snapshots")
    dataset(g, "tf", np.array([s[0] for s in loop.snapshots]), ("Final time tf of every accepted solve.",
            ("iteration",)), units=t_unit)
    dataset(g, "t_norm", grid, (f"Normalized time t/tf of the common grid ({SNAPSHOT_GRID} uniform points).",
            ("sample",)))
    dataset(g, "controls", np.array([[np.interp(grid, s[1], s[2][j]) for j in range(problem.m)]
                                     for s in loop.snapshots]),
            ("Controls of every accepted solve on the grid t_norm.", ("iteration", "control", "sample")),
            units=unit_list(problem.units, problem.controls), names=problem.controls)


def write_verification(h5, outcome) -> None:
    """``/verification``, ``/multistart``, ``/candidates`` and, after a successful finish, ``/bang_bang``."""
    fin = outcome.final
    p = outcome.problem
    t_unit = p.time_unit
    v = h5.create_group("verification")
    nec = fin.necessary
    set_attrs(v, terminal_miss=fin.replay.terminal_miss, verified=fin.verified,
              tolerance=DEFAULT.verify.terminal_tol, finish=str(fin.finish), finish_reason=str(fin.finish_reason),
              source=str(fin.source), tf=fin.tf, hamiltonian_spread=float(nec.hamiltonian_spread),
              consistent=bool(nec.consistent), necessary_checked=bool(nec.checked), necessary_note=str(nec.reason))
    fixed = [p.states[i] for i in p.fixed]
    dataset(v, "miss_vector", np.asarray(fin.replay.miss_vector, float),
            ("x(tf) - x_f of the replay, one entry per state fixed at tf (names).", ("state",)),
            units=unit_list(p.units, fixed), names=fixed)
    sw = v.create_group("switch_times")
    for c in p.controls:
        dataset(sw, c, np.asarray(fin.switch_times.get(c, []), float), (f"Switch times of control {c}.",
                ("switch",)), units=t_unit)
    if nec.checked and nec.t is not None:
        _necessary_datasets(v, p, nec)
    if fin.constraints:
        _constraints_table(h5, fin.constraints, t_unit)
    if fin.smoothed is not None:
        _smoothed_group(v, p, fin.smoothed)
    if fin.starts:
        _multistart_table(h5, fin.starts)
    if fin.candidates:
        _candidates_table(h5, fin.candidates)
    if fin.answer.bang_bang is not None:
        _bang_bang_group(h5, p, fin.answer.bang_bang,
                         fin.necessary.non_unique if fin.necessary.checked else [])


def _necessary_datasets(v, p, nec) -> None:
    """The costate sweep of the necessary-conditions check in ``/verification``."""
    t_unit = p.time_unit
    sa = v.create_group("sigma_at_switch")
    for c, vals in zip(p.controls, nec.sigma_at_switch):
        dataset(sa, c, np.asarray(vals, float),
                (f"Switching function of control {c} at each of its switch times, relative to its max |sigma|.",
                ("switch",)))
    dataset(v, "t_sigma", nec.t,
            (f"Physical time of the costate sweep ({nec.t.size} uniform points on [0, tf]).",
            ("sample",)), units=t_unit)
    dataset(v, "sigma", nec.sigma.T,
            ("Switching functions sigma_i = p.(f(u_i = U+) - f(u_i = U-)) on t_sigma, one column per control.",
            ("sample", "control")), names=p.controls)
    dataset(v, "hamiltonian", nec.H, ("Hamiltonian H = 1 + p.f on t_sigma (constant on an extremal).",
            ("sample",)))


def _constraints_table(h5, reports, t_unit) -> None:
    """``/constraints``: one row per constraint link (toc_cli.check.constraints), checked on
    the whole of [0, tf]; ``active`` as text "t0-t1, ..." (a touch point: t0 = t1)."""
    dt = np.dtype([("key", STR), ("text", STR), ("final", "?"), ("max_violation", "f8"), ("max_value", "f8"),
                   ("where", "f8"), ("active", STR), ("multiplier", STR)])
    rows = np.array([(r.key, r.text, r.final, r.violation, r.max_value, r.where,
                      ", ".join(f"{a:.12g}-{b:.12g}" for a, b in r.active), r.multiplier) for r in reports], dtype=dt)
    dataset(h5, "constraints", rows,
            ("Every path and terminal constraint g <= 0 (or = 0) in the replay: its largest value g/scale "
             "(max_value; max_violation > 0 means violated), the time of it, the intervals where it is active.",
             ("constraint",)), units=t_unit)


def _smoothed_group(v, p, sm_) -> None:
    """``/verification/smoothed_model``: the finish on the eq. 32 smoothed model (sign() problems)."""
    sm = v.create_group("smoothed_model")
    set_attrs(sm, finish=str(sm_.finish), finish_reason=str(sm_.reason),
              tf=sm_.tf if sm_.tf is not None else np.nan, terminal_miss=sm_.terminal_miss)
    for c, vals in sm_.switch_times.items():
        dataset(sm, f"switch_times_{c}", np.asarray(vals, float),
                (f"Switch times of control {c} of the finish on the eq. 32 smoothed model.", ("switch",)),
                units=p.time_unit)


def _multistart_table(h5, starts) -> None:
    """``/multistart``: one row per start of the global search."""
    dt = np.dtype([("index", "i4"), ("origin", STR), ("ok", "?"), ("tf", "f8"), ("terminal_miss", "f8"),
                   ("consistent", "?"), ("n_switches", "i4"), ("structure", STR), ("reason", STR),
                   ("seconds", "f8")])
    rows = np.array([(st.index, st.origin, st.ok, st.tf, st.terminal_miss, st.consistent,
                      st.n_switches, st.structure, st.reason, st.seconds) for st in starts], dtype=dt)
    ms = dataset(h5, "multistart", rows, ("One row per start of the multistart search.", ("start",)))
    set_attrs(ms, note="start 0 is the loop + finish result (see /verification)")


def _candidates_table(h5, rows) -> None:
    """``/candidates``: one row per evaluated candidate answer."""
    dt = np.dtype([("source", STR), ("tf", "f8"), ("verified", "?"), ("terminal_miss", "f8"),
                   ("necessary", STR), ("accepted", "?"), ("reason", STR), ("seconds", "f8")])
    data = np.array([(r.source, r.tf, r.verified, r.terminal_miss, r.necessary, r.accepted, r.reason,
                      r.seconds)
                     for r in rows], dtype=dt)
    dataset(h5, "candidates", data, ("One row per evaluated candidate answer (the lowest accepted tf wins).",
            ("candidate",)))


def _bang_bang_group(h5, p, bb, non_unique=()) -> None:
    """``/bang_bang/<control>/{values, switches}``: the finished bang-bang control; per
    control the attributes ``arc_kinds`` (lower, upper, singular per arc) and
    ``non_unique`` (the control does not set tf); where the control was finished in ball
    arithmetic, ``tf_exact`` and per control ``switches_exact`` (JSON lists of decimal
    strings: the times that replay to the target, which the floats only round)."""
    g = h5.create_group("bang_bang")
    set_attrs(g, tf=bb.tf)
    if bb.exact is not None:
        set_attrs(g, tf_exact=bb.exact[1])
    for k, (c, vals, sws, kinds) in enumerate(zip(p.controls, bb.values, bb.switches, bb.kinds(p))):
        gc = g.create_group(c)
        set_attrs(gc, arc_kinds=json.dumps(kinds), non_unique=bool(c in (non_unique or ())))
        if bb.exact is not None:
            set_attrs(gc, switches_exact=json.dumps(list(bb.exact[0][k])))
        dataset(gc, "values", np.asarray(vals, float), (f"Value of control {c} on each of its arcs.", ("arc",)),
                units=p.units.get(c))
        dataset(gc, "switches", np.asarray(sws, float), (f"Times at which control {c} switches between arcs.",
                ("switch",)), units=p.time_unit)


def read_result(path) -> dict:
    """Read the main content of a result file back, strings as ``str`` (old files and new).

    Returns
    -------
    dict
        ``attrs`` (root attributes), ``trajectory`` and ``warm_start`` ({name: array}),
        their ``*_names`` and ``*_units`` ({dataset: list}), ``iterations`` (compound
        rows, ``message`` as str) and ``R_history``.
    """
    out: dict = {}
    with h5py.File(path, "r") as h5:
        out["attrs"] = {k: as_text(v) for k, v in h5.attrs.items()}
        for g in ("trajectory", "warm_start"):
            if g in h5:
                out[g] = {k: h5[g][k][()] for k in h5[g]}
                out[g + "_names"] = {k: attr_text(h5[g][k], "names", []) for k in h5[g]}
                out[g + "_units"] = {k: attr_text(h5[g][k], "units", None) for k in h5[g]}
        out["iterations"] = decode_table(h5["iterations"][()])
        out["R_history"] = h5["R_history"][()]
    return out
