"""toc_cli.background: a child process's value, its follow-up value, failures and cancel."""

import os

from toc_cli.background import Background


def _pid_and(x):
    return os.getpid(), x


def _double(v):
    return os.getpid(), 2 * v[1]


def _boom(v):
    raise ValueError("no")


def test_value_and_follow_up_come_from_one_child():
    job = Background(_pid_and, 21, then=_double, then_failed=lambda r: ("failed", r))
    pid, x = job.result()
    assert x == 21 and pid != os.getpid()
    pid2, y = job.follow_up()
    assert y == 42 and pid2 == pid                      # the same child computed both
    assert job.follow_up() == (pid2, y)                 # asked again: the same value


def test_follow_up_that_raises_gives_then_failed():
    job = Background(_pid_and, 1, then=_boom, then_failed=lambda r: ("failed", r))
    assert job.result()[1] == 1
    assert job.follow_up() == ("failed", "ValueError: no")


def test_cancel_after_the_first_value_gives_then_failed():
    job = Background(_pid_and, 1, then=_double, then_failed=lambda r: ("failed", r))
    job.result()
    job.cancel()
    assert job.follow_up()[0] == "failed"


def test_a_job_without_follow_up_is_joined_after_its_value():
    job = Background(_pid_and, 5)
    assert job.result()[1] == 5
    assert job._proc is None


def _collected(pid: int, seconds: float = 20.0) -> bool:
    """Whether the child ``pid`` was collected (by the job's reaping thread) within
    ``seconds``: its /proc entry is gone.  Watching /proc does not collect it here, so
    a zombie nobody collects stays and the answer is False."""
    import time

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if not os.path.exists(f"/proc/{pid}"):
            return True
        time.sleep(0.01)
    return False


def test_a_finished_or_cancelled_child_is_collected_without_the_parent_waiting_for_it():
    # the parent does not wait for the child's exit after its last value (its teardown
    # takes a while after an NLP), but the child is still collected: no zombie is left;
    # a cancelled child is gone when cancel returns
    job = Background(_pid_and, 5, then=_double, then_failed=lambda r: ("failed", r))
    pid = job._proc.pid
    assert job.result()[1] == 5 and job.follow_up()[1] == 10
    assert job._proc is None and _collected(pid)
    job = Background(_pid_and, 5, then=_double, then_failed=lambda r: ("failed", r))
    pid = job._proc.pid
    job.cancel()
    assert _gone(pid)


def _gone(pid: int) -> bool:
    try:
        os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        return True
    return False


def _triple(v):
    return os.getpid(), 3 * v[1]


def test_a_sequence_of_follow_ups_runs_in_order_in_the_same_child():
    job = Background(_pid_and, 2, then=(_double, _boom, _triple),
                     then_failed=(lambda r: ("a", r), lambda r: ("b", r), lambda r: ("c", r)))
    pid, _ = job.result()
    assert job.in_child and not job.received(0)
    assert job.follow_up(2) == (pid, 6)                  # waits for the two before it
    assert job.received(0) and job.received(1) and job.received(2)
    assert job.follow_up(0) == (pid, 4)
    assert job.follow_up(1) == ("b", "ValueError: no")   # its own handler
    assert job._proc is None                             # all in: the child was joined


def test_follow_ups_not_received_after_a_cancel_get_their_own_handlers():
    job = Background(_pid_and, 1, then=(_double, _triple),
                     then_failed=(lambda r: ("first", r), lambda r: ("second", r)))
    job.result()
    job.cancel()
    assert job.follow_up(1)[0] == "second" and job.follow_up(0)[0] == "first"


def test_handlers_must_match_the_follow_ups():
    import pytest

    with pytest.raises(ValueError, match="then_failed"):
        Background(_pid_and, 1, then=(_double, _triple), then_failed=(lambda r: r,))
    one = Background(_pid_and, 1, then=(_boom, _boom), then_failed=lambda r: ("any", r))
    assert one.follow_up(1) == ("any", "ValueError: no")      # one handler serves both


def _slow_double(v):
    import time

    time.sleep(0.3)
    return os.getpid(), 2 * v[1]


def test_arrived_looks_without_waiting():
    """arrived(k) takes in what the child has sent and never blocks: False while the
    follow-up is being computed, True once it is in, and follow_up(k) then does not wait."""
    import time

    job = Background(_pid_and, 4, then=(_slow_double,), then_failed=lambda r: ("failed", r))
    t0 = time.perf_counter()
    assert not job.arrived(0)
    assert time.perf_counter() - t0 < 0.2                 # did not wait for the 0.3 s follow-up
    deadline = time.perf_counter() + 20
    while not job.arrived(0):
        assert time.perf_counter() < deadline
        time.sleep(0.01)
    assert job.received(0)
    t1 = time.perf_counter()
    assert job.follow_up(0)[1] == 8 and time.perf_counter() - t1 < 0.05


def _previewed(v, preview):
    import time

    preview(("first", v))
    time.sleep(0.3)
    preview(("second", v))
    time.sleep(0.3)
    return ("value", v)


def test_a_preview_is_seen_without_waiting_and_the_value_comes_after_it():
    """preview() returns the child's last preview at once (None before it), arrived() and
    the value are not confused by previews, and a synchronous job has none."""
    import time

    from toc_cli import background

    job = Background(_previewed, 5, then=(lambda v: v[1] + 1,), then_failed=lambda r: None, preview=True)
    t0 = time.perf_counter()
    seen = []
    while time.perf_counter() - t0 < 20:
        p = job.preview()
        assert time.perf_counter() - t0 < 20
        if p is not None and p not in seen:
            seen.append(p)
        if p == ("second", 5):
            break
        assert not job.arrived(0)              # the value (and its follow-up) come after 0.6 s
        time.sleep(0.01)
    assert seen[-1] == ("second", 5) and seen[0] in (("first", 5), ("second", 5))
    assert job.result() == ("value", 5) and job.follow_up(0) == 6
    assert job.preview() == ("second", 5)
    real = background.forks
    try:
        background.forks = lambda: False
        sync = Background(_previewed, 7, preview=True)
    finally:
        background.forks = real
    assert sync.result() == ("value", 7) and sync.preview() is None


def _sum_later(later, pause):
    import time

    time.sleep(pause)                     # the parent has long sent the value by now
    return float(later().sum())


def test_a_later_value_reaches_the_child_and_the_send_does_not_wait_for_it():
    import time

    import numpy as np

    from toc_cli.background import Later

    later = Later()
    job = Background(_sum_later, later, 1.5, failed=lambda r: r)
    big = np.arange(1_000_000, dtype=float)             # 8 MB: far above a pipe's buffer
    t0 = time.perf_counter()
    later.put(big)
    sent = time.perf_counter() - t0
    assert job.result() == float(big.sum())
    assert sent < 1.0                                   # put hands the send to a thread


def test_a_later_value_never_sent_fails_the_child_instead_of_hanging():
    from toc_cli.background import Later

    later = Later()
    job = Background(_sum_later, later, 0.0, failed=lambda r: f"failed: {r}", timeout=30)
    later._send.close()                                 # as if the parent died before sending
    assert job.result() == "failed: EOFError: "


def _ends_at_once(later):
    return "ended"


def test_a_later_value_for_a_child_that_ended_without_reading_it_does_not_hold_the_parent():
    """A child that ends before the parent sends (e.g. its NLP could not be built): the
    send of a value far larger than a pipe's buffer returns at once and its thread ends."""
    import threading
    import time

    import numpy as np

    from toc_cli.background import Later

    later = Later()
    job = Background(_ends_at_once, later, failed=lambda r: r)
    assert job.result() == "ended"
    job.cancel()                                        # joined: the child is gone
    caller = threading.Thread(target=later.put, args=(np.zeros(1_000_000),), daemon=True)
    t0 = time.perf_counter()
    caller.start()
    caller.join(timeout=5.0)                             # (a blocking send would hang here, not the suite)
    assert not caller.is_alive() and time.perf_counter() - t0 < 1.0
    for t in threading.enumerate():
        if t.name == "toc-later":
            t.join(timeout=5.0)
            assert not t.is_alive()                      # the send failed and the thread ended


_ORPHAN = """
import os, sys, time
import numpy as np
from toc_cli.background import Background
job = Background(lambda: np.zeros(1_000_000), failed=lambda r: r)   # 8 MB: more than a pipe holds
print(job._proc.pid, flush=True)
time.sleep(0.5)
os._exit(0)                                                         # dies without reading
"""


def test_a_child_whose_parent_died_unread_ends_instead_of_blocking():
    import subprocess
    import sys
    import time
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[1])
    out = subprocess.run([sys.executable, "-c", _ORPHAN], capture_output=True, text=True, timeout=60,
                         env={**os.environ, "PYTHONPATH": root})
    pid = int(out.stdout.split()[0])

    def running():
        try:
            state = Path(f"/proc/{pid}/status").read_text().split("State:")[1].split()[0]
        except (FileNotFoundError, IndexError):
            return False
        return state not in ("Z", "X")                  # a zombie has ended (nobody reaps it)
    t0 = time.perf_counter()
    while running() and time.perf_counter() - t0 < 10:
        time.sleep(0.1)
    alive = running()
    if alive:
        os.kill(pid, 9)
    assert not alive, "the child still blocks on its send"


def _slow(x):
    import time

    time.sleep(0.5)
    return x


def test_modules_asked_for_are_imported_while_the_parent_waits_for_a_child(tmp_path, monkeypatch):
    """``when_waiting``: a module the parent needs later is imported the first time it
    would wait for a child's value, once; one that fails to import costs the wait
    nothing (its later import says why)."""
    import sys

    from toc_cli import background

    (tmp_path / "toc_probe_waiting.py").write_text("import time\nSTARTED = time.monotonic()\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(background, "_WAITING_IMPORTS", [])
    background.when_waiting("toc_probe_waiting", "toc_probe_missing_module")
    background.when_waiting("toc_probe_waiting")                # asked twice: imported once
    assert background._WAITING_IMPORTS == ["toc_probe_waiting", "toc_probe_missing_module"]
    assert "toc_probe_waiting" not in sys.modules
    job = Background(_slow, 7)
    assert job.in_child and job.result() == 7
    assert "toc_probe_waiting" in sys.modules and background._WAITING_IMPORTS == []
    assert "toc_probe_missing_module" not in sys.modules
    monkeypatch.delitem(sys.modules, "toc_probe_waiting")
