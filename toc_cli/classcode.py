"""The compiled methods of dataclasses, kept between runs beside the derivation cache.

``@dataclass`` writes each class's ``__init__``, ``__repr__``, ``__eq__`` (and, for a
frozen class, ``__setattr__``, ``__delattr__`` and ``__hash__``) as source text and
compiles it with ``exec``.  toc defines about fifty dataclasses (the settings alone have
some 300 fields), so a ``toc solve`` compiles some 300 such texts before it reads its
problem: 35–50 ms of every process on Python 3.11, as much as its numpy import.

:func:`install` gives the ``dataclasses`` module an ``exec`` of its own (a module global
shadows the builtin; the module calls ``exec(text, globals, ns)`` on Python 3.11 to 3.13)
that looks the text's code object up in one marshal file of the cache directory
(:func:`toc_cli.cache.location`) and compiles only what is not there, exactly as the
builtin would (file name ``<string>``, no inherited ``__future__`` flags).  The process
that installed it writes what it compiled at its end (:func:`save`), atomically.

What is kept is toc's (and its libraries') class definitions compiled, nothing a problem
file says: no text from a problem reaches a dataclass.  The file is trusted as Python
trusts its ``__pycache__``: it is the user's own (created 0600 in the user's cache
directory), it is keyed by the interpreter (its version, bytecode tag and marshal
format), so no interpreter meets another's code objects, and each entry by a 128-bit
BLAKE2 hash of its exact text.  A file that does not read as such a table, or an entry
that is not a code object compiled from a text, is ignored and compiled anew.
``TOC_CACHE=off`` leaves ``dataclasses`` as it is; a directory that cannot be written
only costs the saving.
"""

from __future__ import annotations

import builtins
import hashlib
import marshal
import os
import sys
import types

#: Entries kept in the file at most (each run adds only the texts it compiled).
MAX_ENTRIES = 4000

_state: dict = {"installed": False, "pid": None, "codes": {}, "new": {}, "used": set(), "path": None}
stats = {"hits": 0, "compiled": 0, "refused": 0}


def _file_name() -> str:
    tag = f"{sys.version}|{sys.implementation.cache_tag}|{marshal.version}"
    return f"classcode-{hashlib.sha256(tag.encode()).hexdigest()[:16]}.marshal"


def _key(text: str) -> bytes:
    return hashlib.blake2b(text.encode(), digest_size=16).digest()


def install() -> bool:
    """Give ``dataclasses`` the caching ``exec`` (once per process); False where the cache
    is off or already installed."""
    from . import cache

    if _state["installed"] or not cache.enabled():
        return False
    import dataclasses

    path = cache.location() / _file_name()
    _state.update(installed=True, pid=os.getpid(), path=path, codes=_read(path), new={}, used=set())
    dataclasses.exec = _exec
    return True


def _read(path) -> dict:
    try:
        with open(path, "rb") as fh:
            got = marshal.load(fh)
    except (OSError, EOFError, ValueError, TypeError):
        return {}
    return got if isinstance(got, dict) else {}


def _exec(source, globals=None, locals=None, /):
    """``builtins.exec``, with a text's compiled code taken from the file where it fits."""
    if not isinstance(source, str):
        return builtins.exec(source, globals, locals)
    key = _key(source)
    code = _state["codes"].get(key)
    if code is not None and not _fits(code):
        stats["refused"] += 1
        code = None
    if code is None:
        code = compile(source, "<string>", "exec", dont_inherit=True)
        _state["new"][key] = code
        stats["compiled"] += 1
    else:
        stats["hits"] += 1
        _state["used"].add(key)
    return builtins.exec(code, globals, locals)


def _fits(code) -> bool:
    """A code object compiled from a text (as every entry :func:`_exec` stores is)."""
    return isinstance(code, types.CodeType) and code.co_filename == "<string>"


def save() -> None:
    """Write the texts this process compiled (with those already there, up to
    :data:`MAX_ENTRIES`) to the file, atomically; only in the process that installed the
    cache (not a forked child), and never an error (an unwritable cache is skipped)."""
    new, path = _state["new"], _state["path"]
    if not new or path is None or _state["pid"] != os.getpid():
        return
    merged = {**_read(path), **new}
    if len(merged) > MAX_ENTRIES:           # past the bound: only what this process used
        codes = _state["codes"]
        merged = {**{k: codes[k] for k in _state["used"] if k in codes}, **new}
    from .cache import write_atomically

    if not write_atomically(path, lambda fh: marshal.dump(merged, fh), binary=True):
        return
    _state["codes"] = merged
    _state["new"] = {}


def discard() -> None:
    """Forget what this process compiled, and write nothing at its end (``toc cache clear``:
    the file it removed stays removed)."""
    _state["new"] = {}
    _state["path"] = None


def files(root) -> list:
    """The class-code files under the cache directory ``root``."""
    return sorted(root.glob("classcode-*.marshal")) if root.is_dir() else []
