"""Machine and version facts recorded with every result."""

from __future__ import annotations

import os
import platform
import sys


def cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo", encoding="utf-8"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


THREAD_COUNT_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")  # pinned to 1 in a timed cell
THREAD_VARS = THREAD_COUNT_VARS + ("OMP_DYNAMIC",)  # the thread settings a record shows
LIMITED_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def limit_threads(n: int = 1, force: bool = False) -> dict:
    """Set OMP/OPENBLAS/MKL thread counts to ``n`` (a value the user set is kept unless ``force``).

    Call before numpy/BLAS load (the CLI and the tests call it first thing); with ``force`` the
    thread pools of libraries already loaded are limited too (threadpoolctl, when installed). Returns the values.
    """
    for var in LIMITED_VARS:
        if force:
            os.environ[var] = str(n)
        else:
            os.environ.setdefault(var, str(n))
    if force and "numpy" in sys.modules:
        try:
            from threadpoolctl import threadpool_limits

            threadpool_limits(limits=n)
        except ImportError:  # threadpoolctl is optional: the variables still hold for new processes
            pass
    return {var: os.environ[var] for var in LIMITED_VARS}


def machine_info() -> dict:
    try:
        aff = sorted(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        aff = None
    return {
        "cpu": cpu_name(),
        "cores": os.cpu_count(),
        "affinity": aff,
        "threads": {k: os.environ.get(k) for k in THREAD_VARS},
        "platform": platform.platform(),
    }


def versions(extra: dict | None = None) -> dict:
    import casadi
    import numpy
    import scipy

    from mpcbench import __version__

    out = {
        "mpcbench": __version__,
        "python": sys.version.split()[0],
        "casadi": casadi.__version__,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
    }
    out.update(extra or {})
    return out


# ---- the load a timed cell runs under ----------------------------------------------------------------
BUSY_CALIB_RATIO = 1.5  # the calibration probe over 1.5x the stored reference: busy
BUSY_STEAL = 0.05  # over 5 % of CPU time stolen by the hypervisor during the cell: busy
BUSY_LOAD_PER_CPU = 1.0  # 1-minute load average over the number of CPUs at the cell's start: busy


def cpu_jiffies() -> tuple[int, int] | None:
    """(steal, total) jiffies of the aggregate ``cpu`` line of /proc/stat; None where unavailable."""
    try:
        with open("/proc/stat", encoding="utf-8") as fh:
            parts = fh.readline().split()
    except OSError:
        return None
    if not parts or parts[0] != "cpu" or len(parts) < 9:
        return None
    vals = [int(v) for v in parts[1:]]
    return vals[7], sum(vals[:8])  # user nice system idle iowait irq softirq steal (guest counted in user)


def load_reading(probe: bool = True) -> dict:
    """{loadavg (1 min), jiffies (steal, total), probe_ms (the calibration workload, min of 3) or None}."""
    try:
        la = os.getloadavg()[0]
    except OSError:
        la = None
    out = {"loadavg": la, "jiffies": cpu_jiffies(), "probe_ms": None}
    if probe:
        from mpcbench.util.calibrate import probe_ms

        out["probe_ms"] = probe_ms()
    return out


def steal_share(before: dict, after: dict) -> float | None:
    """Share of CPU time stolen between two readings (from their /proc/stat jiffies)."""
    a, b = before.get("jiffies"), after.get("jiffies")
    if not a or not b or b[1] <= a[1]:
        return None
    return (b[0] - a[0]) / (b[1] - a[1])


def busy_verdict(before: dict, after: dict, reference_ms: float | None, ncpu: int | None = None) -> dict:
    """The load columns of a timed cell and whether it ran on a busy machine (the bands above).

    Returns {load_avg, cpu_steal, calib_before_ms, calib_after_ms, calib_ref_ms, busy, busy_reason};
    ``busy`` is None when nothing could be measured, reasons joined by '; '."""
    ncpu = ncpu or os.cpu_count() or 1
    steal = steal_share(before, after)
    la = before.get("loadavg")
    pb, pa = before.get("probe_ms"), after.get("probe_ms")
    reasons = []
    if reference_ms and pb is not None and pa is not None:
        worst = max(pb, pa)
        if worst > BUSY_CALIB_RATIO * reference_ms:
            reasons.append(f"calibration probe {worst:.1f} ms > {BUSY_CALIB_RATIO:g} x reference {reference_ms:.1f} ms")
    if steal is not None and steal > BUSY_STEAL:
        reasons.append(f"CPU steal {100 * steal:.1f}% > {100 * BUSY_STEAL:g}%")
    if la is not None and la > BUSY_LOAD_PER_CPU * ncpu:
        reasons.append(f"load average {la:.2f} > {BUSY_LOAD_PER_CPU * ncpu:g} ({ncpu} CPUs)")
    measured = any(v is not None for v in (steal, la, pb, pa))
    return {
        "load_avg": la,
        "cpu_steal": steal,
        "calib_before_ms": pb,
        "calib_after_ms": pa,
        "calib_ref_ms": reference_ms,
        "busy": (bool(reasons) if measured else None),
        "busy_reason": "; ".join(reasons) or None,
    }
