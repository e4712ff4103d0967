"""Solver presets: loading ``solvers/NAME.toml`` strictly, the generated ``sqp-qpsolvers-*``, listings.

A preset is validated when it is loaded, before anything runs (`SolverPreset.from_text`, the one
parser and validator of a preset's text, which a cell uses on the text it carries too): its keys, its backend, every
``[options]`` entry against the backend's `Backend.OPTIONS`, and every ``[native]`` entry
against what the solver itself accepts (`Backend.native_schema`). The first mismatch is one
`ProblemError` line ``FILE: KEY: expected ..., got ...`` (exit 2). Where the solver is not
installed, ``[native]`` cannot be checked against it and is left unchecked (the preset cannot
run here anyway, and `mpcbench.backends.availability` says why, with the pip install).
"""

from __future__ import annotations

from pathlib import Path

from mpcbench.backends.base import SolverPreset
from mpcbench.errors import ProblemError, UserError

GENERATED_PREFIX = "sqp-qpsolvers-"


def load_preset(path: Path) -> SolverPreset:
    """Read one preset file and validate it (`SolverPreset.from_text`); `ProblemError` on the first mismatch."""
    name = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ProblemError(name, "(file)", "a readable TOML file", exc.strerror or str(exc)) from None
    except UnicodeDecodeError as exc:
        raise ProblemError(name, "(file)", "UTF-8 text", f"byte {exc.object[exc.start]:#04x} at {exc.start}") from None
    return SolverPreset.from_text(text, name)


def generated_names() -> list[str]:
    """``sqp-qpsolvers-NAME`` for every QP solver qpsolvers finds here (none without qpsolvers)."""
    from mpcbench.backends.qp.qpsolvers import found_solvers

    return [GENERATED_PREFIX + s for s in found_solvers()]


def generated_preset(name: str) -> SolverPreset:
    """The stateless SQP preset ``sqp-qpsolvers-QP`` (any QP name: availability says if it runs)."""
    qp = name[len(GENERATED_PREFIX) :]
    return SolverPreset(
        name,
        "sqp",
        f"SQP with QPs through qpsolvers.solve_problem({qp!r}), stateless",
        {"mode": "sqp", "qp_solver": qp, "route": "qpsolvers", "compiled": True},
        {},
        "<generated>",
    )


def all_preset_names(extra=None, include_generated: bool = True) -> list[str]:
    """Every preset name here: preset files (shipped, ./solvers, ``extra`` dirs) and the generated ones."""
    from mpcbench.spec.catalog import index

    names = set(index("solvers", extra))
    if include_generated:
        names.update(generated_names())
    return sorted(names)


def get_preset(name: str, extra=None) -> SolverPreset:
    """A preset by name (file or generated) or by path to a ``.toml`` file."""
    from mpcbench.spec.catalog import index, resolve

    if name.endswith(".toml"):
        return load_preset(resolve("solvers", name, extra, load_preset))
    found = index("solvers", extra)
    if name in found:
        return load_preset(found[name])
    if name.startswith(GENERATED_PREFIX) and len(name) > len(GENERATED_PREFIX):
        return generated_preset(name)
    raise UserError(
        f"{name}: expected a solver name ({', '.join(all_preset_names(extra))}, or "
        f"{GENERATED_PREFIX}NAME for any QP solver qpsolvers finds) or a path to a .toml file, "
        "got an unknown name"
    )


def all_presets(extra=None, include_generated: bool = False) -> dict[str, SolverPreset]:
    """Every preset file here (and, with ``include_generated``, the generated ones), loaded and validated."""
    return {n: get_preset(n, extra) for n in all_preset_names(extra, include_generated)}
