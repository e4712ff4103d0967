"""SQP / RTI / cvxpy backends and their QP adapters (mpcbench.backends.{sqp,qp,cvxpy_qp}).

Independent evaluations: Jacobians by central finite differences of ``ocp.constraints``,
gradients by FD of ``ocp.cost``, ``H`` by FD of the gradient; reference QP solutions from
DAQP (exact active set) through qpsolvers; reference NLP solutions from IPOPT.
"""

from __future__ import annotations

from unittest import mock

import numpy as np
import pytest

from mpcbench.backends import make_backend
from mpcbench.backends.base import SolverPreset
from mpcbench.backends.qp import NATIVE as QP_NATIVE
from mpcbench.backends.qp import make_adapter
from mpcbench.backends.sqp import Sqp
from mpcbench.backends.presets import get_preset
from mpcbench.spec.catalog import get_problem
from mpcbench.control.controllers import make_controller
from mpcbench.ocp.nlp import OCP, Iterate
from mpcbench.control.simulate import simulate, summarize

NATIVE = list(QP_NATIVE)  # the registry's native QP solvers


def _st(ocp):
    """The stage structure the condensing adapter (daqp) needs; the others ignore it."""
    return (ocp.N, ocp.nx, ocp.nu)


@pytest.fixture(scope="module")
def lem():
    pb = get_problem("lemniscate")
    return pb, OCP(pb, "nominal")


@pytest.fixture(scope="module")
def circ():
    pb = get_problem("circle-2")
    return pb, OCP(pb, "nominal")


def _lin(ocp, z, p):
    grad, g, J = ocp.linearization(z, p)
    return np.asarray(grad).ravel(), np.asarray(g).ravel(), np.asarray(J.nonzeros()).ravel()


def _qp_at(ocp, z, p):
    grad, g, Jv = _lin(ocp, z, p)
    b = ocp.bounded
    return grad, Jv, -g, ocp.lbz[b] - z[b], ocp.ubz[b] - z[b]


def _random_point(ocp, pb, rng):
    x0 = pb.initial_state + rng.normal(0, 0.1, ocp.nx)
    p = ocp.pack(x0, ocp.reference_window(float(rng.uniform(0, 5)), x0[3]))
    z = rng.uniform(-0.8, 0.8, ocp.nz)  # inside the scaled bounds, every entry nonzero
    return z, p


def _fd(ocp, z, p, h=1e-6):
    """Independent: Jg, grad by central FD of constraints/cost; H by central FD of the CasADi gradient."""
    n = ocp.nz
    Jg, grad, H = np.zeros((ocp.ng, n)), np.zeros(n), np.zeros((n, n))
    for i in range(n):
        e = np.zeros(n)
        e[i] = h
        Jg[:, i] = (np.asarray(ocp.constraints(z + e, p)).ravel() - np.asarray(ocp.constraints(z - e, p)).ravel()) / (
            2 * h
        )
        grad[i] = (float(ocp.cost(z + e, p)) - float(ocp.cost(z - e, p))) / (2 * h)
        H[:, i] = (_lin(ocp, z + e, p)[0] - _lin(ocp, z - e, p)[0]) / (2 * h)
    return Jg, grad, H, np.asarray(ocp.constraints(z, p)).ravel()


def _check_assembled(ad, ocp, z, p, name):
    Jg, grad, H, g = _fd(ocp, z, p)
    a = ad.last_qp()
    ng, nb, b = ocp.ng, len(ocp.bounded), ocp.bounded
    E = np.zeros((nb, ocp.nz))
    E[np.arange(nb), b] = 1.0
    A = a["A"].toarray()
    scale = max(1.0, np.max(np.abs(Jg)))
    np.testing.assert_allclose(A[:ng], Jg, atol=1e-6 * scale, err_msg=f"{name}: Jg")
    np.testing.assert_allclose(A[ng : ng + nb], E, atol=0, err_msg=f"{name}: bound rows")
    np.testing.assert_allclose(a["q"], grad, atol=1e-6 * max(1.0, np.max(np.abs(grad))), err_msg=f"{name}: q")
    P = a["P"].toarray()
    Hfull = P + np.triu(P, 1).T if np.allclose(np.tril(P, -1), 0) else P  # OSQP/Clarabel hold triu(H)
    np.testing.assert_allclose(Hfull, H, atol=1e-6 * max(1.0, np.max(np.abs(H))), err_msg=f"{name}: H")
    lb, ub = ocp.lbz[b] - z[b], ocp.ubz[b] - z[b]
    if "b" in a:  # Clarabel: [Aeq; E; -E] x + s = [beq; ub; -lb]
        np.testing.assert_allclose(A[ng + nb :], -E, atol=0)
        np.testing.assert_allclose(a["b"], np.concatenate([-g, ub, -lb]), atol=1e-9)
    else:
        np.testing.assert_allclose(a["l"], np.concatenate([-g, lb]), atol=1e-9)
        np.testing.assert_allclose(a["u"], np.concatenate([-g, ub]), atol=1e-9)
    return Jg, g


@pytest.mark.parametrize("name", NATIVE)
def test_adapter_matrices_match_finite_differences_and_update(name, lem):
    pb, ocp = lem
    rng = np.random.default_rng(1)
    ad = make_adapter(name, "native", ocp.H, ocp.Jg_rows, ocp.Jg_cols, ocp.ng, ocp.bounded, structure=_st(ocp))
    sols = []
    for _ in range(2):  # second point: catches a stale or mis-ordered value update
        z, p = _random_point(ocp, pb, rng)
        r = ad.solve(*_qp_at(ocp, z, p))
        assert r.status == "optimal", (name, r.native_status)
        Jg, g = _check_assembled(ad, ocp, z, p, name)
        # the solver solved *this* QP: its step satisfies the FD-linearised equalities
        np.testing.assert_allclose(Jg @ r.x, -g, atol=1e-5)
        sols.append(r.x)
    assert np.max(np.abs(sols[0] - sols[1])) > 1e-3


@pytest.mark.parametrize("name", NATIVE)
def test_adapter_duals_follow_the_documented_convention(name, circ):
    """Independent check of the returned duals: H x + q + Aeq' y_eq + E' y_b = 0 (dense algebra on
    the FD-free CasADi data), y_b >= 0 at an active upper bound, <= 0 at an active lower one, and
    y agrees with DAQP's (exact active set). The SQP's merit penalty and warm starts use these."""
    pb, ocp = circ
    z, p, qp = _hard_qp(pb, ocp)  # saturated: several active bounds
    q, Av, beq, lb, ub = qp
    args = (ocp.H, ocp.Jg_rows, ocp.Jg_cols, ocp.ng, ocp.bounded)
    # the shipped presets' native settings where they tighten the adapter's defaults; any other: its defaults
    preset = {"proxqp": dict(get_preset("sqp-proxqp").native), "daqp": dict(get_preset("sqp-daqp").native)}.get(
        name, {}
    )
    ad = make_adapter(name, "native", *args, preset, structure=_st(ocp))
    r = ad.solve(*qp)
    ref = make_adapter("daqp", "qpsolvers", *args).solve(*qp)
    assert r.status == "optimal" and ref.status == "optimal", (name, r.native_status)
    ng, nb, b = ocp.ng, len(ocp.bounded), ocp.bounded
    Aeq = ad.pat.eq_matrix(Av).toarray()
    E = np.zeros((nb, ocp.nz))
    E[np.arange(nb), b] = 1.0
    H = ocp.H.toarray() if hasattr(ocp.H, "toarray") else np.asarray(ocp.H)
    y_eq, y_b = r.y[:ng], r.y[ng:]
    stat = H @ r.x + q + Aeq.T @ y_eq + E.T @ y_b
    scale = max(1.0, np.max(np.abs(q)), np.max(np.abs(Aeq.T @ y_eq)))
    assert np.max(np.abs(stat)) <= 1e-6 * scale, (name, np.max(np.abs(stat)))
    flipped = H @ r.x + q - Aeq.T @ y_eq - E.T @ y_b  # the wrong sign is far off: the check has teeth
    assert np.max(np.abs(flipped)) > 1e-2 * scale
    xb = r.x[b]
    at_up, at_lo = np.abs(xb - ub) <= 1e-6, np.abs(xb - lb) <= 1e-6
    assert (at_up | at_lo).sum() >= 3, name  # the sign test below is not vacuous
    assert np.all(y_b[at_up] >= -1e-6) and np.all(y_b[at_lo] <= 1e-6), name
    assert np.all(np.abs(y_b[~(at_up | at_lo)]) <= 1e-5), name  # complementarity
    np.testing.assert_allclose(r.y, ref.y, atol=1e-4 * max(1.0, np.max(np.abs(ref.y))), err_msg=name)


def test_proxqp_sqp_does_not_stall_at_its_own_tolerance(lem):
    """Regression: with eps_abs 1e-8, ProxQP's steps left |Jg dz + g| ~ 1e-9 once |g| ~ 5e-10 (warm
    start: 1 iteration), not a descent direction for the L1 merit: the line search failed 27 times and
    the first lemniscate solve ended max_iter at kkt 1.7e-6. The preset's QP accuracy must sit below
    the SQP's acceptable_tol floor."""
    pb, ocp = lem
    x0 = pb.initial_state
    p = ocp.pack(x0, ocp.reference_window(0.0, x0[3]))
    guess = Iterate(ocp.initial_guess(x0))
    s = make_backend(ocp, get_preset("sqp-proxqp")).solve(p, guess)
    ref = make_backend(ocp, get_preset("sqp-osqp")).solve(p, guess)
    assert s.status in ("optimal", "inaccurate") and s.info["kkt"] <= 1e-6, (s.status, s.info)
    assert s.iterations <= 10 and s.info["ls_failures"] <= 1, s.info
    assert np.max(np.abs(s.U[0] - ref.U[0])) <= 1e-4 * 2 * pb.thrust_limit
    with pytest.raises(ValueError):
        make_adapter(
            "proxqp", "native", ocp.H, ocp.Jg_rows, ocp.Jg_cols, ocp.ng, ocp.bounded, {"initial_guess": "warm"}
        )


def test_cold_start_jacobian_has_numeric_zeros_that_later_fill(lem):
    """Why the structural pattern matters: at a cold start some structural nonzeros are 0."""
    pb, ocp = lem
    x0 = pb.initial_state
    p = ocp.pack(x0, ocp.reference_window(0.0, x0[3]))
    Jv = _lin(ocp, ocp.initial_guess(x0), p)[2]
    assert np.sum(Jv == 0) > 0
    # and each adapter still reproduces a later, fully nonzero Jacobian after starting there
    z2, p2 = _random_point(ocp, pb, np.random.default_rng(5))
    for name in NATIVE:
        ad = make_adapter(name, "native", ocp.H, ocp.Jg_rows, ocp.Jg_cols, ocp.ng, ocp.bounded, structure=_st(ocp))
        ad.solve(*_qp_at(ocp, ocp.initial_guess(x0), p))
        r = ad.solve(*_qp_at(ocp, z2, p2))
        Jg, g = _check_assembled(ad, ocp, z2, p2, name)
        np.testing.assert_allclose(Jg @ r.x, -g, atol=1e-5)


def _hard_qp(pb, ocp):
    """Saturated first step of circle-2 at t = 0 from a cold start."""
    x0 = pb.initial_state
    p = ocp.pack(x0, ocp.reference_window(0.0, x0[3]))
    z = ocp.initial_guess(x0)
    return z, p, _qp_at(ocp, z, p)


def test_all_qp_solvers_agree_on_a_saturated_qp(circ):
    pb, ocp = circ
    z, p, qp = _hard_qp(pb, ocp)
    args = (ocp.H, ocp.Jg_rows, ocp.Jg_cols, ocp.ng, ocp.bounded)
    ref = make_adapter("daqp", "qpsolvers", *args).solve(*qp)
    assert ref.status == "optimal"
    nxs = (ocp.N + 1) * ocp.nx
    u_ref = ref.x[nxs:]
    assert np.sum(np.isclose(np.abs(z[nxs : nxs + ocp.nu] + u_ref[: ocp.nu]), 1.0, atol=1e-6)) >= 3  # saturated
    from mpcbench.backends.cvxpy_qp import CvxpyAdapter

    adapters = {n: make_adapter(n, "native", *args, structure=_st(ocp)) for n in NATIVE}
    adapters.update({f"qpsolvers:{n}": make_adapter(n, "qpsolvers", *args) for n in ("osqp", "proxqp")})
    adapters["cvxpy:OSQP"] = CvxpyAdapter(*args, solver="OSQP")
    for name, ad in adapters.items():
        r = ad.solve(*qp)
        assert r.status == "optimal", (name, r.native_status)
        assert np.max(np.abs(r.x[nxs:] - u_ref)) <= 1e-6, name
    # Clarabel through cvxpy: interior point at 1e-7 gap, looser
    r = CvxpyAdapter(*args, solver="CLARABEL").solve(*qp)
    assert r.status == "optimal" and np.max(np.abs(r.x[nxs:] - u_ref)) <= 1e-5


@pytest.mark.parametrize("name", NATIVE + ["qpsolvers:osqp", "cvxpy:OSQP"])
def test_infeasible_qp_gives_a_status_not_an_exception(name, lem):
    pb, ocp = lem
    args = (ocp.H, ocp.Jg_rows, ocp.Jg_cols, ocp.ng, ocp.bounded)
    if name.startswith("cvxpy"):
        from mpcbench.backends.cvxpy_qp import CvxpyAdapter

        mk = lambda: CvxpyAdapter(*args, solver="OSQP")  # noqa: E731
    elif name.startswith("qpsolvers"):
        mk = lambda: make_adapter("osqp", "qpsolvers", *args)  # noqa: E731
    else:
        mk = lambda: make_adapter(name, "native", *args, structure=_st(ocp))  # noqa: E731
    z, p, (q, Av, beq, lb, ub) = _hard_qp(pb, ocp)
    # (a) crossed bounds
    lb2 = lb.copy()
    lb2[0] = ub[0] + 1.0
    assert mk().solve(q, Av, beq, lb2, ub).status == "infeasible"
    # (b) contradictory equalities and bounds: x_0 surge 100 x its limit, x_1 surge must be within it
    beq2 = beq.copy()
    beq2[ocp.vehicle.vel_idx[0]] = 100.0
    ad = mk()
    ad.solve(q, Av, beq, lb, ub)  # a feasible solve first, so the infeasible one is an update
    r = ad.solve(q, Av, beq2, lb, ub)
    expected = {"infeasible"} if name in NATIVE else {"infeasible", "numerical_error"}  # qpsolvers: found=False
    if name == "hpipm":  # no infeasibility certificate: it ends at its minimum step (MIN_STEP) or iter_max
        expected = {"numerical_error", "max_iter"}
    assert r.status in expected, (name, r.status, r.native_status)


# ---- SQP against IPOPT -------------------------------------------------------------------------------
def _states_from_ipopt(pb, steps):
    ctl = make_controller(pb, "nominal-mpc", get_preset("ipopt"))
    step_fn = pb.vehicle.plant_step(pb.plant_substeps, pb.dt)
    x, out = np.array(pb.initial_state, float), []
    for k in range(max(steps) + 1):
        t = k * pb.dt
        if k in steps:
            out.append((t, x.copy()))
        u, _ = ctl.step(k, t, x)
        D = pb.disturbance.plant_samples(t, pb.dt, pb.plant_substeps)
        x = np.asarray(step_fn(x, u, D, pb.disturbance.body)).ravel()
    return out


@pytest.mark.parametrize("qp", NATIVE)
@pytest.mark.parametrize("problem", ["lemniscate", "circle-2"])
def test_converged_sqp_matches_ipopt(problem, qp):
    pb = get_problem(problem)
    ocp = OCP(pb, "nominal")
    states = _states_from_ipopt(pb, [0, 3, 8, 15])
    ipopt = make_backend(ocp, get_preset("ipopt"))
    sqps = {qp: make_backend(ocp, get_preset(f"sqp-{qp}"))}
    tol = 1e-4 * 2 * pb.thrust_limit
    for t, x in states:
        p = ocp.pack(x, ocp.reference_window(t, x[ocp.vehicle.yaw_idx]))
        guess = Iterate(ocp.initial_guess(x))
        ref = ipopt.solve(p, guess)
        assert ref.status == "optimal"
        for n, be in sqps.items():
            s = be.solve(p, guess)
            assert s.status in ("optimal", "inaccurate"), (problem, t, n, s.status, s.info)
            assert s.info["kkt"] <= 1e-6
            assert np.max(np.abs(s.U[0] - ref.U[0])) <= tol, (problem, t, n, s.U[0] - ref.U[0])
            assert set(s.times) == {"linearize", "qp_build", "qp_solve", "other"}
            assert s.info["qp_iterations"] >= s.iterations >= 1


def test_rti_closed_loop_tracks_like_ipopt():
    pb = get_problem("lemniscate")
    res = {}
    for name in ("ipopt", "rti-osqp"):
        ctl = make_controller(pb, "nominal-mpc", get_preset(name))
        log = simulate(pb, ctl)
        res[name] = summarize(pb, ctl, log, 0)
    assert res["rti-osqp"]["failures"] == 0
    assert res["rti-osqp"]["iterations"]["max"] == 1
    a, b = res["rti-osqp"]["metrics"]["pos_rmse"], res["ipopt"]["metrics"]["pos_rmse"]
    assert abs(a - b) <= max(0.05 * b, 1e-3), (a, b)


def test_qpsolvers_route_and_availability(lem):
    pb, ocp = lem
    ok, why = Sqp.available(get_preset("sqp-qpsolvers-nosuchsolver"))
    assert not ok and "pip install" in why
    assert Sqp.available(get_preset("sqp-qpsolvers-daqp")) == (True, None)
    be = make_backend(ocp, get_preset("sqp-qpsolvers-daqp"))
    assert be.stateless
    x0 = pb.initial_state
    p = ocp.pack(x0, ocp.reference_window(0.0, x0[3]))
    s = be.solve(p, Iterate(ocp.initial_guess(x0)))
    ref = make_backend(ocp, get_preset("sqp-osqp")).solve(p, Iterate(ocp.initial_guess(x0)))
    assert s.status == "optimal" and np.max(np.abs(s.U[0] - ref.U[0])) <= 1e-4 * 2 * pb.thrust_limit
    with pytest.raises(ValueError):
        make_backend(ocp, SolverPreset("bad", "sqp", options={"mode": "sqp", "max_iters": 3}))


# ---- cvxpy ---------------------------------------------------------------------------------------------
def test_cvxpy_does_not_recompile_and_matches_native_sqp(lem):
    import cvxpy as cp
    from cvxpy.reductions.solvers.solving_chain import SolvingChain

    pb, ocp = lem
    be = make_backend(ocp, get_preset("cvxpy-osqp"))
    prob = be.adapter.prob
    assert prob.is_dpp()
    calls = {"apply": 0}
    orig = SolvingChain.apply

    def counting(self, *a, **k):
        calls["apply"] += 1
        return orig(self, *a, **k)

    native = make_backend(ocp, get_preset("sqp-osqp"))
    x0 = pb.initial_state
    with mock.patch.object(SolvingChain, "apply", counting):
        for t in (0.0, 0.5):
            p = ocp.pack(x0, ocp.reference_window(t, x0[3]))
            guess = Iterate(ocp.initial_guess(x0))
            s = be.solve(p, guess)
            ref = native.solve(p, guess)
            assert s.status == "optimal", s.native_status
            assert np.max(np.abs(s.U[0] - ref.U[0])) <= 1e-4 * 2 * pb.thrust_limit
    assert calls["apply"] == 1, calls  # compiled once, then the cached parameter map is reused
    assert prob._cache.param_prog is not None
    assert isinstance(cp.__version__, str)


def test_auto_qp_solver_picks_by_horizon_and_solves_the_same_qp(lem):
    """``qp_solver = "auto"``: DAQP up to `AUTO_DAQP_MAX_N`, HPIPM above; either solves the QP that the
    other solves (checked against each other on one linearisation), and a [native] table is refused."""
    from mpcbench.backends import qp

    lem, ocp = lem
    pb20 = lem.replace(horizon=20)
    ocp20 = OCP(pb20, "nominal")
    for o, want in ((ocp, "daqp"), (ocp20, "hpipm")):
        assert qp.auto_solver(o.N) == want
        ad = make_adapter("auto", "native", o.H, o.Jg_rows, o.Jg_cols, o.ng, o.bounded, structure=o.qp_structure)
        assert ad.NAME == want
        other = make_adapter(
            "hpipm" if want == "daqp" else "daqp",
            "native",
            o.H,
            o.Jg_rows,
            o.Jg_cols,
            o.ng,
            o.bounded,
            structure=o.qp_structure,
        )
        z = o.initial_guess(np.asarray(lem.initial_state, float))
        p = o.pack(lem.initial_state, lem.reference.window(0.0, o.N, o.dt))
        q, Jv, beq, lb, ub = _qp_at(o, z, p)
        a, b = ad.solve(q, Jv, beq, lb, ub), other.solve(q, Jv, beq, lb, ub)
        assert a.status == b.status == "optimal"
        assert float(np.abs(a.x - b.x).max()) <= 1e-6
    bad = SolverPreset("rti-auto-x", "sqp", "", {"mode": "rti", "qp_solver": "auto"}, {"primal_tol": 1e-6})
    assert Sqp.preset_problems(bad)[0][0].startswith("native")
