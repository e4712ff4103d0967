"""The whole control step in generated C (`rti-daqp-c`, mpcbench/backends/cstep) against the Python path.

The independent reference is `rti-daqp` on the interpreted path (the suite's ``MPCBENCH_COMPILE=never``):
the same RTI step written in Python/numpy with the CasADi VM (the controller's shift and reference
window, `Sqp._solve_rti`, the DAQP adapter's condensing and recovery, DAQP through its Python wheel).
Only the C step is compiled, into one private cache for the run (DAQP's archive is built once). The C step must give the same closed loop to 1e-9 N in the applied thrusts on every
shipped scenario, the same statuses and fallbacks; where the QP fails (an iteration limit of 1) both
must apply the same shifted plan.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os

import numpy as np
import pytest

from mpcbench.backends.base import SolverPreset
from mpcbench.control.controllers import MpcController
from mpcbench.control.simulate import simulate
from mpcbench.backends.presets import get_preset
from mpcbench.spec.catalog import entries, get_problem

TOL_N = 1e-9  # [N] the closed loops' largest thrust difference
SHIPPED = sorted(entries("problems"))
CACHE = ""  # the module's compile cache (set by the fixture)


@pytest.fixture(scope="module", autouse=True)
def _cstep_cache(tmp_path_factory):
    """One compile cache for this module's session: under xdist the tests are spread over the workers
    (tests/conftest.py `_scope`), which share it (the run's base temporary directory; a library is renamed
    into place whole, so a concurrent build of the same one is safe). Never the user's cache, nor another
    session's: every library and DAQP's archive are built once per run."""
    global CACHE
    if os.environ.get("PYTEST_XDIST_WORKER"):
        shared = tmp_path_factory.getbasetemp().parent / "cstep-cache"
        shared.mkdir(exist_ok=True)
        CACHE = str(shared)
    else:
        CACHE = str(tmp_path_factory.mktemp("cstep-cache"))
    yield


@contextlib.contextmanager
def compiling():
    """Compilation on (the suite runs with MPCBENCH_COMPILE=never) into the module's private cache."""
    old = {k: os.environ.get(k) for k in ("MPCBENCH_COMPILE", "MPCBENCH_COMPILE_CACHE")}
    os.environ.pop("MPCBENCH_COMPILE", None)
    os.environ["MPCBENCH_COMPILE_CACHE"] = CACHE
    try:
        from mpcbench.ocp.codegen import compiler

        if compiler()[0] is None:
            pytest.skip("no C compiler: the C step cannot be built")
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _pair(problem, controller, M, py="rti-daqp", c="rti-daqp-c", duration=1.0):
    pb = problem.replace(duration=duration)
    py_pre = py if isinstance(py, SolverPreset) else get_preset(py)
    c_pre = c if isinstance(c, SolverPreset) else get_preset(c)
    a = MpcController(pb, controller, py_pre, M)  # interpreted (the suite's MPCBENCH_COMPILE=never)
    with compiling():
        b = MpcController(pb, controller, c_pre, M, ocp=a.ocp)
    try:
        return pb, a, b, simulate(pb, a), simulate(pb, b)
    finally:
        a.backend.close()
        b.backend.close()


def _same_loop(la, lb, tol=TOL_N):
    du = float(np.abs(la.U - lb.U).max())
    assert du <= tol, f"max |dU| = {du:.3g} N"
    assert [r["status"] for r in la.records] == [r["status"] for r in lb.records]
    assert [r["fallback"] for r in la.records] == [r["fallback"] for r in lb.records]
    assert [r["native_status"] for r in la.records] == [r["native_status"] for r in lb.records]
    for ra, rb in zip(la.records, lb.records):
        if ra["status"] in ("optimal", "inaccurate"):
            assert rb["objective"] == pytest.approx(ra["objective"], rel=1e-9, abs=1e-12)
    return du


@pytest.mark.parametrize("name", SHIPPED)
def test_closed_loop_equals_python_every_scenario(name):
    """Nominal MPC, 1 s of every shipped scenario (its reference, limits, plant and disturbance): same
    thrusts, statuses, objectives."""
    _, _, b, la, lb = _pair(get_problem(name), "nominal-mpc", None)
    assert b.backend.cstep is not None and b.backend.settings()["cstep"]["compiled"]
    _same_loop(la, lb)


@pytest.mark.parametrize("name", ["lemniscate", "circle-2", "lemniscate-tv-offset", "l-shape-logged"])
def test_closed_loop_equals_python_offline_gp(name):
    """Offline GP-MPC (M = 10), 1 s: the GP posterior mean inside the C step's linearisation."""
    _, _, b, la, lb = _pair(get_problem(name), "offline-gp-mpc", 10)
    assert b.backend.cstep is not None and b.backend.settings()["cstep"]["compiled"]
    assert all("t_linearize" in r for r in lb.records)
    _same_loop(la, lb)


@pytest.mark.parametrize("controller", ["nominal-mpc", "online-gp-mpc"])
def test_closed_loop_equals_python_nominal_and_online(controller):
    """Nominal MPC (no model parameters) and online GP-MPC (the window update in Python, the new GP
    parameters passed to the C step each sample) on lemniscate, 1 s. Online GP-MPC is held to 1e-8 N,
    not 1e-9: measured 1.02e-9 N over these 20 steps (offline GP-MPC: ~3e-11); the online GP's data are
    the closed loop's own states, so the paths' round-off (~1e-13 in x) enters its alpha, whose solve
    with nearby consecutive samples amplifies it."""
    M = 25 if controller == "online-gp-mpc" else None
    _, _, _, la, lb = _pair(get_problem("lemniscate"), controller, M, duration=1.0)
    _same_loop(la, lb, tol=1e-8 if controller == "online-gp-mpc" else TOL_N)


def test_qp_failures_fall_back_like_python():
    """DAQP limited to 10 iterations (circle-2's QPs take 5-12 there) fails on the later steps: both paths record the
    same statuses and apply the same shifted plans (the fallback and the prediction reset are in the C step)."""

    def limited(name):
        pre = get_preset(name)
        return dataclasses.replace(pre, name=f"{name}-iter10", native={**pre.native, "iter_limit": 10})

    _, _, _, la, lb = _pair(get_problem("circle-2"), "nominal-mpc", None, limited("rti-daqp"), limited("rti-daqp-c"))
    fb = [r["fallback"] for r in la.records]
    assert any(fb) and not all(fb), "the check needs both failed and solved steps"
    assert {r["status"] for r in lb.records if r["fallback"]} == {"max_iter"}
    _same_loop(la, lb)


def test_snapshot_restore_and_shift():
    """The real-time emulator's hooks (`snapshot`, `restore`, `rt_shift`) do what the Python path's do:
    the same sequence of steps, restores and shifts gives the same thrusts; `rt_shift` applies the plan's
    row 1, and nothing without a plan."""
    pb = get_problem("lemniscate").replace(duration=1.0)
    x = np.asarray(pb.initial_state, float)

    def sequence(preset):
        if preset.endswith("-c"):
            with compiling():
                ctl = MpcController(pb, "nominal-mpc", get_preset(preset))
        else:
            ctl = MpcController(pb, "nominal-mpc", get_preset(preset))
        try:
            out = [ctl.rt_shift(x)]
            out.append(ctl.step(0, 0.0, x)[0])
            snap = ctl.snapshot()
            out.append(ctl.step(1, pb.dt, x + 0.01)[0])
            ctl.restore(snap)  # the late result dropped: the plan of step 0 again (the prediction is not rolled back)
            out.append(ctl.step(1, pb.dt, x + 0.01)[0])
            ctl.restore(snap)
            out.append(ctl.rt_shift(x))
            out.append(ctl.step(2, 2 * pb.dt, x + 0.02)[0])
            return out
        finally:
            ctl.backend.close()

    a, b = sequence("rti-daqp"), sequence("rti-daqp-c")
    assert a[0] is None and b[0] is None
    for ua, ub in zip(a[1:], b[1:]):
        assert float(np.abs(ua - ub).max()) <= TOL_N


def test_soft_bounds_and_wrong_options_are_refused():
    from mpcbench.errors import UserError

    pb = dataclasses.replace(get_problem("lemniscate"), velocity_slack=500.0)
    with compiling(), pytest.raises(UserError, match="soft velocity bounds"):
        MpcController(pb, "nominal-mpc", get_preset("rti-daqp-c"))
    from mpcbench.backends.sqp import Sqp

    pre = get_preset("rti-daqp-c")
    bad = dataclasses.replace(pre, options={**pre.options, "mode": "sqp"})
    assert Sqp.preset_problems(bad)[0][0] == "options.mode"


def test_crosscheck_passes_the_c_step():
    """`crosscheck` on the C step (compiled): its replayed solves (the Python path) and its closed loop
    (the C step) pass against the ipopt reference, with no failed step."""
    from mpcbench.control.crosscheck import crosscheck

    pb = get_problem("circle-2").replace(duration=1.0)
    with compiling():
        res = crosscheck(pb, "nominal-mpc", None, samples=5, presets=["rti-daqp-c"])
    b = res["backends"]["rti-daqp-c"]
    assert b["passed"] and b["mode"] == "rti", b.get("reason")
    assert b["closed_loop"]["failures"] == 0 and b["closed_loop"]["pos_rmse"] > 0


def _hpipm_reference():
    """rti-hpipm (the Python RTI step: the controller's shift and reference window, the QP's assembly, HPIPM's
    C API through `hpipm_c`, the recovery, the fallback) with the compiled linearisation, the same generated C
    as the C step's. Not the interpreted one: HPIPM's interior point stops at residuals of 1e-8, and the
    ~1e-13 by which CasADi's VM and the generated code differ changes its iterates; measured against the
    interpreted path: max |du| 3.8e-8 N (l-shape, N = 20) to 2.4e-3 N (circle-2, offline GP) over 1 s loops,
    against 0 (bitwise equal) with the compiled linearisation."""
    return get_preset("rti-hpipm")


def _pair_hpipm(problem, controller, M, duration=1.0):
    pb = problem.replace(duration=duration)
    with compiling():
        a = MpcController(pb, controller, _hpipm_reference(), M)
        assert a.backend.adapter.interface == "c"
        b = MpcController(pb, controller, get_preset("rti-hpipm-c"), M, ocp=a.ocp)
    try:
        return b, simulate(pb, a), simulate(pb, b)
    finally:
        a.backend.close()
        b.backend.close()


@pytest.mark.parametrize(
    "name,controller,M,N",
    [
        ("lemniscate", "offline-gp-mpc", 10, None),
        ("circle-2", "offline-gp-mpc", 10, None),
        ("l-shape", "nominal-mpc", None, 20),
        ("lemniscate-tv-offset", "nominal-mpc", None, None),
    ],
)
def test_hpipm_c_step_equals_rti_hpipm(name, controller, M, N):
    """`rti-hpipm-c` (the whole step in C, HPIPM's OCP-QP through its C API inside it) against `rti-hpipm`
    (the Python RTI step around the same generated linearisation and HPIPM interface): the same thrusts to 1e-9 N,
    statuses, fallbacks, HPIPM's return names and objectives, at the paper's N = 5 and at N = 20."""
    pb = get_problem(name)
    if N is not None:
        pb = pb.replace(horizon=N)
    b, la, lb = _pair_hpipm(pb, controller, M)
    st = b.backend.settings()["cstep"]
    assert st["compiled"] and "hpo_solve" in st["functions"] and "hpipm_ocp.c" in st["flags"]
    assert {r["native_status"] for r in lb.records} <= {"SUCCESS", "MAX_ITER", "MIN_STEP", "NAN_SOL", "INCONS_EQ"}
    _same_loop(la, lb)


def test_hpipm_c_step_refusals():
    """step = 'c' takes DAQP or HPIPM on its C API only: each other choice names its key."""
    from mpcbench.backends.sqp import Sqp

    pre = get_preset("rti-hpipm-c")
    osqp = dataclasses.replace(pre, options={**pre.options, "qp_solver": "osqp"}, native={})
    assert Sqp.preset_problems(osqp)[0][0] == "options.qp_solver"
    casadi = dataclasses.replace(pre, native={**pre.native, "interface": "casadi"})
    assert Sqp.preset_problems(casadi)[0][0] == "native.interface"
    assert Sqp.preset_problems(pre) == []
    py = get_preset("rti-hpipm")  # the compiler flags are the C step's only
    assert Sqp.preset_problems(dataclasses.replace(py, options={**py.options, "march_native": True}))[0][0] == (
        "options.march_native"
    )
    flags = dataclasses.replace(pre, options={**pre.options, "c_optimize": "-O3", "march_native": True})
    assert Sqp.preset_problems(flags) == []


def test_crosscheck_passes_the_hpipm_c_step():
    """`crosscheck` on `rti-hpipm-c` (compiled) against ipopt: pass, no failed step."""
    from mpcbench.control.crosscheck import crosscheck

    pb = get_problem("circle-2").replace(duration=1.0)
    with compiling():
        res = crosscheck(pb, "offline-gp-mpc", 10, samples=5, presets=["rti-hpipm-c"])
    b = res["backends"]["rti-hpipm-c"]
    assert b["passed"] and b["mode"] == "rti", b.get("reason")
    assert b["closed_loop"]["failures"] == 0 and b["closed_loop"]["pos_rmse"] > 0


@pytest.mark.parametrize("N,qp_name", [(5, "daqp"), (20, "hpipm")])
def test_auto_c_step_chooses_by_the_c_steps_crossover(N, qp_name):
    """`rti-auto-c` compiles DAQP in up to N = AUTO_C_DAQP_MAX_N (19) and HPIPM above, and runs the closed loop of
    the preset it chose with that solver's defaults: equal to it to 1e-9 N (nominal MPC, lemniscate, 1 s)."""
    from mpcbench.backends import qp

    assert qp.AUTO_C_DAQP_MAX_N == 19 and qp.auto_solver(19, c_step=True) == "daqp"
    assert qp.auto_solver(20, c_step=True) == "hpipm" and qp.auto_solver(8) == "hpipm"
    pb = get_problem("lemniscate").replace(horizon=N, duration=1.0)
    chosen = get_preset(f"rti-{qp_name}-c")
    same = dataclasses.replace(chosen, name=f"rti-{qp_name}-c-defaults", native={})  # auto: the solver's defaults
    with compiling():
        a = MpcController(pb, "nominal-mpc", get_preset("rti-auto-c"))
        b = MpcController(pb, "nominal-mpc", same, ocp=a.ocp)
    try:
        st = a.backend.settings()["cstep"]
        assert st["qp_solver"] == qp_name and ("hpo_solve" in st["functions"]) == (qp_name == "hpipm")
        _same_loop(simulate(pb, a), simulate(pb, b))
    finally:
        a.backend.close()
        b.backend.close()
