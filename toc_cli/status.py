"""What a solve and its finish ended with: the statuses every stage reports."""

from __future__ import annotations

from enum import Enum


class Status(str, Enum):
    """What a solve ended with (the JSON ``status`` and the exit code).

    ``converged`` is a promise: the answer's control replays to the target within
    ``verify.terminal_tol`` and meets the necessary conditions.  An answer that
    cannot be shown to do both is ``unverified`` (the result is written, exit 1).
    """

    CONVERGED = "converged"
    UNVERIFIED = "unverified"
    TIMEOUT = "timeout"
    FAILED = "failed"
    INTERRUPTED = "interrupted"

    @property
    def exit_code(self) -> int:
        return {Status.CONVERGED: 0, Status.INTERRUPTED: 130}.get(self, 1)

    def __str__(self) -> str:
        return self.value


class FinishStatus(str, Enum):
    """What the exact bang-bang finish did (the JSON ``finish``; the reason is separate)."""

    OK = "ok"                  # the answer is the finished bang-bang control
    OFF = "off"                # not run (--no-finish, or the loop did not converge)
    FALLBACK = "fallback"      # no candidate was accepted: the answer is the loop's own control

    def __str__(self) -> str:
        return self.value
