"""The package graph flows one way, the strategy list is where the README says it is."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "toc_cli"
#: Lowest first: a module may import from its own package and from packages before it.
LAYERS = ["", "model", "loop", "check", "finish", "candidates", "solve", "io", "commands"]


def _modules():
    """Every module but ``__main__`` (the entry point: above every package)."""
    for f in sorted(PKG.rglob("*.py")):
        rel = f.relative_to(PKG)
        if rel.name == "__main__.py":
            continue
        yield f, (rel.parts[0] if len(rel.parts) == 2 else "")


def _imports(f: Path, here: str):
    """(package, module, at top level) of every toc_cli import in ``f``, resolved."""
    tree = ast.parse(f.read_text())
    top = {id(n) for n in tree.body}
    type_only = set()
    for n in tree.body:                           # `if TYPE_CHECKING:` blocks import types only
        if isinstance(n, ast.If) and getattr(n.test, "id", "") == "TYPE_CHECKING":
            type_only |= {id(m) for m in ast.walk(n)}
    for n in ast.walk(tree):
        if not isinstance(n, ast.ImportFrom) or id(n) in type_only:
            continue
        if n.level == 0:
            if not (n.module or "").startswith("toc_cli"):
                continue
            parts = n.module.split(".")[1:]
        else:
            base = [here] if here and n.level == 1 else []
            parts = base + (n.module.split(".") if n.module else [])
        if not parts:
            continue
        pkg = parts[0] if parts[0] in LAYERS else ""
        mod = ".".join(parts)
        yield pkg, mod, id(n) in top


def test_no_import_from_a_higher_package():
    bad = []
    for f, here in _modules():
        for pkg, mod, _ in _imports(f, here):
            if LAYERS.index(pkg) > LAYERS.index(here):
                bad.append(f"{f.relative_to(PKG)} imports {mod}")
    assert not bad, bad


def test_no_import_cycle_at_module_level():
    graph = {}
    for f, here in _modules():
        name = ".".join(f.relative_to(PKG).with_suffix("").parts)
        graph[name] = {mod for _, mod, top in _imports(f, here) if top}
    seen, stack = set(), []

    def visit(n):
        if n in stack:
            pytest.fail(f"import cycle: {' -> '.join(stack[stack.index(n):] + [n])}")
        if n in seen or n not in graph:
            return
        stack.append(n)
        for d in graph[n]:
            visit(d)
        stack.pop()
        seen.add(n)

    for n in graph:
        visit(n)


def test_the_strategy_list_is_one_module_the_readme_shows():
    from toc_cli.solve.strategies import STRATEGIES

    readme = (PKG.parent / "README.md").read_text() + "".join(
        p.read_text() for p in (PKG.parent / "docs").glob("*.md"))
    names = [s.name for s in STRATEGIES]
    assert len(names) == len(set(names))
    missing = [n for n in names if n not in readme]
    assert not missing, f"strategies the docs do not name: {missing}"
