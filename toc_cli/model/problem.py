"""Problem file (version 1): safe YAML loading, ``--set`` overrides, validation.

The result is a frozen :class:`Problem`.  Every error is an
:class:`~toc_cli.errors.InputError` naming the dotted YAML key and, where the
YAML loader knows it, the line.
"""

from __future__ import annotations

import functools
import json
import keyword
import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from ..deadline import MAX_SECONDS
from ..errors import InputError, UnsolvableError
from ..lazy import sympy as sp
from .admissible import controls_admissible, initial_admissible, target_admissible
from .constraints import MAX_ITEMS, Constraint, parse_item
from .expr import RESERVED, _scope_text, _sym, parse_constant, parse_expression

#: Largest problem file accepted, in bytes.
MAX_FILE_BYTES = 1_000_000

_NAME_RE = re.compile(r"^[A-Za-z0-9_-]+$")
_IDENT_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")

TOP_KEYS = {
    "name", "title", "states", "controls", "constants", "definitions", "dynamics",
    "bounds", "initial", "final", "linear_model", "smoothing", "solver", "literature", "units",
    "constraints", "final_constraints",
}
REQUIRED_KEYS = ("name", "states", "controls", "dynamics", "bounds", "initial")
#: Path and terminal constraints on expressions (toc_cli.model.constraints); the messages
#: point to them where a user reaches for one (a state in bounds:, an expression in final:).
PATH_CONSTRAINTS, FINAL_CONSTRAINTS = "constraints", "final_constraints"


@dataclass(frozen=True)
class SolverSettings:
    """The Fig. 1 loop parameters (paper §4 defaults) and collocation settings.

    Attributes
    ----------
    tf0 : float
        Initial final time t_f^(0).
    alpha : float
        Accuracy α: the loop stops when δ <= α.
    delta : float
        Initial decrement δ^(0) = 6^6·1e-5.
    beta : float
        Reduction rate β of δ.
    R : tuple of float, length m
        Initial diagonal of R (eq. 11).
    tol : float
        Relative collocation residual tolerance passed to ``solve_bvp``.
    max_nodes : int
        Mesh cap for one BVP solve.
    control_law : str
        B of the control law (eq. 18) when f is not affine in u: ``linear_model``
        (the linear model's B, paper §2.3) or ``secant`` (per control
        (f(x, U⁺) − f(x, U⁻))/(U⁺ − U⁻), the others at mid-range).  No effect
        when f is affine in u (B = ∂f/∂u).
    time_limit : float
        Wall-clock seconds the whole solve may take (``--time-limit`` wins).
    """

    tf0: float
    alpha: float = 1.0e-5
    delta: float = 0.46656
    beta: float = 6.0
    R: tuple[float, ...] = ()
    tol: float = 1.0e-3
    max_nodes: int = 4000
    control_law: str = "linear_model"
    time_limit: float = 600.0


SOLVER_DEFAULTS = {"alpha": 1.0e-5, "delta": 0.46656, "beta": 6.0, "tol": 1.0e-3, "max_nodes": 4000,
                   "time_limit": 600.0}
#: Most states and controls of a problem (a solve beyond them would take hours: README, limits).
MAX_STATES = 40
MAX_CONTROLS = 20
#: Largest expression (nodes of its tree) that a definition may expand to once the
#: definitions it uses are substituted: the PMP derivation differentiates it twice.
MAX_TREE_NODES = 20_000
#: Smallest ``solver.max_nodes`` accepted (mesh nodes of one BVP solve).
MIN_MAX_NODES = 10
#: Entry of the diagonal of R (eq. 11) for each control when ``solver.R`` is absent.
DEFAULT_R = 1
#: k of the eq. 32 smoothing (2/π)·atan(k·v⁺·v) of sign() when ``smoothing.sign`` is absent.
DEFAULT_SIGN_K = 100
#: The key of ``units`` that names the unit of time (not a state or control).
TIME_KEY = "t"
#: Longest unit string accepted in ``units`` (a unit, not a description).
MAX_UNIT_CHARS = 40


@dataclass(frozen=True)
class Problem:
    """A validated time-optimal control problem.

    ``dynamics`` are sympy expressions in the state and control symbols with
    constants and definitions substituted.  ``final`` holds a value per
    state, ``None`` where the state is free at tf.  ``units`` maps state
    names, control names and ``t`` (time) to unit strings; names without a
    unit are absent.
    """

    name: str
    title: str
    states: tuple[str, ...]
    controls: tuple[str, ...]
    constants: dict[str, float]
    dynamics: tuple[sp.Expr, ...]
    bounds: tuple[tuple[float, float], ...]
    initial: tuple[float, ...]
    final: tuple[float | None, ...]
    linear_model: tuple[np.ndarray, np.ndarray] | None
    sign_k: float
    solver: SolverSettings
    literature: tuple[dict, ...]
    source_text: str = ""
    path: str = ""
    data: dict = field(default_factory=dict)
    definitions: tuple[tuple[str, sp.Expr], ...] = ()
    units: dict[str, str] = field(default_factory=dict)
    path_constraints: tuple[Constraint, ...] = ()
    final_constraints: tuple[Constraint, ...] = ()
    #: Norm bounds solved in polar form: (u_a, u_b, norm control, angle control, radius).
    polar: tuple = ()
    #: The dynamics with the constants kept as symbols (:class:`Parametric`), or None.
    parametric: "Parametric | None" = None

    @property
    def constraints(self) -> tuple[Constraint, ...]:
        """Path and terminal constraints together."""
        return self.path_constraints + self.final_constraints

    @property
    def constrained(self) -> bool:
        return bool(self.path_constraints or self.final_constraints)

    @property
    def n(self) -> int:
        return len(self.states)

    @property
    def m(self) -> int:
        return len(self.controls)

    @property
    def x_syms(self) -> tuple[sp.Symbol, ...]:
        return tuple(sp.Symbol(s, real=True) for s in self.states)

    @property
    def u_syms(self) -> tuple[sp.Symbol, ...]:
        return tuple(sp.Symbol(c, real=True) for c in self.controls)

    @property
    def fixed(self) -> tuple[int, ...]:
        """Indices of the states fixed at tf."""
        return tuple(i for i, v in enumerate(self.final) if v is not None)

    @property
    def expected(self) -> dict | None:
        """The literature entry marked ``expect: true`` (tf, rtol, method), or None."""
        return next((e for e in self.literature if e.get("expect")), None)

    @property
    def time_varying(self) -> bool:
        """``t`` appears in the dynamics: the last state is the clock t (t' = 1) added for it."""
        return bool(self.states) and self.states[-1] == TIME_KEY and TIME_KEY not in (self.data.get("states") or ())

    @property
    def time_unit(self) -> str | None:
        """The unit of time from ``units.t``, or None."""
        return self.units.get(TIME_KEY)

    @cached_property
    def cache_key(self) -> tuple[str, str, str]:
        """What fixes every derivation from the dynamics (the derivation cache's key): the
        dynamics' ``srepr``, the state and control names; computed once per problem (read
        from the parse snapshot when the dynamics are deferred)."""
        if isinstance(self.dynamics, Deferred):
            return self.dynamics.key
        return sp.srepr(list(self.dynamics)), repr(self.states), repr(self.controls)

    @property
    def params(self) -> "Parametric | None":
        """:attr:`parametric` when it is this problem's own (the dynamics were not replaced
        since the parse, e.g. by eq. 32's smoothing), else None."""
        p = self.parametric
        return p if p is not None and p.of == self.cache_key[0] else None

    @property
    def derivation(self) -> tuple[tuple[str, ...], Sequence, dict[str, float]]:
        """What a derivation that only differentiates and compiles f reads, as (key,
        dynamics, values to bind): :attr:`params`' where there are (one cache entry for
        every value of the constants), else (:attr:`cache_key`, :attr:`dynamics`, {})."""
        p = self.params
        return (self.cache_key, self.dynamics, {}) if p is None else (p.key, p.dynamics, p.values)

    @property
    def uses_sign(self) -> bool:
        if isinstance(self.dynamics, Deferred):
            return self.dynamics.meta["sign_count"] > 0
        return any(e.has(sp.sign) for e in self.dynamics)

    def known(self, name: str):
        """A fact about the dynamics that the parse snapshot recorded (``affine``: f is affine
        in u; ``sign_count``: the distinct sign() arguments; ``couplings``: the states each
        rate depends on), or None where it must be derived."""
        return self.dynamics.meta.get(name) if isinstance(self.dynamics, Deferred) else None

    @property
    def starts_at_target(self) -> bool:
        """x0 meets every fixed final state (to 1e-12 relative) and every terminal constraint:
        tf = 0 is the answer."""
        if not all(f is None or abs(f - x) <= 1e-12 * max(1.0, abs(x)) for x, f in zip(self.initial, self.final)):
            return False
        if not self.final_constraints:
            return True
        from .constraint_kit import constraint_values

        with np.errstate(all="ignore"):
            for c, psi in zip(self.final_constraints, constraint_values(self)[1]):
                try:
                    v = complex(np.asarray(psi(*self.initial)).ravel()[0])
                except (ArithmeticError, ValueError, TypeError):
                    return False
                if not (np.isfinite(v) and v.imag == 0) or (abs(v.real) if c.equality else v.real) > 1e-12 * c.scale:
                    return False
        return True

    @property
    def boundary_max(self) -> float:
        """max(|x0|, |x_f|) over all initial and fixed final values: the state scale."""
        return max([abs(v) for v in self.initial] + [abs(v) for v in self.final if v is not None])


#: Prefix of the symbols toc adds to cached derivations (a declared name with it turns them off).
INTERNAL_PREFIX = "_toc_"
#: Prefix of the symbols that stand for the constants in :class:`Parametric` dynamics.
PARAM_PREFIX = INTERNAL_PREFIX + "c_"
#: Prefix of the symbols of eq. 32's steepness κ_j in the smoothed model's Parametric dynamics.
KAPPA_PREFIX = INTERNAL_PREFIX + "k_"


def declares_internal_names(problem: "Problem") -> bool:
    """Some declared name (state, control, constant, definition) starts with
    :data:`INTERNAL_PREFIX`, so toc's own symbols could clash with it."""
    defs = problem.data.get("definitions") if isinstance(problem.data, dict) else None
    names = (*problem.states, *problem.controls, *problem.constants, *(defs if isinstance(defs, dict) else ()))
    return any(str(n).startswith(INTERNAL_PREFIX) for n in names)


@dataclass(frozen=True)
class Parametric:
    """The dynamics with the constants kept as symbols, so that the derivations that only
    differentiate and compile them (the PMP system of eqs 7-11 and 18, the flow, the
    replay, the direct candidate's f) are cached once for every value of the constants: a
    ``--set`` of a constant, a sweep over one or a batch of variants reuses them.

    ``dynamics`` are the expressions in the state, control and constant symbols
    (``PARAM_PREFIX`` + name); ``key`` is what fixes them (their ``srepr``, the state and
    control names); ``values`` maps each constant symbol's name to its value, bound into
    the compiled functions (never part of a key); ``of`` is the numeric dynamics' key, so
    a problem whose dynamics were replaced does not use it (:attr:`Problem.params`).

    Made only where nothing the solver branches on depends on the values: the constants'
    values substituted give the parsed dynamics exactly, each expression keeps its free
    symbols, f stays affine in u or not, and no sign() argument holds a constant (a
    constant of 0 that removes a term, or a u² term, keeps the numeric derivation)."""

    dynamics: tuple
    key: tuple[str, str, str]
    values: dict[str, float]
    of: str


def _parametric(ctx: "_Ctx", problem: Problem, constants: dict[str, float], definitions_raw: dict,
                clock: bool) -> Parametric | None:
    """:class:`Parametric` of a parsed problem, or None (no constant in the dynamics, or a
    value the structure depends on; see its docstring)."""
    if problem.constrained or problem.polar or not constants:
        return None
    csyms = {k: sp.Symbol(PARAM_PREFIX + k, real=True) for k in constants}
    if declares_internal_names(problem):
        return None
    parse, def_syms = _expression_parser(ctx, problem.states[: len(problem.states) - clock], problem.controls,
                                         constants, definitions_raw, symbols=csyms)
    _, def_subs = _definitions(ctx, definitions_raw, def_syms, parse)
    dyn = _dynamics(ctx, problem.data, problem.states[: len(problem.states) - clock], problem.controls,
                    parse, def_subs)
    if clock:
        dyn = dyn + (sp.Integer(1),)
    used = set().union(*(e.free_symbols for e in dyn)) & set(csyms.values())
    if not used:
        return None
    numbers = {csyms[k]: _sym(v) for k, v in constants.items()}
    for e, num in zip(dyn, problem.dynamics):
        if e.xreplace(numbers) != num or (e.free_symbols - used) != num.free_symbols:
            return None
        if not _same_atoms(e, num, used, numbers):
            return None
        if any(a.free_symbols & used for a in e.atoms(sp.sign)) or e.atoms(sp.sign) != num.atoms(sp.sign):
            return None
    for c in problem.u_syms:          # affine in each control at these values only (a u² term of 0)
        if not _affine(dyn, (c,), problem.u_syms) and _affine(problem.dynamics, (c,), problem.u_syms):
            return None
    values = {str(s): float(constants[k]) for k, s in csyms.items() if s in used}
    return Parametric(dynamics=dyn, key=(_srepr(dyn), repr(problem.states), repr(problem.controls)),
                      values=values, of=problem.cache_key[0])


def _same_atoms(e, num, consts: set, numbers: dict) -> bool:
    """The template ``e`` and the parsed ``num`` have the same powers and functions of the
    states and controls once the values are in (a value that simplifies one away, e.g.
    ``v**p`` with p = 1 or ``c*v*abs(v)`` with c = 0, would leave the template with
    derivatives the numeric dynamics do not have: 0/0 at v = 0, DiracDelta), and no constant
    is an exponent of a state or control (sympy differentiates x**k as k*x**k/x, 0/0 at x = 0)."""
    def varying(expr):
        return {a for a in expr.atoms(sp.Pow, sp.Function) if a.free_symbols - consts}

    atoms = varying(e)
    if any(isinstance(a, sp.Pow) and a.exp.free_symbols & consts for a in atoms):
        return False
    return {a.xreplace(numbers) for a in atoms} == varying(num)


def _affine(dynamics, controls, u_syms) -> bool:
    """No ∂f/∂c (c in ``controls``) holds a control of ``u_syms``."""
    u = set(u_syms)
    return not any(u & sp.diff(e, c).free_symbols for e in dynamics for c in controls)


@functools.lru_cache(maxsize=64)
def _srepr(dynamics: tuple) -> str:
    """``srepr`` of a tuple of expressions, once per process (the Parametric dynamics of every
    point of a sweep over the constants are the same expressions)."""
    return sp.srepr(list(dynamics))


def load_yaml_text(text: str) -> tuple[Any, dict[str, int]]:
    """Parse YAML text without aliases; return (data, {dotted key: line})
    (:func:`toc_cli.model.yaml_text.load_yaml_text`, imported on first use: a solve read
    from its parse snapshot parses no YAML)."""
    from .yaml_text import load_yaml_text as load

    return load(text)


#: Seconds a pipe given as the problem file may stay silent before the read gives up.
PIPE_SECONDS = 10.0


def read_problem_text(path: str | Path) -> str:
    """The problem file's text: a regular file or a pipe (``<(...)``), at most
    ``MAX_FILE_BYTES`` (a pipe is read to that bound, and each wait for more is bounded
    by ``PIPE_SECONDS``); a device is refused."""
    import stat

    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise InputError("", f"cannot read {path}: {exc.strerror}") from None
    if p.is_dir():
        raise InputError("", f"{path} is a directory, not a problem file")
    if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode):
        raise InputError("", f"{path} is a device, not a problem file")
    if st.st_size > MAX_FILE_BYTES:
        raise InputError("", f"{path} is {st.st_size} bytes (limit {MAX_FILE_BYTES})")
    try:
        raw = p.read_bytes() if stat.S_ISREG(st.st_mode) else _read_pipe(p)
    except OSError as exc:
        raise InputError("", f"cannot read {path}: {exc.strerror or exc}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise InputError("", f"{path} has more than {MAX_FILE_BYTES} bytes (the limit)")
    if b"\x00" in raw:
        raise InputError("", f"{path} is binary, not a YAML problem file")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError("", f"{path} is not UTF-8 text") from None


def _read_pipe(p: Path) -> bytes:
    """At most ``MAX_FILE_BYTES`` + 1 bytes of a pipe, each wait bounded (a FIFO that no
    process writes reads as empty, at once)."""
    import os
    import select

    fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK)
    chunks, n = [], 0
    try:
        while n <= MAX_FILE_BYTES:
            ready, _, _ = select.select([fd], [], [], PIPE_SECONDS)
            if not ready:
                raise InputError("", f"{p}: nothing came through the pipe within {PIPE_SECONDS:g} s")
            try:
                got = os.read(fd, min(65536, MAX_FILE_BYTES + 1 - n))
            except BlockingIOError:
                continue
            if not got:
                break
            chunks.append(got)
            n += len(got)
    finally:
        os.close(fd)
    return b"".join(chunks)


def parse_override(item: str) -> tuple[str, Any]:
    """``KEY=VALUE`` from ``--set``; VALUE is read as a YAML scalar or flow list."""
    if "=" not in item:
        raise InputError("--set", f"expected KEY=VALUE, got {item!r}")
    key, value = item.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise InputError("--set", f"bad key {key!r}")
    data, _ = load_yaml_text(value) if value.strip() else (None, {})
    return key, data


def apply_overrides(data: dict, overrides: list[tuple[str, Any]]) -> dict:
    """Set dotted keys in a nested mapping (list entries by index)."""
    for key, value in overrides:
        parts = key.split(".")
        node = data
        for depth, part in enumerate(parts):
            last = depth == len(parts) - 1
            where = ".".join(parts[: depth + 1])
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise InputError(key, f"--set: {where} is not an index of the list")
                idx = int(part)
                if last:
                    node[idx] = value
                else:
                    node = node[idx]
            elif isinstance(node, dict):
                if last:
                    node[part] = value
                else:
                    if part not in node or node[part] is None:
                        node[part] = {}
                    node = node[part]
            else:
                raise InputError(key, f"--set: {'.'.join(parts[:depth])} is not a mapping")
    return data


# --------------------------------------------------------------------------- validation


class _Ctx:
    def __init__(self, lines: dict[str, int]):
        self.lines = lines

    def err(self, key: str, msg: str) -> InputError:
        return InputError(key, msg, self._line(key))

    def _line(self, key: str) -> int | None:
        while key:
            if key in self.lines:
                return self.lines[key]
            key = key.rpartition(".")[0]
        return None

    def wrap(self, exc: InputError) -> InputError:
        return exc.with_line(self._line(exc.key))


def _number(ctx: _Ctx, value, key: str, constants=None) -> float:
    try:
        return parse_constant(value, key, constants)
    except InputError as exc:
        raise ctx.wrap(exc) from None


def _name_list(ctx: _Ctx, data: dict, key: str) -> tuple[str, ...]:
    v = data.get(key)
    if not isinstance(v, list) or not v:
        raise ctx.err(key, "must be a non-empty list of names")
    for i, s in enumerate(v):
        _check_ident(ctx, s, f"{key}.{i}")
    return tuple(v)


def _check_ident(ctx: _Ctx, s, key: str):
    if isinstance(s, bool):
        raise ctx.err(key, f"YAML read this name as the boolean {s} (unquoted yes, no, on, off, true and "
                           f"false are booleans): quote it")
    if not isinstance(s, str) or not _IDENT_RE.match(s):
        raise ctx.err(key, f"{s!r} is not a valid name (letters, digits, _; not starting with a digit)")
    if keyword.iskeyword(s):
        raise ctx.err(key, f"name {s!r} is a reserved word of the expression syntax: choose another")
    if s.startswith("__"):
        raise ctx.err(key, f"name {s!r} is not allowed (dunder)")
    if s in RESERVED:
        raise ctx.err(key, f"name {s!r} is reserved (a function or constant)")


def _mapping(ctx: _Ctx, data: dict, key: str, required: bool) -> dict:
    v = data.get(key)
    if v is None:
        if required:
            raise ctx.err(key, "required key is missing")
        return {}
    if not isinstance(v, dict):
        raise ctx.err(key, "must be a mapping")
    return v


def _only_names(ctx: _Ctx, raw: dict, key: str, names, kind: str) -> None:
    """Every key of the mapping ``key`` is one of ``names`` (each a ``kind``: state or control)."""
    for k in raw:
        if k not in names:
            raise ctx.err(f"{key}.{k}", f"{k!r} is not a {kind} ({kind}s: {', '.join(names)})")


def _each_name(ctx: _Ctx, raw: dict, key: str, names, kind: str, what: str):
    """Yield ``(name, raw[name])`` for each of ``names`` in order; fail at the
    first one missing from the mapping ``key`` (lazily, so that an error in an
    earlier entry is reported first)."""
    for s in names:
        if s not in raw:
            raise ctx.err(key, f"{kind} {s!r} has no {what}")
        yield s, raw[s]


def _named_entries(ctx: _Ctx, data: dict, key: str, names, kind: str, what: str):
    """The required mapping ``key`` with one entry per name and no other key:
    its ``(name, value)`` pairs in the order of ``names``."""
    raw = _mapping(ctx, data, key, True)
    _only_names(ctx, raw, key, names, kind)
    return _each_name(ctx, raw, key, names, kind, what)


def build_problem(data: Any, lines: dict[str, int] | None = None, source_text: str = "",
                  path: str = "") -> Problem:
    """Validate parsed YAML data and build a :class:`Problem`.

    The sections are checked in this order, so that of several errors the
    first one in this order is reported: top-level keys, name and title,
    names, constants, definitions, dynamics, bounds, initial and final,
    linear model, smoothing, solver, literature, units.
    """
    ctx = _Ctx(lines or {})
    _check_top_keys(ctx, data)
    name, title = _name_and_title(ctx, data)
    states, controls, constants_raw, definitions_raw = _declared_names(ctx, data)
    constants = _constants(ctx, constants_raw)
    parse, def_syms = _expression_parser(ctx, states, controls, constants, definitions_raw)
    definitions, def_subs = _definitions(ctx, definitions_raw, def_syms, parse)
    dynamics = _dynamics(ctx, data, states, controls, parse, def_subs)
    path_c, final_c = _constraints(ctx, data, controls, parse, def_subs)
    norms = _norm_bounds(path_c, controls, data)
    bounds = _bounds(ctx, data, controls, constants, states, {c: r for pair, r, _ in norms for c in pair})
    initial, final = _initial_final(ctx, data, states, constants)
    linear_model = _linear_model(ctx, data, len(states), len(controls), constants)
    sign_k = _sign_k(ctx, data, constants)
    solver = _solver_settings(ctx, data, len(controls), constants)
    literature = _literature(ctx, data)
    units = _units(ctx, data, states, controls)
    problem = Problem(name=name, title=title, states=states, controls=controls, constants=constants,
                      dynamics=dynamics, bounds=bounds, initial=initial,
                      final=final, linear_model=linear_model, sign_k=sign_k, solver=solver,
                      literature=literature, source_text=source_text, path=path, data=data,
                      definitions=tuple(definitions.items()), units=units, path_constraints=path_c,
                      final_constraints=final_c)
    if norms:
        problem = _polar(problem, norms)
    if TIME_KEY not in states + controls:
        problem = _with_clock(problem)
    initial_admissible(ctx, problem)
    target_admissible(ctx, problem)
    controls_admissible(ctx, problem)
    clock = len(problem.states) - len(states)
    par = _parametric(ctx, problem, constants, definitions_raw, bool(clock))
    if par is None:
        return problem
    out = replace(problem, parametric=par)
    out.__dict__["cache_key"] = problem.cache_key           # the same dynamics (a cached_property)
    return out


def _constraints(ctx: _Ctx, data: dict, controls, parse, def_subs: dict):
    """``constraints:`` and ``final_constraints:`` (toc_cli.model.constraints), definitions
    substituted; a terminal constraint is on the states only."""
    out = []
    u_syms = {sp.Symbol(c, real=True) for c in controls}
    for key, final in ((PATH_CONSTRAINTS, False), (FINAL_CONSTRAINTS, True)):
        items = data.get(key)
        if items is None:
            out.append(())
            continue
        if not isinstance(items, list):
            raise ctx.err(key, 'must be a list of comparisons, e.g. ["-0.5 <= v <= 0.5"]')
        if len(items) > MAX_ITEMS:
            raise ctx.err(key, f"{len(items)} items (limit {MAX_ITEMS})")
        links = []
        for i, item in enumerate(items):
            k = f"{key}.{i}"
            try:
                got = parse_item(item, k, lambda v, kk: parse(v, kk).xreplace(def_subs), final=final)
            except InputError as exc:
                raise ctx.wrap(exc) from None
            if final and any(c.uses(u_syms) for c in got):
                raise ctx.err(k, f"{item!r} has a control: a terminal constraint is on the states at tf")
            if any(c.g.has(sp.sign) for c in got):
                raise ctx.err(k, f"{item!r} has sign(), which a constraint cannot take (it is not "
                                 f"differentiable where it jumps): write each side as its own constraint, "
                                 f"or use abs()")
            links.extend(got)
        out.append(tuple(links))
    return out[0], out[1]


def _norm_bounds(path_c, controls, data: dict) -> list:
    """The path constraints u_a² + u_b² ≤ ρ² on two controls that have no box in bounds,
    or a box of numbers that holds [−ρ, ρ] (the disk implies it: the same feasible set):
    [((u_a, u_b), ρ, constraint)]: solved in polar form (:func:`_polar`)."""
    raw = data.get("bounds") if isinstance(data.get("bounds"), dict) else {}
    u = {c: sp.Symbol(c, real=True) for c in controls}

    def implied(name: str, rho: float) -> bool:
        box = raw.get(name)
        if box is None:
            return True
        ok = (isinstance(box, list) and len(box) == 2
              and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in box))
        return ok and box[0] <= -rho and box[1] >= rho
    out = []
    for c in path_c:
        names = sorted(str(s) for s in c.g.free_symbols)
        if len(names) != 2 or not set(names) <= set(controls):
            continue
        a, b = u[names[0]], u[names[1]]
        poly = sp.Poly(sp.expand(c.g), a, b) if c.g.is_polynomial(a, b) else None
        if poly is None or poly.total_degree() != 2:
            continue
        k = poly.coeff_monomial(a ** 2)
        rest = sp.expand(c.g - k * (a ** 2 + b ** 2))
        if k.is_number and float(k) > 0 and rest.is_number and float(rest) < 0:
            rho = float(sp.sqrt(-rest / k))
            if implied(names[0], rho) and implied(names[1], rho):
                out.append(((names[0], names[1]), rho, c))
    return out


def _polar(p: Problem, norms) -> Problem:
    """A norm bound u_a² + u_b² ≤ ρ² in polar form: the controls u_a = r·cos(θ), u_b = r·sin(θ)
    with r ∈ [0, ρ] and the angle θ ∈ [-π, π] (named ``u_a_u_b_norm`` and ``u_a_u_b_angle``);
    the norm constraint becomes the box of r.  In time-optimal problems affine in u the
    magnitude is bang (r = ρ) and the angle an interior law (the primer vector's direction,
    θ = atan2(−p·b, −p·a))."""
    controls, bounds = list(p.controls), list(p.bounds)
    subs, dropped = {}, set()
    for (a, b), rho, c in norms:
        ia, ib = controls.index(a), controls.index(b)
        r, th = sp.Symbol(f"{a}_{b}_norm", real=True), sp.Symbol(f"{a}_{b}_angle", real=True)
        subs[sp.Symbol(a, real=True)] = r * sp.cos(th)
        subs[sp.Symbol(b, real=True)] = r * sp.sin(th)
        controls[ia], bounds[ia] = str(r), (0.0, rho)
        controls[ib], bounds[ib] = str(th), (-float(sp.pi), float(sp.pi))
        dropped.add(id(c))
    path = tuple(replace(c, g=c.g.xreplace(subs)) for c in p.path_constraints if id(c) not in dropped)
    polar = tuple((a, b, f"{a}_{b}_norm", f"{a}_{b}_angle", rho) for (a, b), rho, _ in norms)
    return replace(p, controls=tuple(controls), bounds=tuple(bounds), path_constraints=path,
                   dynamics=tuple(e.xreplace(subs) for e in p.dynamics), polar=polar,
                   linear_model=None)


def _with_clock(p: Problem) -> Problem:
    """Time-varying dynamics made autonomous: where ``t`` appears in the dynamics, a clock state
    ``t`` with t' = 1, t(0) = 0 and t(tf) free is appended (the standard reduction of a
    non-autonomous problem, Bryson & Ho §3.2 / Pontryagin: the augmented H = H + p_t is
    constant, and 0 for free tf; the free clock gives p_t(tf) = 0, i.e. H(tf) = 0 for the
    original H, the transversality condition of a time-varying problem)."""
    t = sp.Symbol(TIME_KEY, real=True)
    if not any(t in e.free_symbols for e in p.dynamics + tuple(c.g for c in p.constraints)):
        return p
    lm = p.linear_model
    if lm is not None:
        A, B = lm
        lm = (np.pad(A, ((0, 1), (0, 1))), np.pad(B, ((0, 1), (0, 0))))
    return replace(p, states=p.states + (TIME_KEY,), dynamics=p.dynamics + (sp.Integer(1),),
                   initial=p.initial + (0.0,), final=p.final + (None,), linear_model=lm)


def _check_top_keys(ctx: _Ctx, data: Any) -> None:
    """The top level is a mapping of known keys holding every required one."""
    if not isinstance(data, dict):
        raise InputError("", "top level of a problem file must be a mapping")
    for k in data:
        if k not in TOP_KEYS:
            raise ctx.err(k, f"unknown key (allowed: {', '.join(sorted(TOP_KEYS))})")
    for k in REQUIRED_KEYS:
        if k not in data or data[k] is None:
            raise ctx.err(k, "required key is missing")


def _name_and_title(ctx: _Ctx, data: dict) -> tuple[str, str]:
    """``name`` (a file-name-safe identifier) and ``title`` (default: the name)."""
    name = data["name"]
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise ctx.err("name", "must match [A-Za-z0-9_-]+")
    title = data.get("title") or name
    if not isinstance(title, str):
        raise ctx.err("title", "must be a string")
    return name, title


def _declared_names(ctx: _Ctx, data: dict) -> tuple[tuple[str, ...], tuple[str, ...], dict, dict]:
    """States, controls and the raw constants and definitions mappings.

    Every name is a valid identifier and is declared once across the four groups.
    """
    states = _name_list(ctx, data, "states")
    controls = _name_list(ctx, data, "controls")
    if len(states) > MAX_STATES:
        raise ctx.err("states",
                      f"{len(states)} states (limit {MAX_STATES}): the TPBVP has 2n = {2 * len(states)} "
                      f"equations with a dense (2n)² Jacobian at every mesh node, and the derivation and "
                      f"the sensitivities grow as n²; see the README's limits")
    if len(controls) > MAX_CONTROLS:
        raise ctx.err("controls", f"{len(controls)} controls (limit {MAX_CONTROLS}); see the README's limits")
    constants_raw = _mapping(ctx, data, "constants", False)
    definitions_raw = _mapping(ctx, data, "definitions", False)
    seen: dict[str, str] = {}
    for group, names in (("states", states), ("controls", controls),
                         ("constants", list(constants_raw)), ("definitions", list(definitions_raw))):
        for i, s in enumerate(names):
            key = f"{group}.{i}" if group in ("states", "controls") else f"{group}.{s}"
            _check_ident(ctx, s, key)
            if s in seen:
                raise ctx.err(key, f"name {s!r} is already used in {seen[s]}")
            seen[s] = group
    return states, controls, constants_raw, definitions_raw


def _constants(ctx: _Ctx, constants_raw: dict) -> dict[str, float]:
    """Constant values in file order; each may use the constants before it."""
    constants: dict[str, float] = {}
    for k, v in constants_raw.items():
        constants[k] = _number(ctx, v, f"constants.{k}", constants)
    return constants


def _expression_parser(ctx: _Ctx, states, controls, constants: dict[str, float], definitions_raw: dict,
                       symbols: dict | None = None):
    """``parse(value, key)``: an expression in the states, controls, constants
    (substituted, or the ``symbols`` given for them) and definition names (kept as the
    symbols ``def_syms``, also returned)."""
    x_syms = {s: sp.Symbol(s, real=True) for s in states}
    u_syms = {c: sp.Symbol(c, real=True) for c in controls}
    base = {**x_syms, **u_syms, **(symbols or {k: _sym(v) for k, v in constants.items()})}
    def_syms = {d: sp.Symbol(d, real=True) for d in definitions_raw}
    scope = _scope_text(states, controls, list(constants), list(definitions_raw))
    if TIME_KEY not in base and TIME_KEY not in def_syms:          # the time (see _with_clock)
        base[TIME_KEY] = sp.Symbol(TIME_KEY, real=True)
        scope += f"; time: {TIME_KEY}"

    def parse(value, key):
        try:
            return parse_expression(value, key, {**base, **def_syms}, scope)
        except InputError as exc:
            raise ctx.wrap(exc) from None

    return parse, def_syms


def _definitions(ctx: _Ctx, definitions_raw: dict, def_syms: dict, parse) -> tuple[dict[str, sp.Expr], dict]:
    """Each definition with the definitions it uses substituted.

    Parsed with all definition names visible, then resolved in dependency
    order so that a cycle can be reported as such.  Also returns the
    substitution {definition symbol: resolved expression}.
    """
    def_raw_expr = {d: parse(v, f"definitions.{d}") for d, v in definitions_raw.items()}
    resolved: dict[str, sp.Expr] = {}
    sizes: dict[sp.Symbol, int] = {}                   # expanded tree size of each definition

    def resolve(d: str, stack: tuple[str, ...]):
        if d in resolved:
            return resolved[d]
        if d in stack:
            cycle = " -> ".join(stack[stack.index(d):] + (d,))
            raise ctx.err(f"definitions.{stack[0]}", f"definition cycle: {cycle}")
        e = def_raw_expr[d]
        subs = {def_syms[o]: resolve(o, stack + (d,)) for o in def_raw_expr if def_syms[o] in e.free_symbols}
        # the size is counted before anything is expanded: a chain d_k = d_{k-1}·d_{k-1} + ...
        # doubles at every step, and expanding it would take exponential time
        size = _tree_size(e, sizes)
        if size > MAX_TREE_NODES:
            raise ctx.err(f"definitions.{d}", f"expands to {size:.3g} expression nodes once the definitions "
                          f"it uses are substituted (limit {MAX_TREE_NODES}); introduce a state or "
                          f"simplify the chain")
        sizes[def_syms[d]] = size
        resolved[d] = e.xreplace(subs) if subs else e
        return resolved[d]

    for d in def_raw_expr:
        resolve(d, ())
    return resolved, {def_syms[d]: e for d, e in resolved.items()}


def _tree_size(e: sp.Expr, sizes: dict) -> int:
    """Nodes of ``e`` as a tree, each symbol in ``sizes`` counting as the tree it stands for."""
    n, stack = 0, [e]
    while stack:
        x = stack.pop()
        if x in sizes:
            n += sizes[x]
            continue
        n += 1
        stack.extend(x.args)
    return n


def _dynamics(ctx: _Ctx, data: dict, states, controls, parse, def_subs: dict) -> tuple[sp.Expr, ...]:
    """One right-hand side per state, definitions substituted; some control must appear."""
    entries = _named_entries(ctx, data, "dynamics", states, "state", "dynamics")
    dynamics = tuple(parse(v, f"dynamics.{s}").xreplace(def_subs) for s, v in entries)
    u_syms = {sp.Symbol(c, real=True) for c in controls}
    if not any(e.free_symbols & u_syms for e in dynamics):
        raise UnsolvableError("dynamics", "no control appears in the dynamics, so the system is "
                              "uncontrollable; the target can be reached only if it is on the free "
                              "motion. Check that the controls enter the dynamics",
                              ctx._line("dynamics"))
    return dynamics


def _bounds(ctx: _Ctx, data: dict, controls, constants: dict[str, float],
            states=(), normed=None) -> tuple[tuple[float, float], ...]:
    """``[lower, upper]`` per control, lower < upper (a state there: the path-constraint hint);
    a control of a norm bound (``normed``: {control: radius}) may have none: [-radius, radius]."""
    normed = normed or {}
    raw = _mapping(ctx, data, "bounds", True)
    for c in controls:
        if c not in raw and c not in normed:
            other = next((i for i, item in enumerate(data.get(PATH_CONSTRAINTS) or [])
                          if isinstance(item, str) and re.search(rf"\b{re.escape(c)}\b", item)), None)
            if other is not None:
                raise ctx.err(f"bounds.{c}", f"control {c!r} has no box in bounds:, and {PATH_CONSTRAINTS}.{other} is "
                                             f"not a norm bound this version solves (u_a**2 + u_b**2 <= r**2 on "
                                             f"two controls without boxes): give {c!r} a box [lower, upper]")
            raise ctx.err(f"bounds.{c}", f"control {c!r} needs a box [lower, upper] in bounds: or a norm bound "
                                         f'in {PATH_CONSTRAINTS}: (e.g. "{c}**2 + other**2 <= 1")')
    if normed:
        data = {**data, "bounds": {**raw, **{c: [-r, r] for c, r in normed.items() if c not in raw}}}
    for k, b in _mapping(ctx, data, "bounds", True).items():
        if k in states:
            lo, hi = (_echo(b[0]), _echo(b[1])) if isinstance(b, list) and len(b) == 2 else ("LOWER", "UPPER")
            raise ctx.err(f"bounds.{k}", f"{k!r} is a state, and bounds: limit controls only (controls: "
                                         f"{', '.join(controls)}); a limit on a state is a path constraint, "
                                         f'written {PATH_CONSTRAINTS}: ["{lo} <= {k} <= {hi}"]')
    bounds = []
    for c, b in _named_entries(ctx, data, "bounds", controls, "control", "bounds"):
        if not isinstance(b, list) or len(b) != 2:
            raise ctx.err(f"bounds.{c}", "must be [lower, upper]")
        lo = _number(ctx, b[0], f"bounds.{c}.0", constants)
        hi = _number(ctx, b[1], f"bounds.{c}.1", constants)
        if not lo < hi:
            raise ctx.err(f"bounds.{c}", f"lower bound {lo:g} must be below upper bound {hi:g}")
        bounds.append((lo, hi))
    return tuple(bounds)


def _initial_final(ctx: _Ctx, data: dict, states,
                   constants: dict[str, float]) -> tuple[tuple[float, ...], tuple[float | None, ...]]:
    """x(0) for every state; x(tf) for at least one (``None`` where free) unless
    final_constraints: fix the end (then final: may be empty or left out)."""
    initial_raw = _mapping(ctx, data, "initial", True)
    final_raw = _mapping(ctx, data, "final", not data.get(FINAL_CONSTRAINTS))
    for k, v in final_raw.items():
        if k not in states and not _IDENT_RE.match(str(k)):          # an expression: a terminal constraint
            cond = str(k) if any(op in str(k) for op in ("==", "<=", ">=")) else f"{k} == {_echo(v)}"
            raise ctx.err(f"final.{k}", f"{str(k)!r} is not a state: final: fixes single states "
                                        f"({', '.join(states)}); a condition on an expression at tf is a "
                                        f'terminal constraint, written {FINAL_CONSTRAINTS}: ["{cond}"]')
    for group, raw in (("initial", initial_raw), ("final", final_raw)):
        _only_names(ctx, raw, group, states, "state")
    initial = tuple(_number(ctx, v, f"initial.{s}", constants)
                    for s, v in _each_name(ctx, initial_raw, "initial", states, "state", "initial value"))
    final = tuple(_number(ctx, final_raw[s], f"final.{s}", constants) if s in final_raw else None
                  for s in states)
    if all(v is None for v in final) and not data.get(FINAL_CONSTRAINTS):
        raise ctx.err("final", "at least one state must have a target value (or final_constraints: "
                               "must fix the end)")
    return initial, final


_IDENT_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def _echo(value, limit: int = 40) -> str:
    """A user's value quoted back in a hint (never evaluated), cut to ``limit`` characters."""
    text = " ".join(str(value).split())
    return text if len(text) <= limit else text[:limit - 1] + "…"


def _linear_model(ctx: _Ctx, data: dict, n: int, m: int,
                  constants: dict[str, float]) -> tuple[np.ndarray, np.ndarray] | None:
    """``linear_model``: ``auto`` (or absent) gives ``None``; else the given A (n x n) and B (n x m)."""
    lm = data.get("linear_model", "auto")
    if lm is None or lm == "auto":
        return None
    if not isinstance(lm, dict):
        raise ctx.err("linear_model", "must be 'auto' or a mapping with A and B")
    for k in lm:
        if k not in ("A", "B"):
            raise ctx.err(f"linear_model.{k}", "unknown key (allowed: A, B)")
    mats = []
    for k, shape in (("A", (n, n)), ("B", (n, m))):
        rows = lm.get(k)
        if not isinstance(rows, list) or len(rows) != shape[0] or not all(
                isinstance(r, list) and len(r) == shape[1] for r in rows):
            raise ctx.err(f"linear_model.{k}", f"must be a {shape[0]}x{shape[1]} list of rows")
        mats.append(np.array([[_number(ctx, v, f"linear_model.{k}.{i}.{j}", constants)
                               for j, v in enumerate(r)] for i, r in enumerate(rows)]))
    return mats[0], mats[1]


def _sign_k(ctx: _Ctx, data: dict, constants: dict[str, float]) -> float:
    """``smoothing.sign``: the positive k of the eq. 32 smoothing of sign()."""
    sm = _mapping(ctx, data, "smoothing", False)
    for k in sm:
        if k != "sign":
            raise ctx.err(f"smoothing.{k}", "unknown key (allowed: sign)")
    sign_k = _number(ctx, sm.get("sign", DEFAULT_SIGN_K), "smoothing.sign", constants)
    if sign_k <= 0:
        raise ctx.err("smoothing.sign", "must be positive")
    return sign_k


def _solver_settings(ctx: _Ctx, data: dict, m: int, constants: dict[str, float]) -> SolverSettings:
    """``solver``: tf0 (required), the loop parameters, R (one per control) and the control law."""
    sv = _mapping(ctx, data, "solver", False)
    allowed = {"tf0", "R", "control_law", *SOLVER_DEFAULTS}
    for k in sv:
        if k not in allowed:
            raise ctx.err(f"solver.{k}", f"unknown key (allowed: {', '.join(sorted(allowed))})")
    if "tf0" not in sv:
        raise ctx.err("solver.tf0", "required: an initial final time long enough for the bounds")
    vals = {}
    for k in ("tf0", "alpha", "delta", "beta", "tol", "time_limit"):
        v = _number(ctx, sv.get(k, SOLVER_DEFAULTS.get(k)), f"solver.{k}", constants)
        if v <= 0:
            raise ctx.err(f"solver.{k}", f"must be positive, got {v:g}")
        vals[k] = v
    if vals["time_limit"] > MAX_SECONDS:
        raise ctx.err("solver.time_limit", f"must be at most {MAX_SECONDS:g} s, got {vals['time_limit']:g}")
    if vals["alpha"] >= vals["delta"]:
        raise ctx.err("solver.alpha", f"must be below solver.delta ({vals['delta']:g}): the loop of Fig. 1 "
                                      f"stops once its step δ is at most α, got {vals['alpha']:g}")
    if vals["beta"] <= 1:
        raise ctx.err("solver.beta", f"must be greater than 1, got {vals['beta']:g}")
    mn = sv.get("max_nodes", SOLVER_DEFAULTS["max_nodes"])
    if isinstance(mn, bool) or not isinstance(mn, int) or mn < MIN_MAX_NODES:
        raise ctx.err("solver.max_nodes", f"must be an integer >= {MIN_MAX_NODES}")
    R_raw = sv.get("R", [DEFAULT_R] * m)
    if not isinstance(R_raw, list) or len(R_raw) != m:
        raise ctx.err("solver.R", f"must be a list of {m} positive numbers (one per control)")
    R = tuple(_number(ctx, r, f"solver.R.{i}", constants) for i, r in enumerate(R_raw))
    if any(r <= 0 for r in R):
        raise ctx.err("solver.R", "entries must be positive")
    law = sv.get("control_law", "linear_model")
    if law not in ("linear_model", "secant"):
        raise ctx.err("solver.control_law", "must be linear_model (paper §2.3) or secant")
    return SolverSettings(tf0=vals["tf0"], alpha=vals["alpha"], delta=vals["delta"],
                          beta=vals["beta"], R=R, tol=vals["tol"], max_nodes=mn, control_law=law,
                          time_limit=vals["time_limit"])


#: Relative tolerance of an expected literature value (``expect: true``) without its own ``rtol``.
EXPECT_RTOL = 1e-6
LITERATURE_KEYS = ("method", "tf", "source", "note", "expect", "rtol")


def _literature(ctx: _Ctx, data: dict) -> tuple[dict, ...]:
    """``literature``: a list of {method, tf, source, note, expect, rtol} (all but method and tf
    optional).  ``expect: true`` marks the value toc must reproduce to ``rtol`` (default
    1e-6): ``toc batch`` fails the problem otherwise."""
    lit_raw = data.get("literature") or []
    if not isinstance(lit_raw, list):
        raise ctx.err("literature", "must be a list of {method, tf, source}")
    literature = []
    for i, e in enumerate(lit_raw):
        if not isinstance(e, dict):
            raise ctx.err(f"literature.{i}", "each entry is a mapping with method and tf")
        for k in e:
            if k not in LITERATURE_KEYS:
                raise ctx.err(f"literature.{i}.{k}", f"unknown key (allowed: {', '.join(LITERATURE_KEYS)})")
        if "method" not in e or "tf" not in e:
            raise ctx.err(f"literature.{i}", "each entry needs method and tf")
        expect = e.get("expect", False)
        if not isinstance(expect, bool):
            raise ctx.err(f"literature.{i}.expect", "must be true or false")
        rtol = _number(ctx, e.get("rtol", EXPECT_RTOL), f"literature.{i}.rtol")
        if not rtol > 0:
            raise ctx.err(f"literature.{i}.rtol", f"must be positive, got {rtol:g}")
        literature.append({"method": str(e["method"]),
                           "tf": _number(ctx, e["tf"], f"literature.{i}.tf"),
                           "source": str(e.get("source", "")), "note": str(e.get("note", "")),
                           "expect": expect, "rtol": rtol})
    if sum(e["expect"] for e in literature) > 1:
        raise ctx.err("literature", "at most one entry may have expect: true")
    return tuple(literature)


def _units(ctx: _Ctx, data: dict, states, controls) -> dict[str, str]:
    """``units``: an optional map from state names, control names and ``t`` (time)
    to short unit strings, e.g. ``{theta: rad, theta_dot: rad/s, t: s}``."""
    raw = _mapping(ctx, data, "units", False)
    names = (*states, *controls)
    if TIME_KEY in raw and TIME_KEY in names:
        raise ctx.err(f"units.{TIME_KEY}", f"ambiguous: {TIME_KEY!r} is the time in units and also a "
                                           f"state or control name; rename that {TIME_KEY}")
    units = {}
    for k, v in raw.items():
        key = f"units.{k}"
        if k != TIME_KEY and k not in names:
            raise ctx.err(key, f"{k!r} is not a state, a control or {TIME_KEY} (states: {', '.join(states)}; "
                               f"controls: {', '.join(controls)})")
        if not isinstance(v, str):
            raise ctx.err(key, f"must be a unit string such as 'rad/s', got {v!r}"[:200])
        if not v.strip() or len(v) > MAX_UNIT_CHARS or not v.isprintable():
            raise ctx.err(key, f"must be a non-empty one-line unit string of at most {MAX_UNIT_CHARS} "
                               f"characters, got {v[:MAX_UNIT_CHARS + 1]!r}")
        units[k] = v.strip()
    return units


def problem_from_text(text: str, overrides: list[str] | None = None, path: str = "") -> Problem:
    """Parse, override and validate the text of a problem file."""
    data, lines = load_yaml_text(text)
    if overrides:
        if not isinstance(data, dict):
            raise InputError("", "top level of a problem file must be a mapping")
        data = apply_overrides(data, [parse_override(o) for o in overrides])
    return build_problem(data, lines, source_text=text, path=path)


def load_problem(path: str | Path, overrides: list[str] | None = None, snapshot: bool = False) -> Problem:
    """Read, parse, override and validate a problem file.

    ``snapshot``: read the problem from its parse snapshot in the derivation cache when
    the same text with the same overrides was parsed before (see :class:`Deferred`), and
    write the snapshot otherwise."""
    text = read_problem_text(path)
    if not snapshot:
        return problem_from_text(text, overrides, path=str(path))
    return _from_snapshot(text, list(overrides or []), str(path))


# --------------------------------------------------------------------------- parse snapshot

#: Bumped when the snapshot's layout changes.
SNAPSHOT_FORMAT = 4


class Deferred(Sequence):
    """A sympy-valued field of a problem read from its parse snapshot.

    A problem file that parsed once is kept in the derivation cache (toc_cli.cache) as
    plain data: every number, name and setting, the derivation cache's key of its dynamics
    (``key``) and facts derived from them (``meta``).  Read back, the problem's
    ``dynamics`` and ``definitions`` are this stand-in: its length is known, and the
    expressions themselves are parsed from the text (importing sympy) only when something
    reads an entry.  A solve whose derivations all come from the cache never does: it
    needs the key and the facts only.  Its constraints are :class:`DeferredConstraint`
    stand-ins in the same way."""

    def __init__(self, full, field_name: str, size: int, key: tuple, meta: dict):
        self._full, self._field, self._size = full, field_name, size
        self.key, self.meta = key, meta

    def _value(self) -> tuple:
        if not self._size:
            return ()
        return tuple(getattr(self._full(), self._field))

    def __len__(self) -> int:
        return self._size

    def __getitem__(self, i):
        return self._value()[i]

    def __iter__(self):
        return iter(self._value())

    def __add__(self, other):
        return self._value() + tuple(other)

    def __eq__(self, other):
        return isinstance(other, (tuple, Deferred)) and self._value() == tuple(other)

    __hash__ = None

    def __reduce__(self):
        # across a process boundary (pickle) it travels as the parsed expressions
        return tuple, (self._value(),)

    def __repr__(self) -> str:
        return f"Deferred({self._field}, {self._size} entries)"


class DeferredConstraint(Constraint):
    """A :class:`~toc_cli.model.constraints.Constraint` read from the parse snapshot: its
    key, text, kind, scale, free symbols' names and ``sig`` are plain data; g itself is
    the parsed problem's (``full()``'s link ``index`` of ``part``), parsed only when read.
    A solve whose constraint functions all come from the cache
    (toc_cli.model.constraint_kit) never reads it."""

    def __init__(self, full, part: str, index: int, d: dict):
        for name in ("key", "text", "equality", "scale"):
            object.__setattr__(self, name, d[name])
        object.__setattr__(self, "names", tuple(d["names"]))
        object.__setattr__(self, "sig", d["sig"])
        object.__setattr__(self, "_where", (full, part, index))

    @property
    def g(self):
        full, part, index = self._where
        return getattr(full(), part)[index].g

    def __reduce__(self):
        # across a process boundary (pickle) it travels as the parsed constraint
        return Constraint, (self.key, self.text, self.g, self.equality, self.scale)


def _constraint_data(c: Constraint) -> dict:
    return {"key": c.key, "text": c.text, "equality": bool(c.equality), "scale": float(c.scale),
            "names": list(c.names), "sig": c.sig}


def _snapshot_entry(text: str, overrides: list[str]):
    from ..cache import data_entry

    return data_entry(["problem", str(SNAPSHOT_FORMAT), text, json.dumps(overrides)])


def snapshot_problem(text: str, overrides: list[str] | None = None, path: str = "") -> Problem:
    """:func:`problem_from_text` through the parse snapshot (see :func:`load_problem`)."""
    return _from_snapshot(text, list(overrides or []), path)


def _from_snapshot(text: str, overrides: list[str], path: str) -> Problem:
    """The problem of ``text`` with ``overrides``: from its snapshot, else parsed (and its
    snapshot written when it can be)."""
    _, read, write = _snapshot_entry(text, overrides)
    stored = read()
    if stored is not None:
        try:
            return _problem_of(stored, text, overrides, path)
        except (KeyError, TypeError, ValueError):
            pass                                    # a stale layout: parsed and rewritten below
    problem = problem_from_text(text, overrides, path=path)
    payload = _snapshot_of(problem)
    if payload is not None:
        write(payload)
    return problem


def _snapshot_of(p: Problem) -> dict | None:
    """The plain data of ``p`` (None when it cannot be a snapshot: data that JSON does not
    carry unchanged)."""
    from .interior import angle_controls
    from .linear import linear_meta
    from .pmp import is_affine_in_u, sign_arguments, state_couplings

    sargs = sign_arguments(p)

    payload = {
        "name": p.name, "title": p.title, "states": list(p.states), "controls": list(p.controls),
        "constants": dict(p.constants), "bounds": [list(map(float, b)) for b in p.bounds],
        "initial": [float(v) for v in p.initial],
        "final": [None if v is None else float(v) for v in p.final],
        "linear_model": None if p.linear_model is None else [np.asarray(a, float).tolist() for a in p.linear_model],
        "sign_k": float(p.sign_k), "solver": {**asdict(p.solver), "R": list(p.solver.R)},
        "literature": [dict(e) for e in p.literature], "data": p.data, "units": dict(p.units),
        "n_definitions": len(p.definitions), "key": list(p.cache_key),
        "path_constraints": [_constraint_data(c) for c in p.path_constraints],
        "final_constraints": [_constraint_data(c) for c in p.final_constraints],
        "polar": [list(e) for e in p.polar],
        "parametric": None if p.params is None else {"key": list(p.params.key), "values": p.params.values},
        "meta": {"affine": is_affine_in_u(p), "sign_count": len(sargs),
                 "sign_args": [[str(a), sp.srepr(a)] for a in sargs],
                 "sign_free": [sorted(str(v) for v in a.free_symbols) for a in sargs],
                 "angle_controls": list(angle_controls(p)), "linear": linear_meta(p),
                 "couplings": state_couplings(p)},
    }
    try:
        if json.loads(json.dumps(payload)) != payload:
            return None
    except (TypeError, ValueError):
        return None
    return payload


def _problem_of(d: dict, text: str, overrides: list[str], path: str) -> Problem:
    @functools.cache
    def full() -> Problem:
        return problem_from_text(text, overrides, path=path)

    key, meta = tuple(d["key"]), dict(d["meta"])
    solver = SolverSettings(**{**d["solver"], "R": tuple(d["solver"]["R"])})
    lm = d["linear_model"]
    return Problem(
        name=d["name"], title=d["title"], states=tuple(d["states"]), controls=tuple(d["controls"]),
        constants=dict(d["constants"]), dynamics=Deferred(full, "dynamics", len(d["states"]), key, meta),
        bounds=tuple(tuple(b) for b in d["bounds"]), initial=tuple(d["initial"]), final=tuple(d["final"]),
        linear_model=None if lm is None else (np.array(lm[0], float), np.array(lm[1], float)),
        sign_k=float(d["sign_k"]), solver=solver, literature=tuple(d["literature"]), source_text=text,
        path=path, data=d["data"], definitions=Deferred(full, "definitions", d["n_definitions"], key, meta),
        units=dict(d["units"]), parametric=_parametric_of(d["parametric"], full, len(d["states"]), key, meta),
        path_constraints=tuple(DeferredConstraint(full, "path_constraints", j, c)
                               for j, c in enumerate(d["path_constraints"])),
        final_constraints=tuple(DeferredConstraint(full, "final_constraints", j, c)
                                for j, c in enumerate(d["final_constraints"])),
        polar=tuple(tuple(e) for e in d["polar"]))


def _parametric_of(d: dict | None, full, n: int, key: tuple, meta: dict) -> Parametric | None:
    """The snapshot's :class:`Parametric` (its dynamics deferred like the problem's)."""
    if d is None:
        return None
    pkey = tuple(d["key"])
    return Parametric(dynamics=Deferred(lambda: full().parametric, "dynamics", n, pkey, meta), key=pkey,
                      values={str(k): float(v) for k, v in d["values"].items()}, of=key[0])

