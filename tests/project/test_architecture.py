"""The tree's layering and hygiene: no module imports from a later layer and no import circle
(tools/import_graph.py), no test hook in the package, no tracker reference in its comments."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _graph_tool():
    spec = importlib.util.spec_from_file_location("import_graph", ROOT / "tools" / "import_graph.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_no_module_imports_from_a_later_stage():
    tool = _graph_tool()
    g = tool.graph()
    assert len(g) > 90  # every module of the package was read
    assert tool.violations(g) == []
    # the check can fail: an import from the report stage into the store would be one
    g["mpcbench.harness.store.schema"] = g["mpcbench.harness.store.schema"] | {"mpcbench.harness.report.render"}
    assert tool.violations(g) == [("mpcbench.harness.store.schema", "mpcbench.harness.report.render")]


def test_import_graph_script_exits_zero_and_lists_the_stages():
    r = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "import_graph.py")], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "harness.report  -> harness.select" in r.stdout and " 0 violation(s)" in r.stdout
    assert " 0 circle(s)" in r.stdout


def test_no_import_circle_between_modules():
    tool = _graph_tool()
    g = tool.graph()
    assert [c for c in tool.cycles(g) if tuple(c) not in tool.CIRCLES_ALLOWED] == []
    # the check can fail: a lazy import of the schema's validator back into the schema closes a circle
    g["mpcbench.harness.store.schema"] = g["mpcbench.harness.store.schema"] | {"mpcbench.harness.store.check"}
    assert any({"mpcbench.harness.store.check", "mpcbench.harness.store.schema"} <= set(c) for c in tool.cycles(g))
    # and a circle through three modules of different layers is found as one
    h = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert tool.cycles(h) == [["a", "b", "c"]]


def test_every_exemption_is_still_needed():
    """An allowlisted edge that is gone, or an allowed circle that is untangled, is a stale entry."""
    tool = _graph_tool()
    g = tool.graph()
    edges = {(m, d) for m, deps in g.items() for d in deps}
    assert sorted(tool.ALLOWED - edges) == []
    assert all(tool.layer_of(d) > tool.layer_of(m) for m, d in tool.ALLOWED)  # each one really goes up
    found = {tuple(c) for c in tool.cycles(g)}
    assert sorted(set(tool.CIRCLES_ALLOWED) - found) == []
    assert tool.ALLOWED == set() and tool.CIRCLES_ALLOWED == {}  # issue 27: an empty allowlist, no circle


def test_lazy_imports_count_as_dependencies(tmp_path):
    tool = _graph_tool()
    src = tmp_path / "m.py"
    src.write_text(
        "def f():\n    from mpcbench.harness.report import render\n    import mpcbench.studies.speed_targets\n"
    )
    deps = tool.imports_of(src, "mpcbench.harness.store.m", {"mpcbench.harness.report.render"})
    assert deps == {"mpcbench.harness.report.render", "mpcbench.studies.speed_targets"}


def test_no_test_hook_or_tracker_reference_in_the_package():
    hooks, refs = [], []
    for path in sorted((ROOT / "mpcbench").rglob("*.py")):
        text = path.read_text()
        rel = path.relative_to(ROOT)
        if "MPCBENCH_TEST" in text:
            hooks.append(str(rel))
        for n, line in enumerate(text.splitlines(), 1):
            if re.search(r"\b[Ii]ssue \d+|\bissue's\b", line):
                refs.append(f"{rel}:{n}: {line.strip()}")
    assert hooks == [], hooks
    assert refs == [], refs
