"""Typed results of a solve: statuses, the final answer, and everything one solve produced."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..status import FinishStatus, Status

if TYPE_CHECKING:                       # (types only: no import cycle at run time)
    from ..loop.fig1 import LoopResult
    from ..check.necessary import NecessaryConditions
    from ..model.pmp import PMPSystem
    from ..model.problem import Problem
    from ..finish.smoothed import SmoothedComparison
    from ..model.structure import BangBang
    from ..check.replay import Replay
    from ..loop.warmstart import WarmStart


@dataclass(frozen=True)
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
        An answer with singular arcs whose control varies (toc_cli.finish.singular_finish);
        ``bb`` is then None.
    verified : bool
        The replay reaches the target within the solve's ``verify.terminal_tol``.
    proven : bool
        Verified, and consistent with the necessary conditions (checked).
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
    starts: tuple = ()
    candidates: tuple = ()
    singular: object = None                  # a SingularAnswer (toc_cli.finish.singular_finish), bb is None
    control: object = field(default=None, repr=False)   # its u(t) (callable)
    verified: bool = False
    proven: bool = False

    def control_at(self, t: float) -> np.ndarray:
        """The answer's control at time ``t`` (a finished control: bang-bang, or with
        singular arcs; the loop's control is sampled by the caller from the loop)."""
        if self.bb is not None:
            from ..model.flow import control_at

            return np.asarray(control_at(self.bb.values, self.bb.switches, t), float)
        return np.asarray(self.control(t), float)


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


@dataclass(frozen=True)
class SolveOutcome:
    """Everything one ``toc solve`` produced, built once at the end of the solve.

    ``others``: accepted candidates that ended at another extremal (toc_cli.solve.choose);
    the message names them too.
    """

    problem: Problem
    system: PMPSystem
    warm: WarmStart
    linear_model: tuple[np.ndarray, np.ndarray]
    loop: LoopResult
    seconds: float
    warnings: tuple[str, ...] = ()
    final: Final | None = None
    status: Status = Status.FAILED
    message: str = ""
    warm_start_source: str = "linear model"
    others: tuple = ()

    @property
    def tf(self) -> float | None:
        return self.final.tf if self.final is not None else self.loop.tf
