"""Library of known answers (in the manner of OptimalControl.jl's problem collection).

Each :class:`Case` is a problem with its known minimum time, the switching
structure of the optimal control, optionally the switch times, where the
numbers come from, and the tolerance with its reason.  No expected tf is typed
in here: closed forms are computed by the functions of ``analytic.py`` (each
checked against independent shooting in ``test_analytic.py``), and the seed
problems' numbers are read from ``tests/data/references.json``.

``tests/test_cases.py`` solves every case with every strategy.  Every full
solve is ``slow`` (``make test-fast`` skips it) except a few quick smoke solves
(well under 2 s each); ``slow`` lists, per case, the strategies whose run is
marked.  Measured on 2 shared cores (in-process, fast / paper strategy):
closed forms 0.1-0.2 s / 0.2-1.0 s; harmonic oscillator 0.2 s / 1.0 s; robot
arm 1.4 s / 3.5 s; double spring-mass 1.9 s / 22 s; F-8 0.7-0.8 s / 1.6-1.9 s.
"""

from __future__ import annotations

import functools
import json
import re
from dataclasses import dataclass, replace
from pathlib import Path

from analytic import (brachistochrone_time, double_integrator_optimum, dubins_length, friction_optimum,
                      harmonic_oscillator_optimum, two_axis_optimum)

from toc_cli.model.problem import build_problem, load_problem
from toc_cli.solve.pipeline import solve_problem

TESTS = Path(__file__).resolve().parent
PROBLEMS = TESTS.parent / "problems"
REFERENCES = json.loads((TESTS / "data" / "references.json").read_text())
STRATEGIES = ("fast", "paper")

#: Tolerances, with their reasons (shared by the cases that use them).
CLOSED_FORM_RTOL = 1e-9
CLOSED_FORM_WHY = ("exact closed form; the finish solves the KKT system to ~1e-12 and the replay integrates "
                   "at rtol 1e-11, so 1e-9 leaves room only for the integrator")
SHOOTING_RTOL = 1e-8
SHOOTING_WHY = ("reference from independent switching-time shooting at rtol = atol = 1e-12; toc agreed to "
                "~1e-13 when it was recorded; 1e-8 is the replay's verification level")
TOC_REF_WHY = ("reference is toc's own PMP-consistent finish (references.json says so): 1e-8 guards against "
               "regressions, it is not an independent check")
SWITCH_ATOL = 1e-8
SWITCH_WHY = "switch times of a finish converged to ~1e-12; 1e-8 is the level of the replay's check"


@dataclass(frozen=True)
class Arcs:
    """Structure of one control: the value of its first arc (None: an interior arc, whose
    control varies) and its number of switches."""

    control: str
    first: float | None
    switches: int


@dataclass(frozen=True)
class Case:
    """One problem with a known answer.

    ``problem`` is a dict for :func:`toc_cli.problem.build_problem`, or ``path``
    (relative to ``problems/``) with ``--set``-style ``overrides``.
    ``switch_times``: per control, the expected times (controls left out are not
    checked).  ``slow``: the strategies whose run of this case is marked slow
    (all but a few smoke solves; always those above about 2 s).  ``xfail``: per
    strategy, why toc gets this case wrong (with the measured numbers).
    ``alternatives``: other structures with the same tf (mirror images of a symmetric
    problem), any of which is a right answer.  ``free_controls``: non-unique controls.  ``strategies``: those whose answer this is (the paper's loop alone ends on a
    local extremal where the fast strategy's direct candidate finds the global one).
    """

    name: str
    tf: float
    structure: tuple[Arcs, ...]
    source: str
    rtol: float
    rtol_reason: str
    problem: dict | None = None
    path: str | None = None
    overrides: tuple[str, ...] = ()
    switch_times: tuple[tuple[str, tuple[float, ...]], ...] = ()
    switch_atol: float = SWITCH_ATOL
    switch_reason: str = SWITCH_WHY
    slow: tuple[str, ...] = STRATEGIES
    xfail: tuple[tuple[str, str], ...] = ()
    strategies: tuple[str, ...] = STRATEGIES
    alternatives: tuple[tuple[Arcs, ...], ...] = ()
    #: Controls that do not set tf (non-unique): any feasible structure of theirs is right,
    #: and the summary must name them in ``non_unique_controls``.
    free_controls: tuple[str, ...] = ()

    def __post_init__(self):
        if (self.problem is None) == (self.path is None):
            raise ValueError(f"{self.name}: give exactly one of problem and path")
        if self.overrides and self.path is None:
            raise ValueError(f"{self.name}: overrides need a path")
        if not set(self.slow) | set(self.strategies) <= set(STRATEGIES) or \
                not {s for s, _ in self.xfail} <= set(STRATEGIES):
            raise ValueError(f"{self.name}: unknown strategy")
        if not self.rtol_reason or not self.source:
            raise ValueError(f"{self.name}: a tolerance needs its reason and a number its source")

    def load(self):
        """The toc Problem of this case."""
        if self.problem is not None:
            return build_problem(self.problem)
        return load_problem(PROBLEMS / self.path, list(self.overrides))


def _structure(values: dict) -> tuple[Arcs, ...]:
    return tuple(Arcs(c, float(first), int(n)) for c, (first, n) in values.items())


def _times(**per_control) -> tuple[tuple[str, tuple[float, ...]], ...]:
    return tuple((c, tuple(float(t) for t in ts)) for c, ts in per_control.items())


# --------------------------------------------------------------------------- problems

def double_integrator_problem(x0, v0, lo=-1.0, hi=1.0, tf0=5.0):
    """x'' = u, u in [lo, hi], from (x0, v0) to rest at 0 (as tests/data/double_integrator.yaml)."""
    return {"name": "double_integrator", "states": ["x", "v"], "controls": ["u"],
            "dynamics": {"x": "v", "v": "u"}, "bounds": {"u": [lo, hi]},
            "initial": {"x": x0, "v": v0}, "final": {"x": 0, "v": 0}, "solver": {"tf0": tf0}}


#: The 1-DOF Coulomb problem: x'' = u − μ·sign(v), |u| <= 1, from (1, 0.5) to rest at 0.
MU = 0.3
FRICTION_X0 = (1.0, 0.5)


def friction_dict(x0=FRICTION_X0[0], v0=FRICTION_X0[1], mu=MU, **solver):
    return {"name": "friction", "states": ["x", "v"], "controls": ["u"],
            "dynamics": {"x": "v", "v": f"u - {mu}*sign(v)"}, "bounds": {"u": [-1, 1]},
            "initial": {"x": x0, "v": v0}, "final": {"x": 0, "v": 0},
            "solver": {"tf0": 6, **solver}}


def friction_problem(**solver):
    """The 1-DOF Coulomb problem as a toc Problem (``solver`` entries override)."""
    return build_problem(friction_dict(**solver))


# --------------------------------------------------------------------------- cases

def _di_case(x0, v0, lo=-1.0, hi=1.0, slow=STRATEGIES):
    tf, sw, first = double_integrator_optimum(x0, v0, lo, hi)
    tf, first = float(tf), float(first)
    tag = "" if (lo, hi) == (-1.0, 1.0) else f"_u{lo:g}_{hi:g}"
    return Case(name=f"double_integrator{tag}_x{x0:g}_v{v0:g}", problem=double_integrator_problem(x0, v0, lo, hi),
                tf=tf, structure=_structure({"u": (first, len(sw))}), switch_times=_times(u=sw),
                source=f"analytic.double_integrator_optimum({x0:g}, {v0:g}, {lo:g}, {hi:g})",
                rtol=CLOSED_FORM_RTOL, rtol_reason=CLOSED_FORM_WHY, slow=slow)


def _oscillator_case(overrides=(), slow=STRATEGIES):
    x0 = tuple(float(v) for v in load_problem(PROBLEMS / "harmonic_oscillator.yaml", list(overrides)).initial)
    tf, sw, first = harmonic_oscillator_optimum(x0)
    tf, first = float(tf), float(first)
    tag = "" if not overrides else "_" + "_".join(o.split(".")[-1].replace("=", "") for o in overrides)
    return Case(name=f"harmonic_oscillator{tag}", path="harmonic_oscillator.yaml", overrides=tuple(overrides),
                tf=tf, structure=_structure({"u": (first, len(sw))}), switch_times=_times(u=sw),
                source=f"analytic.harmonic_oscillator_optimum({x0})",
                rtol=CLOSED_FORM_RTOL, rtol_reason=CLOSED_FORM_WHY, slow=slow)


def _friction_case(slow=STRATEGIES):
    tf, ts = map(float, friction_optimum(*FRICTION_X0, mu=MU))
    return Case(name="coulomb_friction_1dof", problem=friction_dict(), tf=tf,
                structure=_structure({"u": (-1.0, 1)}), switch_times=_times(u=[ts]),
                source=f"analytic.friction_optimum({FRICTION_X0[0]:g}, {FRICTION_X0[1]:g}, mu={MU:g})",
                rtol=CLOSED_FORM_RTOL, rtol_reason=CLOSED_FORM_WHY, slow=slow)


def reference_structure(name, key="structure"):
    """Per control (first bound value, switches) from references.json's ``key`` string,
    e.g. "u1 -+-, u2 +-" or "+-+-+- (five switches)" for a single control."""
    p = load_problem(PROBLEMS / f"{name}.yaml")
    text = REFERENCES[name][key].split("(")[0]
    out = {}
    for part in text.split(","):
        m = re.fullmatch(r"\s*(?:(\w+)\s+)?([+-]+)\s*", part)
        if m is None:
            raise ValueError(f"references.json[{name}].structure: cannot read {part!r}")
        control = m.group(1) or (p.controls[0] if len(p.controls) == 1 else None)
        if control not in p.controls:
            raise ValueError(f"references.json[{name}].structure: {part!r} names no control")
        lo, hi = p.bounds[p.controls.index(control)]
        signs = m.group(2)
        if any(a == b for a, b in zip(signs, signs[1:])):
            raise ValueError(f"references.json[{name}].structure: {signs} repeats a sign")
        out[control] = (hi if signs[0] == "+" else lo, len(signs) - 1)
    if set(out) != set(p.controls):
        raise ValueError(f"references.json[{name}].structure: not every control")
    return out


def _seed_case(name, rtol_reason=SHOOTING_WHY, switch_times=()):
    ref = REFERENCES[name]
    return Case(name=name, path=f"{name}.yaml", tf=ref["tf"], structure=_structure(reference_structure(name)),
                switch_times=switch_times, source=f"tests/data/references.json[{name}]: {ref['source']}",
                rtol=SHOOTING_RTOL, rtol_reason=rtol_reason)


def _global_case(name):
    """The global optimum (``global_tf``, ``global_structure``; independent shooting) that the
    fast strategy's direct candidate finds; the paper's loop alone ends on ``tf``."""
    ref = REFERENCES[name]
    return Case(name=f"{name}_global", path=f"{name}.yaml", tf=ref["global_tf"],
                structure=_structure(reference_structure(name, "global_structure")),
                source=f"tests/data/references.json[{name}].global_tf: independent shooting",
                rtol=SHOOTING_RTOL, rtol_reason=SHOOTING_WHY, strategies=("fast",))


DEGENERATE_WHY = ("the target q3 = 1 on |q| = 1 is a degenerate terminal condition (q3 − 1 ≈ −q4²/2: its "
                  "gradient vanishes there), so meeting it to 1e-12 leaves tf off by ~1e-6; toc measured "
                  "3.2e-7 relative to the independent reference")


def _direct_case(name, rtol=SHOOTING_RTOL, rtol_reason=SHOOTING_WHY):
    """A user-style problem whose answer comes from the direct candidate (fast strategy);
    the paper's loop alone ends on a worse extremal or finds none."""
    return replace(_seed_case(name, rtol_reason=rtol_reason), rtol=rtol, strategies=("fast",))


def _slew_case():
    """The slew is symmetric under the reflections q1 → −q1 and q2 → −q2 (with u1 → −u1,
    u2 → −u2): its four mirror images are all optimal."""
    case = _direct_case("spacecraft_slew", rtol=1e-6, rtol_reason=DEGENERATE_WHY)
    a1, a2, a3 = case.structure

    def flip(a):
        return Arcs(a.control, -a.first, a.switches)
    alternatives = ((flip(a1), a2, a3), (a1, flip(a2), a3), (flip(a1), flip(a2), a3))
    return replace(case, alternatives=alternatives, switch_times=())


DUBINS_WHY = ("closed-form Dubins length; the finish solves the junction times of the constant singular "
              "arc u = 0 like switch times, to ~1e-13")


def _dubins_case(name, first):
    """A Dubins car file of problems/: its closed-form length (word and first turn from it)."""
    p = load_problem(PROBLEMS / f"{name}.yaml")
    length, word, _ = dubins_length(p.initial, p.final)
    return Case(name=name, path=f"{name}.yaml", tf=length, structure=(Arcs("u", first, len(word) - 1),),
                source=f"tests/analytic.py dubins_length: {word}", rtol=CLOSED_FORM_RTOL, rtol_reason=DUBINS_WHY,
                strategies=("fast",))


def _two_axis_case():
    tf, axis = two_axis_optimum()
    assert axis == 1                                         # the y axis (u2) sets tf; u1 is non-unique
    return Case(name="two_axis", path="two_axis.yaml", tf=tf, structure=(Arcs("u2", 1.0, 1),),
                source="tests/analytic.py two_axis_optimum (closed form per axis)", rtol=CLOSED_FORM_RTOL,
                rtol_reason=CLOSED_FORM_WHY, free_controls=("u1",))


INTERIOR_WHY = ("closed form or independent shooting at rtol 1e-13; the interior-arc shooting converges its "
                "residual to 1e-10 and the replay integrates at rtol 1e-11: 1e-9 leaves room for both")


def _interior_case(name, control, tf, source):
    """A problems/ file whose control is interior on the whole of [0, tf] (toc_cli.model.interior):
    the paper's loop has no answer (its control law uses the linear model's B), so fast only."""
    return Case(name=name, path=f"{name}.yaml", tf=tf, structure=(Arcs(control, None, 0),), source=source,
                rtol=CLOSED_FORM_RTOL, rtol_reason=INTERIOR_WHY, strategies=("fast",))


def _constrained_case(name, tf, structure, source, alternatives=()):
    """A problems/ file with path or terminal constraints: the direct candidate and the
    junction-time finish only (the loop does not run on them), so fast only."""
    return Case(name=name, path=f"{name}.yaml", tf=tf, structure=structure, source=source,
                rtol=CLOSED_FORM_RTOL, rtol_reason=CLOSED_FORM_WHY, strategies=("fast",),
                alternatives=alternatives)


def _robot_arm():
    tf = REFERENCES["robot_arm"]["tf"]
    # references.json: the independent shooting found u1's switches at tf/4 and 3tf/4
    return _seed_case("robot_arm", switch_times=_times(u1=[tf / 4, 3 * tf / 4]))


CASES: tuple[Case, ...] = (
    # closed forms: x'' = u, |u| <= 1 (the starts of the former test_finish.py copy and test_cli's x0 = 2)
    _di_case(1.0, 0.0),
    _di_case(2.0, 1.0),
    _di_case(-1.5, 0.5),
    _di_case(0.5, -2.0),
    _di_case(2.0, 0.0),
    # asymmetric bounds u in [-2, 1]: the two arcs have different accelerations
    _di_case(1.0, 0.0, -2.0, 1.0),
    _di_case(-1.0, 0.0, -2.0, 1.0, slow=("paper",)),         # smoke solve (0.1 s)
    _di_case(2.0, 1.0, -2.0, 1.0),
    _di_case(0.5, -2.0, -2.0, 1.0),
    # harmonic oscillator (paper §4.1) and the start of test_cli's --set initial.x1=-4
    _oscillator_case(),
    _oscillator_case(overrides=("initial.x1=-4",)),
    # 1-DOF Coulomb friction, true sign()
    _friction_case(slow=("paper",)),                          # smoke solve of sign() (0.2 s)
    # the seed problems
    _robot_arm(),
    _seed_case("double_spring_mass"),
    # the F-8: the paper's loop ends on the five-switch local optimum, the default
    # (fast) strategy's direct candidate finds the three-switch global one
    replace(_seed_case("f8_aircraft", rtol_reason=TOC_REF_WHY), strategies=("paper",)),
    replace(_seed_case("f8_aircraft_garrard", rtol_reason=TOC_REF_WHY), strategies=("paper",)),
    _global_case("f8_aircraft"),
    _global_case("f8_aircraft_garrard"),
    # problems beyond the paper (issue 10): the loop alone ends at 5.32 on the arm and
    # finds no solution on the slew; the direct candidate's structure finishes at the optimum
    _direct_case("two_link_arm"),
    _slew_case(),
    # singular arcs and non-unique controls (issue 12): the Dubins car's straight segment is
    # a singular arc u = 0 (the paper's loop alone finds no solution: its linear model is
    # not controllable); two decoupled axes of which the slower sets tf
    _dubins_case("dubins_car", 1.0),
    _dubins_case("dubins_car_ccc", -1.0),
    _two_axis_case(),
    # interior arcs: steering angles whose minimizer of H lies inside the bounds
    _interior_case("brachistochrone", "theta", brachistochrone_time()[0],
                   "tests/analytic.py brachistochrone_time (the cycloid)"),
    _interior_case("zermelo", "theta", REFERENCES["zermelo"]["tf"], REFERENCES["zermelo"]["source"]),
    _interior_case("particle_steering", "u", REFERENCES["particle_steering"]["tf"],
                   REFERENCES["particle_steering"]["source"]),
    # path and terminal constraints (toc_cli.solve.constrained): boundary arcs, a touch point,
    # a terminal inequality
    _constrained_case("double_integrator_speed_limit", 2.5, (Arcs("u", 1.0, 2),),
                      "closed form: accelerate to v = 0.5, cruise, brake (tf = D/V + V/A)"),
    _constrained_case("jerk_limited_move", 6.5, (Arcs("j", 2.0, 6),),
                      "closed form: the seven-segment profile, tf = D/V + V/A + A/J"),
    _constrained_case("keep_out", 4.0, (Arcs("ux", 1.0, 1), Arcs("uy", 1.0, 2)),
                      "closed form: the x axis alone needs 4, and uy = +1, -1, +1 (switches 1, 3) "
                      "reaches (0, 1) at t = 2 on the disk and stays outside it",
                      alternatives=((Arcs("ux", 1.0, 1), Arcs("uy", -1.0, 2)),)),
    _constrained_case("mountain_car", REFERENCES["mountain_car"]["tf"], (Arcs("u", 1.0, 2),),
                      REFERENCES["mountain_car"]["source"]),
    # a thrust-norm bound, solved in polar form: the magnitude bang, the angle interior
    replace(_interior_case("thrust_norm", "ux_uy_angle", 2 * 2 ** 0.25, "closed form: thrust along the diagonal, "
                           "then against it (tf = 2 sqrt(sqrt(2)))"),
            structure=(Arcs("ux_uy_norm", 1.0, 0), Arcs("ux_uy_angle", None, 0))),
    # interior arcs with terminal constraints (p(tf) = Σ ν ∇ψ): the inequality r >= 1.5237 is active
    replace(_interior_case("orbit_raising_circular", "phi", REFERENCES["orbit_raising"]["tf"],
                           REFERENCES["orbit_raising"]["source"] + " (to r = 1.5237: the inequality is active)")),
    # time-varying dynamics: t in the mass (the clock state of toc_cli.model.problem)
    _interior_case("orbit_raising", "phi", REFERENCES["orbit_raising"]["tf"], REFERENCES["orbit_raising"]["source"]),
)

BY_NAME = {c.name: c for c in CASES}
assert len(BY_NAME) == len(CASES), "case names must be unique"

# the defaults of analytic.friction_optimum() are the problem of friction_problem()
assert friction_optimum() == friction_optimum(*FRICTION_X0, mu=MU)


@functools.cache
def _solve(name, strategy):
    return solve_problem(BY_NAME[name].load(), strategy=strategy)


def solved(case: Case, strategy: str):
    """``solve_problem(case.load(), strategy=strategy)``, once per session (test_seeds.py
    reads the loop of the same paper-strategy solves that test_cases.py checks)."""
    return _solve(case.name, strategy)
