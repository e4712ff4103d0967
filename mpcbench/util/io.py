"""Result records: plain JSON, text and CSV, written atomically (no half-written files).

Every writer goes through `atomic_path`: the content is written to ``NAME.partPID.SUFFIX`` beside
the target and moved into place with `os.replace`, so a reader sees the old file or the new
one, never a partial one.
"""
from __future__ import annotations

import contextlib
import csv
import json
import math
import os
from pathlib import Path


def _clean(obj):
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if hasattr(obj, "tolist"):
        return _clean(obj.tolist())
    if hasattr(obj, "item"):
        return _clean(obj.item())
    return obj


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path`` (same suffix, so format-by-extension writers work);
    on success it replaces ``path``, on error it is removed. Parent directories are created."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.part{os.getpid()}{path.suffix}")   # per process: concurrent writers never share it
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text(path, text: str, *, durable: bool = False) -> None:
    """``text`` to ``path`` all or nothing; ``durable``: fsync before the rename (store records)."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())


def write_json(path, data) -> None:
    """JSON with non-finite floats as null; key order kept."""
    write_text(path, json.dumps(_clean(data), indent=2, sort_keys=False) + "\n")


def write_csv(path, header: list, rows) -> None:
    """One header row, then ``rows`` (iterables of cells, written as given)."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def check_writable(path, what: str, *, directory: bool = False) -> None:
    """Raise UserError unless ``path`` can be written (as a file, or as a directory with
    ``directory``) without writing anything: the nearest existing ancestor must be a directory
    that accepts a new file, and an existing ``path`` must be of the right kind."""
    import tempfile

    from mpcbench.errors import UserError
    p = Path(path)
    if p.exists():
        if directory and not p.is_dir():
            raise UserError(f"{what}: expected a directory, got the existing file {p}")
        if not directory and p.is_dir():
            raise UserError(f"{what}: expected a file path, got the existing directory {p}")
    anc = p if directory and p.is_dir() else p.parent
    while not anc.exists():
        anc = anc.parent
    if not anc.is_dir():
        raise UserError(f"{what}: expected a path under a directory, got {p} under the file {anc}")
    try:
        with tempfile.TemporaryFile(dir=anc):
            pass
    except OSError as exc:
        raise UserError(f"{what}: expected a writable location, got {p} ({anc}: {exc.strerror or exc})") from None
