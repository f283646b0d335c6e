"""The command line: exit codes, JSON summary, HDF5 layout, bad input."""

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest
from inproc import toc
from analytic import double_integrator_optimum, harmonic_oscillator_optimum

from toc_cli.io.output import read_result
from toc_cli.model.problem import load_problem

DATA = __import__("pathlib").Path(__file__).parent / "data"


def _di_time(*overrides):
    """Closed-form tf of tests/data/double_integrator.yaml (with --set overrides)."""
    p = load_problem(DATA / "double_integrator.yaml", list(overrides))
    lo, hi = p.bounds[0]
    return double_integrator_optimum(*p.initial, lo, hi)[0]


def run(*args, timeout=300):
    return toc(*args, timeout=timeout)


@pytest.fixture(scope="module")
def ho_result(tmp_path_factory, problems_dir=None):
    from conftest import PROBLEMS
    out = tmp_path_factory.mktemp("ho") / "ho.h5"
    r = run("solve", PROBLEMS / "harmonic_oscillator.yaml", "-o", out, "--json", "--strategy", "paper")
    return r, out


@pytest.mark.slow
def test_solve_json_and_exit_code(ho_result):
    r, out = ho_result
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1
    s = json.loads(lines[0])
    for k in ("problem", "status", "tf", "tf_loop", "bvp_solves", "seconds", "output"):
        assert k in s
    assert s["status"] == "converged"
    tf_exact = harmonic_oscillator_optimum()[0]
    assert abs(s["tf_loop"] - tf_exact) / tf_exact < 1e-4
    assert s["tf_loop"] >= tf_exact * (1 - 1e-7)      # never below the true optimum
    assert abs(s["tf"] - tf_exact) / tf_exact < 1e-9   # the finish
    assert s["tf_verified"] == s["tf"] and s["terminal_miss"] < 1e-8
    assert s["finish"] == "ok" and s["strategy"] == "paper"
    assert len(s["switch_times"]["u"]) == 3
    assert s["output"] == str(out)


@pytest.mark.slow
def test_hdf5_layout(ho_result):
    _, out = ho_result
    d = read_result(out)
    a = d["attrs"]
    for k in ("problem", "status", "tf", "toc_version", "created", "command", "problem_yaml", "settings"):
        assert k in a, k
    assert a["problem"] == "harmonic_oscillator"
    assert "dynamics" in a["problem_yaml"]
    settings = json.loads(a["settings"])
    assert settings["beta"] == 6
    tr = d["trajectory"]
    N = tr["t"].shape[0]
    assert tr["states"].shape == (N, 2) and tr["controls"].shape == (N, 1) and tr["costates"].shape == (N, 2)
    assert d["trajectory_names"]["states"] == ["x1", "x2"]
    assert d["trajectory_names"]["controls"] == ["u"]
    np.testing.assert_allclose(tr["states"][0], [-5, 5], atol=1e-9)
    np.testing.assert_allclose(tr["states"][-1], [0, 0], atol=1e-6)
    assert np.all(np.abs(tr["controls"]) <= 1 + 1e-12)
    assert abs(tr["t"][-1] - a["tf"]) < 1e-12 and a["tf"] <= a["tf_loop"]
    ws = d["warm_start"]
    assert ws["states"].shape[1] == 2
    it = d["iterations"]
    assert set(it.dtype.names) >= {"n", "i", "tf", "delta", "success", "nodes", "max_residual", "seconds", "R"}
    assert len(it) >= 10 and it["success"].sum() == d["R_history"].shape[0]
    assert d["R_history"].shape[1] == 1
    # the accepted tf decreases monotonically and the last accepted equals the result
    acc = it["tf"][it["success"]]
    assert np.all(np.diff(acc) < 0) and abs(acc[-1] - a["tf_loop"]) < 1e-12
    # δ is divided by β after each failure, and the loop stops at δ <= α
    deltas = sorted(set(np.round(it["delta"][1:], 12)), reverse=True)
    np.testing.assert_allclose(np.array(deltas[1:]) * 6, deltas[:-1], rtol=1e-9)
    # written to a temporary file and renamed: the file names its final path, never the temporary one
    assert json.loads(a["summary"])["output"] == str(out)
    assert not any(".tmp" in str(v) for v in a.values())


@pytest.mark.slow
def test_verification_group(ho_result):
    _, out = ho_result
    with h5py.File(out) as h5:
        v = h5["verification"]
        assert v.attrs["terminal_miss"] < 1e-8 and bool(v.attrs["consistent"])
        assert v["switch_times"]["u"].shape == (3,)
        assert "bang_bang" in h5 and h5["bang_bang"]["u"]["values"].shape == (4,)
        assert "loop" in h5 and h5["loop"]["trajectory"]["t"].shape[0] > 100


@pytest.mark.slow
def test_verify_command(ho_result):
    _, out = ho_result
    r = run("verify", out)
    assert r.returncode == 0 and "verified" in r.stdout


@pytest.mark.slow
def test_verify_detects_tampering(ho_result, tmp_path):
    _, out = ho_result
    bad = tmp_path / "bad.h5"
    bad.write_bytes(out.read_bytes())
    with h5py.File(bad, "r+") as h5:
        sw = h5["bang_bang"]["u"]["switches"]
        sw[1] = sw[1] + 1e-3
    r = run("verify", bad)
    assert r.returncode == 1 and "NOT verified" in r.stdout


@pytest.mark.slow
def test_verify_uses_the_stored_overrides(tmp_path):
    """A result solved with --set is replayed on the problem it was solved for."""
    from conftest import PROBLEMS
    out = tmp_path / "ov.h5"
    r = run("solve", PROBLEMS / "harmonic_oscillator.yaml", "--set", "initial.x1=-4", "-o", out, "--quiet")
    assert r.returncode == 0, r.stderr
    r = run("verify", out)
    assert r.returncode == 0 and "NOT" not in r.stdout, r.stdout


@pytest.mark.slow
def test_fast_strategy_solve_count(tmp_path):
    from conftest import PROBLEMS
    r = run("solve", PROBLEMS / "harmonic_oscillator.yaml", "-o", tmp_path / "h.h5", "--json")
    s = json.loads(r.stdout)
    assert r.returncode == 0 and s["strategy"] == "fast"
    assert s["bvp_solves"] <= 15
    tf_exact = harmonic_oscillator_optimum()[0]
    assert abs(s["tf"] - tf_exact) / tf_exact < 1e-9


@pytest.mark.slow
def test_no_tmp_left(ho_result):
    _, out = ho_result
    assert [p.name for p in out.parent.iterdir()] == [out.name]


def test_check_prints_pmp(problems_dir):
    r = run("check", problems_dir / "robot_arm.yaml", "--no-singular")
    assert r.returncode == 0, r.stderr
    assert "Hamiltonian" in r.stdout and "costate" in r.stdout and "clip(" in r.stdout


@pytest.mark.slow
def test_set_override(tmp_path):
    out = tmp_path / "di.h5"
    r = run("solve", DATA / "double_integrator.yaml", "-o", out, "--json", "--set", "initial.x=2",
            "--strategy", "paper")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    tf = _di_time("initial.x=2")                        # rest to rest from x = 2: 2·sqrt(2)
    assert abs(s["tf_loop"] - tf) < 1e-4 * tf
    assert abs(s["tf"] - tf) < 1e-9


@pytest.mark.parametrize("args, key", [
    (["--set", "dynamics.v=u + w"], "dynamics.v"),
    (["--set", "bounds.u=[1, -1]"], "bounds.u"),
    (["--set", "solver.tf0=-1"], "solver.tf0"),
    (["--set", "solver.tf0=.nan"], "solver.tf0"),
    (["--set", "nokey"], "--set"),
    (["--strategy", "bogus"], "--strategy"),
])
def test_bad_input_exit_2(tmp_path, args, key):
    r = run("solve", DATA / "double_integrator.yaml", "-o", tmp_path / "x.h5", *args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert key in lines[0]
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "x.h5").exists()


def test_malformed_yaml_exit_2(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("name: [unclosed\n")
    r = run("solve", f, "-o", tmp_path / "x.h5")
    assert r.returncode == 2 and "not valid YAML" in r.stderr and "Traceback" not in r.stderr


def test_short_tf0_is_doubled(tmp_path):
    # one of the few full solves left in `make test-fast` (a CLI smoke test, about 1.3 s)
    # tf0 far too short for the bounds: no solution at tf0, so tf0 is doubled (0.5 -> 1 -> 2 -> 4)
    r = run("solve", DATA / "double_integrator.yaml", "-o", tmp_path / "x.h5", "--set", "solver.tf0=0.5",
            "--json")
    assert r.returncode == 0, r.stderr
    assert "no solution at solver.tf0 = 0.5; doubled it to 1" in r.stderr
    tf = _di_time()
    assert abs(json.loads(r.stdout.strip().splitlines()[-1])["tf"] - tf) < 1e-9
    with h5py.File(tmp_path / "x.h5") as h5:
        assert json.loads(h5.attrs["settings"])["tf0"] > tf
        assert not h5["iterations"]["success"][0]       # the failed tf0 attempts are in the log

def test_live_display_lists_the_candidates(tmp_path):
    """Every evaluated candidate appears under the loop's table as it comes (not with --quiet)."""
    r = run("solve", DATA / "double_integrator.yaml", "-o", tmp_path / "d.h5")
    assert r.returncode == 0, r.stderr
    lines = r.stderr.splitlines()
    cands = [ln for ln in lines if "candidate " in ln and ("✓" in ln or "✗" in ln)]
    assert any("candidate loop" in ln for ln in cands), r.stderr
    assert any("candidate direct" in ln for ln in cands), r.stderr
    answer = next(i for i, ln in enumerate(lines) if ln.startswith("converged"))
    assert all(lines.index(c) < answer for c in cands)          # in the display, before the answer
    q = run("solve", DATA / "double_integrator.yaml", "-o", tmp_path / "q.h5", "--quiet")
    assert q.returncode == 0 and "candidate" not in q.stderr and "converged" in q.stderr


def test_only_the_invoked_command_is_built():
    """`main()` builds the click command of the named command alone (typer would build
    every one); an option, an unknown name or no argument keeps them all, and the app's
    commands are restored afterwards."""
    import typer.main

    from toc_cli.commands import cli

    every = set(typer.main.get_command(cli.app).commands)
    assert {"solve", "verify", "cache", "sweep"} <= every
    for argv, want in ((["solve"], {"solve"}), (["cache"], {"cache"}), (["verify"], {"verify"}),
                       (["--help"], every), (["bogus"], every), ([], every)):
        with cli._only_invoked(argv):
            assert set(typer.main.get_command(cli.app).commands) == want, argv
        assert set(typer.main.get_command(cli.app).commands) == every


def test_main_runs_a_command_and_keeps_the_full_help(tmp_path):
    """Through the entry point: a command runs as before; `toc --help` lists them all."""
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "--help"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0 and all(c in r.stdout for c in ("solve", "verify", "batch", "sweep", "cache"))
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "version"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip()
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "nosuch"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and "No such command 'nosuch'" in r.stderr
