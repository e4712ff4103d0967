"""The speed targets and the harness columns behind them: synthetic stores with hand-computed
ratios, the appended runs.csv columns (round trip, old stores), the suite keys, one real cell."""

import csv
import json
import os

import pytest

from mpcbench.cli.main import main
from mpcbench.harness.run import cells
from mpcbench.harness.plan import expand
from mpcbench.harness.store import schema
from mpcbench.harness.store import check as store_check
from mpcbench.harness.plan import suites
from mpcbench.studies import speed_targets as sp
from mpcbench.harness.store.writer import Store
from storegen import row, write_store, xc_row

RUN1, RUN2 = "20260101T000000Z-1", "20260102T000000Z-2"
REPS = 10


def _t(k: int) -> str:
    return f"2026-01-01T00:{k // 60:02d}:{k % 60:02d}Z"


def speed_row(solver, N, med, r, k, run_id=RUN1, **kw):
    """One made-up row at M = 20: per-step median ``med`` [ms] at horizon ``N``, repeat ``r``, started ``k`` s in."""
    ov = "{}" if N == 5 else json.dumps({"N": N})
    return row(
        "lemniscate",
        "offline-gp-mpc",
        solver,
        20,
        repeat=r,
        overrides=ov,
        run_id=run_id,
        solve_time_ms_median=med,
        cycle_ms_median=med,
        started_at=_t(k),
        **kw,
    )


def speed_rows(acados=True, run_id=RUN1):
    """Made-up per-step medians [ms] at M = 20, 10 repeats; the hand-computed ratios are in the test."""
    rows = []
    clock = [0]

    def add(solver, N, med, r, **kw):
        clock[0] += 3
        kw.setdefault(
            "compiled", not solver.startswith("ipopt-plain") and solver not in ("ipopt-interp", "ipopt-stages")
        )
        rows.append(speed_row(solver, N, med, r, clock[0], run_id, **kw))

    for r in range(REPS):
        add("rti-daqp", 5, 0.30 + 0.01 * r, r, split_linearize_ms=0.1, split_qp_build_ms=0.05, split_qp_solve_ms=0.05)
        add("rti-proxqp", 5, 0.5, r)
        add("rti-clarabel", 5, 0.1, r, failures=3)  # faster, but failed steps: never "fastest"
        add("sqp-daqp", 5, 0.7, r)
        add("sqp-proxqp", 5, 0.5, r)  # faster, but its cross-check fails
        for name, med in (
            ("ipopt-plain-cold", 20.0),
            ("ipopt-plain", 10.0 + r),
            ("ipopt-plain-adaptive-mu", 6.0),
            ("ipopt-interp", 5.0),
            ("ipopt-stages", 4.0),
            ("ipopt", 2.5),
        ):
            add(name, 5, med, r)
        add("rti-hpipm", 20, 0.5 + 0.01 * r, r)
        add(
            "rti-hpipm",
            40,
            1.0 + 0.1 * r,
            r,
            compile_cache="miss" if r == 0 else "hit",
            setup_s=12.0 if r == 0 else 2.0,
        )
        if acados:
            add("acados-rti", 5, 1.4, r, peer_solve_ms_median=0.30, peer_step_ms_median=0.6)
            add("acados-rti-speed", 5, 1.3, r, peer_solve_ms_median=0.25, peer_step_ms_median=0.5)
            add("acados-rti-qpoases", 5, 1.2, r, peer_solve_ms_median=0.20, peer_step_ms_median=0.4)  # fails its check
            add("acados-rti", 20, 1.9, r, peer_solve_ms_median=0.5, peer_step_ms_median=0.9)
            add("acados-rti", 40, 2.5, r, peer_solve_ms_median=1.2, peer_step_ms_median=1.6)
            add(
                "acados-sqp",
                5,
                2.0,
                r,
                peer_solve_ms_median=0.8,
                peer_step_ms_median=1.1,
                statuses=json.dumps({"optimal": 190, "max_iter": 10}),
            )
        else:
            add(
                "acados-rti",
                5,
                None,
                r,
                run_status="unavailable",
                error="solver preset 'acados-rti' is unavailable: run mpcbench peers install acados",
            )
    return rows


def speed_xc(run_id=RUN1):
    out = [
        xc_row(preset="ipopt", verdict="reference", run_id=run_id),
        xc_row(preset="sqp-proxqp", verdict="fail", reason="max |du0| 0.5 N > 0.012 N", run_id=run_id),
        xc_row(preset="sqp-daqp", verdict="pass", run_id=run_id),
        xc_row(preset="ipopt-plain", verdict="pass", run_id=run_id),
        xc_row(preset="acados-rti", verdict="reported", run_id=run_id),
        xc_row(preset="acados-rti-speed", verdict="reported", run_id=run_id),
        xc_row(preset="acados-rti-qpoases", verdict="fail", reason="u0 differs", run_id=run_id),
        xc_row(preset="acados-sqp", verdict="pass", run_id=run_id),
    ]
    for N in (20, 40):
        out.append(xc_row(preset="acados-rti", verdict="reported", run_id=run_id, overrides=json.dumps({"N": N})))
    return out


def by_name(res):
    return {tid: t for (tid, _), t in zip(sp.TARGETS, res["targets"])}


def test_median_interval_from_order_statistics():
    # n = 10: k = 2 is the largest with 1 - 2 (C(10,0) + C(10,1)) / 2^10 >= 0.95
    ci, cov = sp.median_interval(list(range(10, 0, -1)))
    assert ci == (2.0, 9.0) and cov == pytest.approx(1 - 2 * 11 / 1024)
    ci, cov = sp.median_interval([3, 1, 2, 6, 5, 4])  # n = 6: only the range, 1 - 2 / 64
    assert ci == (1.0, 6.0) and cov == pytest.approx(1 - 2 / 64)
    ci, cov = sp.median_interval([1, 2, 3, 4, 5])  # n = 5: the range covers 93.75 % < 95 %: none
    assert ci is None and cov == pytest.approx(1 - 2 / 32)
    st = sp.summarize([1.0, 1.1, 1.2, 1.3, 1.4, 1.6], list(range(6)))
    assert sp.decide(st, 1.5) == "not shown" and sp.decide(st, 1.6) == "shown" and sp.decide(st, 0.9) == "missed"
    assert sp.decide(st, 1.7, ">=") == "missed" and sp.decide(st, 0.95, ">=") == "shown"
    assert sp.decide(sp.summarize([0.5] * 5, list(range(5))), 1.0) == "not shown"  # too few repeats for any verdict
    # decided after 6: from 6 repeats on the interval stays below the limit
    assert sp.decided_after([0.5] * 9, 1.0) == 6 and sp.decided_after([1.0, 2.0] * 5, 1.5) is None


def test_pairs_rows_by_repeat_never_across_runs():
    a = [row(solver="rti-daqp", repeat=k, run_id=RUN1, solve_time_ms_median=v) for k, v in enumerate((1.0, 2.0, 3.0))]
    b = [
        row(solver="acados-rti", repeat=k, run_id=RUN1, peer_solve_ms_median=v)
        for k, v in ((1, 4.0), (2, 1.0), (3, 9.0))
    ]
    # repeats 1 and 2 are paired: 2/4 and 3/1 -> median 1.75; the ratio of medians (2.0 / 4.0) would be 0.5
    st = sp.paired_ratio(a, b, "solve_time_ms_median", "peer_solve_ms_median")
    assert st.repeats == [1, 2] and st.ratios == [0.5, 3.0] and st.median == pytest.approx(1.75)
    b2 = [dict(r, run_id=RUN2) for r in b]
    with pytest.raises(sp.NotPaired, match="only rows of one run"):
        sp.pair_rows(a, b2)
    with pytest.raises(sp.NotPaired, match="repeat 1 twice"):
        sp.pair_rows(a, b + [b[0]])


def test_targets_hand_computed():
    res = sp.speed_targets(speed_rows(), speed_xc())
    t = by_name(res)
    # N = 5: rti-daqp (rti-clarabel has failed steps) / acados-rti-speed 0.25 ms (acados-rti-qpoases is faster but
    # fails its cross-check): per repeat (0.30 + 0.01 r) / 0.25 = 1.20 .. 1.56; interval x(2), x(9) = 1.24, 1.52
    r5 = t["rti_N5"]
    assert r5.measured.startswith("rti-daqp 0.345 ms / acados-rti-speed time_tot 0.250 ms")
    assert r5.stats.ci == pytest.approx((1.24, 1.52)) and r5.stats.median == pytest.approx(1.38)
    assert r5.verdict == "missed" and r5.decided_after == 6 and r5.run_id == RUN1
    # N = 20: (0.5 + 0.01 r) / 0.5 = 1.00 .. 1.18, interval 1.02 .. 1.16 > 1.0
    assert t["rti_N20"].verdict == "missed" and t["rti_N20"].stats.ci == pytest.approx((1.02, 1.16))
    # N = 40: (1.0 + 0.1 r) / 1.2 = 0.833 .. 1.583, interval 1.1 / 1.2 .. 1.8 / 1.2 straddles 1.0
    assert t["rti_N40"].verdict == "not shown" and t["rti_N40"].stats.ci == pytest.approx((1.1 / 1.2, 1.5))
    assert t["rti_N40"].decided_after is None
    # SQP: sqp-daqp (sqp-proxqp fails its cross-check) 0.7 / acados-sqp 0.8 = 0.875 every repeat <= 1.0
    assert t["sqp"].verdict == "shown" and t["sqp"].stats.median == pytest.approx(0.875)
    assert t["sqp"].measured.startswith("sqp-daqp 0.700 ms / acados-sqp") and "max_iter 100" in t["sqp"].note
    # whole step / C core (0.1 + 0.05 + 0.05): 1.5 .. 1.95, interval 1.55 .. 1.9 > 1.15
    assert t["core"].verdict == "missed" and t["core"].stats.ci == pytest.approx((1.55, 1.9))
    # the fixed cost: the fastest RTI at N = 40 (rti-hpipm) has rows at two horizons only
    assert t["fixed"].verdict.startswith("not measured") and "three or more" in t["fixed"].verdict
    assert t["setup_N40"].value == 12.0 and t["setup_N40"].verdict == "shown" and "rti-hpipm" in t["setup_N40"].measured
    # ipopt-plain (10 + r) / 2.5 = 4.0 .. 7.6: interval 4.4 .. 7.2 >= 3
    assert t["ipopt"].verdict == "shown" and t["ipopt"].stats.ci == pytest.approx((4.4, 7.2))
    assert all(x.run_id == RUN1 for x in t.values() if x.tid != "fixed")
    lad = res["ladder"]
    assert [g.preset for g in lad.rungs] == [n for n, _, _ in sp.IPOPT_LADDER]
    ratios = {g.preset: g.stats.median for g in lad.rungs if g.stats}
    # per repeat 20 / (10 + r): the median of the ratios (20/14 + 20/15) / 2, not 20 / 14.5 (a ratio of medians)
    assert ratios == pytest.approx(
        {
            "ipopt-plain": (20 / 14 + 20 / 15) / 2,
            "ipopt-plain-adaptive-mu": 14.5 / 6,
            "ipopt-interp": 6 / 5,
            "ipopt-stages": 5 / 4,
            "ipopt": 4 / 2.5,
        }
    )
    assert lad.total.median == pytest.approx(14.5 / 2.5)


def test_a_busy_repeat_is_left_out_not_held_against_the_preset():
    # repeat 9 of rti-daqp at N = 5 timed busy: rti-daqp stays the fastest RTI, paired over the 9 quiet repeats
    # (r = 0..8: (0.30 + 0.01 r) / 0.25 = 1.20 .. 1.52, median 1.36); a row not done still disqualifies it
    rows = [
        dict(r, busy=True) if (r["solver"], r["overrides"], r["repeat"]) == ("rti-daqp", "{}", 9) else r
        for r in speed_rows()
    ]
    r5 = by_name(sp.speed_targets(rows, speed_xc()))["rti_N5"]
    assert r5.measured.startswith("rti-daqp") and len(r5.stats.repeats) == 9
    assert r5.stats.median == pytest.approx(1.36)
    rows = [
        dict(r, run_status="error") if (r["solver"], r["overrides"], r["repeat"]) == ("rti-daqp", "{}", 9) else r
        for r in speed_rows()
    ]
    r5 = by_name(sp.speed_targets(rows, speed_xc()))["rti_N5"]
    assert not r5.measured.startswith("rti-daqp")  # rti-proxqp (0.5 ms) is the fastest clean one


def test_missing_acados_is_not_measured_never_shown():
    t = by_name(sp.speed_targets(speed_rows(acados=False), speed_xc()))
    v = t["rti_N5"].verdict
    assert v.startswith("not measured: no acados-rti* preset usable at N = 5") and "peers install acados" in v, v
    assert t["rti_N5"].stats is None
    assert t["rti_N20"].verdict == f"not measured: no acados-rti* row at N = 20 in run {RUN1}"
    assert t["sqp"].verdict.startswith("not measured: no acados-sqp* row at N = 5")
    assert t["ipopt"].verdict == "shown" and t["core"].verdict == "missed"  # what does not need the peer still is


def test_each_target_from_the_latest_run_that_gives_it():
    rows = speed_rows()
    # a later run measured only ipopt and ipopt-plain (paired): the ipopt target comes from it, the others cannot
    for k in range(REPS):
        rows.append(row(solver="ipopt", repeat=k, run_id=RUN2, solve_time_ms_median=2.0))
        rows.append(row(solver="ipopt-plain", repeat=k, run_id=RUN2, solve_time_ms_median=5.0))
    res = sp.speed_targets(rows, speed_xc())
    t = by_name(res)
    assert res["runs"] == [RUN2, RUN1]
    assert (
        t["ipopt"].run_id == RUN2 and t["ipopt"].stats.median == pytest.approx(2.5) and t["ipopt"].verdict == "missed"
    )
    assert t["rti_N5"].run_id == RUN1
    assert sp.speed_targets([row("lemniscate", "nominal-mpc", "ipopt", None)], []) is None  # not the configuration


def test_unpaired_rows_across_runs_are_never_a_ratio():
    rows = [r for r in speed_rows() if r["solver"] != "acados-rti-speed" and r["solver"] != "acados-rti-qpoases"]
    rows = [dict(r, run_id=RUN2) if r["solver"] == "acados-rti" else r for r in rows]  # the peer in another run
    t = by_name(sp.speed_targets(rows, speed_xc()))
    assert t["rti_N5"].verdict.startswith("not measured:") and t["rti_N5"].stats is None


def test_report_section_renders_from_the_store(tmp_path):
    st = write_store(tmp_path / "s", speed_rows(), crosschecks=speed_xc(), presets=("ipopt", "rti-daqp"))
    assert main(["report", str(st)]) == 0
    md = (st / "report.md").read_text()
    sec = md[md.index("## Speed targets") : md.index("## Reliability")]
    assert (
        "| fastest RTI whole step / best acados RTI time_tot, N = 20 | rti-hpipm 0.545 ms / acados-rti time_tot "
        "0.500 ms (medians over repeats) | 1.09x | 1.00-1.18x | 1.02-1.16x | 10 | after 9 of 10 |"
    ) in sec
    assert f"| <= 1x | shown | {RUN1} |" in sec and "| <= 1x | not shown |" in sec and "| <= 1x | missed |" in sec
    assert "| <= 0.8x | missed |" in sec and "| <= 1.15x | missed |" in sec
    assert "| ipopt-plain-adaptive-mu | mu strategy: monotone -> adaptive | 6.000 ms | 2.42x |" in sec
    assert "| acados time_tot | acados worker step | acados pipe-inclusive |" in sec
    assert "| acados-rti-speed | 5 | 10/10 | - | 0.250 ms | 0.500 ms | 1.300 ms | - | reported |" in sec
    first = md
    (st / "report.md").unlink()
    assert main(["report", str(st)]) == 0 and (st / "report.md").read_text() == first  # byte-stable


def test_expansion_pairs_and_rotates_the_presets(tmp_path):
    body = (
        'id = "rot"\nproblems = ["lemniscate"]\ncontrollers = ["offline-gp-mpc"]\n'
        'solvers = ["rti-daqp", "rti-osqp", "ipopt"]\nsupport_sizes = [10, 20]\nrepeats = 4\ntiming = false\n'
        "[overrides]\nduration = [0.5]\n"
    )
    f = tmp_path / "rot.toml"
    f.write_text(body)
    cs, _, _ = expand.expand(suites.load_suite(str(f)))
    assert [c.run_order for c in cs] == list(range(24))
    got = [(c.repeat, c.support_size, c.preset) for c in cs]
    a, b, i = "rti-daqp", "rti-osqp", "ipopt"
    rot = {0: [a, b, i], 1: [b, i, a], 2: [i, a, b], 3: [a, b, i]}
    assert got == [(r, M, p) for r in range(4) for M in (10, 20) for p in rot[r]]
    assert [c.key[-1] for c in cs] == [c.repeat for c in cs]


OLD_COLUMNS = list(schema.RUN_COLUMNS_BY_VERSION[1])  # the header of the first stores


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
    assert "not measured: no rti-* row at N = 40 in run" in md  # the set-up target, without the horizon rows
    assert "has no split_linearize/qp_build/qp_solve medians" in md  # the core target, rows without the splits
    assert "Compiled hot path" not in md  # no table of dashes for a store without the columns


def test_old_header_is_upgraded_in_place_and_values_kept(tmp_path):
    rows = [row(solver="ipopt", M=20, run_id=RUN1, error='a "quoted", comma')]
    st = _write_old_store(tmp_path / "old", rows)
    before = store_check.read_table(st / schema.RUNS_CSV, schema.RUN_COLUMNS)
    done = Store(st).check_header()
    assert len(done) == 1 and "compiled" in done[0] and "peer_step_ms_p99" in done[0]
    with open(st / schema.RUNS_CSV, newline="") as fh:
        assert next(csv.reader(fh)) == list(schema.RUN_COLUMNS)
    after = store_check.read_table(st / schema.RUNS_CSV, schema.RUN_COLUMNS)
    assert [{k: r[k] for k in OLD_COLUMNS} for r in after] == [{k: r[k] for k in OLD_COLUMNS} for r in before]
    assert after == before  # the reader migrates in memory what the rewrite wrote
    assert after[0]["compiled"] is None and after[0]["setup_warm_s"] is None
    assert before[0]["condition"] == after[0]["condition"] == "ideal"  # old rows read as the ideal condition
    assert Store(st).check_header() == []  # idempotent
    (st / schema.RUNS_CSV).write_text("schema_version,suite\n1,x\n")  # not a prefix of v1's columns: refused
    from mpcbench.errors import UserError

    with pytest.raises(UserError, match="different header"):
        Store(st).check_header()


def test_new_columns_round_trip(tmp_path):
    r = row(
        run_id=RUN1,
        compiled=True,
        compile_cache="miss",
        compile_s=7.25,
        compile_reason=None,
        compile_cache_dir="/x/compile-cache",
        setup_warm_s=0.75,
        split_prepare_ms=0.5,
        split_feedback_ms=0.25,
        feedback_ms_p99=0.375,
        peer_solve_ms_median=0.125,
        peer_step_ms_median=0.3,
        peer_step_ms_p99=0.5,
    )
    st = Store(tmp_path / "s")
    st.record_run({"row": r, "result": {}, "steps_csv": None})
    back = st.rows()[0]
    for c in schema.APPENDED_RUN_COLUMNS:
        assert back[c] == r[c], c
    assert back["compiled"] is True and isinstance(back["compile_s"], float)


def test_peer_times_from_controller_records():
    recs = [{"t_acados_time_tot": 9.0, "t_peer_python": 9.0}] + [
        {"t_acados_time_tot": a * 1e-3, "t_peer_python": b * 1e-3} for a, b in ((0.1, 0.3), (0.2, 0.2), (0.3, 0.5))
    ]
    got = cells._peer_times(recs)  # k = 0 left out, as every other median
    assert got["solve_ms_median"] == pytest.approx(0.2) and got["step_ms_median"] == pytest.approx(0.4)
    assert got["steps"] == 3 and cells._peer_times([{"t_linearize": 1.0}] * 3) == {}


# ---- suite keys --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "body,fragment",
    [
        ('compile_cache = "privat"\n', 'compile_cache: expected "shared"'),
        ('compile_cache = "privat"\n', "did you mean 'private'?"),
        ("compile_cache = true\n", "compile_cache: expected"),
        ('setup_warm = "yes"\n', "setup_warm: expected true or false"),
        ('compile_cahe = "private"\n', "compile_cahe: expected no such key (did you mean 'compile_cache'?)"),
    ],
)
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
    assert s.problems == ["lemniscate"] and s.controllers == ["offline-gp-mpc"] and s.support_sizes == [sp.M_AT]
    assert set(s.overrides) <= sp.ALLOWED_OVERRIDES
    assert s.overrides == {"horizon": [5, 10, 20, 40]}  # the horizon sweep
    assert {"ipopt", "ipopt-plain", sp.ACADOS_RTI, sp.ACADOS_SQP} <= set(s.solvers)
    assert {n for n, _, _ in sp.IPOPT_LADDER} <= set(s.solvers)  # the whole ladder, measured
    assert any(n.startswith("rti-") for n in s.solvers) and any(n.startswith("sqp-") for n in s.solvers)
    assert sp.MIN_REPEATS <= s.repeats <= 10
    cs, _, checks = expand.expand(s)
    assert all(c.compile_cache == "private" and c.setup_warm for c in cs)
    assert checks and all(c.support_size == sp.M_AT for c in checks)
    # above N = 5: every RTI preset and every acados RTI variant (the RTI targets compare against the fastest
    # passing one at each N); the SQP presets and the ladder only at N = 5, where their targets are
    long = {c.preset for c in cs if c.overrides["horizon"] != 5}
    assert long == {c.preset for c in cs if c.preset.startswith(("rti-", "acados-rti"))}
    assert "rti-daqp-c" in long and "acados-rti-discrete-cython" in long
    assert suites.load_suite("quick").compile_cache == "shared" and not suites.load_suite("quick").setup_warm


def test_private_cache_reaches_every_cell_and_crosscheck(tmp_path):
    from concurrent.futures import Future

    from mpcbench.harness.run.runner import run_bench

    seen = []

    class Capture:
        max_in_flight = 1

        def submit(self, fn, spec):
            seen.append(spec)
            f = Future()
            f.set_result(
                cells.failed(spec, "error", "captured") if fn is cells.run_cell else {"rows": [], "record": {}}
            )
            return f

    body = (
        'id = "priv"\nproblems = ["lemniscate"]\ncontrollers = ["nominal-mpc"]\nsolvers = ["rti-osqp"]\n'
        'timing = false\ncrosscheck = true\ncompile_cache = "private"\n[overrides]\nduration = [0.5]\n'
    )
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
        return {
            "compiled": True,
            "cache": "miss" if first else "hit",
            "compile_s": 3.5 if first else 0.0,
            "reason": None,
            "library": "/lib/x.so",
        }

    monkeypatch.setattr(BACKENDS["sqp"], "compile_info", fake)
    monkeypatch.delenv("MPCBENCH_COMPILE_CACHE", raising=False)
    body = (
        'id = "one"\nproblems = ["lemniscate"]\ncontrollers = ["nominal-mpc"]\nsolvers = ["rti-osqp"]\n'
        "timing = false\nsetup_warm = true\n[overrides]\nduration = [0.5]\n"
    )
    s = suites.parse_suite(__import__("tomllib").loads(body), "<one>", body)
    (spec,), _, _ = expand.expand(s)
    spec = spec.replace(compile_cache_dir=str(tmp_path / "cc"), repeat=0)
    seen_env = []
    real = cells._compile_record
    monkeypatch.setattr(
        cells, "_compile_record", lambda ctl: seen_env.append(os.environ.get("MPCBENCH_COMPILE_CACHE")) or real(ctl)
    )
    out = cells.execute(spec, in_child=False)
    r = out.row
    assert r["run_status"] == "done", r["error"]
    assert (r["compiled"], r["compile_cache"], r["compile_s"], r["compile_cache_dir"]) == (
        True,
        "miss",
        3.5,
        str(tmp_path / "cc"),
    )
    assert r["setup_warm_s"] is not None and r["setup_warm_s"] > 0
    info = out.result["settings"]["compile_info"]
    assert info["cache"] == "miss" and info["warm"]["cache"] == "hit" and info["library"] == "/lib/x.so"
    assert seen_env == [str(tmp_path / "cc")] * 2 and "MPCBENCH_COMPILE_CACHE" not in os.environ
    assert r["split_prepare_ms"] > 0 and r["split_feedback_ms"] > 0  # RTI reports its split
    assert r["peer_solve_ms_median"] is None  # not an acados row
    assert out.result["harness"]["cell"]["run_order"] == 0 and out.result["harness"]["cell"]["repeat"] == 0


def test_exported_library_beside_the_python_driven_step_and_acados(tmp_path):
    """An exported controller's rows (preset exported-*) are shown beside rti-daqp's whole step and the admitted
    acados RTI variant's time_tot, paired per repeat (hand-computed); a compared preset without rows says why;
    the targets do not change (exported-* is not an rti-* candidate)."""
    rows = speed_rows()
    for r in range(REPS):
        rows.append(
            row(
                "lemniscate",
                "offline-gp-mpc",
                "exported-offline",
                20,
                repeat=r,
                overrides="{}",
                run_id=RUN1,
                solve_time_ms_median=0.15,
                cycle_ms_median=0.15,
                started_at=_t(2000 + r),
            )
        )
    xc = speed_xc() + [xc_row(preset="exported-offline", verdict="pass", run_id=RUN1)]
    res = sp.speed_targets(rows, xc)
    assert [t.verdict for t in res["targets"]] == [
        t.verdict for t in sp.speed_targets(speed_rows(), speed_xc())["targets"]
    ]
    got = {(b.other, b.what): b for b in res["exported"]}
    assert set(got) == {
        ("rti-daqp-c", "whole step"),
        ("rti-hpipm-c", "whole step"),
        ("rti-daqp", "whole step"),
        ("acados-rti-speed", "acados time_tot"),
    }
    # per repeat 0.15 / (0.30 + 0.01 r): the median of the ten ratios is (0.15 / 0.34 + 0.15 / 0.35) / 2
    d = got[("rti-daqp", "whole step")]
    assert d.step_ms == 0.15 and d.stats.median == pytest.approx((0.15 / 0.34 + 0.15 / 0.35) / 2)
    assert got[("acados-rti-speed", "acados time_tot")].stats.median == pytest.approx(0.6)  # 0.15 / 0.25
    assert (
        got[("rti-daqp-c", "whole step")].stats is None
        and "no rti-daqp-c row at N = 5" in got[("rti-daqp-c", "whole step")].why
    )
    st = write_store(tmp_path / "s", rows, crosschecks=xc, presets=("ipopt", "rti-daqp"))
    assert main(["report", str(st)]) == 0
    md = (st / "report.md").read_text()
    sec = md[md.index("## Speed targets") : md.index("## Reliability")]
    assert "The exported library (`mpcbench export`" in sec
    assert "| exported-offline | 5 | 10/10 | 0.150 ms | acados-rti-speed | acados time_tot | 0.250 ms | 0.60x |" in sec
    assert "| exported-offline | 5 | 10/10 | 0.150 ms | rti-daqp | whole step | 0.345 ms | 0.43x |" in sec


def test_fixed_cost_and_stage_costs_hand_computed():
    """The fixed-cost target and the per-stage table: rti-hpipm-c exactly linear per repeat, time = (0.020 +
    0.001 r) + 0.025 N ms at N = 5, 10, 20, 40; the intercepts 20 .. 29 us, their interval x(2), x(9) = 21 .. 28 us
    <= 30 us: shown; acados-rti 0.1 + 0.02 N (its time_tot): 20 us per stage, fixed 100 us."""
    rows, k = [], 0
    for r in range(REPS):
        for N in (5, 10, 20, 40):
            k += 3
            rows.append(speed_row("rti-hpipm-c", N, 0.020 + 0.001 * r + 0.025 * N, r, k))
            k += 3
            rows.append(speed_row("acados-rti", N, 9.0, r, k, peer_solve_ms_median=0.1 + 0.02 * N))
    xc = [
        xc_row(preset="acados-rti", verdict="reported", run_id=RUN1, overrides=json.dumps({"N": N}))
        for N in (10, 20, 40)
    ]
    xc.append(xc_row(preset="acados-rti", verdict="reported", run_id=RUN1))
    res = sp.speed_targets(rows, xc)
    t = by_name(res)["fixed"]
    assert t.stats.median == pytest.approx(0.0245) and t.stats.ci == pytest.approx((0.021, 0.028))
    assert t.verdict == "shown" and t.measured.startswith("rti-hpipm-c at N = 5, 10, 20, 40: fixed 24.5 us + 25.0 us")
    costs = {c.preset: c for c in res["stage_costs"]}
    assert costs["rti-hpipm-c"].per_stage_ms == pytest.approx(0.025)
    assert costs["rti-hpipm-c"].fixed_ms == pytest.approx(0.0245)  # the medians over repeats: 0.0245 + 0.025 N
    assert costs["acados-rti"].per_stage_ms == pytest.approx(0.02) and costs["acados-rti"].fixed_ms == pytest.approx(
        0.1
    )
