"""Co-simulation of a vehicle rolling on the slab track: the vehicle (casadi) against track FMUs.

The partition (docs/cosim.md):

* the **vehicle subsystem** -- the masses and suspensions of :mod:`slabtrack.vehicle` *and* the
  Hertz contact springs -- takes the rail displacement under each contact ``u_r`` and the
  roughness ``r`` and returns the contact forces ``F = C_H max(u_w - u_r + r, 0)^1.5``;
* the **track subsystem** is one ``SlabTrack.fmu`` instance per contact, driven by fmpy: input
  ``contact_force`` and ``contact_position = x0 + offset + v t``, output ``rail_displacement``
  (plus velocity, slab displacement and pad force, logged); or, with ``coupled_wheels``, one
  multi-contact instance per rail (``slabtrack fmu --wheels``), in which the wheels on a rail feel
  each other through it: ``u_i = sum_j h_ij * F_j`` (docs/fmu.md, "Several contacts").

Both feed through (the FMU's output depends on the force at the same instant, the contact force on
the rail displacement), so there is an algebraic loop at every communication point. The three
couplings treat it so, over a communication step ``[t_k, t_k + h]``:

``jacobi``
    both advance in parallel from the values at ``t_k``, each with the other's output extrapolated
    linearly from ``t_(k-1)`` and ``t_k`` (the force through ``fmi2SetRealInputDerivatives``;
    ``extrapolate=False`` holds them instead, which is unstable at the internal step); then the new
    force is set and the rail displacement read with it.
``gauss-seidel``
    the FMU first (``F_k`` held: extrapolating it here makes the scheme less stable), then the
    vehicle with ``u_r`` interpolated linearly between ``u_r,k`` and the FMU's new output.
``implicit``
    the step is iterated with state rollback (``fmi2GetFMUstate``/``fmi2SetFMUstate``) until the
    end-of-step force and rail displacement agree: both subsystems see the force linear over the
    step (``fmi2SetRealInputDerivatives``) and the rail displacement linear over the step. The
    update is Newton's on the interface force, with the track's step sensitivity from the FMU's
    directional derivative at the first iteration and from the secant afterwards (exact for the
    linear track), and the vehicle's from casadi's automatic differentiation.

The track starts statically deflected under the static wheel loads (the FMU parameter
``initial_force``) and the vehicle in equilibrium on it, so that a run has no start-up transient
beyond the roughness and the parametric excitation.
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .codegen import fast_function
from .errors import ParameterError
from .params import TrackSpec
from .vehicle import StepCaller

__all__ = ["COUPLINGS", "CosimError", "CosimSetup", "CosimRun", "TrackSet", "run_cosim", "start_track_set", "rail_groups"]

COUPLINGS = ("jacobi", "gauss-seidel", "implicit")

#: A run is declared diverged when a contact force leaves this many static loads, or a value is not
#: finite: ten times the largest physical impact loads (a wheel flat or a rail joint gives up to
#: about five static loads), so that a real transient never trips it.
DIVERGENCE_FACTOR = 20.0
#: ... or when a wheel stays off the rail longer than this [s]: a wheel flat or a dip makes the
#: wheel fly for about a millisecond; 20 ms of flight at full load is a coupling that has failed.
CONTACT_LOSS_LIMIT = 0.02

#: Implicit coupling: the interface force converges when the change is below this fraction of the
#: static load (1e-9 of 70 kN is 0.07 mN, far below any force of interest and well above the
#: rounding of the track's convolution, about 1e-13 relative).
IMPLICIT_FORCE_TOL = 1e-9
IMPLICIT_MAX_ITER = 20


class CosimError(RuntimeError):
    """The co-simulation could not go on: a track FMU refused a call (its message is included) or
    the coupling diverged. ``time`` is the simulated time reached [s]."""

    def __init__(self, message: str, time: float):
        self.time = time
        super().__init__(message)


@dataclass
class CosimSetup:
    """Everything a run needs, checked (see :func:`slabtrack.simulate` for the user-facing API).

    ``roughness`` holds one roughness per rail (``len == max(vehicle.contact_rails) + 1``).
    """

    vehicle: Any                     # slabtrack.vehicle.VehicleModel
    track: TrackSpec
    roughness: Sequence[Any]         # slabtrack.roughness.Roughness per rail
    speed: float                     # m/s
    duration: float                  # s
    step: float                      # communication step h [s]
    coupling: str = "implicit"
    start_position: float = 0.0      # m, position of the leading contact at t = 0
    fmu_path: Path | None = None
    fmu_settings: Mapping[str, Any] = field(default_factory=dict)
    vehicle_substeps: int = 1
    vehicle_integrator: str = "rk4"
    extrapolate: bool = True         # jacobi: both inputs extrapolated linearly over a step
    coupled_wheels: bool = False     # one multi-contact FMU per rail instead of one FMU per contact


@dataclass
class CosimRun:
    """The logged signals (each ``(n_samples, n_contacts)`` except ``time``) and the run's facts."""

    time: np.ndarray
    position: np.ndarray
    contact_force: np.ndarray
    rail_displacement: np.ndarray
    wheel_displacement: np.ndarray
    rail_velocity: np.ndarray
    slab_displacement: np.ndarray
    pad_force: np.ndarray
    roughness: np.ndarray
    complete: bool
    status: str
    n_samples: int
    timing: dict
    iterations: np.ndarray           # implicit: iterations per step (0 for explicit couplings)
    fmu_sha256: str
    static_loads: np.ndarray


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def fmu_frequency_limit(settings: Mapping[str, Any], default_step: float) -> float:
    """The highest frequency the track kernel carries [Hz]: ``frequency_limit`` or the Nyquist
    frequency of ``internal_step``."""
    dt = float(settings.get("internal_step", default_step))
    f_lim = float(settings.get("frequency_limit", 0.0) or 0.0)
    return f_lim if f_lim > 0 else 0.5 / dt


def start_track_units(package, track: TrackSpec, speed: float, settings: Mapping[str, Any], static_loads,
                      positions) -> list:
    """One initialized track FMU per contact: the track and speed as start values, each statically
    deflected under its contact's static load (``initial_force``) at its start position."""
    from .fmu import start_values_for
    from .track_fmu import TrackFMU

    base = start_values_for(track, speed, settings)
    units = []
    try:
        for i, (W, x0) in enumerate(zip(static_loads, positions)):
            start = dict(base)
            start.update({"initial_force": float(W), "contact_force": float(W), "contact_position": float(x0)})
            units.append(TrackFMU(package, f"track{i}", start))
    except BaseException:
        for u in units:
            u.close()
        raise
    return units


class TrackSet:
    """The track FMU instances of a run seen as one subsystem over all contacts: ``members[u]``
    lists the contacts of unit ``u`` in its contact order. The arrays are over the contacts."""

    def __init__(self, units: list, members: list, packages: list = ()):
        self.units, self.members, self.packages = units, members, list(packages)
        self.n = sum(len(m) for m in members)

    def set_forces(self, F) -> None:
        for u, m in zip(self.units, self.members):
            u.set_forces([float(F[i]) for i in m])

    def set_derivatives(self, dF, vel: float) -> None:
        for u, m in zip(self.units, self.members):
            u.set_input_derivatives([float(dF[i]) for i in m], vel)

    def do_step(self, t: float, h: float) -> None:
        for u in self.units:
            u.do_step(t, h)

    def outputs(self) -> np.ndarray:
        """(contacts, 4): the outputs of track_fmu.OUTPUT_NAMES under each contact."""
        out = np.empty((self.n, 4))
        for u, m in zip(self.units, self.members):
            out[m] = np.reshape(u.outputs(), (len(m), 4))
        return out

    def feedthrough(self) -> np.ndarray:
        """d(rail displacement_i)/d(force_j) at the current time, (contacts, contacts): block
        diagonal, one block per unit."""
        S = np.zeros((self.n, self.n))
        for u, m in zip(self.units, self.members):
            S[np.ix_(m, m)] = u.feedthrough_matrix()
        return S

    def get_states(self) -> list:
        return [u.get_state() for u in self.units]

    def update_states(self, states) -> None:
        for u, st in zip(self.units, states):
            u.update_state(st)

    def set_states(self, states) -> None:
        for u, st in zip(self.units, states):
            u.set_state(st)

    def free_states(self, states) -> None:
        for u, st in zip(self.units, states):
            try:
                u.free_state(st)
            except Exception:  # noqa: BLE001 - freeing after an error must not hide it
                pass

    def close(self) -> None:
        for u in self.units:
            try:
                u.close()
            except Exception:  # noqa: BLE001
                pass
        for p in self.packages:
            p.close()


def rail_groups(rails) -> list:
    """The contacts of each rail, in the vehicle's contact order (the first is the group's origin)."""
    rails = list(rails)
    return [[i for i, r in enumerate(rails) if r == rail] for rail in sorted(set(rails))]


def start_track_set(fmu_path: Path, track: TrackSpec, speed: float, settings: Mapping[str, Any], static_loads,
                    positions, offsets, rails, coupled: bool, workdir: Path | None = None) -> TrackSet:
    """The track subsystem of a run: one FMU instance per contact, or (``coupled``) one
    multi-contact instance per rail, written from ``fmu_path`` with the offsets of that rail's
    contacts (into ``workdir``, or a temporary directory removed at close)."""
    from .fmu import start_values_for, write_fmu
    from .track_fmu import TrackFMU, TrackFMUPackage

    if not coupled:
        package = TrackFMUPackage(fmu_path)
        try:
            units = start_track_units(package, track, speed, settings, static_loads, positions)
        except BaseException:
            package.close()
            raise
        return TrackSet(units, [[i] for i in range(len(units))], [package])
    import tempfile
    tmp = None
    if workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="slabtrack-wheels-")
        workdir = Path(tmp.name)
    base = start_values_for(track, speed, settings)
    units, members, packages, written = [], [], [], {}
    try:
        for g, group in enumerate(rail_groups(rails)):
            rel = tuple(float(offsets[i] - offsets[group[0]]) for i in group)
            if len(group) == 1:
                path = fmu_path
            elif rel in written:
                path = written[rel]
            else:
                path = write_fmu(Path(workdir) / f"SlabTrack_{len(written)}.fmu", source=fmu_path, wheels=rel)
                written[rel] = path
            package = TrackFMUPackage(path)
            packages.append(package)
            start = dict(base)
            for j, i in enumerate(group):
                start[package.name("initial_force", j)] = float(static_loads[i])
                start[package.name("contact_force", j)] = float(static_loads[i])
            start["contact_position"] = float(positions[group[0]])
            units.append(TrackFMU(package, f"rail{g}", start))
            members.append(group)
    except BaseException:
        for u in units:
            u.close()
        for p in packages:
            p.close()
        if tmp is not None:
            tmp.cleanup()
        raise
    ts = TrackSet(units, members, packages)
    if tmp is not None:
        ts.packages.append(_Cleanup(tmp))
    return ts


class _Cleanup:
    def __init__(self, tmp):
        self.tmp = tmp

    def close(self):
        self.tmp.cleanup()


def run_cosim(setup: CosimSetup, *, progress: bool = False,
              on_block: Callable[[CosimRun, int, int], None] | None = None, block: int = 2000) -> CosimRun:
    """Run the co-simulation of ``setup``; returns the logged signals.

    ``on_block(run, start, stop)`` is called after every ``block`` communication steps with the
    samples ``start:stop`` new since the last call (the result writer appends them to the CSV, so
    that an interrupted run leaves a readable partial result). A track FMU error or a divergence
    stops the run: the samples so far are kept, ``complete`` is False and ``status`` says why; then
    :class:`CosimError` is raised with the partial run attached as ``.run``. ``KeyboardInterrupt``
    likewise ends the run with ``status = "interrupted"`` and is re-raised after the FMUs are freed.
    """
    from .fmu import packaged_fmu
    from .track_fmu import FMUCallError

    veh = setup.vehicle
    n_c = int(veh.n_contacts)
    h = float(setup.step)
    n_steps = int(math.floor(setup.duration / h + 1e-9))
    if n_steps < 1:
        raise ParameterError("duration", f"a duration of at least one communication step ({h:g} s)",
                             setup.duration)
    fmu_path = Path(setup.fmu_path) if setup.fmu_path else packaged_fmu()
    times = h * np.arange(n_steps + 1)
    offsets = np.asarray(veh.contact_offsets, dtype=float)
    positions = setup.start_position + offsets[None, :] + setup.speed * times[:, None]
    rails = np.asarray(veh.contact_rails, dtype=int)
    rough = np.empty_like(positions)
    for i in range(n_c):
        rough[:, i] = setup.roughness[rails[i]].height(positions[:, i])
    if not np.all(np.isfinite(rough)):
        raise ParameterError("roughness", "finite roughness heights along the run", "non-finite values")

    n = n_steps + 1
    log = {k: np.full((n, n_c), np.nan) for k in ("contact_force", "rail_displacement", "wheel_displacement",
                                                  "rail_velocity", "slab_displacement", "pad_force")}
    iterations = np.zeros(n_steps, dtype=np.int32)
    timing = {"fmu_s": 0.0, "vehicle_s": 0.0, "init_s": 0.0, "total_s": 0.0}
    run = CosimRun(time=times, position=positions, roughness=rough, complete=False, status="running",
                   n_samples=0, timing=timing, iterations=iterations, fmu_sha256=file_sha256(fmu_path),
                   static_loads=np.asarray(veh.static_loads, dtype=float), **log)

    t_wall0 = time.perf_counter()
    tracks = None
    states: list = []
    bar = None
    k = 0
    last_block = 0
    try:
        # ---------------------------------------------------------------- initialization
        W = np.asarray(veh.static_loads, dtype=float)
        tracks = start_track_set(fmu_path, setup.track, setup.speed, setup.fmu_settings, W, positions[0], offsets, rails,
                                 setup.coupled_wheels)
        out = tracks.outputs()
        u_r = out[:, 0].copy()
        x = np.asarray(veh.equilibrium(u_r - rough[0]), dtype=float)
        F = np.asarray(veh.contact_forces(x, u_r, rough[0]), dtype=float)
        tracks.set_forces(F)
        out = tracks.outputs()
        u_r = out[:, 0].copy()
        _record(log, 0, F, out, veh.wheel_displacements(x))
        run.n_samples = 1
        fn = veh.step_function(h, setup.vehicle_substeps, setup.vehicle_integrator)
        step = fast_function(fn) if setup.vehicle_integrator == "rk4" else StepCaller(fn, copy=False)
        dt = float(tracks.packages[0].variables["internal_step"].start)
        dt = float(setup.fmu_settings.get("internal_step", dt))
        if setup.coupling == "implicit":
            states = tracks.get_states()
        timing["init_s"] = time.perf_counter() - t_wall0
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=n_steps, unit="step", desc=f"{setup.coupling} h={h:g}s", leave=False)
        F_prev = F.copy()
        u_r_prev = u_r.copy()
        extrapolate = setup.extrapolate
        F_limit = DIVERGENCE_FACTOR * max(float(np.max(np.abs(W))), 1.0)
        open_since = np.full(n_c, np.inf)   # time each contact opened (inf: closed)
        vel = setup.speed

        # ---------------------------------------------------------------- time loop
        for k in range(n_steps):
            t = times[k]
            r0, r1 = rough[k], rough[k + 1]
            if setup.coupling == "implicit":
                x, F_new, out, uw, its = _implicit_step(tracks, states, step, x, F, F_prev, u_r, r0, r1, t, h, vel,
                                                        W, dt, timing)
                iterations[k] = its
            else:
                t0 = time.perf_counter()
                if extrapolate and k > 0 and setup.coupling == "jacobi":
                    tracks.set_derivatives((F - F_prev) / h, vel)
                tracks.do_step(t, h)
                out = tracks.outputs()
                t1 = time.perf_counter()
                if setup.coupling == "gauss-seidel":
                    ur1 = out[:, 0]
                else:
                    ur1 = 2.0 * u_r - u_r_prev if extrapolate and k > 0 else u_r
                x, F_new, uw, _ = _vehicle(step, x, u_r, ur1, r0, r1)
                t2 = time.perf_counter()
                tracks.set_forces(F_new)
                out = tracks.outputs()
                timing["fmu_s"] += (t1 - t0) + (time.perf_counter() - t2)
                timing["vehicle_s"] += t2 - t1
            F_prev, F = F, F_new
            u_r_prev, u_r = u_r, out[:, 0].copy()
            if not (np.all(np.isfinite(F)) and np.all(np.isfinite(out)) and np.max(np.abs(F)) <= F_limit):
                raise _Diverged(t + h, F)
            open_since = np.where(F > 0.0, np.inf, np.minimum(open_since, t + h))
            if np.any(t + h - open_since > CONTACT_LOSS_LIMIT):
                raise _Diverged(t + h, F, flight=int(np.argmax(t + h - open_since)))
            _record(log, k + 1, F, out, uw)
            run.n_samples = k + 2
            if bar is not None:
                bar.update(1)
            if on_block is not None and (k + 1) % block == 0:
                on_block(run, last_block, run.n_samples)
                last_block = run.n_samples
        run.complete, run.status = True, "complete"
    except _Diverged as exc:
        run.status = exc.describe(setup.coupling, h)
        raise _fail(run, CosimError(run.status, exc.time)) from None
    except FMUCallError as exc:
        run.status = f"stopped at t = {times[min(k, n_steps)]:.6g} s: {exc}"
        raise _fail(run, CosimError(run.status, float(times[min(k, n_steps)]))) from None
    except KeyboardInterrupt as exc:
        run.status = f"interrupted at t = {times[run.n_samples - 1] if run.n_samples else 0.0:.6g} s"
        exc.run = run
        raise
    finally:
        if bar is not None:
            bar.close()
        if tracks is not None:
            tracks.free_states(states)
            tracks.close()
        timing["total_s"] = time.perf_counter() - t_wall0
        timing["loop_s"] = timing["total_s"] - timing["init_s"] - timing["fmu_s"] - timing["vehicle_s"]
        run.timing = timing
        if on_block is not None and run.n_samples > 0:
            on_block(run, last_block, run.n_samples)
    return run


class _Diverged(Exception):
    def __init__(self, t: float, F: np.ndarray | None = None, not_converged: bool = False,
                 flight: int | None = None):
        self.time = t
        self.not_converged = not_converged
        self.flight = flight
        self.force = float("nan")
        if F is not None and np.all(np.isfinite(F)):
            self.force = float(np.max(np.abs(F)))

    def describe(self, coupling: str, h: float) -> str:
        if self.flight is not None:
            return (f"diverged at t = {self.time:.6g} s: contact {self.flight} has been open for more than "
                    f"{CONTACT_LOSS_LIMIT:g} s (the wheel left the rail); the {coupling} coupling at h = {h:g} s "
                    f"does not hold it: use a smaller step" + ("" if coupling == "implicit" else " or coupling='implicit'"))
        if self.not_converged:
            return (f"diverged at t = {self.time:.6g} s: the implicit coupling did not converge in "
                    f"{IMPLICIT_MAX_ITER} iterations at h = {h:g} s: use a smaller step")
        return (f"diverged at t = {self.time:.6g} s: a contact force reached {self.force:.4g} N (more than "
                f"{DIVERGENCE_FACTOR:g} static loads, or not finite); the {coupling} coupling is unstable "
                f"at h = {h:g} s: use a smaller step or coupling='implicit'")


def _fail(run: CosimRun, exc: CosimError) -> CosimError:
    exc.run = run
    return exc


def _record(log: dict, k: int, F, out, uw) -> None:
    log["contact_force"][k] = F
    log["rail_displacement"][k] = out[:, 0]
    log["rail_velocity"][k] = out[:, 1]
    log["slab_displacement"][k] = out[:, 2]
    log["pad_force"][k] = out[:, 3]
    log["wheel_displacement"][k] = uw


def _vehicle(step, x, ur0, ur1, r0, r1):
    """One vehicle step: (x1, F1, uw1, dF1/dur1), copies of the step function's buffers."""
    res = step(x, ur0, ur1, r0, r1)
    return res[0].copy(), res[1].copy(), res[2].copy(), res[3].copy()


def _fmu_eval(tracks, states, F, end_force, t, h, vel, restore: bool) -> np.ndarray:
    """The FMUs over one step with the force linear from ``F`` to ``end_force``; the outputs at the
    end (rows per contact). ``restore``: roll back to ``states`` first."""
    if restore:
        tracks.set_states(states)
    tracks.set_derivatives((end_force - F) / h, vel)
    tracks.do_step(t, h)
    return tracks.outputs()


def _implicit_step(tracks, states, step, x, F, F_prev, u_r, r0, r1, t, h, vel, W, dt, timing):
    """One implicitly coupled step. Returns (x1, F1, outputs, u_w1, FMU evaluations).

    Unknown: the end-of-step contact forces ``g``. The track is linear, so its end-of-step rail
    displacement is affine in ``g``: ``u_r1(g) = u_a + S (g - g_a)``. ``S`` is the FMU's directional
    derivative at the end of the step when the step holds one internal sample (then it is exact;
    a matrix when the wheels of a rail are coupled), else the secant from a second evaluation
    with all forces probed together (diagonal: within a communication step a wave from one
    wheel has not yet reached the next, 2.5 m on, so the cross sensitivities are negligible; the
    final consistency check below catches it otherwise). Newton's iterations on the vehicle (with the Hertz
    nonlinearity) then run on that affine model without FMU calls, and a last FMU evaluation with
    the converged ``g`` makes the FMU state consistent; its rail displacement is checked against
    the affine model, and the iteration goes on from it if they differ.
    """
    scale = max(float(np.max(np.abs(W))), 1.0)
    tol = IMPLICIT_FORCE_TOL * scale
    t0 = time.perf_counter()
    tracks.update_states(states)
    g_a = 2.0 * F - F_prev            # linear predictor of the end-of-step force
    out = _fmu_eval(tracks, states, F, g_a, t, h, vel, restore=False)
    evals = 1
    if h <= dt * (1.0 + 1e-6):
        S = tracks.feedthrough()
    else:
        probe = g_a + 1e-3 * scale
        out_b = _fmu_eval(tracks, states, F, probe, t, h, vel, restore=True)
        evals += 1
        S = np.diag((out_b[:, 0] - out[:, 0]) / (probe - g_a))
        g_a, out = probe, out_b
    timing["fmu_s"] += time.perf_counter() - t0
    u_a = out[:, 0].copy()
    g = g_a.copy()
    for _ in range(IMPLICIT_MAX_ITER):
        t1 = time.perf_counter()
        ur1 = u_a + S @ (g - g_a)
        x1, F1, uw1, dF_dur = _vehicle(step, x, u_r, ur1, r0, r1)
        timing["vehicle_s"] += time.perf_counter() - t1
        residual = F1 - g
        if np.max(np.abs(residual)) <= tol:
            if np.array_equal(g, g_a):
                return x1, g, out, uw1, evals
            # The FMU at the converged force: consistent state, and a check of the affine model.
            t2 = time.perf_counter()
            out = _fmu_eval(tracks, states, F, g, t, h, vel, restore=True)
            evals += 1
            timing["fmu_s"] += time.perf_counter() - t2
            if np.max(np.abs(out[:, 0] - ur1) * np.abs(dF_dur)) <= tol:
                return x1, g, out, uw1, evals
            g_a, u_a = g.copy(), out[:, 0].copy()
            continue
        if S.shape[0] == 1 or not np.any(S - np.diag(np.diag(S))):
            g = g - residual / (dF_dur * np.diag(S) - 1.0)
        else:
            g = g - np.linalg.solve(dF_dur[:, None] * S - np.eye(len(g)), residual)
    raise _Diverged(t + h, not_converged=True)
