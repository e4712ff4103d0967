"""`bench` through the process pool and the Dask executor gives the same rows as the serial runner.

Real cells (run_cell, the store, resume), not stand-ins: keys and every non-timing column must
match a serial run of the same suite; a timed cell inside a Dask worker spawns its own child
(the worker is not daemonic) and records where it ran.
"""

import importlib.util
import subprocess
import sys

import pytest

from mpcbench.harness.store import schema

from mpcbench.harness.store import check as store_check

from test_harness_runner import VOLATILE, _stable

VOLATILE_HERE = VOLATILE | {"host", "worker", "config_hash"}  # concurrent timed cells are marked in the hash

SUITE = """id = "ex"
problems = ["lemniscate"]
controllers = ["pid", "nominal-mpc"]
solvers = ["ipopt", "rti-osqp"]
noise_seeds = [0, 1]
conditions = ["sensor-noise"]   # noise seeds expand only under a condition with noise
timing = {timing}
[machine]
cores = 1
[overrides]
duration = [0.4]
"""


def _bench(tmp_path, out, timing, *extra):
    d = tmp_path / "suites"
    d.mkdir(exist_ok=True)
    (d / "ex.toml").write_text(SUITE.format(timing=str(timing).lower()))
    r = subprocess.run(
        [sys.executable, "-m", "mpcbench", "bench", "--suite", "ex", "--suites-dir", str(d), "--out", str(out), *extra],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    return schema.latest(store_check.read_table(out / schema.RUNS_CSV, schema.RUN_COLUMNS))


def _same(a, b):
    strip = lambda rows: sorted(tuple((k, v) for k, v in r.items() if k not in VOLATILE_HERE) for r in rows)  # noqa: E731
    assert strip(a) == strip(b)


def test_process_pool_gives_the_serial_rows(tmp_path):
    serial = _bench(tmp_path, tmp_path / "serial", False)
    pooled = _bench(tmp_path, tmp_path / "pool", False, "--executor", "process", "--workers", "2")
    assert len(serial) == 6 and all(r["run_status"] == "done" for r in serial)
    _same(serial, pooled)
    assert {r["worker"] for r in pooled} <= {"process-0", "process-1"}


@pytest.mark.skipif(
    importlib.util.find_spec("distributed") is None, reason="distributed not installed (pip install 'mpcbench[dask]')"
)
def test_dask_local_cluster_gives_the_serial_rows_and_timed_cells_spawn_in_workers(tmp_path):
    serial = _bench(tmp_path, tmp_path / "serial", True)
    dask = _bench(tmp_path, tmp_path / "dask", True, "--executor", "dask", "--workers", "2")
    _same(serial, dask)
    assert all(r["timed"] and r["run_status"] == "done" for r in dask)
    assert all(r["worker"].startswith("dask-") for r in dask), {r["worker"] for r in dask}
    assert all(len(eval_list(r["affinity"])) == 1 for r in dask)  # each timed child on its one core
    # resume through Dask: nothing left to run, same rows
    again = _bench(tmp_path, tmp_path / "dask", True, "--executor", "dask", "--workers", "2")
    assert _stable(again) == _stable(dask)


def eval_list(text: str) -> list:
    import json

    return json.loads(text) if text else []
