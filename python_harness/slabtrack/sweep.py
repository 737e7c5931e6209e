"""Parameter studies on Dask distributed: ``slabtrack sweep STUDY.toml --out DIR``.

A study file (TOML, docs/sweeps.md) names a base case, the parameters to vary and the outputs
wanted. :func:`load_study` reads and checks it completely -- every key, every parameter name and
every value of every case, through the project's own checks (:class:`~slabtrack.params.TrackSpec`,
the core's range checks in :class:`~slabtrack.track.Track`, the vehicle, roughness and FMU
checks) -- so a bad study fails with a :class:`~slabtrack.errors.ParameterError` naming the key
before anything runs. :func:`run_study` then runs the cases:

* on a Dask ``LocalCluster`` sized to the machine (one single-threaded worker process per core,
  bound to 127.0.0.1, no dashboard), on an existing cluster (``scheduler="tcp://host:port"`` or a
  ``distributed.Client``), or serially in this process (``scheduler="serial"``);
* each case is one task, :func:`run_case`, that gets plain data (the track as a dict, the FMU as a
  path) and builds its Track, vehicle and FMU instances itself: FMU objects do not pickle;
* the track FMU keeps its moving kernels in ``$SLABTRACK_CACHE_DIR``; every case points it at one
  cache directory (``DIR/cache``), so a kernel is built once per parameter set and loaded by
  every later case with the same track, speed and kernel settings. Cases that share a kernel are
  chained: the first runs alone, the others wait for it, so two workers never build the same
  kernel at once. The radiation tables of the noise tool are cached there too;
* every finished case leaves ``DIR/cases/<case_id>.json`` (written atomically), where
  ``case_id`` is a hash of everything that determines the case's result (the complete track, the
  run settings, the outputs asked for, the core and FMU binaries); a rerun skips the cases whose
  record says ``ok`` (and by default retries the failed ones);
* a case that raises is recorded with its error text; the study goes on;
* at the end (also after an interruption): ``DIR/results.parquet`` with one row per case (the
  varied parameters, status, error, scalar outputs, spectra as list columns), ``DIR/study.json``
  (the checked study, the cluster's addresses, units, axes of the spectra, counts) and the plots
  ``DIR/plots/*.png`` with ``DIR/sensitivity.csv``.

Parameter names are the project's dotted names: the track keys (``fastener.stiffness``, see
:data:`slabtrack.params.SCHEMA`), ``vehicle.<key>`` (the vehicle file's keys),
``roughness.<key>`` (the roughness spec's keys) and ``fmu_settings.<name>`` (the FMU's numerical
settings, as ``--set NAME=VALUE``). The co-simulation runs at the case's ``load.speed``.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import functools
import hashlib
import itertools
import json
import logging
import math
import numbers
import os
import shutil
import socket
import sys
import time
import traceback
import uuid
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .errors import ParameterError
from .params import BLOCKS, SCHEMA, TrackSpec, load_track_file
from .results import _jsonable

__all__ = ["OUTPUTS", "Study", "Case", "load_study", "build_study", "run_study", "run_case", "local_cluster",
           "sensitivity", "RECORD_FORMAT"]

#: Version of the case records and of the hash that names them; a change makes every case new.
RECORD_FORMAT = 1

#: The outputs a study may ask for, and those that need a co-simulation / a noise run.
OUTPUTS = ("receptance", "decay_rate", "contact_force", "sound_power", "passby")
COSIM_OUTPUTS = ("contact_force", "sound_power", "passby")
NOISE_OUTPUTS = ("sound_power", "passby")

_TABLES = ("study", "base", "simulate", "grid", "list", "outputs")
_STUDY_KEYS = ("name", "description")
_SIMULATE_KEYS = ("vehicle", "roughness", "duration", "step", "coupling", "keep_runs")
#: Parameter families besides the track blocks, by the first part of the dotted name.
_FAMILIES = ("vehicle", "roughness", "fmu_settings")
#: FMU settings that do not change a result (they leave the case and kernel hashes alone).
_FMU_NO_EFFECT = ("kernel_threads", "kernel_cache")
#: FMU variables a study may not set: the speed is load.speed, the inputs belong to the harness.
_FMU_RESERVED = ("speed", "initial_force", "contact_force", "contact_position")
#: Kernel builds use one thread: the workers already use the cores (override with
#: fmu_settings.kernel_threads).
DEFAULT_FMU_SETTINGS = {"kernel_threads": 1}

_DEFAULT_RECEPTANCE = {"freqs": [100.0, 1000.0], "positions": ["midspan"]}
_DEFAULT_SCALAR_BANDS = (250.0, 1000.0, 4000.0)
_POSITION_NAMES = ("midspan", "fastener")


# ----------------------------------------------------------------------------- small helpers


def _error(key: str, message: str) -> ParameterError:
    """A ParameterError whose text is ``"<key>: <message>"``."""
    return ParameterError.from_message(key, f"{key}: {message}" if key else message)


def _digest(obj: Any) -> str:
    """SHA-256 of the canonical JSON of ``obj`` (sorted keys, exact float repr)."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@functools.lru_cache(maxsize=None)
def _file_digest(path: str) -> str:
    from .cosim import file_sha256
    return file_sha256(Path(path))


@functools.lru_cache(maxsize=1)
def _core_digest() -> str:
    """SHA-256 of the compiled core (a rebuilt core makes every case new)."""
    import importlib.util

    spec = importlib.util.find_spec("slabtrack._core")
    return _file_digest(spec.origin) if spec and spec.origin and os.path.isfile(spec.origin) else "unknown"


def _flatten(doc: Mapping, prefix: str = "", where: str = "") -> dict:
    """``{"fastener": {"stiffness": 1}}`` -> ``{"fastener.stiffness": 1}`` (TOML dotted keys and
    sub-tables alike); quoted keys with dots stay as they are. ``where``: the table, for messages."""
    out = {}
    for key, value in doc.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            if not value:
                raise _error(f"{where}.{name}" if where else name, "an empty table")
            out.update(_flatten(value, name, where))
        else:
            out[name] = value
    return out


def _number(key: str, value: Any, *, positive: bool = False, nonnegative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(float(value)):
        raise ParameterError(key, "a finite number", value)
    x = float(value)
    if positive and not x > 0:
        raise ParameterError(key, "a number > 0", value)
    if nonnegative and x < 0:
        raise ParameterError(key, "a number >= 0", value)
    return x


def _numbers(key: str, value: Any, *, positive: bool = False) -> list:
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence) or not value:
        raise ParameterError(key, "a non-empty list of numbers", value)
    return [_number(f"{key}[{i}]", v, positive=positive) for i, v in enumerate(value)]


def _strings(key: str, value: Any, choices: Sequence[str]) -> list:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, Sequence) or not value:
        raise ParameterError(key, "a non-empty list of " + " / ".join(repr(c) for c in choices), value)
    for i, v in enumerate(value):
        if v not in choices:
            raise ParameterError(f"{key}[{i}]", "one of " + ", ".join(repr(c) for c in choices), v)
    if len(set(value)) != len(value):
        raise ParameterError(key, "names given once each", value)
    return list(value)


def _check_keys(table: str, doc: Mapping, allowed: Sequence[str]) -> None:
    for key in doc:
        if key not in allowed:
            raise _error(f"{table}.{key}" if table else str(key),
                         f"unknown key; allowed{' in [' + table + ']' if table else ''}: {', '.join(allowed)}")


def _resolve_path(value: str, base_dir: Path) -> str:
    path = Path(os.path.expanduser(value))
    return os.fspath(path if path.is_absolute() else (base_dir / path).resolve())


_UNITS = {f.key: f.unit for f in SCHEMA}


def _family(name: str, where: str = "") -> str:
    """``"track"``, ``"vehicle"``, ``"roughness"`` or ``"fmu_settings"`` for a dotted parameter name;
    an unknown name raises, prefixed with the table ``where``."""
    key = f"{where}.{name}" if where else name
    head, sep, rest = name.partition(".")
    if head in BLOCKS:
        if name not in _UNITS:
            raise _error(key, f"unknown track key; allowed in '{head}': "
                              + ", ".join(f"{head}.{n}" for n in BLOCKS[head]))
        return "track"
    if head in _FAMILIES and sep and rest:
        return head
    families = ", ".join(BLOCKS) + " (track keys), vehicle.<key>, roughness.<key>, fmu_settings.<name>"
    raise _error(key, f"unknown parameter; names start with one of {families}")


def parameter_unit(name: str) -> str:
    """The unit of a track key (``"N/m"``), ``"dB"`` for ``*_db`` names, else ``""``."""
    if name in _UNITS:
        return _UNITS[name]
    return "dB" if name.endswith("_db") else ""


# ----------------------------------------------------------------------------- the study


@dataclass(frozen=True)
class Case:
    """One case of a study: ``index`` (0-based, in the study's order), ``params`` (the varied
    values by dotted name), ``case_id`` (hash of everything its result depends on), ``task``
    (the plain data :func:`run_case` needs) and ``kernel_key`` (hash of the FMU's kernel inputs;
    None without a co-simulation)."""

    index: int
    params: dict
    case_id: str
    task: dict = field(repr=False)
    kernel_key: str | None = None


@dataclass
class Study:
    """A checked study (see :func:`load_study`). ``varied``: the varied parameter names, in order;
    ``design``: ``"grid"``, ``"list"`` or ``"grid x list"``; ``outputs``: output name -> options
    (defaults filled in); ``document``: the normalized study for ``study.json``."""

    name: str
    source: str | None
    varied: tuple
    design: str
    cases: list
    outputs: dict
    document: dict

    @property
    def needs_cosim(self) -> bool:
        return any(o in self.outputs for o in COSIM_OUTPUTS)

    def __len__(self) -> int:
        return len(self.cases)


def _load_toml(path: Path) -> dict:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.9/3.10
        import tomli as tomllib
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError.from_message("", f"invalid TOML in {path}: {exc}") from None


def load_study(path: str | os.PathLike) -> Study:
    """Read and check a study file (TOML; docs/sweeps.md). Relative paths in it (track, vehicle,
    roughness files) are relative to the file.

    Raises
    ------
    ParameterError
        Any bad key, name or value; the message starts with the key (``grid.fastener.stiffness:
        ...``) and ends with ``[in <path>]``.
    OSError
        The file cannot be read.
    """
    path = Path(path)
    doc = _load_toml(path)
    try:
        return build_study(doc, base_dir=path.resolve().parent, source=os.fspath(path))
    except ParameterError as err:
        raise err.in_source(os.fspath(path)) from None


def build_study(doc: Mapping, base_dir: str | os.PathLike = ".", source: str | None = None) -> Study:
    """Check a study document (the parsed TOML, as nested dicts) and build its cases; relative
    paths resolve against ``base_dir``. Raises :class:`ParameterError` naming the key."""
    if not isinstance(doc, Mapping):
        raise ParameterError("", "a study document (a table of tables)", doc)
    base_dir = Path(base_dir)
    _check_keys("", doc, _TABLES)
    for table in _TABLES:
        if table in doc and not isinstance(doc[table], Mapping) and not (table == "outputs"
                                                                        and isinstance(doc[table], list)):
            raise ParameterError(table, f"a table [{table}]", doc[table])
    meta = dict(doc.get("study", {}))
    _check_keys("study", meta, _STUDY_KEYS)
    for key, value in meta.items():
        if not isinstance(value, str):
            raise ParameterError(f"study.{key}", "a string", value)
    outputs = _check_outputs(doc.get("outputs"))
    cosim = any(o in outputs for o in COSIM_OUTPUTS)

    base = _flatten(doc.get("base", {}), where="base")
    track_file = base.pop("track", None)
    if track_file is not None and not isinstance(track_file, str):
        raise ParameterError("base.track", "the path of a JSON track file", track_file)
    for name in base:
        _family(name, "base")
    varied, columns, design, sources = _check_variation(doc)
    for name in list(base) + varied:
        if not cosim and _family(name) != "track":
            key = f"{sources.get(name, 'base')}.{name}"
            raise _error(key, "a co-simulation parameter, but no output needs a co-simulation ("
                              + ", ".join(COSIM_OUTPUTS) + ")")
    simulate_doc = doc.get("simulate", {})
    _check_keys("simulate", simulate_doc, _SIMULATE_KEYS)
    simulate = _check_simulate(simulate_doc, base_dir) if cosim else None
    spec0 = (TrackSpec.default() if track_file is None
             else _table_error("base.track", lambda: load_track_file(_resolve_path(track_file, base_dir))))

    cases, seen = [], {}
    fmu_checked: set = set()
    for i in range(len(columns[0])):
        params = {name: col[i] for name, col in zip(varied, columns)}
        given = {**base, **params}
        for name, value in given.items():
            if isinstance(value, str) and name == "roughness.path":
                given[name] = _resolve_path(value, base_dir)
        case = _build_case(i, params, given, sources, spec0, outputs, simulate, fmu_checked)
        if case.case_id in seen:
            raise _error(design.split(" ")[0], f"cases {seen[case.case_id]} and {i} are the same case "
                                               f"({_describe(params)})")
        seen[case.case_id] = i
        cases.append(case)

    document = {"study": meta, "source": source, "base": {"track": track_file, **base},
                "design": design, "varied": list(varied), "outputs": outputs, "simulate": simulate,
                "grid": _flatten(doc["grid"]) if "grid" in doc else {},
                "list": _flatten(doc["list"]) if "list" in doc else {}}
    name = meta.get("name") or (Path(source).stem if source else "study")
    return Study(name=name, source=source, varied=tuple(varied), design=design, cases=cases,
                 outputs=outputs, document=document)


def _describe(params: Mapping) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in params.items()) or "the base case"


def _table_error(key: str, fn: Callable):
    """``fn()``, with its ParameterError or OSError reported under ``key``."""
    try:
        return fn()
    except ParameterError as err:
        raise ParameterError.from_message(err.field or key, f"{key}: {err}") from None
    except OSError as exc:
        raise _error(key, f"cannot read {exc.filename}: {exc.strerror or exc}") from None


def _check_variation(doc: Mapping) -> tuple:
    """``(names, columns, design, sources)``: the varied names, per name its value in every case
    (grid axes in file order, the last varying fastest; the zipped [list] as one more axis), the
    design and the table of each name."""
    axes, sources = [], {}
    for table in ("grid", "list"):
        if table not in doc:
            continue
        flat = _flatten(doc[table], where=table)
        if not flat:
            raise _error(table, "empty: give at least one parameter and its values")
        for name, values in flat.items():
            key = f"{table}.{name}"
            _family(name, table)
            if name in sources:
                raise _error(key, f"varied in both [{sources[name]}] and [{table}]")
            sources[name] = table
            if isinstance(values, (str, bytes)) or not isinstance(values, list):
                raise ParameterError(key, "a list of values", values)
            if not values:
                raise _error(key, "an empty list of values")
            texts = [json.dumps(v, sort_keys=True) for v in values]
            if table == "grid" and len(set(texts)) != len(texts):
                dup = next(v for v, t in zip(values, texts) if texts.count(t) > 1)
                raise _error(key, f"the value {dup!r} is given twice")
        axes.append((table, flat))
    if not axes:
        raise _error("grid", "missing: give the parameters to vary in [grid] (every combination) or [list] "
                             "(cases side by side)")
    per_axis = []
    for table, flat in axes:
        if table == "list":
            lengths = {n: len(v) for n, v in flat.items()}
            first = next(iter(lengths))
            for n, length in lengths.items():
                if length != lengths[first]:
                    raise _error(f"list.{n}", f"{length} values, but list.{first} has {lengths[first]} (the "
                                              "lists of [list] are zipped: give them the same length)")
            per_axis.append([[(n, flat[n][i]) for n in flat] for i in range(lengths[first])])
        else:
            per_axis += [[[(n, v)] for v in values] for n, values in flat.items()]
    names = list(sources)
    columns = {n: [] for n in names}
    for combo in itertools.product(*per_axis):
        for group in combo:
            for n, v in group:
                columns[n].append(v)
    return names, [columns[n] for n in names], " x ".join(t for t, _ in axes), sources


# ----------------------------------------------------------------------------- outputs


def _check_outputs(value: Any) -> dict:
    """Output name -> options with the defaults filled in."""
    if value is None:
        raise _error("outputs", "missing: ask for at least one of " + ", ".join(OUTPUTS))
    if isinstance(value, list):
        value = {name: {} for name in _strings("outputs", value, OUTPUTS)}
    if not value:
        raise _error("outputs", "empty: ask for at least one of " + ", ".join(OUTPUTS))
    out = {}
    for name, opts in value.items():
        key = f"outputs.{name}"
        if name not in OUTPUTS:
            raise _error(key, "unknown output; allowed: " + ", ".join(OUTPUTS))
        if opts is True:
            opts = {}
        if not isinstance(opts, Mapping):
            raise ParameterError(key, "a table of options (or {} for the defaults)", opts)
        out[name] = _OUTPUT_CHECKS[name](key, dict(opts))
    noise = [n for n in NOISE_OUTPUTS if n in out]
    if len(noise) == 2:  # one noise run serves both: their options must agree
        for opt in ("fmin", "fmax", "points_per_band"):
            a, b = out["sound_power"][opt], out["passby"][opt]
            if a != b:
                raise _error(f"outputs.passby.{opt}", f"{b!r} differs from outputs.sound_power.{opt} = {a!r} "
                                                      "(one noise run serves both)")
    return out


def _band_range(key: str, opts: dict, lo: float, hi: float) -> tuple:
    fmin = _number(f"{key}.fmin", opts.pop("fmin", lo), positive=True)
    fmax = _number(f"{key}.fmax", opts.pop("fmax", hi), positive=True)
    if not fmax >= fmin:
        raise ParameterError(f"{key}.fmax", f"a frequency >= {key}.fmin = {fmin:g} Hz", fmax)
    from .bands import third_octave_bands
    if len(third_octave_bands(fmin, fmax)) == 0:
        raise _error(f"{key}.fmin", f"no one-third-octave band has its nominal centre in [{fmin:g}, {fmax:g}] Hz")
    return fmin, fmax


def _receptance_options(key: str, opts: dict) -> dict:
    _check_keys(key, opts, ("freqs", "positions"))
    freqs = _numbers(f"{key}.freqs", opts.get("freqs", _DEFAULT_RECEPTANCE["freqs"]), positive=True)
    positions = opts.get("positions", _DEFAULT_RECEPTANCE["positions"])
    if isinstance(positions, (str, numbers.Real)):
        positions = [positions]
    if not isinstance(positions, list) or not positions:
        raise ParameterError(f"{key}.positions", "a list of 'midspan', 'fastener' or positions in m", positions)
    for i, p in enumerate(positions):
        if not (p in _POSITION_NAMES or (isinstance(p, numbers.Real) and not isinstance(p, bool)
                                         and math.isfinite(p))):
            raise ParameterError(f"{key}.positions[{i}]", "'midspan', 'fastener' or a position in m", p)
    positions = [p if isinstance(p, str) else float(p) for p in positions]
    if len(set(positions)) != len(positions):
        raise ParameterError(f"{key}.positions", "positions given once each", positions)
    return {"freqs": freqs, "positions": positions}


def _decay_options(key: str, opts: dict) -> dict:
    from .bands import EN15461_BANDS, bands_containing
    _check_keys(key, opts, ("which", "bands", "scalar_bands"))
    which = _strings(f"{key}.which", opts.get("which", ["rail"]), ("rail", "slab"))
    bands = _numbers(f"{key}.bands", opts.get("bands", list(EN15461_BANDS.nominal)), positive=True)
    try:
        table = bands_containing(bands)
    except ValueError as exc:
        raise ParameterError(f"{key}.bands", "band centres within the one-third-octave table", bands,
                             note=str(exc)) from None
    if "scalar_bands" in opts:
        scalar = _numbers(f"{key}.scalar_bands", opts["scalar_bands"], positive=True)
        for i, b in enumerate(scalar):
            if _band_of(b) not in set(table.index.tolist()):
                raise ParameterError(f"{key}.scalar_bands[{i}]", f"one of the bands of {key}.bands", b)
    else:
        scalar = [b for b in _DEFAULT_SCALAR_BANDS if _band_of(b) in set(table.index.tolist())]
    return {"which": which, "bands": [float(b) for b in table.nominal], "scalar_bands": scalar}


def _band_of(freq: float) -> int:
    from .bands import band_index
    return int(band_index(freq))


def _contact_force_options(key: str, opts: dict) -> dict:
    from .noise import WELCH_SEGMENT_S
    _check_keys(key, opts, ("fmin", "fmax", "segment"))
    fmin, fmax = _band_range(key, opts, 50.0, 5000.0)
    segment = _number(f"{key}.segment", opts.pop("segment", WELCH_SEGMENT_S), positive=True)
    return {"fmin": fmin, "fmax": fmax, "segment": segment}


def _noise_options(key: str, opts: dict) -> dict:
    from .noise import BAND_RANGE_HZ, POINTS_PER_BAND
    _check_keys(key, opts, ("fmin", "fmax", "points_per_band"))
    fmin, fmax = _band_range(key, opts, *BAND_RANGE_HZ)
    ppb = opts.pop("points_per_band", POINTS_PER_BAND)
    if isinstance(ppb, bool) or not isinstance(ppb, int) or ppb < 1:
        raise ParameterError(f"{key}.points_per_band", "an integer >= 1", ppb)
    return {"fmin": fmin, "fmax": fmax, "points_per_band": int(ppb)}


_OUTPUT_CHECKS = {"receptance": _receptance_options, "decay_rate": _decay_options,
                  "contact_force": _contact_force_options, "sound_power": _noise_options, "passby": _noise_options}


# ----------------------------------------------------------------------------- the co-simulation settings


def _check_simulate(doc: Any, base_dir: Path) -> dict:
    """The [simulate] table, checked: vehicle (as its parameter dict), roughness (spec dict),
    duration, step, coupling, keep_runs, and the FMU path."""
    from .cosim import COUPLINGS
    from .fmu import packaged_fmu
    from .harness import DEFAULT_DURATION, DEFAULT_ROUGHNESS, load_roughness_spec
    from .vehicle import MODELS, default_vehicle_path, load_vehicle

    if not isinstance(doc, Mapping):
        raise ParameterError("simulate", "a table [simulate]", doc)
    _check_keys("simulate", doc, _SIMULATE_KEYS)
    vehicle = doc.get("vehicle", "full")
    if isinstance(vehicle, str):
        path = default_vehicle_path(vehicle) if vehicle in MODELS else Path(_resolve_path(vehicle, base_dir))
        _table_error("simulate.vehicle", lambda: load_vehicle(os.fspath(path)))
        vehicle = json.loads(Path(path).read_text(encoding="utf-8"))
    elif isinstance(vehicle, Mapping):
        vehicle = dict(vehicle)
        _table_error("simulate.vehicle", lambda: load_vehicle(vehicle))
    else:
        raise ParameterError("simulate.vehicle", "wheel, quarter, full, a vehicle file or a table", vehicle)

    rough = doc.get("roughness")
    if rough is None:
        rough = dict(DEFAULT_ROUGHNESS)
    else:
        if isinstance(rough, str) and not rough.lstrip().startswith("{"):
            candidate = Path(_resolve_path(rough, base_dir))
            if rough.lower().endswith(".json") or candidate.is_file():
                rough = os.fspath(candidate)
        spec, rough_dir = _table_error("simulate.roughness", lambda: load_roughness_spec(rough))
        rough = dict(spec or {"kind": "none"})
        if isinstance(rough.get("path"), str):
            rough["path"] = _resolve_path(rough["path"], Path(rough_dir) if rough_dir else base_dir)
    duration = _number("simulate.duration", doc.get("duration", DEFAULT_DURATION), positive=True)
    step = doc.get("step")
    step = None if step is None else _number("simulate.step", step, positive=True)
    if step is not None and step > duration:
        raise ParameterError("simulate.step", f"a communication step <= simulate.duration = {duration:g} s", step)
    coupling = doc.get("coupling", "implicit")
    if coupling not in COUPLINGS:
        raise ParameterError("simulate.coupling", "one of " + ", ".join(COUPLINGS), coupling)
    keep = doc.get("keep_runs", True)
    if not isinstance(keep, bool):
        raise ParameterError("simulate.keep_runs", "true or false", keep)
    fmu = _table_error("simulate", lambda: os.fspath(packaged_fmu()))
    return {"vehicle": vehicle, "roughness": rough, "duration": duration, "step": step, "coupling": coupling,
            "keep_runs": keep, "fmu": fmu}


def _apply_roughness(base: dict, changes: Mapping) -> dict:
    """The base roughness spec with ``roughness.<key>`` changes; a changed ``kind`` starts from
    ``{"kind": new}`` (the base's other keys belong to the base's kind)."""
    spec = dict(base)
    if "kind" in changes and changes["kind"] != spec.get("kind"):
        spec = {"kind": changes["kind"]}
    spec.update(changes)
    return spec


def _build_case(index: int, params: dict, given: dict, sources: dict, spec0: TrackSpec, outputs: dict,
                simulate: dict | None, fmu_checked: set) -> Case:
    """Check one case through the project's own validation and build its task."""
    from .track import Track

    groups = {"track": {}, "vehicle": {}, "roughness": {}, "fmu_settings": {}}
    for name, value in given.items():
        groups[_family(name)][name.partition(".")[2] if _family(name) != "track" else name] = value

    def blame(err: ParameterError) -> ParameterError:
        """Prefix the project's message with the table and case that gave the bad value."""
        field_name = err.field or ""
        if field_name in params:
            key = f"{sources[field_name]}.{field_name}"
            text = f"{key} (case {index}: {_describe(params)}): {err}"
        elif field_name in given:
            key = f"base.{field_name}"
            text = f"{key}: {err}" + (f" (case {index}: {_describe(params)})" if params else "")
        else:
            key = field_name or "base"
            text = f"case {index} ({_describe(params)}): {err}"
        return ParameterError.from_message(key, text)

    try:
        spec = spec0.with_changes(groups["track"]) if groups["track"] else spec0
        Track(spec)  # the core's range checks
    except ParameterError as err:
        raise blame(err) from None
    task = {"index": index, "params": params, "track": spec.to_dict(), "outputs": outputs}
    identity = {"format": RECORD_FORMAT, "track": spec.to_dict(), "outputs": outputs,
                "code": {"core": _core_digest()}}
    kernel_key = None
    if simulate is not None:
        sim_task, kernel_key = _check_cosim_case(spec, groups, simulate, blame, fmu_checked)
        task.update(sim_task)
        identity["cosim"] = {k: v for k, v in sim_task.items() if k not in ("fmu", "keep_runs")}
        identity["cosim"]["fmu_settings"] = {k: v for k, v in sim_task["fmu_settings"].items()
                                             if k not in _FMU_NO_EFFECT}
        identity["code"]["fmu"] = _file_digest(simulate["fmu"])
    case_id = _digest(identity)[:16]
    task["case_id"] = case_id
    task["kernel_key"] = kernel_key
    return Case(index=index, params=params, case_id=case_id, task=task, kernel_key=kernel_key)


def _check_cosim_case(spec: TrackSpec, groups: dict, simulate: dict, blame, fmu_checked: set) -> tuple:
    from .cosim import fmu_frequency_limit
    from .fmu import start_values_for, write_fmu
    from .harness import DEFAULT_INTERNAL_STEP, roughness_per_rail
    from .vehicle import load_vehicle

    def field_error(family: str, fn: Callable):
        """``fn()``; its ParameterError blamed on the case's parameter of that family."""
        try:
            return fn()
        except ParameterError as err:
            name = err.field or ""
            if family == "fmu_settings" and name not in _UNITS:  # the FMU names its settings unprefixed
                name = name if name.startswith("fmu_settings.") else f"fmu_settings.{name}"
            elif family == "roughness" and not name.startswith("roughness."):
                name = "roughness." + name if name else "roughness"
            raise blame(ParameterError.from_message(name, str(err))) from None

    vehicle = dict(simulate["vehicle"])
    vehicle.update(groups["vehicle"])
    veh = field_error("vehicle", lambda: load_vehicle(vehicle))
    settings = dict(DEFAULT_FMU_SETTINGS)
    for name, value in groups["fmu_settings"].items():
        if name in _FMU_RESERVED or name in {f.key for f in SCHEMA}:
            hint = "load.speed" if name == "speed" else name
            raise blame(_error(f"fmu_settings.{name}", f"not a setting a study may change; use {hint} "
                               "(a track key) or leave it to the harness"))
        if not isinstance(value, (bool, numbers.Real, str)):
            raise blame(ParameterError(f"fmu_settings.{name}", "a number, a boolean or an item name", value))
        settings[name] = value
    speed = spec["load.speed"]
    field_error("track", lambda: start_values_for(spec, speed, {}))  # e.g. explicit fastener.positions
    frozen = json.dumps(settings, sort_keys=True)
    if frozen not in fmu_checked:  # the FMU's own checks of names, types and ranges, once per setting set
        import tempfile
        with tempfile.TemporaryDirectory(prefix="slabtrack-sweep-check-") as tmp:
            field_error("fmu_settings", lambda: write_fmu(Path(tmp) / "check.fmu", spec, speed, settings,
                                                          source=simulate["fmu"]))
        fmu_checked.add(frozen)
    start = field_error("fmu_settings", lambda: start_values_for(spec, speed, settings))
    rough = _apply_roughness(simulate["roughness"], groups["roughness"])
    f_lim = fmu_frequency_limit(settings, DEFAULT_INTERNAL_STEP)
    internal = float(settings.get("internal_step", DEFAULT_INTERNAL_STEP))
    step = simulate["step"] if simulate["step"] is not None else internal
    if step > simulate["duration"]:
        raise blame(ParameterError("simulate.step", f"a communication step <= simulate.duration = "
                                   f"{simulate['duration']:g} s", step))
    field_error("roughness", lambda: roughness_per_rail(rough, int(max(veh.contact_rails)) + 1,
                                                        speed / f_lim if speed > 0 else None))
    kernel_inputs = {k: v for k, v in start.items() if k not in _FMU_NO_EFFECT}
    kernel_key = _digest({"start": kernel_inputs, "fmu": _file_digest(simulate["fmu"])})[:16]
    if not settings.get("kernel_cache", True):  # the user turned the FMU's cache off: nothing to share
        kernel_key = None
    task = {"vehicle": vehicle, "roughness": rough, "fmu_settings": settings, "duration": simulate["duration"],
            "step": simulate["step"], "coupling": simulate["coupling"], "keep_runs": simulate["keep_runs"],
            "fmu": simulate["fmu"]}
    return task, kernel_key


# ----------------------------------------------------------------------------- one case (on a worker)


@contextlib.contextmanager
def _cache_environment(cache_dir: str | None):
    """Point the FMU's kernel cache (and the compiled vehicle steps) at ``cache_dir``."""
    old = os.environ.get("SLABTRACK_CACHE_DIR")
    if cache_dir:
        os.environ["SLABTRACK_CACHE_DIR"] = cache_dir
    try:
        yield
    finally:
        if cache_dir:
            if old is None:
                os.environ.pop("SLABTRACK_CACHE_DIR", None)
            else:
                os.environ["SLABTRACK_CACHE_DIR"] = old


def _atomic_write(path: Path, text: str) -> None:
    """Write to a temporary name in the same directory, then rename: a reader (or a rerun after a
    kill) sees the old file or the new one, never half of one."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def run_case(task: Mapping, after: Any = None) -> dict:
    """Run one case (the Dask task; also called in-process by the serial runner).

    ``task`` is the plain data of :attr:`Case.task` plus ``cache_dir`` and ``out``; ``after`` is
    the record of the case that builds this case's kernel (a dependency only, so that the kernel
    is in the cache before this case starts). Never raises for a failure of the case: the record
    then has ``status = "failed"`` and ``error``. Returns the record (JSON-able): ``scalars``
    (name -> float), ``arrays`` (name -> list), ``units``, ``axes``, ``timing_s``,
    ``kernel_cache_hit``, ``radiation_cache_hit``, ``warnings``, ``host``, ``pid``.
    """
    t0 = time.perf_counter()
    record = {"format": RECORD_FORMAT, "case_id": task["case_id"], "index": task["index"],
              "params": task["params"], "status": "failed", "error": None, "scalars": {}, "arrays": {},
              "units": {}, "axes": {}, "timing_s": {}, "kernel_cache_hit": None, "radiation_cache_hit": None,
              "warnings": [], "host": socket.gethostname(), "pid": os.getpid(),
              "started": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")}
    try:
        with _cache_environment(task.get("cache_dir")), warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            _compute(task, record)
        record["warnings"] = sorted({str(w.message) for w in caught})
        record["status"] = "ok"
    except Exception as exc:  # noqa: BLE001 - failure isolation: the case is recorded, the study goes on
        record["error"] = f"{type(exc).__name__}: {exc}"
        record["traceback"] = traceback.format_exc(limit=-6)
    record["timing_s"]["case"] = time.perf_counter() - t0
    record["finished"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")
    return _jsonable(record)


def _compute(task: Mapping, record: dict) -> None:
    from .track import Track

    outs = task["outputs"]
    spec = TrackSpec.from_dict(task["track"])
    track = Track(spec)
    scalars, arrays, units, axes, timing = (record[k] for k in ("scalars", "arrays", "units", "axes", "timing_s"))
    if "receptance" in outs:
        t0 = time.perf_counter()
        opts = outs["receptance"]
        for pos in opts["positions"]:
            x = {"midspan": track.middle_midspan, "fastener": track.middle_fastener}.get(pos, pos)
            label = pos if isinstance(pos, str) else f"x{pos:g}m"
            H = track.rail_receptance(x, x, opts["freqs"])[:, 0]
            for f, h in zip(opts["freqs"], H):
                name = f"receptance_{label}_{f:g}Hz_m_per_N"
                scalars[name], units[name] = float(abs(h)), "m/N"
        timing["receptance"] = time.perf_counter() - t0
    if "decay_rate" in outs:
        t0 = time.perf_counter()
        opts = outs["decay_rate"]
        for which in opts["which"]:
            d = track.decay_rate(bands=opts["bands"], which=which)
            name = f"decay_rate_{which}_dB_per_m"
            arrays[name], units[name], axes[name] = d.rate.tolist(), "dB/m", {"band_Hz": d.bands.tolist()}
            index = [_band_of(b) for b in d.bands]
            for b in opts["scalar_bands"]:
                s = f"decay_rate_{which}_{b:g}Hz_dB_per_m"
                scalars[s], units[s] = float(d.rate[index.index(_band_of(b))]), "dB/m"
        timing["decay_rate"] = time.perf_counter() - t0
    if any(o in outs for o in COSIM_OUTPUTS):
        _cosim_outputs(task, spec, track, record)


def _kernel_marker(cache_dir: str | None, key: str | None) -> Path | None:
    """The file that says a case with this kernel key finished (so the FMU stored its kernel)."""
    return Path(cache_dir) / "sweep-kernels" / f"{key}.json" if cache_dir and key else None


def _cosim_outputs(task: Mapping, spec: TrackSpec, track, record: dict) -> None:
    from .harness import simulate

    outs = task["outputs"]
    scalars, arrays, units, axes, timing = (record[k] for k in ("scalars", "arrays", "units", "axes", "timing_s"))
    run_dir = Path(task["out"]) / "runs" / task["case_id"]
    marker = _kernel_marker(task.get("cache_dir"), task["kernel_key"])
    record["kernel_cache_hit"] = None if marker is None else marker.exists()
    fmu = task.get("fmu")
    fmu = fmu if fmu and os.path.isfile(fmu) else None  # a remote worker uses its own installed FMU
    t0 = time.perf_counter()
    table = simulate(vehicle=dict(task["vehicle"]), track=spec, speed=spec["load.speed"],
                     roughness=dict(task["roughness"]), duration=task["duration"], step=task["step"],
                     coupling=task["coupling"], out=run_dir, plots=False, fmu=fmu,
                     fmu_settings=dict(task["fmu_settings"]))
    timing["cosim"] = time.perf_counter() - t0
    timing["fmu_init"] = float(table.attrs.get("timing_s", {}).get("init_s", float("nan")))
    if marker is not None:
        marker.parent.mkdir(parents=True, exist_ok=True)
        if not marker.exists():
            _atomic_write(marker, json.dumps({"case_id": task["case_id"], "fmu_init_s": timing["fmu_init"]}) + "\n")
    try:
        if "contact_force" in outs:
            _contact_force_outputs(table, outs["contact_force"], scalars, arrays, units, axes)
        noise = [o for o in NOISE_OUTPUTS if o in outs]
        if noise:
            t0 = time.perf_counter()
            _noise_outputs(run_dir, spec, track, outs[noise[0]], outs, task.get("cache_dir"), record)
            timing["noise"] = time.perf_counter() - t0
    finally:
        if not task.get("keep_runs", True):
            shutil.rmtree(run_dir, ignore_errors=True)
        else:
            (run_dir / "results.csv").unlink(missing_ok=True)  # results.parquet holds the same table


def _band_mean_squares(f: np.ndarray, S: np.ndarray, lower, upper) -> np.ndarray:
    """Mean square of a one-sided PSD ``S(f)`` in each band ``[lower, upper]`` (trapezoid on the PSD
    grid, split at the band edges), in the PSD's unit times Hz."""
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (S[1:] + S[:-1]) * np.diff(f))])
    return np.interp(upper, f, cum) - np.interp(lower, f, cum)


def _contact_force_outputs(table, opts: Mapping, scalars, arrays, units, axes) -> None:
    """Contact-force spectra (Welch, mean removed, averaged over the contacts), their one-third-octave
    band levels and total level over [fmin, fmax] (dB re 1 N), and the force's extremes."""
    from .bands import third_octave_bands
    from .noise import force_psd

    t = table["time"].to_numpy()
    columns = [c for c in table.columns if c.startswith("contact_force")]
    spectra = [force_psd(t, table[c].to_numpy(), segment=opts["segment"]) for c in columns]
    f = spectra[0][0]
    S = np.mean([s for _, s in spectra], axis=0)
    bands = third_octave_bands(opts["fmin"], opts["fmax"])
    ms = _band_mean_squares(f, S, bands.lower, bands.upper)
    with np.errstate(divide="ignore"):
        levels = 10.0 * np.log10(np.maximum(ms, 1e-300))
        total = 10.0 * math.log10(max(float(ms.sum()), 1e-300))
    forces = np.column_stack([table[c].to_numpy() for c in columns])
    arrays["contact_force_psd_N2_per_Hz"], units["contact_force_psd_N2_per_Hz"] = S.tolist(), "N^2/Hz"
    arrays["contact_force_psd_freq_Hz"], units["contact_force_psd_freq_Hz"] = f.tolist(), "Hz"
    arrays["contact_force_band_level_dB"], units["contact_force_band_level_dB"] = levels.tolist(), "dB re 1 N"
    axes["contact_force_band_level_dB"] = {"band_Hz": bands.nominal.tolist()}
    for name, value, unit in (("contact_force_level_dB", total, "dB re 1 N"),
                              ("contact_force_rms_N", math.sqrt(float(np.mean(forces.var(axis=0)))), "N"),
                              ("contact_force_max_N", float(forces.max()), "N"),
                              ("contact_force_min_N", float(forces.min()), "N")):
        scalars[name], units[name] = value, unit


_RADIATION_MEMO: dict = {}


def _radiation_tables(spec: TrackSpec, band_range: tuple, cache_dir: str | None) -> tuple:
    """The noise tool's BEM radiation tables of rail and slab for this slab cross-section, as
    :func:`slabtrack.noise.noise_from_results` builds them (rigid ground), cached in memory and under
    ``cache_dir/radiation`` (keyed by the slab width and thickness, the top band and the BEM
    sources). Returns ``(tables, hit)``."""
    from . import bem, noise, sections
    from .bands import third_octave_bands
    from .noise import RAILS, RadiationTable, default_sections

    bands = third_octave_bands(*band_range)
    ke_max = 2 * np.pi * bands.upper[-1] / 343.0  # as noise_from_results: nothing above the top band counts
    key = _digest({"width_half": spec["slab.width_half"], "thickness": spec["slab.thickness"], "ke_max": ke_max,
                   "code": [_file_digest(m.__file__) for m in (bem, noise, sections)]})[:16]
    if key in _RADIATION_MEMO:
        return _RADIATION_MEMO[key], True
    path = Path(cache_dir) / "radiation" / f"radiation-{key}.npz" if cache_dir else None
    fields = ("ke", "power", "directivity_freqs", "angles", "directivity")
    tables, hit = None, False
    if path is not None and path.exists():
        try:
            with np.load(path) as z:
                tables = {name: RadiationTable(name, *(z[f"{name}_{f}"] for f in fields[:2]),
                                               c=float(z[f"{name}_c"]), rho=float(z[f"{name}_rho"]),
                                               directivity_freqs=z[f"{name}_directivity_freqs"],
                                               angles=z[f"{name}_angles"], directivity=z[f"{name}_directivity"])
                          for name in ("rail", "slab")}
            hit = True
        except (OSError, KeyError, ValueError):  # a damaged file is a miss
            tables = None
    if tables is None:
        rail_for, slab_for = default_sections(spec)
        tables = {"rail": RadiationTable.build("rail", rail_for, ke_max, multiplier=RAILS),
                  "slab": RadiationTable.build("slab", slab_for, ke_max)}
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            arrays = {}
            for name, tab in tables.items():
                for f in fields:
                    arrays[f"{name}_{f}"] = np.asarray(getattr(tab, f))
                arrays[f"{name}_c"], arrays[f"{name}_rho"] = np.float64(tab.c), np.float64(tab.rho)
            tmp = path.with_name(f".{path.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp")
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
            os.replace(tmp, path)
    _RADIATION_MEMO[key] = tables
    return tables, hit


def _noise_outputs(run_dir: Path, spec: TrackSpec, track, opts: Mapping, outs: Mapping, cache_dir, record) -> None:
    from .noise import noise_from_results

    scalars, arrays, units, axes = (record[k] for k in ("scalars", "arrays", "units", "axes"))
    band_range = (opts["fmin"], opts["fmax"])
    tables, hit = _radiation_tables(spec, band_range, cache_dir)
    record["radiation_cache_hit"] = hit
    res = noise_from_results(run_dir, None, track=track, speed=spec["load.speed"],
                             points_per_band=opts["points_per_band"], band_range=band_range, tables=tables)
    if "sound_power" in outs:
        for part in ("rail", "slab", "total"):
            name = f"sound_power_{part}_dBA"
            scalars[name], units[name] = float(res["LwA_dB"][part]), "dB(A) re 1 pW"
            name = f"sound_power_{part}_dB"
            arrays[name], units[name] = np.asarray(res["Lw_dB"][part]).tolist(), "dB re 1 pW"
            axes[name] = {"band_Hz": res["bands"].nominal.tolist()}
    if "passby" in outs:
        for pos, pb in res["passby"].items():
            for q in ("LpAeq_Tp", "TEL"):
                name = f"passby_{q}_{pos}_dBA"
                scalars[name], units[name] = float(pb[q]), "dB(A) re 20 uPa"


# ----------------------------------------------------------------------------- running a study


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def local_cluster(n_workers: int | None = None):
    """The embedded default: a Dask ``LocalCluster`` of ``n_workers`` (default: the cores this
    process may use) single-threaded worker processes, scheduler and workers bound to 127.0.0.1,
    the dashboard off (the scheduler's small HTTP endpoint on a free port of 127.0.0.1), a task
    whose worker dies not retried (its case is recorded as failed)."""
    import dask
    from distributed import LocalCluster

    n = _cores() if n_workers is None else n_workers
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                            dashboard_address=None, worker_dashboard_address=None,
                            scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
                            silence_logs=logging.ERROR)


def _check_scheduler(scheduler: Any, n_workers: Any) -> str:
    """``"serial"``, ``"local"``, ``"address"`` or ``"client"``."""
    if n_workers is not None and (isinstance(n_workers, bool) or not isinstance(n_workers, int) or n_workers < 1):
        raise ParameterError("n_workers", "an integer >= 1", n_workers)
    if scheduler is None or scheduler == "local":
        return "local"
    kind = None
    if scheduler == "serial":
        kind = "serial"
    elif isinstance(scheduler, str):
        if "://" not in scheduler and ":" not in scheduler:
            raise ParameterError("scheduler", "'serial', 'local' or a scheduler address such as "
                                              "tcp://host:8786", scheduler)
        kind = "address"
    elif type(scheduler).__name__ == "Client" and hasattr(scheduler, "submit"):
        kind = "client"
    else:
        raise ParameterError("scheduler", "'serial', 'local', a scheduler address or a distributed.Client",
                             scheduler)
    if n_workers is not None:
        raise ParameterError("n_workers", f"no value with scheduler={scheduler!r} (it sizes the local cluster "
                                          "only)", n_workers)
    return kind


def _read_record(path: Path) -> dict | None:
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) and record.get("format") == RECORD_FORMAT else None


def run_study(study: Study | str | os.PathLike, out: str | os.PathLike, scheduler: Any = None,
              n_workers: int | None = None, *, progress: bool = False, plots: bool = True,
              retry_failed: bool = True, cache_dir: str | os.PathLike | None = None):
    """Run a study; returns the results table (a pandas DataFrame, one row per case).

    Parameters
    ----------
    study : Study or path
        A :class:`Study` or the path of a study file (:func:`load_study`).
    out : path
        The study directory: ``results.parquet``, ``study.json``, ``sensitivity.csv``, ``plots/``,
        ``cases/`` (one record per case), ``runs/`` (the co-simulations), ``cache/``.
    scheduler : None, "local", "serial", address or distributed.Client
        None / "local": a :func:`local_cluster` of ``n_workers`` (default: the cores);
        "serial": in this process, one case after the other; "tcp://host:port": an existing
        Dask cluster (``out`` should then be on a file system the workers share); a Client: its
        cluster (left open).
    progress : bool
        A tqdm progress bar on stderr.
    plots : bool
        Write the plots and the sensitivity ranking.
    retry_failed : bool
        Rerun the cases whose record says ``failed`` (the ``ok`` ones are always skipped).
    cache_dir : path, optional
        The shared kernel cache (default ``out/cache``).

    ``table.attrs`` holds ``summary`` (counts: cases, ran, skipped, ok, failed, pending, kernel cache
    hits and misses; wall time), ``cluster`` (scheduler and worker addresses) and ``files``.
    A KeyboardInterrupt stops the study after writing the table of the cases finished so far
    (the others have ``status = "pending"``), then propagates.
    """
    kind = _check_scheduler(scheduler, n_workers)
    if not isinstance(study, Study):
        study = load_study(study)
    out = Path(out).resolve()
    cache = Path(cache_dir).resolve() if cache_dir is not None else out / "cache"
    records_dir = out / "cases"
    records_dir.mkdir(parents=True, exist_ok=True)
    cache.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    records: dict = {}
    todo = []
    for case in study.cases:
        rec = _read_record(records_dir / f"{case.case_id}.json")
        if rec is not None and (rec.get("status") == "ok" or (rec.get("status") == "failed" and not retry_failed)):
            records[case.case_id] = rec
        else:
            todo.append(case)
    skipped = len(records)
    info = {"kind": kind, "scheduler": None, "workers": [], "http_port": None, "dashboard": False}
    state = {"ran": 0, "status": "running"}
    _write_study_json(study, out, cache, records, info, state, t_start)

    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(study.cases), initial=skipped, desc=f"sweep {study.name}", unit="case",
                   file=sys.stderr, leave=True)

    def on_record(record: dict) -> None:
        _atomic_write(records_dir / f"{record['case_id']}.json", json.dumps(record, indent=1) + "\n")
        records[record["case_id"]] = record
        state["ran"] += 1
        if bar is not None:
            failed = sum(1 for r in records.values() if r.get("status") == "failed")
            bar.set_postfix(failed=failed, refresh=False)
            bar.update(1)

    tasks = []
    for case in todo:
        task = dict(case.task)
        task.update(cache_dir=os.fspath(cache), out=os.fspath(out))
        tasks.append(task)
    try:
        if kind == "serial":
            for task in tasks:
                on_record(run_case(task))
        elif tasks:
            _run_distributed(tasks, kind, scheduler, n_workers, on_record, info)
        state["status"] = "finished"
    except BaseException as exc:
        state["status"] = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"error: {exc}"
        raise
    finally:
        if bar is not None:
            bar.close()
        table = _write_table(study, records, out)
        files = [out / "results.parquet"]
        if plots and state["status"] == "finished":
            files += _write_plots(study, table, out)
        summary = _write_study_json(study, out, cache, records, info, state, t_start, skipped=skipped,
                                    files=files + [out / "study.json"])
        table.attrs.update({"summary": summary, "cluster": info, "files": [os.fspath(f) for f in files]
                            + [os.fspath(out / "study.json")]})
    return table


def _run_distributed(tasks: list, kind: str, scheduler: Any, n_workers: int | None,
                     on_record: Callable[[dict], None], info: dict) -> None:
    """Submit the cases to a Dask cluster; record each as it completes. Cases that share a kernel
    wait for the first of them (its record is their argument), which builds it."""
    from distributed import Client, as_completed

    cluster = None
    if kind == "client":
        client = scheduler
    elif kind == "local":
        cluster = local_cluster(n_workers)
        client = Client(cluster)
    else:
        client = Client(scheduler, timeout="30s")
    futures = {}
    try:
        sched = client.scheduler_info()
        info.update(scheduler=sched.get("address"), workers=sorted(sched.get("workers", {})),
                    http_port=(sched.get("services") or {}).get("dashboard"),
                    dashboard=False if kind == "local" else None)  # local: off; other clusters: theirs
        first: dict = {}
        for task in tasks:
            key = task["kernel_key"]
            dep = first.get(key) if key else None
            future = client.submit(run_case, task, dep, key=f"slabtrack-case-{task['case_id']}-{uuid.uuid4().hex[:6]}",
                                   pure=False, retries=0)
            if key and dep is None:
                first[key] = future
            futures[future] = task
        for future in as_completed(list(futures)):
            task = futures[future]
            try:
                record = future.result()
            except Exception as exc:  # noqa: BLE001 - a dead worker or a failed dependency: the case failed
                record = _jsonable({"format": RECORD_FORMAT, "case_id": task["case_id"], "index": task["index"],
                                    "params": task["params"], "status": "failed",
                                    "error": f"{type(exc).__name__}: {exc} (the task did not return; "
                                             "its worker may have died)",
                                    "scalars": {}, "arrays": {}, "units": {}, "axes": {}, "timing_s": {},
                                    "kernel_cache_hit": None, "radiation_cache_hit": None, "warnings": []})
            on_record(record)
    except BaseException:
        for future in futures:
            future.cancel()
        raise
    finally:
        if kind != "client":
            client.close()
        if cluster is not None:
            cluster.close()


# ----------------------------------------------------------------------------- the table, study.json, plots


def _write_table(study: Study, records: Mapping, out: Path):
    """results.parquet: one row per case (case, case_id, the varied parameters, status, error, the
    scalar outputs, the spectra as list columns, timing and cache columns); units and the axes of
    the spectra in the schema metadata ``slabtrack_sweep``."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    scalar_names, array_names, units, axes = [], [], {}, {}
    for case in study.cases:
        rec = records.get(case.case_id) or {}
        for name in rec.get("scalars", {}):
            if name not in scalar_names:
                scalar_names.append(name)
        for name in rec.get("arrays", {}):
            if name not in array_names:
                array_names.append(name)
        units.update(rec.get("units", {}))
        for name, axis in rec.get("axes", {}).items():
            axes.setdefault(name, axis)
    rows = []
    for case in study.cases:
        rec = records.get(case.case_id)
        row = {"case": case.index, "case_id": case.case_id}
        row.update({name: case.params[name] for name in study.varied})
        row["status"] = rec.get("status", "pending") if rec else "pending"
        row["error"] = rec.get("error") if rec else None
        scal = (rec or {}).get("scalars", {})
        arr = (rec or {}).get("arrays", {})
        for name in scalar_names:
            v = scal.get(name)
            row[name] = float("nan") if v is None else float(v)
        for name in array_names:
            row[name] = arr.get(name)
        timing = (rec or {}).get("timing_s", {})
        row["wall_s"] = timing.get("case", float("nan"))
        row["fmu_init_s"] = timing.get("fmu_init", float("nan"))
        row["kernel_cache_hit"] = (rec or {}).get("kernel_cache_hit")
        row["radiation_cache_hit"] = (rec or {}).get("radiation_cache_hit")
        rows.append(row)
    table = pd.DataFrame(rows)
    meta = {"study": study.name, "varied": list(study.varied), "design": study.design,
            "scalar_outputs": scalar_names, "array_outputs": array_names, "units": units, "axes": axes,
            "parameter_units": {n: parameter_unit(n) for n in study.varied}}
    arrow = pa.Table.from_pandas(table, preserve_index=False)
    arrow = arrow.replace_schema_metadata({**(arrow.schema.metadata or {}),
                                           b"slabtrack_sweep": json.dumps(_jsonable(meta)).encode()})
    tmp = out / f".results.parquet.{os.getpid()}.tmp"
    pq.write_table(arrow, tmp)
    os.replace(tmp, out / "results.parquet")
    table.attrs["sweep"] = _jsonable(meta)
    return table


def _write_study_json(study: Study, out: Path, cache: Path, records: Mapping, info: dict, state: dict,
                      t_start: float, skipped: int = 0, files: Sequence = ()) -> dict:
    from . import __version__

    status = [((records.get(c.case_id) or {}).get("status") or "pending") for c in study.cases]
    hits = [(records.get(c.case_id) or {}).get("kernel_cache_hit") for c in study.cases]
    summary = {"status": state["status"], "cases": len(study.cases), "ran": state["ran"], "skipped": skipped,
               "ok": status.count("ok"), "failed": status.count("failed"), "pending": status.count("pending"),
               "kernel_cache_hits": sum(1 for h in hits if h is True),
               "kernel_cache_misses": sum(1 for h in hits if h is False),
               "kernels_in_cache": len(list(cache.glob("kernel-*.bin"))), "wall_s": time.perf_counter() - t_start}
    doc = {"slabtrack_version": __version__, "record_format": RECORD_FORMAT,
           "written": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
           "name": study.name, **study.document, "cache_dir": os.fspath(cache), "cluster": info,
           "summary": summary, "files": [os.fspath(f) for f in files],
           "cases": [{"case": c.index, "case_id": c.case_id, "params": c.params, "status": s}
                     for c, s in zip(study.cases, status)]}
    _atomic_write(out / "study.json", json.dumps(_jsonable(doc), indent=1) + "\n")
    return summary


def _linear(values: np.ndarray, level: bool, amplitude_db: bool) -> np.ndarray:
    """Values on their linear scale: a level in dB (power) -> 10^(L/10); an amplitude in dB
    (a ``*_db`` parameter such as roughness.offset_db) -> 10^(x/20)."""
    if level:
        return 10.0 ** (values / 10.0)
    if amplitude_db:
        return 10.0 ** (values / 20.0)
    return values


def _is_level(name: str) -> bool:
    return name.endswith("_dB") or name.endswith("_dBA")


def sensitivity(table, params: Sequence[str], outputs: Sequence[str]):
    """Sensitivity of each scalar output to each varied parameter, over the cases that finished.

    Per (output y, parameter p): the main-effect means ``m_k = mean(y | p = v_k)`` over the levels
    ``v_k`` of p; ``swing = max m_k - min m_k`` (in y's unit: the range-based measure, which ranks
    the parameters); ``importance = swing / sum of the swings of y`` (0..1); ``elasticity``: the
    least-squares slope of ``ln m_k`` against ``ln v_k``, i.e. d ln(y)/d ln(p), with levels in dB
    (outputs ``*_dB``, ``*_dBA``) taken as powers and ``*_db`` parameters as amplitudes, NaN where a
    logarithm is undefined (a value <= 0) and for seeds (``*.seed``: labels, not magnitudes).
    ``rank`` 1 is the parameter with the largest swing.
    In a [list] design the parameters move together: their sensitivities are those of the path.
    Returns a DataFrame with columns output, parameter, swing, importance, elasticity, rank, levels.
    """
    import pandas as pd

    ok = table[table["status"] == "ok"]
    rows = []
    for y in outputs:
        part = []
        for p in params:
            x = ok[p]
            if not all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in x):
                continue
            data = pd.DataFrame({"x": x.astype(float), "y": ok[y].astype(float)}).dropna()
            means = data.groupby("x")["y"].mean()
            if len(means) < 2:
                continue
            levels = means.index.to_numpy(dtype=float)
            m = means.to_numpy(dtype=float)
            swing = float(m.max() - m.min())
            lx = _linear(levels, False, p.endswith("_db"))
            ly = _linear(m, _is_level(y), False)
            elasticity = float("nan")
            if p.endswith(".seed"):
                pass  # a seed labels a realization; it has no magnitude
            elif swing == 0.0:
                elasticity = 0.0
            elif np.all(lx > 0) and np.all(ly > 0) and np.ptp(np.log(lx)) > 0:
                elasticity = float(np.polyfit(np.log(lx), np.log(ly), 1)[0])
            part.append({"output": y, "parameter": p, "swing": swing, "elasticity": elasticity,
                         "levels": len(means)})
        total = sum(r["swing"] for r in part)
        order = sorted(range(len(part)), key=lambda i: -part[i]["swing"])
        for rank, i in enumerate(order, start=1):
            part[i]["importance"] = part[i]["swing"] / total if total > 0 else 0.0
            part[i]["rank"] = rank
        rows += part
    return pd.DataFrame(rows, columns=["output", "parameter", "swing", "importance", "elasticity", "rank", "levels"])


def _write_plots(study: Study, table, out: Path) -> list:
    """plots/<output>.png (each scalar output against each varied parameter), plots/sensitivity.png
    and sensitivity.csv."""
    from .plots import plot_sweep_output, plot_sweep_sensitivity

    meta = table.attrs.get("sweep", {})
    outputs = [o for o in meta.get("scalar_outputs", []) if table.loc[table["status"] == "ok", o].notna().sum() >= 2]
    params = [p for p in study.varied
              if all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in table[p])]
    if not outputs or not params:
        return []
    plots = out / "plots"
    plots.mkdir(exist_ok=True)
    files = []
    units = meta.get("units", {})
    for y in outputs:
        files.append(Path(plot_sweep_output(table, y, params, plots / f"{y}.png", unit=units.get(y, ""),
                                            param_units={p: parameter_unit(p) for p in params})))
    sens = sensitivity(table, params, outputs)
    sens.to_csv(out / "sensitivity.csv", index=False)
    files.append(out / "sensitivity.csv")
    if len(sens):
        files.append(Path(plot_sweep_sensitivity(sens, plots / "sensitivity.png")))
    return files
