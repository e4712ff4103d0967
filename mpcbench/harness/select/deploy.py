"""The deployed controller: build the configuration `mpcbench select` wrote (deployment.toml).

Public API (re-exported as ``mpcbench.load_controller``)::

    ctl = load_controller("reports/latest/deployment.toml", "lemniscate")   # or a Problem
    u = ctl.step(t, x)        # thrusts [N] for the measured state x at time t [s]
    ctl.observe(x_next)       # the next measurement: feeds the online GP (no-op otherwise)

`run_deployment` is what ``mpcbench run PROBLEM --config deployment.toml`` runs: the same
controller through the simulator's own loop (`mpcbench.control.simulate.simulate`).
"""

from __future__ import annotations

from mpcbench.spec.names import GP_CONTROLLERS

import dataclasses
import time
from pathlib import Path

from mpcbench.errors import ProblemError, UserError
from mpcbench.harness.select.deploy_load import Deployment, DeploymentInputError, load_deployment
from mpcbench.harness.select.deploy_load import DEPLOYABLE as DEPLOYABLE
from mpcbench.harness.select.deploy_load import DEPLOYMENT_SCHEMA_VERSION as DEPLOYMENT_SCHEMA_VERSION
from mpcbench.harness.select.deploy_load import DEPLOY_KEYS as DEPLOY_KEYS
from mpcbench.harness.select.deploy_load import GP_MODEL_KEYS as GP_MODEL_KEYS
from mpcbench.harness.select.deploy_load import JUDGED_ALONE as JUDGED_ALONE
from mpcbench.harness.select.deploy_load import SCHEMA_VERSIONS as SCHEMA_VERSIONS


def pinned_gp_model(dep: Deployment, problem):
    """(the pinned model or None, what the controller's GP comes from: one line). A model file is read and
    its bytes checked against ``gp_model.sha256`` before anything is built (`gp_record.load_pinned`)."""
    if dep.controller not in GP_CONTROLLERS:
        return None, None
    t = dep.gp_model
    if t is None:
        return None, (
            f"{dep.source} (schema_version {dep.schema_version}) pins no GP model: the GP is fitted "
            "from its [gp] settings on this computer, and may differ from the benchmarked one"
        )
    if t.get("refit"):
        return None, (
            f"{dep.source}: gp_model.refit = true: the GP is fitted from its [gp] settings on this "
            "computer" + (f", not read from {t['file']}" if t.get("file") else "")
        )
    from mpcbench.control.controllers import gp_output_names
    from mpcbench.model import gp_record

    veh = problem.vehicle
    path = Path(dep.source).parent / t["file"]
    pm = gp_record.load_pinned(path, t["sha256"], n_in=len(veh.gp_input_names), n_out=len(gp_output_names(veh)))
    if t.get("model_sha256") and t["model_sha256"] != pm.checksum:
        raise UserError(
            f"{dep.source}: gp_model.model_sha256: expected the checksum of {path} "
            f"({pm.checksum}), got {t['model_sha256']}"
        )
    seed = t.get("seed")
    return pm, f"pinned GP model {path} (model sha256 {pm.checksum[:12]}" + (
        f", gp seed {seed})" if seed is not None else ")"
    )


# Problem dataclass names an older deployment may carry, as problem-file paths
_DATACLASS_PATHS = {"thrust_limit": "limits.thrust", "velocity_limits": "limits.velocity"}


def _override_path(k: str) -> str:
    from mpcbench.harness.plan.suites import OVERRIDE_ALIASES

    return _DATACLASS_PATHS.get(k, OVERRIDE_ALIASES.get(k, k))


def apply_overrides(problem, overrides: dict, source: str = "<overrides>", gp: dict | None = None):
    """The problem with ``overrides`` (suite names: ``R``, ``thrust``, ``weights.R``, ``duration``, ...)
    and ``gp`` (GP settings) applied to its problem-file table and parsed again, with every check and
    limit of a problem file; a mistake is one `ProblemError` naming ``source`` and the key as written
    (``overrides.R``, ``gp.n_samples``)."""
    import difflib

    from mpcbench.harness.plan.suites import OVERRIDE_ALIASES, _apply_path
    from mpcbench.spec.problem import parse_problem, problem_record

    if not overrides and not gp:
        return problem
    table = problem_record(problem)
    paths = {}
    try:
        for k, v in sorted((gp or {}).items()):
            v = list(v) if isinstance(v, tuple) else v
            table = _apply_path(table, f"gp.{k}", v)
            paths[f"gp.{k}"] = f"gp.{k}"
        for k, v in sorted(overrides.items()):
            p = _override_path(k)
            table = _apply_path(table, p, v)
            paths[p] = f"overrides.{k}"
    except ValueError as exc:
        raise ProblemError(source, "overrides", "field paths into a problem file", str(exc)) from None
    logs = {lg.name: lg.text for lg in problem.gp.data} if problem.gp.data else None  # [gp] data: content, not paths
    try:
        pb = parse_problem(table, source, logs=logs)
    except ProblemError as exc:
        key = paths.get(exc.key) or next(
            (w for p, w in paths.items() if exc.key.startswith(p + ".") or exc.key.startswith(p + "[")), None
        )
        if key is not None and exc.expected.startswith("no such key"):
            near = difflib.get_close_matches(key.split(".", 1)[1], sorted(OVERRIDE_ALIASES), n=1)
            raise ProblemError(
                source,
                key,
                "a problem field (a dotted path like weights.R, or one of "
                + ", ".join(sorted(OVERRIDE_ALIASES))
                + ")"
                + (f"; did you mean {near[0]!r}?" if near else ""),
                key.split(".", 1)[1],
            ) from None
        if key is None:  # a check across fields (e.g. dt against duration) that a value broke: name that value
            said = f"{exc.key} {exc.expected}"
            order = [w for w in paths.values() if w.startswith("overrides.")] + [
                w for w in paths.values() if not w.startswith("overrides.")
            ]
            key = next((w for w in order if w.rsplit(".", 1)[-1] in said), order[0])
            raise ProblemError(source, key, f"{exc.expected} ({exc.key} of the problem as deployed)", exc.got) from None
        raise ProblemError(source, key, exc.expected, exc.got) from None
    return pb.replace(source=problem.source, sha256=problem.sha256)


def deployed_problem(dep: Deployment, problem):
    """The problem as the deployment runs it: its GP settings (logs resolved by hash) and overrides applied
    and validated."""
    gp = dict(dep.gp)
    data = gp.pop("data", None)
    if data is not None:
        problem = problem.replace(gp=dataclasses.replace(problem.gp, data=_deployed_logs(dep, problem, data)))
    return apply_overrides(problem, dep.overrides, dep.source, gp=gp)


def _deployed_logs(dep: Deployment, problem, data) -> tuple:
    """The logs a deployment's ``[gp] data`` names ({file, sha256} each): the problem's own log with that
    hash, else the store's snapshot ``inputs/logs/SHA256.csv`` beside deployment.toml; validated
    against the problem (`mpcbench.spec.logs`)."""
    from mpcbench.spec import logs

    what = "an array of tables {file, sha256} (the logs the configuration was chosen with)"
    if not isinstance(data, list) or not data:
        raise ProblemError(dep.source, "gp.data", what, data)
    have = {lg.sha256: lg for lg in problem.gp.data}
    out = []
    for i, ent in enumerate(data):
        if not (
            isinstance(ent, dict) and set(ent) == {"file", "sha256"} and all(isinstance(v, str) for v in ent.values())
        ):
            raise ProblemError(dep.source, f"gp.data[{i}]", what, ent)
        lg = have.get(ent["sha256"])
        if lg is None:
            snap = Path(dep.source).parent / "inputs" / "logs" / f"{ent['sha256']}.csv"
            if snap.is_file():
                lg = logs.read_log_file(snap, ent["file"])
            if lg is None or lg.sha256 != ent["sha256"]:
                raise ProblemError(
                    dep.source,
                    f"gp.data[{i}]",
                    f"the log {ent['file']} with sha256 "
                    f"{ent['sha256'][:16]}... (in the problem's [gp] data or the store's {snap})",
                    "no log with that content",
                )
        logs.log_arrays(problem, lg)
        out.append(lg)
    return tuple(out)


def _problem(problem, problems_dir=None):
    if isinstance(problem, (str, Path)):
        from mpcbench.spec.catalog import get_problem

        return get_problem(str(problem), problems_dir)
    return problem


def build_controller(dep: Deployment, problem):
    """(problem as deployed, controller): the same objects `mpcbench run` builds. Every value is checked
    before anything is built; a mistake is a `UserError` naming the deployment file and the key."""
    from mpcbench.control.controllers import check_support_size, make_controller

    pb = deployed_problem(dep, problem)
    if dep.controller == "pid":
        from mpcbench.control.pid import PidController

        g = dep.pid_gains.get(pb.id)
        if g is None:
            raise UserError(
                f"{dep.source}: problems: expected pid gains for {pb.id} (PID is tuned per problem; "
                f"this deployment has gains for {', '.join(dep.pid_gains)}), got none"
            )
        n, nv = pb.vehicle.npos + 1, pb.vehicle.nv
        if (len(g.kp), len(g.kv), len(g.ki)) != (n, nv, nv):
            raise UserError(
                f"{dep.source}: problems.{pb.id}.pid: expected kp of {n} and kv, ki of {nv} numbers for "
                f"the {pb.vehicle.kind} vehicle, got {len(g.kp)}, {len(g.kv)}, {len(g.ki)}"
            )
        ctl = PidController(pb, g)
        ctl.gp_model_note, ctl.gp_model_refitted = None, False  # PID has no GP
        return pb, ctl
    if dep.support_size is not None:
        check_support_size(pb, dep.controller, dep.support_size, f"{dep.source}: support_size")
    pinned, note = pinned_gp_model(dep, pb)
    try:
        ctl = make_controller(pb, dep.controller, dep.preset, dep.support_size, gp_model=pinned)
    except UserError:
        raise
    except (ValueError, RuntimeError) as exc:
        raise UserError(f"{dep.source}: the controller it names could not be built: {exc}") from None
    ctl.gp_model_note = note  # where the GP came from (None: no GP)
    ctl.gp_model_refitted = note is not None and pinned is None
    return pb, ctl


def run_deployment(dep: Deployment, problem, progress=None):
    """Closed-loop run of the deployment on ``problem``: (result dict of spec section 12, RunLog, controller)."""
    from mpcbench.control.simulate import simulate, summarize
    from mpcbench.util.machine import machine_info, versions

    t0 = time.perf_counter()
    pb, ctl = build_controller(dep, problem)
    setup_s = time.perf_counter() - t0
    log = simulate(pb, ctl, progress=progress)
    result = summarize(pb, ctl, log, setup_s)
    result["versions"] = versions(ctl.backend.versions() if hasattr(ctl, "backend") else {})
    result["machine"] = machine_info()
    result["deployment"] = {
        "file": dep.source,
        "chosen_on": list(dep.problems),
        "schema_version": dep.schema_version,
        "gp_model": ctl.gp_model_note,
        "gp_refitted": ctl.gp_model_refitted,
    }
    return result, log, ctl, pb


class DeployedController:
    """The deployed controller for a user's own loop: ``u = step(t, x)``, then ``observe(x_next)``.

    It drives the same `MpcController` as `mpcbench run`, in the same order as the simulator:
    step k uses the measurement x_k; observe(x_{k+1}) hands (x_k, u_k, x_{k+1}) to the online GP.
    """

    def __init__(self, deployment: Deployment, problem):
        self.deployment = deployment
        self.problem, self.controller = build_controller(deployment, problem)
        self.gp_model_note = self.controller.gp_model_note  # where the GP came from (pinned file or a refit)
        if self.controller.gp_model_refitted:
            import warnings

            warnings.warn(self.gp_model_note, stacklevel=3)
        self.k = 0
        self._x = self._u = None
        self._t: float | None = None  # time of the last step [s]
        self.last_record: dict | None = None  # status, iterations, fallback of the last step
        self.last_refit_s: float | None = None

    def _state(self, arg: str, x):
        """``x`` as a finite float vector of the vehicle's state size, or `DeploymentInputError`."""
        import numpy as np

        v = self.problem.vehicle
        names = ", ".join(getattr(v, "state_names", ()) or ()) or "positions, yaw, body velocities"
        want = f"a finite state vector of shape ({v.nx},) ({names})"
        try:
            a = np.asarray(x, dtype=float)
        except (TypeError, ValueError):
            raise DeploymentInputError(f"{arg}: expected {want}, got {x!r:.60}") from None
        if a.shape != (v.nx,):
            raise DeploymentInputError(f"{arg}: expected {want}, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            bad = [i for i in range(v.nx) if not np.isfinite(a[i])]
            raise DeploymentInputError(f"{arg}: expected {want}, got non-finite entries at index {bad}")
        return a

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self.problem.dt

    def step(self, t: float, x):
        """Thrusts [N] (numpy array, one per thruster) for the measured state x at time t [s].

        ``t``: a finite number of seconds, larger than the previous step's (`reset` starts again);
        ``x``: shape ``(nx,)``, finite. A wrong argument raises `DeploymentInputError` (a `UserError`
        and a `ValueError`) naming it and the expected shape; nothing is solved."""
        import math

        if isinstance(t, bool) or not isinstance(t, (int, float)) and not hasattr(t, "__float__"):
            raise DeploymentInputError(f"t: expected a time in seconds (a finite number), got {t!r:.60}")
        t = float(t)
        if not math.isfinite(t):
            raise DeploymentInputError(f"t: expected a finite time in seconds, got {t}")
        if self._t is not None and not t > self._t:
            raise DeploymentInputError(
                f"t: expected a time after the previous step's t = {self._t:g} s (time "
                f"only moves forward; reset() starts again), got {t:g}"
            )
        x = self._state("x", x)
        u, rec = self.controller.step(self.k, t, x)
        self._x, self._u, self._t, self.last_record = x, u, t, rec
        self.k += 1
        return u

    def observe(self, x_next) -> None:
        """The measurement after the last step's thrusts were applied (feeds the online GP's window)."""
        if self._x is None:
            raise RuntimeError("observe() before step(): call step(t, x) first")
        obs = getattr(self.controller, "observe", None)  # pid: nothing to learn
        x = self._state("x_next", x_next)
        self.last_refit_s = obs(self._x, self._u, x) if obs else None

    def reset(self) -> None:
        """Back to the state right after set-up (no previous plan, empty online window)."""
        self.controller.reset()
        self.k = 0
        self._x = self._u = self._t = self.last_record = None


def load_controller(deployment, problem, problems_dir=None) -> DeployedController:
    """The controller a deployment.toml names, built for ``problem`` (a Problem, an id or a .toml path)."""
    dep = deployment if isinstance(deployment, Deployment) else load_deployment(deployment)
    return DeployedController(dep, _problem(problem, problems_dir))
