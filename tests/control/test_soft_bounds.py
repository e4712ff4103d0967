"""Soft velocity bounds (``[limits] velocity_slack``): exact L1 slacks in the OCP shared by every backend.

Independent references: the hard-bounded OCP (the old formulation, ``velocity_slack = 0``) on a
problem whose velocity bounds are active, IPOPT on the same NLP, and the QP solvers against each
other on one QP whose velocity bound cannot be met.
"""

import dataclasses

import numpy as np
import pytest

from mpcbench.backends.presets import get_preset
from mpcbench.backends.qp import NATIVE, make_adapter
from mpcbench.control.controllers import make_controller
from mpcbench.control.simulate import simulate, summarize
from mpcbench.errors import UserError
from mpcbench.ocp.nlp import OCP
from mpcbench.spec.catalog import get_problem
from mpcbench.spec.problem import parse_problem, problem_from_record, problem_record

W = 1e3  # the documented weight: 40x the largest velocity-bound multiplier seen on the shipped problems


def _soft(problem, w=W, **kw):
    return dataclasses.replace(problem, velocity_slack=w, **kw)


def _fast_x0(problem, factor=2.0):
    """A measured state whose surge velocity is ``factor`` times its limit (a disturbance put it there):
    the thrust limit cannot bring x_1 back inside the bound, so the hard-bounded QP is infeasible."""
    x0 = np.asarray(problem.initial_state, float).copy()
    i = problem.vehicle.vel_idx[0]
    x0[i] = factor * problem.velocity_limits[0]
    return x0


def test_problem_key_is_validated_and_recorded(lemniscate):
    rec = problem_record(lemniscate)
    assert "velocity_slack" not in rec["limits"]  # unset: hard-bounded problems keep their record and hash
    rec["limits"]["velocity_slack"] = 500.0
    pb = problem_from_record(rec)
    assert pb.velocity_slack == 500.0 and problem_record(pb)["limits"]["velocity_slack"] == 500.0
    rec["limits"]["velocity_slack"] = -1.0
    with pytest.raises(UserError, match="velocity_slack"):
        parse_problem(rec, "bad.toml")


def test_soft_ocp_equals_hard_where_no_bound_is_violated(lemniscate):
    """Same cost and defects at a point inside the bounds; the slack block is consistent (join/split)."""
    hard, soft = OCP(lemniscate, "nominal"), OCP(_soft(lemniscate), "nominal")
    x0 = np.asarray(lemniscate.initial_state, float)
    p = hard.pack(x0, hard.reference_window(0.7, x0[hard.vehicle.yaw_idx]))
    zh = hard.initial_guess(x0)
    zs = soft.initial_guess(x0)
    assert soft.nz == hard.nz + 3 * soft.N * len(soft.vehicle.vel_idx)
    np.testing.assert_array_equal(zs[: hard.nz], zh)
    assert float(soft.cost(zs, p)) == pytest.approx(float(hard.cost(zh, p)), rel=1e-14)
    gs, gh = np.asarray(soft.constraints(zs, p)).ravel(), np.asarray(hard.constraints(zh, p)).ravel()
    np.testing.assert_allclose(gs[: hard.ng], gh, atol=1e-15)
    np.testing.assert_allclose(gs[hard.ng :], 0.0, atol=1e-15)
    assert np.max(soft.slacks(zs)) == 0.0


def test_unreachable_velocity_bound_qp_solvers_agree_with_positive_slack(lemniscate):
    """One QP whose velocity bound x_1 cannot meet: hard, DAQP says infeasible; soft, every QP solver
    returns the same finite solution with a positive slack."""
    x0 = _fast_x0(lemniscate)
    sols = {}
    for w in (0.0, W):
        ocp = OCP(_soft(lemniscate, w), "nominal")
        p = ocp.pack(x0, ocp.reference_window(0.0, x0[ocp.vehicle.yaw_idx]))
        z = ocp.initial_guess(x0)
        grad, g, Jg = ocp.linearization(z, p)
        args = (
            np.asarray(grad).ravel(),
            np.asarray(Jg.nonzeros(), float),
            -np.asarray(g).ravel(),
            ocp.lbz[ocp.bounded] - z[ocp.bounded],
            ocp.ubz[ocp.bounded] - z[ocp.bounded],
        )
        for name in ("osqp", "proxqp", "clarabel", "daqp"):
            ad = make_adapter(
                name,
                "native",
                ocp.H,
                ocp.Jg_rows,
                ocp.Jg_cols,
                ocp.ng,
                ocp.bounded,
                NATIVE[name].TIGHT,
                structure=ocp.qp_structure,
            )
            r = ad.solve(*args)
            if w == 0.0:
                if name == "daqp":
                    assert r.status == "infeasible"
                continue
            assert r.status == "optimal", name
            sols[name] = (r.x, r.y, float(np.max(ocp.slacks(z + r.x))))
    ref_x, ref_y, ref_s = sols["daqp"]
    assert ref_s > 0.1  # m/s: the bound is softened, by much more than round-off
    for name, (x, y, s) in sols.items():
        np.testing.assert_allclose(x, ref_x, atol=1e-6, err_msg=name)
        np.testing.assert_allclose(y, ref_y, atol=1e-6, err_msg=name)
        assert s == pytest.approx(ref_s, abs=1e-6)


@pytest.mark.parametrize("preset", ["ipopt", "sqp-daqp", "rti-daqp", "sqp-clarabel", "cvxpy-clarabel"])
def test_unreachable_velocity_bound_gives_a_finite_plan(lemniscate, preset):
    """A controller step from a state beyond the velocity limit: the soft problem is solved (no
    fallback) with a positive slack recorded, and the plans agree with IPOPT's."""
    x0 = _fast_x0(lemniscate)
    plans = {}
    for name in {preset, "ipopt"}:
        ctl = make_controller(_soft(lemniscate), "nominal-mpc", get_preset(name))
        u, rec = ctl.step(0, 0.0, x0)
        assert not rec["fallback"] and rec["status"] in ("optimal", "inaccurate"), (name, rec["status"])
        assert rec["max_slack"] > 0.1
        plans[name] = (u, rec["max_slack"])
    if preset != "rti-daqp":  # one Gauss-Newton step is not the converged plan
        np.testing.assert_allclose(plans[preset][0], plans["ipopt"][0], atol=1e-3)
        assert plans[preset][1] == pytest.approx(plans["ipopt"][1], abs=1e-4)
    hard = make_controller(lemniscate, "nominal-mpc", get_preset("sqp-daqp"))
    _, rec = hard.step(0, 0.0, x0)
    assert rec["fallback"] and "max_slack" not in rec  # the old formulation: infeasible, falls back


def test_active_bounds_soft_closed_loop_equals_hard():
    """circle-2 drives the velocity bounds active (the plant runs up to 1.04x its limit): with the
    weight above the largest multiplier the soft closed loop is the hard one (DAQP, exact active set)
    and IPOPT's agrees, with zero slack on every step."""
    pb = dataclasses.replace(get_problem("circle-2"), duration=3.0)
    logs = {}
    for w, preset in [(0.0, "sqp-daqp"), (W, "sqp-daqp"), (0.0, "ipopt"), (W, "ipopt")]:
        p = _soft(pb, w)
        ctl = make_controller(p, "nominal-mpc", get_preset(preset))
        logs[(w, preset)] = log = simulate(p, ctl)
        assert not any(r["fallback"] for r in log.records)
        if w:
            res = summarize(p, ctl, log, 0.0)
            assert res["slack"]["steps_softened"] == 0 and res["slack"]["max"] < 1e-6
    vel = np.abs(logs[(0.0, "sqp-daqp")].X[:, pb.vehicle.vel_idx]) / np.asarray(pb.velocity_limits)
    assert vel.max() > 1.0  # the bounds matter on this run (not a vacuous comparison)
    np.testing.assert_allclose(logs[(W, "sqp-daqp")].U, logs[(0.0, "sqp-daqp")].U, atol=1e-7)
    np.testing.assert_allclose(logs[(W, "ipopt")].U, logs[(0.0, "ipopt")].U, atol=2e-2)
    np.testing.assert_allclose(logs[(W, "ipopt")].U, logs[(W, "sqp-daqp")].U, atol=2e-2)


def test_structured_solvers_without_terminal_controls_refuse_soft_bounds(lemniscate):
    ocp = OCP(_soft(lemniscate), "nominal")
    with pytest.raises(ValueError, match="soft velocity bounds"):
        make_adapter(
            "hpipm", "native", ocp.H, ocp.Jg_rows, ocp.Jg_cols, ocp.ng, ocp.bounded, structure=ocp.qp_structure
        )


@pytest.fixture
def compile_cache(tmp_path, monkeypatch):
    """Compilation on (the suite runs with MPCBENCH_COMPILE=never), into a private cache."""
    monkeypatch.delenv("MPCBENCH_COMPILE", raising=False)
    monkeypatch.setenv("MPCBENCH_COMPILE_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_compiled_paths_match_the_soft_ocp(compile_cache, lemniscate):
    """The compiled linearisation (slack rows, linear and quadratic slack cost) equals the OCP's own SX
    functions, and compiled IPOPT (hand-assembled callbacks) solves the unreachable step like the
    interpreted one."""
    from mpcbench.ocp.stages import HorizonLinearization

    ocp = OCP(_soft(lemniscate), "nominal")
    x0 = _fast_x0(lemniscate)
    p = ocp.pack(x0, ocp.reference_window(0.4, x0[ocp.vehicle.yaw_idx]))
    hl = HorizonLinearization(ocp)
    assert hl.available and hl.info.compiled
    rng = np.random.default_rng(1)
    for _ in range(3):
        z = np.clip(ocp.initial_guess(x0) + 0.4 * rng.standard_normal(ocp.nz), ocp.lbz, ocp.ubz)
        grad, g, Jg = (
            np.asarray(a.nonzeros() if i == 2 else a, float).ravel() for i, a in enumerate(ocp.linearization(z, p))
        )
        grad_c, g_c, Jv_c = hl.linearize(z, p)
        np.testing.assert_allclose(grad_c, grad, atol=1e-12)
        np.testing.assert_allclose(g_c, g, atol=1e-9)
        np.testing.assert_allclose(Jv_c, Jg, atol=1e-9 * (1 + np.max(np.abs(Jg))))
        J, l1 = hl.cost_and_defect_l1(z, p)
        assert J == pytest.approx(float(ocp.cost(z, p)), rel=1e-12)
        assert hl.cost(z, p) == pytest.approx(J, rel=1e-12)
        assert l1 == pytest.approx(float(np.sum(np.abs(np.asarray(ocp.constraints(z, p))))), rel=1e-9)
    plans = []
    for preset in ("ipopt", "ipopt-plain", "sqp-daqp"):  # compiled callbacks / interpreted SX / compiled condensing
        ctl = make_controller(_soft(lemniscate), "nominal-mpc", get_preset(preset))
        u, rec = ctl.step(0, 0.0, x0)
        assert rec["status"] in ("optimal", "inaccurate") and rec["max_slack"] > 0.1
        plans.append(u)
    np.testing.assert_allclose(plans[0], plans[1], atol=1e-4)
    np.testing.assert_allclose(plans[2], plans[0], atol=1e-3)


@pytest.mark.parametrize("case", ["unreachable", "cheap-slack"])
def test_acados_soft_bounds_agree_with_ipopt(lemniscate, case):
    """The acados peer's soft bounds (idxsbx with the OCP's zl/zu, Zl/Zu) solve a step as IPOPT solves
    the OCP: same first thrust, same slack. "unreachable": the measured surge is twice its limit;
    "cheap-slack": limits at 0.1x and w = 0.01, below the multipliers, so the plan buys tracking with
    slack (0.5 m/s) and a wrong weight (e.g. acados' dt scaling of stage costs) would move it."""
    from mpcbench.backends.acados import Acados

    ok, why = Acados.available()
    if not ok:
        pytest.skip(why)
    if case == "unreachable":
        pb, x0 = _soft(lemniscate), _fast_x0(lemniscate)
    else:
        pb = _soft(lemniscate, 0.01, velocity_limits=tuple(0.1 * v for v in lemniscate.velocity_limits))
        x0 = np.asarray(pb.initial_state, float)
    plans = {}
    for name in ("ipopt", "acados-sqp"):
        ctl = make_controller(pb, "nominal-mpc", get_preset(name))
        try:
            u, rec = ctl.step(0, 0.0, x0)
        finally:
            ctl.backend.close()
        assert not rec["fallback"], (name, rec["status"], rec["native_status"])
        plans[name] = (u, rec["max_slack"])
    np.testing.assert_allclose(plans["acados-sqp"][0], plans["ipopt"][0], atol=1e-3)
    assert plans["acados-sqp"][1] == pytest.approx(plans["ipopt"][1], abs=1e-4)
    assert plans["ipopt"][1] > 0.1
