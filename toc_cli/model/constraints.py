"""Path and terminal constraints of a problem file (``constraints:``, ``final_constraints:``).

Each item is a comparison chain of expressions, ``a <= b``, ``a >= b``, ``lo <= e <= hi`` (and
``a == b`` in ``final_constraints`` only).  Every link of a chain becomes one
:class:`Constraint` in the normal form g ≤ 0 (or g = 0): ``a <= b`` is g = a − b.  The
expressions are parsed by the same safe parser as the dynamics
(:func:`toc_cli.model.expr.parse_expression`); the comparison operators are split off
first, at parenthesis depth 0, so that no comparison ever reaches the parser.

A path constraint holds for every t in [0, tf]; it is a *state* constraint when g depends on
the states only (its order is the number of time derivatives along f until a control
appears, Bryson & Ho §3.11), a *mixed* one when g depends on a control.  A terminal
constraint ψ(x(tf)) ≤ 0 or = 0 is on the states only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import InputError
from ..lazy import sympy as sp

#: Items of one constraints list (each a chain of at most MAX_LINKS comparisons).
MAX_ITEMS, MAX_LINKS = 64, 4
_OPS = ("<=", ">=", "==", "<", ">")


@dataclass(frozen=True, eq=False)
class Constraint:
    """One link g ≤ 0 (or g = 0 with ``equality``) of the item at ``key`` (``constraints.0``),
    whose text is ``text``.  ``scale`` is the size against which a violation is measured:
    max(1, |constant side|) (a limit |v| ≤ 0.07 is violated by 1e-9 relative, not absolute,
    when scale = 1; see ``toc_cli.check.constraints``).

    ``names`` (the names of g's free symbols) and ``sig`` (g's ``srepr``, what fixes every
    derivation from g: the derivation cache's key of toc_cli.model.constraint_kit) are
    plain data computed from g, so that a constraint read from the parse snapshot answers
    them without parsing its text.  Two links are equal where their key, text, ``sig``,
    kind and scale are (a snapshot's link and the parse's too)."""

    key: str
    text: str
    g: sp.Expr
    equality: bool = False
    scale: float = 1.0
    names: tuple[str, ...] = field(init=False)
    sig: str = field(init=False)

    def __post_init__(self):
        object.__setattr__(self, "names", tuple(sorted(str(s) for s in self.g.free_symbols)))
        object.__setattr__(self, "sig", sp.srepr(self.g))

    def _id(self) -> tuple:
        return self.key, self.text, self.sig, bool(self.equality), float(self.scale)

    def __eq__(self, other) -> bool:
        return isinstance(other, Constraint) and self._id() == other._id()

    def __hash__(self) -> int:
        return hash(self._id())

    def uses(self, names) -> bool:
        """g depends on one of ``names`` (strings, or symbols: compared by name)."""
        return bool(set(self.names) & {str(s) for s in names})


def constraints_key(problem) -> str:
    """What fixes every derivation from the problem's constraints: each link's g (its
    ``srepr``) and kind, path and terminal ones apart."""
    return repr([[(c.sig, c.equality) for c in problem.path_constraints],
                 [(c.sig, c.equality) for c in problem.final_constraints]])


def split_chain(text: str, key: str) -> tuple[list[str], list[str]]:
    """The operands and the operators of a comparison chain, split at depth 0."""
    parts, ops, depth, start, i = [], [], 0, 0, 0
    while i < len(text):
        c = text[i]
        if c in "([":
            depth += 1
        elif c in ")]":
            depth -= 1
        elif depth == 0 and text.startswith("!=", i):
            raise InputError(key, "'!=' is not a constraint (use <=, >= or ==)")
        elif depth == 0 and c in "<>=":
            op = next(o for o in _OPS + ("=",) if text.startswith(o, i))
            if op == "=":
                raise InputError(key, "a single '=' is not a comparison (use ==, <= or >=)")
            parts.append(text[start:i])
            ops.append(op)
            i += len(op)
            start = i
            continue
        i += 1
    parts.append(text[start:])
    if not ops:
        raise InputError(key, f"{text!r} is not a comparison (write e.g. \"v <= 0.5\" or \"-1 <= v <= 1\")")
    if len(ops) > MAX_LINKS:
        raise InputError(key, f"a chain of {len(ops)} comparisons (limit {MAX_LINKS})")
    return parts, ops


def _scale(a: sp.Expr, b: sp.Expr) -> float:
    for side in (b, a):
        if side.is_number:
            return max(1.0, abs(float(side)))
    return 1.0


def parse_item(text, key: str, parse, *, final: bool) -> list[Constraint]:
    """The links of one item; ``parse(text, key)`` parses one operand (InputError on bad text)."""
    if not isinstance(text, str):
        raise InputError(key, f"must be a comparison written as a string, got {type(text).__name__}")
    parts, ops = split_chain(text, key)
    if len(ops) > 1 and len({o.strip("=") for o in ops}) > 1:
        raise InputError(key, "a chain must run one way (a <= b <= c or a >= b >= c)")
    sides = [parse(p, key) for p in parts]
    out = []
    for a, op, b in zip(sides, ops, sides[1:]):
        if op == "==":
            if not final:
                raise InputError(key, "'==' holds only at tf: an equality is a final_constraints: item "
                                      "(a path constraint is an inequality)")
            if len(ops) > 1:
                raise InputError(key, "'==' cannot be chained")
            out.append(Constraint(key, text, a - b, True, _scale(a, b)))
        elif op in ("<=", "<"):
            out.append(Constraint(key, text, a - b, False, _scale(a, b)))
        else:
            out.append(Constraint(key, text, b - a, False, _scale(b, a)))
    for c in out:
        if not c.g.free_symbols:
            raise InputError(key, f"{text!r} holds or fails whatever the motion: it has no state or control")
    return out
