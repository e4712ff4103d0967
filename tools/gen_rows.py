"""Write the field blocks of `mpcbench/harness/store/rows.py` from the schema's column tables.

`RunRow` and `CrosscheckRow` have one field per column of `schema.RUN_COLUMNS` / `schema.CROSSCHECK_COLUMNS`
(same order, the column's type or None), `RunKey` and `CrosscheckKey` one per name of `schema.KEY` /
`schema.CROSSCHECK_KEY`; each field carries the column's comment from `schema.py`. The blocks sit between
``# <generated: NAME>`` and ``# </generated: NAME>`` lines; everything else in rows.py is hand-written.

    python tools/gen_rows.py          # rewrite the blocks (says whether the file changed)
    python tools/gen_rows.py --check  # exit 1 when a block is stale (what tests/harness/test_store.py checks)

A column added to the schema is one line in `schema.py` and this command, never a hand-edited field.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROWS = ROOT / "mpcbench" / "harness" / "store" / "rows.py"
SCHEMA = ROOT / "mpcbench" / "harness" / "store" / "schema.py"
INDENT = "    "
LINE = 120  # pyproject.toml [tool.ruff] line-length


def _schema():
    sys.path.insert(0, str(ROOT))
    from mpcbench.harness.store import schema

    return schema


def _comments(table: str) -> dict[str, str]:
    """column -> its inline comment in `schema.py`'s ``TABLE: dict[str, str] = {...}`` (first occurrence)."""
    text = SCHEMA.read_text(encoding="utf-8")
    start = text.index(f"\n{table}: dict[str, str] = {{")
    body = text[start : text.index("\n}", start)]
    out: dict[str, str] = {}
    for m in re.finditer(r'^[ \t]*"(\w+)":[ \t]*"\w+",[ \t]*#[ \t]*(.*)$', body, flags=re.M):
        out.setdefault(m.group(1), m.group(2).strip())
    return out


def _block(names, types: dict[str, str], comments: dict[str, str], default: bool) -> str:
    lines = []
    for n in names:
        line = f"{INDENT}{n}: {types[n]} | None" + (" = None" if default else "")
        note = comments.get(n)
        if note and len(line) + len(note) + 4 > LINE:
            lines.append(f"{INDENT}# {note}")  # a long comment goes on its own line, above the field
        elif note:
            line += f"  # {note}"
        lines.append(line)
    return "\n".join(lines)


def blocks() -> dict[str, str]:
    """block name -> its generated text (the lines between the markers)."""
    s = _schema()
    run_c, cc_c = _comments("RUN_COLUMNS"), _comments("CROSSCHECK_COLUMNS")
    return {
        "RunKey": _block(s.KEY, s.RUN_COLUMNS, run_c, default=False),
        "CrosscheckKey": _block(s.CROSSCHECK_KEY, s.CROSSCHECK_COLUMNS, cc_c, default=False),
        "RunRow": _block(s.RUN_COLUMNS, s.RUN_COLUMNS, run_c, default=True),
        "CrosscheckRow": _block(s.CROSSCHECK_COLUMNS, s.CROSSCHECK_COLUMNS, cc_c, default=True),
    }


def render(text: str) -> str:
    """rows.py's text with every generated block rewritten; a missing marker is a `ValueError`."""
    for name, body in blocks().items():
        pat = re.compile(
            rf"(^{INDENT}# <generated: {name}>[^\n]*\n)(.*?)(^{INDENT}# </generated: {name}>$)", re.S | re.M
        )
        if not pat.search(text):
            raise ValueError(f"{ROWS}: no '# <generated: {name}>' ... '# </generated: {name}>' block")
        text = pat.sub(lambda m, b=body: m.group(1) + b + "\n" + m.group(3), text)
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 when rows.py's generated blocks are stale")
    a = ap.parse_args(argv)
    old = ROWS.read_text(encoding="utf-8")
    new = render(old)
    rel = ROWS.relative_to(ROOT)
    if a.check:
        if new != old:
            print(f"{rel}: generated blocks stale; run: python tools/gen_rows.py", file=sys.stderr)
            return 1
        print(f"{rel}: generated blocks current")
        return 0
    if new != old:
        tmp = ROWS.with_suffix(".py.tmp")
        tmp.write_text(new, encoding="utf-8")
        tmp.replace(ROWS)
        print(f"wrote {rel}")
    else:
        print(f"{rel}: unchanged")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
