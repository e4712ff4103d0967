"""Every available backend agrees with the IPOPT reference (spec: one problem, the same answer)."""

import json
import subprocess
import sys
from functools import lru_cache

import pytest

from mpcbench.backends import availability
from mpcbench.backends.presets import all_presets
from mpcbench.spec.catalog import get_problem
from mpcbench.control.crosscheck import crosscheck

CASES = [
    ("lemniscate", "nominal-mpc"),
    ("lemniscate", "offline-gp-mpc"),
    ("circle-2", "nominal-mpc"),
    ("circle-2", "offline-gp-mpc"),
]
# the acados variants beside acados-rti / acados-sqp: the same backend, one build each (~17 s cold), so
# they are checked by tests/backends/test_acados_variants.py and the speed suite's cross-check, not on every case here
PRESETS = sorted(
    n for n in all_presets() if n != "ipopt" and (not n.startswith("acados-") or n in ("acados-rti", "acados-sqp"))
)


# acados (a peer in its own venv) builds its solver per case (~15-40 s each): it is cross-checked on one GP
# case and one nominal case of the two scenarios here, the peer's own tests cover it further
ACADOS_CASES = {("lemniscate", "offline-gp-mpc"), ("circle-2", "nominal-mpc")}


def _presets(problem, controller):
    return [n for n in PRESETS if not n.startswith("acados-") or (problem, controller) in ACADOS_CASES]


@lru_cache(maxsize=None)
def _result(problem, controller):
    return crosscheck(get_problem(problem), controller, 20, samples=20, presets=_presets(problem, controller))


@pytest.mark.parametrize(
    "problem,controller,preset",
    [(p, c, n) for p, c in CASES for n in _presets(p, c)],
    ids=[f"{p}-{c}-{n}" for p, c in CASES for n in _presets(p, c)],
)
def test_backend_agrees_with_reference(problem, controller, preset):
    ok, why = availability(all_presets()[preset])
    if not ok:
        pytest.skip(why)
    res = _result(problem, controller)
    b = res["backends"][preset]
    assert res["samples"] == 20
    assert b["passed"], json.dumps(b, indent=1)[:1500]
    if b["mode"] == "converged":  # RTI takes one QP step by design: judged on closed-loop tracking
        assert b["max_dynamics_residual"] <= res["tolerances"]["dynamics"]
        assert b["max_abs_du0_N"] <= 1e-4 * 2 * get_problem(problem).thrust_limit


@pytest.mark.parametrize("problem,controller", CASES, ids=[f"{p}-{c}" for p, c in CASES])
def test_qp_solvers_agree_on_one_qp(problem, controller):
    qa = _result(problem, controller)["qp_agreement"]
    assert len([s for s in qa["solvers"].values() if s["status"] == "optimal"]) >= 4
    assert qa["passed"] and qa["max_abs_du_scaled"] <= 1e-6


def test_crosscheck_detects_a_disagreeing_backend(tmp_path):
    """A deliberately loose preset must be reported as failing: the check can fail."""
    (tmp_path / "sqp-osqp-loose.toml").write_text(
        'name = "sqp-osqp-loose"\nbackend = "sqp"\n[options]\nmode = "sqp"\nqp_solver = "osqp"\nmax_iter = 30\n'
        "[native]\neps_abs = 1e-1\neps_rel = 1e-1\npolishing = false\n"
    )
    res = crosscheck(
        get_problem("circle-2"), "nominal-mpc", None, samples=5, presets=["sqp-osqp-loose"], solvers_dir=[tmp_path]
    )
    assert res["backends"]["sqp-osqp-loose"]["passed"] is False and res["passed"] is False
    loose = res["backends"]["sqp-osqp-loose"]
    assert loose["verdict"] == "fail" and loose["reason"] and f"sqp-osqp-loose: {loose['reason']}" in res["reason"]
    assert "without a usable solution" in loose["reason"] or "max |du0|" in loose["reason"]


def test_cli_crosscheck_json_and_exit_code(tmp_path):
    js = tmp_path / "cc.json"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "mpcbench",
            "crosscheck",
            "lemniscate",
            "--controller",
            "nominal-mpc",
            "--samples",
            "5",
            "--solvers",
            "sqp-osqp,rti-osqp",
            "--json",
            str(js),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    data = json.loads(js.read_text())
    assert r.returncode == (0 if data["passed"] else 1), r.stdout + r.stderr
    assert data["passed"] is True and data["reference"] == "ipopt" and data["samples"] == 5
    for key in (
        "passed",
        "max_abs_du0_N",
        "max_abs_dU_N",
        "rel_objective",
        "max_dynamics_residual",
        "max_bound_violation",
        "statuses",
    ):
        assert key in data["backends"]["sqp-osqp"]
    assert data["backends"]["rti-osqp"]["verdict"] == "pass" and data["rti_band"]["band_m"] >= 1e-3
    assert "overall: PASSED" in r.stdout and "rti-osqp" in r.stdout
