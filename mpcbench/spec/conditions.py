"""Operating conditions: named TOML files describing the environment a vehicle meets.

A condition is an axis of the environment, not of the configuration: the same controller
configuration is run under every condition of a suite, and selection asks whether it holds
across them. A condition file (``id`` = the file's stem) may set three tables, applied to each
problem of the suite (see docs/conditions.md):

- ``[sensor]``: measurement noise, either per state as in a problem file (``noise_std = [...]``,
  one per state of the problem's vehicle) or per quantity, independent of the vehicle:
  ``position`` [m], ``yaw`` [rad], ``velocity`` [m/s] (every body velocity), ``yaw_rate``
  [rad/s] (standard deviations, Gaussian, white). It replaces the problem's ``sensor.noise_std``;
  the seed is the suite's noise seed.
- ``[plant]``: multipliers of the plant's Table 1 coefficients (`spec.problem.PLANT_COEFFICIENTS`),
  multiplied into the problem's own ``[plant]``; the nominal model, the offline GP's training data
  and PID do not know them, ``oracle-mpc`` does.
- ``[disturbance]``: ``mode = "add"`` (required: a condition never replaces the problem's current)
  and the keys of a problem's ``[disturbance]`` table; appended to the problem's
  ``[[disturbance.add]]``.

Found like problems: the shipped ``conditions/``, then ``./conditions``, then ``--conditions-dir``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from mpcbench.errors import ProblemError, UserError

CONDITION_TABLES = ("sensor", "plant", "disturbance")  # the tables a condition may set, in this order
TOP_KEYS = ("id", "description", *CONDITION_TABLES)
SENSOR_QUANTITIES = ("position", "yaw", "velocity", "yaw_rate")  # [m], [rad], [m/s], [rad/s]
MAX_FILE_BYTES = 100_000
DEFAULT = "ideal"


@dataclass(frozen=True)
class Condition:
    """A validated condition file: the tables it sets (None: not set)."""

    id: str
    description: str
    source: str
    text: str = ""
    sensor: dict | None = None
    plant: dict | None = None
    disturbance: dict | None = None
    sets: tuple = field(default=())  # the tables it sets, in CONDITION_TABLES order

    @property
    def record(self) -> dict:
        """The condition as plain data (what it changes), for the store's records."""
        return {k: getattr(self, k) for k in CONDITION_TABLES if getattr(self, k) is not None}


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def parse_condition(data: dict, file: str, text: str = "") -> Condition:
    """Validate a condition's tables (keys and types; whether they fit a problem is checked when applied)."""
    from mpcbench.spec.problem import PLANT_COEFFICIENTS, _ID

    for k in data:
        if k not in TOP_KEYS:
            raise ProblemError(file, k, "no such key (known: " + ", ".join(TOP_KEYS) + ")", data[k])
    cid = data.get("id")
    if not isinstance(cid, str) or not _ID.match(cid):
        raise ProblemError(
            file,
            "id",
            "a kebab-case id (lowercase letters, digits, '-')",
            cid if cid is not None else "nothing (missing)",
        )
    if Path(file).suffix == ".toml" and cid != Path(file).stem:
        raise ProblemError(file, "id", f"the file's stem {Path(file).stem!r} (conditions are found by file name)", cid)
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise ProblemError(file, "description", "a string", desc)
    for k in CONDITION_TABLES:
        if k in data and (not isinstance(data[k], dict) or not data[k]):
            raise ProblemError(file, k, "a non-empty table", data[k])
    sensor = data.get("sensor")
    if sensor is not None:
        keys = set(sensor)
        allowed = set(SENSOR_QUANTITIES) | {"noise_std"}
        bad = sorted(keys - allowed)
        if bad:
            raise ProblemError(
                file,
                f"sensor.{bad[0]}",
                "noise_std (per state) or per-quantity standard deviations (" + ", ".join(SENSOR_QUANTITIES) + ")",
                sensor[bad[0]],
            )
        if "noise_std" in keys and keys != {"noise_std"}:
            raise ProblemError(
                file, "sensor.noise_std", "either noise_std or the per-quantity keys, not both", sorted(keys)
            )
        if "noise_std" in keys:
            v = sensor["noise_std"]
            if not isinstance(v, list) or not v or not all(_is_num(a) and a >= 0 for a in v):
                raise ProblemError(file, "sensor.noise_std", "a list of numbers >= 0 (one per state)", v)
        for q in SENSOR_QUANTITIES:
            if q in sensor and not (_is_num(sensor[q]) and sensor[q] >= 0):
                raise ProblemError(file, f"sensor.{q}", "a standard deviation >= 0 (a number)", sensor[q])
    plant = data.get("plant")
    if plant is not None:
        for k, v in plant.items():
            if k not in PLANT_COEFFICIENTS:
                raise ProblemError(
                    file, f"plant.{k}", "a multiplier of a plant coefficient (" + ", ".join(PLANT_COEFFICIENTS) + ")", v
                )
            if not (_is_num(v) and 0 < v <= 10):
                raise ProblemError(file, f"plant.{k}", "a multiplier > 0 and <= 10", v)
    dist = data.get("disturbance")
    if dist is not None:
        if dist.get("mode") != "add":
            raise ProblemError(
                file,
                "disturbance.mode",
                '"add" (a condition adds to the problem\'s own current, never replaces it)',
                dist.get("mode", "nothing (missing)"),
            )
        if "add" in dist:
            raise ProblemError(
                file,
                "disturbance.add",
                "no such key in a condition (its [disturbance] is itself the added component)",
                dist["add"],
            )
        _check_disturbance(file, dist)
    sets = tuple(k for k in CONDITION_TABLES if data.get(k) is not None)
    return Condition(
        cid,
        desc,
        file,
        text,
        sensor=sensor,
        plant=plant,
        disturbance=dict(dist) if dist is not None else None,
        sets=sets,
    )


def _check_disturbance(file: str, dist: dict) -> None:
    """The disturbance table parses as a problem's would (on the 3-D AUV; a surface vehicle re-checks it)."""
    import casadi as ca

    from mpcbench.model.vehicle import make_vehicle
    from mpcbench.spec.problem import _disturbance_parts
    from mpcbench.spec.strict import Table

    body = {k: v for k, v in dist.items() if k != "mode"}
    tab = Table(file, body, "disturbance.")
    lst = body.get("value", body.get("amplitude"))
    kind = "surface" if isinstance(lst, list) and len(lst) == 2 else "auv"
    _disturbance_parts(tab, make_vehicle(kind), ca.SX.sym("t"))
    tab.finish()


def load_condition(path) -> Condition:
    path = Path(path)
    name = str(path)
    from mpcbench.spec.strict import parse_toml, read_text_file

    _, text = read_text_file(path, MAX_FILE_BYTES, "a condition file")
    return parse_condition(parse_toml(text, name), name, text)  # the one TOML reader (depth, integer limits)


def get_condition(name: str, extra=None) -> Condition:
    """A condition by name (searched like problems) or by path to a .toml file."""
    from mpcbench.spec import catalog

    p = Path(name)
    if p.suffix == ".toml":
        if not p.is_file():
            raise UserError(f"{name}: expected an existing condition .toml file, got no such file")
        return load_condition(p)
    found = catalog.index("conditions", extra)
    if name not in found:
        names, hint = catalog.unknown_name("conditions", name, found, load_condition)
        raise UserError(f"conditions: expected condition names ({names}) or paths to .toml files, got {name!r}{hint}")
    return load_condition(found[name])


# ---- applying a condition to a problem's TOML table ---------------------------------------------
def sensor_noise(cond_sensor: dict, vehicle_kind: str) -> list:
    """The per-state noise_std a condition's [sensor] gives a vehicle of ``vehicle_kind``."""
    if "noise_std" in cond_sensor:
        return [float(a) for a in cond_sensor["noise_std"]]
    npos = 3 if vehicle_kind == "auv" else 2
    g = lambda k: float(cond_sensor.get(k, 0.0))  # noqa: E731
    return [g("position")] * npos + [g("yaw")] + [g("velocity")] * npos + [g("yaw_rate")]


def apply_condition(data: dict, cond: Condition | None) -> dict:
    """A copy of a problem's TOML table with the condition's tables applied (see the module docstring)."""
    if cond is None or not cond.sets:
        return data
    out = dict(data)
    if cond.sensor is not None:
        sen = dict(out.get("sensor", {}))
        sen["noise_std"] = sensor_noise(cond.sensor, out.get("vehicle", "auv"))
        out["sensor"] = sen
    if cond.plant is not None:
        pl = dict(out.get("plant", {}))
        for k, f in cond.plant.items():
            pl[k] = float(pl.get(k, 1.0)) * float(f)
        out["plant"] = pl
    if cond.disturbance is not None:
        dist = dict(out.get("disturbance", {}))
        dist["add"] = list(dist.get("add", [])) + [dict(cond.disturbance)]
        out["disturbance"] = dist
    return out


def has_noise(problem) -> bool:
    """True when the problem (condition applied) measures with noise, so noise seeds matter."""
    return any(v > 0 for v in problem.noise_std)
