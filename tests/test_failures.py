"""Failure accounting: statuses are data, the fallback is applied, the run always finishes."""
import warnings

import numpy as np
import pytest

from mpcbench.backends.base import map_status
from mpcbench.catalog import get_preset, get_problem
from mpcbench.controllers import make_controller
from mpcbench.ocp import builds
from mpcbench.simulate import simulate, summarize


def _impossible_start(pb):
    """Surging at 2x the velocity limit: no thrust brings x_1 inside the bound in one step."""
    x0 = list(pb.initial_state)
    x0[4] = 2 * pb.velocity_limits[0]
    return pb.replace(initial_state=tuple(x0), duration=0.3)


@pytest.mark.parametrize("preset", ["rti-osqp", "rti-clarabel", "sqp-osqp", "ipopt"])
def test_infeasible_step_is_recorded_and_falls_back(preset):
    pb = _impossible_start(get_problem("lemniscate"))
    ctl = make_controller(pb, "nominal-mpc", get_preset(preset))
    log = simulate(pb, ctl)
    res = summarize(pb, ctl, log, 0)
    assert res["steps"] == 6 and np.all(np.isfinite(log.X))
    bad = {s: n for s, n in res["statuses"].items() if s not in ("optimal", "inaccurate")}
    assert bad, res["statuses"]                                   # the first step cannot be solved
    assert set(bad) <= {"infeasible", "numerical_error", "max_iter"}
    assert res["failures"] == sum(bad.values()) == res["fallbacks"]
    assert log.records[0]["fallback"] and np.all(log.U[0] == 0)   # first step: zero thrust


def test_solver_exception_never_ends_a_run(monkeypatch):
    pb = get_problem("lemniscate").replace(duration=0.5)
    ctl = make_controller(pb, "nominal-mpc", get_preset("sqp-osqp"))
    real = ctl.backend.solve
    calls = {"n": 0}

    def flaky(p, guess):
        calls["n"] += 1
        if calls["n"] in (3, 4):
            raise RuntimeError("solver blew up")
        return real(p, guess)

    monkeypatch.setattr(ctl.backend, "solve", flaky)
    log = simulate(pb, ctl)
    res = summarize(pb, ctl, log, 0)
    assert res["statuses"]["exception"] == 2 and res["fallbacks"] == 2 and res["steps"] == 10
    # fallback = the shifted previous plan: step 2 applies plan 1's second input
    assert [r["fallback"] for r in log.records[:5]] == [False, False, True, True, False]
    assert "solver blew up" in log.records[2]["native_status"]


def test_unknown_native_status_maps_to_numerical_error_with_warning():
    with pytest.warns(UserWarning, match="unknown native status"):
        assert map_status({"ok": "optimal"}, "weird", "test") == "numerical_error"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert map_status({"ok": "optimal"}, "ok", "test") == "optimal"


@pytest.mark.parametrize("preset", ["sqp-osqp", "rti-proxqp", "cvxpy-clarabel"])
def test_ocp_built_once_across_online_support_changes(preset):
    pb = get_problem("lemniscate").replace(duration=0.5)
    before = builds["ocp"]
    ctl = make_controller(pb, "online-gp-mpc", get_preset(preset))
    log = simulate(pb, ctl)
    assert builds["ocp"] == before + 1
    assert ctl.window.count == 5 and summarize(pb, ctl, log, 0)["failures"] == 0
