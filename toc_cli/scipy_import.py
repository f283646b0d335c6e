"""A lighter ``import scipy``: notes that its decorators add to docstrings are not written.

From scipy 1.15 on, importing ``scipy.special`` (which ``scipy.integrate`` imports)
decorates about 260 functions with ``xp_capabilities``, and the decorator parses each
function's numpydoc docstring (``scipy._lib._docscrape.FunctionDoc``) only to append a
table of supported array backends to its Notes.  That parsing is about a quarter of a
second of every ``toc solve`` (``make bench-imports``), and toc never shows a scipy
docstring.  ``scipy._lib._util``'s ``_apply_over_batch`` (most of ``scipy.linalg``) does
the same on a smaller scale: it appends a note on batched arrays to the extended summary,
70 parses, about 15 ms of a warm ``toc solve``.

:func:`install` puts a finder on ``sys.meta_path`` that, when ``scipy._lib._array_api``
or ``scipy._lib._util`` is first imported, replaces that module's ``FunctionDoc`` by
:class:`_KeptDoc`: the function keeps its own docstring, without the note.  Anything
else asked of it builds the real ``FunctionDoc``, so a scipy that uses the class
differently loses nothing but the saving.

The same finder defers the numpy submodules that scipy's copy of the numpy namespace
(``scipy._lib.array_api_compat.numpy``, also imported by ``scipy.special``) imports only
to copy them: ``numpy.f2py``, ``numpy.testing`` and ``numpy.ma`` (about 0.1 s), and
``numpy.polynomial``, ``numpy.ctypeslib``, ``numpy.char``, ``numpy.rec`` and
``numpy.strings`` (about 7 ms; not ``numpy.random``, which ``scipy._lib._util`` imports
anyway).  numpy
imports each on first access; the copy keeps them as names that do the same (only
scipy's own test helpers use ``xp.testing``).  Nothing is imported until scipy is.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import re
import sys

#: modules whose ``FunctionDoc`` is only used to add a note to a docstring
_DOC_TARGETS = ("scipy._lib._array_api", "scipy._lib._util")
_CLONE_TARGET = "scipy._lib.array_api_compat.numpy"
#: packages created without running their ``__init__`` (:func:`_exec_lazy`).  Not
#: scipy.spatial (its ``__all__`` is built from ``dir()`` after imports whose side effects,
#: a submodule bound on the package, a lazy creation does not replay) nor scipy.special
#: (its names are bound twice, the second time by array-API wrappers that need the
#: modules a lazy lookup would import out of order)
_LAZY_TARGETS = ("scipy.optimize", "scipy.integrate", "scipy.interpolate", "scipy.integrate._ivp")
_TARGETS = (*_DOC_TARGETS, _CLONE_TARGET, *_LAZY_TARGETS)
#: numpy's lazily imported submodules that the namespace copy need not import
_DEFERRED = ("f2py", "testing", "ma", "polynomial", "ctypeslib", "char", "rec", "strings")


class _KeptDoc:
    """``FunctionDoc(f)`` as the capabilities and batching decorators use it:
    ``doc['Notes']`` and ``doc['Extended Summary']`` are lists the note goes into (and is
    dropped), ``str(doc)`` is a signature line followed by f's own docstring.  Other uses
    (``_transition_to_rng`` reads ``doc['Parameters']``) fall through to the real class."""

    def __init__(self, func, *args, **kwargs):
        self._args = (func, *args)
        self._kwargs = kwargs
        self._real_doc = None

    def _real(self):
        if self._real_doc is None:
            self._real_doc = _REAL["FunctionDoc"](*self._args, **self._kwargs)
        return self._real_doc

    def __getitem__(self, key):
        if key in _NOTE_SECTIONS and self._real_doc is None:
            return []
        return self._real()[key]

    def __str__(self):
        if self._real_doc is not None:
            return str(self._real_doc)
        return "\n" + (getattr(self._args[0], "__doc__", None) or "")

    def __getattr__(self, name):
        return getattr(self._real(), name)


_REAL: dict = {}
#: the sections the decorators only append a note to
_NOTE_SECTIONS = ("Notes", "Extended Summary")


class _Loader(importlib.abc.Loader):
    def __init__(self, inner, name):
        self._inner, self._name = inner, name

    def __getattr__(self, name):
        # the rest of the real loader's interface (get_resource_reader, is_package, ...)
        return getattr(self._inner, name)

    def create_module(self, spec):
        return self._inner.create_module(spec)

    def exec_module(self, module):
        if self._name == _CLONE_TARGET:
            _exec_clone(self._inner, module)
            return
        if self._name in _LAZY_TARGETS:
            _exec_lazy(self._inner, module)
            return
        self._inner.exec_module(module)
        real = getattr(module, "FunctionDoc", None)
        if real is not None and _REAL.setdefault("FunctionDoc", real) is real:
            module.FunctionDoc = _KeptDoc


def _exec_clone(inner, module) -> None:
    """Run the namespace copy with :data:`_DEFERRED` hidden from numpy's ``__all__`` and
    ``dir()``, then give the copy a module ``__getattr__`` (PEP 562) that fetches them from
    numpy on first use.  A numpy without those hooks, or with the submodules already
    imported, is copied as scipy does it."""
    import numpy

    ns = vars(numpy)
    real_all, real_dir = ns.get("__all__"), ns.get("__dir__")
    skip = tuple(n for n in _DEFERRED if n not in ns and f"numpy.{n}" not in sys.modules)
    if not skip or not isinstance(real_all, list) or not callable(real_dir):
        inner.exec_module(module)
        return
    numpy.__all__ = [n for n in real_all if n not in skip]
    numpy.__dir__ = lambda: [n for n in real_dir() if n not in skip]
    try:
        inner.exec_module(module)
    finally:
        numpy.__all__, numpy.__dir__ = real_all, real_dir
    own = vars(module).get("__getattr__")

    def __getattr__(name):
        if name in skip:
            value = getattr(numpy, name)
            setattr(module, name, value)
            return value
        if own is not None:
            return own(name)
        raise AttributeError(f"module {module.__name__!r} has no attribute {name!r}")

    module.__getattr__ = __getattr__
    if isinstance(vars(module).get("__all__"), list):
        module.__all__ = sorted(set(module.__all__) | set(skip))


def _import_plan(module) -> tuple[list, str | None] | None:
    """The package's relative imports, in order, as (sub, {name: name in sub}), (sub, None)
    for ``from .sub import *`` and (None, {name: name}) for ``from . import name`` (a
    submodule), with the package's docstring; None where its source cannot be read."""
    import ast

    try:
        with open(module.__spec__.origin, encoding="utf-8") as fh:
            tree = ast.parse(fh.read())
    except (OSError, SyntaxError, TypeError, ValueError):
        return None
    plan = []
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            star = any(a.name == "*" for a in node.names)
            plan.append((node.module, None if star else {a.asname or a.name: a.name for a in node.names}))
    return plan, ast.get_docstring(tree, clean=False)


_STATIC_ALL: dict = {}
#: ``__all__ = [`` or ``(`` at the start of a line (the top level), and any other binding
#: or change of it (then its value is not read from the text)
_ALL_ASSIGNED = re.compile(r"^__all__\s*=\s*([\[(])", re.M)
_ALL_CHANGED = re.compile(r"__all__\s*(\+=|\.(append|extend|insert|remove)\b|\[)|^__all__\s*=\s*[^\[(\s]", re.M)


def _static_all(fullname: str):
    """The names of a module's ``__all__`` when its source assigns it once, at the top level,
    a literal list or tuple of strings alone on its line(s), and never extends or rebinds it
    (read as text, without importing or parsing the module: scipy's are thousands of
    lines), else None."""
    if fullname in _STATIC_ALL:
        return _STATIC_ALL[fullname]
    import ast
    import importlib.util

    out = None
    try:
        spec = importlib.util.find_spec(fullname)
        origin = spec.origin if spec is not None else None
        if origin and origin.endswith(".py"):
            with open(origin, encoding="utf-8") as fh:
                text = fh.read()
            assigned = _ALL_ASSIGNED.findall(text)
            m = _ALL_ASSIGNED.search(text) if len(assigned) == 1 and not _ALL_CHANGED.search(text) else None
            if m is not None:
                end = text.index("]" if m.group(1) == "[" else ")", m.end())
                rest = text[end + 1:].split("\n", 1)[0].strip()
                value = ast.literal_eval(text[m.start(1):end + 1])
                if (not rest or rest.startswith("#")) and all(isinstance(v, str) for v in value):
                    out = frozenset(value)
    except (ImportError, OSError, SyntaxError, ValueError, TypeError):
        out = None
    _STATIC_ALL[fullname] = out
    return out


def _exec_lazy(inner, module) -> None:
    """Create the package without running its ``__init__``; a module ``__getattr__`` (PEP
    562) finds each public name the way the ``__init__``'s relative imports bind it (the
    last statement that gives it wins, as in Python), importing only the submodules that
    takes: an ``import *`` whose submodule's source assigns a literal ``__all__`` without
    the name is not imported.  A private name that no statement gives is the submodule of
    that name (scipy's own modules ask for them), and so is a public one where that submodule
exists.  Any other name, ``dir()``, or a source
    it cannot read runs the real ``__init__`` once (under a lock; again at the next access
    if it raised), over the names bound so far, and everything is as scipy made it.

    scipy.optimize's ``__init__`` imports every solver (linear programming, global
    optimizers, ``scipy.spatial``), scipy.integrate's every quadrature
    (``scipy.special``), and scipy.integrate._ivp every ODE method (the implicit ones
    import ``scipy.sparse.linalg`` and scipy.optimize's minimizers); toc wants the
    explicit Runge–Kutta steppers (toc_cli.model.ivp), solve_bvp, ode, least_squares,
    minimize and a spline.  ``tests/test_imports.py`` checks that every public name is the object the
    real ``__init__`` binds, and that ``__all__`` is a plain import's."""
    import importlib.util
    import threading

    found = _import_plan(module)
    if found is None:
        inner.exec_module(module)
        return
    plan, doc = found
    module.__doc__ = doc
    state = {"full": False}
    lock = threading.RLock()
    base = module.__name__

    def gives(sub, names, name):
        """(the statement binds name, the value)."""
        if names is not None:
            if name not in names:
                return False, None
            if sub is None:                                   # from . import name: a submodule
                return True, importlib.import_module(f"{base}.{names[name]}")
            return True, getattr(importlib.import_module(f"{base}.{sub}"), names[name])
        full = f"{base}.{sub}"
        listed = _static_all(full)          # also for a module being imported: its __all__ may come later
        if listed is not None and name not in listed:
            return False, None
        mod = importlib.import_module(full)
        public = getattr(mod, "__all__", None)
        if public is None:
            raise LookupError(sub)                # an import * of unknown names: run the real __init__
        return (True, getattr(mod, name)) if name in public else (False, None)

    def provided(name):
        if not name.startswith("_"):
            for sub, names in reversed(plan):         # the last binding wins
                hit, value = gives(sub, names, name)
                if hit:
                    return value
        # a name no statement gives: the submodule of that name, as ``from . import name``
        # finds it (scipy.integrate._ivp.rk imports its dop853_coefficients so)
        if importlib.util.find_spec(f"{base}.{name}") is not None:
            return importlib.import_module(f"{base}.{name}")
        raise LookupError(name)

    def full_init():
        with lock:
            if state["full"]:
                return
            state["full"] = True
            try:
                inner.exec_module(module)
            except BaseException:
                state["full"] = False         # as a failed import: tried again at the next access
                raise

    def __getattr__(name):
        if not state["full"] and not name.startswith("__"):
            try:
                value = provided(name)
            except (LookupError, ImportError, AttributeError):
                pass
            else:
                setattr(module, name, value)
                return value
        if not state["full"]:
            full_init()
            if name in vars(module):
                return vars(module)[name]
        raise AttributeError(f"module {base!r} has no attribute {name!r}")

    def __dir__():
        full_init()
        return sorted(vars(module))

    module.__getattr__, module.__dir__ = __getattr__, __dir__


class _Finder(importlib.abc.MetaPathFinder):
    def __init__(self):
        self._left = set(_TARGETS)

    def find_spec(self, fullname, path, target=None):
        if fullname not in self._left:
            return None
        self._left.discard(fullname)
        if not self._left:
            sys.meta_path.remove(self)          # each target once: find its real spec, wrap its loader
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None:
            return None
        spec.loader = _Loader(spec.loader, fullname)
        return spec


def install() -> None:
    """Put the finder in place unless scipy's module is already imported (idempotent)."""
    if all(t in sys.modules for t in _TARGETS) or any(isinstance(f, _Finder) for f in sys.meta_path):
        return
    sys.meta_path.insert(0, _Finder())
