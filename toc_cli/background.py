"""Run a function in a forked child process, on the other core."""

from __future__ import annotations

import importlib
import sys
from typing import Any, Callable

from .settings import DEFAULT

#: Modules the process will import later (:func:`when_waiting`), imported instead while
#: it waits for a child's value.
_WAITING_IMPORTS: list[str] = []


def when_waiting(*modules: str) -> None:
    """Import ``modules`` (the process needs them later: ``toc solve`` its HDF5 writer)
    the first time it would wait for a child's value rather than on its own time: where
    the loop ends before the direct candidate's follow-ups arrive, the import costs
    nothing."""
    _WAITING_IMPORTS.extend(m for m in modules if m not in _WAITING_IMPORTS)


def _import_while_waiting() -> None:
    while _WAITING_IMPORTS:
        name = _WAITING_IMPORTS.pop(0)
        if name not in sys.modules:
            try:
                importlib.import_module(name)
            except Exception:           # the import where the module is used says what failed
                pass


class Background:
    """``fn(*args)`` in a forked child process, so that it runs on another core.

    Runs synchronously where a child cannot be forked (no fork start method,
    or inside a daemonic worker process).  ``result()`` waits for the value;
    ``cancel()`` kills the child.  A child that raises, dies, or does not
    answer within ``timeout`` seconds yields ``failed(reason)``.  The child
    writes nothing: its stdout and stderr go to /dev/null (a lock that another
    thread of the parent held at the fork, e.g. the live display's, is never taken).

    ``then``: a function of the first value, or a sequence of them, run in order in the
    same child after the first value is sent; ``follow_up(k)`` waits for the value of the
    k-th (``then_failed(reason)``, or the k-th of a sequence of them, when it raises, dies
    or takes more than ``timeout`` seconds after the value before it).

    ``preview``: ``fn`` is called with the keyword ``preview``, a function it may call with
    an intermediate value before it returns (the direct candidate's solution before its
    rollouts); :meth:`preview` gives the last one sent, without waiting.  A synchronous
    job's previews are not kept (its value is there as soon as the job exists).
    """

    def __init__(self, fn: Callable, *args, failed: Callable[[str], Any] = lambda reason: None,
                 timeout: float = DEFAULT.verify.background_timeout, then=None,
                 then_failed=lambda reason: None, preview: bool = False):
        import multiprocessing as mp
        import warnings

        self._proc = None
        self._value = None
        self._failed = failed
        self._timeout = timeout
        self._then = () if then is None else (tuple(then) if isinstance(then, (tuple, list)) else (then,))
        if isinstance(then_failed, (tuple, list)):
            if len(then_failed) != len(self._then):
                raise ValueError(f"then_failed: {len(then_failed)} handlers for {len(self._then)} follow-ups")
            self._then_failed = tuple(then_failed)
        else:                                       # one handler for every follow-up
            self._then_failed = (then_failed,) * len(self._then)
        self._state = "waiting"          # -> "first" (first value in), "done" (all in, child joined)
        self._seconds: list = []         # the follow-up values received (or computed) so far
        self._preview = None             # the last preview the child sent
        self._pending: list = []         # a value read while looking for previews
        kw = {"preview": _no_preview} if preview else {}
        if not forks():
            self._value, self._state = fn(*args, **kw), "sync"
            return
        ctx = mp.get_context("fork")
        self._recv, send = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_child, args=(send, fn, args, failed, self._then, self._then_failed,
                                                      self._recv, preview), daemon=True)
        with warnings.catch_warnings():
            # Python >= 3.12 warns about fork() in a process with threads; see above
            warnings.simplefilter("ignore", DeprecationWarning)
            self._proc.start()
        send.close()

    def result(self):
        if self._state == "waiting":
            value, ok = self._receive(self._failed)
            self._value, self._state = value, "first"
            if not ok:
                self._no_follow_ups("no follow-up value")      # nothing follows a failed first value
            elif not self._then:
                self._finish()
        return self._value

    def follow_up(self, k: int = 0):
        """The value of the k-th ``then`` (see the class doc); waits for :meth:`result`'s
        first and for the follow-ups before it."""
        self.result()
        if not 0 <= k < len(self._then):
            raise IndexError(f"no follow-up {k}: the job has {len(self._then)}")
        while len(self._seconds) <= k:
            i = len(self._seconds)
            if self._state == "sync":
                try:
                    self._seconds.append(self._then[i](self._value))
                except Exception as exc:
                    self._seconds.append(self._then_failed[i](f"{type(exc).__name__}: {exc}"))
            elif self._state == "first":
                value, ok = self._receive(self._then_failed[i])
                self._seconds.append(value)
                if not ok:
                    self._no_follow_ups("no follow-up value")
                elif len(self._seconds) == len(self._then):
                    self._finish()
            else:                               # cancelled, or the child stopped
                self._seconds.append(self._then_failed[i]("no follow-up value"))
        return self._seconds[k]

    def preview(self):
        """The child's last preview (see the class doc), taking in, without waiting, what
        it has sent so far; None before the first one (and for a synchronous job)."""
        try:
            while self._state in ("waiting", "first") and not self._pending and self._recv.poll(0):
                msg = self._recv.recv()
                if isinstance(msg, _Preview):
                    self._preview = msg.value
                else:
                    self._pending.append(msg)     # a value: read as such by the next _receive
        except (EOFError, OSError):               # the child died: _receive will say so
            pass
        return self._preview

    @property
    def in_child(self) -> bool:
        """The job runs in a child process (not synchronously, at its first use)."""
        return self._state != "sync"

    def received(self, k: int) -> bool:
        """The k-th follow-up's value is in (a later ``follow_up(k)`` does not wait)."""
        return len(self._seconds) > k

    def arrived(self, k: int) -> bool:
        """Whether the k-th follow-up's value is in, taking in, without waiting, the values
        the child has sent so far (a job run synchronously is not started by this)."""
        if self._state == "sync" or not 0 <= k < len(self._then):
            return self.received(k)
        while self._state in ("waiting", "first") and not self.received(k):
            self.preview()                      # previews taken in; a value waits in _pending
            if not self._pending:
                break
            if self._state == "waiting":
                self.result()
            else:
                self.follow_up(len(self._seconds))
        return self.received(k)

    def _no_follow_ups(self, reason: str) -> None:
        """The follow-ups not received will not come: each gets its ``then_failed``."""
        self._finish()
        self._seconds += [self._then_failed[i](reason) for i in range(len(self._seconds), len(self._then))]

    def cancel(self) -> None:
        if self._proc is not None:
            self._proc.kill()
            self._proc.join()        # gone when cancel returns (a timeout, an interrupt)
            self._proc = None
        if self._state in ("waiting", "first"):
            self._state = "done"

    def _finish(self) -> None:
        if self._proc is not None:
            _reap(self._proc)
            self._proc = None
        self._state = "done"

    def _receive(self, failed):
        """(the child's next value, True) or (``failed(reason)``, False)."""
        try:
            if self._pending:
                return self._pending.pop(0), True
            while True:
                if _WAITING_IMPORTS and not self._recv.poll(0):
                    _import_while_waiting()
                if not self._recv.poll(self._timeout):       # no answer in time
                    self.cancel()
                    return failed(f"no answer within {self._timeout:g} s"), False
                msg = self._recv.recv()
                if not isinstance(msg, _Preview):
                    return msg, True
                self._preview = msg.value
        except EOFError:                # the child died
            self.cancel()
            return failed("the background process died"), False
        except BaseException:
            self.cancel()
            raise


def _reap(proc) -> None:
    """Wait for a child that has sent its last value on a thread of its own.
    The kernel's teardown of a child that has imported casadi and solved an NLP (its memory
    mappings) takes 0.1–0.3 s after its ``os._exit``; nothing the parent does depends on it,
    so the parent does not wait for it.  The thread only collects the exit status."""
    import threading

    if proc.exitcode is not None:               # gone already (this also collects it)
        return
    threading.Thread(target=proc.join, daemon=True, name="toc-reap").start()


def forks() -> bool:
    """Whether a :class:`Background` job runs in a child process (else synchronously)."""
    import multiprocessing as mp

    return "fork" in mp.get_all_start_methods() and not mp.current_process().daemon


class Later:
    """A value a :class:`Background` job's child gets from the parent after the fork, so
    that the child can start before the parent has it: pass the Later among the job's
    arguments, call it in the child (it waits for the value), and :meth:`put` the value
    in the parent.  Only for a job that :func:`forks` (a synchronous job would run before
    the value exists).  Neither side waits for the other to move the value: the parent
    sends it on a thread of its own, and the child takes it in on one as soon as it comes
    (a value larger than the pipe's buffer would otherwise hold the parent until the
    child reads, or for ever when the child has ended without reading).  A parent that
    dies before sending ends the child's wait with EOFError."""

    def __init__(self):
        import multiprocessing as mp

        self._recv, self._send = mp.get_context("fork").Pipe(duplex=False)
        self._reader = None
        self._box: list = []

    def put(self, value) -> None:
        """(In the parent, after the job has started.)  Send the value and return at once.
        The parent's reading end is closed first, so that a child that has ended makes
        the send fail (the sending thread then ends) instead of filling a pipe nobody reads."""
        import threading

        self._recv.close()

        def send():
            try:
                self._send.send(value)
            except OSError:                      # BrokenPipeError: the child has ended
                pass
            finally:
                self._send.close()
        threading.Thread(target=send, daemon=True, name="toc-later").start()

    def _read(self) -> None:
        try:
            self._box.append((True, self._recv.recv()))
        except BaseException as exc:             # EOFError: the parent never sent it
            self._box.append((False, exc))

    def listen(self) -> None:
        """(In the child, at its start.)  Take the value in on a thread as soon as it comes."""
        import threading

        self._send.close()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def __call__(self):
        """(In the child.)  The value, once the parent has sent it."""
        if self._reader is None:
            self.listen()
        self._reader.join()
        ok, value = self._box[0]
        if not ok:
            raise value
        return value


class _Preview:
    """A preview on the job's pipe (not a value)."""

    def __init__(self, value):
        self.value = value


def _no_preview(value) -> None:
    """A synchronous job's preview: nothing to send it to."""


def _child(send, fn, args, failed, then=(), then_failed=(), recv=None, preview: bool = False) -> None:
    """The job in the child.  The reading end it inherited is closed first: with it open,
    a parent killed before reading (a batch timeout's SIGKILL) left the child blocked for
    ever on a value larger than the pipe's buffer; now the send fails and the child ends."""
    import os
    import sys
    import warnings

    if recv is not None:
        recv.close()

    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    sys.stdout = sys.stderr = open(os.devnull, "w")
    warnings.simplefilter("ignore")
    for a in args:
        if isinstance(a, Later):
            a.listen()
    def sent(value) -> None:
        send.send(_Preview(value))

    try:
        value = fn(*args, **({"preview": sent} if preview else {}))
    except Exception as exc:             # reported by the parent, never fatal
        value = failed(f"{type(exc).__name__}: {exc}")
    try:
        send.send(value)
        for then_k, failed_k in zip(then, then_failed):
            try:
                second = then_k(value)
            except Exception as exc:
                second = failed_k(f"{type(exc).__name__}: {exc}")
            send.send(second)
    finally:
        os._exit(0)                      # no atexit handlers, no flush of inherited buffers
