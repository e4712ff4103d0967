"""The speed targets and the harness columns behind them: synthetic stores with hand-computed
ratios, the appended runs.csv columns (round trip, old stores), the suite keys, one real cell."""
import csv
import json
import os

import pytest

from mpcbench.cli.main import main
from mpcbench.harness import cells, expand, schema, suites
from mpcbench.harness import speed_targets as sp
from mpcbench.harness.store import Store
from storegen import row, write_store, xc_row

RUN1, RUN2 = "20260101T000000Z-1", "20260102T000000Z-2"
PRESETS = ("ipopt", "ipopt-plain", "rti-proxqp", "rti-osqp", "rti-clarabel", "sqp-proxqp", "sqp-osqp",
           "acados-rti", "acados-sqp")
# made-up medians [ms] of the whole step at M = 20
RTI_LINE = {10: 1.0, 20: 1.1, 40: 1.5, 80: 1.9}       # rti-proxqp over M (not on a line: LS fit by hand below)


def speed_rows(acados=True):
    rows = []

    def add(solver, M, med, **kw):
        kw.setdefault("compiled", not solver.startswith("ipopt-plain"))
        rows.append(row("lemniscate", "offline-gp-mpc", solver, M, run_id=RUN1, solve_time_ms_median=med,
                        cycle_ms_median=med, **kw))
    for M, med in RTI_LINE.items():
        add("rti-proxqp", M, med, solve_time_ms_p99=2.0 if M == 20 else 2 * med, compile_cache="miss",
            setup_s=12.0, setup_warm_s=0.5, compile_s=8.0, split_prepare_ms=0.7 if M == 20 else None,
            split_feedback_ms=0.4 if M == 20 else None, feedback_ms_p99=0.6 if M == 20 else None)
    add("rti-osqp", 20, 1.3, compile_cache="hit", setup_s=3.0, setup_warm_s=1.5)
    add("rti-clarabel", 20, 0.9, failures=3, compile_cache="hit")            # faster, but failed steps: not "fastest"
    add("sqp-proxqp", 20, 3.0, compile_cache="miss", setup_s=31.0, setup_warm_s=1.0)   # faster, cross-check fails
    add("sqp-osqp", 20, 4.0, compile_cache="hit")
    add("ipopt", 20, 5.0, compile_cache="hit")
    add("ipopt-plain", 20, 20.0, compile_reason="interpreted (backend has no compiled path)", setup_warm_s=9.0)
    if acados:
        add("acados-rti", 20, 2.0, peer_solve_ms_median=0.5, peer_step_ms_median=1.25, compile_cache="hit")
        add("acados-sqp", 20, 3.5, peer_solve_ms_median=2.0, peer_step_ms_median=2.6, compile_cache="hit",
            statuses=json.dumps({"optimal": 190, "max_iter": 10}))
    else:
        rows.append(row("lemniscate", "offline-gp-mpc", "acados-rti", 20, run_id=RUN1, run_status="unavailable",
                        error="solver preset 'acados-rti' is unavailable: run mpcbench peers install acados",
                        solve_time_ms_median=None))
    return rows


def speed_xc():
    return [xc_row(preset="ipopt", verdict="reference", run_id=RUN1),
            xc_row(preset="sqp-proxqp", verdict="fail", reason="max |du0| 0.5 N > 0.012 N", run_id=RUN1),
            xc_row(preset="sqp-osqp", verdict="pass", run_id=RUN1),
            xc_row(preset="ipopt-plain", verdict="pass", run_id=RUN1),
            xc_row(preset="rti-proxqp", verdict="reported", run_id=RUN1)]


def by_name(res):
    return {tid: t for (tid, _, _), t in zip(sp.TARGETS, res["targets"])}


def test_targets_hand_computed():
    t = by_name(sp.speed_targets(speed_rows(), speed_xc()))
    # fastest RTI: rti-proxqp 1.1 ms (rti-clarabel 0.9 ms had failed steps, rti-osqp 1.3 ms is slower)
    assert t["rti_solve"].ratio == pytest.approx(1.1 / 0.5) and t["rti_solve"].verdict == "missed"
    assert "rti-proxqp 1.100 ms / acados-rti 0.500 ms" == t["rti_solve"].measured
    assert t["rti_step"].ratio == pytest.approx(1.1 / 1.25) and t["rti_step"].verdict == "met"
    assert t["rti_tail"].ratio == pytest.approx(2.0 / 1.1) and t["rti_tail"].verdict == "met"
    assert "feedback phase (x_k known -> u_k): median 0.400 ms, p99 0.600 ms" in t["rti_tail"].note
    # fastest converged SQP: sqp-osqp (sqp-proxqp is faster but fails its cross-check): 4.0 / 2.0
    assert t["sqp"].ratio == pytest.approx(2.0) and t["sqp"].verdict == "missed"
    assert t["sqp"].measured.startswith("sqp-osqp") and "max_iter 10" in t["sqp"].note
    assert t["sqp_check"].verdict == "met" and "sqp-proxqp fail" in t["sqp_check"].measured
    assert t["ipopt"].ratio == pytest.approx(4.0) and t["ipopt"].verdict == "met"
    assert t["ipopt_check"].verdict == "met"
    # slope by hand: x - 37.5 = (-27.5, -17.5, 2.5, 42.5), y - 1.375 = (-.375, -.275, .125, .525):
    # Sxy = 37.75, Sxx = 2875 -> 13.1304 us/point, intercept 1.375 - 0.0131304 * 37.5 = 0.88261 ms
    assert t["slope"].ratio == pytest.approx(1e3 * 37.75 / 2875) and t["slope"].verdict == "missed"
    assert "0.883 ms + 13.13 us x M" in t["slope"].measured
    # set-up: the rows that missed the cache: rti-proxqp 12 s (x4), sqp-proxqp 31 s -> 31 > 30
    assert t["setup_cold"].ratio == 31.0 and t["setup_cold"].verdict == "missed"
    assert "sqp-proxqp M = 20" in t["setup_cold"].measured
    # warm: compiled rows only (ipopt-plain's 9 s is interpreted): max 1.5 s
    assert t["setup_warm"].ratio == 1.5 and t["setup_warm"].verdict == "met"
    assert all(x.run_id == RUN1 for x in t.values())


def test_fit_line_recovers_known_points():
    a, b = sp.fit_line([10, 20, 40, 80], [0.5 + 0.004 * m for m in (10, 20, 40, 80)])
    assert a == pytest.approx(0.5) and b == pytest.approx(0.004)


def test_missing_acados_is_not_measured_never_a_pass():
    t = by_name(sp.speed_targets(speed_rows(acados=False), speed_xc()))
    for tid in ("rti_solve", "rti_step"):
        assert t[tid].verdict.startswith("not measured: acados-rti at M = 20 is unavailable"), t[tid].verdict
        assert "mpcbench peers install acados" in t[tid].verdict and t[tid].ratio is None
    assert t["sqp"].verdict == f"not measured: no acados-sqp row at M = 20 in run {RUN1}"
    assert t["ipopt"].verdict == "met"       # what does not need the peer is still measured


def test_each_target_from_the_latest_run_that_gives_it():
    rows = speed_rows()
    # a later run re-measured rti-proxqp at M = 20 only: the tail target comes from it, the acados ratio cannot
    rows.append(row("lemniscate", "offline-gp-mpc", "rti-proxqp", 20, run_id=RUN2, solve_time_ms_median=1.0,
                    solve_time_ms_p99=3.0))
    res = sp.speed_targets(rows, speed_xc())
    t = by_name(res)
    assert res["runs"] == [RUN2, RUN1]
    assert t["rti_tail"].run_id == RUN2 and t["rti_tail"].ratio == pytest.approx(3.0) and t["rti_tail"].verdict == "missed"
    assert t["rti_solve"].run_id == RUN1 and t["rti_solve"].ratio == pytest.approx(1.1 / 0.5)
    assert sp.speed_targets([row("lemniscate", "nominal-mpc", "ipopt", None)], []) is None   # not the configuration


def test_report_section_renders_from_the_store(tmp_path):
    st = write_store(tmp_path / "s", speed_rows(), crosschecks=speed_xc(), presets=("ipopt", "rti-proxqp"))
    assert main(["report", str(st)]) == 0
    md = (st / "report.md").read_text()
    sec = md[md.index("## Speed targets"):md.index("## Reliability")]
    assert f"| rti-proxqp 1.100 ms / acados-rti 0.500 ms | 2.20x | <= 1.5 | missed | {RUN1} |" in sec
    assert "| ipopt-plain 20.000 ms / ipopt 5.000 ms | 4.00x | >= 3 | met |" in sec
    assert "| 13.13 us/point | <= 10 us per support point | missed |" in sec
    assert f"Fastest RTI preset at M = 20: run {RUN1}: rti-proxqp." in sec
    # the compiled column and RTI's feedback latency in the timing tables
    assert "| set-up [s] | compiled |" in md and "| other | prepare | feedback | feedback p99 | GP refit |" in md
    assert "| offline-gp-mpc | rti-proxqp | 20 | - | - | - | - | - | 0.700 | 0.400 | 0.600 | - |" in md
    first = md
    (st / "report.md").unlink()
    assert main(["report", str(st)]) == 0 and (st / "report.md").read_text() == first   # byte-stable


OLD_COLUMNS = list(schema.RUN_COLUMNS_BY_VERSION[1])     # the header of the first stores


def _write_old_store(path, rows):
    """A store whose runs.csv has the columns from before the appended ones."""
    st = write_store(path, rows, crosschecks=[], presets=("ipopt",))
    with open(st / schema.RUNS_CSV, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(OLD_COLUMNS)
        for r in rows:
            w.writerow([schema.format_value(r.get(c)) for c in OLD_COLUMNS])
    return st


def test_old_store_without_the_new_columns_still_reports(tmp_path):
    rows = [row(solver="rti-proxqp", M=m, run_id=RUN1) for m in (10, 20)] + [row(solver="ipopt", M=20, run_id=RUN1)]
    st = _write_old_store(tmp_path / "old", rows)
    assert main(["report", str(st)]) == 0
    md = (st / "report.md").read_text()
    assert "no compiled row in run" in md and "rows from before them" in md
    assert "Compiled hot path" not in md          # no table of dashes for a store without the columns


def test_old_header_is_upgraded_in_place_and_values_kept(tmp_path):
    rows = [row(solver="ipopt", M=20, run_id=RUN1, error='a "quoted", comma')]
    st = _write_old_store(tmp_path / "old", rows)
    before = schema.read_table(st / schema.RUNS_CSV, schema.RUN_COLUMNS)
    done = Store(st).check_header()
    assert len(done) == 1 and "compiled" in done[0] and "peer_step_ms_p99" in done[0]
    with open(st / schema.RUNS_CSV, newline="") as fh:
        assert next(csv.reader(fh)) == list(schema.RUN_COLUMNS)
    after = schema.read_table(st / schema.RUNS_CSV, schema.RUN_COLUMNS)
    assert [{k: r[k] for k in OLD_COLUMNS} for r in after] == [{k: r[k] for k in OLD_COLUMNS} for r in before]
    assert after == before              # the reader migrates in memory what the rewrite wrote
    assert after[0]["compiled"] is None and after[0]["setup_warm_s"] is None
    assert before[0]["condition"] == after[0]["condition"] == "ideal"   # old rows read as the ideal condition
    assert Store(st).check_header() == []                       # idempotent
    (st / schema.RUNS_CSV).write_text("schema_version,suite\n1,x\n")   # not a prefix of v1's columns: refused
    from mpcbench.errors import UserError
    with pytest.raises(UserError, match="different header"):
        Store(st).check_header()


def test_new_columns_round_trip(tmp_path):
    r = row(run_id=RUN1, compiled=True, compile_cache="miss", compile_s=7.25, compile_reason=None,
            compile_cache_dir="/x/compile-cache", setup_warm_s=0.75, split_prepare_ms=0.5, split_feedback_ms=0.25,
            feedback_ms_p99=0.375, peer_solve_ms_median=0.125, peer_step_ms_median=0.3, peer_step_ms_p99=0.5)
    st = Store(tmp_path / "s")
    st.record_run({"row": r, "result": {}, "steps_csv": None})
    back = st.rows()[0]
    for c in schema.APPENDED_RUN_COLUMNS:
        assert back[c] == r[c], c
    assert back["compiled"] is True and isinstance(back["compile_s"], float)


def test_peer_times_from_controller_records():
    recs = [{"t_acados_time_tot": 9.0, "t_peer_python": 9.0}] + [
        {"t_acados_time_tot": a * 1e-3, "t_peer_python": b * 1e-3} for a, b in ((0.1, 0.3), (0.2, 0.2), (0.3, 0.5))]
    got = cells._peer_times(recs)                 # k = 0 left out, as every other median
    assert got["solve_ms_median"] == pytest.approx(0.2) and got["step_ms_median"] == pytest.approx(0.4)
    assert got["steps"] == 3 and cells._peer_times([{"t_linearize": 1.0}] * 3) == {}


# ---- suite keys --------------------------------------------------------------------------------------
@pytest.mark.parametrize("body,fragment", [
    ('compile_cache = "privat"\n', "compile_cache: expected \"shared\""),
    ('compile_cache = "privat"\n', "did you mean 'private'?"),
    ("compile_cache = true\n", "compile_cache: expected"),
    ('setup_warm = "yes"\n', "setup_warm: expected true or false"),
    ('compile_cahe = "private"\n', "compile_cahe: expected no such key (did you mean 'compile_cache'?)"),
])
def test_bad_compile_cache_key_is_one_line_naming_file_and_key(tmp_path, capsys, body, fragment):
    f = tmp_path / "bad.toml"
    f.write_text('id = "bad"\nproblems = ["lemniscate"]\ncontrollers = ["pid"]\n' + body)
    out = tmp_path / "store"
    code = main(["bench", "--suite", str(f), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and str(f) in err[0] and fragment in err[0], err
    assert not out.exists()


def test_speed_suite_measures_every_target():
    s = suites.load_suite("speed")
    assert s.compile_cache == "private" and s.setup_warm and s.timing and s.crosscheck and s.cores == 2
    assert s.problems == ["lemniscate"] and s.controllers == ["offline-gp-mpc"]
    assert s.overrides == {"horizon": [5, 10, 20, 40]}   # the horizon sweep; N > 5 at M = 20 only (exclude)
    assert set(s.support_sizes) == set(sp.SIZES) and sp.M_AT in s.support_sizes
    assert {"ipopt", "ipopt-plain", sp.ACADOS_RTI, sp.ACADOS_SQP} <= set(s.solvers)
    assert any(n.startswith("rti-") for n in s.solvers) and any(n.startswith("sqp-") for n in s.solvers)
    cs, _, checks = expand.expand(s)
    assert all(c["compile_cache"] == "private" and c["setup_warm"] for c in cs)
    assert {c["support_size"] for c in checks} == set(sp.SIZES)
    assert {c["support_size"] for c in cs if c["overrides"]["horizon"] != 5} == {20}
    assert suites.load_suite("quick").compile_cache == "shared" and not suites.load_suite("quick").setup_warm


def test_private_cache_reaches_every_cell_and_crosscheck(tmp_path):
    from concurrent.futures import Future

    from mpcbench.harness.runner import run_bench
    seen = []

    class Capture:
        max_in_flight = 1

        def submit(self, fn, spec):
            seen.append(spec)
            f = Future()
            f.set_result(cells.failed(spec, "error", "captured") if fn is cells.run_cell else
                         {"rows": [], "record": {}})
            return f
    body = ('id = "priv"\nproblems = ["lemniscate"]\ncontrollers = ["nominal-mpc"]\nsolvers = ["rti-osqp"]\n'
            'timing = false\ncrosscheck = true\ncompile_cache = "private"\n[overrides]\nduration = [0.5]\n')
    f = tmp_path / "priv.toml"
    f.write_text(body)
    out = tmp_path / "store"
    run_bench(suites.load_suite(str(f)), out, Capture(), echo=lambda *a, **k: None)
    want = str((out / "compile-cache").resolve())
    assert len(seen) == 2 and all(s["compile_cache_dir"] == want for s in seen)
    assert json.loads((out / "inputs" / "bench.json").read_text())["compile_cache_dir"] == want


def test_a_cell_records_compile_info_and_the_warm_setup(tmp_path, monkeypatch):
    """A real (short, untimed) cell: the row's compile columns are the backend's compile_info at the
    first set-up, the second set-up's in the JSON, the cache directory set only while the cell runs."""
    from mpcbench.backends import BACKENDS
    calls = []

    def fake(self):
        calls.append(self)
        first = len(calls) == 1
        return {"compiled": True, "cache": "miss" if first else "hit", "compile_s": 3.5 if first else 0.0,
                "reason": None, "library": "/lib/x.so"}
    monkeypatch.setattr(BACKENDS["sqp"], "compile_info", fake)
    monkeypatch.delenv("MPCBENCH_COMPILE_CACHE", raising=False)
    body = ('id = "one"\nproblems = ["lemniscate"]\ncontrollers = ["nominal-mpc"]\nsolvers = ["rti-osqp"]\n'
            'timing = false\nsetup_warm = true\n[overrides]\nduration = [0.5]\n')
    s = suites.parse_suite(__import__("tomllib").loads(body), "<one>", body)
    (spec,), _, _ = expand.expand(s)
    spec = dict(spec, compile_cache_dir=str(tmp_path / "cc"), repeat=0)
    seen_env = []
    real = cells._compile_record
    monkeypatch.setattr(cells, "_compile_record", lambda ctl: seen_env.append(os.environ.get(
        "MPCBENCH_COMPILE_CACHE")) or real(ctl))
    out = cells._execute(spec, in_child=False)
    r = out["row"]
    assert r["run_status"] == "done", r["error"]
    assert (r["compiled"], r["compile_cache"], r["compile_s"], r["compile_cache_dir"]) == (
        True, "miss", 3.5, str(tmp_path / "cc"))
    assert r["setup_warm_s"] is not None and r["setup_warm_s"] > 0
    info = out["result"]["settings"]["compile_info"]
    assert info["cache"] == "miss" and info["warm"]["cache"] == "hit" and info["library"] == "/lib/x.so"
    assert seen_env == [str(tmp_path / "cc")] * 2 and "MPCBENCH_COMPILE_CACHE" not in os.environ
    assert r["split_prepare_ms"] > 0 and r["split_feedback_ms"] > 0   # RTI reports its split
    assert r["peer_solve_ms_median"] is None   # not an acados row
