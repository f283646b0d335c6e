"""toc_cli.model.ivp.solve_ivp against scipy's solve_ivp: the same steps, samples, dense
output and events, to the bit."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp as scipy_solve_ivp

from toc_cli.model.ivp import solve_ivp


def _pendulum(t, y):
    return [y[1], -np.sin(y[0]) - 0.1 * y[1] + 0.3 * np.cos(1.7 * t)]


def _event(fn, terminal=None, direction=None):
    if terminal is not None:
        fn.terminal = terminal
    if direction is not None:
        fn.direction = direction
    return fn


def _same(a, b):
    assert a.status == b.status and a.message == b.message and a.success == b.success
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.y, b.y)
    assert (a.nfev, a.njev, a.nlu) == (b.nfev, b.njev, b.nlu)
    if b.t_events is None:
        assert a.t_events is None and a.y_events is None
    else:
        assert len(a.t_events) == len(b.t_events)
        for x, y in zip(a.t_events, b.t_events):
            np.testing.assert_array_equal(x, y)
        for x, y in zip(a.y_events, b.y_events):
            np.testing.assert_array_equal(x, y)
    if b.sol is None:
        assert a.sol is None
    else:
        lo, hi = sorted((b.t[0], b.t[-1])) if b.t.size else (0.0, 0.0)
        s = np.linspace(lo, hi, 157)
        np.testing.assert_array_equal(a.sol(s), b.sol(s))
        np.testing.assert_array_equal(a.sol.ts, b.sol.ts)


CASES = [
    ("plain", dict(t_span=(0.0, 12.0)), {}),
    ("backwards", dict(t_span=(12.0, 0.0)), {}),
    ("dense", dict(t_span=(0.0, 12.0), dense_output=True), {}),
    ("t_eval", dict(t_span=(0.0, 12.0), t_eval=np.linspace(0.0, 12.0, 41)), {}),
    ("t_eval backwards, dense", dict(t_span=(12.0, 0.0), t_eval=np.linspace(12.0, 0.0, 33), dense_output=True), {}),
    ("max_step and first_step", dict(t_span=(0.0, 5.0), max_step=0.05, first_step=1e-3), {}),
    ("events", dict(t_span=(0.0, 30.0)), {"events": "both"}),
    ("terminal event, dense", dict(t_span=(0.0, 30.0), dense_output=True), {"events": "terminal"}),
    ("terminal count 3, t_eval", dict(t_span=(0.0, 30.0), t_eval=np.linspace(0.0, 30.0, 61)), {"events": "count"}),
    ("terminal event backwards", dict(t_span=(30.0, 0.0)), {"events": "terminal"}),
]


def _events(kind):
    up = _event(lambda t, y: y[0] - 0.5, direction=1)
    down = _event(lambda t, y: y[1], direction=-1)
    either = _event(lambda t, y: y[0] + y[1] - 0.2)
    if kind == "both":
        return [up, down, either]
    if kind == "terminal":
        return [either, _event(lambda t, y: y[0] - 0.5, terminal=True, direction=1)]
    return [_event(lambda t, y: y[1], terminal=3)]


@pytest.mark.parametrize("method", ["DOP853", "RK45", "RK23"])
@pytest.mark.parametrize("name, kw, extra", CASES, ids=[c[0] for c in CASES])
def test_the_same_integration_as_scipys(method, name, kw, extra):
    kw = dict(kw)
    if "events" in extra:
        kw["events"] = _events(extra["events"])
    args = dict(method=method, rtol=1e-9, atol=1e-11, **kw)
    y0 = [1.0, 0.0]
    _same(solve_ivp(_pendulum, y0=y0, **args), scipy_solve_ivp(_pendulum, y0=y0, **args))


def test_a_failed_integration_and_a_nan_event_are_scipys():
    """A right-hand side that blows up: status -1 with scipy's message; an event that turns
    NaN in the step where it changes sign stops the root search with the same ValueError."""
    def blow(t, y):
        return [y[0] ** 2]

    a = solve_ivp(blow, (0.0, 2.0), [1.0], method="DOP853", rtol=1e-10, atol=1e-12)
    b = scipy_solve_ivp(blow, (0.0, 2.0), [1.0], method="DOP853", rtol=1e-10, atol=1e-12)
    assert a.status == b.status == -1
    _same(a, b)

    def nan_event(t, y):
        return np.nan if 0.3 < t < 0.9 else (t - 0.6)

    errors = []
    for fn in (solve_ivp, scipy_solve_ivp):
        with pytest.raises(ValueError) as info:
            fn(lambda t, y: [1.0], (0.0, 2.0), [0.0], method="DOP853", events=[nan_event], max_step=1.0)
        errors.append(str(info.value).split(";")[-1])
    assert errors[0] == errors[1]


def test_other_methods_and_args_go_to_scipy():
    """Radau (implicit) and ``args`` are scipy's own solve_ivp."""
    def f(t, y, k):
        return [-k * y[0]]

    for kw in (dict(method="Radau", args=(3.0,)), dict(method="DOP853", args=(3.0,))):
        _same(solve_ivp(f, (0.0, 1.0), [1.0], rtol=1e-8, **kw), scipy_solve_ivp(f, (0.0, 1.0), [1.0], rtol=1e-8, **kw))


def test_a_warm_solve_does_not_import_scipys_other_ode_solvers(tmp_path):
    """A whole ``toc solve`` of the oscillator integrates (warm start, finish, replay)
    without scipy's implicit methods and what they import."""
    import json
    import subprocess
    import sys

    from conftest import ROOT

    code = ("import sys, runpy; sys.argv = ['toc', 'solve', 'problems/harmonic_oscillator.yaml', '--json', "
            f"'-o', {str(tmp_path / 'r.h5')!r}]\n"
            "import os\n"
            "real = os._exit\n"
            "def done(code):\n"
            "    heavy = [m for m in ('scipy.integrate._ivp.ivp', 'scipy.integrate._ivp.bdf', "
            "'scipy.integrate._ivp.radau', 'scipy.sparse.linalg', 'scipy.optimize._optimize') if m in sys.modules]\n"
            "    sys.stderr.write('HEAVY ' + json.dumps(heavy) + '\\n'); sys.stderr.flush(); real(code)\n"
            "import json\n"
            "os._exit = done\n"
            "runpy.run_module('toc_cli.commands.cli', run_name='__main__')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    line = [ln for ln in r.stderr.splitlines() if ln.startswith("HEAVY ")]
    assert line, r.stderr[-2000:]
    assert json.loads(line[-1][6:]) == []
    assert json.loads(r.stdout.strip().splitlines()[-1])["status"] == "converged"
