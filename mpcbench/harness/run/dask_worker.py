"""What runs inside a Dask worker apart from cells: the worker set-up plugin and a fact probe.

Imported only when ``distributed`` is installed (process-pool workers never import Dask).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import socket

from distributed.diagnostics.plugin import WorkerPlugin

# package_versions: the versions that must agree between client and workers (they enter the config hash)
from mpcbench.harness.store.provenance import package_versions  # noqa: F401
from mpcbench.util.machine import THREAD_COUNT_VARS
from mpcbench.harness.run.pinning import affinity, pin_all_threads


class MpcbenchWorkerSetup(WorkerPlugin):
    """Dask worker plugin: sets MPCBENCH_WORKER (``dask-<name>``), BLAS threads to 1 and, for a
    LocalCluster started with CPU slots, pins worker `name` to its slot (all threads)."""

    idempotent = False

    def __init__(self, slots=None):
        self.slots = slots

    def setup(self, worker):
        os.environ["MPCBENCH_WORKER"] = f"dask-{worker.name}"
        for var in THREAD_COUNT_VARS:
            os.environ.setdefault(var, "1")
        if self.slots:
            try:
                index = int(worker.name)
            except (TypeError, ValueError):
                return
            pin_all_threads(self.slots[index % len(self.slots)])


def worker_facts() -> dict:
    """Run on a Dask worker: host, CPU affinity, whether the process is daemonic, versions."""
    return {
        "host": socket.gethostname(),
        "affinity": affinity(),
        "daemon": bool(mp.current_process().daemon),
        "pid": os.getpid(),
        "versions": package_versions(),
    }
