"""The SQP backend's KKT-residual stop and the RTI preparation/feedback split.

Independent references: IPOPT's converged solution (its KKT residuals must vanish), a central
finite difference of the Lagrangian built from the OCP's own SX cost and constraints (not the
linearisation the residuals use), hand-made bound cases, and for the RTI split a QP built
directly from `OCP.linearization` at the prepared point with the measured x0 in ``p``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mpcbench.backends import make_backend
from mpcbench.backends.presets import get_preset, load_preset
from mpcbench.backends.qp import make_adapter
from mpcbench.control.controllers import make_controller
from mpcbench.control.simulate import simulate, summarize
from mpcbench.errors import ProblemError
from mpcbench.ocp.nlp import OCP, Iterate
from mpcbench.spec.catalog import get_problem


@pytest.fixture(scope="module")
def nominal():
    pb = get_problem("lemniscate")
    return pb, OCP(pb, "nominal")


def _step_data(pb, ocp, t=0.5):
    """``p`` and a warm start at a state off the reference (velocity bounds not all inactive)."""
    x0 = np.asarray(pb.initial_state, float).copy()
    x0[ocp.vehicle.vel_idx] += 0.3 * np.asarray(pb.velocity_limits)
    return ocp.pack(x0, ocp.reference_window(t, x0[ocp.vehicle.yaw_idx])), Iterate(ocp.initial_guess(x0))


def test_kkt_residuals_vanish_at_the_ipopt_solution(nominal):
    pb, ocp = nominal
    p, guess = _step_data(pb, ocp)
    sol = make_backend(ocp, get_preset("ipopt")).solve(p, guess)
    assert sol.status == "optimal"
    be = make_backend(ocp, get_preset("sqp-daqp-kkt"))
    z = np.clip(sol.iterate.z, ocp.lbz, ocp.ubz)
    grad, g, Jv = (np.array(a, copy=True) for a in be._linearize(z, p))
    stat, eq, ineq, comp = be.residuals(z, grad, g, Jv, sol.iterate.lam_g, sol.iterate.lam_z[ocp.bounded])
    assert stat <= 1e-6 and eq <= 1e-8 and ineq == 0.0 and comp <= 1e-6, (stat, eq, ineq, comp)
    # the same point with the multipliers dropped is far from stationary: the test can fail
    stat0 = be.residuals(z, grad, g, Jv, np.zeros(ocp.ng), np.zeros(len(ocp.bounded)))[0]
    assert stat0 > 1e-3


def test_stationarity_residual_matches_a_finite_difference_of_the_lagrangian(nominal):
    pb, ocp = nominal
    p, guess = _step_data(pb, ocp)
    rng = np.random.default_rng(3)
    z = np.clip(guess.z + 0.2 * rng.standard_normal(ocp.nz), ocp.lbz, ocp.ubz)
    lam_g, lam_b = rng.standard_normal(ocp.ng), rng.standard_normal(len(ocp.bounded))
    be = make_backend(ocp, get_preset("sqp-daqp-kkt"))
    grad, g, Jv = be._linearize(z, p)
    r = be.lagrangian_gradient(grad, Jv, lam_g, lam_b).copy()

    def lagrangian(zz):
        return (
            float(ocp.cost(zz, p))
            + float(lam_g @ np.asarray(ocp.constraints(zz, p)).ravel())
            + float(lam_b @ zz[ocp.bounded])
        )

    h = 1e-6
    fd = np.array([(lagrangian(z + h * e) - lagrangian(z - h * e)) / (2 * h) for e in np.eye(ocp.nz)])
    np.testing.assert_allclose(r, fd, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(fd).max()))
    stat = be.residuals(z, grad, g, Jv, lam_g, lam_b)[0]
    assert stat == pytest.approx(np.abs(fd).max(), rel=1e-6)


def test_inequality_and_complementarity_residuals_by_hand(nominal):
    pb, ocp = nominal
    p, guess = _step_data(pb, ocp)
    be = make_backend(ocp, get_preset("sqp-daqp-kkt"))
    b = ocp.bounded
    z = np.clip(guess.z, ocp.lbz, ocp.ubz)
    z[b] = 0.0
    i_up, i_lo, i_out = 0, 1, 2  # positions within the bounded entries (bounds -1 <= z <= 1 scaled)
    z[b[i_up]], z[b[i_lo]], z[b[i_out]] = 0.7, -0.4, 1.1
    lam_b = np.zeros(len(b))
    lam_b[i_up], lam_b[i_lo] = 2.0, -0.5  # > 0: upper bound (margin 0.3), < 0: lower bound (margin 0.6)
    grad, g, Jv = be._linearize(z, p)
    _, _, ineq, comp = be.residuals(z, grad, g, Jv, np.zeros(ocp.ng), lam_b)
    assert ineq == pytest.approx(0.1) and comp == pytest.approx(0.6)
    lam_b[i_lo] = -2.0  # lower bound, margin 0.6: 1.2 now the largest
    assert be.residuals(z, grad, g, Jv, np.zeros(ocp.ng), lam_b)[3] == pytest.approx(1.2)


def test_kkt_stop_closed_loop_records_its_residuals_and_agrees_with_the_step_stop():
    pb = get_problem("lemniscate").replace(duration=1.0)
    runs = {}
    for name in ("sqp-daqp", "sqp-daqp-kkt"):
        ctl = make_controller(pb, "nominal-mpc", get_preset(name))
        log = simulate(pb, ctl)
        runs[name] = (ctl, log)
    ctl, log = runs["sqp-daqp-kkt"]
    opts = ctl.backend.opts
    assert opts["stop"] == "kkt"
    for r in log.records:
        assert r["status"] in ("optimal", "inaccurate"), r
        res = [r[f"kkt_{k}"] for k in ("stat", "eq", "ineq", "comp")]
        if r["status"] == "optimal":
            assert res[0] <= opts["tol_stat"] and res[1] <= opts["tol_eq"], r
            assert res[2] <= opts["tol_ineq"] and res[3] <= opts["tol_comp"], r
        else:
            assert max(res) <= opts["acceptable_tol"], r
    summary = summarize(pb, ctl, log, 0.0)
    assert set(summary["kkt_residuals"]) == {"stat", "eq", "ineq", "comp"}
    assert summary["kkt_residuals"]["stat"]["steps"] == len(log.records)
    assert "kkt_residuals" not in summarize(pb, runs["sqp-daqp"][0], runs["sqp-daqp"][1], 0.0)
    np.testing.assert_allclose(log.U, runs["sqp-daqp"][1].U, atol=1e-4 * pb.thrust_limit)


def test_stop_option_is_validated_at_load(tmp_path):
    base = 'name = "{n}"\nbackend = "sqp"\n[options]\nmode = "{m}"\nqp_solver = "daqp"\nstop = "{s}"\n'
    bad = tmp_path / "bad-stop.toml"
    bad.write_text(base.format(n="bad-stop", m="sqp", s="residual"))
    with pytest.raises(ProblemError) as exc:
        load_preset(bad)
    msg = str(exc.value)
    assert str(bad) in msg and "options.stop" in msg and "one of 'step', 'kkt'" in msg and "residual" in msg
    rti = tmp_path / "rti-kkt.toml"
    rti.write_text(base.format(n="rti-kkt", m="rti", s="kkt"))
    with pytest.raises(ProblemError) as exc:
        load_preset(rti)
    assert "options.stop" in str(exc.value) and "mode = 'rti'" in str(exc.value)
    neg = tmp_path / "neg-tol.toml"
    neg.write_text(base.format(n="neg-tol", m="sqp", s="kkt") + "tol_comp = -1.0\n")
    with pytest.raises(ProblemError) as exc:
        load_preset(neg)
    assert "options.tol_comp" in str(exc.value) and "a number > 0" in str(exc.value)


# ---- RTI: preparation at the prediction, the measurement embedded in the feedback -----------------


@pytest.mark.parametrize("preset", ["rti-osqp", "rti-daqp"])
def test_rti_feedback_embeds_the_measured_x0_exactly(nominal, preset):
    """Step k's solution predicts x_1; the next guess continues it but the measured state differs. The RTI
    step must equal the QP linearised at the guess with x_0 = the prediction and the measured x0 in its
    initial-state row, built here from `OCP.linearization` (the interpreted whole-horizon SX)."""
    pb, ocp = nominal
    p, guess = _step_data(pb, ocp)
    be = make_backend(ocp, get_preset(preset))
    first = be.solve(p, guess)
    assert first.usable and first.info["prepared_at"] == "guess"
    x_pred = first.X[1]
    x_meas = (
        x_pred + np.array([0.05, -0.03, 0.0, 0.02] + [0.01] * (ocp.nx - 4)) * np.r_[np.ones(4), np.ones(ocp.nx - 4)]
    )
    p2 = ocp.pack(x_meas, ocp.reference_window(pb.dt, x_meas[ocp.vehicle.yaw_idx]))
    guess2 = ocp.shift(first.iterate, x_meas)
    sol = be.solve(p2, guess2)
    assert sol.usable and sol.info["prepared_at"] == "prediction"
    # the reference: linearise at the prepared point, measured x0 in p, one QP by a fresh adapter
    z = np.clip(guess2.z, ocp.lbz, ocp.ubz)
    z[: ocp.nx] = first.iterate.z[ocp.nx : 2 * ocp.nx]
    grad, g, Jg = ocp.linearization(z, p2)
    grad, g, Jv = np.asarray(grad).ravel(), np.asarray(g).ravel(), np.asarray(Jg.nonzeros(), float)
    assert np.abs(g[: ocp.nx]).max() > 1e-3  # the measurement is not the prediction: the row matters
    qp_name = preset.split("-")[1]
    ad = make_adapter(
        qp_name,
        "native",
        ocp.H,
        ocp.Jg_rows,
        ocp.Jg_cols,
        ocp.ng,
        ocp.bounded,
        dict(get_preset(preset).native),
        structure=(ocp.N, ocp.nx, ocp.nu),
    )
    zb = z[ocp.bounded]
    res = ad.solve(grad, Jv, -g, ocp.lbz[ocp.bounded] - zb, ocp.ubz[ocp.bounded] - zb)
    z_ref = np.clip(z + res.x, ocp.lbz, ocp.ubz)
    tol = 1e-10 if qp_name == "daqp" else 1e-5  # daqp solves exactly; OSQP to its own tolerance
    np.testing.assert_allclose(sol.iterate.z, z_ref, atol=tol)
    np.testing.assert_allclose(sol.X[0], x_meas, atol=1e-12)  # x_0 of the result is the measurement
    assert sol.times["prepare"] > 0 and sol.times["feedback"] > 0


def test_rti_closed_loop_prepares_at_the_prediction():
    pb = get_problem("lemniscate").replace(duration=1.0)
    ctl = make_controller(pb, "nominal-mpc", get_preset("rti-daqp"))
    prepared = []
    solve = ctl.backend.solve

    def spy(p, guess):
        sol = solve(p, guess)
        prepared.append(sol.info.get("prepared_at"))
        return sol

    ctl.backend.solve = spy
    log = simulate(pb, ctl)
    assert all(r["status"] in ("optimal", "inaccurate") for r in log.records)
    assert prepared[0] == "guess" and set(prepared[1:]) == {"prediction"}, prepared
    split = [(r["t_prepare"], r["t_feedback"]) for r in log.records]
    assert all(a > 0 and b > 0 for a, b in split)


def test_kkt_preset_is_shipped_and_differs_from_sqp_daqp_only_in_its_stop():
    a, b = get_preset("sqp-daqp"), get_preset("sqp-daqp-kkt")
    diff = {k for k in set(a.options) | set(b.options) if a.options.get(k) != b.options.get(k)}
    assert diff == {"stop", "tol_stat", "tol_eq", "tol_ineq", "tol_comp"}
    assert dict(a.native) == dict(b.native) and dataclasses.replace(b, name=a.name).backend == a.backend


def test_compiled_residuals_equal_the_numpy_form(tmp_path, monkeypatch, nominal):
    """With the compiled path on, the residuals come from one generated C function: same values as numpy."""
    monkeypatch.delenv("MPCBENCH_COMPILE", raising=False)
    monkeypatch.setenv("MPCBENCH_COMPILE_CACHE", str(tmp_path / "cache"))
    pb, ocp = nominal
    p, guess = _step_data(pb, ocp)
    preset = get_preset("sqp-daqp-kkt")
    be = make_backend(ocp, dataclasses.replace(preset, options={**preset.options, "compiled": True}))
    if be._kkt_buf is None:
        pytest.skip(f"nothing compiles here: {be.compile_info()['reason']}")
    ref = make_backend(ocp, dataclasses.replace(preset, options={**preset.options, "compiled": False}))
    rng = np.random.default_rng(5)
    b = ocp.bounded
    for _ in range(3):
        z = guess.z + 0.8 * rng.standard_normal(ocp.nz)  # bounds violated too: ineq > 0
        lam_g, lam_b = rng.standard_normal(ocp.ng), rng.standard_normal(len(b))
        grad, g, Jv = be._linearize(z, p)
        got = be._residuals_from_bounds(grad, g, Jv, lam_g, lam_b, ocp.lbz[b] - z[b], ocp.ubz[b] - z[b])
        grad0, g0, Jv0 = ref._linearize(z, p)
        want = ref.residuals(z, grad0, g0, Jv0, lam_g, lam_b)
        assert want[2] > 0 and want[3] > 0
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


def test_compiled_rti_daqp_writing_into_the_qp_inputs_equals_interpreted(tmp_path, monkeypatch):
    """Compiled RTI with daqp: the linearisation writes straight into the adapter's inputs (no copies) and
    the x0 embedding runs on those buffers; the closed loop equals the interpreted one."""
    monkeypatch.delenv("MPCBENCH_COMPILE", raising=False)
    monkeypatch.setenv("MPCBENCH_COMPILE_CACHE", str(tmp_path / "cache"))
    pb = get_problem("lemniscate").replace(duration=1.0)
    base = get_preset("rti-daqp")
    logs = {}
    for compiled in (False, True):
        ctl = make_controller(
            pb, "nominal-mpc", dataclasses.replace(base, options={**base.options, "compiled": compiled})
        )
        if compiled and not ctl.backend.compile_info()["compiled"]:
            pytest.skip(f"nothing compiles here: {ctl.backend.compile_info()['reason']}")
        if compiled:
            assert ctl.backend.horizon.Jv is ctl.backend.adapter.inputs["Jv"]
        logs[compiled] = simulate(pb, ctl)
    np.testing.assert_allclose(logs[True].U, logs[False].U, atol=1e-8)
    np.testing.assert_allclose(logs[True].X, logs[False].X, atol=1e-10)
