"""`mpcbench compare` as a regression gate: verdicts, exit codes, machine changes, outputs.

Synthetic stores (`storegen`, numbers chosen here) check each rule; one pair of real stores (a tiny
timed suite benched twice by the same code on the same machine) checks that the default thresholds
give no regression between them.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from mpcbench.cli.main import main
from mpcbench.harness.report import verdicts as V
from mpcbench.harness.report.verdicts import CELL
from mpcbench.harness.report.compare import compare
from storegen import row, write_store, xc_row

CONFIGS = [("offline-gp-mpc", "ipopt", 20), ("offline-gp-mpc", "sqp-osqp", 20), ("nominal-mpc", "rti-osqp", None)]


def _steps(rng, base: float, n: int = 400) -> np.ndarray:
    """Per-step cycle times [ms] of one repeat: gamma noise around ``base``, a slow run-level factor
    (the repeat's machine state) on top."""
    return base * float(rng.lognormal(0.0, 0.03)) * rng.gamma(30.0, 1 / 30.0, n)


def _rows(seed: int, repeats: int = 3, slow: dict | None = None, **per_cell) -> list[dict]:
    """Rows with cycle_ms_median / p99 computed from synthetic per-step samples; ``slow``: {config: factor}
    applied to every step of that configuration's repeats; ``per_cell``: {solver: {column: value}}."""
    rng = np.random.default_rng(seed)
    out = []
    for rep in range(repeats):
        for c, s, M in CONFIGS:
            base = {"ipopt": 8.0, "sqp-osqp": 5.0, "rti-osqp": 1.0}[s]
            steps = _steps(rng, base) * (slow or {}).get(s, 1.0)
            r = row(
                controller=c,
                solver=s,
                M=M,
                repeat=rep,
                cycle_ms_median=float(np.median(steps)),
                cycle_ms_p99=float(np.percentile(steps, 99)),
                cycle_ms_max=float(steps.max()),
                pos_rmse={"ipopt": 0.0100, "sqp-osqp": 0.0101, "rti-osqp": 0.0300}[s],
                cpu_s=9.8,
                wall_s=10.0,
            )
            r.update(per_cell.get(s, {}))
            out.append(r)
    return out


def _store(path, rows, crosschecks=None, machine=None):
    return write_store(path, rows, crosschecks=crosschecks, presets=("ipopt", "sqp-osqp", "rti-osqp"), machine=machine)


def _run(capsys, *argv):
    code = main(["compare", *map(str, argv)])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _verdict(res, solver, metric):
    c = next(c for c in res["cells"] if c.cell[CELL.index("solver")] == solver)
    return c.get(metric)


def test_welch_log_matches_an_independent_computation():
    """The ratio, interval and p of `welch_log` against scipy's own Welch test on the logs."""
    from scipy import stats

    a, b = [2.0, 2.1, 1.95, 2.05], [2.4, 2.6, 2.5]
    ratio, lo, hi, p = V.welch_log(a, b, 0.05)
    t = stats.ttest_ind(np.log(b), np.log(a), equal_var=False)
    assert p == pytest.approx(t.pvalue, rel=1e-9)
    assert ratio == pytest.approx(np.exp(np.mean(np.log(b)) - np.mean(np.log(a))))
    assert lo < ratio < hi
    ci = t.confidence_interval(0.95)
    assert (lo, hi) == pytest.approx((np.exp(ci.low), np.exp(ci.high)), rel=1e-9)


def test_the_one_sided_bound_and_p_against_a_hand_computation_and_scipy():
    """a = (1, 1, 1) x e^(0, 0.1, -0.1), b = 1.5 x e^(0, 0.1, -0.1): log ratio log 1.5, se = 0.1 sqrt(2/3),
    df = 4 (equal variances, n = 3 each); the one-sided 95 % lower bound is 1.5 exp(-t_0.95,4 se) with
    t_0.95,4 = 2.131847 (table value), and the slower p against T = 1.1 is scipy's one-sided Welch test of
    log b - log T against log a."""
    from scipy import stats

    e = np.exp([0.0, 0.1, -0.1])
    a, b = list(1.0 * e), list(1.5 * e)
    d, se, df = V.log_ratio_stats(a, b)
    assert d == pytest.approx(np.log(1.5)) and se == pytest.approx(0.1 * np.sqrt(2 / 3)) and df == pytest.approx(4.0)
    lo = V.one_sided_bound(d, se, df, 0.05, "lower")
    assert lo == pytest.approx(1.5 * np.exp(-2.131847 * 0.1 * np.sqrt(2 / 3)), rel=1e-6)  # 1.2598
    assert V.one_sided_bound(d, se, df, 0.05, "upper") == pytest.approx(1.5 * np.exp(2.131847 * 0.1 * np.sqrt(2 / 3)))
    p = V.one_sided_p(d, se, df, np.log(1.1), "slower")
    t = stats.ttest_ind(np.log(b) - np.log(1.1), np.log(a), equal_var=False, alternative="greater")
    assert p == pytest.approx(t.pvalue, rel=1e-9) and p < 0.05  # lower bound 1.26 > 1.1
    assert lo == pytest.approx(1.1 * np.exp(t.confidence_interval(0.95).low), rel=1e-9)
    # at T = 1.3 the bound 1.26 does not exceed it: p above 0.05
    assert V.one_sided_p(d, se, df, np.log(1.3), "slower") > 0.05
    pf = V.one_sided_p(-d, se, df, -np.log(1.1), "faster")  # the mirror image: A and B swapped
    assert pf == pytest.approx(p, rel=1e-12)


def test_holm_against_a_hand_computation_and_the_textbook_procedure():
    """p = (0.01, 0.04, 0.03, 0.005): sorted 0.005 x 4 = 0.02, 0.01 x 3 = 0.03, 0.03 x 2 = 0.06, 0.04 x 1 =
    0.04 -> running max 0.06; so at alpha 0.05 only the first two are rejected. Random p-values against
    the textbook loop (reject p_(k) while p_(k) < alpha / (m - k + 1), stop at the first that is not)."""
    adj, div = V.holm([0.01, 0.04, 0.03, 0.005])
    assert adj == pytest.approx([0.03, 0.06, 0.06, 0.02]) and div == [3, 1, 2, 4]
    rng = np.random.default_rng(3)
    for _ in range(200):
        m = int(rng.integers(1, 40))
        p = list(rng.uniform(0, 0.2, m) ** 2)
        order = np.argsort(p)
        textbook = set()
        for k, i in enumerate(order):
            if p[i] >= 0.05 / (m - k):
                break
            textbook.add(int(i))
        adj, _ = V.holm(p)
        assert {i for i in range(m) if adj[i] < 0.05} == textbook


def test_holm_controls_the_family_where_unadjusted_tests_do_not(tmp_path):
    """36 hypotheses on identical-in-distribution stores: a cell whose one-sided bound exceeds T only
    before adjustment is 'noise', not 'slower'; one far beyond the threshold still is 'slower'."""
    fam = []
    for p in [0.03] + [0.5] * 35:  # unadjusted 0.03 < 0.05 but Holm: 36 x 0.03 > 0.05
        v = V.Verdict("median", "noise", ratio=1.3, se=0.05, df=4.0, p_slower=p, p_faster=0.99)
        fam.append(v)
    V.judge_family(fam, V.Thresholds())
    assert fam[0].verdict == "noise" and fam[0].regression is None and fam[0].p == pytest.approx(1.0)
    assert "lower bound" in fam[0].why and fam[0].lo_family < 1.1
    fam[0].p_slower = 1e-4  # 36 x 1e-4 = 0.0036 < 0.05
    fam[0].verdict = "noise"
    V.judge_family(fam, V.Thresholds())
    assert fam[0].verdict == "slower" and fam[0].p == pytest.approx(36e-4)


def test_two_synthetic_stores_of_the_same_distribution_pass(tmp_path, capsys):
    a = _store(tmp_path / "a", _rows(1))
    b = _store(tmp_path / "b", _rows(2))
    code, out, _ = _run(capsys, a, b)
    assert code == 0, out
    assert out.splitlines()[1].startswith("gate: pass")


def test_a_1_3x_slowdown_of_every_step_of_one_cell_is_caught(tmp_path, capsys):
    a = _store(tmp_path / "a", _rows(1))
    b = _store(tmp_path / "b", _rows(2, slow={"sqp-osqp": 1.3}))
    res = compare(a, b)
    v = _verdict(res, "sqp-osqp", "median")
    assert v.verdict == "slower" and v.p < 0.05 and 1.2 < v.ratio < 1.4 and v.lo > 1.0
    assert [r["cell"][CELL.index("solver")] for r in res["regressions"]] == ["sqp-osqp"] * len(res["regressions"])
    assert _verdict(res, "ipopt", "median").verdict in ("same", "noise")
    code, out, _ = _run(capsys, a, b)
    assert code == 1 and "gate: FAIL" in out and "slower" in out
    # the same slowdown below a higher threshold, or not gated, passes
    assert _run(capsys, a, b, "--max-slowdown", "1.5")[0] == 0
    assert _run(capsys, a, b, "--fail-on", "less-accurate,new-failures")[0] == 0


def test_one_repeat_is_not_decidable(tmp_path, capsys):
    a = _store(tmp_path / "a", _rows(1, repeats=1))
    b = _store(tmp_path / "b", _rows(2, repeats=1, slow={"sqp-osqp": 2.0}))
    res = compare(a, b)
    v = _verdict(res, "sqp-osqp", "median")
    assert v.verdict == "not decidable" and "at least 2" in v.why and v.ratio > 1.8
    code, out, _ = _run(capsys, a, b)  # nothing passes unjudged: a one-repeat store is undecided
    head = out.splitlines()[1]
    assert code == 1 and head.startswith("gate: FAIL: 1 regression(s) (undecided 1)"), out
    assert "timing judged in 0 of 3 cell(s)" in head and "timing was not gated" in out
    code, out, _ = _run(capsys, a, b, "--allow-undecided")
    assert code == 0 and "gate: pass" in out and "timing was not gated" in out and "(--allow-undecided)" in out
    # accuracy and status are still compared on one repeat
    c = _store(tmp_path / "c", _rows(2, repeats=1, ipopt={"failures": 2}))
    code, out, _ = _run(capsys, a, c, "--allow-undecided")
    assert code == 1 and "new-failures" in out


def test_stores_sharing_no_cell_are_undecided(tmp_path, capsys):
    a = _store(tmp_path / "a", [r for r in _rows(1) if r["solver"] == "ipopt"])
    b = _store(tmp_path / "b", [r for r in _rows(2) if r["solver"] != "ipopt"])
    code, out, _ = _run(capsys, a, b, "--allow-missing-cells")
    assert code == 1 and "undecided" in out.splitlines()[1] and "no cell in both stores" in out
    assert "timing judged in 0 of 0 cell(s)" in out.splitlines()[1]
    code, out, _ = _run(capsys, a, b, "--allow-missing-cells", "--allow-undecided")
    assert code == 0 and "no cell in both stores (allowed)" in out
    assert _run(capsys, a, b, "--fail-on", "none")[0] == 0  # report only


def test_busy_everywhere_is_undecided(tmp_path, capsys):
    a = _store(tmp_path / "a", _rows(1))
    b = _store(tmp_path / "b", [dict(r, busy=True, busy_reason="CPU share 0.5 < 0.85") for r in _rows(2)])
    code, out, _ = _run(capsys, a, b)
    assert (
        code == 1 and "no timing verdict decided (measured on a busy machine: busy rows left out: 0 in A, 3 in B" in out
    )
    code, out, _ = _run(capsys, a, b, "--allow-undecided")
    assert code == 0 and "timing was not gated" in out


def test_busy_rows_are_left_out_of_timing(tmp_path):
    a = _store(tmp_path / "a", _rows(1))
    b = _store(tmp_path / "b", _rows(2, slow={"sqp-osqp": 1.5}, **{"sqp-osqp": {"busy": True, "busy_reason": "x"}}))
    v = _verdict(compare(a, b), "sqp-osqp", "median")
    assert v.verdict == "not decidable" and "busy rows left out: 0 in A, 3 in B" in v.why
    # the same rule from the load columns: a probe over 1.5x the reference flags the row though `busy` says no
    c = _store(
        tmp_path / "c",
        _rows(
            2,
            slow={"sqp-osqp": 1.5},
            **{"sqp-osqp": {"busy": False, "calib_before_ms": 20.0, "calib_after_ms": 26.0, "calib_ref_ms": 16.0}},
        ),
    )
    assert "busy rows left out: 0 in A, 3 in B" in _verdict(compare(a, c), "sqp-osqp", "median").why
    # one busy repeat of three: the cell is judged on the other two, and says so
    rows = _rows(2, slow={"sqp-osqp": 1.5})
    next(r for r in rows if r["solver"] == "sqp-osqp").update(busy=True)
    v = _verdict(compare(a, _store(tmp_path / "d", rows)), "sqp-osqp", "median")
    assert v.n == (3, 2) and v.p is not None and "busy rows left out: 0 in A, 1 in B" in v.why
    v = _verdict(compare(a, b, V.Thresholds(include_busy=True)), "sqp-osqp", "median")
    assert v.verdict == "slower"


def test_an_accuracy_loss_is_caught_within_tolerance_is_not(tmp_path, capsys):
    a = _store(tmp_path / "a", _rows(1))
    b = _store(tmp_path / "b", _rows(2, ipopt={"pos_rmse": 0.0120}))  # +0.002 m: > 0.0005 + 5 % of 0.01
    res = compare(a, b)
    v = _verdict(res, "ipopt", "pos_rmse")
    assert v.verdict == "less-accurate" and v.change == pytest.approx(0.002)
    code, out, _ = _run(capsys, a, b)
    assert code == 1 and "less-accurate" in out
    c = _store(tmp_path / "c", _rows(2, ipopt={"pos_rmse": 0.0109}))  # +0.0009 m: within 0.0005 + 0.0005
    assert _verdict(compare(a, c), "ipopt", "pos_rmse").verdict == "same"
    assert _run(capsys, a, c)[0] == 0
    assert _run(capsys, a, c, "--max-rmse-increase", "0.0001", "--rmse-rel", "0")[0] == 1


def test_new_failures_errors_and_fallbacks_are_caught(tmp_path, capsys):
    a = _store(tmp_path / "a", _rows(1))
    b = _store(tmp_path / "b", _rows(2, ipopt={"failures": 3}))
    code, out, _ = _run(capsys, a, b)
    assert code == 1 and "new-failures" in out and "failures 0 -> 3" in out
    rows = _rows(2)
    rows[0].update(run_status="error", error="RuntimeError: boom", pos_rmse=None)
    b = _store(tmp_path / "e", rows)
    res = compare(a, b)
    st = next(c for c in res["cells"] if c.cell[CELL.index("solver")] == rows[0]["solver"]).status
    assert st[0].verdict == "done -> error" and st[0].regression == "new-failures" and "boom" in st[0].why
    assert _run(capsys, a, b)[0] == 1
    f = _store(tmp_path / "f", _rows(2, **{"rti-osqp": {"fallbacks": 2}}))
    code, out, _ = _run(capsys, a, f)
    assert code == 1 and "fallbacks" in out
    assert _run(capsys, a, f, "--fail-on", "slower,new-failures")[0] == 0


def test_a_crosscheck_pass_to_fail_is_caught(tmp_path, capsys):
    xa = [xc_row(preset="ipopt", verdict="reference"), xc_row(preset="sqp-osqp")]
    xb = [
        xc_row(preset="ipopt", verdict="reference"),
        xc_row(preset="sqp-osqp", verdict="fail", reason="max |du0| 0.3 N > 0.01 N"),
    ]
    a = _store(tmp_path / "a", _rows(1), crosschecks=xa)
    b = _store(tmp_path / "b", _rows(2), crosschecks=xb)
    code, out, _ = _run(capsys, a, b)
    assert code == 1 and "pass -> fail REGRESSION" in out and "crosscheck" in out
    same = _store(tmp_path / "c", _rows(2), crosschecks=xa)
    assert _run(capsys, a, same)[0] == 0


def test_a_machine_change_skips_timing_unless_allowed(tmp_path, capsys):
    a = _store(tmp_path / "a", _rows(1))
    other = {"cpu": "Another CPU", "cores": 8, "threads": {"OMP_NUM_THREADS": "1"}, "git_commit": "abc123"}
    b = _store(tmp_path / "b", _rows(2, slow={"sqp-osqp": 1.3}, ipopt={"failures": 1}), machine=other)
    res = compare(a, b)
    assert res["machine_skipped"] and _verdict(res, "sqp-osqp", "median").verdict == "not decidable"
    code, out, _ = _run(capsys, a, b, "--fail-on", "slower")  # no timing verdict: undecided
    assert code == 1 and "no timing verdict decided (different machines" in out
    code, out, _ = _run(capsys, a, b, "--fail-on", "slower", "--allow-undecided")
    lines = [ln for ln in out.splitlines() if ln.startswith("machine:")]
    assert code == 0 and len(lines) == 1 and "timing verdicts skipped" in lines[0] and "Another CPU" in lines[0]
    assert _run(capsys, a, b, "--allow-undecided")[0] == 1  # accuracy and status verdicts still apply
    code, out, _ = _run(capsys, a, b, "--fail-on", "slower", "--allow-machine-change")
    assert code == 1 and "across machines" in json.dumps(
        [V.verdict_dict(v) for c in compare(a, b, allow_machine_change=True)["cells"] for v in c.verdicts]
    )


def test_a_different_calibration_is_a_different_machine(tmp_path, capsys):
    cal = {"cpu": "Synthetic CPU", "calibration": {"value_ms": 16.0}}
    a = _store(tmp_path / "a", _rows(1), machine=dict(cal))
    b = _store(tmp_path / "b", _rows(2), machine=dict(cal, calibration={"value_ms": 24.0}))
    res = compare(a, b)
    assert res["machine_skipped"] and res["machine_differences"] == ["calibration: 16.0 ms vs 24.0 ms (x1.50)"]
    c = _store(tmp_path / "c", _rows(2), machine=dict(cal, calibration={"value_ms": 17.0}))
    assert not compare(a, c)["machine_differences"]  # within 1.25x: the same machine


def test_the_figure_marks_failed_cells_as_failures(tmp_path, monkeypatch):
    """A preset that fails every step in B is fast; the figure must not draw it as a 'faster' point."""
    from mpcbench.harness.report import compare as C

    a = _store(tmp_path / "a", _rows(1))
    b = _store(tmp_path / "b", _rows(2, slow={"sqp-osqp": 0.2}, **{"sqp-osqp": {"failures": 80}}))
    res = compare(a, b)
    assert next(c for c in res["cells"] if c.cell[CELL.index("solver")] == "sqp-osqp").failed
    drawn = []
    import matplotlib.axes

    orig = matplotlib.axes.Axes.plot

    def spy(self, *args, **kw):
        drawn.append((args, kw))
        return orig(self, *args, **kw)

    monkeypatch.setattr(matplotlib.axes.Axes, "plot", spy)
    C.figure(res, tmp_path / "c.png")
    assert [a for a, kw in drawn if len(a) > 2 and a[2] == "X" and kw.get("color") == C.COLOURS["failed"]]


def test_cells_in_one_store_and_require_same_cells(tmp_path, capsys):
    a = _store(tmp_path / "a", _rows(1))
    b = _store(tmp_path / "b", [r for r in _rows(2) if r["solver"] != "rti-osqp"])
    code, out, _ = _run(capsys, a, b)  # a cell of A missing in B: undecided
    assert code == 1 and "only in A (1 cells): undecided" in out and "(undecided 1)" in out.splitlines()[1]
    code, out, _ = _run(capsys, a, b, "--allow-missing-cells")
    assert code == 0 and "1 cell(s) of A missing in B: not judged (--allow-missing-cells)" in out
    assert "timing judged in 2 of 2 cell(s)" in out.splitlines()[1]
    assert _run(capsys, b, a)[0] == 0  # a new cell in B is not a regression
    code, out, _ = _run(capsys, a, b, "--require-same-cells")
    assert code == 1 and "missing-cells" in out


def test_bad_input_exits_2(tmp_path, capsys):
    a = _store(tmp_path / "a", _rows(1))
    code, _, err = _run(capsys, a, tmp_path / "nope")
    assert code == 2 and "runs.csv: expected a store" in err
    code, _, err = _run(capsys, a, a, "--fail-on", "slower,bogus")
    assert code == 2 and "--fail-on: expected" in err
    code, _, err = _run(capsys, a, a, "--max-slowdown", "0.9")
    assert code == 2 and "--max-slowdown" in err
    code, _, err = _run(capsys, a, a, "--timing-metrics", "mean")
    assert code == 2 and "--timing-metrics" in err


def test_json_markdown_and_figure(tmp_path, capsys):
    a = _store(tmp_path / "a", _rows(1))
    b = _store(tmp_path / "b", _rows(2, slow={"sqp-osqp": 1.3}))
    js, md, fig = tmp_path / "o" / "c.json", tmp_path / "o" / "c.md", tmp_path / "o" / "c.png"
    (tmp_path / "o").mkdir()
    code, out, _ = _run(capsys, a, b, "--json", js, "--markdown", md, "--figure", fig)
    assert code == 1 and f"wrote {js}, {md}, {fig}" in out
    d = json.loads(js.read_text())
    assert d["failed"] is True and d["exit_code"] == 1 and d["regressions"][0]["category"] == "slower"
    assert d["regressions"][0]["cell"]["solver"] == "sqp-osqp" and "Welch" in d["test"]
    text = md.read_text()
    assert text.startswith("### mpcbench compare: **FAIL**") and "| slower |" in text
    tables = [[ln for ln in block.splitlines() if ln.startswith("|")] for block in text.split("\n\n")]
    for t in (t for t in tables if t):
        assert len({ln.count("|") for ln in t}) == 1, t  # every row has the header's columns
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    code, out, _ = _run(capsys, a, b, "--json")
    assert code == 1 and json.loads(out)["failed"] is True


def test_the_selection_change_is_shown(tmp_path, capsys):
    a = _store(tmp_path / "a", _rows(1))
    # A: sqp-osqp (RMSE tie within 1 % of ipopt, lower median cycle); B: sqp-osqp slower than the 25 ms deadline
    b = _store(tmp_path / "b", _rows(2, slow={"sqp-osqp": 6.0}))
    code, out, _ = _run(capsys, a, b)
    sel = out[out.index("selection (") :]
    assert (
        "at its deadline: A 25 ms -> offline-gp-mpc / sqp-osqp / M=20; B 25 ms -> offline-gp-mpc / ipopt / M=20" in sel
    )
    assert "the selection changes: offline-gp-mpc / sqp-osqp / M=20 -> offline-gp-mpc / ipopt / M=20" in sel
    same = _store(tmp_path / "c", _rows(2))
    assert "the selection changes" not in _run(capsys, a, same)[1]


def test_compare_reports_per_fingerprint(tmp_path, capsys):
    rows_b = _rows(2)
    for r in rows_b:
        r["code_fingerprint"] = "f1" if r["solver"] == "ipopt" else "f2"
    a = _store(tmp_path / "a", _rows(1))
    b = _store(tmp_path / "b", rows_b)
    code, out, _ = _run(capsys, a, b)
    assert "code A: fingerprint unknown (9 rows)" in out
    assert "code B: fingerprint f1 (3 rows), f2 (6 rows)" in out
    assert "warning: store B mixes rows measured by 2 code fingerprints" in out
    assert "  code unknown -> f1: " in out and "  code unknown -> f2: " in out


# ---- real stores: the same code and machine, twice ----------------------------------------------------
TINY = """id = "tiny"
problems = ["lemniscate"]
controllers = ["nominal-mpc"]
solvers = ["rti-osqp", "ipopt"]
repeats = 3
timing = true
[machine]
cores = 1
[overrides]
duration = [2.0]
"""


@pytest.mark.alone
@pytest.mark.slow
def test_two_real_stores_from_the_same_code_pass(tmp_path, capsys):
    """A tiny timed suite (2 configurations x 3 repeats, 40 steps each) benched twice: no regression at
    the default thresholds (the closing note of the change reports the rate over more pairs)."""
    d = tmp_path / "suites"
    d.mkdir()
    (d / "tiny.toml").write_text(TINY)
    stores = []
    for name in ("a", "b"):
        cmd = [
            sys.executable,
            "-m",
            "mpcbench",
            "bench",
            "--suite",
            "tiny",
            "--suites-dir",
            str(d),
            "--out",
            str(tmp_path / name),
        ]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, p.stderr
        stores.append(tmp_path / name)
    res = compare(*stores, V.Thresholds(include_busy=True))  # every repeat of both stores, busy or not
    assert len(res["cells"]) == 2 and not res["machine_differences"]
    assert all(v.n == (3, 3) for c in res["cells"] for v in c.verdicts if v.metric in ("median", "p99"))
    assert all(c.get("pos_rmse").verdict == "same" for c in res["cells"])  # deterministic closed loop
    from mpcbench.harness.store.reader import load_store
    from mpcbench.util.busy import is_busy

    busy = sum(is_busy(r) for st in stores for r in load_store(st).runs)
    # rows timed on a busy machine are left out by default, and too few left is `undecided` (a failure): on
    # a machine loaded by other jobs the verdict is asked of every row (the assertion stays: no regression)
    # two benches taken one after another are unpaired: drift between them is not in the interval, and the
    # p99 of a 40-step run is close to its maximum (one late step moves it): the unpaired gate's false-alarm
    # rate is measured in reports/gate (the paired `compare --rerun` is the CI recipe); here the median is judged
    code, out, _ = _run(capsys, *stores, "--timing-metrics", "median", *(["--include-busy"] if busy else []))
    assert code == 0, f"{busy} busy rows\n" + out
    assert "code: the same fingerprint on both sides" in out


def test_undecided_names_the_commonest_reason_and_a_tie_the_first_seen():
    """The 'no timing verdict decided' line names the commonest reason; between equally common reasons it
    names the first seen, never whichever a set's (hash-seeded) order puts first."""
    th = V.Thresholds()
    cells = [
        V.CellResult(
            ("c1",),
            verdicts=[
                V.Verdict("median", "not decidable", why="busy B"),
                V.Verdict("p99", "not decidable", why="busy A"),
            ],
        ),
        V.CellResult(
            ("c2",),
            verdicts=[
                V.Verdict("median", "not decidable", why="busy A"),
                V.Verdict("p99", "not decidable", why="busy B"),
            ],
        ),
    ]
    res = {"cells": cells, "only_a": []}
    for _ in range(3):
        (u,) = V.undecided(res, th)
        assert u["verdict"] == "no timing verdict decided (busy B)"
    cells.append(V.CellResult(("c3",), verdicts=[V.Verdict("median", "not decidable", why="busy A")]))
    assert V.undecided(res, th)[0]["verdict"] == "no timing verdict decided (busy A)"
