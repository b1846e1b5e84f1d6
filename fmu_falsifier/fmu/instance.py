"""One instantiated FMU with fast, checked FMI calls: the single place FMI status becomes errors.

fmpy loads the binary and handles the lifecycle; the hot calls (set time and states, get
derivatives, directional derivatives) go straight to the ctypes functions with pre-allocated
buffers, because at these model sizes Python call overhead, not the model, dominates.
"""

from __future__ import annotations

import collections
import ctypes
import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import FmuError

_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
_Real = ctypes.c_double
_VR = ctypes.c_uint


LOG_LINES = 50  # the FMU's last log messages kept per instance (never printed on stdout)
_LOGS: dict[str, collections.deque] = {}
_SERIAL = itertools.count(1)
_CALLBACKS = None


def _logger(env, instance, status, category, message) -> None:
    name = instance.decode("utf-8", "replace") if instance else ""
    text = message.decode("utf-8", "replace") if message else ""
    cat = category.decode("utf-8", "replace") if category else ""
    log = _LOGS.get(name)
    line = f"[{cat}] {text}" if cat else text
    if log is not None:
        log.append(line)
    else:  # an instance that is not ours (fmpy's proxy routes every FMU's log here): keep it visible
        import sys

        print(f"[{name}] {line}", file=sys.stderr)


def _collecting_callbacks(name: str, log: collections.deque):
    """FMI callbacks whose logger appends the FMU's messages to ``log`` instead of printing them.

    One callback structure for the whole process, created once and never freed: fmpy's C logger
    proxy (which formats the printf-style arguments) remembers the last logger it wrapped in a
    global, so a per-instance Python callback that is garbage collected would leave it dangling.
    Messages are dispatched by instance name.
    """
    global _CALLBACKS
    _LOGS[name] = log
    if _CALLBACKS is None:
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(_logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(ctypes.byref(cb))
        except Exception:  # noqa: BLE001 - without the proxy the raw format string is still logged
            pass
        _CALLBACKS = cb
    return _CALLBACKS


def _vr_array(vrs: Sequence[int]):
    return (_VR * len(vrs))(*vrs)


class Instance:
    """A model-exchange or co-simulation instance; re-used across simulations via ``reset``."""

    def __init__(self, archive, interface: str, name: str) -> None:
        from fmpy.fmi2 import FMU2Model, FMU2Slave

        md = archive.description
        iface = md.modelExchange if interface == "me" else md.coSimulation
        cls = FMU2Model if interface == "me" else FMU2Slave
        self.name = name
        self.interface = interface
        self.time = 0.0
        self.log: collections.deque[str] = collections.deque(maxlen=LOG_LINES)
        self.instance_name = f"{name}#{next(_SERIAL)}"
        self._callbacks = _collecting_callbacks(self.instance_name, self.log)
        try:
            self.fmu = cls(guid=md.guid, unzipDirectory=str(archive.folder),
                           modelIdentifier=iface.modelIdentifier, instanceName=self.instance_name)
            self.fmu.instantiate(callbacks=self._callbacks)
        except Exception as exc:
            raise FmuError(f"cannot instantiate: {exc}", fmu=name, function="fmi2Instantiate") from None
        self.c = self.fmu.component
        #: The FMI 2.0 C functions by name: the ctypes function objects of fmpy's loaded library,
        #: with the argument types fmpy gave them (``fmu.dll`` caches each one).
        self.functions: dict[str, Any] = {name: getattr(self.fmu.dll, name)
                                          for name in dir(type(self.fmu)) if name.startswith("fmi2")}
        self.initialized = False
        self.fatal = False

    # -- the choke point -------------------------------------------------------------------------
    def check(self, function: str, status: int) -> None:
        if status > 1:
            label = _STATUS[status] if 0 <= status < len(_STATUS) else f"illegal status {status}"
            if status >= 4:
                self.fatal = True  # FMI 2.0: after fmi2Fatal only fmi2FreeInstance is allowed
            raise FmuError(self.failure_message(), fmu=self.name, function=function,
                           status=f"fmi2{label}", time=self.time)

    def failure_message(self) -> str:
        """'the FMU reported a failure', with the FMU's last log message when it left one."""
        return "the FMU reported a failure" + (f"; its log says: {self.log[-1]}" if self.log else "")

    def call(self, function: str, *args) -> None:
        self.check(function, self.functions[function](self.c, *args))

    def lifecycle(self, method: str, *args):
        """Call one of fmpy's convenience wrappers, turning its exception into ours."""
        from fmpy.fmi1 import FMICallException

        try:
            return getattr(self.fmu, method)(*args)
        except FMICallException as exc:
            raise FmuError(self.failure_message(), fmu=self.name, function=exc.function,
                           status=f"fmi2{_STATUS[exc.status] if exc.status < 6 else exc.status}",
                           time=self.time) from None

    # -- values ----------------------------------------------------------------------------------
    def set_real(self, vrs, values) -> None:
        vr = _vr_array(vrs) if not isinstance(vrs, ctypes.Array) else vrs
        vals = (_Real * len(vr))(*values)
        self.call("fmi2SetReal", vr, len(vr), vals)

    def get_real(self, vrs) -> np.ndarray:
        vr = _vr_array(vrs) if not isinstance(vrs, ctypes.Array) else vrs
        out = (_Real * len(vr))()
        self.call("fmi2GetReal", vr, len(vr), out)
        return np.frombuffer(out, dtype=float).copy()

    def free(self) -> None:
        _LOGS.pop(self.instance_name, None)
        try:
            self.fmu.freeInstance()
        except Exception:  # noqa: BLE001 - freeing a broken instance must not mask the real error
            pass


class Buffers:
    """Pre-allocated ctypes buffers and value-reference arrays for the hot loops."""

    def __init__(self, nx: int, nu: int, ny: int, state_vr, der_vr, input_vr, output_vr, nz: int) -> None:
        self.nx, self.nu, self.ny, self.nz = nx, nu, ny, nz
        self.x = (_Real * max(nx, 1))()
        self.dx = (_Real * max(nx, 1))()
        self.u = (_Real * max(nu, 1))()
        self.y = (_Real * max(ny, 1))()
        self.z = (_Real * max(nz, 1))()
        self.x_np = np.frombuffer(self.x, dtype=float)[:nx]
        self.dx_np = np.frombuffer(self.dx, dtype=float)[:nx]
        self.u_np = np.frombuffer(self.u, dtype=float)[:nu]
        self.y_np = np.frombuffer(self.y, dtype=float)[:ny]
        self.z_np = np.frombuffer(self.z, dtype=float)[:nz]
        self.input_vr = _vr_array(input_vr)
        self.output_vr = _vr_array(output_vr)
        # directional derivatives: unknowns = derivatives then outputs; knowns = states then inputs
        self.unknown_vr = _vr_array(tuple(der_vr) + tuple(output_vr))
        self.known_vr = _vr_array(tuple(state_vr) + tuple(input_vr))
        self.seed = (_Real * max(nx + nu, 1))()
        self.seed_np = np.frombuffer(self.seed, dtype=float)[:nx + nu]
        self.sens = (_Real * max(nx + ny, 1))()
        self.sens_np = np.frombuffer(self.sens, dtype=float)[:nx + ny]
        self.single_known = (_VR * 1)()
