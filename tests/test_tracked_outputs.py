"""A user's run leaves `git status` clean: every file a command writes by default (and the
output folders of the README's examples) is ignored by git, no tracked file lies where a
command writes, and the committed examples the README shows are where no command writes."""

import re
import subprocess
from pathlib import Path

import pytest
import typer
from conftest import ROOT

from toc_cli.commands.cli import app

#: Files the commands write with their default options, and the README examples' outputs.
WRITTEN = [
    "results/harmonic_oscillator.h5",            # toc solve (results/NAME.h5)
    "results/compare.md", "results/compare.json",  # toc compare, make run
    "results/summary.json", "results/report.xml",  # toc batch -o results/ [--junit results/report.xml]
    "results/harmonic_oscillator_sweep.h5",      # toc sweep
    "results/robot_arm/robot_arm_states.png",    # toc plot (default: the result's path without .h5)
    "results/figures/robot_arm_states.png",      # toc plot ... -o results/figures (README)
    "results/bench.json", "results/bench.md",    # make bench
    "out/robot.h5",                              # toc solve ... -o out/robot.h5 (README)
    "figs/robot_arm_states.png",                 # toc plot ... -o figs/ (README)
]


def _git(*args):
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)


@pytest.fixture(autouse=True)
def _in_a_git_checkout():
    if _git("rev-parse", "--is-inside-work-tree").stdout.strip() != "true":
        pytest.skip("not a git checkout")


@pytest.mark.parametrize("path", WRITTEN)
def test_what_a_run_writes_is_ignored(path):
    r = _git("check-ignore", "--no-index", "-q", path)
    assert r.returncode == 0, f"{path} is not ignored by git"
    assert not _git("ls-files", "--", path).stdout.strip(), f"{path} is tracked"


def test_no_tracked_file_where_commands_write():
    assert _git("ls-files", "--", "results", "out", "figs").stdout.split() == []


def _default(command: str, param: str):
    cmd = typer.main.get_command(app).commands[command]
    return next(p.default for p in cmd.params if p.name == param)


def test_the_commands_defaults_write_under_the_ignored_folder():
    for command, param in (("compare", "results"), ("batch", "output")):
        d = Path(_default(command, param))
        assert _git("check-ignore", "--no-index", "-q", str(d / "x.json")).returncode == 0, (command, d)


def test_the_readme_shows_committed_examples_no_command_writes():
    text = (ROOT / "README.md").read_text()
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert images
    for img in images:
        assert (ROOT / img).is_file(), img
        assert _git("ls-files", "--error-unmatch", img).returncode == 0, f"{img} is not committed"
        assert _git("check-ignore", "--no-index", "-q", img).returncode == 1, img
        assert not img.startswith(("results/", "out/", "figs/")), img
    for example in ("docs/examples/compare.md", "docs/examples/compare.json", "docs/examples/bench.md"):
        assert _git("ls-files", "--error-unmatch", example).returncode == 0, example
