"""Typed results of a solve: statuses, the final answer, and everything one solve produced."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:                       # (types only: no import cycle at run time)
    from .loop import LoopResult
    from .necessary import NecessaryConditions
    from .pmp import PMPSystem
    from .problem import Problem
    from .smoothed import SmoothedComparison
    from .structure import BangBang
    from .verify import Replay
    from .warmstart import WarmStart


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


@dataclass
class Final:
    """The answer after the loop: an accepted candidate, or the loop's own control.

    Attributes
    ----------
    tf : float
    source : str
        ``finish``, ``loop``, ``multistart start K (...)``.
    finish : FinishStatus
    finish_reason : str
        Why the finish fell back ('' otherwise).
    bb : BangBang or None
        Arc values and switch times when the answer is a finished control.
    replay : Replay
        The answer's control replayed through the original dynamics.
    necessary : NecessaryConditions
    switch_times : dict
        {control: [switch times]} (approximate midpoint crossings for the loop's control).
    smoothed : SmoothedComparison or None
        The eq. 32 comparison (problems with sign()).
    starts : list of Start
        The multistart's starts (start 0, the loop's, is not among them).
    candidates : list of CandidateRow
        Every candidate answer that was evaluated (the loop's, the direct one, ...).
    singular, control : SingularAnswer and its u(t), or None
        An answer with singular arcs whose control varies (toc_cli.singular_finish);
        ``bb`` is then None.
    """

    tf: float
    source: str
    finish: FinishStatus
    finish_reason: str
    bb: BangBang | None
    replay: Replay
    necessary: NecessaryConditions
    switch_times: dict
    seconds: float = 0.0
    smoothed: SmoothedComparison | None = None
    starts: list = field(default_factory=list)
    candidates: list = field(default_factory=list)
    singular: object = None                  # a SingularAnswer (toc_cli.singular_finish), bb is None
    control: object = field(default=None, repr=False)   # its u(t) (callable)

    @property
    def verified(self) -> bool:
        return self.replay is not None and self.replay.verified()

    @property
    def proven(self) -> bool:
        """Verified by the replay and consistent with the necessary conditions (checked)."""
        return self.verified and self.necessary.checked and self.necessary.consistent


@dataclass(frozen=True)
class CandidateRow:
    """One evaluated candidate answer, as the summary and ``/candidates`` list it."""

    source: str
    tf: float
    verified: bool
    terminal_miss: float
    necessary: str
    accepted: bool
    reason: str
    seconds: float

    @classmethod
    def not_evaluated(cls, source: str, tf: float, seconds: float, reason: str) -> "CandidateRow":
        """A candidate whose structure was not finished (none read, or the answer's own)."""
        return cls(source=source, tf=float(tf), verified=False, terminal_miss=float("nan"),
                   necessary="not checked", accepted=False, reason=reason, seconds=float(seconds))

    @classmethod
    def of(cls, cand) -> "CandidateRow":
        miss = cand.replay.terminal_miss if cand.replay is not None else float("nan")
        return cls(source=cand.source, tf=float(cand.tf), verified=cand.verified, terminal_miss=float(miss),
                   necessary=cand.necessary.label, accepted=cand.accepted, reason=cand.reason,
                   seconds=float(cand.seconds))


@dataclass
class SolveOutcome:
    """Everything one ``toc solve`` produced."""

    problem: Problem
    system: PMPSystem
    warm: WarmStart
    linear_model: tuple[np.ndarray, np.ndarray]
    loop: LoopResult
    seconds: float
    warnings: list[str] = field(default_factory=list)
    final: Final | None = None
    status: Status = Status.FAILED
    message: str = ""
    warm_start_source: str = "linear model"
    _flow: object = field(default=None, repr=False)
    #: Called with each CandidateRow as it is evaluated (the live display), or None.
    notify: object = field(default=None, repr=False)

    def tell(self, row) -> None:
        """Pass an evaluated candidate's row to :attr:`notify`."""
        if self.notify is not None:
            self.notify(row)

    def compiled_flow(self):
        """The problem's :class:`~toc_cli.flow.Flow` (original dynamics), compiled once per
        solve and shared by every evaluation after the loop."""
        if self._flow is None:
            from .flow import Flow

            self._flow = Flow(self.problem)
        return self._flow

    @property
    def tf(self) -> float | None:
        return self.final.tf if self.final is not None else self.loop.tf
