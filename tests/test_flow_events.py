"""Zero crossings of a sign argument in the Fortran DOP853 path (toc_cli.model.flow),
against the analytic crossing times of a harmonic oscillator and against solve_ivp's
own event location."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from toc_cli.model.flow import _piece_fortran


def _flow():
    return SimpleNamespace(_odes={}, eps=SimpleNamespace(max_steps=100000))


def rhs(x1, x2, w):
    return np.array([x2, -w * w * x1])


def g(x1, x2):                     # the sign argument: x1 = cos(w t) from (1, 0)
    return np.array([x1])


def slope(x, w=1.3):
    return float(x[1])


@pytest.mark.parametrize("direction, k", [(-1, 1), (1, 3), (0, 1)])
def test_crossing_times_are_analytic(direction, k):
    """x1 = cos(wt) falls through 0 at π/(2w) and rises through it at 3π/(2w): the
    event's direction picks which one ends the piece; the state there is (0, ∓w)."""
    w = 1.3
    y, te, hit = _piece_fortran(_flow(), rhs, (w,), np.array([1.0, 0.0]), (0.0, 10.0), (1e-12, 1e-12),
                                (None, 2), events=[(g, direction, slope)])
    assert hit == 0
    assert te == pytest.approx(k * np.pi / (2 * w), rel=1e-12)
    np.testing.assert_allclose(y, [0.0, -w * np.sin(k * np.pi / 2)], atol=1e-11)


def test_no_crossing_runs_to_the_end_and_matches_solve_ivp():
    w = 1.3
    y, te, hit = _piece_fortran(_flow(), rhs, (w,), np.array([1.0, 0.0]), (0.0, 1.0), (1e-12, 1e-12),
                                (None, 2), events=[(g, -1, slope)])
    assert hit is None and te == 1.0
    ref = solve_ivp(lambda t, y: rhs(*y, w), (0.0, 1.0), [1.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(y, ref.y[:, -1], rtol=1e-10, atol=1e-12)


def test_earliest_of_two_events_and_agreement_with_solve_ivp():
    """Two sign arguments crossing within the same span: the earlier one ends the piece,
    at the time solve_ivp's event location gives."""
    w = 1.3

    def g2(x1, x2):
        return np.array([x2 + 0.5])

    events = [(g, -1, slope), (g2, -1, lambda x: float(-w * w * x[0]))]
    y, te, hit = _piece_fortran(_flow(), rhs, (w,), np.array([1.0, 0.0]), (0.0, 10.0), (1e-12, 1e-12),
                                (None, 2), events=events)

    def e1(t, y):
        return y[0]

    def e2(t, y):
        return y[1] + 0.5
    for e in (e1, e2):
        e.terminal, e.direction = True, -1
    ref = solve_ivp(lambda t, y: rhs(*y, w), (0.0, 10.0), [1.0, 0.0], method="DOP853", rtol=1e-12,
                    atol=1e-12, events=[e1, e2])
    first = min((float(ts[0]), i) for i, ts in enumerate(ref.t_events) if len(ts))
    assert hit == first[1] == 1                     # x2 = -0.5 comes before x1 = 0
    assert te == pytest.approx(first[0], rel=1e-11)
    assert te == pytest.approx(np.arcsin(0.5 / w) / w, rel=1e-12)


_SIGNAL_SCRIPT = """
import signal, sys, time
import numpy as np
sys.path.insert(0, {tests!r})
from test_flow_events import _flow, rhs
from toc_cli.model.flow import _piece_fortran
calls = [0]
def slow(x1, x2, w):
    calls[0] += 1
    time.sleep(2e-5)
    return rhs(x1, x2, w)
flow = _flow()
args = (slow, (1.3,), np.array([1.0, 0.0]), (0.0, 40.0), (1e-12, 1e-12), (None, 2))
def expire(signum, frame):
    raise KeyboardInterrupt("time limit")
signal.signal(signal.SIGALRM, expire)
signal.setitimer(signal.ITIMER_REAL, 0.02)
try:
    _piece_fortran(flow, *args)
    time.sleep(1.0)
    print("lost")
except KeyboardInterrupt:
    first = calls[0]
y, te, hit = _piece_fortran(flow, *args)
print(first, calls[0] - first, repr(te), hit, float(y[0]), float(y[1]))
"""


@pytest.mark.skipif(not hasattr(__import__("signal"), "setitimer"), reason="no interval timer")
def test_a_time_limit_signal_is_delivered_after_the_fortran_integration():
    """A signal handler that raises (the time limit's) fires while the compiled integrator
    runs: the exception comes out once the integration is done, and the cached integrator
    then gives the same answer again.  An exception raised inside an f2py callback does
    not stop the Fortran code (the integrator ran on, and the process at times crashed).
    In a child process, so that a hang fails the test instead of the run."""
    import subprocess
    import sys
    from pathlib import Path

    script = _SIGNAL_SCRIPT.format(tests=str(Path(__file__).parent))
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    first, again, te, hit, y0, y1 = r.stdout.split()
    assert int(first) == int(again) > 0             # the interrupted piece ran to its end
    assert float(te) == 40.0 and hit == "None"
    ref = solve_ivp(lambda t, y: rhs(*y, 1.3), (0.0, 40.0), [1.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose([float(y0), float(y1)], ref.y[:, -1], rtol=1e-8, atol=1e-9)
