"""Run the toc CLI inside the test process (the same typer app that `toc` runs).

A subprocess per CLI test costs about 1.5 s of imports; the exit code, stdout and stderr are the
same in process, because `main()` only adds the quick exit after a written result.  Tests that
depend on the process itself (signals, COLUMNS read at start, a child killed) keep a subprocess.
"""

import subprocess

from typer.testing import CliRunner

from toc_cli.commands.cli import app


def toc(*args, timeout=None):
    """`toc ARGS` in process, as a CompletedProcess (returncode, stdout, stderr)."""
    argv = [str(a) for a in args]
    res = CliRunner().invoke(app, argv)
    if isinstance(res.exception, Exception) and not isinstance(res.exception, SystemExit):
        raise res.exception
    return subprocess.CompletedProcess(["toc", *argv], res.exit_code, res.stdout, res.stderr)
