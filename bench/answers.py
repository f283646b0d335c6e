"""Regression check of answers: tf and BVP solves of the seed problems, both strategies.

``python bench/answers.py --save FILE`` records them; ``--check FILE`` solves again and
reports every tf that moved by more than 1e-12 (relative) and every changed BVP count.
``--all`` adds every problem file of ``problems/`` and ``tests/data/`` (default strategy).
Runs ``toc solve --json`` (the public interface), so it works across refactors.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SEEDS = ["harmonic_oscillator", "robot_arm", "double_spring_mass", "f8_aircraft", "f8_aircraft_garrard"]
STRATEGIES = ["fast", "paper"]


def solve(path: Path, strategy: str) -> dict:
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "toc_cli.commands.cli", "solve", str(path),
               "-o", str(Path(d) / "r.h5"), "--json", "--strategy", strategy]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    lines = proc.stdout.strip().splitlines()
    if not lines:
        return {"tf": None, "bvp_solves": None, "status": f"exit {proc.returncode}", "source": None, "seconds": 0.0}
    s = json.loads(lines[-1])
    return {"tf": s.get("tf"), "bvp_solves": s.get("bvp_solves"), "status": s["status"],
            "source": s.get("source"), "seconds": s.get("seconds", 0.0)}


def runs(everything: bool) -> dict:
    got = {f"{n}/{s}": solve(ROOT / "problems" / f"{n}.yaml", s) for n in SEEDS for s in STRATEGIES}
    if everything:
        for f in sorted((ROOT / "problems").glob("*.yaml")) + sorted((ROOT / "tests" / "data").glob("*.yaml")):
            if f.stem == "stiff":          # the time limit's test case: it refines for minutes without one
                continue
            got[f"{f.parent.name}/{f.stem}"] = solve(f, "fast")
    return got


def same(g: dict, r: dict) -> tuple[bool, float]:
    if r["tf"] is None or g["tf"] is None:
        return g["tf"] == r["tf"] and g["status"] == r["status"], 0.0
    rel = abs(g["tf"] - r["tf"]) / r["tf"]
    return rel <= 1e-12 and g["bvp_solves"] == r["bvp_solves"] and g["status"] == r["status"], rel


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--save")
    ap.add_argument("--check")
    ap.add_argument("--all", action="store_true", help="every problem file too")
    args = ap.parse_args()
    got = runs(args.all)
    if args.save:
        Path(args.save).write_text(json.dumps(got, indent=1) + "\n")
    bad = 0
    if args.check:
        ref = json.loads(Path(args.check).read_text())
        for k, r in ref.items():
            if k not in got:
                continue
            g = got[k]
            ok, rel = same(g, r)
            bad += not ok
            print(f"{'ok  ' if ok else 'DIFF'} {k:34s} tf {g['tf']!s:>18} (rel {rel:.1e}) "
                  f"solves {g['bvp_solves']} vs {r['bvp_solves']} {g['status']} {g['seconds']:.1f}s")
    else:
        for k, g in got.items():
            print(k, g)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
