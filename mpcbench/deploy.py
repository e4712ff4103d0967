"""The deployed controller: build the configuration `mpcbench select` wrote (deployment.toml).

Public API (re-exported as ``mpcbench.load_controller``)::

    ctl = load_controller("reports/latest/deployment.toml", "lemniscate")   # or a Problem
    u = ctl.step(t, x)        # thrusts [N] for the measured state x at time t [s]
    ctl.observe(x_next)       # the next measurement: feeds the online GP (no-op otherwise)

`run_deployment` is what ``mpcbench run PROBLEM --config deployment.toml`` runs: the same
controller through the simulator's own loop (`mpcbench.control.simulate.simulate`).
"""
from __future__ import annotations

import dataclasses
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

from mpcbench.errors import ProblemError, UserError

DEPLOY_KEYS = {"schema_version", "controller", "solver", "support_size", "overrides", "preset", "gp", "problems",
               "evidence"}
PRESET_KEYS = {"name", "backend", "description", "options", "native"}
DEPLOYABLE = ("nominal-mpc", "offline-gp-mpc", "online-gp-mpc", "oracle-mpc")


@dataclass(frozen=True)
class Deployment:
    """A parsed deployment.toml."""

    source: str
    controller: str
    solver: str
    support_size: int | None
    overrides: dict
    preset: object                 # SolverPreset
    gp: dict                       # GpSettings fields (seed included)
    problems: tuple                # ids it was chosen on
    evidence: dict


def load_deployment(path) -> Deployment:
    """Read and validate deployment.toml: one-line `ProblemError` naming the key on any mistake."""
    from mpcbench.backends.base import SolverPreset
    from mpcbench.spec.problem import GpSettings
    name = str(path)
    from mpcbench.spec.strict import parse_toml
    try:
        data = parse_toml(Path(path).read_text(encoding="utf-8"), name)
    except OSError as exc:
        raise ProblemError(name, "(file)", "a readable deployment.toml", exc.strerror or str(exc)) from None
    except UnicodeDecodeError:
        raise ProblemError(name, "(file)", "UTF-8 text", "undecodable bytes") from None
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(name, "(syntax)", "valid TOML", str(exc)) from None
    _check_schema_version(name, data)
    extra = sorted(set(data) - DEPLOY_KEYS)
    if extra:
        raise ProblemError(name, extra[0], "no such key (unknown)", data[extra[0]])
    ctl = data.get("controller", "nothing (missing)")
    if ctl not in DEPLOYABLE:
        raise ProblemError(name, "controller", "one of " + ", ".join(DEPLOYABLE), ctl)
    solver = data.get("solver")
    if not isinstance(solver, str) or not solver:
        raise ProblemError(name, "solver", "a preset name", data.get("solver", "nothing (missing)"))
    M = data.get("support_size")
    if ctl in ("offline-gp-mpc", "online-gp-mpc"):
        if not isinstance(M, int) or isinstance(M, bool) or M < 1:
            raise ProblemError(name, "support_size", "an integer >= 1 for a GP controller", M if M is not None
                               else "nothing (missing)")
    elif M is not None:
        raise ProblemError(name, "support_size", f"no support_size for {ctl}", M)
    ov = data.get("overrides", {})
    if not isinstance(ov, dict):
        raise ProblemError(name, "overrides", "a table of problem-field overrides", ov)
    pt = data.get("preset")
    if not isinstance(pt, dict):
        raise ProblemError(name, "preset", "the preset table", pt if pt is not None else "nothing (missing)")
    bad = sorted(set(pt) - PRESET_KEYS)
    if bad:
        raise ProblemError(name, f"preset.{bad[0]}", "no such key (unknown)", pt[bad[0]])
    for k in ("name", "backend"):
        if not isinstance(pt.get(k), str):
            raise ProblemError(name, f"preset.{k}", "a string", pt.get(k, "nothing (missing)"))
    if pt["name"] != solver:
        raise ProblemError(name, "preset.name", f"the solver's name {solver!r}", pt["name"])
    for k in ("options", "native"):
        if not isinstance(pt.get(k, {}), dict):
            raise ProblemError(name, f"preset.{k}", "a table", pt[k])
    preset = SolverPreset(pt["name"], pt["backend"], str(pt.get("description", "")), dict(pt.get("options", {})),
                          dict(pt.get("native", {})), f"{name} [preset]")
    _check_preset(name, preset)
    gp = data.get("gp", {})
    if not isinstance(gp, dict):
        raise ProblemError(name, "gp", "a table of GP settings", gp)
    known = {f.name for f in dataclasses.fields(GpSettings)}
    bad = sorted(set(gp) - known)
    if bad:
        raise ProblemError(name, f"gp.{bad[0]}", "a GP setting (" + ", ".join(sorted(known)) + ")", gp[bad[0]])
    _check_gp_types(name, gp)
    _check_override_keys(name, ov)
    probs = data.get("problems", [])
    if not isinstance(probs, list) or any(not isinstance(p, dict) or not isinstance(p.get("id"), str) for p in probs):
        raise ProblemError(name, "problems", "an array of tables with an id", probs)
    ev = data.get("evidence", {})
    if not isinstance(ev, dict):
        raise ProblemError(name, "evidence", "a table", ev)
    return Deployment(name, ctl, solver, M, dict(ov), preset, dict(gp), tuple(p["id"] for p in probs), dict(ev))


# ---- validation of a deployment's values (the code paths and limits of problem and preset files) ---
DEPLOYMENT_SCHEMA_VERSION = 1      # the newest deployment.toml layout this code reads
# Problem dataclass names an older deployment may carry, as problem-file paths
_DATACLASS_PATHS = {"thrust_limit": "limits.thrust", "velocity_limits": "limits.velocity"}


class DeploymentInputError(UserError, ValueError):
    """A value handed to the deployed controller's Python API is wrong (shape, finiteness, time order)."""


def _check_schema_version(name: str, data: dict) -> None:
    v = data.get("schema_version", 1)
    if isinstance(v, bool) or not isinstance(v, int):
        raise ProblemError(name, "schema_version", "an integer (1)", v)
    if v > DEPLOYMENT_SCHEMA_VERSION:
        raise ProblemError(name, "schema_version", f"at most {DEPLOYMENT_SCHEMA_VERSION} (a deployment written by a "
                           "newer mpcbench: upgrade mpcbench to run it)", v)
    if v < 1:
        raise ProblemError(name, "schema_version", "an integer >= 1", v)


def _check_preset(name: str, preset) -> None:
    """The preset table checked like a preset file: its backend, every [options] entry against the
    backend's `OPTIONS`, every [native] entry against what the solver accepts."""
    from mpcbench.backends import BACKENDS, UNAVAILABLE
    known = sorted({*BACKENDS, *UNAVAILABLE})
    if preset.backend not in known:
        raise ProblemError(name, "preset.backend", f"one of {', '.join(known)}", preset.backend)
    cls = BACKENDS.get(preset.backend)
    found = cls.preset_problems(preset) if cls is not None else []
    if found:
        key, expected, got = found[0]
        raise ProblemError(name, f"preset.{key}", expected, got)


def _check_gp_types(name: str, gp: dict) -> None:
    """[gp] values of the right kind before any arithmetic (limits: `deployed_problem`)."""
    for k, v in gp.items():
        if isinstance(v, dict):
            raise ProblemError(name, f"gp.{k}", "a value, not a table", v)


def _check_override_keys(name: str, ov: dict) -> None:
    from mpcbench.harness.suites import OVERRIDE_ALIASES
    for k, v in ov.items():
        if k in ("id", "gp.seed", "sensor.seed"):   # as in a suite: the seeds are [gp] seed and the problem's
            raise ProblemError(name, f"overrides.{k}", "a problem field other than id and the seeds", v)
        if not k or any(not part for part in k.split(".")):
            raise ProblemError(name, f"overrides.{k}", "a problem field path like weights.R or one of "
                               + ", ".join(sorted(OVERRIDE_ALIASES)), v)


def _override_path(k: str) -> str:
    from mpcbench.harness.suites import OVERRIDE_ALIASES
    return _DATACLASS_PATHS.get(k, OVERRIDE_ALIASES.get(k, k))


def apply_overrides(problem, overrides: dict, source: str = "<overrides>", gp: dict | None = None):
    """The problem with ``overrides`` (suite names: ``R``, ``thrust``, ``weights.R``, ``duration``, ...)
    and ``gp`` (GP settings) applied to its problem-file table and parsed again, with every check and
    limit of a problem file; a mistake is one `ProblemError` naming ``source`` and the key as written
    (``overrides.R``, ``gp.n_samples``)."""
    import difflib

    from mpcbench.harness.suites import OVERRIDE_ALIASES, _apply_path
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
    try:
        pb = parse_problem(table, source)
    except ProblemError as exc:
        key = paths.get(exc.key) or next((w for p, w in paths.items() if exc.key.startswith(p + ".")
                                          or exc.key.startswith(p + "[")), None)
        if key is not None and exc.expected.startswith("no such key"):
            near = difflib.get_close_matches(key.split(".", 1)[1], sorted(OVERRIDE_ALIASES), n=1)
            raise ProblemError(source, key, "a problem field (a dotted path like weights.R, or one of "
                               + ", ".join(sorted(OVERRIDE_ALIASES)) + ")"
                               + (f"; did you mean {near[0]!r}?" if near else ""), key.split(".", 1)[1]) from None
        if key is None:   # a check across fields (e.g. dt against duration) that a value broke: name that value
            said = f"{exc.key} {exc.expected}"
            order = [w for w in paths.values() if w.startswith("overrides.")] + \
                [w for w in paths.values() if not w.startswith("overrides.")]
            key = next((w for w in order if w.rsplit(".", 1)[-1] in said), order[0])
            raise ProblemError(source, key, f"{exc.expected} ({exc.key} of the problem as deployed)", exc.got) from None
        raise ProblemError(source, key, exc.expected, exc.got) from None
    return pb.replace(source=problem.source, sha256=problem.sha256)


def deployed_problem(dep: Deployment, problem):
    """The problem as the deployment runs it: its GP settings and overrides applied and validated."""
    return apply_overrides(problem, dep.overrides, dep.source, gp=dep.gp)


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
    if dep.support_size is not None:
        try:
            check_support_size(pb, dep.controller, dep.support_size)
        except UserError as exc:
            raise UserError(f"{dep.source}: support_size: {str(exc).split(': ', 1)[1]}") from None
    try:
        ctl = make_controller(pb, dep.controller, dep.preset, dep.support_size)
    except UserError:
        raise
    except (ValueError, RuntimeError) as exc:
        raise UserError(f"{dep.source}: the controller it names could not be built: {exc}") from None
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
    result["versions"] = versions(ctl.backend.versions())
    result["machine"] = machine_info()
    result["deployment"] = {"file": dep.source, "chosen_on": list(dep.problems)}
    return result, log, ctl, pb


class DeployedController:
    """The deployed controller for a user's own loop: ``u = step(t, x)``, then ``observe(x_next)``.

    It drives the same `MpcController` as `mpcbench run`, in the same order as the simulator:
    step k uses the measurement x_k; observe(x_{k+1}) hands (x_k, u_k, x_{k+1}) to the online GP.
    """

    def __init__(self, deployment: Deployment, problem):
        self.deployment = deployment
        self.problem, self.controller = build_controller(deployment, problem)
        self.k = 0
        self._x = self._u = None
        self._t: float | None = None             # time of the last step [s]
        self.last_record: dict | None = None     # status, iterations, fallback of the last step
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
            raise DeploymentInputError(f"t: expected a time after the previous step's t = {self._t:g} s (time "
                                       f"only moves forward; reset() starts again), got {t:g}")
        x = self._state("x", x)
        u, rec = self.controller.step(self.k, t, x)
        self._x, self._u, self._t, self.last_record = x, u, t, rec
        self.k += 1
        return u

    def observe(self, x_next) -> None:
        """The measurement after the last step's thrusts were applied (feeds the online GP's window)."""
        if self._x is None:
            raise RuntimeError("observe() before step(): call step(t, x) first")
        self.last_refit_s = self.controller.observe(self._x, self._u, self._state("x_next", x_next))

    def reset(self) -> None:
        """Back to the state right after set-up (no previous plan, empty online window)."""
        self.controller.reset()
        self.k = 0
        self._x = self._u = self._t = self.last_record = None


def load_controller(deployment, problem, problems_dir=None) -> DeployedController:
    """The controller a deployment.toml names, built for ``problem`` (a Problem, an id or a .toml path)."""
    dep = deployment if isinstance(deployment, Deployment) else load_deployment(deployment)
    return DeployedController(dep, _problem(problem, problems_dir))
