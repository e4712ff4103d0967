"""Stores know their code: the code fingerprint, `bench` rerunning rows other code measured (or keeping
them with --keep-stale), and `select` / `report` warning when a store mixes fingerprints."""

import csv
import json
import shutil

from mpcbench.cli.main import main
from mpcbench.harness.store import fingerprint as F
from mpcbench.harness.store import schema
from mpcbench.harness.store import check as store_check
from storegen import row, write_store

SUITE = """id = "fp"
problems = ["lemniscate"]
controllers = ["pid"]
noise_seeds = [0, 1]
conditions = ["sensor-noise"]   # noise seeds expand only under a condition with sensor noise
timing = false
[overrides]
duration = [0.5]
"""


def _copy_package(tmp_path):
    dst = tmp_path / "mpcbench"
    shutil.copytree(F.PACKAGE_DIR, dst, ignore=shutil.ignore_patterns("__pycache__"))
    return dst


def test_fingerprint_covers_source_not_docs_or_data(tmp_path):
    pkg = _copy_package(tmp_path)
    fp = F.fingerprint_of(pkg)
    assert fp == F.code_fingerprint() and len(fp) == F.LENGTH
    (pkg / "NOTES.md").write_text("a documentation change\n")
    (pkg / "data" / "problems").mkdir(parents=True, exist_ok=True)
    (pkg / "data" / "problems" / "x.toml").write_text('id = "x"\n')
    (pkg / "data" / "problems" / "__init__.py").write_text("")  # an installed package's data directory
    assert F.fingerprint_of(pkg) == fp
    f = pkg / "harness" / "report" / "verdicts.py"
    f.write_text(f.read_text() + "\n# one more line\n")
    assert F.fingerprint_of(pkg) != fp
    f.rename(pkg / "harness" / "verdicts2.py")  # same bytes, another path
    fp2 = F.fingerprint_of(pkg)
    (pkg / "harness" / "verdicts2.py").rename(f)
    assert F.fingerprint_of(pkg) != fp2


# a v2 store has no condition column (its rows read as "ideal"): two ideal cells, by duration
SUITE_IDEAL = (
    SUITE.replace('conditions = ["sensor-noise"]', "")
    .replace("noise_seeds = [0, 1]", "noise_seeds = [0]")
    .replace("duration = [0.5]", "duration = [0.5, 0.6]")
)


def _bench(tmp_path, capsys, *extra, suite=SUITE):
    d = tmp_path / "suites"
    d.mkdir(exist_ok=True)
    (d / "fp.toml").write_text(suite)
    code = main(["bench", "--suite", "fp", "--suites-dir", str(d), "--out", str(tmp_path / "s"), *extra])
    return code, capsys.readouterr().out


def _set_fingerprint(path, value, where=lambda r: True):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            if where(r):
                r["code_fingerprint"] = value
            w.writerow(r)


def test_bench_reruns_rows_from_other_code_and_keeps_them_with_keep_stale(tmp_path, capsys):
    code, out = _bench(tmp_path, capsys)
    runs = tmp_path / "s" / schema.RUNS_CSV
    rows = store_check.read_table(runs, schema.RUN_COLUMNS)
    assert code == 0 and len(rows) == 2 and {r["code_fingerprint"] for r in rows} == {F.code_fingerprint()}
    js = json.loads((tmp_path / "s" / rows[0]["run_file"]).read_text())
    assert js["code"]["fingerprint"] == F.code_fingerprint() and "git_commit" in js["code"]
    m = json.loads((tmp_path / "s" / schema.MACHINE_JSON).read_text())
    assert m["code"]["fingerprint"] == F.code_fingerprint() and m["code"]["covers"] == F.COVERS

    code, out = _bench(tmp_path, capsys)  # same code: nothing to do
    assert "2 already recorded" in out and "other code" not in out

    _set_fingerprint(runs, "0123456789abcdef", lambda r: r["noise_seed"] == "1")
    code, out = _bench(tmp_path, capsys, "--keep-stale")
    assert code == 0
    assert (
        "1 recorded row(s) measured by other code (fingerprint 0123456789abcdef (1); running code "
        f"{F.code_fingerprint()}): kept (--keep-stale)"
    ) in out
    assert "(1 of them by other code, kept: --keep-stale)" in out
    assert len(store_check.read_table(runs, schema.RUN_COLUMNS)) == 2

    code, out = _bench(tmp_path, capsys)
    assert code == 0 and "1 recorded row(s) measured by other code" in out and "rerunning them" in out
    assert "1 rerun (recorded by other code)" in out
    latest = schema.latest(store_check.read_table(runs, schema.RUN_COLUMNS))
    assert {r["code_fingerprint"] for r in latest} == {F.code_fingerprint()}


def test_rows_without_a_fingerprint_are_unknown_and_rerun(tmp_path, capsys):
    code, _ = _bench(tmp_path, capsys, suite=SUITE_IDEAL)
    runs = tmp_path / "s" / schema.RUNS_CSV
    # a store written before the column existed: drop it from the header and every row
    with open(runs, newline="") as fh:
        rows = list(csv.reader(fh))
    i = rows[0].index("code_fingerprint")
    with open(runs, "w", newline="") as fh:
        csv.writer(fh).writerows([r[:i] for r in rows])  # a v2 store: every column from the fingerprint on is absent
    assert all(r.get("code_fingerprint") is None for r in store_check.read_table(runs, schema.RUN_COLUMNS))
    code, out = _bench(tmp_path, capsys, "--dry-run", suite=SUITE_IDEAL)
    assert code == 0 and "(recorded by other code: would rerun)" in out and "fingerprint unknown (2)" in out
    code, out = _bench(tmp_path, capsys, suite=SUITE_IDEAL)
    assert code == 0 and "2 rerun (recorded by other code)" in out
    assert "code_fingerprint" in runs.read_text().splitlines()[0].split(",")  # migrated to v3 (said on stderr)


def test_select_and_report_warn_on_mixed_fingerprints(tmp_path, capsys):
    rows = [
        row(solver="ipopt", code_fingerprint="aaaa"),
        row(solver="sqp-osqp", code_fingerprint="bbbb"),
        row(solver="rti-osqp", code_fingerprint="bbbb"),
    ]
    st = write_store(tmp_path / "s", rows)
    assert main(["select", str(st)]) == 0
    cap = capsys.readouterr()
    assert (
        "warning:" in cap.err and "mixes rows measured by 2 code fingerprints: bbbb (2 rows), aaaa (1 rows)" in cap.err
    )
    assert "note: the store mixes rows measured by 2 code fingerprints" in cap.out
    assert main(["report", str(st)]) == 0
    cap = capsys.readouterr()
    assert "mixes rows measured by 2 code fingerprints" in cap.err
    assert "**Warning:** the store mixes rows measured by 2 code fingerprints" in (st / "report.md").read_text()
    one = write_store(tmp_path / "one", [row(solver="ipopt", code_fingerprint="aaaa")])
    assert main(["select", str(one)]) == 0
    assert "fingerprints" not in capsys.readouterr().err


def test_bench_says_when_a_cell_ran_other_code(tmp_path, capsys, monkeypatch):
    """A cell reporting another fingerprint than the bench's (a worker with other code, or the source
    edited mid-bench) is recorded as it is, and the bench says so."""
    from mpcbench.harness.run import cells

    monkeypatch.setattr(cells, "code_fingerprint", lambda: "feedfacefeedface")
    code, out = _bench(tmp_path, capsys)
    assert code == 0
    assert (
        f"note: 2 row(s) of this run were measured by other code than this bench's ({F.code_fingerprint()}): "
        "feedfacefeedface (2)"
    ) in out
    rows = store_check.read_table(tmp_path / "s" / schema.RUNS_CSV, schema.RUN_COLUMNS)
    assert {r["code_fingerprint"] for r in rows} == {"feedfacefeedface"}
