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
from contextlib import contextmanager, nullcontext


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

    def reached(self) -> TimeLimit:
        return TimeLimit(f"time limit of {self.seconds:g} s reached")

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


#: The time limits in force in the main thread, innermost last (:func:`deferred`).
_ACTIVE: list[Deadline] = []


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
            raise deadline.reached()

    old = signal.signal(signal.SIGALRM, expire)
    try:
        signal.setitimer(signal.ITIMER_REAL, float(seconds))
        _ACTIVE.append(deadline)
        yield deadline
    finally:
        deadline.holding += 1                # an expiry from here on must not escape the block
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)
        if deadline in _ACTIVE:
            _ACTIVE.remove(deadline)


class Held:
    """What arrived during a :func:`deferred` block: ``stop`` once the time limit expired
    or an interrupt (Ctrl-C, SIGTERM) came."""

    def __init__(self, deadline: Deadline | None):
        self.deadline = deadline
        self.signals: list = []

    @property
    def stop(self) -> bool:
        return bool(self.signals) or (self.deadline is not None and self.deadline.expired)


@contextmanager
def deferred():
    """A block of C code that calls back into Python (IPOPT's iteration callback): the
    time limit and an interrupt raise in whatever Python code runs, and an exception
    raised in such a callback is caught by the C code, which then carries on.  Inside
    the block neither raises: the time limit marks its deadline expired, an interrupt
    is recorded, and the callback reads :attr:`Held.stop` to end the C code early.  After
    the block the interrupt's handler runs (it raises KeyboardInterrupt) and an expired
    limit raises :class:`TimeLimit`, as they would have without the block."""
    main = threading.current_thread() is threading.main_thread()
    held = Held(_ACTIVE[-1] if main and _ACTIVE else None)
    d, old = held.deadline, {}
    with d.held() if d is not None else nullcontext():
        try:
            # (inside the try: a limit that fires while the recorders go in still takes them out)
            if main:
                for sig in (signal.SIGINT, signal.SIGTERM):
                    handler = signal.getsignal(sig)
                    if callable(handler):
                        old[sig] = handler
                        signal.signal(sig, lambda signum, frame: held.signals.append((signum, frame)))
            yield held
        finally:
            for sig, handler in old.items():   # while the limit is still held
                signal.signal(sig, handler)
    for signum, frame in held.signals[:1]:
        old[signum](signum, frame)
    if d is not None and d.expired and not d.holding:
        raise d.reached()
