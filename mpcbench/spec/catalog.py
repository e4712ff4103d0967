"""Where problems and solver presets are found (spec section 11).

Search order: the shipped files (package data after ``pip install .``, or the source
checkout's ``problems/`` and ``solvers/``), then ``./problems`` and ``./solvers`` of the
working directory, then ``--problems-dir``/``--solvers-dir``; a later directory overrides an
earlier one for the same name. A path to a ``.toml`` file always works.
"""
from __future__ import annotations

import tomllib
from pathlib import Path

from mpcbench.backends.base import SolverPreset
from mpcbench.errors import ProblemError, UserError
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


# ---- solver presets -------------------------------------------------------------------------------
PRESET_KEYS = {"name", "backend", "description", "options", "native"}


def load_preset(path: Path) -> SolverPreset:
    name = str(path)
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ProblemError(name, "(file)", "a readable TOML file", exc.strerror or str(exc)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(name, "(syntax)", "valid TOML", str(exc)) from None
    extra = sorted(set(data) - PRESET_KEYS)
    if extra:
        raise ProblemError(name, extra[0], "no such key (unknown)", data[extra[0]])
    for k in ("name", "backend"):
        if not isinstance(data.get(k), str):
            raise ProblemError(name, k, "a string", data.get(k, "nothing (missing)"))
    if data["name"] != Path(path).stem:
        raise ProblemError(name, "name", f"the file's stem {Path(path).stem!r}", data["name"])
    for k in ("options", "native"):
        if not isinstance(data.get(k, {}), dict):
            raise ProblemError(name, k, "a table", data[k])
    return SolverPreset(data["name"], data["backend"], data.get("description", ""), dict(data.get("options", {})),
                        dict(data.get("native", {})), name)


def get_preset(name: str, extra=None) -> SolverPreset:
    if name.startswith("sqp-qpsolvers-") and not name.endswith(".toml") and name not in index("solvers", extra):
        qp = name[len("sqp-qpsolvers-"):]   # any solver qpsolvers finds, without a file of its own
        return SolverPreset(name, "sqp", f"SQP with QPs through qpsolvers.solve_problem({qp!r}), stateless",
                            {"mode": "sqp", "qp_solver": qp, "route": "qpsolvers"}, {}, "<generated>")
    return load_preset(resolve("solvers", name, extra))


def all_presets(extra=None) -> dict[str, SolverPreset]:
    return {n: load_preset(p) for n, p in index("solvers", extra).items()}
