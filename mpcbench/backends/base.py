"""The backend contract: set-up untimed in ``__init__``, one timed ``solve`` per control step.

A backend receives the shared `OCP` (never re-deriving dynamics, cost or bounds), a
`SolverPreset`, the parameter vector ``p`` of the step and a warm-start `Iterate`. It
returns a `StepSolution` whose ``status`` is one of `STATUSES`. Every backend says whether it
can run here (`Backend.available`) and what its preset may hold (`Backend.OPTIONS` and
`Backend.native_schema`, checked by `Backend.preset_problems` when a preset is loaded).
"""

from __future__ import annotations

import abc
import warnings
from dataclasses import dataclass, field

import numpy as np

from mpcbench.backends.options import Option, problems
from mpcbench.ocp.nlp import OCP, Iterate

STATUSES = ("optimal", "inaccurate", "max_iter", "time_limit", "infeasible", "numerical_error", "exception")
USABLE = frozenset({"optimal", "inaccurate"})  # statuses whose solution the controller applies
# Compiled hot path (`Backend.compile_info`): the cache directory and the switch a user sets are
# `mpcbench.ocp.codegen.ENV_CACHE` (MPCBENCH_COMPILE_CACHE) and `ENV_COMPILE` (MPCBENCH_COMPILE).
COMPILE_INFO_KEYS = ("compiled", "cache", "compile_s", "reason", "library")
INTERPRETED = {
    "compiled": False,
    "cache": None,
    "compile_s": 0.0,
    "reason": "interpreted (backend has no compiled path)",
    "library": None,
}
# The rule users read (preset comments, `mpcbench solvers`, docs/presets.md): "inaccurate" is not "out of iterations".
INACCURATE_RULE = (
    'status "inaccurate" (usable, applied): the solve stopped because its accuracy no longer improves while '
    "already below acceptable_tol (SQP: the step measure stops contracting, often after a few iterations, long "
    "before max_iter; IPOPT: Solved_To_Acceptable_Level; RTI: the QP solver's own inaccurate status). "
    'Out of iterations above acceptable_tol is "max_iter" (not usable: the controller falls back).'
)


def map_status(table: dict, native, backend: str) -> str:
    """Native status -> common status; an unknown one becomes numerical_error with a warning."""
    try:
        return table[native]
    except (KeyError, TypeError):
        warnings.warn(f"{backend}: unknown native status {native!r} mapped to numerical_error", stacklevel=2)
        return "numerical_error"


@dataclass
class StepSolution:
    """Result of one control-step solve (physical units)."""

    status: str
    iterate: Iterate | None  # scaled primal (and duals) for warm starts
    X: np.ndarray | None  # (N+1, nx) predicted states
    U: np.ndarray | None  # (N, nu) [N] planned thrusts
    iterations: int = 0  # NLP / SQP iterations (QP iterations summed in info)
    objective: float = float("nan")
    times: dict = field(default_factory=dict)  # [s] linearize, qp_build, qp_solve, other
    native_status: str = ""
    info: dict = field(default_factory=dict)

    @property
    def usable(self) -> bool:
        """Whether the controller applies this solution (a `USABLE` status and finite thrusts)."""
        return self.status in USABLE and self.U is not None and bool(np.isfinite(self.U).all())


PRESET_KEYS = ("name", "backend", "description", "options", "native")  # the tables of a preset file
# The backend registry: filled by `mpcbench.backends` (its ``__init__``, which always runs before this module
# is used), read here by `SolverPreset.from_table`.
BACKENDS: dict = {}  # a preset's ``backend`` key -> its Backend class
UNAVAILABLE: dict[str, str] = {}  # backend key -> reason and the pip install that fixes it


@dataclass(frozen=True)
class SolverPreset:
    """A solver preset file (``solvers/NAME.toml``): backend and every option, explicitly.

    A preset file, a store's snapshot of one and a cell's copy become a preset only through
    `from_text` (a deployment's ``[preset]`` table and a generated preset's fields through
    `from_table`, the same checks): nothing else parses one."""

    name: str
    backend: str  # "ipopt" | "sqp" | "cvxpy" | ...
    description: str = ""
    options: dict = field(default_factory=dict)  # backend options (mode, qp_solver, tolerances, max_iter, ...)
    native: dict = field(default_factory=dict)  # passed verbatim to the solver
    source: str = ""
    text: str = field(default="", compare=False, repr=False)  # the file's text it was read from ("": none)

    @classmethod
    def from_text(cls, text: str, source: str) -> SolverPreset:
        """The preset a file's text holds, validated: TOML, then `from_table` with ``name`` = the stem of
        ``source`` (the file's path, which every error names). The first mismatch is one `ProblemError`
        ``SOURCE: KEY: expected ..., got ...``."""
        from pathlib import Path

        from mpcbench.spec.strict import parse_toml

        data = parse_toml(text, source)
        return cls.from_table(data, source, name=Path(source).stem, text=text)

    @classmethod
    def from_table(
        cls,
        data: dict,
        file: str,
        *,
        name: str | None = None,
        name_means: str = "the file's stem",
        prefix: str = "",
        source: str | None = None,
        text: str = "",
    ) -> SolverPreset:
        """The preset of a parsed table, validated: only `PRESET_KEYS`; ``name`` and ``backend`` strings
        (``name`` equal to the given one, ``name_means`` says what it is); ``description`` a string;
        ``options`` and ``native`` tables; a known backend; every ``[options]`` entry against the backend's
        `Backend.OPTIONS` and every ``[native]`` one against `Backend.native_schema` (left unchecked where
        the solver is not installed). Errors name ``file`` and ``prefix + key``."""
        from mpcbench.errors import ProblemError

        def err(key, expected, got):
            return ProblemError(file, prefix + key, expected, got)

        extra = sorted(set(data) - set(PRESET_KEYS))
        if extra:
            raise err(extra[0], "no such key (unknown)", data[extra[0]])
        for key in ("name", "backend"):
            if not isinstance(data.get(key), str):
                raise err(key, "a string", data.get(key, "nothing (missing)"))
        if name is not None and data["name"] != name:
            raise err("name", f"{name_means} {name!r}", data["name"])
        if not isinstance(data.get("description", ""), str):
            raise err("description", "a string", data["description"])
        for key in ("options", "native"):
            if not isinstance(data.get(key, {}), dict):
                raise err(key, "a table", data[key])
        known = sorted({*BACKENDS, *UNAVAILABLE})
        if data["backend"] not in known:
            raise err("backend", f"one of {', '.join(known)}", data["backend"])
        preset = cls(
            data["name"],
            data["backend"],
            data.get("description", ""),
            dict(data.get("options", {})),
            dict(data.get("native", {})),
            file if source is None else source,
            text,
        )
        backend = BACKENDS.get(preset.backend)
        found = backend.preset_problems(preset) if backend is not None else []
        if found:
            raise err(*found[0])
        return preset


class Backend(abc.ABC):
    """Solve the common OCP for one control step."""

    name: str = ""
    stateless: bool = False  # True: a new solver object every call (qpsolvers route)
    OPTIONS: dict[str, Option] = {}  # what the preset's [options] may hold

    def __init__(self, ocp: OCP, preset: SolverPreset):
        self.ocp, self.preset = ocp, preset

    @classmethod
    @abc.abstractmethod
    def requires(cls, preset: SolverPreset) -> tuple[tuple[str, str], ...]:
        """The ``(import name, pip install)`` pairs ``preset`` needs."""

    @classmethod
    @abc.abstractmethod
    def available(cls, preset: SolverPreset) -> tuple[bool, str | None]:
        """Whether ``preset`` can run here: ``(True, None)``, or ``(False, why)`` naming the pip install."""

    @classmethod
    def native_schema(cls, preset: SolverPreset) -> dict[str, Option] | None:
        """What the preset's ``[native]`` may hold, read from the solver; None when not checkable here."""
        return None

    @classmethod
    def preset_problems(cls, preset: SolverPreset) -> list[tuple[str, str, object]]:
        """Every ``(key, expected, got)`` mismatch of the preset's options and native settings."""
        found = problems("options", preset.options, cls.OPTIONS)
        return found or problems("native", preset.native, cls.native_schema(preset))

    @classmethod
    def check_options(cls, preset: SolverPreset) -> None:
        """ValueError on the first ``[options]`` mismatch (a preset built in code; files are checked at load)."""
        found = problems("options", preset.options, cls.OPTIONS)
        if found:
            key, expected, got = found[0]
            raise ValueError(f"preset {preset.name!r}: {key}: expected {expected}, got {got!r}")

    @abc.abstractmethod
    def solve(self, p: np.ndarray, guess: Iterate) -> StepSolution:
        """Timed: parameter update, solver call(s), extraction of the solution."""

    def settings(self) -> dict:
        """Every option actually handed to the solver (for the run result)."""
        return {"backend": self.name, **self.preset.options, "native": dict(self.preset.native)}

    @staticmethod
    def versions() -> dict:
        """Versions of the packages this backend runs on."""
        return {}

    def close(self) -> None:
        """Release what the backend holds outside Python's memory (a worker process, a solver's
        native memory); this default: nothing to release. Safe to call more than once."""
        return None

    def compile_info(self) -> dict:
        """Whether the hot path runs generated C (`COMPILE_INFO_KEYS`); this default: interpreted.

        ``compiled`` (bool), ``cache`` ("hit" | "miss" | None when not compiled), ``compile_s``
        (code generation + C compiler time of this set-up [s], 0.0 on a cache hit), ``reason``
        (why not compiled, or None), ``library`` (path of the shared library, or None)."""
        return dict(INTERPRETED)


def compile_cache_dir() -> str:
    """The compile cache directory (`mpcbench.ocp.codegen.cache_dir`: ``$MPCBENCH_COMPILE_CACHE``, else
    ``~/.cache/mpcbench/compiled``, or ``$XDG_CACHE_HOME/mpcbench/compiled`` when that is set)."""
    from mpcbench.ocp.codegen import cache_dir

    return str(cache_dir())


def compile_info_of(backend) -> dict:
    """``backend.compile_info()`` with every key of `COMPILE_INFO_KEYS` (the interpreted default for an
    object without the method); an exception in it is recorded as the reason, never raised."""
    fn = getattr(backend, "compile_info", None)
    if fn is None:
        return dict(INTERPRETED)
    try:
        info = dict(fn())
    except Exception as exc:  # the record of a run never fails on its bookkeeping
        return dict(INTERPRETED, reason=f"compile_info() failed: {type(exc).__name__}: {exc}"[:300])
    return {**{k: INTERPRETED[k] if k != "reason" else None for k in COMPILE_INFO_KEYS}, **info}


def import_check(module: str, pip: str) -> tuple[bool, str | None]:
    """``(True, None)`` if ``module`` imports, else ``(False, reason with the pip install)``."""
    import importlib

    try:
        importlib.import_module(module)
    except ImportError:
        return False, f"{module} is not installed (pip install {pip})"
    return True, None


def imports_available(required) -> tuple[bool, str | None]:
    """`import_check` over ``(import name, pip install)`` pairs: the first missing one's reason."""
    for module, pip in required:
        ok, why = import_check(module, pip)
        if not ok:
            return ok, why
    return True, None
