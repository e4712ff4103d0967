"""Run one configuration (problem x controller x solver preset x support size) to a result record."""
from __future__ import annotations

import time

from mpcbench.spec.catalog import get_preset
from mpcbench.control.controllers import make_controller
from mpcbench.util.machine import machine_info, versions
from mpcbench.spec.problem import Problem
from mpcbench.control.simulate import simulate, summarize


def run_config(problem: Problem, controller: str, solver: str | None = "ipopt", support_size: int | None = None,
               solvers_dir=None, progress=None):
    """Closed-loop run; returns (result dict of spec section 12, RunLog, controller)."""
    t0 = time.perf_counter()
    preset = None
    if controller != "pid":
        preset = get_preset(solver or "ipopt", solvers_dir)
    ctl = make_controller(problem, controller, preset, support_size)
    setup_s = time.perf_counter() - t0
    log = simulate(problem, ctl, progress=progress)
    result = summarize(problem, ctl, log, setup_s)
    extra = {}
    if preset is not None:
        extra.update(ctl.backend.versions())
    result["versions"] = versions(extra)
    result["machine"] = machine_info()
    return result, log, ctl
