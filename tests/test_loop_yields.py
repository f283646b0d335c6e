"""The fast loop stops (yields) once the direct candidate is a verified extremal far below
its tf (toc_cli.solve.pipeline._direct_far_below, strategy entry "loop yielded")."""

from dataclasses import replace
from types import SimpleNamespace

import pytest

from toc_cli.background import Background
from toc_cli.model.problem import load_problem
from toc_cli.settings import DEFAULT, SolveOptions
from toc_cli.solve import pipeline
from toc_cli.solve.pipeline import _direct_far_below, solve_problem


class _Job:
    def __init__(self, cand, arrived=True):
        self.cand, self._arrived = cand, arrived

    def arrived(self, k):
        return self._arrived

    def follow_up(self, k):
        return self.cand


def _cand(tf, accepted=True, consistent=True):
    from toc_cli.candidates.evaluate import Candidate
    from toc_cli.check.necessary import NecessaryConditions

    nec = NecessaryConditions(checked=True, consistent=consistent)
    # Candidate.proven, on a stand-in that carries only what the rule reads
    return SimpleNamespace(tf=tf, accepted=accepted, necessary=nec,
                           proven=Candidate.proven.fget(SimpleNamespace(accepted=accepted, necessary=nec)))


def _acc(tf):
    return SimpleNamespace(solution=SimpleNamespace(tf=tf))


@pytest.mark.parametrize("job, loop_tf, sign, yields", [
    (_Job(_cand(3.0)), 4.0, False, True),                       # 33% above: yields
    (_Job(_cand(3.0)), 3.5, False, False),                      # 17% above: within the margin
    (_Job(_cand(3.0, consistent=False)), 4.0, False, False),    # not a verified extremal
    (_Job(_cand(3.0, accepted=False)), 4.0, False, False),
    (_Job(None), 4.0, False, False),                            # the child evaluated nothing
    (_Job(_cand(3.0), arrived=False), 4.0, False, False),       # not in yet: never waits
    (_Job(_cand(3.0)), 4.0, True, False),                       # sign(): the comparison needs the loop
    (None, 4.0, False, False),                                  # no direct job
])
def test_the_rule(job, loop_tf, sign, yields):
    problem = SimpleNamespace(uses_sign=sign)
    why = _direct_far_below(problem, job, _acc(loop_tf), DEFAULT)
    assert bool(why) == yields
    if yields:
        assert "33% above" in why and "yield_margin = 0.2" in why
    off = replace(DEFAULT, handoff=replace(DEFAULT.handoff, yield_margin=None))
    assert not _direct_far_below(problem, job, _acc(loop_tf), off)


def test_garrard_yields_to_the_direct_candidate(monkeypatch):
    """With the direct job's evaluation waited for (so that the yield does not depend on
    which core is faster), Garrard's F-8 loop stops at its first accepted solution: the
    answer is still the direct candidate's global one (tests/data/references.json), the
    loop's row says why it was not finished, and the loop takes fewer BVP solves."""
    import json
    from pathlib import Path

    ref = json.loads((Path(__file__).parent / "data" / "references.json").read_text())["f8_aircraft_garrard"]
    p = load_problem(Path(__file__).parents[1] / "problems" / "f8_aircraft_garrard.yaml")
    free = solve_problem(p, SolveOptions(tuning=replace(DEFAULT, handoff=replace(DEFAULT.handoff,
                                                                                  yield_margin=None))))

    def waiting(self, k):
        self.follow_up(k)
        return True
    monkeypatch.setattr(Background, "arrived", waiting)
    out = solve_problem(p, SolveOptions())
    assert out.status == "converged" and out.final.tf == pytest.approx(ref["global_tf"], rel=1e-11)
    assert out.loop.yielded and "yield_margin" in out.loop.yielded
    from toc_cli.io.summary import make_summary

    rows = {c["source"]: c for c in make_summary(out, None)["candidates"]}
    assert "not finished" in rows["loop"]["reason"] and rows["direct"]["accepted"]
    assert out.loop.bvp_solves < free.loop.bvp_solves
    assert free.final.tf == pytest.approx(out.final.tf, rel=1e-11)


def test_the_hand_off_stops_midway_through_a_finish(monkeypatch):
    """The rule is also tested before every integration of a hand-off's finish (Flow.poll):
    a candidate that comes in while the loop finishes one of its structures stops that
    finish at once.  Here the stand-in job's candidate 'arrives' as the first hand-off
    evaluation starts: the evaluation does not return, the loop yields at the solution it
    was finishing from, and the flow's poll is cleared."""
    from pathlib import Path

    from toc_cli.model.pmp import derive, linearize

    p = load_problem(Path(__file__).parents[1] / "problems" / "f8_aircraft_garrard.yaml")
    ws, lm, _ = pipeline.warm_start(p, linearize(p), DEFAULT.loop)
    system = derive(p, vplus={}, linear_model=lm)
    job = _Job(_cand(3.78), arrived=False)
    entered, returned, flows = [], [], []
    real = pipeline.evaluate

    def evaluate(problem, seed, policy, **kw):
        entered.append(seed)
        flows.append(kw["flow"])
        job._arrived = True                      # comes in as this finish starts
        out = real(problem, seed, policy, **kw)
        returned.append(out)
        return out
    monkeypatch.setattr(pipeline, "evaluate", evaluate)
    setup = pipeline._Setup(opts=SolveOptions(), events=None, vplus={}, job=job, compare=True)
    loop, handed = pipeline._run_loop(p, system, ws, setup, 1.0)
    assert handed is None and len(entered) == 1 and not returned
    assert "above the direct candidate's verified extremal" in loop.yielded
    assert flows[0].poll is None


@pytest.mark.parametrize("name, first", [("f8_aircraft_garrard", "direct"), ("double_spring_mass", "warm")])
def test_the_direct_child_starts_before_the_warm_start_unless_its_nlp_needs_it(monkeypatch, name, first):
    """Without sign() the direct NLP has no κ from the warm start: its child starts first
    and gets the warm start later (toc_cli.background.Later); with sign() it starts after.
    The answer is the same either way (tests/data/references.json)."""
    import json
    from pathlib import Path

    from toc_cli.background import Later, forks

    if not forks():
        pytest.skip("no fork here: the direct job runs synchronously, after the warm start")
    order = []
    real_ws, real_start = pipeline.warm_start, pipeline._start_direct

    def ws(*a, **k):
        order.append("warm")
        return real_ws(*a, **k)

    def start(problem, vplus, warm, opts):
        order.append("direct")
        assert isinstance(warm, Later) == (first == "direct")
        return real_start(problem, vplus, warm, opts)
    monkeypatch.setattr(pipeline, "warm_start", ws)
    monkeypatch.setattr(pipeline, "_start_direct", start)
    p = load_problem(Path(__file__).parents[1] / "problems" / f"{name}.yaml")
    out = solve_problem(p, SolveOptions())
    assert order[0] == first and sorted(order[:2]) == ["direct", "warm"]
    ref = json.loads((Path(__file__).parent / "data" / "references.json").read_text())[name]
    assert out.status == "converged" and out.final.tf == pytest.approx(ref.get("global_tf", ref.get("tf")), rel=1e-11)
