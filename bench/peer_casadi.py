"""Benchmark peer: direct collocation with IPOPT (CasADi) on a toc problem file.

Legendre collocation of degree 3 on N intervals, piecewise-constant control,
free final time, minimize tf, from the straight line (as a CasADi user would
write it; IPOPT tol 1e-10); where IPOPT fails from it (the harmonic oscillator:
Infeasible_Problem_Detected), from the rollout of constant mid-range controls, the
guess a user tries next, with the failed attempt's time reported apart.

Two steps, so that the timed process is what a CasADi user's script is:

- ``python bench/peer_casadi.py --export PROBLEM.yaml OUT`` (not timed) reads the file
  with toc's whitelist parser and writes ``OUT.json`` (bounds, boundary values, tf0)
  and ``OUT.casadi``, the dynamics f(x, u) as a serialized CasADi Function (sign()
  smoothed as eq. 32 with toc's v⁺, the model toc's loop uses).  A user writes f by
  hand in CasADi; nothing of toc's solvers is used.
- ``python bench/peer_casadi.py OUT [N]`` (timed) imports casadi and numpy only (and
  toc's Legendre coefficients, toc_cli.candidates.collocation, which imports nothing else),
  transcribes, solves, and prints one JSON line: tf, status, seconds, iterations.

``transcribe``, ``straight_line`` and ``export`` serve bench/reference_direct.py too.
"""

from __future__ import annotations

import json
import sys
import time

T_START = time.perf_counter()

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402

from toc_cli.candidates.collocation import collocation_basis  # noqa: E402  (numpy and casadi only)


def export(problem, dyn=None) -> tuple[dict, "ca.Function"]:
    """(the problem's numbers, f(x, u) as a CasADi Function) of a parsed toc Problem;
    ``dyn``: other sympy dynamics (default: the problem's, sign() smoothed as eq. 32)."""
    from dataclasses import replace

    import sympy as sp

    from toc_cli.candidates.direct import dynamics_function

    p = problem
    smoothed = dyn is None and p.uses_sign
    if dyn is None:
        dyn = list(p.dynamics)
        if smoothed:
            # IPOPT needs smooth dynamics: the same eq. 32 model toc's loop uses
            from toc_cli.loop.prepare import sign_vplus, warm_start

            vp = sign_vplus(p, warm_start(p)[0])
            dyn = [e.replace(sp.sign, lambda a: 2 / sp.pi * sp.atan(p.sign_k * vp[a] * a)) for e in dyn]
    f = dynamics_function(replace(p, dynamics=tuple(dyn)), {})
    meta = {"problem": p.name, "n": p.n, "m": p.m, "initial": [float(v) for v in p.initial],
            "final": [None if v is None else float(v) for v in p.final],
            "bounds": [[float(lo), float(hi)] for lo, hi in p.bounds], "tf0": float(p.solver.tf0),
            "model": "eq. 32 smoothed" if smoothed else "original",
            "path_scales": [c.scale for c in p.path_constraints],
            "final_equality": [c.equality for c in p.final_constraints]}
    return meta, f


def constraint_functions(p):
    """g(x, u) of the path constraints and ψ(x, u) of the terminal ones as CasADi Functions
    (None where there are none): a CasADi user writes them by hand like f."""
    from toc_cli.candidates.direct import constraint_function

    return (constraint_function(p, "path") if p.path_constraints else None,
            constraint_function(p, "final") if p.final_constraints else None)


def transcribe(meta: dict, f: "ca.Function", N: int, degree: int, g=None, psi=None):
    """The NLP of the time-optimal problem: Legendre collocation of f(x, u) on N
    intervals, piecewise-constant controls in their bounds, free T, minimize T; the path
    constraints g ≤ 0 at the mesh points (as peers impose them) and the terminal ones at
    tf.  Returns (opti, T, X, U, Xc, tau)."""
    tau, C, D = collocation_basis(degree)
    n, m = meta["n"], meta["m"]
    opti = ca.Opti()
    T = opti.variable()
    opti.subject_to(T >= 1e-3)
    Xk = opti.variable(n, N + 1)
    Uk = opti.variable(m, N)
    Xc = [opti.variable(n, degree) for _ in range(N)]
    h = T / N
    opti.subject_to(Xk[:, 0] == np.array(meta["initial"], float))
    for k in range(N):
        xs = [Xk[:, k]] + [Xc[k][:, j] for j in range(degree)]
        for j in range(1, degree + 1):
            opti.subject_to(sum(C[r, j] * xs[r] for r in range(degree + 1)) == h * f(xs[j], Uk[:, k]))
        opti.subject_to(Xk[:, k + 1] == sum(D[r] * xs[r] for r in range(degree + 1)))
    for i, (lo, hi) in enumerate(meta["bounds"]):
        opti.subject_to(opti.bounded(lo, Uk[i, :], hi))
    for i, v in enumerate(meta["final"]):
        if v is not None:
            opti.subject_to(Xk[i, N] == v)
    if g is not None:
        for k in range(N):
            opti.subject_to(g(Xk[:, k], Uk[:, k]) <= 0)
        opti.subject_to(g(Xk[:, N], Uk[:, N - 1]) <= 0)
    if psi is not None:
        val = psi(Xk[:, N], Uk[:, N - 1])
        for j, eq in enumerate(meta.get("final_equality", [])):
            opti.subject_to(val[j] == 0 if eq else val[j] <= 0)
    opti.minimize(T)
    return opti, T, Xk, Uk, Xc, tau


def straight_line(opti, meta: dict, T, Xk, Uk, Xc, tau, u_guess=None):
    """The guess a CasADi user writes: x0 → target in a straight line (free final
    states stay at x0) over tf0, constant controls (0 unless given)."""
    N = Uk.shape[1]
    x0 = np.array(meta["initial"], float)
    xf = np.array([v if v is not None else x0[i] for i, v in enumerate(meta["final"])], float)
    s = np.linspace(0.0, 1.0, N + 1)
    opti.set_initial(T, meta["tf0"])
    opti.set_initial(Xk, x0[:, None] + np.outer(xf - x0, s))
    for k in range(N):
        opti.set_initial(Xc[k], x0[:, None] + np.outer(xf - x0, s[k] + np.asarray(tau[1:]) / N))
    ug = np.zeros(meta["m"]) if u_guess is None else np.asarray(u_guess, float)
    opti.set_initial(Uk, np.repeat(ug[:, None], N, axis=1))


def rollout(opti, meta: dict, f: "ca.Function", T, Xk, Uk, Xc, tau, substeps: int = 20):
    """The guess a CasADi user tries next when the straight line fails: the states the
    dynamics give under constant mid-range controls over tf0 (RK4, ``substeps`` per
    collocation interval, at the interval ends; the collocation points interpolate)."""
    N = Uk.shape[1]
    u = np.array([(lo + hi) / 2 for lo, hi in meta["bounds"]], float)
    T0 = meta["tf0"]
    h = T0 / (N * substeps)
    x, uu = ca.SX.sym("x", meta["n"]), ca.SX.sym("u", meta["m"])
    k1 = f(x, uu)
    k2 = f(x + h / 2 * k1, uu)
    k3 = f(x + h / 2 * k2, uu)
    k4 = f(x + h * k3, uu)
    step = ca.Function("step", [x, uu], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    xs = np.array(step.mapaccum(N * substeps)(np.array(meta["initial"], float), np.repeat(u[:, None], N * substeps,
                                                                                        axis=1)))
    X = np.hstack([np.array(meta["initial"], float)[:, None], xs[:, substeps - 1::substeps]])
    opti.set_initial(T, T0)
    opti.set_initial(Xk, X)
    for k in range(N):
        w = np.asarray(tau[1:])
        opti.set_initial(Xc[k], X[:, [k]] * (1 - w) + X[:, [k + 1]] * w)
    opti.set_initial(Uk, np.repeat(u[:, None], N, axis=1))


def solve(base: str, N: int = 400, degree: int = 3) -> dict:
    meta = json.loads(open(base + ".json").read())
    f = ca.Function.load(base + ".casadi")
    g = ca.Function.load(base + ".g.casadi") if meta.get("path_scales") else None
    psi = ca.Function.load(base + ".psi.casadi") if meta.get("final_equality") else None
    failed_seconds, status, guess = 0.0, "ok", "straight line"
    for guess in ("straight line", "rollout"):
        t0 = time.perf_counter()
        opti, T, Xk, Uk, Xc, tau = transcribe(meta, f, N, degree, g, psi)
        if guess == "straight line":
            straight_line(opti, meta, T, Xk, Uk, Xc, tau)
        else:
            rollout(opti, meta, f, T, Xk, Uk, Xc, tau)
        opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "max_iter": 3000,
                                                     "tol": 1e-10, "max_cpu_time": 300.0})
        status = "ok"
        try:
            sol = opti.solve()
            tf = float(sol.value(T))
            iters = int(sol.stats()["iter_count"])
            between = _between(meta, g, sol, Xk, Uk, Xc, tau) if g is not None else None
            break
        except RuntimeError as exc:
            status = f"failed: {str(exc).splitlines()[-1][:80]}"
            tf = float(opti.debug.value(T))
            iters = -1
            failed_seconds += time.perf_counter() - t0
    # failed_seconds: what a user who knows the working guess does not pay (bench/run.py
    # subtracts it from the peer's wall time)
    out = {"problem": meta["problem"], "tf": tf, "status": status, "iterations": iters, "N": N,
           "degree": degree, "model": meta["model"], "guess": guess,
           "failed_seconds": failed_seconds if status == "ok" else 0.0}
    if g is not None and status == "ok":
        out["max_violation"] = between
    return out


def _between(meta: dict, g, sol, Xk, Uk, Xc, tau, points: int = 20) -> float:
    """The largest g/scale on the peer's own collocation polynomials between its mesh
    points (``points`` per interval): what a user of its answer meets."""
    X, U = np.asarray(sol.value(Xk)).reshape(meta["n"], -1), np.asarray(sol.value(Uk)).reshape(meta["m"], -1)
    scales = np.asarray(meta["path_scales"], float)
    s = np.linspace(0.0, 1.0, points + 1)[1:-1]
    taus = np.asarray(tau, float)
    basis = np.array([np.prod([(s - taus[q]) / (taus[r] - taus[q]) for q in range(taus.size) if q != r], axis=0)
                      for r in range(taus.size)])                 # Lagrange basis on [0, tau_1..tau_d]
    worst = -np.inf
    for k in range(U.shape[1]):
        pts = np.hstack([X[:, [k]], np.asarray(sol.value(Xc[k])).reshape(meta["n"], -1)])
        xs = pts @ basis
        vals = np.asarray(g(xs, np.repeat(U[:, [k]], xs.shape[1], axis=1))).reshape(scales.size, -1)
        worst = max(worst, float(np.max(vals / scales[:, None])))
    return max(worst, 0.0)


def _export_files(path: str, base: str) -> None:
    from toc_cli.model.problem import load_problem

    p = load_problem(path)
    if p.polar:             # the user's own formulation: u_a, u_b with the norm as a constraint
        p = load_problem(path, [f"bounds.{c}=[{-r!r}, {r!r}]" for a, b, _, _, r in p.polar for c in (a, b)])
    meta, f = export(p)
    f.save(base + ".casadi")
    g, psi = constraint_functions(p)
    if g is not None:
        g.save(base + ".g.casadi")
    if psi is not None:
        psi.save(base + ".psi.casadi")
    with open(base + ".json", "w") as fh:
        json.dump(meta, fh)


if __name__ == "__main__":
    if sys.argv[1] == "--export":
        _export_files(sys.argv[2], sys.argv[3])
    else:
        res = solve(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 400)
        res["seconds"] = time.perf_counter() - T_START
        print(json.dumps(res))
