"""Singular arcs and non-unique controls in the finish (Dubins car, two axes)."""

from dataclasses import replace

import numpy as np
import pytest
from analytic import dubins_length, dubins_length_exact_heading

from toc_cli.io.summary import make_summary
from toc_cli.model.flow import Flow
from toc_cli.model.problem import load_problem
from toc_cli.model.structure import BangBang, from_lists, read_structure, remove_short_arcs
from toc_cli.settings import DEFAULT
from toc_cli.solve.pipeline import solve_problem

DATA = __import__("pathlib").Path(__file__).parent / "data"

DUBINS = """\
name: dubins_test
title: Dubins car
states: [x, y, th]
controls: [u]
dynamics: {{x: cos(th), y: sin(th), th: u}}
bounds: {{u: [-1, 1]}}
initial: {{x: 0, y: 0, th: 0}}
final: {{x: {x!r}, y: {y!r}, th: {th!r}}}
solver: {{tf0: 10, R: [1]}}
"""


def _dubins(tmp_path, target):
    path = tmp_path / "dubins.yaml"
    path.write_text(DUBINS.format(x=target[0], y=target[1], th=target[2]))
    return load_problem(path)


@pytest.mark.parametrize("target", [
    # behind the car: the first guesses end on a path with a whole extra turn (11.7076,
    # once answered converged); the rollout starts find the shortest one
    (-2.198, -1.599, 2.347),
    # RSR whose S is 0.10 long, shorter than two coarse mesh intervals: the direct
    # control reads it as an L arc, and that RLR is refuted (once unverified, 3.7e-6 off)
    (-0.025012516851965927, -2.0198806237813534, -3.0674886055886197),
])
def test_dubins_car_with_the_heading_exact(tmp_path, target):
    """Targets whose shortest path (θ(tf) itself, not modulo 2π) toc once missed."""
    length, word, _, _ = dubins_length_exact_heading((0.0, 0.0, 0.0), target)
    out = solve_problem(_dubins(tmp_path, target))
    assert out.status == "converged", out.message
    assert abs(out.final.tf - length) < 1e-8 * length, (out.final.tf, length, word)


@pytest.mark.parametrize("target, word", [
    ((5.0, 2.0, 0.0), "LSR"),                 # CSC, equal headings
    ((3.0, -4.0, -2.0), None),                # different headings (word from the closed form)
    ((1.0, 0.5, np.pi), "RLR"),               # CCC
    ((4.0, 1.0, np.pi / 2), None),            # straight, then a quarter turn: the S arc starts at t = 0
])
def test_dubins_car_matches_the_closed_form(tmp_path, target, word):
    length, best, segments = dubins_length((0.0, 0.0, 0.0), target)
    if word is not None:
        assert best == word
    # the closed form takes headings modulo 2π; the problem asks for θ(tf) itself, so the
    # target must be the heading the shortest path reaches (its net rotation)
    net = sum({"L": 1.0, "R": -1.0, "S": 0.0}[c] * s for c, s in zip(best, segments))
    assert abs(net - target[2]) < 1e-9, (best, net)
    prob = _dubins(tmp_path, target)
    out = solve_problem(prob)
    assert out.status == "converged", out.message
    fin = out.final
    assert abs(fin.tf - length) < 1e-8, (fin.tf, length, best)
    assert fin.replay.terminal_miss < 1e-8
    kinds = fin.bb.kinds(prob)[0]
    if "S" in best:
        k = kinds.index("singular")
        assert fin.bb.values[0][k] == 0.0                      # u = 0 on the straight segment
        assert kinds.count("singular") == 1 and len(kinds) == 3 - sum(sg < 1e-9 for sg in segments)
        assert max(fin.necessary.sigma_on_singular) < 1e-6
        # on a straight segment H = 1 + p_x cos θ + p_y sin θ = 0, so Kelley's quantity
        # −(p_x cos θ + p_y sin θ) is exactly 1 (toc_cli.model.singular's law, independent costates)
        assert abs(fin.necessary.glc_on_singular[0] - 1.0) < 1e-6
    else:
        assert "singular" not in kinds and len(kinds) == 3
    s = make_summary(out, tmp_path / "d.h5", None)
    assert s["arc_kinds"]["u"] == kinds


def test_two_axis_non_unique_control(tmp_path):
    prob = load_problem(__import__("pathlib").Path(__file__).parent.parent / "problems" / "two_axis.yaml")
    out = solve_problem(prob)
    assert out.status == "converged", out.message
    assert abs(out.final.tf - 4.0) < 1e-9 and out.final.replay.terminal_miss < 1e-8
    assert out.final.necessary.non_unique == ["u1"]
    s = make_summary(out, tmp_path / "t.h5", None)
    assert s["non_unique_controls"] == ["u1"]


def test_read_structure_with_a_constant_singular_arc():
    from toc_cli.settings import DEFAULT

    prob_bounds = [(-1.0, 1.0)]

    class P:                                               # the attributes read_structure uses
        bounds = prob_bounds
        controls = ("u",)

    t = np.linspace(0.0, 5.0, 5001)
    u = np.where(t < 1.0, 1.0, np.where(t < 4.0, 0.0, -1.0))
    u[(t > 0.99) & (t < 1.02)] = 0.5                       # a blurred junction
    bb, why = read_structure(P, (t, u[None, :]), 5.0, singular={0: 0.0}, tune=DEFAULT.structure)
    assert why == "" and list(bb.values[0]) == [1.0, 0.0, -1.0]
    assert abs(bb.switches[0][0] - 1.0) < 0.03 and abs(bb.switches[0][1] - 4.0) < 1e-3
    bb2, why = read_structure(P, (t, u[None, :]), 5.0, tune=DEFAULT.structure)
    assert bb2 is None and "singular arc?" in why           # without a singular law: refused


def test_dropping_a_short_singular_arc_keeps_both_bounds():
    bb = from_lists([[1.0, 0.0, -1.0]], [[2.0, 2.001]], 5.0)
    out, removed = remove_short_arcs(bb, 0.01)
    assert removed == 1 and list(out.values[0]) == [1.0, -1.0]
    assert abs(out.switches[0][0] - 2.0005) < 1e-12
    assert isinstance(out, BangBang)


@pytest.mark.slow
def test_varying_singular_arc_matches_a_fine_direct_solve(tmp_path):
    """A singular arc whose control depends on x and p (the car in a shear current): the
    shooting finish's tf against independent direct collocations on 200 and 400 intervals
    (their error falls as the mesh is refined; toc's answer lies beyond both, within the
    last difference), the replay, σ ≡ 0 on the arc and Kelley's condition; toc verify
    replays the stored control too."""
    import subprocess
    import sys
    from dataclasses import replace

    from toc_cli.candidates.direct import solve_direct
    from toc_cli.settings import DEFAULT

    path = DATA / "dubins_current.yaml"
    prob = load_problem(path)
    out = solve_problem(prob)
    assert out.status == "converged", out.message
    fin = out.final
    assert fin.singular is not None and fin.singular.structure.kinds(prob) == [["upper", "singular", "lower"]]
    assert fin.replay.terminal_miss < 1e-8
    assert max(fin.necessary.sigma_on_singular) < 1e-6 and fin.necessary.glc_on_singular[0] > 0
    refs = [solve_direct(prob, {}, None, replace(DEFAULT.direct, intervals=N, tol=1e-10)).tf for N in (200, 400)]
    assert refs[0] > refs[1] > fin.tf                     # the mesh error shrinks toward toc's tf
    assert fin.tf > refs[1] - 2 * (refs[0] - refs[1]), (fin.tf, refs)
    assert (refs[1] - fin.tf) / fin.tf < 1e-8, (fin.tf, refs)
    h5 = tmp_path / "c.h5"
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "solve", str(path), "-o", str(h5), "-q"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    v = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "verify", str(h5)], capture_output=True, text=True,
                       timeout=300)
    assert v.returncode == 0 and "piecewise smooth" in v.stdout and "(verified)" in v.stdout, v.stdout + v.stderr


@pytest.mark.slow
def test_varying_singular_arc_from_the_loop_alone():
    """--strategy paper (no direct candidate): the loop's structure, its minimum-energy
    costate scaled to H(0) = 0, gives the same shooting answer as the direct candidate's."""
    prob = load_problem(DATA / "dubins_current.yaml")
    fast, paper = solve_problem(prob), solve_problem(prob, strategy="paper")
    assert paper.status == "converged" and paper.final.singular is not None, paper.message
    assert abs(paper.final.tf - fast.final.tf) < 1e-10 * fast.final.tf
    assert paper.final.replay.terminal_miss < 1e-8


def test_arcs_figure_of_a_singular_answer(tmp_path):
    """toc plot draws NAME_arcs for an answer with a singular arc: the path in the plane,
    one line per arc coloured by its kind, with a legend entry for the singular arc."""
    import subprocess
    import sys

    from toc_cli.commands.plot import ARC_COLOURS

    h5 = tmp_path / "d.h5"
    prob = __import__("pathlib").Path(__file__).parent.parent / "problems" / "dubins_car.yaml"
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "solve", str(prob), "-o", str(h5), "-q"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    import h5py

    from toc_cli.commands.plot import ResultView, _arcs_figure

    with h5py.File(h5) as f:
        fig = _arcs_figure(ResultView(f))
    ax = fig.axes[0]
    colours = [ln.get_color() for ln in ax.get_lines() if ln.get_linestyle() == "-"]
    assert colours[:3] == [ARC_COLOURS["upper"], ARC_COLOURS["singular"], ARC_COLOURS["lower"]]
    labels = [t.get_text() for t in fig.legends[0].get_texts()] if fig.legends else []
    assert any("singular arc" in lb for lb in labels), labels


def test_singular_shooting_stops_at_its_time_budget(monkeypatch):
    """The shooting integrates every arc in Python; on a 7-state slew one residual took
    minutes.  Its budget (singular.shoot_max_seconds) is checked inside the integration, so even
    the first residual stops, and the reason names the budget.  With the budget the
    shear-current car's answer comes back as before (the same call, the budget restored)."""
    import toc_cli.finish.singular_finish as S

    prob = load_problem(DATA / "dubins_current.yaml")
    out = solve_problem(prob)
    fin = out.final
    assert fin.singular is not None
    laws = _laws(prob)
    st, p0 = fin.singular.structure, fin.singular.p0
    ans, why = S.solve_singular(prob, Flow(prob), st, p0, laws, replace(DEFAULT.singular, shoot_max_seconds=0.0))
    assert ans is None and "time budget of 0 s" in why and "singular.shoot_max_seconds" in why
    ans, why = S.solve_singular(prob, Flow(prob), st, p0, laws, DEFAULT.singular)
    assert ans is not None and abs(ans.structure.tf - fin.tf) < 1e-9 * fin.tf, why


def _laws(prob):
    from toc_cli.model.singular import cached_law

    return {i: law for i in range(prob.m) if (law := cached_law(prob, i)) is not None and law.exists
            and not law.constant}
