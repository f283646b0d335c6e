"""Switching structures: bang-bang controls, reading them from a sampled control,
and arc surgery.

A :class:`BangBang` holds, per control, the value of each arc and the switch
times between them.  An arc's value is one of the control's two bounds, or,
on a singular arc whose singular control is a constant (the Dubins car's
straight segment, u = 0; toc_cli.model.singular), that constant strictly inside.  Every edit that
puts in an arc of the other bound goes through :func:`opposite`, so that
asymmetric bounds (u ∈ [−2, 1]) get the other bound, never ``-value``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..settings import DEFAULT, StructureTuning
from .problem import Problem


@dataclass(frozen=True)
class BangBang:
    """Bang-bang control: per control, arc values (k_i + 1) and switch times (k_i).

    Attributes
    ----------
    values : list over controls of ndarray, shape (k_i + 1,)
    switches : list over controls of ndarray, shape (k_i,)
        Sorted switch times of each control.
    tf : float
    exact : tuple or None
        (switch times per control, tf, multipliers ν) as decimal strings, where the
        control was finished in ball arithmetic (toc_cli.finish.exact_linear): the
        floats round them, and only the strings replay to the target.
    """

    values: list
    switches: list
    tf: float
    exact: tuple | None = field(default=None, compare=False)

    def z(self) -> np.ndarray:
        """The unknowns of the finish: switch times control by control, then tf."""
        return np.concatenate([*self.switches, [self.tf]])

    def with_z(self, z) -> "BangBang":
        out, k = [], 0
        for sw in self.switches:
            out.append(np.asarray(z[k:k + len(sw)], float))
            k += len(sw)
        return BangBang(values=[np.array(v, float) for v in self.values], switches=out, tf=float(z[-1]))

    @property
    def n_switches(self) -> int:
        return sum(len(s) for s in self.switches)

    def signs(self, problem: Problem) -> list[str]:
        """Per control, ``+``/``-`` for each arc at the upper/lower bound, ``s`` for a singular arc."""
        return ["".join({"upper": "+", "lower": "-", "singular": "s"}[k] for k in kinds)
                for kinds in self.kinds(problem)]

    def kinds(self, problem: Problem) -> list[list[str]]:
        """Per control, ``lower``, ``upper`` or ``singular`` (a value inside the bounds) for each arc."""
        out = []
        for (lo, hi), v in zip(problem.bounds, self.values):
            tol = DEFAULT.singular.arc_rel * (hi - lo)
            out.append(["upper" if val >= hi - tol else "lower" if val <= lo + tol else "singular" for val in v])
        return out

    def has_singular(self, problem: Problem) -> bool:
        return any("singular" in k for k in self.kinds(problem))

    def label(self, problem: Problem) -> str:
        return "|".join(self.signs(problem))

    def switch_times(self, problem: Problem) -> dict:
        """{control: [switch times]} (the summary's and HDF5's ``switch_times``)."""
        return {c: [float(t) for t in sw] for c, sw in zip(problem.controls, self.switches)}

    def as_lists(self) -> dict:
        """Plain data (for process boundaries and JSON)."""
        return {"values": [np.asarray(v, float).tolist() for v in self.values],
                "switches": [np.asarray(s, float).tolist() for s in self.switches], "tf": float(self.tf)}


def from_lists(values, switches, tf) -> BangBang:
    return BangBang(values=[np.array(v, float) for v in values],
                    switches=[np.array(s, float) for s in switches], tf=float(tf))


def snapped(ui, lo: float, hi: float, band: float) -> np.ndarray:
    """Values of one control within ``band`` of a bound, or past it, at that bound."""
    return np.where(ui >= hi - band, hi, np.where(ui <= lo + band, lo, ui))


def piecewise_constant(edges, u, bounds, snap: float) -> BangBang:
    """The control that is ``u[i, k]`` on [edges[k], edges[k + 1]] as arcs: values within
    ``snap`` × the range of a bound, or past it, at that bound (:func:`snapped`), one arc
    per run of equal values (interior values kept)."""
    edges = np.asarray(edges, float)
    values, switches = [], []
    for ui, (lo, hi) in zip(np.asarray(u, float), bounds):
        ui = snapped(ui, lo, hi, snap * (hi - lo))
        new = np.r_[True, ui[1:] != ui[:-1]]
        values.append(ui[new])
        switches.append(edges[1:-1][new[1:]])
    return BangBang(values=values, switches=switches, tf=float(edges[-1]))


def own_control_off_bounds(bb: BangBang, bounds) -> bool:
    """Some arc value of ``bb`` is inside its control's bounds."""
    return any(np.any((v > lo) & (v < hi)) for v, (lo, hi) in zip(bb.values, bounds))


def interval_means(t, u, tf: float, intervals: int):
    """(edges, means): ``intervals`` equal intervals of [0, tf] and the mean of the samples
    (t, u) in each (an interval without a sample takes the first one at or after its middle)."""
    t, u = np.asarray(t, float), np.atleast_2d(np.asarray(u, float))
    edges = np.linspace(0.0, tf, intervals + 1)
    k = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, intervals - 1)
    count = np.bincount(k, minlength=intervals)
    mid = 0.5 * (edges[:-1] + edges[1:])
    near = np.clip(np.searchsorted(t, mid), 0, t.size - 1)
    means = np.empty((u.shape[0], intervals))
    for i, ui in enumerate(u):
        s = np.bincount(k, weights=ui, minlength=intervals)
        means[i] = np.where(count > 0, s / np.maximum(count, 1), ui[near])
    return edges, means


def opposite(bounds: tuple[float, float], value: float) -> float:
    """The other bound of a control whose arc is at ``value`` (the upper one after a
    singular arc's interior value)."""
    lo, hi = bounds
    return lo if value == hi else hi


# ---- reading a structure from a sampled control ------------------------------------------


def _interior_fraction(ui, t, tf, lo, hi, at_bound) -> float:
    span = hi - lo
    inside = (ui > lo + at_bound * span) & (ui < hi - at_bound * span)
    return float(np.trapezoid(inside.astype(float), t) / tf)


def _midpoint_crossings(ui, t, mid) -> list[float]:
    """Times where ui crosses mid (linear interpolation between samples)."""
    upper = ui > mid
    out = []
    for k in np.flatnonzero(upper[1:] != upper[:-1]):
        a, b = ui[k] - mid, ui[k + 1] - mid
        w = a / (a - b) if a != b else 0.5
        out.append(t[k] + w * (t[k + 1] - t[k]))
    return out


def read_structure(problem: Problem, samples, tf: float, *, max_interior: float | None = None,
                   tune: StructureTuning = DEFAULT.structure, singular: dict | None = None):
    """Arc values and switch times of a near-bang-bang control, ``samples`` = (t, u) with
    u of shape (m, N) on the times t.

    A control counts as bang-bang when it is away from its bounds for at most
    ``max_interior`` of tf (default ``tune.max_interior``).  A control that is
    not, and whose singular control is a constant (``singular``: {control
    index: value}, from toc_cli.model.singular), is read with singular arcs at that
    value (:func:`_read_with_singular`).  Returns (BangBang, "") or (None, reason).
    """
    (t, u), max_interior = samples, tune.max_interior if max_interior is None else max_interior
    values, switches = [], []
    for i, (lo, hi) in enumerate(problem.bounds):
        ui = u[i]
        frac = _interior_fraction(ui, t, tf, lo, hi, tune.at_bound)
        if frac > max_interior and singular and i in singular:
            vals, sw = _read_with_singular(ui, t, tf, (lo, hi), singular[i], tune)
            values.append(vals)
            switches.append(sw)
            continue
        if frac > max_interior:
            return None, (f"control {problem.controls[i]} is away from its bounds for {100 * frac:.0f}% "
                          f"of tf (not bang-bang; singular arc?)")
        sw = _midpoint_crossings(ui, t, (lo + hi) / 2)
        vals = [hi if ui[0] > (lo + hi) / 2 else lo]
        for _ in sw:
            vals.append(opposite((lo, hi), vals[-1]))
        values.append(np.array(vals, float))
        switches.append(np.array(sw, float))
    return BangBang(values=values, switches=switches, tf=float(tf)), ""


def merged_runs(cls: np.ndarray, t: np.ndarray, tf: float, min_run: float) -> list:
    """[[class, first sample, end sample]] of the runs of the sample classes ``cls``.

    Interior runs shorter than ``min_run`` of tf join their longer neighbour (a
    coarse mesh blurs a junction over an interval); the runs at either end are
    kept however short (there a short run is a short arc, not a junction).
    """
    edges = np.r_[0, np.flatnonzero(np.diff(cls)) + 1, cls.size]
    runs = [[int(cls[a]), a, b] for a, b in zip(edges[:-1], edges[1:])]
    while len(runs) > 2:
        lens = [np.inf] + [t[min(b, t.size - 1)] - t[a] for _, a, b in runs[1:-1]] + [np.inf]
        k = int(np.argmin(lens))
        if lens[k] >= min_run * tf:
            break
        j = k - 1 if lens[k - 1] >= lens[k + 1] else k + 1
        runs[j][1], runs[j][2] = min(runs[j][1], runs[k][1]), max(runs[j][2], runs[k][2])
        runs.pop(k)
        merged = [runs[0]]
        for r in runs[1:]:
            if r[0] == merged[-1][0]:
                merged[-1][2] = r[2]
            else:
                merged.append(r)
        runs = merged
    return runs


def _read_with_singular(ui, t, tf, bounds, value, tune: StructureTuning):
    """Arcs of a control that lies at its bounds or at the constant singular ``value``.

    Every sample goes to the nearest of the three levels; interior runs shorter
    than ``tune.min_singular_run`` of tf (the blurred junctions of a coarse mesh)
    join their longer neighbour (a short run at either end is a short arc;
    :func:`merged_runs`); a junction is where the control crosses the midpoint
    of the two levels next to the run boundary.  Returns (values, switches).
    """
    levels = np.array([bounds[0], value, bounds[1]], float)
    cls = np.argmin(np.abs(ui[None, :] - levels[:, None]), axis=0)
    runs = merged_runs(cls, t, tf, tune.min_singular_run)
    switches = []
    for (c0, _, b0), (c1, _, _) in zip(runs[:-1], runs[1:]):
        mid = (levels[c0] + levels[c1]) / 2
        cross = [tc for tc in _midpoint_crossings(ui, t, mid) if abs(tc - t[b0]) < tune.min_singular_run * tf]
        switches.append(min(cross, key=lambda tc: abs(tc - t[b0])) if cross else float(t[b0]))
    return np.array([levels[c] for c, _, _ in runs], float), np.array(switches, float)


def with_short_end_arcs(problem: Problem, bb: BangBang, length: float) -> list:
    """``bb`` with a bang arc of either bound and ``length`` added before a singular first
    arc or after a singular last arc, control by control: arcs shorter than a coarse
    mesh interval (a Dubins RSL whose L is 0.007 long) are invisible in its control."""
    return [with_end_arc(problem, bb, j, at_start, length, value=bound)
            for j, kinds in enumerate(bb.kinds(problem)) for at_start in (True, False)
            if kinds[0 if at_start else -1] == "singular" for bound in problem.bounds[j]]


def interior_controls(problem: Problem, t: np.ndarray, u: np.ndarray, tf: float,
                      tune: StructureTuning = DEFAULT.structure) -> list[int]:
    """Indices of the controls away from their bounds for more than ``tune.max_interior`` of tf."""
    return [i for i, (lo, hi) in enumerate(problem.bounds)
            if _interior_fraction(u[i], t, tf, lo, hi, tune.at_bound) > tune.max_interior]


def non_unique_seeds(problem: Problem, t: np.ndarray, u: np.ndarray, tf: float,
                     tune: StructureTuning = DEFAULT.structure, singular: dict | None = None) -> list:
    """Bang-bang seeds for controls that may not set tf (issue: non-unique controls).

    A control that stays inside its bounds with no constant singular control
    may be one that does not set tf: the others reach the target at their
    tf whatever it does within a feasible set (the loop's minimum-energy
    solution then keeps it inside).  Each such control gets k = 1 … n
    switches, evenly spaced, with either first bound (fewest switches first);
    the others keep the structure read from their samples.  The finish then
    makes the whole control feasible at the tf the others set, and
    toc_cli.check.necessary says whether the control was indeed non-unique (σ ≡ 0).
    """
    lo_hi = problem.bounds
    free = [i for i in interior_controls(problem, t, u, tf, tune) if not (singular and i in singular)]
    if not free:
        return []
    held = np.array(u, float, copy=True)
    for i in free:
        held[i] = lo_hi[i][1]
    base, _ = read_structure(problem, (t, held), tf, tune=tune, singular=singular)
    if base is None:
        return []
    seeds = []
    for k in range(1, problem.n + 1):
        for first in (1, 0):
            values = [np.array(v, float) for v in base.values]
            switches = [np.array(sw, float) for sw in base.switches]
            for i in free:
                vals = [lo_hi[i][first]]
                for _ in range(k):
                    vals.append(opposite(lo_hi[i], vals[-1]))
                values[i] = np.array(vals, float)
                switches[i] = tf * np.arange(1, k + 1) / (k + 1)
            seeds.append(BangBang(values=values, switches=switches, tf=float(tf)))
    return seeds


def _bumps(ui, t, lo, hi, tune: StructureTuning):
    """(t1, t2) of every excursion of ui from its bound that does not cross the
    midpoint and reaches ``tune.bump`` of the way to it (its part beyond half height)."""
    mid, span = (lo + hi) / 2, hi - lo
    upper = ui > mid
    depth = np.abs(ui - np.where(upper, hi, lo)) / (span / 2)     # 0 at the bound, 1 at the midpoint
    away = depth > tune.at_bound * 2
    edges = np.flatnonzero(np.diff(np.r_[0, away.astype(int), 0]))
    for a, b in zip(edges[::2], edges[1::2]):                       # excursions [a, b)
        if a == 0 or b == len(t) or np.any(upper[a:b] != upper[a]):
            continue                                                # at an end, or crosses the midpoint
        k = a + int(np.argmax(depth[a:b]))
        if depth[k] < tune.bump:
            continue
        half = np.flatnonzero(depth[a:b] > depth[k] / 2) + a
        t1, t2 = float(t[half[0]]), float(t[half[-1]])
        if t2 > t1:
            yield t1, t2


def with_bumps(problem: Problem, t: np.ndarray, u: np.ndarray, bb: BangBang,
               tune: StructureTuning = DEFAULT.structure):
    """``bb`` with a short opposite arc inserted at every bump of the control.

    As tf falls, a short arc of the opposite bound appears as an excursion of
    the saturated control away from its bound that has not yet crossed the
    midpoint (the F-8's + - + - + - structure looks like + - + - at first).
    Returns None when there is no such bump.
    """
    values = [list(v) for v in bb.values]
    switches = [list(s) for s in bb.switches]
    found = False
    for i, bounds in enumerate(problem.bounds):
        for t1, t2 in _bumps(u[i], t, *bounds, tune):
            arc = int(np.searchsorted(switches[i], t1))
            v = values[i][arc]
            values[i][arc:arc + 1] = [v, opposite(bounds, v), v]
            switches[i][arc:arc] = [t1, t2]
            found = True
    return from_lists(values, switches, bb.tf) if found else None


# ---- arc surgery ---------------------------------------------------------------------------


def _drop_arc(values: list, sw: list, k: int) -> None:
    """Remove arc k in place: an end arc with its switch, an interior one with both when
    its neighbours have the same value (they merge), else with one switch at its middle
    (a singular arc between two different bounds)."""
    if k == 0:
        values.pop(0)
        sw.pop(0)
    elif k == len(sw):
        values.pop()
        sw.pop()
    elif values[k - 1] != values[k + 1]:
        values.pop(k)
        sw[k - 1:k + 1] = [(sw[k - 1] + sw[k]) / 2]
    else:
        values.pop(k)
        values.pop(k)
        sw.pop(k - 1)
        sw.pop(k - 1)


def remove_short_arcs(bb: BangBang, min_len: float) -> tuple[BangBang, int]:
    """Merge arcs shorter than min_len (interior ones vanish with both switches)."""
    removed = 0
    values, switches = [], []
    for v, sw in zip(bb.values, bb.switches):
        v, sw = list(v), list(sw)
        while sw:
            lens = np.diff([0.0, *sw, bb.tf])
            k = int(np.argmin(lens))
            if lens[k] >= min_len:
                break
            removed += 1
            _drop_arc(v, sw, k)
        values.append(v)
        switches.append(sw)
    return from_lists(values, switches, bb.tf), removed


def without_arc(bb: BangBang, j: int, k: int) -> BangBang:
    """``bb`` without arc k of control j."""
    values = [list(v) for v in bb.values]
    switches = [list(s) for s in bb.switches]
    _drop_arc(values[j], switches[j], k)
    return from_lists(values, switches, bb.tf)


def short_arcs(bb: BangBang, rel: float) -> list[tuple[float, int, int]]:
    """(length, control, arc) of every arc shorter than rel·tf, shortest first."""
    out = []
    for j, sw in enumerate(bb.switches):
        if len(sw):
            lens = np.diff([0.0, *sw, bb.tf])
            out += [(float(L), j, k) for k, L in enumerate(lens) if L < rel * bb.tf]
    return sorted(out)


def with_singular_middles(problem: Problem, bb: BangBang, singular: dict) -> list:
    """``bb`` with one of its inner bang arcs (neither first nor last) made singular at
    the constant singular value of its control (``singular``: {control index: value}),
    shortest arc first.  A singular arc shorter than a coarse mesh interval or two is
    read as a bang arc of the bound it leans to (a Dubins RSR whose S is 0.10 long is
    read RLR); the bang-bang structure then finishes to a control that the necessary
    conditions refute, and this variant is the structure to try next."""
    out = []
    for j, value in singular.items():
        v, sw = bb.values[j], bb.switches[j]
        lens = np.diff([0.0, *sw, bb.tf])
        kinds = bb.kinds(problem)[j]
        for k in sorted(range(1, len(v) - 1), key=lambda k: lens[k]):
            if kinds[k] != "singular":
                values = [np.array(x, float) for x in bb.values]
                values[j][k] = value
                out.append(BangBang(values=values, switches=[np.array(x, float) for x in bb.switches],
                                    tf=bb.tf))
    return out


def with_end_arc(problem: Problem, bb: BangBang, j: int, at_start: bool, length: float,
                 value: float | None = None) -> BangBang:
    """``bb`` with an arc of ``length`` added at the start or the end of control j, at
    ``value`` (default: the bound opposite to the end arc's; a sweep neighbour's
    structure across a switching surface)."""
    values = [np.array(v, float) for v in bb.values]
    switches = [np.array(s, float) for s in bb.switches]
    v, s = values[j], switches[j]
    if at_start:
        values[j] = np.r_[opposite(problem.bounds[j], v[0]) if value is None else value, v]
        switches[j] = np.r_[length, s]
    else:
        values[j] = np.r_[v, opposite(problem.bounds[j], v[-1]) if value is None else value]
        switches[j] = np.r_[s, bb.tf - length]
    return BangBang(values=values, switches=switches, tf=bb.tf)


def without_end_arc(bb: BangBang, j: int, at_start: bool) -> BangBang | None:
    """``bb`` with the first or last arc of control j shrunk to nothing, tf shortened by its
    length (the other controls' switches move with it); None when control j has a single
    arc.  Across a switching surface an end arc shrinks to nothing: this is the structure
    on the other side."""
    sw = np.asarray(bb.switches[j], float)
    if len(sw) == 0:
        return None
    cut = float(sw[0]) if at_start else bb.tf - float(sw[-1])
    tf = bb.tf - cut
    values, switches = [], []
    for k, (v, s) in enumerate(zip(bb.values, bb.switches)):
        v, s = np.array(v, float), np.array(s, float)
        if k == j:
            v, s = (v[1:], s[1:]) if at_start else (v[:-1], s[:-1])
        if at_start:
            s = s - cut
        keep = (s > 0) & (s < tf)
        switches.append(s[keep])
        values.append(v if keep.all() else _values_after_cut(v, s, keep))
    return BangBang(values=values, switches=switches, tf=tf)


def _values_after_cut(v, s, keep):
    """Arc values of a control whose switches outside (0, tf) were cut: the arcs
    between kept switches, with the first and last kept arcs."""
    idx = np.flatnonzero(keep)
    if len(idx) == 0:
        inside = np.flatnonzero(s <= 0)
        return v[[inside[-1] + 1 if len(inside) else 0]]
    return v[idx[0]:idx[-1] + 2]
