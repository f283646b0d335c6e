"""Self-describing HDF5: UTF-8 strings, descriptions, units and dimension labels.

Writers (``output.py``, ``sweep.py``, ``batch.py``) store every string
dataset, string field of a compound table and string attribute with
:data:`STR`, h5py's variable-length UTF-8 type, so that h5py 3 returns
``str`` for attributes and through ``Dataset.asstr()`` for datasets, and
other tools see UTF-8.  Every dataset gets a one-sentence ``description``
attribute, a ``units`` attribute where the problem file gives units, and a
label on each dimension.

Readers use :func:`as_text`, :func:`attr_text`, :func:`read_strings` and
:func:`decode_table`, which accept both these files and older ones whose
strings come back as ``bytes`` (fixed-length or ASCII strings, compound
string fields).
"""

from __future__ import annotations

from collections.abc import Sequence

import h5py
import numpy as np

#: h5py's variable-length UTF-8 string type: every string dataset, table field and attribute.
STR = h5py.string_dtype("utf-8")
#: Attributes that the HDF5 library writes itself (dimension labels, ASCII by the HDF5 API).
HDF5_OWN_ATTRS = frozenset({"DIMENSION_LABELS", "DIMENSION_LIST", "REFERENCE_LIST", "CLASS", "NAME"})
#: Encoding of strings in older files read as bytes (h5py writes UTF-8; ASCII is a subset).
ENCODING = "utf-8"


def _is_text_list(value) -> bool:
    return (isinstance(value, (list, tuple)) and len(value) > 0
            and all(isinstance(v, str) for v in value))


def set_attrs(obj, **attrs) -> None:
    """Set attributes of ``obj``; ``str`` and lists of ``str`` are stored as :data:`STR`.

    Parameters
    ----------
    obj : h5py.Group or h5py.Dataset or h5py.File
        Where the attributes go.
    **attrs
        Name → value; other values (numbers, arrays, bools) are stored as h5py
        stores them.
    """
    for key, value in attrs.items():
        if isinstance(value, str):
            obj.attrs.create(key, value, dtype=STR)
        elif _is_text_list(value):
            obj.attrs.create(key, np.array(list(value), dtype=object), dtype=STR)
        else:
            obj.attrs[key] = value


def dataset(group, name: str, data, doc: tuple[str, Sequence[str]], units=None,
            names: Sequence[str] | None = None):
    """Create ``group[name]`` with its ``doc`` = (description, dimension labels), ``units``
    and ``names``.

    Parameters
    ----------
    group : h5py.Group
        Parent group.
    name : str
        Dataset name.
    data : array_like
        The values.
    doc : (str, sequence of str)
        The description (one short sentence) and one label per dimension of ``data``
        (for example ``("sample", "state")``).
    units : str or sequence of str, optional
        One unit (for a one-quantity dataset) or one per column (aligned with
        ``names``, '' where unknown); not written when None.
    names : sequence of str, optional
        Names of the columns (the last dimension).
    dtype : optional
        Passed to ``create_dataset`` (:data:`STR` for string arrays).

    Returns
    -------
    h5py.Dataset
    """
    description, dims = doc
    # a string array (dtype object) is written as variable-length UTF-8 (STR)
    dtype = STR if isinstance(data, np.ndarray) and data.dtype == object else None
    ds = group.create_dataset(name, data=data, dtype=dtype)
    if len(dims) != ds.ndim:
        raise ValueError(f"{ds.name}: {len(dims)} dimension labels for {ds.ndim} dimensions")
    for i, label in enumerate(dims):
        ds.dims[i].label = label
    set_attrs(ds, description=description)
    if names is not None:
        set_attrs(ds, names=list(names))
    if units is not None:
        set_attrs(ds, units=units if isinstance(units, str) else list(units))
    return ds


def unit_list(units: dict, names: Sequence[str]) -> list[str] | None:
    """The unit of each name ('' where none is given), or None when none of them has one."""
    out = [units.get(n, "") for n in names]
    return out if any(out) else None


def as_text(value):
    """``value`` with bytes decoded: str for bytes, a list of str for a string array.

    Old files (and fixed-length or ASCII strings) give ``bytes``/``numpy.bytes_``
    where new files give ``str``; numbers and other values are returned as they are.
    """
    if isinstance(value, (bytes, np.bytes_)):
        return bytes(value).decode(ENCODING)
    if isinstance(value, np.ndarray) and value.dtype.kind in "OSU":
        return [as_text(v) for v in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [as_text(v) for v in value]
    return value


_MISSING = object()


def attr_text(obj, key: str, default=_MISSING):
    """Attribute ``key`` of ``obj`` as text (see :func:`as_text`).

    Returns ``default`` when the attribute is absent; without a default, a
    missing attribute raises ``KeyError`` (as ``obj.attrs[key]`` does).
    """
    if key not in obj.attrs:
        if default is _MISSING:
            raise KeyError(f"attribute {key!r} is missing")
        return default
    return as_text(obj.attrs[key])


def read_strings(ds) -> np.ndarray:
    """A string dataset as an array of ``str`` (object dtype), old files and new."""
    return np.asarray(ds.asstr()[()], dtype=object)


def decode_table(rows: np.ndarray) -> np.ndarray:
    """A compound table read from a file with its string fields as ``str``.

    h5py returns ``bytes`` for the string fields of a compound dataset
    (``Dataset.asstr()`` applies only to string datasets); this decodes them.
    """
    if rows.dtype.names is None:
        return rows
    out = rows.copy()
    for name in rows.dtype.names:
        if rows.dtype[name].kind in "OS":
            if rows.dtype[name].kind == "S":
                out = _widen_field(out, name)
            out[name] = [as_text(v) for v in rows[name].tolist()]
    return out


def _widen_field(rows: np.ndarray, name: str) -> np.ndarray:
    """``rows`` with field ``name`` turned into an object field (to hold str)."""
    dt = np.dtype([(n, object if n == name else rows.dtype[n]) for n in rows.dtype.names])
    out = np.empty(rows.shape, dtype=dt)
    for n in rows.dtype.names:
        if n != name:
            out[n] = rows[n]
    return out
