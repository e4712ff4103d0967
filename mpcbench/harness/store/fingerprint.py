"""The code fingerprint: which code measured a row.

A hash of the package's own Python source, ``mpcbench/**/*.py`` (relative path and bytes of every
file, sorted by path), ``mpcbench/data/`` left out. It covers everything that runs and nothing
else: documentation, tests, benchmarks, reports and the README do not change it, so a docs
commit does not make a store stale. The shipped problem and solver files are not in it: a cell's
``config_hash`` already covers the parsed problem and preset it ran (and the store snapshots them
under ``inputs/``), so editing a problem's description stales nothing while editing its dynamics
reruns the cells that use it. The git commit and dirty flag are recorded beside the fingerprint as
information only (a commit that touches only docs keeps the fingerprint).
"""

from __future__ import annotations

import hashlib
from collections import Counter
from functools import lru_cache
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parents[2]  # .../mpcbench
COVERS = "mpcbench/**/*.py (mpcbench/data/ left out)"
LENGTH = 16  # hex digits kept


def source_files(root: Path = PACKAGE_DIR) -> list[Path]:
    """The files the fingerprint covers, sorted by their path relative to ``root``."""
    return sorted(
        (p for p in root.rglob("*.py") if "__pycache__" not in p.parts and p.relative_to(root).parts[0] != "data"),
        key=lambda p: p.relative_to(root).as_posix(),
    )


def fingerprint_of(root: Path) -> str:
    """Hash of the package source under ``root`` (see the module docstring)."""
    h = hashlib.sha256()
    for p in source_files(root):
        rel = p.relative_to(root).as_posix().encode()
        data = p.read_bytes()
        h.update(len(rel).to_bytes(4, "little") + rel + len(data).to_bytes(8, "little") + data)
    return h.hexdigest()[:LENGTH]


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """The fingerprint of the running mpcbench (computed once per process)."""
    return fingerprint_of(PACKAGE_DIR)


def code_record(git: tuple | None = None) -> dict:
    """What the run JSON and machine.json record about the code: fingerprint, what it covers, and the
    git commit + dirty flag (information only)."""
    rec = {"fingerprint": code_fingerprint(), "covers": COVERS, "files": len(source_files())}
    if git is not None:
        rec.update(git_commit=git[0], git_dirty=git[1])
    return rec


def fingerprint_counts(rows) -> Counter:
    """Rows per code fingerprint (None: rows written before stores recorded it, code unknown)."""
    return Counter(r.get("code_fingerprint") for r in rows)


def mixed_fingerprint_note(rows) -> str | None:
    """One line when the rows were measured by more than one code fingerprint (unknown counts as one)."""
    c = fingerprint_counts(rows)
    if len(c) <= 1:
        return None
    parts = ", ".join(
        f"{fp or 'unknown'} ({n} rows)" for fp, n in sorted(c.items(), key=lambda kv: (-kv[1], str(kv[0])))
    )
    return (
        f"the store mixes rows measured by {len(c)} code fingerprints: {parts}; their numbers come from "
        "different code (`mpcbench bench` into the store reruns the rows the running code did not measure)"
    )
