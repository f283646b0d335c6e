"""The lighter scipy import (toc_cli.scipy_import) and what each command leaves unimported."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(code: str) -> dict:
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_scipy_docstrings_are_kept_without_the_capability_note():
    """With the finder installed, scipy's decorated functions keep their own docstrings
    (compared with a plain import in another interpreter), only the backend note is gone,
    and the numerics are scipy's."""
    probe = ("import json, scipy.special, scipy.integrate, scipy.optimize; "
             "from scipy.integrate import solve_ivp; "
             "d = scipy.special.erf.__doc__ or ''; "
             "y = float(solve_ivp(lambda t, y: -y, (0, 1), [1.0], rtol=1e-10, atol=1e-12).y[0, -1]); "
             "print(json.dumps({'has_doc': 'error function' in d, 'note': 'Array API' in d, 'y': y, "
             "'doc_head': d.split('Parameters')[0][-200:]}))")
    plain = _run(probe)
    hooked = _run("from toc_cli.scipy_import import install; install(); " + probe)
    assert hooked["has_doc"] and plain["has_doc"]
    if not plain["note"]:
        pytest.skip("this scipy writes no array-API note: the finder has nothing to save")
    assert not hooked["note"]
    assert hooked["y"] == plain["y"] and abs(hooked["y"] - 0.36787944117144233) < 1e-9


def test_linalg_batch_note_is_not_written_and_the_numerics_are_scipys():
    """scipy.linalg's batched functions (``_apply_over_batch``) keep their own docstring
    without the batch note under the finder, and compute what a plain import computes."""
    probe = ("import json, numpy as np, scipy.linalg as L, scipy._lib._util as U; "
             "d = L.solve_triangular.__doc__ or ''; "
             "x = L.solve_triangular(np.array([[2.0, 0.0], [1.0, 3.0]]), np.array([1.0, 2.0]), lower=True); "
             "e = L.expm(np.array([[0.0, 1.0], [-1.0, 0.0]])); "
             "print(json.dumps({'note': 'batch' in d and 'zero-size batches' in d, 'has_doc': 'triangular' in d, "
             "'x': x.tolist(), 'e': e.tolist(), 'stub': U.FunctionDoc.__name__}))")
    plain = _run(probe)
    hooked = _run("from toc_cli.scipy_import import install; install(); " + probe)
    if not plain["note"]:
        pytest.skip("this scipy writes no batch note: the finder has nothing to save")
    assert plain["has_doc"] and hooked["has_doc"] and not hooked["note"]
    assert hooked["stub"] == "_KeptDoc" and plain["stub"] == "FunctionDoc"
    assert hooked["x"] == plain["x"] and hooked["e"] == plain["e"]


def test_other_uses_of_the_doc_class_get_the_real_parse():
    """Anything but the decorator's two uses builds scipy's own FunctionDoc."""
    out = _run("import json; from toc_cli.scipy_import import install; install(); "
               "import scipy.special; import scipy._lib._array_api as aa; "
               "from scipy._lib._docscrape import FunctionDoc; "
               "d = aa.FunctionDoc(scipy.special.erf); "
               "print(json.dumps({'stub': aa.FunctionDoc is not FunctionDoc, "
               "'params': [p.name for p in d['Parameters']], "
               "'same': d['Parameters'] == FunctionDoc(scipy.special.erf)['Parameters']}))")
    assert out["stub"] and out["same"] and out["params"]


def test_help_imports_no_scipy_sympy_matplotlib_or_casadi():
    code = ("import json, sys; sys.argv = ['toc', '--help']; from toc_cli.commands import cli; "
            "import contextlib, io\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    try:\n        cli.app()\n    except SystemExit:\n        pass\n"
            "print(json.dumps({m: m in sys.modules for m in ('scipy', 'sympy', 'matplotlib', 'casadi')}))")
    out = _run(code)
    assert out == {"scipy": False, "sympy": False, "matplotlib": False, "casadi": False}


@pytest.mark.parametrize("package, used, unused", [
    ("scipy.optimize", "least_squares, minimize, minimize_scalar, OptimizeResult",
     ("scipy.optimize._linprog", "scipy.optimize._shgo", "scipy.optimize._differentialevolution")),
    ("scipy.integrate", "solve_ivp, solve_bvp, ode, odeint",
     ("scipy.integrate._quadrature", "scipy.integrate._cubature", "scipy.special")),
    ("scipy.interpolate", "CubicSpline, PPoly", ("scipy.interpolate._rbfinterp", "scipy.interpolate._rgi")),
])
def test_scipy_packages_are_created_lazily_and_give_the_same_objects(package, used, unused):
    """With the lighter import, the names toc uses come without the rest of the package
    (the modules in ``unused`` are not imported); every public name of a plain import
    resolves, lazily, to the very object the real __init__ then binds to it (the
    __init__ is run last, in the same process), and __all__ is a plain import's."""
    plain = _run(f"import json, {package} as o; print(json.dumps(sorted(o.__all__)))")
    code = ("import json, sys; from toc_cli.scipy_import import install; install(); "
            f"from {package} import {used}; import {package} as o; "
            f"light = [m for m in {unused!r} if m in sys.modules]; "
            f"names = {plain!r}; "
            "got = {n: getattr(o, n) for n in names}; "
            "every = sorted(o.__all__); "
            "diff = [n for n in names if vars(o)[n] is not got[n]]; "
            "print(json.dumps({'light': light, 'diff': diff, 'all': every}))")
    out = _run(code)
    assert out["light"] == []
    assert out["diff"] == []
    assert out["all"] == plain


def test_the_ode_package_is_created_lazily_and_gives_the_same_objects():
    """scipy.integrate._ivp (no __all__): the explicit steppers and the dense-output class
    come without the implicit methods and scipy.sparse.linalg; each public name of a plain
    import (its dir()) resolves lazily to the object the real __init__ binds (dir() runs
    it, last)."""
    plain = _run("import json, scipy.integrate._ivp as o; "
                 "print(json.dumps(sorted(n for n in dir(o) if not n.startswith('_'))))")
    unused = ("scipy.integrate._ivp.ivp", "scipy.integrate._ivp.bdf", "scipy.integrate._ivp.radau",
              "scipy.sparse.linalg")
    out = _run("import json, sys; from toc_cli.scipy_import import install; install(); "
               "from scipy.integrate._ivp.rk import DOP853; from scipy.integrate._ivp.common import OdeSolution; "
               f"light = [m for m in {unused!r} if m in sys.modules]; "
               "import scipy.integrate._ivp as o; "
               f"names = {plain!r}; "
               "got = {n: getattr(o, n) for n in names}; "
               "full = sorted(n for n in dir(o) if not n.startswith('_')); "
               "diff = [n for n in names if vars(o)[n] is not got[n]]; "
               "print(json.dumps({'light': light, 'diff': diff, 'full': full}))")
    assert out["light"] == []
    assert out["diff"] == []
    assert out["full"] == plain


def test_a_lazy_package_whose_real_init_fails_is_tried_again_and_dir_runs_it():
    """The real __init__ of a lazy package that raises (here: a module it imports is
    blocked) leaves it as a failed import does: the next access runs it again, and then
    the package is a plain import's (its __all__, dir() without the two hooks, and its
    docstring, which the lazy package has from the start)."""
    plain = _run("import json, scipy.optimize as o; "
                 "print(json.dumps({'all': sorted(o.__all__), 'dir': sorted(dir(o)), 'doc': o.__doc__}))")
    out = _run("import json, sys; from toc_cli.scipy_import import install; install(); "
               "from scipy.optimize import least_squares; import scipy.optimize as o; doc = o.__doc__; "
               "saved = sys.modules.get('scipy.spatial'); sys.modules['scipy.spatial'] = None\n"
               "try:\n    o.linear_sum_assignment_that_is_not_there\n    first = 'no error'\n"
               "except Exception as exc:\n    first = type(exc).__name__\n"
               "del sys.modules['scipy.spatial']\n"
               "if saved is not None: sys.modules['scipy.spatial'] = saved\n"
               "d = [n for n in dir(o) if n not in ('__getattr__', '__dir__')]\n"
               "print(json.dumps({'first': first, 'all': sorted(o.__all__), 'dir': sorted(d), 'doc': doc, "
               "'shgo': callable(o.shgo)}))")
    assert out["first"] in ("ImportError", "ModuleNotFoundError")
    assert out["shgo"] and out["all"] == plain["all"] and out["dir"] == plain["dir"]
    assert out["doc"] == plain["doc"]


def test_a_lazy_package_binds_a_name_as_its_last_import_does(tmp_path, monkeypatch):
    """_exec_lazy on a package whose __init__ binds x by two ``import *`` and y by an
    ``import *`` and then an explicit import: the later binding wins, as when the
    __init__ runs; z, given by the first ``import *`` only, is found without importing the
    second submodule when its literal __all__ says it has no z."""
    import importlib.util

    from toc_cli import scipy_import

    pkg = tmp_path / "toc_probe_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text('"""probe"""\nfrom ._a import *\nfrom ._b import *\nfrom ._c import y\n')
    (pkg / "_a.py").write_text("__all__ = ['x', 'y', 'z']\nx, y, z = 'a', 'a', 'a'\n")
    (pkg / "_b.py").write_text("__all__ = ['x', 'y']\nx, y = 'b', 'b'\n")
    (pkg / "_c.py").write_text("y = 'c'\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = importlib.util.find_spec("toc_probe_pkg")
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "toc_probe_pkg", module)
    scipy_import._exec_lazy(spec.loader, module)
    assert module.__doc__ == "probe"
    assert module.z == "a" and "toc_probe_pkg._b" not in sys.modules
    assert (module.x, module.y) == ("b", "c")
    for name in ("toc_probe_pkg._a", "toc_probe_pkg._b", "toc_probe_pkg._c"):
        sys.modules.pop(name, None)


def test_a_module_all_is_read_from_its_source_only_when_it_is_a_literal_assigned_once(tmp_path, monkeypatch):
    """_static_all: a literal list assigned once is read without importing the module; an
    __all__ extended or built by code is not (None: the module is imported to see)."""
    from toc_cli import scipy_import

    for name, text in [("lit", "__all__ = ['a', 'b']\nimport nonexistent_module_xyz\n"),
                       ("aug", "__all__ = ['a']\n__all__ += ['b']\n"),
                       ("built", "__all__ = [n for n in dir() if not n.startswith('_')]\n")]:
        (tmp_path / f"toc_probe_{name}.py").write_text(text)
    monkeypatch.syspath_prepend(str(tmp_path))
    assert scipy_import._static_all("toc_probe_lit") == {"a", "b"}
    assert scipy_import._static_all("toc_probe_aug") is None
    assert scipy_import._static_all("toc_probe_built") is None
    assert "toc_probe_lit" not in sys.modules


def test_a_json_solve_imports_no_rich(tmp_path):
    """``toc solve --json`` prints through none of rich's consoles, so rich is not
    imported; the plain solve's answer line is rich's (imported on first use)."""
    def probe(args):
        return ("import json, sys, contextlib, io; "
                f"sys.argv = ['toc', 'solve', 'problems/harmonic_oscillator.yaml', '-o', {str(tmp_path / 'r.h5')!r}"
                f"{args}]; from toc_cli.commands import cli\n"
                "with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):\n"
                "    try:\n        cli.app()\n    except SystemExit:\n        pass\n"
                "print(json.dumps({'rich': 'rich' in sys.modules}))")
    assert _run(probe(", '--json'")) == {"rich": False}
    assert _run(probe(", '--quiet'")) == {"rich": True}


_DEFERRED_SEEN = ("numpy.f2py", "numpy.testing", "numpy.polynomial", "numpy.ctypeslib", "numpy.char")


def test_the_numpy_namespace_copy_defers_unused_submodules():
    """scipy's copy of the numpy namespace no longer imports numpy.f2py, numpy.testing,
    numpy.polynomial, numpy.ctypeslib and numpy.char when scipy.integrate is imported, yet the copy still has them (fetched on first use,
    the same objects as numpy's), and its other names are those of a plain import."""
    probe = ("import json, sys, scipy.integrate; import scipy._lib.array_api_compat.numpy as x; "
             "before = {m: m in sys.modules for m in %r}; "
             "import numpy; t = x.testing is numpy.testing and x.polynomial is numpy.polynomial; "
             "print(json.dumps({'before': before, 'same': t, 'names': sorted(dir(x)), "
             "'all': sorted(x.__all__), 'sum': float(x.sum(x.asarray([1.0, 2.0])))}))") % (_DEFERRED_SEEN,)
    plain = _run(probe)
    hooked = _run("from toc_cli.scipy_import import install; install(); " + probe)
    assert hooked["same"] and plain["same"]
    assert hooked["names"] == plain["names"] and hooked["all"] == plain["all"]
    assert hooked["sum"] == plain["sum"] == 3.0
    if not any(plain["before"].values()):
        pytest.skip("this scipy imports neither submodule: nothing to defer")
    assert hooked["before"] == dict.fromkeys(_DEFERRED_SEEN, False)


def _blas_threads(env: dict) -> str:
    """numpy's OpenBLAS thread count in a fresh interpreter that imports the CLI first
    ('?' where the library or its query is not found: another BLAS)."""
    code = ("import toc_cli.commands.cli, numpy, ctypes, os\n"
            "libs = sorted({l.split()[-1] for l in open('/proc/self/maps') if 'openblas' in l and l.strip().endswith('.so')})\n"
            "f = [getattr(ctypes.CDLL(p), n, None) for p in libs for n in\n"
            "     ('scipy_openblas_get_num_threads64_', 'openblas_get_num_threads64_', 'openblas_get_num_threads')]\n"
            "f = [g for g in f if g is not None]\n"
            "print(f[0]() if f else '?', os.environ['OPENBLAS_NUM_THREADS'])\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return r.stdout.split()


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc (Linux)")
def test_the_cli_runs_one_blas_thread_per_process_unless_told_otherwise():
    import os

    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    threads, var = _blas_threads(env)
    assert var == "1" and threads in ("1", "?")
    threads, var = _blas_threads({**env, "OPENBLAS_NUM_THREADS": "2"})
    assert var == "2" and threads in ("2", "?")


def test_the_output_check_before_a_solve_imports_no_h5py(tmp_path):
    """``toc solve`` checks its output path before solving without h5py (the HDF5 writer is
    imported while the loop waits for the direct candidate, or at the write); the check
    still refuses a directory."""
    probe = ("import json, sys; from toc_cli.io.files import check_writable; from toc_cli.errors import InputError; "
             f"check_writable({str(tmp_path / 'r.h5')!r}); "
             f"refused = False\ntry:\n    check_writable({str(tmp_path)!r})\nexcept InputError:\n    refused = True\n"
             "print(json.dumps({'h5py': 'h5py' in sys.modules, 'refused': refused}))")
    assert _run(probe) == {"h5py": False, "refused": True}
