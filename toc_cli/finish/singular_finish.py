"""The finish of a structure with singular arcs whose control depends on x and p.

A singular arc whose singular control is a constant (the Dubins car's u = 0)
is an arc of a fixed value, finished like a bang arc (toc_cli.finish.switching).
Where u_i^s(x, p) varies (toc_cli.model.singular), the control on the arc needs the
costate, so the finish shoots on the state–costate flow of the time-optimal
Hamiltonian H = 1 + pᵀf (Pontryagin; Bryson & Ho 1975, §8.3):

* unknowns: p(0), every junction (switch) time, tf;
* on each interval every control is at its arc's bound or, on a singular
  arc, at u_i^s(x, p, other controls); ẋ = f, ṗ = −f_xᵀp;
* conditions: x(tf) = x_f for the fixed states and p(tf) = 0 for the free
  ones (transversality); H(0) = 0 (free tf; H is constant); σ_i = 0 at every
  bang-bang switch of control i; σ_i = σ̇_i = … = σ_i^{(2q−1)} = 0 where a
  singular arc of order q begins (its law keeps d^{2q}σ_i/dt^{2q} = 0
  after), nothing where it ends.

An order-1 arc between two bang arcs adds two junctions and two conditions,
so the system stays square.  It is solved by Levenberg–Marquardt
(scipy.optimize.least_squares) from the switch times read from a sampled
control and a costate estimate (the direct candidate's multipliers).  The
answer is replayed with the states integrated anew under the control
u(t) = u^s(x(t), p(t)) of the shooting solution (toc_cli.verify.replay),
and checked: H constant, σ_i ≈ 0 on singular arcs and at bang switches,
u minimizing H on bang arcs, Kelley's generalized Legendre–Clebsch quantity
≥ 0 on singular arcs.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares

from ..arrays import sorted_union
from ..check.interior import interior_conditions
from ..check.necessary import NecessaryConditions, conditions
from ..model.flow import Flow
from ..model.ivp import solve_ivp
from ..model.problem import Problem
from ..model.structure import BangBang, merged_runs
from ..settings import DEFAULT, SingularTuning, StructureTuning, VerifyTuning


class _OverBudget(Exception):
    pass


@dataclass(frozen=True)
class Terminal:
    """The active terminal constraints ψ_j(x(tf)) = 0 of a shooting, as (ψ(x), ∇ψ(x))
    functions, with the guesses ``nu0`` of their multipliers; and the touch points of
    state constraints g(x) ≤ 0 (order ≥ 2), as (g(x), ∇g(x), ġ(x) = ∇g·f) functions, with
    the guesses of their times and multipliers."""

    rows: tuple = ()
    nu0: tuple = ()
    touches: tuple = ()
    touch_t0: tuple = ()
    touch_nu0: tuple = ()
    #: boundary arcs of order-1 state constraints (:class:`Ride`), with the guesses
    #: (entry, exit, ν at the entry) of each
    rides: tuple = ()
    ride_z0: tuple = ()


@dataclass(frozen=True)
class Ride:
    """A boundary arc of a state constraint S(x) ≤ 0 of order 1 ridden by control i, an
    interior-law control (Bryson & Ho 1975, §3.11, eqs 3.11.3–3.11.6, with the constraint's
    first derivative S⁽¹⁾(x, u) = ∇S·f adjoined on the arc):

    * on the arc u_i solves S⁽¹⁾(x, u_i) = 0, by Newton from its value a moment before
      (from the unconstrained law's value at the entry: the control is continuous);
    * ṗ = −H_x − μ ∂S⁽¹⁾/∂x with μ = −(∂H/∂u_i) / (∂S⁽¹⁾/∂u_i), so that ∂(H + μS⁽¹⁾)/∂u_i = 0;
    * at the entry t₁: S = 0 (tangency) and p(t₁⁺) = p(t₁⁻) − ν∇S, ν an unknown;
      ∂H/∂u_i(x, p(t₁⁻), u_i) = 0 there (H is continuous: the unconstrained minimizer
      reaches the boundary control);
    * at the exit t₂: ∂H/∂u_i = 0 (μ(t₂) = 0, the control leaves continuously);
    * μ ≥ 0 on the arc (then ν = μ(t₁⁺) ≥ 0 too).

    Three unknowns (t₁, t₂, ν) for three conditions.  The costate of the direct-adjoining
    form, λ = p + μ∇S, is continuous and minimizes H on the arc as elsewhere, which is how
    the answer is checked (:func:`check_singular`).

    ``S``, ``grad``: x → S, ∇S; ``s1``: (x, u) → [S⁽¹⁾, ∂S⁽¹⁾/∂u_i]; ``s1x``: (x, u) →
    ∂S⁽¹⁾/∂x; ``ref``: the direct candidate's control on the arc (a start where the
    entry's law gives none); ``text``: the constraint as written."""

    control: int
    text: str
    S: object
    grad: object
    s1: object
    s1x: object
    ref: float
    bounds: tuple
    angle: bool
    #: "start": the arc begins at t = 0 (the initial state on the constraint: no entry
    #: conditions, no jump); "end": it lasts to tf (μ(tf) = 0 in place of the exit
    #: condition); "" otherwise.  The unknowns stay three, the ones an end fixes pinned
    #: by a row of their own.
    end: str = ""

    def roots(self, x, u) -> list:
        """Every root u_i of S⁽¹⁾(x, u) = 0 in the control's range (an angle's on the circle,
        from ref − π): sign changes on a scan of ``_RIDE_SCAN`` points, each refined by
        Brent's method.  Where S⁽¹⁾ = 0 has several roots (thrust up or down against a
        cap on the horizontal speed) the control takes the one that minimizes H."""
        from scipy.optimize import brentq

        i = self.control
        lo, hi = (self.ref - math.pi, self.ref + math.pi) if self.angle else self.bounds
        uu = list(u)

        def s1(v):
            uu[i] = v
            return float(self.s1(*x, *uu)[0])
        grid = np.linspace(lo, hi, _RIDE_SCAN + 1)
        vals = [s1(v) for v in grid]
        out = []
        for a, b, va, vb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:]):
            if not (math.isfinite(va) and math.isfinite(vb)):
                continue
            if va == 0.0:
                out.append(float(a))
            elif va * vb < 0.0:
                out.append(float(brentq(s1, a, b, xtol=1e-15, rtol=1e-15)))
        return out

    def apart(self, a: float, b: float) -> float:
        """|a − b| between two values of the control (on the circle for an angle)."""
        return abs((a - b + math.pi) % (2 * math.pi) - math.pi if self.angle else a - b)

    def root(self, x, u, start: float) -> float:
        """u_i with S⁽¹⁾(x, u) = 0 by Newton from ``start`` (an angle's steps are kept under
        half a radian, so that it stays on the nearest root); FloatingPointError when it
        does not converge, or, for a control that is not an angle, leaves its bounds."""
        i, v = self.control, float(start)
        uu = list(u)
        for _ in range(_RIDE_NEWTON):
            uu[i] = v
            s, su = (float(w) for w in self.s1(*x, *uu))
            if not (math.isfinite(s) and math.isfinite(su)) or abs(su) < _RIDE_FLAT * (1.0 + abs(s)):
                raise FloatingPointError(f"the boundary control of {self.text!r} is not defined here")
            step = s / su
            if self.angle:
                step = max(-0.5, min(0.5, step))
            v -= step
            if abs(step) <= 4e-16 * (1.0 + abs(v)) or abs(s) <= 1e-15:
                break
        else:
            raise FloatingPointError(f"the boundary control of {self.text!r} did not converge")
        lo, hi = self.bounds
        if not self.angle and not lo - 1e-9 * (hi - lo) <= v <= hi + 1e-9 * (hi - lo):
            raise FloatingPointError(f"the boundary control of {self.text!r} leaves its bounds")
        return v


def _within(a: float, b: float, t: float, tf: float) -> bool:
    """t on the ride [a, b]: inside it, or at t = 0 or tf where the ride begins or ends there."""
    return a < t < b or (a <= 0.0 and t <= 0.0 < b) or (b >= tf and t >= tf > a)


#: The scan of a boundary control's roots (:meth:`Ride.roots`): points over its range.
_RIDE_SCAN = 48
#: Another root of a boundary control takes over where it lowers H by more than this.
_ROOT_TIE = 1e-10
#: At most this many changes of root per boundary arc and interval of the structure.
_RIDE_SWITCHES = 8
#: A boundary arc's μ above −this counts as ≥ 0 (round-off of the shooting's costate).
_MU_TOL = 1e-8
#: Newton steps of a boundary control, and the slope ∂S⁽¹⁾/∂u_i below which it is undefined.
_RIDE_NEWTON, _RIDE_FLAT = 40, 1e-12


def _edges(st: BangBang) -> np.ndarray:
    """0, every junction of every control, tf: the intervals of constant arc kinds."""
    return sorted_union([0.0], *st.switches, [st.tf])


def _arc_at(st: BangBang, i: int, t: float) -> int:
    return int(np.searchsorted(st.switches[i], t, side="right"))


def _with_z(st: BangBang, z) -> BangBang:
    """``st.with_z(z)`` with the switch times clipped to [0, tf] and sorted (the shooting's
    iterates may cross)."""
    tf, out, k = float(z[-1]), [], 0
    for sw in st.switches:
        out.append(np.sort(np.clip(np.asarray(z[k:k + len(sw)], float), 0.0, tf)))
        k += len(sw)
    return st.with_z(np.r_[np.concatenate(out) if out else [], tf])


@dataclass(frozen=True)
class SingularAnswer:
    """A finished structure with varying singular arcs: ``structure`` (a BangBang whose
    singular arcs have the value NaN: their control is u^s(x, p)), p(0), and the
    shooting's dense pieces [(a, b, OdeSolution of [x; p])]."""

    structure: BangBang
    p0: np.ndarray
    pieces: list
    residual: float
    #: Controls whose NaN arcs are interior arcs (u = argmin H; toc_cli.model.interior),
    #: not singular ones, and those of them that are angles (stored unwrapped).
    interior: tuple = ()
    angles: tuple = ()
    #: The multipliers of the active terminal constraints (p(tf) = Σ ν_j ∇ψ_j).
    nu: tuple = ()
    #: The touch points of state constraints: (time, multiplier) per touch.
    touches: tuple = ()
    #: The boundary arcs: (entry, exit, ν, the control at the entry) per arc, and their
    #: :class:`Ride` laws.
    rides: tuple = ()
    ride_laws: tuple = field(default=(), compare=False)
    #: Per ride, where its control changes to another root of S⁽¹⁾ = 0: ((t, root), ...).
    ride_switches: tuple = ()

    def junctions(self) -> list:
        """Every time where the control changes law: the switches, the touch points and the
        rides' entries and exits (the replay's break points), inside (0, tf): a ride from
        t = 0 or to tf has no junction there."""
        tf = self.structure.tf
        return sorted(t for t in ({float(x) for sw in self.structure.switches for x in sw}
                                  | {float(t) for t, _ in self.touches}
                                  | {float(v) for a, b, *_ in self.rides for v in (a, b)}
                                  | {float(t) for sw in self.ride_switches for t, _ in sw}) if 0.0 < t < tf)

    def state_costate(self, t: float) -> np.ndarray:
        for a, b, sol in self.pieces:
            if t <= b or (a, b, sol) == self.pieces[-1]:
                return sol(min(max(t, a), b))
        raise ValueError(t)


def read_varying(problem: Problem, t, u, tf: float, singular: set, tune: StructureTuning) -> BangBang:
    """Arcs of a sampled control: at a bound, or (controls in ``singular``) inside them
    (value NaN).

    A sample within ``tune.at_bound`` of the range from a bound is at that
    bound, else inside; interior runs shorter than ``tune.min_singular_run``
    of tf (a junction's blur) join a neighbour (toc_cli.structure.merged_runs);
    a junction is at the first sample of the new run.
    """
    values, switches = [], []
    for i, (lo, hi) in enumerate(problem.bounds):
        ui, span = u[i], hi - lo
        if i in singular:
            cls = np.where(ui >= hi - tune.at_bound * span, 2, np.where(ui <= lo + tune.at_bound * span, 0,
                                                                        1))
        else:
            cls = np.where(ui > (lo + hi) / 2, 2, 0)
        runs = merged_runs(cls, t, tf, tune.min_singular_run)
        values.append(np.array([(lo, np.nan, hi)[c] for c, _, _ in runs], float))
        switches.append(np.array([float(t[a]) for _, a, _ in runs[1:]], float))
    return BangBang(values=values, switches=switches, tf=float(tf))


def read_interior(problem: Problem, t, u, tf: float, laws: dict, tune: StructureTuning) -> BangBang:
    """Arcs of a sampled control with interior arcs (``laws``: {index: InteriorLaw}): as
    :func:`read_varying`, except that an angle control is interior on the whole of
    [0, tf] (its minimizer is on the circle: it never rests at a bound)."""
    st = read_varying(problem, t, u, tf, set(laws), replace(tune, at_bound=tune.interior_at_bound))
    values, switches = list(st.values), list(st.switches)
    for i, law in laws.items():
        if law.angle:
            values[i], switches[i] = np.array([np.nan]), np.zeros(0)
    return BangBang(values=values, switches=switches, tf=st.tf)


class _Shooting:
    """The residual of the shooting system (see the module doc)."""

    def __init__(self, problem: Problem, flow: Flow, laws: dict, st: BangBang,
                 tune: SingularTuning = DEFAULT.singular, terminal=()):
        self.problem, self.flow, self.laws, self.st, self.tune = problem, flow, laws, st, tune
        self.n = problem.n
        # active terminal constraints ψ_j(x(tf)) = 0 (toc_cli.model.constraints): their
        # multipliers ν_j follow p(0) in the unknowns, and p(tf) = Σ ν_j ∇ψ_j on the states
        # not fixed at tf (Bryson & Ho eq. 2.7.12)
        self.terminal = tuple(terminal.rows if isinstance(terminal, Terminal) else terminal)
        self.k = len(self.terminal)
        # touch points of state constraints of order >= 2 (Bryson & Ho §3.11, interior
        # point constraints): unknowns t_c and ν_c after the terminal ν's; at t_c the
        # costate jumps, p(t_c+) = p(t_c−) − ν_c ∇g, and g = ġ = 0 there (ġ = ∇g·f holds no
        # control, so H is continuous and the control too)
        self.touches = tuple(terminal.touches) if isinstance(terminal, Terminal) else ()
        self.q = len(self.touches)
        # boundary arcs (:class:`Ride`): unknowns (t₁, t₂, ν) per arc after the touches'
        self.rides = tuple(terminal.rides) if isinstance(terminal, Terminal) else ()
        self.r = len(self.rides)
        self.spans: list = []             # [(t₁, t₂, ν)] of the rides at the current unknowns
        self._last: dict = {}             # per ride: its boundary control a moment before
        self.entries: dict = {}           # per ride: its boundary control at the entry
        self.switched: dict = {}          # per ride: [(t, the root it changed to)]
        self._other_roots: dict = {}      # per ride: its other roots, followed along it
        self._interval_now = None         # the interval a ride is integrated on (its events')
        self.size = 0                     # residual length, fixed by the first evaluation
        self.kinds = st.kinds(problem)    # arc values are fixed: so are the kinds
        self.lo = np.array([b[0] for b in problem.bounds], float)
        self.hi = np.array([b[1] for b in problem.bounds], float)
        # the other controls each law depends on, as indices (str() of a symbol is slow)
        self.others = {i: [problem.controls.index(str(o)) for o in law.others] for i, law in laws.items()}
        self.deadline: float | None = None   # time.perf_counter() past which an integration stops

    def controls(self, st: BangBang, t_mid: float, x, p) -> np.ndarray:
        """u on the interval containing t_mid at the point (x, p)."""
        return self._at(*self._interval(st, t_mid), x, p)

    def _interval(self, st: BangBang, t_mid: float):
        """(the arc values, the controls given by their law, the ride or None) on the
        interval containing t_mid: fixed along an interval, so found once per interval, not
        at every right-hand side."""
        arcs = [_arc_at(st, i, t_mid) for i in range(self.problem.m)]
        base = np.array([st.values[i][k] for i, k in enumerate(arcs)], float)
        ride = next((k for k, (a, b, _) in enumerate(self.spans) if _within(a, b, t_mid, st.tf)), None)
        return base, [(i, self.laws[i], self.others[i]) for i, k in enumerate(arcs) if self.kinds[i][k] == "singular"], ride

    def _at(self, base, varying, ride, x, p) -> np.ndarray:
        u = base.copy()
        ri = self.rides[ride].control if ride is not None else -1
        for i, law, others in varying:                  # in index order: a law may use an earlier one
            if i != ri:
                u[i] = float(law.law_fn(x, p, u[others]))
        if ride is not None:
            rd = self.rides[ride]
            start = self._last.get(ride)
            first = start is None
            if first:
                start = self._entry_control(rd, x, p, u)
            u[ri] = self._last[ride] = rd.root(x, u, start)
            if first:
                self.entries[ride] = float(u[ri])
        return u

    def _entry_control(self, rd: Ride, x, p, u) -> float:
        """Where the boundary control's Newton starts at a ride's entry: the root of
        S⁽¹⁾ = 0 that minimizes H (:meth:`_best_root`; at a junction the unconstrained
        minimizer is that root: the control is continuous), else the unconstrained law's
        value, else the direct candidate's."""
        best = self._best_root(rd, x, p, u)
        if best is not None:
            return best[0]
        law = self.laws.get(rd.control)
        if law is None:
            return rd.ref
        try:
            v = float(law.law_fn(x, p, u[self.others[rd.control]]))
        except (ValueError, ArithmeticError):
            return rd.ref
        if rd.angle and math.isfinite(v):          # the branch of the unwrapped reference
            v += 2 * math.pi * round((rd.ref - v) / (2 * math.pi))
        return v if math.isfinite(v) else rd.ref

    def _best_root(self, rd: Ride, x, p, u, skip=None):
        """(root, pᵀf there) of the roots of S⁽¹⁾ = 0 with the least H, or None; ``skip``:
        a root left out (the current one: its nearest root within 1e-6)."""
        i, law = rd.control, self.laws.get(rd.control)
        if law is None:
            return None
        others = u[self.others[i]]
        best = None
        for v in rd.roots(x, u):
            if skip is not None and rd.apart(v, skip) < 1e-6:
                continue
            h = law.H(x, p, v, others)
            if math.isfinite(h) and (best is None or h < best[1]):
                best = (v, h)
        return best

    def _root_gap(self, ride: int, x, p) -> float:
        """H at the ride's current root minus the least H at its other roots (< 0 while the
        current one is the minimizer; −1 where there is no other).  The other roots are
        those of the scan at the interval's start, each followed by Newton from its value
        a moment before (``_other_roots``)."""
        rd = self.rides[ride]
        i, law = rd.control, self.laws[rd.control]
        base, varying, _ = self._interval_now
        u = self._at(base, varying, ride, x, p)
        others = u[self.others[i]]
        kept, best = [], None
        for v in self._other_roots.get(ride, ()):
            try:
                v = rd.root(x, u, v)
            except FloatingPointError:
                continue                          # a root that merged with another: gone
            if rd.apart(v, float(u[i])) < 1e-6:
                continue
            kept.append(v)
            h = law.H(x, p, v, others)
            best = h if best is None else min(best, h)
        self._other_roots[ride] = kept
        if best is None:
            return -1.0
        return law.H(x, p, float(u[i]), others) - best

    def _scan_others(self, ride: int, x, p, u) -> None:
        """The roots of S⁽¹⁾ = 0 other than the ride's current one, at (x, p): followed by
        :meth:`_root_gap` from here."""
        rd = self.rides[ride]
        cur = float(u[rd.control])
        self._other_roots[ride] = [v for v in rd.roots(x, u) if rd.apart(v, cur) >= 1e-6]

    def _mu(self, ride: int, x, p, u) -> float:
        """The ride's multiplier μ = −(∂H/∂u_i) / (∂S⁽¹⁾/∂u_i) at (x, p, u)."""
        rd = self.rides[ride]
        i = rd.control
        hu = self.laws[i].derivatives(x, p, u[i], u[self.others[i]])[0]
        return -hu / float(rd.s1(*x, *u)[1])

    def _hu(self, ride: int, st: BangBang, t: float, x, p, start=None) -> float:
        """∂H/∂u_i at the boundary control of the ride at (x, p), time t."""
        rd = self.rides[ride]
        base, varying, _ = self._interval(st, t)
        u = self._at(base, varying, None, x, p)
        v = rd.root(x, u, self._entry_control(rd, x, p, u) if start is None else start)
        u[rd.control] = v
        i = rd.control
        return self.laws[i].derivatives(x, p, v, u[self.others[i]])[0]

    def set_spans(self, st: BangBang, rides) -> None:
        """The rides' (t₁, t₂, ν) at the current unknowns, clipped to 0 ≤ t₁ ≤ t₂ ≤ tf."""
        spans = []
        for (t1, t2, nu), rd in zip(rides, self.rides):
            if rd.end == "start":
                t1, nu = 0.0, 0.0
            t1 = float(min(max(t1, 0.0), st.tf))
            t2 = st.tf if rd.end == "end" else float(min(max(t2, t1), st.tf))
            spans.append((t1, float(t2), float(nu)))
        self.spans = spans

    def pieces(self, st: BangBang, p0, dense=False, touches=(), rides=()):
        """Integrate [x; p] interval by interval; [(a, b, y(a), y(b), sol)], y(b) before
        the costate jump of a touch at b (``touches``: (t_c, ν_c) per touch) or of a
        ride's entry (``rides``: (t₁, t₂, ν) per ride)."""
        self.set_spans(st, rides)
        self._last, self.entries, self.switched = {}, {}, {}
        y = np.r_[np.asarray(self.problem.initial, float), p0]
        out, edges = [], _edges(st)
        jumps = {}
        for (tc, nu), (_, grad, _) in zip(touches, self.touches):
            tc = float(min(max(tc, 0.0), st.tf))
            jumps.setdefault(tc, []).append((nu, grad))
        for (t1, _, nu), rd in zip(self.spans, self.rides):
            jumps.setdefault(t1, []).append((nu, rd.grad))
        extra = [t for t in jumps if 0.0 < t < st.tf] + [b for _, b, _ in self.spans if 0.0 < b < st.tf]
        if extra:
            edges = sorted_union(edges, extra)
        for a, b in zip(edges[:-1], edges[1:]):
            if a in jumps and a > 0.0:
                y = y.copy()
                for nu, grad in jumps[a]:
                    y[self.n:] -= nu * np.asarray(grad(*y[:self.n]), float).ravel()
            here = self._interval(st, (a + b) / 2)
            ride = here[2]

            def rhs(t, yy, here=here, ride=ride):
                if self.deadline is not None and time.perf_counter() > self.deadline:
                    raise _OverBudget
                yl = yy.tolist()                  # Python floats once, for every compiled call
                x, p = yl[:self.n], yl[self.n:]
                u = self._at(*here, x, p)
                ul = u.tolist()
                fv, J = self.flow.f_fx(x, ul, ())
                pdot = -J.T @ yy[self.n:]
                if ride is not None:              # −μ ∂S⁽¹⁾/∂x on the boundary arc
                    pdot = pdot - self._mu(ride, x, p, u) * np.asarray(self.rides[ride].s1x(*x, *ul), float)
                return np.concatenate((fv, pdot))
            rtol = self.tune.shoot_rtol
            if ride is None:
                sol = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=rtol,
                                atol=self.tune.shoot_atol_ratio * rtol,
                                dense_output=dense)
                if not sol.success:
                    raise FloatingPointError(sol.message)
                out.append((a, b, y, sol.y[:, -1], sol.sol if dense else None))
                y = sol.y[:, -1]
                continue
            out += self._ride_pieces(rhs, here, ride, a, b, y, dense)
            y = out[-1][3]
        return out

    def _ride_pieces(self, rhs, here, ride: int, a: float, b: float, y, dense: bool) -> list:
        """[a, b] on a ride: integrated up to where another root of S⁽¹⁾ = 0 gives a lower H
        than the current one (an event), then on from that root (recorded in ``switched``)."""
        rtol = self.tune.shoot_rtol
        self._interval_now = here

        def gap(t, yy):
            # above a round-off margin of H (scaled by its 1): where two roots tie along the
            # arc (a degenerate costate) the noise of their difference changes nothing
            yl = yy.tolist()
            return self._root_gap(ride, yl[:self.n], yl[self.n:]) - _ROOT_TIE
        gap.terminal, gap.direction = True, 1
        out = []
        for _ in range(_RIDE_SWITCHES + 1):
            if a >= b:
                break
            yl = y.tolist()
            self._scan_others(ride, yl[:self.n], yl[self.n:], self._at(*here, yl[:self.n], yl[self.n:]))
            sol = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=rtol, atol=self.tune.shoot_atol_ratio * rtol,
                            dense_output=dense, events=gap)
            if not sol.success:
                raise FloatingPointError(sol.message)
            te = float(sol.t[-1])
            out.append((a, te, y, sol.y[:, -1], sol.sol if dense else None))
            y = sol.y[:, -1]
            if sol.status != 1 or te >= b:
                break
            yl = y.tolist()
            x, p = yl[:self.n], yl[self.n:]
            u = self._at(*here, x, p)
            other = self._best_root(self.rides[ride], x, p, u, skip=float(u[self.rides[ride].control]))
            if other is None:
                break
            self._last[ride] = other[0]
            self.switched.setdefault(ride, []).append((te, other[0]))
            a = te
        else:
            raise FloatingPointError(f"the boundary control of {self.rides[ride].text!r} changes root more "
                                     f"than {_RIDE_SWITCHES} times")
        return out

    def split(self, z):
        """(p(0), terminal ν's, [(t_c, ν_c)] of the touches, [(t₁, t₂, ν)] of the rides, the
        structure) of the unknowns."""
        n, k, q, r = self.n, self.k, self.q, self.r
        tz = z[n + k:n + k + 2 * q]
        rz = np.asarray(z[n + k + 2 * q:n + k + 2 * q + 3 * r], float).reshape(r, 3)
        return (z[:n], z[n:n + k], list(zip(tz[:q], tz[q:])), [tuple(v) for v in rz],
                _with_z(self.st, z[n + k + 2 * q + 3 * r:]))

    def residual(self, z) -> np.ndarray:
        p0, nu, touches, rides, st = self.split(z)
        try:
            segs = self.pieces(st, p0, touches=touches, rides=rides)
            touch_rows = self._touch_rows(segs, touches, st) + self._ride_rows(segs, st, rides)
        except (FloatingPointError, ValueError, OverflowError, ZeroDivisionError):
            if not self.size:
                raise
            return np.full(self.size, _FAILED_RESIDUAL)
        at = {a: ya for a, _, ya, _, _ in segs}
        at[st.tf] = segs[-1][3]
        yf = segs[-1][3]
        r = [yf[i] - v for i, v in enumerate(self.problem.final) if v is not None]
        pf = np.zeros(self.n)
        for (psi, grad), nj in zip(self.terminal, nu):
            pf += nj * np.asarray(grad(*yf[:self.n]), float).ravel()
            r.append(float(psi(*yf[:self.n])))
        r += [yf[self.n + i] - pf[i] for i, v in enumerate(self.problem.final) if v is None]
        x0 = np.asarray(self.problem.initial, float)
        first = min([_edges(st)[1]] + [v for a, b, _ in self.spans for v in (a, b) if v > 0.0])
        # H(0) = 0 with the control the integration started from: a boundary arc from t = 0
        # starts at its entry control, not at the root it ended on (_last)
        last, self._last = self._last, dict(self.entries)
        r.append(1.0 + p0 @ self.flow.f(x0, self.controls(st, 0.5 * first, x0, p0), ()))
        self._last = last
        at[0.0] = np.r_[x0, p0]
        for i in range(self.problem.m):
            r += self._junctions(st, i, at)
        r += touch_rows
        self.size = self.size or len(r)
        return np.asarray(r, float)

    def _touch_rows(self, segs, touches, st: BangBang) -> list:
        """g = 0 and ġ = 0 at each touch, on the state reached before its jump."""
        ends = {b: yb for _, b, _, yb, _ in segs}
        out = []
        for (tc, _), (g, _, gdot) in zip(touches, self.touches):
            tc = float(min(max(tc, 0.0), st.tf))
            y = ends.get(tc, segs[0][2] if tc <= 0.0 else segs[-1][3])
            x = y[:self.n].tolist()
            out += [float(np.asarray(g(*x), float).ravel()[0]), float(np.asarray(gdot(*x), float).ravel()[0])]
        return out

    def _ride_rows(self, segs, st: BangBang, raw) -> list:
        """Per ride: S = 0 and ∂H/∂u_i = 0 at its entry (on the state and costate before the
        jump), ∂H/∂u_i = 0 at its exit; at an end of [0, tf] the unknowns that end fixes
        instead (``raw``: the rides' unknowns as given, t₁ and ν = 0 at the start, t₂ = tf
        at the end)."""
        ends = {b: yb for _, b, _, yb, _ in segs}
        out = []
        for k, ((t1, t2, _), rd, (z1, z2, zn)) in enumerate(zip(self.spans, self.rides, raw)):
            if rd.end == "start":
                out += [float(z1), float(zn)]
            else:
                y1 = ends.get(t1, segs[0][2] if t1 <= 0.0 else segs[-1][3])
                x1, p1 = y1[:self.n].tolist(), y1[self.n:]
                out.append(float(np.asarray(rd.S(*x1), float).ravel()[0]))
                out.append(self._hu(k, st, max(t1 - 1e-12 * st.tf, 0.0), x1, p1))
            if rd.end == "end":
                # t₂ pinned to tf; and μ(tf) = 0: where the target fixes S(x(tf)) = 0 too, the
                # jump ν and the target's multiplier along ∇S trade off (one row of the
                # target is implied by the arc), and this picks the multipliers
                y2 = segs[-1][3]
                x2, p2 = y2[:self.n].tolist(), y2[self.n:]
                out += [float(z2) - st.tf, self._hu(k, st, st.tf, x2, p2, start=self._last.get(k))]
            else:
                y2 = ends.get(t2, segs[0][2] if t2 <= 0.0 else segs[-1][3])
                x2, p2 = y2[:self.n].tolist(), y2[self.n:]
                out.append(self._hu(k, st, min(t2 + 1e-12 * st.tf, st.tf), x2, p2, start=self._last.get(k)))
        return out

    def _junctions(self, st: BangBang, i: int, at: dict) -> list:
        """σ_i = 0 at a bang-bang switch; σ_i and its derivatives up to 2q−1 at the start of a
        singular arc (also at t = 0); ∂H/∂u_i = 0 at the bound where an interior arc meets
        a bang arc (toc_cli.model.interior: the minimizer leaves the bound there)."""
        if getattr(self.laws.get(i), "interior", False):
            return self._interior_junctions(st, i, at)
        out, kinds = [], self.kinds[i]
        starts = [(0.0, 0)] if kinds[0] == "singular" else []
        for k, ts in enumerate(st.switches[i]):
            y = at[ts]
            if kinds[k + 1] == "singular":
                starts.append((ts, k + 1))
            elif kinds[k] != "singular":
                out.append(self._sigma(st, i, ts, y))
        for ts, k in starts:
            y = at[ts]
            law = self.laws[i]
            x, p = y[:self.n], y[self.n:]
            u = self.controls(st, ts + 1e-12 * st.tf, x, p)
            out += list(np.atleast_1d(law.derivatives_fn(x, p, u[self.others[i]])))
        return out

    def _interior_junctions(self, st: BangBang, i: int, at: dict) -> list:
        """At a junction of an interior arc of control i with a bang arc (value b): the
        unconstrained minimizer is at b, ∂H/∂u_i(x, p, u_i = b) = 0 (one condition per
        junction; none at t = 0 or tf)."""
        out, kinds, law = [], self.kinds[i], self.laws[i]
        for k, ts in enumerate(st.switches[i]):
            if kinds[k] != "singular" and kinds[k + 1] != "singular":     # bound to bound: H equal
                out.append(self._sigma(st, i, ts, at[ts]))
                continue
            x, p = at[ts][:self.n], at[ts][self.n:]
            u = self.controls(st, ts, x, p)
            bound = st.values[i][k] if kinds[k] != "singular" else st.values[i][k + 1]
            out.append(law.derivatives(x, p, bound, u[self.others[i]])[0])
        return out

    def _sigma(self, st: BangBang, i: int, ts: float, y) -> float:
        """σ_i at a switch between bounds (H equal at both), scaled by the range of u_i."""
        x, p = y[:self.n], y[self.n:]
        u = self.controls(st, ts, x, p)
        ua, ub = u.copy(), u.copy()
        ua[i], ub[i] = self.hi[i], self.lo[i]
        return p @ (self.flow.f(x, ua, ()) - self.flow.f(x, ub, ())) / (self.hi[i] - self.lo[i])



#: The residual of an unknown vector whose integration fails (after the first, which
#: fixes the residual's size): far above any converged residual, so least squares backs off.
_FAILED_RESIDUAL = 1e3
#: xtol, ftol and gtol of the least squares: at double precision's floor, so that
#: ``singular.shoot_tol`` on the residual, not a step criterion, decides convergence.
_LSQ_FLOOR = 1e-15


def solve_singular(problem: Problem, flow: Flow, st: BangBang, p0_guess, laws: dict,
                   tune: SingularTuning = DEFAULT.singular):
    """(SingularAnswer, '') or (None, reason): the shooting of the module doc, bounded by
    ``tune.shoot_max_eval`` residuals and ``tune.shoot_max_seconds``.  ``p0_guess``: p(0),
    or (p(0), :class:`Terminal`) with the active terminal constraints and their
    multipliers' guesses.  The interior-arc shooting's callers give it the budget
    ``singular.interior_shoot_seconds`` (the message names the setting)."""
    p0_guess, terminal = p0_guess if isinstance(p0_guess, tuple) else (p0_guess, Terminal())
    sh = _Shooting(problem, flow, laws, st, tune, terminal)
    z0 = np.r_[np.asarray(p0_guess, float), np.asarray(terminal.nu0, float).ravel(),
               np.asarray(terminal.touch_t0, float).ravel(), np.asarray(terminal.touch_nu0, float).ravel(),
               np.asarray(terminal.ride_z0, float).ravel(), st.z()]
    sh.deadline = time.perf_counter() + tune.shoot_max_seconds
    try:
        r0 = sh.residual(z0)
        if r0.size < z0.size:
            return None, (f"the singular-arc shooting has {r0.size} conditions for {z0.size} unknowns "
                          f"(structure {st.label(problem)})")
        res = least_squares(sh.residual, z0, method="lm", xtol=_LSQ_FLOOR, ftol=_LSQ_FLOOR, gtol=_LSQ_FLOOR,
                            max_nfev=tune.shoot_max_eval)
    except (FloatingPointError, ValueError, np.linalg.LinAlgError) as exc:
        return None, f"the singular-arc shooting failed ({exc})"
    except _OverBudget:
        return None, (f"the singular-arc shooting reached its time budget of {tune.shoot_max_seconds:g} s "
                      f"({_budget_key(laws)})")
    err = float(np.max(np.abs(res.fun))) if res.fun.size else 0.0
    if not err < tune.shoot_tol:
        return None, f"the singular-arc shooting did not converge (residual {err:.1e})"
    p0, nu, touches, rides, out = sh.split(res.x)
    sh.deadline = None
    pieces = [(a, b, sol) for a, b, _, _, sol in sh.pieces(out, p0, dense=True, touches=touches, rides=rides)]
    interior = tuple(i for i, law in laws.items() if getattr(law, "interior", False))
    angles = tuple(i for i in interior if laws[i].angle)
    spans = tuple((a, b, v, sh.entries.get(k, sh.rides[k].ref)) for k, (a, b, v) in enumerate(sh.spans))
    return SingularAnswer(structure=out, p0=p0, pieces=pieces, residual=err, interior=interior,
                          angles=angles, nu=tuple(float(v) for v in nu),
                          touches=tuple((float(t), float(v)) for t, v in touches), rides=spans,
                          ride_laws=sh.rides,
                          ride_switches=tuple(tuple(sh.switched.get(k, ())) for k in range(sh.r))), ""


def _budget_key(laws: dict) -> str:
    interior = any(getattr(law, "interior", False) for law in laws.values())
    return "singular.interior_shoot_seconds" if interior else "singular.shoot_max_seconds"


def answer_control(problem: Problem, flow: Flow, laws: dict, ans: SingularAnswer):
    """u(t) of the answer: bounds on bang arcs, u^s(x(t), p(t)) of the shooting on singular ones."""
    sh = _Shooting(problem, flow, laws, ans.structure, terminal=Terminal(rides=ans.ride_laws))
    sh.set_spans(ans.structure, [(a, b, v) for a, b, v, _ in ans.rides])
    # per ride, the root each stretch between its changes of root starts from
    starts = [[(a, float(u))] + [(float(ts), float(v)) for ts, v in (ans.ride_switches[k] if k < len(
        ans.ride_switches) else ())] for k, (a, _, _, u) in enumerate(ans.rides)]
    stretch = {}

    def control(t):
        t = float(t)
        for k, st_k in enumerate(starts):       # the stretch of each ride t is in
            j = max(int(np.searchsorted([s0 for s0, _ in st_k], t, side="right")) - 1, 0)
            if stretch.get(k) != j:
                stretch[k] = j
                sh._last[k] = st_k[j][1]
        y = ans.state_costate(t)
        return sh.controls(ans.structure, t, y[:problem.n], y[problem.n:])
    return control


def _ride_costate(problem: Problem, laws: dict, ans: SingularAnswer, t, X, P, U):
    """(P with λ = p + μ∇S on each ride, the least μ on the rides): the costate of the
    direct-adjoining form, continuous, minimizing H on a boundary arc as elsewhere
    (:class:`Ride`); μ from the shooting's costate."""
    P = P.copy()
    least = np.inf
    for (a, b, _, _), rd in zip(ans.rides, ans.ride_laws):
        i = rd.control
        others = [problem.controls.index(str(o)) for o in laws[i].others]
        for k in (k for k in range(t.size) if _within(a, b, float(t[k]), ans.structure.tf)):
            x, u = X[:, k].tolist(), U[:, k]
            hu = laws[i].derivatives(x, P[:, k], u[i], u[others])[0]
            mu = -hu / float(rd.s1(*x, *u.tolist())[1])
            least = min(least, mu)
            P[:, k] = P[:, k] + mu * np.asarray(rd.grad(*x), float).ravel()
    return P, least


def check_singular(problem: Problem, flow: Flow, laws: dict, ans: SingularAnswer,
                   tune: VerifyTuning = DEFAULT.verify) -> NecessaryConditions:
    """Pontryagin's conditions (toc_cli.necessary.conditions) on the shooting's own
    state–costate trajectory: H constant, σ at the switches and on the singular arcs,
    the minimizer on bang arcs, GLC ≥ 0."""
    st = ans.structure
    t = np.linspace(0.0, st.tf, tune.costate_points)
    Y = np.array([ans.state_costate(tk) for tk in t]).T
    control = answer_control(problem, flow, laws, ans)
    U = np.array([control(tk) for tk in t]).T
    if any(getattr(law, "interior", False) for law in laws.values()):
        P, least = (_ride_costate(problem, laws, ans, t, Y[:problem.n], Y[problem.n:], U) if ans.rides
                    else (Y[problem.n:], np.inf))
        nec = interior_conditions(problem, flow, st, (t, Y[:problem.n], P, U), laws, tune)
        if not ans.rides:
            return nec
        text = f"boundary arcs: least μ = {least:.3g}" if np.isfinite(least) else "boundary arcs"
        failures = list(nec.failures)
        if np.isfinite(least) and not least >= -_MU_TOL:
            failures.append(f"the multiplier μ of a boundary arc is {least:.2g} (it must be ≥ 0)")
        return replace(nec, consistent=not failures, failures=tuple(failures),
                       reason="; ".join(r for r in (nec.reason, text) if r))
    return conditions(problem, flow, st, (t, Y[:problem.n], Y[problem.n:], U, np.zeros((0, t.size))), tune)
