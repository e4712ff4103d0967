"""Option schemas: what a preset's ``[options]`` and ``[native]`` tables may hold.

Each backend declares its ``[options]`` as a dict ``name -> Option``; the ``[native]``
schema is read from the solver itself (its settings object or option documentation, see
each backend), so it cannot drift from the installed version. `problems` lists every
mismatch as ``(key, expected, got)``; the preset loader turns the first one into the
one-line ``FILE: KEY: expected ..., got ...`` error.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass

KINDS = ("real", "int", "bool", "str", "any")


@dataclass(frozen=True)
class Option:
    """One option: its kind, the values it may take, or its range.

    Attributes:
        kind: "real" (int or float), "int", "bool", "str" or "any".
        choices: allowed values (any kind); empty means any value of the kind.
        low, high: range bounds (None: unbounded); ``low_open``/``high_open`` make them strict.
        int_flags: an "int" that also takes true/false (OSQP stores its switches as 0/1).
    """

    kind: str
    choices: tuple = ()
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    int_flags: bool = False

    def expected(self) -> str:
        """The expectation in words, e.g. ``a number > 0`` or ``one of 'sqp', 'rti'``."""
        if self.choices:
            return "one of " + ", ".join(_word(c) for c in self.choices)
        noun = {"real": "a number", "int": "an integer", "bool": "true or false", "str": "a string", "any": "a value"}[
            self.kind
        ]
        if self.int_flags:
            noun += " (or true/false)"
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {self.low:g}")
        if self.high is not None:
            parts.append(f"{'<' if self.high_open else '<='} {self.high:g}")
        return noun + (" " + " and ".join(parts) if parts else "")

    def accepts(self, value) -> bool:
        """Whether ``value`` (as parsed from TOML) fits this option."""
        if self.choices:
            return any(value == c and type(value) is type(c) for c in self.choices)
        is_bool = isinstance(value, bool)
        if self.kind == "real":
            ok = isinstance(value, (int, float)) and not is_bool
        elif self.kind == "int":
            ok = (isinstance(value, int) and not is_bool) or (self.int_flags and is_bool)
        elif self.kind == "bool":
            ok = is_bool
        elif self.kind == "str":
            ok = isinstance(value, str)
        else:
            ok = True
        if not ok or self.kind not in ("real", "int") or is_bool:
            return ok
        if isinstance(value, float) and math.isnan(value):
            return False
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            return False
        return not (self.high is not None and (value > self.high or (self.high_open and value == self.high)))


def _word(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value)


def problems(table: str, values: dict, schema: dict[str, Option] | None) -> list[tuple[str, str, object]]:
    """Every ``(key, expected, got)`` mismatch of ``values`` against ``schema``.

    Args:
        table: the preset table ("options" or "native"), prefixed to each key.
        values: the table as parsed.
        schema: name -> Option; None means "not checkable here" (nothing is reported).
    """
    if schema is None:
        return []
    out = []
    for key, value in values.items():
        opt = schema.get(key)
        if opt is None:
            near = difflib.get_close_matches(key, list(schema), n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            out.append((f"{table}.{key}", f"a known option ({len(schema)} known{hint})", value))
        elif not opt.accepts(value):
            out.append((f"{table}.{key}", opt.expected(), value))
    return out


def from_settings(obj, int_flags: bool = False) -> dict[str, Option]:
    """Schema of a solver's settings object, read from its public attributes and their defaults.

    The kind of each option is the type of its default (bool, int, float, str); attributes of
    other types (enums, lists, methods) are not settable from a preset file and are left out.
    Tolerances (names with ``eps`` or ``tol``), iteration limits (``iter``) and time limits
    must be >= 0: the solvers' settings objects do not carry ranges, so this one rule is ours.
    """
    schema = {}
    for name in dir(obj):
        if name.startswith("_"):
            continue
        default = getattr(obj, name)
        if isinstance(default, bool):
            kind = "bool"
        elif isinstance(default, int):
            kind = "int"
        elif isinstance(default, float):
            kind = "real"
        elif isinstance(default, str):
            kind = "str"
        else:
            continue
        nonneg = kind in ("real", "int") and any(w in name for w in ("eps", "tol", "iter", "time_limit"))
        schema[name] = Option(kind, low=0.0 if nonneg else None, int_flags=int_flags and kind == "int")
    return schema
