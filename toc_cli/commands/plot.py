"""``toc plot RESULT.h5``: figures for a paper (PNG, PDF or SVG; no display needed).

Files are named after the problem (``robot_arm_states.png``, ...), so that
several results can be plotted into one folder:

* ``NAME_states``: one panel per state, start and target marked (Figs 5, 6, 9, 11, 12);
* ``NAME_controls``: one panel per control, bounds dashed;
* ``NAME_phase_plane``: x2 against x1 of a two-state system (Fig. 3);
* ``NAME_iterations_controls``: the controls at the first, a middle and the
  last iteration of the Fig. 1 loop, with the final bang-bang answer (Figs 3–4);
* ``NAME_convergence``: tf and cumulative wall time against BVP attempt (Fig. 2);
* ``NAME_R_history``: the diagonal of R against accepted iteration (Fig. 7);
* ``NAME_switching_functions``: σ per control with the switch times;
* ``NAME_friction_force``: for problems with sign(), the friction terms with
  their eq. 32 smoothing (Fig. 10);
* ``NAME_tf_map`` (sweep files): tf over the grid, with the grid points and the
  curves where the number of switches changes.

Time is physical (t, with the ``units`` attribute of ``/trajectory/t`` when the
problem file gives ``units.t``; no unit otherwise) unless ``normalized``; then
t/tf.  Labels use the ``units`` attribute of a dataset where the file has one
(one string, or one per column).
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from ..errors import InputError
from ..io.output import stored_problem

#: File formats ``--format`` accepts (each written by matplotlib's Agg, PDF or SVG backend).
FORMATS = ("png", "pdf", "svg")
#: Resolution of raster output (dots per inch) unless ``--dpi`` says otherwise.
DEFAULT_DPI = 150
#: Smallest and largest ``--dpi`` accepted: below, text is unreadable; above, files get huge.
DPI_RANGE = (50, 1200)
#: Width of every figure (inches): the text width of a two-column paper.
FIG_WIDTH = 7.0
#: Height of a one-panel figure (inches).
FIG_HEIGHT = 3.4
#: Height of one row of panels (inches) in the figures with one panel per state or control.
PANEL_HEIGHT = 1.45
#: Height added to a figure of panels for its title, time label and legend (inches).
PANEL_EXTRA = 1.0
#: Panels stacked in one column up to this count; more go into two columns.
MAX_ONE_COLUMN = 3
#: Size of the phase-plane figure (inches): near square, the legend below.
PHASE_SIZE = (5.0, 5.2)
#: Size of the sweep map (inches).
MAP_SIZE = (6.0, 5.4)
#: Matplotlib settings of every figure: fonts sized for a printed page at FIG_WIDTH.
STYLE = {"font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "legend.fontsize": 8,
         "figure.titlesize": 10, "xtick.labelsize": 8, "ytick.labelsize": 8, "lines.linewidth": 1.3,
         "legend.frameon": False}
#: Opacity of the grid lines (0 transparent, 1 opaque): light, so that the curves stand out.
GRID_ALPHA = 0.3
#: Number of filled contour levels of the tf map of a two-key sweep.
SWEEP_LEVELS = 20
#: Colour of the lines where the switch count changes on the tf map (visible on viridis).
SWITCH_COLOUR = "C3"
#: Every how many filled levels of the tf map a contour line gets a number.
SWEEP_LABEL_EVERY = 4
#: v⁺ of a sign(v) argument that the result does not store (eq. 32; 1 leaves κ = k).
DEFAULT_VPLUS = 1.0
#: Significant digits of the coefficients in the friction-term legend.
LABEL_DIGITS = 4
#: Unit of time when ``/trajectory/t`` has no ``units`` attribute: none (the problem file
#: gave no ``units.t``; a label then reads "t", not "t (s)").
TIME_UNIT = None
#: The convergence figure's tf axis is logarithmic when its largest tf is more than this
#: many times its smallest (after tf0 doublings, a linear axis flattens the loop's descent).
LOG_TF_RATIO = 10.0
#: |v| at most this fraction of max |v| along a trajectory is round-off of v = 0: at the
#: ends of the trajectory sign(v) there takes the sign of the nearest arc (else 0).
ZERO_SPEED_RTOL = 1e-8
#: Markers of the start x(0) and the target x(tf).
START_MARK = {"marker": "o", "color": "k", "ms": 5, "ls": "none", "zorder": 5}
TARGET_MARK = {"marker": "*", "color": "C3", "ms": 10, "ls": "none", "zorder": 5}
#: Colours of the arc kinds in the arcs figure (singular arcs, e.g. the Dubins car's S).
ARC_COLOURS = {"upper": "C3", "lower": "C0", "singular": "C2", "interior": "C4"}
#: Style of the final bang-bang control drawn over the loop's iterations.
FINAL_STYLE = {"color": "k", "lw": 0.9, "alpha": 0.8}
#: Greek letter names that state and control names may use (drawn as the letter).
GREEK = frozenset("alpha beta gamma delta epsilon zeta eta theta iota kappa lambda mu nu xi pi rho "
                  "sigma tau upsilon phi chi psi omega Gamma Delta Theta Lambda Xi Pi Sigma Phi Psi "
                  "Omega".split())
#: A name such as x1, rho, theta_dot or q2_ddot: letters, optional digits, optional _dot/_ddot.
_NAME = re.compile(r"^([A-Za-z]+?)_?(\d*)(_dot|_ddot)?$")
#: Readable forms of the grid keys of a sweep, by their first part (KEY=initial.x1 ...).
KEY_FORMS = {"initial": "{}(0)", "final": "{}(t_f)"}


# --------------------------------------------------------------------------- labels


def _text(v) -> str:
    """A string attribute or dataset element as str (h5py gives bytes or str)."""
    return v.decode() if isinstance(v, bytes) else str(v)


def _names(ds, default):
    """The ``names`` attribute of a dataset as a list of str, else ``default``."""
    names = ds.attrs.get("names")
    return [_text(n) for n in np.atleast_1d(names)] if names is not None else default


def _units(ds, n: int) -> list:
    """Per-column units from a dataset's ``units`` attribute (one string for all
    columns or one per column); None where the file gives none."""
    u = ds.attrs.get("units") if ds is not None else None
    if u is None:
        return [None] * n
    u = [_text(x) or None for x in np.atleast_1d(u)]
    if len(u) == 1:
        return u * n
    return u if len(u) == n else [None] * n


def tex(name: str, math: bool = True) -> str:
    """A state or control name as mathtext: x1 → $x_{1}$, rho_dot → $\\dot{\\rho}$.

    Names that do not look like a symbol are returned unchanged.
    """
    m = _NAME.match(name)
    if not m:
        return name
    base, digits, dots = m.groups()
    s = f"\\{base}" if base in GREEK else (base if len(base) == 1 else f"\\mathrm{{{base}}}")
    if dots:
        s = f"\\{dots[1:]}{{{s}}}"
    if digits:
        s = f"{s}_{{{digits}}}"
    return f"${s}$" if math else s


def _with_unit(label: str, unit) -> str:
    return f"{label} ({unit})" if unit else label


def _valid_mathtext(s: str) -> bool:
    from matplotlib.mathtext import math_to_image

    try:
        math_to_image(s, io.BytesIO())
    except ValueError:
        return False
    return True


# --------------------------------------------------------------------------- options and files


def check_options(fmt: str, dpi) -> tuple[str, int]:
    """``--format`` and ``--dpi`` checked: (format, dots per inch); InputError (exit 2) if bad."""
    f = str(fmt).lower().lstrip(".")
    if f not in FORMATS:
        raise InputError("--format", f"must be {', '.join(FORMATS[:-1])} or {FORMATS[-1]}, got {fmt!r}")
    if dpi is None:
        return f, DEFAULT_DPI
    try:
        d = int(str(dpi))
    except ValueError:
        d = None
    if d is None or not DPI_RANGE[0] <= d <= DPI_RANGE[1]:
        raise InputError("--dpi",
                         f"must be a whole number from {DPI_RANGE[0]} to {DPI_RANGE[1]}, got {dpi!r}")
    return f, d


def _file_stem(name: str) -> str:
    """The problem name made safe as the start of a file name."""
    return re.sub(r"[^\w.-]+", "_", name).strip("._") or "result"


def _save(fig, f: Path, dpi: int) -> Path:
    fig.savefig(f, dpi=dpi, format=f.suffix[1:])
    return f


def _style():
    import matplotlib

    return matplotlib.rc_context(STYLE)


def _figure(size):
    from matplotlib.figure import Figure

    return Figure(figsize=size, layout="constrained")


def _legend_below(fig, handles, labels, ncols=None):
    """One legend for the whole figure, under the axes (never on the data)."""
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncols=ncols or min(len(handles), 3))


# --------------------------------------------------------------------------- result files


@dataclass
class ResultView:
    """An open result file and how to draw its time axis."""

    h5: h5py.File
    normalized: bool = False
    name: str = ""
    tf: float = np.nan
    problem: object = None
    settings: dict = field(default_factory=dict)

    def __post_init__(self):
        self.name = _text(self.h5.attrs.get("problem", Path(self.h5.filename).stem))
        self.tf = float(self.h5.attrs.get("tf", np.nan))
        if "problem_yaml" in self.h5.attrs:
            try:
                self.problem, self.settings = stored_problem(self.h5)
            except Exception:                           # a figure, never fatal
                self.problem = None

    def time(self, t, tf=None):
        """Time axis values: t itself, or t/tf when normalized (tf: the curve's own end)."""
        t = np.asarray(t, float)
        end = float(tf) if tf is not None else (t[-1] if t.size else 1.0)
        return t / end if self.normalized and end > 0 else t

    @property
    def time_unit(self) -> str | None:
        """The unit of time the file gives, or None."""
        ds = self.h5["trajectory"]["t"] if "trajectory" in self.h5 else None
        return _units(ds, 1)[0] or TIME_UNIT

    @property
    def time_label(self) -> str:
        return "normalized time t/tf" if self.normalized else _with_unit("t", self.time_unit)

    def title(self, what: str) -> str:
        unit = f" {self.time_unit}" if self.time_unit else ""
        tf = f", tf = {self.tf:.8g}{unit}" if np.isfinite(self.tf) else ""
        return f"{self.name}: {what}{tf}"

    def trajectory(self, group="trajectory"):
        """t, states, controls, their names and their units of a trajectory group."""
        g = self.h5[group] if group in self.h5 else self.h5["loop"]["trajectory"]
        X, U = g["states"][()], g["controls"][()]
        sn = _names(g["states"], [f"x{i + 1}" for i in range(X.shape[1])])
        cn = _names(g["controls"], [f"u{i + 1}" for i in range(U.shape[1])])
        return g["t"][()], X, U, (sn, cn), (_units(g["states"], len(sn)), _units(g["controls"], len(cn)))

    def ends(self, X):
        """x(0) and x(tf) per state: the problem's (None where the target is free);
        without a readable problem, the trajectory's start and no targets."""
        if self.problem is not None and len(self.problem.initial) == X.shape[1]:
            return list(self.problem.initial), list(self.problem.final)
        return list(X[0]), [None] * X.shape[1]

    def control_names(self, m: int) -> list[str]:
        cn = [_text(c) for c in self.h5.attrs.get("controls", [])]
        return cn if len(cn) == m else [f"u{i + 1}" for i in range(m)]


def plot_result(path, out_dir=None, fmt: str = "png", dpi=None, normalized: bool = False) -> list[Path]:
    """Write the figures of one result (or sweep) file; return their paths.

    Parameters
    ----------
    path : path of a ``toc solve`` result or a ``toc sweep`` file.
    out_dir : folder of the figures (default: the result's path without suffix).
    fmt : ``png``, ``pdf`` or ``svg``.
    dpi : resolution of PNG files (default :data:`DEFAULT_DPI`).
    normalized : time axis t/tf instead of physical time.
    """
    fmt, dpi = check_options(fmt, dpi)
    path = Path(path)
    out_dir = Path(out_dir) if out_dir else path.with_suffix("")
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise InputError("", f"{path}: not a toc result file ({exc})") from None
    if _text(h5.attrs.get("kind", "")) == "sweep":
        h5.close()
        return plot_sweep(path, out_dir, fmt, dpi)
    out_dir.mkdir(parents=True, exist_ok=True)
    with h5, _style():
        view = ResultView(h5, normalized)
        stem = _file_stem(view.name)
        return [_save(fig, out_dir / f"{stem}_{key}.{fmt}", dpi) for key, fig in draw_figures(view).items()]


def draw_figures(view: ResultView) -> dict:
    """The figures of a result, by file key (``states``, ``controls``, ...); those
    the file has no data for are left out."""
    figs = {}
    with _style():
        for key, draw in (("states", _states_figure), ("controls", _controls_figure),
                          ("phase_plane", _phase_plane_figure), ("iterations_controls", _iterations_figure),
                          ("convergence", _convergence_figure), ("R_history", _R_history_figure),
                          ("switching_functions", _switching_figure), ("friction_force", _friction_figure),
                          ("arcs", _arcs_figure), ("constraints", _constraints_figure)):
            fig = draw(view)
            if fig is not None:
                figs[key] = fig
    return figs


# --------------------------------------------------------------------------- trajectory figures


def _panels(n: int):
    """A figure of ``n`` panels sharing the time axis: one column up to MAX_ONE_COLUMN,
    else two filled column by column (positions left, rates right for the usual
    state order); returns the figure and the list of the ``n`` axes."""
    ncols = 1 if n <= MAX_ONE_COLUMN else 2
    nrows = -(-n // ncols)
    fig = _figure((FIG_WIDTH, PANEL_HEIGHT * nrows + PANEL_EXTRA))
    grid = fig.subplots(nrows, ncols, squeeze=False, sharex=True)
    axes = [grid[k % nrows, k // nrows] for k in range(n)]
    for ax in grid.flat:
        if not any(ax is a for a in axes):
            fig.delaxes(ax)
    for col in range(ncols):
        bottom = axes[min(n - 1, (col + 1) * nrows - 1)]
        bottom.xaxis.set_tick_params(labelbottom=True)
    for ax in axes:
        ax.grid(alpha=GRID_ALPHA)
    return fig, axes


def _finish_panels(fig, axes, view: ResultView, what: str) -> None:
    """Time label under the panels of the bottom row, the title over the figure."""
    nrows = -(-len(axes) // (1 if len(axes) <= MAX_ONE_COLUMN else 2))
    for k in range(nrows - 1, len(axes), nrows):
        axes[k].set_xlabel(view.time_label)
    fig.suptitle(view.title(what))


def _symbol_ylabel(ax, name: str, unit) -> None:
    """A panel's y label: the symbol upright and horizontal, or vertical with its unit."""
    if unit:
        ax.set_ylabel(_with_unit(tex(name), unit))
    else:
        ax.set_ylabel(tex(name), rotation=0, ha="right", va="center", labelpad=8)


def _states_figure(view: ResultView):
    """One panel per state with x(0) and the target x(tf) marked (Figs 5, 6, 9, 11, 12)."""
    if "trajectory" not in view.h5:
        return None
    t, X, _, (sn, _), (su, _) = view.trajectory()
    x0, xf = view.ends(X)
    # the clock state of a time-varying problem (t' = 1) is the time axis itself
    shown = len(sn) - (view.problem is not None and view.problem.time_varying and len(sn) == view.problem.n)
    fig, axes = _panels(shown)
    T = view.time(t)
    for i, ax in enumerate(axes):
        ax.plot(T, X[:, i], color="C0", label="state")
        ax.plot(T[0], x0[i], **START_MARK, label="start x(0)")
        if xf[i] is not None:
            ax.plot(T[-1], xf[i], **TARGET_MARK, label="target x(tf)")
        else:
            ax.set_title("free at tf", loc="right", fontsize=7)
        _symbol_ylabel(ax, sn[i], su[i])
    handles = {lab: h for ax in axes for h, lab in zip(*ax.get_legend_handles_labels())}
    _legend_below(fig, list(handles.values()), list(handles.keys()))
    _finish_panels(fig, axes, view, "states")
    return fig


def _controls_figure(view: ResultView):
    """One panel per control, bounds dashed (Figs 5, 6, 9, 11, 12)."""
    if "trajectory" not in view.h5:
        return None
    t, _, U, (_, cn), (_, cu) = view.trajectory()
    bounds = np.asarray(view.h5.attrs.get("bounds", np.zeros((0, 2))))
    fig, axes = _panels(len(cn))
    T = view.time(t)
    for i, ax in enumerate(axes):
        ax.step(T, U[:, i], where="post", color="C0", zorder=3, label="control")
        if i < len(bounds):
            for b in bounds[i]:
                ax.axhline(b, color="0.45", ls="--", lw=0.8, zorder=1, label="bounds")
        _symbol_ylabel(ax, cn[i], cu[i])
    h, lab = axes[0].get_legend_handles_labels()
    _legend_below(fig, h[:2], lab[:2])
    _finish_panels(fig, axes, view, "controls")
    return fig


def _phase_plane_figure(view: ResultView):
    """x2 against x1 of a two-state system: final, loop and warm start, start and target (Fig. 3)."""
    if "trajectory" not in view.h5:
        return None
    _, X, _, (sn, _), (su, _) = view.trajectory()
    if X.shape[1] != 2:
        return None
    h5 = view.h5
    fig = _figure(PHASE_SIZE)
    ax = fig.subplots()
    ax.plot(X[:, 0], X[:, 1], color="C0", label=f"final, tf = {view.tf:.6g}")
    if "loop" in h5 and "trajectory" in h5["loop"]:
        L = h5["loop"]["trajectory"]["states"][()]
        ax.plot(L[:, 0], L[:, 1], "--", color="C1",
                label=f"loop (Fig. 1), tf = {float(h5.attrs.get('tf_loop', np.nan)):.6g}")
    if "warm_start" in h5:
        W = h5["warm_start"]["states"][()]
        tf0 = float(h5["warm_start"].attrs.get("tf", np.nan))
        ax.plot(W[:, 0], W[:, 1], ":", color="C2", label=_warm_label(h5["warm_start"], tf0))
    x0, xf = view.ends(X)
    ax.plot(*x0, **START_MARK, label="start x(0)")
    if None not in xf:
        ax.plot(*xf, **TARGET_MARK, label="target x(tf)")
    ax.set_xlabel(_with_unit(tex(sn[0]), su[0]))
    ax.set_ylabel(_with_unit(tex(sn[1]), su[1]))
    ax.grid(alpha=GRID_ALPHA)
    ax.set_title(f"{view.name}: phase plane")
    _legend_below(fig, *ax.get_legend_handles_labels(), ncols=2)
    return fig


def _warm_label(g, tf0: float) -> str:
    """Legend of the warm start: what it is, and so why it need not end at the target."""
    what = _text(g["states"].attrs.get("description", "")) if "states" in g else ""
    if "direct candidate" in what:
        return f"warm start: the direct candidate's path stretched to tf0 = {tf0:.6g}"
    return (f"warm start: the linear model's minimum-energy path at tf0 = {tf0:.6g}\n"
            "(unbounded control, soft terminal weight: it ends near the target, not at it)")


def _arcs_figure(view: ResultView):
    """The first two states against each other, coloured by the kind (lower, upper,
    singular) of the arc of the first control that has a singular arc: for the Dubins
    car, the path in the plane with its C and S segments.  Only answers with singular arcs."""
    import json

    if "trajectory" not in view.h5 or "summary" not in view.h5.attrs:
        return None
    s = json.loads(_text(view.h5.attrs["summary"]))
    kinds = s.get("arc_kinds") or {}
    control = next((c for c, k in kinds.items() if "singular" in k or "interior" in k), None)
    t, X, _, (sn, _), (su, _) = view.trajectory()
    if control is None or X.shape[1] < 2:
        return None
    edges = [0.0, *s["switch_times"][control], s["tf"]]
    fig = _figure(PHASE_SIZE)
    ax = fig.subplots()
    seen = set()
    for k, kind in enumerate(kinds[control]):
        on = (t >= edges[k]) & (t <= edges[k + 1])
        value = s["arc_values"][control][k]
        law = "argmin H" if kind == "interior" else f"{tex(control)}ˢ(x, p)"
        shown = f"{value:g}" if value is not None else law
        label = None if kind in seen else (f"{kind} {'arc' if kind in ('singular', 'interior') else 'bound'} "
                                           f"({tex(control)} = {shown})")
        seen.add(kind)
        ax.plot(X[on, 0], X[on, 1], "-", color=ARC_COLOURS[kind], lw=2.0, label=label)
    x0, xf = view.ends(X)
    ax.plot(x0[0], x0[1], **START_MARK, label="start")
    if xf[0] is not None and xf[1] is not None:
        ax.plot(xf[0], xf[1], **TARGET_MARK, label="target")
    ax.set_xlabel(_with_unit(tex(sn[0]), su[0]))
    ax.set_ylabel(_with_unit(tex(sn[1]), su[1]))
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=GRID_ALPHA)
    ax.set_title(view.title(f"arcs of {tex(control)}"))
    _legend_below(fig, *ax.get_legend_handles_labels(), ncols=2)
    return fig


def _iterations_figure(view: ResultView):
    """The controls at the first, a middle and the last accepted iteration of the
    Fig. 1 loop, with the final bang-bang control over them (Figs 3–4)."""
    if "snapshots" not in view.h5:
        return None
    g = view.h5["snapshots"]
    stf, grid, ctl = g["tf"][()], g["t_norm"][()], g["controls"][()]
    last = len(stf) - 1
    picks = sorted({0, last // 2, last})
    what = {0: "first", last // 2: "middle", last: "last"}
    m = ctl.shape[1]
    cn = view.control_names(m)
    final = view.trajectory() if "trajectory" in view.h5 else None
    fig, axes = _panels(m)
    for j, ax in enumerate(axes):
        for k, st in zip(picks, ("dotted", "dashed", "solid")):
            ax.plot(view.time(grid * stf[k], stf[k]), ctl[k, j], ls=st,
                    label=f"{what[k]} loop iteration ({k + 1} of {last + 1}), tf = {stf[k]:.6g}")
        if final is not None:
            ax.step(view.time(final[0]), final[2][:, j], where="post", **FINAL_STYLE,
                    label=f"final bang-bang answer, tf = {view.tf:.6g}")
        _symbol_ylabel(ax, cn[j], None)
    _legend_below(fig, *axes[0].get_legend_handles_labels(), ncols=2)
    _finish_panels(fig, axes, view, "controls along the Fig. 1 loop")
    return fig


# --------------------------------------------------------------------------- loop figures


def _convergence_figure(view: ResultView):
    """tf and cumulative wall time against BVP attempt, the final tf marked (Fig. 2)."""
    if "iterations" not in view.h5:
        return None
    it = view.h5["iterations"][()]
    if not len(it):
        return None
    fig = _figure((FIG_WIDTH, FIG_HEIGHT))
    ax = fig.subplots()
    k = np.arange(1, len(it) + 1)
    ok = it["success"]
    ax.plot(k[ok], it["tf"][ok], "o-", ms=3, color="C0", label="tf of an accepted solve")
    ax.plot(k[~ok], it["tf"][~ok], "x", color="C3", label="tf of a failed attempt")
    if np.isfinite(view.tf):
        ax.axhline(view.tf, color="C2", ls="--", lw=1, label=f"final answer, tf = {view.tf:.8g}")
    tfs = np.asarray(it["tf"], float)
    tfs = tfs[np.isfinite(tfs) & (tfs > 0)]
    if tfs.size and tfs.max() > LOG_TF_RATIO * tfs.min():
        ax.set_yscale("log")                  # tf0 doublings: the descent stays readable
    ax.set_xlabel("BVP attempt of the Fig. 1 loop")
    ax.set_ylabel(_with_unit("tf", view.time_unit) + (" (log scale)" if ax.get_yscale() == "log" else ""))
    ax.grid(alpha=GRID_ALPHA)
    ax2 = ax.twinx()
    ax2.plot(k, np.cumsum(it["seconds"]), color="gray", lw=1, label="cumulative wall time (right axis)")
    ax2.set_ylabel("cumulative wall time (s)")
    ax.set_title(view.title("convergence of the loop"))
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    _legend_below(fig, h1 + h2, l1 + l2, ncols=2)
    return fig


def _R_history_figure(view: ResultView):
    """The diagonal of R against accepted iteration, given two or more controls and iterations (Fig. 7)."""
    h5 = view.h5
    if not ("R_history" in h5 and h5["R_history"].shape[1] > 1 and h5["R_history"].shape[0] > 1):
        return None
    Rh = h5["R_history"][()]
    fig = _figure((FIG_WIDTH, FIG_HEIGHT))
    ax = fig.subplots()
    cn = view.control_names(Rh.shape[1])
    for j in range(Rh.shape[1]):
        ax.semilogy(np.arange(1, len(Rh) + 1), Rh[:, j], "o-", ms=3, label=f"R for {tex(cn[j])}")
    ax.set_xlabel("accepted iteration of the Fig. 1 loop")
    ax.set_ylabel("diagonal of R (eq. 23)")
    ax.grid(alpha=GRID_ALPHA)
    ax.set_title(view.title("energy weights"))
    _legend_below(fig, *ax.get_legend_handles_labels(), ncols=len(cn))
    return fig


def _switching_figure(view: ResultView):
    """One panel per control: σ scaled to max |σ| = 1, the switch times dotted."""
    h5 = view.h5
    if not ("verification" in h5 and "sigma" in h5["verification"]):
        return None
    v = h5["verification"]
    ts, sig = v["t_sigma"][()], v["sigma"][()]
    cn = view.control_names(sig.shape[1])
    fig, axes = _panels(sig.shape[1])
    for j, ax in enumerate(axes):
        scale = np.max(np.abs(sig[:, j])) or 1.0
        ax.plot(view.time(ts), sig[:, j] / scale, color="C0", label="switching function σ (scaled)")
        ax.axhline(0, color="k", lw=0.6)
        if cn[j] in v.get("switch_times", {}):
            for s in v["switch_times"][cn[j]][()]:
                ax.axvline(view.time(s, ts[-1]), color="C3", lw=0.8, ls=":", label="switch time")
        ax.set_ylabel(f"σ for {tex(cn[j])}")
    handles = {lab: h for ax in axes for h, lab in zip(*ax.get_legend_handles_labels())}
    _legend_below(fig, list(handles.values()), list(handles.keys()))
    _finish_panels(fig, axes, view, "switching functions and switch times")
    return fig


# --------------------------------------------------------------------------- friction


def sign_held(v) -> np.ndarray:
    """sign(v) along a trajectory, with round-off of v = 0 treated as 0.

    |v| ≤ ZERO_SPEED_RTOL·max|v| counts as v = 0.  Such samples at the start or
    the end of the trajectory (a target v(tf) = 0, reached up to ±1e-12) take
    the sign of the nearest arc instead of the sign of the round-off (which drew
    a spike at t = tf); inside the trajectory they give 0.
    """
    v = np.asarray(v, float)
    tiny = np.abs(v) <= ZERO_SPEED_RTOL * (np.max(np.abs(v)) if v.size else 0.0)
    s = np.sign(np.where(tiny, 0.0, v))
    good = np.flatnonzero(~tiny)
    if good.size:
        s[:good[0]] = s[good[0]]
        s[good[-1] + 1:] = s[good[-1]]
    return s


def _friction_curve(grp, c_f, v_f, kappa=None):
    """t and the term c(x)·sign(v) along a trajectory group (eq. 32 smoothing when ``kappa``)."""
    t, X = grp["t"][()], grp["states"][()]
    cols = list(X.T)
    v = np.broadcast_to(np.asarray(v_f(*cols), float), t.shape)
    c = np.broadcast_to(np.asarray(c_f(*cols), float), t.shape)
    s = sign_held(v) if kappa is None else (2 / np.pi) * np.arctan(kappa * v)
    return t, c * s


def _friction_figure(view: ResultView):
    """Every term c(x)·sign(v) of the dynamics along the final trajectory (true sign)
    and the loop's (eq. 32 smoothing (2/π)·atan(k·v⁺·v)) (Fig. 10)."""
    from matplotlib.lines import Line2D

    from ..model.pmp import sign_arguments, sign_expressions
    from ..model.problem import DEFAULT_SIGN_K

    p, h5 = view.problem, view.h5
    if p is None or "trajectory" not in h5 or not sign_arguments(p):
        return None
    k = float(view.settings.get("sign_k") or p.sign_k or DEFAULT_SIGN_K)
    vplus = view.settings.get("vplus", {})
    loop = h5["loop"]["trajectory"] if "loop" in h5 and "trajectory" in h5["loop"] else None
    fig = _figure((FIG_WIDTH, FIG_HEIGHT + 0.4))
    ax = fig.subplots()
    handles = []
    for n, (g, c_f, v_f, label) in enumerate(_friction_terms(p, sign_expressions(p))):
        col = f"C{n % 10}"
        t, y = _friction_curve(h5["trajectory"], c_f, v_f)
        handles.append(ax.plot(view.time(t), y, "-", color=col, label=label)[0])
        if loop is not None:
            t, y = _friction_curve(loop, c_f, v_f, k * float(vplus.get(str(g), DEFAULT_VPLUS)))
            ax.plot(view.time(t), y, "--", color=col, lw=1.0)
    styles = [Line2D([], [], color="k", ls="-", label="true sign (final answer)")]
    if loop is not None:
        styles.append(Line2D([], [], color="k", ls="--", lw=1.0, label="eq. 32 smoothing (loop)"))
    ax.set_xlabel(view.time_label)
    ax.set_ylabel("friction term of the state derivative")
    ax.grid(alpha=GRID_ALPHA)
    ax.set_title(view.title("friction terms"))
    hs = handles + styles
    _legend_below(fig, hs, [h.get_label() for h in hs], ncols=2)
    return fig


def _constraints_figure(view: ResultView):
    """Each constraint item's constrained quantity along the answer, with its limits as
    dashed lines and the intervals where it is active (boundary arcs, touch points)
    shaded, from ``/constraints`` (toc_cli.check.constraints)."""
    from ..lazy import sympy as sp

    from ..model.constraints import split_chain

    p, h5 = view.problem, view.h5
    if p is None or not p.path_constraints or "constraints" not in h5 or "trajectory" not in h5:
        return None
    rows = h5["constraints"][()]
    items = {}
    for r in rows:
        if not bool(r["final"]):
            items.setdefault(_text(r["key"]), (_text(r["text"]), []))[1].append(_text(r["active"]))
    t, X, U, _, _ = view.trajectory()
    names = {**{s: sp.Symbol(s, real=True) for s in p.states}, **{c: sp.Symbol(c, real=True) for c in p.controls}}
    fig, axes = _panels(len(items))
    for ax, (key, (text, active)) in zip(axes, items.items()):
        parts, _ = split_chain(text, key)
        sides = [_side(part, names, p) for part in parts]
        for side, e in zip(parts, sides):
            if e.is_number:
                ax.axhline(float(e), color="C3", ls="--", lw=1.0)
            else:
                fn = sp.lambdify([*names.values()], e, "numpy")
                y = np.broadcast_to(np.asarray(fn(*X.T, *U.T), float), t.shape)
                ax.plot(view.time(t, view.tf), y, "-", color="C0", lw=1.4)
        for spans in active:
            for span in filter(None, (s.strip() for s in spans.split(","))):
                a, _, b = span.partition("-")
                a, b = float(a), float(b or a)
                if b - a > 1e-9 * max(view.tf, 1.0):
                    ax.axvspan(view.time(a, view.tf), view.time(b, view.tf), color="C1", alpha=0.18, lw=0)
                else:
                    ax.axvline(view.time(a, view.tf), color="C1", alpha=0.6, lw=1.0)
        ax.set_title(text, fontsize="small")
        ax.grid(alpha=GRID_ALPHA)
    _finish_panels(fig, axes, view, "path constraints (limits dashed, active intervals shaded)")
    return fig


def _side(text: str, names: dict, p):
    """One operand of a constraint's text, parsed as the problem parses it (constants and
    definitions substituted)."""
    import sympy as sp

    from ..model.expr import parse_expression

    base = {**names, **{k: sp.Float(v) for k, v in p.constants.items()}, **dict(p.definitions)}
    return parse_expression(text, "constraints", base)


def _friction_terms(p, sign_args):
    """(v, c(x) and v(x) as numpy functions, mathtext legend label) for every
    nonzero coefficient c(x) of sign(v) in the dynamics."""
    import sympy as sp

    names = {s: tex(str(s), math=False) for s in p.x_syms}
    terms = []
    for i, e in enumerate(p.dynamics):
        for g in sign_args:
            s_ = sp.Dummy("s")
            c = sp.simplify(sp.diff(e.subs(sp.sign(g), s_), s_))
            if c == 0:
                continue
            cn = sp.N(c, LABEL_DIGITS)
            coef = sp.latex(cn, symbol_names=names)
            coef = f"({coef})" if isinstance(cn, sp.Add) else coef
            label = (f"${coef}\\,\\mathrm{{sign}}({sp.latex(g, symbol_names=names)})$ in "
                     f"$\\mathrm{{d}}{tex(p.states[i], math=False)}/\\mathrm{{d}}t$")
            if not _valid_mathtext(label):
                label = f"{sp.sstr(cn * sp.sign(g))} in d{p.states[i]}/dt"
            terms.append((g, sp.lambdify(p.x_syms, c, "numpy"), sp.lambdify(p.x_syms, g, "numpy"), label))
    return terms


# --------------------------------------------------------------------------- sweeps


def key_label(key: str, unit=None) -> str:
    """A sweep's grid key readable: initial.x1 → $x_{1}(0)$, constants.mu → $\\mu$."""
    head, _, rest = key.partition(".")
    if head in KEY_FORMS and rest:
        label = f"${KEY_FORMS[head].format(tex(rest, math=False))}$"
    elif head == "constants" and rest:
        label = tex(rest)
    else:
        label = key
    return _with_unit(label, unit)


def _sweep_units(path, n: int) -> list:
    """The ``units`` attribute of each grid axis of a sweep file (None where absent)."""
    with h5py.File(path, "r") as h5:
        keys = sorted(h5["grid"], key=lambda s: int(s[4:]))
        return [_units(h5["grid"][k], 1)[0] for k in keys][:n]


def plot_sweep(path, out_dir=None, fmt: str = "png", dpi=None) -> list[Path]:
    """Write the tf map of a sweep file (``NAME_tf_map.FMT``); return its path in a list."""
    fmt, dpi = check_options(fmt, dpi)
    out_dir = Path(out_dir) if out_dir else Path(path).with_suffix("")
    with _style():
        fig, name = sweep_figure(path)
        out_dir.mkdir(parents=True, exist_ok=True)
        return [_save(fig, out_dir / f"{_file_stem(name)}_tf_map.{fmt}", dpi)]


def sweep_figure(path):
    """(Figure, problem name) of a sweep: a contour map of tf for two keys, a line for one."""
    from .sweep import read_sweep

    r = read_sweep(path)
    with h5py.File(path, "r") as h5:
        r["time_unit"] = _units(h5["tf"], 1)[0] if "tf" in h5 else None
    axes = [(_text(k), v) for k, v in r["axes"]]

    if len(axes) not in (1, 2):
        raise InputError("", f"{path}: a map needs one or two grid keys, the sweep has {len(axes)}")
    labels = [key_label(k, u) for (k, _), u in zip(axes, _sweep_units(path, len(axes)))]
    with _style():
        fig = _figure(MAP_SIZE if len(axes) == 2 else (FIG_WIDTH, FIG_HEIGHT))
        (_map_2d if len(axes) == 2 else _map_1d)(fig, r, axes, labels)
    return fig, _text(r["problem"])


def _sweep_arrays(r):
    """tf and the switch count over the grid, NaN where a point did not converge."""
    ok = np.asarray(r["status"]) == "converged"
    tf = np.where(ok, np.asarray(r["tf"], float), np.nan)
    nsw = np.where(ok, np.asarray(r["n_switches"], float), np.nan)
    return ok, tf, nsw


def _sweep_title(r, tf) -> str:
    lo, hi = (np.nanmin(tf), np.nanmax(tf)) if np.isfinite(tf).any() else (np.nan, np.nan)
    return f"{_text(r['problem'])}: minimum time over {tf.size} grid points (tf {lo:.4g} to {hi:.4g})"


def _map_2d(fig, r, axes, labels) -> None:
    """Filled contours of tf, the grid points, the lines where the switch count changes."""
    from matplotlib.lines import Line2D

    ok, tf, nsw = _sweep_arrays(r)
    (_, v0), (_, v1) = axes
    X, Y = np.meshgrid(v0, v1, indexing="ij")
    ax = fig.subplots()
    cs = ax.contourf(X, Y, tf, levels=SWEEP_LEVELS, cmap="viridis")
    lines = ax.contour(X, Y, tf, levels=cs.levels[::SWEEP_LABEL_EVERY], colors="k", linewidths=0.4)
    ax.clabel(lines, fontsize=7, fmt="%.3g")
    fig.colorbar(cs, ax=ax, label=_with_unit("minimum time tf", r.get("time_unit")))
    handles = [ax.plot(X.ravel(), Y.ravel(), ".", color="k", ms=2, label="grid point")[0]]
    if np.isfinite(nsw).any() and np.nanmax(nsw) > np.nanmin(nsw):
        levels = np.arange(np.nanmin(nsw), np.nanmax(nsw)) + 0.5
        sw = ax.contour(X, Y, nsw, levels=levels, colors=SWITCH_COLOUR, linewidths=1.4, linestyles="--")
        ax.clabel(sw, fontsize=7, fmt={lv: f"{lv - 0.5:.0f}|{lv + 0.5:.0f}" for lv in sw.levels})
        handles.append(Line2D([], [], color=SWITCH_COLOUR, ls="--", lw=1.4,
                              label="boundary of n and n+1 switches (label n|n+1)"))
    if (~ok).any():
        handles.append(ax.plot(X[~ok], Y[~ok], "x", color="C3", ms=5, label="not converged")[0])
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_title(_sweep_title(r, tf))
    _legend_below(fig, handles, [h.get_label() for h in handles], ncols=len(handles))


def _map_1d(fig, r, axes, labels) -> None:
    """tf against the one grid key, the switch count as a step on the right axis."""
    from matplotlib.ticker import MaxNLocator

    ok, tf, nsw = _sweep_arrays(r)
    (_, v), = axes
    ax = fig.subplots()
    hs = ax.plot(v, tf, "o-", ms=3, color="C0", label="minimum time tf (grid points)")
    if (~ok).any():
        hs += ax.plot(v[~ok], np.zeros((~ok).sum()) + np.nanmin(tf), "x", color="C3", label="not converged")
    ax2 = ax.twinx()
    hs += ax2.step(v, nsw, where="mid", color="gray", lw=1, label="number of switches (right axis)")
    ax2.set_ylabel("number of switches")
    ax2.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel(labels[0])
    ax.set_ylabel(_with_unit("minimum time tf", r.get("time_unit")))
    ax.grid(alpha=GRID_ALPHA)
    ax.set_title(_sweep_title(r, tf))
    _legend_below(fig, hs, [h.get_label() for h in hs])
