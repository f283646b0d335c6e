"""Run a function in a forked child process, on the other core."""

from __future__ import annotations

from typing import Any, Callable

from .settings import DEFAULT


class Background:
    """``fn(*args)`` in a forked child process, so that it runs on another core.

    Runs synchronously where a child cannot be forked (no fork start method,
    or inside a daemonic worker process).  ``result()`` waits for the value;
    ``cancel()`` kills the child.  A child that raises, dies, or does not
    answer within ``timeout`` seconds yields ``failed(reason)``.  The child
    writes nothing: its stdout and stderr go to /dev/null (a lock that another
    thread of the parent held at the fork, e.g. the live display's, is never taken).

    ``then``: a second function of the first value, run in the same child after the
    first value is sent; ``follow_up()`` waits for its value (``then_failed(reason)``
    when it raises, dies or takes more than ``timeout`` seconds after the first).
    """

    def __init__(self, fn: Callable, *args, failed: Callable[[str], Any] = lambda reason: None,
                 timeout: float = DEFAULT.verify.background_timeout, then: Callable | None = None,
                 then_failed: Callable[[str], Any] = lambda reason: None):
        import multiprocessing as mp
        import warnings

        self._proc = None
        self._value = None
        self._failed = failed
        self._timeout = timeout
        self._then, self._then_failed = then, then_failed
        self._state = "waiting"          # -> "first" (first value in), "done" (all in, child joined)
        self._second = None
        if "fork" not in mp.get_all_start_methods() or mp.current_process().daemon:
            self._value, self._state = fn(*args), "sync"
            return
        ctx = mp.get_context("fork")
        self._recv, send = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_child, args=(send, fn, args, failed, then, then_failed), daemon=True)
        with warnings.catch_warnings():
            # Python >= 3.12 warns about fork() in a process with threads; see above
            warnings.simplefilter("ignore", DeprecationWarning)
            self._proc.start()
        send.close()

    def result(self):
        if self._state == "waiting":
            value, ok = self._receive(self._failed)
            self._value, self._state = value, "first"
            if not ok or self._then is None:
                self._finish()
        return self._value

    def follow_up(self):
        """The value of ``then`` (see the class doc); waits for :meth:`result`'s first."""
        self.result()
        if self._state == "sync":
            try:
                self._second = self._then(self._value)
            except Exception as exc:
                self._second = self._then_failed(f"{type(exc).__name__}: {exc}")
            self._state = "done"
        elif self._state == "first":
            self._second, _ = self._receive(self._then_failed)
            self._finish()
        return self._second if self._second is not None else self._then_failed("no follow-up value")

    def cancel(self) -> None:
        if self._proc is not None:
            self._proc.kill()
            self._proc.join()
            self._proc = None
        if self._state in ("waiting", "first"):
            self._state = "done"

    def _finish(self) -> None:
        if self._proc is not None:
            self._proc.join()
            self._proc = None
        self._state = "done"

    def _receive(self, failed):
        """(the child's next value, True) or (``failed(reason)``, False)."""
        try:
            if not self._recv.poll(self._timeout):       # no answer in time
                self.cancel()
                return failed(f"no answer within {self._timeout:g} s"), False
            return self._recv.recv(), True
        except EOFError:                # the child died
            self.cancel()
            return failed("the background process died"), False
        except BaseException:
            self.cancel()
            raise


def _child(send, fn, args, failed, then=None, then_failed=None) -> None:
    import os
    import sys
    import warnings

    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    sys.stdout = sys.stderr = open(os.devnull, "w")
    warnings.simplefilter("ignore")
    try:
        value = fn(*args)
    except Exception as exc:             # reported by the parent, never fatal
        value = failed(f"{type(exc).__name__}: {exc}")
    try:
        send.send(value)
        if then is not None:
            try:
                second = then(value)
            except Exception as exc:
                second = then_failed(f"{type(exc).__name__}: {exc}")
            send.send(second)
    finally:
        os._exit(0)                      # no atexit handlers, no flush of inherited buffers
