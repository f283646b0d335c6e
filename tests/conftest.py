import os
import sys
from pathlib import Path

import pytest
from hypothesis import settings

# The suite is reproducible: Hypothesis draws the same examples on every run.
# `make fuzz` (HYPOTHESIS_PROFILE=fuzz) explores fresh random examples, many more of them.
settings.register_profile("default", max_examples=300, derandomize=True)
settings.register_profile("fuzz", max_examples=20000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"
sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture
def problems_dir():
    return PROBLEMS


@pytest.fixture
def cold(tmp_path, monkeypatch):
    """An empty derivation cache directory and no in-process entries."""
    from toc_cli import cache

    monkeypatch.setenv("TOC_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("TOC_CACHE", raising=False)
    cache._memory.clear()
    yield tmp_path / "cache"
    cache._memory.clear()


def toc_cmd():
    """Command that runs the installed CLI with this interpreter."""
    return [sys.executable, "-m", "toc_cli.commands.cli"]


os.environ.setdefault("MPLBACKEND", "Agg")
# The derivation cache of the suite's runs (subprocesses included) lives in one directory of
# this run, never in the user's cache: the suite starts cold and leaves nothing behind.
if "TOC_CACHE_DIR" not in os.environ:
    import tempfile

    os.environ["TOC_CACHE_DIR"] = tempfile.mkdtemp(prefix="toc-test-cache-")
