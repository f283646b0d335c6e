"""Files written safely: the output directory checked before a solve starts, and every
file written atomically (a temporary file next to it, fsync, rename).

Without h5py: ``toc solve`` checks its output path before the solve, and the HDF5
writer (toc_cli.io.output) is imported when the result is written."""

from __future__ import annotations

import os
import socket
import tempfile
from pathlib import Path

from ..errors import InputError

#: Free space an output directory must have before a solve starts.
MIN_FREE_BYTES = 8 * 2**20


def check_writable(path: str | Path, inputs=()) -> None:
    """Fail early (exit 2) when the output directory cannot take the file.

    Creates the directory, writes and removes a small probe file, and checks
    that at least :data:`MIN_FREE_BYTES` are free, all before any solving.  What is
    at the path must be a regular file (or nothing): the result replaces it, and a
    device, a pipe or a socket must not be replaced by a file (a symbolic link is
    followed, see :func:`_atomic`).  ``inputs``: files the command reads, which the
    result must not overwrite (the problem file).
    """
    out = Path(path)
    try:
        target = Path(os.path.realpath(out))
        if target.exists() and not target.is_dir() and not target.is_file():
            raise InputError("--output", f"{out} is not a regular file (a device, a pipe or a socket): give the "
                                         f"path of a result file")
        for src in inputs:
            if target.exists() and Path(src).exists() and os.path.samefile(target, src):
                raise InputError("--output", f"{out} is the problem file itself: give another path")
    except OSError as exc:
        raise InputError("--output", f"cannot write {out}: {exc.strerror or exc}") from None
    d = out.parent if str(out.parent) else Path(".")
    try:
        d.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=d, prefix=".toc-probe-")
        try:
            os.write(fd, b"\0" * 4096)
            os.fsync(fd)
        finally:
            os.close(fd)
            os.unlink(tmp)
        st = os.statvfs(d)
        is_dir = out.is_dir()
    except OSError as exc:
        raise InputError("--output", f"cannot write to {d}: {exc.strerror or exc}") from None
    free = st.f_bavail * st.f_frsize
    if free < MIN_FREE_BYTES:
        raise InputError("--output", f"{d} is full: {free / 2**20:.2f} MiB free, a result needs up to "
                                     f"{MIN_FREE_BYTES / 2**20:.0f} MiB")
    if is_dir:
        raise InputError("--output", f"{out} is a directory")


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


_UMASK = _umask()                                       # read once: os.umask is process-wide


def _tmp_prefix(name: str, pid: int | None = None) -> str:
    return f".{name}.{socket.gethostname()}-{os.getpid() if pid is None else pid}."


def _remove_stale(path: Path) -> None:
    """Delete temporary files of ``path`` left by writers on this host that died
    (killed mid-write); those of live processes are left alone."""
    head = f".{path.name}.{socket.gethostname()}-"
    try:
        entries = list(os.scandir(path.parent))
    except OSError:
        return
    for e in entries:
        if not (e.name.startswith(head) and e.name.endswith(".tmp")):
            continue
        pid = e.name[len(head):].split(".", 1)[0]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            try:
                os.unlink(e.path)
            except OSError:
                pass
        except OSError:
            pass                          # alive (another user's process): keep it


def _atomic(path: str | Path, fill) -> None:
    """``fill(tmp_path)`` writes a temporary file next to ``path``; fsync, then rename.

    The temporary name carries host and PID, so that the next write can remove
    what a killed writer left behind.  A symbolic link is followed: the file it
    points to is replaced, and the link stays.
    """
    path = Path(os.path.realpath(path)) if os.path.islink(path) else Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=_tmp_prefix(path.name), suffix=".tmp")
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)                # mkstemp makes 0600; keep the usual mode
        fill(tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def atomic_text(path, text: str) -> None:
    """Write a text file atomically (temporary file in the same directory, rename)."""
    def fill(tmp):
        with open(tmp, "w") as fh:
            fh.write(text)
    _atomic(path, fill)
