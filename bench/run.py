"""``make bench``: whole-process wall time, BVP solves and accuracy of toc on the
seed problems, next to the CasADi/IPOPT direct-collocation peer when casadi is
installed (``pip install .[bench]``), measured in the same run.

Writes OUT/bench.json and OUT/bench.md (``--out``, default results/, which git ignores;
the committed copy the README shows is docs/examples/, see ``make examples``) and
prints the ratio table.

Usage: python bench/run.py [--no-peer] [--strategy fast|paper] [--repeat R] [--peer-limit S]
                           [--out DIR] [PROBLEM ...]

Each command runs ``--repeat`` times (default 3), toc and the peer alternating, and the
fastest run counts: the machine is shared, and the minimum is the least disturbed
measurement.  A peer run is stopped after ``--peer-limit`` seconds (default 120) and not
repeated; its row then gives the limit as the peer's time and the ratio as an upper
bound (``< r``).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from toc_cli.jsonout import dumps as strict_json

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
SEEDS = ["harmonic_oscillator", "robot_arm", "double_spring_mass", "f8_aircraft", "f8_aircraft_garrard",
         "spacecraft_slew", "two_link_arm", "dubins_car", "dubins_car_ccc", "two_axis",
         "brachistochrone", "zermelo", "particle_steering", "orbit_raising",
         "double_integrator_speed_limit", "jerk_limited_move", "thrust_norm", "orbit_raising_circular",
         "mountain_car", "keep_out"]


def references(strategy: str) -> dict:
    """Reference tf per problem: the best known (``global_tf``) for the fast strategy, whose
    direct candidate finds it; the loop's own optimum (``tf``) for the paper's loop."""
    from analytic import harmonic_oscillator_optimum

    refs = json.loads((ROOT / "tests" / "data" / "references.json").read_text())
    key = "global_tf" if strategy == "fast" else "tf"
    out = {k: {"tf": v.get(key, v["tf"]), "local_tf": v["tf"], "smoothed_tf": v.get("smoothed_tf")}
           for k, v in refs.items() if not k.startswith("_")}
    out["harmonic_oscillator"] = {"tf": float(harmonic_oscillator_optimum()[0]), "smoothed_tf": None}
    return out


def _better(best, got):
    """The faster of two (JSON, wall, error) runs; a run with output beats one without."""
    if best is None or (got[0] is not None and (best[0] is None or got[1] < best[1])):
        return got
    return best


def _peer_wall(got):
    """A peer run's wall time without its failed first guess (a user who knows the working
    guess does not pay it)."""
    s, wall, err = got
    return (s, wall - (s.get("failed_seconds") or 0.0) if s else wall, err)


def _timed_once(cmd: list[str], timeout: float) -> tuple[dict | None, float, str]:
    t0 = time.perf_counter()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    except subprocess.TimeoutExpired:
        return None, time.perf_counter() - t0, "timeout"
    wall = time.perf_counter() - t0
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if not line:
        return None, wall, (r.stderr.strip().splitlines() or ["no output"])[-1]
    return json.loads(line[-1]), wall, ""


def markdown(rows: list, strategy: str, N: int) -> str:
    """bench.md: one table row per problem (the peer's tf marked when it is a local optimum)."""
    md = ["| problem | toc tf | rel. error | BVP solves | toc wall s | peer tf | peer rel. error | peer wall s | toc/peer "
          "| toc max violation | peer max violation between mesh points |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        def f(k, fmt):
            v = r.get(k)
            return format(v, fmt) if isinstance(v, (int, float)) and v is not None else (r.get(k) or "—")
        note = f" ({r['peer_note']})" if r.get("peer_note") else ""
        ratio = f('ratio_toc_over_peer', '.2f')
        peer_s = f('peer_wall_s', '.2f')
        if r.get("ratio_is_upper_bound"):
            ratio, peer_s = f"< {ratio}", f"> {peer_s} (stopped)"
        md.append(f"| {r['problem']} | {f('toc_tf', '.10g')} | {f('toc_rel_error', '.1e')} | {f('bvp_solves', 'd')} | "
                  f"{f('toc_wall_s', '.2f')} | {f('peer_tf', '.8g')}{note} | {f('peer_rel_error', '.1e')} | "
                  f"{peer_s} | {ratio} | {f('toc_max_violation', '.1e')} | "
                  f"{f('peer_max_violation', '.1e')} |")
    return f"# toc benchmark (strategy {strategy}, peer N = {N})\n\n" + "\n".join(md) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("problems", nargs="*", default=SEEDS)
    ap.add_argument("--no-peer", action="store_true")
    ap.add_argument("--strategy", default="fast")
    ap.add_argument("--N", type=int, default=400)
    ap.add_argument("--repeat", type=int, default=3, help="runs of each command; the fastest counts")
    ap.add_argument("--peer-limit", type=float, default=120.0,
                    help="seconds after which a peer run is stopped (and not repeated)")
    ap.add_argument("--out", type=Path, default=ROOT / "results",
                    help="folder of bench.json and bench.md (default results/, not tracked)")
    args = ap.parse_args()
    peer = not args.no_peer and importlib.util.find_spec("casadi") is not None
    refs = references(args.strategy)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.problems:
            path = ROOT / "problems" / f"{name}.yaml"
            ref = refs.get(name, {})
            toc_cmd = [sys.executable, "-m", "toc_cli.commands.cli", "solve", str(path), "--json", "--quiet",
                       "--strategy", args.strategy, "-o", f"{tmp}/{name}.h5"]
            peer_cmd = None
            if peer:
                peer_py = str(ROOT / "bench" / "peer_casadi.py")
                # the peer's dynamics are exported first, untimed: a CasADi user writes them by hand
                subprocess.run([sys.executable, peer_py, "--export", str(path), f"{tmp}/{name}"], check=True,
                               cwd=ROOT)
                peer_cmd = [sys.executable, peer_py, f"{tmp}/{name}", str(args.N)]
            best_toc = best_peer = None
            peer_timed_out = False
            for _ in range(args.repeat):
                # toc and the peer alternate, so that both see the same spells of machine load
                best_toc = _better(best_toc, _timed_once(toc_cmd, 900))
                if peer_cmd and not peer_timed_out:
                    got = _timed_once(peer_cmd, args.peer_limit)
                    peer_timed_out = got[2] == "timeout"
                    best_peer = _better(best_peer, _peer_wall(got))
            s, wall, err = best_toc
            row = {"problem": name, "reference_tf": ref.get("tf"), "toc_wall_s": round(wall, 3),
                   "toc_error": err}
            if s:
                row.update({"toc_tf": s["tf"], "toc_tf_loop": s["tf_loop"], "bvp_solves": s["bvp_solves"],
                            "terminal_miss": s.get("terminal_miss"), "finish": s.get("finish"),
                            "status": s.get("status"), "source": s.get("source"),
                            "toc_max_violation": s.get("max_violation")})
                if ref.get("tf"):
                    row["toc_rel_error"] = abs(s["tf"] - ref["tf"]) / ref["tf"]
            if peer_cmd:
                ps, pwall, perr = best_peer
                if perr == "timeout":
                    pwall, perr = args.peer_limit, f"stopped at --peer-limit {args.peer_limit:g} s"
                    row["ratio_is_upper_bound"] = True
                row.update({"peer_wall_s": round(pwall, 3), "peer_error": perr})
                if ps:
                    row.update({"peer_tf": ps["tf"], "peer_status": ps["status"], "peer_model": ps["model"],
                                "peer_guess": ps.get("guess", "straight line"),
                                "peer_max_violation": ps.get("max_violation")})
                    pref = ref.get("smoothed_tf") if ps["model"] != "original" else ref.get("tf")
                    # the peer is measured against the optimum it converged near (local or global)
                    if ref.get("local_tf") and ps["model"] == "original" and \
                            abs(ps["tf"] - ref["local_tf"]) < abs(ps["tf"] - ref["tf"]):
                        pref = ref["local_tf"]
                        row["peer_note"] = "local optimum"
                    if pref:
                        row["peer_rel_error"] = abs(ps["tf"] - pref) / pref
                row["ratio_toc_over_peer"] = round(wall / pwall, 3) if pwall > 0 else None
            rows.append(row)
            print(strict_json(row), flush=True)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.json").write_text(strict_json({"strategy": args.strategy, "N": args.N, "rows": rows}, indent=1)
                                    + "\n")
    text = markdown(rows, args.strategy, args.N)
    (out / "bench.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
