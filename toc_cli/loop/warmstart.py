"""Initial guess: the three-step Riccati method on the linear model (eqs 12–16).

For Ẋ = ĀX + B̄u (eq. 12) and the energy cost, the costate is sought as
P = Y X − Z (eq. 13) with

    Ẏ = −YĀ − ĀᵀY + Y S Y,   Ż = (Y S − Āᵀ) Z,   S = B̄R⁻¹B̄ᵀ     (eq. 14)
    Y(tf) = I,  Z(tf) = X_f                                        (eq. 15)

integrated backward, then  Ẋ = (Ā − S Y) X + S Z  forward from X₀ (eq. 16)
and P = Y X − Z.  The controls are unbounded: u = −R⁻¹B̄ᵀP.

Eq. 14 is the Riccati equation of H = ½uᵀRu + pᵀf, so P(tf) = X(tf) − X_f,
i.e. a unit terminal weight.  The BVP uses H = uᵀRu + pᵀf (eq. 11), whose
costate is twice eq. 13's P; :func:`three_step` returns the BVP costate
``p = 2P``.  States that are free at tf get Y_ii(tf) = 0 and Z_i(tf) = 0,
so that P_i(tf) = 0 there.

:func:`minimum_energy` gives the same solution in closed form (:func:`linear_hamiltonian`,
two matrix exponentials) where that is accurate, which it checks, and by the Riccati sweep
elsewhere: the sweep takes 10–100 ms of Python right-hand sides, the closed form about 1 ms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.ivp import solve_ivp


@dataclass(frozen=True)
class WarmStart:
    """The linear minimum-energy solution on a time grid.

    Attributes
    ----------
    t : ndarray, shape (N,)
    x : ndarray, shape (n, N)
    p : ndarray, shape (n, N)
        Costate in the BVP's scaling (eq. 11): p = 2P with P of eq. 13.
    u : ndarray, shape (m, N)
        Unbounded controls.
    tf : float
    source : str
        ``linear`` (eqs 13–16 at solver.tf0) or ``direct`` (the direct candidate's
        solution stretched to its own tf0, toc_cli.loop.prepare.direct_warm_start).
    """

    t: np.ndarray
    x: np.ndarray
    p: np.ndarray
    u: np.ndarray
    tf: float
    source: str = "linear"

    def bound_ratio(self, lo, hi) -> np.ndarray:
        """Per control, max over t of u/hi or u/lo (>1 means the bound is exceeded)."""
        lo = np.asarray(lo)[:, None]
        hi = np.asarray(hi)[:, None]
        ratio = np.where(self.u >= 0, self.u / np.where(hi > 0, hi, np.inf),
                         self.u / np.where(lo < 0, lo, -np.inf))
        return np.max(np.abs(ratio), axis=1)


#: Points of the warm start's output grid on [0, tf0].
WARM_POINTS = 401
#: Absolute integration tolerance of the Riccati sweeps, as a fraction of the relative one.
ATOL_RATIO = 1e-2


def _linear_data(model, R, ends, fixed):
    """A, B, R⁻¹, S = B̄R⁻¹B̄ᵀ, the fixed-state mask, x₀ and X_f with 0 on the free states
    (eqs 14–15), as float arrays."""
    (A, B), (x0, xf) = model, ends
    A, B = np.asarray(A, float), np.asarray(B, float)
    Rinv = np.diag(1.0 / np.asarray(R, float))
    fixed = np.ones(A.shape[0], bool) if fixed is None else np.asarray(fixed, bool)
    xf = np.where(fixed, np.nan_to_num(np.asarray(xf, float)), 0.0)
    return A, B, Rinv, B @ Rinv @ B.T, fixed, np.asarray(x0, float), xf


def three_step(model, R, ends, tf, fixed=None, rtol=1e-8) -> WarmStart:
    """Minimum-energy solution of the linear model by eqs 13–16.

    Parameters
    ----------
    model : (A, B), arrays of shapes (n, n) and (n, m)
    R : array, shape (m,)
        Diagonal of R.
    ends : (x0, xf), arrays of shape (n,)
        The start and the target; entries of free states in xf are ignored.
    tf : float
    fixed : sequence of bool, optional
        Which states are fixed at tf (default: all).
    rtol : float
        Integration tolerance (atol = ``ATOL_RATIO`` × rtol); the output has
        ``WARM_POINTS`` points.
    """
    A, B, Rinv, S, fixed, x0, Zf = _linear_data(model, R, ends, fixed)
    atol, num, n = rtol * ATOL_RATIO, WARM_POINTS, A.shape[0]
    Yf = np.diag(fixed.astype(float))

    def riccati(t, w):  # eq. 14
        Y = w[: n * n].reshape(n, n)
        Z = w[n * n:]
        dY = -Y @ A - A.T @ Y + Y @ S @ Y
        dZ = (Y @ S - A.T) @ Z
        return np.concatenate([dY.ravel(), dZ])

    back = solve_ivp(riccati, (tf, 0.0), np.concatenate([Yf.ravel(), Zf]), method="DOP853",
                     rtol=rtol, atol=atol, dense_output=True)
    if not back.success:
        try:
            return linear_hamiltonian((A, B), R, ends, tf, fixed=fixed)
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise RuntimeError(f"Riccati integration failed ({back.message}), and so did the "
                               f"Hamiltonian solution ({exc})") from None

    def YZ(t):
        w = back.sol(t)
        return w[: n * n].reshape(n, n), w[n * n:]

    def closed_loop(t, X):  # eq. 16
        Y, Z = YZ(t)
        return (A - S @ Y) @ X + S @ Z

    t = np.linspace(0.0, tf, num)
    fwd = solve_ivp(closed_loop, (0.0, tf), np.asarray(x0, float), method="DOP853", t_eval=t,
                    rtol=rtol, atol=atol)
    if not fwd.success:
        raise RuntimeError(f"state integration failed: {fwd.message}")
    X = fwd.y
    W = back.sol(t)                                       # Y and Z on the grid at once
    Yg = W[: n * n].reshape(n, n, -1)
    P = np.einsum("ijk,jk->ik", Yg, X) - W[n * n:]
    u = -Rinv @ B.T @ P
    return WarmStart(t=t, x=X, p=2.0 * P, u=u, tf=float(tf))


def minimum_energy(model, R, ends, tf, fixed=None, rtol=1e-8) -> WarmStart:
    """The minimum-energy solution of eqs 13–16: :func:`linear_hamiltonian` where its
    terminal condition P(tf) = F (X(tf) − X_f) holds to ``rtol`` of the solution's scale
    (:func:`terminal_residual`: the step-by-step propagation keeps the accuracy of its
    exponentials), else the Riccati sweep of :func:`three_step`, whose tolerance is the
    same ``rtol``.  The closed form loses that accuracy where the Gramian is ill
    conditioned (chains of more than about six integrators over tf = 30), the sweep
    where the Riccati solution spans many orders of magnitude."""
    try:
        # an unstable model over a long tf overflows the exponentials: the residual test
        # (not finite) then sends the solution to the sweep
        with np.errstate(over="ignore", invalid="ignore"):
            ws = linear_hamiltonian(model, R, ends, tf, fixed=fixed)
            res = terminal_residual(ws, model, R, ends, fixed)
    except (ValueError, np.linalg.LinAlgError):
        ws = None
    if ws is not None and res <= rtol:
        return ws
    return three_step(model, R, ends, tf, fixed=fixed, rtol=rtol)


def terminal_residual(ws: WarmStart, model, R, ends, fixed=None) -> float:
    """max |P(tf) − F (X(tf) − X_f)| (eq. 15 with F = diag(fixed)) relative to the largest
    |X| or |P| of the solution ``ws`` (P = p/2): how far it is from satisfying its own
    terminal condition."""
    _, _, _, _, fx, _, xf = _linear_data(model, R, ends, fixed)
    X, P = ws.x, 0.5 * ws.p
    miss = np.max(np.abs(P[:, -1] - np.where(fx, X[:, -1] - xf, 0.0)))
    scale = max(float(np.max(np.abs(X))), float(np.max(np.abs(P))), np.finfo(float).tiny)
    return float(miss / scale)


def linear_hamiltonian(model, R, ends, tf, fixed=None) -> WarmStart:
    """The same minimum-energy solution as :func:`three_step`, from the linear Hamiltonian
    system instead of the Riccati equation (:func:`minimum_energy`; also where integrating
    eq. 14 fails).

    With S = B̄R⁻¹B̄ᵀ the optimality system of eqs 13–16 is linear,

        Ẋ = ĀX − S P,   Ṗ = −ĀᵀP,   P(tf) = F (X(tf) − X_f),   F = diag(fixed),

    so P(t) = e^{Āᵀ(tf−t)} P(tf), X(tf) = e^{Ā tf}X₀ − G P(tf) with the controllability
    Gramian G = ∫₀^tf e^{Ās} S e^{Āᵀs} ds (Van Loan's block exponential), and

        (I + F G) P(tf) = F (e^{Ā tf} X₀ − X_f).

    [X; P] on the grid then follows from the exponential of the Hamiltonian matrix
    [[Ā, −S], [0, −Āᵀ]] over one grid step, applied step by step.
    """
    from scipy.linalg import expm

    A, B, Rinv, S, fixed, x0, xf = _linear_data(model, R, ends, fixed)
    n = A.shape[0]
    F = np.diag(fixed.astype(float))
    # Van Loan: expm([[-A, S], [0, A^T]] tf) = [[., e^{-A tf} G], [0, e^{A^T tf}]]
    V = expm(np.block([[-A, S], [np.zeros((n, n)), A.T]]) * tf)
    eAt = V[n:, n:].T
    G = eAt @ V[:n, n:]
    Pf = np.linalg.solve(np.eye(n) + F @ G, F @ (eAt @ x0 - xf))
    t = np.linspace(0.0, tf, WARM_POINTS)
    Hm = np.block([[A, -S], [np.zeros((n, n)), -A.T]])
    step = expm(Hm * (t[1] - t[0]))
    z = np.concatenate([x0, expm(A.T * tf) @ Pf])
    Z = np.empty((2 * n, t.size))
    for k in range(t.size):
        Z[:, k] = z
        z = step @ z
    X, P = Z[:n], Z[n:]
    if not (np.isfinite(X).all() and np.isfinite(P).all()):
        raise ValueError("the Hamiltonian solution is not finite")
    u = -Rinv @ B.T @ P
    return WarmStart(t=t, x=X, p=2.0 * P, u=u, tf=float(tf))
