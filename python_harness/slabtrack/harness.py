"""``slabtrack.simulate``: a vehicle on the slab track, co-simulated with the track FMU.

This is the user-facing layer over :mod:`slabtrack.cosim`: it reads and checks the inputs (vehicle,
track, roughness, speed, steps), runs the co-simulation, writes the result files and plots, and
returns the result table. Bad input raises :class:`~slabtrack.errors.ParameterError` naming the
field before anything runs.
"""

from __future__ import annotations

import datetime as _dt
import json
import warnings as _warnings
import math
import os
from pathlib import Path
from typing import Any, Mapping

from .errors import ParameterError
from .params import TrackSpec, load_track_file

__all__ = ["simulate", "DEFAULT_SPEED", "DEFAULT_DURATION", "DEFAULT_ROUGHNESS", "load_roughness_spec", "roughness_per_rail",
           "as_track_spec"]

#: The default case: 300 km/h for 1 s with the ISO 3095 limit roughness.
DEFAULT_SPEED = 300.0 / 3.6
DEFAULT_DURATION = 1.0
DEFAULT_ROUGHNESS = {"kind": "iso3095", "seed": 1, "components_per_band": 32}
#: The FMU's default internal step [s] (modelDescription: internal_step start value).
DEFAULT_INTERNAL_STEP = 1e-4
#: Above this communication step [s] the wheel/rail contact dynamics (a broad peak of the contact
#: force response at 0.9-1.4 kHz on the default track) are no longer resolved: the implicit
#: coupling's error grows from 3 % at 5e-4 s to 8 % at 7e-4 s and the result is meaningless at
#: 1e-3 s (docs/cosim.md, coupling study). A run above it gets a warning in its metadata.
CONTACT_RESOLUTION_STEP = 5e-4


def _finite(name: str, value: Any, *, positive: bool = False, nonnegative: bool = False) -> float:
    if isinstance(value, (bool, str, bytes)):
        raise ParameterError(name, "a number", value)
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, "a number", value) from None
    if not math.isfinite(x):
        raise ParameterError(name, "a finite number", value)
    if positive and x <= 0:
        raise ParameterError(name, "a number > 0", value)
    if nonnegative and x < 0:
        raise ParameterError(name, "a number >= 0", value)
    return x


def load_roughness_spec(value: Any) -> tuple[dict | None, Path | None]:
    """A roughness spec from a dict, a JSON file path, an inline JSON text or a kind name
    (``"iso3095"``, ``"none"``). Returns ``(spec, base_dir)`` with the directory relative paths in
    the spec resolve against."""
    if value is None:
        return dict(DEFAULT_ROUGHNESS), None
    if isinstance(value, Mapping):
        return dict(value), None
    if isinstance(value, (str, os.PathLike)):
        text = os.fspath(value).strip()
        if text.startswith("{"):
            try:
                return json.loads(text), None
            except json.JSONDecodeError as exc:
                raise ParameterError("roughness", "a JSON object", text, note=str(exc)) from None
        path = Path(text)
        if path.suffix.lower() == ".json" or path.is_file():
            try:
                doc = json.loads(path.read_text(encoding="utf-8"))
            except OSError as exc:
                raise ParameterError("roughness", "a readable roughness file", text, note=exc.strerror or str(exc)) from None
            except json.JSONDecodeError as exc:
                raise ParameterError("roughness", "a JSON roughness file", text, note=str(exc)) from None
            if not isinstance(doc, dict):
                raise ParameterError("roughness", "a JSON object in the roughness file", doc)
            return doc, path.parent
        return {"kind": text}, None
    raise ParameterError("roughness", "a dict, a JSON file path or a kind name", value)


def roughness_per_rail(value: Any, n_rails: int, min_wavelength: float | None) -> tuple[dict | None, list]:
    """``(spec, [Roughness per rail])`` from a roughness spec (:func:`load_roughness_spec`).

    ``"rails": "same"`` (the default) puts one realization on every rail; ``"independent"`` draws one
    per rail. The vertical vehicle has no roll, so independent left/right roughness shifts load
    between the wheels of a rigid wheelset (docs/cosim.md).
    """
    from .roughness import roughness_from_spec

    spec, base_dir = load_roughness_spec(value)
    spec = dict(spec) if spec is not None else None
    mode = spec.pop("rails", "same") if spec else "same"
    if mode not in ("same", "independent"):
        raise ParameterError("roughness.rails", "'same' or 'independent'", mode)
    rough = [roughness_from_spec(spec, base_dir=base_dir, rail=r if mode == "independent" else 0,
                                 min_wavelength=min_wavelength) for r in range(n_rails)]
    if spec is not None:
        spec["rails"] = mode
    return spec, rough


def as_track_spec(track: Any) -> TrackSpec:
    """A TrackSpec from a TrackSpec, a dict or a track file path (None: the default track)."""
    if track is None:
        return TrackSpec.default()
    if isinstance(track, TrackSpec):
        return track
    if isinstance(track, Mapping):
        return TrackSpec.from_dict(dict(track))
    return load_track_file(track)


def simulate(vehicle: Any = None, track: Any = None, speed: float | None = None, roughness: Any = None,
             duration: float = DEFAULT_DURATION, step: float | None = None, coupling: str = "implicit",
             out: str | os.PathLike | None = None, *, progress: bool = False, plots: bool = True,
             fmu: str | os.PathLike | None = None, fmu_settings: Mapping[str, Any] | None = None,
             start_position: float = 0.0, vehicle_substeps: int = 1, vehicle_integrator: str = "rk4",
             extrapolate: bool = True, coupled_wheels: bool = False):
    """Co-simulate a vehicle on the slab track; returns the result table (a pandas DataFrame).

    Parameters
    ----------
    vehicle : VehicleModel, dict, path or name, optional
        A vehicle file (JSON with a ``model`` key), its dict, or ``"wheel"``, ``"quarter"``,
        ``"full"`` for the packaged defaults. Default: the full vehicle.
    track : TrackSpec, dict or path, optional
        The track file (default: the packaged default track).
    speed : float, optional
        m/s, default 300 km/h.
    roughness : dict, path, JSON text or kind name, optional
        The combined wheel/rail roughness spec (:mod:`slabtrack.roughness`); default the
        ISO 3095 limit spectrum, ``"none"`` for a smooth rail. Wavelengths shorter than
        ``speed / frequency_limit`` of the track FMU are dropped (they would alias).
    duration : float
        Simulated time [s].
    step : float, optional
        Communication step [s], default the FMU's internal step (1e-4 s).
    coupling : {"implicit", "gauss-seidel", "jacobi"}
        See :mod:`slabtrack.cosim`.
    out : path, optional
        Directory for ``results.csv``, ``results.parquet``, ``results.json`` and the plots.
    fmu_settings : dict, optional
        FMU parameters (numerical settings such as ``internal_step``), by FMU variable name.
    coupled_wheels : bool
        False (default): one track FMU per contact, each seeing only its own force. True: one
        multi-contact FMU per rail, so that the wheels on a rail feel each other through it
        (docs/fmu.md, "Several contacts"; docs/cosim.md, "Coupled wheels").

    The table's columns are ``time``, ``position``, ``contact_force``, ``rail_displacement``,
    ``wheel_displacement``, ``rail_velocity``, ``slab_displacement``, ``pad_force``,
    ``roughness`` (with ``_<i>`` per contact for several contacts), in SI units;
    ``.attrs`` holds the run metadata, including ``complete``.
    """
    from . import __version__
    from .cosim import COUPLINGS, CosimError, CosimSetup, fmu_frequency_limit, run_cosim
    from .fmu import packaged_fmu
    from .results import ResultWriter, run_table
    from .track import Track
    from .vehicle import VehicleModel, load_vehicle

    veh = vehicle if isinstance(vehicle, VehicleModel) else load_vehicle(vehicle)
    spec = as_track_spec(track)
    Track(spec)  # the core's range checks
    speed = DEFAULT_SPEED if speed is None else _finite("speed", speed, nonnegative=True)
    duration = _finite("duration", duration, positive=True)
    settings = dict(fmu_settings or {})
    for name, value in settings.items():
        if not isinstance(value, (bool, str)):
            _finite(f"fmu_settings.{name}", value)
    internal = _finite("fmu_settings.internal_step", settings.get("internal_step", DEFAULT_INTERNAL_STEP), positive=True)
    step = internal if step is None else _finite("step", step, positive=True)
    if step > duration:
        raise ParameterError("step", f"a communication step <= the duration {duration:g} s", step)
    if coupling not in COUPLINGS:
        raise ParameterError("coupling", f"one of {', '.join(COUPLINGS)}", coupling)
    start_position = _finite("start_position", start_position)
    if not isinstance(coupled_wheels, bool):
        raise ParameterError("coupled_wheels", "True or False", coupled_wheels)
    if isinstance(vehicle_substeps, bool) or not isinstance(vehicle_substeps, int) or vehicle_substeps < 1:
        raise ParameterError("vehicle_substeps", "an integer >= 1", vehicle_substeps)
    fmu_path = Path(fmu) if fmu else packaged_fmu()
    if not fmu_path.is_file():
        raise ParameterError("fmu", "the path of a SlabTrack.fmu", os.fspath(fmu_path))

    warnings_list = []
    if step > CONTACT_RESOLUTION_STEP * (1 + 1e-9):
        warnings_list.append(
            f"step: {step:g} s is above {CONTACT_RESOLUTION_STEP:g} s, which resolves the wheel/rail contact "
            "dynamics near 1 kHz; the contact force may be wrong by far more than the coupling's usual error "
            "(docs/cosim.md, coupling study)")
    f_lim = fmu_frequency_limit(settings, internal)
    min_wavelength = speed / f_lim if speed > 0 else None
    rough_spec, rough = roughness_per_rail(roughness, int(max(veh.contact_rails)) + 1, min_wavelength)

    setup = CosimSetup(vehicle=veh, track=spec, roughness=rough, speed=speed, duration=duration, step=step,
                       coupling=coupling, start_position=start_position, fmu_path=fmu_path,
                       fmu_settings=settings, vehicle_substeps=vehicle_substeps,
                       vehicle_integrator=vehicle_integrator, extrapolate=bool(extrapolate),
                       coupled_wheels=bool(coupled_wheels))
    metadata = {
        "slabtrack_version": __version__,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "speed_m_per_s": speed, "duration_s": duration, "communication_step_s": step, "coupling": coupling,
        "start_position_m": start_position, "vehicle_substeps": vehicle_substeps,
        "coupled_wheels": bool(coupled_wheels),
        "vehicle_integrator": vehicle_integrator,
        "vehicle": {"model": veh.model, "params": veh.params, "contact_offsets_m": veh.contact_offsets,
                    "contact_rails": veh.contact_rails, "static_loads_N": veh.static_loads},
        "track": spec.to_dict(), "track_source": spec.source,
        "roughness": {"spec": rough_spec, "per_rail": [r.describe() for r in rough],
                      "min_wavelength_m": min_wavelength},
        "fmu": {"path": os.fspath(fmu_path), "settings": settings, "frequency_limit_Hz": f_lim},
        "sign_convention": "displacements positive downward; forces positive pressing the rail down",
        "warnings": warnings_list,
    }
    for text in warnings_list:
        _warnings.warn(text, stacklevel=2)
    writer = ResultWriter(out, veh.n_contacts, metadata) if out is not None else None
    on_block = writer.append if writer else None
    try:
        run = run_cosim(setup, progress=progress, on_block=on_block)
    except CosimError as exc:
        if writer:
            writer.finish(exc.run)
        raise
    except KeyboardInterrupt as exc:
        if writer and getattr(exc, "run", None) is not None:
            writer.finish(exc.run)
        raise
    if writer:
        writer.finish(run)
        metadata = writer.metadata
    else:
        metadata.update({"status": run.status, "complete": run.complete, "timing_s": run.timing,
                         "fmu_sha256": run.fmu_sha256})
    table = run_table(run, metadata)
    if writer and plots:
        from .plots import plot_cosim
        files = plot_cosim(table, Path(out))
        writer.metadata["plots"] = table.attrs["plots"] = [os.fspath(p) for p in files]
        writer._write_json()
    return table
