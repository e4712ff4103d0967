"""`deployment.toml` read back and validated (`load_deployment`): its keys, schema version, preset, pinned GP model
and overrides, into a `Deployment`; a pid deployment too."""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass
from pathlib import Path

from mpcbench.errors import ProblemError, UserError
from mpcbench.spec.names import GP_CONTROLLERS

DEPLOY_KEYS = {
    "schema_version",
    "controller",
    "solver",
    "support_size",
    "overrides",
    "preset",
    "gp",
    "problems",
    "evidence",
    "gp_model",
    "provenance",
    "selection",
    "conditions",
    "values",
}


# 1: no [gp_model] (read, migrated: the GP is refitted, saying so); 2: + [gp_model]; 3 (written now): + what judges
# it alone ([provenance], [selection], [conditions.*], [[values]]) and configuration overrides only
SCHEMA_VERSIONS = (1, 2, 3)
JUDGED_ALONE = {"provenance": dict, "selection": dict, "conditions": dict, "values": list}
GP_MODEL_KEYS = {"file", "sha256", "seed", "model_sha256", "refit", "note"}
DEPLOYABLE = ("pid", "nominal-mpc", "offline-gp-mpc", "online-gp-mpc", "oracle-mpc")


@dataclass(frozen=True)
class Deployment:
    """A parsed deployment.toml."""

    source: str
    controller: str
    solver: str | None  # None for pid
    support_size: int | None
    overrides: dict
    preset: object  # SolverPreset
    gp: dict  # GpSettings fields (seed included)
    problems: tuple  # ids it was chosen on
    evidence: dict
    pid_gains: dict = dataclasses.field(default_factory=dict)  # pid: problem id -> PidGains
    schema_version: int = 2
    gp_model: dict | None = None  # the [gp_model] table (`_parse_gp_model`), None: no pinned model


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
    for k, typ in JUDGED_ALONE.items():
        if k in data and not isinstance(data[k], typ):
            raise ProblemError(name, k, "a table" if typ is dict else "an array of tables", data[k])
        if k in data and _schema_version(name, data) < 3:
            raise ProblemError(name, "schema_version", f"3 for a file with [{k}]", data.get("schema_version", 1))
    ctl = data.get("controller", "nothing (missing)")
    if ctl not in DEPLOYABLE:
        raise ProblemError(name, "controller", "one of " + ", ".join(DEPLOYABLE), ctl)
    if ctl == "pid":
        return _load_pid_deployment(name, data)
    solver = data.get("solver")
    if not isinstance(solver, str) or not solver:
        raise ProblemError(name, "solver", "a preset name", data.get("solver", "nothing (missing)"))
    M = data.get("support_size")
    if ctl in GP_CONTROLLERS:
        if not isinstance(M, int) or isinstance(M, bool) or M < 1:
            raise ProblemError(
                name, "support_size", "an integer >= 1 for a GP controller", M if M is not None else "nothing (missing)"
            )
    elif M is not None:
        raise ProblemError(name, "support_size", f"no support_size for {ctl}", M)
    ov = data.get("overrides", {})
    if not isinstance(ov, dict):
        raise ProblemError(name, "overrides", "a table of problem-field overrides", ov)
    pt = data.get("preset")
    if not isinstance(pt, dict):
        raise ProblemError(name, "preset", "the preset table", pt if pt is not None else "nothing (missing)")
    preset = SolverPreset.from_table(
        pt, name, name=solver, name_means="the solver's name", prefix="preset.", source=f"{name} [preset]"
    )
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
    sv = _schema_version(name, data)
    return Deployment(
        name,
        ctl,
        solver,
        M,
        dict(ov),
        preset,
        dict(gp),
        tuple(p["id"] for p in probs),
        dict(ev),
        schema_version=sv,
        gp_model=_parse_gp_model(name, data, ctl, sv),
    )


def _schema_version(name: str, data: dict) -> int:
    """The file's schema_version (a file without one is version 1)."""
    sv = data.get("schema_version", 1)
    if isinstance(sv, bool) or sv not in SCHEMA_VERSIONS:
        raise ProblemError(name, "schema_version", "one of " + ", ".join(map(str, SCHEMA_VERSIONS)), sv)
    return int(sv)


def _parse_gp_model(name: str, data: dict, ctl: str, sv: int) -> dict | None:
    """The [gp_model] table: ``file`` (the sidecar model file's name, beside deployment.toml), ``sha256``
    (the file's SHA-256), ``seed`` (the GP seed whose model it is), optional ``model_sha256`` (the model's
    checksum, `gp_record.model_checksum`), ``refit`` (true: fit the GP from [gp] instead), ``note``."""
    if "gp_model" not in data:
        return None
    t = data["gp_model"]
    if sv < 2:
        raise ProblemError(name, "schema_version", "2 for a file with a [gp_model] table", sv)
    if ctl not in GP_CONTROLLERS:
        raise ProblemError(name, "gp_model", f"no [gp_model] for {ctl} (it has no GP)", "a table")
    if not isinstance(t, dict):
        raise ProblemError(name, "gp_model", "a table", t)
    bad = sorted(set(t) - GP_MODEL_KEYS)
    if bad:
        raise ProblemError(name, f"gp_model.{bad[0]}", "no such key (unknown)", t[bad[0]])
    refit = t.get("refit", False)
    if not isinstance(refit, bool):
        raise ProblemError(name, "gp_model.refit", "true or false", refit)
    if not refit or "file" in t:
        f = t.get("file")
        if not isinstance(f, str) or not f or Path(f).name != f or f in (".", ".."):
            raise ProblemError(
                name,
                "gp_model.file",
                "the model file's name (beside deployment.toml)",
                f if f is not None else "nothing (missing)",
            )
        for k in ("sha256", "model_sha256"):
            v = t.get(k)
            if (k == "sha256" or v is not None) and (
                not isinstance(v, str) or len(v) != 64 or any(c not in "0123456789abcdef" for c in v.lower())
            ):
                raise ProblemError(
                    name, f"gp_model.{k}", "a SHA-256 (64 hex digits)", v if v is not None else "nothing (missing)"
                )
    seed = t.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise ProblemError(name, "gp_model.seed", "an integer (the GP seed of the pinned model)", seed)
    if not isinstance(t.get("note", ""), str):
        raise ProblemError(name, "gp_model.note", "a string", t["note"])
    return dict(t)


def _load_pid_deployment(name: str, data: dict) -> Deployment:
    """A PID deployment: no solver, preset, support size or GP; [[problems]] with each problem's gains."""
    from mpcbench.spec.problem import PidGains

    for k in ("solver", "support_size", "preset", "gp"):
        if k in data:
            raise ProblemError(name, k, "no such key for controller pid (it uses no solver and no GP)", data[k])
    ov = data.get("overrides", {})
    if not isinstance(ov, dict):
        raise ProblemError(name, "overrides", "a table of problem-field overrides", ov)
    probs = data.get("problems")
    if not isinstance(probs, list) or not probs:
        raise ProblemError(
            name,
            "problems",
            "an array of tables with an id and pid gains",
            probs if probs is not None else "nothing (missing)",
        )
    gains = {}
    for i, p in enumerate(probs):
        if not isinstance(p, dict) or not isinstance(p.get("id"), str):
            raise ProblemError(name, f"problems[{i}].id", "a problem id (string)", p)
        g = p.get("pid")
        if (
            not isinstance(g, dict)
            or set(g) != {"kp", "kv", "ki"}
            or not all(
                isinstance(v, list)
                and v
                and all(isinstance(a, (int, float)) and not isinstance(a, bool) and a >= 0 for a in v)
                for v in g.values()
            )
        ):
            raise ProblemError(name, f"problems[{i}].pid", "a table of kp, kv, ki (lists of numbers >= 0)", g)
        gains[p["id"]] = PidGains(**{k: tuple(float(a) for a in g[k]) for k in ("kp", "kv", "ki")})
    ev = data.get("evidence", {})
    if not isinstance(ev, dict):
        raise ProblemError(name, "evidence", "a table", ev)
    return Deployment(
        name,
        "pid",
        None,
        None,
        dict(ov),
        None,
        {},
        tuple(gains),
        dict(ev),
        gains,
        schema_version=_schema_version(name, data),
    )


# ---- validation of a deployment's values (the code paths and limits of problem and preset files) ---
DEPLOYMENT_SCHEMA_VERSION = 3  # the newest deployment.toml layout this code reads


class DeploymentInputError(UserError, ValueError):
    """A value handed to the deployed controller's Python API is wrong (shape, finiteness, time order)."""


def _check_schema_version(name: str, data: dict) -> None:
    v = data.get("schema_version", 1)
    if isinstance(v, bool) or not isinstance(v, int):
        raise ProblemError(name, "schema_version", "an integer (1, 2 or 3)", v)
    if v > DEPLOYMENT_SCHEMA_VERSION:
        raise ProblemError(
            name,
            "schema_version",
            f"at most {DEPLOYMENT_SCHEMA_VERSION} (a deployment written by a "
            "newer mpcbench: upgrade mpcbench to run it)",
            v,
        )
    if v < 1:
        raise ProblemError(name, "schema_version", "an integer >= 1", v)


def _check_gp_types(name: str, gp: dict) -> None:
    """[gp] values of the right kind before any arithmetic (limits: `deployed_problem`)."""
    for k, v in gp.items():
        if isinstance(v, dict):
            raise ProblemError(name, f"gp.{k}", "a value, not a table", v)


def _check_override_keys(name: str, ov: dict) -> None:
    from mpcbench.harness.plan.suites import OVERRIDE_ALIASES

    for k, v in ov.items():
        if k in ("id", "gp.seed", "sensor.seed"):  # as in a suite: the seeds are [gp] seed and the problem's
            raise ProblemError(name, f"overrides.{k}", "a problem field other than id and the seeds", v)
        if not k or any(not part for part in k.split(".")):
            raise ProblemError(
                name,
                f"overrides.{k}",
                "a problem field path like weights.R or one of " + ", ".join(sorted(OVERRIDE_ALIASES)),
                v,
            )
