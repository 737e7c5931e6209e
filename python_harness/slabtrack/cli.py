"""Command line: ``slabtrack <command> [options]``.

Commands: ``receptance``, ``moving-load``, ``decay``, ``dispersion`` and ``analyse`` (all
four); ``fmu`` writes the track FMU; ``simulate`` runs a co-simulation (results.csv/.parquet/.json
and plots; SIGTERM or Ctrl-C leave the partial result, marked incomplete, and return 130); ``sweep`` runs a
parameter study on Dask distributed (:mod:`slabtrack.sweep`). Each
track-analysis command writes ``<name>.csv``, ``<name>.json`` (units, inputs, the complete track
parameters used, results) and ``<name>.png`` into ``--out`` (default ``./results``) and
prints the paths. Bad input prints ``error: <message>`` to stderr and returns 2; a
missing compiled extension returns 1.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from .errors import ParameterError
from .params import TrackSpec, load_track_file

__all__ = ["main", "build_parser"]

EXIT_OK, EXIT_FAILURE, EXIT_USAGE = 0, 1, 2

DEFAULT_OUT = "results"
DEFAULT_FMIN_HZ, DEFAULT_FMAX_HZ, DEFAULT_N_FREQ = 10.0, 5000.0, 400
#: Default moving-load frequency: near the pinned-pinned frequency of a 0.65 m bay,
#: where the fastener-passing sidebands are largest (PHYSICS_NOTES.md 3.5).
DEFAULT_MOVING_FREQ_HZ = 1000.0
#: Default number of load positions over one cell (0.05 m steps on the 6.5 m cell).
DEFAULT_N_POSITIONS = 130

_CSV_FORMAT = "{:.12g}"


class _UsageError(Exception):
    """Raised by the parser instead of exiting, so that main() can return 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # noqa: D401 - argparse API
        raise _UsageError(f"{message}\n{self.format_usage().rstrip()}")


def _number(minimum: float, strict: bool) -> Callable[[str], float]:
    relation = ">" if strict else ">="

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value) or (value <= minimum if strict else value < minimum):
            raise argparse.ArgumentTypeError(
                f"expected a finite number {relation} {minimum:g}, got {text!r}")
        return value

    return parse


def _count(minimum: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}")
        return value

    return parse


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (raises an internal usage error instead of exiting on bad input)."""
    parser = _Parser(prog="slabtrack",
                     description="Periodic slab track under stationary and moving harmonic loads.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="command")

    def add(name: str, help_text: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--track", metavar="FILE", default=None,
                       help="JSON track file (default: the packaged default track)")
        p.add_argument("--out", metavar="DIR", default=DEFAULT_OUT,
                       help=f"output directory (default: ./{DEFAULT_OUT})")
        return p

    def add_freqs(p: argparse.ArgumentParser) -> None:
        p.add_argument("--fmin", type=_number(0.0, True), default=DEFAULT_FMIN_HZ,
                       help=f"lowest frequency, Hz (default {DEFAULT_FMIN_HZ:g})")
        p.add_argument("--fmax", type=_number(0.0, True), default=DEFAULT_FMAX_HZ,
                       help=f"highest frequency, Hz (default {DEFAULT_FMAX_HZ:g})")
        p.add_argument("--n", type=_count(1), default=DEFAULT_N_FREQ,
                       help=f"number of log-spaced frequencies (default {DEFAULT_N_FREQ})")

    def add_moving(p: argparse.ArgumentParser) -> None:
        p.add_argument("--speed", type=_number(0.0, False), default=None,
                       help="load speed, m/s (default: load.speed of the track)")
        p.add_argument("--freq", type=_number(0.0, False), default=DEFAULT_MOVING_FREQ_HZ,
                       help=f"load frequency, Hz (default {DEFAULT_MOVING_FREQ_HZ:g})")
        p.add_argument("--positions", type=_count(1), default=DEFAULT_N_POSITIONS,
                       help="number of load positions over one cell "
                            f"(default {DEFAULT_N_POSITIONS})")
        p.add_argument("--n-harmonics", type=_count(0), default=None,
                       help="harmonic orders -N..N (default 4 x fasteners per cell)")

    def add_zones(p: argparse.ArgumentParser) -> None:
        p.add_argument("--zones", type=_count(0), default=0,
                       help="also plot Re b shifted by 2*pi*m/L, |m| <= ZONES (default 0)")

    add_freqs(add("receptance", "rail and slab point receptances above a fastener and at "
                                "mid-span"))
    add_moving(add("moving-load", "response to a moving harmonic load along one cell, and "
                                  "its harmonics"))
    add("decay", "EN 15461 decay rates of rail and slab, one-third octaves 100-5000 Hz")
    p = add("dispersion", "free-wave (Bloch) wavenumbers and attenuation")
    add_freqs(p)
    add_zones(p)
    p = add("analyse", "all four: receptance, moving-load, decay and dispersion")
    add_freqs(p)
    add_moving(p)
    add_zones(p)
    p = sub.add_parser("fmu", help="write the track FMU (FMI 2.0 Co-Simulation)",
                       description="Write SlabTrack.fmu, optionally with a track file, a speed and "
                                   "numerical settings as its start values.")
    p.add_argument("--out", metavar="PATH", default="SlabTrack.fmu",
                   help="FMU file to write (default: ./SlabTrack.fmu)")
    p.add_argument("--track", "-p", metavar="FILE", default=None,
                   help="JSON track file to bake in as start values (default: none, the FMU's "
                        "built-in default track)")
    p.add_argument("--speed", type=_number(0.0, False), default=None,
                   help="speed start value, m/s (default: load.speed of the track file)")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                   help="any other parameter start value, e.g. --set internal_step=5e-5 (repeatable)")
    p.add_argument("--wheels", metavar="X1,X2,...", default=None,
                   help="contact offsets along the rail from the first contact, m, e.g. 0,2.5,17.5,20: one "
                        "FMU with a force input and outputs per contact, coupled through the track "
                        "(default: one contact)")

    p = sub.add_parser("simulate", help="co-simulate a vehicle on the track (casadi vehicle + track FMU)",
                       description="Co-simulate a vehicle rolling on the slab track: the vehicle model "
                                   "(casadi) against one track FMU per contact (fmpy). With no options: the "
                                   "full vehicle at 300 km/h for 1 s on the default track with the ISO 3095 "
                                   "limit roughness. Writes results.csv, results.parquet, results.json and "
                                   "plots into --out.")
    p.add_argument("--vehicle", metavar="FILE|NAME", default=None,
                   help="vehicle JSON file, or wheel | quarter | full (default: full)")
    p.add_argument("--track", metavar="FILE", default=None,
                   help="JSON track file (default: the packaged default track)")
    p.add_argument("--speed", type=_number(0.0, False), default=None, help="speed, m/s (default 83.33 = 300 km/h)")
    p.add_argument("--roughness", metavar="FILE|JSON|KIND", default=None,
                   help="roughness spec: a JSON file, inline JSON, or iso3095 | none (default: iso3095)")
    p.add_argument("--duration", type=_number(0.0, True), default=1.0, help="simulated time, s (default 1)")
    p.add_argument("--step", type=_number(0.0, True), default=None,
                   help="communication step, s (default: the FMU's internal step, 1e-4)")
    p.add_argument("--coupling", choices=("implicit", "gauss-seidel", "jacobi"), default="implicit",
                   help="co-simulation coupling (default implicit)")
    p.add_argument("--coupled-wheels", action="store_true",
                   help="one multi-contact track FMU per rail, so that the wheels on a rail feel each other "
                        "through it (default: one FMU per contact)")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                   help="a track FMU parameter, e.g. --set internal_step=5e-5 (repeatable)")
    p.add_argument("--out", metavar="DIR", default=DEFAULT_OUT, help=f"output directory (default: ./{DEFAULT_OUT})")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    def add_can(p, vehicle_side: bool) -> None:
        p.add_argument("--interface", default="virtual",
                       help="python-can interface: virtual, socketcan, udp_multicast, ... (default virtual)")
        p.add_argument("--channel", default="slabtrack",
                       help="channel: a name for virtual, can0 for socketcan, a multicast group for udp_multicast")
        p.add_argument("--dbc", metavar="FILE", default=None, help="the message set (default: the packaged DBC)")
        p.add_argument("--vehicle", metavar="FILE|NAME", default=None, help="vehicle (default: full)")
        p.add_argument("--track", metavar="FILE", default=None, help="JSON track file (default track)")
        p.add_argument("--speed", type=_number(0.0, False), default=None, help="speed, m/s (default 83.33)")
        p.add_argument("--step", type=_number(0.0, True), default=1e-4, help="communication step, s (default 1e-4)")
        p.add_argument("--start-position", type=float, default=0.0, help="leading contact at t = 0, m")

    p = sub.add_parser("can-bridge", help="serve the track FMU on a CAN bus (lock-step, one answer per request)",
                       description="The track FMU on a CAN bus: each CONTACT_w request steps wheel w's FMU and is "
                                   "answered by one RAIL_w frame with the same counter; refused frames are "
                                   "reported on STATUS. Stops on a CONTROL stop frame, SIGINT/SIGTERM or "
                                   "--idle-timeout.")
    add_can(p, False)
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=[], help="a track FMU parameter")
    p.add_argument("--log", metavar="FILE", default=None, help="log every frame to FILE.asc or FILE.blf")
    p.add_argument("--idle-timeout", type=_number(0.0, True), default=None,
                   help="stop after this many seconds without a frame")
    p.add_argument("--with-vehicle", action="store_true",
                   help="also run the vehicle peer in this process (needed for the virtual interface); "
                        "takes --roughness, --duration, --out")
    p.add_argument("--roughness", default=None, help="(with --with-vehicle) roughness spec")
    p.add_argument("--duration", type=_number(0.0, True), default=0.1, help="(with --with-vehicle) s")
    p.add_argument("--out", metavar="DIR", default=DEFAULT_OUT, help="(with --with-vehicle) result directory")

    p = sub.add_parser("can-vehicle", help="the vehicle peer: drive a can-bridge with the casadi vehicle",
                       description="The vehicle side of a co-simulation over CAN: sends CONTACT_w frames, "
                                   "waits for the RAIL_w answers, steps the casadi vehicle; writes the result "
                                   "files into --out.")
    add_can(p, True)
    p.add_argument("--roughness", default=None, help="roughness spec (default iso3095)")
    p.add_argument("--duration", type=_number(0.0, True), default=0.1, help="simulated time, s (default 0.1)")
    p.add_argument("--out", metavar="DIR", default=DEFAULT_OUT, help=f"output directory (default ./{DEFAULT_OUT})")
    p.add_argument("--timeout", type=_number(0.0, True), default=10.0, help="seconds to wait for an answer")
    p.add_argument("--stop-bridge", action="store_true", help="send the CONTROL stop frame at the end")

    p = sub.add_parser("noise", help="radiated noise of a co-simulation: 2.5D BEM sound power and pass-by levels",
                       description="Offline noise post-processing of a result directory (results.csv/.parquet) or "
                                   "a CAN log (.asc/.blf): contact-force spectra, the core's moving-load wavenumber "
                                   "spectra, 2.5D BEM radiation of rail and slab, sound power per one-third octave "
                                   "(50-5000 Hz), A-weighted totals and the ISO 3095 pass-by levels; CSV/JSON, PNG "
                                   "and an HTML report into --out.")
    p.add_argument("results", metavar="RESULTS", help="result directory, results.csv/.parquet, or run.asc/.blf")
    p.add_argument("--out", metavar="DIR", default=None, help="output directory (default: RESULTS/noise)")
    p.add_argument("--track", metavar="FILE", default=None, help="track file (default: the one in the results)")
    p.add_argument("--speed", type=_number(0.0, True), default=None, help="speed, m/s (default: the run's)")
    p.add_argument("--points-per-band", type=_count(1), default=3,
                   help="moving-load solutions per one-third octave (default 3)")
    p.add_argument("--fmin", type=_number(0.0, True), default=50.0, help="lowest band, Hz (default 50)")
    p.add_argument("--fmax", type=_number(0.0, True), default=5000.0, help="highest band, Hz (default 5000)")
    p.add_argument("--ground-flow-resistivity", metavar="SIGMA", type=_number(0.0, True), default=None,
                   help="flow resistivity, Pa s/m^2, of a locally reacting Delany-Bazley ground beside the slab "
                        "(e.g. 2e5 for grass; default: a rigid ground)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    p = sub.add_parser("sweep", help="a parameter study on Dask distributed: track analyses, co-simulations, noise",
                       description="Run the cases of a study file (TOML: base case, parameters to vary, outputs; "
                                   "docs/sweeps.md) on a local Dask cluster sized to the machine, an existing "
                                   "cluster or serially. Writes results.parquet, study.json, per-case records "
                                   "(a rerun skips finished cases), plots and sensitivity.csv into --out.")
    p.add_argument("study", metavar="STUDY.toml", help="the study file")
    p.add_argument("--out", metavar="DIR", default=DEFAULT_OUT, help=f"study directory (default: ./{DEFAULT_OUT})")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="tcp://host:port of an existing Dask scheduler, or 'serial' for this process "
                        "(default: a local cluster)")
    p.add_argument("--workers", type=_count(1), default=None,
                   help="worker processes of the local cluster (default: one per core)")
    p.add_argument("--no-retry", action="store_true", help="do not rerun the cases that failed last time")
    p.add_argument("--no-plots", action="store_true", help="no plots and no sensitivity ranking")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def _settings(pairs: Sequence[str]) -> dict:
    out = {}
    for pair in pairs:
        name, sep, text = pair.partition("=")
        if not sep or not name.strip():
            raise ParameterError("--set", "NAME=VALUE", pair)
        text = text.strip()
        try:
            value: object = float(text)
        except ValueError:
            value = text  # an enumeration item name, checked by write_fmu
        out[name.strip()] = value
    return out


def _interrupt_on_sigterm() -> None:
    """SIGTERM ends a run like Ctrl-C: the partial result is written and marked incomplete."""
    import signal

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    try:
        signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        pass


def run_simulate(args) -> list:
    import warnings

    from .harness import simulate
    _interrupt_on_sigterm()
    warnings.simplefilter("ignore")  # the warnings are in results.json and printed below
    table = simulate(vehicle=args.vehicle, track=args.track, speed=args.speed, roughness=args.roughness,
                     duration=args.duration, step=args.step, coupling=args.coupling, out=args.out,
                     progress=not args.no_progress, fmu_settings=_settings(args.set),
                     coupled_wheels=args.coupled_wheels)
    out = Path(args.out) if getattr(args, "out", None) else Path(DEFAULT_OUT)
    timing = table.attrs.get("timing_s", {})
    print(f"simulated {args.duration:g} s in {timing.get('total_s', float('nan')):.1f} s of wall time "
          f"(FMU {timing.get('fmu_s', float('nan')):.1f} s, vehicle {timing.get('vehicle_s', float('nan')):.1f} s, "
          f"init {timing.get('init_s', float('nan')):.1f} s)")
    for text in table.attrs.get("warnings", []):
        print(f"warning: {text}", file=sys.stderr)
    return [out / "results.csv", out / "results.parquet", out / "results.json"] + \
        [Path(p) for p in table.attrs.get("plots", [])]


def _run_peer(bus, args, stop_bridge: bool) -> list:
    from .canbus import Codec, VehiclePeer, load_database
    from .harness import DEFAULT_SPEED, roughness_per_rail
    from .results import ResultWriter
    from .vehicle import load_vehicle
    veh = load_vehicle(args.vehicle)
    speed = DEFAULT_SPEED if args.speed is None else args.speed
    _, rough = roughness_per_rail(args.roughness, int(max(veh.contact_rails)) + 1, speed * 2.0 * args.step)
    codec = Codec(load_database(args.dbc) if args.dbc else None)
    peer = VehiclePeer(bus, veh, rough, speed, args.step, args.duration, args.start_position, codec,
                       timeout=getattr(args, "timeout", 10.0))
    writer = ResultWriter(args.out, veh.n_contacts, {
        "command": "can-vehicle", "interface": args.interface, "channel": args.channel, "speed_m_per_s": speed,
        "communication_step_s": args.step, "coupling": "gauss-seidel over CAN", "vehicle": veh.params,
        "roughness": [r.describe() for r in rough]})
    try:
        run = peer.run()
    except BaseException as exc:
        partial = getattr(exc, "run", None)
        if partial is not None:  # the samples so far, marked incomplete
            writer.append(partial, 0, partial.n_samples)
            writer.finish(partial)
        raise
    finally:
        if stop_bridge:
            try:
                peer.stop_bridge()
            except Exception:  # noqa: BLE001
                pass
    lat = np.asarray(peer.latency)
    writer.append(run, 0, run.n_samples)
    writer.finish(run, {"round_trip_latency_s": {"median": float(np.median(lat)), "p99": float(np.percentile(lat, 99))}})
    print(f"{run.n_samples} steps over {args.interface}:{args.channel}; round trip median "
          f"{np.median(lat) * 1e6:.0f} us, p99 {np.percentile(lat, 99) * 1e6:.0f} us")
    out = Path(args.out) if getattr(args, "out", None) else Path(DEFAULT_OUT)
    return [out / "results.csv", out / "results.parquet", out / "results.json"]


def run_can_bridge(args) -> list:
    import signal
    import threading

    from .canbus import open_bus, serve_bridge
    stop = threading.Event()

    def handler(signum, frame):
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(sig, handler)
        except ValueError:
            pass
    bus = open_bus(args.interface, args.channel)
    try:
        if not args.with_vehicle:
            counters = serve_bridge(bus, args.vehicle, args.track, args.speed, args.step, _settings(args.set),
                                    args.start_position, dbc=args.dbc, log=args.log,
                                    idle_timeout=args.idle_timeout, stop_event=stop,
                                    on_ready=lambda: print(f"bridge ready on {args.interface}:{args.channel}",
                                                           flush=True))
            print(f"bridge stopped: {counters.steps} steps, {counters.errors} refused frames "
                  f"(malformed {counters.malformed}, unknown id {counters.unknown_id}, counter gap "
                  f"{counters.counter_gap}, duplicate {counters.duplicate}, out of range {counters.out_of_range}, "
                  f"FMU error {counters.fmu_error})")
            return [Path(args.log)] if args.log else []
        peer_bus = open_bus(args.interface, args.channel)
        ready = threading.Event()
        result: dict = {}

        def serve():
            result["counters"] = serve_bridge(bus, args.vehicle, args.track, args.speed, args.step,
                                              _settings(args.set), args.start_position, dbc=args.dbc, log=args.log,
                                              idle_timeout=args.idle_timeout, stop_event=stop, on_ready=ready.set)

        thread = threading.Thread(target=serve, name="can-bridge", daemon=True)
        thread.start()
        ready.wait(120)
        try:
            written = _run_peer(peer_bus, args, stop_bridge=True)
        finally:
            stop.set()
            thread.join(30)
            peer_bus.shutdown()
        return written + ([Path(args.log)] if args.log else [])
    finally:
        bus.shutdown()


def run_noise(args) -> list:
    from .noise import noise_from_results
    from .track import Track
    src = Path(args.results)
    out = Path(args.out) if args.out else (src if src.is_dir() else src.parent) / "noise"
    track = None if args.track is None else Track(load_track_file(args.track))
    res = noise_from_results(src, out, track=track, speed=args.speed, points_per_band=args.points_per_band,
                             band_range=(args.fmin, args.fmax), progress=not args.no_progress,
                             ground_flow_resistivity=args.ground_flow_resistivity)
    la = res["LwA_dB"]
    print(f"sound power: rail {la['rail']:.1f}, slab {la['slab']:.1f}, total {la['total']:.1f} dB(A) re 1 pW")
    for pos, pb in res["passby"].items():
        print(f"pass-by at {pos}: L_pAeq,Tp {pb['LpAeq_Tp']:.1f} dB(A), TEL {pb['TEL']:.1f} dB(A)")
    return res["files"]


def run_sweep(args) -> list:
    from .sweep import load_study, run_study
    _interrupt_on_sigterm()
    if args.workers is not None and args.scheduler not in (None, "local"):
        raise ParameterError("--workers", "no value with --scheduler (it sizes the local cluster only)", args.workers)
    study = load_study(args.study)
    table = run_study(study, args.out, scheduler=args.scheduler, n_workers=args.workers,
                      progress=not args.no_progress, plots=not args.no_plots, retry_failed=not args.no_retry)
    s = table.attrs["summary"]
    kernels = (f"; kernels: {s['kernel_cache_misses']} built, {s['kernel_cache_hits']} loaded from the cache"
               if s["kernel_cache_hits"] + s["kernel_cache_misses"] else "")
    print(f"{s['cases']} cases: {s['ran']} run, {s['skipped']} finished before; {s['ok']} ok, {s['failed']} "
          f"failed{kernels}; {s['wall_s']:.1f} s")
    for row in table[table["status"] == "failed"].itertuples():
        print(f"warning: case {row.case} failed: {row.error}", file=sys.stderr)
    return [Path(f) for f in table.attrs["files"]]


def run_can_vehicle(args) -> list:
    from .canbus import open_bus
    bus = open_bus(args.interface, args.channel)
    try:
        return _run_peer(bus, args, stop_bridge=args.stop_bridge)
    finally:
        bus.shutdown()


def run_fmu(args) -> list:
    from .fmu import write_fmu
    spec = None if args.track is None else load_track_file(args.track)
    if spec is not None:
        from .track import Track
        Track(spec)  # the core's range checks, before anything is written
    wheels = None
    if args.wheels is not None:
        try:
            wheels = [float(x) for x in args.wheels.split(",")]
        except ValueError:
            raise ParameterError("--wheels", "comma-separated offsets in m, e.g. 0,2.5", args.wheels) from None
    return [write_fmu(args.out, spec, args.speed, _settings(args.set), wheels=wheels)]


# ----------------------------------------------------------------------------- output


def _jsonable(value):
    """numpy -> lists; complex -> {"re", "im"}; non-finite floats -> null."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        if np.iscomplexobj(value):
            return {"re": _jsonable(value.real.tolist()), "im": _jsonable(value.imag.tolist())}
        return _jsonable(value.tolist())
    if isinstance(value, (complex, np.complexfloating)):
        return {"re": _jsonable(float(value.real)), "im": _jsonable(float(value.imag))}
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def _write_json(path: Path, doc: dict) -> Path:
    path.write_text(json.dumps(_jsonable(doc), indent=1) + "\n", encoding="utf-8")
    return path


def _write_csv(path: Path, columns: dict) -> Path:
    """Columns of equal length; names carry the units (``freq_Hz``)."""
    names = list(columns)
    data = [np.asarray(columns[n]) for n in names]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(names)
        for row in zip(*data):
            writer.writerow([str(int(v)) if isinstance(v, (np.integer, int)) else
                             _CSV_FORMAT.format(float(v)) for v in row])
    return path


def _record(command: str, spec: TrackSpec, inputs: dict, units: dict, results: dict,
            files: dict) -> dict:
    from . import __version__
    return {
        "slabtrack_version": __version__,
        "command": command,
        "track_source": spec.source,
        "track": spec.to_dict(),
        "derived": {"cell_length_m": spec.cell_length,
                    "fastener_positions_m": list(spec.fastener_positions)},
        "inputs": inputs,
        "units": units,
        "results": results,
        "files": {k: str(v) for k, v in files.items()},
    }


def _paths(out: Path, stem: str, *extra: str) -> dict:
    paths = {"csv": out / f"{stem}.csv", "json": out / f"{stem}.json", "png": out / f"{stem}.png"}
    for name in extra:
        paths[name] = out / f"{stem}_{name}.csv"
    return paths


def _check_args(args) -> None:
    """Checks that involve more than one option (run before any computation)."""
    if hasattr(args, "fmin") and args.fmax <= args.fmin:
        raise ParameterError("--fmax", f"a value > --fmin = {args.fmin:g} Hz", args.fmax)


def _freqs(args) -> np.ndarray:
    return np.geomspace(args.fmin, args.fmax, args.n)


# ----------------------------------------------------------------------------- commands


def run_receptance(track, args, out: Path) -> list:
    from .plots import plot_receptance
    freqs = _freqs(args)
    res = track.point_receptances(freqs)
    paths = _paths(out, "receptance")
    columns = {"freq_Hz": res.freqs}
    for part in ("rail", "slab"):
        values = getattr(res, part)
        for j, label in enumerate(res.labels):
            columns[f"{part}_{label}_re_m_per_N"] = values[:, j].real
            columns[f"{part}_{label}_im_m_per_N"] = values[:, j].imag
    _write_csv(paths["csv"], columns)
    plot_receptance(res, paths["png"])
    _write_json(paths["json"], _record(
        "receptance", track.spec,
        {"fmin_Hz": args.fmin, "fmax_Hz": args.fmax, "n": args.n},
        {"freq": "Hz", "position": "m", "receptance": "m/N"},
        {"positions_m": dict(zip(res.labels, res.positions)), "freq_Hz": res.freqs,
         "rail_m_per_N": {lab: res.rail[:, j] for j, lab in enumerate(res.labels)},
         "slab_m_per_N": {lab: res.slab[:, j] for j, lab in enumerate(res.labels)}},
        paths))
    return list(paths.values())


def run_moving_load(track, args, out: Path) -> list:
    from .plots import plot_moving_load
    speed = track.spec["load.speed"] if args.speed is None else args.speed
    res = track.moving_load(speed, args.freq, track.cell_positions(args.positions),
                            args.n_harmonics)
    paths = _paths(out, "moving_load", "harmonics")
    _write_csv(paths["csv"], {
        "position_m": res.positions,
        "rail_re_m_per_N": res.rail.real, "rail_im_m_per_N": res.rail.imag,
        "slab_re_m_per_N": res.slab.real, "slab_im_m_per_N": res.slab.imag,
        "pad_re_N_per_N": res.pad.real, "pad_im_N_per_N": res.pad.imag,
    })
    _write_csv(paths["harmonics"], {
        "order": res.orders, "sideband_freq_Hz": res.sideband_freqs,
        "rail_re_m_per_N": res.harmonics.real, "rail_im_m_per_N": res.harmonics.imag,
    })
    plot_moving_load(res, paths["png"])
    _write_json(paths["json"], _record(
        "moving-load", track.spec,
        {"speed_m_per_s": res.speed, "freq_Hz": res.freq, "n_positions": args.positions,
         "n_harmonics": int(res.orders[-1])},
        {"position": "m", "speed": "m/s", "freq": "Hz", "envelope": "m/N", "harmonics": "m/N",
         "pad": "N/N"},
        {"position_m": res.positions, "rail_m_per_N": res.rail, "slab_m_per_N": res.slab,
         "pad_N_per_N": res.pad,
         "orders": res.orders, "sideband_freq_Hz": res.sideband_freqs,
         "harmonics_m_per_N": res.harmonics},
        paths))
    return list(paths.values())


def run_decay(track, args, out: Path) -> list:
    from .plots import plot_decay
    rail = track.decay_rate(which="rail")
    slab = track.decay_rate(which="slab")
    paths = _paths(out, "decay")
    _write_csv(paths["csv"], {
        "band_Hz": rail.bands, "centre_Hz": rail.centres,
        "rail_dB_per_m": rail.rate, "slab_dB_per_m": slab.rate,
        "rail_valid": rail.valid.astype(int), "slab_valid": slab.valid.astype(int),
    })
    plot_decay([rail, slab], paths["png"])
    _write_json(paths["json"], _record(
        "decay", track.spec, {"x_ref_m": rail.x_ref},
        {"band": "Hz", "decay_rate": "dB/m", "x_ref": "m"},
        {"band_Hz": rail.bands, "centre_Hz": rail.centres,
         "rail_dB_per_m": rail.rate, "slab_dB_per_m": slab.rate,
         "floor_dB_per_m": rail.floor, "validity_limit_dB_per_m": 2.0 * rail.floor,
         "rail_valid": rail.valid.tolist(), "slab_valid": slab.valid.tolist()},
        paths))
    return list(paths.values())


def run_dispersion(track, args, out: Path) -> list:
    from .plots import plot_dispersion
    res = track.dispersion(_freqs(args))
    paths = _paths(out, "dispersion")
    n_freq, n_waves = res.wavenumbers.shape
    _write_csv(paths["csv"], {
        "freq_Hz": np.repeat(res.freqs, n_waves),
        "wave": np.tile(np.arange(n_waves), n_freq),
        "re_b_rad_per_m": res.wavenumbers.real.ravel(),
        "im_b_rad_per_m": res.wavenumbers.imag.ravel(),
        "attenuation_dB_per_m": res.attenuation_db_per_m.ravel(),
    })
    plot_dispersion(res, paths["png"], extended_zones=args.zones)
    _write_json(paths["json"], _record(
        "dispersion", track.spec, {"fmin_Hz": args.fmin, "fmax_Hz": args.fmax, "n": args.n},
        {"freq": "Hz", "wavenumber": "rad/m", "attenuation": "dB/m"},
        {"freq_Hz": res.freqs, "wavenumbers_rad_per_m": res.wavenumbers,
         "attenuation_dB_per_m": res.attenuation_db_per_m, "cell_length_m": res.cell_length},
        paths))
    return list(paths.values())


def run_analyse(track, args, out: Path) -> list:
    written = []
    for run in (run_receptance, run_moving_load, run_decay, run_dispersion):
        written += run(track, args, out)
    return written


_COMMANDS = {
    "receptance": run_receptance,
    "moving-load": run_moving_load,
    "decay": run_decay,
    "dispersion": run_dispersion,
    "analyse": run_analyse,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 ok, 1 failure, 2 bad input)."""
    try:
        args = build_parser().parse_args(argv)
    except _UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except SystemExit as exc:  # --help
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_USAGE

    from .track import Track
    out = Path(args.out) if getattr(args, "out", None) else Path(DEFAULT_OUT)
    try:
        if args.command in ("fmu", "simulate", "can-bridge", "can-vehicle", "noise", "sweep"):
            written = {"fmu": run_fmu, "simulate": run_simulate, "can-bridge": run_can_bridge,
                       "can-vehicle": run_can_vehicle, "noise": run_noise, "sweep": run_sweep}[args.command](args)
            for path in written:
                print(f"wrote {os.fspath(path)}")
            return EXIT_OK
        _check_args(args)
        spec = TrackSpec.default() if args.track is None else load_track_file(args.track)
        track = Track(spec)
        out.mkdir(parents=True, exist_ok=True)  # only once the inputs are known to be good
        written = _COMMANDS[args.command](track, args, out)
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # unreadable track file, output directory not writable
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    except ImportError as exc:  # the compiled core is not built
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except ArithmeticError as exc:  # the core's NumericalError: a failed solve, not bad input
        print(f"error: numerical failure: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except RuntimeError as exc:  # CosimError: an FMU refused a call, or the coupling diverged
        from .cosim import CosimError
        from .canbus import PeerError
        if isinstance(exc, PeerError):
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_FAILURE
        if not isinstance(exc, CosimError):
            raise
        print(f"error: {exc} (the partial result is in {os.fspath(out)}, marked incomplete)", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print(f"interrupted: the partial result is in {os.fspath(out)}, marked incomplete", file=sys.stderr)
        return 130
    for path in written:
        print(f"wrote {os.fspath(path)}")
    return EXIT_OK
