"""What the command line prints and draws: text from files and messages is never read as
rich markup, nothing is cut at 80 columns, flags have no type placeholder in the help,
``toc check`` says what its slow part does, ``toc init``; the figures' legends and labels."""

import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
from inproc import toc
from analytic import double_integrator_optimum
from rich.console import Console

from toc_cli.commands import cli
from toc_cli.model.problem import load_problem

DATA = Path(__file__).parent / "data"
#: What rich markup would swallow: the error of `bounds: {u: [-1]}`.
BOUNDS_MESSAGE = "must be [lower, upper]"


def run(*args, env=None, cwd=None, timeout=300):
    if env is None and cwd is None:                 # COLUMNS and the working directory: a process
        return toc(*args, timeout=timeout)
    return subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, **(env or {})}, cwd=cwd)


def flat(text: str) -> str:
    """Text with every run of white space one blank (wrapped lines joined)."""
    return " ".join(text.split())


def column(text: str, k: int) -> str:
    """Column ``k`` of a printed rich table (the text between its k-th and k+1-th │), its
    wrapped pieces joined."""
    return flat(" ".join(ln.split("│")[k] for ln in text.splitlines() if ln.count("│") > k))


def whole(piece: str, text: str, k: int) -> bool:
    """``piece`` is in ``text`` uncut: in the listing of a narrow layout, or in column ``k``
    of the table."""
    return piece in flat(text) or piece in column(text, k)


def _bad_bounds(path: Path, name: str = "bad_bounds") -> Path:
    src = (DATA / "double_integrator.yaml").read_text()
    path.write_text(src.replace("u: [-1, 1]", "u: [-1]").replace("name: double_integrator", f"name: {name}"))
    return path


@pytest.fixture(scope="module")
def di_result(tmp_path_factory):
    """One solve of tests/data/double_integrator.yaml (no units in the file; about 2 s)."""
    out = tmp_path_factory.mktemp("text") / "di.h5"
    r = run("solve", DATA / "double_integrator.yaml", "-o", out, "--quiet")
    assert r.returncode == 0, r.stderr
    return out


# --------------------------------------------------------------------------- markup


@pytest.mark.slow
def test_brackets_in_every_error_path(tmp_path):
    """`bounds: {u: [-1]}` names the whole rule in solve, check, sweep, compare and batch
    (its progress line and its table); a file name with brackets in table, plot, verify."""
    bad = _bad_bounds(tmp_path / "bad.yaml")
    for args in (("solve", bad, "-o", tmp_path / "x.h5"), ("check", bad),
                 ("sweep", bad, "--grid", "initial.x=0:1:2", "-o", tmp_path / "s.h5"),
                 ("compare", bad, "--results", tmp_path / "res")):
        r = run(*args)
        assert r.returncode == 2, (args, r.stderr)
        assert f"bounds.u (line 9): {BOUNDS_MESSAGE}" in r.stderr, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    d = tmp_path / "dir"
    d.mkdir()
    _bad_bounds(d / "bad.yaml")
    for cols in ("200", "60"):                     # the table, and the narrow layout
        r = run("batch", d, "-o", tmp_path / "out", env={"COLUMNS": cols})
        assert r.returncode == 1, r.stderr
        assert BOUNDS_MESSAGE in r.stderr                    # the progress line
        assert whole(BOUNDS_MESSAGE, r.stdout, 7), r.stdout     # the table
    odd = tmp_path / "[run 1].h5"
    odd.write_bytes(b"not hdf5")
    for cmd in ("table", "plot", "verify"):
        r = run(cmd, odd)
        assert r.returncode == 2 and "[run 1].h5" in r.stderr, (cmd, r.stderr)


def test_check_prints_the_title_as_written(tmp_path):
    from toc_cli.commands.check import describe

    p = tmp_path / "t.yaml"
    src = (DATA / "double_integrator.yaml").read_text().splitlines()
    p.write_text("\n".join('title: "[Bryson, Ho] [bold]Double integrator"' if ln.startswith("title:") else ln
                           for ln in src) + "\n")
    buf = io.StringIO()
    describe(load_problem(p), Console(file=buf, width=100), singular=False)
    assert "[Bryson, Ho] [bold]Double integrator" in buf.getvalue()


def _progress_output(monkeypatch, width, row):
    """What the live display prints (not a terminal) for one candidate row."""
    buf = io.StringIO()
    monkeypatch.setattr(cli, "err", Console(file=buf, width=width, soft_wrap=True, highlight=False, markup=False))
    with cli.Progress(SimpleNamespace(name="p[1]"), quiet=False) as prog:
        prog(row)
    return buf.getvalue()


def test_candidate_lines_are_whole_at_80_columns(monkeypatch):
    from toc_cli.solve.result import CandidateRow

    reason = ("same structure as the answer (finish); not finished again; refuted where u ∈ [-1, 1] "
              "is held at [lower] on 12% of [0, tf]")
    row = CandidateRow.not_evaluated("direct", 2.00000009, 0.5, reason)
    for width in (80, 50):
        out = _progress_output(monkeypatch, width, row)
        assert f"candidate direct: tf = 2.00000009, not checked ({reason})" in flat(out), out
        assert "toc solve p[1]" in out
        assert max(map(len, out.splitlines())) <= width


def _summary(reason):
    return {"problem": "p", "literature": [{"method": "Bryson [ref. 3]", "tf": 2.0}], "tf": 2.0, "tf_verified": 2.0,
            "tf_loop": 2.1, "message": "", "output": "r/p.h5", "bvp_solves": 9, "seconds": 1.0, "finish": "ok",
            "source": "finish", "terminal_miss": 1e-15,
            "candidates": [{"source": "direct", "tf": 2.000001, "accepted": False, "verified": False,
                            "terminal_miss": float("nan"), "seconds": 0.5, "reason": reason}]}


def test_compare_method_is_never_cut():
    from toc_cli.commands.report import compare_markdown, compare_rows, compare_table

    reason = ("not finished at its own structure: the exact finish failed to converge (Newton stalled "
              "after 40 steps) and the feasible-first finish missed the target [x, v] by 3e-3")
    rows = compare_rows([_summary(reason)])
    method = f"toc candidate: direct (not accepted: {reason})"
    assert method in [r["method"] for r in rows]
    assert f"| {method} |" in compare_markdown(rows)
    for width in (220, 100, 60):
        buf = io.StringIO()
        con = Console(file=buf, width=width, highlight=False, markup=False)
        cli.print_table(con, compare_table(rows))
        text = buf.getvalue()
        assert max(map(len, text.splitlines())) <= width
        assert whole(method, text, 2) and "Bryson [ref. 3]" in text, text


def test_batch_table_message_is_whole():
    msg = ("definitions.k (line 12): unknown name 'kk' in 'kk*x' [did you mean k?]; the names are the states, "
           "controls, constants and definitions")
    recs = [{"name": "bad", "path": "bad.yaml", "status": "input error", "message": msg, "seconds": 0.0},
            {"name": "di", "path": "di.yaml", "status": "converged", "message": "", "seconds": 1.5, "tf": 2.0,
             "terminal_miss": 1e-15, "bvp_solves": 9}]
    for width in (200, 100, 60):
        buf = io.StringIO()
        cli.print_table(Console(file=buf, width=width, highlight=False, markup=False), cli.batch_table(recs, "out"))
        text = buf.getvalue()
        assert max(map(len, text.splitlines())) <= width
        assert whole(msg, text, 7), text


def test_table_honours_columns(di_result):
    for cols in ("100", "60"):
        r = run("table", di_result, env={"COLUMNS": cols})
        assert r.returncode == 0, r.stderr
        lines = r.stdout.splitlines()
        assert max(map(len, lines)) <= int(cols), r.stdout
        assert str(di_result) in flat(r.stdout).replace(" ", "") or str(di_result) in r.stdout
        assert "converged" in r.stdout and "2.0000000000" in r.stdout
    wide = run("table", di_result, env={"COLUMNS": "250"})
    row = next(ln for ln in wide.stdout.splitlines() if "converged" in ln)
    assert str(di_result) in row and "2.0000000000" in row           # one row of a table


# --------------------------------------------------------------------------- help, check, init


def test_flags_show_no_type_in_help():
    from typer.testing import CliRunner

    for cmd in ([], ["solve"], ["check"], ["plot"], ["batch"], ["sweep"], ["table"], ["init"]):
        res = CliRunner().invoke(cli.app, [*cmd, "--help"], env={"COLUMNS": "200"})
        assert res.exit_code == 0, res.output
        assert "<bool>" not in res.output, (cmd, res.output)
        assert "--help" in res.output


def test_check_says_what_the_singular_analysis_does(monkeypatch):
    """Each control's derivation runs under a status naming it (a spinner on a terminal);
    --no-singular skips the symbolic work."""
    from toc_cli.commands import check

    p = load_problem(DATA / "double_integrator.yaml")
    said = []

    class Status:
        def __init__(self, text):
            said.append(text)

        def __enter__(self):
            return self

        def __exit__(self, *a):
            return False

    buf = io.StringIO()
    check.describe(p, Console(file=buf, width=100), status=Status)
    assert len(said) == 1 and "singular-arc law of u" in said[0] and "at most" in said[0]
    assert "u: σ = " in buf.getvalue()

    def never(*a, **k):
        raise AssertionError("the singular analysis ran")

    monkeypatch.setattr(check, "singular_law", never)
    buf = io.StringIO()
    check.describe(p, Console(file=buf, width=100), singular=False)
    assert "not analysed (--no-singular)" in buf.getvalue()
    r = run("check", "problems/robot_arm.yaml", "--no-singular", cwd=Path(__file__).parents[1])
    assert r.returncode == 0 and "not analysed (--no-singular)" in r.stdout, r.stderr


def test_init_writes_a_template_that_solves(tmp_path):
    r = run("init", "first", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    f = tmp_path / "first.yaml"
    text = f.read_text()
    assert text.count("#") > 10 and "name: first" in text           # commented
    p = load_problem(f)
    assert p.name == "first" and p.initial == (1.0, 0.0) and list(p.bounds[0]) == [-1.0, 1.0]
    again = run("init", "first", cwd=tmp_path)
    assert again.returncode == 2 and len(again.stderr.strip().splitlines()) == 1
    assert "first.yaml already exists" in again.stderr and "Traceback" not in again.stderr
    assert f.read_text() == text                                       # not overwritten
    s = run("solve", f, "-o", tmp_path / "first.h5", "--json")
    assert s.returncode == 0, s.stderr
    out = json.loads(s.stdout.strip().splitlines()[-1])
    tf = double_integrator_optimum(1.0, 0.0, -1.0, 1.0)[0]
    assert abs(tf - 2.0) < 1e-12
    assert out["status"] == "converged" and abs(out["tf"] - tf) < 1e-9
    assert run("init", "my run", cwd=tmp_path).returncode == 0
    assert load_problem(tmp_path / "my run.yaml").name == "my_run"


# --------------------------------------------------------------------------- figures


def _figures(path):
    from toc_cli.commands.plot import ResultView, draw_figures

    with h5py.File(path, "r") as h5:
        return draw_figures(ResultView(h5))


def test_warm_start_legend_says_what_it_is(di_result):
    ax = _figures(di_result)["phase_plane"].axes[0]
    warm = [ln.get_label() for ln in ax.get_lines() if ln.get_label().startswith("warm start")]
    assert len(warm) == 1
    assert "linear model" in warm[0] and "not at it" in warm[0] and "tf0 = 5" in warm[0]


def test_time_has_no_unit_unless_the_file_gives_one(di_result, tmp_path):
    figs = _figures(di_result)
    assert figs["states"].axes[-1].get_xlabel() == "t"
    assert figs["convergence"].axes[0].get_ylabel() == "tf"
    assert figs["states"].get_suptitle().endswith("tf = 2")
    with_unit = tmp_path / "unit.h5"
    shutil.copy(di_result, with_unit)
    with h5py.File(with_unit, "a") as h5:
        h5["trajectory"]["t"].attrs["units"] = "min"
    figs = _figures(with_unit)
    assert figs["states"].axes[-1].get_xlabel() == "t (min)"
    assert figs["convergence"].axes[0].get_ylabel() == "tf (min)"
    assert "tf = 2 min" in figs["states"].get_suptitle()


class _View:
    """What the convergence figure reads of a result file."""

    def __init__(self, it, tf):
        self.h5, self.tf, self.time_unit = {"iterations": it}, tf, None

    def title(self, what):
        return what


def test_convergence_axis_is_logarithmic_after_tf0_doublings(di_result):
    from toc_cli.commands.plot import _convergence_figure

    with h5py.File(di_result, "r") as h5:
        it = h5["iterations"][()]
    ax = _convergence_figure(_View(it, 2.0)).axes[0]
    assert ax.get_yscale() == "linear"                  # tf 5 down to 2: a linear axis reads well
    doubled = np.concatenate([it[:1].copy() for _ in range(5)] + [it])
    doubled["tf"][:5] = [30, 60, 120, 240, 480]           # no solution at tf0 up to 480
    doubled["success"][:5] = False
    ax = _convergence_figure(_View(doubled, 2.0)).axes[0]
    assert ax.get_yscale() == "log"
    lo, hi = ax.get_ylim()
    assert lo < 2.0 and hi >= 480


def test_a_repeated_note_or_warning_prints_once(monkeypatch):
    """Two candidates with the same structure and tf (a multistart start and the loop's
    finish) give the same note; it, and a repeated warning, print once."""
    buf = io.StringIO()
    monkeypatch.setattr(cli, "err", Console(file=buf, width=200, soft_wrap=True, markup=False))
    note = "the seed loop's structure finishes at 5.7286478, the answer (multistart start 3) at 3.7808558"
    outcome = SimpleNamespace(
        status="converged", message=f"{note}; {note}", seconds=1.0,
        others=[SimpleNamespace(source="the seed loop's structure", tf=5.7286478)],
        loop=SimpleNamespace(tf=5.76, bvp_solves=13),
        final=SimpleNamespace(finish="ok", finish_reason="", source="multistart start 3", tf=3.7808558,
                              replay=SimpleNamespace(terminal_miss=1e-11)))
    cli._report(outcome, {"tf": 3.7808558}, "r.h5", quiet=False, as_json=False)
    cli._print_warnings(["no solution at solver.tf0 = 1; doubled it to 2"] * 2 + ["[x] other"])
    out = buf.getvalue()
    assert out.count("finishes at 5.7286478") == 1, out
    assert out.count("doubled it to 2") == 1 and "warning: [x] other" in out
