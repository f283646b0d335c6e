"""``make bench-scale``: repeated solves, chains of integrators and the README's sweep.

Usage: python bench/scale.py [--chains 12,18,24,40] [--spring-chains 20] [--chain-limit S] [--no-sweep]
                             [--second NAME,...] [--repeat R] [--out DIR]

* Second solve: every seed problem (or the ``--second`` files) solved twice in a fresh
  derivation cache (cold, then warm), ``--repeat`` times; the fastest whole-process wall
  times and their ratio.  The fresh cache holds the compiled dataclass methods
  (toc_cli.classcode) of an earlier run, as a user's cache does after any solve: "cold"
  is the file's derivations, not toc's first run on the machine.
* A variant: a seed file solved with ``--set`` of a constant, in a fresh cache and after the
  file itself was solved (its constants-symbolic derivations then come from the cache).
* Chains of n integrators, rest to rest (x1 from 1 to 0, every other state 0 at both
  ends, |u| <= 1, tf0 = 30), each with ``--time-limit`` (default 300 s): status, tf, BVP
  solves, wall time and the message of a run that did not converge.  The optimum has
  n - 1 switches.
* Spring-mass chains (:func:`spring_chain_yaml`; 20 masses: 40 states), with the same limit.
* The 21 x 21 harmonic-oscillator sweep of the README with a cold and a warm cache.

Writes OUT/scale.md and OUT/scale.json (default results/) and prints the tables.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT_ = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT_ / "tests"))
from analytic import chain_of_integrators_optimum, chain_yaml  # noqa: E402  (the chains and their closed form)

ROOT = Path(__file__).resolve().parents[1]
SEEDS = ["harmonic_oscillator", "robot_arm", "double_spring_mass", "f8_aircraft", "f8_aircraft_garrard"]
#: A constant of each seed file changed by ``--set`` (the variant rows).
VARIANTS = {"robot_arm": "constants.L=5.5", "double_spring_mass": "constants.mu=0.8",
            "f8_aircraft": "constants.c13=0.01", "f8_aircraft_garrard": "constants.c13=0.1"}


def spring_chain_yaml(masses: int) -> str:
    """``masses`` unit masses in a row joined by unit springs, the first one to a wall, the
    force u (|u| <= 1) on the last one; from q1 = 1 (every other state 0) to rest at 0:
    2 x masses states, linear time-invariant."""
    q = [f"q{i}" for i in range(1, masses + 1)]
    v = [f"v{i}" for i in range(1, masses + 1)]
    dyn = [f"  {a}: {b}" for a, b in zip(q, v)]
    for i in range(masses):
        left = f"({q[i]} - {q[i - 1]})" if i else q[i]
        right = f" - ({q[i]} - {q[i + 1]})" if i + 1 < masses else " + u"
        dyn.append(f"  {v[i]}: -{left}{right}")
    states = q + v
    init = "\n".join(f"  {x}: {1 if x == 'q1' else 0}" for x in states)
    fin = "\n".join(f"  {x}: 0" for x in states)
    return (f"name: spring_chain{masses}\nstates: [{', '.join(states)}]\ncontrols: [u]\ndynamics:\n"
            + "\n".join(dyn) + f"\nbounds:\n  u: [-1, 1]\ninitial:\n{init}\nfinal:\n{fin}\nsolver:\n  tf0: 30\n")


def run(cmd: list[str], env: dict, timeout: float) -> tuple[dict | None, float]:
    t0 = time.perf_counter()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, time.perf_counter() - t0
    wall = time.perf_counter() - t0
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    return (json.loads(lines[-1]) if lines else None), wall


def solve_text(text: str, path: Path, env: dict, limit: float) -> tuple[dict, float]:
    """Write ``text`` to ``path`` and solve it with ``--time-limit limit``: (summary, wall s)."""
    path.write_text(text)
    s, wall = run(toc("solve", path, "--json", "-o", path.with_suffix(".h5"), "--time-limit", limit), env,
                  limit + 120)
    return s or {"status": "no output", "message": "the process gave no summary"}, wall


def with_class_code(tmp: Path, cache: Path, path: Path, env: dict) -> None:
    """Put into the fresh ``cache`` the compiled dataclass methods (and nothing else) of a
    solve of ``path`` in a cache of its own."""
    import shutil

    own = tmp / f"class-code-{path.stem}"
    if not own.is_dir():
        run(toc("solve", path, "--json", "-o", tmp / "r.h5"), {**env, "TOC_CACHE_DIR": str(own)}, 600)
    cache.mkdir(parents=True, exist_ok=True)
    for f in own.glob("classcode-*.marshal"):
        shutil.copy(f, cache / f.name)


def toc(*args) -> list[str]:
    return [sys.executable, "-m", "toc_cli.commands.cli", *map(str, args)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chains", default="12,18,24,40")
    ap.add_argument("--chain-limit", type=float, default=300.0)
    ap.add_argument("--spring-chains", default="20", help="masses of each spring-mass chain (2 states each)")
    ap.add_argument("--no-sweep", action="store_true")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each variant command; the fastest counts")
    ap.add_argument("--second", default=",".join(SEEDS),
                    help="problem files (names in problems/) of the second-solve table")
    ap.add_argument("--out", default=str(ROOT / "results"))
    a = ap.parse_args()
    report: dict = {"second_solve": [], "variant": [], "chains": [], "spring_chains": [], "sweep": []}
    md = ["# toc at scale", "", "## Second solve of the same file (fresh derivation cache, then warm)", "",
          "| problem | tf | cold wall s | warm wall s | cold/warm |", "|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as d:
        env = {**os.environ, "TOC_CACHE_DIR": str(Path(d) / "cache"), "TOC_CACHE": "on"}
        for name in [k.strip() for k in a.second.split(",") if k.strip()]:
            path = ROOT / "problems" / f"{name}.yaml"
            tc = tw = float("inf")
            for k in range(a.repeat):           # each pair in a fresh cache; the fastest of each counts
                fresh = {**env, "TOC_CACHE_DIR": str(Path(d) / f"second-{name}-{k}")}
                with_class_code(Path(d), Path(fresh["TOC_CACHE_DIR"]), path, env)
                cold, t = run(toc("solve", path, "--json", "-o", Path(d) / "r.h5"), fresh, 600)
                tc = min(tc, t)
                warm, t = run(toc("solve", path, "--json", "-o", Path(d) / "r.h5"), fresh, 600)
                tw = min(tw, t)
            row = {"problem": name, "tf": (warm or {}).get("tf"), "cold": tc, "warm": tw,
                   "same_tf": (cold or {}).get("tf") == (warm or {}).get("tf")}
            report["second_solve"].append(row)
            md.append(f"| {name} | {row['tf']} | {tc:.2f} | {tw:.2f} | {tc / tw:.2f} |")
        md += ["", "## A variant: `--set` of a constant after a solve of the file (its derivations reused), "
               "against the same variant in a fresh cache", "",
               "| problem | --set | tf | fresh cache s | after the file s | ratio | same tf |", "|---|---|---|---|---|---|---|"]
        for name, setting in VARIANTS.items():
            path = ROOT / "problems" / f"{name}.yaml"
            cmd = toc("solve", path, "--json", "-o", Path(d) / "r.h5", "--set", setting)
            tf_ = ta = float("inf")
            for k in range(a.repeat):           # alternating; the fastest of each counts (a shared machine)
                fresh = Path(d) / f"fresh-{name}-{k}"
                with_class_code(Path(d), fresh, path, env)
                first, t = run(cmd, {**env, "TOC_CACHE_DIR": str(fresh)}, 600)
                tf_ = min(tf_, t)
                after = {**env, "TOC_CACHE_DIR": str(Path(d) / f"after-{name}-{k}")}
                run(toc("solve", path, "--json", "-o", Path(d) / "r.h5"), after, 600)     # the file, untimed
                again, t = run(cmd, after, 600)
                ta = min(ta, t)
            row = {"problem": name, "set": setting, "tf": (again or {}).get("tf"), "fresh": tf_, "after_file": ta,
                   "same_tf": (first or {}).get("tf") == (again or {}).get("tf")}
            report["variant"].append(row)
            md.append(f"| {name} | {setting} | {row['tf']} | {tf_:.2f} | {ta:.2f} | {tf_ / ta:.2f} | {row['same_tf']} |")
        md += ["", f"## Chains of n integrators, rest to rest (tf0 = 30, --time-limit {a.chain_limit:g})", "",
               "| n | status | tf | exact tf | rel. error | BVP solves | wall s | message |",
               "|---|---|---|---|---|---|---|---|"]
        for n in [int(k) for k in a.chains.split(",") if k.strip()]:
            s, wall = solve_text(chain_yaml(n), Path(d) / f"chain{n}.yaml", env, a.chain_limit)
            exact = chain_of_integrators_optimum(n)[0]
            err = abs(s["tf"] - exact) / exact if s.get("tf") else None
            row = {"n": n, "status": s.get("status"), "tf": s.get("tf"), "exact_tf": exact, "rel_error": err,
                   "bvp_solves": s.get("bvp_solves"), "wall": wall, "message": (s.get("message") or "")[:160]}
            report["chains"].append(row)
            md.append(f"| {n} | {row['status']} | {row['tf']} | {exact!r} | "
                      f"{'' if err is None else format(err, '.1e')} | {row['bvp_solves']} | {wall:.1f} | "
                      f"{row['message'].replace('|', '/')} |")
        md += ["", f"## Spring-mass chains (unit masses and springs, force on the last mass; tf0 = 30, "
                   f"--time-limit {a.chain_limit:g})", "",
               "| masses | states | status | tf | BVP solves | wall s | message |", "|---|---|---|---|---|---|---|"]
        for k in [int(v) for v in a.spring_chains.split(",") if v.strip()]:
            s, wall = solve_text(spring_chain_yaml(k), Path(d) / f"spring{k}.yaml", env, a.chain_limit)
            row = {"masses": k, "states": 2 * k, "status": s.get("status"), "tf": s.get("tf"),
                   "bvp_solves": s.get("bvp_solves"), "wall": wall, "message": (s.get("message") or "")[:160]}
            report["spring_chains"].append(row)
            md.append(f"| {k} | {2 * k} | {row['status']} | {row['tf']} | {row['bvp_solves']} | {wall:.1f} | "
                      f"{row['message'].replace('|', '/')} |")
        if not a.no_sweep:
            md += ["", "## README sweep: harmonic oscillator, 21 x 21 initial states, 2 workers", "",
                   "| cache | wall s | converged |", "|---|---|---|"]
            env_s = {**env, "TOC_CACHE_DIR": str(Path(d) / "sweep-cache")}
            for label in ("cold", "warm"):
                t0 = time.perf_counter()
                r = subprocess.run(toc("sweep", ROOT / "problems" / "harmonic_oscillator.yaml",
                                       "--grid", "initial.x1=-5:5:21", "--grid", "initial.x2=-5:5:21",
                                       "-o", Path(d) / "sweep.h5", "--workers", 2),
                                   capture_output=True, text=True, cwd=ROOT, env=env_s)
                wall = time.perf_counter() - t0
                last = (r.stdout.strip().splitlines() or [""])[-1]
                report["sweep"].append({"cache": label, "wall": wall, "line": last})
                md.append(f"| {label} | {wall:.1f} | {last.split(';')[0].split(':', 1)[-1].strip()} |")
    text = "\n".join(md) + "\n"
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "scale.md").write_text(text)
    (out / "scale.json").write_text(json.dumps(report, indent=1))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
