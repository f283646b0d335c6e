"""Closed-form references used by the tests (independent of toc's solver)."""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import fsolve


def harmonic_oscillator_optimum(x0=(-5.0, 5.0), max_arcs=8):
    """Exact minimum time of x1' = x2, x2' = -x1 + u, |u| <= 1, to the origin.

    With u = s the flow is a clockwise rotation of z = (x1 - s) + i x2 about
    (s, 0): z(t) = z(0) e^{-it}.  The costate p2 is a sinusoid of period 2π,
    so interior arcs last exactly π (the switching curve of unit semicircles).
    Unknowns: the first and last arc lengths in (0, π], for each first sign
    and number of interior arcs; the root equations use the exact flow.  Where
    an end arc lasts exactly π (x0 on a switching curve: an abnormal extremal)
    the root is double and fsolve stops some 1e-9 away; that length is then
    pinned to π and the other one solved alone.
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
                    v = _pinned_at_pi(F, v)
                    if not (0 < v[0] <= np.pi + 1e-12 and 0 < v[1] <= np.pi + 1e-12):
                        continue
                    tf = v[0] + k * np.pi + v[1]
                    if best is None or tf < best[0] - 1e-12:
                        switches = [v[0] + j * np.pi for j in range(k + 1)]
                        best = (tf, switches, s1)
    return best


def _pinned_at_pi(F, v):
    """``v`` with an end arc length within 1e-6 of π set to π and the other re-solved
    (least squares on the two residuals), when that meets F = 0 to 1e-13."""
    from scipy.optimize import least_squares

    for k in (0, 1):
        if abs(v[k] - np.pi) < 1e-6:
            def G(w, k=k):
                return F([np.pi, w[0]] if k == 0 else [w[0], np.pi])
            r = least_squares(G, [v[1 - k]], xtol=1e-15, ftol=1e-15, gtol=1e-15)
            if np.max(np.abs(r.fun)) < 1e-13:
                return np.array([np.pi, r.x[0]] if k == 0 else [r.x[0], np.pi])
    return v


def oscillator_touch_optimum(x0=(2.4, 0.3), x_min=-0.5):
    """ẍ = −x + u, |u| ≤ 1, from x0 to rest at 0 with x ≥ x_min touched once, inside the
    middle arc of u = −1, +1, −1.  On an arc of constant u the phase point (x − u, v) turns
    clockwise at unit rate on a circle about (u, 0), so the time of an arc is the angle it
    sweeps: the first circle (about (−1, 0)) through x0; the middle one (about (1, 0))
    whose leftmost point is the touch, radius 1 − x_min; the last (about (−1, 0)) through
    the origin, radius 1.  Two circles about (∓1, 0) meet at x = (R₋² − R₊²)/4.  Returns
    (tf, [arc durations])."""
    R1, R2, R3 = math.hypot(x0[0] + 1, x0[1]), 1 - x_min, 1.0
    xa = (R1 ** 2 - R2 ** 2) / 4                        # first ∩ middle, on the way down (v < 0)
    va = -math.sqrt(R2 ** 2 - (xa - 1) ** 2)
    xb = (R3 ** 2 - R2 ** 2) / 4                        # middle ∩ last, after the touch (v > 0)
    vb = math.sqrt(R2 ** 2 - (xb - 1) ** 2)

    def swept(c, p, q):                                 # clockwise angle from p to q about (c, 0)
        return (math.atan2(p[1], p[0] - c) - math.atan2(q[1], q[0] - c)) % (2 * math.pi)
    d = [swept(-1, x0, (xa, va)), swept(1, (xa, va), (xb, vb)), swept(-1, (xb, vb), (0.0, 0.0))]
    return sum(d), d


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


def two_axis_optimum(targets=((1.0, 1.0), (2.0, 0.5))):
    """Minimum time of decoupled axes q_k'' = a_k·u_k, |u_k| <= 1, rest to rest from 0 to d_k
    (``targets``: pairs (d_k, a_k)): the slowest axis sets tf; on it z = q/a obeys z'' = u
    from −d/a to 0, so each axis' time is :func:`double_integrator_optimum` (−d/a, 0).
    Returns (tf, index of the axis that sets it)."""
    times = [double_integrator_optimum(-d / a, 0.0)[0] for d, a in targets]
    k = int(np.argmax(times))
    return float(times[k]), k


def double_integrator_optimum(x0, v0, lo=-1.0, hi=1.0):
    """Exact minimum time of x'' = u, lo <= u <= hi (lo < 0 < hi), from (x0, v0) to rest at 0.

    The costate p2 is linear in t, so u is bang-bang with at most one switch.
    The last arc runs along the switching curve into the origin: with u = hi it
    arrives from v < 0 on x = v²/(2 hi), with u = lo from v > 0 on
    x = −v²/(2|lo|).  Above the curve (s > 0) the first arc is u = lo, below it
    u = hi.  Along an arc of constant u, v² − 2 u x is constant, which gives the
    speed v1 at the switch:
        s > 0:  v1² = (x0 + v0²/(2|lo|)) · 2|lo| hi / (|lo| + hi),  v1 < 0,
        s < 0:  v1² = (−x0 + v0²/(2 hi)) · 2|lo| hi / (|lo| + hi),  v1 > 0,
    and the arc lengths are the velocity changes divided by the accelerations.
    With lo = −1, hi = 1: tf = ±v0 + 2·sqrt(±x0 + v0²/2).
    Returns (tf, switch_times, first u).
    """
    a, b = -float(lo), float(hi)
    if not (a > 0 and b > 0):
        raise ValueError("needs lo < 0 < hi")
    if x0 == 0 and v0 == 0:
        raise ValueError("already at the target")
    s = x0 + v0 * abs(v0) / (2 * (b if v0 < 0 else a))      # which side of the switching curve
    k = 2 * a * b / (a + b)
    if s > 0:
        v1 = -np.sqrt((x0 + v0 * v0 / (2 * a)) * k)
        t1, t2 = (v0 - v1) / a, -v1 / b
        return t1 + t2, [t1], -a
    if s < 0:
        v1 = np.sqrt((-x0 + v0 * v0 / (2 * b)) * k)
        t1, t2 = (v1 - v0) / b, v1 / a
        return t1 + t2, [t1], b
    # on the switching curve: one arc straight into the origin
    return (-v0 / b, [], b) if v0 < 0 else (v0 / a, [], -a)


def friction_optimum(x0=1.0, v0=0.5, mu=0.3):
    """Exact minimum time of x'' = u − μ·sign(v), |u| <= 1 (μ < 1), from (x0, v0) with
    x0 > 0, v0 >= 0 to rest at 0.

    Brake with u = −1 (deceleration 1 + μ) until v = 0, go on with u = −1 (towards
    the origin: acceleration 1 − μ), then u = +1 (deceleration 1 + μ) to stop at
    the origin.  Returns (tf, switch time).
    """
    if not (x0 > 0 and v0 >= 0 and 0 <= mu < 1):
        raise ValueError("closed form for x0 > 0, v0 >= 0, 0 <= mu < 1 only")
    a_brake, a_push = 1 + mu, 1 - mu
    t1 = v0 / a_brake
    x1 = x0 + v0**2 / (2 * a_brake)
    t2 = np.sqrt(x1 / (a_push / 2 + a_push**2 / (2 * a_brake)))
    t3 = a_push * t2 / a_brake
    return t1 + t2 + t3, t1 + t2


def integrator_time(x0, xf, lo=-1.0, hi=1.0):
    """Exact minimum time of x' = u, lo <= u <= hi (lo < 0 < hi), from x0 to xf: one arc at full speed."""
    return (xf - x0) / hi if xf >= x0 else (xf - x0) / lo


def quadratic_gain_optimum():
    """x'' = u·x², |u| <= 1, rest at x = −1 to rest at x = 1 (tests/data/quadratic_gain.yaml).

    The gain x² is positive except at x = 0, so the fastest way is full
    acceleration, then full deceleration; by symmetry the switch is at x = 0.
    On the first arc v dv = x² dx, so v² = 2(x³ + 1)/3 and
    tf = 2 ∫_{−1}^{0} dx / sqrt(2(x³ + 1)/3) (an integrable 1/sqrt singularity at −1).
    """
    from scipy.integrate import quad

    half, _ = quad(lambda x: 1.0 / np.sqrt(2.0 * (x**3 + 1.0) / 3.0), -1.0, 0.0, epsabs=1e-14, epsrel=1e-13)
    return 2.0 * half


def _mod2pi(a):
    return a - 2.0 * np.pi * np.floor(a / (2.0 * np.pi))


def _dubins_words(d, a, b):
    """(word, (t, p, q)) of each feasible Dubins word for the normalized problem: from (0, 0, a) to
    (d, 0, b) with unit turning radius (Shkel & Lumelsky 2001, LaValle 2006 §15.3.1).  t and q are
    the first and last turn angles; p is the straight length, or the middle turn angle of RLR / LRL."""
    sa, ca, sb, cb, cab = np.sin(a), np.cos(a), np.sin(b), np.cos(b), np.cos(a - b)
    words = []
    p2 = 2 + d * d - 2 * cab + 2 * d * (sa - sb)                                    # LSL
    if p2 >= 0:
        th = np.arctan2(cb - ca, d + sa - sb)
        words.append(("LSL", (_mod2pi(th - a), np.sqrt(p2), _mod2pi(b - th))))
    p2 = 2 + d * d - 2 * cab + 2 * d * (sb - sa)                                    # RSR
    if p2 >= 0:
        th = np.arctan2(ca - cb, d - sa + sb)
        words.append(("RSR", (_mod2pi(a - th), np.sqrt(p2), _mod2pi(th - b))))
    p2 = -2 + d * d + 2 * cab + 2 * d * (sa + sb)                                   # LSR
    if p2 >= 0:
        p = np.sqrt(p2)
        th = np.arctan2(-ca - cb, d + sa + sb) - np.arctan2(-2.0, p)
        words.append(("LSR", (_mod2pi(th - a), p, _mod2pi(th - b))))
    p2 = -2 + d * d + 2 * cab - 2 * d * (sa + sb)                                   # RSL
    if p2 >= 0:
        p = np.sqrt(p2)
        th = np.arctan2(ca + cb, d - sa - sb) - np.arctan2(2.0, p)
        words.append(("RSL", (_mod2pi(a - th), p, _mod2pi(b - th))))
    c = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8                               # RLR
    if abs(c) <= 1:
        p = _mod2pi(2 * np.pi - np.arccos(c))
        t = _mod2pi(a - np.arctan2(ca - cb, d - sa + sb) + p / 2)
        words.append(("RLR", (t, p, _mod2pi(a - b - t + p))))
    c = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8                               # LRL
    if abs(c) <= 1:
        p = _mod2pi(2 * np.pi - np.arccos(c))
        t = _mod2pi(-a - np.arctan2(ca - cb, d + sa - sb) + p / 2)
        words.append(("LRL", (t, p, _mod2pi(b - a - t + p))))
    return words


def dubins_length(q0, q1, radius=1.0):
    """Shortest path of the Dubins car (Dubins 1957) from q0 = (x, y, θ) to q1, turning radius ``radius``.

    x' = cos θ, y' = sin θ, θ' = u/radius, |u| <= 1: at unit speed the length is the minimum time.
    Dubins proved the shortest path is one of the six words LSL, RSR, LSR, RSL, RLR, LRL (L: u = +1,
    R: u = −1, S: u = 0); each is computed in closed form in the frame where q1 lies on the x axis
    at normalized distance d = |q1 − q0| / radius.  Returns (length, word, segments): ``segments``
    are the three arc lengths (in the units of q, so their sum is the length).
    """
    dx, dy = q1[0] - q0[0], q1[1] - q0[1]
    phi = np.arctan2(dy, dx)
    d = np.hypot(dx, dy) / radius
    a, b = _mod2pi(q0[2] - phi), _mod2pi(q1[2] - phi)
    best = None
    for word, seg in _dubins_words(d, a, b):
        length = radius * sum(seg)
        if best is None or length < best[0]:
            best = (length, word, tuple(radius * s for s in seg))
    return best


def dubins_length_exact_heading(q0, q1, radius=1.0):
    """Shortest Dubins path whose signed heading change is exactly q1[2] − q0[2].

    :func:`dubins_length` takes headings modulo 2π, but a problem whose state is θ asks
    for θ(tf) itself: a word whose net rotation is off by 2πk (k ≠ 0) must add |k| whole
    turns to one of its arcs that turns the right way (2π·radius of length each), and a
    word with no such arc cannot reach that heading.  The shortest of the six words so
    corrected.  Returns (length, word, segments, k) with the word's own segments.
    """
    dx, dy = q1[0] - q0[0], q1[1] - q0[1]
    phi = np.arctan2(dy, dx)
    d = np.hypot(dx, dy) / radius
    a, b = _mod2pi(q0[2] - phi), _mod2pi(q1[2] - phi)
    want = (q1[2] - q0[2]) * radius
    turn = {"L": 1.0, "R": -1.0, "S": 0.0}
    best = None
    for word, seg in _dubins_words(d, a, b):
        seg = [radius * v for v in seg]
        net = sum(turn[c] * v for c, v in zip(word, seg))
        k = int(round((net - want) / (2 * np.pi * radius)))
        if k != 0 and not any(turn[c] == -np.sign(k) for c in word):
            continue
        length = sum(seg) + 2 * np.pi * radius * abs(k)
        if best is None or length < best[0]:
            best = (length, word, tuple(seg), k)
    return best


# ---- interior arcs: steering angles (written from the textbook conditions, not from toc) ----


def brachistochrone_time(drop=5.0, run=10.0, g=9.80665):
    """Least time from rest down a cycloid through a point ``run`` across and ``drop``
    below the start: x = r(φ − sin φ), drop = r(1 − cos φ), T = φ √(r/g)."""
    import math

    from scipy.optimize import brentq

    phi = brentq(lambda f: (f - math.sin(f)) / (1 - math.cos(f)) - run / drop, 0.1, 2 * math.pi - 1e-6,
                 xtol=1e-15, rtol=1e-15)
    r = drop / (1 - math.cos(phi))
    return phi * math.sqrt(r / g), phi, r


def _shoot(rhs, y0_of, residual, z0):
    """fsolve on z of residual(y(tf)) with y integrated by DOP853 at 1e-13 (tf = z[-1])."""
    from scipy.integrate import solve_ivp

    def F(z):
        sol = solve_ivp(rhs, (0.0, z[-1]), y0_of(z), method="DOP853", rtol=1e-13, atol=1e-13)
        return residual(z, sol.y[:, -1])
    z, info, ok, msg = fsolve(F, z0, xtol=1e-14, full_output=True)
    return z, float(np.max(np.abs(F(z)))), ok == 1


def zermelo_optimum(x0=(3.5, -1.8)):
    """Zermelo's ship, ẋ = cos θ − y, ẏ = sin θ, to the origin in least time.
    H = 1 + p_x (cos θ − y) + p_y sin θ: p_x constant, ṗ_y = p_x, θ = atan2(−p_y, −p_x).
    Returns (tf, p_x, p_y(0), residual) from shooting on (p_x, p_y(0), tf)."""
    def th(px, py):
        return np.arctan2(-py, -px)

    def rhs(t, y):
        x, yy, px, py = y
        a = th(px, py)
        return [np.cos(a) - yy, np.sin(a), 0.0, px]

    def resid(z, yf):
        px, py, _ = z
        a = th(px, py)
        return [yf[0], yf[1], 1 + px * (np.cos(a) - x0[1]) + py * np.sin(a)]

    best = None
    # a coarse scan of directions of p(0) (|p| is fixed by H(0) = 0) and of tf
    guesses = [(r * np.cos(a), r * np.sin(a), T) for a in np.linspace(-np.pi, np.pi, 12, endpoint=False)
               for r in (0.5, 2.0) for T in (4.0, 6.0)]
    for guess in guesses:
        z, r, ok = _shoot(rhs, lambda z: [x0[0], x0[1], z[0], z[1]], resid, np.array(guess))
        if ok and r < 1e-10 and z[2] > 0 and (best is None or z[2] < best[0]):
            best = (float(z[2]), float(z[0]), float(z[1]), r)
    return best


def zermelo_ceiling_optimum(ceiling=0.7, x0=(3.5, -1.8), xf=(0.0, 0.0)):
    """Zermelo's ship of :func:`zermelo_optimum` kept below y = ``ceiling`` (which the free
    optimum crosses), by the structure: interior arc, boundary arc y = ceiling, interior arc.
    On the boundary arc ẏ = sin θ = 0 with θ = π (upstream), so H = 1 − p_x (1 + ceiling)
    = 0 fixes p_x; H(0) = 1 + p_x (1 − y0) − |p(0)| = 0 fixes p_y(0) < 0; the first arc
    enters where p_y = p_y(0) + p_x t = 0 (θ = π: tangent, and y = 1/p_x − 1 = ceiling by H);
    on the arc x falls at 1 + ceiling; the last arc leaves it with p_y = 0 again (μ = −p_y
    = 0 at the exit) and runs on p_y = p_x (t − t₂) to y = yf, which fixes its x-extent, so
    where it leaves.  A start on the ceiling has no first arc (the boundary arc begins at
    t = 0, ν = 0), a target on it no last arc (the arc lasts to tf; ν is then the one with
    μ(tf) = 0).  Returns (tf, entry, exit, ν = p_x × the arc's duration), by quadrature
    only (no shooting)."""
    from scipy.integrate import solve_ivp

    px = 1.0 / (1.0 + ceiling)

    def rhs(t, z, py_of):
        th = np.arctan2(-py_of(t), -px)
        return [np.cos(th) - z[1], np.sin(th)]

    t1, x1 = 0.0, float(x0[0])
    if x0[1] < ceiling:
        py0 = -np.sqrt((1.0 - x0[1] * px) ** 2 - px ** 2)
        t1 = float(-py0 / px)
        first = solve_ivp(rhs, (0.0, t1), list(x0), args=(lambda t: py0 + px * t,), rtol=1e-13, atol=1e-13)
        x1 = float(first.y[0, -1])
    t3, x2 = 0.0, float(xf[0])
    if xf[1] < ceiling:
        def down(t, z, *a):
            return z[1] - xf[1]
        down.terminal, down.direction = True, -1
        last = solve_ivp(rhs, (0.0, 50.0), [0.0, ceiling], args=(lambda t: px * t,), rtol=1e-13, atol=1e-13,
                         events=down)
        t3, dx3 = float(last.t_events[0][0]), float(last.y_events[0][0][0])
        x2 = float(xf[0]) - dx3                  # where the last arc leaves the ceiling
    ride = (x1 - x2) / (1.0 + ceiling)           # x falls from x1 to x2 along it
    return float(t1 + ride + t3), t1, float(t1 + ride), float(px * ride) if x0[1] < ceiling else 0.0


def thrust_norm_optimum(v0=(0.0, 1.0), xf=(2.0, 0.0), directions=4, T0=3.0):
    """The plane double integrator ẍ = u, |u| ≤ 1 (a thrust-norm bound), from the origin at
    velocity v0 to rest at xf.  H = 1 + p_xᵀv + p_vᵀu: p_x constant, ṗ_v = −p_x, and
    u = −p_v/|p_v| (linear tangent steering).  Returns (tf, residual) from shooting on
    (p_x, p_v(0), tf), H(0) = 0, from ``directions``² directions of p_x and p_v(0)."""
    def rhs(t, y):
        _, _, _, _, px, py, pvx, pvy = y
        r = np.hypot(pvx, pvy)
        return [y[2], y[3], -pvx / r, -pvy / r, 0.0, 0.0, -px, -py]

    def resid(z, yf):
        px, py, pvx, pvy, _ = z
        return [yf[0] - xf[0], yf[1] - xf[1], yf[2], yf[3], 1 + px * v0[0] + py * v0[1] - np.hypot(pvx, pvy)]

    best = None
    for a in np.linspace(-np.pi, np.pi, directions, endpoint=False):
        for b in np.linspace(-np.pi, np.pi, directions, endpoint=False):
            guess = np.array([np.cos(b), np.sin(b), np.cos(a), np.sin(a), T0])
            z, r, ok = _shoot(rhs, lambda z: [0.0, 0.0, v0[0], v0[1], *z[:4]], resid, guess)
            if ok and r < 1e-10 and z[4] > 0 and (best is None or z[4] < best[0]):
                best = (float(z[4]), r)
    return best


def steering_optimum(a=100.0, target=(5.0, 45.0, 0.0)):
    """Particle steering: ẍ = a cos u, ÿ = a sin u, from rest to y = 5, ẋ = 45, ẏ = 0, x
    free.  p_x = 0 (x free), p_y constant, p_vx constant, ṗ_vy = −p_y; u = atan2(−p_vy, −p_vx)
    (inside ±π/2 where p_vx < 0).  Returns (tf, residual) from shooting on (p_y, p_vx, p_vy(0), tf)."""
    def u_of(pvx, pvy):
        return np.arctan2(-pvy, -pvx)

    def rhs(t, s):
        y, vx, vy, py, pvx, pvy = s
        u = u_of(pvx, pvy)
        return [vy, a * np.cos(u), a * np.sin(u), 0.0, 0.0, -py]

    def resid(z, sf):
        py, pvx, pvy, _ = z
        u = u_of(pvx, pvy)
        return [sf[0] - target[0], sf[1] - target[1], sf[2] - target[2], 1 + a * (pvx * np.cos(u) + pvy * np.sin(u))]

    best = None
    for guess in ((1.0, -0.02, -0.01, 0.55), (2.0, -0.01, -0.02, 0.5), (0.5, -0.015, -0.005, 0.6)):
        z, r, ok = _shoot(rhs, lambda z: [0.0, 0.0, 0.0, z[0], z[1], z[2]], resid, np.array(guess))
        if ok and r < 1e-10 and z[3] > 0 and (best is None or z[3] < best[0]):
            best = (float(z[3]), r)
    return best


def orbit_raising_optimum(rf=1.5237, thrust=0.1405, mdot=0.0749):
    """Bryson & Ho §2.5 in least time: ṙ = u, u̇ = v²/r − 1/r² + T sin φ/m, v̇ = −uv/r + T cos φ/m,
    m = 1 − ṁ t, from (1, 0, 1) to r = rf, u = 0, v = 1/√rf.  H = 1 + p_r u + p_u u̇ + p_v v̇;
    φ = atan2(−p_u, −p_v); H depends on t, so it is not constant and H(tf) = 0 is the
    transversality condition.  Returns (tf, residual) from shooting on (p(0), tf)."""
    def rhs(t, s):
        r, u, v, pr, pu, pv = s
        m = 1.0 - mdot * t
        phi = np.arctan2(-pu, -pv)
        return [u, v * v / r - 1 / r ** 2 + thrust * np.sin(phi) / m, -u * v / r + thrust * np.cos(phi) / m,
                -(pu * (-v * v / r ** 2 + 2 / r ** 3) + pv * u * v / r ** 2),
                -pr + pv * v / r,
                -2 * pu * v / r + pv * u / r]

    def resid(z, sf):
        r, u, v, pr, pu, pv = sf
        m = 1.0 - mdot * z[-1]
        rho = np.hypot(pu, pv)
        h = 1 + pr * u + pu * (v * v / r - 1 / r ** 2) + pv * (-u * v / r) - thrust * rho / m
        return [r - rf, u, v - 1 / np.sqrt(rf), h]

    best = None
    # a scan of directions of (p_u, p_v)(0) (a scan of 8 directions × p_r in {−2, −0.5, 0.5}
    # finds no other extremal with tf > 0: every converged start ends at the same tf)
    for a in np.linspace(-np.pi, np.pi, 4, endpoint=False):
        for pr in (-0.5,):
            guess = np.array([pr, np.cos(a), np.sin(a), 3.3])
            try:
                z, r, ok = _shoot(rhs, lambda z: [1.0, 0.0, 1.0, z[0], z[1], z[2]], resid, guess)
            except (ValueError, FloatingPointError):
                continue
            if ok and r < 1e-10 and z[3] > 0 and (best is None or z[3] < best[0]):
                best = (float(z[3]), r)
    return best


def mountain_car_optimum(guess=(14.6, 52.4, 102.4)):
    """The mountain car (v' = 0.001u − 0.0025 cos 3x, |u| <= 1) from (−0.5, 0) to x >= 0.5,
    v >= 0: u = +1, −1, +1 (no path constraint active; x(tf) = 0.5 active, v(tf) > 0 free).
    H = 1 + p_x v + p_v v': ṗ_x = −0.0075 p_v sin 3x, ṗ_v = −p_x; at tf p = (ν, 0) with
    H(tf) = 0, so ν = −1/v(tf).  Shooting on (t1, t2, tf): x(tf) = 0.5 and the switching
    function p_v = 0 at both switches, the costate integrated back from tf.
    Returns (tf, t1, t2, residual)."""
    from scipy.integrate import solve_ivp

    def f(t, y, u):
        x, v, px, pv = y
        return [v, 0.001 * u - 0.0025 * np.cos(3 * x), -0.0075 * pv * np.sin(3 * x), -px]

    def run(z):
        t1, t2, tf = z
        y = np.array([-0.5, 0.0, 0.0, 0.0])
        for a, b, u in ((0.0, t1, 1.0), (t1, t2, -1.0), (t2, tf, 1.0)):
            y = solve_ivp(f, (a, b), y, args=(u,), method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
        xf, vf = y[0], y[1]
        back = np.array([xf, vf, -1.0 / vf, 0.0])
        pv = []
        for a, b, u in ((tf, t2, 1.0), (t2, t1, -1.0)):
            back = solve_ivp(f, (a, b), back, args=(u,), method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
            pv.append(back[3] / 1e3)            # p_v is about 1e3 elsewhere
        return np.array([xf - 0.5, *pv])

    z, info, ok, msg = fsolve(run, np.array(guess, float), xtol=1e-14, full_output=True)
    return float(z[2]), float(z[0]), float(z[1]), float(np.max(np.abs(run(z))))


def chain_of_integrators_optimum(n: int, d: float = 1.0, digits: int = 50):
    """Exact minimum time of the chain x⁽ⁿ⁾ = u, |u| <= 1, from x = d (all derivatives 0)
    to rest at 0.

    With τ = tf − t, x(tf) = 0 and its n − 1 derivatives = 0 ask that the moments
    ∫₀^tf τᵏ u dτ vanish for k = 0..n−2 and that ∫₀^tf τⁿ⁻¹ u dτ = −(n − 1)!·d.  A
    bang-bang u has at most n − 1 switches (the costate's switching function is a
    polynomial of degree n − 1), and sign(U_{n−1}(y)), U the Chebyshev polynomial of the
    second kind, is orthogonal on [−1, 1] to every polynomial of degree n − 2 or less, so
    with y = 1 − 2τ/tf the switches sit at σ_j = τ_j/tf = (1 − cos(jπ/n))/2, j = 1..n−1
    (a set symmetric about 1/2, so the same σ_j give the switch times t_j = tf·σ_j), and
    the last moment fixes tf = ((n − 1)!·|d| / |I_n|)^(1/n), I_n = ∫₀¹ σⁿ⁻¹ s(σ) dσ.
    Evaluated in ``digits``-digit arithmetic (I_n cancels to about 1e-24 at n = 40).
    Returns (tf, switch times, first u)."""
    tf, switches = chain_of_integrators_exact(n, d, digits)
    return float(tf), [float(s) for s in switches], -float(np.sign(d))


def chain_yaml(n: int) -> str:
    """The problem file of :func:`chain_of_integrators_optimum`: x1..xn, x_n' = u, |u| <= 1,
    from x1 = 1 (the rest 0) to rest at 0, tf0 = 30."""
    states = [f"x{i}" for i in range(1, n + 1)]
    dyn = "\n".join(f"  {s}: {states[i + 1] if i + 1 < n else 'u'}" for i, s in enumerate(states))
    init = "\n".join(f"  {s}: {1 if i == 0 else 0}" for i, s in enumerate(states))
    fin = "\n".join(f"  {s}: 0" for s in states)
    return (f"name: chain{n}\nstates: [{', '.join(states)}]\ncontrols: [u]\ndynamics:\n{dyn}\n"
            f"bounds:\n  u: [-1, 1]\ninitial:\n{init}\nfinal:\n{fin}\nsolver:\n  tf0: 30\n")


def chain_of_integrators_exact(n: int, d: float = 1.0, digits: int = 50):
    """:func:`chain_of_integrators_optimum`'s tf and switch times as mpmath numbers of
    ``digits`` digits."""
    import mpmath as mp

    with mp.workdps(digits):
        sig = [(1 - mp.cos(j * mp.pi / n)) / 2 for j in range(n + 1)]
        moment = sum((-1) ** j * (sig[j + 1] ** n - sig[j] ** n) / n for j in range(n))
        tf = (mp.factorial(n - 1) * abs(mp.mpf(d)) / abs(moment)) ** (mp.mpf(1) / n)
        return +tf, [tf * s for s in sig[1:n]]


def climb_limit_optimum(thrust=2.5, k=0.3, yf=0.6, vxf=2.0, guess=(1.26, 0.09, 0.21), c_range=(10.0, 60.0)):
    """A thrust-steered rocket (ẍ = T cos b, ÿ = T sin b − 1) from rest to y = yf,
    vx = vxf, vy = 0 (x free) under the climb limit vy <= k·vx, by the structure: a
    boundary arc from t = 0 on the first root of S⁽¹⁾ = T sin b − 1 − k T cos b = 0
    (accelerating along vy = k vx), the same arc on its second root b₂ (decelerating along
    it), then a free arc to tf.  Both roots are constants (S⁽¹⁾ holds no state), so the
    arc is in closed form; on the free arc p_x = 0 (x is free), p_vx is constant and p_vy
    linear in t, so tan b = tan b₂ + c·(t − t₂), b continuous at the exit (μ = 0 there).
    For each c the three target conditions fix the three durations (Newton); tf(c) is
    minimized over c.  No costate of the boundary arc and no shooting of toc's.  Returns
    (tf, the root switch time, the exit time)."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import fsolve, minimize_scalar

    R, ph = np.hypot(thrust, k * thrust), np.arctan2(k * thrust, thrust)
    b1 = ph + np.arcsin(1.0 / R)
    b2 = ph + np.pi - np.arcsin(1.0 / R)
    c1, c2 = thrust * np.cos(b1), thrust * np.cos(b2)
    a0 = np.arctan(np.tan(b2))

    def miss(z, c):
        ta, d, T3 = z
        v1 = c1 * ta
        v2 = v1 + c2 * d
        y2 = k * (0.5 * c1 * ta ** 2 + v1 * d + 0.5 * c2 * d ** 2)

        def rhs(t, s):
            b = b2 + np.arctan(np.tan(b2) + c * t) - a0
            return [s[2], thrust * np.cos(b), thrust * np.sin(b) - 1.0]
        sol = solve_ivp(rhs, (0.0, T3), [y2, v2, k * v2], rtol=1e-13, atol=1e-14)
        return sol.y[:, -1] - np.array([yf, vxf, 0.0])

    durations = {}

    def tf_of(c):
        z, info, _, _ = fsolve(miss, guess, args=(c,), xtol=1e-14, full_output=True)
        durations[c] = z
        return float(np.sum(z)) if np.max(np.abs(info["fvec"])) < 1e-12 else np.inf
    res = minimize_scalar(tf_of, bounds=c_range, method="bounded", options={"xatol": 1e-10})
    ta, d, _ = durations[res.x]
    return float(res.fun), float(ta), float(ta + d)
