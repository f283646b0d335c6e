"""Modules imported on first use.

``from toc_cli.lazy import sympy as sp`` gives a stand-in whose first attribute access
imports sympy (about a second).  A solve whose derivations all come from the derivation
cache (toc_cli.cache) and whose problem comes from its parse snapshot
(toc_cli.model.problem) never touches ``sp`` and so never imports sympy.
"""

from __future__ import annotations

import importlib


class LazyModule:
    """A module imported at the first attribute access, then delegated to."""

    def __init__(self, name: str):
        self.__dict__["_name"] = name
        self.__dict__["_module"] = None

    def _load(self):
        mod = self.__dict__["_module"]
        if mod is None:
            mod = importlib.import_module(self.__dict__["_name"])
            self.__dict__["_module"] = mod
        return mod

    def __getattr__(self, attr: str):
        return getattr(self._load(), attr)

    def __repr__(self) -> str:
        state = "imported" if self.__dict__["_module"] is not None else "not imported yet"
        return f"<lazy module {self.__dict__['_name']!r} ({state})>"


sympy = LazyModule("sympy")
