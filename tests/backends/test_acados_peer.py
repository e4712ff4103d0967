"""acados as a peer backend: the same OCP solved by acados in its own venv.

Without the peer (``mpcbench peers install acados``): the presets are listed as unavailable
with the command that installs them, and the peer-dependent tests are skipped with that
reason. With it: the peer's model equals mpcbench's at random points (through the worker's
casadi 3.6 RK4 and through acados' own ERK integrator), acados' cost equals mpcbench's J (the
dt factor compensated), the converged SQP agrees with IPOPT on recorded steps within the
crosscheck tolerance, and RTI tracks like IPOPT in closed loop.
"""

import os
import pickle
import subprocess
import sys

import numpy as np
import pytest

from mpcbench import peers
from mpcbench.backends import availability, make_backend
from mpcbench.backends.acados import Acados, describe
from mpcbench.backends.base import SolverPreset
from mpcbench.errors import BackendUnavailable
from mpcbench.backends.presets import get_preset
from mpcbench.spec.catalog import get_problem

OK, WHY, _ = peers.status("acados")
needs_peer = pytest.mark.skipif(not OK, reason=WHY)


def _cli(args, env):
    return subprocess.run(
        [sys.executable, "-m", "mpcbench", *args],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=120,
    )


# ---- without the peer -----------------------------------------------------------------------------
def test_unavailable_names_the_install_command(tmp_path, monkeypatch):
    monkeypatch.setenv("MPCBENCH_PEERS_DIR", str(tmp_path))
    ok, why = Acados.available()
    assert not ok and "mpcbench peers install acados" in why and str(tmp_path) in why
    assert availability(get_preset("acados-rti")) == (False, why)
    from mpcbench.ocp.nlp import OCP

    with pytest.raises(BackendUnavailable, match="peers install acados"):
        make_backend(OCP(get_problem("lemniscate")), get_preset("acados-sqp"))


def test_cli_lists_peer_and_presets_as_unavailable(tmp_path):
    env = {"MPCBENCH_PEERS_DIR": str(tmp_path)}
    r = _cli(["peers", "list"], env)
    assert r.returncode == 0 and "acados" in r.stdout and "mpcbench peers install acados" in r.stdout
    r = _cli(["solvers"], env)
    assert r.returncode == 0
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("acados-sqp"))
    assert "no: " in line and "peers install acados" in line
    r = _cli(["peers", "install", "nosuch"], env)
    assert r.returncode == 2 and "expected one of acados" in r.stderr and "Traceback" not in r.stderr
    assert not list(tmp_path.iterdir())  # nothing written


def test_preset_mode_must_match_nlp_solver_type(lemniscate):
    from mpcbench.ocp.nlp import OCP

    bad = SolverPreset("x", "acados", options={"mode": "rti"}, native={"nlp_solver_type": "SQP"})
    with pytest.raises(ValueError, match="SQP_RTI"):
        Acados(OCP(lemniscate), bad)
    bad = SolverPreset("x", "acados", options={"mode": "sqp", "tol": 1e-8}, native={"nlp_solver_type": "SQP"})
    with pytest.raises(ValueError, match="unknown acados option"):
        Acados(OCP(lemniscate), bad)


def test_description_is_plain_data(lemniscate):
    """What crosses the casadi boundary is numbers and names only (no CasADi objects)."""
    from mpcbench.ocp.nlp import OCP

    ocp = OCP(lemniscate, "gp", 3)
    d = describe(ocp, get_preset("acados-rti").native)
    pickle.loads(pickle.dumps(d))
    blob = pickle.dumps(d)
    assert b"casadi" not in blob
    assert d["acados_options"]["qp_solver_cond_N"] == ocp.N  # "N" token resolved
    assert d["n_model_params"] == ocp.n_model_params and d["substeps"] == 1


# ---- with the peer -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def short_lemniscate():
    return get_problem("lemniscate").replace(duration=2.0)


@pytest.fixture(scope="module")
def gp_controller(short_lemniscate):
    """Offline GP-MPC (M = 20) with the ipopt preset; its OCP is shared with the peer backends."""
    if not OK:
        pytest.skip(WHY)
    from mpcbench.control.controllers import MpcController

    return MpcController(short_lemniscate, "offline-gp-mpc", get_preset("ipopt"), 20)


@needs_peer
def test_peer_dynamics_equal_mpcbench_at_random_points(gp_controller):
    ocp = gp_controller.ocp
    be = make_backend(ocp, get_preset("acados-rti"))
    try:
        rng = np.random.default_rng(7)
        n = 25
        X = rng.uniform(-2, 2, (n, ocp.nx))
        X[:, ocp.vehicle.vel_idx] = rng.uniform(-1, 1, (n, ocp.vehicle.nv)) * ocp.scale_x[ocp.vehicle.vel_idx]
        U = rng.uniform(-1, 1, (n, ocp.nu)) * ocp.problem.thrust_limit
        p = ocp.pack(X[0], np.zeros((ocp.N + 1, ocp.nx)), gp_controller.gp_params)
        pm = p[ocp.layout["Xs"].start :]
        ref = np.array([np.asarray(ocp.F(X[i], U[i], pm)).ravel() for i in range(n)])
        out = be.predict(X, U, pm)
        scale = np.max(np.abs(ref - X))  # size of one step's change
        assert np.max(np.abs(out["casadi"] - ref)) <= 1e-12 * max(1.0, np.max(np.abs(ref)))
        assert np.max(np.abs(out["acados"] - ref)) <= 1e-9 * max(1.0, scale)
        assert scale > 1e-3  # the points move: the comparison is not of constants
    finally:
        be.close()


@needs_peer
def test_peer_solution_cost_and_parameter_updates(gp_controller):
    """acados' cost (dt factor compensated) equals mpcbench's J; offline GP parameters go once."""
    ocp = gp_controller.ocp
    be = make_backend(ocp, get_preset("acados-sqp"))
    try:
        assert be.build_info["reused"] in (True, False)
        x = np.zeros(ocp.nx)
        p = ocp.pack(x, ocp.reference_window(0.0, 0.0), gp_controller.gp_params)
        from mpcbench.ocp.nlp import Iterate

        s1 = be.solve(p, Iterate(ocp.initial_guess(x)))
        s2 = be.solve(p, ocp.shift(s1.iterate, x))
        assert s1.status == "optimal" and s1.native_status == "ACADOS_SUCCESS"
        assert s1.info["gp_params_sent"] and not s2.info["gp_params_sent"]
        J = float(ocp.cost(s1.iterate.z, p))
        assert abs(s1.objective - J) <= 1e-9 * abs(J)
        r = ocp.residuals(s1.iterate.z, p)
        assert r["dynamics"] <= 1e-6 and r["bounds"] <= 1e-9
        assert set(s1.times) == {
            "acados_time_tot",
            "peer_python",
            "pipe",
            "acados_time_lin",
            "acados_time_sim",
            "acados_time_qp",
        }
        assert s1.times["acados_time_qp"] + s1.times["acados_time_lin"] <= s1.times["acados_time_tot"] * 1.01
        assert s1.info["peer_step_s"] >= s1.times["acados_time_tot"] > 0
        be2 = make_backend(ocp, get_preset("acados-sqp"))  # same OCP description: the compiled solver is reused
        assert be2.build_info["reused"] and be2.build_info["hash"] == be.build_info["hash"]
        be2.close()
    finally:
        be.close()


@needs_peer
def test_peer_build_error_is_reported(gp_controller):
    from mpcbench.backends.acados import PeerError

    bad = get_preset("acados-rti")
    bad = SolverPreset(bad.name, bad.backend, options=bad.options, native={**bad.native, "ext_fun_compile_flags": 5})
    with pytest.raises(PeerError, match="ext_fun_compile_flags"):  # checked by acados_template, not mpcbench
        Acados(gp_controller.ocp, bad)


@needs_peer
def test_acados_sqp_agrees_with_ipopt_on_recorded_steps(gp_controller):
    """Open-loop replay of ipopt's recorded steps (crosscheck's route), crosscheck's tolerances."""
    from mpcbench.control.crosscheck import CrossTolerance, record_reference, replay

    pb = gp_controller.problem
    ctl, res, recorded = record_reference(pb, "offline-gp-mpc", 20, get_preset("ipopt"), 20)
    out = replay(ctl, get_preset("acados-sqp"), recorded)
    tol = CrossTolerance()
    assert out["failed_samples"] == 0, out
    assert out["max_abs_du0_N"] <= tol.du0_rel_range * 2 * pb.thrust_limit, out
    assert out["max_dynamics_residual"] <= tol.dynamics and out["max_bound_violation"] <= tol.bounds, out
    assert out["rel_objective"] <= 1e-6, out


@needs_peer
def test_acados_rti_tracks_like_ipopt(gp_controller):
    from mpcbench.control.controllers import MpcController
    from mpcbench.control.simulate import simulate, summarize
    from mpcbench.control.crosscheck import CrossTolerance

    pb, tol = gp_controller.problem, CrossTolerance()
    gp_controller.reset()
    ref = summarize(pb, gp_controller, simulate(pb, gp_controller), 0.0)
    rti = MpcController(pb, "offline-gp-mpc", get_preset("acados-rti"), 20, ocp=gp_controller.ocp)
    res = summarize(pb, rti, simulate(pb, rti), 0.0)
    r, r_ref = res["metrics"]["pos_rmse"], ref["metrics"]["pos_rmse"]
    assert res["failures"] == 0, res["statuses"]
    assert abs(r - r_ref) <= max(tol.rti_rmse_rel * r_ref, tol.rti_rmse_abs), (r, r_ref)


@needs_peer
def test_acados_sqp_closed_loop_u0_agrees_with_ipopt(gp_controller):
    """Both closed loops on the short lemniscate: every step's u0 within crosscheck's tolerance."""
    from mpcbench.control.controllers import MpcController
    from mpcbench.control.simulate import simulate
    from mpcbench.control.crosscheck import CrossTolerance

    pb = gp_controller.problem
    gp_controller.reset()
    la = simulate(pb, gp_controller)
    peer = MpcController(pb, "offline-gp-mpc", get_preset("acados-sqp"), 20, ocp=gp_controller.ocp)
    lb = simulate(pb, peer)
    assert all(r["status"] == "optimal" for r in lb.records), {r["status"] for r in lb.records}
    assert len(lb.U) == pb.steps == 40
    assert np.max(np.abs(la.U - lb.U)) <= CrossTolerance().du0_rel_range * 2 * pb.thrust_limit
