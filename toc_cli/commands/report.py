"""Tables of result files."""

from __future__ import annotations

import json
import re

import h5py
import numpy as np
import yaml
from rich.table import Table
from rich.text import Text

from ..errors import InputError
from ..io.h5meta import attr_text


def load_summary(path) -> dict:
    """Summary, literature and stats of one result file."""
    try:
        with h5py.File(path, "r") as h5:
            summary = json.loads(attr_text(h5, "summary"))
            src = attr_text(h5, "problem_yaml")
            lit = (yaml.safe_load(src) or {}).get("literature") or []
            it = h5["iterations"][()]
    except (OSError, KeyError) as exc:
        raise InputError("", f"{path}: not a toc result file ({exc})") from None
    summary["literature"] = lit
    summary.setdefault("output", str(path))
    summary["nodes_max"] = int(it["nodes"][it["success"]].max()) if it["success"].any() else 0
    return summary


def _kind(path) -> str:
    """``solve``, ``sweep``, or '' for a file that is not a toc result (never an h5py message)."""
    try:
        with h5py.File(path, "r") as h5:
            if attr_text(h5, "kind", None) == "sweep":
                return "sweep"
            return "solve" if "summary" in h5.attrs else ""
    except OSError:
        return ""


def result_table(paths) -> Table:
    """One row per result file; a sweep file gets a row of its own counts."""
    t = Table(title="toc results", title_justify="left")
    for c in ("file", "problem", "status", "tf", "tf_loop", "finish", "terminal miss", "reference", "ref. tf",
              "tf vs ref.", "BVP solves", "max nodes", "seconds"):
        # text columns wrap (a long file name or reference folds), numbers never do
        text = c in ("file", "problem", "status", "finish", "reference")
        t.add_column(c, justify="left" if text else "right", no_wrap=not text,
                     overflow="fold" if text else "ellipsis")
    for p in paths:
        kind = _kind(p)
        if kind == "sweep":
            t.add_row(*_sweep_row(p))
            continue
        if not kind:
            raise InputError("", f"{p}: not a toc result file")
        s = load_summary(p)
        tf = s.get("tf")
        tfl = s.get("tf_loop")
        lits = s["literature"]
        ref = lits[-1] if lits else None
        rel = f"{(tf - float(ref['tf'])) / float(ref['tf']):+.2e}" if (ref and tf) else "—"
        miss = s.get("terminal_miss")
        t.add_row(Text(str(p)), Text(s["problem"]), Text(s["status"]), f"{tf:.10f}" if tf else "—",
                  f"{tfl:.6f}" if tfl else "—", Text(str(s.get("finish", "—"))),
                  f"{miss:.1e}" if miss is not None else "—",
                  Text(str(ref["method"])) if ref else "—", str(ref["tf"]) if ref else "—", rel,
                  str(s["bvp_solves"]), str(s["nodes_max"]), f"{s['seconds']:.1f}")
    return t


def _sweep_row(path) -> list[str]:
    from .sweep import read_sweep

    s = read_sweep(path)
    vals, counts = np.unique(s["status"].astype(str), return_counts=True)
    status = "sweep: " + ", ".join(f"{k} {v}" for v, k in zip(vals, counts))
    tf = s["tf"][np.isfinite(s["tf"])]
    span = f"{tf.min():.6g} … {tf.max():.6g}" if tf.size else "—"
    return [Text(str(path)), Text(str(s["problem"])), Text(status), span, "—", "—", "—", "—", "—", "—",
            str(int(np.sum(s["bvp_solves"][s["bvp_solves"] > 0]))), "—", f"{s['wall_seconds']:.1f}"]


# --------------------------------------------------------------------------- toc compare


def solve_or_reuse(problem_path, results_dir, console=None) -> dict:
    """Summary of a problem's result file; solve it first when missing or stale.

    A result is reused when its stored ``problem_yaml`` equals the file's text
    and it was written by this toc version.
    """
    from pathlib import Path

    from .. import __version__
    from ..io.output import write_result
    from ..io.summary import make_summary
    from ..model.problem import load_problem
    from ..settings import SolveOptions
    from ..solve.pipeline import solve_problem

    p = load_problem(problem_path)
    out = Path(results_dir) / f"{p.name}.h5"
    if out.exists():
        try:
            with h5py.File(out, "r") as h5:
                same = (attr_text(h5, "problem_yaml", None) == p.source_text
                        and attr_text(h5, "toc_version", None) == __version__ and "summary" in h5.attrs)
        except OSError:
            same = False
        if same:
            s = load_summary(out)
            s["reused"] = True
            s["expected_entry"] = p.expected
            return s
    if console is not None:
        console.print(f"solving {problem_path} ...")
    opts = SolveOptions()
    outcome = solve_problem(p, opts)
    summary = make_summary(outcome, out, opts)
    write_result(out, outcome, summary, opts)
    s = load_summary(out)
    s["reused"] = False
    s["expected_entry"] = p.expected
    return s


def compare_records(paths, summaries: list[dict]) -> list[dict]:
    """Batch-style records of the compared problems (status, message, expected-value check),
    for :func:`toc_cli.batch.junit_xml` and the exit code of ``toc compare``."""
    from .batch import check_expected

    records = []
    for path, s in zip(paths, summaries):
        rec = {"name": s["problem"], "path": str(path), "status": s.get("status", "error"),
               "message": s.get("message", ""), "summary": s, "reused": s.get("reused", False),
               "seconds": 0.0 if s.get("reused") else float(s.get("seconds") or 0.0)}
        check_expected(rec, s.get("expected_entry"))
        records.append(rec)
    return records


def _arc_remarks(s: dict) -> str:
    """`` (singular arc: u; u1 non-unique)`` for the answer's row, or ''."""
    notes = [f"singular arc: {c}" for c, kinds in (s.get("arc_kinds") or {}).items() if "singular" in kinds]
    notes += [f"{c} non-unique" for c in s.get("non_unique_controls") or []]
    return f" ({'; '.join(notes)})" if notes else ""


def compare_rows(summaries: list[dict]) -> list[dict]:
    """One row per method: the literature entries, then toc's loop, its answer, and every
    other candidate (the direct one, ...)."""
    rows = []
    for s in summaries:
        ref = s.get("tf_verified") or s.get("tf")
        for e in s["literature"]:
            tf = float(e["tf"])
            rows.append({"problem": s["problem"], "method": e["method"], "source": e.get("source", ""),
                         "tf": tf, "rel_diff": (tf - ref) / ref if ref else None,
                         "terminal_miss": None, "bvp_solves": None, "seconds": None})
        soft = re.search(r"loop on κ·([0-9.]+)", s.get("message", ""))
        loop_label = "toc: Fig. 1 loop (tf_loop" + (f", on eq. 32's κ·{soft.group(1)})" if soft else ")")
        rows.append({"problem": s["problem"], "method": loop_label, "source": s["output"],
                     "tf": s.get("tf_loop"), "rel_diff": ((s["tf_loop"] - ref) / ref) if (ref and s.get("tf_loop")) else None,
                     "terminal_miss": None, "bvp_solves": s.get("bvp_solves"), "seconds": s.get("seconds")})
        if s.get("finish") == "ok" or s.get("source", "loop") != "loop":
            rows.append({"problem": s["problem"],
                         "method": f"toc: {s.get('source', 'finish')}{_arc_remarks(s)}",
                         "source": s["output"],
                         "tf": s.get("tf"), "rel_diff": 0.0 if s.get("tf_verified") else None,
                         "terminal_miss": s.get("terminal_miss"), "bvp_solves": s.get("bvp_solves"),
                         "seconds": s.get("seconds")})
        for c in s.get("candidates", []):
            if c["source"] in ("loop", s.get("source")) and c["accepted"] and c["tf"] == s.get("tf"):
                continue                                  # the answer's own row is above
            verdict = "accepted" if c["accepted"] else f"not accepted: {c['reason']}"
            rows.append({"problem": s["problem"], "method": f"toc candidate: {c['source']} ({verdict})",
                         "source": s["output"], "tf": c["tf"],
                         "rel_diff": ((c["tf"] - ref) / ref if (ref and c["tf"] is not None and c["tf"] == c["tf"])
                                      else None),                 # a row not evaluated may have no tf
                         "terminal_miss": c["terminal_miss"] if c["verified"] else None, "bvp_solves": None,
                         "seconds": c["seconds"]})
        sm = s.get("smoothed_model")
        if sm and sm.get("tf"):
            rows.append({"problem": s["problem"], "method": "toc: finish on the eq. 32 smoothed model",
                         "source": s["output"], "tf": sm["tf"], "rel_diff": (sm["tf"] - ref) / ref if ref else None,
                         "terminal_miss": sm.get("terminal_miss"), "bvp_solves": None, "seconds": None})
    return rows


def compare_table(rows: list[dict]) -> Table:
    t = Table(title="toc compare: literature and toc (rel. diff against toc's verified tf)",
              title_justify="left")
    for c in ("problem", "method", "tf", "rel. diff", "terminal miss", "BVP solves", "seconds"):
        # the method wraps in its column (a candidate's reason can be long); numbers never do
        t.add_column(c, justify="left" if c in ("problem", "method") else "right", no_wrap=c != "method",
                     overflow="fold" if c == "method" else "ellipsis", min_width=24 if c == "method" else None)
    last = None
    for r in rows:
        def f(v, fmt):
            return format(v, fmt) if isinstance(v, (int, float)) else "—"
        t.add_row(Text(r["problem"] if r["problem"] != last else ""), Text(r["method"]), f(r["tf"], ".10g"),

                  f(r["rel_diff"], "+.2e"), f(r["terminal_miss"], ".1e"), f(r["bvp_solves"], "d"),
                  f(r["seconds"], ".1f"))
        last = r["problem"]
    return t


def compare_markdown(rows: list[dict]) -> str:
    """The report file: no wall times (they change from run to run; the console table has
    them), so that rerunning ``make run`` on the same code leaves the file as it is."""
    lines = ["# toc compare", "", "rel. diff is against toc's replay-verified tf of the same problem.", "",
             "| problem | method | tf | rel. diff | terminal miss | BVP solves |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        def f(v, fmt):
            return format(v, fmt) if isinstance(v, (int, float)) else "—"
        lines.append(f"| {r['problem']} | {_md_cell(r['method'])} | {f(r['tf'], '.10g')} | {f(r['rel_diff'], '+.2e')} | "
                     f"{f(r['terminal_miss'], '.1e')} | {f(r['bvp_solves'], 'd')} |")
    return "\n".join(lines) + "\n"


def _md_cell(text: str) -> str:
    """Text for one cell of a markdown table, whole: ``|`` escaped, line breaks as spaces."""
    return " ".join(str(text).split()).replace("|", "\\|")


def compare_json_rows(rows: list[dict]) -> list[dict]:

    """The rows of compare.json: without wall times (see :func:`compare_markdown`), the
    terminal miss to two digits (its last digits depend on the machine's arithmetic)."""
    out = []
    for r in rows:
        r = {k: v for k, v in r.items() if k != "seconds"}
        if isinstance(r.get("terminal_miss"), float):
            r["terminal_miss"] = float(f"{r['terminal_miss']:.1e}")
        out.append(r)
    return out
