"""Multistart: deterministic for a fixed seed, and it finds a better optimum."""

import json
import subprocess
import sys

import numpy as np
import pytest

from toc_cli.candidates.multistart import multistart, structure_seeds
from toc_cli.model.problem import load_problem
from toc_cli.model.structure import BangBang
from toc_cli.settings import SolveOptions
from toc_cli.solve.choose import choose

DATA = __import__("pathlib").Path(__file__).parent / "data"


def _base(p):
    # a base above the optimum (tf* = 2): the seeds at 0.85 tf are feasible
    return BangBang(values=[np.array([-1.0, 1.0])], switches=[np.array([1.3])], tf=2.6)


def test_seeds_deterministic():
    p = load_problem(DATA / "double_integrator.yaml")
    a = structure_seeds(p, _base(p), 80, seed=3)
    b = structure_seeds(p, _base(p), 80, seed=3)
    c = structure_seeds(p, _base(p), 80, seed=4)
    assert [o for o, _ in a] == [o for o, _ in b]
    for (_, x), (_, y) in zip(a, b):
        for sx, sy in zip(x.switches, y.switches):
            np.testing.assert_array_equal(sx, sy)
    # the grid is the same for every seed; the random part is not
    grid = [i for i, (o, _) in enumerate(a) if o.startswith("grid")]
    rand = [i for i, (o, _) in enumerate(a) if o.startswith("random")]
    assert grid and rand
    assert all(np.array_equal(a[i][1].switches[0], c[i][1].switches[0]) for i in grid)
    assert any(not np.array_equal(a[i][1].switches[0], c[i][1].switches[0]) for i in rand)


def test_multistart_runs_are_identical():
    p = load_problem(DATA / "double_integrator.yaml")
    r1 = multistart(p, _base(p), SolveOptions(multistart=6, seed=1, workers=2))
    r2 = multistart(p, _base(p), SolveOptions(multistart=6, seed=1, workers=2))
    assert [(s.source, s.verified, round(s.tf, 10) if s.verified else None) for s in r1] == \
           [(s.source, s.verified, round(s.tf, 10) if s.verified else None) for s in r2]
    pick = choose(r1, 1e-9)
    assert pick.index is not None and abs(r1[pick.index].tf - 2.0) < 1e-9


@pytest.mark.slow
def test_f8_garrard_global_optimum(problems_dir, tmp_path):
    """--multistart 24 finds the three-switch optimum 3.78086 of the standard F-8."""
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "solve", str(problems_dir / "f8_aircraft_garrard.yaml"),
                        "--multistart", "24", "--seed", "0", "--json", "-o", str(tmp_path / "g.h5")],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert abs(s["tf"] - 3.78086) / 3.78086 < 2e-6        # best known, quoted to 6 digits
    assert s["tf_verified"] == s["tf"] and s["terminal_miss"] < 1e-8
    assert s["necessary_conditions"] == "consistent"
    assert len(s["switch_times"]["u"]) == 3
    assert s["multistart"]["starts"] == 24
