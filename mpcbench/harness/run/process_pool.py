"""The process-pool executor (``--executor process``): N spawned workers, one pipe each, one cell at a
time per worker, each optionally pinned to its own CPUs.

A `concurrent.futures.Executor`: the runner calls ``submit(run_cell, spec)`` and collects with
``as_completed``; a future raises `WorkerDied` only when the process running its cell died (the
runner retries it). Cells are plain-value specs in, plain rows out; only the client writes the
store. ``isolates_timing = True`` only when every worker owns disjoint CPUs (pinned with
``sched_setaffinity``, all threads), so timed cells on different workers never share cores.
Workers are started with the ``spawn`` method (never fork after CasADi or BLAS is loaded).
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import multiprocessing as mp
import multiprocessing.connection
import os
import signal
import sys
import threading

from mpcbench.errors import UserError
from mpcbench.util.machine import THREAD_COUNT_VARS
from mpcbench.harness.run.pinning import affinity, cpu_slots, pin_all_threads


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


def _die_with_parent(parent_pid: int) -> None:
    """Linux: SIGTERM this worker when the client dies (even by SIGKILL), so no orphan keeps
    running a cell beside a resumed sweep."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        return
    if os.getppid() != parent_pid:  # the client died before prctl took effect
        os._exit(1)


def _process_worker_main(conn, name: str, cpus, parent_pid: int) -> None:
    """Worker loop: receive (fn, args, kwargs), send (ok, value) back; None or EOF ends it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the client's to handle
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # run atexit: daemonic children end too
    _die_with_parent(parent_pid)
    os.environ["MPCBENCH_WORKER"] = name
    for var in THREAD_COUNT_VARS:
        os.environ.setdefault(var, "1")
    if cpus:
        pin_all_threads(cpus)
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        except Exception as exc:  # the task could not be unpickled here (e.g. fn not importable)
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
        except OSError:  # the client is gone
            return
        except Exception as exc:  # result or exception not picklable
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

    MAX_IDLE_DEATHS = 3  # a slot whose worker dies this often with no task is broken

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
        self.max_in_flight = 2 * n  # the runner keeps every worker busy, with one cell queued behind each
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
        return {
            "executor": "process",
            "workers": self.workers,
            "cores": self.cores,
            "worker_cpus": {s.name: s.cpus for s in self._slots} if self.pinned else None,
            "isolates_timing": self.isolates_timing,
            "isolation_reason": (
                "each worker pinned to its own CPUs"
                if self.pinned
                else "one worker"
                if self.workers == 1
                else "workers not pinned: timed cells one at a time"
            ),
        }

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
            if slot.proc.is_alive():  # pragma: no cover - a worker ignoring SIGTERM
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
        proc = self._ctx.Process(
            target=_process_worker_main,
            args=(child, slot.name, slot.cpus, os.getpid()),
            name=f"mpcbench-{slot.name}",
            daemon=False,
        )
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
                except Exception as exc:  # the cell could not be pickled
                    fut.set_exception(exc)
                    continue
                slot.task = fut

    def _loop(self) -> None:
        try:
            self._dispatch()
        except BaseException as exc:  # never leave futures hanging on a dead dispatcher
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
            return  # the death is handled via the sentinel
        except Exception as exc:  # result could not be unpickled here
            ok, value = False, exc
        fut, slot.task = slot.task, None
        slot.idle_deaths = 0
        if fut is not None:
            fut.set_result(value) if ok else fut.set_exception(value)

    def _handle_death(self, slot: _Slot) -> None:
        self._receive(slot)  # a result sent just before the process ended
        slot.proc.join()
        code = slot.proc.exitcode
        fut, slot.task = slot.task, None
        slot.conn.close()
        slot.proc = None
        how = describe_exit(code)
        if fut is not None:
            reason = (
                "executor shut down"
                if self._terminating
                else f"worker {slot.name} died from {how} while running the cell"
            )
            fut.set_exception(WorkerDied(reason))
        else:
            slot.idle_deaths += 1
        with self._lock:
            if self._terminating:
                return
            if slot.idle_deaths >= self.MAX_IDLE_DEATHS:  # not restarted again
                if all(s.proc is None for s in self._slots):
                    self._fail_all(
                        f"every worker died {self.MAX_IDLE_DEATHS} times before running a cell "
                        f"(last: {slot.name}, {how})"
                    )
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
