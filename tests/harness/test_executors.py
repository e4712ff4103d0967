"""Executors: every cell's result arrives, a killed or segfaulting worker fails only its own cell,
timed cells never overlap on a worker, Dask workers can start the timed cell's child. Stand-in
cells (tests/executor_cells.py) replace the real cell function here."""

import concurrent.futures as cf
import os
from pathlib import Path
import signal
import sys
import threading
import time

import pytest

from executor_cells import cell
from mpcbench.cli.executor_args import add_executor_args, executor_from_args
from mpcbench.errors import UserError
from mpcbench.harness.run.dask_executor import cluster_isolates_timing
from mpcbench.harness.run.pinning import cpu_slots
from mpcbench.harness.run.process_pool import ProcessExecutor, WorkerDied, describe_exit
from mpcbench.harness.run.executors import make_executor

try:
    import distributed  # noqa: F401

    HAVE_DASK = True
except ImportError:
    HAVE_DASK = False
needs_dask = pytest.mark.skipif(not HAVE_DASK, reason="distributed not installed (pip install 'mpcbench[dask]')")
CPUS = sorted(os.sched_getaffinity(0))
needs_2cpus = pytest.mark.skipif(len(CPUS) < 2, reason="needs 2 CPUs to pin two workers apart")


def _rows(futures, timeout=60):
    out = {}
    for f in cf.as_completed(futures, timeout=timeout):
        r = f.result()["row"]
        out[r["i"]] = r
    return out


def _kill_when_written(pidfile, sig=signal.SIGKILL, timeout=30):
    """Background: wait for the cell to write its pid, then kill that process mid-cell."""
    killed = {}

    def run():
        t_end = time.time() + timeout
        while time.time() < t_end:
            if os.path.exists(pidfile):
                pid = int(open(pidfile).read())
                time.sleep(0.2)
                os.kill(pid, sig)
                killed["pid"] = pid
                return
            time.sleep(0.02)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th, killed


def _assert_no_overlap(rows):
    by_worker = {}
    for r in rows:
        by_worker.setdefault(r["worker"], []).append((r["t0"], r["t1"]))
    for w, spans in by_worker.items():
        spans.sort()
        for (a0, a1), (b0, b1) in zip(spans, spans[1:]):
            assert b0 >= a1, f"timed cells overlap on {w}: {a0:.3f}-{a1:.3f} and {b0:.3f}-{b1:.3f}"


# ---- pure helpers ----------------------------------------------------------------------------


def test_cpu_slots_and_exit_description():
    assert cpu_slots(2, 1, [0, 1]) == [[0], [1]]
    assert cpu_slots(2, 2, [0, 1]) is None  # two 2-core workers do not fit on 2 CPUs
    assert cpu_slots(1, 2, [0, 1]) == [[0, 1]]
    assert cpu_slots(2, None, [0, 1]) is None
    assert describe_exit(-11) == "signal 11 (SIGSEGV)"
    assert describe_exit(3) == "exit status 3"


def test_cluster_isolation_rules():
    w = lambda name, host, aff, nthreads=1, timing=1: {  # noqa: E731
        "name": name,
        "host": host,
        "affinity": aff,
        "nthreads": nthreads,
        "resources": {"timing": timing} if timing else {},
    }
    assert cluster_isolates_timing([w("a", "h", [0]), w("b", "h", [1])], cores=1)[0]
    assert not cluster_isolates_timing([w("a", "h", [0, 1]), w("b", "h", [0, 1])], cores=2)[0]
    assert cluster_isolates_timing([w("a", "h1", [0, 1]), w("b", "h2", [0, 1])], cores=2)[0]  # other machines
    assert not cluster_isolates_timing([w("a", "h", [0])], cores=2)[0]  # too few CPUs
    assert not cluster_isolates_timing([w("a", "h", [0], nthreads=2)], cores=1)[0]  # shares with a thread
    assert not cluster_isolates_timing([w("a", "h", [0], timing=0)], cores=1)[0]  # nobody offers timing
    ok, reason = cluster_isolates_timing([w("a", "h", [0]), w("u", "h", [0], timing=0)], cores=1)
    assert not ok and "share CPUs [0]" in reason  # untimed worker on its CPU


# ---- process pool ----------------------------------------------------------------------------


def test_process_executor_returns_every_cell():
    with make_executor("process", workers=2) as ex:
        rows = _rows([ex.submit(cell, {"i": i}) for i in range(6)])
    assert sorted(rows) == list(range(6))
    assert {r["worker"] for r in rows.values()} <= {"process-0", "process-1"}
    assert all(r["pid"] != os.getpid() for r in rows.values())


def test_process_worker_sigkilled_mid_cell_fails_only_that_cell(tmp_path):
    pidfile = str(tmp_path / "pid")
    with ProcessExecutor(workers=2) as ex:
        th, killed = _kill_when_written(pidfile)
        victim = ex.submit(cell, {"i": 0, "sleep": 3.0, "pidfile": pidfile})
        others = [ex.submit(cell, {"i": i, "sleep": 0.1}) for i in range(1, 6)]
        with pytest.raises(WorkerDied, match="SIGKILL"):
            victim.result(timeout=30)
        assert sorted(_rows(others)) == [1, 2, 3, 4, 5]
        th.join()
        retry = ex.submit(cell, {"i": 0, "sleep": 0.05, "pidfile": pidfile})  # what the runner does
        assert retry.result(timeout=30)["row"]["pid"] != killed["pid"]


def test_process_segfault_is_an_exception_not_a_hang():
    with ProcessExecutor(workers=2) as ex:
        bad = ex.submit(cell, {"i": 0, "die": "SIGSEGV"})
        good = [ex.submit(cell, {"i": i}) for i in range(1, 4)]
        with pytest.raises(WorkerDied, match=r"signal 11 \(SIGSEGV\)"):
            bad.result(timeout=30)
        assert sorted(_rows(good)) == [1, 2, 3]


@needs_2cpus
def test_process_timed_cells_pinned_apart_never_overlap():
    with ProcessExecutor(workers=2, cores=1) as ex:
        assert ex.isolates_timing
        assert ex.describe()["worker_cpus"] == {"process-0": CPUS[:1], "process-1": CPUS[1:2]}
        rows = _rows([ex.submit(cell, {"i": i, "sleep": 0.2, "timed": True}) for i in range(6)])
    assert len(rows) == 6
    aff = {r["worker"]: tuple(r["affinity"]) for r in rows.values()}
    assert len(aff) == 2 and not set(aff["process-0"]) & set(aff["process-1"])
    _assert_no_overlap(rows.values())
    with ProcessExecutor(workers=len(CPUS), cores=2) as ex:  # cannot own 2 CPUs each here
        assert not ex.isolates_timing


# ---- Dask ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def dask_local():
    """`--executor dask --workers 2` with cores=1: two LocalCluster workers, pinned apart."""
    if not HAVE_DASK:
        pytest.skip("distributed not installed (pip install 'mpcbench[dask]')")
    with make_executor("dask", workers=2, cores=1 if len(CPUS) >= 2 else None) as ex:
        yield ex


@needs_dask
def test_dask_local_returns_every_cell_on_loopback(dask_local):
    rows = _rows([dask_local.submit(cell, {"i": i}) for i in range(6)])
    assert sorted(rows) == list(range(6))
    assert {r["worker"] for r in rows.values()} <= {"dask-0", "dask-1"}
    assert dask_local.address.startswith("tcp://127.0.0.1:")
    assert all(w["address"].startswith("tcp://127.0.0.1:") for w in dask_local.worker_facts)
    assert all(not w["daemon"] and w["resources"] == {"timing": 1} for w in dask_local.worker_facts)
    d = dask_local.describe()
    assert d["executor"] == "dask" and d["local_cluster"] and len(d["workers"]) == 2


@needs_dask
def test_dask_worker_can_spawn_the_timed_child(dask_local):
    out = dask_local.submit(cell, {"i": 0, "timed": True, "spawn_child": True}).result(timeout=60)
    child, row = out["child"], out["row"]
    assert child["ppid"] == row["pid"] != child["pid"]
    assert child["affinity"] == row["affinity"]  # the child inherits the worker's CPUs


@needs_dask
@needs_2cpus
def test_dask_timed_cells_pinned_apart_never_overlap(dask_local):
    assert dask_local.isolates_timing, dask_local.isolation_reason
    rows = _rows([dask_local.submit(cell, {"i": i, "sleep": 0.2, "timed": True}) for i in range(6)])
    assert len(rows) == 6
    assert sorted(tuple(r["affinity"]) for r in {r["worker"]: r for r in rows.values()}.values()) == [(0,), (1,)]
    _assert_no_overlap(rows.values())


@needs_dask
def test_dask_worker_sigkilled_mid_cell_is_retried_and_all_arrive(dask_local, tmp_path):
    pidfile = str(tmp_path / "pid")
    th, killed = _kill_when_written(pidfile)
    futs = [dask_local.submit(cell, {"i": 0, "sleep": 3.0, "pidfile": pidfile})]
    futs += [dask_local.submit(cell, {"i": i, "sleep": 0.3}) for i in range(1, 6)]
    rows = _rows(futs, timeout=90)
    th.join()
    assert sorted(rows) == list(range(6))
    assert killed and rows[0]["pid"] != killed["pid"]  # Dask re-ran cell 0 on a fresh worker


@needs_dask
def test_dask_segfault_surfaces_as_an_exception(dask_local):
    from distributed.scheduler import KilledWorker

    bad = dask_local.submit(cell, {"i": 0, "die": "SIGSEGV"})
    good = [dask_local.submit(cell, {"i": i}) for i in range(1, 4)]
    with pytest.raises(KilledWorker):
        bad.result(timeout=90)
    # A good cell whose result still sat on a worker the segfaulting task took down is "lost" (its
    # future raises); the runner resubmits such a cell (bounded), so every row still arrives.
    rows = {}
    for attempt in range(3):
        for f in cf.wait(good, timeout=90).done:
            if f.exception() is None:
                rows[f.result()["row"]["i"]] = f.result()["row"]
        missing = [i for i in range(1, 4) if i not in rows]
        if not missing:
            break
        good = [dask_local.submit(cell, {"i": i}) for i in missing]
    assert sorted(rows) == [1, 2, 3]


@needs_dask
def test_dask_join_existing_cluster_resources_serialise_timed_cells():
    """A cluster started elsewhere (one worker, two threads, timing=1), joined by address: the
    timed cells run one at a time while untimed ones use both threads."""
    import dask
    from distributed import LocalCluster

    with (
        dask.config.set({"distributed.worker.daemon": False}),
        LocalCluster(
            n_workers=1,
            threads_per_worker=2,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            resources={"timing": 1},
        ) as cluster,
    ):
        with make_executor("dask", scheduler=cluster.scheduler_address, cores=1) as ex:
            assert not ex.isolates_timing and "2 threads" in ex.isolation_reason
            timed = [ex.submit(cell, {"i": i, "sleep": 0.4, "timed": True}) for i in range(4)]
            untimed = [ex.submit(cell, {"i": 10 + i, "sleep": 0.4}) for i in range(4)]
            t_rows, u_rows = _rows(timed), _rows(untimed)
        _assert_no_overlap(t_rows.values())
        spans = sorted((r["t0"], r["t1"]) for r in u_rows.values())
        assert any(b0 < a1 for (a0, a1), (b0, b1) in zip(spans, spans[1:])), "untimed cells never ran side by side"


@needs_dask
def test_dask_by_hand_cluster_joined_with_a_scheduler_file(tmp_path):
    """The recipe of docs/distributed.md: `dask scheduler --scheduler-file`, two `dask worker --nthreads 1
    --resources timing=1` pinned with taskset to one CPU each, non-daemonic; joined with
    --scheduler-file, timed cells run pinned apart, each able to spawn its child. A third,
    daemonic timing worker is refused with the setting to change."""
    import shutil
    import subprocess

    sfile = tmp_path / "s.json"
    env = dict(
        os.environ,
        DASK_DISTRIBUTED__WORKER__DAEMON="False",
        DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES="1",
        PYTHONPATH=os.pathsep.join(
            p
            for p in (
                str(Path(__file__).resolve().parents[2]),  # the checkout
                str(Path(__file__).resolve().parents[1]),  # tests/ (executor_cells)
                os.environ.get("PYTHONPATH"),
            )
            if p
        ),
    )
    dask_cli = [sys.executable, "-m", "dask"]
    procs = [
        subprocess.Popen(
            dask_cli
            + ["scheduler", "--scheduler-file", str(sfile), "--host", "127.0.0.1", "--port", "0", "--no-dashboard"],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    pin = len(CPUS) >= 2 and shutil.which("taskset")
    try:
        for i in range(3):  # w2: left daemonic (Dask's default) -> refused below
            prefix = ["taskset", "-c", str(CPUS[i])] if pin and i < 2 else []
            procs.append(
                subprocess.Popen(
                    prefix
                    + dask_cli
                    + [
                        "worker",
                        "--scheduler-file",
                        str(sfile),
                        "--host",
                        "127.0.0.1",
                        "--nthreads",
                        "1",
                        "--resources",
                        "timing=1",
                        "--name",
                        f"w{i}",
                    ],
                    env=env if i < 2 else dict(env, DASK_DISTRIBUTED__WORKER__DAEMON="True"),
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        t_end = time.time() + 30
        while not sfile.exists() and time.time() < t_end:
            time.sleep(0.1)
        from distributed import Client

        with Client(scheduler_file=str(sfile), timeout=30) as c:
            c.wait_for_workers(3, timeout=30)
            with pytest.raises(UserError, match="dask worker w2: offers timing=1 but is daemonic"):
                with executor_from_args(_args(["--executor", "dask", "--scheduler-file", str(sfile)]), cores=1):
                    pass
            c.retire_workers(names=["w2"], close_workers=True)
        with executor_from_args(_args(["--executor", "dask", "--scheduler-file", str(sfile)]), cores=1) as ex:
            assert ex.isolates_timing == bool(pin), ex.isolation_reason
            outs = [
                f.result()
                for f in [ex.submit(cell, {"i": i, "sleep": 0.2, "timed": True, "spawn_child": True}) for i in range(4)]
            ]
        rows = [o["row"] for o in outs]
        assert {r["worker"] for r in rows} <= {"dask-w0", "dask-w1"}
        assert all(o["child"]["ppid"] == o["row"]["pid"] for o in outs)
        _assert_no_overlap(rows)
        if pin:
            assert {tuple(r["affinity"]) for r in rows} <= {(CPUS[0],), (CPUS[1],)}
    finally:
        for p in procs:  # nannies tell their workers to close; a worker whose
            if p.poll() is None:  # nanny is gone exits by itself
                p.terminate()
        t_end = time.time() + 4
        for p in procs:
            try:
                p.wait(timeout=max(0.1, t_end - time.time()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


# ---- flags -----------------------------------------------------------------------------------


def _args(argv):
    import argparse

    p = argparse.ArgumentParser()
    add_executor_args(p)
    return p.parse_args(argv)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--scheduler", "tcp://127.0.0.1:8786"], "--scheduler: only with --executor dask"),
        (["--executor", "process", "--scheduler-file", "s.json"], "--scheduler-file: only with --executor dask"),
        (["--workers", "2"], "--workers: only with --executor process or dask"),
        (["--executor", "process", "--workers", "0"], "--workers: expected an integer >= 1, got 0"),
    ],
)
def test_executor_flag_combinations_are_refused(argv, message):
    with pytest.raises(UserError) as exc:
        executor_from_args(_args(argv))
    assert str(exc.value).startswith(message) and "\n" not in str(exc.value)


@needs_dask
@pytest.mark.parametrize(
    "argv, message",
    [
        (["--executor", "dask", "--scheduler", "tcp://a:1", "--scheduler-file", "s.json"], "give one of them"),
        (["--executor", "dask", "--scheduler", "tcp://a:1", "--workers", "2"], "--workers: the size of an existing"),
        (["--executor", "dask", "--scheduler", "localhost"], "--scheduler: expected an address like tcp://HOST:PORT"),
        (["--executor", "dask", "--scheduler-file", "/nonexistent/s.json"], "/nonexistent/s.json: --scheduler-file"),
        (
            ["--executor", "dask", "--scheduler-file", "GARBAGE"],
            "--scheduler-file: expected a Dask scheduler file.*unreadable JSON",
        ),
        (
            ["--executor", "dask", "--scheduler-file", "NOADDR"],
            r"address: expected a Dask scheduler file.*got NoneType",
        ),
    ],
)
def test_dask_flag_combinations_are_refused(argv, message, tmp_path):
    (tmp_path / "garbage.json").write_text("not json")
    (tmp_path / "noaddr.json").write_text('{"type": "Scheduler"}')
    argv = [
        str(tmp_path / "garbage.json") if a == "GARBAGE" else str(tmp_path / "noaddr.json") if a == "NOADDR" else a
        for a in argv
    ]
    with pytest.raises(UserError, match=message):
        executor_from_args(_args(argv))


def test_dask_missing_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(UserError, match=r"pip install 'mpcbench\[dask\]'"):
        executor_from_args(_args(["--executor", "dask"]))


def test_process_pool_whose_workers_cannot_start_fails_futures_not_hangs(monkeypatch):
    """Workers that die at start (here: a worker target that exits) fail the cells, no hang."""
    import executor_cells
    import mpcbench.harness.run.process_pool as d

    monkeypatch.setattr(d, "_process_worker_main", executor_cells.exit_at_once)  # pickled by reference
    ex = ProcessExecutor(workers=1)
    try:
        futs = [ex.submit(cell, {"i": i}) for i in range(3)]
        for fut in futs:
            with pytest.raises(WorkerDied, match=r"exit status 3"):
                fut.result(timeout=60)
    finally:
        ex.shutdown(wait=False)


def test_process_executor_left_by_ctrl_c_stops_its_workers_at_once():
    """An exception (Ctrl-C) inside the block cancels queued cells and ends running ones: no
    waiting for a 30 s cell, no worker left behind."""
    t0 = time.time()
    with pytest.raises(KeyboardInterrupt):
        with make_executor("process", workers=1) as ex:
            running = ex.submit(cell, {"i": 0, "sleep": 30})
            queued = ex.submit(cell, {"i": 1, "sleep": 30})
            time.sleep(1.0)
            raise KeyboardInterrupt
    assert time.time() - t0 < 20
    assert queued.cancelled()
    with pytest.raises((WorkerDied, cf.CancelledError)):
        running.result(timeout=5)
    assert all(s.proc is None or not s.proc.is_alive() for s in ex._slots)
