"""The structure-exploiting solvers CasADi ships: FATROP (NLP) and HPIPM (QP), both in stage order.

Independent references: IPOPT on the same NLP (FATROP's primal and multipliers, after the
permutation and the sign flip of the gaps are undone), ProxQP and OSQP at tight settings on the
same QP (HPIPM's step and duals), and the stationarity of the QP's KKT system in dense algebra.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from mpcbench.backends import make_backend
from mpcbench.backends.base import SolverPreset, StepSolution
from mpcbench.backends.presets import get_preset
from mpcbench.backends.qp import NATIVE, make_adapter
from mpcbench.backends.fatrop import DEFAULT_NATIVE as FATROP_NATIVE
from mpcbench.backends.qp.hpipm import Structure
from mpcbench.control.controllers import MpcController
from mpcbench.errors import ProblemError
from mpcbench.ocp.nlp import Iterate
from mpcbench.backends.presets import load_preset
from mpcbench.spec.catalog import get_problem


@pytest.fixture(scope="module", params=[("nominal-mpc", None), ("offline-gp-mpc", 10)], ids=["nominal", "gp-M10"])
def step(request):
    """One lemniscate step 0.3 s in, warm start = IPOPT's shifted previous solution: (ocp, p, guess, ipopt's)."""
    controller, M = request.param
    pb = get_problem("lemniscate")
    ctl = MpcController(pb, controller, get_preset("ipopt"), M)
    ocp, ipopt = ctl.ocp, ctl.backend
    x = np.array(pb.initial_state, float)
    x[0] += 0.05
    t = 0.3
    p0 = ctl_pack(ctl, x, t - pb.dt)
    prev = ipopt.solve(p0, Iterate(ocp.initial_guess(x)))
    x1 = prev.X[1]
    p = ctl_pack(ctl, x1, t)
    guess = ocp.shift(prev.iterate, x1)
    return ocp, p, guess, ipopt.solve(p, guess)


# not a shipped preset (FATROP stalls on circle-2, see docs/presets.md): the backend's explicit defaults
FATROP = SolverPreset(
    "fatrop", "fatrop", "FATROP on the shared NLP in stage order", {"warm_start": "primal"}, dict(FATROP_NATIVE)
)


def ctl_pack(ctl, x, t):
    ocp = ctl.ocp
    xr = ocp.reference_window(t, x[ocp.vehicle.yaw_idx])
    return ocp.pack(x, xr, ctl.gp_params if ocp.model == "gp" else None)


def test_fatrop_equals_ipopt_on_one_step(step):
    ocp, p, guess, ref = step
    assert ref.status == "optimal"
    sol: StepSolution = make_backend(ocp, FATROP).solve(p, guess)
    # nominal: FATROP's dual infeasibility stalls near 1e-6 after iteration 9 and it stops at an acceptable
    # point (iteration 37, StopAtAcceptablePoint -> "inaccurate", usable); M = 10: Success in 10
    assert sol.status in ("optimal", "inaccurate") and sol.usable, (sol.native_status, sol.iterations)
    limit = ocp.problem.thrust_limit
    # both interior point to 1e-8 (FATROP's error is its own scaled measure): measured 1.2e-4 N apart on
    # lemniscate; the cross-check's converged tolerance is 1e-4 of the thrust range (1.2e-2 N here)
    assert np.max(np.abs(sol.U - ref.U)) <= 1e-5 * 2 * limit, np.max(np.abs(sol.U - ref.U))
    assert abs(sol.objective - ref.objective) <= 1e-6 * max(1.0, abs(ref.objective))
    res = ocp.residuals(sol.iterate.z, p)
    assert res["dynamics"] <= 1e-8 and res["bounds"] <= 1e-6, res  # crosscheck's bound tolerance [N, m/s]
    # multipliers back in the OCP's order and signs (the warm start of an IPOPT that takes over)
    lam_ref, lam = ref.iterate.lam_g, sol.iterate.lam_g
    scale = max(1.0, float(np.max(np.abs(lam_ref))))
    assert np.max(np.abs(lam - lam_ref)) <= 1e-4 * scale, np.max(np.abs(lam - lam_ref))
    assert np.max(np.abs(-lam - lam_ref)) > 1e-2 * scale  # a wrong sign would be caught
    assert np.max(np.abs(sol.iterate.lam_z - ref.iterate.lam_z)) <= 1e-4 * scale


def test_fatrop_flags_map_to_statuses(step):
    """FATROP's own return flag is read (CasADi's return_status only says success or not)."""
    ocp, p, guess, _ = step
    short = SolverPreset("fatrop-2", "fatrop", "", FATROP.options, {**FATROP.native, "max_iter": 2})
    sol = make_backend(ocp, short).solve(p, Iterate(ocp.initial_guess(p[ocp.layout["x0"]])))
    assert (sol.status, sol.native_status) == ("max_iter", "MaxIterExceeded")
    assert not sol.usable


def test_fatrop_preset_is_validated_against_fatrop_itself(tmp_path):
    bad = tmp_path / "fatrop-bad.toml"
    bad.write_text('name = "fatrop-bad"\nbackend = "fatrop"\n[native]\ntolerence = 1e-8\n')
    with pytest.raises(ProblemError, match="tolerance"):  # the did-you-mean names FATROP's own option
        load_preset(bad)
    bad.write_text('name = "fatrop-bad"\nbackend = "fatrop"\n[options]\nwarm_start = "primal-dual"\n')
    with pytest.raises(ProblemError, match="warm_start"):
        load_preset(bad)


def _qp(ocp, z, p):
    grad, g, Jg = ocp.linearization(z, p)
    b = ocp.bounded
    return (
        np.asarray(grad).ravel(),
        np.asarray(Jg.nonzeros()).ravel(),
        -np.asarray(g).ravel(),
        ocp.lbz[b] - z[b],
        ocp.ubz[b] - z[b],
    )


@pytest.fixture(scope="module")
def compiling(tmp_path_factory):
    """C compilation on (the suite runs with MPCBENCH_COMPILE=never) into a private cache: hpipm's
    interface "c" (its small C library, compiled once)."""
    old = {k: os.environ.get(k) for k in ("MPCBENCH_COMPILE", "MPCBENCH_COMPILE_CACHE")}
    os.environ.pop("MPCBENCH_COMPILE", None)
    os.environ["MPCBENCH_COMPILE_CACHE"] = str(tmp_path_factory.mktemp("hpipm-c"))
    from mpcbench.backends.qp import hpipm_c

    if hpipm_c.library()[0] is None:
        pytest.skip(f"hpipm's C interface cannot be built: {hpipm_c.library()[1]}")
    yield
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.mark.parametrize(
    "settings",
    [{"mode": "speed_abs"}, {}, {"interface": "casadi"}],
    ids=["c-speed_abs", "c-robust", "casadi-robust"],
)
def test_hpipm_qp_equals_proxqp_and_osqp_tight(step, compiling, settings):
    """The RTI QP of the step (linearised at the warm start) and the cold-start QP, twice on one adapter
    (a stale value or state from the previous call would show): HPIPM's C API (workspaces kept across
    the calls, only the bounded variables boxed) in ROBUST (TIGHT's mode) and in SPEED_ABS, and CasADi's
    conic plugin. SPEED_ABS has no iterative refinement: measured |dx| 2e-6 at tolerance 1e-12 (ROBUST
    1e-9), hence its bound 1e-5."""
    ocp, p, guess, _ = step
    args = (ocp.H, ocp.Jg_rows, ocp.Jg_cols, ocp.ng, ocp.bounded)
    hp = make_adapter("hpipm", "native", *args, {**NATIVE["hpipm"].TIGHT, **settings})
    st = hp.structure
    assert (st.N, st.nx, st.nu) == (ocp.N, ocp.nx, ocp.nu)
    for z in (guess.z, ocp.initial_guess(p[ocp.layout["x0"]]), guess.z):
        qp = _qp(ocp, z, p)
        r = hp.solve(*qp)
        assert r.info["interface"] == settings.get("interface", "c")
        refs = [make_adapter(n, "native", *args, NATIVE[n].TIGHT).solve(*qp) for n in ("proxqp", "osqp")]
        assert r.status == "optimal" and all(x.status == "optimal" for x in refs), r.native_status
        tol = 1e-5 if settings.get("mode") == "speed_abs" else 1e-7
        for ref in refs:
            assert np.max(np.abs(r.x - ref.x)) <= tol, np.max(np.abs(r.x - ref.x))
            assert np.max(np.abs(r.y - ref.y)) <= 100 * tol * max(1.0, np.max(np.abs(ref.y)))
        last = hp.last_qp()  # the QP as handed over, in the OCP's order: its KKT residual at HPIPM's solution
        stat = last["P"] @ r.x + last["q"] + last["A"].T @ r.y
        assert np.max(np.abs(stat)) <= 1e-6 * max(1.0, np.max(np.abs(r.y))), np.max(np.abs(stat))


def test_hpipm_c_reports_max_iter_and_falls_back_recorded(step, compiling, monkeypatch):
    """HPIPM's own status through the C API (iter_max 2: MAX_ITER); without a compiler, interface "c"
    runs CasADi's plugin and says so in each result."""
    ocp, p, guess, _ = step
    args = (ocp.H, ocp.Jg_rows, ocp.Jg_cols, ocp.ng, ocp.bounded)
    qp = _qp(ocp, guess.z, p)
    r = make_adapter("hpipm", "native", *args, {"iter_max": 2}).solve(*qp)
    assert (r.status, r.native_status, r.iterations) == ("max_iter", "MAX_ITER", 2)
    monkeypatch.setenv("MPCBENCH_COMPILE", "never")
    r = make_adapter("hpipm", "native", *args).solve(*qp)
    assert r.status == "optimal" and r.info["interface"] == "casadi" and "MPCBENCH_COMPILE" in r.info["fallback"]


def test_hpipm_rejects_a_pattern_without_the_stage_structure(step):
    ocp = step[0]
    rows, cols = list(ocp.Jg_rows), list(ocp.Jg_cols)
    Structure(ocp.nz, rows, cols, ocp.ng, ocp.H)  # the OCP's own pattern is accepted
    # one extra entry: a stage-1 gap depending on x_3 (two stages ahead)
    r, c = 2 * ocp.nx, 3 * ocp.nx
    with pytest.raises(ValueError, match=rf"Aeq entry \({r}, {c}\) is outside the stage blocks"):
        make_adapter("hpipm", "native", ocp.H, rows + [r], cols + [c], ocp.ng, ocp.bounded)


def test_hpipm_flags_a_step_that_reaches_its_artificial_box(step):
    """CasADi boxes every variable at +-inf; a solution near that box is not returned as optimal (the C
    interface has no such box: it solves the same QP optimal)."""
    ocp, p, guess, _ = step
    args = (ocp.H, ocp.Jg_rows, ocp.Jg_cols, ocp.ng, ocp.bounded)
    q, Av, beq, lb, ub = _qp(ocp, guess.z, p)
    beq = beq.copy()
    beq[0] = 50.0  # x_0 north 50 m from the measurement: a free position step of 50 (scaled: m)
    casadi = {"interface": "casadi", "mode": "robust"}
    assert make_adapter("hpipm", "native", *args, casadi).solve(q, Av, beq, lb, ub).status == "optimal"
    r = make_adapter("hpipm", "native", *args, {**casadi, "inf": 60.0}).solve(q, Av, beq, lb, ub)
    assert r.status == "numerical_error" and "box" in r.native_status, (r.status, r.native_status)


def test_hpipm_c_solves_the_step_the_casadi_box_stops(step, compiling):
    """The same 50 m step through the C interface: no artificial box, optimal, and equal to ProxQP's."""
    ocp, p, guess, _ = step
    args = (ocp.H, ocp.Jg_rows, ocp.Jg_cols, ocp.ng, ocp.bounded)
    q, Av, beq, lb, ub = _qp(ocp, guess.z, p)
    beq = beq.copy()
    beq[0] = 50.0
    r = make_adapter("hpipm", "native", *args, {"mode": "robust"}).solve(q, Av, beq, lb, ub)
    ref = make_adapter("proxqp", "native", *args, NATIVE["proxqp"].TIGHT).solve(q, Av, beq, lb, ub)
    assert r.status == "optimal" and r.info["interface"] == "c", r.native_status
    assert np.max(np.abs(r.x - ref.x)) <= 1e-6 * max(1.0, np.max(np.abs(ref.x))), np.max(np.abs(r.x - ref.x))
