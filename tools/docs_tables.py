"""The numbers the docs state about suites, the timing suite and the command line, generated from the code,
and the result sentences generated from the committed stores (`tools/claims.py`).

Each generated block sits in a Markdown file between ``<!-- generated:NAME -->`` and
``<!-- /generated:NAME -->``; this script rewrites the blocks' contents and nothing else::

    python tools/docs_tables.py            # rewrite the blocks in README.md and docs/*.md
    python tools/docs_tables.py --check    # exit 1 and name the stale blocks (tests/project/test_docs.py runs this)

Sources: the shipped suite files expanded by `mpcbench.harness.plan.expand.expand` (run cells and
cross-checks; ``solvers = "all"`` is every preset file, whatever is installed here), the shipped
preset files and ``SUPPORT_SIZES`` of ``benchmarks/test_step_timing.py`` (timing-suite cases), and
the argparse parser of `mpcbench.cli.main` (which command takes which directory flag), the metric
registry `mpcbench.control.metric_registry.METRICS` (the metric table of docs/selection.md).
"""

from __future__ import annotations

import argparse
import functools
import ast
import re
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_SUITES = ("quick", "speed", "paper", "paper-tables")
# file -> the blocks it holds
FILES: dict[str, tuple] = {
    "README.md": ("quick-count",),
    "docs/suites.md": ("suites",),
    "docs/timing-method.md": ("timing-cases",),
    "docs/cli.md": ("dir-flags",),
    "docs/selection.md": ("metrics",),
}


def _suites() -> dict:
    from mpcbench.harness.plan import expand
    from mpcbench.harness.plan.suites import load_suite

    out = {}
    for name in SHIPPED_SUITES:
        suite = load_suite(str(ROOT / "suites" / f"{name}.toml"))
        cells, _, checks = expand.expand(suite, versions={})
        out[name] = (suite, cells, checks)
    return out


def _m(suite) -> str:
    return ", ".join(map(str, suite.support_sizes)) if suite.support_sizes else "each problem's own"


def suites_table() -> str:
    """One row per shipped suite: its axes and how many run cells and cross-checks it expands to."""
    lines = [
        "| suite | problems | controllers | presets | M | repeats | timed | runs | cross-checks |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, (suite, cells, checks) in _suites().items():
        all_presets = tomllib.loads(suite.text).get("solvers") in ("all", ["all"])
        presets = (
            f"all {len(suite.solvers)} preset files"
            if all_presets
            else f"{len(suite.solvers)}: " + ", ".join(f"`{s}`" for s in suite.solvers)
        )
        lines.append(
            f"| `{name}` | {len(suite.problems)}: "
            + ", ".join(f"`{p}`" for p in suite.problems)
            + f" | {len(suite.controllers)}: "
            + ", ".join(f"`{c}`" for c in suite.controllers)
            + f" | {presets} | {_m(suite)} | {suite.repeats} | {'yes' if suite.timing else 'no'}"
            + f" | {len(cells)} | {len(checks)} |"
        )
    return "\n".join(lines)


def quick_count() -> str:
    suite, cells, checks = _suites()["quick"]
    roles = {r: sum(1 for c in cells if c.role == r) for r in ("accuracy", "timing", "both")}
    return (
        f"The `quick` suite is {len(cells)} runs and {len(checks)} cross-checks "
        f"({len(suite.problems)} problems, {len(suite.controllers)} controllers, {len(suite.solvers)} presets, "
        f"M = {_m(suite)}; {len(suite.gp_seeds or [0])} GP seeds, {len(suite.noise_seeds or [0])} noise seeds under "
        f"`sensor-noise`, {suite.repeats} timed repeats: {roles['accuracy'] + roles['both']} accuracy runs, one per "
        f"configuration, condition and seed pair, {roles['both']} of them timed, plus {roles['timing']} more timed "
        "repeats; [docs/suites.md](docs/suites.md) lists every suite)."
    )


def _support_sizes() -> tuple:
    tree = ast.parse((ROOT / "benchmarks" / "test_step_timing.py").read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "SUPPORT_SIZES" for t in node.targets):
            return tuple(ast.literal_eval(node.value))
    raise RuntimeError("benchmarks/test_step_timing.py: SUPPORT_SIZES not found")


def timing_cases() -> str:
    from mpcbench.backends.presets import load_preset

    presets = [load_preset(p) for p in sorted((ROOT / "solvers").glob("*.toml"))]
    peer = [p.name for p in presets if p.backend == "acados"]
    sizes = _support_sizes()
    n, k = len(presets), len(presets) - len(peer)
    return (
        f"{n} shipped presets x {len(sizes)} sizes (M in {{{', '.join(map(str, sizes))}}}) = {n * len(sizes)} "
        f"cases; without the acados peer ({', '.join(f'`{p}`' for p in peer)} skipped) "
        f"{k * len(sizes)} run."
    )


def dir_flags() -> str:
    from mpcbench.cli.main import _parser

    sub = next(a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction))
    flags = ("--problems-dir", "--solvers-dir", "--suites-dir", "--conditions-dir")
    lines = ["| command | " + " | ".join(f"`{f}`" for f in flags) + " |", "|---|" + "---|" * len(flags)]
    for cmd, p in sub.choices.items():
        opts = {o for a in p._actions for o in a.option_strings}
        lines.append(f"| `{cmd}` | " + " | ".join("yes" if f in opts else "-" for f in flags) + " |")
    return "\n".join(lines)


def metric_table() -> str:
    """The metric registry (`mpcbench.control.metric_registry.METRICS`) as the table of docs/selection.md."""
    from mpcbench.control.metric_registry import METRICS

    yes = {True: "yes", False: "no"}
    lines = ["| metric | column | unit | score | require | role |", "|---|---|---|---|---|---|"]
    for m in METRICS:
        col = m.column if m.per is None else f"{m.column} / {m.per}"
        lines.append(f"| `{m.name}` | {col} | {m.unit} | {yes[m.score]} | {yes[m.require]} | {m.role} |")
    return "\n".join(lines)


BLOCKS = {
    "metrics": metric_table,
    "suites": suites_table,
    "quick-count": quick_count,
    "timing-cases": timing_cases,
    "dir-flags": dir_flags,
}


def _claims():
    """`tools/claims.py`: the result sentences generated from the committed stores under reports/."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("claims", Path(__file__).resolve().with_name("claims.py"))
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


_c = _claims()
BLOCKS.update(_c.BLOCKS)
for _rel, _names in _c.FILES.items():
    FILES[_rel] = tuple(FILES.get(_rel, ())) + tuple(_names)


def render(text: str, names, rendered: dict) -> str:
    """``text`` with the content of each named block replaced by its generated text."""
    for name in names:
        # the closing marker keeps its indentation (a block inside a Markdown list item is indented)
        pattern = re.compile(rf"(<!-- generated:{name} -->\n)(.*?)([ \t]*<!-- /generated:{name} -->)", re.S)
        if not pattern.search(text):
            raise RuntimeError(
                f"block {name!r} not found (expected <!-- generated:{name} --> ... <!-- /generated:{name} -->)"
            )
        text = pattern.sub(lambda m: m.group(1) + rendered[name] + "\n" + m.group(3), text)
    return text


@functools.lru_cache(maxsize=1)
def rendered_blocks() -> dict[str, str]:
    """Every block's generated text (computed once per process: the suites expand, the stores are read)."""
    return {name: fn() for name, fn in BLOCKS.items()}


def stale(root: Path = ROOT) -> dict[str, str]:
    """``{file: rendered text}`` for every file whose generated blocks differ from the code's numbers."""
    rendered = rendered_blocks()
    out = {}
    for rel, names in FILES.items():
        text = (root / rel).read_text(encoding="utf-8")
        new = render(text, names, rendered)
        if new != text:
            out[rel] = new
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="name stale blocks and exit 1; write nothing")
    args = ap.parse_args(argv)
    changed = stale()
    if args.check:
        for rel in changed:
            print(f"{rel}: generated block(s) out of date; run python tools/docs_tables.py", file=sys.stderr)
        return 1 if changed else 0
    for rel, text in changed.items():
        (ROOT / rel).write_text(text, encoding="utf-8")
        print(f"wrote {rel}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
