"""The numeric functions of a problem's constraints, derived once and kept in the derivation cache.

Every stage that evaluates a path or terminal constraint (the direct candidate's reading,
the junction-time finish, the interior-arc shooting, the constraint check of the replay)
takes its functions from :func:`constraint_kit`: g and its state gradient, the time
derivatives along f up to the first one with a control (the order of a state constraint,
Bryson & Ho §3.11), the tangency conditions [g, …, g⁽ᵏ⁻¹⁾] at a junction, ψ and ∇ψ of the
terminal ones, the boundary arc's S⁽¹⁾ and its derivatives, and the facts the readings
branch on (the controls in g⁽ᵏ⁾, the constraints affine in u).  They are one entry of the
derivation cache (toc_cli.cache.compiled_set) keyed on the dynamics' key and the
constraints' ``srepr`` (:func:`~toc_cli.model.constraints.constraints_key`), so that a
cached solve of a constrained problem derives nothing and imports no sympy.  The boundary
control of an arc riding some constraints (solved from g⁽ᵏ⁾ = 0) is an entry of its own per
arc pattern (:func:`boundary_law`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..cache import compiled_set
from ..lazy import sympy as sp
from .constraints import constraints_key
from .pmp import scalar_from, scalar_item

if TYPE_CHECKING:
    from .problem import Problem


class NoBoundaryLaw(ValueError):
    """A boundary arc whose control cannot be solved from its constraints."""


def time_derivatives(problem: Problem, g: sp.Expr) -> list[sp.Expr]:
    """[g, g', …, g⁽ᵏ⁾] along f, up to the first that contains a control (k: the order).
    Raises NoBoundaryLaw when no derivative up to the n-th has a control."""
    from ..cache import data_entry, expr_from_text, expr_text

    _, read, write = data_entry(["time derivatives", *problem.cache_key, sp.srepr(g)])
    stored = read()
    if stored is not None and stored.get("none"):
        raise NoBoundaryLaw(str(stored["none"]))
    if stored is not None:
        try:
            got = [expr_from_text(t) for t in stored["derivatives"]]
            if got and got[0] == g:
                return got
        except (ValueError, TypeError, KeyError, AttributeError, SyntaxError):
            pass                                     # not readable: derive again
    u = set(problem.u_syms)
    out = [g]
    while not (out[-1].free_symbols & u):
        if len(out) > problem.n:
            msg = f"no time derivative of {g} up to order {problem.n} contains a control"
            write({"none": msg})
            raise NoBoundaryLaw(msg)
        e = out[-1]
        out.append(sp.simplify(sum(sp.diff(e, x) * f for x, f in zip(problem.x_syms, problem.dynamics))))
    write({"derivatives": [expr_text(e) for e in out]})
    return out


@dataclass(frozen=True)
class ConstraintKit:
    """The constraints' functions (see the module doc).  Per path constraint j:
    ``order[j]`` (k, 0 for one on the controls; None where no derivative up to the n-th
    has a control), ``law_controls[j]`` (the controls in g⁽ᵏ⁾),
    ``g_x[j]`` (g(x), None for one on the controls), ``grad[j]`` (∇ₓg, numpy), ``gdot[j]``
    (g' of x, order 2 or more), ``tangency[j]`` ([g, …, g⁽ᵏ⁻¹⁾] of x), and for order 1
    ``S[j]``, ``S_grad[j]`` (scalar), ``s1[j][i]`` ([S⁽¹⁾, ∂S⁽¹⁾/∂u_i] of (x, u) for each
    law control i) and ``s1_x[j]`` (∇ₓS⁽¹⁾ of (x, u)).  ``g``: all path constraints of
    (x, u), ``g_each`` each; ``psi``: all terminal ones of x, ``psi_each``/``psi_grad`` each
    (``g_each`` and ``psi_each`` are :func:`constraint_values`'); ``f``, ``fx``:
    the dynamics (scalar) and their state Jacobian (numpy) of (x, u); ``affine_controls``:
    toc_cli.model.polytope.affine_control_constraints."""

    g: object
    g_each: tuple
    g_x: tuple
    grad: tuple
    gdot: tuple
    tangency: tuple
    order: tuple
    law_controls: tuple
    S: tuple
    S_grad: tuple
    s1: tuple
    s1_x: tuple
    psi: object
    psi_each: tuple
    psi_grad: tuple
    f: object
    fx: object
    affine_controls: tuple | None


def constraint_kit(problem) -> ConstraintKit:
    """The :class:`ConstraintKit` of ``problem`` (its functions from the derivation cache's
    memory or disk, else derived)."""
    parts = ["constraint kit", *problem.cache_key, constraints_key(problem)]
    return _kit(problem, compiled_set(parts, lambda: _derive(problem)))


def constraint_values(problem) -> tuple[tuple, tuple]:
    """(g_j(x, u) per path constraint, ψ_j(x) per terminal one): the values only, an entry
    of their own, for the checks that need no derivative (the replay's constraint report,
    a start already at the target) and so do not derive the whole :func:`constraint_kit`."""
    parts = ["constraint values", *problem.cache_key, constraints_key(problem)]

    def build():
        xs, us = list(problem.x_syms), list(problem.u_syms)
        items = {f"g{j}": ([*xs, *us], c.g, "numpy", False, {}) for j, c in enumerate(problem.path_constraints)}
        items.update({f"psi{j}": (xs, c.g, "numpy", False, {}) for j, c in enumerate(problem.final_constraints)})
        return items

    fns = compiled_set(parts, build)
    return (tuple(fns[f"g{j}"][1] for j in range(len(problem.path_constraints))),
            tuple(fns[f"psi{j}"][1] for j in range(len(problem.final_constraints))))


def _kit(problem, fns: dict) -> ConstraintKit:
    facts = fns["f"][0]["facts"]
    npath, nfinal = len(problem.path_constraints), len(problem.final_constraints)

    def raw(name):
        return fns[name][1] if name in fns else None

    def scalar(name):
        return scalar_from(fns[name]) if name in fns else None

    order = tuple(facts["order"])
    g_each, psi_each = constraint_values(problem)
    return ConstraintKit(
        g=raw("g"), g_each=g_each,
        g_x=tuple(raw(f"gx{j}") for j in range(npath)), grad=tuple(raw(f"grad{j}") for j in range(npath)),
        gdot=tuple(raw(f"gdot{j}") for j in range(npath)), tangency=tuple(raw(f"tan{j}") for j in range(npath)),
        order=order, law_controls=tuple(tuple(v) for v in facts["law_controls"]),
        S=tuple(scalar(f"S{j}") for j in range(npath)), S_grad=tuple(scalar(f"Sg{j}") for j in range(npath)),
        s1=tuple({int(i): scalar(f"s1_{j}_{i}") for i in facts["law_controls"][j] if order[j] == 1}
                 for j in range(npath)),
        s1_x=tuple(scalar(f"s1x{j}") for j in range(npath)),
        psi=raw("psi"), psi_each=psi_each,
        psi_grad=tuple(raw(f"psig{j}") for j in range(nfinal)),
        f=scalar_from(fns["f"]), fx=raw("fx"),
        affine_controls=None if facts["affine_controls"] is None else tuple(facts["affine_controls"]))


def _derive(problem) -> dict:
    """The compiled_set items of :func:`constraint_kit` (imports sympy: a cache miss)."""
    from .polytope import affine_control_constraints

    xs, us = list(problem.x_syms), list(problem.u_syms)
    xu = [*xs, *us]

    def num(args, exprs):
        return (args, exprs, "numpy", False, {})

    items = {"g": num(xu, [c.g for c in problem.path_constraints] or [0]),
             "psi": num(xs, [c.g for c in problem.final_constraints] or [0]),
             "fx": num(xu, sp.Matrix(list(problem.dynamics)).jacobian(xs))}
    order, law_controls = [], []
    for j, c in enumerate(problem.path_constraints):
        try:
            d = time_derivatives(problem, c.g)
        except NoBoundaryLaw:
            d = None
        order.append(None if d is None else len(d) - 1)
        law_controls.append([] if d is None else [i for i, u in enumerate(us) if u in d[-1].free_symbols])
        if d is not None:
            items[f"tan{j}"] = num(xs, d[:-1] or [0])
        if c.uses(problem.controls):
            continue
        items[f"gx{j}"] = num(xs, c.g)
        items[f"grad{j}"] = num(xs, [sp.diff(c.g, x) for x in xs])
        if d is None:
            continue
        if len(d) > 2:
            items[f"gdot{j}"] = num(xs, d[1])
        if len(d) == 2:
            s1 = d[1]
            items[f"S{j}"] = scalar_item(xs, [c.g])
            items[f"Sg{j}"] = scalar_item(xs, [sp.diff(c.g, x) for x in xs])
            items[f"s1x{j}"] = scalar_item(xu, [sp.diff(s1, x) for x in xs])
            for i in law_controls[-1]:
                items[f"s1_{j}_{i}"] = scalar_item(xu, [s1, sp.diff(s1, us[i])])
    for j, c in enumerate(problem.final_constraints):
        items[f"psig{j}"] = num(xs, [sp.diff(c.g, x) for x in xs])
    affine = affine_control_constraints(problem)
    f_args, f_exprs, modules, cse, meta = scalar_item(xu, list(problem.dynamics))
    items["f"] = (f_args, f_exprs, modules, cse,
                  {**meta, "facts": {"order": order, "law_controls": law_controls,
                                     "affine_controls": None if affine is None else list(affine)}})
    return items


def boundary_law(problem, pattern: tuple, riding: tuple):
    """The boundary control of an arc riding the path constraints ``riding`` (indices):
    ``pattern`` holds per control its value on the arc, None where the riding constraints
    fix it (solved from g_j⁽ᵏ⁾ = 0), or "free" for a free constant (a parameter).  Returns
    (scalar function of (*x, *the free constants) -> the solved controls, "") or (None, why
    there is none)."""
    parts = ["boundary law", *problem.cache_key, constraints_key(problem), repr(tuple(pattern)),
             repr(tuple(riding))]
    item = compiled_set(parts, lambda: _derive_law(problem, pattern, riding))["law"]
    none = item[0].get("none")
    if not none:
        return scalar_from(item), ""
    # the reason names this problem's constraints (the entry is shared by every problem
    # whose constraints have the same expressions, however they are written)
    texts = [problem.path_constraints[j].text for j in riding]
    if none.get("no_law") is not None:
        return None, f"{problem.path_constraints[none['no_law']].text}: no derivative contains a control"
    return None, f"the boundary control of {texts} is not unique in closed form ({none['solutions']} solutions)"


def _derive_law(problem, pattern, riding) -> dict:
    """(A cache miss.)  The compiled_set item of :func:`boundary_law`."""
    xs, us = list(problem.x_syms), list(problem.u_syms)
    params = [us[i] for i, v in enumerate(pattern) if v == "free"]
    unknowns = [us[i] for i, v in enumerate(pattern) if v is None]

    def none(why: dict) -> dict:
        return {"law": (xs + params, [0], "math", False, {"modules": "math", "k": 1, "none": why})}

    subs = {us[i]: sp.Float(v) for i, v in enumerate(pattern) if v is not None and v != "free"}
    eqs = []
    for j in riding:
        c = problem.path_constraints[j]
        try:
            d = time_derivatives(problem, c.g)
        except NoBoundaryLaw:
            return none({"no_law": int(j)})
        eqs.append(d[-1].xreplace(subs))
    exprs = []
    if unknowns:
        sol = sp.solve(eqs, unknowns, dict=True)
        if len(sol) != 1 or any(u not in sol[0] for u in unknowns):
            return none({"solutions": len(sol)})
        exprs = [sol[0][u] for u in unknowns]
    return {"law": scalar_item(xs + params, exprs or [0])}
