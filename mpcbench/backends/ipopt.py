"""IPOPT on the full multiple-shooting NLP, through CasADi ``nlpsol`` (exact Hessian).

Warm start: primal and duals of the shifted previous solution
(``warm_start_init_point = yes``). Every IPOPT option is set explicitly from the preset.
Native ``return_status`` -> common status in `NATIVE_STATUS`.
"""
from __future__ import annotations

import time

import casadi as ca
import numpy as np

from mpcbench.backends.base import Backend, SolverPreset, StepSolution, map_status
from mpcbench.ocp import OCP, Iterate

NATIVE_STATUS = {
    "Solve_Succeeded": "optimal",
    "Solved_To_Acceptable_Level": "inaccurate",
    "Maximum_Iterations_Exceeded": "max_iter",
    "Maximum_CpuTime_Exceeded": "time_limit",
    "Maximum_WallTime_Exceeded": "time_limit",
    "Infeasible_Problem_Detected": "infeasible",
    "Restoration_Failed": "numerical_error",
    "Error_In_Step_Computation": "numerical_error",
    "Invalid_Number_Detected": "numerical_error",
    "Not_Enough_Degrees_Of_Freedom": "numerical_error",
    "Search_Direction_Becomes_Too_Small": "inaccurate",
    "Diverging_Iterates": "numerical_error",
    "User_Requested_Stop": "numerical_error",
    "Feasible_Point_Found": "inaccurate",
    "NonIpopt_Exception_Thrown": "exception",
    "Insufficient_Memory": "exception",
    "Internal_Error": "exception",
    "Unrecoverable_Exception": "exception",
    "Invalid_Option": "exception",
}

DEFAULT_NATIVE = {  # written out so a CasADi/IPOPT default change cannot alter results silently
    "tol": 1e-8, "acceptable_tol": 1e-6, "acceptable_iter": 15, "max_iter": 200,
    "dual_inf_tol": 1.0, "constr_viol_tol": 1e-8, "compl_inf_tol": 1e-8,
    "mu_strategy": "adaptive", "hessian_approximation": "exact", "linear_solver": "mumps",
    "warm_start_init_point": "yes", "warm_start_bound_push": 1e-9, "warm_start_bound_frac": 1e-9,
    "warm_start_slack_bound_push": 1e-9, "warm_start_slack_bound_frac": 1e-9, "warm_start_mult_bound_push": 1e-9,
    "print_level": 0, "sb": "yes", "max_cpu_time": 1e6, "max_wall_time": 1e6,
}


class Ipopt(Backend):
    """Full NLP by IPOPT; ``options.warm_start`` ("primal-dual" | "primal" | "none")."""

    name = "ipopt"

    def __init__(self, ocp: OCP, preset: SolverPreset):
        super().__init__(ocp, preset)
        self.native = {**DEFAULT_NATIVE, **preset.native}
        self.warm = preset.options.get("warm_start", "primal-dual")
        if self.warm in ("none", "primal"):   # no duals to start from: IPOPT's own initialisation of them
            self.native["warm_start_init_point"] = "no"
        opts = {"ipopt": self.native, "print_time": False, "record_time": True, "error_on_fail": False}
        nlp = {"x": ocp.z_sym, "p": ocp.p_sym, "f": ocp.J_expr, "g": ocp.g_expr}
        self.solver = ca.nlpsol(f"mpc_{ocp.model}", "ipopt", nlp, opts)
        self.lbg = np.zeros(ocp.ng)

    def solve(self, p: np.ndarray, guess: Iterate) -> StepSolution:
        ocp = self.ocp
        z0 = ocp.initial_guess(p[ocp.layout["x0"]]) if self.warm == "none" else guess.z   # "none": a true cold start
        args = {"x0": z0, "p": p, "lbx": ocp.lbz, "ubx": ocp.ubz, "lbg": self.lbg, "ubg": self.lbg}
        if self.warm == "primal-dual" and guess.lam_g is not None:
            args["lam_g0"], args["lam_x0"] = guess.lam_g, guess.lam_z
        t0 = time.perf_counter()
        try:
            sol = self.solver(**args)
        except RuntimeError as exc:   # error_on_fail is off; this is a real exception
            return StepSolution("exception", None, None, None, native_status=str(exc)[:200],
                                times={"other": time.perf_counter() - t0})
        elapsed = time.perf_counter() - t0
        st = self.solver.stats()
        native = st.get("return_status", "unknown")
        nlp = float(st.get("t_wall_total", elapsed))   # IPOPT's own wall time (record_time=True)
        status = map_status(NATIVE_STATUS, native, "ipopt")
        z = np.asarray(sol["x"]).ravel()
        it = Iterate(z, np.asarray(sol["lam_g"]).ravel(), np.asarray(sol["lam_x"]).ravel())
        X, U = ocp.split(z)
        if not np.all(np.isfinite(z)):
            status = "numerical_error"
        return StepSolution(status, it, X, U, iterations=int(st.get("iter_count", 0)),
                            objective=float(sol["f"]), native_status=native,
                            times={"nlp_solve": nlp, "other": max(elapsed - nlp, 0.0)})

    def settings(self) -> dict:
        return {"backend": self.name, "warm_start": self.warm, "native": dict(self.native)}

    @staticmethod
    def versions() -> dict:
        return {"casadi": ca.__version__}
