"""Every code block of the README and docs/ runs as written, or says why not (issue 30 point 11).

Per fenced block, by its language tag and the HTML comment on the line before it (invisible when rendered):

- ``<!-- excerpt: REASON -->``: not run (a usage synopsis, placeholders, a command too slow for the tests,
  one needing a network or a cluster); the reason must be given;
- ```` ```text ````: not code (a diagram, formulas, a file layout);
- ```` ```python ````: executed in a fresh working directory where ``reports/`` is the checkout's;
- ```` ```toml ````: parsed; with ``<!-- check: problem -->`` loaded as a problem file, with ``<!-- check:
  problem-fragment -->`` its tables put into the shipped lemniscate problem and that loaded, with
  ``<!-- check: suite -->`` loaded as a suite file;
- a shell block (no tag, ``sh``, ``bash``): every line (``\\`` continuations joined, ``# comments`` cut) is an
  ``mpcbench`` command, run with the CLI's ``main`` in that working directory, and must exit 0.
"""

from __future__ import annotations

import os
import re
import shlex
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
_MARK = re.compile(r"<!--\s*(excerpt|check):\s*(.*?)\s*-->")


def blocks():
    """(page, line, tag, marker kind, marker text, body) of every fenced block."""
    out = []
    for page in PAGES:
        lines = page.read_text(encoding="utf-8").splitlines()
        i = 0
        while i < len(lines):
            if not lines[i].startswith("```"):
                i += 1
                continue
            j = i + 1
            while not lines[j].startswith("```"):
                j += 1
            prev = next((ln for ln in reversed(lines[:i]) if ln.strip()), "")
            m = _MARK.fullmatch(prev.strip())
            out.append(
                (
                    page.relative_to(ROOT).as_posix(),
                    i + 1,
                    lines[i][3:].strip(),
                    m.group(1) if m else None,
                    m.group(2) if m else "",
                    "\n".join(lines[i + 1 : j]) + "\n",
                )
            )
            i = j + 1
    return out


BLOCKS = blocks()


def _commands(body: str) -> list[str]:
    joined = re.sub(r"\\\n\s*", " ", body)
    out = []
    for ln in joined.splitlines():
        cmd = ln.split(" # ")[0].split("  #")[0].strip()
        if cmd and not cmd.startswith("#"):
            out.append(cmd)
    return out


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    (tmp_path / "reports").symlink_to(ROOT / "reports")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_every_block_is_run_or_marked():
    """A block that is neither runnable nor marked fails here, with its page and line."""
    bad = []
    for page, line, tag, kind, why, body in BLOCKS:
        if kind == "excerpt":
            if not why:
                bad.append(f"{page}:{line}: an excerpt marker without a reason")
            continue
        if tag in ("text", "python", "toml"):
            continue
        if tag in ("", "sh", "bash"):
            cmds = _commands(body)
            if not cmds or any(not c.startswith("mpcbench ") for c in cmds):
                bad.append(f"{page}:{line}: a shell block with lines that are not mpcbench commands: mark it")
            continue
        bad.append(f"{page}:{line}: a ```{tag} block: tag it text or mark it <!-- excerpt: why -->")
    assert not bad, "\n".join(bad)
    assert sum(1 for b in BLOCKS if b[3] != "excerpt" and b[2] != "text") >= 10  # most code still runs


def _ids(kinds):
    return [pytest.param(b, id=f"{b[0]}:{b[1]}") for b in BLOCKS if b[3] != "excerpt" and b[2] in kinds]


@pytest.mark.parametrize("block", _ids(("toml",)))
def test_toml_blocks_load(block, tmp_path):
    page, line, tag, kind, why, body = block
    data = tomllib.loads(body)  # at least valid TOML
    if kind != "check":
        return
    if why == "problem":
        from mpcbench.spec.problem import parse_problem

        parse_problem(data, f"{page}:{line}", base_dir=ROOT / "problems")
    elif why == "problem-fragment":
        from mpcbench.spec.problem import parse_problem

        base = tomllib.loads((ROOT / "problems" / "lemniscate.toml").read_text(encoding="utf-8"))
        pb = parse_problem({**base, **data}, f"{page}:{line}", base_dir=ROOT / "problems")
        assert pb.plant_scale or "plant" not in data
    elif why == "suite":
        from mpcbench.harness.plan.suites import load_suite

        f = tmp_path / f"{data['id']}.toml"
        f.write_text(body, encoding="utf-8")
        load_suite(str(f))
    else:
        raise AssertionError(f"{page}:{line}: unknown check {why!r}")


@pytest.mark.parametrize("block", _ids(("python",)))
def test_python_blocks_run(block, workdir, capsys):
    page, line, tag, kind, why, body = block
    exec(compile(body, f"{page}:{line}", "exec"), {"__name__": "__docs__"})


@pytest.mark.parametrize("block", _ids(("", "sh", "bash")))
def test_command_blocks_run(block, workdir, capsys):
    from mpcbench.cli.main import main

    page, line, tag, kind, why, body = block
    for cmd in _commands(body):
        argv = shlex.split(cmd)
        assert argv[0] == "mpcbench"
        rc = main(argv[1:])
        assert rc == 0, f"{page}:{line}: {cmd}: exit {rc}\n{capsys.readouterr().err}"
    assert os.path.islink(workdir / "reports")  # nothing replaced the checkout's reports
