"""The runner and its store: resume after SIGKILL, the lock, crashed children, retries, warm-up + reset."""

import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import Executor, Future
from pathlib import Path

import pytest

from mpcbench.harness.run import cells
from mpcbench.harness.plan import expand
from mpcbench.harness.store import schema
from mpcbench.harness.store import check as store_check
from mpcbench.harness.plan import suites
from mpcbench.harness.run.executors import SerialExecutor, make_executor
from mpcbench.harness.run.runner import run_bench
from mpcbench.harness.store.writer import Store

# columns that are timings or provenance (differ between two runs of the same cell)
VOLATILE = {
    "run_id",
    "solve_time_ms_first",
    "solve_time_ms_median",
    "solve_time_ms_p95",
    "solve_time_ms_p99",
    "solve_time_ms_max",
    "gp_refit_ms_median",
    "gp_refit_ms_max",
    "cycle_ms_median",
    "cycle_ms_p99",
    "cycle_ms_max",
    "deadline_miss_rate",
    "miss_rate_at_deadline",
    "split_linearize_ms",
    "split_qp_build_ms",
    "split_qp_solve_ms",
    "split_nlp_solve_ms",
    "split_other_ms",
    "setup_s",
    "started_at",
    "finished_at",
    "wall_s",
    "cpu_s",
    "threads",
    "affinity",
    # appended columns: timings, and the compile cache's state (a second run finds it warm)
    "compile_cache",
    "compile_s",
    "setup_warm_s",
    "split_prepare_ms",
    "split_feedback_ms",
    "feedback_ms_p99",
    "peer_solve_ms_median",
    "peer_step_ms_median",
    "peer_step_ms_p99",
    # v3: counts of measured deadline misses (ideal rows: timing), and the load a timed cell ran under
    "misses",
    "miss_streak_max",
    "recovery_steps_max",
    "latency_ms_p99",
    "load_avg",
    "cpu_steal",
    "calib_before_ms",
    "calib_after_ms",
    "calib_ref_ms",
    "busy",
    "busy_reason",
}

SWEEP = """id = "{id}"
problems = ["lemniscate", "lemniscate-tv"]
controllers = ["pid", "nominal-mpc"]
solvers = ["ipopt", "rti-osqp"]
noise_seeds = [0, 1]
conditions = ["sensor-noise"]   # noise seeds expand only under a condition with noise
timing = false
[overrides]
duration = [0.5]
"""


def _suite_file(tmp_path, body, sid="sweep"):
    d = tmp_path / "suites"
    d.mkdir(exist_ok=True)
    (d / f"{sid}.toml").write_text(body.format(id=sid))
    return d


def _cmd(suites_dir, out):
    return [
        sys.executable,
        "-m",
        "mpcbench",
        "bench",
        "--suite",
        "sweep",
        "--suites-dir",
        str(suites_dir),
        "--out",
        str(out),
    ]


def _stable(rows):
    return sorted(tuple((k, v) for k, v in r.items() if k not in VOLATILE) for r in rows)


def _raw_lines(path):
    text = Path(path).read_text()
    assert text.endswith("\n")
    return text.splitlines()


def test_sigkill_mid_sweep_then_resume_equals_an_uninterrupted_run(tmp_path):
    sd = _suite_file(tmp_path, SWEEP)
    full = tmp_path / "full"
    r = subprocess.run(_cmd(sd, full), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    ref = store_check.read_table(full / schema.RUNS_CSV, schema.RUN_COLUMNS)
    assert len(ref) == 12 and {x["run_status"] for x in ref} == {"done"}  # 2 problems x 2 seeds x (1 + 2) cells

    killed = tmp_path / "killed"
    p = subprocess.Popen(_cmd(sd, killed), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    runs = killed / schema.RUNS_CSV
    t0 = time.time()
    while time.time() - t0 < 300:
        if runs.is_file() and len(runs.read_text().splitlines()) >= 1 + 4:  # header + 4 rows
            break
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait()
    partial = store_check.read_table(runs, schema.RUN_COLUMNS)
    assert 4 <= len(partial) < 12
    for row in partial:  # a row implies its files
        assert (killed / row["run_file"]).is_file()
        assert (killed / row["run_file"].replace(".json", ".csv")).is_file()

    r = subprocess.run(_cmd(sd, killed), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert f"{len(partial)} already recorded" in r.stdout
    rows = store_check.read_table(runs, schema.RUN_COLUMNS)
    lines = _raw_lines(runs)
    assert len(lines) == len(rows) + 1 and len(rows) == 12  # no torn row, no duplicate
    assert len({tuple(x[k] for k in schema.KEY) for x in rows}) == 12
    assert _stable(rows) == _stable(ref)

    # a third run: nothing to do
    r = subprocess.run(_cmd(sd, killed), capture_output=True, text=True, timeout=600)
    assert "0 to run" in r.stdout and len(store_check.read_table(runs, schema.RUN_COLUMNS)) == 12


def test_stale_hash_is_rerun_and_supersedes(tmp_path):
    pd = tmp_path / "problems"
    pd.mkdir()
    src = Path(__file__).resolve().parents[2] / "problems" / "lemniscate.toml"
    (pd / "lemniscate.toml").write_text(src.read_text())
    f = tmp_path / "st.toml"
    f.write_text(
        'id = "st"\nproblems = ["lemniscate"]\ncontrollers = ["pid"]\ntiming = false\n[overrides]\nduration = [0.5]\n'
    )
    out = tmp_path / "store"

    def once():
        s = suites.load_suite(str(f), problems_dir=[pd])
        with make_executor() as ex:
            return run_bench(s, out, ex, echo=lambda *a, **k: None)

    assert once()["ran"] == 1 and once()["ran"] == 0
    text = (pd / "lemniscate.toml").read_text()
    (pd / "lemniscate.toml").write_text(
        text.replace("[pid]", "[pid]\n# gains changed", 1).replace("kp = [", "kp = [0.5, 0.5, 0.5, 0.5] #", 1)
    )
    assert once()["ran"] == 1
    rows = Store(out).rows()
    assert len(rows) == 2 and rows[0]["config_hash"] != rows[1]["config_hash"]
    assert schema.latest(rows) == [rows[1]] and rows[0]["pos_rmse"] != rows[1]["pos_rmse"]


def test_locked_store_stops_with_a_message(tmp_path):
    sd = _suite_file(tmp_path, SWEEP)
    out = tmp_path / "store"
    holder = Store(out)
    holder.lock()
    try:
        r = subprocess.run(_cmd(sd, out), capture_output=True, text=True, timeout=300)
    finally:
        holder.unlock()
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "locked by another `mpcbench bench`" in r.stderr
    assert not (out / schema.RUNS_CSV).exists()


TIMED = """id = "{id}"
problems = ["lemniscate"]
controllers = ["pid", "nominal-mpc"]
solvers = ["rti-proxqp"]
timing = true
[machine]
cores = 1
[overrides]
duration = [0.5]
"""


def test_crashed_child_is_recorded_with_its_signal_and_timed_cells_are_confined(tmp_path):
    sd = _suite_file(tmp_path, TIMED, "sweep")
    out = tmp_path / "store"
    from faults import bench_cmd  # the nominal-mpc cells die of SIGSEGV inside their timed child

    r = subprocess.run(bench_cmd("segv-nominal", *_cmd(sd, out)[3:]), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    rows = {x["controller"]: x for x in store_check.read_table(out / schema.RUNS_CSV, schema.RUN_COLUMNS)}
    assert rows["nominal-mpc"]["run_status"] == "crashed" and rows["nominal-mpc"]["error"] == "killed by SIGSEGV"
    assert "crashed 1" in r.stdout and "done 1" in r.stdout
    pid = rows["pid"]
    assert pid["run_status"] == "done" and pid["timed"] is True and pid["cores"] == 1
    first_cpu = sorted(os.sched_getaffinity(0))[0]
    assert json.loads(pid["affinity"]) == [first_cpu]  # every thread of the child on one CPU
    th = json.loads(pid["threads"])
    assert th["numpy_loaded_before_pinning"] is False
    assert set(th["env"].values()) == {"1"}
    assert th["pools"] and set(th["pools"].values()) == {1}
    # resumed without the hook: the crashed cell is retried, the done one skipped
    r = subprocess.run(_cmd(sd, out), capture_output=True, text=True, timeout=600)
    assert "1 already recorded" in r.stdout
    last = {
        x["controller"]: x for x in schema.latest(store_check.read_table(out / schema.RUNS_CSV, schema.RUN_COLUMNS))
    }
    assert last["nominal-mpc"]["run_status"] == "done"


class _Flaky(Executor):
    """Runs calls at once; the first ``fail`` submits of each spec raise, as a dead worker does."""

    def __init__(self, fail):
        self.fail, self.seen = fail, {}

    def submit(self, fn, /, *args, **kwargs):
        f = Future()
        key = args[0]["config_hash"]
        self.seen[key] = self.seen.get(key, 0) + 1
        if self.seen[key] <= self.fail:
            f.set_exception(RuntimeError("worker lost"))
        else:
            f.set_result(fn(*args, **kwargs))
        return f


def test_a_dead_worker_is_retried_then_recorded_as_crashed(tmp_path):
    f = tmp_path / "fl.toml"
    f.write_text(
        'id = "fl"\nproblems = ["lemniscate"]\ncontrollers = ["pid"]\ntiming = false\n[overrides]\nduration = [0.5]\n'
    )
    s = suites.load_suite(str(f))
    ok = run_bench(s, tmp_path / "a", _Flaky(2), max_retries=2, echo=lambda *a, **k: None)
    assert ok["counts"] == {"done": 1}
    bad = run_bench(s, tmp_path / "b", _Flaky(3), max_retries=2, echo=lambda *a, **k: None)
    assert bad["counts"] == {"crashed": 1}
    row = Store(tmp_path / "b").rows()[0]
    assert row["run_status"] == "crashed" and "failed 3 time(s)" in row["error"] and "worker lost" in row["error"]


def test_warmup_and_reset_give_run_configs_trajectory():
    """The harness's warm-up solve + reset leaves the closed loop identical to `mpcbench run`'s."""
    from mpcbench.control.run import run_config

    body = (
        'id = "wr"\nproblems = ["lemniscate-tv"]\ncontrollers = ["offline-gp-mpc", "online-gp-mpc"]\n'
        'solvers = ["rti-osqp", "sqp-proxqp"]\nsupport_sizes = [8]\ntiming = false\n'
        "[overrides]\nduration = [1.0]\n"
    )
    s = suites.parse_suite(__import__("tomllib").loads(body), "<wr>", body)
    specs, _, _ = expand.expand(s)
    assert len(specs) == 4
    for spec in specs:
        out = cells.execute(spec, in_child=False)
        assert out.row["run_status"] == "done", out.row["error"]
        res, log, _ = run_config(cells.cell_problem(spec), spec.controller, spec.preset, spec.support_size)
        assert abs(out.row["pos_rmse"] - res["metrics"]["pos_rmse"]) <= 1e-12
        assert abs(out.row["yaw_rmse"] - res["metrics"]["yaw_rmse"]) <= 1e-12
        assert out.result["statuses"] == res["statuses"]
        assert out.result["harness"]["warmup_s"] > 0
        # the row names the fitted model the run JSON records, the same one `mpcbench run` used
        rec, row = out.result["gp_model"], out.row
        assert row["gp_model_sha256"] == rec["sha256"] == res["gp_model"]["sha256"]
        assert row["gp_data_sha256"] == rec["fit"]["data_sha256"] and row["gp_fit_cache"] in ("hit", "miss")
        assert __import__("json").loads(row["gp_hyper"])["sf2"] == [o["sf2"] for o in rec["outputs"]]


def test_warmup_without_reset_would_differ():
    """The test above can fail: skipping the reset changes a stateful backend's trajectory."""
    import numpy as np
    from mpcbench.control.controllers import make_controller
    from mpcbench.control.simulate import simulate
    from mpcbench.backends.presets import get_preset
    from mpcbench.control.run import run_config
    from mpcbench.harness.records import CellSpec

    pb = cells.cell_problem(
        CellSpec(
            suite="t",
            problem="lemniscate",
            controller="nominal-mpc",
            preset="sqp-osqp",
            support_size=None,
            gp_seed=0,
            noise_seed=0,
            overrides={"duration": 1.0},
            overrides_json='{"duration":1.0}',
            timed=False,
            cores=1,
            deadline_ms=25.0,
            steps=20,
            config_hash="-",
            problem_text=Path(__file__).resolve().parents[2].joinpath("problems", "lemniscate.toml").read_text(),
        )
    )
    ctl = make_controller(pb, "nominal-mpc", get_preset("sqp-osqp"))
    ctl.step(0, 0.0, np.asarray(pb.initial_state, float))  # warm-up, no reset: prev iterate kept
    log = simulate(pb, ctl)
    _, ref, _ = run_config(pb, "nominal-mpc", "sqp-osqp")
    assert np.max(np.abs(log.U - ref.U)) > 0


def test_serial_executor_runs_at_submit_and_keeps_exceptions():
    with make_executor("serial") as ex:
        assert isinstance(ex, SerialExecutor) and ex.isolates_timing is False
        f = ex.submit(lambda x: x + 1, 1)
        assert f.done() and f.result() == 2
        g = ex.submit(lambda: 1 / 0)
        assert isinstance(g.exception(), ZeroDivisionError)


def test_unavailable_backend_is_recorded_not_fatal(tmp_path, monkeypatch):
    from mpcbench import backends

    f = tmp_path / "un.toml"
    f.write_text(
        'id = "un"\nproblems = ["lemniscate"]\ncontrollers = ["nominal-mpc"]\nsolvers = ["cvxpy-osqp"]\n'
        "timing = false\n[overrides]\nduration = [0.5]\n"
    )
    s = suites.load_suite(str(f))
    monkeypatch.setitem(backends.UNAVAILABLE, "cvxpy", "No module named 'cvxpy' (pip install 'mpcbench[cvxpy]')")
    monkeypatch.delitem(backends.BACKENDS, "cvxpy")
    res = run_bench(s, tmp_path / "s", SerialExecutor(), echo=lambda *a, **k: None)
    assert res["counts"] == {"unavailable": 1}
    row = Store(tmp_path / "s").rows()[0]
    assert "pip install 'mpcbench[cvxpy]'" in row["error"] and (tmp_path / "s" / row["run_file"]).is_file()


@pytest.mark.slow
def test_crosscheck_rows_are_stored_and_resumed(tmp_path):
    f = tmp_path / "cc.toml"
    f.write_text(
        'id = "cc"\nproblems = ["lemniscate"]\ncontrollers = ["nominal-mpc"]\n'
        'solvers = ["ipopt", "sqp-osqp", "rti-osqp"]\ntiming = false\ncrosscheck = true\n'
        "crosscheck_samples = 4\n[overrides]\nduration = [0.5]\n"
    )
    s = suites.load_suite(str(f))
    res = run_bench(s, tmp_path / "s", SerialExecutor(), echo=lambda *a, **k: None)
    assert res["crosschecks"] == 1
    rows = Store(tmp_path / "s").crosscheck_rows()
    assert [(r["preset"], r["verdict"]) for r in rows] == [
        ("ipopt", "reference"),
        ("sqp-osqp", "pass"),
        ("rti-osqp", "pass"),
    ]
    assert all((tmp_path / "s" / r["record_file"]).is_file() for r in rows)
    assert rows[1]["max_du0_N"] is not None and rows[2]["closed_loop_pos_rmse"] is not None
    again = run_bench(s, tmp_path / "s", SerialExecutor(), echo=lambda *a, **k: None)
    assert again["crosschecks"] == 0 and again["ran"] == 0
