"""A lighter ``import scipy``: its array-API capability notes are not written into docstrings.

From scipy 1.15 on, importing ``scipy.special`` (which ``scipy.integrate`` imports)
decorates about 260 functions with ``xp_capabilities``, and the decorator parses each
function's numpydoc docstring (``scipy._lib._docscrape.FunctionDoc``) only to append a
table of supported array backends to its Notes.  That parsing is about a quarter of a
second of every ``toc solve`` (``make bench-imports``), and toc never shows a scipy
docstring.

:func:`install` puts a finder on ``sys.meta_path`` that, when ``scipy._lib._array_api``
is first imported, replaces that module's ``FunctionDoc`` by :class:`_KeptDoc`: the
function keeps its own docstring, without the note.  Anything else asked of it builds
the real ``FunctionDoc``, so a scipy that uses the class differently loses nothing but
the saving.  Nothing is imported until scipy is.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import sys

_TARGET = "scipy._lib._array_api"


class _KeptDoc:
    """``FunctionDoc(f)`` as the capabilities decorator uses it: ``doc['Notes']`` is a
    list the note goes into (and is dropped), ``str(doc)`` is a signature line followed by
    f's own docstring.  Other uses fall through to the real class."""

    def __init__(self, func, *args, **kwargs):
        self._args = (func, *args)
        self._kwargs = kwargs
        self._real_doc = None

    def _real(self):
        if self._real_doc is None:
            self._real_doc = _REAL["FunctionDoc"](*self._args, **self._kwargs)
        return self._real_doc

    def __getitem__(self, key):
        if key == "Notes" and self._real_doc is None:
            return []
        return self._real()[key]

    def __str__(self):
        if self._real_doc is not None:
            return str(self._real_doc)
        return "\n" + (getattr(self._args[0], "__doc__", None) or "")

    def __getattr__(self, name):
        return getattr(self._real(), name)


_REAL: dict = {}


class _Loader(importlib.abc.Loader):
    def __init__(self, inner):
        self._inner = inner

    def create_module(self, spec):
        return self._inner.create_module(spec)

    def exec_module(self, module):
        self._inner.exec_module(module)
        real = getattr(module, "FunctionDoc", None)
        if real is not None and "FunctionDoc" not in _REAL:
            _REAL["FunctionDoc"] = real
            module.FunctionDoc = _KeptDoc


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path, target=None):
        if fullname != _TARGET:
            return None
        sys.meta_path.remove(self)              # once: find the real spec, then wrap its loader
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None:
            return None
        spec.loader = _Loader(spec.loader)
        return spec


def install() -> None:
    """Put the finder in place unless scipy's module is already imported (idempotent)."""
    if _TARGET in sys.modules or any(isinstance(f, _Finder) for f in sys.meta_path):
        return
    sys.meta_path.insert(0, _Finder())
