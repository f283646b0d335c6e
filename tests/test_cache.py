"""The derivation cache (toc_cli.cache): the same numbers from disk as from sympy, corrupt
or foreign entries rebuilt, atomic writes under concurrent workers, and off when asked."""

import json
import multiprocessing as mp

import numpy as np
import pytest
import sympy as sp

from toc_cli import cache

x, y, z = sp.symbols("x y z", real=True)
EXPRS = [sp.sin(x) * sp.exp(-y) + sp.atan2(y, x), sp.sqrt(x**2 + 1) * sp.cos(z) - sp.pi,
         sp.tanh(x - z) * sp.Abs(y), sp.log(1 + x**2) + sp.Max(x, y) - sp.Min(y, z), sp.sign(x) * y**3,
         sp.Heaviside(x) * z]


def _points(k=20, seed=0):
    return np.random.default_rng(seed).uniform(-2, 2, size=(3, k))


def _reference(exprs, modules, pts):
    f = sp.lambdify([x, y, z], exprs, modules=modules)
    return np.array([np.asarray(f(*pts[:, i]), float) for i in range(pts.shape[1])])


def _through_cache(exprs, modules, pts):
    f = cache.compiled([x, y, z], exprs, modules=modules, cse=True)
    return np.array([np.asarray(f(*pts[:, i]), float) for i in range(pts.shape[1])])


@pytest.mark.parametrize("modules", ["numpy", "math"])
def test_a_disk_entry_gives_the_same_numbers_as_sympy(cold, modules):
    exprs = EXPRS if modules == "numpy" else EXPRS[:5]          # math has no Heaviside
    pts = _points()
    ref = _reference(exprs, modules, pts)
    before = dict(cache.stats)
    built = _through_cache(exprs, modules, pts)
    assert cache.stats["built"] == before["built"] + 1
    assert len(list(cold.glob("*.json"))) == 1
    cache._memory.clear()                                  # a new process: only the disk is left
    loaded = _through_cache(exprs, modules, pts)
    assert cache.stats["disk"] == before["disk"] + 1
    assert np.allclose(built, ref, rtol=1e-14, atol=1e-14) and np.array_equal(built, loaded)


def test_another_expression_is_another_entry(cold):
    cache.compiled([x, y, z], EXPRS[:2])
    cache.compiled([x, y, z], [EXPRS[0], EXPRS[1] + 1])
    assert len(list(cold.glob("*.json"))) == 2


@pytest.mark.parametrize("damage", ["truncated", "checksum", "module", "version"])
def test_a_corrupt_or_foreign_entry_is_rebuilt(cold, damage):
    pts = _points()
    ref = _through_cache(EXPRS, "numpy", pts)
    (path,) = cold.glob("*.json")
    text = path.read_text()
    entry = json.loads(text)
    if damage == "truncated":
        path.write_text(text[: len(text) // 2])
    elif damage == "checksum":
        entry["source"] = entry["source"].replace("return", "return 0 *", 1)
        path.write_text(json.dumps(entry))
    elif damage == "module":                      # a global bound to a module outside the allowed ones
        name = next(iter(entry["globals"]))
        entry["globals"][name] = ["os", "system"]
        path.write_text(json.dumps(entry))
    else:
        entry["toc"] = "0.0.0"
        path.write_text(json.dumps(entry))
    cache._memory.clear()
    before = dict(cache.stats)
    got = _through_cache(EXPRS, "numpy", pts)
    assert cache.stats["rebuilt"] == before["rebuilt"] + 1 and cache.stats["disk"] == before["disk"]
    assert np.array_equal(got, ref)
    fresh = json.loads(path.read_text())                 # rewritten whole, with its own checksum
    assert fresh["toc"] == cache.__version__ and fresh["globals"]
    assert all(mod in cache.ALLOWED_MODULES for mod, _ in fresh["globals"].values())
    cache._memory.clear()
    _through_cache(EXPRS, "numpy", pts)
    assert cache.stats["disk"] == before["disk"] + 1     # the rewritten entry loads


def test_off_writes_nothing(cold, monkeypatch):
    monkeypatch.setenv("TOC_CACHE", "off")
    pts = _points()
    assert np.allclose(_through_cache(EXPRS, "numpy", pts), _reference(EXPRS, "numpy", pts), rtol=1e-14)
    assert not cold.exists() or not list(cold.glob("*.json"))


def _worker(args):
    directory, seed = args
    import os

    os.environ["TOC_CACHE_DIR"] = directory
    cache._memory.clear()
    pts = _points(5, seed)
    return _through_cache(EXPRS, "numpy", pts).tolist()


@pytest.mark.skipif("fork" not in mp.get_all_start_methods(), reason="needs fork")
def test_concurrent_workers_leave_one_valid_entry(cold):
    with mp.get_context("fork").Pool(4) as pool:
        got = pool.map(_worker, [(str(cold), s) for s in range(8)])
    for s, g in enumerate(got):
        assert np.allclose(g, _reference(EXPRS, "numpy", _points(5, s)), rtol=1e-14, atol=1e-14)
    assert len(list(cold.glob("*.json"))) == 1 and not list(cold.glob(".tmp-*"))
    cache._memory.clear()
    before = dict(cache.stats)
    _through_cache(EXPRS, "numpy", _points())
    assert cache.stats["disk"] == before["disk"] + 1


def test_the_directory_is_bounded(cold, monkeypatch):
    monkeypatch.setattr(cache, "MAX_BYTES", 4000)
    for k in range(12):
        cache.compiled([x, y, z], [EXPRS[0] + k, EXPRS[1] * (k + 2)])
    assert sum(f.stat().st_size for f in cold.glob("*.json")) <= 4000


def test_a_cached_pmp_system_is_the_derived_one(cold):
    """derive() from disk (the symbolic system skipped) evaluates like the derivation."""
    from toc_cli.model.pmp import derive
    from toc_cli.model.problem import load_problem
    from conftest import PROBLEMS

    p = load_problem(PROBLEMS / "robot_arm.yaml")
    first = derive(p)
    cache._memory.clear()
    before = dict(cache.stats)
    second = derive(p)
    assert cache.stats["disk"] == before["disk"] + 1 and second._symbolic is None
    rng = np.random.default_rng(1)
    y = rng.uniform(0.5, 1.5, size=(2 * p.n, 7))
    R = (1.0, 2.0, 3.0)
    assert np.array_equal(first.rhs(y, R), second.rhs(y, R))
    assert np.array_equal(first.jac(y, R), second.jac(y, R))
    assert second.H_sym == first.H_sym                  # derived on demand when asked for


def test_cache_commands(cold):
    from inproc import toc

    cache.compiled([x, y, z], EXPRS[:2])
    r = toc("cache", "info", "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["entries"] == 1
    r = toc("cache", "clear")
    assert r.returncode == 0 and "removed 1 entries" in r.stdout
    assert json.loads(toc("cache", "info", "--json").stdout)["entries"] == 0


def test_expression_entries_are_read_by_a_whitelist_never_by_eval():
    from toc_cli.cache import expr_from_text, expr_text

    e = sp.Piecewise((sp.sin(x) * y / 3, x < 1), (sp.atan2(x, y) + sp.pi * sp.Float(0.05236), True)) \
        + sp.sign(x) * sp.sqrt(x**2 + 1) + sp.Max(x, 2) + sp.exp(-x) + sp.Abs(z) + sp.Heaviside(x)
    for v in (e, (e, x, y), None, sp.Rational(-1, 2), x**-2, sp.Symbol("q", positive=True)):
        assert expr_from_text(expr_text(v)) == v
    for bad in ("__import__('os').system('true')", "Symbol('x').__class__", "Add(*[1])", "eval('1')",
                "Symbol(**{'real': True})", "Symbol('x').subs(1, 2)", "(lambda: 1)()", "Function('f')(x)"):
        with pytest.raises((ValueError, SyntaxError)):
            expr_from_text(bad)


def test_a_singular_law_from_the_cache_is_the_derived_one(cold):
    """The Dubins car's law u = 0 and the robot arm's first law (none) come back the same
    from disk, and a tampered entry is derived again instead of read."""
    from toc_cli.model.problem import load_problem
    from toc_cli.model.singular import _law_entry, singular_law
    from conftest import PROBLEMS

    p = load_problem(PROBLEMS / "dubins_car.yaml")
    i = p.controls.index("u") if "u" in p.controls else 0
    first = singular_law(p, i)
    before = dict(cache.stats)
    second = singular_law(p, i)
    assert cache.stats["disk"] == before["disk"] + 1
    assert second == first and second.constant == first.constant
    if first.law is not None:
        pts = np.random.default_rng(2).uniform(-1, 1, size=(2 * p.n, 5))
        w = np.zeros((len(first.others), 5))
        assert np.array_equal(first.law_fn(pts[: p.n], pts[p.n:], w), second.law_fn(pts[: p.n], pts[p.n:], w))
    path, _, _ = _law_entry(p, i, None)
    entry = json.loads(path.read_text())
    entry["payload"]["law"] = "__import__('os').system('false')"
    entry["checksum"] = cache._checksum(json.dumps(entry["payload"], sort_keys=True), {}, "data")
    path.write_text(json.dumps(entry))
    third = singular_law(p, i)                       # refused by the reader: derived again
    assert third == first


def test_constraint_derivatives_from_the_cache_are_the_derived_ones(cold):
    from toc_cli.model.constraint_kit import NoBoundaryLaw, time_derivatives
    from toc_cli.model.problem import load_problem
    from conftest import PROBLEMS

    p = load_problem(PROBLEMS / "jerk_limited_move.yaml")
    for c in p.path_constraints:
        try:
            first = time_derivatives(p, c.g)
        except NoBoundaryLaw as exc:
            before = dict(cache.stats)
            with pytest.raises(NoBoundaryLaw, match=str(exc)[:20]):
                time_derivatives(p, c.g)
            assert cache.stats["disk"] == before["disk"] + 1
            continue
        before = dict(cache.stats)
        assert time_derivatives(p, c.g) == first
        assert cache.stats["disk"] == before["disk"] + 1
        assert len(first) >= 2 and first[-1].free_symbols & set(p.u_syms)


def test_the_linear_model_from_the_cache_is_the_derived_one(cold):
    from toc_cli.model.pmp import linearize
    from toc_cli.model.problem import load_problem
    from conftest import PROBLEMS

    for name in ("robot_arm", "double_spring_mass", "two_link_arm"):     # no linear_model: key in the file
        p = load_problem(PROBLEMS / f"{name}.yaml")
        A, B = linearize(p)
        before = dict(cache.stats)
        A2, B2 = linearize(p)
        assert cache.stats["disk"] == before["disk"] + 1
        assert np.array_equal(A, A2) and np.array_equal(B, B2)


def test_sympy_version_without_importlib_metadata_is_the_installed_one():
    from importlib.metadata import version

    cache.sympy_version.cache_clear()
    assert cache.sympy_version() == version("sympy")
