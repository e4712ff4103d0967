"""`mpcbench select` on synthetic stores: the selection rule (docs/deployment.md), criterion by criterion."""

import json
import tomllib

import pytest

from mpcbench.cli.main import main
from mpcbench.harness.select.deploy import load_deployment
from mpcbench.harness.select.selection import select
from mpcbench.harness.store.reader import load_store
from storegen import row, write_store, xc_row

PROBLEMS = ("lemniscate", "lemniscate-const")


@pytest.fixture(autouse=True)
def _position_rmse_rule(monkeypatch):
    """These tests check the feasibility criteria and the tie rule on position RMSE alone (the rule
    `[select] metrics = { pos_rmse = 1.0 }`, `[select.scales] pos_rmse = 0.01`, no bootstrap); the other
    metrics and aggregation are tested in test_conditions.py."""
    from mpcbench.harness.select import score
    from mpcbench.harness.select import selection as selmod

    monkeypatch.setattr(
        selmod,
        "default_rule",
        lambda store: (
            score.Rule(weights=(("pos_rmse", 1.0),), bootstrap=0, scales=(("pos_rmse", 0.01),)),
            "pos_rmse only",
        ),
    )


def grid(controller, solver, M, rmse, p99=4.0, median=2.0, repeats=2, problems=PROBLEMS, **kw):
    """Rows of one configuration on every problem x repeat; ``rmse`` is {problem: value} or a number."""
    out = []
    for p in problems:
        for rep in range(repeats):
            v = rmse[p] if isinstance(rmse, dict) else rmse
            out.append(
                row(p, controller, solver, M, repeat=rep, pos_rmse=v, cycle_ms_p99=p99, cycle_ms_median=median, **kw)
            )
    return out


def base_rows():
    return (
        grid("offline-gp-mpc", "ipopt", 20, {"lemniscate": 0.010, "lemniscate-const": 0.020}, p99=30.0)
        + grid("offline-gp-mpc", "sqp-osqp", 20, {"lemniscate": 0.011, "lemniscate-const": 0.021}, p99=8.0)
        + grid("nominal-mpc", "rti-osqp", None, {"lemniscate": 0.030, "lemniscate-const": 0.050}, p99=1.0, median=0.5)
        + grid("oracle-mpc", "rti-osqp", None, 0.001, p99=0.5)  # best, but a reference row
        + grid("pid", "", None, 0.1, p99=0.3)
    )  # a candidate, the least accurate


def run_select(store, *extra):
    return main(["select", str(store), *extra])


def test_score_is_mean_relative_rmse_and_references_never_chosen(tmp_path):
    st = write_store(tmp_path / "s", base_rows(), problems=PROBLEMS)
    sel = select(load_store(st), deadline_ms=50.0)
    labels = [c.config[:3] for c in sel.feasible]
    assert ("oracle-mpc", "rti-osqp", None) not in labels and labels[-1][0] == "pid"  # pid: a candidate
    assert sel.choice.config[:3] == ("offline-gp-mpc", "ipopt", 20)
    # hand-computed: the mean over problems of pos_rmse / 0.01 m (the fixed scale, whoever else ran)
    by = {c.config[:2]: c for c in sel.feasible}
    assert by[("offline-gp-mpc", "ipopt")].score == pytest.approx((1.0 + 2.0) / 2)
    assert by[("offline-gp-mpc", "sqp-osqp")].score == pytest.approx((1.1 + 2.1) / 2)
    assert by[("nominal-mpc", "rti-osqp")].score == pytest.approx((3.0 + 5.0) / 2)
    assert sel.runner_up.config[:2] == ("offline-gp-mpc", "sqp-osqp")
    assert "accuracy" in sel.margin() and "higher" in sel.margin()


def test_deadline_boundary(tmp_path):
    st = write_store(tmp_path / "s", base_rows(), problems=PROBLEMS)
    s = load_store(st)
    at = select(s, deadline_ms=30.0)  # p99 == deadline: feasible (<=)
    assert at.choice.config[:2] == ("offline-gp-mpc", "ipopt")
    below = select(s, deadline_ms=29.999999)  # just below: ipopt rejected on the deadline
    assert below.choice.config[:2] == ("offline-gp-mpc", "sqp-osqp")
    rej = {c.config[:2]: c for c in below.rejected}
    assert rej[("offline-gp-mpc", "ipopt")].criterion == "deadline"
    assert "cycle_ms_p99 30.000 ms > deadline" in rej[("offline-gp-mpc", "ipopt")].reason


def test_one_failure_disqualifies(tmp_path):
    rows = base_rows()
    next(r for r in rows if r["solver"] == "ipopt" and r["repeat"] == 1 and r["problem"] == "lemniscate-const")[
        "failures"
    ] = 1
    st = write_store(tmp_path / "s", rows, problems=PROBLEMS)
    sel = select(load_store(st), deadline_ms=50.0)
    assert sel.choice.config[:2] == ("offline-gp-mpc", "sqp-osqp")
    rej = {c.config[:2]: c for c in sel.rejected}[("offline-gp-mpc", "ipopt")]
    assert rej.criterion == "failures" and "lemniscate-const" in rej.reason and "repeat 1" in rej.reason


def test_error_status_disqualifies_before_failures(tmp_path):
    rows = base_rows()
    r = next(r for r in rows if r["solver"] == "ipopt")
    r.update(run_status="crashed", error="worker died", failures=3)
    st = write_store(tmp_path / "s", rows, problems=PROBLEMS)
    rej = {c.config[:2]: c for c in select(load_store(st), deadline_ms=50.0).rejected}[("offline-gp-mpc", "ipopt")]
    assert rej.criterion == "run_status" and "crashed" in rej.reason and "worker died" in rej.reason


def test_crosscheck_failure_disqualifies_and_other_verdicts_do_not(tmp_path):
    xcs = [
        xc_row("lemniscate-const", "offline-gp-mpc", 20, "sqp-osqp", "fail", "max |du0| 3.1 N > 0.01 N"),
        xc_row("lemniscate", "offline-gp-mpc", 20, "ipopt", "reference"),
        xc_row("lemniscate", "nominal-mpc", None, "rti-osqp", "reported"),
        xc_row("lemniscate-const", "nominal-mpc", None, "rti-osqp", "skipped", "not installed"),
    ]
    st = write_store(tmp_path / "s", base_rows(), crosschecks=xcs, problems=PROBLEMS)
    sel = select(load_store(st), deadline_ms=20.0)  # ipopt out on time, sqp-osqp out on the cross-check
    rej = {c.config[:2]: c for c in sel.rejected}
    assert rej[("offline-gp-mpc", "sqp-osqp")].criterion == "cross-check"
    assert "3.1 N" in rej[("offline-gp-mpc", "sqp-osqp")].reason
    assert sel.choice.config[:2] == ("nominal-mpc", "rti-osqp")  # reported / skipped are not failures


def test_missing_cell_disqualifies(tmp_path):
    rows = [
        r for r in base_rows() if not (r["solver"] == "ipopt" and r["repeat"] == 1 and r["problem"] == "lemniscate")
    ]
    st = write_store(tmp_path / "s", rows, problems=PROBLEMS)
    sel = select(load_store(st), deadline_ms=50.0)
    rej = {c.config[:2]: c for c in sel.rejected}[("offline-gp-mpc", "ipopt")]
    assert rej.criterion == "missing cell" and "lemniscate [ideal] (gp_seed 0, noise_seed 0, repeat 1)" in rej.reason
    assert sel.choice.config[:2] == ("offline-gp-mpc", "sqp-osqp")


def test_gp_seed_axis_required_for_gp_controllers_only(tmp_path):
    rows = base_rows() + [dict(r, gp_seed=1) for r in grid("offline-gp-mpc", "sqp-osqp", 20, 0.011, p99=8.0)]
    st = write_store(tmp_path / "s", rows, problems=PROBLEMS)
    sel = select(load_store(st), deadline_ms=50.0)
    rej = {c.config[:2]: c for c in sel.rejected}
    assert rej[("offline-gp-mpc", "ipopt")].criterion == "missing cell"  # no gp_seed 1
    assert "gp_seed 1" in rej[("offline-gp-mpc", "ipopt")].reason
    assert ("nominal-mpc", "rti-osqp") not in rej  # gp seed does not apply to it
    assert sel.choice.config[:2] == ("offline-gp-mpc", "sqp-osqp")


def test_ties_broken_by_median_then_M(tmp_path):
    rows = (
        grid("offline-gp-mpc", "sqp-osqp", 20, 0.0100, median=3.0)
        + grid("offline-gp-mpc", "rti-osqp", 20, 0.01004, median=1.0)  # equal at the resolution 0.01, faster
        + grid("offline-gp-mpc", "ipopt", 40, 0.0098, median=9.0)
    )  # best score, slow
    st = write_store(tmp_path / "s", rows, problems=PROBLEMS)
    sel = select(load_store(st), deadline_ms=50.0)
    # scores 1.0, 1.004, 0.98: ipopt M40 is lower at the resolution 0.01 -> it wins on accuracy
    assert sel.choice.config[:3] == ("offline-gp-mpc", "ipopt", 40)
    rows = grid("offline-gp-mpc", "sqp-osqp", 20, 0.0100, median=3.0) + grid(
        "offline-gp-mpc", "rti-osqp", 20, 0.01004, median=1.0
    )
    sel = select(load_store(write_store(tmp_path / "t", rows, problems=PROBLEMS)), deadline_ms=50.0)
    assert sel.choice.config[:2] == ("offline-gp-mpc", "rti-osqp")  # tie -> lower median
    assert "equal scores at the resolution" in sel.margin() and "lower median cycle time" in sel.margin()
    rows = grid("offline-gp-mpc", "sqp-osqp", 40, 0.0100, median=2.0) + grid(
        "offline-gp-mpc", "sqp-osqp", 10, 0.01003, median=2.0
    )
    sel = select(load_store(write_store(tmp_path / "u", rows, problems=PROBLEMS)), deadline_ms=50.0)
    assert sel.choice.config[:3] == ("offline-gp-mpc", "sqp-osqp", 10)  # same median -> smaller M
    assert "smaller M" in sel.margin()


def test_timing_margin_within_repeat_spread_is_said(tmp_path):
    rows = grid("offline-gp-mpc", "sqp-osqp", 20, 0.0100, median=2.0) + grid(
        "offline-gp-mpc", "rti-osqp", 20, 0.0100, median=2.1
    )
    for r in rows:
        if r["repeat"] == 1:
            r["cycle_ms_median"] += 0.5  # repeats differ by 0.5 ms > the 0.1 ms margin
    sel = select(load_store(write_store(tmp_path / "s", rows, problems=PROBLEMS)), deadline_ms=50.0)
    assert sel.choice.config[:2] == ("offline-gp-mpc", "sqp-osqp")
    assert "within the spread between repeats (0.500 ms)" in sel.margin()


def test_cores_filter_lists_excluded(tmp_path, capsys):
    rows = base_rows()
    for r in rows:
        if r["solver"] == "ipopt":
            r["cores"] = 1
    st = write_store(tmp_path / "s", rows, problems=PROBLEMS)
    assert run_select(st, "--deadline-ms", "50", "--cores", "2") == 0
    out = capsys.readouterr().out
    assert "chosen:    offline-gp-mpc / sqp-osqp / M=20" in out
    assert "excluded by --cores 2 (4 rows)" in out and "measured with cores = 1" in out
    assert run_select(st, "--deadline-ms", "50", "--cores", "1", "--replace") == 0  # only ipopt rows are left
    assert "chosen:    offline-gp-mpc / ipopt / M=20" in capsys.readouterr().out
    sel = select(load_store(st), deadline_ms=50.0)  # no filter: mixed budgets noted
    assert any("different core budgets" in n for n in sel.notes)


def test_an_existing_deployment_is_overwritten_only_with_replace(tmp_path, capsys):
    """A selection that would change deployment.toml refuses (exit 2, one line naming --replace, both files
    byte for byte as they were); the same selection again is "unchanged"; --replace writes the new one."""
    st = write_store(tmp_path / "s", base_rows(), problems=PROBLEMS)
    assert run_select(st, "--deadline-ms", "50") == 0
    dep = st / "deployment.toml"
    before = dep.read_bytes()
    capsys.readouterr()
    assert run_select(st, "--deadline-ms", "50") == 0
    assert "unchanged: " in capsys.readouterr().out and dep.read_bytes() == before
    assert run_select(st, "--deadline-ms", "40") == 2  # the same pick, another deadline in its evidence
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--replace" in err[0] and "nothing written" in err[0]
    assert dep.read_bytes() == before
    assert not [p for p in st.iterdir() if p.name.startswith(".mpcbench-select-")]  # no staging left behind
    assert run_select(st, "--deadline-ms", "40", "--replace") == 0
    assert dep.read_bytes() != before and "deadline_ms = 40.0" in dep.read_text()


def test_nothing_feasible_exit_1_no_file_stale_removed(tmp_path, capsys):
    st = write_store(tmp_path / "s", base_rows(), problems=PROBLEMS)
    assert run_select(st, "--deadline-ms", "50") == 0
    assert (st / "deployment.toml").is_file()
    capsys.readouterr()
    assert run_select(st, "--deadline-ms", "0.1") == 1  # every candidate's p99 is above 0.1 ms
    out = capsys.readouterr().out
    assert "nothing feasible at deadline 0.1 ms" in out and "kept the last good" in out
    assert (st / "deployment.toml").is_file()  # kept unless --replace
    assert run_select(st, "--deadline-ms", "0.1", "--replace") == 1
    assert "removed" in capsys.readouterr().out and not (st / "deployment.toml").exists()
    assert run_select(st, "--deadline-ms", "0.1", "--json") == 1
    js = json.loads(capsys.readouterr().out)
    assert js["choice"] is None and js["deployment"] is None and len(js["rejected"]) == 4  # pid included
    assert not (st / "deployment.toml").exists()


def test_deployment_file_and_json(tmp_path, capsys):
    suite = 'id = "synthetic"\n[select]\ndeadline_ms = 20.0\n'
    st = write_store(tmp_path / "s", base_rows(), suite=suite, problems=PROBLEMS)
    assert run_select(st, "--json") == 0
    js = json.loads(capsys.readouterr().out)
    assert js["deadline_ms"] == 20.0 and "suite" in js["deadline_source"]
    assert js["choice"]["solver"] == "sqp-osqp" and js["runner_up"]["solver"] == "rti-osqp"
    assert {r["criterion"] for r in js["rejected"]} == {"deadline"}
    dep = tomllib.loads((st / "deployment.toml").read_text())
    assert (dep["controller"], dep["solver"], dep["support_size"]) == ("offline-gp-mpc", "sqp-osqp", 20)
    snap = tomllib.loads((st / "inputs/solvers/sqp-osqp.toml").read_text())
    assert dep["preset"] == snap  # the preset table itself
    assert dep["gp"]["seed"] == 0 and dep["gp"]["n_samples"] == 100
    assert [p["id"] for p in dep["problems"]] == sorted(PROBLEMS)
    assert dep["problems"][0]["problem_hash"] == "ph-lemniscate"
    ev = dep["evidence"]
    assert ev["deadline_ms"] == 20.0 and ev["cycle_ms_p99_max"] == 8.0 and ev["cells"] == 4
    assert ev["score"] == pytest.approx((1.1 + 2.1) / 2) and ev["runner_up"].startswith("nominal-mpc / rti-osqp")
    d = load_deployment(st / "deployment.toml")  # and it loads strictly
    assert d.preset.native["eps_abs"] == 1e-6 and d.problems == tuple(sorted(PROBLEMS))


def test_default_deadline_half_dt_without_suite(tmp_path, capsys):
    st = write_store(tmp_path / "s", base_rows(), problems=PROBLEMS, dt=0.05)
    sel = select(load_store(st))
    assert sel.deadline_ms == pytest.approx(25.0) and "half the control period" in sel.deadline_source


def test_bad_input_exit_2(tmp_path, capsys):
    assert run_select(tmp_path / "nowhere") == 2
    assert "runs.csv: expected a store" in capsys.readouterr().err
    st = write_store(tmp_path / "s", base_rows(), problems=PROBLEMS)
    assert run_select(st, "--deadline-ms", "-1") == 2
    assert "--deadline-ms: expected a number > 0" in capsys.readouterr().err


def test_bad_suite_deadline_is_exit_2(tmp_path, capsys):
    st = write_store(tmp_path / "s", base_rows(), suite='id = "x"\n[select]\ndeadline_ms = "soon"\n', problems=PROBLEMS)
    assert run_select(st) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "suite.toml: select.deadline_ms: expected a number > 0" in err
    assert not (st / "deployment.toml").exists()
