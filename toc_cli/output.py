"""HDF5 result files, written atomically (temporary file, flush, fsync, rename).

Layout (see README):

* root attributes ``problem, status, tf, tf_loop, toc_version, created,
  command, problem_yaml, settings`` (JSON), ``message``;
* ``/trajectory/{t, states, controls, costates}`` — t shape (N,), others
  (N, n) / (N, m), each with a ``names`` attribute;
* ``/warm_start/{t, states, controls, costates}`` — same layout;
* ``/iterations`` — compound table, one row per BVP attempt;
* ``/R_history`` — shape (k, m), R of every accepted solve;
* ``/snapshots/{tf, t_norm, controls}`` — controls of every accepted solve on
  a common normalized grid (for the iteration figures).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import sys
import tempfile
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .errors import InputError

SNAPSHOT_GRID = 201


def check_writable(path: str | Path) -> None:
    """Fail early (exit 2) when the output directory cannot take the file."""
    out = Path(path)
    d = out.parent if str(out.parent) else Path(".")
    try:
        d.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=d, prefix=".toc-probe-")
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise InputError("--output", f"cannot write to {d}: {exc.strerror or exc}") from None
    if out.exists() and out.is_dir():
        raise InputError("--output", f"{out} is a directory")


def atomic_h5(path: str | Path, write) -> None:
    """Call ``write(h5file)`` on a temporary file next to ``path``, then rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as h5:
            write(h5)
            h5.flush()
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _group(h5, name, t, states, controls, costates, problem):
    g = h5.create_group(name)
    g.create_dataset("t", data=np.asarray(t, float))
    for key, arr, names in (("states", states, problem.states), ("controls", controls, problem.controls),
                            ("costates", costates, [f"p_{s}" for s in problem.states])):
        ds = g.create_dataset(key, data=np.asarray(arr, float).T)
        ds.attrs["names"] = list(names)
    return g


def trajectory_arrays(outcome):
    """The loop's best solution on its mesh plus a uniform grid (physical time)."""
    b = outcome.loop.best
    eta = np.union1d(b.eta, np.linspace(0.0, 1.0, 1001))
    y = b.sol(eta)
    u, _ = outcome.system.control(y, b.R)
    n = outcome.problem.n
    return eta * b.tf, y[:n], u, y[n:]


def iteration_table(attempts, m):
    dt = np.dtype([("n", "i4"), ("i", "i4"), ("tf", "f8"), ("delta", "f8"), ("success", "?"),
                   ("nodes", "i4"), ("max_residual", "f8"), ("seconds", "f8"), ("R", "f8", (m,)),
                   ("kappa_scale", "f8"), ("message", h5py.string_dtype())])
    rows = np.zeros(len(attempts), dtype=dt)
    for k, a in enumerate(attempts):
        rows[k] = (a.n, a.i, a.tf, a.delta, a.success, a.nodes, a.max_residual, a.seconds,
                   np.asarray(a.R), a.kappa_scale, a.message)
    return rows


def settings_dict(outcome, overrides=()) -> dict:
    p = outcome.problem
    s = p.solver
    return {"tf0": s.tf0, "alpha": s.alpha, "delta": s.delta, "beta": s.beta, "R0": list(s.R),
            "tol": s.tol, "max_nodes": s.max_nodes, "sign_k": p.sign_k,
            "vplus": {str(k): v for k, v in outcome.system.vplus.items()},
            "linear_model": {"A": np.asarray(outcome.linear_model[0]).tolist(),
                             "B": np.asarray(outcome.linear_model[1]).tolist()},
            "control_law_B": "dynamics" if outcome.system.affine else "linear_model",
            "overrides": list(overrides)}


def write_result(path, outcome, summary: dict, overrides=(), extra=None) -> None:
    """Write one solve's HDF5 file atomically."""
    problem = outcome.problem
    loop = outcome.loop

    def write(h5):
        a = h5.attrs
        a["problem"] = problem.name
        a["title"] = problem.title
        a["status"] = outcome.status
        a["message"] = loop.message
        a["tf"] = float(summary["tf"]) if summary.get("tf") is not None else np.nan
        a["tf_loop"] = float(loop.tf) if loop.tf is not None else np.nan
        a["toc_version"] = __version__
        a["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        a["command"] = " ".join(sys.argv)
        a["problem_yaml"] = problem.source_text
        a["settings"] = json.dumps(settings_dict(outcome, overrides))
        a["summary"] = json.dumps(summary)
        a["states"] = list(problem.states)
        a["controls"] = list(problem.controls)
        a["bounds"] = np.array(problem.bounds, float)
        if loop.best is not None:
            t, x, u, p = trajectory_arrays(outcome)
            g = _group(h5, "trajectory", t, x, u, p, problem)
            g.attrs["tf"] = loop.best.tf
            g.attrs["R"] = np.asarray(loop.best.R)
        w = outcome.warm
        _group(h5, "warm_start", w.t, w.x, w.u, w.p, problem).attrs["tf"] = w.tf
        h5.create_dataset("iterations", data=iteration_table(loop.attempts, problem.m))
        h5.create_dataset("R_history", data=np.array(loop.R_history, float).reshape(-1, problem.m))
        if loop.snapshots:
            grid = np.linspace(0.0, 1.0, SNAPSHOT_GRID)
            g = h5.create_group("snapshots")
            g.create_dataset("tf", data=np.array([s[0] for s in loop.snapshots]))
            g.create_dataset("t_norm", data=grid)
            g.create_dataset("controls", data=np.array(
                [[np.interp(grid, s[1], s[2][j]) for j in range(problem.m)] for s in loop.snapshots]))
        if extra is not None:
            extra(h5)

    atomic_h5(path, write)


def read_result(path) -> dict:
    """Read the main content of a result file back (for tests and reports)."""
    out: dict = {}
    with h5py.File(path, "r") as h5:
        out["attrs"] = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in h5.attrs.items()}
        for g in ("trajectory", "warm_start"):
            if g in h5:
                out[g] = {k: h5[g][k][()] for k in h5[g]}
                out[g + "_names"] = {k: list(h5[g][k].attrs.get("names", [])) for k in h5[g]}
        out["iterations"] = h5["iterations"][()]
        out["R_history"] = h5["R_history"][()]
    return out
