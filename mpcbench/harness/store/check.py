"""The one reader of a store's tables: every row of runs.csv and crosscheck.csv checked against the
schema (`mpcbench.harness.store.schema`), typed, and migrated to the current schema version.

What is checked, per file: it is a regular file (a symbolic link is not followed), not empty, its
header is the column list of a known schema version (or a prefix of today's list that contains
version 1's); a header of a newer version, or a row whose ``schema_version`` is newer than this code,
is refused outright (`UserError`). Per row: the field count is the header's; no field holds binary
bytes (NUL, invalid UTF-8); every value has its column's type (int, float, bool); every float is
finite and >= 0 (rates <= 1) and every int >= 0; the key is complete (solver on MPC rows,
support_size on GP rows, overrides a JSON object); a ``done`` row has the values a done row needs
(`DONE_REQUIRES`) and its ``run_file`` is a ``runs/*.json`` inside the store that exists. A last line
without its newline is a row cut by a stopped writer (the writer ends every row with its newline in the
same write; a cut inside the last field can hold every field, so the field count proves nothing): it is
skipped with one warning line (`Table.torn_warning`), never counted as damage, and `bench` cuts it.
Every row that ends with its newline is read.

Damage is a list of `Damage` (file, line(s), column, what was expected and found). A damaged row
whose key can still be read is kept as a row with ``run_status`` (runs) or ``verdict`` (crosscheck)
"damaged" and the damage as ``error`` / ``reason``, so a later reader never takes its cell for "not
measured"; a row whose key cannot be read is only in the damage list. `DamagedStore` (a
`UserError`: exit 2) lists the damage, one line per damaged row, capped at `SHOWN`.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from mpcbench.control.metric_registry import TIMING, TRACKING
from mpcbench.spec.names import GP_CONTROLLERS
from mpcbench.errors import UserError
from mpcbench.harness.store import schema
from mpcbench.harness.store.rows import ROW_TYPES

SHOWN = 20  # damaged rows listed in a message; the rest are counted
_WORD = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+=-]*")  # a status, controller or verdict
_INT = re.compile(r"[+-]?\d+")

# what a run_status = done row cannot lack (the report's and select's evidence)
DONE_REQUIRES = (
    "steps",
    "failures",
    *TRACKING,
    *TIMING,
    "run_file",
)
# key columns that are never empty (solver / support_size depend on the controller; see `_check_key`);
# a name listed here that is not a column of the table is skipped
RUN_KEY_REQUIRED = ("suite", "problem", "controller", "condition", "gp_seed", "noise_seed", "repeat")
CROSSCHECK_KEY_REQUIRED = ("suite", "problem", "controller", "condition", "preset", "gp_seed", "verdict")


@dataclass(frozen=True)
class Damage:
    """One unreadable row (or the header, or the whole file) of a store CSV."""

    file: Path
    line: int  # first physical line of the row (1 = the header); 0: the file as a whole
    last_line: int  # last physical line of the row (a quoted field may span several)
    column: str | None  # "name (field N)" or None when the row as a whole is wrong
    message: str  # expected ..., got ...

    def __str__(self) -> str:
        where = f"{self.file}" + (
            ""
            if self.line == 0
            else f":{self.line}"
            if self.last_line <= self.line
            else f":{self.line}-{self.last_line}"
        )
        return f"{where}: " + (f"column {self.column}: " if self.column else "") + self.message


@dataclass
class Table:
    """One store CSV read back."""

    path: Path
    table: str  # runs | crosscheck
    version: int | None = None  # schema version of the header; None: no file
    rows: list[dict] = field(default_factory=list)  # readable rows (+ keyed damaged ones), file order
    damage: list[Damage] = field(default_factory=list)
    migrated: str = ""  # what the in-memory migration added ("" when current)
    torn_line: int | None = None  # a last row cut short (a stopped writer), skipped: its first line
    torn_bytes: int = 0

    def torn_warning(self) -> str | None:
        """The one line a reader prints for a skipped torn last row (None when there is none)."""
        if self.torn_line is None:
            return None
        return (
            f"{self.path}:{self.torn_line}: skipped a last row cut short ({self.torn_bytes} bytes; a writer "
            "stopped mid-row): its cell counts as not measured, and `mpcbench bench` on this store cuts it and "
            "runs the cell again"
        )

    def records(self) -> list:
        """The rows as typed records (`rows.RunRow` / `rows.CrosscheckRow`): the one place a reader's
        typed dict becomes a record."""
        cls = ROW_TYPES[self.table]
        return [cls.of(r) for r in self.rows]

    def damage_lines(self) -> list[str]:
        return [str(d) for d in self.damage]


class DamagedStore(UserError):
    """A store with damaged rows (exit 2); lists them, one line per damaged row, capped at `SHOWN`."""

    def __init__(self, tables: list[Table]):
        self.tables = tables
        dmg = [d for t in tables for d in t.damage]
        advice = "repair or remove it, or pass --accept-damaged to read the store anyway (the output then says so)"
        if len(dmg) == 1:
            super().__init__(f"{dmg[0]}; a damaged store: {advice}")
        else:
            super().__init__("\n".join(damage_summary(tables) + [f"a damaged store: {advice.replace('it,', 'them,')}"]))


def damage_summary(tables: list[Table]) -> list[str]:
    """The damage of ``tables``: a count line, then one line per damaged row, at most `SHOWN`."""
    dmg = [d for t in tables for d in t.damage]
    if not dmg:
        return []
    files = sorted({str(d.file) for d in dmg})
    out = [f"{len(dmg)} damaged row(s) in {', '.join(files)}:"]
    out += [f"  {d}" for d in dmg[:SHOWN]]
    if len(dmg) > SHOWN:
        out.append(f"  ... and {len(dmg) - SHOWN} more")
    return out


# ---- reading ------------------------------------------------------------------------------------------
def read_bytes_nofollow(path: Path, what: str | None = None) -> bytes:
    """The bytes of a regular file, never through a symbolic link (`UserError` otherwise)."""
    from mpcbench.util.io import open_nofollow

    fd = open_nofollow(path, os.O_RDONLY, what=what)
    with open(fd, "rb") as fh:
        return fh.read()


def header_version(header: list[str], table: str, path, first_row: list[str] | None = None) -> tuple[int | None, str]:
    """(schema version, "") for a known header; (None, why) for a damaged one; `UserError` for a newer one
    (naming the version its first row claims, ``first_row``, when it says)."""
    by = schema.RUN_COLUMNS_BY_VERSION if table == "runs" else schema.CROSSCHECK_COLUMNS_BY_VERSION
    current = list(by[schema.SCHEMA_VERSION])
    for v in sorted(by, reverse=True):
        if header == list(by[v]):
            return v, ""
    if len(header) > len(current) and header[: len(current)] == current:
        claimed = None
        if first_row and "schema_version" in header and header.index("schema_version") < len(first_row):
            claimed = first_row[header.index("schema_version")].strip() or None
        raise UserError(
            f"{path}: header: expected schema version {schema.SCHEMA_VERSION} or older (the newest this mpcbench "
            f"supports), got "
            + (f"schema version {claimed}" if claimed else "a newer schema version")
            + f" ({len(header) - len(current)} column(s) this mpcbench does not know: "
            f"{', '.join(header[len(current) :][:5])}): a store written by a newer mpcbench; read it with that "
            "version; nothing was written"
        )
    if len(header) >= len(by[1]) and header == current[: len(header)]:
        return max(v for v in by if len(by[v]) <= len(header)), ""  # written between two versions
    missing = [c for c in by[1] if c not in header]
    unknown = [c for c in header if c not in current]
    why = "expected the header of schema version " + ", ".join(str(v) for v in sorted(by)) + ", got a different header"
    if missing:
        why += f": missing column(s) {', '.join(missing[:8])}" + (" ..." if len(missing) > 8 else "")
    if unknown:
        why += f"; unknown column(s) {', '.join(unknown[:8])}" + (" ..." if len(unknown) > 8 else "")
    return None, why


def read_checked(path, table: str = "runs", store_dir=None) -> Table:
    """Read and check one store CSV (see the module docstring); ``store_dir``: the store the run and
    record files are relative to (default: the CSV's directory). A missing file: an empty `Table`."""
    path = Path(path)
    out = Table(path, table)
    if not os.path.lexists(path):
        return out
    data = read_bytes_nofollow(path)
    store = Path(store_dir) if store_dir is not None else path.parent
    if not data:
        out.damage.append(Damage(path, 0, 0, None, "expected a header line, got an empty (0-byte) file"))
        return out
    text = data.decode("utf-8", errors="surrogateescape").replace("\x00", "\udc00")  # binary -> marked
    if not text.endswith("\n"):  # the writer ends every row with its newline in the same write: a cut row
        out.torn_line = text.count("\n") + 1  # the physical line the cut row starts on
        out.torn_bytes = len(text) - text.rfind("\n") - 1
        text = text[: text.rfind("\n") + 1]
    cols = schema.RUN_COLUMNS if table == "runs" else schema.CROSSCHECK_COLUMNS
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    prev = 0
    try:
        header = next(reader)
    except StopIteration:
        header = []
    except csv.Error as exc:
        out.damage.append(Damage(path, 1, reader.line_num, None, f"expected a CSV header, got unreadable text ({exc})"))
        return out
    prev = reader.line_num
    if any(_binary(h) for h in header):
        out.damage.append(Damage(path, 1, 1, None, "expected a CSV header, got binary bytes"))
        return out
    version, why = header_version(header, table, path, _second_line_fields(text))
    out.version = version
    if version is None:  # damaged header: rows read by name, missing columns empty
        out.damage.append(Damage(path, 1, prev, None, why))
        v1 = schema.RUN_COLUMNS_BY_VERSION[1] if table == "runs" else schema.CROSSCHECK_COLUMNS_BY_VERSION[1]
        if not all(k in header for k in (schema.KEY if table == "runs" else schema.CROSSCHECK_KEY) if k in v1):
            return out  # no key: no row can be read
        version = 1  # every migration step fills what the header lacks
    elif version < schema.SCHEMA_VERSION:
        out.migrated = schema.migration_text(version, table)
    while True:
        try:
            fields = next(reader)
        except StopIteration:
            break
        except csv.Error as exc:
            out.damage.append(
                Damage(
                    path,
                    prev + 1,
                    max(prev + 1, reader.line_num),
                    None,
                    f"expected a CSV row, got unreadable text ({exc}): a quote is not closed or "
                    "is followed by text; every line in this range is unread",
                )
            )
            if reader.line_num <= prev:
                break
            prev = reader.line_num
            continue
        first, last = prev + 1, reader.line_num
        prev = last
        if not fields:
            continue
        row, problems = _check_row(fields, header, cols, table, store)
        if row is not None and row.get("schema_version") is not None and row["schema_version"] > schema.SCHEMA_VERSION:
            raise UserError(
                f"{path}:{first}: schema_version: expected {schema.SCHEMA_VERSION} or older (the newest this "
                f"mpcbench supports), got {row['schema_version']} (a row written by a newer mpcbench); read this "
                "store with that version; nothing was written"
            )
        if not problems and row is not None:
            out.rows.append(schema.migrate_row(row, version, table))
            continue
        d = problems[0]
        extra = f" (+{len(problems) - 1} more in this row)" if len(problems) > 1 else ""
        key = _damaged_key_row(fields, header, cols, table)
        if key is not None:
            what = [key.get("problem"), key.get("controller"), key.get("solver") or key.get("preset")]
            if key.get("support_size") is not None:
                what.append(f"M={key['support_size']}")
            extra += f" (the {' / '.join(str(w) for w in what if w)} row of {path.name})"
        out.damage.append(Damage(path, first, last, d[0], d[1] + extra))
        if key is not None:
            key = schema.migrate_row(key, version, table)
            note = str(out.damage[-1])
            if table == "runs":
                key.update(run_status="damaged", error=note)
            else:
                key.update(verdict="damaged", reason=note)
            out.rows.append(key)
    return out


def _second_line_fields(text: str) -> list[str] | None:
    """The fields of the second physical line (the first row, when it spans one line), or None."""
    parts = text.split("\n", 2)
    if len(parts) < 2:
        return None
    try:
        return next(csv.reader([parts[1]]), None)
    except csv.Error:
        return None


def _binary(v: str) -> bool:
    return any("\udc80" <= ch <= "\udcff" or ch == "\udc00" for ch in v) or any(
        ord(ch) < 32 and ch not in "\t\n\r" for ch in v
    )


def _typed(value: str, kind: str, name: str):
    """(value, "") or (None, "expected ..., got ...")."""
    if value == "":
        return None, ""
    if kind == "int":
        if not _INT.fullmatch(value.strip()):
            return None, f"expected an integer, got {value!r}"
        n = int(value)
        if n < 0:
            return None, f"expected an integer >= 0, got {value!r}"
        return n, ""
    if kind == "float":
        try:
            v = float(value)
        except ValueError:
            return None, f"expected a number, got {value!r}"
        if not math.isfinite(v):
            return None, f"expected a finite number, got {value!r}"
        if v < 0 and name not in schema.SIGNED_FLOAT_COLUMNS:
            return None, f"expected a number >= 0, got {value!r}"
        if name in schema.RATE_COLUMNS and v > 1:
            return None, f"expected a fraction in [0, 1], got {value!r}"
        return v, ""
    if kind == "bool":
        t = value.strip().lower()
        if t in ("true", "1", "yes"):
            return True, ""
        if t in ("false", "0", "no"):
            return False, ""
        return None, f"expected true or false, got {value!r}"
    return value, ""


def _col(header: list[str], name: str) -> str:
    return f"{name} (field {header.index(name) + 1})" if name in header else name


def _check_row(fields, header, cols, table, store: Path) -> tuple[dict | None, list[tuple]]:
    """(typed row, []) or (None or a partial row, [(column, message), ...])."""
    problems: list[tuple] = []
    if len(fields) != len(header):
        return None, [
            (
                None,
                f"expected {len(header)} fields (the header's), got {len(fields)}: the row is cut short, "
                "has an extra or missing field, or a quote is not closed",
            )
        ]
    row: dict = {}
    for name, value in zip(header, fields):
        if _binary(value):
            problems.append((_col(header, name), "expected text, got binary bytes"))
            continue
        if name not in cols:
            continue  # a column of a damaged header that today's schema lacks
        v, why = _typed(value, cols[name], name)
        if why:
            problems.append((_col(header, name), why))
        row[name] = v
    v1 = schema.RUN_COLUMNS_BY_VERSION[1] if table == "runs" else schema.CROSSCHECK_COLUMNS_BY_VERSION[1]
    for name in v1:
        row.setdefault(name, None)  # a damaged header's missing column (later ones: migrations)
    problems += _check_key(row, header, table)
    if table == "runs" and row.get("run_status") == "done":
        for name in DONE_REQUIRES:
            if name in cols and row.get(name) is None and not any(p[0] == _col(header, name) for p in problems):
                problems.append(
                    (
                        _col(header, name),
                        "expected a value on a done row, got "
                        + ("no such column" if name not in header else "an empty field"),
                    )
                )
        if row.get("run_file"):
            why = _record_file(store, row["run_file"], schema.RUNS_DIR)
            if why:
                problems.append((_col(header, "run_file"), why))
    if table == "crosscheck" and row.get("record_file"):
        why = _record_file(store, row["record_file"], schema.CROSSCHECK_DIR)
        if why:
            problems.append((_col(header, "record_file"), why))
    return row, problems


def _check_key(row: dict, header, table: str) -> list[tuple]:
    problems = []
    required = RUN_KEY_REQUIRED if table == "runs" else CROSSCHECK_KEY_REQUIRED
    cols = schema.RUN_COLUMNS if table == "runs" else schema.CROSSCHECK_COLUMNS
    for name in required:
        if name in cols and name in header and row.get(name) is None:
            problems.append((_col(header, name), "expected a value (a key field), got an empty field"))
    for name in ("controller", "run_status", "verdict"):
        v = row.get(name)
        if name in cols and isinstance(v, str) and not _WORD.fullmatch(v):
            problems.append((_col(header, name), f"expected a plain word, got {v!r}"))
    if table == "runs":
        if row.get("role") is not None and row["role"] not in schema.ROLES:
            problems.append((_col(header, "role"), f"expected one of {', '.join(schema.ROLES)}, got {row['role']!r}"))
        if row.get("run_status") is None and "run_status" in header:
            problems.append((_col(header, "run_status"), "expected a status, got an empty field"))
        ctl = row.get("controller")
        if ctl not in (None, "pid") and not row.get("solver"):
            problems.append((_col(header, "solver"), f"expected a solver preset on a {ctl} row, got an empty field"))
        if ctl in GP_CONTROLLERS and row.get("support_size") is None and "support_size" in header:
            problems.append((_col(header, "support_size"), f"expected M on a {ctl} row, got an empty field"))
    ov = row.get("overrides")
    if ov not in (None, ""):
        try:
            ok = isinstance(json.loads(ov), dict)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            problems.append((_col(header, "overrides"), f"expected a JSON object, got {ov[:60]!r}"))
    elif "overrides" in row:
        row["overrides"] = "{}"
    return problems


def _record_file(store: Path, rel: str, subdir: str) -> str:
    """ "" when ``rel`` is a .json file under STORE/subdir/ that exists, else why not."""
    p = Path(rel)
    if p.is_absolute() or ".." in p.parts or not p.parts or p.parts[0] != subdir or p.suffix != ".json":
        return f"expected a path {subdir}/NAME.json inside the store, got {rel!r}"
    base = (store / subdir).resolve()
    full = (store / p).resolve()
    if base not in full.parents:
        return f"expected {rel} inside {store / subdir}, got a path that resolves to {full}"
    if not full.is_file():
        return f"expected the record file {rel} (a row implies its files), got no such file"
    return ""


def _damaged_key_row(fields, header, cols, table) -> dict | None:
    """The key of a damaged row, typed, when every key field reads cleanly at its header position; else None."""
    key = schema.KEY if table == "runs" else schema.CROSSCHECK_KEY
    row: dict = {c: None for c in cols}
    for name in key:
        if name not in header:
            v1 = schema.RUN_COLUMNS_BY_VERSION[1] if table == "runs" else schema.CROSSCHECK_COLUMNS_BY_VERSION[1]
            if name not in v1:
                row.pop(name, None)  # a key field of a later version: filled in by the migration
                continue
            return None
        i = header.index(name)
        if i >= len(fields) or _binary(fields[i]):
            return None
        v, why = _typed(fields[i], cols.get(name, "str"), name)
        if why:
            return None
        row[name] = v
    for name in ("problem", "controller", "suite"):
        if name in key and not (isinstance(row.get(name), str) and _WORD.fullmatch(row[name])):
            return None
    if "overrides" in key and row.get("overrides") in (None, ""):
        row["overrides"] = "{}"
    probe = {k: v for k, v in row.items() if k in key}
    if table == "runs":
        probe["run_status"] = "damaged"
    if _check_key(probe, [h for h in header if h in key or h == "run_status"], table):
        return None  # an incomplete key is no key: the row counts as unreadable
    if "schema_version" in header:
        i = header.index("schema_version")
        v, why = _typed(fields[i], "int", "schema_version") if i < len(fields) else (None, "")
        row["schema_version"] = v if not why else None
    return row


def read_table(path, columns: dict[str, str], *, accept_damaged: bool = False) -> list:
    """Every row of a store CSV (runs.csv with `RUN_COLUMNS`, crosscheck.csv with `CROSSCHECK_COLUMNS`),
    typed, validated and migrated to `SCHEMA_VERSION` (`read_checked`), as records (`Table.records`:
    `RunRow` / `CrosscheckRow`); [] without the file.
    A damaged file raises `DamagedStore` (exit 2) unless ``accept_damaged``: then the
    readable rows, a damaged row whose key is readable as ``run_status`` / ``verdict`` = "damaged"."""
    table = read_checked(path, "crosscheck" if "verdict" in columns else "runs")
    if table.damage and not accept_damaged:
        raise DamagedStore([table])
    return table.records()
