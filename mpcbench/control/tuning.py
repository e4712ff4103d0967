"""`mpcbench tune-pid`: tune the cascade PID on the scenario itself (spec section 7a).

Objective [m]: ``pos_rmse + YAW_WEIGHT * yaw_rmse`` of a closed-loop run, minimised over
the log-gains by Nelder-Mead (scipy) from the problem's gains (or the defaults).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from mpcbench.control.pid import PidController
from mpcbench.spec.problem import PidGains, Problem, default_pid
from mpcbench.control.simulate import simulate
from mpcbench.control.metrics import tracking_metrics
from mpcbench.errors import UserError
from mpcbench.util.io import write_text

YAW_WEIGHT = 0.5  # [m/rad] weight of yaw RMSE against position RMSE in the tuning objective
GAIN_MAX = 1e4  # upper bound on every gain (keeps the search away from numerically stiff loops)


def pid_objective(problem: Problem, gains: PidGains) -> float:
    log = simulate(problem, PidController(problem, gains))
    if not np.all(np.isfinite(log.X)):
        return 1e6
    veh = problem.vehicle
    m = tracking_metrics(log.X[:-1], log.Xref, veh.npos, veh.yaw_idx)
    return m["pos_rmse"] + YAW_WEIGHT * m["yaw_rmse"]


def tune_pid(problem: Problem, maxiter: int = 300) -> tuple[PidGains, float, float]:
    """Returns (tuned gains, objective before, objective after)."""
    g0 = problem.pid or default_pid(problem.vehicle)
    n = len(g0.kp)
    theta0 = np.log(np.concatenate([g0.kp, g0.kv, g0.ki]) + 1e-9)

    def split(theta):
        g = np.minimum(np.exp(theta), GAIN_MAX)
        return PidGains(tuple(g[:n]), tuple(g[n : 2 * n]), tuple(g[2 * n :]))

    f = lambda th: pid_objective(problem, split(th))  # noqa: E731
    before = f(theta0)
    res = minimize(
        f, theta0, method="Nelder-Mead", options={"maxiter": maxiter, "xatol": 1e-3, "fatol": 1e-6, "adaptive": True}
    )
    best = res.x if res.fun < before else theta0
    return split(best), before, min(res.fun, before)


def gains_toml(g: PidGains) -> str:
    f = lambda v: "[" + ", ".join(f"{x:.6g}" for x in v) + "]"  # noqa: E731
    return f"[pid]  # cascade PID gains tuned by `mpcbench tune-pid`\nkp = {f(g.kp)}\nkv = {f(g.kv)}\nki = {f(g.ki)}\n"


def pid_target(source: Path, write: str) -> Path:
    """Where ``tune-pid --write [PATH]`` writes: PATH when given; otherwise the source itself when it is
    the user's own file, and ``./problems/NAME.toml`` for a shipped problem. Never into the installed
    package, never over a shipped file unless PATH names it; UserError otherwise."""
    from mpcbench.spec.catalog import in_package, is_shipped

    if write:
        target = Path(write)
        if target.suffix != ".toml":
            raise UserError(f"--write: expected a path ending in .toml, got {write}")
    elif is_shipped("problems", source):
        target = Path("problems") / source.name
        if is_shipped("problems", target):
            raise UserError(
                f"--write: expected a place for a copy, got ./problems = the shipped directory "
                f"({target.resolve().parent}); give --write PATH"
            )
    else:
        target = source
    if in_package(target):
        raise UserError(f"--write: expected a path outside the installed package, got {target}")
    return target


def write_pid(source: Path, target: Path, gains: PidGains) -> None:
    """Write ``source``'s text with its [pid] table set to ``gains`` (comments kept) to ``target``, atomically."""
    import tomlkit

    doc = tomlkit.parse(Path(source).read_text(encoding="utf-8"))
    tab = tomlkit.table()
    for k in ("kp", "kv", "ki"):
        tab[k] = [float(f"{x:.6g}") for x in getattr(gains, k)]
    doc["pid"] = tab
    write_text(target, tomlkit.dumps(doc))
