"""Executors that run many cells at once: a pool of spawned processes, and Dask (``distributed``).

Both are `concurrent.futures.Executor`s: the runner calls ``submit(run_cell, spec)`` and collects
with ``as_completed``; a future raises only when the process running its cell died (the runner
retries it). Cells are plain-value specs in, plain rows out; only the client writes the store.

Timing isolation: an executor has ``isolates_timing = True`` only when every worker owns disjoint
CPUs (pinned with ``sched_setaffinity``, all threads) and runs one cell at a time, so timed cells on
different workers never share cores; otherwise the runner submits one timed cell at a time.
Workers are started with the ``spawn`` method (never fork after CasADi or BLAS is loaded).
"""
from __future__ import annotations

import collections
import concurrent.futures as cf
import inspect
import logging
import multiprocessing as mp
import multiprocessing.connection
import os
import signal
import sys
import threading
from contextlib import contextmanager

from mpcbench.errors import UserError

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
TIMING_RESOURCE = "timing"          # Dask resource a timed cell asks for (one per timing worker)
DASK_EXTRA_HINT = "pip install 'mpcbench[dask]'"


class WorkerDied(RuntimeError):
    """The process running a cell died (signal or exit) before returning a result."""


def describe_exit(exitcode: int | None) -> str:
    """``'signal 11 (SIGSEGV)'`` for a negative exit code, ``'exit status 3'`` otherwise."""
    if exitcode is None:
        return "unknown exit"
    if exitcode < 0:
        try:
            return f"signal {-exitcode} ({signal.Signals(-exitcode).name})"
        except ValueError:
            return f"signal {-exitcode}"
    return f"exit status {exitcode}"


def affinity() -> list[int]:
    """CPUs the calling thread may run on, sorted."""
    return sorted(os.sched_getaffinity(0))


def pin_all_threads(cpus) -> None:
    """Confine every thread of this process (and threads/children started later) to `cpus`."""
    cpus = set(cpus)
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:  # pragma: no cover - non-Linux
        tids = []
    for tid in tids:
        try:
            os.sched_setaffinity(tid, cpus)
        except (ProcessLookupError, PermissionError):  # thread gone meanwhile
            pass
    os.sched_setaffinity(0, cpus)


def cpu_slots(workers: int, cores: int | None, cpus=None) -> list[list[int]] | None:
    """Disjoint CPU sets of `cores` CPUs, one per worker, or None when they do not fit."""
    cpus = sorted(cpus) if cpus is not None else affinity()
    if not cores or workers * cores > len(cpus):
        return None
    return [cpus[i * cores:(i + 1) * cores] for i in range(workers)]


def _is_timed(args) -> bool:
    return bool(args) and isinstance(args[0], dict) and bool(args[0].get("timed"))


# ---------------------------------------------------------------------------------------------
# Process pool: N spawned workers, one pipe each, one task at a time per worker.
# ---------------------------------------------------------------------------------------------

def _die_with_parent(parent_pid: int) -> None:
    """Linux: SIGTERM this worker when the client dies (even by SIGKILL), so no orphan keeps
    running a cell beside a resumed sweep."""
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        return
    if os.getppid() != parent_pid:     # the client died before prctl took effect
        os._exit(1)


def _process_worker_main(conn, name: str, cpus, parent_pid: int) -> None:
    """Worker loop: receive (fn, args, kwargs), send (ok, value) back; None or EOF ends it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)       # Ctrl-C is the client's to handle
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # run atexit: daemonic children end too
    _die_with_parent(parent_pid)
    os.environ["MPCBENCH_WORKER"] = name
    for var in THREAD_VARS:
        os.environ.setdefault(var, "1")
    if cpus:
        pin_all_threads(cpus)
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        except Exception as exc:   # the task could not be unpickled here (e.g. fn not importable)
            conn.send((False, exc))
            continue
        if msg is None:
            return
        fn, args, kwargs = msg
        try:
            out = (True, fn(*args, **kwargs))
        except Exception as exc:
            out = (False, exc)
        try:
            conn.send(out)
        except OSError:            # the client is gone
            return
        except Exception as exc:   # result or exception not picklable
            conn.send((False, RuntimeError(f"result could not be sent back: {exc!r}")))


class _Slot:
    __slots__ = ("index", "name", "cpus", "proc", "conn", "task", "idle_deaths")

    def __init__(self, index, name, cpus):
        self.index, self.name, self.cpus = index, name, cpus
        self.proc = self.conn = self.task = None
        self.idle_deaths = 0


class ProcessExecutor(cf.Executor):
    """`workers` spawned processes (default: one per CPU of this process), one cell at a time each.

    With `cores` given and ``workers * cores`` <= the CPUs of this process, worker i is pinned to
    its own `cores` CPUs and ``isolates_timing`` is True (also with a single worker). A worker that
    dies (SIGKILL, segfault) fails only the future of the cell it was running, with `WorkerDied`
    naming the signal; a fresh worker takes its place.
    """

    MAX_IDLE_DEATHS = 3    # a slot whose worker dies this often with no task is broken

    def __init__(self, workers: int | None = None, cores: int | None = None, name_prefix: str = "process"):
        cpus = affinity()
        n = int(workers) if workers else len(cpus)
        if n < 1:
            raise UserError(f"--workers: expected an integer >= 1, got {workers}")
        slots = cpu_slots(n, cores, cpus)
        self.workers = n
        self.cores = cores
        self.pinned = slots is not None
        self.isolates_timing = self.pinned or n == 1
        self.max_in_flight = 2 * n   # the runner keeps every worker busy, with one cell queued behind each
        self._ctx = mp.get_context("spawn")
        self._lock = threading.Lock()
        self._pending: collections.deque = collections.deque()
        self._shutdown = False
        self._terminating = False
        self._broken: str | None = None
        self._wake_r, self._wake_w = os.pipe()
        self._slots = [_Slot(i, f"{name_prefix}-{i}", slots[i] if slots else None) for i in range(n)]
        for slot in self._slots:
            self._start(slot)
        self._thread = threading.Thread(target=self._loop, name="mpcbench-process-pool", daemon=True)
        self._thread.start()

    # -- public API ------------------------------------------------------------------------------
    def describe(self) -> dict:
        """Plain facts for machine.json: kind, workers, their CPU sets, timing isolation."""
        return {"executor": "process", "workers": self.workers, "cores": self.cores,
                "worker_cpus": {s.name: s.cpus for s in self._slots} if self.pinned else None,
                "isolates_timing": self.isolates_timing,
                "isolation_reason": ("each worker pinned to its own CPUs" if self.pinned else
                                     "one worker" if self.workers == 1 else "workers not pinned: timed cells one at a time")}

    def submit(self, fn, /, *args, **kwargs):
        with self._lock:
            if self._shutdown:
                raise RuntimeError("cannot submit after shutdown")
            if self._broken:
                raise WorkerDied(self._broken)
            fut = cf.Future()
            self._pending.append((fut, fn, args, kwargs))
        self._wake()
        return fut

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False):
        """wait=True: finish every submitted cell, then stop the workers. wait=False: stop now;
        running cells are abandoned (their futures raise `WorkerDied`)."""
        with self._lock:
            already = self._shutdown
            self._shutdown = True
            if cancel_futures or not wait:
                while self._pending:
                    self._pending.popleft()[0].cancel()
            if not wait:
                self._terminating = True
        self._wake()
        if not wait:
            for slot in self._slots:
                if slot.proc is not None and slot.proc.is_alive():
                    slot.proc.terminate()
        if already and not self._thread.is_alive():
            return
        self._thread.join()
        for slot in self._slots:
            if slot.proc is None:
                continue
            slot.proc.join(timeout=5)
            if slot.proc.is_alive():   # pragma: no cover - a worker ignoring SIGTERM
                slot.proc.kill()
                slot.proc.join()
            slot.conn.close()
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    # -- internals -------------------------------------------------------------------------------
    def _start(self, slot: _Slot) -> None:
        parent, child = self._ctx.Pipe(duplex=True)
        proc = self._ctx.Process(target=_process_worker_main, args=(child, slot.name, slot.cpus, os.getpid()),
                                 name=f"mpcbench-{slot.name}", daemon=False)
        proc.start()
        child.close()
        slot.proc, slot.conn, slot.task = proc, parent, None

    def _wake(self) -> None:
        try:
            os.write(self._wake_w, b"x")
        except OSError:
            pass

    def _assign(self) -> None:
        """Give pending cells to idle workers (lock held)."""
        for slot in self._slots:
            while slot.task is None and slot.proc is not None and self._pending and not self._terminating:
                fut, fn, args, kwargs = self._pending.popleft()
                if not fut.set_running_or_notify_cancel():
                    continue
                try:
                    slot.conn.send((fn, args, kwargs))
                except (BrokenPipeError, ConnectionResetError, EOFError):
                    fut.set_exception(WorkerDied(f"worker {slot.name} died before it received the cell"))
                    break
                except Exception as exc:   # the cell could not be pickled
                    fut.set_exception(exc)
                    continue
                slot.task = fut

    def _loop(self) -> None:
        try:
            self._dispatch()
        except BaseException as exc:     # never leave futures hanging on a dead dispatcher
            with self._lock:
                self._fail_all(f"process pool dispatcher failed: {exc!r}")
            for slot in self._slots:
                if slot.proc is not None and slot.proc.is_alive():
                    slot.proc.terminate()
            raise

    def _dispatch(self) -> None:
        while True:
            with self._lock:
                self._assign()
                busy = any(s.task is not None for s in self._slots)
                if self._shutdown and not busy and (not self._pending or self._terminating or self._broken):
                    break
            waitables = [self._wake_r]
            for slot in self._slots:
                if slot.proc is not None:
                    waitables += [slot.conn, slot.proc.sentinel]
            ready = set(mp.connection.wait(waitables))
            if self._wake_r in ready:
                os.read(self._wake_r, 4096)
            for slot in self._slots:
                if slot.proc is None:
                    continue
                if slot.conn in ready:
                    self._receive(slot)
                if slot.proc.sentinel in ready or not slot.proc.is_alive():
                    self._handle_death(slot)
        if not self._terminating:
            for slot in self._slots:
                if slot.proc is not None and slot.proc.is_alive():
                    try:
                        slot.conn.send(None)
                    except OSError:
                        pass

    def _receive(self, slot: _Slot) -> None:
        try:
            if not slot.conn.poll():
                return
            ok, value = slot.conn.recv()
        except (EOFError, OSError):
            return                      # the death is handled via the sentinel
        except Exception as exc:        # result could not be unpickled here
            ok, value = False, exc
        fut, slot.task = slot.task, None
        slot.idle_deaths = 0
        if fut is not None:
            fut.set_result(value) if ok else fut.set_exception(value)

    def _handle_death(self, slot: _Slot) -> None:
        self._receive(slot)              # a result sent just before the process ended
        slot.proc.join()
        code = slot.proc.exitcode
        fut, slot.task = slot.task, None
        slot.conn.close()
        slot.proc = None
        how = describe_exit(code)
        if fut is not None:
            reason = ("executor shut down" if self._terminating
                      else f"worker {slot.name} died from {how} while running the cell")
            fut.set_exception(WorkerDied(reason))
        else:
            slot.idle_deaths += 1
        with self._lock:
            if self._terminating:
                return
            if slot.idle_deaths >= self.MAX_IDLE_DEATHS:      # not restarted again
                if all(s.proc is None for s in self._slots):
                    self._fail_all(f"every worker died {self.MAX_IDLE_DEATHS} times before running a cell "
                                   f"(last: {slot.name}, {how})")
                return
            if not (self._shutdown and not self._pending):
                self._start(slot)

    def _fail_all(self, reason: str) -> None:
        """The pool cannot run cells any more: every pending and running future raises (lock held)."""
        self._broken = reason
        while self._pending:
            f = self._pending.popleft()[0]
            if f.set_running_or_notify_cancel():
                f.set_exception(WorkerDied(reason))
        for s in self._slots:
            if s.task is not None:
                s.task.set_exception(WorkerDied(reason))
                s.task = None


# ---------------------------------------------------------------------------------------------
# Dask
# ---------------------------------------------------------------------------------------------

def dask_config() -> dict:
    """The Dask settings mpcbench runs under (the client's; a LocalCluster's scheduler and nannies
    live in the client process, so they apply to it; a remote cluster needs them set on its side).

    - workers not daemonic, so a timed cell can start its spawned child;
    - workers started with spawn;
    - a cell whose worker died is retried once by Dask on another worker (allowed-failures = 1), and
      after a second death its future raises KilledWorker, which the runner retries/records;
    - each worker holds only the cell it runs (saturation 1.0), so a dying worker takes no queued
      cells with it.
    """
    return {
        "distributed.worker.daemon": False,
        "distributed.worker.multiprocessing-method": "spawn",
        "distributed.scheduler.allowed-failures": 1,
        "distributed.scheduler.worker-saturation": 1.0,
    }


def require_distributed() -> None:
    """UserError (one line, exit 2) naming the extra when ``distributed`` is not installed."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise UserError(f"--executor dask needs the Dask extra (distributed is not installed): "
                        f"{DASK_EXTRA_HINT}") from None


def cluster_isolates_timing(workers: list[dict], cores: int | None) -> tuple[bool, str]:
    """Whether timed cells on different Dask workers can never share cores.

    `workers`: one dict per worker with host, affinity (list of CPUs), nthreads, resources. True
    when at least one worker offers the timing resource, every such worker runs one thread and
    owns CPUs (at least `cores` of them, when given) that no other worker on its host uses.
    Returns (verdict, reason).
    """
    timing = [w for w in workers if float((w.get("resources") or {}).get(TIMING_RESOURCE, 0)) >= 1]
    if not timing:
        return False, f"no worker offers the resource {TIMING_RESOURCE}=1"
    for w in timing:
        if int(w.get("nthreads", 1)) != 1:
            return False, f"timing worker {w.get('name')} runs {w.get('nthreads')} threads (needs 1)"
        cpus = set(w["affinity"])
        if cores and len(cpus) < cores:
            return False, f"timing worker {w.get('name')} has {len(cpus)} CPUs, cells need {cores}"
        for other in workers:
            if other is w or other["host"] != w["host"]:
                continue
            shared = cpus & set(other["affinity"])
            if shared:
                return False, (f"workers {w.get('name')} and {other.get('name')} on {w['host']} share "
                               f"CPUs {sorted(shared)}")
    return True, f"{len(timing)} timing worker(s), each on its own CPUs"


class DaskExecutor(cf.Executor):
    """Cells on a Dask cluster through `Client.get_executor` (standard futures).

    No address: a LocalCluster on 127.0.0.1 (processes, one thread per worker, `workers` workers,
    each with resource timing=1, no dashboard unless `dashboard` is an address); with `cores` and
    ``workers * cores`` <= this process's CPUs, worker i is pinned to its own CPUs. `scheduler`
    (``tcp://HOST:PORT``) or `scheduler_file` joins an existing cluster. Timed cells (spec
    ``timed``) are submitted with resources={"timing": 1}; others unannotated.
    """

    def __init__(self, workers: int | None = None, cores: int | None = None, scheduler: str | None = None,
                 scheduler_file: str | None = None, dashboard: str | None = None, timeout: float = 30.0):
        require_distributed()
        import dask
        from distributed import Client, LocalCluster

        from mpcbench.harness import dask_worker

        self._config = dask.config.set(dask_config())
        self._cluster = None
        self.client = None
        self.cores = cores
        try:
            if scheduler or scheduler_file:
                target = scheduler or scheduler_file
                try:
                    if scheduler:
                        self.client = Client(scheduler, timeout=timeout)
                    else:
                        self.client = Client(scheduler_file=scheduler_file, timeout=timeout)
                except (OSError, TimeoutError, ValueError) as exc:
                    what = "--scheduler" if scheduler else "--scheduler-file"
                    raise UserError(f"{what} {target}: cannot connect to a Dask scheduler "
                                    f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None
                try:
                    self.client.wait_for_workers(1, timeout=timeout)
                except (TimeoutError, OSError):
                    raise UserError(f"{'--scheduler' if scheduler else '--scheduler-file'} {target}: no Dask worker "
                                    f"connected within {timeout:g} s; start the workers first") from None
                slots = None
            else:
                n = int(workers) if workers else len(affinity())
                slots = cpu_slots(n, cores)
                self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                             dashboard_address=dashboard, resources={TIMING_RESOURCE: 1},
                                             silence_logs=logging.ERROR,
                                             # no dashboard: the scheduler's plain HTTP routes (health,
                                             # metrics) on a free loopback port, not 8787
                                             scheduler_kwargs=None if dashboard else
                                             {"dashboard": False, "dashboard_address": "127.0.0.1:0"})
                self.client = Client(self._cluster)
            try:
                self.client.register_plugin(dask_worker.MpcbenchWorkerSetup(slots), name="mpcbench-worker-setup")
            except Exception as exc:
                raise UserError(f"dask workers cannot set up mpcbench ({type(exc).__name__}: "
                                f"{str(exc).splitlines()[0] if str(exc) else ''}); the scheduler and every worker "
                                f"need the same mpcbench installed") from None
            self.worker_facts = self._collect_facts()
            self.max_in_flight = 2 * max(1, sum(int(w.get("nthreads") or 1) for w in self.worker_facts))
            here = dask_worker.package_versions()
            for w in self.worker_facts:
                for pkg, version in (w.get("versions") or {}).items():
                    if version != here.get(pkg):
                        raise UserError(f"dask worker {w['name']}: {pkg} {version} there, {here.get(pkg)} here; "
                                        f"install the same packages on every worker (rows would mix versions)")
            self.isolates_timing, self.isolation_reason = cluster_isolates_timing(self.worker_facts, cores)
            daemonic = [w["name"] for w in self.worker_facts
                        if w["daemon"] and float(w["resources"].get(TIMING_RESOURCE, 0)) >= 1]
            if daemonic:
                raise UserError(f"dask worker {daemonic[0]}: offers {TIMING_RESOURCE}=1 but is daemonic and cannot "
                                f"start a timed cell's child; start workers with DASK_DISTRIBUTED__WORKER__DAEMON=False")
            self._timed = self.client.get_executor(pure=False, resources={TIMING_RESOURCE: 1})
            self._untimed = self.client.get_executor(pure=False)
            self._checked_timing = False
        except BaseException:
            self._close()
            raise

    def _workers_info(self) -> dict:
        if "n_workers" in inspect.signature(self.client.scheduler_info).parameters:
            return self.client.scheduler_info(n_workers=-1)["workers"]   # newer: default lists 5 only
        return self.client.scheduler_info()["workers"]

    def _collect_facts(self) -> list[dict]:
        from mpcbench.harness import dask_worker
        info = self._workers_info()
        facts = self.client.run(dask_worker.worker_facts) if info else {}
        out = []
        for addr, w in sorted(info.items()):
            f = facts.get(addr, {})
            out.append({"address": addr, "name": str(w.get("name", addr)), "nthreads": int(w.get("nthreads", 1)),
                        "resources": dict(w.get("resources") or {}), "host": f.get("host", w.get("host")),
                        "affinity": f.get("affinity", []), "daemon": f.get("daemon", True), "pid": f.get("pid"),
                        "versions": f.get("versions", {})})
        return out

    @property
    def address(self) -> str:
        return self.client.scheduler.address

    def describe(self) -> dict:
        """Plain facts for machine.json: kind, scheduler, the workers seen at connection, isolation."""
        return {"executor": "dask", "local_cluster": self._cluster is not None, "scheduler": self.address,
                "cores": self.cores, "isolates_timing": self.isolates_timing, "isolation_reason": self.isolation_reason,
                "workers": [{k: w[k] for k in ("name", "host", "nthreads", "resources", "affinity")}
                            for w in self.worker_facts]}

    def submit(self, fn, /, *args, **kwargs):
        if _is_timed(args):
            if not self._checked_timing and not any(
                    float((w.get("resources") or {}).get(TIMING_RESOURCE, 0)) >= 1 for w in self._workers_info().values()):
                print(f"mpcbench: timed cells wait for a Dask worker started with --resources {TIMING_RESOURCE}=1; "
                      f"none is connected", file=sys.stderr)
            self._checked_timing = True
            return self._timed.submit(fn, *args, **kwargs)
        return self._untimed.submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False):
        """wait=True: wait for every submitted cell; else cancel them. Then close client (and the
        LocalCluster, if this executor started it)."""
        try:
            for ex in (getattr(self, "_timed", None), getattr(self, "_untimed", None)):
                if ex is not None:
                    ex.shutdown(wait=wait and not cancel_futures)
        finally:
            self._close()

    def _close(self) -> None:
        try:
            if self.client is not None:
                self.client.close()
            if self._cluster is not None:
                self._cluster.close()
        finally:
            self.client = self._cluster = None
            if self._config is not None:
                self._config.__exit__(None, None, None)
                self._config = None


# ---------------------------------------------------------------------------------------------
# Factory used by executors.make_executor
# ---------------------------------------------------------------------------------------------

def _check_scheduler_address(addr: str, flag: str = "--scheduler") -> None:
    proto, sep, rest = addr.partition("://")
    host, colon, port = rest.rpartition(":")
    if not sep or not proto or not colon or not host or not port.isdigit():
        raise UserError(f"{flag}: expected an address like tcp://HOST:PORT, got {addr!r}")


def _check_scheduler_file(path: str) -> None:
    import json
    what = "expected a Dask scheduler file (JSON with an \"address\", as `dask scheduler --scheduler-file` writes)"
    if not os.path.isfile(path):
        raise UserError(f"{path}: --scheduler-file: {what}, got no such file")
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise UserError(f"{path}: --scheduler-file: {what}, got unreadable JSON ({type(exc).__name__})") from None
    if not isinstance(data, dict) or not isinstance(data.get("address"), str):
        raise UserError(f"{path}: address: {what}, got {type(data.get('address') if isinstance(data, dict) else data).__name__}")
    _check_scheduler_address(data["address"], flag=f"{path}: address")


def make_distributed_executor(kind: str, *, workers: int | None = None, cores: int | None = None,
                              scheduler: str | None = None, scheduler_file: str | None = None,
                              dashboard: str | None = None):
    """Validate the options now (UserError, one line) and return a context manager yielding a
    `ProcessExecutor` (kind "process") or `DaskExecutor` (kind "dask"). Leaving the block normally
    waits for every submitted cell; leaving it by an exception (Ctrl-C) cancels and stops workers."""
    if kind not in ("process", "dask"):
        raise UserError(f"--executor: expected one of serial, process, dask, got {kind!r}")
    if workers is not None and int(workers) < 1:
        raise UserError(f"--workers: expected an integer >= 1, got {workers}")
    if cores is not None and int(cores) < 1:
        raise UserError(f"cores: expected an integer >= 1, got {cores}")
    if kind == "process":
        if scheduler or scheduler_file or dashboard:
            flag = "--scheduler" if scheduler else "--scheduler-file" if scheduler_file else "--dashboard"
            raise UserError(f"{flag}: only with --executor dask")
        return _managed(lambda: ProcessExecutor(workers=workers, cores=cores))
    require_distributed()
    if scheduler and scheduler_file:
        raise UserError("--scheduler and --scheduler-file: give one of them, not both")
    if (scheduler or scheduler_file) and workers is not None:
        raise UserError("--workers: the size of an existing cluster is its own; drop --workers with "
                        + ("--scheduler" if scheduler else "--scheduler-file"))
    if (scheduler or scheduler_file) and dashboard:
        raise UserError("--dashboard: only for the local cluster (the scheduler you join serves its own)")
    if scheduler:
        _check_scheduler_address(scheduler)
    if scheduler_file:
        _check_scheduler_file(scheduler_file)
    return _managed(lambda: DaskExecutor(workers=workers, cores=cores, scheduler=scheduler,
                                         scheduler_file=scheduler_file, dashboard=dashboard))


@contextmanager
def _managed(factory):
    ex = factory()
    try:
        yield ex
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    else:
        ex.shutdown(wait=True)
