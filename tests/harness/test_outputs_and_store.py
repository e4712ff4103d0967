"""Issue 30 points 1-2 and issue 27's store commands: no command overwrites an output it was not asked to,
nothing but a store's own writers writes into a store, and `mpcbench store upgrade | rebuild`."""

import csv
import json
import shutil
from pathlib import Path

import pytest

from mpcbench.cli.main import main
from mpcbench.harness.store import check as store_check
from mpcbench.harness.store import schema

import storegen

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"


def _err(capsys) -> str:
    return capsys.readouterr().err


@pytest.fixture
def short(tmp_path):
    return storegen.short_problem(tmp_path, duration=0.5)


# ---- existing output files are refused unless --force -------------------------------------------------
@pytest.mark.parametrize(
    "argv,flag",
    [
        (["record", "{pb}", "--controller", "pid", "--log", "{f}"], "--log"),
        (["run", "{pb}", "--controller", "pid", "--no-plot", "--json", "{f}"], "--json"),
        (["run", "{pb}", "--controller", "pid", "--no-plot", "--out", "{d}", "--steps-csv", "{f}"], "--steps-csv"),
        (["tune-pid", "{pb}", "--maxiter", "1", "--write", "{f}"], "--write"),
        (["crosscheck", "{pb}", "--samples", "1", "--solvers", "ipopt", "--json", "{f}"], "--json"),
    ],
)
def test_existing_output_file_is_refused_unless_force(tmp_path, short, capsys, argv, flag):
    f = tmp_path / ("target.csv" if flag in ("--log", "--steps-csv") else "target.toml")
    f.write_text("the user's own data\n")
    sub = [a.format(pb=short, f=f, d=tmp_path / "o") for a in argv]
    assert main(sub) == 2
    err = _err(capsys)
    assert f"{flag}: expected a new file, got the existing file {f}" in err and "--force" in err
    assert len(err.strip().splitlines()) == 1
    assert f.read_text() == "the user's own data\n"  # untouched


def test_run_default_files_under_out_are_refused_unless_force(tmp_path, short, capsys):
    """Issue 30 point 1: `run --out DIR` twice does not overwrite the first run's JSON and figure."""
    out = tmp_path / "o"
    assert main(["run", str(short), "--controller", "pid", "--out", str(out)]) == 0
    files = sorted(out.iterdir())
    assert [f.suffix for f in files] == [".json", ".png"]
    before = {f: f.read_bytes() for f in files}
    _err(capsys)
    assert main(["run", str(short), "--controller", "pid", "--out", str(out)]) == 2
    err = _err(capsys)
    assert f"--out: expected a new file, got the existing file {files[0]}" in err and "--force" in err
    assert {f: f.read_bytes() for f in files} == before  # untouched
    (files[0]).unlink()  # the figure alone still stands in the way
    assert main(["run", str(short), "--controller", "pid", "--out", str(out)]) == 2
    assert f"got the existing file {files[1]}" in _err(capsys) and not files[0].exists()
    assert main(["run", str(short), "--controller", "pid", "--out", str(out), "--force"]) == 0


def test_record_log_written_with_force(tmp_path, short, capsys):
    f = tmp_path / "log.csv"
    f.write_text("old\n")
    assert main(["record", str(short), "--controller", "pid", "--log", str(f), "--force"]) == 0
    assert f.read_text().startswith("t,") or "t" in f.read_text().splitlines()[0]


def test_compare_outputs_are_refused_when_they_exist(tmp_path, capsys):
    a = storegen.write_store(tmp_path / "a", [storegen.row()])
    f = tmp_path / "cmp.json"
    f.write_text("{}")
    assert main(["compare", str(a), str(a), "--json", str(f)]) == 2
    assert "--json: expected a new file" in _err(capsys) and f.read_text() == "{}"


# ---- nothing but a store's writers writes into a store -----------------------------------------------
@pytest.mark.parametrize(
    "argv",
    [
        ["run", "{pb}", "--controller", "pid", "--no-plot", "--json", "{s}/runs.csv", "--force"],
        ["run", "{pb}", "--controller", "pid", "--out", "{s}"],
        ["run", "{pb}", "--controller", "pid", "--no-plot", "--json", "{s}/runs/x.json"],
        ["record", "{pb}", "--controller", "pid", "--log", "{s}/inputs/log.csv"],
        ["fit-gp", "{pb}", "--out", "{s}"],
    ],
)
def test_no_command_writes_into_a_store(tmp_path, short, capsys, argv):
    s = storegen.write_store(tmp_path / "store", [storegen.row()])
    before = (s / "runs.csv").read_bytes()
    assert main([a.format(pb=short, s=s) for a in argv]) == 2
    err = _err(capsys)
    assert "expected a path outside a store directory" in err and str(s) in err
    assert (s / "runs.csv").read_bytes() == before
    assert store_check.read_checked(s / "runs.csv", "runs", s).damage == []


def test_a_store_without_runs_csv_is_still_a_store(tmp_path, short, capsys):
    s = storegen.write_store(tmp_path / "store", [storegen.row()])
    (s / "runs.csv").unlink()
    assert main(["run", str(short), "--controller", "pid", "--no-plot", "--json", str(s / "runs.csv")]) == 2
    assert "outside a store directory" in _err(capsys) and not (s / "runs.csv").exists()


# ---- store upgrade ------------------------------------------------------------------------------------
@pytest.mark.parametrize("version", [1, 2])
def test_store_upgrade_rewrites_the_fixture_keeping_the_original(tmp_path, capsys, version):
    s = tmp_path / f"v{version}"
    shutil.copytree(FIXTURES / f"store_v{version}", s)
    original = (s / "runs.csv").read_bytes()
    before = store_check.read_checked(s / "runs.csv", "runs", s)
    assert before.version == version
    assert main(["store", "upgrade", str(s)]) == 0
    assert f"migrated from schema version {version} to {schema.SCHEMA_VERSION}" in capsys.readouterr().out
    assert (s / f"runs.v{version}.csv").read_bytes() == original
    after = store_check.read_checked(s / "runs.csv", "runs", s)
    assert after.version == schema.SCHEMA_VERSION and not after.damage and not after.migrated
    assert after.rows == before.rows  # the in-memory migration and the rewrite agree value for value
    with open(s / "runs.csv", newline="") as fh:
        assert next(csv.reader(fh)) == list(schema.RUN_COLUMNS)
    assert main(["store", "upgrade", str(s)]) == 0  # a second time: nothing to do
    assert "already at schema version" in capsys.readouterr().out
    assert (s / f"runs.v{version}.csv").read_bytes() == original


def test_store_upgrade_refuses_a_missing_table(tmp_path, capsys):
    s = storegen.write_store(tmp_path / "s", [storegen.row()])
    (s / "runs.csv").unlink()
    assert main(["store", "upgrade", str(s)]) == 2
    assert "store rebuild" in _err(capsys)


# ---- store rebuild ------------------------------------------------------------------------------------
def _key_and_metrics(rows):
    cols = [*schema.KEY, "run_status", "steps", "failures", "pos_rmse", "yaw_rmse", "solve_time_ms_median"]
    return sorted((tuple(str(r.get(c)) for c in cols) for r in rows), key=str)


@pytest.mark.parametrize("version", [1, 2])
def test_store_rebuild_from_the_fixture_json_after_runs_csv_is_deleted(tmp_path, capsys, version):
    s = tmp_path / f"v{version}"
    shutil.copytree(FIXTURES / f"store_v{version}", s)
    original = store_check.read_checked(s / "runs.csv", "runs", s).rows
    (s / "runs.csv").unlink()
    assert main(["store", "rebuild", str(s)]) == 0
    out = capsys.readouterr().out
    assert f"{len(original)} row(s)" in out and "cycle_ms_* from the solve times" in out
    t = store_check.read_checked(s / "runs.csv", "runs", s)
    assert not t.damage and t.version == schema.SCHEMA_VERSION
    assert _key_and_metrics(t.rows) == _key_and_metrics(original)
    assert main(["report", str(s)]) == 0  # readable again


def test_store_rebuild_is_exact_for_rows_this_version_wrote(tmp_path, capsys):
    """A run JSON written by `writer.Store.record_run` carries its row: the rebuild gives it back value for value,
    after a run JSON was written over runs.csv (issue 30 point 2)."""
    from mpcbench.harness.records import CellOutcome
    from mpcbench.harness.store.writer import Store

    s = tmp_path / "s"
    rows = [storegen.row(), storegen.row(controller="pid", cpu_s=1.5, wall_s=2.0, busy=True, busy_reason="load 3")]
    with Store(s) as st:
        for r in rows:
            st.record_run(CellOutcome(row=dict(r), result={"problem": r["problem"], "metrics": {}}, steps_csv=None))
    (s / schema.MACHINE_JSON).write_text("{}")
    written = store_check.read_checked(s / "runs.csv", "runs", s).rows
    (s / "runs.csv").write_text(json.dumps({"problem": "lemniscate"}))  # `run --json STORE/runs.csv` of old
    assert main(["report", str(s)]) == 2  # a damaged store
    capsys.readouterr()
    assert main(["store", "rebuild", str(s)]) == 0
    out = capsys.readouterr().out
    assert "2 exact" in out and "kept as" in out
    assert json.loads((s / "runs.before-rebuild.csv").read_text()) == {"problem": "lemniscate"}
    rebuilt = store_check.read_checked(s / "runs.csv", "runs", s).rows
    key = lambda r: r["controller"]  # noqa: E731
    assert sorted(rebuilt, key=key) == sorted(written, key=key)


def test_store_rebuild_needs_run_records(tmp_path, capsys):
    (tmp_path / "s").mkdir()
    assert main(["store", "rebuild", str(tmp_path / "s")]) == 2
    assert "runs/: expected a store's run records" in _err(capsys)


# ---- issue 30 point 3: no abbreviations, input paths checked ------------------------------------------
def test_no_option_is_taken_as_an_abbreviation(short, capsys):
    """`--problems` was read as `--problems-dir` (and `--condition` as `--conditions-dir`): now refused."""
    with pytest.raises(SystemExit) as e:
        main(["run", str(short), "--controller", "pid", "--problems", "."])
    assert e.value.code == 2 and "unrecognized arguments: --problems" in _err(capsys)
    with pytest.raises(SystemExit):
        main(["bench", "--suite", "quick", "--dry-r"])
    assert "unrecognized arguments: --dry-r" in _err(capsys)
    with pytest.raises(SystemExit):  # sub-subcommands too
        main(["peers", "install", "acados", "--forc"])
    assert "unrecognized arguments: --forc" in _err(capsys)


def test_unknown_flag_gets_its_commands_usage_and_a_did_you_mean(short, capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", str(short), "--output", "x"])
    err = _err(capsys)
    assert e.value.code == 2
    assert "usage: mpcbench run" in err and "(did you mean --out?)" in err


@pytest.mark.parametrize(
    "argv,fragment",
    [
        (["run", "{pb}", "--controller", "pid", "--conditions-dir", "/nonexistent"], "--conditions-dir: expected an "),
        (["run", "{pb}", "--controller", "pid", "--problems-dir", "{pb}"], "--problems-dir: expected a directory"),
        (["bench", "--suites-dir", "/nonexistent", "--dry-run"], "--suites-dir: expected an existing directory"),
        (["problems", "--solvers-dir", "/nonexistent"], "--solvers-dir: expected an existing directory"),
        (["run", "{pb}", "--config", "/nonexistent.toml"], "--config: expected an existing file"),
        (["fit-gp", "{pb}", "--data", "/nonexistent.csv"], "--data: expected an existing file"),
        (["bench", "--suite", "quick", "--out", "{pb}", "--dry-run"], "--out: expected a store directory, got the"),
        (["peers", "install", "acados", "--python", "/nonexistent/python3"], "--python: expected an interpreter"),
        (["store", "rebuild", "/nonexistent"], "runs/: expected a store's run records"),
        (["store", "upgrade", "/nonexistent"], "expected a store directory, got no such directory"),
    ],
)
def test_input_paths_are_checked(tmp_path, short, capsys, argv, fragment):
    assert main([a.format(pb=short) for a in argv]) == 2
    err = _err(capsys)
    assert fragment in err and len(err.strip().splitlines()) == 1


# ---- issue 30 point 4: a newer store is refused, a torn last row skipped ------------------------------
def _newer_header(s: Path):
    rows = list(csv.reader((s / "runs.csv").open(newline="")))
    rows[0].append("a_column_of_a_newer_schema")
    for r in rows[1:]:
        r[0] = str(schema.SCHEMA_VERSION + 1)
        r.append("")
    with open(s / "runs.csv", "w", newline="") as fh:
        csv.writer(fh, lineterminator="\n").writerows(rows)


@pytest.mark.parametrize("how", ["row", "header"])
@pytest.mark.parametrize("cmd", ["select", "report", "bench"])
def test_a_newer_store_is_refused_with_one_line_writing_nothing(tmp_path, capsys, how, cmd):
    s = storegen.write_store(tmp_path / "s", [storegen.row(), storegen.row(controller="pid")])
    if how == "row":
        rows = list(csv.reader((s / "runs.csv").open(newline="")))
        rows[2][0] = str(schema.SCHEMA_VERSION + 1)
        with open(s / "runs.csv", "w", newline="") as fh:
            csv.writer(fh, lineterminator="\n").writerows(rows)
    else:
        _newer_header(s)
    before = {p: p.read_bytes() for p in s.rglob("*") if p.is_file()}
    argv = {"select": ["select", str(s)], "report": ["report", str(s)]}.get(
        cmd,
        [
            "bench",
            "--suite",
            "quick",
            "--problems",
            "lemniscate",
            "--controllers",
            "pid",
            "--out",
            str(s),
            "--append-foreign",
        ],
    )
    assert main(argv) == 2
    err = _err(capsys).strip()
    assert len(err.splitlines()) == 1 and str(s / "runs.csv") in err
    assert (
        str(schema.SCHEMA_VERSION + 1) in err
        and f"expected schema version {schema.SCHEMA_VERSION} or older" in err
        or (f"expected {schema.SCHEMA_VERSION} or older" in err and f"got {schema.SCHEMA_VERSION + 1}" in err)
    )
    assert "the newest this mpcbench supports" in err
    after = {p: p.read_bytes() for p in s.rglob("*") if p.is_file()}
    assert after == before  # nothing written: no deployment.toml, report.md, row or lock


def test_readers_skip_a_torn_last_row_with_one_warning(tmp_path, capsys):
    rows = [storegen.row(), storegen.row(controller="pid"), storegen.row(solver="sqp-osqp")]
    s = storegen.write_store(tmp_path / "s", rows)
    text = (s / "runs.csv").read_text()
    (s / "runs.csv").write_text(text[:-40])  # the last row cut by a killed sweep
    assert main(["report", str(s)]) == 0
    err = capsys.readouterr().err
    warn = [ln for ln in err.splitlines() if "skipped a last row cut short" in ln]
    assert len(warn) == 1 and f"runs.csv:{len(rows) + 1}" in warn[0]
    from mpcbench.harness.store.reader import load_store

    st = load_store(s, warn=lambda line: None)
    assert [(r["controller"], r["solver"]) for r in st.runs] == [("offline-gp-mpc", "ipopt"), ("pid", None)]
    # a cut inside the last field keeps every field: it is still a torn row, never read as a complete one
    full = (s / "runs.csv").read_text()
    (s / "runs.csv").write_text(text[:-2])  # only the last field's last character and the newline lost
    t = store_check.read_checked(s / "runs.csv", "runs", s)
    assert t.torn_line == len(rows) + 1 and len(t.rows) == len(rows) - 1 and not t.damage
    assert full != text
