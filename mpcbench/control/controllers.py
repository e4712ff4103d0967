"""Controllers (spec section 11 names): pid, nominal-mpc, oracle-mpc, offline-gp-mpc, online-gp-mpc.

An MPC controller owns one `OCP` (built once) and one backend (built once). Each step it
packs the parameters (x0, reference window, GP support and alpha), warm-starts from its
own shifted previous solution and solves. A solve without a usable solution is recorded
with its status and the controller applies the shifted previous plan (first step: zero
thrust). The online GP's estimator (`observe`) is timed separately from the solve.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from mpcbench.model import gp, gp_online, gp_record, gp_support
from mpcbench.backends import cstep, make_backend
from mpcbench.backends.base import SolverPreset, StepSolution
from mpcbench.errors import UserError
from mpcbench.ocp.nlp import OCP, Iterate
from mpcbench.spec.names import CONTROLLER_NAMES, GP_CONTROLLERS  # noqa: F401  (CONTROLLER_NAMES re-exported)
from mpcbench.control.pid import PidController
from mpcbench.spec.problem import Problem
from mpcbench.spec.support import SupportPlan
from mpcbench.model.residual import ResidualModel, fit_residual_model
from mpcbench.model.vehicle import rk4

ONLINE_REFITS = ("cholesky-update", "full")  # how online GP-MPC gets alpha after each sample
ONLINE_REFIT = "cholesky-update"  # default: Cholesky extension/deletion (model/gp_online.py); "full": refit
ONLINE_REFACTOR_EVERY = None  # cholesky-update: also refactorise every this many samples (None: never)

MPC_MODEL = {"nominal-mpc": "nominal", "oracle-mpc": "oracle", "offline-gp-mpc": "gp", "online-gp-mpc": "gp"}
assert set(MPC_MODEL) == set(CONTROLLER_NAMES[1:])  # one list of names: every MPC controller has its model


class MpcController:
    """Receding-horizon controller over one backend."""

    def __init__(
        self,
        problem: Problem,
        name: str,
        preset: SolverPreset,
        support_size: int | None = None,
        ocp: OCP | None = None,
        online_refit: str | None = None,
        gp_model=None,
    ):
        """``online_refit`` (online GP-MPC): one of `ONLINE_REFITS`; None takes `ONLINE_REFIT`.
        ``gp_model`` (a `gp_record.PinnedModel`): use its hyperparameters, support set and alpha
        instead of fitting (a deployment's pinned model)."""
        self.problem, self.name, self.preset = problem, name, preset
        self.model = MPC_MODEL[name]
        t0 = time.perf_counter()
        self.gp_info: dict = {}
        self.window = None
        self.posterior: gp_online.IncrementalPosterior | None = None
        self.online_refit = None
        M = 0
        self.gp_model: dict | None = None  # the model record (`gp_record.model_record`) the run keeps
        if self.model == "gp":
            g = problem.gp
            where = "--support-size" if support_size is not None else "gp (the problem's default M)"
            plan = SupportPlan.of(g, name, support_size, where)  # checked before the (seconds-long) GP fit
            rm = residual_from_pinned(gp_model) if gp_model is not None else fit_residual_model(problem)
            self.residual = rm
            M = plan.M
            if name == "offline-gp-mpc":
                if gp_model is not None:
                    _check_pinned_size(gp_model, M, name)
                    Xs, Ys, alpha = gp_model.Xs, gp_model.Ys, gp_model.alpha  # the file's bytes, not a refit
                    info = gp_model.record["support"].get("selection", {})
                else:
                    Xs, Ys, info = rm.support(M, g.selection)
                    alpha = gp.fit_alpha(Xs, Ys, rm.hyper)
                self.gp_params = gp.casadi_params(Xs, alpha, rm.hyper)
            else:
                n_off = plan.offline
                if gp_model is not None:  # the online GP starts from the pinned model's offline points
                    _check_pinned_size(gp_model, n_off, name)
                    self.Xoff, self.Yoff = gp_model.Xs, gp_model.Ys
                    info = gp_model.record["support"].get("selection", {})
                else:
                    self.Xoff, self.Yoff, info = rm.support(n_off, g.selection)
                self.online_refit = online_refit or ONLINE_REFIT
                if self.online_refit not in ONLINE_REFITS:
                    raise ValueError(
                        f"online_refit: expected one of {', '.join(ONLINE_REFITS)}, got {self.online_refit!r}"
                    )
                if self.online_refit == "cholesky-update":
                    self.posterior = gp_online.IncrementalPosterior(
                        self.Xoff, self.Yoff, g.online_window, rm.hyper, refactor_every=ONLINE_REFACTOR_EVERY
                    )
                    self.window = self.posterior.window
                else:
                    self.window = gp_support.OnlineWindow(g.online_window, rm.X.shape[1], rm.Y.shape[1])
                Xs, Ys = self.Xoff, self.Yoff
                alpha = gp_model.alpha if gp_model is not None else gp.fit_alpha(Xs, Ys, rm.hyper)
                self._refit()
            self.gp_model = (
                gp_record.pinned_record(gp_model)
                if gp_model is not None
                else gp_record.model_record(
                    rm,
                    Xs,
                    Ys,
                    alpha,
                    input_names=problem.vehicle.gp_input_names,
                    output_names=gp_output_names(problem.vehicle),
                    selection=info,
                    seed=g.seed,
                )
            )
            self.gp_info = {
                "support_size": M,
                "selection": info,
                "hyper_fit_s": rm.fit_seconds,
                "at_bound": rm.report.at_bound,
                "n_samples": g.n_samples,
                "model_sha256": self.gp_model["sha256"],
                "model_source": rm.cache,
                "fit_warnings": list(rm.report.warnings),
            }
            if self.online_refit:
                self.gp_info["online_refit"] = self.online_refit
        self.ocp = ocp or OCP(problem, self.model, M)
        self.backend = make_backend(self.ocp, preset)
        self._cstep = getattr(self.backend, "cstep", None)  # the whole step in C (preset option step = "c")
        self.support_size = M if self.model == "gp" else None
        veh = problem.vehicle
        x, u = ca.SX.sym("x", veh.nx), ca.SX.sym("u", veh.nu)  # the estimator's one-step nominal RK4 (eq. 32)
        self._nominal_step = ca.Function("nominal_step", [x, u], [rk4(veh.f_nominal, x, u, problem.dt)])
        self.setup_s = time.perf_counter() - t0
        self._clear()

    def reset(self):
        """Back to the state right after construction, so a second run repeats the first bit for bit:
        a new backend from the same OCP (persistent QP solvers keep adapted internal state, e.g.
        OSQP's rho, ProxQP's preconditioner; the OCP itself is not rebuilt), no warm start (previous
        solution and plan), the online GP window emptied and alpha refitted on the offline points (the
        incremental posterior's factor rebuilt from scratch, its counters at 0)."""
        self.backend = make_backend(self.ocp, self.preset)
        self._cstep = getattr(self.backend, "cstep", None)
        self._clear()

    def _clear(self):
        self._p, self._p_gp = None, None  # the parameter vector, rewritten in place each step
        self.prev: Iterate | None = None
        self.prev_U: np.ndarray | None = None
        if self.posterior is not None:
            self.posterior.reset()
            self.window = self.posterior.window
            self._refit()
        elif self.window is not None:
            self.window = gp_support.OnlineWindow(self.window.size, self.window.n_in, self.window.n_out)
            self._refit()

    def settings(self) -> dict:
        """Resolved settings; online GP-MPC with ``cholesky-update`` adds the posterior's counts since the
        last reset (samples pushed, refactorisations and why: `gp_online.IncrementalPosterior.info`)."""
        g = dict(self.gp_info)
        if self.posterior is not None:
            g.update(self.posterior.info())
        return {"model": self.model, "solver": self.preset.name, **self.backend.settings(), "gp": g}

    # ---- online GP estimator --------------------------------------------------------------
    def _refit(self):
        """gp_params from the current window: the incremental posterior's, or a full refit."""
        if self.posterior is not None:
            Xs, alpha = self.posterior.Xs, self.posterior.alpha  # casadi_params copies them
        else:
            Xs, alpha = gp_support.online_support(self.Xoff, self.Yoff, self.window, self.residual.hyper)
        self.gp_params = gp.casadi_params(Xs, alpha, self.residual.hyper)

    def observe(self, x_k: np.ndarray, u_k: np.ndarray, x_next: np.ndarray) -> float | None:
        """Online GP: add the newest sample (eq. 32) and update alpha (Cholesky update, or a full refit
        with ``online_refit="full"``); returns the time this took [s]."""
        if self.window is None:
            return None
        t0 = time.perf_counter()
        veh = self.problem.vehicle
        vi = veh.vel_idx
        nu_hat = np.asarray(self._nominal_step(x_k, u_k)).ravel()[vi]
        a_e = (x_next[vi] - nu_hat) / self.problem.dt
        z = np.concatenate([x_k[vi], u_k])
        if self.posterior is not None:
            self.posterior.push(z, a_e)  # pushes into self.window (the posterior's) too
        else:
            self.window.push(z, a_e)
        self._refit()
        return time.perf_counter() - t0

    # ---- real-time emulation: drop a late result, the shifted plan --------------------------
    def snapshot(self):
        """The warm start and plan before a step (a late result dropped goes back to them; the backend's
        own internal state, e.g. a QP solver's warm start, is not rolled back). The C step: its saved state."""
        if self._cstep is not None:
            return self._cstep.save_state()
        return (self.prev, self.prev_U)

    def restore(self, snap) -> None:
        if self._cstep is not None:
            self._cstep.restore_state(snap)
            return
        self.prev, self.prev_U = snap

    def rt_shift(self, x: np.ndarray):
        """The previous plan's next input (the plan shifted by one, as the fallback does), None without a plan."""
        if self._cstep is not None:
            return self._cstep.shift_plan(x)
        if self.prev_U is None:
            return None
        self.prev_U = np.vstack([self.prev_U[1:], self.prev_U[-1:]])
        self.prev = self.ocp.shift(self.prev, x)
        return np.asarray(self.prev_U[0], float)

    # ---- one step --------------------------------------------------------------------------
    def step(self, k: int, t: float, x: np.ndarray):
        """Thrusts [N] for the measured state x at time t [s], and the step's record."""
        if self._cstep is not None:
            return self._step_c(t, x)
        ocp = self.ocp
        x_ref = ocp.reference_window(t, x[ocp.vehicle.yaw_idx])
        gp_params = getattr(self, "gp_params", None)
        if self._p is None or self._p_gp is not gp_params:  # GP values changed (a new object): repack all
            self._p = ocp.pack(x, x_ref, gp_params if self.model == "gp" else None)
            self._p_gp = gp_params
        else:  # only the values of this step: x0 and the reference window
            self._p[ocp.layout["x0"]] = x
            self._p[ocp.layout["x_ref"]] = x_ref.reshape(-1)
        p = self._p
        guess = ocp.shift(self.prev, x) if self.prev is not None else Iterate(ocp.initial_guess(x))
        try:
            sol = self.backend.solve(p, guess)
        except Exception as exc:  # a solver exception never ends a run: it is a recorded failure
            sol = StepSolution("exception", None, None, None, native_status=f"{type(exc).__name__}: {exc}"[:200])
        rec = {
            "status": sol.status,
            "native_status": sol.native_status,
            "iterations": sol.iterations,
            "objective": sol.objective,
            "fallback": False,
            **{f"t_{a}": b for a, b in sol.times.items()},
        }
        if ocp.soft:  # [m/s, rad/s] largest velocity-bound slack of the plan (0: no bound softened)
            rec["max_slack"] = (
                float(np.max(ocp.slacks(sol.iterate.z), initial=0.0))
                if sol.usable and sol.iterate is not None
                else float("nan")
            )
        res = sol.info.get("kkt_residuals")  # the final KKT residuals, where the backend has them (acados, kkt stop)
        if res:
            for key, val in res.items():
                rec[f"kkt_{key}"] = val
        if sol.usable:
            self.prev, self.prev_U = sol.iterate, sol.U
            u = sol.U[0]
        else:
            rec["fallback"] = True
            if self.prev_U is not None:  # shifted previous plan
                self.prev_U = np.vstack([self.prev_U[1:], self.prev_U[-1:]])
                u = self.prev_U[0]
                self.prev = ocp.shift(self.prev, x)
            else:
                u = np.zeros(ocp.nu)
        return np.asarray(u, float), rec

    def _step_c(self, t: float, x: np.ndarray):
        """`step` through the C step (`mpcbench.backends.cstep`): the same record."""
        cs, ocp = self._cstep, self.ocp
        gp_params = getattr(self, "gp_params", None)
        if self.model == "gp" and self._p_gp is not gp_params:  # the GP changed (online: each sample)
            cs.set_model(ocp.pack(np.zeros(ocp.nx), np.zeros((ocp.N + 1, ocp.nx)), gp_params)[ocp.layout["Xs"].start :])
            self._p_gp = gp_params
        cs.step(t, x)
        (status, flag, _, fallback, _), (obj, t_prep, t_lin, t_build, t_solve, t_fb, t_tot) = cs.record()
        rec = {
            "status": cstep.STATUSES[status],
            "native_status": cstep.native_status(status, flag, cs.qp),
            "iterations": 1,
            "objective": obj,
            "fallback": bool(fallback),
            "t_linearize": t_lin,
            "t_qp_build": t_build,
            "t_qp_solve": t_solve,
            "t_other": t_tot - (t_lin + t_build + t_solve),
        }
        if not fallback:
            rec["t_feedback"], rec["t_prepare"] = t_fb, t_prep
        return cs.u.copy(), rec


def check_support_size(problem: Problem, controller: str, support_size: int, where: str = "--support-size") -> None:
    """UserError ``WHERE: expected ..., got ...`` unless ``support_size`` (M) fits ``controller`` on ``problem``
    (`SupportPlan`: a GP controller only, the offline points at most gp.n_samples, M at most `MAX_SUPPORT`,
    online GP-MPC M > gp.online_window)."""
    SupportPlan.of(problem.gp, controller, support_size, where)


def make_controller(
    problem: Problem,
    name: str,
    preset: SolverPreset | None = None,
    support_size: int | None = None,
    online_refit: str | None = None,
    gp_model=None,
):
    if preset is not None and preset.backend == "exported":  # a project of `mpcbench export`, run through ctypes
        from mpcbench.control.exported import ExportedController

        return ExportedController.from_preset(problem, name, preset, support_size)
    if name == "pid":
        return PidController(problem)
    if name not in MPC_MODEL:
        raise UserError(f"controller: expected one of {', '.join(CONTROLLER_NAMES)}, got {name!r}")
    return MpcController(problem, name, preset, support_size, online_refit=online_refit, gp_model=gp_model)


def gp_output_names(vehicle) -> tuple:
    """The GP outputs' names: the residual acceleration of each velocity, e.g. "du/dt"."""
    return tuple(f"d{vehicle.state_names[i]}/dt" for i in vehicle.vel_idx)


def residual_from_pinned(pm) -> ResidualModel:
    """A `ResidualModel` holding a pinned model's training samples and hyperparameters (no fit)."""
    from mpcbench.model.residual import data_sha256

    rec = pm.record
    outs = rec["outputs"]
    rl = [o.get("restart_lml") or [] for o in outs]
    width = max((len(r) for r in rl), default=0)
    restart_lml = np.array([[(-np.inf if v is None else v) for v in r] + [np.nan] * (width - len(r)) for r in rl])
    report = gp.FitReport(
        lml=np.array([o.get("lml", np.nan) for o in outs], dtype=float),
        at_bound=[list(o.get("at_bound", [])) for o in outs],
        restarts=int(rec.get("fit", {}).get("restarts", 0)),
        bounds={},
        restart_lml=restart_lml,
        chosen=[o.get("chosen_start") for o in outs],
        warnings=list(rec.get("warnings", [])),
    )
    return ResidualModel(pm.X, pm.Y, pm.hyper, report, 0.0, "pinned", data_sha256(pm.X, pm.Y))


def _check_pinned_size(pm, M: int, name: str) -> None:
    if pm.Xs.shape[0] != M:
        what = "support points" if name == "offline-gp-mpc" else "offline support points (support_size - window)"
        raise UserError(f"{pm.path}: support.X: expected {M} {what} for {name}, got {pm.Xs.shape[0]}")
