"""CPU affinity for workers: the CPUs this process may use, disjoint CPU slots (one per worker) and
pinning every thread of a process to a slot (Linux ``sched_setaffinity``)."""

from __future__ import annotations

import os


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
    return [cpus[i * cores : (i + 1) * cores] for i in range(workers)]
