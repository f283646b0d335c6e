"""The direct candidate: the time-optimal problem transcribed by collocation (CasADi + IPOPT).

Beside the seed's indirect loop, which follows one homotopy branch and may end
on a local extremal, the problem itself is transcribed directly: free tf,
piecewise-constant controls within their bounds, Legendre collocation of the
ORIGINAL dynamics (sign() smoothed as eq. 32, with the loop's κ), minimize tf.
The mesh is coarse: the direct solution only has to reveal the switching
structure; the exact finish (toc_cli.candidates.evaluate) does the rest on the original
dynamics.  It runs in its own process, on the other core, while the loop runs.

The multipliers of the collocation equations estimate the costates (up to the
sign convention and the interval length), which the direct warm start uses.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..arrays import median
from ..deadline import deferred
from ..lazy import sympy as sp
from ..model.problem import Problem
from ..model.structure import BangBang, own_control_off_bounds, piecewise_constant, snapped
from ..settings import DEFAULT, DirectTuning
from .collocation import collocation_basis


@dataclass(frozen=True)
class DirectSolution:
    """A direct collocation solution (``ok``) or why there is none.

    Attributes
    ----------
    tf : float
    t : ndarray, shape (N + 1,)
        Mesh times.
    x : ndarray, shape (n, N + 1)
        States at the mesh times.
    u : ndarray, shape (m, N)
        Control on each mesh interval.
    p : ndarray, shape (n, N + 1)
        Costate estimates at the mesh times (from the multipliers of the continuity
        equations, scaled to the time-optimal H = 1 + pᵀf convention).
    guess : str
        The initial guess it started from.
    w : ndarray
        The NLP's solution vector (the start of a re-solve, :meth:`_Transcription.tightened`).
    """

    ok: bool
    reason: str
    tf: float = float("nan")
    t: np.ndarray | None = None
    x: np.ndarray | None = None
    u: np.ndarray | None = None
    p: np.ndarray | None = None
    guess: str = ""
    iterations: int = 0
    seconds: float = 0.0
    w: np.ndarray | None = field(default=None, repr=False, compare=False)

    @classmethod
    def failed(cls, reason: str) -> "DirectSolution":
        return cls(ok=False, reason=reason)

    def piecewise(self, num: int):
        """(t, u): the control on ``num`` uniform times, as the mesh holds it (constant on
        each interval; interior values kept, e.g. a singular arc's)."""
        t = np.linspace(0.0, self.tf, num)
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.u.shape[1] - 1)
        return t, self.u[:, k]

    def sampled(self, num: int, bounds):
        """(t, u): the control on ``num`` uniform times, each interval at an interior
        value split into its two neighbours' bounds in proportion (the same impulse):
        a switch inside an interval is then located to a fraction of its length."""
        t = np.linspace(0.0, self.tf, num)
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.u.shape[1] - 1)
        frac = (t - self.t[k]) / np.diff(self.t)[k]
        u = self.u[:, k].copy()
        for i, (lo, hi) in enumerate(bounds):
            u[i] = _split_interior(self.u[i], k, frac, lo, hi)
        return t, u


    def off_bounds(self, bounds) -> bool:
        """Some interval value of some control is inside its bounds, farther than
        ``direct.bound_snap`` of the range from both."""
        return own_control_off_bounds(self.own_control(bounds), bounds)

    def own_control(self, bounds) -> BangBang:
        """The control as it is, constant on each mesh interval, as arcs (values within
        ``direct.bound_snap`` of a bound at it: IPOPT meets a bound to its tolerance)."""
        return piecewise_constant(self.t, self.u, bounds, DEFAULT.direct.bound_snap)


def _split_interior(ui: np.ndarray, k: np.ndarray, frac: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Per sample, the interval value ui[k]; but a run of intervals j..l at interior
    values between arcs at opposite bounds a (before) and b (after) becomes a up to
    the switch time that keeps the run's impulse, Σ (v − b)/(a − b) intervals, and b after."""
    out = ui[k].copy()
    snap = DEFAULT.direct.bound_snap * (hi - lo)
    inside = (ui > lo + snap) & (ui < hi - snap)
    ui = snapped(ui, lo, hi, snap)
    j = 0
    while j < len(ui):
        if not inside[j]:
            j += 1
            continue
        l = j
        while l + 1 < len(ui) and inside[l + 1]:
            l += 1
        if j > 0 and l + 1 < len(ui) and ui[j - 1] != ui[l + 1]:
            a, b = ui[j - 1], ui[l + 1]
            at = j + float(np.sum((ui[j:l + 1] - b) / (a - b)))       # the switch, in intervals
            pos = k + frac
            run = (k >= j) & (k <= l)
            out[run] = np.where(pos[run] < at, a, b)
        j = l + 1
    return out


def polar_slots(problem: Problem) -> list[tuple[int, int, float]]:
    """(index of the norm control, index of the angle control, radius ρ) of every norm bound
    u_a² + u_b² ≤ ρ² that the problem solves in polar form (toc_cli.model.problem._polar)."""
    return [(problem.controls.index(nm), problem.controls.index(an), float(rho))
            for _, _, nm, an, rho in problem.polar]


def _cartesian_symbols(problem: Problem) -> tuple:
    """The control arguments of the Cartesian transcription: u_a and u_b in the slots of each
    norm bound's norm and angle controls, the other controls as they are."""
    u = list(problem.u_syms)
    for (a, b, _, _, _), (ia, ib, _) in zip(problem.polar, polar_slots(problem)):
        u[ia], u[ib] = sp.Symbol(a, real=True), sp.Symbol(b, real=True)
    return tuple(u)


def _to_cartesian(problem: Problem, exprs) -> list | None:
    """The polar form's expressions in the Cartesian controls again: r = √(u_a² + u_b²),
    θ = atan2(u_b, u_a), so r·cos θ = u_a and r·sin θ = u_b (the polar form only holds those
    products); None where a θ or a 1/r is left (the expression is not smooth at u = 0)."""
    cart = _cartesian_symbols(problem)
    subs = {}
    for ia, ib, _ in polar_slots(problem):
        a, b = cart[ia], cart[ib]
        subs[problem.u_syms[ia]] = sp.sqrt(a ** 2 + b ** 2)
        subs[problem.u_syms[ib]] = sp.atan2(b, a)
    out = []
    for e in exprs:
        c = e.xreplace(subs)
        if c.has(sp.atan2) or _inverse_norm(c, cart):
            c = sp.expand(c)                    # r·(cos θ + 2 sin θ) → u_a + 2 u_b
        if c.has(sp.atan2) or _inverse_norm(c, cart):
            return None
        out.append(c)
    return out


def _inverse_norm(e, cart) -> bool:
    """A negative power of an expression of the Cartesian controls (1/√(u_a² + u_b²))."""
    return any(p.exp.is_negative and any(p.base.has(v) for v in cart) for p in e.atoms(sp.Pow))


def _casadi_function(problem: Problem, name: str, parts: list, exprs, cartesian: bool, bind=None):
    """``exprs()`` (sympy, in x and u; built only when the derivation cache misses under
    ``parts``) as one CasADi Function (x, u); ``cartesian``: in the Cartesian controls of the
    problem's norm bounds (:func:`_to_cartesian`), None where that form is not smooth."""
    import casadi as ca

    from ..cache import compiled_set

    cartesian = cartesian and bool(problem.polar)

    def build():
        given = exprs()
        cart = _to_cartesian(problem, given) if cartesian else None
        u = problem.u_syms if cart is None else _cartesian_symbols(problem)
        return {name: ([*problem.x_syms, *u], given if cart is None else cart, "casadi", False,
                       {"cartesian": cart is not None})}

    meta, fnum = compiled_set([f"casadi {name}", *parts, *(["cartesian"] if cartesian else [])], build,
                              bind=bind)[name]
    if cartesian and not meta.get("cartesian"):
        return None
    X, U = ca.SX.sym("x", problem.n), ca.SX.sym("u", problem.m)
    out = fnum(*[X[i] for i in range(problem.n)], *[U[j] for j in range(problem.m)])
    return ca.Function(name, [X, U], [ca.vertcat(*[e if isinstance(e, ca.SX) else ca.SX(e) for e in out])])


def dynamics_function(problem: Problem, kappa: dict, cartesian: bool = False):
    """f(x, u) as a CasADi Function; sign(v) → (2/π)·atan(κ·v) (eq. 32), κ per sign argument.
    ``cartesian``: a problem with norm bounds in polar form takes u_a, u_b in the slots of
    each bound's norm and angle (:func:`_to_cartesian`); None where that form is not smooth.

    The generated code comes from the derivation cache (keyed on the problem's key and κ's
    values, in the order of the sign arguments)."""
    from ..model.pmp import sign_arguments, sign_expressions

    kvals = [float(kappa[a]) for a in sign_arguments(problem)]
    key, dynamics, values = problem.derivation

    def exprs():
        ks = dict(zip(sign_expressions(problem), kvals))
        return [e.replace(sp.sign, lambda a: 2 / sp.pi * sp.atan(ks[a] * a)) if e.has(sp.sign) else e
                for e in dynamics]

    return _casadi_function(problem, "f", [*key, repr(kvals)], exprs, cartesian, bind=values)


def constraint_function(problem: Problem, part: str, cartesian: bool = False):
    """g(x, u) of the ``part`` (``path`` or ``final``) constraints (toc_cli.model.constraints)
    as one CasADi Function; the generated code comes from the derivation cache, keyed on
    the problem's key and the constraints' srepr.  ``cartesian``: as :func:`dynamics_function`'s
    (None where that form is not smooth)."""
    cs = problem.path_constraints if part == "path" else problem.final_constraints
    return _casadi_function(problem, "g", [*problem.cache_key, part, *[c.sig for c in cs]],
                            lambda: [c.g for c in cs], cartesian)


def _functions(problem: Problem, kappa: dict):
    """(f, g of the path constraints or None, ψ of the terminal ones or None, the Cartesian
    norm bounds' slots): a problem with norm bounds in polar form is transcribed in its
    Cartesian controls where its expressions allow (:func:`_to_cartesian`), with
    u_a² + u_b² ≤ ρ² as a constraint row.  In the polar controls every r = 0 is a
    stationary point of the NLP whatever θ (∂f/∂θ vanishes there), and IPOPT can end on one:
    a coast arc, which no extremal has where the primer vector does not vanish."""
    def made(cartesian: bool):
        return (dynamics_function(problem, kappa, cartesian),
                constraint_function(problem, "path", cartesian) if problem.path_constraints else None,
                constraint_function(problem, "final", cartesian) if problem.final_constraints else None)

    if problem.polar:
        f, g, psi = made(True)
        if (f is not None and (g is None) != bool(problem.path_constraints)
                and (psi is None) != bool(problem.final_constraints)):
            return f, g, psi, polar_slots(problem)
    return (*made(False), [])


def _constraint_rows(problem: Problem, fns, X, Xc, U, N: int, d: int):
    """The path constraints at every mesh and collocation point (the control of its interval),
    the Cartesian norm bounds on every interval and the terminal constraints at X_N, as
    (rows, lower, upper, path_index): g ≤ 0, ψ ≤ 0 or ψ = 0; ``path_index`` the path
    constraint of each of the leading path rows.  ``fns``: :func:`_functions`.

    A state constraint's row at a mesh point whose states are all fixed (x(0); x(tf) where
    the target fixes every state it has) is a constant, checked when the problem is read
    (toc_cli.model.admissible), and is left out: an active one (a climb limit vy ≤ 0.3·vx
    from rest) is a row g = 0 with no gradient, whose slack has no interior, and IPOPT
    spent its whole time limit on it (the feasibility phase at 0.27 s an iteration)."""
    import casadi as ca

    _, g, psi, slots = fns
    rows, lo, hi, index = [], [], [], np.zeros(0, int)
    if g is not None:
        k = len(problem.path_constraints)
        on_u = np.asarray(ca.DM(g.jac_sparsity(0, 1), 1)).any(axis=1)
        on_x = np.asarray(ca.DM(g.jac_sparsity(0, 0), 1)) > 0
        fixed_end = np.array([v is not None for v in problem.final], bool)
        at_start = on_u                                  # x(0) is always fixed
        at_target = on_u | (on_x & ~fixed_end[None, :]).any(axis=1)
        at_nodes = ca.vec(g.map(N)(X[:, :N], U))        # column-major: constraint j at rows j, j + k, …
        at_end = g(X[:, N], U[:, N - 1])
        Uc = ca.horzcat(*[ca.repmat(U[:, i], 1, d) for i in range(N)])
        at_coll = ca.vec(g.map(N * d)(Xc, Uc))
        first = np.flatnonzero(np.r_[at_start, np.ones(k * (N - 1), bool)])
        ends = np.flatnonzero(at_target)
        rows += [part if len(kept) == full else part[kept.tolist()]
                 for part, kept, full in ((at_nodes, first, k * N), (at_end, ends, k)) if len(kept)]
        rows.append(at_coll)
        index = np.r_[first % k, ends, np.tile(np.arange(k), N * d)]
        lo.append(np.full(len(index), -np.inf))
        hi.append(np.zeros(len(index)))
    for ia, ib, rho in slots:
        rows.append(ca.vec(U[ia, :] ** 2 + U[ib, :] ** 2))
        lo.append(np.full(N, -np.inf))
        hi.append(np.full(N, rho ** 2))
    if psi is not None:
        rows.append(psi(X[:, N], U[:, N - 1]))
        lo.append(np.array([0.0 if c.equality else -np.inf for c in problem.final_constraints]))
        hi.append(np.zeros(len(problem.final_constraints)))
    if not rows:
        return None, np.zeros(0), np.zeros(0), index
    return ca.vertcat(*rows), np.concatenate(lo), np.concatenate(hi), index


def interval_derivatives(interval, n: int, d: int, m: int, N: int) -> dict:
    """IPOPT's derivative functions of the collocation NLP without extra rows (w = (T, X,
    collocation states, U), g = (the collocation residuals, the continuity rows), min T),
    assembled from one interval's: the Jacobian of its residuals and end state and the
    Hessian of their weighted sum are derived once, for the interval's own variables
    (x_k, its collocation states, u_k, T with h = T/N), mapped over the N intervals and
    scattered into the NLP's sparse matrices (duplicates summed: every interval adds to
    ∂²/∂T²).  CasADi would differentiate the whole expanded NLP instead, N copies of the
    interval: for the F-8 (cubic dynamics, N = 40) that is 0.10–0.15 s of the direct
    candidate's 0.4 s, these take 0.03 s.  Returns nlpsol's ``jac_g``, ``hess_lag`` and
    ``grad_f`` options."""
    import casadi as ca

    nz = n + n * d + m + 1
    z = ca.SX.sym("z", nz)
    res, end = interval(z[:n], ca.reshape(z[n:n + n * d], n, d), z[n + n * d:nz - 1], z[nz - 1] / N)
    out = ca.vertcat(res, -end)                   # a continuity row is X_{k+1} + (−end)
    lam = ca.SX.sym("lam", out.shape[0])
    J, H = ca.jacobian(out, z), ca.hessian(ca.dot(lam, out), z)[0]
    local = ca.Function("interval_derivatives", [z, lam], [out, J.nz[:], H.nz[:]]).map(N)
    nw, ng = 1 + n * (N + 1) + n * N * d + m * N, n * d * N + n * N
    x0, xc0, u0 = 1, 1 + n * (N + 1), 1 + n * (N + 1) + n * N * d
    k = np.arange(N)
    # the NLP's index of each interval variable (rows: z's entries, columns: intervals)
    cols = np.vstack([x0 + k * n + i for i in range(n)] + [xc0 + k * n * d + i for i in range(n * d)]
                     + [u0 + k * m + i for i in range(m)] + [np.zeros(N, int)])
    rows = np.vstack([k * n * d + i for i in range(n * d)] + [n * d * N + k * n + i for i in range(n)])
    w, lam_g, lam_f, p = ca.SX.sym("w", nw), ca.SX.sym("lam_g", ng), ca.SX.sym("lam_f"), ca.SX.sym("p", 0)
    O, JV, HV = local(ca.reshape(w[cols.ravel(order="F").tolist()], nz, N),
                      ca.reshape(lam_g[rows.ravel(order="F").tolist()], out.shape[0], N))
    g = ca.vertcat(ca.vec(O[:n * d, :]), w[x0 + n:x0 + n * (N + 1)] + ca.vec(O[n * d:, :]))
    jr, jc = (np.asarray(v, int) for v in J.sparsity().get_triplet())
    jac = _scattered(ca.vertcat(ca.vec(JV), ca.DM.ones(n * N)),
                     np.r_[rows[jr, :].ravel(order="F"), n * d * N + np.arange(n * N)],
                     np.r_[cols[jc, :].ravel(order="F"), x0 + n + np.arange(n * N)], ng, nw)
    hr, hc = (np.asarray(v, int) for v in H.sparsity().get_triplet())
    gr, gc = cols[hr, :].ravel(order="F"), cols[hc, :].ravel(order="F")
    upper = np.flatnonzero(gr <= gc)                # H is symmetric: each pair once, in the upper triangle
    hess = _scattered(ca.vec(HV)[upper.tolist()], gr[upper], gc[upper], nw, nw)
    grad = ca.DM.zeros(nw, 1)
    grad[0] = 1.0
    return {"jac_g": ca.Function("nlp_jac_g", [w, p], [g, jac], ["x", "p"], ["g", "jac_g_x"]),
            "hess_lag": ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [hess], ["x", "p", "lam_f", "lam_g"],
                                    ["triu_hess_gamma_x_x"]),
            "grad_f": ca.Function("nlp_grad_f", [w, p], [w[0], grad], ["x", "p"], ["f", "grad_f_x"])}


def _scattered(values, rows, cols, nrow: int, ncol: int):
    """The sparse (nrow, ncol) SX matrix with ``values[i]`` at (rows[i], cols[i]), repeated
    positions summed."""
    import casadi as ca

    sp_, where = ca.Sparsity.triplet(nrow, ncol, rows.tolist(), cols.tolist(), True)
    add = ca.DM(ca.Sparsity.triplet(sp_.nnz(), len(where), list(where), list(range(len(where)))), 1.0)
    return ca.SX(sp_, ca.mtimes(add, values))


def _deadline_callback(nx: int, ng: int):
    """An IPOPT iteration callback (CasADi's ``iteration_callback``, called with the
    iterate) that stops the solve once ``time.monotonic()`` passes its ``at``: IPOPT then
    returns User_Requested_Stop.  ``nx``, ``ng``: the NLP's variables and rows.

    The solve's time limit (SIGALRM) and Ctrl-C raise in whatever Python code runs, and
    during IPOPT that is this callback, whose exception CasADi turns into IPOPT's
    NonIpopt_Exception_Thrown, after which the solve went on.  So IPOPT runs inside
    toc_cli.deadline.deferred, whose :class:`~toc_cli.deadline.Held` (``held``) the
    callback reads: it stops the solve, and the limit or the interrupt is raised after it."""
    import casadi as ca

    class Deadline(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.at = math.inf
            self.held = None
            self.construct("deadline", {})

        def get_n_in(self):
            return ca.nlpsol_n_out()

        def get_n_out(self):
            return 1

        def get_name_in(self, i):
            return ca.nlpsol_out(i)

        def get_name_out(self, i):
            return "stop"

        def get_sparsity_in(self, i):
            name = ca.nlpsol_out(i)
            if name == "f":
                return ca.Sparsity.scalar()
            size = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng}.get(name, 0)
            return ca.Sparsity.dense(size, 1)

        def eval(self, arg):
            stop = time.monotonic() > self.at or (self.held is not None and self.held.stop)
            return [1.0 if stop else 0.0]

    return Deadline()


class _Transcription:
    """The NLP: w = (T, X (n, N+1), collocation states (n, N·d), U (m, N)); collocation and
    continuity constraints; objective T.  SX expressions and ``nlpsol`` (no Opti layer:
    building it and IPOPT's derivatives are several times cheaper); the fixed start and
    target states, the state box and the control bounds are bounds on w."""

    def __init__(self, problem: Problem, kappa: dict, tune: DirectTuning):
        import casadi as ca

        self.problem, self.tune = problem, tune
        n, m, N, d = problem.n, problem.m, tune.intervals, tune.degree
        self.tau, C, D = collocation_basis(d)
        fns = _functions(problem, kappa)
        f, self.slots = fns[0], fns[3]
        self.f = f
        self._f_mesh = f.map(N)                          # f at the mesh points (:func:`_scaled_to_h0`)
        # one interval's collocation residuals and end state, mapped over the N intervals
        xk, xc, uk, hk = ca.SX.sym("x", n), ca.SX.sym("xc", n, d), ca.SX.sym("u", m), ca.SX.sym("h")
        xs = [xk] + [xc[:, j] for j in range(d)]
        res = [sum(C[r, j] * xs[r] for r in range(d + 1)) - hk * f(xs[j], uk) for j in range(1, d + 1)]
        interval = ca.Function("interval", [xk, xc, uk, hk], [ca.vertcat(*res),
                                                              sum(D[r] * xs[r] for r in range(d + 1))])
        T, X = ca.MX.sym("T"), ca.MX.sym("X", n, N + 1)
        Xc, U = ca.MX.sym("Xc", n, N * d), ca.MX.sym("U", m, N)
        coll, ends = interval.map(N)(X[:, :N], Xc, U, ca.repmat(T / N, 1, N))
        self.n_coll = n * d * N                          # the continuity rows follow (costate estimates)
        w = ca.vertcat(T, ca.vec(X), ca.vec(Xc), ca.vec(U))
        extra, self.lbg, self.ubg, self.path_index = _constraint_rows(problem, fns, X, Xc, U, N, d)
        n_eq = n * d * N + n * N
        # the path constraints' rows come first among the extra ones (:func:`_constraint_rows`)
        self.path_start = n_eq
        self.lbg = np.r_[np.zeros(n_eq), self.lbg]
        self.ubg = np.r_[np.zeros(n_eq), self.ubg]
        rows = [ca.vec(coll), ca.vec(X[:, 1:] - ends)] + ([extra] if extra is not None else [])
        self._nlp = {"x": w, "f": T, "g": ca.vertcat(*rows)}
        self._energy_f = ca.sumsqr(U) / N
        derivatives = interval_derivatives(interval, n, d, m, N) if extra is None else None
        # constraint rows: each solve is held to its share of the stage's budget (:meth:`_run`)
        self._stop = _deadline_callback(w.size1(), self._nlp["g"].size1()) if extra is not None else None
        self._solver = self._nlpsol("direct", self._nlp, tune.max_iter, scaling=tune.mumps_scaling,
                                    derivatives=derivatives)
        self._energy = None
        x_box = tune.x_box * max(problem.boundary_max, 1.0)
        xlo, xhi = np.full((n, N + 1), -x_box), np.full((n, N + 1), x_box)
        xlo[:, 0] = xhi[:, 0] = np.asarray(problem.initial, float)
        for i, v in enumerate(problem.final):
            if v is not None:
                xlo[i, N] = xhi[i, N] = v
        lo = np.array([b[0] for b in problem.bounds], float)
        hi = np.array([b[1] for b in problem.bounds], float)
        for ia, ib, rho in self.slots:               # u_a, u_b in the norm's box (the disk is a row)
            lo[[ia, ib]], hi[[ia, ib]] = -rho, rho
        inf = np.full(n * N * d, np.inf)
        self.lbx = np.r_[tune.min_tf, xlo.ravel("F"), -inf, np.repeat(lo[None, :], N, axis=0).ravel()]
        self.ubx = np.r_[np.inf, xhi.ravel("F"), inf, np.repeat(hi[None, :], N, axis=0).ravel()]
        self.lo, self.hi = lo, hi
        # an angle (in f through its sine and cosine only) held at its bounds' seam turns
        # through it in the NLP with these a turn wider (:meth:`_through_seam`)
        self.turns = _turning(problem, self.slots)
        self.turn_bounds = (lo[self.turns, None], hi[self.turns, None])
        wlo, whi = lo.copy(), hi.copy()
        wlo[self.turns] -= 2 * np.pi
        whi[self.turns] += 2 * np.pi
        self.wide_bounds = (np.r_[self.lbx[:-m * N], np.repeat(wlo[None, :], N, axis=0).ravel()],
                            np.r_[self.ubx[:-m * N], np.repeat(whi[None, :], N, axis=0).ravel()])
        self.w0 = None

    def _nlpsol(self, name: str, nlp: dict, max_iter: int, max_seconds: float | None = None,
                scaling: int | None = None, derivatives: dict | None = None):
        """IPOPT on ``nlp``; ``derivatives``: its Jacobian, Lagrangian Hessian and gradient
        functions (:func:`interval_derivatives`), else CasADi derives them from the
        expanded NLP."""
        import casadi as ca

        given = {"expand": False, **derivatives} if derivatives else {"expand": True}
        if self._stop is not None:
            given["iteration_callback"] = self._stop
        return ca.nlpsol(name, "ipopt", nlp, {"print_time": False, **given, "ipopt": {
            "print_level": 0, "sb": "yes", "max_iter": max_iter, "tol": self.tune.tol,
            "max_cpu_time": self.tune.max_seconds if max_seconds is None else max_seconds,
            "bound_relax_factor": self.tune.bound_relax,
            **({} if scaling is None else {"mumps_scaling": scaling})}})

    def feasible_start(self) -> str:
        """Replace the guess by the fixed-tf minimum-energy NLP's solution at the guess's tf
        (L = u'u, eq. 11, the control bounds, constraints and both ends as in the time-optimal
        NLP, tf fixed): a feasibility phase.  The time-optimal NLP started from a guess that
        contradicts the dynamics and crosses a state constraint's boundary lets IPOPT cut tf
        first and end in its restoration phase ("Infeasible_Problem_Detected" after
        seconds of ill-conditioned steps); from a feasible start at a longer tf it only
        shortens the motion.  Returns "" when the guess was replaced, else why not (the
        guess is kept)."""
        if self._energy is None:                     # built on first use (constrained problems)
            self._energy = self._nlpsol("energy", {**self._nlp, "f": self._energy_f}, self.tune.energy_max_iter,
                                        min(self.tune.energy_max_seconds, self.tune.max_seconds),
                                        self.tune.mumps_scaling)
        sol, why = self._run(self._energy, tf_min=self.w0[0], tf_max=self.w0[0])
        if sol is not None:
            self.w0 = np.asarray(sol["x"], float).ravel()
        return why

    def _run(self, solver, tf_min: float | None = None, tf_max: float | None = None, ubg=None,
             seconds: float | None = None):
        """``solver`` from the guess w0, tf in [tf_min, tf_max] where given: (its solution,
        "") or (None, why it failed); with the angles' bounds a turn wider where w0 has an
        angle at its seam (:meth:`_through_seam`).  ``seconds``: where the NLP has
        constraint rows, IPOPT is stopped after that long (its own max_cpu_time holds
        in any case)."""
        lbx, ubx = self.wide_bounds if self._at_seam(self.w0) else (self.lbx, self.ubx)
        if tf_min is not None or tf_max is not None:
            lbx, ubx = lbx.copy(), ubx.copy()
            lbx[0] = lbx[0] if tf_min is None else tf_min
            ubx[0] = ubx[0] if tf_max is None else tf_max
        timed = self._stop is not None and seconds is not None
        sol, why = None, ""
        # the time limit and an interrupt are raised after IPOPT, not in it: CasADi runs
        # Python's signal handlers inside the call (its interrupt check, the iteration
        # callback) and turns their exception into NonIpopt_Exception_Thrown, and the
        # solve went on without a limit
        with deferred() as held:
            if self._stop is not None:
                self._stop.at = time.monotonic() + max(seconds, 0.0) if timed else math.inf
                self._stop.held = held
            try:
                sol = solver(x0=self.w0, lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg if ubg is None else ubg)
            except RuntimeError as exc:
                why = str(exc)
            finally:
                if self._stop is not None:
                    self._stop.at, self._stop.held = math.inf, None
        if sol is None:
            return None, why
        stats = solver.stats()
        if not stats.get("success", False):
            status = str(stats.get("return_status", "failed"))
            if timed and status == "User_Requested_Stop":
                status = f"stopped at its time budget ({seconds:.3g} s)"
            return None, status
        return sol, ""

    def _at_seam(self, w) -> bool:
        """Some angle control of ``w`` at or beyond its bounds (within ``bound_snap`` of
        its range)."""
        if not self.turns:
            return False
        U = self._controls_of(w)[self.turns]
        lo, hi = self.turn_bounds
        snap = self.tune.bound_snap * (hi - lo)
        return bool(np.any((U - lo < snap) | (hi - U < snap)))

    def _through_seam(self, sol):
        """Where an angle control sits at its bound on some interval (:meth:`_at_seam`),
        the NLP again from ``sol`` with the angles' bounds a turn wider on either side
        (as is every solve started from such a point, :meth:`_run`; :meth:`solve` wraps
        the angles back): a steering angle that has to turn through ±π (a rocket leaving
        a climb limit at b = 3.04 and turning on to −1.66) is held at the seam otherwise,
        and the NLP rode the limit again in pieces, 1e-3 above the optimum.  Not wider
        for every guess: from the brachistochrone's perturbed straight line (v = 0 at
        the start, where ∂f/∂θ = 0) IPOPT then wandered for 699 iterations, 3.3 s, to a
        local minimum 7 % above.  Returns the wider NLP's solution where it is no slower,
        else ``sol``."""
        if not self._at_seam(sol["x"]):
            return sol
        w0, self.w0 = self.w0, np.asarray(sol["x"], float).ravel()
        wide, _ = self._run(self._solver, tf_max=float(self.w0[0]))
        self.w0 = w0
        return wide if wide is not None and float(wide["x"][0]) <= float(sol["x"][0]) else sol

    def _controls_of(self, w) -> np.ndarray:
        """The NLP's controls (m, N) in ``w`` (its last block; Cartesian in the norm slots)."""
        m, N = self.problem.m, self.tune.intervals
        return np.asarray(w, float).ravel()[-m * N:].reshape((m, N), order="F")

    def set_guess(self, tf: float, xg, ug) -> None:
        """xg(s) -> (n, len(s)) states at normalized times s; ug (m, N) controls."""
        N = self.tune.intervals
        s = np.linspace(0.0, 1.0, N + 1)
        xc = np.hstack([np.asarray(xg(s[k] + self.tau[1:] / N), float) for k in range(N)])
        u = np.clip(_polar_to_cartesian(np.asarray(ug, float), self.slots), self.lo[:, None], self.hi[:, None])
        self.w0 = np.r_[tf, np.asarray(xg(s), float).ravel("F"), xc.ravel("F"), u.ravel("F")]

    def solve(self, guess: str, t0: float, ubg: np.ndarray | None = None,
              tf_max: float | None = None, seconds: float | None = None) -> DirectSolution:
        """The time-optimal NLP from w0 (``tf_max``: no longer than that), within what is
        left of the stage's budget from ``t0`` (``max_seconds``) and at most ``seconds``."""
        n, N = self.problem.n, self.tune.intervals
        budget = max(self.tune.max_seconds - (time.perf_counter() - t0), 0.0)
        budget = budget if seconds is None else min(budget, seconds)
        sol, why = self._run(self._solver, tf_max=tf_max, ubg=ubg, seconds=budget)
        if sol is None:
            return DirectSolution.failed(f"IPOPT from the {guess}: {why}")
        if ubg is None:
            sol = self._through_seam(sol)
        stats = self._solver.stats()
        w = np.asarray(sol["x"], float).ravel()
        tf = float(w[0])
        X = w[1: 1 + n * (N + 1)].reshape((n, N + 1), order="F")
        u_nlp = self._controls_of(w)
        U = _cartesian_to_polar(u_nlp, self.slots)
        U[self.turns] = _wrapped(U[self.turns], self.turn_bounds[0])
        lam = np.asarray(sol["lam_g"], float).ravel()[self.n_coll:self.n_coll + n * N].reshape((n, N), order="F")
        costate = _scaled_to_h0(_costates(lam, tf), self._f_mesh, X, u_nlp)
        return DirectSolution(ok=True, reason="", tf=tf, t=np.linspace(0.0, tf, N + 1), x=X, u=U,
                              p=costate, guess=guess, iterations=int(stats.get("iter_count", 0)),
                              seconds=time.perf_counter() - t0, w=w)

    def tightened(self, d: DirectSolution, margins, seconds: float | None = None) -> DirectSolution:
        """The NLP again from ``d`` with each path constraint j at the collocation points
        held ``margins[j]`` × its scale inside its bound (g ≤ −margin·scale): collocation
        enforces the constraints at its points only, and its trajectory cuts them between
        them; tightened, the control holds them on the whole of [0, tf] (the replay says).
        ``seconds``: the solve's budget (default: ``max_seconds``, as every solve)."""
        start, j = self.path_start, self.path_index
        ubg = self.ubg.copy()
        if len(j):
            scales = np.array([c.scale for c in self.problem.path_constraints], float)
            ubg[start:start + len(j)] = -(np.asarray(margins, float) * scales)[j]
        self.w0 = d.w
        return self.solve(f"{d.guess}, the constraints tightened by up to {np.max(margins):.1e}",
                          time.perf_counter(), ubg, seconds=seconds)


def _turning(problem: Problem, slots) -> list[int]:
    """The angle controls (toc_cli.model.interior.angle_controls) that are no norm bound's
    angle: the NLP holds each within its bounds widened by a turn either side, so that a
    steering angle that turns through the bounds' seam (±π) is not held at it (a rocket
    leaving a climb limit at b = 3.04 and turning on to −1.7: the NLP sat at −π and rode
    the limit again in pieces, 1e-3 above the optimum)."""
    from ..model.interior import angle_controls

    polar = {i for ia, ib, _ in slots for i in (ia, ib)}
    return [i for i in angle_controls(problem) if i not in polar]


def _wrapped(u: np.ndarray, lo: np.ndarray) -> np.ndarray:
    """Angles (k, N) back into [lo, lo + 2π) (``lo`` (k, 1): each row its own)."""
    return lo + np.mod(u - lo, 2 * np.pi)


def _polar_to_cartesian(u: np.ndarray, slots) -> np.ndarray:
    """Controls (m, N) with (r, θ) in each norm bound's slots → (r·cos θ, r·sin θ) there."""
    u = u.copy()
    for ia, ib, _ in slots:
        r, th = u[ia].copy(), u[ib].copy()
        u[ia], u[ib] = r * np.cos(th), r * np.sin(th)
    return u


def _cartesian_to_polar(u: np.ndarray, slots) -> np.ndarray:
    """The inverse of :func:`_polar_to_cartesian`: r = |(u_a, u_b)| (at most ρ: IPOPT meets
    the disk to its tolerance), θ = atan2(u_b, u_a) ∈ [-π, π]."""
    u = u.copy()
    for ia, ib, rho in slots:
        a, b = u[ia].copy(), u[ib].copy()
        u[ia], u[ib] = np.minimum(np.hypot(a, b), rho), np.arctan2(b, a)
    return u


def _costates(lam: np.ndarray, tf: float) -> np.ndarray:
    """Costate estimates at the mesh times from the continuity multipliers.

    With min T and continuity x_{k+1} = Φ_k, the multiplier λ_k of interval k
    is the discrete costate at t_{k+1} in the convention of the Lagrangian
    T + Σ λ_kᵀ(x_{k+1} − Φ_k): it equals −p(t_{k+1}) of H = 1 + pᵀf up to
    O(h) (CasADi's sign is that of ``opti.dual``).  p(0) is extrapolated.
    """
    p = -lam
    first = 2 * p[:, :1] - p[:, 1:2] if p.shape[1] > 1 else p[:, :1]
    return np.hstack([first, p])


def _scaled_to_h0(p: np.ndarray, f_mesh, X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """The costate estimates scaled so that H = 1 + pᵀf is 0 at the median mesh point (the
    free-time condition; ``f_mesh`` the NLP's f(x, u) mapped over the N mesh points, U its
    controls, (m, N)).  Where T ends
    at a bound of its own (the descent holds it at most at the start's tf, :func:`_descend`)
    the continuity multipliers are the costate times an arbitrary factor, the bound's
    multiplier taking the rest: a Zermelo route around a disk had p(0) = (9e4, −3e5) and
    H(0) = −1.4e5, and the shooting from it did not converge."""
    pf = np.sum(p[:, 1:] * np.asarray(f_mesh(X[:, 1:], U), float), axis=0)
    mid = median(pf)
    if not (np.isfinite(mid) and mid < 0.0):
        return p
    return p * (-1.0 / mid)


def straight_line_guess(problem: Problem, tf: float, N: int):
    """x0 → xf linearly (free final states kept at x0), controls at the bounds' midpoints."""
    x0 = np.asarray(problem.initial, float)
    xf = np.array([v if v is not None else x0[i] for i, v in enumerate(problem.final)])
    mid = np.array([(lo + hi) / 2 for lo, hi in problem.bounds])
    return tf, (lambda s: x0[:, None] + (xf - x0)[:, None] * np.asarray(s)[None, :]), np.tile(mid[:, None], N)


def perturbed_guess(problem: Problem, tf: float, N: int, tune: DirectTuning):
    """The straight line with constant controls off their midpoints, drawn from a fixed
    seed: a symmetric problem (a slew about one axis) started at u = 0 stays in its
    symmetric subspace (the eigenaxis manoeuvre); this start breaks the symmetry."""
    tf, xg, ug = straight_line_guess(problem, tf, N)
    rng = np.random.default_rng(tune.perturb_seed)
    half = np.array([(hi - lo) / 2 for lo, hi in problem.bounds])
    return tf, xg, ug + (tune.perturb * half * rng.uniform(-1.0, 1.0, problem.m))[:, None]


def rollout_guess(problem: Problem, tf: float, N: int, level: int, tune: DirectTuning, rhs):
    """States integrated from x0 under every control held at its upper (``level`` = 1) or
    lower (0) bound for tf: a guess that satisfies the dynamics, where the straight line
    contradicts them (a Dubins car whose target lies behind it).  ``rhs``: the dynamics as
    one compiled f(*x, *u) (toc_cli.model.pmp.original_dynamics, the replay's).  None when
    the rollout leaves the state box |x| <= ``x_box``·max(|x0|, |xf|, 1)."""
    return bang_rollout_guess(problem, tf, N, [[float(b[level])] for b in problem.bounds],
                              [np.zeros(0)] * problem.m, tune, rhs)


def bang_rollout_guess(problem: Problem, T: float, N: int, values, switches, tune: DirectTuning, rhs):
    """States integrated from x0 for T under a bang-bang control (``values[i]`` the arcs'
    bounds of control i, ``switches[i]`` its switch times), as :func:`rollout_guess`
    (steps of at most T/N where a control switches); None when the motion leaves the
    state box or the dynamics' domain."""
    from ..model.ivp import solve_ivp

    def u_of(t):
        return [float(v[int(np.searchsorted(sw, t, side="right"))]) for v, sw in zip(values, switches)]
    box = tune.x_box * max(problem.boundary_max, 1.0)

    def out(t, x):
        return box - float(np.max(np.abs(x)))
    out.terminal = True
    step = T / N if any(len(sw) for sw in switches) else np.inf
    try:
        sol = solve_ivp(lambda t, x: rhs(*x.tolist(), *u_of(t)), (0.0, T), np.asarray(problem.initial, float),
                        rtol=tune.rollout_rtol, dense_output=True, events=out, max_step=step)
    except (ArithmeticError, ValueError):            # the motion left the dynamics' domain
        return None
    if sol.status != 0 or not np.all(np.isfinite(sol.y)):
        return None
    smid = (np.arange(N) + 0.5) / N * T
    return T, (lambda s: sol.sol(np.asarray(s) * T)), np.array([u_of(t) for t in smid], float).T


def rollout_search(problem: Problem, kappa: dict, tune: DirectTuning, search, tf_ref: float,
                   seed: int) -> tuple[DirectSolution, int]:
    """Global search on the direct NLP: IPOPT from ``search.rollouts`` motions under random
    bang-bang controls (each control 1 to ``search.rollout_switches`` switches at uniform
    random times, either bound first, for T drawn from ``search.rollout_spread`` × tf_ref),
    within ``search.rollout_seconds``.  A motion that satisfies the dynamics starts IPOPT
    in the basin of its switching pattern, where the linear warm start, the straight line
    and the constant-bound rollouts all lie in one basin (the F-8 with a 4° tail bound:
    every one of them ends at 3.633, a third of these at the global 3.380 of the mesh).
    Returns (the lowest-tf solution or a failure, the number of IPOPT solves)."""
    from ..model.pmp import original_dynamics

    t0 = time.perf_counter()
    try:
        tr = _Transcription(problem, kappa, tune)
    except Exception as exc:                     # e.g. casadi missing, an expression it cannot take
        return DirectSolution.failed(f"transcription failed: {type(exc).__name__}: {exc}"), 0
    rhs, N = original_dynamics(problem), tune.intervals
    rng = np.random.default_rng(seed)
    best, solves = None, 0
    for _ in range(search.rollouts):
        if time.perf_counter() - t0 > search.rollout_seconds:
            break
        T = tf_ref * rng.uniform(*search.rollout_spread)
        values, switches = [], []
        for lo, hi in problem.bounds:
            k = int(rng.integers(1, search.rollout_switches + 1))
            first = int(rng.integers(0, 2))
            values.append([(lo, hi)[(first + a) % 2] for a in range(k + 1)])
            switches.append(np.sort(rng.uniform(0.0, T, k)))
        guess = bang_rollout_guess(problem, T, N, values, switches, tune, rhs)
        if guess is None:
            continue
        tr.set_guess(*guess)
        solves += 1
        got = tr.solve("random bang-bang rollout", t0)
        if got.ok and (best is None or got.tf < best.tf):
            best = got
    if best is None:
        return DirectSolution.failed(f"no IPOPT solve from {solves} random bang-bang rollouts"), solves
    return replace(best, seconds=time.perf_counter() - t0), solves


def warm_start_guess(ws, N: int):
    """The linear model's minimum-energy solution at tf0 (eqs 13–16), controls at interval midpoints."""
    def xg(s):
        return np.array([np.interp(np.asarray(s) * ws.tf, ws.t, xi) for xi in ws.x])
    smid = (np.arange(N) + 0.5) / N
    ug = np.array([np.interp(smid * ws.tf, ws.t, ui) for ui in ws.u])
    return ws.tf, xg, ug


def solve_direct(problem: Problem, kappa: dict, warm=None,
                 tune: DirectTuning = DEFAULT.direct, keep: list | None = None, preview=None) -> DirectSolution:
    """The direct candidate: from the warm start (when given), from the straight line and
    from a symmetry-breaking perturbation of it, then from the rollouts (see
    :func:`_rollouts`) and, where none of them solves, from motions of the canonical
    system (:func:`extremal_guesses`); the lowest tf that IPOPT solves.  Never raises: a failure is a
    DirectSolution.  ``warm`` may also be a toc_cli.background.Later, called once the NLP
    is built (the warm start, or None, then comes from the parent process).  ``keep``: a
    list the NLP (:class:`_Transcription`) is appended to, for a re-solve in process.
    ``preview``: called with the lowest-tf solution before the rollouts, when there is one
    (toc_cli.background.Background's preview: the parent may evaluate it meanwhile)."""
    from ..background import Later

    t0 = time.perf_counter()
    try:
        tr = _Transcription(problem, kappa, tune)
    except Exception as exc:                     # e.g. casadi missing, an expression it cannot take
        return DirectSolution.failed(f"transcription failed: {type(exc).__name__}: {exc}")
    if keep is not None:
        keep.append(tr)
    if isinstance(warm, Later):
        warm = warm()
    tf0, N = problem.solver.tf0, tune.intervals
    if warm is not None:
        # the straight line enters as its symmetry-breaking perturbation only: the warm
        # start already is the symmetric guess's smooth counterpart
        guesses = [("linear warm start", warm_start_guess(warm, N)),
                   ("perturbed straight-line guess", perturbed_guess(problem, tf0, N, tune))]
    else:
        guesses = [("straight-line guess", straight_line_guess(problem, tf0, N)),
                   ("perturbed straight-line guess", perturbed_guess(problem, tf0, N, tune))]
    best, why = _best_of(tr, guesses, t0, tune)
    if best is not None and tune.energy_first:
        best = _descend(tr, best, t0, tune)
    if best is not None and preview is not None:
        preview(best)
    if time.perf_counter() - t0 < tune.max_seconds and (best is None or tune.rollout_after > 0):
        rolled, more = _rollouts(problem, tr, t0, tune,
                                 tune.rollout_horizons if best is None else (tune.rollout_after,))
        if rolled is not None and (best is None or rolled.tf < best.tf):
            best = rolled
        why += more if best is None else []
    if best is None and tune.extremal_rollouts > 0 and time.perf_counter() - t0 < tune.max_seconds:
        try:
            best, more, on = _from_extremals(problem, kappa, tr, tf0, t0, tune)
        except Exception as exc:                 # (never raises, as the guesses before it)
            best, more, on = None, [f"extremal guesses failed: {type(exc).__name__}: {exc}"], tr
        why += more
        if best is not None and keep is not None and on is not tr:
            keep[keep.index(tr)] = on           # the NLP of the solution returned
    return best or DirectSolution.failed("; ".join(why) or "no guess")


def extremal_guesses(problem: Problem, tr: "_Transcription", tf0: float, N: int, tune: DirectTuning) -> list:
    """Guesses that obey the necessary conditions: motions of the canonical system (eqs 8–9,
    ẋ = f, ṗ = −f_xᵀ p) under the control that minimizes H (eq. 10) at each instant, from
    x0 and ``extremal_rollouts`` unit costates p(0) (evenly spread angles for n = 2, seeded
    random directions beyond), each ``extremal_horizon``·tf0 long and cut where it comes
    closest to the target (the fixed final states, scaled by max(|x0|, |x_f|, 1)): the
    ``extremal_tries`` closest, closest first, as :class:`ExtremalMotion`.  The guess's tf is the closest approach's time × (1 + ``extremal_margin``):
    the fixed-tf minimum-energy NLP that starts from it (``energy_first``) then has room
    for the motion's miss and the transcription's own error (the double well at 40
    intervals: its discrete optimum lies 5 % above the continuous one, and IPOPT finds
    the NLP infeasible at the closest approach's time).

    Each control's bound is the one where H is lower, by the secant
    pᵀ (f(x, u_hi) − f(x, u_lo)) with the other controls at their midpoints (for
    dynamics affine in u, the switching function itself).  Such a motion pumps at the
    system's own frequency where the straight line, the constant-bound rollouts and the
    linear warm start lie in a basin without a solution (a double-well oscillator that
    must gain energy over many swings: IPOPT's local infeasibility from all of them).
    None for norm bounds in polar form or without bounds."""
    import casadi as ca

    from ..model.ivp import solve_ivp

    if tr.slots or not problem.bounds:
        return []
    n, m = problem.n, problem.m
    lo, hi = tr.lo, tr.hi
    mid = (lo + hi) / 2
    X, P = ca.SX.sym("x", n), ca.SX.sym("p", n)
    u = []
    for i in range(m):
        ua, ub = mid.copy(), mid.copy()
        ua[i], ub[i] = lo[i], hi[i]
        s = ca.dot(P, tr.f(X, ca.DM(ub)) - tr.f(X, ca.DM(ua)))
        u.append(ca.if_else(s > 0, lo[i], hi[i]))
    U = ca.vertcat(*u)
    fx = ca.jacobian(tr.f(X, U), X)
    F = ca.Function("extremal", [X, P], [ca.vertcat(tr.f(X, U), -ca.mtimes(fx.T, P)), U])
    x0 = np.asarray(problem.initial, float)
    fixed = [i for i, v in enumerate(problem.final) if v is not None]
    xf = np.array([problem.final[i] for i in fixed], float)
    scale = np.maximum(np.maximum(np.abs(x0[fixed]), np.abs(xf)), 1.0)
    box = tune.x_box * max(problem.boundary_max, 1.0)
    horizon = tune.extremal_horizon * tf0
    K = tune.extremal_rollouts
    if n == 2:
        ang = 2 * np.pi * np.arange(K) / K
        dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    else:
        dirs = np.random.default_rng(tune.perturb_seed).normal(size=(K, n))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    # the K motions integrated as one system (one mapped CasADi call per right-hand side);
    # a motion that leaves the box |x| <= x_box·max|boundary| or whose derivative is not
    # finite is frozen from there on, and only its time before that counts
    FK = F.map(K)
    end = np.full(K, horizon)

    def rhs(t, y):
        Y = y.reshape(K, 2 * n).T
        dY = np.asarray(FK(Y[:n], Y[n:])[0], float)
        bad = ~np.all(np.isfinite(dY), axis=0) | (np.max(np.abs(Y[:n]), axis=0) > box)
        if bad.any():
            end[bad] = np.minimum(end[bad], t)
            dY[:, bad] = 0.0
        dY[:, end < horizon] = 0.0
        return dY.T.ravel()

    y0 = np.hstack([np.r_[x0, d] for d in dirs])
    try:
        sol = solve_ivp(rhs, (0.0, horizon), y0, method="RK45", rtol=tune.rollout_rtol, dense_output=True,
                        max_step=horizon / (4 * N))
    except (ArithmeticError, ValueError):
        return []
    if sol.sol is None:
        return []
    grid = np.linspace(0.0, min(horizon, float(sol.t[-1])), 40 * N + 1)[1:]
    G = sol.sol(grid).reshape(K, 2 * n, grid.size)
    ranked = []
    for k in range(K):
        ok = grid < end[k]
        if not ok.any():
            continue
        miss = np.linalg.norm((G[k][fixed][:, ok] - xf[:, None]) / scale[:, None], axis=0)
        j = int(np.argmin(miss))
        T = float(grid[ok][j])
        if T >= tune.min_tf and np.isfinite(miss[j]):
            ranked.append((float(miss[j]), k, T))
    ranked.sort()
    out = []
    for _, k, T in ranked[:tune.extremal_tries]:
        def path(s, k=k, T=T):
            return sol.sol(np.asarray(s, float) * T).reshape(K, 2 * n, -1)[k]

        def control(s, path=path):
            Y = path(s)
            return np.asarray(F.map(Y.shape[1])(Y[:n], Y[n:])[1], float).reshape(m, -1)
        on = control(grid[grid <= T] / T)
        switches = int(np.count_nonzero(np.any(np.diff(on, axis=1) != 0, axis=0)))
        out.append(ExtremalMotion(f"extremal rollout {k} (costate direction {k}/{K}) to {T:.4g}",
                                  T * (1 + tune.extremal_margin), lambda s, path=path: path(s)[:n], control,
                                  switches))
    return out


@dataclass
class ExtremalMotion:
    """One motion of :func:`extremal_guesses`: its name, the guess's tf, x(s) and u(s) on
    normalized time s in [0, 1] (arrays of s), and its number of control switches."""

    name: str
    tf: float
    x: object
    u: object
    switches: int

    def guess(self, N: int):
        """(tf, x(s), u at the midpoints of N equal intervals): a guess of ``_best_of``."""
        return self.tf, self.x, self.u((np.arange(N) + 0.5) / N)


def _from_extremals(problem: Problem, kappa: dict, tr: "_Transcription", tf0: float, t0: float,
                    tune: DirectTuning):
    """IPOPT from the motions of :func:`extremal_guesses`, each on a transcription with
    ``extremal_intervals_per_arc`` intervals for each of its arcs (at least the tuning's
    ``intervals``, at most four times as many): a motion through many swings needs more
    than the default mesh resolves (the double well's 14 arcs on 40 intervals of degree 3
    ended on another extremal, 37.9 against 35.06).  Returns (the lowest-tf solution or
    None, the failures' reasons, the transcription it was solved on)."""
    N = tune.intervals
    best, why, on = None, [], tr
    made = {N: tr}
    for motion in extremal_guesses(problem, tr, tf0, N, tune):
        if time.perf_counter() - t0 > tune.max_seconds:
            break
        N2 = int(min(4 * N, max(N, tune.extremal_intervals_per_arc * (motion.switches + 1))))
        if N2 not in made:
            try:
                made[N2] = _Transcription(problem, kappa, replace(tune, intervals=N2))
            except Exception as exc:           # as solve_direct's own transcription
                why.append(f"transcription at {N2} intervals failed: {type(exc).__name__}: {exc}")
                continue
        got, more = _best_of(made[N2], [(motion.name, motion.guess(N2))], t0, tune)
        why += more
        if got is not None and (best is None or got.tf < best.tf):
            best, on = got, made[N2]
    return best, why, on


def _descend(tr: "_Transcription", best: DirectSolution, t0: float, tune: DirectTuning) -> DirectSolution:
    """The loop of Fig. 1 on the direct NLP: the fixed-tf minimum-energy NLP (eq. 11) at
    tf·(1 − δ), started from the best solution's motion (its variables are in normalized
    time, so only tf changes), and where it has a solution the time-optimal NLP from it;
    δ divided by β where either fails or does not improve, until δ ≤ α
    (``descent``, ``descent_beta``, ``descent_min``).  A fixed-tf NLP that IPOPT solves is
    a motion of that duration: the time-optimal NLP's local minimum above it is not the
    optimum (the oscillator from (2.5, 0) with x ≥ −0.5: 6.03 from the straight line,
    the next swing of its phase plane lower); the time-optimal NLP from it is held to
    that tf (from a motion of 4.489 it climbed to a local minimum at 4.561).  A failure
    proves nothing, so the loop only ever lowers tf."""
    delta = tune.descent
    while delta > tune.descent_min and time.perf_counter() - t0 < tune.max_seconds:
        tf = best.tf * (1.0 - delta)
        tr.w0 = best.w.copy()
        tr.w0[0] = tf
        got = None if tr.feasible_start() else tr.solve(f"{best.guess}, lowered to {tf:.6g}", t0, tf_max=tf)
        if got is not None and got.ok and got.tf < best.tf * (1 - 1e-9):
            best = got
        else:
            delta /= tune.descent_beta
    return best


def _rollouts(problem: Problem, tr: "_Transcription", t0: float, tune: DirectTuning, horizons):
    """IPOPT from the states integrated under every control held at its upper, then its
    lower bound: guesses that satisfy the dynamics where the straight line contradicts
    them, and that start on either side of a symmetric problem (the first arc turning
    left or right).  A control held at a bound winds the state up the longer it is held
    (a spacecraft spun up for all of tf0 keeps turns that IPOPT does not undo: a
    180-degree slew whose target fixes q4 = 0 ended at 8.86 from tf0 = 6, at 3.244 from
    tf0/4), so the ``horizons`` (fractions of tf0) run from the shortest, and the first
    one IPOPT solves from ends the stage.  Returns (lowest-tf solution or None, reasons)."""
    from ..model.pmp import original_dynamics

    rhs = original_dynamics(problem)
    tf0, N = problem.solver.tf0, tune.intervals
    best, why = None, []
    for frac in horizons:
        if time.perf_counter() - t0 >= tune.max_seconds:
            break
        rolls = [(f"rollout at the {side} bounds for {frac:g}·tf0",
                  rollout_guess(problem, frac * tf0, N, level, tune, rhs))
                 for level, side in ((1, "upper"), (0, "lower"))]
        best, more = _best_of(tr, [(name, g) for name, g in rolls if g is not None], t0, tune)
        why += more
        if best is not None:
            break
    return best, why


def _best_of(tr: _Transcription, guesses, t0: float, tune: DirectTuning):
    """(the lowest-tf solution from ``guesses``, or None; the failures' reasons).

    With ``tune.energy_first``, a guess that the feasibility phase could not make feasible
    is solved by the time-optimal NLP only where no feasible-started guess gave a solution:
    from an infeasible start IPOPT mostly spends its iterations in restoration (a straight
    line through a keep-out disk's centre: 1.8 s to its iteration limit)."""
    best, why, later = None, [], []
    for name, (tf, xg, ug) in guesses:
        tr.set_guess(tf, xg, ug)
        if tune.energy_first:
            if tr.feasible_start():
                later.append((name, (tf, xg, ug)))
                continue
            name = f"{name} through the fixed-tf minimum-energy NLP"
        best = _kept(tr.solve(name, t0), best, why)
        if time.perf_counter() - t0 > tune.max_seconds:
            return best, why
    for name, (tf, xg, ug) in later:
        if best is not None or time.perf_counter() - t0 > tune.max_seconds:
            break
        tr.set_guess(tf, xg, ug)
        best = _kept(tr.solve(name, t0, seconds=tune.infeasible_start_seconds), best, why)
    return best, why


def _kept(got: DirectSolution, best: DirectSolution | None, why: list) -> DirectSolution | None:
    """The lower-tf of ``got`` and ``best``; a failure's reason goes to ``why``."""
    if not got.ok:
        why.append(got.reason)
        return best
    return got if best is None or got.tf < best.tf else best
