"""Strict reading of one TOML table: every key must be consumed, so an unknown key is an error.

Each accessor checks the type and range and raises `ProblemError` (``FILE: KEY: expected ...,
got ...``) naming the dotted key; `finish` rejects what was not read, suggesting the nearest
known key. Used by problem files; any other user file (suites, presets) can read through it.
"""

from __future__ import annotations

import difflib
import math

from mpcbench.errors import ProblemError
from mpcbench.spec.expressions import ExpressionError, parse_expression


class Table:
    """A TOML table being read: every key must be consumed, so unknown keys are errors."""

    def __init__(self, file: str, data: dict, prefix: str = ""):
        self.file, self.data, self.prefix, self.used = file, data, prefix, set()

    def key(self, k: str) -> str:
        return f"{self.prefix}{k}"

    def has(self, k: str) -> bool:
        return k in self.data

    def raw(self, k, default=None):
        self.used.add(k)
        return self.data.get(k, default)

    def err(self, k: str, expected: str, got) -> ProblemError:
        return ProblemError(self.file, self.key(k), expected, got)

    def number(self, k, default=None, *, positive=False, nonneg=False, integer=False, minimum=None, maximum=None):
        v = self.raw(k, default)
        if v is None:
            raise self.err(k, "a number" if not integer else "an integer", "nothing (missing)")
        kind = "an integer" if integer else "a number"
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
            raise self.err(k, kind, v)
        if not math.isfinite(v):
            raise self.err(k, f"a finite {kind[2:] if integer else 'number'}", v)
        if positive and v <= 0:
            raise self.err(k, f"{kind} > 0", v)
        if nonneg and v < 0:
            raise self.err(k, f"{kind} >= 0", v)
        if minimum is not None and v < minimum:
            raise self.err(k, f"{kind} >= {minimum}", v)
        if maximum is not None and v > maximum:
            raise self.err(k, f"{kind} <= {maximum} (the documented upper limit)", v)
        return v

    def string(self, k, default=None, *, choices=None):
        v = self.raw(k, default)
        if v is None:
            raise self.err(k, "a string", "nothing (missing)")
        if not isinstance(v, str):
            raise self.err(k, "a string", v)
        if choices is not None and v not in choices:
            raise self.err(k, "one of " + ", ".join(f'"{c}"' for c in choices), v)
        return v

    def numbers(self, k, n, default=None, *, nonneg=False, positive=False, allow_scalar=False):
        v = self.raw(k, default)
        if allow_scalar and isinstance(v, (int, float)) and not isinstance(v, bool):
            v = [v] * n
        what = f"a list of {n} numbers" + (" (or one number)" if allow_scalar else "")
        if (
            not isinstance(v, (list, tuple))
            or len(v) != n
            or any(isinstance(a, bool) or not isinstance(a, (int, float)) or not math.isfinite(a) for a in v)
        ):
            raise self.err(k, what, v)
        if nonneg and any(a < 0 for a in v):
            raise self.err(k, what.replace("numbers", "numbers >= 0"), v)
        if positive and any(a <= 0 for a in v):
            raise self.err(k, what.replace("numbers", "numbers > 0"), v)
        return tuple(float(a) for a in v)

    def table(self, k) -> "Table":
        v = self.raw(k, {})
        if not isinstance(v, dict):
            raise self.err(k, "a table", v)
        return Table(self.file, v, f"{self.prefix}{k}.")

    def expr(self, k, t, *, required=True):
        if k not in self.data:
            if required:
                raise self.err(k, "an expression of t (string) or a number", "nothing (missing)")
            return None
        v = self.raw(k)
        try:
            return parse_expression(v, t)
        except ExpressionError as exc:
            raise self.err(k, "a valid expression of t", f"{v!r} ({exc})") from None

    def finish(self):
        extra = sorted(set(self.data) - self.used)
        if extra:
            near = difflib.get_close_matches(extra[0], sorted(self.used), n=1, cutoff=0.6)
            hint = f"; did you mean {self.key(near[0])}?" if near else ""
            raise self.err(extra[0], f"no such key (unknown{hint})", self.data[extra[0]])


# ---- reading a TOML file's text: size, depth and integer limits ------------------------------------
MAX_TOML_DEPTH = 32  # nested tables / arrays (a problem file needs 4)
MAX_TOML_INT = 2**63 - 1  # integers outside +-(2^63 - 1) are refused (TOML's own range)


def parse_toml(text: str, file: str) -> dict:
    """``tomllib.loads(text)`` with one-line `ProblemError`s instead of tracebacks: a syntax error,
    nesting deeper than `MAX_TOML_DEPTH` (inline tables, arrays or dotted keys) and integers outside
    the 64-bit range TOML defines (which would overflow on conversion to float)."""
    import tomllib

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(file, "(syntax)", "valid TOML", str(exc)) from None
    except RecursionError:
        raise ProblemError(
            file,
            "(syntax)",
            f"TOML nested at most {MAX_TOML_DEPTH} levels deep",
            "deeper nesting than the parser can follow",
        ) from None
    stack = [(data, "", 1)]
    while stack:  # iterative: a deep document must not overflow this check either
        node, path, depth = stack.pop()
        if depth > MAX_TOML_DEPTH:
            raise ProblemError(
                file,
                path or "(document)",
                f"TOML nested at most {MAX_TOML_DEPTH} levels deep",
                f"more than {MAX_TOML_DEPTH} levels",
            )
        items = node.items() if isinstance(node, dict) else enumerate(node)
        for k, v in items:
            sub = (
                f"{path}.{k}"
                if isinstance(node, dict) and path
                else (str(k) if isinstance(node, dict) else f"{path}[{k}]")
            )
            if isinstance(v, (dict, list)):
                stack.append((v, sub, depth + 1))
            elif isinstance(v, int) and not isinstance(v, bool) and abs(v) > MAX_TOML_INT:
                raise ProblemError(
                    file,
                    sub,
                    "an integer within +-(2^63 - 1) (TOML's range)",
                    f"an integer of {len(str(abs(v)))} digits",
                )
    return data


def read_text_file(path, max_bytes: int, what: str) -> tuple[bytes, str]:
    """(bytes, UTF-8 text) of a user's file of at most ``max_bytes``; ``what`` names it in errors ("a problem
    file", "a CSV log"). A read, size or encoding problem is one `ProblemError` naming the file."""
    from pathlib import Path

    p = Path(path)
    name = str(p)
    try:
        size = p.stat().st_size
        if size > max_bytes:
            raise ProblemError(name, "(file)", f"{what} of at most {max_bytes} bytes", f"{size} bytes")
        raw = p.read_bytes()
    except OSError as exc:
        raise ProblemError(name, "(file)", f"a readable {what.split(' ', 1)[1]}", exc.strerror or str(exc)) from None
    try:
        return raw, raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProblemError(
            name, "(encoding)", "UTF-8 text", f"byte 0x{raw[exc.start]:02x} at offset {exc.start}, which is not UTF-8"
        ) from None
