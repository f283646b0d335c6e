"""Table-driven: every file in tests/data/bad/ through ``toc solve``.

The first line of each file is ``# expect: KEY | REGEX | EXIT``.  Each must
give exit EXIT, one error line on stderr that names KEY and matches REGEX, no
traceback, no side effect, in well under 15 s.  Exit 2 is bad input; exit 1
is a well-formed problem without a solution (uncontrollable, singular at x0,
unreachable after the tf0 doublings), which may log warnings before the error.
"""

import re
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from toc_cli.commands.cli import app

BAD = Path(__file__).parent / "data" / "bad"
FILES = sorted(BAD.glob("*.yaml"))
PWNED = [Path("/tmp/toc_pwned_bad"), Path("/tmp/toc_pwned_tag")]


def _expect(path):
    head = path.read_bytes().split(b"\n", 1)[0].decode("latin-1")
    m = re.match(r"# expect: (.*?) \| (.*) \| (\d+)$", head)
    assert m, f"{path.name}: bad header {head!r}"
    return m.group(1).strip(), m.group(2).strip(), int(m.group(3))


def test_table_covers_the_issue():
    names = {p.stem for p in FILES}
    for must in ("inject_import", "inject_attribute", "inject_lambda", "inject_comprehension",
                 "inject_dunder", "inject_string", "inject_subscript", "syntax_error", "unknown_name",
                 "wrong_arity", "state_without_dynamics", "extra_dynamics", "missing_initial_value",
                 "missing_final", "non_numeric_bound", "reversed_bounds", "equal_bounds", "zero_tf0",
                 "negative_tf0", "nan_initial", "inf_bound", "duplicate_state_control",
                 "duplicate_constant_state", "duplicate_definition_control", "definition_self_cycle",
                 "definition_cycle", "not_yaml", "binary_garbage", "empty", "top_level_list",
                 "billion_laughs", "power_tower", "long_expression", "uncontrollable", "definition_explosion",
                 "state_in_bounds", "expression_in_final", "condition_in_final",
                 "constraint_unknown_name", "constraint_equality_on_path", "constraint_initial_violated",
                 "constraint_not_a_comparison", "final_constraint_with_control", "constraint_injection",
                 "control_without_bound", "norm_of_three_controls", "target_violates_path_constraint",
                 "target_violates_final_constraint", "target_set_empty", "control_set_empty",
                 "control_constraints_conflict", "control_constraint_at_initial",
                 "control_constraint_at_target", "constraint_not_finite_at_initial",
                 "constraint_not_finite_at_target", "final_constraints_contradict",
                 "control_constraint_polynomial", "sign_in_constraint", "yaml_bool_name", "keyword_name",
                 "prime_in_dynamics"):
        assert must in names


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_bad_file(path, tmp_path):
    key, rx, code = _expect(path)
    for p in PWNED:
        p.unlink(missing_ok=True)
    t0 = time.perf_counter()
    res = CliRunner().invoke(app, ["solve", str(path), "-o", str(tmp_path / "out.h5"), "--quiet"])
    dt = time.perf_counter() - t0
    lines = res.stderr.strip().splitlines()
    err = lines[-1] if lines else ""
    assert res.exit_code == code, (res.exit_code, res.stderr, res.exception)
    assert not isinstance(res.exception, Exception) or isinstance(res.exception, SystemExit), res.exception
    assert "Traceback" not in res.stderr
    # bad input: exactly one line; an unsolvable problem may log warnings first (tf0 doublings)
    assert len(lines) == 1 or (code == 1 and all(ln.startswith("warning: ") for ln in lines[:-1])), lines
    prefix = "error: " if code == 2 else "no solution: "
    assert err.startswith(prefix), err
    if key:
        assert err[len(prefix):].startswith(key), err
    assert re.search(rx, err), err
    assert dt < 15
    if code == 2:
        assert not (tmp_path / "out.h5").exists()       # nothing is written for bad input
    for p in PWNED:
        assert not p.exists(), f"{path.name} ran code from the file"


def test_huge_file_is_refused_unread(tmp_path):
    from toc_cli.model.problem import MAX_FILE_BYTES

    big = tmp_path / "big.yaml"
    with open(big, "w") as fh:                         # valid YAML, just far too long
        fh.write("name: big\n")
        fh.write("# padding\n" * (MAX_FILE_BYTES // 10 + 10))
    t0 = time.perf_counter()
    res = CliRunner().invoke(app, ["check", str(big)])
    assert res.exit_code == 2
    assert re.search(r"big\.yaml is \d+ bytes \(limit \d+\)", res.stderr)
    assert time.perf_counter() - t0 < 15
