"""The ipopt-plain -> ipopt ladder: each rung changes one declared factor, and the warm-started
ipopt-plain solves the same NLP to the same closed loop as the cold-started one."""

import numpy as np
import pytest

from mpcbench.control.run import run_config
from mpcbench.studies import speed_targets as sp
from mpcbench.backends.presets import get_preset
from mpcbench.spec.catalog import get_problem
from mpcbench.control.crosscheck import CrossTolerance


def _record(name):
    p = get_preset(name)
    from mpcbench.backends.ipopt import DEFAULT_NATIVE

    native = {**DEFAULT_NATIVE, **p.native}
    if p.options.get("warm_start") in ("none", "primal"):  # as the backend sets it (no duals to start from)
        native["warm_start_init_point"] = "no"
    return p.backend, {
        **{f"options.{k}": v for k, v in p.options.items()},
        **{f"native.{k}": v for k, v in native.items()},
    }


def test_each_rung_changes_only_its_declared_factor():
    names = [n for n, _, _ in sp.IPOPT_LADDER]
    assert names[0] == "ipopt-plain-cold" and names[-1] == "ipopt" and "ipopt-plain" in names
    for (a, _, _), (b, what, keys) in zip(sp.IPOPT_LADDER, sp.IPOPT_LADDER[1:]):
        (ba, ra), (bb, rb) = _record(a), _record(b)
        assert ba == bb == "ipopt"
        diff = {k for k in set(ra) | set(rb) if ra.get(k) != rb.get(k)}
        assert diff == set(keys), (a, b, what, diff)


def test_warm_started_ipopt_plain_reaches_the_cold_solution():
    pb = get_problem("lemniscate").replace(duration=0.5)  # 10 steps
    warm, wlog, _ = run_config(pb, "offline-gp-mpc", "ipopt-plain", support_size=10)
    cold, clog, _ = run_config(pb, "offline-gp-mpc", "ipopt-plain-cold", support_size=10)
    assert warm["failures"] == cold["failures"] == 0
    # the same NLP solved to tol 1e-8 from two starting points: the same inputs to the cross-check's tolerance
    # for converged backends (|du| <= 1e-4 of the thrust range; with R = 1e-6 the inputs are loosely
    # determined by the cost, the states tightly), hence the same states
    tol_u = CrossTolerance().du0_rel_range * 2 * pb.thrust_limit
    assert np.max(np.abs(wlog.U - clog.U)) <= tol_u
    assert np.max(np.abs(wlog.X - clog.X)) < 1e-4  # [m, rad, m/s, rad/s] after 10 steps
    # and the start is really used: from the shifted solution IPOPT needs fewer iterations after step 0
    it_w = [r["iterations"] for r in wlog.records[1:]]
    it_c = [r["iterations"] for r in clog.records[1:]]
    assert sum(it_w) < sum(it_c), (it_w, it_c)
    assert warm["metrics"]["pos_rmse"] == pytest.approx(cold["metrics"]["pos_rmse"], abs=1e-6)


def test_stage_derivatives_solve_the_same_nlp_as_casadis_own():
    """The rung ipopt-interp -> ipopt-stages changes only whose derivatives IPOPT gets: the closed loops
    agree to the cross-check's tolerance for converged backends, and the settings say which ran."""
    pb = get_problem("lemniscate").replace(duration=0.5)  # 10 steps
    a, alog, _ = run_config(pb, "offline-gp-mpc", "ipopt-interp", support_size=10)
    b, blog, _ = run_config(pb, "offline-gp-mpc", "ipopt-stages", support_size=10)
    assert a["failures"] == b["failures"] == 0
    tol_u = CrossTolerance().du0_rel_range * 2 * pb.thrust_limit
    assert np.max(np.abs(alog.U - blog.U)) <= tol_u
    assert np.max(np.abs(alog.X - blog.X)) < 1e-6


def test_compiled_needs_the_stage_derivatives():
    from mpcbench.backends.base import SolverPreset
    from mpcbench.backends.ipopt import Ipopt

    bad = SolverPreset("x", "ipopt", "", {"compiled": True, "derivatives": "casadi"}, {})
    assert Ipopt.preset_problems(bad)[0][0] == "options.derivatives"
