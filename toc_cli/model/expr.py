"""Whitelist parser: problem-file expression text -> sympy expression.

User text is parsed with :func:`ast.parse` and only a small set of node
types is accepted (numbers, names, ``+ - * / **``, unary ``+ -`` and calls
of whitelisted functions with a fixed arity).  The sympy expression is built
node by node from the tree; user text is never passed to ``eval`` or
``sympify``.  Numeric sub-expressions are folded in floating point so that
``9**9**9**9`` cannot become an exact integer bomb.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Mapping

from ..errors import InputError
from ..lazy import sympy as sp

#: Longest expression text accepted, in characters.
MAX_EXPR_CHARS = 4000
#: Deepest expression tree accepted.
MAX_DEPTH = 60
#: Largest |exponent| of a power with a numeric exponent.
MAX_EXPONENT = 64


def _sign(x):
    return sp.sign(x)


def _sympy(name: str):
    """The sympy function ``name``, looked up when a call is built (sympy loads on first use)."""
    return lambda *args: getattr(sp, name)(*args)


#: name -> (arity, builder)
FUNCTIONS: dict[str, tuple[int, object]] = {
    "sin": (1, _sympy("sin")),
    "cos": (1, _sympy("cos")),
    "tan": (1, _sympy("tan")),
    "asin": (1, _sympy("asin")),
    "acos": (1, _sympy("acos")),
    "atan": (1, _sympy("atan")),
    "atan2": (2, _sympy("atan2")),
    "sinh": (1, _sympy("sinh")),
    "cosh": (1, _sympy("cosh")),
    "tanh": (1, _sympy("tanh")),
    "exp": (1, _sympy("exp")),
    "log": (1, _sympy("log")),
    "sqrt": (1, _sympy("sqrt")),
    "abs": (1, _sympy("Abs")),
    "sign": (1, _sign),
    "min": (2, _sympy("Min")),
    "max": (2, _sympy("Max")),
}

#: Numeric versions of the functions, for folding constant sub-expressions.
_NUMERIC = {
    "sin": math.sin,
    "cos": math.cos,
    "tan": math.tan,
    "asin": math.asin,
    "acos": math.acos,
    "atan": math.atan,
    "atan2": math.atan2,
    "sinh": math.sinh,
    "cosh": math.cosh,
    "tanh": math.tanh,
    "exp": math.exp,
    "log": math.log,
    "sqrt": math.sqrt,
    "abs": abs,
    "sign": lambda v: float((v > 0) - (v < 0)),
    "min": min,
    "max": max,
}

RESERVED = frozenset(FUNCTIONS) | {"pi"}


def _describe(node: ast.AST) -> str:
    kinds = {
        ast.Attribute: "attribute access",
        ast.Subscript: "subscript",
        ast.Lambda: "lambda",
        ast.ListComp: "comprehension",
        ast.SetComp: "comprehension",
        ast.DictComp: "comprehension",
        ast.GeneratorExp: "comprehension",
        ast.Compare: "comparison",
        ast.BoolOp: "boolean operator",
        ast.IfExp: "conditional expression",
        ast.List: "list",
        ast.Tuple: "tuple",
        ast.Dict: "dict",
        ast.Set: "set",
        ast.Starred: "starred expression",
        ast.NamedExpr: "assignment",
        ast.JoinedStr: "string",
        ast.Await: "await",
        ast.Yield: "yield",
    }
    return kinds.get(type(node), type(node).__name__)


class _Builder:
    def __init__(self, key: str, names: Mapping[str, sp.Expr], scope: str):
        self.key = key
        self.names = names
        self.scope = scope

    def fail(self, msg: str):
        raise InputError(self.key, msg)

    def build(self, node: ast.AST, depth: int = 0):
        """Return a float (numeric sub-tree) or a sympy expression."""
        if depth > MAX_DEPTH:
            self.fail(f"expression nested deeper than {MAX_DEPTH} levels")
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                what = "string" if isinstance(v, (str, bytes)) else type(v).__name__
                self.fail(f"{what} literal {v!r:.40} is not allowed in an expression")
            if isinstance(v, int) and abs(v) > 10**15:
                v = float(v)
            v = float(v)
            if not math.isfinite(v):
                self.fail("number is not finite")
            return v
        if isinstance(node, ast.Name):
            return self._name(node.id)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            a = self.build(node.operand, depth + 1)
            return -a if isinstance(node.op, ast.USub) else a
        if isinstance(node, ast.BinOp):
            return self._binop(node, depth)
        if isinstance(node, ast.Call):
            return self._call(node, depth)
        self.fail(f"{_describe(node)} is not allowed in an expression")

    def _name(self, name: str):
        if name == "pi":
            return math.pi
        if name.startswith("__"):
            self.fail(f"name {name!r} is not allowed")
        if name in FUNCTIONS:
            self.fail(f"function {name!r} used without arguments")
        if name not in self.names:
            self.fail(f"unknown name {name!r} ({self.scope})")
        return self.names[name]

    def _binop(self, node: ast.BinOp, depth: int):
        ops = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}
        op = ops.get(type(node.op))
        if op is None:
            self.fail(f"operator {type(node.op).__name__} is not allowed (use + - * / **)")
        a = self.build(node.left, depth + 1)
        b = self.build(node.right, depth + 1)
        numeric = isinstance(a, float) and isinstance(b, float)
        if op == "**":
            if isinstance(b, float) and abs(b) > MAX_EXPONENT:
                self.fail(f"exponent {b:g} is too large (|exponent| <= {MAX_EXPONENT})")
            if numeric:
                try:
                    r = math.pow(a, b)
                except (OverflowError, ValueError, ZeroDivisionError):
                    self.fail(f"{a:g}**{b:g} is not a finite real number")
                if not math.isfinite(r):
                    self.fail(f"{a:g}**{b:g} is not a finite real number")
                return r
            return self._checked(sp.Pow, _sym(a), _sym(b))
        if numeric:
            try:
                r = {"+": a + b, "-": a - b, "*": a * b}[op] if op != "/" else a / b
            except ZeroDivisionError:
                self.fail("division by zero")
            if not math.isfinite(r):
                self.fail("constant sub-expression is not finite")
            return r
        a, b = _sym(a), _sym(b)
        if op == "/" and b == 0:
            self.fail("division by zero")
        fn = {"+": lambda: a + b, "-": lambda: a - b, "*": lambda: a * b, "/": lambda: a / b}[op]
        return self._checked(fn)

    def _checked(self, fn, *args):
        """Build one symbolic node; a value sympy finds undefined (nan, zoo) is an input error."""
        try:
            r = fn(*args)
        except (ValueError, TypeError, ZeroDivisionError, ArithmeticError):
            self.fail("expression is undefined (it contains an undefined value such as atan2(0, 0))")
        if r.has(sp.nan, sp.zoo, sp.oo, -sp.oo):
            self.fail("expression is undefined or infinite (such as 1/0 or atan2(0, 0)) for all values")
        return r

    def _call(self, node: ast.Call, depth: int):
        if not isinstance(node.func, ast.Name):
            self.fail(f"only plain function calls are allowed, not {_describe(node.func)}")
        fname = node.func.id
        if fname not in FUNCTIONS:
            if fname in self.names:
                self.fail(f"{fname!r} is not a function")
            allowed = ", ".join(sorted(FUNCTIONS))
            self.fail(f"unknown function {fname!r} (allowed: {allowed})")
        if node.keywords:
            self.fail(f"{fname}() takes no keyword arguments")
        arity, builder = FUNCTIONS[fname]
        if len(node.args) != arity:
            self.fail(f"{fname}() takes {arity} argument{'s' if arity > 1 else ''}, got {len(node.args)}")
        if any(isinstance(a, ast.Starred) for a in node.args):
            self.fail("starred arguments are not allowed")
        args = [self.build(a, depth + 1) for a in node.args]
        if all(isinstance(a, float) for a in args):
            try:
                r = float(_NUMERIC[fname](*args))
            except (ValueError, OverflowError, ZeroDivisionError):
                self.fail(f"{fname}() of {', '.join(f'{a:g}' for a in args)} is undefined")
            if not math.isfinite(r):
                self.fail(f"{fname}() of {', '.join(f'{a:g}' for a in args)} is not finite")
            return r
        return self._checked(builder, *[_sym(a) for a in args])


def _sym(v):
    if isinstance(v, float):
        if v.is_integer() and abs(v) < 1e15:
            return sp.Integer(int(v))
        return sp.Float(v)
    return v


def parse_expression(text, key: str, names: Mapping[str, sp.Expr], scope: str = "") -> sp.Expr:
    """Parse one expression of a problem file.

    Parameters
    ----------
    text : str or number
        The YAML value.  Numbers are accepted as they are.
    key : str
        Dotted YAML key, used in every error message.
    names : mapping
        Allowed names and the sympy objects they stand for.
    scope : str
        Human-readable list of the allowed names, for "unknown name" errors.

    Returns
    -------
    sympy.Expr
    """
    if isinstance(text, bool):
        raise InputError(key, "expected an expression or a number, got a boolean")
    if isinstance(text, (int, float)):
        v = float(text)
        if not math.isfinite(v):
            raise InputError(key, "number is not finite")
        return _sym(v)
    if not isinstance(text, str):
        raise InputError(key, f"expected an expression or a number, got {type(text).__name__}")
    if not text.strip():
        raise InputError(key, "empty expression")
    if len(text) > MAX_EXPR_CHARS:
        raise InputError(key, f"expression is {len(text)} characters long (limit {MAX_EXPR_CHARS})")
    if "\x00" in text:
        raise InputError(key, "expression contains a NUL character")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        why = exc.msg
        if "'" in text or '"' in text:
            why = ("a quote or a prime is not part of an expression (a state's rate is the value of its "
                   "key under dynamics:, e.g. x: v for x' = v)")
        elif "^" in text and "**" not in text:
            why += " (a power is written **)"
        raise InputError(key, f"syntax error in {text.strip()!r:.60}: {why}") from None
    except (RecursionError, MemoryError, ValueError):
        raise InputError(key, "expression is too deeply nested") from None
    try:
        return _sym(_Builder(key, names, scope).build(tree.body))
    except RecursionError:
        raise InputError(key, "expression is too deeply nested") from None


def parse_constant(text, key: str, constants: Mapping[str, float] | None = None) -> float:
    """Parse a constant expression (numbers, ``pi``, constants) to a float."""
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        v = float(text)                     # a YAML number: what parse_expression gives, without sympy
        if not math.isfinite(v):
            raise InputError(key, "number is not finite")
        return v
    names = {k: sp.Float(v) for k, v in (constants or {}).items()}
    e = parse_expression(text, key, names, scope=_scope_text(constants=list(names)))
    try:
        v = float(e)
    except (TypeError, ValueError):
        raise InputError(key, "expected a constant expression") from None
    if not math.isfinite(v):
        raise InputError(key, "value is not finite")
    return v


def _scope_text(states=(), controls=(), constants=(), definitions=()) -> str:
    def part(label, items):
        return f"{label}: {', '.join(items) if items else 'none'}"

    parts = [part("states", states), part("controls", controls), part("constants", constants)]
    if definitions:
        parts.append(part("definitions", definitions))
    return "; ".join(parts) if (states or controls) else part("constants", constants)
