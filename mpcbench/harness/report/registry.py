"""Report sections contributed from outside the harness (studies use the harness, never the reverse).

A study calls ``register(after, section)`` at import time; `render.build` emits the contributed
sections right after the built-in section named ``after`` (the names listed in `render.build`), in
registration order. ``mpcbench.studies`` registers its sections when imported; the command line
imports it before it renders a report.
"""

from __future__ import annotations

from typing import Callable

_CONTRIBUTED: list[tuple[str, Callable]] = []


def register(after: str, section: Callable) -> None:
    """Add ``section(ctx) -> list[str]`` after the built-in section ``after`` (registering twice is a no-op)."""
    if not any(fn is section for _, fn in _CONTRIBUTED):
        _CONTRIBUTED.append((after, section))


def contributed(after: str) -> list[Callable]:
    """The sections registered after the built-in section ``after``."""
    return [fn for name, fn in _CONTRIBUTED if name == after]
