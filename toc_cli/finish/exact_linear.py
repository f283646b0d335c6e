"""Bang-bang candidates of a linear time-invariant problem, finished, replayed and checked
in ball arithmetic (python-flint's arb).

For ẋ = A x + B u + c (toc_cli.model.linear) and a piecewise-constant control, the
state at tf is a product of matrix exponentials, one per segment between switches:
[x; 1] ↦ exp([[A, B u_s + c], [0, 0]] h_s) [x; 1].  The costate of the time-optimal
problem is p(t) = exp(Aᵀ(tf − t)) ν̃ (eq. 9 with ∂f/∂x = A), ν̃ the multipliers of the
fixed final states (0 on the free ones), and the switching functions are σ_c = b_cᵀ p.
The finish solves the conditions of a normal extremal (p₀ = 1):

* x_i(tf) = x_f,i for every fixed state i (the target);
* σ_c(τ) = 0 at every switch τ of control c (eq. 10: the control switches where the
  minimizer of H changes);
* H(tf) = 1 + ν̃ᵀ(A x(tf) + B u(tf) + c) = 0 (free tf);

for the switch times, tf and ν, by Newton's method with analytic derivatives
(∂x(tf)/∂τ = exp(A(tf − τ))·(w⁻ − w⁺), w = B u + c either side of the switch), first on
the target alone (minimum-norm steps), then on all of them.  Every number is a ball
(midpoint and radius) at a precision of ``exact.prec_bits`` and more: where the
sensitivities span more orders of magnitude than a double holds (a chain of 18 or
more integrators: ∂x₁(tf)/∂τ grows like (tf − τ)ⁿ⁻¹/(n − 1)!), floating point
cannot even replay the exact optimum to the target, while the balls carry it.

The replay starts again from the switch times as the answer gives them (decimal
strings of ``exact.digits`` digits), at a higher precision: its terminal miss is an
upper bound, not an estimate.  The necessary conditions are checked on the costate
exp(Aᵀ(tf − t)) ν̃ at the uniform check points: no σ_c may be provably of the sign
that selects the other bound (a ball that holds 0 decides nothing; a σ_c whose sign
is decided nowhere does not set tf and is refused), σ_c vanishes at the switches,
and H is constant.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..model.linear import LinearSystem
from ..model.problem import Problem
from ..model.structure import BangBang
from ..settings import DEFAULT, ExactTuning, VerifyTuning


@dataclass(frozen=True)
class ExactResult:
    """A finished bang-bang control and its exact replay and conditions (``bb`` None: the
    finish failed, ``reason`` says why)."""

    bb: BangBang | None
    reason: str = ""
    prec: int = 0

    @property
    def exact(self) -> tuple | None:
        """The answer's switch times (per control) and tf as decimal strings."""
        return None if self.bb is None else self.bb.exact[:2]


def _flint():
    import flint

    return flint


class _Precision:
    """Set arb's working precision (bits) for a block, and restore it."""

    def __init__(self, bits: int):
        self.bits = int(bits)

    def __enter__(self):
        ctx = _flint().ctx
        self.old, ctx.prec = ctx.prec, self.bits
        return self

    def __exit__(self, *exc):
        _flint().ctx.prec = self.old
        return False


class _System:
    """The problem's matrices as arb matrices at the current precision, and its boundary values."""

    def __init__(self, problem: Problem, ls: LinearSystem):
        fl = _flint()
        arb, arb_mat = fl.arb, fl.arb_mat
        self.n, self.m = problem.n, problem.m
        n = self.n
        self.A = arb_mat([[arb(v) for v in row] for row in ls.A])
        self.B = arb_mat([[arb(v) for v in row] for row in ls.B])
        self.c = [arb(v) for v in ls.c]
        self.fixed = list(problem.fixed)
        self.xf = [arb(float(problem.final[i])) for i in self.fixed]
        self.x0 = arb_mat([[arb(float(v))] for v in problem.initial] + [[1]])
        # [[A, 0], [0, 0]]: A applied to an augmented direction [v; 0]
        self.A_aug = arb_mat(n + 1, n + 1)
        for i in range(n):
            for j in range(n):
                self.A_aug[i, j] = self.A[i, j]
        self._aug: dict = {}
        self._w: dict = {}

    def w(self, u) -> list:
        """B u + c for a control vector u (floats; cached)."""
        key = tuple(float(v) for v in u)
        w = self._w.get(key)
        if w is None:
            arb = _flint().arb
            w = [sum((self.B[i, j] * arb(key[j]) for j in range(self.m)), arb(0)) + self.c[i]
                 for i in range(self.n)]
            self._w[key] = w
        return w

    def augmented(self, u):
        """[[A, B u + c], [0, 0]] (cached per control vector)."""
        key = tuple(float(v) for v in u)
        M = self._aug.get(key)
        if M is None:
            M = _flint().arb_mat(self.A_aug)
            for i, wi in enumerate(self.w(u)):
                M[i, self.n] = wi
            self._aug[key] = M
        return M

    def direction(self, v):
        """[v; 0] as a column."""
        return _flint().arb_mat([[x] for x in v] + [[0]])


def _events(switches) -> list[tuple[int, int]]:
    """(control, switch index) in the finish's order: control by control (BangBang.z)."""
    return [(c, k) for c, sw in enumerate(switches) for k in range(len(sw))]


def _propagate(sy: _System, values, taus, tf, jac: bool):
    """x(tf) and, with ``jac``, everything the Newton needs (see the module doc).

    ``taus``: per control, its switch times (arb); returns None where the switch times
    are out of order or outside [0, tf]."""
    fl = _flint()
    arb_mat = fl.arb_mat
    ev = _events(taus)
    for c, sw in enumerate(taus):
        if any(not (sw[k] < sw[k + 1]) for k in range(len(sw) - 1)):
            return None
    if any(not (taus[c][k] > 0) or not (taus[c][k] < tf) for c, k in ev):
        return None
    order = sorted(range(len(ev)), key=lambda j: float(taus[ev[j][0]][ev[j][1]]))
    arc = [0] * sy.m
    u_seg = [[float(values[c][0]) for c in range(sy.m)]]
    times = [fl.arb(0)]
    for j in order:
        c, k = ev[j]
        arc[c] = k + 1
        times.append(taus[c][k])
        u_seg.append([float(values[cc][arc[cc]]) for cc in range(sy.m)])
    times.append(tf)
    X, Es, Xs = sy.x0, [], []
    for s in range(len(u_seg)):
        h = times[s + 1] - times[s]
        E = (sy.augmented(u_seg[s]) * h).exp()
        Es.append(E)
        Xs.append(X)
        X = E * X
    Xs.append(X)
    out = {"X": X, "u_last": u_seg[-1], "times": times, "u_seg": u_seg, "Xs": Xs}
    if not jac:
        return out
    S = len(u_seg)
    P = [None] * (S + 1)
    eye = arb_mat(sy.n + 1, sy.n + 1)
    for i in range(sy.n + 1):
        eye[i, i] = 1
    P[S] = eye
    for s in range(S - 1, -1, -1):
        P[s] = P[s + 1] * Es[s]
    at_event = {}
    for pos, j in enumerate(order):
        at_event[j] = pos + 1                   # boundary index of event j
    out.update(P=P, at_event=at_event, order=order)
    return out


def _columns(sy: _System, state, ev):
    """Per event: ∂x(tf)/∂τ, v = exp(A(tf − τ)) b_c and A v (top n of augmented columns)."""
    n = sy.n
    dx, v, Av = [], [], []
    for j, (c, k) in enumerate(ev):
        b = state["at_event"][j]
        P = state["P"][b]
        wb, wa = sy.w(state["u_seg"][b - 1]), sy.w(state["u_seg"][b])
        col = P * sy.direction([wb[i] - wa[i] for i in range(n)])
        dx.append([col[i, 0] for i in range(n)])
        bc = sy.direction([sy.B[i, c] for i in range(n)])
        vc = P * bc
        v.append([vc[i, 0] for i in range(n)])
        avc = sy.A_aug * vc
        Av.append([avc[i, 0] for i in range(n)])
    return dx, v, Av


def _g(sy: _System, state):
    """ẋ(tf) = A x(tf) + B u(tf) + c."""
    G = sy.augmented(state["u_last"]) * state["X"]
    return [G[i, 0] for i in range(sy.n)]


def _residual_and_jacobian(sy: _System, values, z, K: int, with_nu: bool):
    """F and ∂F/∂z at z = (switch times, tf[, ν]); None when z is off the domain."""
    fl = _flint()
    arb_mat = fl.arb_mat
    taus, k = [], 0
    for arcs in values:                         # a control with j arcs has j - 1 switches
        taus.append(z[k:k + len(arcs) - 1])
        k += len(arcs) - 1
    tf = z[K]
    st = _propagate(sy, values, taus, tf, jac=True)
    if st is None:
        return None
    n, q, fixed = sy.n, len(sy.fixed), sy.fixed
    ev = _events(taus)
    dx, v, Av = _columns(sy, st, ev)
    g = _g(sy, st)
    x = [st["X"][i, 0] for i in range(n)]
    rows = q + (K + 1 if with_nu else 0)
    cols = K + 1 + (q if with_nu else 0)
    J = arb_mat(rows, cols)
    F = [x[i] - xf for i, xf in zip(fixed, sy.xf)]
    for r, i in enumerate(fixed):
        for e in range(K):
            J[r, e] = dx[e][i]
        J[r, K] = g[i]
    if with_nu:
        nu = z[K + 1:]
        nt = [fl.arb(0)] * n
        for r, i in enumerate(fixed):
            nt[i] = nu[r]
        for e in range(K):
            sig = sum((v[e][i] * nt[i] for i in fixed), fl.arb(0))
            dsig = sum((Av[e][i] * nt[i] for i in fixed), fl.arb(0))
            F.append(sig)
            J[q + e, e] = -dsig
            J[q + e, K] = dsig
            for r, i in enumerate(fixed):
                J[q + e, K + 1 + r] = v[e][i]
        H = 1 + sum((nt[i] * g[i] for i in fixed), fl.arb(0))
        F.append(H)
        Ag = sy.A_aug * sy.direction(g)
        for e in range(K):
            Adx = sy.A_aug * sy.direction(dx[e])
            J[q + K, e] = sum((nt[i] * Adx[i, 0] for i in fixed), fl.arb(0))
        J[q + K, K] = sum((nt[i] * Ag[i, 0] for i in fixed), fl.arb(0))
        for r, i in enumerate(fixed):
            J[q + K, K + 1 + r] = g[i]
    return F, J, st, (v, g)


class _PrecisionShort(Exception):
    """The linear solve cannot be carried out at this precision."""


def _solve(J, F):
    """The Newton step d with J d = −F (square), the minimum-norm one (wide), or the
    least-squares one (tall); _PrecisionShort where the balls do not separate it from 0."""
    fl = _flint()
    arb_mat = fl.arb_mat
    rhs = arb_mat([[-f] for f in F])
    r, c = J.nrows(), J.ncols()
    try:
        if r == c:
            d = J.solve(rhs)
        elif r < c:
            Jt = J.transpose()
            d = Jt * (J * Jt).solve(rhs)
        else:
            Jt = J.transpose()
            d = (Jt * J).solve(Jt * rhs)
    except ZeroDivisionError:
        raise _PrecisionShort from None
    out = [d[i, 0] for i in range(c)]
    big = max((abs(float(x.mid())) for x in out), default=0.0)
    if any(float(x.rad()) > 1e-6 * big + 1e-300 for x in out):
        raise _PrecisionShort
    return out


def _natural(J, F) -> float:
    """max |J⁻¹ F| with the current Jacobian: the simplified Newton correction at a trial
    point (Deuflhard's natural monotonicity test, affine invariant where the residual's
    scales span many orders); inf where it cannot be solved."""
    try:
        return max(abs(float(x.mid())) for x in _solve(J, F))
    except _PrecisionShort:
        return float("inf")


def _merit(F, q: int, scale: float) -> float:
    return max((abs(float(f.mid())) / (scale if i < q else 1.0) for i, f in enumerate(F)), default=0.0)


def _mid(x):
    return _flint().arb(x.mid())


def _newton(problem: Problem, ls: LinearSystem, values, z, K: int, with_nu: bool, tune: ExactTuning,
            prec: int, deadline: float):
    """Damped Newton on the target alone (``with_nu`` False, minimum-norm steps) or on the
    whole KKT system; returns (z as midpoint strings, prec, '') or (None, prec, why).  The precision doubles where a step cannot be solved at it."""
    scale = max(1.0, problem.boundary_max)

    def text(z):
        return [x.mid().str(int(prec * 0.302) + 5, radius=False) for x in z]

    zs = text(z)
    it = 0
    while True:
        with _Precision(prec):
            sy = _System(problem, ls)
            arb = _flint().arb
            z = [arb(s) for s in zs]
            try:
                got = _residual_and_jacobian(sy, values, z, K, with_nu)
                while it < tune.max_newton:
                    if time.perf_counter() > deadline:
                        return None, prec, f"the exact finish reached its time bound (exact.max_seconds = " \
                                               f"{tune.max_seconds:g} s)"
                    if got is None:
                        return None, prec, "the switch times left their order"
                    F, J, _, _ = got
                    m0 = _merit(F, len(sy.fixed), scale)
                    if m0 <= tune.tol:
                        return text(z), prec, ""
                    d = _solve(J, F)
                    size = max(abs(float(x.mid())) for x in d)
                    it += 1
                    alpha, accepted = 1.0, False
                    for _ in range(40):
                        trial = [_mid(zi + alpha * di) for zi, di in zip(z, d)]
                        got = _residual_and_jacobian(sy, values, trial, K, with_nu)
                        if got is not None and (_merit(got[0], len(sy.fixed), scale) < m0 * (1 - 1e-4 * alpha)
                                                or _natural(J, got[0]) < (1 - alpha / 2) * size):
                            z, accepted = trial, True         # its residual and Jacobian are the next ones
                            break
                        alpha /= 2
                    if not accepted:
                        if m0 > tune.stall_residual:      # far from a solution: no precision helps
                            return None, prec, (f"the exact Newton stalled at a residual of {m0:.1e} "
                                                    f"(a seed too far, or another structure)")
                        raise _PrecisionShort             # near one: round-off of this precision
                    zs = text(z)
                return None, prec, f"the exact finish did not converge in exact.max_newton = {tune.max_newton}"
            except _PrecisionShort:
                zs = text(z)
        if prec * 2 > tune.max_prec_bits:
            return None, prec, (f"the exact finish needs more than exact.max_prec_bits = "
                                    f"{tune.max_prec_bits} bits")
        prec *= 2


def bang_bang_only(problem: Problem, bb: BangBang) -> bool:
    """Every arc at a bound and every switch a change of value."""
    for (lo, hi), v in zip(problem.bounds, bb.values):
        if any(val not in (lo, hi) for val in np.asarray(v, float)):
            return False
        if any(a == b for a, b in zip(v[:-1], v[1:])):
            return False
    return True


def finish_exact(problem: Problem, ls: LinearSystem, seed: BangBang,
                 tune: ExactTuning = DEFAULT.exact) -> ExactResult:
    """min tf from ``seed`` (the structure fixed): the target first, then the KKT system."""
    if not bang_bang_only(problem, seed):
        return ExactResult(None, "the exact finish takes bang-bang arcs only")
    fl = _flint()
    values = [np.asarray(v, float) for v in seed.values]
    K = seed.n_switches
    if K + 1 < len(problem.fixed):
        return ExactResult(None, f"{K} switches and tf cannot meet {len(problem.fixed)} final conditions")
    deadline = time.perf_counter() + tune.max_seconds
    prec = tune.prec_bits + 6 * problem.n        # the sensitivities span more orders as n grows
    with _Precision(prec):
        z = [fl.arb(float(t)) for sw in seed.switches for t in sw] + [fl.arb(float(seed.tf))]
    zs, prec, why = _newton(problem, ls, values, z, K, False, tune, prec, deadline)
    if zs is None:
        return ExactResult(None, why, prec)
    with _Precision(prec):
        sy = _System(problem, ls)
        z = [fl.arb(s) for s in zs]
        got = _residual_and_jacobian(sy, values, z, K, False)
        if got is None:
            return ExactResult(None, "the switch times left their order", prec)
        F, J, st, (v, g) = got
        nu0 = _multipliers(sy, v, g, K)
        if nu0 is None:
            return ExactResult(None, "no multipliers make the switching functions vanish at the switches", prec)
        z = z + nu0
    zs, prec, why = _newton(problem, ls, values, z, K, True, tune, prec, deadline)
    if zs is None:
        return ExactResult(None, why, prec)
    exact_sw, k = [], 0
    with _Precision(prec):
        for sw in seed.switches:
            exact_sw.append(tuple(fl.arb(s).str(tune.digits, radius=False) for s in zs[k:k + len(sw)]))
            k += len(sw)
        tf_s = fl.arb(zs[K]).str(tune.digits, radius=False)
    bb = BangBang(values=values, switches=[np.array([float(s) for s in sw], float) for sw in exact_sw],
                  tf=float(tf_s), exact=(tuple(exact_sw), tf_s, tuple(zs[K + 1:])))
    return ExactResult(bb, "", prec)


def _multipliers(sy: _System, v, g, K: int):
    """ν minimizing Σ σ(τ)² + H(tf)² (linear in ν; least squares by the normal equations)."""
    fl = _flint()
    q, fixed = len(sy.fixed), sy.fixed
    M = fl.arb_mat(K + 1, q)
    for e in range(K):
        for r, i in enumerate(fixed):
            M[e, r] = v[e][i]
    for r, i in enumerate(fixed):
        M[K, r] = g[i]
    rhs = fl.arb_mat(K + 1, 1)
    rhs[K, 0] = -1
    try:
        Mt = M.transpose()
        nu = (Mt * M).solve(Mt * rhs)
    except ZeroDivisionError:
        return None
    return [_mid(nu[r, 0]) for r in range(q)]


# ---- the replay and the conditions ------------------------------------------------------------


@dataclass(frozen=True)
class ExactReplay:
    """The replay in ball arithmetic: the terminal miss (an upper bound of ‖x(tf) − x_f‖ over
    the fixed states), the miss of the same switch times rounded to double, and the
    trajectory on the check grid (floats)."""

    terminal_miss: float
    miss_vector: np.ndarray
    double_miss: float
    grid: np.ndarray
    grid_x: np.ndarray
    prec: int


def _from_strings(switch_strings, tf_string):
    fl = _flint()
    return [[fl.arb(s) for s in sw] for sw in switch_strings], fl.arb(tf_string)


def _miss(sy: _System, X):
    """(upper bound of the norm, miss vector as floats)."""
    import math

    fl = _flint()
    total, vec = fl.arb(0), []
    for r, i in enumerate(sy.fixed):
        d = X[i, 0] - sy.xf[r]
        total += d * d
        vec.append(float(d.mid()))
    bound = float(total.sqrt().upper()) if total.is_finite() else float("inf")
    return math.nextafter(bound, math.inf), np.array(vec)     # rounded up: still a bound


def replay_exact(problem: Problem, ls: LinearSystem, values, switch_strings, tf_string, prec: int,
                 grid_points: int = DEFAULT.verify.grid_points) -> ExactReplay:
    """Replay the control with switch times ``switch_strings`` (decimal, per control) and tf
    on the linear dynamics at ``prec`` bits, and the same times rounded to double; the
    states on ``grid_points`` uniform times and the switch times."""
    values = [np.asarray(v, float) for v in values]
    with _Precision(prec):
        fl = _flint()
        sy = _System(problem, ls)
        taus, tf = _from_strings(switch_strings, tf_string)
        st = _propagate(sy, values, taus, tf, jac=False)
        if st is None:
            raise ValueError("the switch times are out of order or outside [0, tf]")
        miss, vec = _miss(sy, st["X"])
        rounded = [[fl.arb(float(t)) for t in sw] for sw in taus]
        st_d = _propagate(sy, values, rounded, fl.arb(float(tf)), jac=False)
        double_miss = _miss(sy, st_d["X"])[0] if st_d is not None else float("inf")
        uniform = _on_uniform(sy, st, tf, grid_points)
        pts = {float(k * float(tf) / (grid_points - 1)): _floats(X, sy.n) for k, X in enumerate(uniform)}
        for tb, Xb in zip(st["times"], st["Xs"]):
            pts.setdefault(float(tb.mid()), _floats(Xb, sy.n))
        grid = np.array(sorted(pts))
        gx = np.array([pts[t] for t in grid]).T
    return ExactReplay(miss, vec, double_miss, grid, gx, prec)


def _floats(X, n: int) -> list:
    return [float(X[i, 0].mid()) for i in range(n)]


def _on_uniform(sy: _System, st, tf, N: int) -> list:
    """The augmented states [x; 1] (balls) at t_k = k·tf/(N − 1), k = 0..N − 1: each
    segment stepped from its start with one exponential of the grid step per control
    vector."""
    fl = _flint()
    h = tf / (N - 1)
    hf = float(h.mid())
    times, u_seg, Xs = st["times"], st["u_seg"], st["Xs"]
    out, k, step = [], 0, {}
    for s, u in enumerate(u_seg):
        b = float(times[s + 1].mid())
        M = sy.augmented(u)
        Y = None
        steps = 0
        while k < N and (k * hf < b or s == len(u_seg) - 1):
            if Y is None or steps % _ANCHOR == 0:     # from the segment's start: the balls do not grow
                Y = (M * (k * h - times[s])).exp() * Xs[s]
            else:
                key = tuple(u)
                if key not in step:
                    step[key] = (M * h).exp()
                Y = step[key] * Y
            out.append(Y)
            k += 1
            steps += 1
    return out


#: Grid steps between two exponentials taken from a known point (a segment's start, tf):
#: a ball stepped by a matrix grows by the matrix's entrywise absolute values at every
#: step (a rotation's radius like exp(t)), so the stepping starts afresh every so often.
_ANCHOR = 32


def conditions_exact(problem: Problem, ls: LinearSystem, bb: BangBang, prec: int,
                     tune: VerifyTuning = DEFAULT.verify):
    """Pontryagin's conditions of the exact answer (see the module doc) as a
    toc_cli.check.necessary.NecessaryConditions."""
    from ..check.necessary import NecessaryConditions, _failures
    from ..model.flow import controls_on

    switch_strings, tf_string, nu_strings = bb.exact
    values = [np.asarray(v, float) for v in bb.values]
    n, m = problem.n, problem.m
    N = tune.costate_points
    with _Precision(prec):
        fl = _flint()
        sy = _System(problem, ls)
        taus, tf = _from_strings(switch_strings, tf_string)
        nu = fl.arb_mat(n + 1, 1)
        for r, i in enumerate(sy.fixed):
            nu[i, 0] = fl.arb(nu_strings[r])
        st = _propagate(sy, values, taus, tf, jac=False)
        X = _on_uniform(sy, st, tf, N)
        t = np.array([k * float(tf) / (N - 1) for k in range(N)])
        sw_f = [np.array([float(x) for x in sw]) for sw in taus]
        U = controls_on(values, sw_f, t)
        At = sy.A_aug.transpose()
        E = (At * (tf / (N - 1))).exp()              # [p; 0](t − h) = exp(Aᵀh) [p; 0](t)
        Bt = fl.arb_mat([[sy.B[i, c] for i in range(n)] + [0] for c in range(m)])
        p, ps = nu, [None] * N
        for k in range(N - 1, -1, -1):
            if (N - 1 - k) % _ANCHOR == 0:
                p = (At * (tf - k * (tf / (N - 1)))).exp() * nu
            ps[k] = p
            p = E * p
        sig, Hs, P = np.zeros((m, N)), np.zeros(N), np.zeros((n, N))
        wrong = checked = 0
        undecided = [0] * m                           # balls that hold 0: σ's sign unknown there
        per_control = [0] * m
        window = tune.switch_window * float(tf)
        for k in range(N):
            pk = ps[k]
            P[:, k] = _floats(pk, n)
            s_k = Bt * pk
            H = 1 + (pk.transpose() * (sy.augmented(U[:, k]) * X[k]))[0, 0]
            Hs[k] = float(H.mid())
            for c in range(m):
                s = s_k[c, 0]
                sig[c, k] = float(s.mid())
                if sw_f[c].size and np.min(np.abs(sw_f[c] - t[k])) < window:
                    continue
                checked += 1
                per_control[c] += 1
                lo, hi = problem.bounds[c]
                if (s > 0 and U[c, k] == hi) or (s < 0 and U[c, k] == lo):     # provably the other bound
                    wrong += 1
                elif not (s > 0 or s < 0):
                    undecided[c] += 1
        at_switch, backward = [], []
        ABt = fl.arb_mat([[(sy.A * sy.B)[i, c] for i in range(n)] + [0] for c in range(m)])
        for c, sw in enumerate(taus):
            big = max(1e-300, float(np.max(np.abs(sig[c]))))
            row = []
            for k, tau in enumerate(sw):
                pt = (At * (tf - tau)).exp() * nu
                row.append(float(abs((Bt * pt)[c, 0]).upper()) / big)
                # dσ/dt = −(A b_c)ᵀ p: falls through 0 where u goes up to hi, rises where down
                rate = -(ABt * pt)[c, 0]
                up = values[c][k + 1] > values[c][k]
                if (up and rate > 0) or (not up and rate < 0):
                    backward.append(problem.controls[c])
            at_switch.append(row)
    frac = wrong / checked if checked else 0.0
    spread = float(np.max(Hs) - np.min(Hs))
    fails = _failures(frac, spread, at_switch, [], None, tune)
    if not abs(float(np.mean(Hs))) < tune.hamiltonian_spread:       # free tf: H = 0 (p0 = 1)
        fails += (f"H is {float(np.mean(Hs)):.1e}, not 0 (tf is free)",)
    if backward:
        fails += (f"{', '.join(sorted(set(backward)))} switches against its switching function's "
                  f"direction (σ̇ of the wrong sign at a switch)",)
    flat = [problem.controls[c] for c in range(m) if per_control[c] and undecided[c] == per_control[c]]
    if flat:   # σ's sign known nowhere: a control that does not set tf (toc_cli.check.necessary's family)
        fails += (f"the switching function of {', '.join(flat)} vanishes on [0, tf]",)
    return NecessaryConditions(checked=True, consistent=not fails, hamiltonian_spread=spread,
                               H_mean=float(np.mean(Hs)), sigma_at_switch=at_switch,
                               wrong_minimizer_fraction=frac, t=t, sigma=sig, H=Hs, p=P, failures=fails,
                               p0=1.0)
