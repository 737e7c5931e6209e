"""The result files of a co-simulation: ``results.csv``, ``results.parquet`` and ``results.json``.

Column names are stable (docs/cosim.md, "Files"): ``time`` and, per contact, ``position``,
``contact_force``, ``rail_displacement``, ``wheel_displacement``, ``rail_velocity``,
``slab_displacement``, ``pad_force`` and ``roughness``, with the suffix ``_<contact index>`` when
the vehicle has more than one contact. Units are SI and listed in ``results.json`` (``units``) and
in the Parquet schema metadata; displacements are positive downward, forces positive pressing the
rail down.

``results.json`` is written first with ``"status": "running"`` and ``"complete": false``; the CSV
grows block by block during the run; at the end (or on an error or an interruption) the JSON gets
the final status and the Parquet file the whole table. So a run that is stopped in any way leaves a
readable CSV, and its JSON says it is incomplete. :func:`read_results` reads either back.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np

__all__ = ["QUANTITIES", "UNITS", "column_names", "ResultWriter", "read_results", "run_table"]

#: Per-contact quantities, in column order, with their units.
QUANTITIES = {
    "position": "m",
    "contact_force": "N",
    "rail_displacement": "m",
    "wheel_displacement": "m",
    "rail_velocity": "m/s",
    "slab_displacement": "m",
    "pad_force": "N",
    "roughness": "m",
}
UNITS = {"time": "s", **QUANTITIES}

_FORMAT = "{:.10g}"


def column_names(n_contacts: int) -> list[str]:
    """``["time", "position", ...]`` for one contact, ``["time", "position_0", "position_1", ...]``
    for several (all contacts of one quantity together)."""
    names = ["time"]
    for q in QUANTITIES:
        names += [q] if n_contacts == 1 else [f"{q}_{i}" for i in range(n_contacts)]
    return names


def column_units(n_contacts: int) -> dict:
    return {name: UNITS[name if name in UNITS else name.rsplit("_", 1)[0]] for name in column_names(n_contacts)}


def _columns(run, start: int, stop: int) -> list[np.ndarray]:
    cols = [run.time[start:stop]]
    for q in QUANTITIES:
        a = getattr(run, q)[start:stop]
        cols += [a[:, i] for i in range(a.shape[1])]
    return cols


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, (float, np.floating)):
        x = float(value)
        return x if math.isfinite(x) else None
    if isinstance(value, Path):
        return os.fspath(value)
    return value


class ResultWriter:
    """Writes the three files of a run into ``out`` (see the module docstring)."""

    def __init__(self, out: str | os.PathLike, n_contacts: int, metadata: Mapping[str, Any]):
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.n_contacts = n_contacts
        self.csv = self.out / "results.csv"
        self.parquet = self.out / "results.parquet"
        self.json = self.out / "results.json"
        self.metadata = {**_jsonable(metadata), "columns": column_names(n_contacts),
                         "units": column_units(n_contacts), "status": "running", "complete": False,
                         "samples": 0}
        if self.parquet.exists():  # a previous run's table must not pass for this one's
            self.parquet.unlink()
        self._write_json()
        with open(self.csv, "w", newline="", encoding="utf-8") as fh:
            csv.writer(fh).writerow(column_names(n_contacts))
        self.rows = 0

    def _write_json(self) -> None:
        tmp = self.json.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(self.metadata, indent=1) + "\n", encoding="utf-8")
        os.replace(tmp, self.json)

    def append(self, run, start: int, stop: int) -> None:
        """Append samples ``start:stop`` of the run to the CSV (called during the run)."""
        if stop <= start:
            return
        cols = _columns(run, start, stop)
        with open(self.csv, "a", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            for row in zip(*cols):
                w.writerow([_FORMAT.format(v) for v in row])
        self.rows = stop
        self.metadata["samples"] = stop

    def finish(self, run, extra: Mapping[str, Any] | None = None) -> dict:
        """Write the final JSON and the Parquet table (of the samples that exist)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        self.metadata.update(_jsonable({
            "status": run.status, "complete": bool(run.complete), "samples": int(run.n_samples),
            "timing_s": run.timing, "fmu_sha256": run.fmu_sha256,
            "implicit_iterations": ({"mean": float(np.mean(run.iterations[:max(run.n_samples - 1, 1)])),
                                     "max": int(np.max(run.iterations[:max(run.n_samples - 1, 1)]))}
                                    if run.iterations.size and np.any(run.iterations) else None),
        }))
        if extra:
            self.metadata.update(_jsonable(extra))
        names = column_names(self.n_contacts)
        cols = _columns(run, 0, run.n_samples)
        fields = [pa.field(n, pa.float64(), metadata={b"unit": self.metadata["units"][n].encode()}) for n in names]
        table = pa.Table.from_arrays([pa.array(np.asarray(c, dtype=float)) for c in cols],
                                     schema=pa.schema(fields, metadata={b"slabtrack": json.dumps(self.metadata).encode()}))
        pq.write_table(table, self.parquet)
        self._write_json()
        return self.metadata


def run_table(run, metadata: Mapping[str, Any] | None = None):
    """The run as a pandas DataFrame with the standard columns; ``.attrs`` carries the metadata."""
    import pandas as pd

    n_c = run.contact_force.shape[1]
    df = pd.DataFrame(dict(zip(column_names(n_c), _columns(run, 0, run.n_samples))))
    df.attrs.update(_jsonable(dict(metadata or {})))
    df.attrs.update({"units": column_units(n_c), "complete": bool(run.complete), "status": run.status})
    return df


def read_results(path: str | os.PathLike):
    """Read a result directory (or its ``results.parquet`` / ``results.csv``, or a CAN log ``.asc`` /
    ``.blf`` of the bridge: :func:`slabtrack.canbus.read_can_log`) back as a DataFrame.

    ``.attrs`` holds the metadata of ``results.json``; ``.attrs["complete"]`` is False for a run that
    was stopped (or is still running), whose table holds the samples written so far.
    """
    import pandas as pd

    path = Path(path)
    if path.suffix.lower() in (".asc", ".blf"):
        from .canbus import read_can_log
        return read_can_log(path)
    folder = path if path.is_dir() else path.parent
    meta_file = folder / "results.json"
    meta = json.loads(meta_file.read_text(encoding="utf-8")) if meta_file.exists() else {}
    if path.is_dir():
        parquet = folder / "results.parquet"
        path = parquet if parquet.exists() and meta.get("status") != "running" else folder / "results.csv"
    if path.suffix == ".parquet":
        df = pd.read_parquet(path)
    else:
        df = pd.read_csv(path)
    df.attrs.update(meta)
    df.attrs["complete"] = bool(meta.get("complete", False))
    return df
