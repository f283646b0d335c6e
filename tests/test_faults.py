"""Faults: SIGTERM during a solve writes the best result so far and exits 130."""

import os
import signal
import subprocess
import sys
import time

import h5py
import pytest


@pytest.mark.slow
def test_sigterm_mid_solve_keeps_result(problems_dir, tmp_path):
    out = tmp_path / "dsm.h5"
    # the verbatim Fig. 1 loop with a small step: about 1450 BVP solves (12 s on a quiet
    # 2-core machine), so the signal at 4 s falls well inside it whatever the machine's speed
    proc = subprocess.Popen([sys.executable, "-m", "toc_cli.commands.cli", "solve",
                             str(problems_dir / "double_spring_mass.yaml"), "--quiet", "-o", str(out),
                             "--strategy", "paper", "--set", "solver.delta=0.002", "--set", "solver.alpha=0.0001"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(4)
        assert proc.poll() is None, "the solve finished before the signal"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()             # the pipes closed, whatever happened above
    assert proc.returncode == 130, err
    assert out.exists()
    with h5py.File(out) as h5:
        assert h5.attrs["status"] == "interrupted"
        assert len(h5["iterations"]) > 0
    assert [p.name for p in tmp_path.iterdir()] == ["dsm.h5"]       # no temporary file left


def _tmp_files(d):
    return [p for p in d.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.slow
def test_kill_during_write_never_leaves_a_truncated_file(problems_dir, tmp_path):
    """SIGKILL the solver the moment its temporary result file appears."""
    out = tmp_path / "ho.h5"
    with h5py.File(out, "w") as h5:                    # an earlier result under the final name
        h5.attrs["marker"] = "previous"
    caught = False
    for _ in range(5):                                 # the write window is short; retry a few times
        proc = subprocess.Popen([sys.executable, "-m", "toc_cli.commands.cli", "solve",
                                 str(problems_dir / "harmonic_oscillator.yaml"), "--quiet", "-o", str(out)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        while proc.poll() is None:
            if _tmp_files(tmp_path):
                proc.kill()
                caught = True
                break
        proc.wait(timeout=60)
        if caught:
            break
        with h5py.File(out, "w") as h5:                # it finished first: put the old file back
            h5.attrs["marker"] = "previous"
    assert caught, "never saw the temporary file"
    assert proc.returncode == -signal.SIGKILL
    with h5py.File(out) as h5:                         # the old file is whole and untouched
        assert h5.attrs["marker"] == "previous"
    # only a hidden temporary file can be left; the next write replaces the result atomically
    assert all(p.name.startswith(".ho.h5.") for p in _tmp_files(tmp_path))
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "solve",
                        str(problems_dir / "harmonic_oscillator.yaml"), "--quiet", "-o", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    with h5py.File(out) as h5:
        assert "marker" not in h5.attrs and h5.attrs["status"] == "converged"
    assert _tmp_files(tmp_path) == []                  # the killed writer's leftover is gone


def test_stale_temporary_files_of_live_writers_are_kept(tmp_path):
    from toc_cli.io.output import _remove_stale, _tmp_prefix

    out = tmp_path / "r.h5"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f"{_tmp_prefix(out.name, dead.pid)}abc.tmp"
    live = tmp_path / f"{_tmp_prefix(out.name, os.getppid())}def.tmp"
    other = tmp_path / ".other.h5.x.tmp"
    for p in (stale, live, other):
        p.write_bytes(b"partial")
    _remove_stale(out)
    assert not stale.exists() and live.exists() and other.exists()


def _solve_quick(problems_dir, out):
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "solve",
                        str(problems_dir / "robot_arm.yaml"), "--quiet", "-o", str(out)],
                       capture_output=True, text=True, timeout=60)
    return r, time.perf_counter() - t0


def test_read_only_output_directory(problems_dir, tmp_path):
    import os

    if os.geteuid() == 0:                              # root ignores mode bits; /sys takes no new files
        target = "/sys/kernel/toc_out/r.h5"
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        target = str(ro / "r.h5")
    r, dt = _solve_quick(problems_dir, target)
    assert r.returncode == 2
    assert r.stderr.startswith("error: --output: cannot write to") and len(r.stderr.splitlines()) == 1
    assert dt < 10                                     # refused before solving (robot arm takes longer)


def test_full_output_directory(problems_dir, tmp_path):
    """A real full file system: a 2 MiB tmpfs (needs mount rights; skipped without them)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        r, dt = _solve_quick(problems_dir, mnt / "r.h5")
        assert r.returncode == 2
        assert r.stderr.startswith("error: --output:") and "full" in r.stderr
        assert dt < 10
        assert list(mnt.iterdir()) == []
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)


def test_an_internal_error_is_one_line_and_exit_70(monkeypatch, tmp_path):
    """A bug of toc's (here an IndexError raised where ``toc verify`` replays a result) is
    one ``error: internal error`` line on stderr naming the exception and where it was
    raised, exit 70, and no traceback; TOC_DEBUG=1 lets it through."""
    import pytest

    import toc_cli.io.verify_file as vf
    from inproc import toc

    def broken(*a, **k):
        raise IndexError("index 0 is out of bounds for axis 0 with size 0")
    monkeypatch.setattr(vf, "verify_file", broken)
    res = toc("verify", tmp_path / "any.h5")
    assert res.returncode == 70
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: internal error (IndexError: index 0")
    assert "Traceback" not in res.stderr + res.stdout
    monkeypatch.setenv("TOC_DEBUG", "1")
    with pytest.raises(IndexError):
        toc("verify", tmp_path / "any.h5")
