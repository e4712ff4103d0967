"""The Dask executor (``--executor dask``, needs ``distributed``): cells on a LocalCluster or on an
existing cluster (``--scheduler`` / ``--scheduler-file``), through `Client.get_executor`.

Timed cells ask for the Dask resource ``timing``; ``isolates_timing = True`` only when every
worker offering it runs one thread on CPUs no other worker of its host uses
(`cluster_isolates_timing`). What runs inside a worker is `mpcbench.harness.run.dask_worker`.
"""

from __future__ import annotations

import concurrent.futures as cf
import inspect
import logging
import os
import sys

from mpcbench.errors import UserError
from mpcbench.harness.run.pinning import affinity, cpu_slots


TIMING_RESOURCE = "timing"  # Dask resource a timed cell asks for (one per timing worker)
DASK_EXTRA_HINT = "pip install 'mpcbench[dask]'"


def _is_timed(args) -> bool:
    return bool(args) and isinstance(args[0], dict) and bool(args[0].get("timed"))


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
        raise UserError(
            f"--executor dask needs the Dask extra (distributed is not installed): {DASK_EXTRA_HINT}"
        ) from None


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
                return False, (
                    f"workers {w.get('name')} and {other.get('name')} on {w['host']} share CPUs {sorted(shared)}"
                )
    return True, f"{len(timing)} timing worker(s), each on its own CPUs"


class DaskExecutor(cf.Executor):
    """Cells on a Dask cluster through `Client.get_executor` (standard futures).

    No address: a LocalCluster on 127.0.0.1 (processes, one thread per worker, `workers` workers,
    each with resource timing=1, no dashboard unless `dashboard` is an address); with `cores` and
    ``workers * cores`` <= this process's CPUs, worker i is pinned to its own CPUs. `scheduler`
    (``tcp://HOST:PORT``) or `scheduler_file` joins an existing cluster. Timed cells (spec
    ``timed``) are submitted with resources={"timing": 1}; others unannotated.
    """

    def __init__(
        self,
        workers: int | None = None,
        cores: int | None = None,
        scheduler: str | None = None,
        scheduler_file: str | None = None,
        dashboard: str | None = None,
        timeout: float = 30.0,
    ):
        require_distributed()
        import dask
        from distributed import Client, LocalCluster

        from mpcbench.harness.run import dask_worker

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
                    raise UserError(
                        f"{what} {target}: cannot connect to a Dask scheduler "
                        f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
                    ) from None
                try:
                    self.client.wait_for_workers(1, timeout=timeout)
                except (TimeoutError, OSError):
                    raise UserError(
                        f"{'--scheduler' if scheduler else '--scheduler-file'} {target}: no Dask worker "
                        f"connected within {timeout:g} s; start the workers first"
                    ) from None
                slots = None
            else:
                n = int(workers) if workers else len(affinity())
                slots = cpu_slots(n, cores)
                self._cluster = LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=dashboard,
                    resources={TIMING_RESOURCE: 1},
                    silence_logs=logging.ERROR,
                    # no dashboard: the scheduler's plain HTTP routes (health,
                    # metrics) on a free loopback port, not 8787
                    scheduler_kwargs=None if dashboard else {"dashboard": False, "dashboard_address": "127.0.0.1:0"},
                )
                self.client = Client(self._cluster)
            try:
                self.client.register_plugin(dask_worker.MpcbenchWorkerSetup(slots), name="mpcbench-worker-setup")
            except Exception as exc:
                raise UserError(
                    f"dask workers cannot set up mpcbench ({type(exc).__name__}: "
                    f"{str(exc).splitlines()[0] if str(exc) else ''}); the scheduler and every worker "
                    f"need the same mpcbench installed"
                ) from None
            self.worker_facts = self._collect_facts()
            self.max_in_flight = 2 * max(1, sum(int(w.get("nthreads") or 1) for w in self.worker_facts))
            here = dask_worker.package_versions()
            for w in self.worker_facts:
                for pkg, version in (w.get("versions") or {}).items():
                    if version != here.get(pkg):
                        raise UserError(
                            f"dask worker {w['name']}: {pkg} {version} there, {here.get(pkg)} here; "
                            f"install the same packages on every worker (rows would mix versions)"
                        )
            self.isolates_timing, self.isolation_reason = cluster_isolates_timing(self.worker_facts, cores)
            daemonic = [
                w["name"]
                for w in self.worker_facts
                if w["daemon"] and float(w["resources"].get(TIMING_RESOURCE, 0)) >= 1
            ]
            if daemonic:
                raise UserError(
                    f"dask worker {daemonic[0]}: offers {TIMING_RESOURCE}=1 but is daemonic and cannot "
                    f"start a timed cell's child; start workers with DASK_DISTRIBUTED__WORKER__DAEMON=False"
                )
            self._timed = self.client.get_executor(pure=False, resources={TIMING_RESOURCE: 1})
            self._untimed = self.client.get_executor(pure=False)
            self._checked_timing = False
        except BaseException:
            self._close()
            raise

    def _workers_info(self) -> dict:
        if "n_workers" in inspect.signature(self.client.scheduler_info).parameters:
            return self.client.scheduler_info(n_workers=-1)["workers"]  # newer: default lists 5 only
        return self.client.scheduler_info()["workers"]

    def _collect_facts(self) -> list[dict]:
        from mpcbench.harness.run import dask_worker

        info = self._workers_info()
        facts = self.client.run(dask_worker.worker_facts) if info else {}
        out = []
        for addr, w in sorted(info.items()):
            f = facts.get(addr, {})
            out.append(
                {
                    "address": addr,
                    "name": str(w.get("name", addr)),
                    "nthreads": int(w.get("nthreads", 1)),
                    "resources": dict(w.get("resources") or {}),
                    "host": f.get("host", w.get("host")),
                    "affinity": f.get("affinity", []),
                    "daemon": f.get("daemon", True),
                    "pid": f.get("pid"),
                    "versions": f.get("versions", {}),
                }
            )
        return out

    @property
    def address(self) -> str:
        return self.client.scheduler.address

    def describe(self) -> dict:
        """Plain facts for machine.json: kind, scheduler, the workers seen at connection, isolation."""
        return {
            "executor": "dask",
            "local_cluster": self._cluster is not None,
            "scheduler": self.address,
            "cores": self.cores,
            "isolates_timing": self.isolates_timing,
            "isolation_reason": self.isolation_reason,
            "workers": [
                {k: w[k] for k in ("name", "host", "nthreads", "resources", "affinity")} for w in self.worker_facts
            ],
        }

    def submit(self, fn, /, *args, **kwargs):
        if _is_timed(args):
            if not self._checked_timing and not any(
                float((w.get("resources") or {}).get(TIMING_RESOURCE, 0)) >= 1 for w in self._workers_info().values()
            ):
                print(
                    f"mpcbench: timed cells wait for a Dask worker started with --resources {TIMING_RESOURCE}=1; "
                    f"none is connected",
                    file=sys.stderr,
                )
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


def check_scheduler_address(addr: str, flag: str = "--scheduler") -> None:
    proto, sep, rest = addr.partition("://")
    host, colon, port = rest.rpartition(":")
    if not sep or not proto or not colon or not host or not port.isdigit():
        raise UserError(f"{flag}: expected an address like tcp://HOST:PORT, got {addr!r}")


def check_scheduler_file(path: str) -> None:
    import json

    what = 'expected a Dask scheduler file (JSON with an "address", as `dask scheduler --scheduler-file` writes)'
    if not os.path.isfile(path):
        raise UserError(f"{path}: --scheduler-file: {what}, got no such file")
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise UserError(f"{path}: --scheduler-file: {what}, got unreadable JSON ({type(exc).__name__})") from None
    if not isinstance(data, dict) or not isinstance(data.get("address"), str):
        raise UserError(
            f"{path}: address: {what}, got {type(data.get('address') if isinstance(data, dict) else data).__name__}"
        )
    check_scheduler_address(data["address"], flag=f"{path}: address")
