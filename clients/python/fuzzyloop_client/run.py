"""Read a run's log (docs/log-format.md) as numpy arrays or a pandas DataFrame, with units.

The columns' names, units and meanings have one home, the Rust table
``fuzzyloop_engine::LogRow::COLUMNS``; ``columns.json`` beside this file is generated from it
and a Rust test (crates/engine ``the_python_clients_columns_are_the_table``) fails when they
differ. The CSV header of the log says which columns this log has (timing, measured, n joints);
the table gives each its unit and type.
"""

from __future__ import annotations

import csv
import json
import os
import re
from typing import Dict, List, Optional, Tuple

_COLUMNS_JSON = os.path.join(os.path.dirname(os.path.abspath(__file__)), "columns.json")
_SEGMENT = re.compile(r"^log(?:-(\d+))?\.csv$")


def columns() -> List[dict]:
    """The log's columns (name, unit, doc, type, per_joint, group, empty), in CSV order."""
    with open(_COLUMNS_JSON, encoding="utf-8") as f:
        return json.load(f)["columns"]


def segments(run_dir: str) -> List[str]:
    """The CSV segments of a run directory in segment-number order (``log.csv``,
    ``log-2.csv``, …; ``log-10.csv`` after ``log-9.csv``)."""
    found = []
    for name in os.listdir(run_dir):
        m = _SEGMENT.match(name)
        if m:
            found.append((int(m.group(1) or 1), os.path.join(run_dir, name)))
    if not found:
        raise FileNotFoundError(f"{run_dir}: no log.csv (is it a fuzzyloop run directory?)")
    return [p for _, p in sorted(found)]


def _field_table(header: List[str]) -> Dict[str, Tuple[dict, str]]:
    """CSV field → (its column of the table, the unit)."""
    by_name = {c["name"]: c for c in columns()}
    out = {}
    for field in header:
        c = by_name.get(field)
        if c is None:
            base, _, joint = field.rpartition("_")
            c = by_name.get(base) if joint.isdigit() else None
            if c is None or not c["per_joint"]:
                raise ValueError(f"log column {field!r} is not in fuzzyloop's table")
        out[field] = (c, c["unit"])
    return out


def _read_text(paths: List[str]) -> Tuple[List[str], List[List[str]]]:
    header: Optional[List[str]] = None
    cols: List[List[str]] = []
    for path in paths:
        with open(path, newline="", encoding="utf-8") as f:
            rows = csv.reader(f)
            h = next(rows, None)
            if h is None:
                continue  # a segment created and never written to
            if header is None:
                header, cols = h, [[] for _ in h]
            elif h != header:
                raise ValueError(f"{path}: header differs from the first segment's")
            for row in rows:
                if len(row) != len(header):
                    raise ValueError(f"{path}: row {row[:1]} has {len(row)} fields, not {len(header)}")
                for c, v in zip(cols, row):
                    c.append(v)
    if header is None:
        raise ValueError(f"{paths[0]}: empty log")
    return header, cols


class RunLog(dict):
    """Column name → numpy array (one row per period k), with ``units`` and ``docs`` (column
    name → unit, "" when dimensionless; → meaning). Float columns have NaN where the CSV field
    is empty (no command for that period); integer columns with an empty field are
    ``numpy.ma`` masked arrays."""

    units: Dict[str, str]
    docs: Dict[str, str]
    run_dir: str


def read_run(run_dir, pandas: Optional[bool] = None):
    """The log of a run directory (all its segments) or of one CSV file (``sim``'s
    ``robust.csv``): a pandas DataFrame when pandas is installed (``pandas=None``) or asked
    for (``True``), else a :class:`RunLog` of numpy arrays. The DataFrame's ``attrs["units"]``
    and ``attrs["docs"]`` map each column to its unit and meaning; integer columns with empty
    fields are pandas' nullable ``Int64``/``UInt64``, float ones NaN."""
    import numpy as np

    run_dir = os.fspath(run_dir)
    paths = [run_dir] if os.path.isfile(run_dir) else segments(run_dir)
    header, text = _read_text(paths)
    table = _field_table(header)
    if pandas is None:
        try:
            import pandas as pd  # noqa: F401

            pandas = True
        except ImportError:
            pandas = False
    if pandas:
        import pandas as pd

    data = {}
    for field, values in zip(header, text):
        c, _ = table[field]
        if c["type"] == "float":
            arr = np.array([float(v) if v else np.nan for v in values], dtype=np.float64)
            data[field] = pd.Series(arr, name=field) if pandas else arr
            continue
        dtype = np.uint32 if c["type"] == "flags" else np.uint64
        empty = [not v for v in values]
        ints = np.array([int(v) if v else 0 for v in values], dtype=dtype)
        if not any(empty):
            data[field] = pd.Series(ints, name=field) if pandas else ints
        elif pandas:
            data[field] = pd.Series(
                pd.array(ints, dtype="UInt32" if dtype == np.uint32 else "UInt64"), name=field
            ).mask(np.array(empty))
        else:
            data[field] = np.ma.MaskedArray(ints, mask=empty)
    units = {f: table[f][1] for f in header}
    docs = {f: table[f][0]["doc"] for f in header}
    if pandas:
        df = pd.DataFrame(data, columns=header)
        df.attrs["units"] = units
        df.attrs["docs"] = docs
        df.attrs["run_dir"] = run_dir
        return df
    log = RunLog(data)
    log.units, log.docs, log.run_dir = units, docs, run_dir
    return log
