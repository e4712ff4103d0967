"""An exported controller (`mpcbench export`) driven from Python through ctypes: the same closed-loop
interface as `PidController` / `MpcController` (``step(k, t, x) -> (u, record)``, ``observe``, ``reset``),
so the simulator and the harness run the deployed C artefact exactly as they run a preset."""

from __future__ import annotations

import ctypes
import time
from pathlib import Path

import numpy as np

from mpcbench.backends.base import STATUSES, SolverPreset
from mpcbench.backends.exported import LIBRARY, Exported, project_dir, read_manifest
from mpcbench.errors import UserError

TOLERANCE_M = 1e-9  # [m] |pos_rmse(C) - pos_rmse(Python)| of an export and its Python twin (no online model)
STATUS = {0: "optimal", 1: "fallback", -1: "bad argument", -2: "not finite", -3: "the online GP's refit failed"}


class ExportedController:
    """The C controller of an exported project directory (its ``libmpcb.so``, built with ``make shared``)."""

    solver = None
    preset: SolverPreset | None = None  # the bench preset it was built from (`from_preset`); None: from a directory
    backend: Exported | None = None  # that preset's `Exported` record (versions, compile info), None likewise
    support_size = None
    gp_model = None  # the model is compiled in (export.json: gp_model, gp_model_file)

    def __init__(self, project, problem, name: str | None = None):
        self.problem = problem
        self.manifest, _ = read_manifest(Path(project).resolve())
        path = Path(project) / LIBRARY
        self.lib = lib = ctypes.CDLL(str(path.resolve()))
        dp = ctypes.POINTER(ctypes.c_double)
        lib.mpcb_create.restype = ctypes.c_void_p
        lib.mpcb_step.argtypes = [ctypes.c_void_p, ctypes.c_double, dp, dp]
        lib.mpcb_observe.argtypes = [ctypes.c_void_p, dp]
        lib.mpcb_observe_applied.argtypes = [ctypes.c_void_p, dp, dp, dp]
        lib.mpcb_reset.argtypes = [ctypes.c_void_p]
        lib.mpcb_destroy.argtypes = [ctypes.c_void_p]
        lib.mpcb_solver_status.argtypes = [ctypes.c_void_p]
        lib.mpcb_dt.restype = ctypes.c_double
        lib.mpcb_describe.restype = ctypes.c_char_p
        self.nx, self.nu = lib.mpcb_nx(), lib.mpcb_nu()
        self.window = lib.mpcb_window()  # the online GP's window (0: no online model)
        veh = problem.vehicle
        if (self.nx, self.nu) != (veh.nx, veh.nu) or lib.mpcb_dt() != problem.dt:
            raise ValueError(
                f"{path}: expected nx {veh.nx}, nu {veh.nu}, dt {problem.dt} of {problem.id}, got "
                f"{self.nx}, {self.nu}, {lib.mpcb_dt()}"
            )
        self.description = lib.mpcb_describe().decode()
        self.name = name or self.description.split(" ")[0]
        self._c = lib.mpcb_create()
        if not self._c:
            raise MemoryError(f"{path}: mpcb_create returned NULL")
        self._x = np.zeros(self.nx)  # preallocated: no numpy allocation but the returned copy of u
        self._u = np.zeros(self.nu)
        self._xp = self._x.ctypes.data_as(dp)
        self._up = self._u.ctypes.data_as(dp)
        self._xk, self._uk = np.zeros(self.nx), np.zeros(self.nu)  # observe's (x_k, u_k)
        self._xkp, self._ukp = self._xk.ctypes.data_as(dp), self._uk.ctypes.data_as(dp)

    def step(self, k: int, t: float, x):
        """Thrusts [N] for the measured state x at time t [s], and {"status": ...}."""
        self._x[:] = x
        s = self.lib.mpcb_step(self._c, float(t), self._xp, self._up)
        if s < 0:
            raise ValueError(f"mpcb_step: {STATUS.get(s, s)} at t = {t}")
        if self.name == "pid":
            return self._u.copy(), {"status": "ok", "fallback": False}
        q = self.lib.mpcb_solver_status(self._c)  # the C step's status, indexing STATUSES (as the Python C step)
        return self._u.copy(), {
            "status": STATUSES[q] if 0 <= q < len(STATUSES) else "numerical_error",
            "fallback": s != 0,
        }

    @classmethod
    def from_preset(cls, problem, name: str, preset, support_size=None):
        """The controller of a preset ``backend = "exported"`` for ``name`` on ``problem``; `UserError` unless
        the project was exported for that controller, problem and support size M."""
        d = project_dir(preset)
        man, bad = read_manifest(d)
        if bad:
            raise UserError(f"{preset.source}: {bad[0]}: expected {bad[1]}, got {bad[2]}")
        assert man is not None
        want: dict = {"controller": name, "problem": problem.id}
        if support_size is not None:
            want["support_size"] = support_size
        for k, v in want.items():
            if man.get(k) != v:
                raise UserError(
                    f"{preset.source}: options.project: expected an export of {name} on {problem.id}"
                    + (f" (M = {support_size})" if support_size is not None else "")
                    + f", got {k} = {man.get(k)!r} ({d})"
                )
        ctl = cls(d, problem, name=name)
        ctl.preset, ctl.support_size = preset, man.get("support_size")
        ctl.backend = Exported(None, preset)  # type: ignore[arg-type]  # no OCP: the records only
        return ctl

    def observe(self, x_k, u_k, x_next):
        """The sample (x_k, u_k, x_next) (`mpcb_observe_applied`): the online GP's window update, its time [s]
        as `MpcController.observe` returns it; None (a no-op in C) for the other controllers."""
        self._xk[:], self._uk[:], self._x[:] = x_k, u_k, x_next
        t0 = time.perf_counter()
        s = self.lib.mpcb_observe_applied(self._c, self._xkp, self._ukp, self._xp)
        dt = time.perf_counter() - t0
        if s < 0:
            raise ValueError(f"mpcb_observe_applied: {STATUS.get(s, s)}")
        return dt if self.window else None

    def reset(self):
        self.lib.mpcb_reset(self._c)

    def settings(self) -> dict:
        m = self.manifest or {}
        return {
            "exported": self.description,
            **(
                {"solver": self.preset.name, **self.backend.settings()}
                if self.preset is not None and self.backend is not None
                else {}
            ),
            "export": {k: m.get(k) for k in ("deployment", "deployment_sha256", "solver", "gp_model", "cflags")},
        }

    def close(self):
        if self._c:
            self.lib.mpcb_destroy(self._c)
            self._c = None

    def __del__(self):
        try:
            self.close()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass
