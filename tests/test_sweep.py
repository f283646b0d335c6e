"""``toc sweep``: the minimum-time map of the double integrator against its closed form,
neighbour warm starts, the grid parser, and the contour map."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from analytic import double_integrator_optimum

from toc_cli.commands.sweep import chunks, parse_grid, read_sweep, snake
from toc_cli.errors import InputError

DATA = Path(__file__).parent / "data"
PNG = b"\x89PNG\r\n\x1a\n"


def double_integrator_time(x, v):
    return double_integrator_optimum(x, v)[0]


def test_grid_parser_and_order():
    axes = parse_grid(["initial.x=-1:1:3", "initial.v=0:2:5"])
    assert [k for k, _ in axes] == ["initial.x", "initial.v"]
    assert np.allclose(axes[1][1], [0, 0.5, 1, 1.5, 2])
    order = snake((3, 4))
    assert len(set(order)) == 12
    for a, b in zip(order, order[1:]):                 # consecutive points are neighbours
        assert sum(abs(i - j) for i, j in zip(a, b)) == 1
    pieces = chunks(order, workers=2, line=4)
    assert sum(len(p) for p in pieces) == 12 and len(pieces) >= 2
    for bad, match in [(["x"], "KEY=START"), (["initial.x=1:2"], "KEY=START"), (["initial.x=a:1:3"], "numbers"),
                       (["initial.x=0:1:0"], "at least 1"), (["initial.x=0:1:2", "initial.x=0:1:2"], "twice"),
                       (["initial.x=0:1:1000", "initial.v=0:1:1000"], "limit"), ([], "at least one")]:
        with pytest.raises(InputError, match=match):
            parse_grid(bad)


@pytest.mark.slow
def test_double_integrator_map_matches_closed_form(tmp_path):
    out = tmp_path / "di_sweep.h5"
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "sweep", str(DATA / "double_integrator.yaml"),
                        "--grid", "initial.x=-1.5:1.5:4", "--grid", "initial.v=-1:1:3", "-o", str(out),
                        "--workers", "2"], capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stderr
    s = read_sweep(out)
    (kx, xs), (kv, vs) = s["axes"]
    assert (kx, kv) == ("initial.x", "initial.v")
    assert s["tf"].shape == (4, 3)
    for i, x in enumerate(xs):
        for j, v in enumerate(vs):
            assert s["status"][i, j] == "converged"
            exact = double_integrator_time(x, v)
            assert abs(s["tf"][i, j] - exact) <= 1e-8 * max(1.0, exact), (x, v, s["tf"][i, j], exact)
            assert s["terminal_miss"][i, j] < 1e-8
    assert any(src.startswith("neighbour") for src in s["source"].ravel())   # warm starts were used
    figs = tmp_path / "figs"
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "plot", str(out), "-o", str(figs)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    data = (figs / "double_integrator_tf_map.png").read_bytes()
    assert data[:8] == PNG and len(data) > 5000


def test_bad_grid_key_is_input_error(tmp_path):
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "sweep", str(DATA / "double_integrator.yaml"),
                        "--grid", "initial.q=0:1:3", "-o", str(tmp_path / "s.h5")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "initial" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "s.h5").exists()


@pytest.mark.slow
def test_sweep_on_dask_local_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "dsw.h5"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "sweep", str(DATA / "double_integrator.yaml"),
                            "--grid", "initial.x=0.5:1.5:3", "--grid", "initial.v=-1:0:2", "-o", str(out),
                            "--scheduler", cluster.scheduler_address],
                           capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr
    s = read_sweep(out)
    assert s["backend"] == cluster.scheduler_address
    (_, xs), (_, vs) = s["axes"]
    for i, x in enumerate(xs):
        for j, v in enumerate(vs):
            exact = double_integrator_time(x, v)
            assert abs(s["tf"][i, j] - exact) <= 1e-8 * max(1.0, exact)


ASYM = DATA / "double_integrator_asym.yaml"


def test_neighbour_seeds_put_the_other_bound_on_extra_arcs():
    """With u ∈ [−2, 1] the extra arc of a neighbour seed is at the other bound, never at
    −value (−(−2) = 2 is outside the box; −1 is not a bound)."""
    from toc_cli.commands.sweep import neighbour_seeds
    from toc_cli.model.problem import load_problem
    from toc_cli.model.structure import BangBang

    p = load_problem(ASYM)
    for first, second in ((-2.0, 1.0), (1.0, -2.0)):
        prev = BangBang(values=[np.array([first, second])], switches=[np.array([1.0])], tf=2.0)
        seeds = list(neighbour_seeds(p, prev))
        assert [o for o, _ in seeds] == ["neighbour", "neighbour + first arc", "neighbour + last arc",
                                         "neighbour - first arc", "neighbour - last arc",
                                         "neighbour - first + last arc", "neighbour - last + first arc"]
        for origin, bb in seeds:
            assert set(bb.values[0]) <= {-2.0, 1.0}, (origin, bb.values[0])
            assert all(a != b for a, b in zip(bb.values[0][:-1], bb.values[0][1:]))   # arcs alternate
            assert len(bb.switches[0]) == len(bb.values[0]) - 1
        s = dict(seeds)
        assert s["neighbour + first arc"].values[0][0] == second and s["neighbour + last arc"].values[0][-1] == first
        # a dropped end arc takes its time with it: the rest keeps its length
        assert list(s["neighbour - first arc"].values[0]) == [second] and s["neighbour - first arc"].tf == 1.0
        assert list(s["neighbour - last arc"].values[0]) == [first] and s["neighbour - last arc"].tf == 1.0
        assert list(s["neighbour - first + last arc"].values[0]) == [second, first]


def test_a_dropped_first_arc_moves_the_other_controls_switches():
    """Shrinking control 0's first arc to nothing shifts every switch by its length; a switch
    of another control that falls before the new start goes, with the arc before it."""
    from toc_cli.model.structure import BangBang, without_end_arc

    bb = BangBang(values=[np.array([1.0, -1.0, 1.0]), np.array([-1.0, 1.0, -1.0])],
                  switches=[np.array([0.5, 2.0]), np.array([0.3, 1.5])], tf=3.0)
    got = without_end_arc(bb, 0, True)
    assert got.tf == 2.5
    assert np.allclose(got.switches[0], [1.5]) and list(got.values[0]) == [-1.0, 1.0]
    assert np.allclose(got.switches[1], [1.0]) and list(got.values[1]) == [1.0, -1.0]
    end = without_end_arc(bb, 1, False)
    assert end.tf == 1.5 and list(end.values[1]) == [-1.0, 1.0]
    assert np.allclose(end.switches[0], [0.5]) and list(end.values[0]) == [1.0, -1.0]
    assert without_end_arc(BangBang(values=[np.array([1.0])], switches=[np.array([])], tf=1.0), 0, True) is None


@pytest.mark.slow
def test_asymmetric_sweep_matches_single_solves(tmp_path):
    """Every point of a sweep with bounds [−2, 1], across the switching curve (the first
    arc changes bound between x = −0.5 and 0 at v = 0.5), agrees with a single solve."""
    from toc_cli.commands.batch import Execution
    from toc_cli.commands.sweep import run_sweep
    from toc_cli.model.problem import load_problem
    from toc_cli.solve.pipeline import solve_problem

    res = run_sweep(ASYM, ["initial.x=-1:1:5", "initial.v=-1:0.5:2"], tmp_path / "asym.h5", run=Execution(workers=1))
    assert (res.status == "converged").all(), res.message
    assert any(s.startswith("neighbour") for s in res.source.ravel())      # warm starts were used
    (kx, xs), (kv, vs) = res.axes
    for i, x in enumerate(xs):
        for j, v in enumerate(vs):
            single = solve_problem(load_problem(ASYM, [f"{kx}={float(x)!r}", f"{kv}={float(v)!r}"]))
            assert single.final.verified
            assert abs(res.tf[i, j] - single.tf) <= 1e-7 * single.tf, (x, v, res.tf[i, j], single.tf)
            assert res.terminal_miss[i, j] < 1e-8


def test_sweep_through_abnormal_points_of_the_oscillator(problems_dir):
    """A grid of the harmonic oscillator around (2, 0), one half turn about (1, 0) into the
    target (tf = π): its only arc lasts exactly π, an abnormal extremal (p₀ = 0).  Every
    point matches the closed form, and (2, 0) is finished from its neighbours' structures
    (the abnormal system of the finish), not by the full pipeline."""
    from analytic import harmonic_oscillator_optimum

    from toc_cli.commands.sweep import sweep_chunk
    from toc_cli.settings import SolveOptions

    xs, vs = [1.5, 2.0, 2.5], [-0.5, 0.0, 0.5]
    points = [(idx, [f"initial.x1={xs[idx[0]]}", f"initial.x2={vs[idx[1]]}"]) for idx in snake((3, 3))]
    recs = {tuple(r["index"]): r for r in sweep_chunk((problems_dir / "harmonic_oscillator.yaml").read_text(),
                                                      [], points, SolveOptions())}
    for (i, j), r in recs.items():
        exact = harmonic_oscillator_optimum((xs[i], vs[j]))[0]
        assert r["status"] == "converged", r
        assert abs(r["tf"] - exact) < 1e-9 * exact, ((xs[i], vs[j]), r["tf"], exact)
    assert abs(recs[(1, 1)]["tf"] - np.pi) < 1e-11 * np.pi
    assert recs[(1, 1)]["source"].startswith("neighbour"), recs[(1, 1)]
