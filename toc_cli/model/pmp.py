"""Pontryagin system of the fixed-tf minimum-energy problem (paper §2.2–2.3).

From a :class:`~toc_cli.problem.Problem` this module derives, once and with
sympy:

* the Hamiltonian H = uᵀRu + pᵀf (eqs 7, 11), R = diag(r);
* the costate equations ṗ = −∂H/∂x (eq. 9; eq. 17 for systems of form (1));
* the unbounded control law u∞ = −½R⁻¹Bᵀp (eq. 18), with B = ∂f/∂u when f is
  affine in u and the linear model's B̄ otherwise (§2.3, F-8 §4.4), saturated
  by eq. 19;
* the normalized-time right-hand side d[x; p]/dη = tf·[ẋ; ṗ] (eq. 20) and its
  analytic Jacobian, through the saturated control;

and lambdifies them to vectorized numpy functions.  Coulomb terms sign(v)
are replaced by (2/π)·atan(k·v⁺·v) (eq. 32) in the BVP model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from ..cache import compiled, compiled_set
from ..lazy import sympy as sp
from .problem import INTERNAL_PREFIX, Problem, declares_internal_names

# --------------------------------------------------------------------------- lambdify helpers


class VecFunc:
    """Vectorized numeric function of a (possibly sparse) array of expressions.

    ``f(*args)`` with array arguments of shape (N,) returns an array of shape
    ``shape + (N,)``; constant entries are broadcast.  Compiled at the first call
    (a system derives some functions that a run never evaluates).
    """

    def __init__(self, exprs, args, shape):
        flat = list(sp.Matrix(exprs).reshape(int(np.prod(shape)), 1)) if shape else [exprs]
        self.shape = tuple(shape)
        self._size = int(np.prod(self.shape)) if self.shape else 1
        self.nz = [i for i, e in enumerate(flat) if e != 0]
        self._exprs, self._sym_args = [flat[i] for i in self.nz], args
        self._f = None

    @classmethod
    def ready(cls, shape, nz, fn) -> "VecFunc":
        """A VecFunc of a function already compiled (from the derivation cache)."""
        self = cls.__new__(cls)
        self.shape, self.nz, self._f = tuple(shape), list(nz), fn
        self._size = int(np.prod(self.shape)) if self.shape else 1
        self._exprs, self._sym_args = [None] * len(nz), None
        return self

    def __call__(self, *args):
        a0 = args[0]
        shape = a0.shape if isinstance(a0, np.ndarray) else np.shape(a0)
        N = shape[-1] if shape else 1
        out = np.zeros((self._size, N))             # (the size is fixed: no reduction per call)
        if self._exprs:
            if self._f is None:
                self._f = compiled(self._sym_args, self._exprs, modules="numpy", cse=True)
            vals = self._f(*args)
            for i, v in zip(self.nz, vals):
                out[i] = v
        return out.reshape(self.shape + (N,))


#: Names of the sympy functions that sympy prints for the math module with the same meaning as for numpy.
_MATH_SAFE = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh",
              "exp", "log", "Abs", "sign", "Min", "Max")


def scalar_modules(exprs) -> str:
    """``math`` where every function in ``exprs`` has a math counterpart, else ``numpy``."""
    funcs = set().union(*(sp.sympify(e).atoms(sp.Function) for e in exprs)) if exprs else set()
    safe = tuple(getattr(sp, n) for n in _MATH_SAFE)
    return "math" if all(isinstance(f, safe) for f in funcs) else "numpy"


def scalar_wrap(fn, modules: str, k: int):
    """A compiled scalar function returning a float array: NaNs for a value the array
    refuses (a complex one, e.g. (-x)**1.5 of Python floats) and, in the math module,
    on a domain or overflow error (math.sqrt(-1), exp overflow), as numpy would give."""
    errors = (ArithmeticError, ValueError, TypeError) if modules == "math" else (TypeError,)

    def call(*a):
        try:
            return np.array(fn(*a), dtype=float)
        except errors:
            return np.full(k, math.nan)
    return call


def scalar_item(args, exprs) -> tuple:
    """A :func:`toc_cli.cache.compiled_set` item of :func:`scalar_function`."""
    exprs = list(exprs)
    modules = scalar_modules(exprs)
    return (args, exprs, modules, True, {"modules": modules, "k": len(exprs)})


def scalar_from(item) -> callable:
    """The function of a :func:`scalar_item` returned by compiled_set: (meta, fn)."""
    meta, fn = item
    return scalar_wrap(fn, meta["modules"], meta["k"])


def floats(v) -> list:
    """Python floats of a vector, for the math-module functions of :func:`scalar_function`
    (a list is passed through: a right-hand side that converts its state once)."""
    if type(v) is list:
        return v
    return np.asarray(v, dtype=float).ravel().tolist()


def scalar_function(args, exprs):
    """``exprs`` compiled for float arguments: f(*floats) -> float array.

    The integrators call the right-hand side with one point at a time, where
    numpy's ufuncs on scalars cost several times Python's math functions; so
    the math module is used wherever every function in ``exprs`` has a math
    counterpart (else numpy, e.g. for Heaviside).  A domain or overflow error
    gives NaNs, as numpy would (the integration then fails where it does today).
    """
    exprs = list(exprs)
    modules = scalar_modules(exprs)
    return scalar_wrap(compiled(args, exprs, modules=modules, cse=True), modules, len(exprs))


def original_dynamics(problem: Problem):
    """f(x, u) of the original dynamics (sign() kept) as a :func:`scalar_function`, keyed on
    the problem's derivation-cache key (a cached replay never reads the expressions)."""
    key, dyn, values = problem.derivation

    def build():
        return {"f": scalar_item([*problem.x_syms, *problem.u_syms], list(dyn))}

    return scalar_from(compiled_set(["original f", *key], build, bind=values)["f"])


def sign_functions(problem: Problem) -> dict:
    """The sign() arguments g_j(x) as compiled functions, keyed on the problem's key:
    ``{"vec": [g_j on arrays (numpy)], "point": [g_j at one point (scalar_function)]}``
    (v⁺ over the warm start, the flow's and the replay's events)."""
    def build():
        x = problem.x_syms
        out = {}
        for j, a in enumerate(sign_expressions(problem)):
            out[f"vec{j}"] = (x, a, "numpy", False, {})
            out[f"point{j}"] = scalar_item(x, [a])
        return out

    k = len(sign_arguments(problem))
    if not k:
        return {"vec": [], "point": []}
    # a Parametric problem's sign() arguments hold no constant: they are its key's
    funcs = compiled_set(["sign arguments", *problem.derivation[0]], build)
    return {"vec": [funcs[f"vec{j}"][1] for j in range(k)], "point": [scalar_from(funcs[f"point{j}"]) for j in range(k)]}


def srepr_of(sign_args: list) -> str:
    """``sympy.srepr`` of a list of sign arguments (expressions or :class:`SignArgument`)."""
    return "[" + ", ".join(a.srepr if isinstance(a, SignArgument) else sp.srepr(a) for a in sign_args) + "]"


def smooth_sign(expr: sp.Expr, kappa: dict[sp.Expr, sp.Expr]) -> sp.Expr:
    """Replace every sign(v) by (2/π)·atan(κ·v) (eq. 32, with κ = k·v⁺)."""
    return expr.replace(sp.sign, lambda arg: 2 / sp.pi * sp.atan(kappa[arg] * arg))


@dataclass(frozen=True)
class SignArgument:
    """The ``index``-th sign() argument of a problem read from its parse snapshot: its text
    (``str`` of the expression) and ``srepr`` stand for it as a dict key, in messages and
    in cache keys, without sympy.  Code that needs the expression itself calls
    :func:`sign_expressions`."""

    index: int
    text: str
    srepr: str

    def __str__(self) -> str:
        return self.text


def sign_arguments(problem: Problem) -> list:
    """The distinct arguments v of sign(v) in the dynamics, in a stable order: sympy
    expressions, or :class:`SignArgument` stand-ins for a problem read from its parse
    snapshot (toc_cli.model.problem.Deferred)."""
    if problem.known("sign_count") == 0:
        return []
    stored = problem.known("sign_args")
    if stored is not None:
        return [SignArgument(j, text, rep) for j, (text, rep) in enumerate(stored)]
    return sign_expressions(problem)


def sign_expressions(problem: Problem) -> list[sp.Expr]:
    """The sign() arguments of :func:`sign_arguments` as sympy expressions (parsing a
    snapshot problem's dynamics)."""
    args: list[sp.Expr] = []
    for e in problem.dynamics:
        for s in sorted(e.atoms(sp.sign), key=sp.default_sort_key):
            if s.args[0] not in args:
                args.append(s.args[0])
    return args


def is_affine_in_u(problem: Problem) -> bool:
    known = problem.known("affine")
    if known is not None:
        return known
    u = problem.u_syms
    for e in problem.dynamics:
        for a in u:
            d = sp.diff(e, a)
            if any(d.has(b) for b in u) or d.has(sp.sign) and any(s.args[0].has(*u) for s in d.atoms(sp.sign)):
                return False
    return True


def state_couplings(problem: Problem) -> list[list[int]]:
    """For each state, the indices of the states its rate f_i depends on (the clock t
    among them where f_i has t); read from the parse snapshot where it recorded them."""
    known = problem.known("couplings")
    if known is not None:
        return known
    index = {s: i for i, s in enumerate(problem.x_syms)}
    return [sorted(index[s] for s in e.free_symbols if s in index) for e in problem.dynamics]


def secant_B(problem: Problem, f: sp.Matrix) -> sp.Matrix:
    """Column i: (f(x, u_i = U⁺) − f(x, u_i = U⁻)) / (U⁺ − U⁻), others at mid-range.

    For f affine in u this is ∂f/∂u.  Otherwise Bᵀp is the exact switching
    function of a bang-bang control, so the saturated law of eq. 18 switches
    where the true Hamiltonian does (``solver.control_law: secant``).
    """
    u = problem.u_syms
    mids = {c: (lo + hi) / 2 for c, (lo, hi) in zip(u, problem.bounds)}
    cols = []
    for i, c in enumerate(u):
        lo, hi = problem.bounds[i]
        hi_pt = {**mids, c: hi}
        lo_pt = {**mids, c: lo}
        cols.append((f.subs(hi_pt) - f.subs(lo_pt)) / (hi - lo))
    return sp.Matrix.hstack(*cols)


def linearize(problem: Problem) -> tuple[np.ndarray, np.ndarray]:
    """``linear_model: auto``: Jacobian of f at x̄ = (x0+xf)/2, u = 0 (§3).

    sign() is given zero slope; for form (1) this is Ā = A(x̄₁), B̄ = B(x̄₁).
    Free final states use their initial value in x̄.
    """
    if problem.linear_model is not None:
        return problem.linear_model
    from ..cache import data_entry

    xbar = [(a + (b if b is not None else a)) / 2 for a, b in zip(problem.initial, problem.final)]
    _, read, write = data_entry(["linearize", *problem.cache_key, repr([float(v) for v in xbar])])
    stored = read()
    if stored is not None:
        try:
            A, B = np.array(stored["A"], dtype=float), np.array(stored["B"], dtype=float)
            if A.shape == (problem.n, problem.n) and B.shape == (problem.n, problem.m):
                return A, B
        except (KeyError, TypeError, ValueError):
            pass
    A, B = _linearize_at(problem, problem.x_syms, problem.u_syms, xbar)
    write({"A": A.tolist(), "B": B.tolist()})
    return A, B


def _linearize_at(problem: Problem, x, u, xbar) -> tuple[np.ndarray, np.ndarray]:
    point = {**dict(zip(x, xbar)), **{c: 0.0 for c in u}}
    signs = sorted({s for e in problem.dynamics for s in e.atoms(sp.sign)}, key=sp.default_sort_key)
    dummies = {s: sp.Dummy("s") for s in signs}
    sign_vals = {dummies[s]: float(sp.sign(s.args[0].subs(point))) for s in signs}
    f = sp.Matrix([e.xreplace(dummies) for e in problem.dynamics])
    A = f.jacobian(x).subs(point).subs(sign_vals)
    B = f.jacobian(u).subs(point).subs(sign_vals)
    try:
        return np.array(A.evalf(), dtype=float), np.array(B.evalf(), dtype=float)
    except (TypeError, ValueError):
        from ..errors import SolveError
        raise SolveError("linear_model: the dynamics cannot be linearized at the boundary midpoint "
                         "(not finite there); give linear_model: {A: ..., B: ...}") from None


# --------------------------------------------------------------------------- the system


@dataclass
class PMPSystem:
    """Numeric PMP system; see the module docstring.

    Attributes
    ----------
    n, m : int
        Numbers of states and controls; y = [x; p] has 2n entries.
    f_sym, pdot_sym : sympy Matrix, shape (n, 1)
        BVP-model dynamics (sign smoothed) and costate equations (eq. 9).
    H_sym : sympy Expr
        Hamiltonian (eqs 7, 11).
    uinf_sym : sympy Matrix, shape (m, 1)
        Unbounded control law (eq. 18).
    lo, hi : ndarray, shape (m,)
        Control bounds (eq. 19).
    """

    problem: Problem
    n: int
    m: int
    affine: bool
    vplus: dict
    kappa: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    _f: VecFunc = field(repr=False, default=None)
    _uinf: VecFunc = field(repr=False, default=None)
    _J: VecFunc = field(repr=False, default=None)
    _Ju: VecFunc = field(repr=False, default=None)
    _duinf: VecFunc = field(repr=False, default=None)
    _H: VecFunc = field(repr=False, default=None)
    _symbolic: dict = field(repr=False, default=None)
    _linear_model: tuple = field(repr=False, default=None)

    # ---- the symbolic system (derived on demand: a cached solve never needs it)

    @cached_property
    def x(self) -> tuple:
        return self.problem.x_syms

    @cached_property
    def u(self) -> tuple:
        return self.problem.u_syms

    @cached_property
    def p(self) -> tuple:
        return tuple(sp.Symbol(f"p_{s}", real=True) for s in self.problem.states)

    @cached_property
    def r(self) -> tuple:
        return tuple(sp.Symbol(f"r_{c}", positive=True) for c in self.problem.controls)

    def symbolic(self) -> dict:
        """f, pdot, H, uinf, Bctl as sympy objects (see :func:`derive`)."""
        if self._symbolic is None:
            self._symbolic = _symbolic_system(self.problem, self.x, self.p, self.u, self.r,
                                              self._ksyms(), self.affine, self._linear_model)
        return self._symbolic

    def _ksyms(self) -> dict:
        return {a: sp.Symbol(f"kappa_{j}", positive=True) for j, a in enumerate(sign_expressions(self.problem))}

    f_sym = property(lambda self: self.symbolic()["f"])
    pdot_sym = property(lambda self: self.symbolic()["pdot"])
    H_sym = property(lambda self: self.symbolic()["H"])
    uinf_sym = property(lambda self: self.symbolic()["uinf"])
    Bctl_sym = property(lambda self: self.symbolic()["Bctl"])

    # ---- numeric evaluation; y has shape (2n, N)

    def _args(self, y, u, R):
        N = y.shape[1]
        Rb = [np.full(N, float(r)) for r in R]
        Kb = [np.full(N, float(k)) for k in self.kappa]
        return [*y[: self.n], *y[self.n:], *u, *Rb, *Kb]

    def control(self, y, R):
        """Saturated control (eqs 18–19) and the mask of unsaturated entries."""
        N = y.shape[1]
        uinf = self._uinf(*self._args(y, np.zeros((self.m, N)), R))[:, 0, :]
        u = np.clip(uinf, self.lo[:, None], self.hi[:, None])
        free = (uinf > self.lo[:, None]) & (uinf < self.hi[:, None])
        return u, free

    def rhs(self, y, R):
        """[ẋ; ṗ] in physical time, shape (2n, N)."""
        u, _ = self.control(y, R)
        return self._f(*self._args(y, u, R))[:, 0, :]

    def jac(self, y, R):
        """∂[ẋ; ṗ]/∂y through the saturated control, shape (2n, 2n, N)."""
        u, free = self.control(y, R)
        a = self._args(y, u, R)
        J = self._J(*a)
        Ju = self._Ju(*a)              # (2n, m, N)
        du = self._duinf(*a)            # (m, 2n, N)
        du = du * free[:, None, :]
        return J + np.einsum("ikN,kjN->ijN", Ju, du)

    def hamiltonian(self, y, u, R):
        return self._H(*self._args(y, u, R))[0, 0]

    def with_kappa(self, kappa) -> "PMPSystem":
        """The same system with another smoothing steepness κ (eq. 32); this one is unchanged."""
        return replace(self, kappa=np.array(kappa, dtype=float))

    def bvp_functions(self, tf, R):
        """fun, fun_jac for ``solve_bvp`` in normalized time η (eq. 20)."""
        R = tuple(float(r) for r in R)

        def fun(eta, y):
            return tf * self.rhs(y, R)

        def fun_jac(eta, y):
            return tf * self.jac(y, R)

        return fun, fun_jac


def _symbolic_system(problem: Problem, x, p, u, r, ksyms: dict, affine: bool, linear_model,
                     dynamics=None) -> dict:
    """The sympy objects of the system: f (sign smoothed, eq. 32), pdot (eq. 9), H (eqs 7,
    11), the control matrix of eq. 18 and u∞ (eq. 18); of ``dynamics`` (default the
    problem's; the :class:`~toc_cli.model.problem.Parametric` ones for the cache)."""
    m = len(u)
    f = sp.Matrix([smooth_sign(e, ksyms) if e.has(sp.sign) else e
                   for e in (problem.dynamics if dynamics is None else dynamics)])
    P = sp.Matrix(p)
    H = sum(ri * ui**2 for ri, ui in zip(r, u)) + (P.T * f)[0, 0]
    pdot = -(f.jacobian(x).T * P)
    if affine:
        Bctl = f.jacobian(u)
    elif problem.solver.control_law == "secant":
        Bctl = secant_B(problem, f)
    else:
        Bctl = sp.Matrix(linear_model[1].tolist())
    uinf = sp.Matrix([-(Bctl[:, i].T * P)[0, 0] / (2 * r[i]) for i in range(m)])
    return {"f": f, "pdot": pdot, "H": H, "Bctl": Bctl, "uinf": uinf}


#: Prefix of the symbols of the linear model's B in the cached PMP system (eq. 18).
B_PREFIX = INTERNAL_PREFIX + "b_"


def _symbolic_B(problem: Problem, linear_model) -> tuple[str, dict[str, float]]:
    """The linear model's B (used in eq. 18 where f is not affine in u) as bound values: its
    nonzero pattern (part of the PMP entry's key) and {symbol name: value} of the nonzero
    entries.  B follows x̄ = (x0+x_f)/2 and the constants, so a sweep point or a ``--set``
    reuses the entry.  The numbers themselves where a declared name could clash."""
    B = np.asarray(linear_model[1], float)
    if declares_internal_names(problem):
        return repr(B.tolist()), {}
    nz = [(i, j) for i in range(B.shape[0]) for j in range(B.shape[1]) if B[i, j] != 0.0]
    return (f"B pattern {B.shape} {nz!r}",
            {f"{B_PREFIX}{i}_{j}": float(B[i, j]) for i, j in nz})


def _B_matrix(problem: Problem, bvalues: dict) -> sp.Matrix:
    """B with a symbol for each entry of ``bvalues`` (:func:`_symbolic_B`) and 0 elsewhere."""
    return sp.Matrix(problem.n, problem.m, lambda i, j: sp.Symbol(f"{B_PREFIX}{i}_{j}", real=True)
                     if f"{B_PREFIX}{i}_{j}" in bvalues else sp.S.Zero)


def derive(problem: Problem, vplus: dict | None = None,
           linear_model: tuple[np.ndarray, np.ndarray] | None = None) -> PMPSystem:
    """Derive and lambdify the PMP system of a problem.

    The numeric functions come from the derivation cache (:mod:`toc_cli.cache`) when it
    holds them for the same dynamics, bounds and control law: the symbolic system is
    then derived only if something asks for it (``toc check``).

    Parameters
    ----------
    vplus : dict, optional
        sign argument -> v⁺ = max|v| over the warm start (eq. 32).
    linear_model : (A, B), optional
        Linear model; its B is used in eq. 18 when f is not affine in u.
    """
    n, m = problem.n, problem.m
    sargs = sign_arguments(problem)
    vplus = {a: float((vplus or {}).get(a, 1.0)) for a in sargs}
    kappa = np.array([problem.sign_k * vplus[a] for a in sargs], dtype=float)
    affine = is_affine_in_u(problem)
    if not affine and problem.solver.control_law != "secant" and linear_model is None:
        linear_model = linearize(problem)
    uses_B = not affine and problem.solver.control_law != "secant"
    lo = np.array([b[0] for b in problem.bounds], dtype=float)
    hi = np.array([b[1] for b in problem.bounds], dtype=float)
    sys_ = PMPSystem(problem=problem, n=n, m=m, affine=affine, vplus=vplus,
                     kappa=kappa, lo=lo, hi=hi, _linear_model=linear_model)

    dkey, dyn, values = problem.derivation
    bpattern, bvalues = _symbolic_B(problem, linear_model) if uses_B else ("", {})
    values = {**values, **bvalues}

    def build():
        x, p, u = sys_.x, sys_.p, sys_.u
        args = [*x, *p, *u, *sys_.r, *sys_._ksyms().values()]
        lm = linear_model if not bvalues else (None, _B_matrix(problem, bvalues))
        sym = sys_.symbolic() if not values else _symbolic_system(
            problem, x, p, u, sys_.r, sys_._ksyms(), affine, lm, dynamics=dyn)
        f, uinf, H = sym["f"], sym["uinf"], sym["H"]
        rhs = sp.Matrix.vstack(f, sym["pdot"])
        Y = sp.Matrix([*x, *p])
        mats = {"f": (rhs, (2 * n, 1)), "uinf": (uinf, (m, 1)), "J": (rhs.jacobian(Y), (2 * n, 2 * n)),
                "Ju": (rhs.jacobian(sp.Matrix(u)), (2 * n, m)), "duinf": (uinf.jacobian(Y), (m, 2 * n)),
                "H": (sp.Matrix([H]), (1, 1))}
        out = {}
        for name, (mat, shape) in mats.items():
            # the derivative of sign() (from |v| in f, say) is 0 wherever it is defined: the
            # Jacobians take it so, as the flow's do (numpy has no DiracDelta)
            mat = mat.replace(sp.DiracDelta, lambda *a: sp.S.Zero)
            vf = VecFunc(mat, args, shape)
            out[name] = (args, vf._exprs, "numpy", True, {"shape": list(shape), "nz": vf.nz})
        return out

    # the bounds enter the symbolic system only through the secant control matrix
    secant = not affine and problem.solver.control_law == "secant"
    parts = ["pmp", *dkey,
             repr([tuple(map(float, b)) for b in problem.bounds]) if secant else "", problem.solver.control_law,
             bpattern, srepr_of(sargs)]
    funcs = compiled_set(parts, build, bind=values)
    for name, (meta, fn) in funcs.items():
        setattr(sys_, f"_{name}", VecFunc.ready(meta["shape"], meta["nz"], fn))
    return sys_
