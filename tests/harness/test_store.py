"""The store's promises: one validating reader (damage reported with file, line and column; refused
unless --accept-damaged), schema versions with explicit migrations, and paths and locks that never
let a write leave the directory the user named."""

import csv
import dataclasses
import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from storegen import ROOT, row, short_problem, write_store, xc_row

from mpcbench.cli.main import main
from mpcbench.errors import UserError
from mpcbench.harness.store import check as store_check
from mpcbench.harness.store import schema
from mpcbench.harness.store.writer import Store
from mpcbench.harness.store.reader import load_store

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
PROBLEMS = ("lemniscate", "lemniscate-const")


def grid(controller, solver, M, rmse, p99=4.0, problems=PROBLEMS, repeats=1, **kw):
    return [
        row(p, controller, solver, M, repeat=r, pos_rmse=rmse, cycle_ms_p99=p99, **kw)
        for p in problems
        for r in range(repeats)
    ]


def rows3():
    """Three candidates: ipopt (best accuracy), sqp-osqp, rti-osqp (worst); every one feasible at 50 ms."""
    return (
        grid("offline-gp-mpc", "ipopt", 20, 0.010)
        + grid("offline-gp-mpc", "sqp-osqp", 20, 0.011)
        + grid("offline-gp-mpc", "rti-osqp", 20, 0.020)
        + grid("pid", "", None, 0.5)
    )


SUITE = 'id = "synthetic"\n[select]\ndeadline_ms = 50.0\n'


def lines(path):
    return Path(path).read_text(encoding="utf-8").splitlines(keepends=True)


def set_field(store, line_no: int, column: str, value: str):
    """Replace one field of runs.csv (1-based physical line) with raw text ``value``."""
    p = store / schema.RUNS_CSV
    ls = lines(p)
    hdr = next(csv.reader([ls[0]]))
    f = next(csv.reader([ls[line_no - 1]]))
    f[hdr.index(column)] = value
    import io

    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(f)
    ls[line_no - 1] = buf.getvalue()
    p.write_text("".join(ls), encoding="utf-8")


def line_of(store, solver, problem="lemniscate") -> int:
    for i, ln in enumerate(lines(store / schema.RUNS_CSV), 1):
        if f",{problem},offline-gp-mpc,{solver}," in ln:
            return i
    raise AssertionError(solver)


@pytest.fixture
def store(tmp_path):
    return write_store(tmp_path / "s", rows3(), crosschecks=[xc_row(preset="sqp-osqp")], suite=SUITE, problems=PROBLEMS)


def refused(capsys, *argv) -> str:
    assert main(list(argv)) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


# ---- (a) the validating reader ------------------------------------------------------------------------
def test_sound_store_reads_and_committed_stores_are_sound():
    for st in ("latest", "paper", "speed"):
        s = load_store(ROOT / "reports" / st, warn=lambda line: None)
        assert s.runs and not s.damage, st


def test_unclosed_quote_is_refused_with_file_and_line_then_accept_damaged_says_so(store, capsys):
    n = line_of(store, "sqp-osqp")
    ls = lines(store / schema.RUNS_CSV)
    ls[n - 1] = ls[n - 1].replace(",offline-gp-mpc,sqp-osqp,", ',offline-gp-mpc,"sqp-osqp,', 1)
    (store / schema.RUNS_CSV).write_text("".join(ls))
    for cmd in ("report", "select"):
        err = refused(capsys, cmd, str(store))
        assert f"{store / schema.RUNS_CSV}:{n}" in err and "--accept-damaged" in err
    assert not (store / schema.DEPLOYMENT_TOML).exists() and not (store / schema.REPORT_MD).exists()
    assert main(["select", str(store), "--accept-damaged"]) in (0, 1)
    out = capsys.readouterr()
    assert "WARNING: this store is damaged" in out.out and "WARNING" in out.err
    # the quote swallowed the next rows: nothing those lines held is called "not measured" without a hint
    for ln in out.out.splitlines():
        if "missing cell" in ln:
            assert "damaged row(s)" in ln
    assert main(["report", str(store), "--accept-damaged"]) == 0
    assert "**WARNING**: this store is damaged" in (store / schema.REPORT_MD).read_text()


def test_cut_row_and_extra_field_are_damage_a_cut_last_line_is_skipped(store, capsys):
    from mpcbench.harness.store import check as store_check

    p = store / schema.RUNS_CSV
    ls = lines(p)
    n = line_of(store, "sqp-osqp")
    f = next(csv.reader([ls[n - 1]]))
    header = next(csv.reader([ls[0]]))
    cut = max(header.index(k) for k in schema.KEY) + 1  # every key field kept, the rest lost
    assert cut < len(f)
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(f[:cut])  # quoted as the writer quotes (JSON cells)
    ls[n - 1] = buf.getvalue()  # cut short in the middle of the file
    m = line_of(store, "rti-osqp")
    ls[m - 1] = ls[m - 1].replace(",offline-gp-mpc,", ",offline-gp-mpc,extra,", 1)  # an extra field
    p.write_text("".join(ls)[:-25])  # and the last line cut
    t = store_check.read_checked(p)
    where = {d.line: d for d in t.damage}
    assert set(where) == {n, m}  # the cut last line is no damage: skipped with one warning (issue 30 point 4)
    assert "fields" in where[n].message and "fields" in where[m].message
    assert t.torn_line == len(ls) and "skipped a last row cut short" in t.torn_warning()
    err = refused(capsys, "select", str(store))
    assert f"runs.csv:{n}:" in err and f"runs.csv:{m}:" in err and f"runs.csv:{len(ls)}:" not in err
    # the cut row keeps its key: with --accept-damaged its configuration is rejected as damaged, not unmeasured
    s = load_store(store, accept_damaged=True, warn=lambda line: None)
    bad = [r for r in s.runs if r["run_status"] == "damaged"]
    assert {r["solver"] for r in bad} >= {"sqp-osqp"}


@pytest.mark.parametrize(
    "column,value,expect",
    [
        ("pos_rmse", "abc", "expected a number, got 'abc'"),
        ("cycle_ms_p99", "nan", "expected a finite number"),
        ("cycle_ms_p99", "-5", "expected a number >= 0"),
        ("failures", "nan", "expected an integer"),
        ("pos_rmse", "", "expected a value on a done row"),
        ("timed", "maybe", "expected true or false"),
        ("support_size", "", "expected M on a offline-gp-mpc row"),
        ("overrides", "[1]", "expected a JSON object"),
        ("deadline_miss_rate", "1.5", "expected a fraction in [0, 1]"),
    ],
)
def test_bad_value_is_damage_named_by_line_and_column(store, capsys, column, value, expect):
    n = line_of(store, "ipopt")
    set_field(store, n, column, value)
    err = refused(capsys, "select", str(store))
    assert f"runs.csv:{n}: column {column} (field {list(schema.RUN_COLUMNS).index(column) + 1}): {expect}" in err
    assert not (store / schema.DEPLOYMENT_TOML).exists()
    # accepted: the damaged row is run_status damaged, so ipopt is rejected (never chosen on nan / -5 evidence)
    sel = main(["select", str(store), "--accept-damaged", "--json"])
    out = capsys.readouterr().out
    assert sel == 0 and '"damage"' in out
    import json

    doc = json.loads(out)
    assert doc["choice"]["solver"] == "sqp-osqp"
    assert "damaged row(s)" in (store / schema.DEPLOYMENT_TOML).read_text()  # the deployment says so too
    assert any(r["config"].startswith("offline-gp-mpc / ipopt") and "damaged" in r["reason"] for r in doc["rejected"])


def test_binary_bytes_missing_column_and_empty_file(store, capsys):
    p = store / schema.RUNS_CSV
    data = p.read_bytes()
    n = line_of(store, "ipopt")
    ls = data.split(b"\n")
    ls[n - 1] = ls[n - 1].replace(b"run-1", b"run\x00\xff1", 1)
    p.write_bytes(b"\n".join(ls))
    err = refused(capsys, "report", str(store))
    assert (
        f"runs.csv:{n}: column run_id (field {list(schema.RUN_COLUMNS).index('run_id') + 1}): expected text, got "
        "binary bytes" in err
    )
    # a missing column: the header is damage (line 1), and every done row lacking pos_rmse too
    with open(p, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        cols = [c for c in schema.RUN_COLUMNS if c != "pos_rmse"]
        w.writerow(cols)
        for r in rows3():
            r["run_file"] = f"runs/{schema.cell_slug(r)}.json"
            w.writerow([schema.format_value(r.get(c)) for c in cols])
    err = refused(capsys, "compare", str(store), str(store))
    assert "runs.csv:1: expected the header of schema version 1, 2, 3" in err and "missing column(s) pos_rmse" in err
    assert "column pos_rmse: expected a value on a done row, got no such column" in err
    # an empty runs.csv: report refuses and says the figures already there are stale
    assert main(["report", str(store), "--accept-damaged"]) == 0  # accepted: every row damaged, said so
    assert "**WARNING**: this store is damaged" in (store / schema.REPORT_MD).read_text()
    capsys.readouterr()
    p.write_text("")
    (store / "figures").mkdir(exist_ok=True)
    (store / "figures" / "pareto.png").write_bytes(b"old")
    (store / schema.REPORT_MD).write_text("old report\n")
    err = refused(capsys, "report", str(store))
    assert "empty (0-byte)" in err
    err = refused(capsys, "report", str(store), "--accept-damaged")
    assert "expected at least one row" in err and "describe an earlier runs.csv" in err
    assert (store / schema.REPORT_MD).read_text() == "old report\n"  # nothing written


def test_report_removes_its_own_figures_it_no_longer_draws(tmp_path, capsys):
    """A store without GP rows draws no sweep: an earlier report's sweep.png goes, other files stay."""
    st = write_store(
        tmp_path / "s",
        grid("pid", "", None, 0.5) + grid("nominal-mpc", "ipopt", None, 0.1),
        suite=SUITE,
        problems=PROBLEMS,
    )
    figs = st / schema.FIGURES_DIR
    figs.mkdir()
    (figs / "sweep.png").write_bytes(b"old")
    (figs / "circle-1.png").write_bytes(b"a study's figure")  # written by `reproduce`: kept
    assert main(["report", str(st)]) == 0
    assert not (figs / "sweep.png").exists() and (figs / "pareto.png").is_file()
    assert (figs / "circle-1.png").read_bytes() == b"a study's figure"
    assert "removed the earlier report's figures" in capsys.readouterr().out


def test_damaged_crosscheck_csv_is_refused(store, capsys):
    p = store / schema.CROSSCHECK_CSV
    ls = lines(p)
    ls[1] = ls[1].replace("pass", 'pa"ss', 1)
    p.write_text("".join(ls))
    err = refused(capsys, "select", str(store))
    assert f"{p}:2" in err
    s = load_store(store, accept_damaged=True, warn=lambda line: None)
    assert [x["verdict"] for x in s.crosschecks] == ["damaged"]


def test_deleted_run_jsons_are_damage_and_no_gp_deployment_is_written(store, capsys):
    for f in (store / schema.RUNS_DIR).glob("*.json"):
        f.unlink()
    err = refused(capsys, "select", str(store))
    assert "a row implies its files" in err and not (store / schema.DEPLOYMENT_TOML).exists()
    assert main(["select", str(store), "--accept-damaged"]) == 1  # every candidate damaged: nothing
    assert not (store / schema.DEPLOYMENT_TOML).exists()


def test_no_gp_deployment_without_the_gp_settings_of_its_run_jsons(store, capsys):
    import json

    for f in (store / schema.RUNS_DIR).glob("*offline-gp-mpc*.json"):
        js = json.loads(f.read_text())
        del js["settings"]["problem"]["record"]["gp"]
        f.write_text(json.dumps(js))
    err = refused(capsys, "select", str(store))
    assert "no GP deployment can be written" in err and not (store / schema.DEPLOYMENT_TOML).exists()


def test_damage_list_is_capped(tmp_path, capsys):
    from mpcbench.harness.store import check as store_check

    rows = [row("lemniscate", "offline-gp-mpc", "ipopt", 20, repeat=r) for r in range(30)]
    st = write_store(tmp_path / "s", rows, suite=SUITE)
    text = (st / schema.RUNS_CSV).read_text().replace(",0.01,", ",oops,")
    (st / schema.RUNS_CSV).write_text(text)
    err = refused(capsys, "report", str(st))
    assert "30 damaged row(s)" in err and "... and 10 more" in err
    assert sum("column pos_rmse" in ln for ln in err.splitlines()) == store_check.SHOWN


def test_newer_schema_version_is_refused_with_one_line(store, capsys):
    set_field(store, 2, "schema_version", str(schema.SCHEMA_VERSION + 1))
    err = refused(capsys, "select", str(store), "--accept-damaged")
    assert len(err.strip().splitlines()) == 1 and "newer mpcbench" in err and "runs.csv:2" in err
    # a header with columns this code does not know (a newer store)
    p = store / schema.RUNS_CSV
    ls = lines(p)
    ls = [ls[0].rstrip("\n") + ",future_col\n"] + [ln.rstrip("\n") + ",x\n" for ln in ls[1:]]
    p.write_text("".join(ls))
    err = refused(capsys, "report", str(store))
    assert len(err.strip().splitlines()) == 1 and "future_col" in err and "newer mpcbench" in err
    with pytest.raises(UserError, match="newer mpcbench"):
        Store(store).check_header()  # bench refuses it too


def test_bench_refuses_a_damaged_store_before_running(store):
    from mpcbench.harness.store import check as store_check

    set_field(store, 2, "pos_rmse", "abc")
    with pytest.raises(store_check.DamagedStore, match="runs.csv:2"):
        Store(store).check_header()


# ---- (b) schema versions and migrations ---------------------------------------------------------------
def test_version_column_lists_are_nested_prefixes():
    by = schema.RUN_COLUMNS_BY_VERSION
    assert sorted(by) == list(range(1, schema.SCHEMA_VERSION + 1)) and schema.SCHEMA_VERSION == 4
    for v in range(1, schema.SCHEMA_VERSION):
        assert list(by[v + 1])[: len(by[v])] == list(by[v])
        assert v in schema.MIGRATIONS
    assert by[1][-1] == "run_file" and by[2][len(by[1]) :] == schema.APPENDED_RUN_COLUMNS
    assert by[schema.SCHEMA_VERSION] == tuple(schema.RUN_COLUMNS)
    assert schema.V3_RUN_DEFAULTS["condition"] == "ideal" and schema.V3_RUN_DEFAULTS["code_fingerprint"] is None


def test_v2_to_v3_fills_each_v3_column_with_its_default(monkeypatch):
    """Adding a v3 column with an old-row default is one entry in V3_RUN_DEFAULTS."""
    cols = schema.RUN_COLUMNS_BY_VERSION[3] + ("zz_condition_like", "zz_none")
    monkeypatch.setattr(schema, "RUN_COLUMNS_BY_VERSION", {**schema.RUN_COLUMNS_BY_VERSION, 3: cols})
    monkeypatch.setitem(schema.V3_RUN_DEFAULTS, "zz_condition_like", "ideal")
    old = {c: None for c in schema.RUN_COLUMNS_BY_VERSION[2]}
    new = schema.MIGRATIONS[2](dict(old), "runs")  # the v2 -> v3 step alone
    assert new["zz_condition_like"] == "ideal" and new["zz_none"] is None
    assert {k: new[k] for k in old} == old
    for c in schema.RUN_COLUMNS_BY_VERSION[3][len(schema.RUN_COLUMNS_BY_VERSION[2]) :]:
        assert new[c] == schema.V3_RUN_DEFAULTS.get(c)


@pytest.mark.parametrize("version", [1, 2])
def test_committed_fixture_stores_migrate_in_memory_and_are_not_rewritten(tmp_path, version, capsys):
    src = FIXTURES / f"store_v{version}"
    st = tmp_path / "st"
    shutil.copytree(src, st)
    before = (st / schema.RUNS_CSV).read_bytes()
    with open(st / schema.RUNS_CSV, newline="") as fh:
        assert next(csv.reader(fh)) == list(schema.RUN_COLUMNS_BY_VERSION[version])
    notes = []
    s = load_store(st, warn=notes.append)
    assert len(s.runs) == 4 and not s.damage
    if schema.RUN_COLUMNS_BY_VERSION[version] != schema.RUN_COLUMNS_BY_VERSION[schema.SCHEMA_VERSION]:
        assert notes and f"schema version {version} read as version {schema.SCHEMA_VERSION}" in notes[0]
    for r in s.runs:
        assert set(r) == set(schema.RUN_COLUMNS)
        for c in schema.RUN_COLUMNS_BY_VERSION[3][len(schema.RUN_COLUMNS_BY_VERSION[2]) :]:
            assert r[c] == schema.V3_RUN_DEFAULTS.get(c)
        assert r["role"] == ("both" if r["timed"] else "accuracy")  # v3 -> v4: one measurement, both roles
        if version == 1:
            assert all(r[c] is None for c in schema.APPENDED_RUN_COLUMNS)
    assert main(["report", str(st)]) == 0 and main(["select", str(st), "--deadline-ms", "1000"]) == 0
    if version == 1:
        assert f"schema version 1 read as version {schema.SCHEMA_VERSION}" in capsys.readouterr().err
    assert (st / schema.RUNS_CSV).read_bytes() == before  # a reader never rewrites the file


def test_a_damaged_row_of_an_old_store_keeps_its_key_and_migrates(tmp_path):
    st = tmp_path / "st"
    shutil.copytree(FIXTURES / "store_v1", st)
    set_field(st, 4, "pos_rmse", "oops")  # offline-gp-mpc / rti-proxqp / M=10
    s = load_store(st, accept_damaged=True, warn=lambda line: None)
    bad = [r for r in s.runs if r["run_status"] == "damaged"]
    assert len(bad) == 1 and bad[0]["solver"] == "rti-proxqp" and bad[0]["support_size"] == 10
    assert "column pos_rmse" in bad[0]["error"] and "rti-proxqp / M=10 row of runs.csv" in bad[0]["error"]
    for c in schema.RUN_COLUMNS_BY_VERSION[3][len(schema.RUN_COLUMNS_BY_VERSION[2]) :]:
        assert bad[0][c] == schema.V3_RUN_DEFAULTS.get(c)
    assert s.unkeyed_damage == 0


def test_bench_migrates_an_older_store_explicitly_and_keeps_the_original(tmp_path):
    st = tmp_path / "st"
    shutil.copytree(FIXTURES / "store_v1", st)
    original = (st / schema.RUNS_CSV).read_text()
    done = Store(st).check_header()
    assert (
        len(done) == 1
        and f"migrated from schema version 1 to {schema.SCHEMA_VERSION}" in done[0]
        and "runs.v1.csv" in done[0]
    )
    assert (st / "runs.v1.csv").read_text() == original
    raw = list(csv.reader(open(st / schema.RUNS_CSV, newline="")))
    old = list(csv.reader(original.splitlines()))
    assert raw[0] == list(schema.RUN_COLUMNS)
    for new, was in zip(raw[1:], old[1:]):  # every old value kept byte for byte
        assert new[: len(was)] == was
    assert Store(st).check_header() == []  # idempotent
    assert len(Store(st).rows()) == 4


# ---- (c) paths and locks -------------------------------------------------------------------------------
def test_plain_name_reduces_every_path_like_name():
    from mpcbench.util.io import plain_name

    assert plain_name("rti-proxqp") == "rti-proxqp" and plain_name("lemniscate.toml") == "lemniscate.toml"
    for bad in ("x/../../somewhere/ESCAPED", "..", ".", "../../../sp/rti-proxqp.toml", "/etc/passwd", "a\\b", ""):
        p = plain_name(bad)
        assert "/" not in p and "\\" not in p and not p.startswith(".") and p
    assert plain_name("a/b") != plain_name("a_b")
    row = {
        "problem": "../p",
        "controller": "nominal-mpc",
        "solver": "x/../../y",
        "support_size": "",
        "gp_seed": 0,
        "noise_seed": 0,
        "overrides": "{}",
        "repeat": 0,
    }
    assert "/" not in schema.cell_slug(row)


SUITE_FILE = """id = "tiny"
problems = ["{problem}"]
controllers = ["pid", "nominal-mpc"]
solvers = ["../../../sp/ipopt.toml"]
timing = false
"""


def _bench(cwd: Path, out: str, env_root: Path, *extra):
    env = dict(
        os.environ,
        HOME=str(env_root / "home"),
        TMPDIR=str(env_root / "tmp"),
        MPCBENCH_COMPILE_CACHE=str(env_root / "cache"),
        MPLCONFIGDIR=str(env_root / "home" / "mpl"),
        MPCBENCH_COMPILE="never",
        PYTHONPATH=str(ROOT),
    )
    for d in ("home", "tmp"):
        (env_root / d).mkdir(exist_ok=True)
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "mpcbench",
            "bench",
            "--suite",
            "tiny.toml",
            "--out",
            out,
            "--problems-dir",
            str(cwd),
            *extra,
        ],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


def _files(root: Path) -> set:
    return {p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file() or p.is_symlink()}


def test_bench_writes_nothing_outside_the_named_directories(tmp_path):
    """A tiny suite (pid + nominal-mpc, 1 s) with a solver path that points up and out: every file the
    bench creates is inside --out, the compile cache or the temporary and home directories it was given."""
    work = tmp_path / "w" / "x" / "y"  # ../../../sp from here is tmp_path/sp
    work.mkdir(parents=True)
    (tmp_path / "sp").mkdir()
    shutil.copy(ROOT / "solvers" / "ipopt.toml", tmp_path / "sp" / "ipopt.toml")
    short_problem(work, duration=1.0, pid="tiny-lem")
    (work / "tiny.toml").write_text(SUITE_FILE.format(problem="tiny-lem"))
    before = _files(tmp_path)
    r = _bench(work, "store", tmp_path)
    assert r.returncode == 0, r.stderr
    created = _files(tmp_path) - before
    st = "w/x/y/store/"
    outside = sorted(f for f in created if not f.startswith((st, "cache/", "tmp/", "home/")))
    assert not outside, outside
    assert any(f.startswith(st + "inputs/solvers/") for f in created)
    assert all(
        f.startswith(st + "runs/")
        for f in created
        if f.startswith(st)
        and f.endswith((".json", ".csv"))
        and "/inputs/" not in f
        and f not in (st + "runs.csv", st + "machine.json")
    )
    rows = store_check.read_table(work / "store" / schema.RUNS_CSV, schema.RUN_COLUMNS)
    assert {x["run_status"] for x in rows} == {"done"} and len(rows) == 2


def test_out_on_a_file_an_unwritable_path_and_a_lock_directory_are_one_line(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    for out, want in (
        (tmp_path / "afile", "got the existing file"),
        (tmp_path / "afile" / "sub", "expected a directory that can be created"),
        (Path("/proc/mpcbench-store-test"), "expected a directory that can be created"),
    ):
        with pytest.raises(UserError, match=want):
            Store(out).lock()
    (tmp_path / "s" / ".lock").mkdir(parents=True)
    with pytest.raises(UserError, match="got the directory"):
        Store(tmp_path / "s").lock()
    # through the command line: exit 2, one line, no traceback
    (tmp_path / "t.toml").write_text('id = "t"\nproblems = ["lemniscate"]\ncontrollers = ["pid"]\ntiming = false\n')
    for out in (tmp_path / "afile", tmp_path / "s"):
        err = refused(capsys, "bench", "--suite", str(tmp_path / "t.toml"), "--out", str(out))
        assert len(err.strip().splitlines()) == 1 and "--out" in err


def test_symlinked_lock_and_tables_are_not_followed(tmp_path, capsys):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    st = write_store(tmp_path / "s", rows3(), suite=SUITE, problems=PROBLEMS)
    (st / schema.LOCK).symlink_to(victim)
    with pytest.raises(UserError, match="symbolic link"):
        Store(st).lock()
    assert victim.read_text() == "precious\n"
    (st / schema.LOCK).unlink()
    # runs.csv a symlink: bench does not append through it, report does not read through it
    real = tmp_path / "elsewhere.csv"
    shutil.move(st / schema.RUNS_CSV, real)
    (st / schema.RUNS_CSV).symlink_to(real)
    before = real.read_bytes()
    with pytest.raises(UserError, match="expected a path inside"):  # points out of the store
        Store(st).lock()
    with pytest.raises(UserError, match="expected a path inside"):
        Store(st)._append(schema.RUNS_CSV, schema.RUN_COLUMNS, [row()])
    assert real.read_bytes() == before
    err = refused(capsys, "report", str(st))
    assert "symbolic link" in err
    # a symlink to a file inside the store is not followed either
    (st / schema.RUNS_CSV).unlink()
    shutil.move(real, st / "copy.csv")
    (st / schema.RUNS_CSV).symlink_to(st / "copy.csv")
    before = (st / "copy.csv").read_bytes()
    for call in (Store(st).lock, lambda: Store(st)._append(schema.RUNS_CSV, schema.RUN_COLUMNS, [row()])):
        with pytest.raises(UserError, match="symbolic link"):
            call()
    assert (st / "copy.csv").read_bytes() == before


@pytest.mark.parametrize("sub", [schema.RUNS_DIR, schema.INPUTS_DIR])
def test_symlinked_store_directories_that_leave_the_store_are_refused(tmp_path, sub):
    outside = tmp_path / "outside"
    outside.mkdir()
    st = Store(tmp_path / "s")
    st.make_dir()
    (st.dir / sub).symlink_to(outside, target_is_directory=True)
    r = row()
    with pytest.raises(UserError, match="expected a path inside"):
        if sub == schema.RUNS_DIR:
            st.record_run({"row": r, "result": {"x": 1}, "steps_csv": "k\n0\n"})
        else:
            st.snapshot("problems/lemniscate.toml", "id = 'x'\n")
    assert list(outside.iterdir()) == []
    assert not (st.dir / schema.RUNS_CSV).exists()  # no row without its files


def test_snapshot_and_record_names_never_leave_the_store(tmp_path):
    st = Store(tmp_path / "a" / "s")
    st.make_dir()
    st.snapshot("solvers/../../../sp/rti-proxqp.toml.toml", "x = 1\n")
    r = row(solver="../../../sp/rti-proxqp.toml")
    rec = st.record_run({"row": r, "result": {"x": 1}, "steps_csv": "k\n0\n"})
    made = _files(tmp_path)
    assert all(f.startswith("a/s/") for f in made), made
    assert rec["run_file"].startswith("runs/") and "/" not in rec["run_file"][len("runs/") :]


def test_run_config_with_an_escaping_solver_name_writes_only_inside_out(tmp_path, monkeypatch, capsys):
    pf = short_problem(tmp_path, duration=0.5, pid="lem-half")
    name = "x/../../somewhere/ESCAPED"
    import tomllib

    preset = tomllib.loads((ROOT / "solvers" / "ipopt.toml").read_text())
    import tomlkit

    preset["name"] = name
    dep = tmp_path / "dep" / "deployment.toml"
    dep.parent.mkdir()
    dep.write_text(
        tomlkit.dumps(
            {"schema_version": 1, "controller": "nominal-mpc", "solver": name, "overrides": {}, "preset": preset}
        )
    )
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    before = _files(tmp_path)
    rc = main(["run", str(pf), "--config", str(dep), "--out", "out"])
    created = _files(tmp_path) - before
    if rc == 2:  # the deployment's values may be refused outright; then nothing is written at all
        assert not created, created
        return
    assert rc == 0, capsys.readouterr().err
    assert created and all(f.startswith("a/b/out/") for f in created), created
    assert not (tmp_path / "somewhere").exists() and not (tmp_path / "a" / "somewhere").exists()


def test_typed_rows_match_the_column_tables():
    """RunRow / CrosscheckRow have exactly the schema's columns, in its order, with its types (None: empty),
    and RunKey / CrosscheckKey exactly its keys: a column or key field added to one and not the other fails."""
    import dataclasses
    import typing

    from mpcbench.harness.store import rows as R

    py = {"str": str, "int": int, "float": float, "bool": bool}
    for cls, cols in ((R.RunRow, schema.RUN_COLUMNS), (R.CrosscheckRow, schema.CROSSCHECK_COLUMNS)):
        assert [f.name for f in dataclasses.fields(cls)] == list(cols), cls.__name__
        hints = typing.get_type_hints(cls)
        assert {n: hints[n] for n in cols} == {n: typing.Optional[py[t]] for n, t in cols.items()}, cls.__name__
        assert all(f.default is None for f in dataclasses.fields(cls))
    assert R.RunKey._fields == schema.KEY
    assert R.CrosscheckKey._fields == schema.CROSSCHECK_KEY
    assert set(schema.KEY) <= set(schema.RUN_COLUMNS) and set(schema.CROSSCHECK_KEY) <= set(schema.CROSSCHECK_COLUMNS)
    with pytest.raises(TypeError):
        R.RunRow.of({"pos_rmse": 0.1, "no_such_column": 1})  # a column the record lacks is refused


def test_typed_rows_are_generated_from_the_schema():
    """rows.py's field blocks are what `tools/gen_rows.py` writes from the schema's tables (a column added to
    `schema.RUN_COLUMNS` and not regenerated fails here), and the generator writes a changed table's field."""
    import importlib.util

    root = Path(__file__).resolve().parents[2]
    spec = importlib.util.spec_from_file_location("gen_rows", root / "tools" / "gen_rows.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    text = gen.ROWS.read_text(encoding="utf-8")
    assert gen.render(text) == text, "run: python tools/gen_rows.py"
    stale = "\n".join(ln for ln in text.split("\n") if not ln.startswith("    role: "))  # a field dropped by hand
    assert stale != text and gen.render(stale) == text
    with pytest.raises(ValueError, match="generated: RunRow"):
        gen.render(text.replace("# <generated: RunRow>", "# generated RunRow"))


def test_reader_returns_typed_records(store):
    """load_store and read_table hand out records: attributes typed as the column table says, the key a
    RunKey equal to the tuple `schema.latest` keys by; the mapping view reads the same values."""
    from mpcbench.harness.store.rows import CrosscheckRow, RunKey, RunRow

    st = load_store(store, warn=lambda line: None)
    assert st.runs and all(isinstance(r, RunRow) for r in st.runs + st.all_runs)
    assert all(isinstance(x, CrosscheckRow) for x in st.crosschecks)
    r = next(r for r in st.runs if r.run_status == "done")
    assert isinstance(r.pos_rmse, float) and isinstance(r.gp_seed, int) and isinstance(r.timed, bool)
    assert r.rt_policy is None  # an empty cell reads as None
    assert r.key == tuple(r.get(k) for k in schema.KEY) and isinstance(r.key, RunKey)
    assert r["pos_rmse"] == r.pos_rmse and dict(r) == r.as_dict()
    assert r.replace(pos_rmse=1.0).pos_rmse == 1.0 and r.pos_rmse != 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.pos_rmse = 2.0  # type: ignore[misc]
    table = store_check.read_table(store / schema.RUNS_CSV, schema.RUN_COLUMNS)
    assert [x.as_dict() for x in table] == [x.as_dict() for x in st.all_runs]
