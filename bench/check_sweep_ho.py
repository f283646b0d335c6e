"""Compare a harmonic-oscillator sweep file with the closed-form minimum time.

Usage: python bench/check_sweep_ho.py results/harmonic_oscillator_sweep.h5

The reference is tests/analytic.harmonic_oscillator_optimum (rotations about
(±1, 0); end arcs bounded by π), evaluated at every grid point but the origin.
Prints the largest relative differences and how many exceed 1e-6 and 1e-9.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from analytic import harmonic_oscillator_optimum  # noqa: E402

from toc_cli.commands.sweep import read_sweep  # noqa: E402


def main(path: str) -> int:
    s = read_sweep(path)
    (_, v0), (_, v1) = s["axes"]
    rows, missing = [], []
    for i, a in enumerate(v0):
        for j, b in enumerate(v1):
            if a == 0 and b == 0:
                continue
            ref = harmonic_oscillator_optimum((float(a), float(b)))
            if ref is None:
                missing.append((a, b))
                continue
            e = (s["tf"][i, j] - ref[0]) / ref[0]
            rows.append((abs(e), e, float(a), float(b), float(s["tf"][i, j]), ref[0], s["source"][i, j]))
    rows.sort(reverse=True)
    print(f"{len(rows)} points compared, {len(missing)} without a reference: {missing}")
    for r in rows[:8]:
        print("  |err| %.2e  err %+.2e  x0 = (%g, %g)  toc %.12f  ref %.12f  %s" % r)
    print("points with |err| > 1e-6:", sum(r[0] > 1e-6 for r in rows),
          " > 1e-9:", sum(r[0] > 1e-9 for r in rows))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
