"""`run --config deployment.toml` and `mpcbench.load_controller`: the selected controller, run for real.

A short (1 s, 20 steps) online GP-MPC run is stored, selected, then re-run from deployment.toml
by the CLI and driven step by step through the public API in a user's own loop.
"""

import json

import numpy as np
import pytest

from mpcbench import load_controller
from mpcbench.cli.main import main
from mpcbench.harness.store import schema
from mpcbench.harness.store import check as store_check
from mpcbench.spec.problem import load_problem
from storegen import real_store, short_problem


@pytest.fixture(scope="module")
def deployed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("deploy")
    pf = short_problem(tmp)
    # a generous deadline: timings on a shared test machine must not decide what this test checks
    st = real_store(
        tmp / "store",
        pf,
        [("online-gp-mpc", "sqp-osqp", 20)],
        suite='id = "deploy-test"\n[select]\ndeadline_ms = 10000.0\n',
    )
    assert main(["select", str(st)]) == 0
    row = store_check.read_table(st / schema.RUNS_CSV, schema.RUN_COLUMNS)[0]
    return pf, st, st / schema.DEPLOYMENT_TOML, row, tmp


def test_run_config_reproduces_the_deployments_metrics(deployed, capsys):
    pf, st, dep, row, tmp = deployed
    out = tmp / "rerun.json"
    assert (
        main(
            [
                "run",
                str(pf),
                "--config",
                str(dep),
                "--no-plot",
                "--json",
                str(out),
                "--steps-csv",
                str(tmp / "rerun.csv"),
            ]
        )
        == 0
    )
    res = json.loads(out.read_text())
    assert (res["controller"], res["solver"], res["support_size"]) == ("online-gp-mpc", "sqp-osqp", 20)
    assert res["steps"] == row["steps"] == 20 and res["failures"] == row["failures"] == 0
    for k in ("pos_rmse", "pos_me", "yaw_rmse", "yaw_me"):
        assert res["metrics"][k] == pytest.approx(row[k], rel=1e-9, abs=1e-12)
    assert res["settings"]["problem"]["record"]["gp"]["seed"] == 0
    assert "note:" not in capsys.readouterr().out  # it was chosen on this problem


def test_api_loop_gives_the_same_trajectory_as_run(deployed):
    pf, st, dep, row, tmp = deployed
    stored = np.genfromtxt(st / row["run_file"].replace(".json", ".csv"), delimiter=",", names=True)
    pb = load_problem(pf)
    ctl = load_controller(dep, pb)
    veh = pb.vehicle
    plant = veh.plant_step(pb.plant_substeps, pb.dt)  # the user's plant (here: the simulator's)
    x = np.asarray(pb.initial_state, float)
    X, U = [x], []
    for k in range(pb.steps):
        t = k * ctl.dt
        u = ctl.step(t, x)
        D = pb.disturbance.plant_samples(t, pb.dt, pb.plant_substeps)
        x = np.asarray(plant(x, u, D, pb.disturbance.body)).ravel()
        ctl.observe(x)
        X.append(x)
        U.append(u)
    X, U = np.array(X), np.array(U)
    assert ctl.controller.window.count == pb.gp.online_window  # the online GP was fed
    ref_X = np.column_stack([stored[n] for n in veh.state_names])
    ref_U = np.column_stack([stored[n] for n in veh.input_names])
    assert np.allclose(X[:-1], ref_X, rtol=1e-7, atol=1e-8)  # the CSV keeps 9 significant digits
    assert np.allclose(U, ref_U, rtol=1e-7, atol=1e-6)
    ctl.reset()
    assert ctl.k == 0 and np.allclose(ctl.step(0.0, X[0]), U[0], atol=1e-9)


def test_config_with_other_configuration_flags_is_exit_2(deployed, capsys):
    pf, st, dep, row, tmp = deployed
    for extra in (["--controller", "nominal-mpc"], ["--solver", "ipopt"], ["--support-size", "10"]):
        assert main(["run", str(pf), "--config", str(dep), "--no-plot", *extra]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--config: expected alone" in err and extra[0] in err


def test_malformed_deployment_is_one_line_exit_2(deployed, tmp_path, capsys):
    pf, st, dep, row, tmp = deployed
    text = dep.read_text()
    cases = {
        "unknown.toml": "surprise = 1\n" + text,
        "ctl.toml": text.replace('controller = "online-gp-mpc"', 'controller = "pid"'),
        "M.toml": text.replace("support_size = 20", 'support_size = "big"'),
        "window.toml": text.replace("support_size = 20", "support_size = 5"),  # online: M = offline + window 5
        "name.toml": text.replace('name = "sqp-osqp"', 'name = "ipopt"'),
        "bin.toml": None,
    }
    expect = {
        "unknown.toml": "surprise: expected no such key",
        "ctl.toml": "solver: expected no such key for controller pid",
        "M.toml": "support_size: expected an integer",
        "window.toml": "support_size: expected more than gp.online_window = 5 for online-gp-mpc",
        "name.toml": "preset.name: expected",
        "bin.toml": "(file): expected UTF-8",
    }
    for name, body in cases.items():
        f = tmp_path / name
        if body is None:
            f.write_bytes(b"\xff\xfe controller")
        else:
            f.write_text(body)
        assert main(["run", str(pf), "--config", str(f), "--no-plot", "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(f) in err and expect[name] in err, err
    assert not (tmp_path / "o").exists()  # nothing written


def test_report_and_compare_on_a_real_store(deployed, capsys):
    pf, st, dep, row, tmp = deployed
    assert main(["report", str(st)]) == 0
    md = (st / "report.md").read_text()
    # the pooled cycle statistics come from the real per-step table (write_steps_csv's step_ms + gp_refit_ms)
    cyc = np.genfromtxt(st / row["run_file"].replace(".json", ".csv"), delimiter=",", names=True)
    pooled = (cyc["step_ms"] + np.nan_to_num(cyc["gp_refit_ms"]))[1:]
    line = next(ln for ln in md.splitlines() if ln.startswith("| online-gp-mpc | sqp-osqp | 20 | 1 |"))
    assert f"| {np.median(pooled):.3f} |" in line and f"| {np.percentile(pooled, 99):.3f} |" in line
    assert "deploy **online-gp-mpc / sqp-osqp / M=20**" in md
    js = json.loads((st / row["run_file"]).read_text())  # the split from the run JSON when the row lacks it
    lines = md.splitlines()
    split = lines[next(i for i, ln in enumerate(lines) if ln.startswith("Where a step's time goes")) + 4]
    assert f"| {js['time_split_ms']['linearize']['median']:.3f} |" in split
    assert split.endswith(f"| {js['gp_refit_ms']['median']:.3f} |")
    assert main(["compare", str(st), str(st)]) == 1  # one repeat per side: timing undecided
    out = capsys.readouterr().out
    assert "1.000 not decidable" in out and "+0.0000 same" in out and "(undecided 1)" in out
    assert main(["compare", str(st), str(st), "--allow-undecided"]) == 0
    out = capsys.readouterr().out
    assert "gate: pass" in out and "timing was not gated" in out


def test_import_mpcbench_stays_light():
    """`load_controller` is exported lazily: importing mpcbench loads no numpy (the CLI pins threads first)."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    code = (
        "import sys, mpcbench; assert 'numpy' not in sys.modules; "
        "from mpcbench import load_controller; assert callable(load_controller)"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=root)
