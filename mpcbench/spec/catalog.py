"""Where problems and solver presets are found (spec section 11).

Search order: the shipped files (package data after ``pip install .``, or the source
checkout's ``problems/`` and ``solvers/``), then ``./problems`` and ``./solvers`` of the
working directory, then ``--problems-dir``/``--solvers-dir``; a later directory overrides an
earlier one for the same name. A path to a ``.toml`` file always works.
"""
from __future__ import annotations

from pathlib import Path

from mpcbench.errors import UserError
from mpcbench.spec.problem import Problem, load_problem

_PKG = Path(__file__).resolve().parent.parent   # the mpcbench package


def _shipped(kind: str) -> Path | None:
    for cand in (_PKG / "data" / kind, _PKG.parent / kind):
        if cand.is_dir() and any(cand.glob("*.toml")):
            return cand
    return None


def search_dirs(kind: str, extra: list | None = None) -> list[Path]:
    dirs = [d for d in (_shipped(kind), Path.cwd() / kind) if d is not None and d.is_dir()]
    for e in extra or []:
        e = Path(e)
        if not e.is_dir():
            raise UserError(f"{e}: --{kind}-dir: expected a directory, got nothing there")
        dirs.append(e)
    out = []
    for d in dirs:
        if d.resolve() not in [o.resolve() for o in out]:
            out.append(d)
    return out


def index(kind: str, extra=None) -> dict[str, Path]:
    found = {}
    for d in search_dirs(kind, extra):
        for f in sorted(d.glob("*.toml")):
            found[f.stem] = f
    return found


def resolve(kind: str, name: str, extra=None) -> Path:
    p = Path(name)
    if p.suffix == ".toml":
        if not p.is_file():
            raise UserError(f"{name}: expected an existing .toml file, got no such file")
        return p
    found = index(kind, extra)
    if name not in found:
        raise UserError(f"{name}: expected a {kind[:-1]} name ({', '.join(sorted(found)) or 'none found'}) "
                        f"or a path to a .toml file, got an unknown name")
    return found[name]


def get_problem(name: str, extra=None) -> Problem:
    return load_problem(resolve("problems", name, extra))


# ---- solver presets: loaded and validated in mpcbench.backends.presets (re-exported here) ----------
from mpcbench.backends.presets import (  # noqa: E402,F401
    all_preset_names, all_presets, get_preset, load_preset,
)
