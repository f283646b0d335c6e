"""Command line: ``toc solve``, ``check``, ``table``, ``compare``, ``plot``, ``verify``,
``batch``, ``sweep`` and ``version``.

The CLI parses arguments into :class:`~toc_cli.settings.SolveOptions`, calls
the pipeline and renders; exit codes come from the result status:
0 converged (verified), 1 unverified or no solution, 2 bad input, 130 interrupted.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import time
import traceback
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Optional

# One BLAS thread per process, set before numpy is imported (a value the user set is kept):
# toc runs the direct candidate in a second process on the other core, and batch and
# sweep one worker per core, so OpenBLAS's own worker threads only spin on a core another
# process needs (a chain of 24 integrators: 22 s wall with them, 17 s without)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import typer
from typer.core import TyperGroup

from .. import __version__
from .. import classcode as _classcode
from ..scipy_import import install as _lighter_scipy_import

_lighter_scipy_import()                 # before anything imports scipy (toc_cli.scipy_import)
_classcode.install()                    # before toc's dataclasses are defined (toc_cli.classcode)

from ..errors import InputError, TocError
from ..io.summary import make_summary
from ..jsonout import dumps as strict_json
from ..settings import SolveOptions


def _seconds(value):
    """A ``--time-limit``: a finite number of seconds, at most deadline.MAX_SECONDS
    (click's range test lets NaN through: it compares false with its bounds)."""
    from ..deadline import MAX_SECONDS

    if value is not None and not (math.isfinite(value) and value <= MAX_SECONDS):
        raise typer.BadParameter(f"{value:g} is not a number of seconds in [0.1, {MAX_SECONDS:g}]")
    return value


def _no_metavar(option):
    if option is not None:
        option.metavar = ""
    return option


class _Group(TyperGroup):
    """The command group, whose ``--help`` options (its own and its commands') show no
    ``<bool>`` in the help: typer gives a flag a metavar unless told otherwise (toc's own
    flags say ``metavar=""``)."""

    def get_help_option(self, ctx):
        return _no_metavar(super().get_help_option(ctx))

    def get_command(self, ctx, name):
        command = super().get_command(ctx, name)
        if command is not None:
            _no_metavar(command.get_help_option(ctx))
        return command

    def main(self, *args, standalone_mode: bool = True, **kwargs):
        """As click's, but a usage error (an option out of its range, a missing argument,
        an unknown option) is one ``error:`` line on stderr, exit 2, like every other bad
        input (click's own is a usage block and a boxed message)."""
        if not standalone_mode:
            return super().main(*args, standalone_mode=False, **kwargs)
        from typer import _click

        try:
            rv = super().main(*args, standalone_mode=False, **kwargs)
        except _click.exceptions.ClickException as exc:
            hint = f" ({exc.ctx.command_path} --help)" if getattr(exc, "ctx", None) is not None else ""
            typer.echo(f"error: {exc.format_message().rstrip('.')}{hint}", err=True)
            sys.exit(exc.exit_code)
        except typer.Abort:
            typer.echo("error: aborted", err=True)
            sys.exit(1)
        except Exception as exc:                 # a bug of toc's, not of the input
            if os.environ.get("TOC_DEBUG"):
                raise
            where = traceback.extract_tb(exc.__traceback__)[-1]
            typer.echo(f"error: internal error ({type(exc).__name__}: {exc}, at {Path(where.filename).name}:"
                       f"{where.lineno}); TOC_DEBUG=1 shows the traceback", err=True)
            sys.exit(INTERNAL_ERROR)
        sys.exit(rv if isinstance(rv, int) else 0)



#: Exit status of an internal error (a bug of toc's; BSD's EX_SOFTWARE).
INTERNAL_ERROR = 70


app = typer.Typer(add_completion=False, pretty_exceptions_enable=False, invoke_without_command=True,
                  cls=_Group,
                  help="Time-optimal control with bounded controls (PMP + minimum-energy continuation).")
class _LazyConsole:
    """A rich Console made on first use: rich is imported only by the commands that print
    through it (``toc solve --json`` prints none of its lines)."""

    def __init__(self, **options):
        self._options, self._console = options, None

    @property
    def real(self):
        if self._console is None:
            from rich.console import Console

            self._console = Console(**self._options)
        return self._console

    def __getattr__(self, name):
        return getattr(self.real, name)


def _unwrapped(console):
    """The rich Console itself (rich's own classes want one, not a proxy)."""
    return console.real if isinstance(console, _LazyConsole) else console


#: Messages on stderr.  No console of the CLI reads rich markup: messages carry user text
#: (YAML keys, file names, expressions such as ``[-1]``) that markup would swallow; the
#: colours come from Text styles (:func:`_say`).
err = _LazyConsole(stderr=True, highlight=False, soft_wrap=True, markup=False)
#: Line output on stdout: never wrapped (a pipe would otherwise get 80 columns and split
#: numbers from their labels).
out_lines = _LazyConsole(highlight=False, soft_wrap=True, markup=False)


def _say(style: str, head: str, rest: str = "") -> None:
    """One line on stderr: ``head`` in ``style``, then ``rest`` as plain text (never markup)."""
    from rich.text import Text

    err.print(Text.assemble((head, style), rest))


def table_console() -> Console:
    """Console of a table on stdout: COLUMNS when set, else the terminal's width, else 80
    (rich's own rule); no markup (cells hold user text).  See :func:`print_table`."""
    from rich.console import Console

    return Console(highlight=False, markup=False)


def print_table(console: Console, table: Table) -> None:
    """``table`` when its columns fit the console's width (text columns wrap in it); when
    even their narrowest layout does not, every row as a block of ``column  value`` lines
    under the row's first cell.  Nothing is cut either way."""
    from rich.measure import Measurement
    from rich.text import Text

    need = Measurement.get(console, console.options.update_width(10 ** 6), table).minimum
    if need <= console.width:
        console.print(table)
        return
    if table.title:
        console.print(table.title)
    heads = [str(c.header) for c in table.columns]
    cells = [list(c.cells) for c in table.columns]
    w = max(map(len, heads[1:]), default=0)
    for r in range(table.row_count):
        first = str(cells[0][r])
        if first:
            console.print(Text(f"{heads[0]} {first}", style="bold"))
        for k in range(1, len(heads)):
            v = str(cells[k][r])
            if v and v != "—":
                console.print(Text(f"  {heads[k]:<{w}}  {v}", overflow="fold"))
    if table.caption:
        console.print(table.caption)




def _print_version(value: bool) -> None:
    if value:
        typer.echo(__version__)
        raise typer.Exit(0)


@app.callback()
def _main(ctx: typer.Context,
          version: Annotated[bool, typer.Option("--version", callback=_print_version, is_eager=True,
                                                metavar="",
                                                help="Print the version and exit.")] = False):
    """Time-optimal control with bounded controls (PMP + minimum-energy continuation)."""
    if ctx.invoked_subcommand is None:            # bare `toc`: the help, exit 0
        typer.echo(ctx.get_help())
        raise typer.Exit(0)


def _options(strategy: str, **fields) -> SolveOptions:
    """SolveOptions from the command line (``--strategy`` checked here)."""
    if strategy not in SolveOptions.STRATEGIES:
        raise InputError("--strategy", f"must be fast or paper, got {strategy!r}")
    return SolveOptions(strategy=strategy, **fields)


def _fail(exc: TocError) -> None:
    prefix = "error" if exc.exit_code == 2 else "no solution"
    _say("red", f"{prefix}:", f" {exc}")
    raise typer.Exit(exc.exit_code)


def _sigterm(signum, frame):
    raise KeyboardInterrupt


@contextmanager
def _sigterm_interrupts():
    """SIGTERM raises KeyboardInterrupt inside the block (so it ends like Ctrl-C)."""
    old = signal.signal(signal.SIGTERM, _sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


class Progress:
    """Live view of the Fig. 1 loop on stderr."""

    def __init__(self, problem, quiet: bool):
        self.problem = problem
        self.quiet = quiet
        self.t0 = time.perf_counter()
        self.rows: list = []
        self.candidates: list = []             # CandidateRow, as each is evaluated
        if quiet:
            self.live = None
        else:
            from rich.live import Live

            self.live = Live(self._render(), console=_unwrapped(err), refresh_per_second=8, transient=False)

    def __enter__(self):
        if self.live:
            self.live.__enter__()
        return self

    def __exit__(self, *a):
        if self.live:
            self.live.__exit__(*a)
            if not err.is_terminal:
                err.line()              # the final frame ends without a newline there

    def _render(self):
        from rich.console import Group
        from rich.table import Table
        from rich.text import Text

        t = Table(title=Text(f"toc solve {self.problem.name}"), title_justify="left", expand=False)
        for c in ("n", "i", "tf", "δ", "nodes", "residual", "R", ""):
            t.add_column(c, justify="right")
        for a in self.rows[-12:]:
            mark = Text("✓", "green") if a.success else Text("✗", "red")
            R = ", ".join(f"{r:.3g}" for r in a.R)
            t.add_row(str(a.n), str(a.i), f"{a.tf:.6f}", f"{a.delta:.2e}", str(a.nodes),
                      f"{a.max_residual:.1e}", R, mark)
        ok = [a for a in self.rows if a.success]
        tf_best = f"{ok[-1].tf:.6f}" if ok else "—"
        t.caption = Text(f"{len(self.rows)} BVP solves, best feasible tf = {tf_best}, "
                         f"{time.perf_counter() - self.t0:.1f} s")
        t.caption_justify = "left"
        # the candidates under the table, not in its caption (which is cut at the table's width):
        # each line whole, wrapped at the terminal's width
        lines = [Text.assemble(("✓", "green") if c.accepted else ("✗", "red"),
                               f" candidate {c.source}: tf = {c.tf:.10g}, {c.necessary}"
                               + (f" ({c.reason})" if c.reason and c.reason not in c.necessary else ""),
                               style="dim")
                 for c in self.candidates]
        for ln in lines:                   # (the console's soft wrap would let the live display crop them)
            ln.no_wrap, ln.overflow = False, "fold"
        return Group(t, *lines)

    def __call__(self, item):
        """A BVP attempt of the loop, or an evaluated candidate (CandidateRow)."""
        from ..solve.result import CandidateRow

        (self.candidates if isinstance(item, CandidateRow) else self.rows).append(item)
        if self.live:
            self.live.update(self._render())


def default_output(problem_path: str, name: str) -> Path:
    return Path("results") / f"{name}.h5"


@app.command()
def solve(
    problem: Annotated[Path, typer.Argument(help="Problem YAML file.")],
    output: Annotated[Optional[Path], typer.Option("-o", "--output",
                                                   help="Result HDF5 file (default results/NAME.h5).")] = None,
    as_json: Annotated[bool, typer.Option("--json", metavar="",
                                          help="Print one JSON summary object on stdout (the progress display and the answer line are off).")] = False,
    set_: Annotated[Optional[list[str]], typer.Option("--set",
                                                      help="Override a YAML value: KEY=VALUE (dotted key, repeatable).")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", metavar="",
                                        help="No live progress display and no candidate lines; the one-line answer stays.")] = False,
    no_finish: Annotated[bool, typer.Option("--no-finish", metavar="",
                                            help="Stop after the Fig. 1 loop (no exact bang-bang finish).")] = False,
    multistart: Annotated[int, typer.Option("--multistart", min=1,
                                            help="Number of starts of the global search (1 = the loop's only).")] = 1,
    seed: Annotated[int, typer.Option("--seed", help="Random seed of the multistart.")] = 0,
    workers: Annotated[Optional[int], typer.Option("--workers", min=1,
                                                   help="Processes for the multistart (default: cores).")] = None,
    strategy: Annotated[str, typer.Option("--strategy",
                                          help="fast (step growth + early hand-off to the finish) or paper (the verbatim Fig. 1 loop).")] = "fast",
    time_limit: Annotated[Optional[float], typer.Option("--time-limit", min=0.1, callback=_seconds,
                                                        help="Seconds the solve may take (default: solver.time_limit, 600); then status timeout, exit 1, the best result so far written.")] = None,
):
    """Solve a time-optimal control problem and write the HDF5 result."""
    from ..background import when_waiting
    from ..io.files import check_writable
    from ..model.problem import load_problem
    from ..solve.pipeline import solve_problem

    overrides = list(set_ or [])
    try:
        opts = _options(strategy, finish=not no_finish, multistart=multistart, seed=seed, workers=workers,
                        overrides=tuple(overrides), time_limit=time_limit)
        prob = load_problem(problem, overrides, snapshot=True)
        out = output or default_output(str(problem), prob.name)
        check_writable(out, inputs=(problem,))
    except TocError as exc:
        _fail(exc)
    when_waiting("toc_cli.io.output")          # h5py, while the loop waits for the direct candidate
    old = signal.signal(signal.SIGTERM, _sigterm)
    try:
        outcome, failure = _solve_live(solve_problem, prob, opts, quiet or as_json)
        # (after the live display has drawn its last frame: the message is the last line)
        if failure is not None:
            _failed(prob, failure, as_json)
        if outcome is None:
            _say("yellow", "interrupted before the first feasible solution; nothing written")
            raise typer.Exit(130)
        _print_warnings(outcome.warnings)
        summary = make_summary(outcome, out, opts)
        _write(out, outcome, summary, opts)
    finally:
        signal.signal(signal.SIGTERM, old)
    _report(outcome, summary, out, quiet, as_json)
    _DONE["quick_exit"] = True           # the result file is written and closed
    raise typer.Exit(outcome.status.exit_code)


def _solve_live(solve_problem, prob, opts, quiet: bool):
    """(SolveOutcome or None, TocError or None): the solve under the live display; None and
    None when it was interrupted before its first feasible solution."""
    outcome = failure = None
    with Progress(prob, quiet) as prog:
        try:
            outcome = solve_problem(prob, opts, on_attempt=prog)
        except KeyboardInterrupt:
            pass
        except TocError as exc:
            failure = exc
    return outcome, failure


def _failed(prob, failure, as_json: bool) -> None:
    """A solve that ended in a TocError: one JSON object on stdout (``--json``), the error line."""
    if as_json:                   # a JSON reader still gets one object on stdout
        sys.stdout.write(strict_json({"problem": prob.name, "status": getattr(failure, "status", "failed"),
                                      "message": str(failure), "tf": None, "output": None}) + "\n")
    _fail(failure)


def _write(out, outcome, summary: dict, opts) -> None:
    """Write the result file, not interrupted by SIGTERM; on a disk error the summary goes
    to stdout (exit 1)."""
    from ..io.output import write_result

    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        write_result(out, outcome, summary, opts)
    except KeyboardInterrupt:
        raise typer.Exit(130)
    except OSError as exc:
        # the disk filled up or went away during the solve: keep the answer on stdout
        _say("red", "error:", f" --output: cannot write {out}: {exc.strerror or exc}; "
                              f"the summary follows on stdout")
        sys.stdout.write(strict_json(summary) + "\n")
        raise typer.Exit(1)


def _print_warnings(warnings) -> None:
    """``warning:`` lines, each text once (a later stage may repeat an earlier one's note)."""
    for w in dict.fromkeys(warnings):
        _say("yellow", "warning:", f" {w}")


def _arc_notes(summary: dict) -> list[str]:
    """Lines on the answer's singular arcs and non-unique controls."""
    notes = []
    for c, kinds in (summary.get("arc_kinds") or {}).items():
        edges = [0.0, *summary["switch_times"][c], summary["tf"]]
        for k, kind in enumerate(kinds):
            if kind == "singular":
                v = summary["arc_values"][c][k]
                law = f"{v:g}" if v is not None else "its singular law u(x, p) (toc check prints it)"
                notes.append(f"singular arc: {c} = {law} on [{edges[k]:.10g}, {edges[k + 1]:.10g}]")
            elif kind == "interior":
                notes.append(f"interior arc: {c} = argmin of H inside its bounds (toc check prints the law) "
                             f"on [{edges[k]:.10g}, {edges[k + 1]:.10g}]")
            elif kind == "constant":
                notes.append(f"constant arc: {c} = {summary['arc_values'][c][k]:g} on "
                             f"[{edges[k]:.10g}, {edges[k + 1]:.10g}] (inside its bounds, chosen by the finish: "
                             f"a non-unique control, or a singular arc's value)")
    for c in summary.get("non_unique_controls") or []:
        notes.append(f"{c} is non-unique: it does not set tf (σ ≡ 0); the answer gives it a feasible "
                     f"bang-bang control with {len(summary['switch_times'][c])} switches")
    return notes


def _report(outcome, summary: dict, out, quiet: bool, as_json: bool) -> None:
    """The one-line answer on stderr (or the failure), and the JSON summary on stdout."""
    loop = outcome.loop
    if outcome.status == "failed" or (outcome.status == "timeout" and summary.get("tf") is None):
        _say("red", "no solution:", f" {outcome.message}")
    elif outcome.status == "timeout" and not as_json:
        _say("yellow", "timeout", f": tf = {summary['tf']:.10g} → {out}: {outcome.message}")
    elif outcome.status == "unverified" and not as_json:
        _say("yellow", "unverified", f": tf = {summary['tf']:.10g} → {out}: {outcome.message}")
    elif outcome.final is None and not as_json:           # interrupted: the loop's best so far
        tf = summary.get("tf")
        _say("yellow", f"{outcome.status}",
             f": best feasible tf = {tf if tf is None else format(tf, '.10g')} "
                                            f"→ {out}: {outcome.message}")
    elif not as_json:
        fin = outcome.final
        finish = f"{fin.finish}: {fin.finish_reason}" if fin.finish_reason else str(fin.finish)
        loop_tf = f"{loop.tf:.8g}" if loop.tf is not None else "none"
        _say("green", f"{outcome.status}",
             f": tf = {summary['tf']:.10g} (source {fin.source}; loop {loop_tf}, "
                                           f"{loop.bvp_solves} BVP solves; finish {finish}; terminal miss "
                                           f"{fin.replay.terminal_miss:.1e}) in {outcome.seconds:.1f} s → {out}")
        for other in outcome.others:                  # another extremal: the user should know
            err.print(f"  note: {other.source} finishes at {other.tf:.8g}, the answer at {fin.tf:.8g}",
                      markup=False, highlight=False)

        for note in _arc_notes(summary):
            err.print(f"  {note}")

    if as_json:
        sys.stdout.write(strict_json(summary) + "\n")


@app.command()
def check(
    problem: Annotated[Path, typer.Argument(help="Problem YAML file.")],
    set_: Annotated[Optional[list[str]], typer.Option("--set",
                                                      help="Override a YAML value: KEY=VALUE.")] = None,
    no_singular: Annotated[bool, typer.Option("--no-singular", metavar="",
                                              help="Skip the singular-arc analysis (symbolic; seconds per control on large dynamics).")] = False,
):
    """Validate a problem; print the Hamiltonian, costate equations and control law, then
    the singular-arc analysis (a status line on the terminal says which control it derives)."""
    from rich.console import Console

    from ..model.problem import load_problem
    from .check import describe

    try:
        prob = load_problem(problem, list(set_ or []))
        describe(prob, Console(highlight=False, soft_wrap=not sys.stdout.isatty()), singular=not no_singular,
                 status=(lambda text: err.status(text, spinner="dots")) if err.is_terminal else None)
    except TocError as exc:
        _fail(exc)



@app.command()
def table(
    results: Annotated[list[Path], typer.Argument(help="Result HDF5 files.")],
):
    """Print tf_loop, literature values and solve statistics of result files."""
    from .report import result_table

    try:
        print_table(table_console(), result_table(results))
    except TocError as exc:
        _fail(exc)


@app.command()
def compare(
    problems: Annotated[Optional[list[Path]],
                        typer.Argument(help="Problem files (default problems/*.yaml).")] = None,
    results: Annotated[Path, typer.Option("--results",
                                          help="Directory of result files (reused when current).")] = Path("results"),
    junit: Annotated[Optional[Path], typer.Option("--junit",
                                                  help="Also write a JUnit XML report (one testcase per problem file) for CI.")] = None,
):
    """Literature values next to toc's results; writes results/compare.md and compare.json.
    Exit 1 if a problem did not converge or missed its expected value (expect: true)."""
    from ..io.files import atomic_text, check_writable
    from .batch import batch_failed, junit_xml
    from .report import (compare_json_rows, compare_markdown, compare_records, compare_rows, compare_table,
                         solve_or_reuse)

    paths = list(problems) if problems else sorted(Path("problems").glob("*.yaml"))
    if not paths:
        _fail(InputError("", "no problem files given and none in problems/"))
    console = table_console()
    t0 = time.perf_counter()
    try:
        if junit is not None:
            check_writable(junit)
        summaries = [solve_or_reuse(p, results, err) for p in paths]
    except TocError as exc:
        _fail(exc)
    rows = compare_rows(summaries)
    print_table(console, compare_table(rows))
    atomic_text(results / "compare.md", compare_markdown(rows))
    atomic_text(results / "compare.json", strict_json({"rows": compare_json_rows(rows)}, indent=1) + "\n")
    records = compare_records(paths, summaries)
    if junit is not None:
        atomic_text(junit, junit_xml(records, time.perf_counter() - t0, suite="toc compare"))
    for r in records:
        if r["status"] != "converged":
            _say("red", r["status"], f": {r['name']} ({r['path']}) {r['message']}")
    raise typer.Exit(1 if batch_failed(records) else 0)


@app.command()
def plot(
    result: Annotated[Path, typer.Argument(help="Result HDF5 file.")],
    out: Annotated[Optional[Path], typer.Option("-o", "--output",
                                                help="Directory for the figures (default: the result's path without .h5).")] = None,
    fmt: Annotated[str, typer.Option("--format", metavar="png|pdf|svg",
                                     help="File format of the figures.")] = "png",
    dpi: Annotated[Optional[str], typer.Option("--dpi", metavar="N",
                                               help="Resolution of PNG figures in dots per inch (default 150).")] = None,
    normalized: Annotated[bool, typer.Option("--normalized", metavar="",
                                             help="Time axis t/tf instead of physical time t.")] = False,
):
    """Write the figures of a result, named after the problem (NAME_states.png, NAME_controls.png, ...),
    or the tf map of a sweep file (NAME_tf_map.png)."""
    from .plot import plot_result

    try:
        files = plot_result(result, out, fmt=fmt, dpi=dpi, normalized=normalized)
    except TocError as exc:
        _fail(exc)
    for f in files:
        typer.echo(str(f))


@app.command()
def verify(
    result: Annotated[Path, typer.Argument(help="Result HDF5 file written by toc solve.")],
    time_limit: Annotated[Optional[float], typer.Option("--time-limit", min=0.1, callback=_seconds,
                                                        help="Seconds the replay may take (default: verify.replay_max_seconds); past it the control is NOT verified.")] = None,
):
    """Replay a result's control through the original dynamics; exit 1 if it misses
    (or the replay reaches its bound of steps or seconds)."""
    from ..io.verify_file import verify_file

    try:
        rep = verify_file(result, time_limit=time_limit)
    except TocError as exc:
        _fail(exc)
    miss = rep["stopped"] if rep["stopped"] else f"terminal miss = {rep['terminal_miss']:.3e}"
    if "max_violation" in rep:
        miss += f", max constraint violation = {rep['max_violation']:.1e}"
    if "terminal_miss_double" in rep:
        miss += f" in ball arithmetic (rounded to double, the switch times miss by {rep['terminal_miss_double']:.1e})"
    status = _stored_status(result)
    # the replay checks reaching the target (and the constraints) only: a solve that did not
    # meet the necessary conditions stays what it said
    solved = (f"; the solve's status is {status}: the replay does not check the necessary conditions"
              if rep["verified"] and status not in ("", "converged") else "")
    out_lines.print(
        f"{rep['problem']}: tf = {rep['tf']:.12g}, control = {rep['control']}, "
        f"{miss} ({'verified' if rep['verified'] else 'NOT verified'}{solved})", markup=False)
    raise typer.Exit(0 if rep["verified"] else 1)


def _stored_status(result: Path) -> str:
    """The status a result file's solve wrote ('' where it cannot be read)."""
    import h5py

    try:
        with h5py.File(result, "r") as f:
            v = f.attrs.get("status", "")
    except OSError:
        return ""
    return v.decode() if isinstance(v, bytes) else str(v)


@app.command()
def batch(
    paths: Annotated[list[Path], typer.Argument(help="Problem files or directories of them.")],
    output: Annotated[Path, typer.Option("-o", "--output",
                                         help="Directory for the result files and summary.json.")] = Path("results"),
    workers: Annotated[Optional[int], typer.Option("--workers", min=1,
                                                   help="Problems solved at once (default: cores).")] = None,
    scheduler: Annotated[Optional[str], typer.Option("--scheduler",
                                                     help="Dask scheduler address, e.g. tcp://127.0.0.1:8786.")] = None,
    timeout: Annotated[Optional[float], typer.Option("--timeout", min=0.1,
                                                     help="Seconds allowed per problem.")] = None,
    retries: Annotated[int, typer.Option("--retries", min=0,
                                         help="Reruns of a problem whose worker died.")] = 1,
    set_: Annotated[Optional[list[str]], typer.Option("--set",
                                                      help="Override a YAML value in every problem: KEY=VALUE.")] = None,
    multistart: Annotated[int, typer.Option("--multistart", min=1,
                                            help="Starts of the global search per problem.")] = 1,
    no_finish: Annotated[bool, typer.Option("--no-finish", metavar="",
                                            help="Stop after the Fig. 1 loop.")] = False,
    strategy: Annotated[str, typer.Option("--strategy", help="fast or paper.")] = "fast",
    time_limit: Annotated[Optional[float], typer.Option("--time-limit", min=0.1, callback=_seconds,
                                                        help="Seconds each solve may take (status timeout; --timeout kills the process instead).")] = None,
    junit: Annotated[Optional[Path], typer.Option("--junit",
                                                  help="Also write a JUnit XML report (one testcase per problem file) for CI.")] = None,
):
    """Solve many problems; reuse current results; write DIR/summary.json. Exit 1 if any failed
    or missed its expected value (literature entry with expect: true)."""
    from .batch import Execution, batch_failed, problem_files, run_batch

    try:
        options = _options(strategy, finish=not no_finish, multistart=multistart, overrides=tuple(set_ or []),
                           time_limit=time_limit)
        total = len(problem_files(paths))
    except TocError as exc:
        _fail(exc)
    done = [0]

    def report(job, status):
        colour = {"converged": "green", "retry": "yellow"}.get(status, "red")
        rec = job.record or {}
        if status == "retry":
            msg = "worker died; retrying"
        else:
            done[0] += 1
            msg = rec.get("message", "")
        seconds = f"  [{rec.get('seconds', 0.0):.1f} s]" if status != "retry" and not rec.get("reused") else ""
        _say(colour, f"{status:>11}", f" {done[0]}/{total}: {job.name} ({job.path}) {msg}{seconds}")

    try:
        with _sigterm_interrupts():
            records = run_batch(paths, output, run=Execution(workers, scheduler, timeout, retries), options=options,
                                report=report, junit=junit)
    except KeyboardInterrupt:
        _say("yellow", "interrupted", f": finished results are kept; {output / 'summary.json'} lists them")
        raise typer.Exit(130)
    except TocError as exc:
        _fail(exc)
    print_table(table_console(), batch_table(records, output))
    raise typer.Exit(1 if batch_failed(records) else 0)


def batch_table(records: list[dict], output) -> Table:
    """The table after ``toc batch``: one row per problem; the message whole (it wraps in its
    column, the numbers never do)."""
    from rich.table import Table
    from rich.text import Text

    t = Table(title=Text(f"toc batch → {output}"), title_justify="left")
    for c in ("problem", "status", "tf", "terminal miss", "BVP solves", "seconds"):
        t.add_column(c, justify="left" if c in ("problem", "status") else "right", no_wrap=True)
    t.add_column("message", justify="left", overflow="fold", min_width=20)
    for r in records:
        tf, miss = r.get("tf"), r.get("terminal_miss")
        t.add_row(Text(r["name"]), Text(r["status"]), f"{tf:.10g}" if tf else "—",
                  f"{miss:.1e}" if miss is not None else "—", str(r.get("bvp_solves") or "—"),
                  f"{r.get('seconds', 0):.1f}", Text(r.get("message") or ""))
    return t


@app.command()
def sweep(
    problem: Annotated[Path, typer.Argument(help="Problem YAML file.")],
    grid: Annotated[list[str], typer.Option("--grid",
                                            help="KEY=START:STOP:COUNT, e.g. initial.x1=-5:5:21 (repeatable).")],
    output: Annotated[Optional[Path], typer.Option("-o", "--output",
                                                   help="Sweep HDF5 file (default results/NAME_sweep.h5).")] = None,
    workers: Annotated[Optional[int], typer.Option("--workers", min=1,
                                                   help="Processes (default: cores).")] = None,
    scheduler: Annotated[Optional[str], typer.Option("--scheduler", help="Dask scheduler address.")] = None,
    set_: Annotated[Optional[list[str]], typer.Option("--set",
                                                      help="Override a YAML value at every point: KEY=VALUE.")] = None,
    no_finish: Annotated[bool, typer.Option("--no-finish", metavar="",
                                            help="Stop after the Fig. 1 loop (no neighbour warm starts).")] = False,
    strategy: Annotated[str, typer.Option("--strategy", help="fast or paper.")] = "fast",
    time_limit: Annotated[Optional[float], typer.Option("--time-limit", min=0.1, callback=_seconds,
                                                        help="Seconds each point's full solve may take (default: solver.time_limit).")] = None,
):
    """Solve a problem over a grid of YAML values; write the map of tf to one HDF5 file."""
    import numpy as np

    from ..model.problem import load_problem
    from .batch import Execution
    from .sweep import run_sweep

    t0 = time.perf_counter()
    try:
        opts = _options(strategy, finish=not no_finish, time_limit=time_limit, overrides=tuple(set_ or ()))
        name = load_problem(problem, list(set_ or [])).name
    except TocError as exc:
        _fail(exc)
    out = output or Path("results") / f"{name}_sweep.h5"
    done = [0]

    def report(res, recs):
        done[0] += len(recs)
        total = int(np.prod(res.shape))
        ok = int(res.counts().get("converged", 0))
        nb = int(sum(str(s).startswith("neighbour") for s in res.source.ravel()))
        err.print(f"{done[0]}/{total} points done: {ok} converged, {nb} from a neighbour "
                  f"[{time.perf_counter() - t0:.1f} s]", highlight=False)

    try:
        with _sigterm_interrupts():
            res = run_sweep(problem, grid, out, run=Execution(workers, scheduler), options=opts, report=report)
    except KeyboardInterrupt:
        _say("yellow", "interrupted", f": the finished points are in {out}")
        raise typer.Exit(130)

    except TocError as exc:
        _fail(exc)
    c = res.counts()
    fin = res.tf[np.isfinite(res.tf)]
    rng = f"tf in [{fin.min():.6g}, {fin.max():.6g}]" if fin.size else "no tf"
    out_lines.print(
        f"{res.problem.name}: {int(np.prod(res.shape))} points, "
        + ", ".join(f"{v} {k}" for k, v in sorted(c.items()))
        + f"; {rng}; {res.wall:.1f} s on {res.backend} → {out}")
    raise typer.Exit(0 if c.get("converged", 0) == int(np.prod(res.shape)) else 1)


@app.command()
def init(
    name: Annotated[str, typer.Argument(help="Name of the new problem file (NAME.yaml).")],
):
    """Write a commented template problem file NAME.yaml (a double integrator, tf = 2) to edit;
    never over an existing file."""
    from .template import write_template

    try:
        path = write_template(name)
    except TocError as exc:
        _fail(exc)
    out_lines.print(f"wrote {path}: try `toc check {path}` and `toc solve {path}`")


cache_app = typer.Typer(help="The derivation cache: generated numeric functions kept between runs "
                             "(location: TOC_CACHE_DIR or the platform's user cache; TOC_CACHE=off turns it off).",
                        no_args_is_help=True)
app.add_typer(cache_app, name="cache")


@cache_app.command("info")
def cache_info(
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object on stdout.")] = False,
):
    """Where the cache is, whether it is on, its entries and size."""
    from .. import cache

    got = cache.info()
    if as_json:
        typer.echo(strict_json(got))
        return
    state = "on" if got["enabled"] else "off (TOC_CACHE)"
    typer.echo(f"{got['location']}: {state}; {got['entries']} entries, {got['bytes'] / 2**20:.2f} MiB "
               f"(bound {got['max_bytes'] / 2**20:.0f} MiB)")


@cache_app.command("clear")
def cache_clear():
    """Remove every entry (the next solve of each problem derives again)."""
    from .. import cache

    n = cache.clear()
    typer.echo(f"removed {n} entries from {cache.location()}")


@app.command()
def version():

    """Print the version."""
    typer.echo(__version__)


#: Set by a command whose results are all written and closed: the process may end
#: without the interpreter's teardown of sympy and scipy (about 0.2 s).
_DONE = {"quick_exit": False}


@contextmanager
def _only_invoked(first: list[str]):
    """The app with only the command that ``first`` (the first argument) names, while it
    runs: typer builds the click command of every registered command at each start, from
    their signatures and type hints (about 12 ms, every run), and one command needs only
    its own.  Anything else (an option, a name that is no command, no argument) keeps
    them all, so ``toc --help`` and an unknown command's error are unchanged."""
    from typer.main import get_command_name

    def name(c):
        return c.name or get_command_name(c.callback.__name__)

    if not isinstance(app, typer.Typer):        # (a test's stand-in for the app)
        yield
        return
    commands, groups = app.registered_commands, app.registered_groups
    word = first[0] if first else ""
    keep_c = [c for c in commands if name(c) == word]
    keep_g = [g for g in groups if g.name == word]
    if not (keep_c or keep_g):
        yield
        return
    app.registered_commands, app.registered_groups = keep_c, keep_g
    try:
        yield
    finally:
        app.registered_commands, app.registered_groups = commands, groups


def main():
    # floating-point warnings (an overflow in a trial step, a NaN the checks after it catch,
    # in toc's own code or in numpy's and scipy's) are events toc handles, not messages for
    # the user: a result is judged by its replay and its necessary conditions, never by the
    # absence of such a warning
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    try:
        with _only_invoked(sys.argv[1:2]):
            app()
    except KeyboardInterrupt:
        sys.exit(130)
    except SystemExit as exc:
        if not _DONE["quick_exit"]:
            raise
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        sys.stdout.flush()
        sys.stderr.flush()
        _classcode.save()
        os._exit(code)
    finally:
        _classcode.save()                   # the methods this run compiled, for the next one


if __name__ == "__main__":
    main()
