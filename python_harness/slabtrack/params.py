"""Track parameter files: the JSON track format, its schema, defaults and checks.

A track file is a JSON object of blocks (``rail``, ``fastener``, ``slab``, ``support``,
``sleeper``, ``load``), each an object of SI values; keys named ``_comment`` (or
starting with ``_comment``) are allowed anywhere and ignored. The format is that of
the packaged ``data/default_track.json`` (see ``/work/shared/params/README.md``),
extended with the keys marked "extension" in :data:`SCHEMA`.

Every key has a default, equal to the packaged default track, so a file may give only
the values it changes; the results written by the CLI record the complete parameter
set that was used. Unknown keys, wrong types and the cheap cross-checks below raise
:class:`~slabtrack.errors.ParameterError` naming the dotted key. The physical range
checks (positive moduli, loss factors >= 0, ...) are done by the compiled core when a
:class:`~slabtrack.track.Track` is built.

Derived quantities (never given in the file):

* ``cell_length`` (m): ``slab.length + slab.gap`` for ``support.type = "separate_slabs"``,
  ``fastener.per_slab * fastener.spacing`` otherwise.
* fastener positions (m, within one cell, from the cell start = slab start):
  ``fastener.positions`` if given, else ``first_offset + k * spacing``, ``k = 0..per_slab-1``.
  When ``fastener.positions`` is given, ``fastener.per_slab`` is its length (giving both
  with different values is an error).

Python-side checks (those that need more than one key, plus types):
``fastener.spacing > 0``, ``fastener.per_slab >= 1``, ``slab.gap >= 0``,
``slab.length > 0`` (separate slabs), ``load.speed >= 0``, fastener positions strictly
increasing and within ``[0, slab.length]`` (separate slabs) or ``[0, cell_length)``
(continuous slab, sleepers).
"""

from __future__ import annotations

import copy
import json
import math
import numbers
import os
from dataclasses import dataclass, field as dataclass_field
from importlib import resources
from types import MappingProxyType
from typing import Any, Iterator, Mapping

from .errors import ParameterError

__all__ = [
    "Field",
    "SCHEMA",
    "BLOCKS",
    "CORE_KEYS",
    "SUPPORT_TYPES",
    "RAIL_MODELS",
    "TrackSpec",
    "load_track_file",
    "default_track_path",
    "schema_table",
]

SUPPORT_TYPES = ("separate_slabs", "continuous_slab", "sleepers")
RAIL_MODELS = ("timoshenko", "euler")

#: Kinds of value a key can hold.
FLOAT, INT, CHOICE, FLOAT_LIST = "float", "int", "choice", "float list"


@dataclass(frozen=True)
class Field:
    """One key of the track format.

    ``default`` is the value used when the key is absent (``None`` for the optional
    ``fastener.positions``). ``to_core`` says whether the key is passed unchanged to
    ``slabtrack._core.TrackModel``; the others only enter through derived values.
    """

    key: str
    kind: str
    unit: str
    default: Any
    description: str
    choices: tuple = ()
    to_core: bool = True

    @property
    def block(self) -> str:
        return self.key.split(".", 1)[0]

    @property
    def name(self) -> str:
        return self.key.split(".", 1)[1]


# The schema: the one place that lists the keys, their types, units and defaults.
# Defaults of the original keys equal data/default_track.json (a test checks this);
# sources and ranges: /work/shared/params/README.md.
SCHEMA: tuple = (
    # rail (one rail of the half track)
    Field("rail.E", FLOAT, "Pa", 205.9e9, "Young's modulus of rail steel"),
    Field("rail.G", FLOAT, "Pa", 79.2e9, "shear modulus of rail steel"),
    Field("rail.rho", FLOAT, "kg/m^3", 7850.0, "density of rail steel"),
    Field("rail.A", FLOAT, "m^2", 7.745e-3, "cross-section area (CHN60)"),
    Field("rail.I", FLOAT, "m^4", 3.217e-5, "vertical second moment of area (CHN60)"),
    Field("rail.kappa", FLOAT, "-", 0.4, "Timoshenko shear coefficient, vertical bending"),
    Field("rail.loss_factor", FLOAT, "-", 0.01, "hysteretic loss factor of the rail"),
    Field("rail.model", CHOICE, "-", "timoshenko", "beam theory (extension)", RAIL_MODELS),
    # fastener (rail pad + baseplate, per rail seat)
    Field("fastener.stiffness", FLOAT, "N/m", 60.0e6, "dynamic vertical stiffness of one fastener"),
    Field("fastener.loss_factor", FLOAT, "-", 0.25, "hysteretic loss factor of the fastener"),
    Field("fastener.dashpot", FLOAT, "N s/m", 0.0,
          "viscous dashpot of one fastener, in parallel (extension)"),
    Field("fastener.spacing", FLOAT, "m", 0.65, "fastener spacing", to_core=False),
    Field("fastener.per_slab", INT, "-", 10,
          "fasteners per slab (per cell for continuous slab and sleepers)", to_core=False),
    Field("fastener.first_offset", FLOAT, "m", 0.3,
          "first fastener measured from the slab (cell) start", to_core=False),
    Field("fastener.positions", FLOAT_LIST, "m", None,
          "explicit fastener positions within the cell from its start; if absent "
          "first_offset + k*spacing, k = 0..per_slab-1 (extension)"),
    # slab (half of the slab width)
    Field("slab.length", FLOAT, "m", 6.45, "slab length"),
    Field("slab.gap", FLOAT, "m", 0.05, "joint gap between separate slabs", to_core=False),
    Field("slab.E", FLOAT, "Pa", 36.0e9, "Young's modulus of the slab concrete"),
    Field("slab.rho", FLOAT, "kg/m^3", 2500.0, "density of the slab concrete"),
    Field("slab.width_half", FLOAT, "m", 1.275, "half of the slab width (half track)"),
    Field("slab.thickness", FLOAT, "m", 0.2, "slab thickness"),
    Field("slab.loss_factor", FLOAT, "-", 0.02, "hysteretic loss factor of the slab"),
    # support (what the slab rests on)
    Field("support.type", CHOICE, "-", "separate_slabs",
          "what the fasteners stand on (extension)", SUPPORT_TYPES),
    Field("support.stiffness_per_length", FLOAT, "N/m^2", 1.2e9,
          "elastic layer under the half slab, per metre of track"),
    Field("support.loss_factor", FLOAT, "-", 0.2, "hysteretic loss factor of the elastic layer"),
    Field("support.dashpot_per_length", FLOAT, "N s/m^2", 0.0,
          "viscous dashpot of the elastic layer per metre of track (extension)"),
    # sleeper (support.type = "sleepers"; per rail seat: half a sleeper). Typical
    # ballasted-track values, Thompson 2009 ch. 3, recalled.
    Field("sleeper.mass", FLOAT, "kg", 150.0, "sleeper mass per rail seat (extension)"),
    Field("sleeper.ballast_stiffness", FLOAT, "N/m", 1.0e8,
          "ballast stiffness per rail seat (extension)"),
    Field("sleeper.ballast_loss_factor", FLOAT, "-", 1.0, "ballast loss factor (extension)"),
    Field("sleeper.ballast_dashpot", FLOAT, "N s/m", 0.0,
          "viscous ballast dashpot per rail seat (extension)"),
    # load
    Field("load.speed", FLOAT, "m/s", 83.33, "default train speed (300 km/h)", to_core=False),
)

_FIELDS = {f.key: f for f in SCHEMA}

#: Block name -> tuple of key names in that block, in schema order.
BLOCKS = MappingProxyType({
    block: tuple(f.name for f in SCHEMA if f.block == block)
    for block in dict.fromkeys(f.block for f in SCHEMA)
})

#: The keys of the flat dict given to ``slabtrack._core.TrackModel`` (all always present).
CORE_KEYS = tuple(
    [f.key for f in SCHEMA if f.to_core and f.key != "fastener.positions"]
    + ["fastener.positions", "cell_length"]
)

_DERIVED_KEYS = {
    "cell_length": "slab.length + slab.gap (separate slabs) or fastener.per_slab * "
                   "fastener.spacing (otherwise)",
}

_COMMENT_PREFIX = "_comment"

_DEFAULT_TRACK_RESOURCE = "default_track.json"


def default_track_path() -> str:
    """File-system path of the packaged default track (``slabtrack/data/default_track.json``)."""
    return str(resources.files("slabtrack").joinpath("data", _DEFAULT_TRACK_RESOURCE))


# ----------------------------------------------------------------------------- parsing


class _JsonObject(dict):
    """A JSON object that remembers keys given more than once (json would keep the last)."""

    duplicates: tuple = ()


def _object_pairs(pairs):
    obj = _JsonObject()
    seen = []
    for key, value in pairs:
        if key in obj and not key.startswith(_COMMENT_PREFIX):
            seen.append(key)
        obj[key] = value
    obj.duplicates = tuple(seen)
    return obj


def _is_comment(key: object) -> bool:
    return isinstance(key, str) and key.startswith(_COMMENT_PREFIX)


def _check_duplicates(obj: Mapping, prefix: str) -> None:
    for key in getattr(obj, "duplicates", ()):
        dotted = f"{prefix}.{key}" if prefix else key
        raise ParameterError.from_message(dotted, f"{dotted}: key given more than once")


def _coerce(f: Field, value: object) -> object:
    """Check the type of one value and return it in canonical form (float, int, str, list)."""
    if f.kind == FLOAT:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ParameterError(f.key, f"a number in {f.unit}", value)
        out = float(value)
        if not math.isfinite(out):
            raise ParameterError(f.key, f"a finite number in {f.unit}", value)
        return out
    if f.kind == INT:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ParameterError(f.key, "an integer", value)
        return int(value)
    if f.kind == CHOICE:
        if not isinstance(value, str) or value not in f.choices:
            raise ParameterError(f.key, "one of " + ", ".join(repr(c) for c in f.choices), value)
        return value
    if f.kind == FLOAT_LIST:
        if value is None:
            return None
        if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__iter__"):
            raise ParameterError(f.key, f"a list of numbers in {f.unit}", value)
        items = list(value)
        if not items:
            raise ParameterError(f.key, f"a non-empty list of numbers in {f.unit}", value)
        out = []
        for i, item in enumerate(items):
            if (isinstance(item, bool) or not isinstance(item, numbers.Real)
                    or not math.isfinite(float(item))):
                raise ParameterError(f.key, f"finite numbers in {f.unit}", item,
                                     note=f"element {i}")
            out.append(float(item))
        return out
    raise AssertionError(f"unknown kind {f.kind!r}")  # pragma: no cover


def _read_blocks(doc: object) -> dict:
    """Type-check a nested document; return the values given, by dotted key."""
    if not isinstance(doc, Mapping):
        raise ParameterError("", "a JSON object of blocks (" + ", ".join(BLOCKS) + ")", doc)
    _check_duplicates(doc, "")
    values = {}
    for block, content in doc.items():
        if _is_comment(block):
            continue
        if block not in BLOCKS:
            raise ParameterError.from_message(
                str(block), f"{block}: unknown block; allowed blocks: {', '.join(BLOCKS)}")
        if not isinstance(content, Mapping):
            raise ParameterError(block, "an object of keys (" + ", ".join(BLOCKS[block]) + ")",
                                 content)
        _check_duplicates(content, block)
        for name, value in content.items():
            if _is_comment(name):
                continue
            dotted = f"{block}.{name}"
            if name not in BLOCKS[block]:
                raise ParameterError.from_message(
                    dotted, f"{dotted}: unknown key; allowed keys in '{block}': "
                            + ", ".join(BLOCKS[block]))
            values[dotted] = _coerce(_FIELDS[dotted], value)
    return values


def _resolve(given: Mapping) -> dict:
    """Fill defaults, run the cross-checks; return the full nested dict."""
    v = {f.key: given.get(f.key, f.default) for f in SCHEMA}

    if v["fastener.spacing"] <= 0.0:
        raise ParameterError("fastener.spacing", "a spacing > 0 m", v["fastener.spacing"])
    if v["fastener.per_slab"] < 1:
        raise ParameterError("fastener.per_slab", "an integer >= 1", v["fastener.per_slab"])
    if v["slab.gap"] < 0.0:
        raise ParameterError("slab.gap", "a gap >= 0 m", v["slab.gap"])
    if v["load.speed"] < 0.0:
        raise ParameterError("load.speed", "a speed >= 0 m/s", v["load.speed"])

    positions = v["fastener.positions"]
    if positions is not None:
        if "fastener.per_slab" in given and given["fastener.per_slab"] != len(positions):
            raise ParameterError(
                "fastener.positions", f"{given['fastener.per_slab']} positions "
                "(fastener.per_slab)", positions, note=f"{len(positions)} positions")
        v["fastener.per_slab"] = len(positions)

    separate = v["support.type"] == "separate_slabs"
    if separate and v["slab.length"] <= 0.0:
        raise ParameterError("slab.length", "a length > 0 m", v["slab.length"])
    cell = _cell_length(v)
    _check_positions(v, _positions(v), cell, separate)

    nested = {block: {} for block in BLOCKS}
    for f in SCHEMA:
        nested[f.block][f.name] = v[f.key]
    return nested


def _cell_length(v: Mapping) -> float:
    if v["support.type"] == "separate_slabs":
        return v["slab.length"] + v["slab.gap"]
    return v["fastener.per_slab"] * v["fastener.spacing"]


def _positions(v: Mapping) -> list:
    if v["fastener.positions"] is not None:
        return list(v["fastener.positions"])
    return [v["fastener.first_offset"] + k * v["fastener.spacing"]
            for k in range(v["fastener.per_slab"])]


def _check_positions(v: Mapping, positions: list, cell: float, separate: bool) -> None:
    given = v["fastener.positions"] is not None
    how = "" if given else (
        "derived as fastener.first_offset + k*fastener.spacing, k = 0..fastener.per_slab-1")
    for i in range(1, len(positions)):
        if not positions[i] > positions[i - 1]:
            raise ParameterError("fastener.positions", "strictly increasing positions",
                                 positions, note=f"element {i}")
    low, high = positions[0], positions[-1]
    if separate:
        ok = low >= 0.0 and high <= v["slab.length"]
        expected = f"positions within [0, slab.length = {v['slab.length']:g}] m"
    else:
        ok = low >= 0.0 and high < cell
        expected = f"positions within [0, cell_length = {cell:g}) m"
    if not ok:
        bad = low if low < 0.0 else high
        raise ParameterError("fastener.positions", expected, bad,
                             note="; ".join(filter(None, [how, f"positions {positions}"])))


def _freeze(nested: Mapping) -> Mapping:
    return MappingProxyType({
        block: MappingProxyType({
            name: tuple(value) if isinstance(value, list) else value
            for name, value in content.items()
        })
        for block, content in nested.items()
    })


# ----------------------------------------------------------------------------- TrackSpec


@dataclass(frozen=True)
class TrackSpec:
    """A complete, checked set of track parameters (immutable).

    ``data`` is the full nested mapping ``block -> key -> value`` (SI units, every key
    of :data:`SCHEMA` present; ``data["fastener"]["positions"]`` is ``None`` when the
    positions are derived). Index with dotted keys: ``spec["fastener.stiffness"]``.
    Build with :meth:`default`, :func:`load_track_file`, :meth:`from_dict` or
    :meth:`from_json`; change with :meth:`with_changes`.
    ``source`` (file path or ``"<default>"``) is informative and not compared.
    """

    data: Mapping
    source: str | None = dataclass_field(default=None, compare=False)

    def __hash__(self) -> int:
        return hash(self.to_json())

    # -- construction

    @classmethod
    def from_dict(cls, doc: Mapping, source: str | None = None) -> "TrackSpec":
        """Check a nested document (as read from JSON) and fill the defaults."""
        try:
            nested = _resolve(_read_blocks(doc))
        except ParameterError as err:
            raise (err.in_source(source) if source else err) from None
        return cls(_freeze(nested), source)

    @classmethod
    def from_json(cls, text: str, source: str | None = None) -> "TrackSpec":
        """Parse a track document from JSON text."""
        try:
            doc = json.loads(text, object_pairs_hook=_object_pairs)
        except json.JSONDecodeError as exc:
            where = f" in {source}" if source else ""
            raise ParameterError.from_message(
                "", f"invalid JSON{where}: {exc.msg} at line {exc.lineno} column {exc.colno}"
            ) from None
        return cls.from_dict(doc, source)

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> "TrackSpec":
        """Same as :func:`load_track_file`."""
        return load_track_file(path)

    @classmethod
    def default(cls) -> "TrackSpec":
        """The packaged default track (``slabtrack/data/default_track.json``)."""
        text = resources.files("slabtrack").joinpath("data", _DEFAULT_TRACK_RESOURCE).read_text(
            encoding="utf-8")
        return cls.from_json(text, source="<default>")

    def with_changes(self, changes: Mapping[str, Any]) -> "TrackSpec":
        """A new spec with some values replaced: ``spec.with_changes({"fastener.stiffness": 4e7})``.

        Keys are dotted. Giving ``fastener.positions`` without ``fastener.per_slab`` sets
        ``per_slab`` to the number of positions; ``"fastener.positions": None`` returns
        to positions derived from ``first_offset``, ``spacing`` and ``per_slab``;
        changing ``fastener.per_slab`` alone while positions are explicit is an error.
        All checks of a track file apply.
        """
        if not isinstance(changes, Mapping):
            raise ParameterError("changes", "a mapping of dotted keys to values", changes)
        doc = self.to_dict()
        for key, value in changes.items():
            if not isinstance(key, str) or key not in _FIELDS:
                if key in _DERIVED_KEYS:
                    raise ParameterError.from_message(
                        key, f"{key}: derived, cannot be set; it is {_DERIVED_KEYS[key]}")
                block = key.split(".", 1)[0] if isinstance(key, str) else None
                allowed = (", ".join(f"{block}.{n}" for n in BLOCKS[block]) if block in BLOCKS
                           else "dotted keys of the blocks " + ", ".join(BLOCKS))
                raise ParameterError.from_message(
                    str(key), f"{key}: unknown key; allowed: {allowed}")
            block, name = key.split(".", 1)
            if key == "fastener.positions" and value is None:
                doc[block].pop(name, None)
            else:
                doc[block][name] = copy.deepcopy(value)
        if "fastener.positions" in changes and "fastener.per_slab" not in changes:
            doc["fastener"].pop("per_slab", None)
        return TrackSpec.from_dict(doc)

    # -- access

    def __getitem__(self, key: str) -> Any:
        """Value of a dotted key; ``"fastener.positions"`` and ``"cell_length"`` give the
        resolved values (tuple of m, m)."""
        if key == "fastener.positions":
            return self.fastener_positions
        if key == "cell_length":
            return self.cell_length
        if key not in _FIELDS:
            raise KeyError(key)
        block, name = key.split(".", 1)
        return self.data[block][name]

    def keys(self) -> Iterator[str]:
        """The dotted keys of :data:`SCHEMA`."""
        return iter(_FIELDS)

    @property
    def support_type(self) -> str:
        """``"separate_slabs"``, ``"continuous_slab"`` or ``"sleepers"``."""
        return self.data["support"]["type"]

    @property
    def positions_given(self) -> bool:
        """True if ``fastener.positions`` was given explicitly."""
        return self.data["fastener"]["positions"] is not None

    @property
    def cell_length(self) -> float:
        """Length of the periodic cell, m."""
        return _cell_length(self._flat_values())

    @property
    def fastener_positions(self) -> tuple:
        """Fastener positions within the cell, m, from the cell (slab) start."""
        return tuple(_positions(self._flat_values()))

    @property
    def slab_middle(self) -> float:
        """Middle of the first slab, m: ``slab.length/2`` for separate slabs, else the
        middle of the first cell."""
        if self.support_type == "separate_slabs":
            return 0.5 * self.data["slab"]["length"]
        return 0.5 * self.cell_length

    @property
    def middle_fastener(self) -> float:
        """Position of the fastener nearest :attr:`slab_middle`, m (the lower one on a tie)."""
        return _nearest(self.fastener_positions, self.slab_middle, self.cell_length)

    @property
    def middle_midspan(self) -> float:
        """Mid-span of the fastener bay nearest :attr:`slab_middle`, m (the lower one on a tie).

        Bays include the one across the cell boundary, from the last fastener to the
        first fastener of the next cell.
        """
        a = self.fastener_positions
        ends = a[1:] + (a[0] + self.cell_length,)
        mids = tuple(0.5 * (x0 + x1) for x0, x1 in zip(a, ends))
        return _nearest(mids, self.slab_middle, self.cell_length)

    def _flat_values(self) -> dict:
        return {f.key: self.data[f.block][f.name] for f in SCHEMA}

    # -- export

    def to_flat(self) -> dict:
        """The flat dict for ``slabtrack._core.TrackModel``: exactly the keys of
        :data:`CORE_KEYS`, with ``fastener.positions`` (list, m) and ``cell_length`` (m)
        resolved."""
        values = self._flat_values()
        flat = {key: values[key] for key in CORE_KEYS if key in values}
        flat["fastener.positions"] = list(self.fastener_positions)
        flat["cell_length"] = self.cell_length
        return flat

    def to_dict(self) -> dict:
        """The full nested dict (a fresh copy), in the track-file format; derived
        positions are left out."""
        out = {}
        for block, content in self.data.items():
            out[block] = {}
            for name, value in content.items():
                if value is None:
                    continue
                out[block][name] = list(value) if isinstance(value, tuple) else value
        return out

    def to_json(self, indent: int | None = 2) -> str:
        """The complete track as a JSON track file (every key written)."""
        doc = {"_comment": "slabtrack track file, SI units; keys: slabtrack.params.SCHEMA"}
        doc.update(self.to_dict())
        return json.dumps(doc, indent=indent)

    def write(self, path: str | os.PathLike) -> None:
        """Write :meth:`to_json` to ``path``."""
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(self.to_json() + "\n")


# Tolerance for choosing among equidistant candidates: positions are given to mm or
# better, so distances within 1e-9 of the cell length are ties (broken to the lower).
_TIE_TOLERANCE = 1e-9


def _nearest(candidates, target: float, scale: float) -> float:
    dist = [abs(c - target) for c in candidates]
    best = min(dist)
    for c, d in zip(candidates, dist):
        if d <= best + _TIE_TOLERANCE * scale:
            return c
    raise AssertionError("unreachable")  # pragma: no cover


def load_track_file(path: str | os.PathLike) -> TrackSpec:
    """Read and check a JSON track file.

    Raises
    ------
    ParameterError
        Invalid JSON, unknown key, wrong type or failed cross-check; the message names
        the dotted key and ends with ``[in <path>]``.
    OSError
        The file cannot be read.
    """
    path = os.fspath(path)
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    return TrackSpec.from_json(text, source=path)


def schema_table() -> str:
    """The schema as a Markdown table (key, type, unit, default, description)."""
    rows = ["| key | type | unit | default | description |", "|---|---|---|---|---|"]
    for f in SCHEMA:
        kind = f.kind + (" (" + " / ".join(f.choices) + ")" if f.choices else "")
        default = "derived" if f.default is None else json.dumps(f.default)
        rows.append(f"| {f.key} | {kind} | {f.unit} | {default} | {f.description} |")
    for key, text in _DERIVED_KEYS.items():
        rows.append(f"| {key} | derived | m | - | {text} |")
    return "\n".join(rows)
