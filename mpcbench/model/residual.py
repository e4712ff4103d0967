"""The learned residual model: offline data, hyperparameters, support sets (spec section 5).

Training data: Latin hypercube samples of the box ``|nu| <= box_velocity``,
``|F| <= box_thrust`` (defaults: the velocity and thrust limits); target = true plant
acceleration minus nominal acceleration, without disturbance. Hyperparameters are
fitted on all samples; the OCP uses a support subset of size ``M``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from mpcbench.model import gp, gp_support
from mpcbench.spec.problem import Problem
from mpcbench.model.vehicle import Vehicle


@dataclass(frozen=True)
class ResidualModel:
    """Offline GP data and hyperparameters for one vehicle and box."""

    X: np.ndarray          # (n, n_in) GP inputs [nu, F]
    Y: np.ndarray          # (n, n_out) residual accelerations [m/s^2, rad/s^2]
    hyper: gp.GpHyper
    report: gp.FitReport
    fit_seconds: float

    def support(self, M: int, rule: str) -> tuple[np.ndarray, np.ndarray, dict]:
        """Support inputs, targets and selection info for size M."""
        idx, info = gp_support.select_support(self.X, M, rule)
        return self.X[idx], self.Y[idx], info


def residual_targets(vehicle: Vehicle, X: np.ndarray, plant=None) -> np.ndarray:
    """nudot_plant - nudot_nominal at GP inputs X = [nu, F]; ``plant`` defaults to the true plant."""
    plant = plant or vehicle.nudot_true
    nv = vehicle.nv
    nu, F = X[:, :nv].T, X[:, nv:].T
    return (np.asarray(plant(nu, F)) - np.asarray(vehicle.nudot_nominal(nu, F))).T


def sampling_box(problem: Problem) -> tuple[np.ndarray, np.ndarray]:
    g = problem.gp
    v = np.asarray(g.box_velocity if g.box_velocity is not None else problem.velocity_limits, float)
    f = g.box_thrust if g.box_thrust is not None else problem.thrust_limit
    hi = np.concatenate([v, np.full(problem.vehicle.nu, f)])
    return -hi, hi


def fit_residual_model(problem: Problem) -> ResidualModel:
    """LHS data (or, with ``[gp] data``, samples selected from the logs: `mpcbench.model.logs`) and
    LML-fitted hyperparameters for the problem's vehicle and GP settings (cached)."""
    if problem.gp.data:
        from mpcbench.model.logs import fit_log_model
        return fit_log_model(problem)
    lo, hi = sampling_box(problem)
    g = problem.gp
    return _fit_cached(problem.vehicle, tuple(lo), tuple(hi), g.n_samples, g.seed, g.restarts)


@lru_cache(maxsize=16)
def _fit_cached(vehicle: Vehicle, lo: tuple, hi: tuple, n: int, seed: int, restarts: int) -> ResidualModel:
    X = gp_support.lhs_box(np.array(lo), np.array(hi), n, seed=seed)
    Y = residual_targets(vehicle, X)
    t0 = time.perf_counter()
    hyper, report = gp.fit_hyperparameters(X, Y, restarts=restarts, seed=seed)
    return ResidualModel(X, Y, hyper, report, time.perf_counter() - t0)
