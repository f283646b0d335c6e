"""``toc init NAME``: a commented problem file to start from.

The template is the double integrator, rest to rest (x'' = u, |u| <= 1, from
x = 1 to x = 0): the answer is known in closed form (u = -1 then +1, one
switch at t = 1, tf = 2), so a first ``toc solve`` shows what a right answer
looks like.
"""

from __future__ import annotations

import re
from pathlib import Path

from ..errors import InputError

TEMPLATE = """\
# A minimum-time problem for toc: find the control u(t) within its bounds that
# takes the system from `initial` to `final` in the shortest time tf.
#
#   toc check {file}     # the derived equations (nothing is solved)
#   toc solve {file}     # the answer: writes results/{name}.h5
#   toc plot results/{name}.h5
#
# This one is the double integrator: a unit mass at position x with velocity v,
# pushed by a force u with |u| <= 1, from rest at x = 1 to rest at x = 0.  The
# answer is bang-bang: u = -1 until t = 1, then u = +1; tf = 2.
# Edit the keys below for your own system (docs/guide.md, "Problem file", lists
# every key).

name: {name}                  # names the result file; letters, digits, _ and -
title: Double integrator, rest to rest (tf = 2)

states: [x, v]                # the state vector, in this order
controls: [u]

dynamics:                     # dx/dt of every state: expressions in the states,
  x: v                        # controls and constants (+ - * / **, sin, cos, exp,
  v: u                        # sqrt, sign, pi, ...); never run as code

bounds:                       # [lower, upper] of every control
  u: [-1, 1]

initial: {{x: 1, v: 0}}         # x(0): every state
final: {{x: 0, v: 0}}           # x(tf): a state left out is free at tf

solver:
  tf0: 5                      # first guess of tf: longer than the answer is safe

# Optional:
# constants: {{m: 1}}           # numbers used by name in the dynamics
# units: {{x: m, v: m/s, u: N, t: s}}     # axis labels of `toc plot`
# literature:                 # known answers, shown by `toc compare`
#   - {{method: "Closed form", tf: 2, source: "u = -1 then +1", expect: true}}
"""


def template_path(name: str) -> Path:
    """The file ``toc init NAME`` writes: NAME.yaml (NAME itself when it ends in .yaml/.yml)."""
    p = Path(name)
    return p if p.suffix in (".yaml", ".yml") else p.with_name(p.name + ".yaml")


def problem_name(path: Path) -> str:
    """The ``name:`` of the template: the file's stem made a valid problem name."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", path.stem).strip("_") or "my_problem"


def write_template(name: str) -> Path:
    """Write the commented template problem to NAME.yaml; never over an existing file.

    Raises InputError (exit 2) when the file exists or cannot be written."""
    if not str(name).strip():
        raise InputError("NAME", "must be a file name, e.g. toc init my_problem")
    path = template_path(name)
    text = TEMPLATE.format(name=problem_name(path), file=path)
    try:
        with open(path, "x", encoding="utf-8") as fh:       # "x": fails if the file exists
            fh.write(text)
    except FileExistsError:
        raise InputError("NAME", f"{path} already exists; choose another name or remove it") from None
    except OSError as exc:
        raise InputError("NAME", f"cannot write {path}: {exc.strerror or exc}") from None
    return path
