"""The acados peer's shipped variants (solvers/acados-rti*.toml, solvers/acados-sqp*.toml).

Without the peer: every variant loads, its name follows the ``acados-rti`` / ``acados-sqp`` prefix
rule its mode implies, and a bad value of each option mpcbench checks is a one-line error naming
the file, the key and what was expected. With the peer: each variant's short closed loop agrees
with an independent reference step by step:

- RTI variants against ``rti-daqp`` (mpcbench's own Gauss-Newton RTI with an exact active-set QP;
  the same algorithm). Limit 1e-3 N on every u0 (range +-60 N): the HPIPM variants solve their
  QPs to 1e-10 and measured up to 3.4e-4 N over these 40 steps, qpOASES 3e-11 N; the cross-check's
  converged limit is 0.012 N. Variants at acados-rti's QP tolerance (1e-6) measured 0.029 N: 0.05 N.
- SQP variants against ``acados-sqp`` (the same NLP, KKT residuals <= 1e-8 on both sides):
  limit 1e-4 N, a hundredth of the cross-check's.
- The Cython interface gives the same iterates as ctypes (the same C solver): 1e-12 N.
"""

import re

import numpy as np
import pytest

from mpcbench import peers
from mpcbench.backends.acados import cond_n
from mpcbench.backends.presets import load_preset
from mpcbench.errors import ProblemError
from mpcbench.backends.presets import get_preset
from mpcbench.spec.catalog import get_problem
from mpcbench.backends.presets import all_preset_names

OK, WHY, _ = peers.status("acados")
needs_peer = pytest.mark.skipif(not OK, reason=WHY)
VARIANTS = [n for n in all_preset_names(include_generated=False) if n.startswith("acados-")]
RTI = [n for n in VARIANTS if n.startswith("acados-rti") and n != "acados-rti"]
SQP = [n for n in VARIANTS if n.startswith("acados-sqp") and n != "acados-sqp"]


# ---- without the peer -----------------------------------------------------------------------------
def test_variants_load_and_follow_the_name_rule():
    assert len(RTI) >= 8 and len(SQP) >= 3, VARIANTS
    for name in VARIANTS:
        p = get_preset(name)
        assert p.backend == "acados"
        mode = p.options.get("mode")
        assert name.startswith("acados-rti" if mode == "rti" else "acados-sqp"), (name, mode)
        assert p.native["nlp_solver_type"] == ("SQP_RTI" if mode == "rti" else "SQP")
    kinds = {(get_preset(n).native["qp_solver"], get_preset(n).native["hpipm_mode"]) for n in VARIANTS}
    assert {
        ("PARTIAL_CONDENSING_HPIPM", "BALANCE"),
        ("PARTIAL_CONDENSING_HPIPM", "SPEED_ABS"),
        ("FULL_CONDENSING_HPIPM", "SPEED_ABS"),
    } <= kinds
    assert any(get_preset(n).native["qp_solver"] == "FULL_CONDENSING_QPOASES" for n in RTI + SQP)
    assert any(get_preset(n).options.get("dynamics") == "discrete" for n in RTI)
    assert any(get_preset(n).options.get("interface") == "cython" for n in RTI)


def test_cond_n_tokens():
    assert cond_n("N", 5) == 5 and cond_n(3, 5) == 3
    assert cond_n("N/2", 5) == 3 and cond_n("N/2", 40) == 20 and cond_n("N/10", 5) == 1
    for bad in (0, -1, True, 1.5, "N/0", "N/", "M", "N/x", "2"):
        assert cond_n(bad, 5) is None, bad


BASE = open(get_preset("acados-rti").source, encoding="utf-8").read()


@pytest.mark.parametrize(
    ("old", "new", "key", "expected"),
    [
        ('mode = "rti"', 'mode = "rti"\ninterface = "cffi"', "options.interface", "one of 'ctypes', 'cython'"),
        ('mode = "rti"', 'mode = "rti"\ndynamics = "irk"', "options.dynamics", "one of 'erk', 'discrete'"),
        ('mode = "rti"', 'mode = "rti"\nwarm_start_first_qp = 1', "options.warm_start_first_qp", "true or false"),
        ('hpipm_mode = "BALANCE"', 'hpipm_mode = "FAST"', "native.hpipm_mode", "'SPEED_ABS'"),
        (
            'qp_solver = "PARTIAL_CONDENSING_HPIPM"',
            'qp_solver = "FULL_CONDENSING_DAQP"',
            "native.qp_solver",
            "'FULL_CONDENSING_QPOASES'",
        ),
        ('qp_solver_cond_N = "N"', "qp_solver_cond_N = 0", "native.qp_solver_cond_N", '"N/k"'),
        ('qp_solver_cond_N = "N"', 'qp_solver_cond_N = "half"', "native.qp_solver_cond_N", "a positive integer"),
        ("qp_solver_warm_start = 0", "qp_solver_warm_start = 3", "native.qp_solver_warm_start", "one of 0, 1, 2"),
        (
            "print_level = 0",
            'print_level = 0\nintegrator_type = "DISCRETE"',
            "native.integrator_type",
            "options.dynamics",
        ),
        ('nlp_solver_type = "SQP_RTI"', 'nlp_solver_type = "SQP"', "native.nlp_solver_type", "'SQP_RTI'"),
    ],
)
def test_bad_variant_option_names_file_key_and_expectation(tmp_path, old, new, key, expected):
    text = re.sub(r"^" + re.escape(old) + r".*$", new, BASE, count=1, flags=re.M)
    assert text != BASE
    path = tmp_path / "acados-rti.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ProblemError) as exc:
        load_preset(path)
    msg = str(exc.value)
    assert str(path) in msg and key in msg and expected in msg, msg
    assert "\n" not in msg


# ---- with the peer -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def loops():
    """Short lemniscate (2 s, 40 steps), offline GP-MPC at M = 20; closed loops cached by preset name."""
    if not OK:
        pytest.skip(WHY)
    from mpcbench.control.controllers import MpcController
    from mpcbench.control.simulate import simulate

    pb = get_problem("lemniscate").replace(duration=2.0)
    base = MpcController(pb, "offline-gp-mpc", get_preset("ipopt"), 20)
    cache = {}

    def run(name):
        if name not in cache:
            ctl = MpcController(pb, "offline-gp-mpc", get_preset(name), 20, ocp=base.ocp)
            try:
                cache[name] = (simulate(pb, ctl), ctl.backend.settings() if hasattr(ctl.backend, "settings") else {})
            finally:
                close = getattr(ctl.backend, "close", None)
                if close:
                    close()
        return cache[name]

    return run


def _max_du(a, b) -> float:
    return float(np.max(np.abs(a.U - b.U)))


@needs_peer
@pytest.mark.parametrize("name", RTI)
def test_rti_variant_agrees_with_rti_daqp(loops, name):
    ref, _ = loops("rti-daqp")
    log, settings = loops(name)
    assert len(log.U) == 40
    assert all(r["status"] == "optimal" for r in log.records), {r["status"] for r in log.records}
    p = get_preset(name)
    exact = p.native["qp_solver"] == "FULL_CONDENSING_QPOASES" or p.native["qp_solver_tol_stat"] <= 1e-9
    # HPIPM at acados-rti's QP tolerance 1e-6 moves u0 by up to 0.029 N (measured): 0.05 N for those
    assert _max_du(ref, log) <= (1e-3 if exact else 0.05), _max_du(ref, log)
    opts = settings["acados_options_applied"]
    assert opts["integrator_type"] == ("DISCRETE" if p.options.get("dynamics") == "discrete" else "ERK")
    assert settings["interface_class"] == (
        "AcadosOcpSolverCython" if p.options.get("interface") == "cython" else "AcadosOcpSolver"
    )
    assert opts["warm_start_first_qp"] == bool(p.options.get("warm_start_first_qp"))
    rec = log.records[5]
    assert {"acados_time_tot", "acados_time_qp", "acados_time_lin", "acados_time_sim"} <= {k[2:] for k in rec}
    assert rec["t_acados_time_qp"] <= rec["t_acados_time_tot"]


@needs_peer
@pytest.mark.parametrize("name", SQP)
def test_sqp_variant_agrees_with_acados_sqp(loops, name):
    ref, _ = loops("acados-sqp")
    log, _ = loops(name)
    assert all(r["status"] == "optimal" for r in log.records), {r["status"] for r in log.records}
    assert _max_du(ref, log) <= 1e-4, _max_du(ref, log)


@needs_peer
def test_cython_interface_is_the_same_solver(loops):
    a, _ = loops("acados-rti")
    b, sb = loops("acados-rti-cython")
    assert sb["interface"] == "cython" and sb["interface_class"] == "AcadosOcpSolverCython"
    assert _max_du(a, b) <= 1e-12


@needs_peer
def test_discrete_dynamics_move_the_integrator_out(loops):
    """DISCRETE: acados runs no integrator (time_sim 0); the RK4 step is evaluated in time_lin."""
    log, _ = loops("acados-rti-discrete")
    sims = [r["t_acados_time_sim"] for r in log.records[1:]]
    assert max(sims) == 0.0, max(sims)
    erk, _ = loops("acados-rti-speed-abs")
    assert min(r["t_acados_time_sim"] for r in erk.records[1:]) > 0.0
