"""A store directory read back (read-only): runs.csv and crosscheck.csv (last row per key), the
input snapshots, machine.json and the run JSONs, for report, select, compare and reproduce.
(The writer side is `mpcbench.harness.store`.)"""
from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from mpcbench.errors import UserError
from mpcbench.harness import schema


@dataclass
class Store:
    """A store directory as read by report, select and compare (no problem files, no solvers)."""

    path: Path
    runs: list[dict]                       # last row per key of runs.csv
    crosschecks: list[dict]                # last row per key of crosscheck.csv
    suite: dict | None                     # inputs/suite.toml, parsed
    machine: dict                          # machine.json ({} when absent)
    _json: dict = field(default_factory=dict, repr=False)

    def run_json(self, row: dict) -> dict | None:
        """The cell's spec section 12 run JSON (None when the file is absent)."""
        rel = row.get("run_file") or f"{schema.RUNS_DIR}/{schema.cell_slug(row)}.json"
        if rel not in self._json:
            p = self.path / rel
            try:
                self._json[rel] = json.loads(p.read_text(encoding="utf-8")) if p.is_file() else None
            except (OSError, json.JSONDecodeError):
                self._json[rel] = None
        return self._json[rel]

    def steps_csv(self, row: dict) -> Path:
        rel = row.get("run_file") or f"{schema.RUNS_DIR}/{schema.cell_slug(row)}.json"
        return (self.path / rel).with_suffix(".csv")

    def preset_snapshot(self, name: str) -> dict | None:
        return _read_toml(self.path / schema.INPUTS_DIR / "solvers" / f"{name}.toml")

    def problem_snapshot(self, pid: str) -> dict | None:
        return _read_toml(self.path / schema.INPUTS_DIR / "problems" / f"{pid}.toml")


def _read_toml(p: Path) -> dict | None:
    if not p.is_file():
        return None
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise UserError(f"{p}: (file): expected a readable TOML snapshot, got {exc}") from None


def problem_settings(run_json: dict | None) -> dict:
    """The problem as run, flat (dt, duration, horizon, vehicle, disturbance, R, noise_std, gp), from a run
    JSON's ``settings.problem`` (``{source, sha256, record}``: the full parsed problem file)."""
    s = ((run_json or {}).get("settings") or {}).get("problem") or {}
    rec = s.get("record")
    if not isinstance(rec, dict):
        return s
    return {"problem": rec.get("id"), "vehicle": rec.get("vehicle"), "duration": rec.get("duration"),
            "dt": rec.get("dt"), "horizon": rec.get("horizon"), "disturbance": rec.get("disturbance"),
            "R": (rec.get("weights") or {}).get("R"), "noise_std": (rec.get("sensor") or {}).get("noise_std"),
            "gp": rec.get("gp"), "sha256": s.get("sha256")}


def load_store(path) -> Store:
    """Read a store directory; a missing runs.csv is a user error (exit 2)."""
    p = Path(path)
    if not (p / schema.RUNS_CSV).is_file():
        raise UserError(f"{p}: {schema.RUNS_CSV}: expected a store written by `mpcbench bench`, got no such file")
    runs = schema.latest(schema.read_table(p / schema.RUNS_CSV, schema.RUN_COLUMNS))
    for r in runs:
        if r.get("overrides") in (None, ""):
            r["overrides"] = "{}"
    xc = schema.latest(schema.read_table(p / schema.CROSSCHECK_CSV, schema.CROSSCHECK_COLUMNS),
                       schema.CROSSCHECK_KEY)
    for r in xc:
        if r.get("overrides") in (None, ""):
            r["overrides"] = "{}"
    suite = _read_toml(p / schema.INPUTS_DIR / "suite.toml")
    machine = {}
    mj = p / schema.MACHINE_JSON
    if mj.is_file():
        try:
            machine = json.loads(mj.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            machine = {}
    return Store(p, runs, xc, suite, machine)
