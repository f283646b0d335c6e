"""toc compare: literature rows, toc rows, files, and reuse of current results."""

import json
import subprocess
import sys

import pytest
from analytic import double_integrator_optimum

from toc_cli.model.problem import load_problem

DATA = __import__("pathlib").Path(__file__).parent / "data"


@pytest.mark.slow
def test_compare_table_and_reuse(tmp_path):
    prob = tmp_path / "di.yaml"
    tf = float(double_integrator_optimum(*load_problem(DATA / "double_integrator.yaml").initial)[0])
    prob.write_text((DATA / "double_integrator.yaml").read_text()
                    + f"literature:\n  - {{method: \"Closed form\", tf: {tf!r}, source: \"x'' = u\"}}\n")
    res = tmp_path / "res"
    cmd = [sys.executable, "-m", "toc_cli.commands.cli", "compare", str(prob), "--results", str(res)]
    r1 = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r1.returncode == 0, r1.stderr
    assert "solving" in r1.stderr
    assert "Closed form" in r1.stdout and "toc: finish" in r1.stdout and "tf_loop" in r1.stdout
    rows = json.loads((res / "compare.json").read_text())["rows"]
    lit = [r for r in rows if r["method"] == "Closed form"][0]
    fin = [r for r in rows if r["method"] == "toc: finish"][0]
    assert abs(fin["tf"] - tf) < 1e-9 and fin["terminal_miss"] < 1e-8
    assert abs(lit["rel_diff"]) < 1e-9              # literature against toc's verified tf
    assert "| Closed form |" in (res / "compare.md").read_text()
    r2 = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r2.returncode == 0 and "solving" not in r2.stderr      # reused, not solved again


@pytest.mark.slow              # five toc compare solves in subprocesses
def test_compare_junit_and_expected_values(tmp_path):
    """compare fails (exit 1) on a verified tf off its expect: true value and writes a JUnit
    report with one testcase per file; the right value passes."""
    import xml.etree.ElementTree as ET

    base = (DATA / "double_integrator.yaml").read_text()
    tf = float(double_integrator_optimum(*load_problem(DATA / "double_integrator.yaml").initial)[0])
    right, wrong = tmp_path / "di.yaml", tmp_path / "di_wrong.yaml"
    right.write_text(base + f"literature:\n  - {{method: \"Closed form\", tf: {tf!r}, expect: true}}\n")
    name = load_problem(right).name
    wrong.write_text(base.replace(f"name: {name}", "name: di_wrong")
                     + f"literature:\n  - {{method: \"Closed form\", tf: {tf * 1.001!r}, expect: true}}\n")
    report = tmp_path / "r.xml"
    cmd = [sys.executable, "-m", "toc_cli.commands.cli", "compare", str(right), str(wrong), "--results",
           str(tmp_path / "res"), "--junit", str(report)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "wrong answer" in r.stderr and "Traceback" not in r.stderr
    suite = ET.parse(report).getroot()
    assert suite.get("tests") == "2" and suite.get("failures") == "1"
    cases = {c.get("name"): c for c in suite.iter("testcase")}
    assert cases[name].find("failure") is None
    assert cases["di_wrong"].find("failure").get("type") == "wrong answer"
    r2 = subprocess.run([c for c in cmd if c != str(wrong)], capture_output=True, text=True, timeout=300)
    assert r2.returncode == 0, r2.stderr                  # reused result, right value: passes


def test_answer_row_names_singular_arcs_and_non_unique_controls():
    from toc_cli.commands.report import _arc_remarks

    s = {"arc_kinds": {"u1": ["upper", "lower"], "u2": ["upper", "singular", "lower"]},
         "non_unique_controls": ["u1"]}
    assert _arc_remarks(s) == " (singular arc: u2; u1 non-unique)"
    assert _arc_remarks({"arc_kinds": {"u": ["upper", "lower"]}, "non_unique_controls": []}) == ""
