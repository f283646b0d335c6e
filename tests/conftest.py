import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"
sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture
def problems_dir():
    return PROBLEMS


def toc_cmd():
    """Command that runs the installed CLI with this interpreter."""
    return [sys.executable, "-m", "toc_cli.cli"]


os.environ.setdefault("MPLBACKEND", "Agg")
