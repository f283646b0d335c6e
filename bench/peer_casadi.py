"""Benchmark peer: direct collocation with IPOPT (CasADi) on a toc problem file.

Legendre collocation of degree 3 on N intervals, piecewise-constant control,
free final time, minimize tf, from the straight line (as a CasADi user would
write it; IPOPT tol 1e-10); where IPOPT fails from it (the harmonic oscillator:
Infeasible_Problem_Detected), from the rollout of constant mid-range controls, the
guess a user tries next, with the failed attempt's time reported apart.  The dynamics come from toc's own whitelist
parser (sympy), turned into a CasADi Function (toc_cli.direct.dynamics_function);
nothing of toc's solvers is used.  Prints one JSON line: tf, status, seconds,
iterations.  ``transcribe`` and ``straight_line`` serve bench/reference_direct.py too.

Usage: python bench/peer_casadi.py PROBLEM.yaml [N]
"""

from __future__ import annotations

import json
import sys
import time

T_START = time.perf_counter()

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402
import sympy as sp  # noqa: E402

from dataclasses import replace  # noqa: E402

from toc_cli.direct import collocation_basis, dynamics_function  # noqa: E402  (the basis and CasADi's f)
from toc_cli.problem import load_problem  # noqa: E402

def transcribe(p, dyn, N: int, degree: int):
    """The NLP of the time-optimal problem: Legendre collocation of ``dyn`` (sympy
    expressions of p's states and controls) on N intervals, piecewise-constant
    controls in their bounds, free T, minimize T.  Returns (opti, T, X, U, Xc, tau)."""
    f = dynamics_function(replace(p, dynamics=tuple(dyn)), {})
    tau, C, D = collocation_basis(degree)
    n, m = p.n, p.m
    opti = ca.Opti()
    T = opti.variable()
    opti.subject_to(T >= 1e-3)
    Xk = opti.variable(n, N + 1)
    Uk = opti.variable(m, N)
    Xc = [opti.variable(n, degree) for _ in range(N)]
    h = T / N
    opti.subject_to(Xk[:, 0] == np.array(p.initial, float))
    for k in range(N):
        xs = [Xk[:, k]] + [Xc[k][:, j] for j in range(degree)]
        for j in range(1, degree + 1):
            opti.subject_to(sum(C[r, j] * xs[r] for r in range(degree + 1)) == h * f(xs[j], Uk[:, k]))
        opti.subject_to(Xk[:, k + 1] == sum(D[r] * xs[r] for r in range(degree + 1)))
        for i, (lo, hi) in enumerate(p.bounds):
            opti.subject_to(opti.bounded(lo, Uk[i, k], hi))
    for i, v in enumerate(p.final):
        if v is not None:
            opti.subject_to(Xk[i, N] == v)
    opti.minimize(T)
    return opti, T, Xk, Uk, Xc, tau


def straight_line(opti, p, T, Xk, Uk, Xc, tau, u_guess=None):
    """The guess a CasADi user writes: x0 → target in a straight line (free final
    states stay at x0) over solver.tf0, constant controls (0 unless given)."""
    N = Uk.shape[1]
    x0 = np.array(p.initial, float)
    xf = np.array([v if v is not None else x0[i] for i, v in enumerate(p.final)], float)
    s = np.linspace(0.0, 1.0, N + 1)
    opti.set_initial(T, p.solver.tf0)
    opti.set_initial(Xk, x0[:, None] + np.outer(xf - x0, s))
    for k in range(N):
        opti.set_initial(Xc[k], x0[:, None] + np.outer(xf - x0, s[k] + np.asarray(tau[1:]) / N))
    ug = np.zeros(p.m) if u_guess is None else np.asarray(u_guess, float)
    opti.set_initial(Uk, np.repeat(ug[:, None], N, axis=1))


def rollout(opti, p, T, Xk, Uk, Xc, tau, dyn):
    """The guess a CasADi user tries next when the straight line fails: the states the
    dynamics give under constant mid-range controls over solver.tf0."""
    from scipy.integrate import solve_ivp

    N = Uk.shape[1]
    u = np.array([(lo + hi) / 2 for lo, hi in p.bounds], float)
    f = sp.lambdify([*p.x_syms, *p.u_syms], list(dyn), modules="numpy")
    T0 = p.solver.tf0
    sol = solve_ivp(lambda t, x: np.array(f(*x, *u), float), (0.0, T0), np.array(p.initial, float),
                    dense_output=True, rtol=1e-8)
    s = np.linspace(0.0, 1.0, N + 1)
    opti.set_initial(T, T0)
    opti.set_initial(Xk, sol.sol(s * T0))
    for k in range(N):
        opti.set_initial(Xc[k], sol.sol((s[k] + np.asarray(tau[1:]) / N) * T0))
    opti.set_initial(Uk, np.repeat(u[:, None], N, axis=1))


def solve(path: str, N: int = 400, degree: int = 3) -> dict:
    p = load_problem(path)
    dyn = list(p.dynamics)
    smoothed = p.uses_sign
    if smoothed:
        # IPOPT needs smooth dynamics: the same eq. 32 model toc's loop uses
        from toc_cli.prepare import sign_vplus, warm_start as _ws
        vp = sign_vplus(p, _ws(p)[0])
        dyn = [e.replace(sp.sign, lambda a: 2 / sp.pi * sp.atan(p.sign_k * vp[a] * a)) for e in dyn]
    failed_seconds, guess = 0.0, "straight line"
    for guess in ("straight line", "rollout"):
        t0 = time.perf_counter()
        opti, T, Xk, Uk, Xc, tau = transcribe(p, dyn, N, degree)
        if guess == "straight line":
            straight_line(opti, p, T, Xk, Uk, Xc, tau)
        else:
            rollout(opti, p, T, Xk, Uk, Xc, tau, dyn)
        opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "max_iter": 3000,
                                                     "tol": 1e-10, "max_cpu_time": 300.0})
        status = "ok"
        try:
            sol = opti.solve()
            tf = float(sol.value(T))
            iters = int(sol.stats()["iter_count"])
            break
        except RuntimeError as exc:
            status = f"failed: {str(exc).splitlines()[-1][:80]}"
            tf = float(opti.debug.value(T))
            iters = -1
            failed_seconds += time.perf_counter() - t0
    # failed_seconds: what a user who knows the working guess does not pay (bench/run.py
    # subtracts it from the peer's wall time)
    return {"problem": p.name, "tf": tf, "status": status, "iterations": iters, "N": N, "degree": degree,
            "model": "eq. 32 smoothed" if smoothed else "original", "guess": guess,
            "failed_seconds": failed_seconds if status == "ok" else 0.0}


if __name__ == "__main__":
    res = solve(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 400)
    res["seconds"] = time.perf_counter() - T_START
    print(json.dumps(res))
