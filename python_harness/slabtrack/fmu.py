"""The track FMU (FMI 2.0 Co-Simulation) for users: where it is, and a copy with a track baked in.

The binary ``SlabTrack.fmu`` is built from ``fmu_src/`` and ``modelDescription/`` by the CMake
target ``fmu`` and installed with the package. :func:`write_fmu` copies it and, optionally, makes a
track file, a speed and numerical settings its start values: it rewrites the ``start``
attributes in ``modelDescription.xml`` and writes the same values to
``resources/start_values.txt``, which the binary reads at instantiation, so that an importer that
does not set start values still gets them. Nothing Python goes into the FMU.

Variable names are the dotted keys of the track file (``rail.E``, ``fastener.stiffness``, ...),
plus ``speed`` (the track file's ``load.speed``) and the numerical settings (``internal_step``,
``kernel_length``, ``frequency_limit``, ``kernel_phases``, ``kernel_harmonics``,
``damping_reference_frequency``, ``kernel_threads``, ``kernel_cache``, ``position_tolerance``).
Choices are enumerations: ``rail.model`` (1 timoshenko, 2 euler) and ``support.type``
(1 separate_slabs, 2 continuous_slab, 3 sleepers).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import tempfile
import zipfile
from importlib import resources
from pathlib import Path
from typing import Any, Mapping
from xml.etree import ElementTree as ET

from .errors import ParameterError
from .params import TrackSpec

__all__ = ["packaged_fmu", "fmu_variables", "variables_table", "start_values_for", "write_fmu", "wheel_offsets",
           "ENUMERATIONS", "MAX_WHEELS"]

#: Enumeration items of the FMU, by variable.
ENUMERATIONS = {
    "rail.model": {"timoshenko": 1, "euler": 2},
    "support.type": {"separate_slabs": 1, "continuous_slab": 2, "sleepers": 3},
}

# Track-file keys that the FMU takes under another name or not at all.
_RENAMED = {"load.speed": "speed"}
_NOT_IN_FMU = {"fastener.positions"}


def packaged_fmu() -> Path:
    """Path of the installed ``SlabTrack.fmu`` (``$SLABTRACK_FMU`` overrides it)."""
    env = os.environ.get("SLABTRACK_FMU")
    if env:
        path = Path(env)
        if not path.is_file():
            raise FileNotFoundError(f"SLABTRACK_FMU points to {env}, which is not a file")
        return path
    path = Path(str(resources.files("slabtrack") / "data" / "SlabTrack.fmu"))
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} is missing: install the package (pip install .), which builds the FMU, "
            "or set SLABTRACK_FMU to a SlabTrack.fmu")
    return path


def _model_description(fmu: Path) -> bytes:
    with zipfile.ZipFile(fmu) as z:
        return z.read("modelDescription.xml")


def fmu_variables(fmu: str | os.PathLike | None = None) -> dict:
    """``{name: {"vr", "type", "causality", "variability", "start", "unit"}}`` from the XML."""
    return _variables_of(_model_description(Path(fmu) if fmu else packaged_fmu()))


def _variables_of(xml) -> dict:
    root = ET.fromstring(xml)
    out = {}
    for sv in root.iter("ScalarVariable"):
        typ = next(iter(sv))
        out[sv.get("name")] = {
            "vr": int(sv.get("valueReference")), "type": typ.tag, "causality": sv.get("causality"),
            "variability": sv.get("variability"), "start": typ.get("start"), "unit": typ.get("unit"),
            "min": typ.get("min"), "max": typ.get("max"),
        }
    return out


def start_values_for(spec: TrackSpec | None = None, speed: float | None = None,
                     settings: Mapping[str, Any] | None = None) -> dict:
    """The FMU start values for a track, a speed and settings (only what differs from nothing:
    every track key is given, so a baked FMU does not depend on the binary's defaults)."""
    values: dict = {}
    if spec is not None:
        if spec.positions_given:
            raise ParameterError(
                "fastener.positions", "fasteners given by fastener.first_offset, fastener.spacing "
                "and fastener.per_slab (the FMU has no list parameters)", list(spec.fastener_positions))
        for key, value in spec.to_flat().items():
            if key in _NOT_IN_FMU or key == "cell_length":
                continue
            name = _RENAMED.get(key, key)
            if name in ENUMERATIONS:
                value = ENUMERATIONS[name][value]
            values[name] = value
        # Keys that the core does not take directly but the FMU does.
        for key in ("fastener.spacing", "fastener.per_slab", "fastener.first_offset", "slab.gap"):
            values[key] = spec[key]
        values["speed"] = spec["load.speed"]
    if speed is not None:
        values["speed"] = speed
    for name, value in (settings or {}).items():
        if name in ENUMERATIONS and isinstance(value, str):
            if value not in ENUMERATIONS[name]:
                raise ParameterError(name, f"one of {sorted(ENUMERATIONS[name])}", value)
            value = ENUMERATIONS[name][value]
        values[name] = value
    return values


def _format(value: Any, typ: str) -> str:
    if typ == "Boolean":
        return "true" if bool(value) else "false"
    if typ in ("Integer", "Enumeration"):
        if isinstance(value, bool) or not float(value).is_integer():
            raise ValueError(f"expected an integer, got {value!r}")
        return str(int(value))
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"expected a finite number, got {value!r}")
    return repr(x)


#: The most contacts one FMU can have (fmu_src/fmi2/variables.hpp).
MAX_WHEELS = 64


def wheel_offsets(wheels) -> list:
    """Checked contact offsets [m] along the rail, relative to the first contact (``wheels[0] = 0``)."""
    try:
        w = [float(x) for x in wheels]
    except (TypeError, ValueError):
        raise ParameterError("wheels", "a list of contact offsets in m (the first 0)", wheels) from None
    if not 1 <= len(w) <= MAX_WHEELS:
        raise ParameterError("wheels", f"1 to {MAX_WHEELS} contact offsets", wheels)
    if w[0] != 0.0:
        raise ParameterError("wheels", "offsets from the first contact (the first must be 0)", wheels)
    for i, x in enumerate(w):
        if not math.isfinite(x) or abs(x) > 1e4:
            raise ParameterError("wheels", "finite offsets within 10 km", wheels, note=f"contact {i + 1}: {x!r}")
        for j in range(i):
            if abs(x - w[j]) < 1e-3:
                raise ParameterError("wheels", "contacts at least 1 mm apart", wheels,
                                     note=f"contacts {j + 1} and {i + 1} are at {w[j]!r} and {x!r} m")
    return w


def _described(src: Path, n: int) -> tuple:
    """(GUID, <ModelVariables>, <ModelStructure>) for n contacts, from the FMU's own binary."""
    import ctypes
    with zipfile.ZipFile(src) as z, tempfile.TemporaryDirectory() as tmp:
        names = [i for i in z.namelist() if i.startswith("binaries/") and i.endswith((".so", ".dylib", ".dll"))]
        if not names:
            raise ParameterError("source", "an FMU with a binary", str(src))
        errors = []
        for name in names:
            path = Path(tmp) / name.replace("/", "_")
            path.write_bytes(z.read(name))
            try:
                lib = ctypes.CDLL(str(path))
            except OSError as exc:
                errors.append(str(exc))
                continue
            fn = lib.slabtrack_describe
            fn.restype = ctypes.c_size_t
            fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_size_t]
            size = fn(n, None, 0)
            buf = ctypes.create_string_buffer(size + 1)
            fn(n, buf, size + 1)
            guid, variables, structure = buf.value.decode("utf-8").split("\n", 2)
            i = structure.index("  <ModelStructure>")
            return guid, variables + "\n" + structure[:i].rstrip("\n"), structure[i:]
        raise ParameterError("source", "an FMU whose binary loads on this platform", str(src), note="; ".join(errors))


def _with_contacts(xml: str, src: Path, n: int) -> str:
    guid, variables, structure = _described(src, n)
    variables = variables.rstrip()
    xml, k = re.subn(r'guid="[^"]*"', f'guid="{guid}"', xml, count=1)
    a, b = xml.find("<ModelVariables>"), xml.find("</ModelStructure>")
    if k != 1 or a < 0 or b < 0:
        raise ParameterError("source", "a SlabTrack FMU (modelDescription.xml with ModelVariables and ModelStructure)", str(src))
    a = xml.rfind("\n", 0, a) + 1
    return xml[:a] + variables.strip("\n") + "\n\n" + structure + xml[b + len("</ModelStructure>"):]


def write_fmu(out: str | os.PathLike, spec: TrackSpec | None = None, speed: float | None = None,
              settings: Mapping[str, Any] | None = None, source: str | os.PathLike | None = None,
              wheels=None) -> Path:
    """Write the FMU to ``out``, with the given track / speed / settings as its start values.

    ``wheels``: offsets [m] of the contacts along the rail from the first one (``[0, 2.5]``: two
    contacts 2.5 m apart, the second ahead); the FMU then has one force input and one set of
    outputs per contact, coupled through the track (docs/fmu.md, "Several contacts"). A setting
    ``initial_force`` then applies to every contact (``initial_force[i]`` to one).
    Unknown names, outputs, and values of the wrong type raise :class:`ParameterError`
    naming the variable; nothing is written then.
    """
    src = Path(source) if source else packaged_fmu()
    values = start_values_for(spec, speed, settings)
    xml = _model_description(src).decode("utf-8")
    n = 1
    if wheels is not None:
        offsets = wheel_offsets(wheels)
        n = len(offsets)
        if n > 1:
            xml = _with_contacts(xml, src, n)
            if "initial_force" in values:
                preload = values.pop("initial_force")
                for i in range(n):
                    values.setdefault(f"initial_force[{i + 1}]", preload)
            for i in range(1, n):
                values[f"wheel_offset[{i + 1}]"] = offsets[i]
    variables = _variables_of(xml)
    lines = []
    formatted = {}
    for name, value in values.items():
        if name not in variables:
            raise ParameterError(name, "the name of an FMU parameter", value)
        var = variables[name]
        if var["causality"] != "parameter":
            raise ParameterError(name, "a parameter (inputs and outputs have no baked values)", value,
                                 note=f"causality {var['causality']}")
        try:
            text = _format(value, var["type"])
        except (TypeError, ValueError) as exc:
            raise ParameterError(name, f"a {var['type']} value", value, note=str(exc)) from None
        if var["type"] != "Boolean":
            x = float(text)
            if var["min"] is not None and x < float(var["min"]):
                raise ParameterError(name, f"a value >= {var['min']} (the FMU's min)", value)
            if var["max"] is not None and x > float(var["max"]):
                raise ParameterError(name, f"a value <= {var['max']} (the FMU's max)", value)
        formatted[name] = text
        lines.append(f"{name} = {1 if text == 'true' else 0 if text == 'false' else text}")

    for name, text in formatted.items():
        pattern = re.compile(r'(<ScalarVariable name="' + re.escape(name) + r'"[^>]*>\s*<\w+[^>]*?\sstart=")([^"]*)(")')
        xml, n = pattern.subn(lambda m: m.group(1) + text + m.group(3), xml, count=1)
        if n != 1:
            raise ParameterError(name, "a variable with a start value in modelDescription.xml", text)

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=out.parent, suffix=".fmu.tmp", delete=False) as tmp:
        tmp_path = Path(tmp.name)
    try:
        with zipfile.ZipFile(src) as zin, zipfile.ZipFile(tmp_path, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                if item.filename in ("modelDescription.xml", "resources/start_values.txt"):
                    continue
                zout.writestr(item, zin.read(item.filename))
            zout.writestr("modelDescription.xml", xml)
            if lines:
                header = "# start values baked by `slabtrack fmu`; the same as in modelDescription.xml\n"
                zout.writestr("resources/start_values.txt", header + "\n".join(lines) + "\n")
        shutil.move(os.fspath(tmp_path), os.fspath(out))
    finally:
        if tmp_path.exists():
            tmp_path.unlink()
    return out


def variables_table(fmu: str | os.PathLike | None = None) -> str:
    """The FMU's variables as a markdown table (docs/fmu.md carries it; a test keeps it true)."""
    root = ET.fromstring(_model_description(Path(fmu) if fmu else packaged_fmu()))
    rows = ["| name | causality | variability | type | unit | start | description |",
            "|---|---|---|---|---|---|---|"]
    for sv in root.iter("ScalarVariable"):
        typ = next(iter(sv))
        kind = typ.get("declaredType") or typ.tag
        rows.append(f"| `{sv.get('name')}` | {sv.get('causality')} | {sv.get('variability')} | {kind} | "
                    f"{typ.get('unit') or ''} | {typ.get('start') or ''} | {sv.get('description')} |")
    return "\n".join(rows)
