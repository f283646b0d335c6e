"""Tables of result files."""

from __future__ import annotations

import json

import h5py
import yaml
from rich.table import Table

from .errors import InputError


def load_summary(path) -> dict:
    """Summary, literature and stats of one result file."""
    try:
        with h5py.File(path, "r") as h5:
            a = h5.attrs
            summary = json.loads(a["summary"])
            src = a["problem_yaml"]
            lit = (yaml.safe_load(src) or {}).get("literature") or []
            it = h5["iterations"][()]
    except (OSError, KeyError) as exc:
        raise InputError("", f"{path}: not a toc result file ({exc})") from None
    summary["literature"] = lit
    summary["nodes_max"] = int(it["nodes"][it["success"]].max()) if it["success"].any() else 0
    return summary


def result_table(paths) -> Table:
    t = Table(title="toc results", title_justify="left")
    for c in ("problem", "status", "tf", "tf_loop", "finish", "terminal miss", "reference", "ref. tf",
              "tf vs ref.", "BVP solves", "max nodes", "seconds"):
        t.add_column(c, justify="left" if c in ("problem", "status", "reference") else "right",
                     no_wrap=True)
    for p in paths:
        s = load_summary(p)
        tf = s.get("tf")
        tfl = s.get("tf_loop")
        lits = s["literature"]
        ref = lits[-1] if lits else None
        rel = f"{(tf - float(ref['tf'])) / float(ref['tf']):+.2e}" if (ref and tf) else "—"
        miss = s.get("terminal_miss")
        t.add_row(s["problem"], s["status"], f"{tf:.10f}" if tf else "—", f"{tfl:.6f}" if tfl else "—",
                  str(s.get("finish", "—"))[:30], f"{miss:.1e}" if miss is not None else "—",
                  ref["method"] if ref else "—", f"{float(ref['tf']):.6g}" if ref else "—", rel,
                  str(s["bvp_solves"]), str(s["nodes_max"]), f"{s['seconds']:.1f}")
    return t
