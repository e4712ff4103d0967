"""`mpcbench select` writing deployment.toml: an existing deployment is overwritten only when asked."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from mpcbench.errors import UserError
from mpcbench.util.io import atomic_path


def write_or_refuse(target: Path, doc: dict, replace: bool, write, side_name: str) -> bool:
    """deployment.toml at ``target`` (``write(path, doc)``, which writes the pinned model ``side_name`` beside
    it), staged in the store first: an existing deployment whose files would change is replaced only with
    ``replace``, else a `UserError` names the flag and nothing is written. True when the files already held
    those bytes (nothing rewritten)."""
    side = target.parent / side_name
    with tempfile.TemporaryDirectory(prefix=".mpcbench-select-", dir=target.parent) as tmp:
        staged = Path(tmp) / target.name
        write(staged, doc)
        staged_side = Path(tmp) / side_name

        def same(a: Path, b: Path) -> bool:
            return a.is_file() == b.is_file() and (not a.is_file() or a.read_bytes() == b.read_bytes())

        if target.is_file() and same(staged, target) and same(staged_side, side):
            return True
        if target.is_file() and not replace:
            raise UserError(
                f"{target}: exists and this selection differs from it (another deadline, core budget or store "
                "content); pass --replace to overwrite it, or select into a copy of the store; nothing written"
            )
        if staged_side.is_file():
            with atomic_path(side) as dst:
                shutil.copyfile(staged_side, dst)
        elif side.is_file():
            side.unlink()
        with atomic_path(target) as dst:
            shutil.copyfile(staged, dst)
    return False
