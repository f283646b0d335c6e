"""``toc check``: validate a problem and show the derived PMP system."""

from __future__ import annotations

from contextlib import nullcontext

import numpy as np
from rich.console import Console
from rich.markup import escape

from ..lazy import sympy as sp
from ..model.interior import angle_controls
from ..model.pmp import derive, is_affine_in_u, linearize, sign_expressions
from ..model.problem import Problem
from ..model.singular import SingularArc, attach_functions, portable_law, singular_law
from ..settings import DEFAULT

#: Largest expression (sympy operations) that ``toc check`` prints in the singular-arc section.
SHOWN_MAX_OPS = 200

#: Line width of ``toc check`` when stdout is not a terminal (a pipe, a file).
PIPE_WIDTH = 100
#: Indentation of continuation lines beyond the ``name = `` of the first.
HANGING = 4


#: Deepest parenthesis level at which an expression too long for one line may wrap.
MAX_BREAK_DEPTH = 3


def _pieces(text: str, room: int) -> list[str]:
    """``text`` cut before `` + `` / `` - `` operators so that the pieces fit in
    ``room`` columns: at the outermost parenthesis level first, deeper (up to
    :data:`MAX_BREAK_DEPTH`) only inside a piece that is still too long.  Never at
    a comma, so a call such as clip(..., -1, 1) stays whole."""
    depth, ops = 0, []
    for i, ch in enumerate(text):
        if text[i:i + 3] in (" + ", " - ") and i > 0:
            ops.append((i, depth))
        depth += (ch in "([{") - (ch in ")]}")

    def split(a, b, d):
        if b - a <= room or d > MAX_BREAK_DEPTH:
            return [(a, b)]
        edges = [a] + [i for i, di in ops if a < i < b and di <= d] + [b]
        return [piece for x, y in zip(edges, edges[1:]) for piece in split(x, y, d + 1)]

    return [text[x:y] for x, y in split(0, len(text), 0)]


def wrap_expression(head: str, text: str, width: int) -> list[str]:
    """``head + text`` wrapped at ``width`` with a hanging indent under the expression;
    continuation lines start with the operator (see :func:`_pieces`)."""
    indent = " " * (len(head) + HANGING)
    lines, line = [], head
    for piece in _pieces(text, max(width - len(indent), 20)):
        if len(line) + len(piece) > width and line != head:
            lines.append(line.rstrip())
            line = indent + piece.lstrip()
        else:
            line += piece
    lines.append(line.rstrip())
    return lines


def _matrix(name: str, M) -> list[str]:
    """``name =`` and the matrix rows, every row indented alike."""
    rows = np.array2string(np.asarray(M, float), precision=4, suppress_small=True, max_line_width=10_000)
    return [f"  {name} ="] + ["    " + r for r in rows.splitlines()]


def describe(problem: Problem, console: Console, singular: bool = True, status=None) -> None:
    """Print the Hamiltonian, costate equations and control law (eqs 7, 9, 18–19), then
    the singular-arc analysis (unless ``singular`` is False: it is symbolic work that can
    take seconds per control; ``status(text)``, a context manager such as
    ``Console.status``, says what runs meanwhile).

    Expressions wrap at the console's width (:data:`PIPE_WIDTH` in a pipe) with a
    hanging indent; the Hamiltonian is written from the same dynamics text as
    the dynamics lines, so a term reads the same in both.  Text from the problem file
    is never read as markup.
    """
    width = console.width if console.is_terminal else PIPE_WIDTH

    def expr(head, e):
        for ln in wrap_expression(head, e if isinstance(e, str) else sp.sstr(e), width):
            console.print(ln, markup=False, highlight=False, soft_wrap=True)

    A, B = linearize(problem)
    vplus = {a: sp.Symbol(f"v+[{a}]") for a in sign_expressions(problem)}
    sys_ = derive(problem, vplus={a: 1.0 for a in vplus}, linear_model=(A, B))
    _header(problem, console)
    console.print("\n[bold]dynamics[/] (BVP model)")
    for s, e in zip(problem.states, sys_.f_sym):
        expr(f"  d{s}/dt = ", e)
    if vplus:
        console.print("  smoothing (eq. 32): " + "; ".join(
            f"sign({a}) ≈ (2/π)·atan(kappa_{j}·{a}), kappa_{j} = {problem.sign_k:g}·max|{a}| of the warm start"
            for j, a in enumerate(vplus)), markup=False)
    console.print("\n[bold]Hamiltonian[/] (eqs 7, 11)")
    energy = " + ".join(f"{sp.sstr(r)}*{sp.sstr(u)}**2" for r, u in zip(sys_.r, sys_.u))
    adjoint = " + ".join(f"{sp.sstr(pi)}*({sp.sstr(e)})" for pi, e in zip(sys_.p, sys_.f_sym) if e != 0)
    expr("  H = ", f"{energy} + {adjoint}")
    console.print("\n[bold]costate equations[/] (eq. 9)")
    for pi, e in zip(sys_.p, sys_.pdot_sym):
        expr(f"  d{pi}/dt = ", e)
    if is_affine_in_u(problem):
        src = "∂f/∂u"
    elif problem.solver.control_law == "secant":
        src = "the secant (f(U⁺) − f(U⁻))/(U⁺ − U⁻) (f is not affine in u; solver.control_law: secant)"
    else:
        src = "the linear model's B (f is not affine in u, §2.3)"
    console.print(f"\n[bold]control law[/] (eq. 18, B from {escape(src)}; saturated by eq. 19)")
    for c, e, (lo, hi) in zip(problem.controls, sys_.uinf_sym, problem.bounds):
        expr(f"  {c} = ", f"clip({sp.sstr(e)}, {lo:g}, {hi:g})")
    console.print(f"\n[bold]linear model[/] ({'given' if problem.linear_model is not None else 'auto: Jacobian at (x0+xf)/2, u = 0'})")
    for ln in _matrix("A", A) + _matrix("B", B):
        console.print(ln, markup=False, highlight=False, soft_wrap=True)
    if not is_affine_in_u(problem):
        describe_interior(problem, console, expr)
    if singular:
        describe_singular(problem, console, width, status)
    else:
        console.print("\n[bold]singular arcs[/] not analysed (--no-singular)")


def _header(problem: Problem, console: Console) -> None:
    """Name, states (and the clock where t appears), controls, ends, loop settings, constraints."""
    console.print(f"[bold]{escape(problem.name)}[/] — {escape(problem.title)}")
    console.print(escape(f"states   {', '.join(problem.states)}"))
    if problem.time_varying:
        console.print(escape("time     t appears in the dynamics: toc adds the clock state t (dt/dt = 1, t(0) = 0, "
                             "t(tf) free). H depends on t, so it is not constant along the solution; the "
                             "free clock's p_t(tf) = 0 makes H(tf) = 0 the transversality condition, and the "
                             "check tests H + p_t ≡ 0"), soft_wrap=True)
    console.print(escape(f"controls {', '.join(f'{c} ∈ [{lo:g}, {hi:g}]' for c, (lo, hi) in zip(problem.controls, problem.bounds))}"))
    console.print(escape(f"x0 = {list(problem.initial)}"))
    console.print(escape(f"xf = {[('free' if v is None else v) for v in problem.final]}"))
    console.print(escape(f"tf0 = {problem.solver.tf0:g}, α = {problem.solver.alpha:g}, δ0 = {problem.solver.delta:g}, "
                         f"β = {problem.solver.beta:g}, R0 = {list(problem.solver.R)}"))
    if problem.constrained:
        describe_constraints(problem, console)
    elif angle_controls(problem):
        names = ", ".join(problem.controls[i] for i in angle_controls(problem))
        console.print(escape(f"\nstages: {names} is an angle (bounds spanning 2π, only in sin and cos), which the "
                             f"loop's linear-model control law cannot represent: the solve starts from the direct "
                             f"candidate and its interior-arc shooting, and runs the Fig. 1 loop only when that "
                             f"answer is not proven"), soft_wrap=True)


def describe_constraints(problem: Problem, console: Console) -> None:
    """Each constraint link in its normal form g ≤ 0 with its order, and which stages apply."""
    from ..model.constraint_kit import NoBoundaryLaw, time_derivatives

    console.print("\n[bold]constraints[/] (g <= 0, or = 0; checked on the whole of [0, tf])")
    u = set(problem.u_syms)
    for c in problem.path_constraints:
        if c.uses(u):
            what = "mixed (order 0): on its boundary arc the control keeps g(x, u) = 0"
        else:
            try:
                k = len(time_derivatives(problem, c.g)) - 1
                what = (f"state constraint of order {k}: on its boundary arc the control keeps d^{k}g/dt^{k} = 0;"
                        f" entry needs {', '.join('g' + chr(39) * i for i in range(k))} = 0")
            except NoBoundaryLaw as exc:
                what = f"state constraint: {exc}"
        console.print(escape(f"  {c.key}: {c.text}  ->  {c.g} <= 0; {what}"), highlight=False, soft_wrap=True)
    for c in problem.final_constraints:
        console.print(escape(f"  {c.key}: {c.text}  ->  {c.g} {'=' if c.equality else '<='} 0 at tf"),
                      highlight=False, soft_wrap=True)
    console.print("  stages: the direct candidate with every constraint, then the interior-arc shooting with "
                  "the terminal multipliers (a control f is not affine in, no path constraint) and the "
                  "junction-time finish; the Fig. 1 loop below does not run on a constrained problem",
                  highlight=False, soft_wrap=True)


def describe_interior(problem: Problem, console: Console, expr) -> None:
    """Print the interior-arc law u_i = argmin H of every control f is not affine in
    (toc_cli.model.interior), as the exact finish uses it."""
    from ..model.interior import interior_laws

    console.print("\n[bold]interior arcs[/] (time-optimal H = 1 + pᵀf minimized over the bounds, eq. 10)")
    for i, law in interior_laws(problem).items():
        c = problem.controls[i]
        what = ("an angle: the minimizer on the circle, always admissible" if law.angle else
                f"{law.kind}; where the minimum is outside [{law.bounds[0]:g}, {law.bounds[1]:g}] the arc saturates")
        console.print(escape(f"  {c}: {what}"), highlight=False)
        expr("    ", law.expression)


def describe_singular(problem: Problem, console: Console, width: int = PIPE_WIDTH, status=None) -> None:
    """Print each control's switching function σ_i = pᵀg_i and its singular law, order and the
    generalized Legendre–Clebsch quantity (toc_cli.model.singular), or why there is none.

    The controls' laws are derived in child processes, as many at once as there are cores
    (each bounded by ``singular.check_seconds`` seconds); each control's lines are printed,
    in order, as soon as its law is in; ``status(text)`` (a context manager) is entered
    around each wait, saying which control it is."""
    console.print("\n[bold]singular arcs[/] (time-optimal H = 1 + pᵀf, σ_i = ∂H/∂u_i, other controls "
                  "held constant)")
    if not is_affine_in_u(problem):
        console.print("  not analysed: f is not affine in u, so σ_i = ∂H/∂u_i depends on u")
        return
    laws = _LawsAhead(problem)
    for i, c in enumerate(problem.controls):
        what = (f"deriving the singular-arc law of {c} ({i + 1} of {problem.m}; symbolic, "
                f"at most {DEFAULT.singular.check_seconds:g} s)")
        with (status(what) if status is not None else nullcontext()):
            arc = laws.get(i)
        for head, text in _singular_lines(arc):
            for ln in (wrap_expression(head, text, width) if text else [head]):
                console.print(ln, markup=False, highlight=False, soft_wrap=True)


class _LawsAhead:
    """The singular laws of a problem's controls derived ahead in forked children (one per
    core at a time, toc_cli.background); a law whose child fails is derived here."""

    def __init__(self, problem: Problem):
        import os

        self.problem, self.jobs = problem, {}
        self.ahead = max(1, min(os.cpu_count() or 1, 4))
        for i in range(min(self.ahead, problem.m)):
            self._start(i)

    def _start(self, i: int) -> None:
        from ..background import Background

        if i < self.problem.m and i not in self.jobs:
            self.jobs[i] = Background(portable_law, self.problem, i, failed=lambda reason: None,
                                      timeout=DEFAULT.singular.check_seconds + 30.0)

    def get(self, i: int) -> SingularArc:
        self._start(i)
        got = self.jobs.pop(i).result()
        self._start(i + self.ahead)
        return attach_functions(got) if got is not None else singular_law(self.problem, i)


def _shown(e: sp.Expr) -> str:
    n = sp.count_ops(e)
    return str(e) if n <= SHOWN_MAX_OPS else f"(an expression of {n} operations, not shown)"


def _singular_lines(arc: SingularArc) -> list[tuple[str, str]]:
    """(head, expression) pairs of one control's singular-arc lines (expression '' for text)."""
    c = arc.control
    lines = [(f"  {c}: σ = ", _shown(arc.switching))]
    if arc.law is None or not arc.exists:
        return lines + [(f"    {arc.reason}", "")]
    q = arc.order
    kind = " (constant: a singular arc is a fixed-value arc, like a bang arc)" if arc.constant else ""
    lines.append((f"    singular law, order {q}{kind}:", ""))
    lines.append((f"      {c} = ", _shown(arc.law)))
    lines.append(("    on the arc:", ""))
    lines += [("      0 = ", _shown(e)) for e in arc.derivatives]
    lines.append(("    generalized Legendre–Clebsch (Kelley), ≥ 0 on a minimizing arc:", ""))
    lines.append((f"      (−1)^{q} ∂/∂{c} d^{2 * q}σ/dt^{2 * q} = ", _shown(arc.glc)))
    return lines
