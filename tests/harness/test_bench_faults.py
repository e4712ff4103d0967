"""Faults survived through `mpcbench bench`: the client SIGKILLed under the process pool and rerun,
a worker SIGKILLed mid-cell (retried once, succeeds), and `--executor dask` without `distributed`.

Real cells and the real store (subprocesses of `python -m mpcbench bench`), compared on the key
and every non-timing column with an uninterrupted run (the helpers of test_harness_runner).
"""

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from mpcbench.harness.store import schema

from mpcbench.harness.store import check as store_check

from faults import bench_cmd
from test_harness_runner import VOLATILE, _raw_lines

VOLATILE_HERE = VOLATILE | {"host", "worker"}

# 12 cells: 6 pid (fast) and 6 nominal-mpc on rti-osqp (about 0.3 s each once CasADi is loaded)
FAULTS = """id = "faults"
problems = ["lemniscate"]
controllers = ["pid", "nominal-mpc"]
solvers = ["rti-osqp"]
noise_seeds = [0, 1, 2, 3, 4, 5]
conditions = ["sensor-noise"]   # noise seeds expand only under a condition with noise
timing = false
[overrides]
duration = [0.5]
"""


def _suites(tmp_path):
    d = tmp_path / "suites"
    d.mkdir(exist_ok=True)
    (d / "faults.toml").write_text(FAULTS)
    return d


def _cmd(sd, out, *extra):
    return [
        sys.executable,
        "-m",
        "mpcbench",
        "bench",
        "--suite",
        "faults",
        "--suites-dir",
        str(sd),
        "--out",
        str(out),
        *extra,
    ]


def _rows(out):
    return store_check.read_table(out / schema.RUNS_CSV, schema.RUN_COLUMNS)


def _strip(rows):
    return sorted(tuple((k, v) for k, v in r.items() if k not in VOLATILE_HERE) for r in rows)


def _keys(rows):
    return [tuple(r[k] for k in schema.KEY) for r in rows]


def test_client_sigkilled_under_the_process_pool_then_rerun_equals_an_uninterrupted_run(tmp_path):
    sd = _suites(tmp_path)
    pool = ("--executor", "process", "--workers", "2")
    full = tmp_path / "full"
    r = subprocess.run(_cmd(sd, full, *pool), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    ref = _rows(full)
    assert len(ref) == 12 and {x["run_status"] for x in ref} == {"done"}

    killed = tmp_path / "killed"
    runs = killed / schema.RUNS_CSV
    p = subprocess.Popen(_cmd(sd, killed, *pool), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while time.time() - t0 < 120 and p.poll() is None:
        if runs.is_file() and len(runs.read_bytes().splitlines()) >= 1 + 3:  # header + 3 rows
            break
        time.sleep(0.01)
    p.send_signal(signal.SIGKILL)
    p.wait()
    partial = _rows(killed)
    assert 3 <= len(partial) < 12, len(partial)  # killed mid-sweep
    for row in partial:  # a row implies its files
        assert (killed / row["run_file"]).is_file()

    r = subprocess.run(_cmd(sd, killed, *pool), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"{len(partial)} already recorded" in r.stdout
    rows = _rows(killed)
    lines = _raw_lines(runs)
    assert len(lines) == len(rows) + 1 == 13  # no torn row, nothing extra
    assert len(set(_keys(rows))) == 12  # no duplicate
    assert _keys(rows)[: len(partial)] == _keys(partial)  # the first rows kept as they were
    assert _strip(rows) == _strip(ref)
    assert {x["worker"] for x in rows} <= {"process-0", "process-1"}


@pytest.fixture(scope="module")
def serial_rows(tmp_path_factory):
    """The uninterrupted serial run of FAULTS (the reference rows)."""
    tmp = tmp_path_factory.mktemp("serial")
    out = tmp / "store"
    r = subprocess.run(_cmd(_suites(tmp), out), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return _rows(out)


def _bench_killing_a_worker(tmp_path, *executor):
    """bench FAULTS with the fault plan that SIGKILLs the worker running lemniscate/nominal-mpc/2 (once)."""
    marker = tmp_path / "killed-worker"
    env = dict(os.environ, FAULTS_KILL_WHICH="lemniscate/nominal-mpc/2", FAULTS_KILL_MARKER=str(marker))
    out = tmp_path / "store"
    cmd = bench_cmd("kill-worker-once", *_cmd(_suites(tmp_path), out, *executor)[3:])
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr
    pid, worker = marker.read_text().split()  # the hook did kill a worker mid-cell
    rows = _rows(out)
    assert len(rows) == 12 and len(set(_keys(rows))) == 12  # every row, once
    assert {x["run_status"] for x in rows} == {"done"}
    killed = [x for x in rows if x["controller"] == "nominal-mpc" and x["noise_seed"] == 2]
    assert len(killed) == 1
    return r, out, rows, killed[0], worker


def test_a_worker_sigkilled_mid_cell_is_retried_once_and_every_row_arrives(tmp_path, serial_rows):
    r, out, rows, killed, worker = _bench_killing_a_worker(tmp_path, "--executor", "process", "--workers", "2")
    assert worker in ("process-0", "process-1")
    assert "died from signal 9 (SIGKILL)" in r.stdout and "retrying (1/2)" in r.stdout
    assert _strip(rows) == _strip(serial_rows)  # the retried cell gives the serial row
    retries = json.loads((out / killed["run_file"]).read_text())["harness"]["retries"]
    assert len(retries) == 1 and "WorkerDied" in retries[0] and f"worker {worker} died from signal 9" in retries[0]
    others = [json.loads((out / x["run_file"]).read_text())["harness"] for x in rows if x is not killed]
    assert all("retries" not in h for h in others)


@pytest.mark.skipif(
    importlib.util.find_spec("distributed") is None, reason="distributed not installed (pip install 'mpcbench[dask]')"
)
def test_a_dask_worker_sigkilled_mid_cell_is_rescheduled_and_every_row_arrives(tmp_path, serial_rows):
    """Dask reschedules the cell of a dead worker itself (allowed-failures = 1): the runner sees one
    success, so the run JSON records no runner retry; the nanny restarts the worker."""
    r, out, rows, killed, worker = _bench_killing_a_worker(tmp_path, "--executor", "dask", "--workers", "2")
    assert worker.startswith("dask-")
    assert _strip(rows) == _strip(serial_rows)


def test_dask_executor_without_distributed_names_the_extra(tmp_path):
    sd = _suites(tmp_path)
    out = tmp_path / "store"
    code = (
        "import runpy, sys; sys.modules['distributed'] = None; "  # `import distributed` raises ImportError
        "sys.argv = ['mpcbench'] + sys.argv[1:]; runpy.run_module('mpcbench', run_name='__main__')"
    )
    r = subprocess.run(
        [sys.executable, "-c", code] + _cmd(sd, out, "--executor", "dask")[3:],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'mpcbench[dask]'" in lines[0], r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert not out.exists()  # nothing written
