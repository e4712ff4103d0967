"""Failure accounting: statuses are data, the fallback is applied, the run always finishes."""

import warnings

import numpy as np
import pytest

from mpcbench.backends.base import map_status
from mpcbench.backends.presets import get_preset
from mpcbench.spec.catalog import get_problem
from mpcbench.control.controllers import make_controller
from mpcbench.ocp.nlp import OCP
from mpcbench.control.simulate import simulate, summarize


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
    assert bad, res["statuses"]  # the first step cannot be solved
    assert set(bad) <= {"infeasible", "numerical_error", "max_iter"}
    assert res["failures"] == sum(bad.values()) == res["fallbacks"]
    assert log.records[0]["fallback"] and np.all(log.U[0] == 0)  # first step: zero thrust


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
def test_ocp_built_once_across_online_support_changes(preset, monkeypatch):
    pb = get_problem("lemniscate").replace(duration=0.5)
    builds = []
    original = OCP.__init__

    def counting_init(self, *args, **kwargs):  # every OCP construction, wherever OCP was imported
        builds.append(args)
        original(self, *args, **kwargs)

    monkeypatch.setattr(OCP, "__init__", counting_init)
    ctl = make_controller(pb, "online-gp-mpc", get_preset(preset))
    log = simulate(pb, ctl)
    assert len(builds) == 1
    assert ctl.window.count == 5 and summarize(pb, ctl, log, 0)["failures"] == 0


def test_shifted_duals_point_the_right_way():
    """The shifted multiplier guess of the initial-state block matches the next solve's sign."""
    pb = get_problem("lemniscate")
    ctl = make_controller(pb, "nominal-mpc", get_preset("ipopt"))
    log = simulate(pb.replace(duration=0.5), ctl)
    ocp, prev = ctl.ocp, ctl.prev
    x = log.X[-1]
    t = 0.5
    p = ocp.pack(x, ocp.reference_window(t, x[ocp.vehicle.yaw_idx]))
    guess = ocp.shift(prev, x)
    sol = ctl.backend.solve(p, guess)
    new0, guess0 = sol.iterate.lam_g[: ocp.nx], guess.lam_g[: ocp.nx]
    assert np.linalg.norm(new0 - guess0) < np.linalg.norm(new0 + guess0)


def test_ipopt_cold_start_ignores_the_guess():
    from mpcbench.backends import make_backend
    from mpcbench.ocp.nlp import OCP, Iterate

    pb = get_problem("lemniscate")
    ocp = OCP(pb, "nominal")
    be = make_backend(ocp, get_preset("ipopt-plain-cold"))
    x0 = np.asarray(pb.initial_state)
    p = ocp.pack(x0, ocp.reference_window(1.0, 0.0))
    a = be.solve(p, Iterate(ocp.initial_guess(x0)))
    b = be.solve(p, Iterate(np.clip(ocp.initial_guess(x0) + 0.3, ocp.lbz, ocp.ubz)))
    assert a.iterations == b.iterations and np.array_equal(a.U, b.U)


def test_noisy_state_is_measured_once_for_controller_and_estimator():
    pb = get_problem("lemniscate").replace(duration=0.5, noise_std=(0.01,) * 8, noise_seed=1)
    ctl = make_controller(pb, "online-gp-mpc", get_preset("rti-osqp"))
    seen = []
    real = ctl.step
    ctl.step = lambda k, t, y: (seen.append(np.array(y)), real(k, t, y))[1]
    log = simulate(pb, ctl)
    Xw, Yw = ctl.window.arrays()
    seen = np.array(seen)
    np.testing.assert_array_equal(Xw[:, :4], seen[5:10, 4:])  # estimator's x_k = controller's measurement
    # eq. 32 with the controller's own next measurement as x_{k+1} (only the last sample has no next step)
    for j, k in enumerate(range(5, 9)):
        nu_hat = np.asarray(ctl._nominal_step(seen[k], log.U[k])).ravel()[4:]
        np.testing.assert_allclose(Yw[j], (seen[k + 1, 4:] - nu_hat) / pb.dt, rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(seen - log.X[:-1])) > 0  # and it is noisy
