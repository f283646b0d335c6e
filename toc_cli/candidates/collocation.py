"""Legendre collocation coefficients (numpy and casadi only: the benchmark peer imports
this without sympy)."""

from __future__ import annotations

import numpy as np


def collocation_basis(degree: int):
    """τ (degree + 1 points, τ0 = 0), C[r, j] = dℓ_r/dτ(τ_j), D[r] = ℓ_r(1): Legendre collocation."""
    import casadi as ca

    tau = [0.0] + list(ca.collocation_points(degree, "legendre"))
    C = np.zeros((degree + 1, degree + 1))
    D = np.zeros(degree + 1)
    for j in range(degree + 1):
        poly = np.poly1d([1.0])
        for r in range(degree + 1):
            if r != j:
                poly *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        D[j] = poly(1.0)
        dp = np.polyder(poly)
        for r in range(degree + 1):
            C[j, r] = dp(tau[r])
    return np.array(tau), C, D
