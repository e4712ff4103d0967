"""Result records: plain JSON, text and CSV, written atomically (no half-written files).

Every writer goes through `atomic_path`: the content is written to ``NAME.partPID.SUFFIX`` beside
the target and moved into place with `os.replace`, so a reader sees the old file or the new
one, never a partial one.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import hashlib
import json
import math
import os
import re
from pathlib import Path

# a name that is safe as one path component: letters, digits and ``._+=-``, not starting with a dot
_PLAIN = re.compile(r"[A-Za-z0-9_+=-][A-Za-z0-9._+=-]*")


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
    tmp = path.with_name(
        f"{path.name}.part{os.getpid()}{path.suffix}"
    )  # per process: concurrent writers never share it
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def plain_name(name) -> str:
    """``name`` when it is already a plain path component (see `_PLAIN`), else a plain name made from it:
    every run of other characters becomes ``_`` and an 8-hex-digit hash of the original is appended, so
    two different names never reduce to the same component. Used for every name that becomes part of a
    file name (problem, preset, controller, suite ids)."""
    s = str(name)
    if _PLAIN.fullmatch(s) and len(s) <= 200:
        return s
    core = re.sub(r"[^A-Za-z0-9._+=-]+", "_", s).lstrip("._")[:80] or "x"
    return f"{core}-{hashlib.sha256(s.encode('utf-8', 'surrogatepass')).hexdigest()[:8]}"


def inside(path, root, what: str) -> Path:
    """``path`` (relative to ``root`` unless absolute) resolved, after checking that it stays inside the
    resolved ``root`` (symbolic links followed); a `UserError` naming ``what`` otherwise."""
    from mpcbench.errors import UserError

    base = Path(root).resolve()
    p = Path(path)
    full = (p if p.is_absolute() else Path(root) / p).resolve()
    if full != base and base not in full.parents:
        raise UserError(f"{what}: expected a path inside {base}, got {path} (resolves to {full})")
    return full


def open_nofollow(path, flags: int, mode: int = 0o644, what: str | None = None) -> int:
    """``os.open`` that never follows a symbolic link in the last component and only opens a regular
    file; a `UserError` (naming ``what`` or the path) for a symlink, a directory or another kind of file."""
    import stat

    from mpcbench.errors import UserError

    label = what or str(path)
    try:
        fd = os.open(path, flags | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0), mode)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise UserError(
                f"{label}: expected a regular file, got a symbolic link ({path}); it is not followed"
            ) from None
        if exc.errno == errno.EISDIR:
            raise UserError(f"{label}: expected a regular file, got the directory {path}") from None
        raise UserError(f"{label}: expected a file that can be opened, got {path} ({exc.strerror or exc})") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise UserError(f"{label}: expected a regular file, got another kind of file at {path}")
    return fd


def write_text(path, text: str, *, durable: bool = False) -> None:
    """``text`` to ``path`` all or nothing; ``durable``: fsync before the rename (store records). The
    temporary file is created exclusively and never through a symbolic link."""
    with atomic_path(path) as tmp:
        if tmp.is_symlink():
            tmp.unlink()
        try:
            fd = os.open(
                tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0), 0o644
            )
        except IsADirectoryError:
            raise OSError(errno.EISDIR, "a directory is in the way", str(tmp)) from None
        with open(fd, "w", encoding="utf-8", newline="") as fh:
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
