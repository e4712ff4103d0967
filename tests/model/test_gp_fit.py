"""The GP fit is one model on every machine: invariant to the order of the samples, to a 1e-12
relative perturbation of the targets and to the Cholesky routine (numpy vs scipy); its tie rule,
its warnings, the disk cache, and the model record a run keeps."""

import json

import numpy as np
import pytest

from mpcbench.model import gp, gp_cache, gp_record, residual
from mpcbench.model.gp_support import lhs_box

REL = 1e-3  # hyperparameters: relative agreement
RMSE_REL = 0.01  # closed-loop position RMSE: relative agreement


@pytest.fixture(scope="module")
def samples(lemniscate):
    lo, hi = residual.sampling_box(lemniscate)
    X = lhs_box(lo, hi, lemniscate.gp.n_samples, seed=lemniscate.gp.seed)
    return X, residual.residual_targets(lemniscate.vehicle, X)


@pytest.fixture(scope="module")
def base_model(samples, lemniscate):
    return residual.model_from_samples(*samples, lemniscate.gp.restarts)


@pytest.fixture(scope="module")
def other_models(samples, lemniscate):
    """The same samples permuted, with targets perturbed by 1e-12 relative, and fitted with scipy's
    Cholesky: each fitted without the disk cache."""
    X, Y = samples
    n = lemniscate.gp.restarts
    mp = pytest.MonkeyPatch()
    mp.setenv(gp_cache.ENV_GP_CACHE, "off")
    try:
        perm = np.random.default_rng(1).permutation(len(X))
        eps = 1e-12 * np.random.default_rng(2).choice([-1.0, 1.0], size=Y.shape)
        out = {
            "permuted": residual.model_from_samples(X[perm], Y[perm], n),
            "perturbed": residual.model_from_samples(X, Y * (1.0 + eps), n),
        }
        mp.setattr(gp, "CHOLESKY", "scipy")
        out["scipy-cholesky"] = residual.model_from_samples(X, Y, n)
    finally:
        mp.undo()
    return out


def _hyper_vec(h):
    return np.concatenate([np.ravel(h.lengthscales), h.sf2, h.sn2])


def _assert_hyper_close(h1, h2, rel=REL):
    a, b = _hyper_vec(h1), _hyper_vec(h2)
    worst = float(np.max(np.abs(a - b) / np.abs(b)))
    assert worst < rel, f"hyperparameters differ by {worst:.3g} relative"
    return worst


def test_permutation_gives_the_same_model_bit_for_bit(base_model, other_models):
    rm = other_models["permuted"]
    assert rm.cache == "off" and base_model.cache in ("miss", "hit")
    assert np.array_equal(rm.X, base_model.X) and np.array_equal(rm.Y, base_model.Y)
    assert np.array_equal(_hyper_vec(rm.hyper), _hyper_vec(base_model.hyper))
    for M in (15, 20):  # the support-set selection walks the (canonically ordered) rows
        a, b = rm.support(M, "greedy_dmin"), base_model.support(M, "greedy_dmin")
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_target_perturbation_1e12_does_not_move_the_fit(base_model, other_models):
    rm = other_models["perturbed"]
    assert rm.data_sha256 != base_model.data_sha256  # really other data
    _assert_hyper_close(rm.hyper, base_model.hyper)


def test_scipy_cholesky_gives_the_same_fit(base_model, other_models, monkeypatch):
    _assert_hyper_close(other_models["scipy-cholesky"].hyper, base_model.hyper)
    monkeypatch.setattr(gp, "CHOLESKY", "bogus")
    with pytest.raises(ValueError, match="CHOLESKY"):
        gp.cholesky_jitter(np.eye(2))


def test_closed_loop_rmse_is_invariant(base_model, other_models, lemniscate, monkeypatch):
    """Offline GP-MPC on lemniscate (3 s, M = 20, rti-daqp): the position RMSE is the same within 1 %
    with the model fitted from permuted samples, from 1e-12-perturbed targets, and with scipy's
    Cholesky (in the fit and in alpha)."""
    from mpcbench.control import controllers
    from mpcbench.control.simulate import simulate, summarize
    from mpcbench.backends.presets import get_preset

    pb = lemniscate.replace(duration=3.0)
    preset = get_preset("rti-daqp")

    def rmse(rm):
        monkeypatch.setattr(controllers, "fit_residual_model", lambda problem: rm)
        ctl = controllers.make_controller(pb, "offline-gp-mpc", preset, 20)
        res = summarize(pb, ctl, simulate(pb, ctl), 0.0)
        assert res["failures"] == 0 and res["gp_model"]["sha256"] == ctl.gp_info["model_sha256"]
        return res["metrics"]["pos_rmse"]

    ref = rmse(base_model)
    got = {k: rmse(v) for k, v in other_models.items() if k != "scipy-cholesky"}
    monkeypatch.setattr(gp, "CHOLESKY", "scipy")
    got["scipy-cholesky"] = rmse(other_models["scipy-cholesky"])
    assert got["permuted"] == ref  # the same model bit for bit
    for k, v in got.items():
        assert abs(v / ref - 1.0) < RMSE_REL, f"{k}: RMSE {v:.6g} vs {ref:.6g}"


def test_tie_rule_prefers_larger_noise_then_smoother():
    lo, hi = np.full(4, -10.0), np.full(4, 10.0)
    # theta = [log l0, log l1, log sf2, log sn2]
    th = [
        np.array([0.0, 0.0, 0.0, -5.0]),
        np.array([1.0, 1.0, 0.0, -4.0]),
        np.array([2.0, 2.0, 0.0, -4.0]),
        np.array([3.0, 3.0, 0.0, -1.0]),
    ]
    lml = [10.0, 10.0 - 5e-4, 10.0 - 2e-4, 5.0]  # start 3 is far worse: not tied
    k, distinct, spread, n_tied = gp._choose(th, lml, lo, hi)
    assert (k, distinct, n_tied) == (2, True, 3)  # largest sn2 (1 and 2), then smoother (2)
    assert spread == pytest.approx(2.0)
    # the same optimum reached twice: no warning, the better LML
    k, distinct, _, _ = gp._choose([th[0], th[0] + 1e-6], [10.0, 10.0 + 1e-9], lo, hi)
    assert k == 1 and not distinct
    # a parameter at the same bound in both is no difference
    a, b = np.array([10.0, 0.0, 0.0, -5.0]), np.array([10.0, 0.0, 0.0, -5.0])
    b[0] = 10.0 - 1e-4
    assert not gp._choose([a, b], [1.0, 1.0], lo, hi)[1]


def test_warnings_for_sf2_and_non_unique_optimum():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1.0, 1.0, size=(30, 2))
    y = 3.0 * X[:, 0] ** 2 + X[:, 1]  # a polynomial: sf2 runs to its upper bound
    hyper, rep = gp.fit_hyperparameters(X, y, restarts=8)
    assert "sf2=upper" in rep.at_bound[0]
    assert "output 0: sf2 at its upper bound" in rep.warnings
    assert hyper.sf2[0] == pytest.approx(1e2 * np.mean(y**2), rel=2e-3)


def test_disk_cache_hit_is_the_fit(samples, tmp_path, monkeypatch):
    X, Y = samples
    X, Y = X[:40], Y[:40, :2]
    order = gp.canonical_order(X, Y)
    X, Y = X[order], Y[order]
    monkeypatch.setenv(gp_cache.ENV_GP_CACHE, str(tmp_path / "fits"))
    h1, r1, c1 = gp_cache.cached_fit(X, Y, 2)
    files = list((tmp_path / "fits").glob("*.json"))
    assert c1 == "miss" and len(files) == 1
    calls = []
    monkeypatch.setattr(gp, "fit_hyperparameters", lambda *a, **k: calls.append(1))
    h2, r2, c2 = gp_cache.cached_fit(X, Y, 2)
    assert c2 == "hit" and not calls
    assert np.array_equal(_hyper_vec(h1), _hyper_vec(h2)) and np.array_equal(r1.restart_lml, r2.restart_lml)
    assert r1.warnings == r2.warnings and r1.at_bound == r2.at_bound and r1.chosen == r2.chosen
    monkeypatch.undo()
    monkeypatch.setenv(gp_cache.ENV_GP_CACHE, str(tmp_path / "fits"))
    # other settings, other data: other keys
    assert gp_cache.fit_key(X, Y, 3) != gp_cache.fit_key(X, Y, 2)
    Y2 = Y.copy()
    Y2[0, 0] = np.nextafter(Y2[0, 0], np.inf)
    assert gp_cache.fit_key(X, Y2, 2) != gp_cache.fit_key(X, Y, 2)
    # a damaged entry is refitted and rewritten
    files[0].write_text("{not json", encoding="utf-8")
    h3, _, c3 = gp_cache.cached_fit(X, Y, 2)
    assert c3 == "miss" and np.array_equal(_hyper_vec(h3), _hyper_vec(h1))
    assert json.loads(files[0].read_text())["key"] == files[0].stem
    # default location: beside the compile cache
    monkeypatch.delenv(gp_cache.ENV_GP_CACHE)
    monkeypatch.setenv("MPCBENCH_COMPILE_CACHE", str(tmp_path / "cc" / "compiled"))
    assert gp_cache.cache_dir() == tmp_path / "cc" / "gp-fits"
    monkeypatch.setenv(gp_cache.ENV_GP_CACHE, "off")
    assert gp_cache.cache_dir() is None and gp_cache.cached_fit(X, Y, 0)[2] == "off"


def test_model_record_names_and_checksum(base_model, lemniscate):
    from mpcbench.control.controllers import gp_output_names

    Xs, Ys, info = base_model.support(20, "greedy_dmin")
    alpha = gp.fit_alpha(Xs, Ys, base_model.hyper)
    rec = gp_record.model_record(
        base_model,
        Xs,
        Ys,
        alpha,
        input_names=lemniscate.vehicle.gp_input_names,
        output_names=gp_output_names(lemniscate.vehicle),
        selection=info,
        seed=0,
    )
    assert rec["output_names"] == ["du/dt", "dv/dt", "dw/dt", "dr/dt"]
    o = rec["outputs"][3]
    assert list(o["lengthscales"]) == list(lemniscate.vehicle.gp_input_names)
    assert o["sf2"] == base_model.hyper.sf2[3] and o["sn2"] == base_model.hyper.sn2[3]
    assert len(o["restart_lml"]) == lemniscate.gp.restarts + 1 and max(o["restart_lml"]) == pytest.approx(o["lml"])
    assert np.array_equal(np.array(rec["alpha"]), alpha) and np.array_equal(np.array(rec["support"]["X"]), Xs)
    assert rec["sha256"] == gp_record.model_checksum(base_model.hyper, Xs, Ys, alpha)
    a2 = alpha.copy()
    a2[0, 0] = np.nextafter(a2[0, 0], np.inf)  # one ulp of alpha is another model
    assert gp_record.model_checksum(base_model.hyper, Xs, Ys, a2) != rec["sha256"]
    s = gp_record.summary(rec)
    assert s["gp_model_sha256"] == rec["sha256"] and json.loads(s["gp_hyper"])["sf2"] == list(base_model.hyper.sf2)
    # round trip through JSON keeps every number
    back = json.loads(json.dumps(rec))
    assert back == rec
