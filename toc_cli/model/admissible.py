"""Whether a problem's ends and constraints leave anything to solve: checks at parse time
that refuse, as bad input naming the YAML key, what no motion can satisfy.

* :func:`initial_admissible`: every state constraint holds at x(0), and every
  constraint is finite and real there;
* :func:`target_admissible`: some final state meets the state and terminal
  constraints (the fixed values substituted; what keeps free states decided by
  sympy's assumptions, or by a linear program where it is affine in them);
* :func:`controls_admissible`: some control in the bounds meets the constraints that
  bind the controls alone, at x(0) and at a target that fixes their states.

Each takes the parse context (its ``err(key, message)`` makes the error) and the
parsed problem.  Nothing here is claimed where it is not decided: an undecided
constraint is left to the solve.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..lazy import sympy as sp

if TYPE_CHECKING:
    from .problem import Problem


def _at(g, values: dict):
    """``g`` with the states of ``values`` (symbol -> number) at those numbers, always a
    sympy expression (a bare symbol's xreplace would give the Python float itself)."""
    return sp.sympify(g.xreplace({s: sp.Float(v) for s, v in values.items()}))


def _not_finite(g) -> bool:
    """``g`` holds an infinity, an undefined value or a complex number (1/v at v = 0,
    log or sqrt of a negative)."""
    if g.has(sp.zoo, sp.nan, sp.oo, -sp.oo):
        return True
    return bool(g.is_number and g.is_real is False)


def initial_admissible(ctx, p: "Problem") -> None:
    """Every state constraint holds at x(0) (else no motion can satisfy it), and every
    constraint is finite there (else it cannot be checked along a motion from it)."""
    subs = dict(zip(p.x_syms, p.initial))
    u = set(p.u_syms)
    for c in p.path_constraints:
        v = _at(c.g, subs)
        if _not_finite(v):
            raise ctx.err(c.key, f"{c.text!r} is not a finite real number at the initial state ({v}): no "
                                 f"motion from it can be checked against it")
        if c.uses(u):
            continue
        if v.is_number and float(v) > 1e-12 * c.scale:
            raise ctx.err(c.key, f"the initial state violates {c.text!r} (by {float(v):.3g}): no motion "
                                 f"from it can satisfy the constraint")


def target_admissible(ctx, p: "Problem") -> None:
    """The target set is not provably empty: the fixed final states meet every state
    constraint (a path constraint holds at tf too) and every terminal constraint.  A
    constraint on fixed states only is evaluated; one that keeps free states (or the clock)
    is refused where what is left has a sign for every real value of them (sympy's
    assumptions decide it, e.g. v² + 0.75 > 0: ``x² + v² == 0.25`` with x fixed at 1); and
    those affine in the free states are refused together where a linear program over them
    has no solution (``x >= 2`` with ``x <= 1.5``, x free)."""
    subs = {s: v for s, v in zip(p.x_syms, p.final) if v is not None}
    free = [s for s, v in zip(p.x_syms, p.final) if v is None]
    u = set(p.u_syms)
    rows = []
    for c in p.path_constraints + p.final_constraints:
        if c.uses(u):
            continue
        g = _at(c.g, subs)
        if _not_finite(g):
            raise ctx.err("final", f"{c.text!r} ({c.key}) is not a finite real number at the target ({g})")
        tol = 1e-12 * c.scale
        if g.is_number:
            v = float(g)
            if not (abs(v) > tol if c.equality else v > tol):
                continue
            how = f"by {abs(v):.3g}"
        elif (g - tol).is_positive or (c.equality and (g + tol).is_negative):
            how = "whatever the free final states"
        else:
            row = _affine_row(g, free)
            if row is not None:
                rows.append((c, *row))
            continue
        raise ctx.err("final", f"the target violates {c.text!r} ({c.key}, {how}): no motion can end there")
    if len(rows) > 1 and not _jointly_feasible(rows, [(None, None)] * len(free)):
        texts = " and ".join(f"{c.text!r} ({c.key})" for c, _, _ in rows)
        raise ctx.err("final", f"no final state meets {texts} together")


def controls_admissible(ctx, p: "Problem") -> None:
    """Some control within the bounds meets the path constraints that bind the controls
    alone: at x(0) (the constraints on the controls only among them) and at a target that
    fixes every state they have (a path constraint holds up to tf, and the box is closed).
    Decided where those constraints are affine in u (one alone by its least value over the
    box, several together by a linear program over it) or a polynomial in one control (its
    least value over the bounds, at an end or a critical point); the others are left to
    the solve."""
    u = list(p.u_syms)
    uset = set(u)
    lo = np.array([b[0] for b in p.bounds], float)
    hi = np.array([b[1] for b in p.bounds], float)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return
    x0 = dict(zip(p.x_syms, p.initial))
    xf = {s: v for s, v in zip(p.x_syms, p.final) if v is not None}
    for subs, at in ((x0, "initial"), (xf, "target")):
        rows = []
        for c in p.path_constraints:
            if not c.uses(uset):
                continue
            g = _at(c.g, subs)
            if g.free_symbols - uset or _not_finite(g):
                continue
            row = _affine_row(g, u)
            if row is not None:
                a, b0 = row
                least = b0 + float(np.sum(np.minimum(a * lo, a * hi)))
                rows.append((c, a, b0))
            else:
                least = _least_in_one_control(g, u, lo, hi)
                if least is None:
                    continue
            if least > 1e-9 * c.scale:
                on_states = bool(c.g.free_symbols - uset)
                where = "" if not on_states else " at the initial state" if at == "initial" else " at the target"
                raise ctx.err("final" if at == "target" and on_states else c.key,
                              f"no control within the bounds meets {c.text!r}{where}"
                              f"{f' ({c.key})' if at == 'target' and on_states else ''}: every control in the box "
                              f"violates it by at least {least:.3g}")
        if len(rows) > 1 and not _jointly_feasible(rows, list(zip(lo, hi))):
            texts = " and ".join(f"{c.text!r} ({c.key})" for c, _, _ in rows)
            on_states = any(c.g.free_symbols - uset for c, _, _ in rows)
            where = "" if not on_states else " at the initial state" if at == "initial" else " at the target"
            raise ctx.err("final" if at == "target" and on_states else rows[0][0].key,
                          f"no control within the bounds meets {texts} together{where}")


def _affine_row(g, syms) -> tuple[np.ndarray, float] | None:
    """(a, b) with g = a·s + b where g is affine in the symbols ``syms`` with numeric
    coefficients, else None."""
    if not syms:
        return None
    try:
        poly = sp.Poly(g, *syms)
    except Exception:                        # not a polynomial in them (sympy raises several kinds)
        return None
    if poly.total_degree() > 1:
        return None
    coeffs = [poly.coeff_monomial(s) for s in syms] + [poly.coeff_monomial(1)]
    if not all(v.is_number and v.is_real for v in coeffs):
        return None
    vals = [float(v) for v in coeffs]
    return np.array(vals[:-1]), vals[-1]


#: Highest degree of a polynomial in one control whose least value over the bounds is
#: computed (at the ends and the real roots of its derivative).
_POLY_DEGREE = 8


def _least_in_one_control(g, u, lo, hi) -> float | None:
    """The least value of ``g`` over the bounds where it is a polynomial (of degree at most
    ``_POLY_DEGREE``, numeric coefficients) in a single control, else None."""
    used = [j for j, s in enumerate(u) if g.has(s)]
    if len(used) != 1:
        return None
    j = used[0]
    try:
        poly = sp.Poly(g, u[j])
    except Exception:
        return None
    coeffs = poly.all_coeffs()
    if poly.degree() > _POLY_DEGREE or not all(v.is_number and v.is_real for v in coeffs):
        return None
    c = np.array([float(v) for v in coeffs])
    pts = [lo[j], hi[j]]
    if len(c) > 2:
        r = np.roots(np.polyder(c))
        pts += [float(x.real) for x in r if abs(x.imag) <= 1e-12 * (1 + abs(x.real)) and lo[j] <= x.real <= hi[j]]
    return float(min(np.polyval(c, x) for x in pts))


def _jointly_feasible(rows, box) -> bool:
    """Whether a·s + b <= 0 (= 0 for an equality) for every row has a solution within
    ``box`` (per variable (lo, hi), None for no bound; HiGHS' linear program, with a
    round-off slack of 1e-9 of each row's scale, so that only a clear conflict is one)."""
    from scipy.optimize import linprog

    ub = [(c, a, b0) for c, a, b0 in rows if not c.equality]
    eq = [(c, a, b0) for c, a, b0 in rows if c.equality]
    kw = {}
    if ub:
        kw.update(A_ub=np.array([a for _, a, _ in ub]), b_ub=np.array([-b0 + 1e-9 * c.scale for c, _, b0 in ub]))
    if eq:
        kw.update(A_eq=np.array([a for _, a, _ in eq]), b_eq=np.array([-b0 for _, _, b0 in eq]))
    res = linprog(np.zeros(len(box)), bounds=box, method="highs", **kw)
    return res.status != 2                   # 2: infeasible (a failure to decide proves nothing)
