"""Operating conditions and the selection over them: condition files, the condition in the store's key,
every deployable controller a candidate (pid included), metric weights and aggregation, the bootstrap."""

import tomllib

import numpy as np
import pytest

from mpcbench.cli.main import main
from mpcbench.harness.select.deploy import load_controller, load_deployment
from mpcbench.harness.store import schema
from mpcbench.harness.select import score
from mpcbench.harness.plan import suites
from mpcbench.harness.run.executors import SerialExecutor
from mpcbench.harness.run.runner import run_bench
from mpcbench.harness.select.selection import select
from mpcbench.harness.store.reader import load_store
from mpcbench.spec.conditions import apply_condition, get_condition
from mpcbench.spec.problem import parse_problem
from storegen import ROOT, row, write_store

POS_ONLY = score.Rule(weights=(("pos_rmse", 1.0),), bootstrap=0, scales=(("pos_rmse", 0.01),))


def rows_of(controller, solver, M, values: dict, p99=4.0, median=2.0, noise_seeds=(0,), **kw):
    """One configuration's rows: ``values`` is {condition: {metric: value}} on lemniscate, repeat 0."""
    out = []
    for cond, metrics in values.items():
        for n in noise_seeds:
            out.append(
                row(
                    "lemniscate",
                    controller,
                    solver,
                    M,
                    noise_seed=n,
                    condition=cond,
                    cycle_ms_p99=p99,
                    cycle_ms_median=median,
                    **{**kw, **metrics},
                )
            )
    return out


# ---- condition files ---------------------------------------------------------------------------------
def test_shipped_conditions_listed_and_valid(capsys):
    assert main(["conditions"]) == 0
    out = capsys.readouterr().out
    for c in ("ideal", "sensor-noise", "model-mismatch", "rough"):
        assert c in out and "INVALID" not in out
    rough = get_condition("rough")
    assert rough.sets == ("sensor", "plant", "disturbance")
    assert get_condition("ideal").sets == ()


def test_condition_applied_to_table_adds_current_and_multiplies_plant():
    data = tomllib.loads((ROOT / "problems" / "lemniscate-tv.toml").read_text())
    data["plant"] = {"m11": 2.0}
    pb = parse_problem(apply_condition(data, get_condition("rough")))
    own = parse_problem(tomllib.loads((ROOT / "problems" / "lemniscate-tv.toml").read_text()))
    assert dict(pb.plant_scale)["m11"] == pytest.approx(2.0 * 1.2)  # multiplied into the problem's own
    assert pb.plant_vehicle.params.m11 == pytest.approx(9.9 * 2.4)
    assert pb.vehicle.params == own.vehicle.params  # the models' vehicle is untouched
    d_own = float(own.disturbance.fun(0.7)[0])
    assert float(pb.disturbance.fun(0.7)[0]) == pytest.approx(d_own + 8.0)  # added, never replaced
    assert pb.noise_std == (0.005,) * 4 + (0.02,) * 4


BAD_CONDITIONS = {
    "unknown key": 'id = "bad"\nnoise = 1\n',
    "id not stem": 'id = "other"\n',
    "sensor key": 'id = "bad"\n[sensor]\nposition_std = 0.1\n',
    "sensor negative": 'id = "bad"\n[sensor]\nposition = -0.1\n',
    "sensor both forms": 'id = "bad"\n[sensor]\nposition = 0.1\nnoise_std = [0.1]\n',
    "noise_std length": 'id = "bad"\n[sensor]\nnoise_std = [0.1, 0.1]\n',
    "plant rigid mass": 'id = "bad"\n[plant]\nm = 1.2\n',
    "plant zero": 'id = "bad"\n[plant]\nm11 = 0.0\n',
    "plant unknown": 'id = "bad"\n[plant]\nm12 = 1.1\n',
    "disturbance no mode": 'id = "bad"\n[disturbance]\nkind = "constant"\nvalue = [1.0, 0.0, 0.0]\n',
    "disturbance replace": 'id = "bad"\n[disturbance]\nmode = "replace"\nkind = "constant"\nvalue = [1.0, 0.0, 0.0]\n',
    "disturbance kind": 'id = "bad"\n[disturbance]\nmode = "add"\nkind = "gusty"\n',
    "disturbance frame": 'id = "bad"\n[disturbance]\nmode = "add"\nkind = "constant"\nframe = "body"\n'
    "value = [1.0, 0.0, 0.0]\n",
    "syntax": 'id = "bad"\n[sensor\n',
    "empty table": 'id = "bad"\n[plant]\n',
}


@pytest.mark.parametrize("case", sorted(BAD_CONDITIONS))
def test_malformed_condition_exit_2_one_line_nothing_written(tmp_path, capsys, case):
    cdir = tmp_path / "conds"
    cdir.mkdir()
    (cdir / "bad.toml").write_text(BAD_CONDITIONS[case])
    sdir = tmp_path / "suites"
    sdir.mkdir()
    (sdir / "s.toml").write_text(
        'id = "s"\nproblems = ["lemniscate-tv"]\ncontrollers = ["pid"]\ntiming = false\nconditions = ["ideal", "bad"]\n'
    )
    out = tmp_path / "out"
    rc = main(["bench", "--suite", "s", "--suites-dir", str(sdir), "--conditions-dir", str(cdir), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2, case
    assert len(err.splitlines()) == 1 and "bad.toml" in err and "Traceback" not in err, err
    assert not out.exists()


@pytest.mark.parametrize(
    "body, where",
    [
        ('conditions = ["nowhere"]\n', "nowhere"),
        ("conditions = []\n", "conditions"),
        (
            'conditions = ["sensor-noise"]\n[overrides]\nnoise_std = [[0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]]\n',
            "overrides.noise_std",
        ),
        ('conditions = ["rough"]\n[overrides]\n"disturbance.kind" = ["none"]\n', "overrides.disturbance.kind"),
        ("[select]\nmetrics = { pos_rmse = 1.0, speed = 1.0 }\n", "select.metrics.speed"),
        ("[select]\nmetrics = { pos_rmse = -1.0 }\n", "select.metrics.pos_rmse"),
        ("[select]\nmetrics = { pos_rmse = 0.0 }\n", "select.metrics"),
        ("[select]\nmetrics = 1.0\n", "select.metrics"),
        ('[select]\naggregate = "median"\n', "select.aggregate"),
        ("[select]\nbootstrap = -1\n", "select.bootstrap"),
        ("[select]\nbootstrap = 1.5\n", "select.bootstrap"),
        ('[select]\nbootstrap_seed = "a"\n', "select.bootstrap_seed"),
        ("[select]\nweights = 1\n", "select.weights"),
    ],
)
def test_malformed_suite_conditions_and_select_exit_2(tmp_path, capsys, body, where):
    sdir = tmp_path / "suites"
    sdir.mkdir()
    (sdir / "s.toml").write_text('id = "s"\nproblems = ["lemniscate"]\ncontrollers = ["pid"]\ntiming = false\n' + body)
    out = tmp_path / "out"
    rc = main(["bench", "--suite", "s", "--suites-dir", str(sdir), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and where in err, err
    assert not out.exists()


def test_malformed_select_table_in_store_exit_2_no_deployment(tmp_path, capsys):
    st = write_store(
        tmp_path / "s", rows_of("pid", "", None, {"ideal": {}}), suite='id = "x"\n[select]\naggregate = "best"\n'
    )
    assert main(["select", str(st)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "select.aggregate" in err
    assert not (st / schema.DEPLOYMENT_TOML).exists()


def test_noise_seeds_expand_only_under_noise():
    s = suites.parse_suite(
        {
            "id": "x",
            "problems": ["lemniscate"],
            "controllers": ["pid"],
            "noise_seeds": [3, 4, 5],
            "timing": False,
            "conditions": ["ideal", "sensor-noise", "model-mismatch"],
        },
        "<x>",
    )
    from mpcbench.harness.plan.expand import expand

    cells, _, _ = expand(s)
    seeds = {}
    for c in cells:
        seeds.setdefault(c.condition, []).append(c.noise_seed)
    assert seeds == {"ideal": [3], "sensor-noise": [3, 4, 5], "model-mismatch": [3]}
    assert len({tuple(c.key) for c in cells}) == len(cells)
    assert all(c.key[2] == c.condition for c in cells)  # KEY: (suite, problem, condition, ...)


# ---- the harness applies a condition exactly as the same tables written by hand -----------------------
def test_condition_by_harness_equals_tables_by_hand(tmp_path):
    base = (ROOT / "problems" / "lemniscate-tv.toml").read_text()
    lines = [ln for ln in base.splitlines() if not ln.startswith(("id =", "duration ="))]
    body = "\n".join(lines) + "\n"
    pa, pb_ = tmp_path / "a", tmp_path / "b"
    pa.mkdir()
    pb_.mkdir()
    (pa / "tv-short.toml").write_text('id = "tv-short"\nduration = 1.0\n' + body)
    # by hand: the rough condition's tables written into the problem file
    hand = body.replace(
        "[disturbance]",
        "[sensor]\nnoise_std = [0.005, 0.005, 0.005, 0.005, 0.02, 0.02, 0.02, 0.02]\n"
        "\n[plant]\nm11 = 1.2\nm22 = 1.15\nm33 = 1.2\nm44 = 1.1\nYv = 1.3\nZw = 1.3\nNr = 0.8\n"
        "Xuu = 1.3\nYvv = 1.25\nZww = 1.2\nNrr = 0.85\n\n[disturbance]",
        1,
    )
    hand += '\n[[disturbance.add]]\nmode = "add"\nkind = "constant"\nframe = "world"\nvalue = [8.0, -6.0, 0.0]\n'
    (pb_ / "tv-short.toml").write_text('id = "tv-short"\nduration = 1.0\n' + hand)
    common = {
        "id": "x",
        "problems": ["tv-short"],
        "controllers": ["pid", "oracle-mpc"],
        "solvers": ["rti-osqp"],
        "timing": False,
    }
    s1 = suites.parse_suite(dict(common, conditions=["rough"]), "<x>", problems_dir=[pa])
    s2 = suites.parse_suite(dict(common, conditions=["ideal"]), "<x>", problems_dir=[pb_])
    run_bench(s1, tmp_path / "s1", SerialExecutor())
    run_bench(s2, tmp_path / "s2", SerialExecutor())
    r1 = {r["controller"]: r for r in load_store(tmp_path / "s1").runs}
    r2 = {r["controller"]: r for r in load_store(tmp_path / "s2").runs}
    assert set(r1) == set(r2) == {"pid", "oracle-mpc"}
    for c in r1:
        assert r1[c]["condition"] == "rough" and r2[c]["condition"] == "ideal"
        assert r1[c]["problem_hash"] == r2[c]["problem_hash"]  # the same parsed problem
        for k in ("pos_rmse", "pos_me", "yaw_rmse", "yaw_me", "saturated_steps", "thrust_rms_N", "failures"):
            assert r1[c][k] == r2[c][k], (c, k)  # bit-identical (floats via repr)
        st1 = load_store(tmp_path / "s1").steps_csv(r1[c]).read_text().splitlines()
        st2 = load_store(tmp_path / "s2").steps_csv(r2[c]).read_text().splitlines()
        col = st1[0].split(",").index("step_ms")

        def strip(lines):  # k, t, states, reference, thrusts
            return [ln.split(",")[:col] for ln in lines]

        assert strip(st1) == strip(st2)  # every state and thrust, step by step
    assert "__rough__" in r1["pid"]["run_file"]


# ---- the store: old rows read as ideal ------------------------------------------------------------------
def test_old_store_reads_as_ideal_and_reports(tmp_path):
    old_cols = {k: schema.RUN_COLUMNS[k] for k in schema.RUN_COLUMNS_BY_VERSION[2]}  # a store written before v3
    rows = rows_of("pid", "", None, {"ideal": {}}) + rows_of("nominal-mpc", "rti-osqp", None, {"ideal": {}})
    st = write_store(tmp_path / "s", rows)
    from storegen import write_csv

    write_csv(st / schema.RUNS_CSV, rows, old_cols)
    assert "condition" not in (st / schema.RUNS_CSV).read_text().splitlines()[0]
    s = load_store(st)
    assert {r["condition"] for r in s.runs} == {"ideal"} and len(s.runs) == 2
    assert main(["report", str(st)]) == 0
    old = (st / "report.md").read_text()
    assert "| ideal | pid |" in old
    new = write_store(tmp_path / "s", rows)  # the same rows written with the column
    assert "condition" in (new / schema.RUNS_CSV).read_text().splitlines()[0]
    assert main(["report", str(new)]) == 0
    assert (new / "report.md").read_text() == old  # the report does not change


# ---- selection ------------------------------------------------------------------------------------------
def test_baseline_dominates_pid_picked_and_deployable(tmp_path, capsys):
    good = {"pos_rmse": 0.005, "pos_me": 0.02, "yaw_rmse": 0.001, "yaw_me": 0.003}
    rows = (
        rows_of("pid", "", None, {"ideal": good}, p99=0.3, median=0.1)
        + rows_of("offline-gp-mpc", "rti-osqp", 20, {"ideal": {}}, p99=1.0)
        + rows_of("nominal-mpc", "rti-osqp", None, {"ideal": {"pos_rmse": 0.05}}, p99=0.8)
        + rows_of("oracle-mpc", "rti-osqp", None, {"ideal": {"pos_rmse": 0.0001, "yaw_rmse": 1e-5}}, p99=0.5)
    )
    st = write_store(tmp_path / "s", rows, presets=("rti-osqp",), suite='id = "x"\n[select]\ndeadline_ms = 25.0\n')
    sel = select(load_store(st))
    assert sel.choice.config[0] == "pid"
    assert all(c.config[0] != "oracle-mpc" for c in sel.candidates)
    assert "a baseline wins" in sel.baseline_text()
    assert main(["select", str(st)]) == 0
    out = capsys.readouterr().out
    assert "a baseline wins: pid" in out and out.startswith("head to head")
    dep = load_deployment(st / schema.DEPLOYMENT_TOML)
    assert dep.controller == "pid" and dep.solver is None and dep.preset is None
    snap = tomllib.loads((ROOT / "problems" / "lemniscate.toml").read_text())["pid"]
    assert dep.pid_gains["lemniscate"].ki == tuple(snap["ki"])  # the gains of the problem it was chosen on
    ctl = load_controller(st / schema.DEPLOYMENT_TOML, "lemniscate")
    u = ctl.step(0.0, [0.0] * 8)
    ctl.observe([0.0] * 8)
    assert len(u) == 6 and ctl.controller.name == "pid"


def test_mpc_win_states_margin_over_best_baseline(tmp_path):
    rows = rows_of("pid", "", None, {"ideal": {"pos_rmse": 0.020}}, p99=0.3) + rows_of(
        "offline-gp-mpc", "rti-osqp", 20, {"ideal": {"pos_rmse": 0.010}}, p99=1.0
    )
    st = write_store(tmp_path / "s", rows, presets=("rti-osqp",))
    sel = select(load_store(st), 25.0, rule=POS_ONLY)
    assert sel.choice.config[0] == "offline-gp-mpc"
    assert sel.best_baseline.config[0] == "pid"
    assert "score 1.0000 vs 2.0000 (difference +1.0000" in sel.baseline_text()  # 0.020 / 0.01 vs 0.010 / 0.01


def test_wins_on_ideal_fails_on_sensor_noise_infeasible(tmp_path):
    rows = (
        rows_of("offline-gp-mpc", "rti-osqp", 20, {"ideal": {"pos_rmse": 0.005}}, p99=1.0)
        + rows_of("offline-gp-mpc", "rti-osqp", 20, {"sensor-noise": {"pos_rmse": 0.006}}, p99=1.0, failures=3)
        + rows_of(
            "nominal-mpc", "rti-osqp", None, {"ideal": {"pos_rmse": 0.05}, "sensor-noise": {"pos_rmse": 0.06}}, p99=1.0
        )
    )
    st = write_store(tmp_path / "s", rows, presets=("rti-osqp",))
    s = load_store(st)
    ideal_only = select(s, 25.0, rule=POS_ONLY, rows=[r for r in s.runs if r["condition"] == "ideal"])
    assert ideal_only.choice.config[0] == "offline-gp-mpc"
    sel = select(s, 25.0, rule=POS_ONLY)
    rej = {c.config[0]: c for c in sel.rejected}
    assert rej["offline-gp-mpc"].criterion == "failures" and "[sensor-noise]" in rej["offline-gp-mpc"].reason
    assert sel.choice.config[0] == "nominal-mpc"
    # and a deadline missed only under one condition
    rows2 = rows_of("offline-gp-mpc", "rti-osqp", 20, {"ideal": {"pos_rmse": 0.005}}, p99=1.0) + rows_of(
        "offline-gp-mpc", "rti-osqp", 20, {"sensor-noise": {"pos_rmse": 0.006}}, p99=30.0
    )
    sel2 = select(load_store(write_store(tmp_path / "t", rows2, presets=("rti-osqp",))), 25.0, rule=POS_ONLY)
    assert sel2.choice is None and sel2.rejected[0].criterion == "deadline"


def _weights_store(tmp_path):
    """Hand-made: A, B, C on one problem under ideal and sensor-noise (numbers in the test below)."""
    rows = (
        rows_of(
            "offline-gp-mpc",
            "rti-osqp",
            20,
            {"ideal": {"pos_rmse": 0.010, "yaw_rmse": 0.05}, "sensor-noise": {"pos_rmse": 0.032, "yaw_rmse": 0.05}},
        )
        + rows_of(
            "online-gp-mpc",
            "rti-osqp",
            20,
            {"ideal": {"pos_rmse": 0.012, "yaw_rmse": 0.01}, "sensor-noise": {"pos_rmse": 0.030, "yaw_rmse": 0.01}},
        )
        + rows_of(
            "nominal-mpc",
            "rti-osqp",
            None,
            {"ideal": {"pos_rmse": 0.050, "yaw_rmse": 0.05}, "sensor-noise": {"pos_rmse": 0.020, "yaw_rmse": 0.05}},
        )
    )
    return load_store(write_store(tmp_path / "w", rows, presets=("rti-osqp",)))


def test_metric_weights_and_worst_change_the_pick_as_by_hand(tmp_path):
    s = _weights_store(tmp_path)
    # pos_rmse only over the fixed scale 0.01 m:
    #   A (offline) 1.0, 3.2 -> mean 2.1, worst 3.2;  B (online) 1.2, 3.0 -> mean 2.1, worst 3.0;
    #   C (nominal) 5.0, 2.0 -> mean 3.5, worst 5.0.  A and B are equal: same cycle time and M -> the name
    sel = select(s, 25.0, rule=POS_ONLY)
    by = {c.config[0]: c.score for c in sel.feasible}
    assert by == pytest.approx({"offline-gp-mpc": 2.1, "online-gp-mpc": 2.1, "nominal-mpc": 3.5})
    assert sel.choice.config[0] == "offline-gp-mpc"
    worst = score.Rule(weights=(("pos_rmse", 1.0),), aggregate="worst", bootstrap=0, scales=(("pos_rmse", 0.01),))
    selw = select(s, 25.0, rule=worst)
    assert {c.config[0]: c.score for c in selw.feasible} == pytest.approx(
        {"offline-gp-mpc": 3.2, "online-gp-mpc": 3.0, "nominal-mpc": 5.0}
    )
    assert selw.choice.config[0] == "online-gp-mpc"
    # pos_rmse + yaw_rmse (weight 1 each, scales 0.01 m and 0.01 rad): a weighted sum
    #   A: ideal 1.0 + 5 = 6.0, noise 3.2 + 5 = 8.2 -> 7.1;  B: 1.2 + 1 = 2.2, 3.0 + 1 = 4.0 -> 3.1
    both = score.Rule(
        weights=(("pos_rmse", 1.0), ("yaw_rmse", 1.0)), bootstrap=0, scales=(("pos_rmse", 0.01), ("yaw_rmse", 0.01))
    )
    selb = select(s, 25.0, rule=both)
    assert {c.config[0]: c.score for c in selb.feasible}["online-gp-mpc"] == pytest.approx(3.1)
    assert {c.config[0]: c.score for c in selb.feasible}["offline-gp-mpc"] == pytest.approx(7.1)
    assert selb.choice.config[0] == "online-gp-mpc"
    # normalise = "best" keeps the previous rule (each metric over the best feasible candidate's mean):
    #   best ideal 0.010, sensor-noise 0.020: A 1.0, 1.6 -> 1.30; B 1.2, 1.5 -> 1.35; C 5.0, 1.0 -> 3.0
    old = score.Rule(weights=(("pos_rmse", 1.0),), bootstrap=0, normalise="best")
    by = {c.config[0]: c.score for c in select(s, 25.0, rule=old).feasible}
    assert by == pytest.approx({"offline-gp-mpc": 1.30, "online-gp-mpc": 1.35, "nominal-mpc": 3.0})


def test_suite_select_table_is_the_store_rule(tmp_path):
    rows = []
    for c in _weights_store(tmp_path).runs:
        rows.append(dict(c))
    st = write_store(
        tmp_path / "s2",
        rows,
        presets=("rti-osqp",),
        suite='id = "x"\n[select]\ndeadline_ms = 25.0\nmetrics = { pos_rmse = 1.0 }\naggregate = "worst"\n',
    )
    sel = select(load_store(st))
    assert sel.choice.config[0] == "online-gp-mpc" and "aggregate" in sel.rule_source


# ---- the bootstrap ------------------------------------------------------------------------------------------
def _cands(values: dict):
    """Scored candidates from {name: {noise_seed: pos_rmse}} on one problem and condition, gp seed 0."""
    out = []
    for i, (name, per) in enumerate(values.items()):
        cells = {("p", "sensor-noise", 0, n, 0): {"pos_rmse": v, "cycle_ms_median": 1.0 + i} for n, v in per.items()}
        out.append(score.Scored(name, cells, None, (name,)))
    return out


def _scored(values: dict, rule):
    cs = _cands(values)
    norm = {"p": {"pos_rmse": (1.0, "test")}}  # scale 1: the score is the mean pos_rmse
    for c in cs:
        c.score = score.score(c.cells, norm, rule)
        c.cycle = 1.0
    return cs, norm


def test_paired_bootstrap_against_hand_computed_case_and_deterministic():
    from scipy import stats

    vals = {"a": {0: 1.0, 1: 2.0, 2: 3.0, 3: 2.0}, "b": {0: 1.5, 1: 2.5, 2: 2.0, 3: 3.0}}
    rule = score.Rule(weights=(("pos_rmse", 1.0),), bootstrap=500, bootstrap_seed=7)
    cs, norm = _scored(vals, rule)
    a, b = cs
    assert (a.score, b.score) == (pytest.approx(2.0), pytest.approx(2.25))
    conf = score.paired_confidence(cs, a, norm, rule)
    # hand: per seed pair b - a = (0.5, 0.5, -1.0, 1.0); the score difference of a resample is their mean
    d = np.array([0.5, 0.5, -1.0, 1.0])
    ref = stats.bootstrap(
        (d,), np.mean, n_resamples=500, method="BCa", random_state=np.random.default_rng(7), confidence_level=0.95
    )
    assert b.diff == pytest.approx(d.mean())
    assert b.diff_interval == pytest.approx((ref.confidence_interval.low, ref.confidence_interval.high))
    assert b.diff_method == "BCa" and b.diff_interval[0] < 0 < b.diff_interval[1]  # contains 0: tied
    assert [c.key for c in score.tied_with(a, cs, rule)] == ["b"]
    assert conf.measurable and conf.pairs == 4 and 0 < conf.win_rate < 1
    again, _ = _scored(vals, rule)
    conf2 = score.paired_confidence(again, again[0], norm, rule)
    assert again[1].diff_interval == b.diff_interval and conf2.win_rate == conf.win_rate  # seeded
    other = score.Rule(weights=(("pos_rmse", 1.0),), bootstrap=500, bootstrap_seed=8)
    third, _ = _scored(vals, other)
    score.paired_confidence(third, third[0], norm, other)
    assert third[1].diff_interval != b.diff_interval
    # a candidate worse on every seed pair never wins a resample
    worse, _ = _scored({"a": {0: 1.0, 1: 2.0}, "b": {0: 1.5, 1: 2.5}}, rule)
    assert score.paired_confidence(worse, worse[0], norm, rule).win_rate == 1.0
    assert worse[1].diff_interval == (pytest.approx(0.5), pytest.approx(0.5))  # the same difference everywhere


def test_one_seed_pair_confidence_not_measurable():
    rule = score.Rule(weights=(("pos_rmse", 1.0),), bootstrap=500)
    cs, norm = _scored({"a": {0: 1.0}, "b": {0: 1.5}}, rule)
    conf = score.paired_confidence(cs, cs[0], norm, rule)
    assert conf.text() == "confidence: not measurable (1 GP seed, 1 noise seed)" and "%" not in conf.text()
    assert conf.win_rate is None and cs[1].diff_interval is None and cs[1].diff == pytest.approx(0.5)


def test_tie_rule_on_hand_made_intervals():
    x = score.Scored("x", {}, 20, ("x",), score=1.00, cycle=3.0, interval=(0.95, 1.10))
    y = score.Scored("y", {}, 20, ("y",), score=1.05, cycle=1.0, interval=(1.00, 1.12))  # 5 % worse, overlapping
    z = score.Scored("z", {}, 10, ("z",), score=1.20, cycle=0.5, interval=(1.15, 1.30))  # not overlapping
    best = score.Rule(normalise="best")  # the previous rule's ties (normalise = "best")
    order = score.rank([x, y, z], best)
    assert [c.key for c in order] == ["y", "x", "z"]  # tied -> the lower median cycle time
    assert [c.key for c in score.tied_with(y, [x, y, z], best)] == ["x"]
    x2 = score.Scored("x", {}, 20, ("x",), score=1.00, cycle=3.0, interval=(0.98, 0.995))
    assert [c.key for c in score.rank([x2, y, z], best)] == ["x", "y", "z"]  # no overlap, > 1 %: accuracy decides
    a = score.Scored("a", {}, 40, ("a",), score=1.00, cycle=1.0)  # no bootstrap: within 1 % ties
    b = score.Scored("b", {}, 10, ("b",), score=1.009, cycle=1.0)
    assert [c.key for c in score.rank([a, b], best)] == ["b", "a"]  # same cycle -> smaller M
    # fixed scales: a total order on (score at the resolution 0.01, cycle time, M); intervals do not reorder
    assert [c.key for c in score.rank([x, y, z])] == ["x", "y", "z"]
    assert [c.key for c in score.rank([a, b])] == ["a", "b"]  # 100 vs 101 at the resolution


def test_select_prints_win_rate_and_pooled_tail(tmp_path, capsys):
    rows = rows_of(
        "offline-gp-mpc", "rti-osqp", 20, {"sensor-noise": {"pos_rmse": 0.010}}, noise_seeds=(0, 1, 2)
    ) + rows_of("nominal-mpc", "rti-osqp", None, {"sensor-noise": {"pos_rmse": 0.02}}, noise_seeds=(0, 1, 2))
    for r, v in zip(rows[:3], (0.010, 0.012, 0.008)):
        r["pos_rmse"] = v
    st = write_store(
        tmp_path / "s",
        rows,
        presets=("rti-osqp",),
        steps=50,
        suite='id = "x"\n[select]\ndeadline_ms = 25.0\nbootstrap = 300\n',
    )
    assert main(["select", str(st)]) == 0
    out = capsys.readouterr().out
    assert "the rule picks it in 100 % of 300 paired resamples of the 3 (GP seed, noise seed) pairs" in out
    assert "pooled cycle time over 147 steps of 3 cells" in out  # 49 steps (k >= 1) x 3 cells
    doc = tomllib.loads((st / schema.DEPLOYMENT_TOML).read_text())
    ev = doc["evidence"]
    assert ev["win_rate"] == 1.0 and ev["pooled_cycle_samples"] == 147 and ev["conditions"] == ["sensor-noise"]
    assert ev["best_baseline"].startswith("nominal-mpc") and ev["margin_over_best_baseline"] > 0


def test_a_deeply_nested_condition_file_is_one_error_not_a_recursion(tmp_path):
    """Condition files go through the same TOML reader as problems and suites (nesting and integer limits)."""
    from mpcbench.errors import ProblemError
    from mpcbench.spec.conditions import load_condition

    f = tmp_path / "deep.toml"
    f.write_text('id = "deep"\nx = ' + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ProblemError) as exc:
        load_condition(f)
    assert str(f) in str(exc.value) and "\n" not in str(exc.value)
