"""Self-describing HDF5 files: UTF-8 strings, descriptions, units, dimension labels, and
toc's readers on files whose strings come back as bytes (older files)."""

import json
import shutil

import h5py
import numpy as np
import pytest

from toc_cli.commands.batch import stored_summary
from toc_cli.commands.report import _kind, load_summary
from toc_cli.commands.batch import Execution
from toc_cli.commands.sweep import read_sweep, run_sweep
from toc_cli.io.h5meta import HDF5_OWN_ATTRS, as_text, decode_table
from toc_cli.io.output import read_result, stored_problem, write_result
from toc_cli.io.summary import make_summary
from toc_cli.io.verify_file import verify_file
from toc_cli.model.problem import problem_from_text
from toc_cli.settings import SolveOptions
from toc_cli.solve.pipeline import solve_problem

#: A small problem that writes every group: sign() (smoothed model), bang-bang, candidates,
#: multistart; the units include non-ASCII text.
TEXT = """
name: di_friction
title: Double integrator with Coulomb friction, µ = 0.2
states: [x, v]
controls: [u]
units: {x: m, v: m/s, u: m/s², t: s}
dynamics: {x: v, v: u - 0.2*sign(v)}
bounds: {u: [-1, 1]}
initial: {x: 1, v: 0}
final: {x: 0, v: 0}
solver: {tf0: 6}
"""
UNITS = {"x": "m", "v": "m/s", "u": "m/s²", "t": "s"}
#: Datasets whose units follow from the problem's: path -> expected ``units`` attribute.
EXPECTED_UNITS = {
    "trajectory/t": "s", "trajectory/states": ["m", "m/s"], "trajectory/controls": ["m/s²"],
    "loop/trajectory/t": "s", "warm_start/t": "s", "warm_start/states": ["m", "m/s"],
    "snapshots/tf": "s", "snapshots/controls": ["m/s²"], "verification/switch_times/u": "s",
    "verification/t_sigma": "s", "verification/miss_vector": ["m", "m/s"],
    "verification/smoothed_model/switch_times_u": "s",
    "bang_bang/u/values": "m/s²", "bang_bang/u/switches": "s",
}
#: Dimension labels of the multi-dimensional datasets.
EXPECTED_DIMS = {
    "snapshots/controls": ("iteration", "control", "sample"), "R_history": ("iteration", "control"),
    "trajectory/states": ("sample", "state"), "trajectory/controls": ("sample", "control"),
    "trajectory/costates": ("sample", "costate"), "verification/sigma": ("sample", "control"),
}


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    """One solve of :data:`TEXT` written as a result file."""
    out = tmp_path_factory.mktemp("out") / "di_friction.h5"
    opts = SolveOptions(multistart=2, workers=1)
    outcome = solve_problem(problem_from_text(TEXT), opts)
    write_result(out, outcome, make_summary(outcome, out, opts), opts)
    return out


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A two-point sweep of the double integrator with units."""
    d = tmp_path_factory.mktemp("sweep")
    src = d / "di.yaml"
    src.write_text(TEXT.replace("name: di_friction", "name: di").replace(" - 0.2*sign(v)", ""))
    out = d / "di_sweep.h5"
    run_sweep(src, ["initial.x=0.5:1:2"], out, run=Execution(workers=1), options=SolveOptions(strategy="paper"))
    return out


def _datasets(path):
    with h5py.File(path, "r") as h5:
        found = []
        h5.visititems(lambda name, obj: found.append(name) if isinstance(obj, h5py.Dataset) else None)
    return found


def _string_attrs(path):
    """(where, name, h5py string info) of every string attribute of toc's own."""
    out = []
    with h5py.File(path, "r") as h5:
        objs = [("/", h5)]
        h5.visititems(lambda name, obj: objs.append((name, obj)))
        for where, obj in objs:
            for k in obj.attrs:
                info = h5py.check_string_dtype(obj.attrs.get_id(k).dtype)
                if info is not None and k not in HDF5_OWN_ATTRS:
                    out.append((where, k, info))
    return out


def _string_fields(path):
    """(dataset, field or None, h5py string info) of every string dataset and compound string field."""
    out = []
    with h5py.File(path, "r") as h5:
        for name in _datasets(path):
            ds = h5[name]
            info = h5py.check_string_dtype(ds.dtype)
            if info is not None:
                out.append((name, None, info))
            for f in ds.dtype.names or ():
                info = h5py.check_string_dtype(ds.dtype[f])
                if info is not None:
                    out.append((name, f, info))
    return out


@pytest.mark.parametrize("which", ["result", "sweep"])
def test_every_string_is_utf8(which, request):
    path = request.getfixturevalue(which)
    attrs, fields = _string_attrs(path), _string_fields(path)
    assert attrs and fields
    bad = [(w, k, i) for w, k, i in attrs + fields if i.encoding != "utf-8" or i.length is not None]
    assert not bad


def test_strings_read_back_as_str(result, sweep):
    with h5py.File(result, "r") as h5:
        assert isinstance(h5.attrs["status"], str) and isinstance(h5.attrs["title"], str)
        assert "µ" in h5.attrs["title"]
        assert all(isinstance(n, str) for n in h5.attrs["states"])
        assert json.loads(h5.attrs["units"]) == UNITS
        assert all(isinstance(n, str) for n in h5["trajectory/states"].attrs["names"])
        assert isinstance(h5["trajectory/costates"].attrs["source"], str)
    r = read_result(result)
    assert all(isinstance(m, str) and m for m in r["iterations"]["message"])
    assert r["attrs"]["status"] == "converged"
    with h5py.File(sweep, "r") as h5:
        assert all(isinstance(s, str) for s in h5["status"].asstr()[()])
        assert list(h5.attrs["keys"]) == ["initial.x"]
    s = read_sweep(sweep)
    assert list(s["status"]) == ["converged", "converged"] and all(isinstance(v, str) for v in s["source"])


@pytest.mark.parametrize("which", ["result", "sweep"])
def test_every_dataset_is_described_and_labelled(which, request):
    path = request.getfixturevalue(which)
    names = _datasets(path)
    assert len(names) > 5
    with h5py.File(path, "r") as h5:
        for name in names:
            ds = h5[name]
            d = ds.attrs.get("description")
            assert isinstance(d, str) and d.endswith(".") and 10 < len(d) < 200, name
            labels = [dim.label for dim in ds.dims]
            assert all(labels), (name, labels)


def test_the_result_has_every_group(result):
    names = set(_datasets(result))
    for must in ("iterations", "candidates", "multistart", "verification/hamiltonian", "bang_bang/u/values",
                 "verification/smoothed_model/switch_times_u", "snapshots/controls", "loop/trajectory/t"):
        assert must in names


def test_units_where_given(result):
    with h5py.File(result, "r") as h5:
        for name, want in EXPECTED_UNITS.items():
            got = as_text(h5[name].attrs["units"])
            assert got == want, (name, got)
        assert "units" not in h5["trajectory/costates"].attrs        # no unit is invented
        assert "units" not in h5["snapshots/t_norm"].attrs
    p, _ = stored_problem(h5py.File(result, "r"))
    assert p.units == UNITS


def test_no_units_attribute_without_units(tmp_path):
    out = tmp_path / "di.h5"
    opts = SolveOptions(strategy="paper")
    outcome = solve_problem(problem_from_text(TEXT.replace("units: {x: m, v: m/s, u: m/s², t: s}\n", "")), opts)
    write_result(out, outcome, make_summary(outcome, out, opts), opts)
    with h5py.File(out, "r") as h5:
        assert json.loads(h5.attrs["units"]) == {}
        h5.visititems(lambda name, obj: pytest.fail(name) if "units" in obj.attrs else None)


def test_dimension_labels(result, sweep):
    with h5py.File(result, "r") as h5:
        for name, want in EXPECTED_DIMS.items():
            assert tuple(d.label for d in h5[name].dims) == want, name
        assert h5["snapshots/controls"].shape[1:] == (1, 201)
    with h5py.File(sweep, "r") as h5:
        assert [d.label for d in h5["tf"].dims] == ["initial.x"]
        assert as_text(h5["tf"].attrs["units"]) == "s" and as_text(h5["grid/axis0"].attrs["units"]) == "m"


def test_trajectory_grid_is_as_documented(result):
    """README: /trajectory/t is 2001 uniform points plus the switch times."""
    r = read_result(result)
    t = r["trajectory"]["t"]
    with h5py.File(result, "r") as h5:
        switches = h5["bang_bang/u/switches"][()]
    assert np.all(np.diff(t) > 0) and t[0] == 0
    assert np.allclose(np.union1d(np.linspace(0, t[-1], 2001), switches), t, rtol=0, atol=1e-12)


def _to_bytes_file(src, dst):
    """A copy of ``src`` whose string attributes are fixed-length bytes, as an older writer left them."""
    shutil.copy(src, dst)
    with h5py.File(dst, "a") as h5:
        objs = [h5]
        h5.visititems(lambda name, obj: objs.append(obj))
        for obj in objs:
            for k in list(obj.attrs):
                v = obj.attrs[k]
                if k in HDF5_OWN_ATTRS:
                    continue
                if isinstance(v, str):
                    obj.attrs[k] = np.bytes_(v.encode())
                elif isinstance(v, np.ndarray) and v.dtype == object:
                    obj.attrs[k] = np.array([s.encode() for s in v])
    return dst


def test_readers_accept_bytes_files(result, sweep, tmp_path):
    old = _to_bytes_file(result, tmp_path / "old.h5")
    with h5py.File(old, "r") as h5:
        assert isinstance(h5.attrs["problem_yaml"], bytes) and h5.attrs["states"].dtype.kind == "S"
        p, settings = stored_problem(h5)
    assert p.name == "di_friction" and p.units == UNITS and settings["options"]["multistart"] == 2
    r = read_result(old)
    assert r["attrs"]["status"] == "converged" and r["trajectory_names"]["states"] == ["x", "v"]
    assert r["trajectory_units"]["states"] == ["m", "m/s"]
    assert verify_file(old)["verified"]
    assert _kind(old) == "solve" and load_summary(old)["status"] == "converged"
    with h5py.File(old, "a") as h5:
        h5.attrs["content_hash"] = np.bytes_(b"abc")
    assert stored_summary(old, "abc")["status"] == "converged"
    old_sweep = _to_bytes_file(sweep, tmp_path / "old_sweep.h5")
    assert _kind(old_sweep) == "sweep"
    s = read_sweep(old_sweep)
    assert s["axes"][0][0] == "initial.x" and list(s["status"]) == ["converged", "converged"]


def test_decode_table():
    rows = np.array([(1, b"caf\xc3\xa9"), (2, b"")], dtype=[("n", "i4"), ("m", "S8")])
    got = decode_table(rows)
    assert list(got["m"]) == ["café", ""] and list(got["n"]) == [1, 2]
    vlen = np.array([(1, "é".encode())], dtype=[("n", "i4"), ("m", object)])
    assert decode_table(vlen)["m"][0] == "é"
