"""Which heavy packages each toc command imports, and what they cost (``python -X importtime``).

Usage: python bench/imports.py [--out DIR]

Runs ``toc --help``, ``toc check``, ``toc solve --json`` and ``toc plot`` of the harmonic
oscillator in fresh interpreters with ``-X importtime`` and sums, per top-level package,
the cumulative import time of its outermost imports.  Writes OUT/imports.md (default
results/) and prints it.  A package a command does not use should not appear in its row
(casadi runs in the direct candidate's child process, matplotlib only in ``toc plot``).
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ["numpy", "scipy", "sympy", "casadi", "h5py", "matplotlib", "typer", "rich", "yaml", "toc_cli"]
LINE = re.compile(r"import time:\s+(\d+) \|\s+(\d+) \|( *)(\S+)")


def measure(args: list[str]) -> tuple[dict, float]:
    """Seconds of import per package (outermost imports only) and the whole wall time."""
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "toc_cli.commands.cli", *args],
                       capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    out = {p: 0.0 for p in PACKAGES}
    depth_of_outer: dict = {}
    for ln in r.stderr.splitlines():
        m = LINE.match(ln)
        if not m:
            continue
        cum, indent, mod = int(m.group(2)), len(m.group(3)), m.group(4)
        top = mod.split(".")[0]
        if top not in out:
            continue
        # an import of package P nested inside another import of P is already counted
        if depth_of_outer.get(top) is None or indent <= depth_of_outer[top]:
            depth_of_outer[top] = indent
        if indent == depth_of_outer[top]:
            out[top] += cum / 1e6
    return out, wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "results"))
    a = ap.parse_args()
    ho = str(ROOT / "problems" / "harmonic_oscillator.yaml")
    with tempfile.TemporaryDirectory() as d:
        h5 = str(Path(d) / "ho.h5")
        cmds = {"toc --help": ["--help"], "toc check": ["check", ho],
                "toc solve --json": ["solve", ho, "--json", "-o", h5],
                "toc plot": ["plot", h5, "-o", d]}
        rows = {name: measure(args) for name, args in cmds.items()}
    md = ["# Imports per command (python -X importtime, seconds; blank: not imported)", "",
          "| command | wall s | " + " | ".join(PACKAGES) + " |", "|---|---|" + "---|" * len(PACKAGES)]
    for name, (got, wall) in rows.items():
        md.append(f"| {name} | {wall:.2f} | " + " | ".join(f"{got[p]:.2f}" if got[p] else "" for p in PACKAGES) + " |")
    text = "\n".join(md) + "\n"
    Path(a.out).mkdir(parents=True, exist_ok=True)
    (Path(a.out) / "imports.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
