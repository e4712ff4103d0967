"""Closed-loop runs: MPC completes the paper's scenarios; failures fall back; nothing is rebuilt."""

import json
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from conftest import PAPER_SCENARIOS
from mpcbench.backends.base import SolverPreset
from mpcbench.backends.presets import get_preset
from mpcbench.spec.catalog import get_problem
from mpcbench.control.controllers import make_controller
from mpcbench.control.run import run_config
from mpcbench.control.simulate import simulate, summarize


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["nominal-mpc", "oracle-mpc"])
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_mpc_completes_paper_scenarios_without_failure(name, controller):
    result, log, _ = run_config(get_problem(name), controller, "ipopt")
    assert result["steps"] == 200 and result["failures"] == 0 and result["fallbacks"] == 0
    assert np.all(np.isfinite(log.X))


def test_oracle_tracks_lemniscate_to_mm(lemniscate):
    """Spec section 6: with R = 1e-6 an MPC on the exact plant tracks the lemniscate to ~4 mm."""
    result, _, _ = run_config(lemniscate, "oracle-mpc", "ipopt")
    assert result["metrics"]["pos_rmse"] < 0.006


def test_nlp_built_once_for_whole_online_run(monkeypatch):
    pb = get_problem("lemniscate").replace(duration=1.0)
    calls = []
    real = ca.nlpsol
    from mpcbench.backends.ipopt import native_schema

    native_schema()  # IPOPT's option schema (one probe NLP per process, cached) asked first: its NLP is not the run's
    monkeypatch.setattr(ca, "nlpsol", lambda *a, **k: calls.append(a[0]) or real(*a, **k))
    ctl = make_controller(pb, "online-gp-mpc", get_preset("ipopt"))
    log = simulate(pb, ctl)
    assert len(calls) == 1  # one NLP for the whole run ...
    assert ctl.window.count == ctl.window.size  # ... while the support set changed every step
    assert summarize(pb, ctl, log, 0)["failures"] == 0


def test_max_iter_failure_is_recorded_and_falls_back():
    pb = get_problem("circle-2").replace(duration=0.5)
    preset = SolverPreset("ipopt-starved", "ipopt", options={"warm_start": "primal-dual"}, native={"max_iter": 1})
    ctl = make_controller(pb, "nominal-mpc", preset)
    log = simulate(pb, ctl)
    res = summarize(pb, ctl, log, 0)
    assert res["statuses"].get("max_iter", 0) > 0
    assert res["failures"] == res["statuses"]["max_iter"] and res["fallbacks"] == res["failures"]
    assert res["steps"] == 10 and np.all(np.isfinite(log.X))
    np.testing.assert_array_equal(log.U[0], 0.0)  # first-step fallback: zero thrust


def test_pid_runs_and_gains_come_from_file():
    pb = get_problem("lemniscate")
    res, log, ctl = run_config(pb, "pid", None)
    assert res["solver"] is None and res["failures"] == 0
    if pb.pid is not None:
        assert tuple(ctl.gains.kp) == pb.pid.kp


def test_cli_run_writes_json_png_and_steps(tmp_path):
    js, csv = tmp_path / "r.json", tmp_path / "steps.csv"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "mpcbench",
            "run",
            "lemniscate",
            "--controller",
            "nominal-mpc",
            "--out",
            str(tmp_path),
            "--json",
            str(js),
            "--steps-csv",
            str(csv),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    data = json.loads(js.read_text())
    for key in (
        "problem",
        "controller",
        "solver",
        "support_size",
        "steps",
        "failures",
        "fallbacks",
        "saturated_steps",
        "deadline_miss_rate",
        "metrics",
        "solve_time_ms",
        "gp_refit_ms",
        "setup_s",
        "settings",
        "versions",
        "machine",
    ):
        assert key in data, key
    assert set(data["metrics"]) == {"pos_rmse", "pos_me", "yaw_rmse", "yaw_me"}
    assert set(data["solve_time_ms"]) == {"first", "median", "p95", "p99", "max"}
    assert set(data["machine"]) >= {"cpu", "cores", "affinity", "threads"}
    assert data["steps"] == 200 and data["solver"] == "ipopt"
    assert (tmp_path / "lemniscate_nominal-mpc_ipopt.png").stat().st_size > 10_000
    lines = csv.read_text().splitlines()
    assert len(lines) == 201 and lines[0].startswith("k,t,x,y,z,psi")


def test_noise_is_seeded():
    pb = get_problem("lemniscate").replace(duration=0.5, noise_std=(0.01,) * 8, noise_seed=3)
    a = simulate(pb, make_controller(pb, "pid")).X
    b = simulate(pb, make_controller(pb, "pid")).X
    c = simulate(pb.replace(noise_seed=4), make_controller(pb, "pid")).X
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 0


@pytest.mark.parametrize(
    "controller,solver",
    [
        ("pid", None),
        ("nominal-mpc", "ipopt"),
        ("nominal-mpc", "rti-osqp"),
        ("nominal-mpc", "sqp-proxqp"),
        ("online-gp-mpc", "rti-osqp"),
    ],
)
def test_reset_repeats_the_run_bit_for_bit(controller, solver):
    """run -> reset() -> run gives the identical trajectory (what the harness relies on after its warm-up).
    Persistent QP solvers (OSQP's adapted rho, ProxQP) differed by ~1e-16 before reset rebuilt the backend."""
    pb = get_problem("lemniscate-tv").replace(duration=0.75)
    preset = get_preset(solver) if solver else None
    ctl = make_controller(pb, controller, preset)
    first = simulate(pb, ctl)
    ctl.reset()
    second = simulate(pb, ctl)
    fresh = simulate(pb, make_controller(pb, controller, preset))
    np.testing.assert_array_equal(second.X, first.X)
    np.testing.assert_array_equal(second.U, first.U)
    np.testing.assert_array_equal(fresh.X, first.X)
    if controller == "online-gp-mpc":
        assert ctl.window.count == ctl.window.size  # the window refilled from empty during the second run


def test_run_json_records_the_problem_and_reruns_from_it(tmp_path):
    """The run JSON alone re-runs the same closed loop."""
    import hashlib

    from mpcbench.spec.problem import problem_from_record
    from mpcbench.util.io import write_json

    pb = get_problem("lemniscate-tv").replace(duration=0.5)
    result, log, _ = run_config(pb, "nominal-mpc", "rti-osqp")
    write_json(tmp_path / "r.json", result)
    data = json.loads((tmp_path / "r.json").read_text())
    sp = data["settings"]["problem"]
    src = get_problem("lemniscate-tv").source
    assert sp["source"] == src and sp["sha256"] == hashlib.sha256(open(src, "rb").read()).hexdigest()
    rec = sp["record"]
    assert rec["duration"] == 0.5 and rec["disturbance"]["amplitude"] == [75.0, 75.0, 50.0]
    assert rec["reference"]["depth"] == "ramp" and rec["vehicle_params"]["Nr"] == 4.64
    again, log2, _ = run_config(problem_from_record(rec), "nominal-mpc", data["solver"])
    np.testing.assert_array_equal(log2.X, log.X)
    assert again["metrics"] == result["metrics"]
