import pytest

"""toc check output: wrapping with a hanging indent, whole calls, one way of writing a term."""

import subprocess
import sys
from pathlib import Path

from toc_cli.commands.check import PIPE_WIDTH, wrap_expression

PROBLEMS = Path(__file__).parent.parent / "problems"


def test_wrap_keeps_calls_whole_and_indents():
    text = "clip(" + " + ".join(f"a{i}*x{i}" for i in range(30)) + ", -1, 1) - b*(c + d)"
    lines = wrap_expression("  u = ", text, 60)
    assert len(lines) > 1
    assert all(len(ln) <= 60 for ln in lines)
    assert all(ln.startswith(" " * 10) for ln in lines[1:])          # hanging indent
    assert "".join(ln.strip() + " " for ln in lines).replace("  ", " ").strip().endswith("-1, 1) - b*(c + d)")
    joined = " ".join(ln.strip() for ln in lines)[len("u = "):]
    assert joined == text                                             # nothing lost or reordered


@pytest.mark.slow
def test_check_in_a_pipe_reads_well():
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "check", str(PROBLEMS / "two_link_arm.yaml")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    body = lines[lines.index(next(ln for ln in lines if ln.startswith("dynamics"))):]
    for ln in body:
        assert len(ln) <= PIPE_WIDTH, ln
        assert not ln or ln[0] != " " or ln.startswith("  "), ln
    assert not any(ln and ln[0] not in " " and "*" in ln for ln in body), "wrapped to column 0"
    laws = [ln for ln in body if ln.lstrip().startswith("tau") and "clip(" in ln]
    assert len(laws) == 2
    assert all(", -1, 1)" in " ".join(body[body.index(ln):body.index(ln) + 3]) for ln in laws)
    dyn = {ln.split(" = ", 1)[0].strip(): ln.split(" = ", 1)[1] for ln in body if ln.startswith("  dw1/dt")}
    ham = " ".join(ln.strip() for ln in body[body.index(next(ln for ln in body if ln.startswith("  H = "))):][:6])
    assert dyn["dw1/dt"].split(" + ")[0] in ham                       # the same text in f and H
    matrix = [ln for ln in body if ln.startswith("    [") or ln.startswith("     [")]
    assert matrix and len({len(ln) - len(ln.lstrip()) for ln in matrix}) <= 2   # '[[' row, then ' [' rows


def test_laws_derived_ahead_in_children_print_as_derived_here(cold):
    """describe_singular derives the controls' laws in forked children, several at once: its
    lines are, in order, the lines of each control's law derived in this process."""
    import io

    from rich.console import Console

    from toc_cli import cache
    from toc_cli.commands.check import _singular_lines, describe_singular
    from toc_cli.model.problem import load_problem
    from toc_cli.model.singular import singular_law

    problem = load_problem(PROBLEMS / "two_axis.yaml")
    out = io.StringIO()
    describe_singular(problem, Console(file=out, width=200), width=200)
    got = [ln for ln in out.getvalue().splitlines()[2:] if ln.strip()]
    cache._memory.clear()
    for f in cold.glob("*.json"):
        f.unlink()                              # derived here again, not read back from the children's
    want = []
    for i in range(problem.m):
        want += [head + text for head, text in _singular_lines(singular_law(problem, i))]
    assert got == want and len(want) >= 2 * problem.m
