"""Typed results of a solve: statuses, the final answer, and everything one solve produced."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from ..model.flow import controls_on
from ..status import FinishStatus, Status

if TYPE_CHECKING:                       # (types only: no import cycle at run time)
    from ..check.necessary import NecessaryConditions
    from ..check.replay import Replay
    from ..finish.smoothed import SmoothedComparison
    from ..loop.fig1 import LoopResult
    from ..loop.warmstart import WarmStart
    from ..model.pmp import PMPSystem
    from ..model.problem import Problem
    from ..model.structure import BangBang


# ---- the answer's control, by kind ------------------------------------------------------------


@dataclass(frozen=True)
class BangBangAnswer:
    """A finished bang-bang control (arcs at the bounds, or at constant singular values)."""

    structure: BangBang
    kind = "bang-bang"

    @property
    def arcs(self) -> BangBang:
        return self.structure

    @property
    def bang_bang(self) -> BangBang:
        """The structure a neighbour can be seeded with (sweep) and ``/bang_bang`` stores."""
        return self.structure

    breaks = None                 # the replay grid has the switch times; /bang_bang stores them

    def controls(self, t: np.ndarray) -> np.ndarray:
        """u at the times ``t``, shape (m, N); right-continuous at a switch."""
        return controls_on(self.structure.values, self.structure.switches, t)

    def arc_kinds(self, problem: Problem) -> list[list[str]]:
        """Per control, ``lower``, ``upper`` or ``singular`` for each arc."""
        return self.structure.kinds(problem)


@dataclass(frozen=True)
class SingularArcsAnswer:
    """A control with singular arcs whose value varies along the arc
    (toc_cli.finish.singular_finish): ``law`` gives u(t) from the shooting's costate."""

    singular: Any
    law: Callable = field(repr=False)
    kind = "singular arcs"

    @property
    def arcs(self) -> BangBang:
        return self.singular.structure          # NaN as the value of a varying singular arc

    bang_bang = None

    @property
    def breaks(self) -> np.ndarray:
        """The junction times, where the control may jump or kink (``toc verify`` interpolates
        between): the switches, touch points, and boundary arcs' ends and changes of root."""
        return np.array(self.singular.junctions(), float)

    def controls(self, t: np.ndarray) -> np.ndarray:
        """u at the times ``t``; an angle control unwrapped (its crossing of ±π is no jump
        of the motion, and a stored control is interpolated between the junctions)."""
        u = np.array([self.law(tk) for tk in t]).T
        for i in self.singular.angles:
            u[i] = np.unwrap(u[i])
        return u

    def arc_kinds(self, problem: Problem) -> list[list[str]]:
        """Per control, ``lower``, ``upper``, ``singular`` or ``interior`` for each arc."""
        kinds = self.arcs.kinds(problem)
        for i in self.singular.interior:
            kinds[i] = ["interior" if k == "singular" else k for k in kinds[i]]
        return kinds


@dataclass(frozen=True)
class LoopAnswer:
    """The Fig. 1 loop's own saturated control (eq. 19) at its last accepted tf."""

    system: Any = field(repr=False)
    solution: Any = field(repr=False)
    kind = "loop"
    arcs = None
    bang_bang = None
    breaks = None

    def arc_kinds(self, problem: Problem):
        return None

    def controls(self, t: np.ndarray) -> np.ndarray:
        b = self.solution
        return self.system.control(b.sol(np.asarray(t) / b.tf), b.R)[0]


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
    answer : BangBangAnswer, SingularArcsAnswer or LoopAnswer
        The control itself, by kind: ``controls(t)``, ``arcs`` (arc values and switch
        times; None for the loop's control), ``breaks``, ``bang_bang``.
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
    verified : bool
        The replay reaches the target within the solve's ``verify.terminal_tol``.
    proven : bool
        Verified, and consistent with the necessary conditions (checked).
    """

    tf: float
    source: str
    finish: FinishStatus
    finish_reason: str
    answer: BangBangAnswer | SingularArcsAnswer | LoopAnswer
    replay: Replay
    necessary: NecessaryConditions
    switch_times: dict
    seconds: float = 0.0
    smoothed: SmoothedComparison | None = None
    starts: tuple = ()
    candidates: tuple = ()
    verified: bool = False
    proven: bool = False
    constraints: tuple = ()          # ConstraintReport per constraint link (toc_cli.check.constraints)

    @property
    def bb(self) -> BangBang | None:
        """The bang-bang structure (None for the other kinds of answer)."""
        return self.answer.bang_bang

    @property
    def singular(self):
        """The singular-arc shooting's answer (None for the other kinds)."""
        return getattr(self.answer, "singular", None)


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
