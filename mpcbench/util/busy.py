"""The busy-machine rule: was a timed cell measured on a loaded machine? One definition, used by
`bench` (flags and re-measures), `select` and `report` (busy cells listed, left out of timing
evidence), `compare` (left out of timing verdicts) and the speed targets.

A timed cell takes a reading before its closed loop and one after (`reading`): the 1-minute load
average, the /proc/stat jiffies, the calibration probe (`mpcbench calibrate`'s workload, min of
3, [ms]) and the CPU time of the cell's process including its waited-for children
(``RUSAGE_SELF + RUSAGE_CHILDREN``: compilers count) against the wall clock. The cell is **busy**
when any of these holds (the thresholds are the constants below; their measured rates are in
docs/timing-method.md, from ``reports/gate/busy.md``):

- probe: the larger of the two probes exceeds ``BUSY_CALIB_RATIO`` x the reference, where the
  reference is the machine profile written by ``mpcbench calibrate`` on a quiet machine and
  recorded in the store's machine.json (without one the probe test is not applied, and said);
- steal: the hypervisor stole more than ``BUSY_STEAL`` of the CPU time between the readings;
- CPU share: the cell's process tree (with its live descendants, such as a peer's worker) got less than
  ``BUSY_CPU_SHARE`` of one CPU between the readings (others were running on its core);
- others: processes outside the cell's own process tree (the cell, its waited-for children and its
  live descendants, such as a peer's worker) used more than ``BUSY_OTHERS`` of a CPU between the
  readings, from the machine's non-idle /proc/stat jiffies less the tree's CPU time (another job
  on the machine, wherever the scheduler put it);
- load: the load average at the start exceeds what the machine's other cores carry beside the
  bench's own running process, ``ncpu - cores + 1 + BUSY_LOAD_MARGIN`` (``cores``: the cell's core
  budget; the 1 is the serial bench itself, whose previous cell is in the 1-minute average).
"""

from __future__ import annotations

import os
import time

BUSY_CALIB_RATIO = 1.5  # probe over 1.5x the quiet reference
BUSY_STEAL = 0.05  # over 5 % of CPU time stolen by the hypervisor
BUSY_CPU_SHARE = 0.85  # the cell got under 0.85 of a CPU between its readings
BUSY_OTHERS = 0.5  # processes outside the cell's tree used over half a CPU between its readings
BUSY_LOAD_MARGIN = 0.5  # load average over (CPUs - the cell's cores) + 1 (the bench) + 0.5 at the cell's start
BUSY_RETRIES = 2  # `bench` runs a cell flagged busy again at most this many times (--busy-retries)


def _cpu_line() -> list[int] | None:
    """The aggregate ``cpu`` line of /proc/stat as jiffies (user nice system idle iowait irq softirq steal
    ...; guest is counted in user); None where unavailable."""
    try:
        with open("/proc/stat", encoding="utf-8") as fh:
            parts = fh.readline().split()
    except OSError:
        return None
    if not parts or parts[0] != "cpu" or len(parts) < 9:
        return None
    return [int(v) for v in parts[1:]]


def cpu_jiffies(vals: list[int] | None = None) -> tuple[int, int] | None:
    """(steal, total) jiffies of /proc/stat's ``cpu`` line (``vals``: one already read, `_cpu_line`)."""
    vals = vals if vals is not None else _cpu_line()
    return None if vals is None else (vals[7], sum(vals[:8]))


def busy_jiffies(vals: list[int] | None = None) -> int | None:
    """Non-idle jiffies of the whole machine so far (user nice system irq softirq; not idle, iowait or steal)."""
    vals = vals if vals is not None else _cpu_line()
    return None if vals is None else vals[0] + vals[1] + vals[2] + vals[5] + vals[6]


def tree_cpu_s() -> float | None:
    """CPU time (user + sys) of this process, its waited-for children and its live descendants so far [s]
    (Linux /proc; None elsewhere)."""
    try:
        hz = os.sysconf("SC_CLK_TCK")
        pids = [int(d) for d in os.listdir("/proc") if d.isdigit()]
    except (OSError, ValueError):
        return None
    parent, ticks = {}, {}
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat", encoding="utf-8") as fh:
                text = fh.read()
        except OSError:
            continue  # ended meanwhile
        rest = text[text.rindex(")") + 2 :].split()
        parent[pid], ticks[pid] = int(rest[1]), int(rest[11]) + int(rest[12])
    children: dict = {}
    for pid, pp in parent.items():
        children.setdefault(pp, []).append(pid)
    live, stack, seen = 0, list(children.get(os.getpid(), [])), set()
    while stack:
        pid = stack.pop()
        if pid in seen:
            continue
        seen.add(pid)
        live += ticks.get(pid, 0)
        stack += children.get(pid, [])
    return cpu_s_with_children() + live / hz


def cpu_s_with_children() -> float:
    """CPU time (user + sys) of this process and its waited-for children so far [s]."""
    import resource

    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def reading(probe=None) -> dict:
    """{loadavg (1 min), jiffies (steal, total), busy_jiffies (the machine's non-idle), cpu_s (self + children),
    tree_cpu_s (self, children and live descendants), wall_s (monotonic), probe_ms
    (``probe()``: the calibration workload [ms], `mpcbench.harness.run.calibrate.probe_ms`; None without
    ``probe``)}; CPU and wall are taken first."""
    out: dict = {
        "cpu_s": cpu_s_with_children(),
        "wall_s": time.perf_counter(),
        "tree_cpu_s": tree_cpu_s(),
    }
    vals = _cpu_line()
    out["busy_jiffies"], out["jiffies"] = busy_jiffies(vals), cpu_jiffies(vals)
    try:
        out["loadavg"] = os.getloadavg()[0]
    except OSError:
        out["loadavg"] = None
    out["probe_ms"] = None
    if probe is not None:
        out["probe_ms"] = probe()
    return out


def steal_share(before: dict, after: dict) -> float | None:
    """Share of CPU time stolen between two readings (from their /proc/stat jiffies)."""
    a, b = before.get("jiffies"), after.get("jiffies")
    if not a or not b or b[1] <= a[1]:
        return None
    return (b[0] - a[0]) / (b[1] - a[1])


def others_cpu(before: dict, after: dict, tree: bool = True) -> float | None:
    """CPUs used by processes outside the cell's tree between two readings: the machine's non-idle time
    less the tree's CPU time, over the wall time [CPUs]; None where /proc is unavailable. ``tree=False``: outside
    this process and its waited-for children (`mpcbench calibrate`, whose workload runs in its own process)."""
    key = "tree_cpu_s" if tree else "cpu_s"
    j0, j1, t0, t1 = (
        before.get("busy_jiffies"),
        after.get("busy_jiffies"),
        before.get(key),
        after.get(key),
    )
    w0, w1 = before.get("wall_s"), after.get("wall_s")
    if None in (j0, j1, t0, t1, w0, w1) or w1 <= w0:
        return None
    return max(0.0, ((j1 - j0) / os.sysconf("SC_CLK_TCK") - (t1 - t0)) / (w1 - w0))


def cpu_share(before: dict, after: dict, tree: bool = True) -> float | None:
    """CPU time of the cell's process tree (itself, its waited-for children and its live descendants, such as
    a peer's worker: ``tree_cpu_s``; without /proc the process and its waited-for children, ``cpu_s``) over the
    wall time between two readings [CPUs]. The tree, not the process alone: an acados cell waits on its
    worker's pipe while the worker solves, and measured on the process alone its share fell with the horizon
    on a quiet machine (0.75 at N = 5 to 0.32 at N = 40, acados-rti), flagging every such cell busy."""
    have_tree = before.get("tree_cpu_s") is not None and after.get("tree_cpu_s") is not None
    key = "tree_cpu_s" if tree and have_tree else "cpu_s"  # tree=False: the process alone (`mpcbench calibrate`)
    c0, c1, w0, w1 = before.get(key), after.get(key), before.get("wall_s"), after.get("wall_s")
    if None in (c0, c1, w0, w1) or w1 <= w0:
        return None
    return (c1 - c0) / (w1 - w0)


def judge(
    probe_before: float | None,
    probe_after: float | None,
    reference_ms: float | None,
    steal: float | None,
    share: float | None,
    load: float | None,
    cores: int | None = 1,
    ncpu: int | None = None,
    others: float | None = None,
) -> tuple[bool | None, list[str]]:
    """(busy, reasons) from the measured quantities (``others``: CPUs used outside the cell's process tree,
    `others_cpu`); busy is None when nothing was measured."""
    ncpu = ncpu or os.cpu_count() or 1
    cores = cores or 1
    reasons = []
    if reference_ms and probe_before is not None and probe_after is not None:
        worst = max(probe_before, probe_after)
        if worst > BUSY_CALIB_RATIO * reference_ms:
            reasons.append(f"calibration probe {worst:.1f} ms > {BUSY_CALIB_RATIO:g} x reference {reference_ms:.1f} ms")
    if steal is not None and steal > BUSY_STEAL:
        reasons.append(f"CPU steal {100 * steal:.1f}% > {100 * BUSY_STEAL:g}%")
    if share is not None and share < BUSY_CPU_SHARE:
        reasons.append(f"CPU share {share:.2f} < {BUSY_CPU_SHARE:g} of a CPU")
    if others is not None and others > BUSY_OTHERS:
        reasons.append(f"other processes used {others:.2f} CPUs > {BUSY_OTHERS:g}")
    room = load_bound(cores, ncpu)
    if load is not None and load > room:
        reasons.append(f"load average {load:.2f} > {room:g} ({ncpu} CPUs, {cores} for the cell)")
    measured = any(v is not None for v in (steal, share, load, probe_before, probe_after, others))
    return (bool(reasons) if measured else None), reasons


def busy_verdict(
    before: dict, after: dict, reference_ms: float | None, ncpu: int | None = None, cores: int | None = 1
) -> dict:
    """The load columns of a timed cell from its two readings and whether it ran on a busy machine.

    Returns {load_avg, cpu_steal, cpu_share, others_cpu, calib_before_ms, calib_after_ms, calib_ref_ms,
    busy, busy_reason}; reasons joined by '; '."""
    steal, share, others = steal_share(before, after), cpu_share(before, after), others_cpu(before, after)
    la = before.get("loadavg")
    pb, pa = before.get("probe_ms"), after.get("probe_ms")
    busy, reasons = judge(pb, pa, reference_ms, steal, share, la, cores, ncpu, others=others)
    return {
        "load_avg": la,
        "cpu_steal": steal,
        "cpu_share": share,
        "others_cpu": others,
        "calib_before_ms": pb,
        "calib_after_ms": pa,
        "calib_ref_ms": reference_ms,
        "busy": busy,
        "busy_reason": "; ".join(reasons) or None,
    }


def row_busy(row: dict, reference_ms: float | None = None, ncpu: int | None = None) -> bool | None:
    """The rule applied to a stored row: its recorded ``busy`` (the rule at bench time, CPU share
    included), or busy from its load columns judged again with ``reference_ms`` (a store's quiet
    reference; default the row's ``calib_ref_ms``). None: nothing measured (an untimed row)."""
    busy, _ = judge(
        row.get("calib_before_ms"),
        row.get("calib_after_ms"),
        reference_ms or row.get("calib_ref_ms"),
        row.get("cpu_steal"),
        None,
        row.get("load_avg"),
        row.get("cores") or 1,
        ncpu,
    )
    if row.get("busy") is True or busy is True:
        return True
    return False if (busy is False or row.get("busy") is False) else None


def is_busy(row: dict, reference_ms: float | None = None, ncpu: int | None = None) -> bool:
    """The row was timed on a busy machine (the rule above)."""
    return row_busy(row, reference_ms, ncpu) is True


def load_bound(cores: int | None = 1, ncpu: int | None = None) -> float:
    """The rule's bound on the 1-minute load average for a cell on ``cores`` of ``ncpu`` CPUs."""
    ncpu = ncpu or os.cpu_count() or 1
    return max(0, ncpu - (cores or 1)) + 1 + BUSY_LOAD_MARGIN


def settle(cores: int | None, max_wait_s: float = 90.0, poll_s: float = 2.0) -> tuple[float, float, float]:
    """Wait (at most ``max_wait_s``) until the 1-minute load average is under the rule's bound for a cell on
    ``cores`` CPUs: the average lags about a minute behind, so right after the bench's own accuracy pool
    it still counts those finished processes and would flag quiet timed cells busy.
    Returns (seconds waited, load at the start, load at the end)."""
    bound = load_bound(cores)
    t0 = time.monotonic()
    start = now = os.getloadavg()[0]
    while now > bound and time.monotonic() - t0 < max_wait_s:
        time.sleep(poll_s)
        now = os.getloadavg()[0]
    return time.monotonic() - t0, start, now
