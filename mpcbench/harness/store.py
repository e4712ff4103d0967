"""The store: one directory of results that survives interruption (layout in `schema`).

Only the client process writes it. ``runs.csv`` grows by one row per finished cell, each row
one ``write`` followed by ``fsync``; a run's JSON and per-step CSV are written atomically
(temporary file, fsync, rename) *before* its row, so a row always implies its files. A store
is locked (``fcntl.flock`` on ``.lock``) while a `bench` writes it.
"""
from __future__ import annotations

import csv
import fcntl
import io
import json
import os
import subprocess
from pathlib import Path

from mpcbench.errors import UserError
from mpcbench.harness import schema
from mpcbench.util.io import write_text


def atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` all or nothing (temporary file, fsync, rename)."""
    write_text(path, text, durable=True)


def git_state() -> tuple[str | None, bool | None]:
    """(commit, dirty) of the source checkout mpcbench runs from; (None, None) outside a git checkout."""
    root = Path(__file__).resolve().parent.parent.parent
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=10)
        if commit.returncode != 0:
            return None, None
        st = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                            capture_output=True, text=True, timeout=10)
        return commit.stdout.strip(), bool(st.stdout.strip())
    except (OSError, subprocess.SubprocessError):
        return None, None


class Store:
    """A store directory (``--out``)."""

    def __init__(self, out):
        self.dir = Path(out)
        self._lock_fh = None

    # ---- lock -----------------------------------------------------------------------------------
    def lock(self) -> None:
        """Take the store's lock or stop with a one-line `UserError` naming the holder."""
        self.dir.mkdir(parents=True, exist_ok=True)
        fh = open(self.dir / schema.LOCK, "a+", encoding="utf-8")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            fh.close()
            raise UserError(f"{self.dir}: the store is locked by another `mpcbench bench` ({holder}); "
                            f"wait for it to finish or choose another --out") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()}\n")
        fh.flush()
        self._lock_fh = fh
        self._repair_tail(self.dir / schema.RUNS_CSV)
        self._repair_tail(self.dir / schema.CROSSCHECK_CSV)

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
        """Cut a torn last line (a writer killed mid-row) so the next row starts on its own line."""
        if not path.is_file():
            return
        data = path.read_bytes()
        if data and not data.endswith(b"\n"):
            with open(path, "r+b") as fh:
                fh.truncate(data.rfind(b"\n") + 1)
                fh.flush()
                os.fsync(fh.fileno())

    # ---- tables ---------------------------------------------------------------------------------
    def rows(self) -> list[dict]:
        return schema.read_table(self.dir / schema.RUNS_CSV, schema.RUN_COLUMNS)

    def crosscheck_rows(self) -> list[dict]:
        return schema.read_table(self.dir / schema.CROSSCHECK_CSV, schema.CROSSCHECK_COLUMNS)

    def _append(self, name: str, columns: dict, rows: list[dict]) -> None:
        path = self.dir / name
        header = list(columns)
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        new = not path.is_file() or path.stat().st_size == 0
        if not new:
            with open(path, newline="", encoding="utf-8") as fh:
                have = next(csv.reader([fh.readline()]), [])
            if have != header:
                raise UserError(f"{path}: expected the columns of schema version {schema.SCHEMA_VERSION}, got a "
                                f"different header (a store from another mpcbench version): use another --out")
        else:
            w.writerow(header)
        for r in rows:
            w.writerow([schema.format_value(r.get(c)) for c in header])
        data = buf.getvalue().encode("utf-8")
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, data)   # one write per row (or per crosscheck group)
            os.fsync(fd)
        finally:
            os.close(fd)

    def check_header(self) -> list[str]:
        """Refuse a store whose runs.csv has other columns (before anything runs). A runs.csv written
        before the appended columns (its header a prefix of today's) gets them, empty, in one atomic
        rewrite; returns what was done (one line per upgraded file)."""
        done = []
        for name, cols in ((schema.RUNS_CSV, schema.RUN_COLUMNS), (schema.CROSSCHECK_CSV, schema.CROSSCHECK_COLUMNS)):
            path = self.dir / name
            if path.is_file() and path.stat().st_size:
                with open(path, newline="", encoding="utf-8") as fh:
                    have = next(csv.reader([fh.readline()]), [])
                first = len(schema.RUN_COLUMNS) - len(schema.APPENDED_RUN_COLUMNS)   # the columns of the first v1 stores
                if name == schema.RUNS_CSV and first <= len(have) < len(cols) and have == list(cols)[:len(have)]:
                    self._add_columns(path, list(cols))
                    done.append(f"{path}: added the column(s) {', '.join(list(cols)[len(have):])} (empty in the rows "
                                f"already there; still schema version {schema.SCHEMA_VERSION})")
                    continue
                if name == schema.CROSSCHECK_CSV and have == list(cols)[:-1] and cols and list(cols)[-1] == "condition":
                    self._add_columns(path, list(cols))   # a crosscheck.csv written before the condition column
                    done.append(f"{path}: added the column condition (old rows read as \"ideal\")")
                    continue
                if have != list(cols):
                    raise UserError(f"{path}: expected the columns of schema version {schema.SCHEMA_VERSION}, got a "
                                    f"different header (a store from another mpcbench version): use another --out")
        return done

    @staticmethod
    def _add_columns(path: Path, header: list[str]) -> None:
        """Rewrite a CSV under ``header`` (a superset of its own, same order), new cells empty; atomic."""
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(header)
        for r in rows[1:]:
            w.writerow(r + [""] * (len(header) - len(r)))
        atomic_write(path, buf.getvalue())

    # ---- records --------------------------------------------------------------------------------
    def record_run(self, out: dict) -> dict:
        """Store one cell's result: files first (atomically), then its row. Returns the row."""
        row = dict(out["row"])
        slug = schema.cell_slug({k: ("" if v is None else v) for k, v in row.items()})
        rel = f"{schema.RUNS_DIR}/{slug}.json"
        atomic_write(self.dir / rel, json.dumps(_clean(out.get("result")), indent=1) + "\n")
        if out.get("steps_csv"):
            atomic_write(self.dir / schema.RUNS_DIR / f"{slug}.csv", out["steps_csv"])
        row["run_file"] = rel
        self._append(schema.RUNS_CSV, schema.RUN_COLUMNS, [row])
        return row

    def record_crosscheck(self, slug: str, out: dict, run_id: str) -> list[dict]:
        rel = f"{schema.CROSSCHECK_DIR}/{slug}.json"
        atomic_write(self.dir / rel, json.dumps(_clean(out["record"]), indent=1) + "\n")
        rows = [dict(r, run_id=run_id, record_file=rel) for r in out["rows"]]
        self._append(schema.CROSSCHECK_CSV, schema.CROSSCHECK_COLUMNS, rows)
        return rows

    def snapshot(self, rel: str, text: str) -> None:
        """inputs/...: a copy of an input file (unchanged content is not rewritten)."""
        p = self.dir / schema.INPUTS_DIR / rel
        if not (p.is_file() and p.read_text(encoding="utf-8") == text):
            atomic_write(p, text)

    def write_machine(self, info: dict) -> None:
        atomic_write(self.dir / schema.MACHINE_JSON, json.dumps(_clean(info), indent=1, sort_keys=True) + "\n")


def _clean(obj):
    from mpcbench.util.io import _clean as clean
    return clean(obj)
