"""Piecewise-constant-control flow of the ORIGINAL dynamics, with sensitivities.

Used by the exact bang-bang finish and the replay.  sign(v) terms are kept
as they are: each sign argument g_j(x) is an event function, the integration
stops where g_j crosses zero, and the sign is flipped there.  The sensitivity
matrix S = ∂x/∂z of the terminal state with respect to the switch times and
tf is carried along (Ṡ = f_x S), with the jump f(u⁻) − f(u⁺) at a switch and
the saltation update S⁺ = S⁻ + (f⁺ − f⁻)(∇gᵀS⁻)/(∇gᵀf⁻) at a friction event.
"""

from __future__ import annotations

import copy
import signal
import sys
import threading
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import ode

from ..lazy import sympy as sp
from ..settings import DEFAULT, RoundOff
from ..cache import compiled_set
from .ivp import solve_ivp
from .pmp import floats, scalar_from, scalar_item, scalar_wrap, sign_arguments, sign_expressions, sign_functions
from .problem import Problem


class Sticking(RuntimeError):
    """A velocity reached zero and friction would hold it there (not handled)."""


class _NotDerived(Exception):
    """A derivation not run: it would import sympy into a process that has not (Flow.sens_rhs)."""


class Diverged(RuntimeError):
    """The state left the box |x| <= x_max (finite-time blow-up under this control)."""


@dataclass
class Segment:
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    s: np.ndarray


class Flow:
    """Compiled f(x, u, s), f_x(x, u, s) with s_j standing for sign(g_j(x))."""

    def __init__(self, problem: Problem, roundoff: RoundOff = DEFAULT.roundoff):
        self.problem, self.eps = problem, roundoff
        self.n, self.m = problem.n, problem.m
        self.sign_args = sign_arguments(problem)
        self.ns = len(self.sign_args)
        key, self._dyn, self._values = problem.derivation    # the constants bound, not keyed
        self._key = list(key)
        self._sym = None
        self._odes: dict = {}             # Fortran DOP853 integrators by function and options
        funcs = compiled_set(["flow", *self._key], self._build, bind=self._values)
        self._f = funcs["f_vec"][1]                                            # on arrays (f_vec)
        self._fs = scalar_from(funcs["f"])
        self._ffx = scalar_from(funcs["ffx"])                  # f and f_x in one call (the costate sweep)
        self._ffx_item = funcs["ffx"]                          # (meta, raw function): sens_rhs builds on it
        self._g = sign_functions(problem)["point"]
        self._dg = [scalar_from(funcs[f"dg{j}"]) for j in range(self.ns)]
        self._sens: dict = {}
        self.target_zero = _target_zero(problem, self.sign_args, self.eps, self._g)
        #: A consumer's stop test, called before every :func:`integrate_arcs`: it raises to
        #: end the work in progress (the fast loop's hand-off, once a better candidate is in).
        self.poll = None

    def _symbolic(self):
        """f with s_j for sign(g_j(x)), f_x, and the arguments [x, u, s] (derived once, and
        only when the cache misses)."""
        if self._sym is None:
            x, u = self.problem.x_syms, self.problem.u_syms
            s = sp.symbols(f"s_0:{self.ns}", real=True) if self.ns else ()
            rep = {a: si for a, si in zip(sign_expressions(self.problem), s)}
            f = sp.Matrix([e.replace(sp.sign, lambda a: rep[a]) if e.has(sp.sign) else e
                           for e in self._dyn])
            self._sym = (f, f.jacobian(x), [*x, *u, *s])
        return self._sym

    def _build(self) -> dict:
        f, fx, args = self._symbolic()
        x = self.problem.x_syms
        ffx = scalar_item(args, [*f, *fx])
        ffx[4]["fx_nonzero"] = [[i, j] for i in range(self.n) for j in range(self.n) if fx[i, j] != 0]
        out = {"f_vec": (args, list(f), "numpy", True, {}), "f": scalar_item(args, list(f)), "ffx": ffx}
        for j, g in enumerate(sign_expressions(self.problem) if self.ns else ()):
            out[f"dg{j}"] = scalar_item(x, [sp.diff(g, xi) for xi in x])
        return out

    def with_problem(self, problem: Problem) -> "Flow":
        """This flow (same dynamics and bounds, compiled once) for another x0 or x_f."""
        out = copy.copy(self)
        out.problem = problem
        out.target_zero = _target_zero(problem, self.sign_args, self.eps, self._g)
        return out

    @property
    def linear(self):
        """(A, B, c) as floats where ẋ = A x + B u + c is linear time-invariant with no
        sign() (toc_cli.model.linear; read from the parse snapshot), else None: then
        :func:`integrate_arcs` takes the matrix exponentials of :func:`_linear_arcs`."""
        if not hasattr(self, "_linear"):
            from .linear import linear_system
            from .problem import Deferred

            # (dynamics the parse snapshot did not read as linear or not are not derived
            # for it: that would import sympy into a cached solve)
            unknown = isinstance(self.problem.dynamics, Deferred) and self.problem.known("linear") is None
            ls = linear_system(self.problem) if self.ns == 0 and not unknown else None
            self._linear = None if ls is None else ls.floats()
        return self._linear

    def f(self, x, u, s):
        return self._fs(*floats(x), *floats(u), *floats(s))

    def f_vec(self, X, U, S=()):
        """f on many points: X (n, N), U (m, N), S (ns, N) -> (n, N)."""
        N = X.shape[1]
        vals = self._f(*X, *U, *S)
        return np.array([np.broadcast_to(np.asarray(v, float), (N,)) for v in vals])

    def f_fx(self, x, u, s):
        v = self._ffx(*floats(x), *floats(u), *floats(s))
        return v[: self.n], v[self.n:].reshape(self.n, self.n)

    def sens_rhs(self, nz: int):
        """One compiled function (x, S (n×nz, row-major), u, s) -> [f; (f_x S) row-major].

        The right-hand side of the state and its sensitivities in one call (about twice
        faster than f_fx plus a matrix product); one per nz, derived and cached.  Where
        the cache has none for this nz and the process has not imported sympy (a cached
        solve that finishes a structure with a number of switches no earlier solve
        needed), the derivation, which would import it (about 0.3 s), is not run: the
        function is generated from the cached f and f_x instead (:func:`_sens_source`;
        the same values to round-off, slower per call, not cached).
        """
        if nz not in self._sens:
            def build():
                if "sympy" not in sys.modules:
                    raise _NotDerived()
                f, fx, args = self._symbolic()
                S = sp.Matrix(self.n, nz, sp.symbols(f"S_0:{self.n * nz}", real=True))
                return {"sens": scalar_item([*args[: self.n], *S, *args[self.n:]], [*f, *(fx * S)])}
            try:
                self._sens[nz] = scalar_from(compiled_set(["sens", str(nz), *self._key], build,
                                                          bind=self._values)["sens"])
            except _NotDerived:
                self._sens[nz] = self._sens_from_ffx(nz)
        return self._sens[nz]

    def _sens_from_ffx(self, nz: int):
        meta, ffx = self._ffx_item
        nonzero = meta.get("fx_nonzero")
        if nonzero is None:                         # (an entry written before the pattern was kept)
            nonzero = [[i, j] for i in range(self.n) for j in range(self.n)]
        namespace = {"ffx": ffx}
        exec(compile(_sens_source(self.n, nz, nonzero), f"<toc sens {self.n}x{nz}>", "exec"), namespace)
        return scalar_wrap(namespace["sens"], meta["modules"], self.n * (nz + 1))

    def g(self, x):
        xs = floats(x)
        return np.array([gj(*xs)[0] for gj in self._g], dtype=float)

    def dg(self, j, x):
        return self._dg[j](*floats(x))

    def initial_signs(self, x, u):
        """sign(g_j) at x; where g_j = 0, the sign the flow moves g_j to."""
        s = np.sign(self.g(x)) if self.ns else np.zeros(0)
        for j in np.flatnonzero(s == 0):
            for cand in (1.0, -1.0):
                s2 = s.copy()
                s2[j] = cand
                rate = self.dg(j, x) @ self.f(x, u, s2)
                if np.sign(rate) == cand:
                    s = s2
                    break
            else:
                raise Sticking(f"{self.sign_args[j]} = 0 at the start of an arc and friction holds it")
        return s


def _target_zero(problem: Problem, sign_args, eps: RoundOff, g_funcs) -> np.ndarray:
    """Which sign arguments the target puts exactly on their zero (e.g. a final
    velocity of 0): the state reaches g_j = 0 at tf itself.  g_j's free symbols (recorded
    in a parse snapshot, else read from the expressions) must all be fixed states, and the
    compiled g_j (``g_funcs``) must vanish at the target."""
    if not sign_args:
        return np.zeros(0, bool)
    free = problem.known("sign_free")
    if free is None:
        free = [sorted(str(v) for v in a.free_symbols) for a in sign_args]
    fixed_names = {problem.states[i] for i in problem.fixed}
    xf = [problem.final[i] if problem.final[i] is not None else 0.0 for i in range(problem.n)]
    return np.array([set(names) <= fixed_names and abs(float(g(*xf)[0])) < eps.target_eps
                     for names, g in zip(free, g_funcs)], bool)


def control_at(values, switches, t):
    """Piecewise-constant control: arc k of control i holds values[i][k]."""
    return np.array([v[int(np.searchsorted(sw, t, side="right"))] for v, sw in zip(values, switches)])


def controls_on(values, switches, t) -> np.ndarray:
    """:func:`control_at` at every time of the array ``t``: shape (m, N)."""
    t = np.asarray(t, float)
    return np.array([np.asarray(v)[np.searchsorted(sw, t, side="right")] for v, sw in zip(values, switches)])


@dataclass(frozen=True)
class ArcOptions:
    """How :func:`integrate_arcs` integrates.

    ``sens``: also return S = ∂x(tf)/∂z, z = (switch times control by control, tf).
    ``rtol``, ``atol``: tolerances (None: the flow's round-off tuning).  ``dense``:
    return the pieces.  ``max_events``: friction events before it counts as
    chattering.  ``x_max``: the blow-up bound.  ``end_guard``: events of the sign
    arguments that vanish at the target (``flow.target_zero``, e.g. a final
    velocity of zero) are not applied in the last ``end_guard·tf``: the sign of
    the final approach is kept.  Such a velocity reaches zero exactly at tf, so
    without the guard the map z -> x(tf) has a kink at the solution and Newton's
    method converges only linearly, or stalls; at a solution the guarded crossing
    is at tf itself, and the replay, which has no guard, checks that.
    """

    sens: bool = False
    rtol: float | None = None
    atol: float | None = None
    dense: bool = False
    max_events: int = DEFAULT.finish.max_events
    x_max: float | None = None
    end_guard: float = 0.0


def integrate_arcs(flow: Flow, x0, control, opts: ArcOptions = ArcOptions()):
    """Integrate the original dynamics under a bang-bang ``control`` (a BangBang, or any
    object with ``values``: per control the value of each arc, ``switches``: per control
    the sorted switch times, and ``tf``) from ``x0``, as ``opts`` says (:class:`ArcOptions`).

    Returns (x(tf) shape (n,), S shape (n, nz) or None, the list of Segments if dense).
    ``flow.poll``, when set, is called first (it may raise; nothing has changed then).
    """
    if flow.poll is not None:
        flow.poll()
    tf = control.tf
    if not opts.dense and flow.linear is not None:
        return _linear_arcs(flow.linear, x0, control, opts)
    sens, dense, end_guard = opts.sens, opts.dense, opts.end_guard
    columns, pieces = _arcs_in_order(control)
    run = _Run(flow=flow, tf=tf, sens=sens, rtol=flow.eps.rtol if opts.rtol is None else opts.rtol,
               atol=flow.eps.atol if opts.atol is None else opts.atol, dense=dense, x_max=opts.x_max,
               max_events=opts.max_events,
               t_guard=tf * (1 - end_guard) if (end_guard and flow.ns and flow.target_zero.any()) else None)
    x = np.asarray(x0, float).copy()
    S = np.zeros((flow.n, columns)) if sens else None
    s = flow.initial_signs(x, pieces[0][4])
    for a, b, col, u_old, u in pieces:
        if col is not None:                             # a control switch at a
            if sens:
                S[:, col] += flow.f(x, u_old, s) - flow.f(x, u, s)
            if flow.ns:
                s = _resign(flow, x, u, s)
        x, S, s = run.arc(x, S, u, s, (a, b))
    segs = run.segs
    if dense and segs and np.any(segs[-1].s != s):
        # an event exactly at tf: record the final signs as a zero-length piece
        segs.append(Segment(t=np.array([tf, tf]), x=np.stack([x, x], axis=1), u=u.copy(), s=s.copy()))
    if sens:
        S[:, -1] += flow.f(x, u, s)
    return x, S, segs


def _arcs_in_order(control):
    """A bang-bang control's arcs in time order, for :func:`integrate_arcs` and
    :func:`_linear_arcs`: (the number of sensitivity columns (every switch, then tf),
    [(a, b, the column of the switch at a or None for the first arc, u before a, u on
    [a, b])]); switch times clipped to [0, tf]."""
    values, switches, tf = control.values, control.switches, control.tf
    m = len(values)
    offsets = np.cumsum([0] + [len(sw) for sw in switches])
    events = sorted((float(t), i, k) for i, sw in enumerate(switches) for k, t in enumerate(sw))
    times = [0.0] + [min(max(e[0], 0.0), tf) for e in events] + [tf]
    arcs = [0] * m
    u = np.array([values[i][0] for i in range(m)], float)
    pieces = [(times[0], times[1], None, u, u)]
    for idx, (_, i, k) in enumerate(events, start=1):
        u_old = u
        arcs[i] = k + 1
        u = np.array([values[j][arcs[j]] for j in range(m)], float)
        pieces.append((times[idx], times[idx + 1], int(offsets[i] + k), u_old, u))
    return int(offsets[-1]) + 1, pieces


def _sens_source(n: int, nz: int, nonzero) -> str:
    """Python source of ``sens(x_0..x_{n-1}, S_0..S_{n·nz-1}, *rest)``: ``v = ffx(x, *rest)``
    (f, then f_x row-major) and the list [f; f_x S], each entry of f_x S the sum over the
    nonzero f_x[i, j] of f_x[i, j]·S[j, k], in increasing j (0.0 where row i of f_x is 0).
    The names are generated (no text of the problem enters the code)."""
    xs = [f"x_{i}" for i in range(n)]
    ss = [f"S_{i}" for i in range(n * nz)]
    rows: dict = {}
    for i, j in nonzero:
        rows.setdefault(int(i), []).append(int(j))
    out = [f"v[{i}]" for i in range(n)]
    for i in range(n):
        for k in range(nz):
            terms = [f"v[{n + i * n + j}]*S_{j * nz + k}" for j in sorted(rows.get(i, ()))]
            out.append(" + ".join(terms) if terms else "0.0")
    return (f"def sens({', '.join(xs + ss)}, *rest):\n"
            f"    v = ffx({', '.join(xs)}, *rest)\n"
            f"    return [{', '.join(out)}]\n")


def _linear_arcs(lin, x0, control, opts: ArcOptions):
    """:func:`integrate_arcs` (without dense output) of ẋ = A x + B u + c, exactly up to
    round-off: over an arc of length τ with constant u, [x; 1] is multiplied by
    exp([[A, B u + c], [0, 0]] τ), whose top-left block e^{Aτ} also carries the
    sensitivities.  A switch of control i at t_s from u⁻ to u⁺ adds the column
    B (u⁻ − u⁺), which reaches tf as e^{A(tf − t_s)} B (u⁻ − u⁺); the tf column is
    f(x(tf), u(tf)) (Pontryagin et al. 1962, ch. III: the flow of a linear system is its
    matrix exponential).  ``opts.x_max``, the blow-up bound, is tested at the arcs' ends."""
    from scipy.linalg import expm

    A, B, c = lin
    n = A.shape[0]
    columns, pieces = _arcs_in_order(control)
    x = np.asarray(x0, float).copy()
    S = np.zeros((n, columns)) if opts.sens else None
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A
    for a, b, col, u_old, u in pieces:
        if col is not None and S is not None:           # a control switch at a
            S[:, col] += B @ (u_old - u)
        if b > a:
            M[:n, n] = B @ u + c
            E = expm(M * (b - a))
            x = E[:n, :n] @ x + E[:n, n]
            if S is not None:
                S = E[:n, :n] @ S
            if opts.x_max is not None and not np.max(np.abs(x)) <= opts.x_max:
                raise BlownUp(f"|x| exceeded {opts.x_max:g} at t = {b:.4g}")
    if S is not None:
        S[:, -1] += A @ x + B @ u + c
    return x, S, []


@dataclass
class _Run:
    """One :func:`integrate_arcs` call: its options, the end guard's time (None: no
    guard), and what it collects (dense segments, the count of friction events)."""

    flow: Flow
    tf: float
    sens: bool
    rtol: float
    atol: float
    dense: bool
    x_max: float | None
    max_events: int
    t_guard: float | None
    segs: list = field(default_factory=list)
    n_events: int = 0

    def arc(self, x, S, u, s, span):
        """Integrate one arc span = (a, b) of constant u, flipping signs at friction events
        (with the end guard past t_guard).  Returns (x, S, s) at b."""
        flow, tf, t_guard = self.flow, self.tf, self.t_guard
        a, b = span
        skip = flow.target_zero if t_guard is not None else None
        t = a
        while b - t > flow.eps.arc_eps * max(1.0, tf):
            if t_guard is not None and t < t_guard < b:
                # stop at the guard, then go on without the guarded events
                x, S, t, hit, seg = self.piece(x, S, u, s, (t, t_guard))
            else:
                x, S, t, hit, seg = self.piece(x, S, u, s, (t, b),
                                               skip=skip if (t_guard is not None and t >= t_guard) else None)
            if seg is not None:
                self.segs.append(seg)
            if hit is None:
                if t < b:
                    continue            # stopped at the guard
                break
            self.n_events += 1
            if self.n_events > self.max_events:
                raise Sticking("too many friction events (chattering at a zero velocity)")
            S, s = _flip(flow, (x, S, u, s), hit, self.sens, stuck=b - t > flow.eps.stick_eps * max(1.0,
                                                                                                    tf), t=t)
        return x, S, s

    def piece(self, x, S, u, s, span, skip=None):
        """Integrate from a towards b (span = (a, b)); stop at the first event of a sign
        argument not in ``skip``.  Returns (x, S, t_end, the event's index or None, Segment or None)."""
        return _piece(self.flow, (x, S, u, s), span, self, skip)


def _flip(flow, state, hit, sens, stuck, t):
    """A friction event of sign argument ``hit`` at state = (x, S, u, s): flip its sign,
    apply the saltation update S⁺ = S⁻ + (f⁺ − f⁻)(∇gᵀS⁻)/(∇gᵀf⁻); raise Sticking when
    friction holds it at zero (``stuck``: not at the very end of the arc)."""
    x, S, u, s = state
    s_old = s.copy()
    s = s.copy()
    s[hit] = -s[hit]
    rate = flow.dg(hit, x) @ flow.f(x, u, s)
    if np.sign(rate) != s[hit] and stuck:
        raise Sticking(f"{flow.sign_args[hit]} reaches 0 at t = {t:.6g} and friction holds it")
    if sens:
        fm, fp = flow.f(x, u, s_old), flow.f(x, u, s)
        dg = flow.dg(hit, x)
        S = S + np.outer(fp - fm, dg @ S) / (dg @ fm)
    return S, s


def _crossing(event, state, span, n) -> float:
    """The zero of g(x(t)) on span = (t0, t1), where g changes sign; event = (g, direction,
    slope) with slope(x) = ∇g·ẋ, state(t) the integrated state.  Newton's method from
    the chord's zero, kept inside the shrinking bracket (bisection where a step leaves
    it), until a step is below _NEWTON_DONE (relative) or the bracket below 4 ulp."""
    g, _, slope = event
    (lo, hi), eps = span, 4 * np.finfo(float).eps

    def gv(t):
        return g(*state(t)[:n].tolist())[0]
    g_lo, g_hi = gv(lo), gv(hi)
    if g_lo == 0 or g_hi == 0:
        return lo if g_lo == 0 else hi
    t = lo + (hi - lo) * g_lo / (g_lo - g_hi)
    for _ in range(60):
        gt = gv(t)
        if gt == 0:
            return t
        if (gt > 0) == (g_lo > 0):
            lo, g_lo = t, gt
        else:
            hi = t
        scale = max(1.0, abs(t))
        d = slope(state(t)[:n])
        step = gt / d if d != 0 and np.isfinite(d) else np.inf
        if abs(step) <= _NEWTON_DONE * scale:
            # quadratic convergence: the error is now that of the integration, whose
            # noise would send a further step either way
            return min(max(t - step, lo), hi)
        t_new = t - step
        if not lo < t_new < hi:
            t_new = 0.5 * (lo + hi)
        if hi - lo <= eps * scale:
            return t_new
        t = t_new
    return t


#: a Newton step of the event location below this × max(1, |t|) ends it (_crossing)
_NEWTON_DONE = 1e-12


def _resign(flow, x, u, s):
    """After a control switch, signs stay unless a sign argument sits at zero."""
    g = flow.g(x)
    if np.all(np.abs(g) > flow.eps.surface_eps):
        return s
    return flow.initial_signs(x, u)


def _piece_fortran(flow, fn, us, y0, span, tol, bound, events=()):
    """DOP853 from scipy's Fortran ``ode`` interface: the same method as solve_ivp's
    DOP853 with the stepping loop in compiled code (several times faster) on ẏ = fn(*y, *us);
    ``bound`` = (x_max or None, n): the blow-up bound on the first n components, tested
    after every step (:class:`BlownUp` at the first step that ends beyond it, as
    solve_ivp's blow-up event stops there; integrating on into the singularity costs
    many times the arc).  One integrator per function and tolerances is kept on the flow
    (setting one up costs about as much as a short arc).

    ``events`` = ((g, direction, slope), ...): terminal zero crossings, found as solve_ivp
    finds them (a sign change over a step, in the event's direction) and located by
    :func:`_crossing` on g(y(τ)), y(τ) integrated from the step's start (solve_ivp uses
    its dense output, which scipy's Fortran interface does not give).  Returns (y at the end, the
    end time, the index of the event that ended the piece or None)."""
    (a, b), (rtol, atol), (x_max, n) = span, tol, bound
    key = (id(fn), rtol, atol)
    got = flow._odes.get(key)
    if got is None or got[0] is not fn:
        # the parameters are the watch's, not f_params: scipy would pass those to the solout too
        watch = _StepWatch()

        def rhs(t, y):
            return fn(*y.tolist(), *watch.us)
        r = ode(rhs).set_integrator("dop853", rtol=rtol, atol=atol, nsteps=flow.eps.max_steps)
        r.set_solout(watch.step)
        got = flow._odes[key] = (fn, r, watch)
    r, watch = got[1], got[2]

    def run(y_start, t_start, t_end, evs=()):
        watch.start(us, x_max, n, evs, t_start, y_start)
        r.set_initial_value(y_start, t_start)
        with warnings.catch_warnings(), _signals_held():
            warnings.simplefilter("ignore", UserWarning)    # "larger nsteps is needed" etc.: checked below
            y = r.integrate(t_end)
        if watch.blown is not None:
            raise BlownUp(f"|x| exceeded {x_max:g} at t = {watch.blown:.4g}")
        if not watch.crossed and (not r.successful() or not np.all(np.isfinite(y))):
            raise Diverged(f"integration failed (dop853 code {r.get_return_code()})")
        return y                                # (the watch saw the last step's end too)

    y = run(y0, a, b, events)
    if not watch.crossed:
        return y, b, None
    (t0, y_0), (t1, y_1), hit = watch.crossed
    at = {t0: y_0, t1: y_1}                     # the step's ends, as the integration gave them

    def state(t):
        if t not in at:
            at[t] = run(y_0, t0, t)
        return at[t]

    first = None
    for k in hit:                               # the earliest root among the events crossed
        te = _crossing(events[k], state, (t0, t1), n)
        if first is None or te < first[0]:
            first = (te, k)
    te, k = first
    return state(te), te, k


class BlownUp(Diverged):
    """|x| passed x_max: the piece ends there whichever integrator runs it."""


#: Signals whose Python handlers raise (the time limit's SIGALRM, Ctrl-C, SIGTERM): held
#: back while the Fortran integrator runs (:func:`_signals_held`)
_HELD = tuple(getattr(signal, n) for n in ("SIGALRM", "SIGINT", "SIGTERM") if hasattr(signal, n))


@contextmanager
def _signals_held():
    """Hold back the signals of ``_HELD`` during a Fortran integration and deliver them when
    it returns.  An exception raised in an f2py callback (the right-hand side, the solout)
    does not stop the Fortran code: the time limit's TimeLimit raised there left the
    integrator running on and, at times, the process crashing (a segmentation fault).
    Blocking the signals would not do: the kernel hands a process signal to another thread
    (BLAS's), whose C handler still trips Python's.  So, in the main thread, their Python
    handlers are swapped for one that only records the signal, and the recorded one is
    handed to its own handler afterwards, in Python code.  One integration is bounded
    (``nsteps``), so the delay is too."""
    if threading.current_thread() is not threading.main_thread() or not _HELD:
        yield
        return
    caught: list = []

    def record(signum, frame):
        caught.append(signum)
    old = {sig: signal.signal(sig, record) for sig in _HELD}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        for sig in caught[:1]:
            handler = old[sig]
            if callable(handler):
                handler(sig, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(sig)


class _StepWatch:
    """The per-piece parameters of a cached Fortran integrator: the right-hand side's
    control and sign values, the blow-up bound its solout tests after every step, and
    the sign arguments whose zero crossings end the piece (:func:`_piece_fortran`)."""

    def __init__(self):
        self.us: tuple = ()
        self.x_max: float | None = None
        self.n = 0
        self.blown: float | None = None      # the time of the first step past x_max
        self.events: tuple = ()              # (g_j, direction, slope) per watched sign argument
        self.last = None                     # (t, y, g values) after the last step
        self.crossed: tuple = ()             # (the step's start, its end, the events that crossed)

    def start(self, us, x_max, n, events=(), t0=0.0, y0=None) -> None:
        self.us, self.x_max, self.n, self.blown = us, x_max, n, None
        self.events, self.crossed = tuple(events), ()
        self.last = (t0, np.array(y0, float), self._g(y0)) if self.events else None

    def _g(self, y):
        x = y[:self.n].tolist()
        return [e[0](*x)[0] for e in self.events]

    def step(self, t, y) -> int:
        if self.x_max is not None and max(map(abs, y[:self.n].tolist())) > self.x_max:
            self.blown = t
            return -1                        # stop the integration here
        if self.events:
            g = self._g(y)
            t0, y0, g0 = self.last
            # solve_ivp's rule: a sign change (a zero counts) in the event's direction
            hit = [k for k, ((_, d, _), a, b) in enumerate(zip(self.events, g0, g))
                   if ((a <= 0 <= b) and d >= 0) or ((a >= 0 >= b) and d <= 0)]
            if hit and t > t0:
                self.crossed = ((t0, y0), (t, np.array(y, float)), hit)
                return -1
            self.last = (t, np.array(y, float), g)
        return 0


def _piece_events(flow, watched, s, x_max) -> list:
    """Terminal events: each watched sign argument crossing zero in the direction that
    flips its sign, and |x| reaching x_max (a blow-up)."""
    n = flow.n
    evs = []
    for j in watched:
        def ev(t, y, j=j):
            return flow._g[j](*y[:n].tolist())[0]
        ev.terminal = True
        ev.direction = -s[j] if s[j] != 0 else 0
        evs.append(ev)
    if x_max is not None:
        def blow(t, y):
            return x_max - np.max(np.abs(y[:n]))
        blow.terminal = True
        evs.append(blow)
    return evs


def _piece(flow, state, span, run: _Run, skip=None):
    """:meth:`_Run.piece`: one solve_ivp (or Fortran DOP853) call with the run's options."""
    (x, S, u, s), (a, b) = state, span
    sens, rtol, atol, dense, x_max = run.sens, run.rtol, run.atol, run.dense, run.x_max
    n = flow.n
    watched = [j for j in range(flow.ns) if skip is None or not skip[j]]

    fn = flow.sens_rhs(S.shape[1]) if sens else flow._fs
    us = (*floats(u), *floats(s))

    def rhs(t, y):
        return fn(*y.tolist(), *us)

    y0 = np.concatenate([x, S.ravel()]) if sens else x
    if not dense:
        def slope(j):
            return lambda xs: float(flow.dg(j, xs) @ flow.f(xs, u, s))
        events = [(flow._g[j], -s[j] if s[j] != 0 else 0, slope(j)) for j in watched]
        try:
            y, t_end, k = _piece_fortran(flow, fn, us, y0, (a, b), (rtol, atol), (x_max, n), events)
            if k is not None and t_end - a <= flow.eps.start_event_eps * max(1.0, b):
                # an event at the very start of the piece (we just flipped it): on past it,
                # as below
                y, t_end, k = _piece_fortran(flow, fn, us, y0, (a, b), (rtol, atol), (x_max, n))
            return y[:n], (y[n:].reshape(n, -1) if sens else None), t_end, \
                (None if k is None else watched[k]), None
        except BlownUp:
            raise
        except Diverged:
            pass        # e.g. "step size too small" on a sliver of an arc: solve_ivp below decides
    evs = _piece_events(flow, watched, s, x_max)
    sol = solve_ivp(rhs, (a, b), y0, method="DOP853", rtol=rtol, atol=atol, events=evs or None,
                    dense_output=False)
    if sol.status == -1:
        raise Diverged(f"integration failed: {sol.message}")
    if x_max is not None and sol.status == 1 and len(sol.t_events[-1]):
        raise Diverged(f"|x| exceeded {x_max:g} at t = {sol.t_events[-1][0]:.4g}")
    y = sol.y[:, -1]
    hit = None
    t_end = sol.t[-1]
    if sol.status == 1:
        for k, te in enumerate(sol.t_events[: len(watched)]):
            if len(te):
                # ignore an event at the very start of the piece (we just flipped it)
                if te[0] - a > flow.eps.start_event_eps * max(1.0, b):
                    hit = watched[k]
                    t_end = te[0]
                    y = sol.y_events[k][0]
                    break
        if hit is None:
            # event at the start only: continue past it
            sol = solve_ivp(rhs, (a, b), y0, method="DOP853", rtol=rtol, atol=atol)
            y, t_end = sol.y[:, -1], b
    seg = None
    if dense:
        keep = sol.t <= t_end
        seg = Segment(t=np.append(sol.t[keep], t_end), x=np.hstack([sol.y[:n, keep], y[:n, None]]),
                      u=u.copy(), s=s.copy())
    xn = y[:n]
    Sn = y[n:].reshape(n, -1) if sens else None
    return xn, Sn, t_end, hit, seg
