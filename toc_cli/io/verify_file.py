"""``toc verify``: replay the control a result file stores on the problem it stores."""

from __future__ import annotations

import numpy as np

from ..arrays import sorted_union
from ..check.replay import piecewise_cubic, replay, replay_bang_bang, replay_tabulated
from ..settings import DEFAULT, VerifyTuning


def verify_file(path, time_limit: float | None = None, tune: VerifyTuning = DEFAULT.verify) -> dict:
    """Replay the control stored in a result file on the problem it stores.

    ``time_limit`` (seconds, ``toc verify --time-limit``) replaces the replay's
    ``verify.replay_max_seconds``.  The returned ``stopped`` says why the replay did
    not reach tf ('' when it did).
    """
    from dataclasses import replace as _replace

    import h5py

    from ..errors import InputError
    from .h5meta import attr_text
    from .output import stored_problem

    try:
        with h5py.File(path, "r") as h5:
            problem, _ = stored_problem(h5)     # with the --set overrides it was solved with
            if "bang_bang" in h5:
                g = h5["bang_bang"]
                tf = float(g.attrs["tf"])
                names = attr_text(h5, "controls")
                values = [g[c]["values"][()] for c in names]
                switches = [g[c]["switches"][()] for c in names]
                kind = "bang-bang"
                exact = None
                if "tf_exact" in g.attrs:
                    import json

                    exact = ([json.loads(attr_text(g[c], "switches_exact")) for c in names],
                             attr_text(g, "tf_exact"))
                t = u = None
            elif "trajectory" in h5:
                t = h5["trajectory"]["t"][()]
                u = h5["trajectory"]["controls"][()]
                tf = float(t[-1])
                breaks = h5["trajectory"].attrs.get("breaks")
                kind = "tabulated" if breaks is None else "piecewise smooth"
            else:
                raise InputError("", f"{path}: the result has no control to replay")
    except (OSError, KeyError) as exc:
        raise InputError("", f"{path}: not a toc result file ({exc})") from None
    if time_limit is not None and time_limit > 0:
        tune = _replace(tune, replay_max_seconds=float(time_limit))
    if kind == "bang-bang" and exact is not None:
        return _verify_exact(problem, values, exact, tune)
    if kind == "bang-bang":
        from ..model.flow import control_at

        def control(tt):
            return np.asarray(control_at(values, switches, tt), float)
        rep = replay_bang_bang(problem, values, switches, tf, on_grid=problem.constrained, tune=tune)
    elif kind == "piecewise smooth":
        control = piecewise_cubic(t, u, breaks)
        rep = replay(problem, control, tf, breaks=list(breaks), grid=_grid(t, tune) if problem.constrained else None,
                     tune=tune)
    else:
        def control(tt):
            return np.array([np.interp(tt, t, u[:, i]) for i in range(problem.m)])
        rep = replay_tabulated(problem, control, tf, grid=_grid(t, tune) if problem.constrained else None, tune=tune)
    stopped = rep.stopped
    if time_limit is not None and time_limit > 0:
        stopped = stopped.replace("(verify.replay_max_seconds)", "(--time-limit)")
    out = {"problem": problem.name, "tf": tf, "control": kind, "terminal_miss": rep.terminal_miss,
           "verified": rep.verified(tune), "stopped": stopped}
    if problem.constrained and not stopped:
        out.update(_constraints(problem, rep, control, tf, tune))
    return out


def _verify_exact(problem, values, exact, tune: VerifyTuning) -> dict:
    """The stored exact switch times replayed in ball arithmetic on the linear dynamics
    (toc_cli.finish.exact_linear): the miss is an upper bound."""
    from ..errors import InputError
    from ..finish.exact_linear import replay_exact
    from ..model.linear import linear_system

    ls = linear_system(problem)
    if ls is None:
        raise InputError("", "the result stores exact switch times, but its problem is not linear "
                             "time-invariant")
    digits = max([len(s) for sw in exact[0] for s in sw] + [len(exact[1])])
    er = replay_exact(problem, ls, values, exact[0], exact[1], int(3.33 * digits) + 64, grid_points=2)
    return {"problem": problem.name, "tf": float(exact[1]), "control": "bang-bang (exact switch times)",
            "terminal_miss": er.terminal_miss, "terminal_miss_double": er.double_miss,
            "verified": bool(er.terminal_miss <= tune.terminal_tol), "stopped": ""}


def _grid(t, tune: VerifyTuning):
    """The replay grid of a constrained answer: the stored samples and the verify grid."""
    return sorted_union(np.asarray(t, float), np.linspace(0.0, float(t[-1]), tune.grid_points))


def _constraints(problem, rep, control, tf: float, tune: VerifyTuning) -> dict:
    """Every constraint on the replay's grid; verified only with every one met to
    ``constraints.violation_tol`` (toc_cli.check.constraints)."""
    from ..check.constraints import check_constraints, worst_violation

    worst = worst_violation(check_constraints(problem, np.asarray(rep.grid), np.asarray(rep.grid_x), control, tf))
    return {"max_violation": worst,
            "verified": bool(worst <= DEFAULT.constraints.violation_tol and rep.verified(tune))}
