"""A store directory read back (read-only): runs.csv and crosscheck.csv (last row per key), the
input snapshots, machine.json and the run JSONs, for report, select, compare and reproduce.
(The writer side is `mpcbench.harness.store.writer`.)

Every row is validated and migrated by `store_check`; a damaged store is refused (`DamagedStore`,
exit 2) unless ``accept_damaged``, and an older schema version is migrated in memory, announced on
stderr (the files are never rewritten by a reader)."""

from __future__ import annotations

import json
import os
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from mpcbench.errors import UserError
from mpcbench.harness.store import schema
from mpcbench.harness.store import check as store_check
from mpcbench.harness.store.rows import CrosscheckRow, RunRow


@dataclass
class Store:
    """A store directory as read by report, select and compare (no problem files, no solvers)."""

    path: Path
    runs: list[RunRow]  # last row per key of runs.csv
    crosschecks: list[CrosscheckRow]  # last row per key of crosscheck.csv
    suite: dict | None  # inputs/suite.toml, parsed
    machine: dict  # machine.json ({} when absent)
    _json: dict = field(default_factory=dict, repr=False)
    all_runs: list[RunRow] = field(default_factory=list)  # every row of runs.csv, superseded ones too
    damage: list[str] = field(default_factory=list)  # `store_check.damage_summary` ([] for a sound store)
    unkeyed_damage: int = 0  # damaged rows whose key could not be read (cells that may be missing)

    def damage_warning(self) -> list[str]:
        """The loud warning a report / selection from a damaged store repeats ([] for a sound store)."""
        if not self.damage:
            return []
        return (
            [f"WARNING: this store is damaged and was read with --accept-damaged: {self.damage[0]}"]
            + self.damage[1:]
            + [
                "WARNING: a damaged row whose key is readable counts as run_status 'damaged'; "
                f"{self.unkeyed_damage} damaged row(s) have no readable key, so any cell reported missing may "
                "be one of them"
                if self.unkeyed_damage
                else "WARNING: a damaged row whose key is readable counts as run_status 'damaged'"
            ]
        )

    def run_json(self, row: dict) -> dict | None:
        """The cell's spec section 12 run JSON (None when the file is absent)."""
        rel = row.get("run_file") or f"{schema.RUNS_DIR}/{schema.cell_slug(row)}.json"
        if rel not in self._json:
            p = self.path / rel
            base = (self.path / schema.RUNS_DIR).resolve()
            try:
                ok = base in p.resolve().parents and p.is_file()  # never a file outside STORE/runs/
                self._json[rel] = json.loads(p.read_text(encoding="utf-8")) if ok else None
            except (OSError, UnicodeDecodeError, json.JSONDecodeError):
                self._json[rel] = None
        return self._json[rel]

    def steps_csv(self, row: dict) -> Path:
        rel = row.get("run_file") or f"{schema.RUNS_DIR}/{schema.cell_slug(row)}.json"
        return (self.path / rel).with_suffix(".csv")

    def preset_snapshot(self, name: str) -> dict | None:
        from mpcbench.util.io import plain_name

        return _read_toml(self.path / schema.INPUTS_DIR / "solvers" / f"{plain_name(name)}.toml")

    def problem_snapshot(self, pid: str) -> dict | None:
        from mpcbench.util.io import plain_name

        return _read_toml(self.path / schema.INPUTS_DIR / "problems" / f"{plain_name(pid)}.toml")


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
    return {
        "problem": rec.get("id"),
        "vehicle": rec.get("vehicle"),
        "duration": rec.get("duration"),
        "dt": rec.get("dt"),
        "horizon": rec.get("horizon"),
        "disturbance": rec.get("disturbance"),
        "R": (rec.get("weights") or {}).get("R"),
        "noise_std": (rec.get("sensor") or {}).get("noise_std"),
        "gp": rec.get("gp"),
        "sha256": s.get("sha256"),
    }


def load_store(path, accept_damaged: bool = False, warn=None) -> Store:
    """Read a store directory (see the module docstring); a missing runs.csv is a user error (exit 2).
    ``warn``: where migration notes and the damage warning go (default: a line each on stderr)."""
    if warn is None:

        def warn(line):
            print(f"mpcbench: {line}", file=sys.stderr)

    p = Path(path)
    if not os.path.lexists(p / schema.RUNS_CSV):
        raise UserError(f"{p}: {schema.RUNS_CSV}: expected a store written by `mpcbench bench`, got no such file")
    tables = [
        store_check.read_checked(p / schema.RUNS_CSV, "runs", p),
        store_check.read_checked(p / schema.CROSSCHECK_CSV, "crosscheck", p),
    ]
    if any(t.damage for t in tables) and not accept_damaged:
        raise store_check.DamagedStore(tables)
    for t in tables:
        if t.torn_warning():
            warn(t.torn_warning())
        if t.migrated:
            warn(
                f"{t.path}: schema version {t.version} read as version {schema.SCHEMA_VERSION} (in memory; the "
                f"file is unchanged): {t.migrated}"
            )
    damage = store_check.damage_summary(tables)
    all_runs: list[RunRow] = tables[0].records()
    runs = schema.latest(all_runs)
    xc: list[CrosscheckRow] = schema.latest(tables[1].records(), schema.CROSSCHECK_KEY)
    suite = _read_toml(p / schema.INPUTS_DIR / "suite.toml")
    machine = {}
    mj = p / schema.MACHINE_JSON
    if mj.is_file():
        try:
            machine = json.loads(mj.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            machine = {}
    keyed = sum(1 for t in tables for r in t.rows if r.get("run_status") == "damaged" or r.get("verdict") == "damaged")
    st = Store(
        p,
        runs,
        xc,
        suite,
        machine,
        all_runs=all_runs,
        damage=damage,
        unkeyed_damage=sum(len(t.damage) for t in tables) - keyed,
    )
    for line in st.damage_warning():
        warn(line)
    return st
