"""Tables for the terminal (aligned plain text) and for reports (Markdown): one renderer each.

Cells: ``None`` -> "-", floats with ``float_spec`` (default 4 significant digits), anything
else ``str``. A Markdown cell's "|" is escaped so a value can never break the table.
"""

from __future__ import annotations


def cell(value, float_spec: str = ".4g") -> str:
    """One cell's text."""
    if value is None:
        return "-"
    if isinstance(value, float):
        return format(value, float_spec)
    return str(value)


def text_table(header: list[str], rows: list[list], float_spec: str = ".4g") -> str:
    """Columns padded to their widest cell, a dashed rule under the header."""
    cells = [list(header)] + [[cell(c, float_spec) for c in r] for r in rows]
    width = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["  ".join(c.ljust(width[i]) for i, c in enumerate(r)).rstrip() for r in cells]
    lines.insert(1, "  ".join("-" * w for w in width))
    return "\n".join(lines)


def markdown_table(header: list[str], rows: list[list], title: str | None = None, float_spec: str = ".4g") -> str:
    """A GitHub Markdown table; ``title`` (one line, bold) above it anchors diffs."""

    def line(values):
        return "| " + " | ".join(cell(v, float_spec).replace("|", "\\|") for v in values) + " |"

    lines = [f"**{title}**", ""] if title else []
    lines += [line(header), "|---" * len(header) + "|"] + [line(r) for r in rows]
    return "\n".join(lines)


def counts_text(counts: dict) -> str:
    """``{"optimal": 195, "max_iter": 3}`` -> ``optimal 195, max_iter 3`` (never a raw dict)."""
    return ", ".join(f"{k} {v}" for k, v in counts.items())
