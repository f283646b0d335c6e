"""The JSON summary of one solve (``toc solve --json``, HDF5 attribute ``summary``)."""

from __future__ import annotations

from dataclasses import asdict


def make_summary(outcome, out, options=None) -> dict:
    """The ``--json`` object: the answer first, then the finish's details.

    ``options``: the SolveOptions of the solve (its strategy is reported).
    """
    loop = outcome.loop
    fin = outcome.final
    s = {
        "problem": outcome.problem.name,
        "status": str(outcome.status),
        "tf": fin.tf if fin else loop.tf,
        "tf_loop": loop.tf,
        "bvp_solves": loop.bvp_solves,
        "seconds": round(outcome.seconds, 3),
        "output": str(out),
        "message": outcome.message,
    }
    s["warm_start"] = outcome.warm_start_source
    if options is not None:
        s["strategy"] = options.strategy
    if fin is not None:
        s.update(_final(outcome, fin))
    return s


def _final(outcome, fin) -> dict:
    nec = fin.necessary
    s = {
        "tf_verified": fin.tf if fin.verified else None,
        "terminal_miss": fin.replay.terminal_miss,
        "replay_stopped": fin.replay.stopped,            # '' when the replay reached tf
        "switch_times": fin.switch_times,
        "finish": str(fin.finish),
        "finish_reason": fin.finish_reason,
        "hamiltonian_spread": nec.hamiltonian_spread if nec.checked else None,
        "necessary_conditions": nec.label,
    }
    if fin.smoothed is not None:
        s["smoothed_model"] = fin.smoothed.as_dict()
    if fin.constraints:
        s["constraints"] = [r.as_dict() for r in fin.constraints]
        s["max_violation"] = max(r.violation for r in fin.constraints)
    s["source"] = fin.source
    arcs = fin.answer.arcs                              # None: the loop's own control
    if arcs is not None:
        controls = outcome.problem.controls
        # a singular arc whose control varies has no value (NaN): null
        s["arc_values"] = {c: [None if x != x else float(x) for x in v] for c, v in zip(controls,
                                                                                        arcs.values)}
        s["arc_kinds"] = dict(zip(controls, fin.answer.arc_kinds(outcome.problem)))
        if getattr(arcs, "exact", None) is not None:        # finished in ball arithmetic
            s["switch_times_exact"] = {c: list(sw) for c, sw in zip(controls, arcs.exact[0])}
            s["tf_exact"] = arcs.exact[1]
        s["non_unique_controls"] = list(nec.non_unique or []) if nec.checked else []
        if nec.checked and nec.interior_gradient is not None:
            s["interior_gradient"] = nec.interior_gradient        # max |∂H/∂u| on interior arcs
            s["legendre_clebsch"] = nec.legendre_clebsch          # least ∂²H/∂u² there
        if nec.checked and nec.sigma_on_singular is not None:
            s["sigma_on_singular"] = dict(zip(controls, nec.sigma_on_singular))
            s["glc_on_singular"] = {c: (g if g == g else None) for c, g in zip(controls,
                                                                               nec.glc_on_singular or [])}
    if fin.candidates:
        s["candidates"] = [asdict(c) for c in fin.candidates]
    if fin.starts:
        s["multistart"] = {"starts": len(fin.starts) + 1,
                           "verified": sum(1 for st in fin.starts if st.ok) + int(fin.verified),
                           "best_tf_per_structure": _best_per_structure(fin.starts)}
    return s


def _best_per_structure(starts) -> dict:
    out: dict = {}
    for st in starts:
        if st.ok and (st.structure not in out or st.tf < out[st.structure]):
            out[st.structure] = st.tf
    return dict(sorted(out.items(), key=lambda kv: kv[1]))
