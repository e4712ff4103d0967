"""Problem files (TOML, spec section 10): strict parsing into one frozen `Problem`.

Only ``id`` and ``[reference]`` are required; everything else defaults to the spec
(AUV of Table 1, sections 6-7). Unknown keys, wrong types and bad values raise
`ProblemError` (``FILE: KEY: expected ..., got ...``). Expressions are parsed by
`mpcbench.spec.expressions` (a whitelist, never ``eval``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import re
from dataclasses import dataclass, field, fields
from pathlib import Path

import casadi as ca

from mpcbench.errors import ProblemError
from mpcbench.spec.strict import Table as _Table
from mpcbench.spec.support import MAX_SUPPORT, OFFLINE, ONLINE, SupportPlan
from mpcbench.spec.references import Disturbance, Reference
from mpcbench.model.vehicle import Vehicle, VehicleParams, make_vehicle
from mpcbench.spec.problem_tables import _canonical, _parse_disturbance, _parse_plant, _parse_reference
from mpcbench.spec.problem_tables import MAX_PLANT_FACTOR as MAX_PLANT_FACTOR
from mpcbench.spec.problem_tables import PLANT_COEFFICIENTS as PLANT_COEFFICIENTS
from mpcbench.spec.problem_tables import _disturbance_parts as _disturbance_parts

R_SPEC = 1e-6  # [1/N^2] the spec's input weight (section 6)
R_PAPER = 1e-3  # [1/N^2] the paper's literal value, kept as the named override R = "paper"
_ID = re.compile(r"^[a-z0-9]+(-[a-z0-9]+)*$")

# Sane upper limits, checked at load (a file beyond them is refused, never run out of memory)
MAX_FILE_BYTES = 1_000_000  # problem file size
MAX_HORIZON = 200  # N
MAX_STEPS = 1_000_000  # duration / dt
MAX_SUBSTEPS = 1000  # sim.plant_substeps
MAX_GP_SAMPLES = 5000  # gp.n_samples (the GP fit is O(n^3))
MAX_RESTARTS = 100  # gp.restarts


@dataclass(frozen=True)
class PidGains:
    """Cascade PID [choice, spec 7a]: position P (world, velocity feed-forward), velocity PI."""

    kp: tuple  # [1/s] position (x, y[, z]) and yaw gains -> velocity command
    kv: tuple  # [N s/m, N m s/rad] velocity-loop proportional gains (u, v[, w], r)
    ki: tuple  # [N/m, N m/rad] velocity-loop integral gains


PID_POSITION_BANDWIDTH = 4.0  # [rad/s] default position-loop gain [choice]
PID_VELOCITY_BANDWIDTH = 20.0  # [rad/s] default velocity-loop bandwidth [choice]


def default_pid(vehicle: Vehicle) -> PidGains:
    """Bandwidth design on the nominal (rigid-body) masses: kp = wp, kv = m wv, ki = m wv^2 / 4."""
    n = vehicle.npos + 1
    wp, wv = PID_POSITION_BANDWIDTH, PID_VELOCITY_BANDWIDTH
    mass = [vehicle.params.m] * (n - 1) + [vehicle.params.Iz]
    return PidGains(kp=(wp,) * n, kv=tuple(m * wv for m in mass), ki=tuple(m * wv**2 / 4 for m in mass))


@dataclass(frozen=True)
class GpSettings:
    """GP residual model settings (spec section 5)."""

    n_samples: int = 100  # offline LHS samples
    seed: int = 0  # LHS samples (the fit itself uses no random numbers)
    support_size: int = 20  # M for offline GP-MPC
    selection: str = "greedy_dmin"  # "greedy_dmin" (paper) | "farthest"
    online_offline: int = 15  # offline points kept by online GP-MPC
    online_window: int = 5  # FIFO window of closed-loop samples
    restarts: int = 8  # hyperparameter-fit low-discrepancy starts beyond the default start
    box_velocity: tuple | None = None  # [m/s, rad/s] sampling box |nu| <=; default: the velocity limits
    box_thrust: float | None = None  # [N] sampling box |F| <=; default: the thrust limit
    data: tuple = ()  # [gp] data: logs (`spec.logs.LogFile`) replacing the LHS samples; () = none


@dataclass(frozen=True)
class Problem:
    """One scenario: vehicle, reference, disturbance, horizon, weights and limits (SI units)."""

    id: str
    description: str
    source: str  # absolute path of the file it came from ("<...>" if none)
    vehicle: Vehicle
    reference: Reference
    disturbance: Disturbance
    duration: float = 10.0  # [s]
    dt: float = 0.05  # [s] control period
    horizon: int = 5  # N
    initial_state: tuple = ()  # vehicle state order
    Q: tuple = ()  # stage state weights (nx)
    R: tuple = ()  # [1/N^2] input weights (nu)
    Qend: tuple = ()  # terminal weights (nx) [choice: Q]
    thrust_limit: float = 60.0  # [N] |F_i| <= [choice]
    velocity_limits: tuple = ()  # [m/s, rad/s] |nu_i| <=
    velocity_slack: float = 0.0  # L1 weight of the velocity-bound slacks (cost per unit of limit); 0: hard
    noise_std: tuple = ()  # measurement noise std per state
    noise_seed: int = 0
    plant_substeps: int = 10  # [choice] RK4 substeps of the plant per control step
    plant_scale: tuple = ()  # ((coefficient, multiplier), ...) of the [plant] table, sorted by name
    pid: PidGains | None = None
    gp: GpSettings = field(default_factory=GpSettings)
    paper: dict = field(default_factory=dict)
    sha256: str = ""  # of the file's bytes ("" if not read from a file)

    @property
    def steps(self) -> int:
        """Control steps: errors are sampled at t_k = k dt, k = 0..steps-1 (spec section 7)."""
        return int(round(self.duration / self.dt))

    def settings(self) -> dict:
        """The run result's ``settings.problem``: the file (absolute path, sha256 of its bytes) and
        the full parsed problem as `problem_record` (re-run it with `problem_from_record`)."""
        return {"source": self.source, "sha256": self.sha256, "record": problem_record(self)}

    def replace(self, **changes) -> "Problem":
        return dataclasses.replace(self, **changes)

    @property
    def plant_vehicle(self) -> Vehicle:
        """The vehicle the simulator integrates: ``vehicle`` with the [plant] multipliers applied to its
        Table 1 coefficients. The nominal model, the offline GP's training data and PID see ``vehicle``;
        the plant and `oracle-mpc` (which knows the plant) see this one."""
        if not self.plant_scale:
            return self.vehicle
        p = self.vehicle.params
        scaled = dataclasses.replace(p, **{k: getattr(p, k) * f for k, f in self.plant_scale})
        return Vehicle(self.vehicle.kind, scaled)


# ---- loading --------------------------------------------------------------------------------------
def load_problem(path: str | Path) -> Problem:
    """Read and validate one problem file (UTF-8 TOML, ``id`` = the file's stem). Raises ProblemError
    on any mistake; the Problem records the absolute path and the sha256 of the bytes read. The logs
    of ``[gp] data`` are read relative to the file's directory."""
    path = Path(path)
    name = str(path)
    from mpcbench.spec.strict import read_text_file

    raw, text = read_text_file(path, MAX_FILE_BYTES, "a problem file")
    from mpcbench.spec.strict import parse_toml

    data = parse_toml(text, name)
    pb = parse_problem(data, name, base_dir=path.parent)
    if pb.id != path.stem:
        raise ProblemError(
            name, "id", f"the file's stem {path.stem!r} (problems are found and run by file name)", pb.id
        )
    return pb.replace(source=str(path.resolve()), sha256=hashlib.sha256(raw).hexdigest())


def parse_problem(data: dict, name: str = "<problem>", *, base_dir=None, logs: dict | None = None) -> Problem:
    """Validate a parsed problem table. ``[gp] data`` logs: their content from ``logs`` ({name as
    written: text}, as a bench cell carries it) when given there, else read from ``base_dir`` (default:
    the directory of ``name`` when it is a file path)."""
    top = _Table(name, data)
    pid_ = top.string("id")
    if not _ID.match(pid_):
        raise top.err("id", "a kebab-case id (lowercase letters, digits, '-')", pid_)
    description = top.string("description", "")
    vehicle = _parse_vehicle(top)
    nx, nu, nv = vehicle.nx, vehicle.nu, vehicle.nv
    duration, dt = _parse_duration(top)
    horizon = top.number("horizon", 5, integer=True, minimum=1, maximum=MAX_HORIZON)
    x_init = top.numbers("initial_state", nx, [0.0] * nx)

    t = ca.SX.sym("t")
    if "reference" not in data:
        raise top.err("reference", "a [reference] table", "nothing (missing)")
    reference = _parse_reference(top.table("reference"), vehicle, t, duration + horizon * dt, dt)
    disturbance = _parse_disturbance(top.table("disturbance"), vehicle, t)

    w = top.table("weights")
    default_Q = [10, 10, 10, 1, 0.1, 0.1, 0.1, 0.1] if vehicle.heave else [10, 10, 10, 0.01, 0.01, 0.01]
    Q = w.numbers("Q", nx, default_Q, nonneg=True)
    R = _parse_R(w, nu)
    Qend = _parse_qend(w, Q)
    w.finish()

    thrust, vel, slack_w = _parse_limits(top, vehicle, x_init)

    sen = top.table("sensor")
    noise = sen.numbers("noise_std", nx, [0.0] * nx, nonneg=True)
    seed = sen.number("seed", 0, integer=True, nonneg=True)
    sen.finish()

    sim = top.table("sim")
    substeps = sim.number("plant_substeps", 10, integer=True, minimum=1, maximum=MAX_SUBSTEPS)
    sim.finish()
    plant_scale = _parse_plant(top.table("plant"))

    pid = _parse_pid(top, vehicle)

    if base_dir is None and not name.startswith("<"):
        base_dir = Path(name).parent
    gp = _parse_gp(top.table("gp"), nv, lambda tab: _parse_gp_data(tab, base_dir, logs, vehicle, dt, thrust))
    paper = _parse_paper(top.table("paper"))
    top.finish()
    return Problem(
        id=pid_,
        description=description,
        source=name,
        vehicle=vehicle,
        reference=reference,
        disturbance=disturbance,
        duration=duration,
        dt=dt,
        horizon=horizon,
        initial_state=x_init,
        Q=Q,
        R=R,
        Qend=Qend,
        thrust_limit=thrust,
        velocity_limits=vel,
        velocity_slack=slack_w,
        noise_std=noise,
        noise_seed=seed,
        plant_substeps=substeps,
        plant_scale=plant_scale,
        pid=pid,
        gp=gp,
        paper=paper,
    )


def _parse_vehicle(top: _Table):
    """``vehicle`` (auv | surface) with its ``[vehicle_params]`` overrides: the `Vehicle`."""
    kind = top.string("vehicle", "auv", choices=("auv", "surface"))
    vp = top.table("vehicle_params")
    overrides = {}
    for f in fields(VehicleParams):
        if vp.has(f.name):
            overrides[f.name] = float(vp.number(f.name, positive=f.name not in ("Xu", "Yv", "Zw", "Nr"), nonneg=True))
    vp.finish()
    return make_vehicle(kind, overrides)


def _parse_duration(top: _Table) -> tuple[float, float]:
    """(duration [s], dt [s]): dt divides the duration into at most `MAX_STEPS` whole steps."""
    duration = float(top.number("duration", 10.0, positive=True))
    dt = float(top.number("dt", 0.05, positive=True))
    if dt > duration:
        raise top.err("dt", f"a control period <= duration ({duration} s)", dt)
    if not duration / dt <= MAX_STEPS:
        raise top.err("dt", f"at most {MAX_STEPS} control steps (duration / dt, duration = {duration:g} s)", dt)
    if abs(duration / dt - round(duration / dt)) > 1e-9 * max(1.0, duration / dt):
        raise top.err("dt", f"a control period that divides duration ({duration} s) into whole steps", dt)
    return duration, dt


def _parse_limits(top: _Table, vehicle, x_init) -> tuple:
    """``[limits]``: (thrust [N], velocity limits, velocity slack weight); the initial state within them."""
    nv = vehicle.nv
    lim = top.table("limits")
    thrust = float(lim.number("thrust", 60.0, positive=True))
    default_v = [2.5, 1.5, 1.0, math.pi / 2] if vehicle.heave else [1.0, 0.5, math.pi]
    vel = lim.numbers("velocity", nv, default_v, positive=True)
    slack_w = float(lim.number("velocity_slack", 0.0, nonneg=True))
    lim.finish()
    for i, vi in enumerate(vehicle.vel_idx):
        if abs(x_init[vi]) > vel[i]:
            raise top.err(
                "initial_state", f"|{vehicle.state_names[vi]}| <= limits.velocity[{i}] = {vel[i]}", x_init[vi]
            )
    return thrust, vel, slack_w


def _parse_pid(top: _Table, vehicle) -> PidGains | None:
    """``[pid]`` gains (None: the defaults, `default_pid`)."""
    nv = vehicle.nv
    pid = None
    if top.has("pid"):
        pt = top.table("pid")
        n = vehicle.npos + 1
        pid = PidGains(
            kp=pt.numbers("kp", n, nonneg=True),
            kv=pt.numbers("kv", nv, nonneg=True),
            ki=pt.numbers("ki", nv, nonneg=True),
        )
        pt.finish()
    else:
        top.raw("pid")
    return pid


def _parse_R(w: _Table, nu: int) -> tuple:
    v = w.raw("R", R_SPEC)
    if isinstance(v, str):
        named = {"spec": R_SPEC, "paper": R_PAPER}
        if v not in named:
            raise w.err("R", 'a number, a list of numbers, "spec" (1e-6) or "paper" (1e-3)', v)
        return (named[v],) * nu
    w.data = dict(w.data, R=v)
    return w.numbers("R", nu, nonneg=True, allow_scalar=True)


def _parse_qend(w: _Table, Q: tuple) -> tuple:
    v = w.raw("Qend", "Q")
    if isinstance(v, str):
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)?\s*\*?\s*Q\s*", v)
        if not m:
            raise w.err("Qend", '"Q", a factor like "3Q", or a list of numbers', v)
        factor = float(m.group(1)) if m.group(1) else 1.0
        return tuple(factor * q for q in Q)
    return w.numbers("Qend", len(Q), nonneg=True)


def _parse_gp_data(tab: _Table, base_dir, logs: dict | None, vehicle: Vehicle, dt: float, thrust: float) -> tuple:
    """``[gp] data``: a list of log paths relative to the problem file (or, in a record, tables
    ``{file, sha256}``); each log is read and validated (`mpcbench.spec.logs`) now."""
    if not tab.has("data"):
        return ()
    from mpcbench.spec import logs as logmod

    v = tab.raw("data")
    what = 'a non-empty list of log paths relative to the problem file (e.g. ["logs/run1.csv"])'
    if not isinstance(v, list) or not v:
        raise tab.err("data", what, v)
    out = []
    for i, ent in enumerate(v):
        want = None
        if isinstance(ent, dict) and set(ent) == {"file", "sha256"} and all(isinstance(a, str) for a in ent.values()):
            ent, want = ent["file"], ent["sha256"]
        if not isinstance(ent, str) or not ent:
            raise tab.err(f"data[{i}]", what, ent)
        if logs is not None and ent in logs:
            lg = logmod.log_from_text(ent, logs[ent])
        elif base_dir is not None:
            lg = logmod.read_log_file(Path(base_dir) / ent, ent)
        else:
            raise tab.err(f"data[{i}]", "the log's content (no directory to read it from)", ent)
        if want is not None and lg.sha256 != want:
            raise tab.err(
                f"data[{i}]",
                f"the log {ent} with sha256 {want[:16]}... as recorded",
                f"content with sha256 {lg.sha256[:16]}...",
            )
        if lg in [o for o, _ in out]:
            raise tab.err(f"data[{i}]", "each log once", ent)
        arr = logmod.log_arrays(_LogCtx(vehicle, dt, thrust), lg)  # validated now, before anything runs
        out.append((lg, len(arr.t)))
    return tuple(out)


@dataclass(frozen=True)
class _LogCtx:
    """What a log is validated against (the parts of a Problem `spec.logs` reads)."""

    vehicle: Vehicle
    dt: float
    thrust_limit: float


def _parse_gp(tab: _Table, nv: int, data_reader=None) -> GpSettings:
    d = GpSettings()
    data = data_reader(tab) if data_reader is not None else ()  # ((LogFile, rows), ...)
    data_rows = [n for _, n in data]
    g = GpSettings(
        n_samples=tab.number("n_samples", d.n_samples, integer=True, minimum=2, maximum=MAX_GP_SAMPLES),
        seed=tab.number("seed", d.seed, integer=True, nonneg=True),
        support_size=tab.number("support_size", d.support_size, integer=True, minimum=1, maximum=MAX_SUPPORT),
        selection=tab.string("selection", d.selection, choices=("greedy_dmin", "farthest")),
        online_offline=tab.number("online_offline", d.online_offline, integer=True, minimum=1, maximum=MAX_SUPPORT),
        online_window=tab.number("online_window", d.online_window, integer=True, minimum=1, maximum=MAX_SUPPORT),
        restarts=tab.number("restarts", d.restarts, integer=True, nonneg=True, maximum=MAX_RESTARTS),
        box_velocity=tab.numbers("box_velocity", nv, positive=True) if tab.has("box_velocity") else None,
        box_thrust=float(tab.number("box_thrust", positive=True)) if tab.has("box_thrust") else None,
        data=tuple(lg for lg, _ in data),
    )
    if g.data:
        from mpcbench.spec.logs import MAX_POOL

        samples = sum(n - 1 for n in data_rows)
        if samples > MAX_POOL:
            raise tab.err(
                "data",
                f"logs with at most {MAX_POOL} residual samples in total (the selection stores all pairwise distances)",
                f"{samples} samples",
            )
        if g.n_samples > samples:
            raise tab.err(
                "n_samples",
                f"an integer <= the {samples} residual samples of gp.data "
                "(the training points are selected from the logs)",
                g.n_samples,
            )
    for ctl, key in ((OFFLINE, "support_size"), (ONLINE, "online_offline")):  # each GP controller's default M
        M = SupportPlan.default_M(g, ctl)
        found = SupportPlan.problem(g, ctl, M)
        if found is not None:
            raise tab.err(key, f"a value for which the default M = {M} of {ctl} fits ({found[0]})", getattr(g, key))
    tab.finish()
    return g


def _parse_paper(tab: _Table) -> dict:
    """[paper]: ``table`` (int), ``columns`` (controller names), and metric rows (lists, one per column)."""
    out = {}
    if not tab.data:
        return out
    out["table"] = tab.number("table", integer=True, minimum=1)
    from mpcbench.spec.names import CONTROLLER_NAMES

    cols = tab.raw("columns")
    if not isinstance(cols, list) or not cols or any(c not in CONTROLLER_NAMES for c in cols):
        raise tab.err("columns", "a list of controller names (" + ", ".join(CONTROLLER_NAMES) + ")", cols)
    out["columns"] = cols
    rows = {}
    for k in list(tab.data):
        if k in ("table", "columns"):
            continue
        rows[k] = list(tab.numbers(k, len(cols), nonneg=True))
    out["metrics"] = rows
    return out


def problem_record(problem: Problem) -> dict:
    """The full parsed problem as plain, canonical JSON data in the problem-file schema: every
    default filled in, numbers as floats (integer settings as ints), lists for vectors. Two files
    that parse to the same problem give the same record (comments, key order and omitted
    defaults do not matter). ``problem_from_record(problem_record(p))`` rebuilds ``p`` (given the
    content of its ``[gp] data`` logs, which the record names by file and sha256).
    Not included: the file's path and sha256 (`Problem.settings` carries them)."""
    pb = problem
    rec = {
        "id": pb.id,
        "description": pb.description,
        "vehicle": pb.vehicle.kind,
        "vehicle_params": {f.name: float(getattr(pb.vehicle.params, f.name)) for f in fields(VehicleParams)},
        "duration": float(pb.duration),
        "dt": float(pb.dt),
        "horizon": int(pb.horizon),
        "initial_state": _canonical(pb.initial_state),
        "reference": dict(pb.reference.spec) or {"kind": pb.reference.kind},
        "disturbance": dict(pb.disturbance.spec) or {"kind": pb.disturbance.kind, "frame": pb.disturbance.frame},
        "weights": {"Q": _canonical(pb.Q), "R": _canonical(pb.R), "Qend": _canonical(pb.Qend)},
        "limits": {"thrust": float(pb.thrust_limit), "velocity": _canonical(pb.velocity_limits)},
        "sensor": {"noise_std": _canonical(pb.noise_std), "seed": int(pb.noise_seed)},
        "sim": {"plant_substeps": int(pb.plant_substeps)},
    }
    if pb.velocity_slack:  # only when set, so the records (and hashes) of hard-bounded problems do not change
        rec["limits"]["velocity_slack"] = float(pb.velocity_slack)
    if pb.plant_scale:  # only when set, so the records (and hashes) of problems without one do not change
        rec["plant"] = {k: float(f) for k, f in pb.plant_scale}
    if pb.pid is not None:
        rec["pid"] = {k: _canonical(getattr(pb.pid, k)) for k in ("kp", "kv", "ki")}
    gp_rec = {}
    for f in fields(GpSettings):
        v = getattr(pb.gp, f.name)
        if f.name == "data":  # names and hashes of the logs (their bytes travel beside the record)
            if v:
                gp_rec["data"] = [{"file": lg.name, "sha256": lg.sha256} for lg in v]
            continue
        if v is not None:
            gp_rec[f.name] = v if isinstance(v, (int, str)) else _canonical(v)
    rec["gp"] = gp_rec
    if pb.paper:
        rec["paper"] = {
            "table": pb.paper["table"],
            "columns": list(pb.paper["columns"]),
            **{k: _canonical(v) for k, v in pb.paper["metrics"].items()},
        }
    return rec


def problem_from_record(record: dict, source: str = "<record>", *, logs: dict | None = None, base_dir=None) -> Problem:
    """Rebuild the Problem from `problem_record` output (validated like a file named ``source``). A
    record with ``gp.data`` names its logs by file and sha256 only: their content comes from ``logs``
    ({file: text}) or ``base_dir``, and must have the recorded hashes."""
    return parse_problem(record, source, logs=logs, base_dir=base_dir)
