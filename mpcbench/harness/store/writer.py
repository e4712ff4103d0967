"""The store: one directory of results that survives interruption (layout in `schema`).

Only the client process writes it. ``runs.csv`` grows by one row per finished cell, each row
one ``write`` followed by ``fsync``; a run's JSON and per-step CSV are written atomically
(temporary file, fsync, rename) *before* its row, so a row always implies its files. A store
is locked (``fcntl.flock`` on ``.lock``) while a `bench` writes it.

Every file written is checked to resolve inside the store directory (a symbolic link inside the
store that points out of it is refused), and the lock, runs.csv and crosscheck.csv are opened
without following a symbolic link. A store of an older schema version is migrated explicitly by
`Store.check_header` (announced, the original kept as ``runs.v<N>.csv``); a damaged one is refused.
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import os
from pathlib import Path

from mpcbench.errors import UserError
from mpcbench.harness.records import CellOutcome
from mpcbench.harness.store import schema
from mpcbench.harness.store import check as store_check
from mpcbench.harness.store.provenance import provenance
from mpcbench.util.io import inside, open_nofollow, plain_name, write_text


def atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` all or nothing (temporary file, fsync, rename)."""
    write_text(path, text, durable=True)


class Store:
    """A store directory (``--out``)."""

    def __init__(self, out, repair_tail: bool = True):
        self.dir = Path(out)
        self._lock_fh: io.TextIOWrapper | None = None
        self.repair_tail = repair_tail  # cut a torn last row when the lock is taken (`store rebuild` keeps it)

    def path(self, rel) -> Path:
        """STORE/rel, after checking that it resolves inside the store (`UserError` otherwise)."""
        inside(rel, self.dir, f"{self.dir}: {rel}")
        return self.dir / rel

    def make_dir(self) -> None:
        """Create the store directory (``--out``) or stop with one line saying why it cannot be."""
        if self.dir.exists() and not self.dir.is_dir():
            raise UserError(f"--out: expected a store directory, got the existing file {self.dir}")
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(
                f"--out: expected a directory that can be created, got {self.dir} ({exc.strerror or exc})"
            ) from None
        if not os.access(self.dir, os.W_OK | os.X_OK):
            raise UserError(f"--out: expected a writable directory, got {self.dir} (permission denied)")

    # ---- lock -----------------------------------------------------------------------------------
    def lock(self) -> None:
        """Take the store's lock or stop with a one-line `UserError` naming the holder. The lock file is
        opened without following a symbolic link and must be a regular file."""
        self.make_dir()
        fd = open_nofollow(self.dir / schema.LOCK, os.O_RDWR | os.O_CREAT, what=f"--out: {schema.LOCK}")
        fh = open(fd, "r+", encoding="utf-8")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            fh.close()
            raise UserError(
                f"{self.dir}: the store is locked by another `mpcbench bench` ({holder}); "
                f"wait for it to finish or choose another --out"
            ) from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()}\n")
        fh.flush()
        self._lock_fh = fh
        if not self.repair_tail:
            return
        try:
            self._repair_tail(self.path(schema.RUNS_CSV))
            self._repair_tail(self.path(schema.CROSSCHECK_CSV))
        except BaseException:
            self.unlock()
            raise

    def unlock(self) -> None:
        if self._lock_fh is not None:
            fcntl.flock(self._lock_fh.fileno(), fcntl.LOCK_UN)
            self._lock_fh.close()
            self._lock_fh = None

    def __enter__(self):
        self.lock()
        return self

    def __exit__(self, *exc):
        self.unlock()

    @staticmethod
    def _repair_tail(path: Path) -> None:
        """Cut a torn last line (a writer killed mid-row) so the next row starts on its own line; says so
        on stderr."""
        if not os.path.lexists(path):
            return
        fd = open_nofollow(path, os.O_RDWR, what=f"--out: {path.name}")
        with open(fd, "r+b") as fh:
            data = fh.read()
            if data and not data.endswith(b"\n"):
                keep = data.rfind(b"\n") + 1
                fh.truncate(keep)
                fh.flush()
                os.fsync(fh.fileno())
                import sys

                print(
                    f"mpcbench: {path}: cut a last row left unfinished by a stopped writer ({len(data) - keep} "
                    "bytes); its cell runs again",
                    file=sys.stderr,
                )

    # ---- tables ---------------------------------------------------------------------------------
    def rows(self) -> list[dict]:
        """Every row of runs.csv (validated; a damaged store is refused: `store_check.DamagedStore`)."""
        return store_check.read_table(self.dir / schema.RUNS_CSV, schema.RUN_COLUMNS)

    def crosscheck_rows(self) -> list[dict]:
        return store_check.read_table(self.dir / schema.CROSSCHECK_CSV, schema.CROSSCHECK_COLUMNS)

    def _header(self, path: Path) -> list[str]:
        fd = open_nofollow(path, os.O_RDONLY, what=f"--out: {path.name}")
        with open(fd, newline="", encoding="utf-8", errors="surrogateescape") as fh:
            return next(csv.reader([fh.readline()]), [])

    def _append(self, name: str, columns: dict, rows: list[dict]) -> None:
        path = self.path(name)
        header = list(columns)
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        new = not os.path.lexists(path) or (path.is_file() and not path.is_symlink() and path.stat().st_size == 0)
        if not new:
            have = self._header(path)
            if have != header:
                raise UserError(
                    f"{path}: expected the columns of schema version {schema.SCHEMA_VERSION}, got a "
                    f"different header (a store from another mpcbench version): use another --out"
                )
        else:
            w.writerow(header)
        for r in rows:
            w.writerow([schema.format_value(r.get(c)) for c in header])
        data = buf.getvalue().encode("utf-8")
        fd = open_nofollow(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, what=f"--out: {name}")
        try:
            os.write(fd, data)  # one write per row (or per crosscheck group)
            os.fsync(fd)
        finally:
            os.close(fd)

    def check_header(self) -> list[str]:
        """Before anything runs: refuse a damaged or newer store (`UserError`), and migrate a runs.csv /
        crosscheck.csv of an older schema version to today's columns in one atomic rewrite (values kept
        byte for byte, new columns at their documented defaults, the original kept as ``runs.v<N>.csv``).
        Returns what was done, one line per migrated file."""
        done = []
        bad = []
        for name, table in ((schema.RUNS_CSV, "runs"), (schema.CROSSCHECK_CSV, "crosscheck")):
            path = self.path(name)
            if not os.path.lexists(path):
                continue
            t = store_check.read_checked(path, table, self.dir)
            if len(t.damage) == 1 and t.damage[0].line == 0:
                continue  # an empty (0-byte) file: the next row writes its header
            if t.damage:
                bad.append(t)
            elif t.version is not None and t.version < schema.SCHEMA_VERSION:
                done.append(self._migrate_file(path, t))
        if bad:
            raise store_check.DamagedStore(bad)
        return done

    def _migrate_file(self, path: Path, t) -> str:
        """Rewrite ``path`` (its checked `store_check.Table` ``t``, of an older version) under today's header."""
        cols = schema.RUN_COLUMNS if t.table == "runs" else schema.CROSSCHECK_COLUMNS
        fd = open_nofollow(path, os.O_RDONLY, what=f"--out: {path.name}")
        with open(fd, newline="", encoding="utf-8") as fh:
            text = fh.read()
        raw = list(csv.reader(io.StringIO(text, newline="")))
        old = raw[0]
        keep = self.path(f"{path.stem}.v{t.version}{path.suffix}")
        atomic_write(keep, text)
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(list(cols))
        rows = iter(t.rows)
        for fields in raw[1:]:
            if not fields:
                continue
            typed = next(rows)
            given = dict(zip(old, fields))
            w.writerow([given[c] if c in given else schema.format_value(typed.get(c)) for c in cols])
        atomic_write(path, buf.getvalue())
        return (
            f"{path}: migrated from schema version {t.version} to {schema.SCHEMA_VERSION} ({t.migrated}); "
            f"the original is kept as {keep}"
        )

    # ---- records --------------------------------------------------------------------------------
    def record_run(self, out: CellOutcome | dict) -> dict:
        """Store one cell's outcome: files first (atomically), then its row. Returns the row."""
        rec = CellOutcome.from_dict(out)
        row = dict(rec.row)
        slug = schema.cell_slug({k: ("" if v is None else v) for k, v in row.items()})
        rel = f"{schema.RUNS_DIR}/{slug}.json"
        row["run_file"] = rel
        # the JSON carries its row, so `mpcbench store rebuild` can write runs.csv again from runs/ alone
        result = dict(rec.result or {}, store_row=row)
        atomic_write(self.path(rel), json.dumps(_clean(result), indent=1) + "\n")
        if rec.steps_csv:
            atomic_write(self.path(f"{schema.RUNS_DIR}/{slug}.csv"), rec.steps_csv)
        self._append(schema.RUNS_CSV, schema.RUN_COLUMNS, [row])
        return row

    def record_crosscheck(self, slug: str, out: dict, run_id: str) -> list[dict]:
        rel = f"{schema.CROSSCHECK_DIR}/{plain_name(slug)}.json"
        atomic_write(self.path(rel), json.dumps(_clean(out["record"]), indent=1) + "\n")
        rows = [dict(r, **provenance("crosscheck", run_id=run_id), record_file=rel) for r in out["rows"]]
        self._append(schema.CROSSCHECK_CSV, schema.CROSSCHECK_COLUMNS, rows)
        return rows

    def snapshot(self, rel: str, text: str) -> None:
        """inputs/...: a copy of an input file (unchanged content is not rewritten); ``rel`` is
        ``[SUBDIR/]NAME`` with each part reduced to a plain name."""
        rel = "/".join(plain_name(part) for part in str(rel).split("/"))
        p = self.path(f"{schema.INPUTS_DIR}/{rel}")
        if not (p.is_file() and p.read_text(encoding="utf-8") == text):
            atomic_write(p, text)

    def write_machine(self, info: dict) -> None:
        atomic_write(self.path(schema.MACHINE_JSON), json.dumps(_clean(info), indent=1, sort_keys=True) + "\n")


def _clean(obj):
    from mpcbench.util.io import _clean as clean

    return clean(obj)
