"""The compiled dataclass methods kept between runs (toc_cli.classcode): the same code as
the builtin compilation, taken from the file on a second run, and a corrupt, foreign or
switched-off file costing only the saving."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import toc_cmd

# Defines a dataclass whose methods cover every kind the module generates (init with
# defaults and a factory, repr, eq, frozen setattr/delattr, hash), then prints the
# marshalled code of each method, the module's counters and what the instances do.
SNIPPET = r"""
import dataclasses, inspect, json, marshal, sys
from toc_cli import classcode
installed = classcode.install() if sys.argv[1] == "on" else False

@dataclasses.dataclass(frozen=True)
class Point:
    a: int
    b: float = 2.5
    tags: tuple = dataclasses.field(default_factory=tuple)
    label: str = "p"

p, q = Point(1), Point(1, tags=(3,))
try:
    p.a = 5
    frozen = False
except dataclasses.FrozenInstanceError:
    frozen = True
codes = {name: marshal.dumps(getattr(Point, name).__code__).hex()
         for name in ("__init__", "__repr__", "__eq__", "__setattr__", "__delattr__", "__hash__")}
classcode.save()
print(json.dumps({"installed": installed, "stats": classcode.stats, "codes": codes, "repr": repr(q),
                  "eq": [p == Point(1), p == q], "hash": hash(p) == hash(Point(1)), "frozen": frozen,
                  "annotation": inspect.signature(Point.__init__).parameters["a"].annotation is int}))
"""


def _run(cache: Path, mode: str = "on", **env) -> dict:
    e = {**os.environ, "TOC_CACHE_DIR": str(cache), **env}
    r = subprocess.run([sys.executable, "-c", SNIPPET, mode], capture_output=True, text=True, env=e)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def _files(cache: Path) -> list[Path]:
    return sorted(cache.glob("classcode-*.marshal"))


def test_a_second_run_takes_the_code_the_builtin_compiles(tmp_path):
    stock = _run(tmp_path / "stock", "off")
    first = _run(tmp_path / "cache")
    assert first["installed"] and first["stats"]["compiled"] >= 6 and first["stats"]["hits"] == 0
    assert len(_files(tmp_path / "cache")) == 1
    second = _run(tmp_path / "cache")
    assert second["stats"]["compiled"] == 0 and second["stats"]["hits"] == first["stats"]["compiled"]
    for got in (first, second):
        # the very code the builtin exec compiles (no __future__ flag of toc's module leaks
        # into it: the __init__ annotation is the class itself, not a string)
        assert got["codes"] == stock["codes"]
        assert got["annotation"] and got["frozen"] and got["hash"]
        assert got["eq"] == [True, False]
        assert got["repr"] == "Point(a=1, b=2.5, tags=(3,), label='p')" == stock["repr"]


def test_a_corrupt_or_foreign_file_is_compiled_anew_and_rewritten(tmp_path):
    import marshal

    cache = tmp_path / "cache"
    first = _run(cache)
    path = _files(cache)[0]
    for bad in (b"not a marshal file", marshal.dumps([1, 2, 3])):
        path.write_bytes(bad)
        got = _run(cache)
        assert got["stats"]["hits"] == 0 and got["stats"]["compiled"] == first["stats"]["compiled"]
        assert _run(cache)["stats"]["hits"] == first["stats"]["compiled"]          # rewritten whole
    # an entry under a text's key that is not code compiled from a text: refused, compiled
    table = marshal.loads(path.read_bytes())
    table = {k: 42 for k in table}
    path.write_bytes(marshal.dumps(table))
    got = _run(cache)
    assert got["stats"]["refused"] == got["stats"]["compiled"] == first["stats"]["compiled"]
    assert got["codes"] == first["codes"]


def test_off_leaves_dataclasses_alone_and_writes_nothing(tmp_path):
    got = _run(tmp_path / "cache", TOC_CACHE="off")
    assert not got["installed"] and got["stats"]["compiled"] == 0
    assert _files(tmp_path / "cache") == []


def test_the_cli_keeps_the_file_and_cache_clear_removes_it(tmp_path):
    env = {**os.environ, "TOC_CACHE_DIR": str(tmp_path / "cache")}
    r = subprocess.run([*toc_cmd(), "version"], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert len(_files(tmp_path / "cache")) == 1
    r = subprocess.run([*toc_cmd(), "cache", "clear"], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert _files(tmp_path / "cache") == []
    # a first run that clears: what it compiled is not written back after the clear
    env["TOC_CACHE_DIR"] = str(tmp_path / "other")
    r = subprocess.run([*toc_cmd(), "cache", "clear"], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert _files(tmp_path / "other") == []


@pytest.mark.skipif(sys.platform == "win32", reason="fork")
def test_a_forked_child_never_writes_the_file(tmp_path):
    snippet = r"""
import dataclasses, os, sys
from toc_cli import classcode
classcode.install()
pid = os.fork()
if pid == 0:
    @dataclasses.dataclass
    class Child:
        x: int = 1
    classcode.save()
    os._exit(0)
os.waitpid(pid, 0)
"""
    env = {**os.environ, "TOC_CACHE_DIR": str(tmp_path / "cache")}
    r = subprocess.run([sys.executable, "-c", snippet], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert _files(tmp_path / "cache") == []
