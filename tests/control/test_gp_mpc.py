"""GP inside the MPC: residual data, the CasADi model, offline/online controllers, the estimator."""

import numpy as np
import pytest

from mpcbench.model import gp, gp_support
from mpcbench.backends.presets import get_preset
from mpcbench.spec.catalog import get_problem
from mpcbench.control.controllers import make_controller
from mpcbench.ocp.nlp import OCP
from mpcbench.spec.problem import parse_problem
from mpcbench.model.residual import fit_residual_model, residual_targets
from mpcbench.control.simulate import simulate, summarize
from mpcbench.model.vehicle import AUV_PARAMS, make_vehicle


def test_residual_targets_zero_when_plant_is_nominal():
    veh = make_vehicle("auv")
    X = np.random.default_rng(0).uniform(-1, 1, (50, 10)) * np.r_[2.5, 1.5, 1, 1.5, [60] * 6]
    np.testing.assert_allclose(residual_targets(veh, X, plant=veh.nudot_nominal), 0, atol=1e-12)


def test_residual_target_hand_computed():
    veh = make_vehicle("auv")
    p = AUV_PARAMS
    u, v, w, r = 1.0, 0.5, -0.2, 0.3
    F = np.array([10, 5, -3, 2, 4, 1.0])
    Tu, Tv, Tw, Tr = veh.allocation_matrix() @ F
    true_udot = (p.m22 * v * r - p.Xu * u - p.Xuu * abs(u) * u + Tu) / p.m11
    nom_udot = Tu / p.m + v * r
    true_rdot = ((p.m11 - p.m22) * u * v - p.Nr * r - p.Nrr * abs(r) * r + Tr) / p.m44
    Y = residual_targets(veh, np.r_[u, v, w, r, F][None, :])[0]
    assert Y[0] == pytest.approx(true_udot - nom_udot, rel=1e-12)
    assert Y[3] == pytest.approx(true_rdot - Tr / p.Iz, rel=1e-12)


def test_gp_model_in_ocp_equals_nominal_plus_numpy_mean():
    pb = get_problem("lemniscate")
    rm = fit_residual_model(pb)
    Xs, Ys, _ = rm.support(20, "greedy_dmin")
    alpha = gp.fit_alpha(Xs, Ys, rm.hyper)
    ocp = OCP(pb, "gp", 20)
    pm = np.concatenate([np.ravel(a) for a in gp.casadi_params(Xs, alpha, rm.hyper)])
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = rng.normal(size=8) * 0.5
        u = rng.uniform(-60, 60, 6)
        got = np.asarray(ocp.f(x, u, pm)).ravel()
        nom = np.asarray(pb.vehicle.f_nominal(x, u)).ravel()
        mu = gp.predict_mean(np.r_[x[4:], u][None, :], Xs, alpha, rm.hyper)[0]
        np.testing.assert_allclose(got, nom + np.r_[0, 0, 0, 0, mu], rtol=1e-8, atol=1e-10)


def test_gp_learns_the_residual_on_held_out_points():
    pb = get_problem("lemniscate")
    rm = fit_residual_model(pb)
    Xt = gp_support.lhs_box(-np.r_[pb.velocity_limits, [60] * 6], np.r_[pb.velocity_limits, [60] * 6], 300, seed=99)
    Yt = residual_targets(pb.vehicle, Xt)
    pred = gp.predict_mean(Xt, rm.X, gp.fit_alpha(rm.X, rm.Y, rm.hyper), rm.hyper)
    # explained variance per output, on points the GP never saw
    r2 = 1 - np.mean((pred - Yt) ** 2, axis=0) / np.var(Yt, axis=0)
    assert np.all(r2 > 0.8), r2


def test_online_support_size_and_window():
    pb = get_problem("lemniscate").replace(duration=0.5)
    ctl = make_controller(pb, "online-gp-mpc", get_preset("ipopt"), support_size=20)
    assert ctl.support_size == 20 and ctl.Xoff.shape[0] == 15 and ctl.window.size == 5
    log = simulate(pb, ctl)
    res = summarize(pb, ctl, log, 0)
    assert res["support_size"] == 20 and res["gp_refit_ms"] is not None and res["failures"] == 0
    # the window holds the 5 newest closed-loop samples, oldest first, with GP input (nu_k, tau_k)
    Xw, _ = ctl.window.arrays()
    np.testing.assert_allclose(Xw[:, :4], log.X[5:10, 4:], atol=0)
    np.testing.assert_allclose(Xw[:, 4:], log.U[5:10], atol=0)


NOMINAL_PLANT = """
id = "nominal-plant"
duration = 1.0
[vehicle_params]   # true plant made equal to the nominal model: rigid-body masses, no damping
m11 = 7.3
m22 = 7.3
m33 = 7.3
m44 = 0.15
Xu = 0
Yv = 0
Zw = 0
Nr = 0
Xuu = 1e-300
Yvv = 1e-300
Zww = 1e-300
Nrr = 1e-300
[reference]
kind = "lemniscate"
"""


def _estimator_samples(extra=""):
    import tomllib

    pb = parse_problem(tomllib.loads(NOMINAL_PLANT + extra), "<test>")
    ctl = make_controller(pb, "online-gp-mpc", get_preset("ipopt"))
    simulate(pb, ctl)
    return ctl.window.arrays()


def test_estimator_sees_no_residual_when_plant_is_nominal():
    _, Y = _estimator_samples()
    np.testing.assert_allclose(Y, 0, atol=1e-6)


def test_estimator_measures_a_body_frame_force():
    _, Y = _estimator_samples('[disturbance]\nkind = "constant"\nframe = "body"\nvalue = [14.6, -7.3, 3.65]\n')
    np.testing.assert_allclose(Y, np.tile([2.0, -1.0, 0.5, 0.0], (5, 1)), atol=1e-3)


def test_offline_gp_mpc_beats_nominal_on_lemniscate():
    pb = get_problem("lemniscate")
    res = {}
    for c in ("nominal-mpc", "offline-gp-mpc"):
        ctl = make_controller(pb, c, get_preset("ipopt"))
        res[c] = summarize(pb, ctl, simulate(pb, ctl), 0)
    assert res["offline-gp-mpc"]["failures"] == 0
    assert res["offline-gp-mpc"]["metrics"]["pos_rmse"] < 0.6 * res["nominal-mpc"]["metrics"]["pos_rmse"]


def test_online_gp_mpc_uses_the_cholesky_update_and_records_it():
    """Default online GP-MPC: alpha by Cholesky update (recorded in the settings with its refactorisation
    count); online_refit="full" keeps the refit reachable and the closed loops agree."""
    pb = get_problem("lemniscate").replace(duration=0.5)
    inc = make_controller(pb, "online-gp-mpc", get_preset("ipopt"))
    full = make_controller(pb, "online-gp-mpc", get_preset("ipopt"), online_refit="full")
    assert inc.posterior is not None and full.posterior is None
    log_i, log_f = simulate(pb, inc), simulate(pb, full)
    gi, gf = summarize(pb, inc, log_i, 0)["settings"]["controller"]["gp"], full.settings()["gp"]
    assert gi["online_refit"] == "cholesky-update" and gf["online_refit"] == "full"
    assert gi["pushes"] == pb.steps and gi["refactorizations"] == 0, gi
    assert "refactorizations" not in gf
    # the same samples give the same support set; alpha within the conditioning of K (cond up to ~1e9 here)
    Xs_f, al_f = gp_support.online_support(inc.Xoff, inc.Yoff, inc.window, inc.residual.hyper)
    np.testing.assert_array_equal(inc.posterior.Xs, Xs_f)
    np.testing.assert_allclose(inc.posterior.alpha, al_f, rtol=0, atol=1e-6 * np.max(np.abs(al_f)))
    np.testing.assert_allclose(log_i.X, log_f.X, rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match="online_refit"):
        make_controller(pb, "online-gp-mpc", get_preset("ipopt"), online_refit="qr")
