"""The compiled hot path (generated C, mpcbench.ocp.codegen / mpcbench.ocp.stages) against the interpreted OCP.

Independent reference: the OCP's own whole-horizon SX functions (``linearization``,
``constraints``, ``cost``), which share no code with the stage functions but the vehicle
model and the GP's formula. Small support sizes keep each compilation under a second.
"""

import dataclasses

import numpy as np
import pytest

from mpcbench.ocp import codegen
from mpcbench.backends import make_backend
from mpcbench.backends.presets import get_preset
from mpcbench.control.controllers import make_controller
from mpcbench.control.simulate import simulate
from mpcbench.ocp.nlp import OCP
from mpcbench.ocp.stages import HorizonLinearization


@pytest.fixture
def compile_cache(tmp_path, monkeypatch):
    """Compilation on (the suite runs with MPCBENCH_COMPILE=never), into a private cache."""
    monkeypatch.delenv("MPCBENCH_COMPILE", raising=False)
    monkeypatch.setenv("MPCBENCH_COMPILE_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def _gp_ocp(problem, M):
    ctl = make_controller(problem, "offline-gp-mpc", get_preset("ipopt-plain"), support_size=M)
    return ctl.ocp, ctl.gp_params


def _points(ocp, p, n=4, seed=0):
    rng = np.random.default_rng(seed)
    x0 = p[ocp.layout["x0"]]
    return [np.clip(ocp.initial_guess(x0) + 0.4 * rng.standard_normal(ocp.nz), ocp.lbz, ocp.ubz) for _ in range(n)]


@pytest.mark.parametrize("model", ["nominal", "oracle", "gp"])
def test_stage_functions_match_the_whole_horizon_sx(compile_cache, lemniscate, model):
    if model == "gp":
        ocp, gp_params = _gp_ocp(lemniscate, 6)
    else:
        ocp, gp_params = OCP(lemniscate, model, 0), None
    x0 = np.asarray(lemniscate.initial_state, float) + 0.05
    p = ocp.pack(x0, ocp.reference_window(1.3, x0[ocp.vehicle.yaw_idx]), gp_params)
    hl = HorizonLinearization(ocp)
    assert hl.available and hl.info.compiled and hl.info.cache == "miss"
    for z in _points(ocp, p):
        grad, g, Jg = (
            np.asarray(a.nonzeros() if i == 2 else a, float).ravel() for i, a in enumerate(ocp.linearization(z, p))
        )
        grad_c, g_c, Jv_c = hl.linearize(z, p)
        scale = 1.0 + np.max(np.abs(Jg))
        np.testing.assert_allclose(grad_c, grad, rtol=0, atol=1e-12)
        np.testing.assert_allclose(g_c, g, rtol=0, atol=1e-9)
        np.testing.assert_allclose(Jv_c, Jg, rtol=0, atol=1e-9 * scale)
        J, l1 = hl.cost_and_defect_l1(z, p)
        assert J == pytest.approx(float(ocp.cost(z, p)), rel=1e-12)
        assert l1 == pytest.approx(float(np.sum(np.abs(np.asarray(ocp.constraints(z, p))))), rel=1e-9)
        assert hl.cost(z, p) == pytest.approx(J, rel=1e-14)


def test_jacobian_matches_a_finite_difference(compile_cache, lemniscate):
    ocp, gp_params = _gp_ocp(lemniscate, 4)
    x0 = np.asarray(lemniscate.initial_state, float)
    p = ocp.pack(x0, ocp.reference_window(0.0, x0[ocp.vehicle.yaw_idx]), gp_params)
    hl = HorizonLinearization(ocp)
    z = _points(ocp, p, 1, seed=3)[0]
    _, g0, Jv = (a.copy() for a in hl.linearize(z, p))
    J = np.zeros((ocp.ng, ocp.nz))
    J[ocp.Jg_rows, ocp.Jg_cols] = Jv
    h = 1e-6
    for j in range(0, ocp.nz, 7):
        zp, zm = z.copy(), z.copy()
        zp[j] += h
        zm[j] -= h
        fd = (hl.linearize(zp, p)[1].copy() - hl.linearize(zm, p)[1].copy()) / (2 * h)
        np.testing.assert_allclose(J[:, j], fd, atol=1e-6)


def test_cache_hit_and_key(compile_cache, lemniscate):
    ocp = OCP(lemniscate, "nominal", 0)
    first = HorizonLinearization(ocp).info
    second = HorizonLinearization(ocp).info
    assert (first.cache, second.cache) == ("miss", "hit")
    assert second.compile_s == 0.0 and second.library == first.library
    other = HorizonLinearization(OCP(lemniscate.replace(dt=0.04), "nominal", 0)).info
    assert other.library != first.library  # the key is the generated code: a new dt is a new library
    assert sorted(p.name for p in compile_cache.iterdir() if ".part" in p.name) == []


def test_no_compiler_is_recorded_not_silent(compile_cache, lemniscate, monkeypatch):
    monkeypatch.setenv("MPCBENCH_CC", "no-such-compiler-xyz")
    ocp = OCP(lemniscate, "nominal", 0)
    backend = make_backend(ocp, get_preset("rti-proxqp"))
    info = backend.compile_info()
    assert info["compiled"] is False and "no-such-compiler-xyz" in info["reason"]
    assert backend.settings()["compile"]["compiled"] is False
    monkeypatch.delenv("MPCBENCH_CC")
    monkeypatch.setenv("MPCBENCH_COMPILE", "never")
    info = make_backend(ocp, get_preset("rti-proxqp")).compile_info()
    assert info["compiled"] is False and "MPCBENCH_COMPILE=never" in info["reason"]


@pytest.mark.parametrize("preset", ["rti-proxqp", "sqp-osqp"])
def test_compiled_closed_loop_equals_interpreted(compile_cache, lemniscate, preset):
    pb = lemniscate.replace(duration=1.5)
    base = get_preset(preset)
    runs = {}
    for compiled in (False, True):
        pr = dataclasses.replace(base, options={**base.options, "compiled": compiled})
        ctl = make_controller(pb, "offline-gp-mpc", pr, support_size=6)
        assert ctl.backend.compile_info()["compiled"] is compiled
        runs[compiled] = simulate(pb, ctl)
    # round-off may move an SQP stop between "optimal" and "inaccurate" at the QP's accuracy floor
    usable = {"optimal", "inaccurate"}
    assert all(r["status"] in usable for run in runs.values() for r in run.records)
    np.testing.assert_allclose(runs[True].U, runs[False].U, atol=1e-6)
    np.testing.assert_allclose(runs[True].X, runs[False].X, atol=1e-8)
    if preset.startswith("rti"):
        rec = runs[True].records[3]
        assert rec["t_feedback"] > 0 and rec["t_prepare"] > 0


def test_compile_functions_reports_a_failing_compiler(compile_cache, tmp_path, monkeypatch):
    import casadi as ca

    fake = tmp_path / "cc"
    fake.write_text("#!/bin/sh\necho 'broken compiler' >&2\nexit 3\n")
    fake.chmod(0o755)
    monkeypatch.setenv("MPCBENCH_CC", str(fake))
    x = ca.SX.sym("x")
    funcs, info = codegen.compile_functions("probe", [ca.Function("probe_f", [x], [2 * x])])
    assert funcs is None and not info.compiled and "broken compiler" in info.reason


def test_stage_hessian_matches_casadi_ad(compile_cache, lemniscate):
    """The hand-chained RK4 Hessian (with the closed-form GP curvature) against CasADi's SX AD of
    lam' F(x, u) through the OCP's own (unrolled) RK4 step."""
    import casadi as ca
    from mpcbench.ocp.stages import StageModel

    ocp, gp_params = _gp_ocp(lemniscate, 5)
    sm = StageModel(ocp)
    x, u = ca.SX.sym("x", ocp.nx), ca.SX.sym("u", ocp.nu)
    pm, lam = ca.SX.sym("pm", ocp.n_model_params), ca.SX.sym("lam", ocp.nx)
    ref = ca.Function("ref", [x, u, pm, lam], [ca.hessian(ca.dot(lam, ocp.F(x, u, pm)), ca.vertcat(x, u))[0]])
    pmv = np.concatenate([np.asarray(a, float).ravel() for a in gp_params])
    rng = np.random.default_rng(4)
    for _ in range(3):
        args = (0.3 * rng.standard_normal(ocp.nx), 5.0 * rng.standard_normal(ocp.nu), pmv, rng.standard_normal(ocp.nx))
        H, H_ref = np.asarray(sm.stage_hess(*args)), np.asarray(ref(*args))
        np.testing.assert_allclose(H, H_ref, atol=1e-10 * (1 + np.max(np.abs(H_ref))))


def test_compiled_ipopt_solves_the_same_nlp(compile_cache, lemniscate):
    """IPOPT with the compiled callbacks (gradient, Jacobian, Hessian of the Lagrangian) reaches the
    interpreted SX IPOPT's solution and multipliers on one GP-MPC step, from the same cold start."""
    base = get_preset("ipopt")
    ocp, gp_params = _gp_ocp(lemniscate, 5)
    x0 = np.asarray(lemniscate.initial_state, float)
    p = ocp.pack(x0, ocp.reference_window(0.0, x0[ocp.vehicle.yaw_idx]), gp_params)
    from mpcbench.ocp.nlp import Iterate

    sols = {}
    for compiled in (False, True):
        pr = dataclasses.replace(base, options={**base.options, "compiled": compiled})
        backend = make_backend(ocp, pr)
        assert backend.compile_info()["compiled"] is compiled
        sols[compiled] = backend.solve(p, Iterate(ocp.initial_guess(x0)))
    a, b = sols[True], sols[False]
    assert a.status == b.status == "optimal"
    np.testing.assert_allclose(a.iterate.z, b.iterate.z, atol=1e-8)
    np.testing.assert_allclose(a.iterate.lam_g, b.iterate.lam_g, atol=1e-6 * (1 + np.max(np.abs(b.iterate.lam_g))))
    assert a.objective == pytest.approx(b.objective, rel=1e-9)
