"""The regression gate's power choices: the median gated by default (p99 only when asked), the
empirical-Bayes moderated variance (Smyth 2004) against hand computations and scipy, the untimed
accuracy cells' wording, and the study script's rule parsing and projection."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import special, stats

from mpcbench.harness.report import gate_stats as G
from mpcbench.harness.report import verdicts as V
from mpcbench.harness.report.compare import compare
from mpcbench.harness.report.verdicts import CELL
from storegen import row, write_store

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))


def test_trigamma_inverse_inverts_scipys_trigamma():
    for y in (0.05, 0.7, 3.7, 40.0, 900.0):
        assert G.trigamma_inverse(float(special.polygamma(1, y))) == pytest.approx(y, rel=1e-7)


def test_the_prior_of_scaled_f_variances_is_recovered():
    """s^2 = s0^2 F(4, d0) with s0^2 = 0.02, d0 = 8 (scipy's F sampler): the moment fit finds both within
    sampling error of 4000 cells; pure chi-square sampling (d0 = inf) gives an infinite prior df; fewer
    than 3 variances give nothing to pool."""
    rng = np.random.default_rng(0)
    d = [4.0] * 4000
    s2 = 0.02 * stats.f.rvs(4, 8, size=4000, random_state=rng)
    d0, s02 = G.fit_prior_variance(list(s2), d)
    assert d0 == pytest.approx(8.0, rel=0.15) and s02 == pytest.approx(0.02, rel=0.05)
    s2 = 0.02 * stats.chi2.rvs(4, size=4000, random_state=rng) / 4
    d0, s02 = G.fit_prior_variance(list(s2), d)
    assert math.isinf(d0) and s02 == pytest.approx(0.02, rel=0.05)
    assert G.fit_prior_variance([0.1, 0.2], [4.0, 4.0])[0] == 0.0


def test_the_moderated_variance_by_hand():
    """(d0 s0^2 + d s^2) / (d0 + d): (6 x 0.01 + 4 x 0.04) / 10 = 0.022 on 10 df; capped at the family's
    summed df; the prior alone when d0 = inf; the cell's own when d0 = 0."""
    assert G.moderated_variance(0.04, 4.0, 6.0, 0.01, 100.0) == pytest.approx((0.022, 10.0))
    assert G.moderated_variance(0.04, 4.0, 6.0, 0.01, 8.0) == pytest.approx((0.022, 8.0))
    assert G.moderated_variance(0.04, 4.0, math.inf, 0.01, 24.0) == (0.01, 24.0)
    assert G.moderated_variance(0.04, 4.0, 0.0, math.nan, 24.0) == (0.04, 4.0)


def test_pooled_log_stats_is_scipys_equal_variance_t():
    a, b = [2.0, 2.1, 1.95, 2.05], [2.4, 2.6, 2.5]
    d, s2, df, f = G.pooled_log_stats(a, b)
    t = stats.ttest_ind(np.log(b), np.log(a), equal_var=True)
    assert df == 5.0 and f == pytest.approx(1 / 4 + 1 / 3)
    assert d / math.sqrt(s2 * f) == pytest.approx(t.statistic, rel=1e-12)


def _rows(seed, repeats=3, slow=None, sds=(0.02, 0.03, 0.05, 0.04), timed=True):
    """Four cells (solvers s0..s3) with lognormal per-repeat medians of the given log sds."""
    rng = np.random.default_rng(seed)
    out = []
    for rep in range(repeats):
        for i, sd in enumerate(sds):
            m = 5.0 * float(np.exp(rng.normal(0.0, sd))) * ((slow or {}).get(i, 1.0))
            out.append(
                row(
                    controller="nominal-mpc",
                    solver=f"s{i}",
                    M=None,
                    repeat=rep,
                    cycle_ms_median=m,
                    cycle_ms_p99=2 * m,
                    cycle_ms_max=3 * m,
                    pos_rmse=0.01,
                    timed=timed,
                )
            )
    return out


def _store(path, rows):
    return write_store(path, rows, presets=())


def test_the_moderated_verdict_is_the_hand_computed_moderated_t(tmp_path):
    """Four cells: each cell's pooled log variance and 4 df, the prior fitted to the four, the posterior
    variance and df, and the one-sided p against T = 1.1 from scipy's t: what the verdict carries."""
    a = _store(tmp_path / "a", _rows(1))
    b = _store(tmp_path / "b", _rows(2, slow={2: 1.4}))
    th = V.Thresholds(variance="moderated")
    res = compare(a, b, th)
    cells = {c.cell[CELL.index("solver")]: c for c in res["cells"]}
    ga = V.group_cells([r for r in res["a"].runs])
    gb = V.group_cells([r for r in res["b"].runs])
    own = {}
    for k in ga:
        x, y = np.log([r["cycle_ms_median"] for r in ga[k]]), np.log([r["cycle_ms_median"] for r in gb[k]])
        s2 = (x.var(ddof=1) * 2 + y.var(ddof=1) * 2) / 4
        own[k[CELL.index("solver")]] = (y.mean() - x.mean(), s2)
    e = np.log([s2 for _, s2 in own.values()]) - special.digamma(2.0) + np.log(2.0)
    evar = e.var(ddof=1) - special.polygamma(1, 2.0)
    assert evar > 0  # these four spreads are more alike than not: a finite prior
    d0 = 2 * G.trigamma_inverse(float(evar))
    s02 = np.exp(e.mean() + special.digamma(d0 / 2) - np.log(d0 / 2))
    for s, (d, s2) in own.items():
        v = cells[s].get("median")
        post, df = (d0 * s02 + 4 * s2) / (d0 + 4), min(d0 + 4, 16.0)
        assert v.df == pytest.approx(df) and v.se == pytest.approx(math.sqrt(post * 2 / 3))
        assert v.p_slower == pytest.approx(stats.t.sf((d - np.log(1.1)) / math.sqrt(post * 2 / 3), df), rel=1e-9)
        assert "variance moderated over 4 cells" in v.why
    assert cells["s2"].get("median").verdict == "slower" and cells["s0"].get("median").verdict != "slower"


def test_the_default_gates_the_median_only(tmp_path, capsys):
    a = _store(tmp_path / "a", _rows(1))
    b = _store(tmp_path / "b", _rows(2))
    assert V.Thresholds().timing_metrics == ("median",) and V.Thresholds().variance == "moderated"
    res = compare(a, b)
    assert all("variance moderated over 4 cells" in c.get("median").why for c in res["cells"])
    from mpcbench.cli.main import main

    assert main(["compare", str(a), str(b), "--variance", "per-cell"]) == 0  # Welch: no moderation said
    assert "moderated" not in capsys.readouterr().out
    assert {v.metric for c in res["cells"] for v in c.verdicts} == {"median", "pos_rmse", "yaw_rmse"}
    res = compare(a, b, V.Thresholds(timing_metrics=("median", "p99")))  # p99 when asked, in the family
    assert {v.metric for c in res["cells"] for v in c.verdicts if v.p is not None} == {"median", "p99"}


def test_untimed_accuracy_cells_say_so(tmp_path, capsys):
    from mpcbench.cli.main import main

    a = _store(tmp_path / "a", _rows(1, timed=False))
    b = _store(tmp_path / "b", _rows(2, timed=False))
    res = compare(a, b)
    v = res["cells"][0].get("median")
    assert v.verdict == V.UNTIMED == "untimed (accuracy role)" and "not timed by design" in v.why
    code = main(["compare", str(a), str(b)])
    out = capsys.readouterr().out
    assert "untimed (accuracy role)" in out and "not decidable" not in out
    assert code == 1 and "no timing verdict decided" in out  # nothing timed at all: still undecided


def test_the_study_scripts_rules_and_projection(tmp_path):
    """parse_rule; the projection for one cell of log sd 0.1 over 6 rounds is scipy's noncentral t power
    at the Holm level alpha / 6 (hand-assembled here)."""
    import gate_false_positives as S

    assert S.parse_rule("median+p99:moderated") == (("median", "p99"), "moderated")
    assert S.parse_rule("median") == (("median",), "per-cell")
    with pytest.raises(SystemExit, match="--rules"):
        S.parse_rule("p50")
    rng = np.random.default_rng(5)
    rows = [
        row(controller="nominal-mpc", solver="s0", M=None, repeat=r, cycle_ms_median=float(5 * np.exp(x)))
        for r, x in enumerate(rng.normal(0, 0.1, 10))
    ]
    from mpcbench.harness.store.reader import load_store

    st = load_store(_store(tmp_path / "p", rows))
    sd = float(np.log([r["cycle_ms_median"] for r in rows]).std(ddof=1))
    p = S.projection(st, [6], 1.3, V.Thresholds(), 6)
    q = stats.t.ppf(1 - 0.05 / 6, 5)
    want = stats.nct.sf(q, 5, np.log(1.3 / 1.1) / (sd * np.sqrt(2 / 6)))
    assert p["cells"] == 1 and p["power_by_rounds"]["6"] == pytest.approx(want, rel=1e-9)


def test_the_study_runs_on_the_readers_typed_rows(tmp_path):
    """The A/A and power study on stores as `load_store` returns them (frozen `RunRow` records): across two
    benches (unpaired) and within one store (disjoint repeats), a 1.5x slowdown of one cell at 2-5 % noise
    is found in every split, and the slowed copy leaves the store's rows unchanged."""
    import gate_false_positives as S

    from mpcbench.harness.store.reader import load_store

    sa = load_store(_store(tmp_path / "a", _rows(11, repeats=6)))
    sb = load_store(_store(tmp_path / "b", _rows(12, repeats=6)))
    ca, cb = S._cells(sa), S._cells(sb)
    before = [r.cycle_ms_median for r in sb.runs]
    rule = ((("median",), "moderated"),)
    across = S.study([(ca, cb), (cb, ca)], 3, 20, np.random.default_rng(1), False, sa.machine or {}, rules=rule)
    within = S.study([(ca, ca)], 3, 20, np.random.default_rng(2), True, sa.machine or {}, rules=rule)
    assert len(across) == len(within) == 2  # busy rows left out and judged
    for r in across + within:
        assert r["splits"] == 20 and r["power"]["1.5"] == 1.0, r
    assert [r.cycle_ms_median for r in sb.runs] == before
