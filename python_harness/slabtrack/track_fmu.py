"""One track FMU instance per contact, driven through fmpy: the harness side of the FMI boundary.

:class:`TrackFMU` loads ``SlabTrack.fmu`` with fmpy (``FMU2Slave``), sets the start values, runs
the initialization (which builds or loads the moving Green's function) and then offers the few
calls a co-simulation step needs, on pre-allocated ctypes buffers so that a step costs a few
microseconds of Python. Every call goes through one choke point, :meth:`TrackFMU._call`: a status
above ``fmi2Warning`` raises :class:`FMUCallError` with the messages the FMU logged, so a run stops
with the FMU's own words ("contact_force: expected a finite value ...").

Several instances share the extracted FMU directory and nothing mutable (the FMU guarantees it).
"""

from __future__ import annotations

import ctypes
import shutil
import tempfile
from ctypes import byref, c_double, c_int, c_uint, c_void_p
from pathlib import Path
from typing import Mapping

import numpy as np

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2FMUstate)
from fmpy.logging import addLoggerProxy

__all__ = ["FMUCallError", "TrackFMUPackage", "TrackFMU", "OUTPUT_NAMES"]

#: The outputs read at each communication point, in this order.
OUTPUT_NAMES = ("rail_displacement", "rail_velocity", "slab_displacement", "pad_force")

_STATUS = {0: "fmi2OK", 1: "fmi2Warning", 2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal", 5: "fmi2Pending"}
_FMI2_WARNING = 1


class FMUCallError(RuntimeError):
    """An FMI call of a track FMU returned fmi2Discard, fmi2Error or fmi2Fatal.

    ``instance`` is the instance name, ``function`` the FMI function, ``status`` its status and
    ``messages`` what the FMU logged for it (its explanation of what was expected and what arrived).
    """

    def __init__(self, instance: str, function: str, status: int, messages: list[str]):
        self.instance, self.function, self.status, self.messages = instance, function, status, messages
        said = "; ".join(messages) if messages else "no message logged"
        super().__init__(f"track FMU '{instance}': {function} returned {_STATUS.get(status, status)}: {said}")


class TrackFMUPackage:
    """An extracted ``SlabTrack.fmu``: its model description and value references, shared by the
    instances made from it. ``close()`` removes the extracted files."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.md = read_model_description(str(self.path))
        self.dir = extract(str(self.path), tempfile.mkdtemp(prefix="slabtrack-fmu-"))
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        #: contacts of the FMU (1 unless written with ``slabtrack fmu --wheels``)
        self.contacts = sum(1 for name in self.vr if name.startswith("contact_force[")) or 1

    def name(self, base: str, contact: int) -> str:
        """The variable name of a per-contact variable (``contact_force`` or ``contact_force[i]``)."""
        return base if self.contacts == 1 else f"{base}[{contact + 1}]"

    def close(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


class TrackFMU:
    """One instance of the track FMU: one contact, or several on one rail (an FMU written with
    ``slabtrack fmu --wheels``; ``contacts`` says how many).

    ``start`` maps variable names to start values (parameters and inputs), set before
    ``fmi2EnterInitializationMode``. After construction the instance is in step mode at
    ``start_time``.
    """

    def __init__(self, package: TrackFMUPackage, name: str, start: Mapping[str, float],
                 start_time: float = 0.0):
        self.package, self.name = package, name
        self.messages: list[tuple[int, str, str]] = []
        self._pending: list[str] = []
        self._slave = FMU2Slave(guid=package.md.guid, unzipDirectory=package.dir,
                                modelIdentifier=package.md.coSimulation.modelIdentifier,
                                instanceName=name)

        def log(env, instance, status, category, message):
            text = message.decode("utf-8", "replace")
            self.messages.append((status, category.decode("utf-8", "replace"), text))
            if status > _FMI2_WARNING:
                self._pending.append(text)

        self._logger = fmi2CallbackLoggerTYPE(log)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(self._callbacks))
        dll = self._slave.dll
        self._instantiated = False
        self._slave.instantiate(callbacks=self._callbacks, loggingOn=False)
        self._instantiated = True
        self._c = self._slave.component
        self._f = {n: getattr(dll, n) for n in (
            "fmi2SetReal", "fmi2GetReal", "fmi2SetInteger", "fmi2SetBoolean", "fmi2DoStep",
            "fmi2SetRealInputDerivatives", "fmi2GetDirectionalDerivative", "fmi2GetFMUstate",
            "fmi2SetFMUstate", "fmi2FreeFMUstate", "fmi2SetupExperiment",
            "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate")}
        vr = package.vr
        n = self.contacts = package.contacts
        # inputs: the contact forces, then the position; outputs: OUTPUT_NAMES per contact
        self._in_vr = (c_uint * (n + 1))(*[vr[package.name("contact_force", i)] for i in range(n)],
                                         vr["contact_position"])
        self._in_val = (c_double * (n + 1))()
        self._in_order = (c_int * (n + 1))(*([1] * (n + 1)))
        self._out_vr = (c_uint * (len(OUTPUT_NAMES) * n))(
            *[vr[package.name(o, i)] for i in range(n) for o in OUTPUT_NAMES])
        self._out_val = (c_double * (len(OUTPUT_NAMES) * n))()
        self._dd_unknown = (c_uint * n)(*[vr[package.name("rail_displacement", i)] for i in range(n)])
        self._dd_known = (c_uint * 1)()
        self._dd_seed = (c_double * 1)(1.0)
        self._dd_val = (c_double * n)()
        self._one_vr = (c_uint * 1)()
        self._one_real = (c_double * 1)()
        self._one_int = (c_int * 1)()

        self._call("fmi2SetupExperiment", self._c, 0, 0.0, float(start_time), 0, 0.0)
        for key, value in start.items():
            self._set_start(key, value)
        self._call("fmi2EnterInitializationMode", self._c)
        self._call("fmi2ExitInitializationMode", self._c)

    # ------------------------------------------------------------------ the choke point
    def _call(self, fn: str, *args) -> None:
        status = self._f[fn](*args)
        if status > _FMI2_WARNING:
            said, self._pending = self._pending, []
            raise FMUCallError(self.name, fn, status, said)

    def _set_start(self, key: str, value) -> None:
        var = self.package.variables.get(key)
        if var is None:
            raise KeyError(f"the track FMU has no variable {key!r}")
        self._one_vr[0] = var.valueReference
        if var.type == "Real":
            self._one_real[0] = float(value)
            self._call("fmi2SetReal", self._c, self._one_vr, 1, self._one_real)
        elif var.type in ("Integer", "Enumeration"):
            self._one_int[0] = int(value)
            self._call("fmi2SetInteger", self._c, self._one_vr, 1, self._one_int)
        elif var.type == "Boolean":
            self._one_int[0] = 1 if value else 0
            self._call("fmi2SetBoolean", self._c, self._one_vr, 1, self._one_int)
        else:
            raise KeyError(f"variable {key!r} has the unsupported type {var.type}")

    # ------------------------------------------------------------------ step-mode calls
    def set_inputs(self, force: float, position: float) -> None:
        """``contact_force`` [N] and ``contact_position`` [m] at the current time (one contact)."""
        self._in_val[0] = force
        self._in_val[1] = position
        self._call("fmi2SetReal", self._c, self._in_vr, 2, self._in_val)

    def set_force(self, force: float) -> None:
        self._in_val[0] = force
        self._call("fmi2SetReal", self._c, self._in_vr, 1, self._in_val)

    def set_forces(self, forces) -> None:
        """The contact forces [N] of all contacts at the current time."""
        for i in range(self.contacts):
            self._in_val[i] = forces[i]
        self._call("fmi2SetReal", self._c, self._in_vr, self.contacts, self._in_val)

    def set_input_derivatives(self, dforce, dposition: float) -> None:
        """First time derivatives of the inputs over the coming step [N/s, m/s]: ``dforce`` a number
        (one contact) or one per contact."""
        n = self.contacts
        if n == 1 and not hasattr(dforce, "__len__"):
            dforce = (dforce,)
        for i in range(n):
            self._in_val[i] = dforce[i]
        self._in_val[n] = dposition
        self._call("fmi2SetRealInputDerivatives", self._c, self._in_vr, n + 1, self._in_order, self._in_val)

    def do_step(self, t: float, h: float) -> None:
        self._call("fmi2DoStep", self._c, t, h, 0)

    def outputs(self) -> ctypes.Array:
        """The outputs of :data:`OUTPUT_NAMES` at the current time, contact after contact (a
        buffer, overwritten by the next call: copy what you keep)."""
        self._call("fmi2GetReal", self._c, self._out_vr, len(self._out_vr), self._out_val)
        return self._out_val

    def feedthrough(self) -> float:
        """d(rail_displacement)/d(contact_force) at the current time [m/N] (the FMU's directional
        derivative; one contact)."""
        return float(self.feedthrough_matrix()[0, 0])

    def feedthrough_matrix(self) -> np.ndarray:
        """d(rail_displacement[i])/d(contact_force[j]) at the current time [m/N], (contacts, contacts)."""
        n = self.contacts
        out = np.empty((n, n))
        for j in range(n):
            self._dd_known[0] = self._in_vr[j]
            self._call("fmi2GetDirectionalDerivative", self._c, self._dd_unknown, n, self._dd_known, 1,
                       self._dd_seed, self._dd_val)
            out[:, j] = self._dd_val[:n]
        return out

    def get_state(self) -> fmi2FMUstate:
        state = fmi2FMUstate()
        self._call("fmi2GetFMUstate", self._c, byref(state))
        return state

    def update_state(self, state: fmi2FMUstate) -> None:
        """Overwrite an existing state object with the current state (no allocation)."""
        self._call("fmi2GetFMUstate", self._c, byref(state))

    def set_state(self, state: fmi2FMUstate) -> None:
        self._call("fmi2SetFMUstate", self._c, state)

    def free_state(self, state: fmi2FMUstate) -> None:
        self._call("fmi2FreeFMUstate", self._c, byref(state))

    def close(self) -> None:
        """Terminate (if possible) and free the instance; safe to call twice and after an error."""
        if not self._instantiated:
            return
        self._instantiated = False
        try:
            self._f["fmi2Terminate"](self._c)
        finally:
            self._slave.freeInstance()
