"""Closed-loop simulation (spec section 7): true plant, ZOH, RK4 substeps, optional sensor noise.

The plant is integrated with ``problem.plant_substeps`` RK4 substeps per control step and
the disturbance evaluated at every RK4 stage time. Solving is never cut short by wall-clock
time: the step time is measured (``step_s``) and compared with ``dt`` afterwards.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from mpcbench.backends.base import USABLE
from mpcbench.control.metrics import axis_metrics, time_summary_ms, tracking_metrics
from mpcbench.spec.problem import Problem
from mpcbench.util.io import write_csv


@dataclass
class RunLog:
    """Per-step record of one closed-loop run (k = 0..K-1)."""

    t: np.ndarray            # (K,) [s]
    X: np.ndarray            # (K+1, nx) true states (X[K] is the state after the last step)
    Xref: np.ndarray         # (K, nx)
    U: np.ndarray            # (K, nu) [N]
    step_s: np.ndarray       # (K,) [s] controller step time, x_k in -> u_k out
    refit_s: np.ndarray      # (K,) [s] online GP refit time (nan if none)
    records: list = field(default_factory=list)   # per-step controller records (status, fallback, ...)


def simulate(problem: Problem, controller, progress=None) -> RunLog:
    """Run ``controller`` on ``problem`` for problem.steps control steps."""
    veh = problem.vehicle
    K, dt = problem.steps, problem.dt
    step_fn = veh.plant_step(problem.plant_substeps, dt)
    rng = np.random.default_rng(problem.noise_seed)
    noise = np.asarray(problem.noise_std, float)
    X = np.zeros((K + 1, veh.nx))
    U = np.zeros((K, veh.nu))
    X[0] = problem.initial_state
    t = dt * np.arange(K)
    Xref = problem.reference.at(t)
    step_s, refit_s = np.zeros(K), np.full(K, np.nan)
    records = []
    observe = getattr(controller, "observe", None)
    measure = lambda x: x + (noise * rng.standard_normal(veh.nx) if noise.any() else 0.0)  # noqa: E731
    y = measure(X[0])
    for k in range(K):   # y: the measurement of X[k], seen by the controller and (as x_k) by the estimator
        t0 = time.perf_counter()
        u, rec = controller.step(k, t[k], y)
        step_s[k] = time.perf_counter() - t0
        U[k] = u
        D = problem.disturbance.plant_samples(t[k], dt, problem.plant_substeps)
        X[k + 1] = np.asarray(step_fn(X[k], u, D, problem.disturbance.body)).ravel()
        y_next = measure(X[k + 1])   # one measurement per state, shared by estimator and controller
        if observe is not None:
            r = observe(y, u, y_next)
            if r is not None:
                refit_s[k] = r
        y = y_next
        records.append(rec)
        if progress:
            progress(k, K)
    return RunLog(t, X, Xref, U, step_s, refit_s, records)


def summarize(problem: Problem, controller, log: RunLog, setup_s: float) -> dict:
    """The run result of spec section 12 (without versions/machine, added by the caller)."""
    veh = problem.vehicle
    K = len(log.t)
    recs = log.records
    failures = sum(1 for r in recs if r.get("status", "ok") != "ok" and r["status"] not in USABLE)
    fallbacks = sum(1 for r in recs if r.get("fallback"))
    sat = int(np.sum(np.any(np.abs(log.U) >= problem.thrust_limit * (1 - 1e-6), axis=1)))
    metrics = tracking_metrics(log.X[:K], log.Xref, veh.npos, veh.yaw_idx)
    statuses: dict = {}
    for r in recs:
        statuses[r.get("status", "ok")] = statuses.get(r.get("status", "ok"), 0) + 1
    refit = log.refit_s[np.isfinite(log.refit_s)]
    total = log.step_s + np.nan_to_num(log.refit_s)
    out = {
        "problem": problem.id,
        "controller": controller.name,
        "solver": None if controller.name == "pid" else controller.preset.name,
        "support_size": getattr(controller, "support_size", None),
        "steps": K,
        "failures": failures,
        "fallbacks": fallbacks,
        "saturated_steps": sat,
        "deadline_miss_rate": float(np.mean(total > problem.dt)),
        "metrics": metrics,
        "axis_metrics": axis_metrics(log.X[:K], log.Xref, veh.state_names[: veh.npos + 1], veh.yaw_idx),
        "solve_time_ms": time_summary_ms(log.step_s),
        "gp_refit_ms": ({"median": float(np.median(refit) * 1e3), "max": float(np.max(refit) * 1e3)}
                        if len(refit) else None),
        "setup_s": setup_s,
        "statuses": statuses,
        "iterations": {"median": float(np.median([r.get("iterations", 0) for r in recs])),
                       "max": int(max(r.get("iterations", 0) for r in recs))},
        "settings": {"problem": problem.settings(), "controller": controller.settings()},
    }
    splits = {}
    for key in sorted({k for r in recs for k in r if k.startswith("t_")}):
        vals = [r[key] for r in recs if key in r]
        splits[key[2:]] = time_summary_ms(vals)
    out["time_split_ms"] = splits
    model = getattr(controller, "gp_model", None)
    if model is not None:   # the fitted GP the run used (`gp_record.model_record`)
        out["gp_model"] = model
    return out


def write_steps_csv(path, problem: Problem, log: RunLog):
    """Per-step table (states, reference, thrusts, step and refit times [ms], controller record)."""
    veh = problem.vehicle
    extra = sorted({k for r in log.records for k in r})
    header = (["k", "t"] + list(veh.state_names) + [f"{n}_ref" for n in veh.state_names]
              + list(veh.input_names) + ["step_ms", "gp_refit_ms"] + extra)

    def rows():
        for k in range(len(log.t)):
            r = log.records[k]
            refit = "" if np.isnan(log.refit_s[k]) else f"{log.refit_s[k] * 1e3:.6g}"
            yield ([k, f"{log.t[k]:.6g}"] + [f"{v:.9g}" for v in log.X[k]] + [f"{v:.9g}" for v in log.Xref[k]]
                   + [f"{v:.9g}" for v in log.U[k]] + [f"{log.step_s[k] * 1e3:.6g}", refit]
                   + [r.get(e, "") for e in extra])
    write_csv(path, header, rows())
