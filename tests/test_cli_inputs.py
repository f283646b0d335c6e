"""Command-line input that is not a problem file's: option values, the output path, the
problem path itself.  Each is refused in one ``error:`` line with exit 2, before any solve."""

import os
from pathlib import Path

import pytest
from inproc import toc

PROBLEM = Path(__file__).resolve().parents[1] / "problems" / "harmonic_oscillator.yaml"


def _one_line_error(res, code=2):
    lines = res.stderr.strip().splitlines()
    assert res.returncode == code and len(lines) == 1, (res.returncode, res.stderr)
    assert lines[0].startswith("error: ") and "Traceback" not in res.stderr
    return lines[0]


@pytest.mark.parametrize("value", ["inf", "nan", "1e12", "0", "-1"])
def test_a_time_limit_must_be_a_finite_number_of_seconds(value, tmp_path):
    line = _one_line_error(toc("solve", PROBLEM, "--time-limit", value, "-o", tmp_path / "o.h5"))
    assert "--time-limit" in line
    assert not (tmp_path / "o.h5").exists()


@pytest.mark.parametrize("args, key", [(["--multistart", "0"], "--multistart"), (["--nosuch"], "--nosuch"),
                                       ([], "problem")])
def test_a_usage_error_is_one_line(args, key, tmp_path):
    argv = ["solve", *([] if not args and key == "problem" else [PROBLEM]), *args]
    assert key in _one_line_error(toc(*argv))


@pytest.mark.parametrize("setting, key", [("solver.time_limit=1e12", "solver.time_limit"),
                                          ("solver.alpha=0.5", "solver.alpha")])
def test_solver_settings_out_of_their_range(setting, key, tmp_path):
    assert key in _one_line_error(toc("solve", PROBLEM, "--set", setting, "-o", tmp_path / "o.h5"))


def test_the_result_does_not_overwrite_the_problem_file(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text(PROBLEM.read_text())
    line = _one_line_error(toc("solve", f, "-o", f))
    assert "--output" in line and "problem file itself" in line
    assert f.read_text() == PROBLEM.read_text()


def test_the_result_does_not_replace_a_pipe(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    line = _one_line_error(toc("solve", PROBLEM, "-o", fifo))
    assert "--output" in line and "not a regular file" in line
    assert fifo.is_fifo()


def test_a_result_through_a_symbolic_link_replaces_the_file_it_points_to(tmp_path):
    real, link = tmp_path / "real.h5", tmp_path / "link.h5"
    link.symlink_to(real)
    res = toc("solve", PROBLEM, "-o", link, "--quiet")
    assert res.returncode == 0, res.stderr
    assert link.is_symlink() and real.is_file()


def test_a_device_is_no_problem_file():
    assert "is a device" in _one_line_error(toc("solve", "/dev/zero"))


def test_a_pipe_is_read_to_the_size_limit_only(tmp_path):
    from toc_cli.model.problem import MAX_FILE_BYTES

    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:                                       # a writer that never stops
        os.close(r)
        try:
            while True:
                os.write(w, b"a: 1\n" * 4096)
        finally:
            os._exit(0)
    os.close(w)
    try:
        line = _one_line_error(toc("solve", f"/proc/self/fd/{r}"))
    finally:
        os.close(r)
        os.waitpid(pid, 0)
    assert f"more than {MAX_FILE_BYTES} bytes" in line


def test_verify_says_when_the_solve_itself_was_not_converged(tmp_path):
    import h5py

    out = tmp_path / "o.h5"
    assert toc("solve", PROBLEM, "-o", out, "--quiet").returncode == 0
    assert "status is" not in toc("verify", out).stdout
    with h5py.File(out, "r+") as f:
        f.attrs["status"] = "unverified"
    res = toc("verify", out)
    assert res.returncode == 0 and "(verified; the solve's status is unverified" in res.stdout
