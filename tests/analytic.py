"""Closed-form references used by the tests (independent of toc's solver)."""

from __future__ import annotations

import numpy as np
from scipy.optimize import fsolve


def harmonic_oscillator_optimum(x0=(-5.0, 5.0), max_arcs=8):
    """Exact minimum time of x1' = x2, x2' = -x1 + u, |u| <= 1, to the origin.

    With u = s the flow is a clockwise rotation of z = (x1 - s) + i x2 about
    (s, 0): z(t) = z(0) e^{-it}.  The costate p2 is a sinusoid of period 2π,
    so interior arcs last exactly π (the switching curve of unit semicircles).
    Unknowns: the first and last arc lengths in (0, π], for each first sign
    and number of interior arcs; the root equations use the exact flow.
    Returns (tf, switch_times, first_sign).
    """
    z0 = complex(*x0)

    def flow(z, s, tau):
        return (z - s) * np.exp(-1j * tau) + s

    best = None
    for s1 in (1.0, -1.0):
        for k in range(max_arcs):
            def F(v, s1=s1, k=k):
                z, s = flow(z0, s1, v[0]), s1
                for _ in range(k):
                    s = -s
                    z = flow(z, s, np.pi)
                z = flow(z, -s, v[1])
                return [z.real, z.imag]

            for g1 in np.linspace(0.2, 3.0, 5):
                for g2 in np.linspace(0.2, 3.0, 5):
                    v, _, ier, _ = fsolve(F, [g1, g2], full_output=True, xtol=1e-14)
                    if ier != 1 or np.max(np.abs(F(v))) > 1e-12:
                        continue
                    if not (0 < v[0] <= np.pi + 1e-12 and 0 < v[1] <= np.pi + 1e-12):
                        continue
                    tf = v[0] + k * np.pi + v[1]
                    if best is None or tf < best[0] - 1e-12:
                        switches = [v[0] + j * np.pi for j in range(k + 1)]
                        best = (tf, switches, s1)
    return best


def double_integrator_soft_lq(x0, xf, tf, r, t):
    """Closed form of eqs 13–16 for x1' = x2, x2' = u with Y(tf) = I, Z(tf) = xf.

    That is min ½∫ r u² dt + ½|x(tf) − xf|² (eq. 14 is written for H = ½uᵀRu):
    P1 = a, P2 = a (tf − t) + b, u = −P2 / r, with a = x1(tf) − xf1 and
    b = x2(tf) − xf2 solved from the polynomial state.  Returns x (2, N),
    P (2, N), u (N,).
    """
    x10, x20 = x0

    def states(a, b, t):
        x2 = x20 - (a * (tf * t - t**2 / 2) + b * t) / r
        x1 = x10 + x20 * t - (a * (tf * t**2 / 2 - t**3 / 6) + b * t**2 / 2) / r
        return x1, x2

    # a = x1(tf) - xf1, b = x2(tf) - xf2 is linear in (a, b).
    M = np.zeros((2, 2))
    c0 = np.array(states(0.0, 0.0, tf))
    M[:, 0] = np.array(states(1.0, 0.0, tf)) - c0
    M[:, 1] = np.array(states(0.0, 1.0, tf)) - c0
    a, b = np.linalg.solve(np.eye(2) - M, c0 - np.asarray(xf))
    x1, x2 = states(a, b, t)
    P = np.vstack([np.full_like(t, a), a * (tf - t) + b])
    return np.vstack([x1, x2]), P, -P[1] / r
