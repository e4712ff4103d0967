"""`mpcbench calibrate`: one fixed workload representative of a controller step, timed [ms].

The workload (``workload_ms``, fixed sizes and counts, nothing random):

1. CasADi: the AUV's nominal dynamics, one RK4 step of dt = 0.05 s and its Jacobian with
   respect to (x, u), as SX functions (CasADi's virtual machine), each called 100 times;
2. a small dense QP: 40 variables, 12 equality constraints, its KKT system (52 x 52)
   assembled and solved by LAPACK (``numpy.linalg.solve``) 60 times with a new gradient each time;
3. numpy glue: 300 rounds of the small-array work of a step (concatenate, slice, clip,
   stack, norm) on 12- and 4-vectors.

One timing is the wall time of all three [ms]; ``calibrate`` takes ``repeats`` timings in
``PROBES`` separate probes and reports the minimum (the least disturbed), the median, each probe's
minimum and their spread. It refuses to store a machine profile taken on a visibly loaded machine
(`quiet_problems`: the calibrating process got less than `busy.BUSY_CPU_SHARE` of a CPU, other processes
used more than `busy.BUSY_OTHERS` of a CPU meanwhile, the probes disagree by more than ``MAX_SPREAD``, or
the load average exceeds what the other cores carry). Run on the vehicle's
computer and here, the ratio of the two numbers is the slowdown factor F of an emulated
target. A factor from one workload is an approximation: caches, memory bandwidth, vector
units and the solver's own mix of work differ between machines and between backends.

The same workload, three timings, is the busy-machine probe a timed cell runs before and
after itself (`mpcbench.util.busy.reading`), compared with the reference value
stored in the store's ``machine.json`` (``calibration``).
"""

from __future__ import annotations

import json
import os
import time
from datetime import datetime, timezone
from pathlib import Path

WORKLOAD = "casadi rk4+jacobian x100, dense KKT 52x52 x60, numpy glue x300 (v1)"
USER_FILE_ENV = (
    "MPCBENCH_CALIBRATION"  # path of the user's calibration file (default ~/.config/mpcbench/calibration.json)
)

_BUILT: dict = {}


def _build():
    if "f" in _BUILT:
        return _BUILT
    import casadi as ca
    import numpy as np
    from mpcbench.model.vehicle import make_vehicle, rk4

    veh = make_vehicle("auv")
    x, u = ca.SX.sym("x", veh.nx), ca.SX.sym("u", veh.nu)
    xn = rk4(veh.f_nominal, x, u, 0.05)
    _BUILT["f"] = ca.Function("cal_step", [x, u], [xn])
    _BUILT["J"] = ca.Function("cal_jac", [x, u], [ca.jacobian(xn, ca.vertcat(x, u))])
    rng = np.random.default_rng(12345)
    n, m = 40, 12
    A = rng.standard_normal((n, n))
    _BUILT["H"] = A @ A.T / n + np.eye(n)
    _BUILT["Aeq"] = rng.standard_normal((m, n))
    _BUILT["g"] = rng.standard_normal(n)
    _BUILT["b"] = rng.standard_normal(m)
    _BUILT["x0"] = 0.1 * np.ones(veh.nx)
    _BUILT["u0"] = np.ones(veh.nu)
    return _BUILT


def workload_ms() -> float:
    """One timing of the workload [ms] (built once per process, outside the timing)."""
    import numpy as np

    b = _build()
    f, J, H, Aeq, g, beq, x0, u0 = b["f"], b["J"], b["H"], b["Aeq"], b["g"], b["b"], b["x0"], b["u0"]
    m = Aeq.shape[0]
    t0 = time.perf_counter()
    x = x0
    for _ in range(100):
        x = np.asarray(f(x0, u0)).ravel()
        J(x0, u0)
    zero = np.zeros((m, m))
    for i in range(60):
        K = np.block([[H, Aeq.T], [Aeq, zero]])
        np.linalg.solve(K, np.concatenate([-g * (1 + 0.01 * i), beq]))
    v = np.zeros(12)
    for i in range(300):
        w = np.concatenate([x[:6], v[6:]])
        w = np.clip(w, -1.0, 1.0)
        s = np.vstack([w, w])[1, :4]
        v = w * 0.5 + float(np.linalg.norm(s)) * 1e-3
    return (time.perf_counter() - t0) * 1e3


PROBES = 5  # separate probes of a calibration (timings split evenly between them)
MAX_SPREAD = 0.10  # the probes' minima may differ by at most 10 % of the smallest on a quiet machine


def measure(repeats: int = 21, probes: int = PROBES) -> dict:
    """{value_ms (min), median_ms, repeats, probes_ms (each probe's minimum), spread (max / min - 1 of
    those), cpu_share (CPU time over wall time of the timings), others_cpu (CPUs used by other processes
    meanwhile, `busy.others_cpu`'s measure), load_avg (1 min, at the start),
    workload, measured_at, cpu, host}."""
    import socket
    import statistics

    from mpcbench.util import busy
    from mpcbench.util.machine import cpu_name

    try:
        load = os.getloadavg()[0]
    except OSError:
        load = None
    workload_ms()  # first call: imports and CasADi's first evaluation, not timed
    probes = max(1, min(probes, repeats))
    r0 = busy.reading()
    groups = [[workload_ms() for _ in range(len(range(i, repeats, probes)))] for i in range(probes)]
    r1 = busy.reading()
    # the workload runs in this process: its own share, and every other process's CPU (children included:
    # nothing this process starts belongs to the calibration) is "others"
    share = busy.cpu_share(r0, r1, tree=False)
    others = busy.others_cpu(r0, r1, tree=False)  # CPUs used by other processes meanwhile (the busy rule's test)
    ts = [t for g in groups for t in g]
    mins = [min(g) for g in groups]
    return {
        "value_ms": min(ts),
        "median_ms": statistics.median(ts),
        "repeats": repeats,
        "probes_ms": mins,
        "spread": max(mins) / min(mins) - 1.0,
        "cpu_share": share,
        "others_cpu": others,
        "load_avg": load,
        "workload": WORKLOAD,
        "measured_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "cpu": cpu_name(),
        "host": socket.gethostname(),
    }


SPREAD_WARN = 1.25  # median / min above this: the timings spread too much to trust the minimum alone


def spread_warning(rec: dict, load: float | None = None) -> str | None:
    """One line when the median of the timings is more than `SPREAD_WARN` times their minimum (the machine
    was busy while it measured: the number may be too low or too high), with the load average; else None."""
    lo, med = rec.get("value_ms"), rec.get("median_ms")
    if not lo or not med or med <= SPREAD_WARN * lo:
        return None
    if load is None:
        try:
            load = os.getloadavg()[0]
        except OSError:
            load = None
    return (
        f"the median {med:.3f} ms is {med / lo:.2f} x the minimum {lo:.3f} ms (more than {SPREAD_WARN:g} x)"
        + (f" at a 1-minute load average of {load:.2f}" if load is not None else "")
        + ": the machine was busy while it measured; calibrate again on a quiet machine"
    )


def quiet_problems(rec: dict, ncpu: int | None = None) -> list[str]:
    """Why a calibration record was not taken on a quiet machine ([]: quiet)."""
    from mpcbench.util.busy import BUSY_CPU_SHARE, BUSY_LOAD_MARGIN, BUSY_OTHERS

    ncpu = ncpu or os.cpu_count() or 1
    out = []
    if rec.get("cpu_share") is not None and rec["cpu_share"] < BUSY_CPU_SHARE:
        out.append(f"the calibration got {rec['cpu_share']:.2f} of a CPU (< {BUSY_CPU_SHARE:g}: others are running)")
    if rec.get("others_cpu") is not None and rec["others_cpu"] > BUSY_OTHERS:
        out.append(f"other processes used {rec['others_cpu']:.2f} CPUs while it measured (> {BUSY_OTHERS:g})")
    if rec.get("spread") is not None and rec["spread"] > MAX_SPREAD:
        out.append(
            f"its {len(rec.get('probes_ms') or [])} probes differ by {100 * rec['spread']:.0f} % (> {100 * MAX_SPREAD:g} %)"
        )
    room = max(0, ncpu - 1) + 1 + BUSY_LOAD_MARGIN  # the calibration itself is one running process
    if rec.get("load_avg") is not None and rec["load_avg"] > room:
        out.append(f"the load average was {rec['load_avg']:.2f} (> {room:g} on {ncpu} CPUs)")
    return out


def profile_problem(rec: dict) -> str | None:
    """Why a stored machine profile cannot be this machine's quiet reference (None: it can)."""
    import socket

    from mpcbench.util.machine import cpu_name

    if "probes_ms" not in rec:
        return "written by an older `mpcbench calibrate` (no probes, spread or load recorded)"
    if rec.get("quiet") is False:
        return "taken on a loaded machine (stored with --force)"
    if rec.get("cpu") != cpu_name() or rec.get("host") != socket.gethostname():
        return f"measured on {rec.get('host')} ({rec.get('cpu')}), not this machine"
    if rec.get("workload") != WORKLOAD:
        return f"another workload ({rec.get('workload')})"
    return None


def probe_ms(n: int = 3) -> float:
    """The busy probe: the minimum of ``n`` workload timings [ms]."""
    workload_ms()
    return min(workload_ms() for _ in range(n))


def user_file() -> Path:
    env = os.environ.get(USER_FILE_ENV)
    if env:
        return Path(env)
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "mpcbench" / "calibration.json"


def read_user_file() -> dict | None:
    """The user's stored calibration, or None (absent or unreadable: not trusted)."""
    p = user_file()
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    v = d.get("value_ms") if isinstance(d, dict) else None
    if isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0:
        return d
    return None
