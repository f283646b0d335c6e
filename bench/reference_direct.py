"""Reference minimum times independent of toc's solvers: direct collocation, then switching-time refinement.

Only the problem parser (``toc_cli.problem.load_problem``) is taken from toc;
everything else is CasADi/IPOPT and scipy.

(a) CasADi Opti direct collocation: Legendre degree 3 on N intervals,
    piecewise-constant controls, free tf, minimize tf, straight-line initial
    guess x0 -> xf (a free final state keeps its initial value) with a
    constant control guess (0 unless --u-guess / DEFAULTS), IPOPT tol 1e-10.
(b) Bang-bang structure read from the collocation control, per control:
    interval values relative to the midpoint of the bounds give the arc
    signs; each sign change is a switch, placed inside the transition
    interval(s) so that the integral of u over them is preserved.  A run of
    more than ``MAX_TRANSITION`` consecutive intervals away from both bounds
    is reported as an interior (singular) stretch and step (c) is skipped.
(c) Switching-time refinement: unknowns z = (switch times, tf), equations
    F(z) = x_fixed(tf) - x_f = 0 (the fixed final states), integrated with
    solve_ivp DOP853 rtol = atol = 1e-12 piecewise between switch times.
    Exact first derivatives from the state transition matrix (integrated
    alongside): dx(tf)/dt_s = Phi(tf, t_s) (f(x, u-) - f(x, u+)),
    dx(tf)/dtf = f(x(tf), u(tf)).  If z has as many entries as F the roots
    are found by Newton (least_squares); otherwise tf is minimised subject to
    F = 0 with SLSQP, followed by a minimum-norm Gauss-Newton feasibility
    polish at fixed tf.  Reported: refined tf, max |F| (the terminal miss),
    the Lagrange residual |e_tf + J^T lambda| (lambda least squares), the
    smallest singular value of J (near 0: degenerate terminal conditions),
    and a PMP check: with p(t) = Phi(tf, t)^T lambda every control must
    minimise p^T f on its arcs (``pmp_sign_violation`` = 0).

Usage: python bench/reference_direct.py [PROBLEM.yaml ...] [--N 200] [--u-guess c1,c2,...]
                                       [--refine-final name=value,...]
  Default: the two problems of ``DEFAULTS`` with their settings there.
  --u-guess sets a constant control initial guess (default 0 per control).
  --refine-final runs step (c) a second time with these final conditions
  instead of the file's (states not named are free); use it when the
  file's terminal conditions are degenerate (see DEFAULTS).
Prints one JSON line per problem.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys  # noqa: E402
import time
from pathlib import Path  # noqa: E402

import numpy as np
import sympy as sp
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares, minimize

sys.path.insert(0, str(Path(__file__).resolve().parent))        # bench/peer_casadi.py
from toc_cli.model.problem import load_problem  # noqa: E402

RTOL = ATOL = 1e-12
#: at most this many consecutive off-bound intervals count as one switch's transition
MAX_TRANSITION = 2
#: an interval is "at a bound" when within this fraction of (hi - lo) of it
BOUND_FRAC = 1e-3

#: Per-problem settings for the default run (and when a listed file is named).
#: spacecraft_slew: the straight-line guess with u = 0 lies in the invariant
#:   subspace q1 = q2 = w1 = w2 = u1 = u2 = 0 of the symmetry
#:   (q1, q2, w1, w2, u1, u2) -> -(...), and IPOPT stays there: the eigenaxis
#:   manoeuvre (2 sqrt(pi)).  A constant guess (0.3, 0.2, 0) breaks it.
#:   The file's q3(tf) = 1 is a degenerate condition: |q| = 1 is conserved, so
#:   q3 <= 1 and its gradient vanishes at the target (q3 - 1 ~ -q4^2/2); the
#:   refinement is therefore repeated with the equivalent regular condition
#:   q4(tf) = 0 (q3 free; q3 = +1 follows from the other conditions).
DEFAULTS = {
    "problems/spacecraft_slew.yaml": {
        "u_guess": [0.3, 0.2, 0.0],
        "refine_final": {"q1": 0, "q2": 0, "q4": 0, "w1": 0, "w2": 0, "w3": 0}},
    "problems/two_link_arm.yaml": {},
}


# ----------------------------------------------------------------------------- (a) collocation
def collocation(p, N: int = 200, degree: int = 3, u_guess=None) -> dict:
    """The benchmark peer's transcription (bench/peer_casadi.py, independent of toc's
    solvers) from the straight line with a constant control guess, IPOPT tol 1e-10."""
    from peer_casadi import export, straight_line, transcribe

    m = p.m
    meta, f = export(p, list(p.dynamics))
    opti, T, Xk, Uk, Xc, tau = transcribe(meta, f, N, degree)
    straight_line(opti, meta, T, Xk, Uk, Xc, tau, u_guess)
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "sb": "yes", "tol": 1e-10, "max_iter": 3000, "max_cpu_time": 300.0})
    try:
        sol = opti.solve()
        status = "ok"
        val = sol.value
        iters = int(sol.stats()["iter_count"])
    except RuntimeError as exc:
        status = f"failed: {str(exc).splitlines()[-1][:80]}"
        val = opti.debug.value
        iters = -1
    return {"tf": float(val(T)), "u": np.atleast_2d(np.array(val(Uk))).reshape(m, N),
            "status": status, "iterations": iters, "N": N}


# ----------------------------------------------------------------------------- (b) structure
def bang_bang_structure(u: np.ndarray, tf: float, bounds) -> list[dict]:
    """Per control: arc signs (+1 upper, -1 lower), switch times, interior stretches."""
    m, N = u.shape
    h = tf / N
    out = []
    for j in range(m):
        lo, hi = bounds[j]
        mid, tol = (lo + hi) / 2, BOUND_FRAC * (hi - lo)
        v = u[j]
        at_bound = (np.abs(v - lo) <= tol) | (np.abs(v - hi) <= tol)
        # longest run of off-bound intervals
        longest, run = 0, 0
        for ok in at_bound:
            run = 0 if ok else run + 1
            longest = max(longest, run)
        sgn = np.where(v >= mid, 1, -1)
        signs, switches = [int(sgn[0])], []
        k = 0
        while k < N - 1:
            if sgn[k + 1] == sgn[k]:
                k += 1
                continue
            # transition: from the last at-bound interval before k+1 to the first at-bound after k
            a = k
            while a > 0 and not at_bound[a]:
                a -= 1
            b = k + 1
            while b < N - 1 and not at_bound[b]:
                b += 1
            frm = hi if sgn[k] > 0 else lo
            to = hi if sgn[k + 1] > 0 else lo
            inner = range(a + 1, b)
            t_sw = (a + 1) * h + h * sum((v[i] - to) / (frm - to) for i in inner)
            switches.append(float(t_sw))
            signs.append(int(sgn[k + 1]))
            k = b
        # the midpoint sign of a transition interval may flip back and forth; merge equal neighbours
        clean_s, clean_t = [signs[0]], []
        for sg, ts in zip(signs[1:], switches):
            if sg == clean_s[-1]:
                continue
            clean_s.append(sg)
            clean_t.append(ts)
        out.append({"signs": clean_s, "switches": clean_t,
                    "singular": bool(longest > MAX_TRANSITION), "longest_interior_run": int(longest)})
    return out


def structure_text(p, struct) -> str:
    return ", ".join(f"{c} " + "".join("+" if s > 0 else "-" for s in st["signs"])
                     for c, st in zip(p.controls, struct))


# ----------------------------------------------------------------------------- (c) refinement
class Shooter:
    """x(tf) and its exact derivatives for a bang-bang control given by switch times."""

    def __init__(self, p, struct):
        self.p = p
        self.n, self.m = p.n, p.m
        xs, us = p.x_syms, p.u_syms
        F = sp.Matrix(list(p.dynamics))
        self.f = sp.lambdify([xs, us], list(p.dynamics), "numpy")
        self.A = sp.lambdify([xs, us], F.jacobian(sp.Matrix(xs)).tolist(), "numpy")
        self.B = sp.lambdify([xs, us], F.jacobian(sp.Matrix(us)).tolist(), "numpy")
        self.signs = [st["signs"] for st in struct]
        self.nsw = [len(st["switches"]) for st in struct]
        self.fixed = [i for i, v in enumerate(p.final) if v is not None]
        self.xf = np.array([p.final[i] for i in self.fixed], float)
        self.x0 = np.array(p.initial, float)

    def u_of(self, arc_idx):
        u = np.empty(self.m)
        for j in range(self.m):
            lo, hi = self.p.bounds[j]
            u[j] = hi if self.signs[j][arc_idx[j]] > 0 else lo
        return u

    def split(self, z):
        out, k = [], 0
        for c in self.nsw:
            out.append(np.asarray(z[k:k + c]))
            k += c
        return out, float(z[-1])

    def _rhs(self, u):
        n = self.n

        def rhs(t, y):
            x = y[:n]
            Phi = y[n:].reshape(n, n)
            return np.concatenate([np.asarray(self.f(x, u), float),
                                   (np.asarray(self.A(x, u), float) @ Phi).ravel()])
        return rhs

    def run(self, z, dense=False):
        """Integrate; return x(tf), dx(tf)/dz (n x len(z)), and optionally the trajectory."""
        n = self.n
        sw, tf = self.split(z)
        events = sorted([(float(t), j) for j, ts in enumerate(sw) for t in ts])
        arc = [0] * self.m
        y = np.concatenate([self.x0, np.eye(n).ravel()])
        t = 0.0
        recs = []  # (switch index in z, Phi(t_s,0), f_before - f_after)
        zi = {}
        k = 0
        for j, c in enumerate(self.nsw):
            for r in range(c):
                zi[(j, r)] = k
                k += 1
        seen = [0] * self.m
        traj = []
        for ts, j in events + [(tf, -1)]:
            ts_c = min(max(ts, t), tf)
            u = self.u_of(arc)
            if ts_c > t:
                sol = solve_ivp(self._rhs(u), (t, ts_c), y, method="DOP853", rtol=RTOL, atol=ATOL,
                                dense_output=dense)
                y = sol.y[:, -1]
                if dense:
                    traj.append((t, ts_c, sol.sol, u.copy()))
                t = ts_c
            if j < 0:
                break
            x = y[:n]
            fb = np.asarray(self.f(x, u), float)
            arc[j] += 1
            fa = np.asarray(self.f(x, self.u_of(arc)), float)
            recs.append((zi[(j, seen[j])], y[n:].reshape(n, n).copy(), fb - fa))
            seen[j] += 1
        x_tf = y[:n]
        Phi_tf = y[n:].reshape(n, n)
        J = np.zeros((n, len(z)))
        for idx, Phi_s, df in recs:
            J[:, idx] = Phi_tf @ np.linalg.solve(Phi_s, df)
        J[:, -1] = np.asarray(self.f(x_tf, self.u_of(arc)), float)
        return x_tf, J, traj

    def residual(self, z):
        x, J, _ = self.run(z)
        return x[self.fixed] - self.xf, J[self.fixed]


def refine(p, struct, tf_col) -> dict:
    sh = Shooter(p, struct)
    z0 = np.array([t for st in struct for t in st["switches"]] + [tf_col])
    nz, ne = len(z0), len(sh.fixed)
    cache = {}

    def ev(z):
        key = z.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = sh.residual(z)
        return cache[key]

    # ordering: 0 < t_1 < t_2 < ... < tf within each control
    G = []
    k = 0
    for c in sh.nsw:
        for r in range(c):
            row = np.zeros(nz)
            if r == 0:
                row[k] = 1.0                      # t_1 >= 0
            else:
                row[k], row[k - 1] = 1.0, -1.0    # t_r - t_{r-1} >= 0
            G.append(row)
            k += 1
        if c:
            row = np.zeros(nz)
            row[-1], row[k - 1] = 1.0, -1.0       # tf - t_last >= 0
            G.append(row)
    G = np.array(G) if G else np.zeros((0, nz))
    if nz == ne:
        method = "Newton (square system)"
        r = least_squares(lambda z: ev(z)[0], z0, jac=lambda z: ev(z)[1], method="lm",
                          xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=200)
        z = r.x
    elif nz < ne:
        method = "least squares (more equations than unknowns)"
        r = least_squares(lambda z: ev(z)[0], z0, jac=lambda z: ev(z)[1], method="lm",
                          xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=200)
        z = r.x
    else:
        method = "SLSQP min tf s.t. F = 0, then Gauss-Newton polish at fixed tf"
        e = np.zeros(nz)
        e[-1] = 1.0
        cons = [{"type": "eq", "fun": lambda z: ev(z)[0], "jac": lambda z: ev(z)[1]}]
        if len(G):
            cons.append({"type": "ineq", "fun": lambda z: G @ z, "jac": lambda z: G})
        r = minimize(lambda z: z[-1], z0, jac=lambda z: e, constraints=cons, method="SLSQP",
                     options={"ftol": 1e-15, "maxiter": 500})
        z = r.x.copy()
        for _ in range(20):  # min-norm Newton on the switch times, tf fixed
            F, J = ev(z)
            if np.max(np.abs(F)) < 1e-13:
                break
            z[:-1] -= np.linalg.lstsq(J[:, :-1], F, rcond=None)[0]
    F, J = ev(z)
    e = np.zeros(nz)
    e[-1] = 1.0
    lam = np.linalg.lstsq(J.T, -e, rcond=None)[0]
    sw, tf = sh.split(z)
    return {"tf": float(tf), "miss": float(np.max(np.abs(F))),
            "lagrange_residual": float(np.linalg.norm(e + J.T @ lam)),
            "jacobian_min_sv": float(np.linalg.svd(J, compute_uv=False)[-1]),
            "pmp_sign_violation": pmp_check(sh, z, lam),
            "min_gap": float(np.min(G @ z)) if len(G) else None,
            "switches": {c: [float(t) for t in s] for c, s in zip(p.controls, sw)},
            "unknowns": nz, "equations": ne, "method": method}


def pmp_check(sh, z, lam, samples: int = 400) -> float:
    """Largest relative violation of u_j = argmin of p^T f along the refined control.

    p(t) = Phi(tf, t)^T nu with nu = lambda on the fixed final states, 0 on the
    free ones (so p(tf) is the transversality vector and H(tf) = 1 + p^T f = 0).
    The switching function sigma_j = p^T df/du_j must satisfy
    sigma_j (u_j - mid_j) <= 0; returned is max(sigma_j (u_j - mid_j), 0) / max|sigma|
    over ``samples`` times (0 means PMP-consistent).
    """
    n = sh.n
    _, _, traj = sh.run(z, dense=True)
    nu = np.zeros(n)
    nu[sh.fixed] = lam
    yf = traj[-1][2](traj[-1][1])
    Phi_tf = yf[n:].reshape(n, n)
    tf = float(z[-1])
    worst, smax = 0.0, 0.0
    for t in np.linspace(0.0, tf, samples + 2)[1:-1]:
        for a, b, sol, u in traj:
            if a <= t <= b:
                y = sol(t)
                break
        x, Phi_t = y[:n], y[n:].reshape(n, n)
        p = np.linalg.solve(Phi_t.T, Phi_tf.T @ nu)  # Phi(tf,t)^T nu = Phi_t^{-T} Phi_tf^T nu
        sigma = p @ np.asarray(sh.B(x, u), float)
        mid = np.array([(lo + hi) / 2 for lo, hi in sh.p.bounds])
        smax = max(smax, float(np.max(np.abs(sigma))))
        worst = max(worst, float(np.max(sigma * np.sign(u - mid))))
    return max(worst, 0.0) / smax if smax else 0.0


# ----------------------------------------------------------------------------- driver
def reference(path: str, N: int = 200, u_guess=None, refine_final: dict | None = None) -> dict:
    t0 = time.perf_counter()
    p = load_problem(path)
    col = collocation(p, N, u_guess=u_guess)
    struct = bang_bang_structure(col["u"], col["tf"], p.bounds)
    res = {"problem": p.name, "collocation_tf": col["tf"], "ipopt": col["status"],
           "iterations": col["iterations"], "N": N, "u_guess": list(u_guess) if u_guess is not None else None,
           "structure": structure_text(p, struct),
           "collocation_switches": {c: st["switches"] for c, st in zip(p.controls, struct)}}
    singular = [c for c, st in zip(p.controls, struct) if st["singular"]]
    if singular:
        res["singular"] = {c: st["longest_interior_run"] for c, st in zip(p.controls, struct) if st["singular"]}
        res["note"] = "interior (singular) stretch in " + ", ".join(singular) + ": only the collocation tf"
    else:
        ref = refine(p, struct, col["tf"])
        res.update({"refined_tf": ref.pop("tf"), **ref})
        if refine_final:
            unknown = set(refine_final) - set(p.states)
            if unknown:
                raise SystemExit(f"--refine-final: not states: {sorted(unknown)}")
            final = tuple(float(refine_final[s]) if s in refine_final else None for s in p.states)
            alt = refine(dataclasses.replace(p, final=final), struct, col["tf"])
            alt["final"] = {s: v for s, v in zip(p.states, final) if v is not None}
            res["regular_final"] = alt
    res["seconds"] = round(time.perf_counter() - t0, 2)
    return res


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problems", nargs="*", default=list(DEFAULTS))
    ap.add_argument("--N", type=int, default=200)
    ap.add_argument("--u-guess", default=None, help="constant control guess, comma separated")
    ap.add_argument("--refine-final", default=None, help="name=value,... final conditions for a second step (c)")
    a = ap.parse_args()
    for path in a.problems:
        d = DEFAULTS.get(path, {})
        ug = [float(v) for v in a.u_guess.split(",")] if a.u_guess else d.get("u_guess")
        rf = (dict((k.strip(), float(v)) for k, v in (kv.split("=") for kv in a.refine_final.split(",")))
              if a.refine_final else d.get("refine_final"))
        print(json.dumps(reference(path, a.N, ug, rf)), flush=True)
