"""The docs state what the code does: generated numbers are current, links resolve, --help says a default once."""

from __future__ import annotations

import argparse
import functools
import importlib.util
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# pages other branches of this round add (linked from the README's "Where to read on" already);
# remove a name here once its page is in the tree
PENDING: set = set()  # docs pages linked before they are written (none)


@functools.lru_cache(maxsize=1)
def _tables():  # loaded once: its rendered blocks are cached, and the two tests below share them
    spec = importlib.util.spec_from_file_location("docs_tables", ROOT / "tools" / "docs_tables.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_generated_numbers_in_the_docs_are_current():
    """Suite run counts, timing-suite cases and directory flags: what tools/docs_tables.py generates."""
    tables = _tables()
    assert tables.stale() == {}, "run: python tools/docs_tables.py"
    suites = (ROOT / "docs" / "suites.md").read_text()
    assert "| `quick` |" in suites and "| `paper` |" in suites  # the table is filled, not an empty block
    # an independent count for one row: quick (roles = "split"), per problem and condition: configurations =
    # pid + nominal per preset + both GP-MPCs per preset (one M), less the excluded ones (rti-proxqp runs the
    # online GP-MPC only); each timed R times at the first seed pair, every other seed pair once (ideal: one
    # noise seed; no GP: the first GP seed only)
    from mpcbench.harness.plan.suites import load_suite

    quick = load_suite(str(ROOT / "suites" / "quick.toml"))
    n_p, n_s, R = len(quick.problems), len(quick.solvers), quick.repeats
    G, N = len(quick.gp_seeds), len(quick.noise_seeds)
    assert list(quick.conditions) == ["ideal", "sensor-noise"] and quick.support_sizes == [20]
    assert quick.exclude == [{"controller": ["nominal-mpc", "offline-gp-mpc"], "solver": "rti-proxqp"}]
    assert "rti-proxqp" in quick.solvers
    plain, gp = 1 + n_s - 1, 2 * n_s - 1  # nominal-mpc and offline-gp-mpc lose rti-proxqp
    runs = 0
    for noise in (1, N):  # ideal, sensor-noise
        runs += (plain + gp) * R + plain * (noise - 1) + gp * (G * noise - 1)
    runs *= n_p
    readme = (ROOT / "README.md").read_text()
    assert f"The `quick` suite is {runs} runs" in readme


def test_stale_blocks_are_detected(tmp_path):
    tables = _tables()
    for rel in tables.FILES:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text((ROOT / rel).read_text())
    page = tmp_path / "docs" / "suites.md"
    page.write_text(page.read_text().replace("| `quick` |", "| `quick` (edited) |"))
    assert list(tables.stale(tmp_path)) == ["docs/suites.md"]


def test_every_relative_link_resolves():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    broken = []
    for page in pages:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if re.match(r"[a-z]+://", target):
                continue
            path = (page.parent / target).resolve()
            rel = path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else str(path)
            if not path.exists() and rel not in PENDING:
                broken.append(f"{page.relative_to(ROOT)} -> {target}")
    assert not broken, broken


def test_readme_is_the_first_time_users_page():
    text = (ROOT / "README.md").read_text()
    assert 150 <= len(text.splitlines()) <= 250
    assert "pip install '.[all]' && python -m pytest -q" in text  # .ci/run greps for it
    for page in (
        "cli",
        "problems",
        "presets",
        "suites",
        "timing-method",
        "deployment",
        "acados",
        "distributed",
        "architecture",
    ):
        assert f"](docs/{page}.md)" in text, page


def test_help_states_each_default_once():
    """Every option's help names its default at most once (argparse's or the help text's own)."""
    from mpcbench.cli.main import _parser

    sub = next(a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction))
    doubled = []
    for cmd, parser in sub.choices.items():
        formatter = parser._get_formatter()
        for action in parser._actions:
            if action.help and formatter._expand_help(action).count("(default") > 1:
                doubled.append(f"{cmd} {action.dest}")
    assert not doubled, doubled
    report = " ".join(sub.choices["report"].format_help().split())
    assert report.count("(default") == 1, report
