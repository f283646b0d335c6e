"""True-sign finish on Coulomb friction against a closed form, the end guard that
keeps its terminal map smooth, the bump reading of the hand-off, and the
background process of the eq. 32 comparison finish."""

import multiprocessing as mp
import os

import numpy as np
import pytest
from analytic import friction_optimum
from cases import friction_problem

from toc_cli.background import Background
from toc_cli.finish.smoothed import SmoothedComparison
from toc_cli.model.flow import ArcOptions, Flow, integrate_arcs
from toc_cli.model.problem import build_problem
from toc_cli.model.structure import BangBang, with_bumps
from toc_cli.solve.pipeline import solve_problem


@pytest.mark.slow
def test_true_sign_finish_matches_closed_form():
    out = solve_problem(friction_problem())
    tf, ts = friction_optimum()
    fin = out.final
    assert fin.finish == "ok" and fin.verified
    assert abs(fin.tf - tf) / tf < 1e-9, (fin.tf, tf)
    np.testing.assert_allclose(fin.switch_times["u"], [ts], atol=1e-8)
    assert list(fin.bb.values[0]) == [-1.0, 1.0]
    # the eq. 32 comparison is reported too, for its own (different) model
    sm = fin.smoothed
    assert sm.finish == "ok" and sm.terminal_miss < 1e-8
    assert abs(sm.tf - tf) > 1e-6


def test_end_guard_makes_the_terminal_map_smooth():
    """v reaches 0 exactly at tf: without the guard x(tf; tf) has a kink there."""
    p = friction_problem()
    flow = Flow(p)
    assert flow.target_zero.tolist() == [True]
    tf, ts = friction_optimum()
    vals, sw = [np.array([-1.0, 1.0])], [np.array([ts])]

    def v_end(T, guard):
        x, _, _ = integrate_arcs(flow, p.initial, BangBang(values=vals, switches=sw, tf=T), ArcOptions(end_guard=guard))
        return x[1]

    # at the optimum the guard changes nothing
    assert abs(v_end(tf, 0.03) - v_end(tf, 0.0)) < 1e-10
    h = 1e-4

    def slopes(guard):
        left = (v_end(tf, guard) - v_end(tf - h, guard)) / h
        right = (v_end(tf + h, guard) - v_end(tf, guard)) / h
        return left, right

    left, right = slopes(0.0)
    assert abs(left - right) > 0.1           # past tf the friction flips: a kink of 2μ
    left, right = slopes(0.03)
    assert abs(left - right) < 1e-6          # the guard keeps the final approach's sign


def test_with_bumps_inserts_the_announced_arc():
    p = build_problem({"name": "b", "states": ["x"], "controls": ["u"], "dynamics": {"x": "u"},
                       "bounds": {"u": [-1, 1]}, "initial": {"x": 0}, "final": {"x": 1},
                       "solver": {"tf0": 10}})
    t = np.linspace(0.0, 10.0, 10001)
    u = np.where(t < 3, 1.0, -1.0)
    u = u + 0.8 * np.exp(-((t - 6) / 0.3) ** 2)            # rises to −0.2, short of the midpoint
    bb = BangBang(values=[np.array([1.0, -1.0])], switches=[np.array([3.0])], tf=10.0)
    out = with_bumps(p, t, u[None, :], bb)
    assert list(out.values[0]) == [1.0, -1.0, 1.0, -1.0]
    a, b = out.switches[0][1:]
    assert a < 6 < b and b - a < 1.0
    assert with_bumps(p, t, np.where(t < 3, 1.0, -1.0)[None, :], bb) is None   # nothing to announce
    small = np.where(t < 3, 1.0, -1.0) + 0.2 * np.exp(-((t - 6) / 0.3) ** 2)
    assert with_bumps(p, t, small[None, :], bb) is None                  # too small a bump


def _square(x):
    return {"pid": os.getpid(), "value": x * x}


def _sleep_forever():
    import time
    time.sleep(600)


def test_background_runs_in_another_process_and_can_be_cancelled():
    job = Background(_square, 7)
    got = job.result()
    assert got["value"] == 49 and got["pid"] != os.getpid()
    slow = Background(_sleep_forever)
    proc = slow._proc
    slow.cancel()
    assert not proc.is_alive()


def _in_daemon(q):
    q.put(Background(_square, 3).result())


def test_background_runs_inline_inside_a_daemon_process():
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    d = ctx.Process(target=_in_daemon, args=(q,), daemon=True)
    d.start()
    got = q.get(timeout=60)
    d.join()
    assert got["value"] == 9 and got["pid"] != os.getpid()      # ran in the daemon itself


def test_background_child_that_hangs_is_killed_after_the_timeout():
    job = Background(_sleep_forever, failed=SmoothedComparison.failed, timeout=1.0)
    proc = job._proc
    got = job.result()
    assert got.finish == "fallback" and got.tf is None and "no answer within 1 s" in got.reason
    assert not proc.is_alive()


def _noisy():
    import sys
    import warnings
    print("x" * 100000)
    sys.stderr.write("y" * 100000)
    warnings.warn("child warning", RuntimeWarning)
    return 1


def test_background_child_writes_nothing(capfd):
    assert Background(_noisy).result() == 1
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_background_child_that_dies_reports_the_fallback():
    job = Background(os._exit, 3, failed=SmoothedComparison.failed)
    assert job.result() == SmoothedComparison.failed("the background process died")


@pytest.mark.slow
def test_fast_loop_runs_on_the_softer_smoothing():
    from toc_cli.settings import DEFAULT

    FAST_KAPPA_SCALE = DEFAULT.loop.fast_kappa_scale

    out = solve_problem(friction_problem())
    assert out.loop.handed_off and "κ·0.1" in out.loop.message
    assert max(a.kappa_scale for a in out.loop.attempts) == pytest.approx(FAST_KAPPA_SCALE)
    assert out.loop.attempts[-1].kappa_scale == pytest.approx(FAST_KAPPA_SCALE)
    vplus = next(iter(out.system.vplus.values()))
    assert out.system.kappa[0] == pytest.approx(out.problem.sign_k * vplus)   # eq. 32's κ restored


def test_restoration_steps_keep_the_switches_ordered():
    from dataclasses import replace

    from toc_cli.finish.switching import _Fit, _restore, _to_boundary
    from toc_cli.model.problem import load_problem
    from toc_cli.settings import DEFAULT

    bb = BangBang(values=[np.array([1.0, -1.0, 1.0])], switches=[np.array([1.0, 2.0])], tf=4.0)
    z = bb.z()
    # the second arc would shrink by 2 along dz: 90% of its length 1 is allowed
    assert _to_boundary(bb, z, np.array([1.0, -1.0, 0.0]), 0.9) == pytest.approx(0.45)
    assert _to_boundary(bb, z, np.array([0.1, 0.1, 0.1]), 0.9) == 1.0
    # double integrator from (1, 0): one switch; start far off, tf too short
    from pathlib import Path
    p = load_problem(Path(__file__).parent / "data" / "double_integrator.yaml")
    flow = Flow(p)
    start = BangBang(values=[np.array([-1.0, 1.0])], switches=[np.array([0.2])], tf=0.5)
    fit = _Fit.of(p, flow, replace(DEFAULT.finish, restore_iters=30))
    out, miss = _restore(fit, start)
    assert 0 < out.switches[0][0] < out.tf <= 0.5 * 1.1**30
    assert miss < 1e-6                                  # it gets there, in bounded steps
    np.testing.assert_allclose([out.switches[0][0], out.tf], [1.0, 2.0], atol=1e-5)


def test_finish_horizon_refuses_runaway_tf():
    from dataclasses import replace
    from pathlib import Path

    from toc_cli.finish.switching import _Fit, solve_bang_bang
    from toc_cli.model.flow import Diverged
    from toc_cli.model.problem import load_problem
    from toc_cli.settings import DEFAULT

    p = load_problem(Path(__file__).parent / "data" / "double_integrator.yaml")
    flow = Flow(p)
    bb = BangBang(values=[np.array([-1.0, 1.0])], switches=[np.array([1.0])], tf=2.0)
    with pytest.raises(Diverged):
        _Fit.of(p, flow, DEFAULT.finish, horizon=1.5).terminal(bb, 1e-12)
    start = BangBang(values=bb.values, switches=[np.array([0.9])], tf=1.9)
    res = solve_bang_bang(p, start, flow)
    assert res.ok and abs(res.bb.tf - 2.0) < 1e-9
    # the horizon is the finish's own: a horizon below the optimum (2.0) refuses it ...
    short = solve_bang_bang(p, start, flow, tune=replace(DEFAULT.finish, tf_horizon=1.02))
    assert not short.ok
    # ... and the shared flow is unchanged by it: the next finish still reaches 2.0
    again = solve_bang_bang(p, start, flow)
    assert again.ok and abs(again.bb.tf - 2.0) < 1e-9
    # from a start whose horizon tf_horizon·tf is below the optimum 2 the finish gives up
    # (without it, an iterate goes to tf ≈ 9.2 and the finish ends at 2.0)
    horizon = DEFAULT.finish.tf_horizon
    far = solve_bang_bang(p, BangBang(values=bb.values, switches=[np.array([0.075])], tf=0.15), flow)
    assert not far.ok and f"beyond {horizon * 0.15:.6g}" in far.reason, far.reason


def test_end_guard_never_hides_a_real_crossing():
    """A guarded finish whose control only works because the guard skipped a
    crossing before tf is rejected (the unguarded map misses the target)."""
    from toc_cli.finish.switching import solve_bang_bang

    p = friction_problem()
    flow = Flow(p)
    tf, ts = friction_optimum()
    # at the optimum, the unguarded check passes
    res = solve_bang_bang(p, BangBang(values=[np.array([-1.0, 1.0])], switches=[np.array([ts])], tf=tf),
                          flow)
    assert res.ok and abs(res.bb.tf - tf) < 1e-9 * tf
    # a guard over the last 90% of tf covers the real crossing at t = 0.5/1.3: the
    # guarded model keeps v's first sign, its optimum is another, and it is rejected
    wide = solve_bang_bang(p, BangBang(values=[np.array([-1.0, 1.0])], switches=[np.array([ts])],
                                       tf=tf), flow, end_guard=0.9)
    assert not wide.ok and "end guard skipped a crossing" in wide.reason, wide.reason


def test_necessary_conditions_when_the_final_friction_event_lands_at_tf(problems_dir):
    """The spring-mass optimum as one finish left it (a hand-off from tf = 2.25): its
    velocities reach zero at tf, and in the forward run one crossing lands at tf + round-off,
    a zero-length last segment.  Applying that event (its saltation at tf) made ν wrong and
    H NaN, and the right answer was refuted; the check treats it as the arrival."""
    from toc_cli.check.necessary import check_necessary
    from toc_cli.model.problem import load_problem

    p = load_problem(problems_dir / "double_spring_mass.yaml")
    tf = 2.1142764914980785
    bb = BangBang(values=[np.array([4.0, -4.0, 4.0, -4.0]), np.array([4.0, -4.0])],
                  switches=[np.array([1.041962064001218, 1.542302521370752, 1.9624930913493916]),
                            np.array([1.4912529832293684])], tf=tf)
    flow = Flow(p)
    _, _, segs = integrate_arcs(flow, np.asarray(p.initial, float), bb,
                                ArcOptions(sens=True, dense=True, rtol=1e-12, atol=1e-13))
    assert segs[-1].t[-1] - segs[-1].t[0] < 1e-12 * tf            # the case: a zero-length last piece
    nec = check_necessary(p, flow, bb)
    assert nec.checked and nec.consistent
    assert nec.hamiltonian_spread < 1e-9 and abs(nec.H_mean) < 1e-9


def test_an_arc_that_blows_up_stops_at_the_bound_in_either_integrator():
    """x' = x² + u from x = 1 with u = 0 escapes at t = 1; x passes x_max = 1e3 at
    t = 1 − 1e-3.  The Fortran integrator stops at the first step beyond the bound
    (BlownUp, a Diverged) instead of integrating on into the singularity, and solve_ivp's
    blow-up event (the path with sign() arguments) stops at the bound too."""
    from toc_cli.model.flow import ArcOptions, BlownUp, Diverged, integrate_arcs
    from toc_cli.model.problem import problem_from_text

    text = ("name: escape\nstates: [x, y]\ncontrols: [u]\ndynamics:\n  x: x**2 + u\n  y: {y}\n"
            "bounds:\n  u: [-1, 0]\ninitial: {{x: 1, y: 1}}\nfinal: {{x: 0, y: 1}}\nsolver:\n  tf0: 3\n")
    bb = BangBang(values=[np.array([0.0])], switches=[np.array([])], tf=2.0)
    calls = []
    for rhs_y in ("0", "-0.001*sign(y)"):                  # no sign() argument, then one that stays > 0
        flow = Flow(problem_from_text(text.format(y=rhs_y)))
        with pytest.raises(Diverged) as got:
            integrate_arcs(flow, [1.0, 1.0], bb, ArcOptions(sens=True, x_max=1e3))
        t_stop = float(str(got.value).rsplit("t = ", 1)[1])
        assert 1 - 1.5e-3 < t_stop < 1.0, got.value       # at the bound, short of the escape time
        calls.append(type(got.value))
    assert calls[0] is BlownUp


def test_a_non_real_right_hand_side_is_a_failed_integration_not_a_crash():
    """x**1.5 of a negative x is complex in the math module (no exception): the compiled
    right-hand side gives NaNs for it, the arc integration fails with Diverged, and a whole
    solve ends with its status (a complex value handed to the Fortran integrator itself
    aborted its callback and left the cached integrator broken: minutes per solve)."""
    from toc_cli.model.flow import ArcOptions, Diverged, integrate_arcs
    from toc_cli.model.problem import problem_from_text
    from toc_cli.solve.pipeline import solve_problem

    text = ("name: cpow\nstates: [x, v]\ncontrols: [u]\ndynamics:\n  x: v\n  v: u - 0.05*x**1.5\n"
            "bounds:\n  u: [-1, 1]\ninitial: {x: 1, v: 0}\nfinal: {x: 0, v: 0}\nsolver:\n  tf0: 3\n")
    p = problem_from_text(text)
    bb = BangBang(values=[np.array([-1.0])], switches=[np.array([])], tf=3.0)   # x < 0 from t = 1.4 on
    with pytest.raises(Diverged):
        integrate_arcs(Flow(p), [1.0, 0.0], bb, ArcOptions(sens=True))
    out = solve_problem(p, time_limit=60)
    assert out.status.value in ("converged", "unverified", "failed", "timeout")


def test_a_complex_value_of_a_numpy_compiled_right_hand_side_is_a_failed_integration():
    """max() makes the sensitivity right-hand side numpy-compiled (its derivative has a
    Heaviside); y**1.5 of a negative y is still complex there (Python floats): NaNs, then
    Diverged, not a TypeError out of the integrator."""
    from toc_cli.model.flow import ArcOptions, Diverged, integrate_arcs
    from toc_cli.model.problem import problem_from_text

    text = ("name: cpow_max\nstates: [x, y]\ncontrols: [u]\ndynamics:\n  x: y**1.5 + u + 0.001*max(x, 5)\n"
            "  y: -1\nbounds:\n  u: [-1, 1]\ninitial: {x: 0, y: 1}\nfinal: {x: 0, y: -1}\nsolver:\n  tf0: 3\n")
    bb = BangBang(values=[np.array([1.0])], switches=[np.array([])], tf=2.0)
    with pytest.raises(Diverged):
        integrate_arcs(Flow(problem_from_text(text)), [0.0, 1.0], bb, ArcOptions(sens=True))
