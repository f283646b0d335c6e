"""``toc batch``: resume by content hash, isolation of broken problems, timeouts,
killed workers, and the Dask backend on a real ``distributed.LocalCluster``."""

import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import h5py
import pytest
from analytic import double_integrator_optimum, integrator_time
from cases import BY_NAME
from conftest import PROBLEMS, toc_cmd

from toc_cli.model.problem import load_problem

DATA = Path(__file__).parent / "data"
HO_TF = BY_NAME["harmonic_oscillator"].tf                # problems/harmonic_oscillator.yaml, closed form
_DI = load_problem(DATA / "double_integrator.yaml")
DI_TF = float(double_integrator_optimum(*_DI.initial, *_DI.bounds[0])[0])
# broken.yaml once fixed: x' = u, |u| <= 1, from 0 to 1
FIXED_TF = integrator_time(0.0, 1.0)


def _batch(args, timeout=300):
    return subprocess.run([*toc_cmd(), "batch", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


def _summary(out):
    return {r["name"]: r for r in json.loads((out / "summary.json").read_text())["problems"]}


@pytest.fixture
def batch_dir(tmp_path):
    d = tmp_path / "problems"
    d.mkdir()
    shutil.copy(DATA / "double_integrator.yaml", d / "double_integrator.yaml")
    shutil.copy(PROBLEMS / "harmonic_oscillator.yaml", d / "harmonic_oscillator.yaml")
    (d / "broken.yaml").write_text("name: broken\nstates: [x]\ncontrols: [u]\ndynamics: {x: u + w}\n"
                                   "bounds: {u: [-1, 1]}\ninitial: {x: 0}\nfinal: {x: 1}\nsolver: {tf0: 3}\n")
    return d


@pytest.mark.slow
def test_broken_file_leaves_others_solved_and_rerun_skips(batch_dir, tmp_path):
    out = tmp_path / "out"
    r = _batch([batch_dir, "-o", out, "--workers", "2"])
    assert r.returncode == 1, r.stderr                  # one problem failed
    s = _summary(out)
    assert s["broken"]["status"] == "input error"
    assert s["broken"]["message"].startswith("dynamics.x")
    for name, tf in (("double_integrator", DI_TF), ("harmonic_oscillator", HO_TF)):
        assert s[name]["status"] == "converged"
        assert abs(s[name]["tf"] - tf) < 1e-8 * tf
        with h5py.File(out / f"{name}.h5") as h5:
            assert h5.attrs["content_hash"] == s[name]["hash"]
            assert json.loads(h5.attrs["summary"])["output"] == str(out / f"{name}.h5")
    assert not (out / "broken.h5").exists()
    stamps = {n: (out / f"{n}.h5").stat().st_mtime_ns for n in ("double_integrator", "harmonic_oscillator")}

    # rerun: finished work is reused with its status, the files are untouched
    r = _batch([batch_dir, "-o", out, "--workers", "2"])
    assert r.returncode == 1
    s = _summary(out)
    assert s["double_integrator"]["status"] == s["harmonic_oscillator"]["status"] == "converged"
    assert s["double_integrator"]["reused"] and s["harmonic_oscillator"]["reused"]
    assert s["harmonic_oscillator"]["tf"] == pytest.approx(HO_TF, rel=1e-9)
    for n, m in stamps.items():
        assert (out / f"{n}.h5").stat().st_mtime_ns == m

    # fixing the broken file and editing another one reruns exactly those two
    (batch_dir / "broken.yaml").write_text((batch_dir / "broken.yaml").read_text().replace(" + w", ""))
    p = batch_dir / "double_integrator.yaml"
    p.write_text(p.read_text() + "\n# edited\n")
    r = _batch([batch_dir, "-o", out, "--workers", "2"])
    assert r.returncode == 0, r.stdout + r.stderr
    s = _summary(out)
    assert s["broken"]["status"] == "converged" and s["broken"]["tf"] == pytest.approx(FIXED_TF, rel=1e-8)
    assert s["double_integrator"]["status"] == "converged"
    assert s["harmonic_oscillator"]["status"] == "converged" and s["harmonic_oscillator"]["reused"]


@pytest.mark.slow
def test_timeout_is_recorded_and_others_finish(tmp_path):
    d = tmp_path / "p"
    d.mkdir()
    shutil.copy(DATA / "double_integrator.yaml", d)
    # the verbatim Fig. 1 loop on a chain of 18 integrators (36 equations, BVP solves of
    # seconds each) takes far more than 8 s; the double integrator far less
    from analytic import chain_yaml

    (d / "chain18.yaml").write_text(chain_yaml(18))
    out = tmp_path / "out"
    t0 = time.perf_counter()
    r = _batch([d, "-o", out, "--workers", "2", "--timeout", "8", "--strategy", "paper"])
    assert r.returncode == 1
    s = _summary(out)
    assert s["chain18"]["status"] == "timeout"
    assert "timed out after 8 s" in s["chain18"]["message"]
    assert s["double_integrator"]["status"] == "converged"
    assert not (out / "chain18.h5").exists()
    assert time.perf_counter() - t0 < 60


def _solver_children(parent_pid):
    """PIDs of ``toc_cli.commands.cli solve`` processes whose ancestor is ``parent_pid``."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
            stat = (d / "stat").read_text()
        except OSError:
            continue
        if b"toc_cli.commands.cli" in cmd and b"solve" in cmd:
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == parent_pid:
                found.append(int(d.name))
    return found


@pytest.mark.slow
def test_killed_worker_is_retried(tmp_path):
    d = tmp_path / "p"
    d.mkdir()
    # the verbatim Fig. 1 loop with a small step (about 950 BVP solves, 5 s on a quiet 2-core
    # machine), so the kill falls inside the solve whatever the machine's speed
    text = (PROBLEMS / "harmonic_oscillator.yaml").read_text()
    assert "\nsolver:\n" in text
    (d / "harmonic_oscillator.yaml").write_text(
        text.replace("\nsolver:\n", "\nsolver:\n  delta: 0.01\n  alpha: 0.001\n"))
    out = tmp_path / "out"
    proc = subprocess.Popen([*toc_cmd(), "batch", str(d), "-o", str(out), "--workers", "1",
                             "--strategy", "paper"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    killed = None
    deadline = time.time() + 60
    while killed is None and time.time() < deadline and proc.poll() is None:
        kids = _solver_children(proc.pid)
        if kids:
            time.sleep(0.5)                            # let it get going, then kill it hard
            os.kill(kids[0], signal.SIGKILL)
            killed = kids[0]
        time.sleep(0.05)
    assert killed is not None, "never saw the solver process"
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "retry" in err
    rec = _summary(out)["harmonic_oscillator"]
    assert rec["status"] == "converged"
    assert rec["tf"] == pytest.approx(HO_TF, rel=1e-9)


@pytest.mark.slow
def test_dask_local_cluster(batch_dir, tmp_path):
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "out"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        r = _batch([batch_dir, "-o", out, "--scheduler", cluster.scheduler_address], timeout=240)
    assert r.returncode == 1, r.stderr                  # the broken file
    s = _summary(out)
    assert s["broken"]["status"] == "input error"
    assert s["double_integrator"]["status"] == s["harmonic_oscillator"]["status"] == "converged"
    assert s["harmonic_oscillator"]["tf"] == pytest.approx(HO_TF, rel=1e-9)
    assert json.loads((out / "summary.json").read_text())["backend"] == cluster.scheduler_address
    with h5py.File(out / "double_integrator.h5") as h5:
        assert h5.attrs["status"] == "converged"


def test_missing_path_is_input_error(tmp_path):
    r = _batch([tmp_path / "nope.yaml", "-o", tmp_path / "out"])
    assert r.returncode == 2
    assert "PATHS" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_junit_report_and_expected_values(tmp_path):
    """A copy of a seed problem whose expect: true value is wrong fails the batch (exit 1)
    and shows as a failure in the JUnit report; the right one passes."""
    import xml.etree.ElementTree as ET

    d = tmp_path / "p"
    d.mkdir()
    src = (PROBLEMS / "harmonic_oscillator.yaml").read_text()
    assert "expect: true" in src
    (d / "harmonic_oscillator.yaml").write_text(src)
    wrong = src.replace("name: harmonic_oscillator", "name: ho_wrong")
    lines = [ln if "expect: true" not in ln else ln.replace(ln.split("tf: ")[1].split(",")[0], "10.6")
             for ln in wrong.splitlines()]
    (d / "ho_wrong.yaml").write_text("\n".join(lines) + "\n")
    report = tmp_path / "r.xml"
    r = _batch([d, "-o", tmp_path / "out", "--workers", "2", "--junit", report])
    assert r.returncode == 1, r.stdout + r.stderr
    suite = ET.parse(report).getroot()
    assert suite.tag == "testsuite" and suite.get("tests") == "2" and suite.get("failures") == "1"
    cases = {c.get("name"): c for c in suite.iter("testcase")}
    assert set(cases) == {"harmonic_oscillator", "ho_wrong"}
    assert cases["harmonic_oscillator"].find("failure") is None
    fail = cases["ho_wrong"].find("failure")
    assert fail is not None and "expected 10.6" in fail.get("message")
    s = _summary(tmp_path / "out")
    assert s["ho_wrong"]["status"] == "wrong answer" and not s["ho_wrong"]["expected"]["ok"]
    assert s["harmonic_oscillator"]["expected"]["ok"]
