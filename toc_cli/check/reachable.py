"""A proof that no admissible control reaches the target, in any time.

For linear time-invariant dynamics ẋ = A x + B u + c (toc_cli.model.linear) each
real left eigenvector η of A (ηᵀA = λ ηᵀ) gives a scalar mode y = ηᵀx with

    ẏ = λ y + w,   w = ηᵀ(B u + c) ∈ [w⁻, w⁺]

over the control box (Kalman's modal decomposition; Sontag 1998, §3.3).  Its
reachable values from y0 in any time are bounded, whatever the other modes do:

* λ < 0 (a stable mode): y stays in [min(y0, w⁻/−λ), max(y0, w⁺/−λ)];
* λ > 0 (unstable): where λ y0 + w⁻ > 0, ẏ > 0 for ever and y never falls
  below y0 (likewise above y0 where λ y0 + w⁺ < 0): the start is outside
  the mode's null-controllable interval;
* λ = 0: where w⁻ ≥ 0, y never falls (where w⁺ ≤ 0, it never rises); a λ
  at round-off counts in the rate between y0 and the target.

A complex pair λ = a ± ib with left eigenvector v gives z = vᵀx, ż = λ z + vᵀ(B u + c),
so d|z|/dt ≤ a|z| + ρ and ≥ a|z| − ρ with ρ = max |vᵀ(B u + c)| over the box: for
a < 0, |z| ≤ max(|z0|, ρ/−a); for a > 0 and |z0| > ρ/a, |z| only grows.

For nonlinear dynamics affine in u (without sign()), a state x_i whose rate depends on
x_i and the controls only, ẋ_i = a(x_i) + b(x_i)·u, has a barrier at a level c between
its initial and its target value where, on the side of the target,

    max over the box of ẋ_i at x_i = c = a(c) + Σ_j |b_j(c)|·(U⁺_j − U⁻_j)/2 < 0

(rising; the minimum > 0 falling): x_i never crosses c towards the target, whatever the
other states do (a comparison argument in one dimension; quadratic drag v' = u − k·v|v|
caps the speed at √(U⁺/k)).  The levels tried are ``BARRIER_POINTS`` between the two
values; each is a proof on its own, up to the round-off margin.

A target whose mode value is outside the mode's bound (by more than a round-off
margin) cannot be reached: no solve is started.  Modes that weigh a state the
target leaves free are skipped; constraints only shrink the reachable set, but
constrained problems are not read as linear here (toc_cli.model.linear).
"""

from __future__ import annotations

import numpy as np

from ..model.linear import linear_system
from ..model.problem import Problem

#: Relative margin a target must clear to be called unreachable (eigenvectors and
#: the bounds' sums are computed in floating point).
MARGIN = 1e-6
#: An eigenvalue (or a weight on a free state) below this times the scale of A (of η)
#: is taken as zero.
ZERO = 1e-10
#: Every proof's opening: the YAML key and the verdict.
_UNREACHABLE = "final: unreachable in any time: "


#: Levels tried as a barrier between a state's initial and target values.
BARRIER_POINTS = 256


def unreachable(problem: Problem) -> str:
    """Why no control within the bounds reaches the target from x0 in any time, or ''
    when neither a mode of linear time-invariant dynamics nor a one-state barrier of
    nonlinear ones proves it."""
    sys_ = linear_system(problem)
    if sys_ is None or problem.time_varying:
        return _barrier(problem)
    A, B, c = sys_.floats()
    lo = np.array([b[0] for b in problem.bounds], float)
    hi = np.array([b[1] for b in problem.bounds], float)
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return ""
    x0 = np.asarray(problem.initial, float)
    free = np.array([v is None for v in problem.final])
    xf = np.array([0.0 if v is None else v for v in problem.final], float)
    scale = max(float(np.max(np.abs(A))), 1e-300)
    lam, V = np.linalg.eig(A.T)
    for lk, v in zip(lam, V.T):
        v = v / np.max(np.abs(v))
        if np.any(np.abs(v[free]) > ZERO):
            continue
        if abs(lk.imag) <= ZERO * scale:
            why = _real_mode(float(lk.real), np.real(v), A, B, c, lo, hi, x0, xf, scale, problem.states)
        elif lk.imag > 0:
            why = _complex_mode(lk, v, B, c, lo, hi, x0, xf, scale)
        else:
            continue
        if why:
            return why
    return ""


def _real_mode(lam, eta, A, B, c, lo, hi, x0, xf, scale, names) -> str:
    eta = eta / np.max(np.abs(eta))
    # a real eigenvector of a real eigenvalue: check it (a defective A's may be inexact)
    if np.max(np.abs(eta @ A - lam * eta)) > 1e-8 * scale:
        return ""
    g = eta @ B
    w_lo = float(eta @ c + np.sum(np.minimum(g * lo, g * hi)))
    w_hi = float(eta @ c + np.sum(np.maximum(g * lo, g * hi)))
    y0, yf = float(eta @ x0), float(eta @ xf)
    tol = MARGIN * (abs(y0) + abs(yf) + (abs(w_lo) + abs(w_hi)) / max(abs(lam), scale * 1e-3) + 1e-12)
    mode = f"the mode {_name(eta, names)} of the linear dynamics (eigenvalue {lam:.6g})"
    if lam < -ZERO * scale:
        a, b = min(y0, w_lo / -lam), max(y0, w_hi / -lam)
        if yf < a - tol or yf > b + tol:
            return (f"{_UNREACHABLE}{mode} stays in [{a:.6g}, {b:.6g}] from the initial "
                    f"state under the bounds, and the target has {yf:.6g}")
        return ""
    if lam > ZERO * scale:
        if lam * y0 + w_lo > tol * lam and yf < y0 - tol:
            return (f"{_UNREACHABLE}{mode} only grows from its initial {y0:.6g} under the "
                    f"bounds (unstable, and the start is outside its null-controllable interval), and the "
                    f"target has {yf:.6g}")
        if lam * y0 + w_hi < -tol * lam and yf > y0 + tol:
            return (f"{_UNREACHABLE}{mode} only falls from its initial {y0:.6g} under the "
                    f"bounds (unstable, and the start is outside its null-controllable interval), and the "
                    f"target has {yf:.6g}")
        return ""
    # |λ| at round-off: the rate λy + w keeps one sign between y0 and yf only where its
    # extreme over that interval does (a tiny λ of either sign still moves y, slowly)
    if w_lo + min(lam * yf, lam * y0) >= 0 and yf < y0 - tol:
        return (f"{_UNREACHABLE}{mode} cannot fall from its initial {y0:.6g} under the "
                f"bounds (its rate is in [{w_lo:.6g}, {w_hi:.6g}]), and the target has {yf:.6g}")
    if w_hi + max(lam * yf, lam * y0) <= 0 and yf > y0 + tol:
        return (f"{_UNREACHABLE}{mode} cannot rise from its initial {y0:.6g} under the "
                f"bounds (its rate is in [{w_lo:.6g}, {w_hi:.6g}]), and the target has {yf:.6g}")
    return ""


def _complex_mode(lam, v, B, c, lo, hi, x0, xf, scale) -> str:
    a = float(lam.real)
    if abs(a) <= ZERO * scale:
        return ""
    g = v @ B
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    rho = float(abs(v @ c + g @ mid) + np.sum(np.abs(g) * half))      # ≥ max |vᵀ(Bu + c)|
    z0, zf = float(abs(v @ x0)), float(abs(v @ xf))
    tol = MARGIN * (z0 + zf + rho / abs(a) + 1e-12)
    mode = f"the oscillating mode of eigenvalues {a:.6g} ± {abs(lam.imag):.6g}i of the linear dynamics"
    if a < 0 and zf > max(z0, rho / -a) + tol:
        return (f"{_UNREACHABLE}the amplitude of {mode} stays below {max(z0, rho / -a):.6g} "
                f"from the initial state under the bounds, and the target's is {zf:.6g}")
    if a > 0 and z0 > rho / a + tol and zf < z0 - tol:
        return (f"{_UNREACHABLE}the amplitude of {mode} only grows from its initial "
                f"{z0:.6g} under the bounds (unstable), and the target's is {zf:.6g}")
    return ""


def _barrier(problem: Problem) -> str:
    """The one-state barrier of the module doc, or ''."""
    from ..model.pmp import is_affine_in_u, original_dynamics, state_couplings

    if problem.constrained or problem.polar or problem.uses_sign or not is_affine_in_u(problem):
        return ""
    lo = np.array([b[0] for b in problem.bounds], float)
    hi = np.array([b[1] for b in problem.bounds], float)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return ""
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    steps = [mid + np.eye(len(mid))[j] * half[j] for j in range(len(mid))]
    x0 = np.asarray(problem.initial, float)
    f = None
    for i, (deps, target) in enumerate(zip(state_couplings(problem), problem.final)):
        if target is None or not set(deps) <= {i}:
            continue
        a, b = float(x0[i]), float(target)
        if abs(b - a) <= MARGIN * (abs(a) + abs(b) + 1e-12):
            continue
        f = original_dynamics(problem) if f is None else f
        rising = b > a
        x = x0.copy()
        for c in a + (b - a) * np.arange(BARRIER_POINTS) / BARRIER_POINTS:
            x[i] = c
            xs = x.tolist()
            f0 = float(f(*xs, *mid.tolist())[i])
            spread = sum(abs(float(f(*xs, *u.tolist())[i]) - f0) for u in steps)    # Σ |b_j|·half_j
            if not (np.isfinite(f0) and np.isfinite(spread)):
                continue
            ext = f0 + spread if rising else f0 - spread
            tol = MARGIN * (abs(f0) + spread) + 1e-300
            if (ext < -tol) if rising else (ext > tol):
                name = problem.states[i]
                on = f"{name} and the controls" if deps else "the controls"
                bound, way = ("at most", "rises above") if rising else ("at least", "falls below")
                return (f"{_UNREACHABLE}the rate of {name} depends on {on} only, and at {name} = {c:.6g} it "
                        f"is {bound} {ext:.3g} under the bounds: {name} never {way} {c:.6g} from its "
                        f"initial {a:.6g}, and the target has {b:.6g}")
    return ""


def _name(eta, names) -> str:
    """The mode y = ηᵀx as text: "x" where η weighs one state, else the weighted sum."""
    big = np.flatnonzero(np.abs(eta) > ZERO)
    if big.size == 1:
        return str(names[int(big[0])])
    return " + ".join(f"{eta[i]:.4g}*{names[i]}" for i in big).replace("+ -", "- ")
