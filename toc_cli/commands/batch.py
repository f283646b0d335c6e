"""``toc batch``: many problem files on a local pool of processes or a Dask cluster.

Every problem runs as its own ``toc solve`` process (:func:`run_task`), so a
crash, a kill or a timeout of one problem never touches the others, and a
worker needs nothing but toc installed: the task carries the problem text and
returns the result file's bytes, which the client writes atomically.  The same
task function runs on both backends; with ``--scheduler`` it is submitted to a
Dask distributed cluster (``pip install .[dask]``).

A result is reused when its ``content_hash`` attribute (problem text, solve
options and toc version) matches, so a rerun only does the unfinished work.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

import h5py

from .. import __version__
from ..errors import InputError, TocError
from ..io.h5meta import attr_text, set_attrs
from ..io.files import _atomic, atomic_text
from ..jsonout import dumps as strict_json
from ..settings import SolveOptions

#: ``toc solve`` processes this process started and has not yet reaped (killed on interrupt).
_LIVE: set = set()
#: Version of the layout of ``summary.json`` (README: toc batch).
SUMMARY_SCHEMA = 1
#: Exit codes of ``toc solve`` and what a batch record calls them.
SOLVE_STATUS = {0: "converged", 1: "failed", 2: "input error", 130: "interrupted"}


def content_hash(source_text: str, options: SolveOptions) -> str:
    """SHA-256 of the problem text, the solve options and the toc version."""
    blob = json.dumps({"problem": source_text, "options": options.as_dict(), "toc": __version__},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def problem_files(paths) -> list[Path]:
    """Expand directories to their ``*.yaml``/``*.yml`` files (sorted); keep files as given."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out += sorted([*p.glob("*.yaml"), *p.glob("*.yml")])
        elif p.exists():
            out.append(p)
        else:
            raise InputError("PATHS", f"{p}: no such file or directory")
    if not out:
        raise InputError("PATHS", "no problem files found")
    return out


def solve_args(options: SolveOptions) -> list[str]:
    """``toc solve`` arguments for the batch options."""
    args = ["--multistart", str(options.multistart), "--strategy", options.strategy, "--workers", "1"]
    if not options.finish:
        args.append("--no-finish")
    if options.time_limit is not None:
        args += ["--time-limit", repr(float(options.time_limit))]
    for s in options.overrides:
        args += ["--set", s]
    return args


def run_task(spec: dict) -> dict:
    """Solve one problem in a fresh ``toc solve`` process (runs on a worker).

    ``spec`` holds ``name``, ``source`` (problem text), ``options`` and
    ``timeout`` (seconds or None).  Returns a record with the status, the
    ``--json`` summary, the last error line and the result file's bytes.
    """
    t0 = time.perf_counter()
    rec = {"name": spec["name"], "path": spec["path"], "status": "error", "message": "",
           "summary": None, "h5": None, "returncode": None}
    with tempfile.TemporaryDirectory(prefix="toc-batch-") as d:
        yml = Path(d) / "problem.yaml"
        yml.write_text(spec["source"])
        out = Path(d) / "result.h5"
        cmd = [sys.executable, "-m", "toc_cli.commands.cli", "solve", str(yml), "-o", str(out), "--json",
               "--quiet", *solve_args(spec["options"])]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True, env={**os.environ, "MPLBACKEND": "Agg"})
        _LIVE.add(proc)
        try:
            stdout, stderr = proc.communicate(timeout=spec.get("timeout"))
        except subprocess.TimeoutExpired:
            _kill_group(proc)
            proc.communicate()
            rec.update(status="timeout", message=f"timed out after {spec['timeout']:g} s")
            rec["seconds"] = time.perf_counter() - t0
            return rec
        finally:
            _LIVE.discard(proc)
        rc = proc.returncode
        rec["returncode"] = rc
        lines = [ln for ln in stdout.splitlines() if ln.strip()]
        try:
            rec["summary"] = json.loads(lines[-1]) if lines else None
        except json.JSONDecodeError:
            rec["summary"] = None
        errs = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
        if rc < 0:
            rec.update(status="killed", message=f"solver process killed by signal {-rc}")
        else:
            rec["status"] = SOLVE_STATUS.get(rc, "error")
            if rc == 1 and rec["summary"] and rec["summary"].get("status") in ("unverified", "timeout"):
                rec["status"] = rec["summary"]["status"]          # exit 1 with a result written
            if rc != 0:
                rec["message"] = errs[-1] if errs else f"toc solve exited with {rc}"
        if out.exists() and rc >= 0:
            rec["h5"] = out.read_bytes()
    rec["seconds"] = time.perf_counter() - t0
    return rec


def _kill_group(proc) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        proc.kill()


@dataclass
class Job:
    path: Path
    name: str = ""
    source: str = ""
    output: Path | None = None
    hash: str = ""
    attempts: int = 0
    record: dict = field(default_factory=dict)
    expected: dict | None = None            # the literature entry with expect: true


def _prepare(paths, out_dir: Path, options: SolveOptions) -> tuple[list[Job], list[Job]]:
    """Jobs to run, and jobs already settled (a current result, reused with its stored status,
    or bad input found by the client)."""
    from ..model.problem import load_problem

    todo, settled, names = [], [], {}
    for path in problem_files(paths):
        job = Job(path=path)
        try:
            prob = load_problem(path, list(options.overrides))
        except TocError as exc:
            job.name = path.stem
            job.record = {"name": path.stem, "path": str(path), "status": "input error",
                          "message": str(exc), "seconds": 0.0}
            settled.append(job)
            continue
        job.name, job.source, job.expected = prob.name, prob.source_text, prob.expected
        if prob.name in names:
            job.record = {"name": prob.name, "path": str(path), "status": "input error",
                          "message": f"name: {prob.name!r} is also the name of {names[prob.name]}; "
                                     "result files would collide", "seconds": 0.0}
            settled.append(job)
            continue
        names[prob.name] = str(path)
        job.output = out_dir / f"{prob.name}.h5"
        job.hash = content_hash(prob.source_text, options)
        stored = stored_summary(job.output, job.hash)
        if stored is not None:
            job.record = {"name": prob.name, "path": str(path), "status": stored.get("status", "error"),
                          "reused": True, "message": "reused: the result is current",
                          "summary": stored, "seconds": 0.0, "output": str(job.output)}
            check_expected(job.record, job.expected)
            settled.append(job)
        else:
            todo.append(job)
    return todo, settled


def stored_summary(path: Path, digest: str) -> dict | None:
    """The stored summary when ``path`` is a finished result with this content hash."""
    if not path.exists():
        return None
    try:
        with h5py.File(path, "r") as h5:
            if attr_text(h5, "content_hash", None) != digest or attr_text(h5, "status",
                                                                          None) == "interrupted":
                return None
            return json.loads(attr_text(h5, "summary"))
    except (OSError, KeyError, ValueError):
        return None                                   # unreadable: solve again


def _store(job: Job, rec: dict) -> None:
    """Write a worker's result bytes atomically, stamped with the content hash."""
    data = rec.pop("h5", None)
    if data is None:
        return

    def fill(tmp):
        with open(tmp, "wb") as fh:
            fh.write(data)
        with h5py.File(tmp, "a") as h5:
            set_attrs(h5, content_hash=job.hash, source_path=str(job.path))
            if "summary" in h5.attrs:
                s = json.loads(attr_text(h5, "summary"))
                s["output"] = str(job.output)
                set_attrs(h5, summary=strict_json(s))
    _atomic(job.output, fill)
    rec["output"] = str(job.output)
    if rec.get("summary"):
        rec["summary"]["output"] = str(job.output)


def _spec(job: Job, options: SolveOptions, timeout) -> dict:
    return {"name": job.name, "path": str(job.path), "source": job.source, "options": options,
            "timeout": timeout}


def _finish(job: Job, rec: dict, retries: int) -> bool:
    """Record a returned task; True when it should be run again (its worker died)."""
    if rec["status"] == "killed" and job.attempts <= retries:
        return True
    _store(job, rec)
    if rec["status"] == "killed":
        rec["message"] += f" ({job.attempts} attempts)"
    check_expected(rec, job.expected)            # (so the progress line shows a wrong answer)
    job.record = rec
    return False


def run_local(todo: list[Job], options: SolveOptions, workers: int, timeout, retries: int, report) -> None:
    """Run the jobs ``workers`` at a time, each in its own process."""
    pool = ThreadPoolExecutor(max_workers=workers)
    running = {}

    def submit(job):
        job.attempts += 1
        running[pool.submit(run_task, _spec(job, options, timeout))] = job

    try:
        for job in todo:
            submit(job)
        while running:
            done, _ = wait(list(running), return_when=FIRST_COMPLETED)
            for fut in done:
                job = running.pop(fut)
                try:
                    rec = fut.result()
                except Exception as exc:             # the task itself broke: record it
                    rec = {"name": job.name, "path": str(job.path), "status": "error",
                           "message": f"{type(exc).__name__}: {exc}", "seconds": 0.0}
                if _finish(job, rec, retries):
                    report(job, "retry")
                    submit(job)
                else:
                    report(job, job.record["status"])
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in list(_LIVE):                    # children run in their own sessions
            _kill_group(proc)
        raise
    pool.shutdown()


def dask_client(scheduler: str):
    """(Client, as_completed) connected to a Dask scheduler; bad address or no Dask: exit 2."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise InputError("--scheduler", "Dask is not installed; pip install 'toc[dask]'") from None
    try:
        return Client(scheduler, timeout="20s"), as_completed
    except (OSError, TimeoutError) as exc:
        raise InputError("--scheduler", f"cannot connect to {scheduler}: {exc}") from None


def run_dask(todo: list[Job], options: SolveOptions, scheduler: str, timeout, retries: int, report) -> None:
    """Submit the same tasks to a Dask distributed scheduler."""
    client, as_completed = dask_client(scheduler)
    futures = {}

    def submit(job):
        job.attempts += 1
        fut = client.submit(run_task, _spec(job, options, timeout), key=f"toc-{job.hash[:16]}-{job.attempts}",
                            pure=False, retries=retries)
        futures[fut] = job
        return fut

    try:
        pending = as_completed([submit(job) for job in todo])
        for fut in pending:
            job = futures[fut]
            try:
                rec = fut.result()
            except Exception as exc:                 # e.g. KilledWorker after Dask's own retries
                rec = {"name": job.name, "path": str(job.path), "status": "error",
                       "message": f"{type(exc).__name__}: {exc}"[:300], "seconds": 0.0}
            if _finish(job, rec, retries):
                report(job, "retry")
                pending.add(submit(job))
            else:
                report(job, job.record["status"])
    finally:
        client.close()


@dataclass(frozen=True)
class Execution:
    """Where and how the tasks of a batch or a sweep run: ``workers`` local processes (None:
    the cores) or a Dask ``scheduler`` address; a batch task's ``timeout`` (seconds, None:
    none) and the ``retries`` of a killed one."""

    workers: int | None = None
    scheduler: str | None = None
    timeout: float | None = None
    retries: int = 1


def run_batch(paths, out_dir, *, run: Execution = Execution(), options: SolveOptions | None = None,
              report=None, junit=None) -> list[dict]:
    """Solve every problem file; write ``out_dir/summary.json`` (and a JUnit report to
    ``junit``); return the records."""
    from ..io.files import check_writable

    workers, scheduler, timeout, retries = run.workers, run.scheduler, run.timeout, run.retries

    options = options or SolveOptions()
    out_dir = Path(out_dir)
    check_writable(out_dir / "summary.json")
    if junit is not None:
        check_writable(junit)
    todo, settled = _prepare(paths, out_dir, options)
    report = report or (lambda job, status: None)
    for job in settled:
        report(job, job.record["status"])
    t0 = time.perf_counter()
    try:
        if todo and scheduler:
            run_dask(todo, options, scheduler, timeout, retries, report)
        elif todo:
            run_local(todo, options, workers or os.cpu_count() or 1, timeout, retries, report)
    finally:
        jobs = sorted(settled + todo, key=lambda j: str(j.path))
        records = [_public(j) for j in jobs]
        seconds = time.perf_counter() - t0
        atomic_text(out_dir / "summary.json", strict_json(
            {"schema": SUMMARY_SCHEMA, "toc_version": __version__, "options": options.as_dict(),
             "seconds": seconds, "backend": scheduler or f"local:{workers or os.cpu_count()}",
             "problems": records}, indent=1) + "\n")
        if junit is not None:
            atomic_text(junit, junit_xml(records, seconds))
    return records


def _public(job: Job) -> dict:
    rec = dict(job.record) if job.record else {"name": job.name, "path": str(job.path),
                                               "status": "not run", "message": "interrupted"}
    rec.pop("h5", None)
    s = rec.get("summary") or {}
    rec["tf"] = s.get("tf")
    rec["terminal_miss"] = s.get("terminal_miss")
    rec["bvp_solves"] = s.get("bvp_solves")
    rec["hash"] = job.hash
    check_expected(rec, job.expected)
    return rec


def check_expected(rec: dict, expected: dict | None) -> None:
    """Compare a record's verified tf with the problem's ``expect: true`` literature value:
    ``rec["expected"]`` = {tf, rtol, method, ok}; a miss makes the record fail."""
    if expected is None:
        return
    got = (rec.get("summary") or {}).get("tf_verified")
    ok = got is not None and abs(got - expected["tf"]) <= expected["rtol"] * abs(expected["tf"])
    rec["expected"] = {"tf": expected["tf"], "rtol": expected["rtol"], "method": expected["method"], "ok": ok}
    if not ok and rec.get("status") == "converged":
        rec["status"] = "wrong answer"
        rec["message"] = (f"verified tf {got!r} is off the expected {expected['tf']!r} ({expected['method']}) "
                          f"by more than rtol {expected['rtol']:g}")


def batch_failed(records: list[dict]) -> bool:
    """True when some problem did not end converged (a reused result counts by its stored status),
    or missed its expected value."""
    return any(r["status"] != "converged" for r in records)


def junit_xml(records: list[dict], seconds: float, suite: str = "toc batch") -> str:
    """A JUnit XML report: one testcase per problem file, a failure for every problem that
    did not converge or missed its expected value (read by CI dashboards)."""
    import xml.etree.ElementTree as ET

    failed = [r for r in records if r["status"] != "converged"]
    classname = suite.replace(" ", ".")
    suite = ET.Element("testsuite", name=suite, tests=str(len(records)), failures=str(len(failed)),
                       errors="0", time=f"{seconds:.3f}")
    for r in records:
        case = ET.SubElement(suite, "testcase", classname=classname, name=r["name"], file=r["path"],
                             time=f"{float(r.get('seconds') or 0.0):.3f}")
        props = ET.SubElement(case, "properties")
        s = r.get("summary") or {}
        for k, v in (("status", r["status"]), ("tf", s.get("tf")), ("tf_verified", s.get("tf_verified")),
                     ("terminal_miss", s.get("terminal_miss")), ("reused", r.get("reused", False))):
            ET.SubElement(props, "property", name=k, value=str(v))
        if r["status"] != "converged":
            msg = r.get("message") or r["status"]
            ET.SubElement(case, "failure", message=msg[:500], type=r["status"]).text = msg
    return ET.tostring(suite, encoding="unicode", xml_declaration=True) + "\n"
