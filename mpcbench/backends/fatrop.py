"""FATROP (CasADi ``nlpsol('fatrop')``) on the shared multiple-shooting NLP, in its stage order.

FATROP is an interior-point NLP solver like IPOPT whose linear algebra is a Riccati recursion
over the stages; CasADi's interface needs the NLP stage by stage. The NLP here is the shared
OCP's own (``ocp.z_sym``, ``ocp.J_expr``, ``ocp.g_expr``: nothing re-derived), only reordered:

- variables interleaved, ``w = z[perm] = [x_0, u_0, x_1, u_1, ..., x_N]`` (``nu_N = 0``);
- constraints ``[gap_0, initial state, gap_1, ..., gap_{N-1}]`` with each gap written
  ``x_{k+1} - F(x_k, u_k)`` (the OCP's RK4 defect times -1: FATROP requires the coefficient
  of ``x_{k+1}`` to be +1); the initial-state rows are stage 0's path equalities.

Structure: ``structure_detection = "manual"`` with ``N``, ``nx``, ``nu``, ``ng`` from the OCP.
The solution and multipliers are mapped back to the OCP's order and signs, so the
`StepSolution` is the same contract as `mpcbench.backends.ipopt`'s. Warm start: the shifted
primal only (CasADi's FATROP interface takes no dual guess; FATROP 1.x has no
warm-start-init-point option); ``"none"`` starts cold from `OCP.initial_guess`.

FATROP's return flag (``stats()["fatrop"]["return_flag"]``, its ``IpSolverReturnFlag`` in order,
fatrop/ip_algorithm/ip_algorithm.hpp) -> common status in `NATIVE_STATUS`; CasADi's own
``return_status`` -1 is an exception. A preset's ``[native]`` is
checked against the options FATROP itself says it has (`native_schema`: each candidate name
asked of ``fatrop_ocp_c_option_type`` in the installed library).
"""

from __future__ import annotations

import ctypes
import glob
import os
import re
import time
from functools import lru_cache

import casadi as ca
import numpy as np

from mpcbench.backends.base import SolverPreset, StepSolution, map_status
from mpcbench.backends.ipopt import NlpsolBackend
from mpcbench.backends.options import Option
from mpcbench.ocp.nlp import OCP, Iterate, stage_permutations

FLAGS = (
    "Success",
    "MaxIterExceeded",
    "StopAtAcceptablePoint",
    "LocalInfeasibility",
    "LineSearchFailed",
    "ErrorInStepComputation",
    "Unknown",
)  # fatrop::IpSolverReturnFlag, in order (0 ..)
NATIVE_STATUS = {
    "Success": "optimal",
    "MaxIterExceeded": "max_iter",
    "StopAtAcceptablePoint": "inaccurate",
    "LocalInfeasibility": "infeasible",
    "LineSearchFailed": "numerical_error",
    "ErrorInStepComputation": "numerical_error",
    "Unknown": "numerical_error",
    "Exception": "exception",
}

DEFAULT_NATIVE = {  # written out (FATROP 1.1's defaults unless said), so a default change cannot alter results
    "tolerance": 1e-8,  # overall NLP error (as IPOPT's tol)
    "tol_acceptable": 1e-6,  # "inaccurate" (usable): acceptable_iter iterations in a row below this
    "acceptable_iter": 15,
    "max_iter": 200,  # FATROP: 1000; IPOPT's preset: 200
    "constr_viol_tol": 1e-8,  # FATROP: 1e-4; the IPOPT preset's 1e-8
    "compl_inf_tol": 1e-8,  # FATROP: 1e-4; the IPOPT preset's 1e-8
    "mu_init": 0.1,  # initial barrier parameter (1e-4 and 1e-6 measured: no fewer iterations)
    "bound_push": 1e-2,  # how far the (warm) start is pushed inside the bounds
    "bound_frac": 1e-2,
    "print_level": 0,
}
WARM_STARTS = ("primal", "none")


def _library() -> str | None:
    """Path of the libfatrop shared library CasADi ships, or None."""
    found = sorted(
        glob.glob(os.path.join(os.path.dirname(ca.__file__), "libfatrop.so*"))
        + glob.glob(os.path.join(os.path.dirname(ca.__file__), "libfatrop*.dylib"))
        + glob.glob(os.path.join(os.path.dirname(ca.__file__), "fatrop*.dll"))
    )
    return found[0] if found else None


@lru_cache(maxsize=None)
def native_schema() -> dict[str, Option] | None:
    """FATROP's options, asked of FATROP: every identifier-like string in its library that
    ``fatrop_ocp_c_option_type`` knows (0 real, 1 int, 2 bool, 3 string). None if the library
    cannot be read here (the preset's ``[native]`` is then not checked)."""
    path = _library()
    if path is None:
        return None
    lib = ctypes.CDLL(path)
    kind_of = lib.fatrop_ocp_c_option_type
    kind_of.argtypes, kind_of.restype = [ctypes.c_char_p], ctypes.c_int
    with open(path, "rb") as fh:
        names = set(re.findall(rb"[a-z][a-z0-9_]{1,48}", fh.read()))
    kinds = {0: Option("real"), 1: Option("int"), 2: Option("bool"), 3: Option("str")}
    schema = {}
    for raw in sorted(names):
        k = kind_of(raw)
        if k in kinds:
            schema[raw.decode()] = kinds[k]
    if "tolerance" not in schema or "max_iter" not in schema:  # the library changed: say so
        raise RuntimeError(f"read only {len(schema)} options from {path}")
    return schema


class Fatrop(NlpsolBackend):
    """Full NLP by FATROP in the OCP's stage order; ``options.warm_start`` ("primal" | "none")."""

    name = "fatrop"
    OPTIONS = {"warm_start": Option("str", choices=WARM_STARTS)}
    PLUGIN = "fatrop"
    PLUGIN_MISSING = "this casadi has no FATROP plugin (pip install 'casadi>=3.6.6', whose wheels include it)"
    schema = staticmethod(native_schema)

    def __init__(self, ocp: OCP, preset: SolverPreset):
        super().__init__(ocp, preset)
        self.check_options(preset)
        self.native = {**DEFAULT_NATIVE, **preset.native}
        self.warm = preset.options.get("warm_start", "primal")
        nx, nu, N = ocp.nx, ocp.nu, ocp.N
        if ocp.soft:  # the slacks of x_N would be controls of the last stage, which CasADi's interface lacks
            raise ValueError(
                "fatrop: soft velocity bounds (limits.velocity_slack > 0) are not supported "
                "(CasADi's FATROP interface takes no controls at the terminal stage)"
            )
        # variables x_0, u_0, ..., x_N; rows gap_0 (OCP block 1), initial state (block 0), gap_1 ..
        self.perm, self.gperm = stage_permutations(N, nx, nu)
        self.inv = np.argsort(self.perm)
        self.ginv = np.argsort(self.gperm)
        self.gsign = -np.ones(ocp.ng)  # gaps as x_{k+1} - F(x_k, u_k)
        self.gsign[nx : 2 * nx] = 1.0  # the initial-state rows keep their sign
        w = ocp.z_sym[[int(i) for i in self.perm]]
        g = ocp.g_expr[[int(i) for i in self.gperm]] * ca.DM(self.gsign)
        opts = {
            "structure_detection": "manual",
            "N": N,
            "nx": [nx] * (N + 1),
            "nu": [nu] * N + [0],
            "ng": [nx] + [0] * N,
            "fatrop": dict(self.native),
            "print_time": False,
            "record_time": True,
            "error_on_fail": False,
        }
        self.solver = ca.nlpsol(
            f"mpc_fatrop_{ocp.model}", "fatrop", {"x": w, "p": ocp.p_sym, "f": ocp.J_expr, "g": g}, opts
        )
        self.lbw, self.ubw = ocp.lbz[self.perm], ocp.ubz[self.perm]
        self.lbg = np.zeros(ocp.ng)

    def solve(self, p: np.ndarray, guess: Iterate) -> StepSolution:
        """One FATROP solve from ``guess`` (its primal; see the module docstring)."""
        ocp = self.ocp
        z0 = ocp.initial_guess(p[ocp.layout["x0"]]) if self.warm == "none" else guess.z
        args = {
            "x0": np.asarray(z0, float)[self.perm],
            "p": p,
            "lbx": self.lbw,
            "ubx": self.ubw,
            "lbg": self.lbg,
            "ubg": self.lbg,
        }
        t0 = time.perf_counter()
        try:
            sol = self.solver(**args)
        except RuntimeError as exc:  # error_on_fail is off; this is a real exception
            return StepSolution(
                "exception", None, None, None, native_status=str(exc)[:200], times={"other": time.perf_counter() - t0}
            )
        elapsed = time.perf_counter() - t0
        stats = self.solver.stats()
        # FATROP's own flag (stats.fatrop.return_flag); CasADi's return_status is 0 / 1 (success or not) / -1
        # (exception): a stop at an acceptable point came back as return_status 1 with return_flag 2
        flag = stats.get("fatrop", {}).get("return_flag")
        if stats.get("return_status") == -1:
            native = "Exception"
        elif isinstance(flag, int) and 0 <= flag < len(FLAGS):
            native = FLAGS[flag]
        else:
            native = str(flag)
        status = map_status(NATIVE_STATUS, native, "fatrop")
        nlp_s = float(stats.get("t_wall_total", elapsed))
        z = np.asarray(sol["x"]).ravel()[self.inv]
        lam_g = (np.asarray(sol["lam_g"]).ravel() * self.gsign)[self.ginv]
        lam_z = np.asarray(sol["lam_x"]).ravel()[self.inv]
        if not np.all(np.isfinite(z)):
            status = "numerical_error"
        X, U = ocp.split(z)
        return StepSolution(
            status,
            Iterate(z, lam_g, lam_z),
            X,
            U,
            iterations=int(stats.get("iter_count", 0)),
            objective=float(sol["f"]),
            native_status=native,
            times={"nlp_solve": nlp_s, "other": max(elapsed - nlp_s, 0.0)},
        )

    def settings(self) -> dict:
        return {
            "backend": self.name,
            "warm_start": self.warm,
            "native": dict(self.native),
            "structure": {"N": self.ocp.N, "nx": self.ocp.nx, "nu": self.ocp.nu, "ng0": self.ocp.nx},
        }

    @staticmethod
    def versions() -> dict:
        path = _library()
        out = {"casadi": ca.__version__}
        if path:
            m = re.search(r"\.so\.(\d+\.\d+\.\d+)$", os.path.realpath(path))
            if m:
                out["fatrop"] = m.group(1)
        return out
