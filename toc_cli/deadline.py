"""The time limit of one solve (``solver.time_limit``, ``--time-limit``).

When the limit expires, :class:`TimeLimit` is raised in the main thread from a
SIGALRM handler, wherever the solve is (between two Newton steps of a BVP, in
the finish, waiting for the direct candidate).  It is a KeyboardInterrupt, so
every stage ends as it does on Ctrl-C and keeps the best result it has; the
pipeline then reports status ``timeout``.  Child processes do not inherit the
timer (POSIX), and outside the main thread no limit is set.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager


#: The longest time limit accepted (seconds; about 11.6 days): every stage has a bound,
#: and the interval timer takes no more than a platform's time_t.
MAX_SECONDS = 1e6


class TimeLimit(KeyboardInterrupt):
    """The solve's time limit expired."""


class Deadline:
    """Whether the limit of ``seconds`` expired (``expired``), and the limit itself."""

    def __init__(self, seconds: float | None):
        self.seconds = seconds
        self.expired = False
        self.holding = 0

    @contextmanager
    def held(self):
        """The limit does not raise inside the block, e.g. while the solve winds up after
        its last stage (ending the direct candidate's child): an expiry there only sets
        ``expired``, which the caller reports."""
        self.holding += 1
        try:
            yield self
        finally:
            self.holding -= 1


@contextmanager
def time_limit(seconds: float | None):
    """Raise :class:`TimeLimit` in the block after ``seconds`` (None or <= 0: no limit)."""
    deadline = Deadline(seconds)
    usable = (seconds is not None and seconds > 0 and hasattr(signal, "setitimer")
              and threading.current_thread() is threading.main_thread())
    if not usable:
        yield deadline
        return

    def expire(signum, frame):
        deadline.expired = True
        if not deadline.holding:
            raise TimeLimit(f"time limit of {seconds:g} s reached")

    old = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, float(seconds))
    try:
        yield deadline
    finally:
        deadline.holding += 1                # an expiry from here on must not escape the block
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)
