"""Faults: SIGTERM during a solve writes the best result so far and exits 130."""

import signal
import subprocess
import sys
import time

import h5py
import pytest


@pytest.mark.slow
def test_sigterm_mid_solve_keeps_result(problems_dir, tmp_path):
    out = tmp_path / "dsm.h5"
    proc = subprocess.Popen([sys.executable, "-m", "toc_cli.cli", "solve",
                             str(problems_dir / "double_spring_mass.yaml"), "--quiet", "-o", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(8)                      # well inside the loop (the whole solve takes > 25 s)
    assert proc.poll() is None, "the solve finished before the signal"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert out.exists()
    with h5py.File(out) as h5:
        assert h5.attrs["status"] == "interrupted"
        assert len(h5["iterations"]) > 0
    assert [p.name for p in tmp_path.iterdir()] == ["dsm.h5"]       # no temporary file left
