"""pytest-benchmark suite set-up: timing hygiene first, then the recorded steps it times.

Run from the repository root (docs/timing-method.md, "Timing suite (pytest-benchmark)"):

    python -m pytest benchmarks --benchmark-json reports/latest/timing.json

Before numpy, CasADi or any solver is imported (this file is loaded before the test modules),
the thread variables are forced to 1 and the process (every thread) is confined to the CPUs
of ``MPCBENCH_BENCH_CPUS`` (comma-separated ids; default: the first two CPUs this process may
use, the suites' ``cores = 2``); threadpoolctl then limits every BLAS/OpenMP pool to one
thread. The settings, the pools as threadpoolctl sees them, the CPU model and the package
versions go into pytest-benchmark's machine info (``machine_info["mpcbench"]``).

What is timed, and how many rounds: see ``test_step_timing.py``.
"""

from __future__ import annotations

import os
import sys

from mpcbench.util.machine import THREAD_VARS  # os/platform only: imports no numpy

# ---- hygiene: before numpy / casadi / solvers load -------------------------------------------------
NUMPY_PRELOADED = "numpy" in sys.modules  # True would mean a plugin imported numpy first
FORCED_THREADS = {
    v: "1"
    for v in (
        "OMP_NUM_THREADS",
        "OPENBLAS_NUM_THREADS",
        "MKL_NUM_THREADS",
        "VECLIB_MAXIMUM_THREADS",
        "NUMEXPR_NUM_THREADS",
    )
}
FORCED_THREADS["OMP_DYNAMIC"] = "FALSE"
os.environ.update(FORCED_THREADS)
CPUS_ENV = "MPCBENCH_BENCH_CPUS"


def _confine() -> list[int] | None:
    """Pin every thread of this process to the chosen CPUs; returns the affinity set (None: no API)."""
    if not hasattr(os, "sched_setaffinity"):  # pragma: no cover - not Linux
        return None
    allowed = sorted(os.sched_getaffinity(0))
    raw = os.environ.get(CPUS_ENV, "").strip()
    if raw:
        try:
            cpus = sorted({int(c) for c in raw.split(",") if c.strip()})
        except ValueError:
            raise SystemExit(f"{CPUS_ENV}: expected comma-separated CPU ids, got {raw!r}") from None
        if not cpus or not set(cpus) <= set(allowed):
            raise SystemExit(f"{CPUS_ENV}: expected CPU ids among {allowed}, got {raw!r}")
    else:
        cpus = allowed[:2]
    tids = [int(t) for t in os.listdir("/proc/self/task")] if os.path.isdir("/proc/self/task") else [0]
    for tid in tids:
        os.sched_setaffinity(tid, cpus)
    return sorted(os.sched_getaffinity(0))


AFFINITY = _confine()

import numpy  # noqa: E402,F401  (after the thread variables and the affinity)
from threadpoolctl import threadpool_info, threadpool_limits  # noqa: E402

_LIMITS = threadpool_limits(limits=1)  # kept alive for the session: BLAS/OpenMP pools at one thread

from mpcbench.backends import availability  # noqa: E402
from mpcbench.backends.base import USABLE  # noqa: E402
from mpcbench.backends.presets import all_presets  # noqa: E402
from mpcbench.util.machine import cpu_name, versions  # noqa: E402


# ---- machine info -------------------------------------------------------------------------------------
TIMING_PACKAGES = ("threadpoolctl", "pytest-benchmark")


def _solver_versions() -> dict:
    """The installed versions of the packages a store records (`provenance.version_packages`, derived
    from the solver registry) and of the timing tools; packages not installed are left out."""
    import importlib.metadata as md  # noqa: PLC0415

    from mpcbench.harness.store.provenance import version_packages  # noqa: PLC0415

    out = {}
    for pkg in (*(p for p in version_packages() if p not in ("mpcbench", "numpy", "scipy")), *TIMING_PACKAGES):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            pass
    return out


def pytest_benchmark_update_machine_info(config, machine_info):
    """CPU model, core count, affinity, thread settings and pools, versions, unavailable presets."""
    pools = [{k: d.get(k) for k in ("user_api", "internal_api", "num_threads", "version")} for d in threadpool_info()]
    presets = all_presets()
    unavailable = {}
    for name in sorted(presets):
        ok, why = availability(presets[name])
        if not ok:
            unavailable[name] = why
    machine_info["mpcbench"] = {
        "cpu": cpu_name(),
        "cores": os.cpu_count(),
        "affinity": AFFINITY,
        "affinity_env": os.environ.get(CPUS_ENV),
        "threads": {k: os.environ.get(k) for k in sorted(set(THREAD_VARS) | set(FORCED_THREADS))},
        "threadpools": sorted(pools, key=lambda d: tuple(str(d[k]) for k in ("user_api", "internal_api", "version"))),
        "numpy_preloaded": NUMPY_PRELOADED,
        "versions": {**versions(), **_solver_versions()},
        "unavailable_presets": unavailable,
        "usable_statuses": sorted(USABLE),
    }
