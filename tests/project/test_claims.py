"""The README's and the docs' result sentences are generated from committed stores (`tools/claims.py`), and
reports/latest is what the README's main command writes, with the pytest-benchmark suite's timing.json."""

import csv
import importlib.util
import json
import shutil
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LATEST = ROOT / "reports" / "latest"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def tables():
    return _load("docs_tables")


def _block(text: str, name: str) -> str:
    a = text.index(f"<!-- generated:{name} -->\n") + len(f"<!-- generated:{name} -->\n")
    return text[a : text.index(f"<!-- /generated:{name} -->", a)].strip()


def test_every_claim_block_is_in_its_file_and_current(tables):
    claims = tables._c
    for rel, names in claims.FILES.items():
        text = (ROOT / rel).read_text()
        for n in names:
            assert _block(text, n) == claims.BLOCKS[n]().strip(), f"{rel}: {n}: run python tools/docs_tables.py"


def test_a_sentence_disagreeing_with_its_store_is_found(tables, tmp_path, monkeypatch):
    """Change one number in a copy of a committed store: the generated sentence changes, and the check
    (`docs_tables.stale`, what tests/project/test_docs.py runs) names README.md."""
    claims = tables._c
    st = tmp_path / "realtime"
    shutil.copytree(ROOT / "reports" / "realtime", st)
    path = st / "runs.csv"
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
        header = list(rows[0])
    for r in rows:  # online GP-MPC / rti-proxqp under the emulated latency: 10x worse tracking
        if r["controller"] == "online-gp-mpc" and r["solver"] == "rti-proxqp" and r["rt_policy"]:
            r["pos_rmse"] = repr(10 * float(r["pos_rmse"]))
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, header, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    before = claims.headline_realtime()
    monkeypatch.setattr(claims, "REALTIME", st)
    after = claims.headline_realtime()
    assert after != before and "`online-gp-mpc` / `rti-proxqp`" in after
    assert "README.md" in tables.stale()


def test_crosscheck_sentence_against_the_committed_verdict_table():
    """An independent count: the verdict table of reports/crosscheck/README.md (written by its own generator)."""
    text = (ROOT / "reports" / "crosscheck" / "README.md").read_text()
    table = [ln for ln in text.split("**Verdict per case and preset**", 1)[1].splitlines() if ln.startswith("| ")]
    cells = [c.strip() for ln in table[1:] for c in ln.strip("|").split("|")[2:]]  # case and overall columns out
    n_pass, n_fail = cells.count("pass"), cells.count("fail")
    sentence = _block((ROOT / "README.md").read_text(), "headline-crosscheck")
    assert sentence.startswith(f"{n_pass} of {n_pass + n_fail} cross-check verdicts pass")


def test_the_readme_pick_is_the_committed_deployment():
    """reports/latest/deployment.toml is the main command's pick (the default deadline), as the README says."""
    dep = tomllib.loads((LATEST / "deployment.toml").read_text())
    m = "-" if dep.get("support_size") is None else dep["support_size"]
    first = _block((ROOT / "README.md").read_text(), "headline-pick").split(";")[0]
    assert f"chooses `{dep['controller']}` / `{dep['solver'] or '-'}` / M = {m}" in first


def test_reports_latest_is_the_main_commands_output_with_timing_json():
    """`sh tools/regenerate_latest.sh` writes it: the shipped quick suite as run, report and deployment from
    that store, and timing.json from `python -m pytest benchmarks --benchmark-json` on the same machine."""
    assert (LATEST / "inputs" / "suite.toml").read_text() == (ROOT / "suites" / "quick.toml").read_text()
    bench = json.loads((LATEST / "inputs" / "bench.json").read_text())
    assert bench["command"][:3] == ["bench", "--suite", "quick"] and "--deadline-ms" not in bench["command"]
    timing = json.loads((LATEST / "timing.json").read_text())
    assert timing["benchmarks"] and all("median" in b["stats"] for b in timing["benchmarks"])
    machine = json.loads((LATEST / "machine.json").read_text())
    brand = timing["machine_info"]["cpu"].get("brand_raw", "")
    assert machine["cpu"] in brand or brand in machine["cpu"], (machine["cpu"], brand)
    report = (LATEST / "report.md").read_text()
    assert "## Per-step solve time: the pytest-benchmark suite" in report
