"""toc plot: file names, panels, formats, resolution, options and bad input."""

import shutil
import struct
import subprocess
import sys

import h5py
import numpy as np
import pytest
from inproc import toc

from toc_cli.commands.plot import (DEFAULT_DPI, ResultView, _panels, draw_figures, key_label, plot_result,
                                   sign_held, sweep_figure, tex)

DATA = __import__("pathlib").Path(__file__).parent / "data"
PROBLEMS = __import__("pathlib").Path(__file__).parents[1] / "problems"
PNG = b"\x89PNG\r\n\x1a\n"
#: The figures every converged result of a two-state, one-control problem has.
FIGURES = {"states", "controls", "phase_plane", "iterations_controls", "convergence", "switching_functions"}


def run(*args, timeout=300):
    return toc(*args, timeout=timeout)


@pytest.fixture(scope="module")
def di_result(tmp_path_factory):
    """One solve of the double integrator (states x, v; control u; about 2 s), for every test."""
    res = tmp_path_factory.mktemp("plot") / "di.h5"
    r = run("solve", DATA / "double_integrator.yaml", "-o", res, "--quiet", "--strategy", "paper")
    assert r.returncode == 0, r.stderr
    return res


def _png_size(path):
    """(width, height) in pixels from a PNG's IHDR chunk."""
    data = path.read_bytes()
    assert data[:8] == PNG
    return struct.unpack(">II", data[16:24])


def _figures(path, normalized=False):
    with h5py.File(path, "r") as h5:
        return draw_figures(ResultView(h5, normalized))


def test_files_named_after_the_problem(di_result, tmp_path):
    out = tmp_path / "figs"
    files = plot_result(di_result, out)
    assert {f.name for f in files} == {f"double_integrator_{k}.png" for k in FIGURES}
    other = tmp_path / "other.h5"
    shutil.copy(di_result, other)
    with h5py.File(other, "a") as h5:
        h5.attrs["problem"] = "other_problem"
    plot_result(other, out)                       # same folder: nothing of the first is overwritten
    names = {p.name for p in out.iterdir()}
    assert {f"double_integrator_{k}.png" for k in FIGURES} | {f"other_problem_{k}.png" for k in FIGURES} == names
    for p in out.iterdir():
        assert p.read_bytes()[:8] == PNG and p.stat().st_size > 5000


def test_one_panel_per_state_with_start_and_target(di_result):
    figs = _figures(di_result)
    states = figs["states"]
    assert len(states.axes) == 2
    assert [ax.get_ylabel() for ax in states.axes] == ["$x$", "$v$"]
    for ax in states.axes:
        markers = {line.get_marker() for line in ax.get_lines()}
        assert {"o", "*"} <= markers                  # start and target (both fixed here)
    assert states.axes[-1].get_xlabel() == "t"                 # the file gives no unit of time
    assert "double_integrator" in states.get_suptitle()
    assert len(figs["controls"].axes) == 1 and figs["controls"].axes[0].get_ylabel() == "$u$"


def test_panels_layout_for_many_states():
    fig, axes = _panels(7)                            # spacecraft slew: q1..q4, w1..w3
    assert len(fig.axes) == 7 and len(axes) == 7
    assert axes[0].get_subplotspec().colspan.start == 0 and axes[4].get_subplotspec().colspan.start == 1


def test_time_physical_by_default_normalized_on_request(di_result):
    phys = _figures(di_result)["states"].axes[0]
    norm = _figures(di_result, normalized=True)["states"].axes[0]
    assert phys.get_lines()[0].get_xdata()[-1] == pytest.approx(2.0, rel=1e-6)   # tf = 2 s
    assert norm.get_lines()[0].get_xdata()[-1] == pytest.approx(1.0)
    assert _figures(di_result, normalized=True)["states"].axes[-1].get_xlabel() == "normalized time t/tf"


def test_iterations_labels_and_final_overlay(di_result):
    ax = _figures(di_result)["iterations_controls"].axes[0]
    labels = [line.get_label() for line in ax.get_lines()]
    assert ax.get_ylabel() == "$u$"
    assert any(lab.startswith("last loop iteration") for lab in labels)
    assert any(lab.startswith("final bang-bang answer") for lab in labels)


def test_convergence_legend_has_wall_time_and_final_tf(di_result):
    fig = _figures(di_result)["convergence"]
    texts = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    assert any("cumulative wall time" in t for t in texts)
    assert any(t.startswith("final answer, tf = 2") for t in texts)
    assert not any(ax.get_legend() for ax in fig.axes)   # the legend is the figure's, below the axes


@pytest.mark.parametrize("fmt, magic", [("svg", b"<?xml"), ("pdf", b"%PDF")])
def test_formats(di_result, tmp_path, fmt, magic):
    files = plot_result(di_result, tmp_path, fmt=fmt)
    assert files and all(f.suffix == f".{fmt}" and f.read_bytes()[:len(magic)] == magic for f in files)
    if fmt == "svg":
        assert b"<svg" in files[0].read_bytes()[:2000]


@pytest.mark.slow
def test_cli_format_svg_and_dpi(di_result, tmp_path):
    r = run("plot", di_result, "-o", tmp_path / "svg", "--format", "svg")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "svg" / "double_integrator_states.svg").read_bytes()[:5] == b"<?xml"
    r = run("plot", di_result, "-o", tmp_path / "png", "--dpi", "200", "--normalized")
    assert r.returncode == 0, r.stderr
    w, h = _figures(di_result)["states"].get_size_inches() * 200
    assert _png_size(tmp_path / "png" / "double_integrator_states.png") == (round(w), round(h))


def test_default_dpi(di_result, tmp_path):
    f = next(f for f in plot_result(di_result, tmp_path) if f.name.endswith("_states.png"))
    w, _ = _figures(di_result)["states"].get_size_inches() * DEFAULT_DPI
    assert DEFAULT_DPI >= 150 and _png_size(f)[0] == round(w)


@pytest.mark.parametrize("args, option", [(["--format", "jpg"], "--format"), (["--dpi", "abc"], "--dpi"),
                                          (["--dpi", "0"], "--dpi")])
def test_bad_option_exit_2_one_line(di_result, tmp_path, args, option):
    r = run("plot", di_result, "-o", tmp_path, *args)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and option in r.stderr and "Traceback" not in r.stderr
    assert not list(tmp_path.iterdir())


def test_bytes_names_and_units_attributes(di_result, tmp_path):
    """Files whose strings are bytes (older h5py writers) or str, and units where given."""
    f = tmp_path / "bytes.h5"
    shutil.copy(di_result, f)
    with h5py.File(f, "a") as h5:
        h5.attrs["problem"] = np.bytes_(b"di_bytes")
        h5["trajectory/states"].attrs["names"] = np.array([b"x", b"v"])
        h5["trajectory/states"].attrs["units"] = np.array([b"m", b"m/s"])
        h5["trajectory/t"].attrs["units"] = "min"
    figs = _figures(f)
    assert [ax.get_ylabel() for ax in figs["states"].axes] == ["$x$ (m)", "$v$ (m/s)"]
    assert figs["states"].axes[-1].get_xlabel() == "t (min)"
    assert all(p.name.startswith("di_bytes_") for p in plot_result(f, tmp_path / "out"))


def test_sign_at_the_target_is_the_last_arc():
    """v(tf) = 0 reached up to round-off (-5e-12 on double_spring_mass): no spike at tf."""
    v = np.array([2.0, 1.0, 0.5, -4.8e-12])
    assert list(sign_held(v)) == [1, 1, 1, 1]
    assert list(sign_held(np.array([0.0, -1.0, -2.0]))) == [-1, -1, -1]
    assert list(sign_held(np.array([1.0, 0.0, -1.0]))) == [1, 0, -1]


def test_labels():
    assert tex("x1") == "$x_{1}$" and tex("rho_dot") == "$\\dot{\\rho}$" and tex("theta") == "$\\theta$"
    assert tex("a b") == "a b"
    assert key_label("initial.x1") == "$x_{1}(0)$" and key_label("final.v", "m/s") == "$v(t_f)$ (m/s)"
    assert key_label("solver.tf0") == "solver.tf0"


def _fake_sweep(path):
    """A 4 × 3 sweep file of the layout toc sweep writes, with 0, 1 and 2 switches."""
    with h5py.File(path, "w") as h5:
        h5.attrs.update({"kind": "sweep", "problem": "toy", "wall_seconds": 1.0, "backend": "local:1"})
        x, y = np.linspace(-1, 1, 4), np.linspace(0, 2, 3)
        for i, (key, v) in enumerate((("initial.x", x), ("initial.v", y))):
            h5.create_dataset(f"grid/axis{i}", data=v).attrs["key"] = key
        X, Y = np.meshgrid(x, y, indexing="ij")
        h5["tf"] = np.hypot(X, Y)
        h5["n_switches"] = np.minimum(np.round(np.hypot(X, Y)), 2).astype(int)
        for name in ("terminal_miss", "bvp_solves", "seconds"):
            h5[name] = np.zeros(X.shape)
        for name, val in (("status", "converged"), ("source", "full"), ("message", "")):
            h5.create_dataset(name, data=np.full(X.shape, val, dtype=object), dtype=h5py.string_dtype())


def test_sweep_map_named_and_labelled(tmp_path):
    _fake_sweep(tmp_path / "s.h5")
    files = plot_result(tmp_path / "s.h5", tmp_path / "out", fmt="svg")
    assert [f.name for f in files] == ["toy_tf_map.svg"]
    fig, name = sweep_figure(tmp_path / "s.h5")
    ax = fig.axes[0]
    assert name == "toy" and (ax.get_xlabel(), ax.get_ylabel()) == ("$x(0)$", "$v(0)$")
    texts = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    assert "grid point" in texts and any(t.startswith("boundary of n and n+1 switches") for t in texts)
    points = next(line for line in ax.get_lines() if line.get_label() == "grid point")
    assert len(points.get_xdata()) == 12


def test_plot_bad_file(tmp_path):
    bad = tmp_path / "x.h5"
    bad.write_text("not hdf5")
    r = run("plot", bad)
    assert r.returncode == 2 and "not a toc result file" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_friction_figure_without_spike(tmp_path):
    res = tmp_path / "dsm.h5"
    r = run("solve", PROBLEMS / "double_spring_mass.yaml", "-o", res, "--quiet")
    assert r.returncode == 0, r.stderr
    fig = _figures(res, normalized=True)["friction_force"]
    ax = fig.axes[0]
    final = [line for line in ax.get_lines() if line.get_linestyle() == "-"]
    assert len(final) == 2
    for line in final:
        y = line.get_ydata()
        assert y[-1] == pytest.approx(y[-2])          # the last arc's sign at tf, no spike
    assert fig.legends and not ax.get_legend()
