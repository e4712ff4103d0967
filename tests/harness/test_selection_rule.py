"""The selection rule of docs/selection.md: the metric registry, fixed scales, requirements as feasibility,
and independence of the pick from the other candidates (committed stores and random synthetic ones)."""

import ast
import math
import shutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mpcbench.control import metric_registry as reg
from mpcbench.errors import UserError
from mpcbench.harness.plan.rule import parse_select_rule
from mpcbench.harness.select import scales as scalemod
from mpcbench.harness.select import score
from mpcbench.harness.select.selection import select
from mpcbench.harness.store import schema
from mpcbench.harness.store.reader import load_store
from storegen import ROOT, row, write_store

NO_BOOT = score.Rule(bootstrap=0)


# ---- the registry -----------------------------------------------------------------------------------
def test_every_registered_metric_is_a_store_column():
    for m in reg.METRICS:
        assert m.column in schema.RUN_COLUMNS, m.name
        assert m.per is None or m.per in schema.RUN_COLUMNS, m.name
        assert m.unit and m.description and m.direction == "lower"
    assert reg.TRACKING == ("pos_rmse", "pos_me", "yaw_rmse", "yaw_me")
    assert set(reg.REQUIRE_METRICS) >= {"pos_rmse", "pos_me", "yaw_me", "miss_rate", "miss_streak_max"}


def test_metric_names_are_listed_in_one_place():
    """No module of mpcbench/ but the registry (and the store's column table) writes a literal list, tuple or
    set of two or more registered metric names (a dict literal is a record of values, not a list of metrics)."""
    names = set(reg.BY_NAME)
    allowed = {ROOT / "mpcbench/control/metric_registry.py", ROOT / "mpcbench/harness/store/schema.py"}
    hits = []
    for path in sorted((ROOT / "mpcbench").rglob("*.py")):
        if path in allowed:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            elts = node.elts if isinstance(node, (ast.Tuple, ast.List, ast.Set)) else []
            found = {e.value for e in elts if isinstance(e, ast.Constant) and e.value in names}
            if len(found) >= 2:
                hits.append(f"{path.relative_to(ROOT)}:{node.lineno}: {sorted(found)}")
    assert not hits, "metric names listed outside the registry:\n" + "\n".join(hits)


# ---- scales and requirements ---------------------------------------------------------------------------
def test_default_scales_derive_from_the_reference_extent(tmp_path):
    st_ = load_store(write_store(tmp_path / "s", [row()], problems=("lemniscate",)))
    facts = scalemod.problem_facts(st_, "lemniscate")
    # lemniscate: x = 1.5 cos(wt) - 1.5 spans 3 m, y = cos sin spans 1 m, z = 0.5 sin spans 1 m
    assert facts.extent_m == pytest.approx(math.sqrt(3**2 + 1 + 1))
    sc = scalemod.scales_for(score.Rule(), facts)
    assert sc["pos_rmse"][0] == pytest.approx(0.01 * math.sqrt(11)) and sc["yaw_me"][0] == 0.05
    req = {m: b for m, b, _ in scalemod.requirements_for(score.Rule(), facts, realtime=False)}
    assert req == pytest.approx(
        {"pos_rmse": 0.05 * math.sqrt(11), "pos_me": 0.1 * math.sqrt(11), "yaw_me": math.pi / 2}
    )
    rt = {m: b for m, b, _ in scalemod.requirements_for(score.Rule(), facts, realtime=True)}
    assert rt["miss_rate"] == 0.5 and rt["miss_streak_max"] == 20  # 1 s at dt = 0.05 s


def test_scale_and_requirement_keys_are_validated():
    ok = parse_select_rule({"scales": {"pos_rmse": 0.02}, "require": {"pos_me": 0.5}}, "s.toml")
    assert ok.scales == (("pos_rmse", 0.02),) and ok.require == (("pos_me", 0.5),)
    assert parse_select_rule({}, "s.toml").require is None  # none set: the defaults apply
    for sel, msg in (
        ({"scales": {"pos_rmse": 0}}, "s.toml: select.scales.pos_rmse: expected a scale > 0 [m], got 0"),
        ({"scales": {"speed": 1.0}}, "s.toml: select.scales.speed: expected a metric name"),
        ({"require": {"pos_me": -1}}, "s.toml: select.require.pos_me: expected an upper bound >= 0 [m], got -1"),
        ({"require": {"cycle_ms_p99": 1}}, "s.toml: select.require.cycle_ms_p99: expected a metric name"),
        ({"require": {"pos_me": "big"}}, "select.require.pos_me: expected an upper bound >= 0 [m], got 'big'"),
        ({"normalise": "worst"}, 's.toml: select.normalise: expected "fixed"'),
    ):
        with pytest.raises(UserError) as e:
            parse_select_rule(sel, "s.toml")
        assert msg in str(e.value)


def _grid(controller, solver, M, conds=("ideal", "sensor-noise"), seeds=(0, 1), **metrics):
    return [
        row(p, controller, solver, M, noise_seed=n, condition=c, **metrics)
        for p in ("lemniscate",)
        for c in conds
        for n in seeds
    ]


def test_a_bound_broken_on_one_cell_is_infeasible_and_named_with_its_value(tmp_path):
    rows = _grid("offline-gp-mpc", "ipopt", 20, pos_rmse=0.010) + _grid("nominal-mpc", "ipopt", None, pos_rmse=0.05)
    bad = next(r for r in rows if r["controller"] == "offline-gp-mpc" and r["condition"] == "sensor-noise")
    bad["pos_me"] = 0.5  # one cell over the default 10 position scales = 0.332 m
    sel = select(load_store(write_store(tmp_path / "s", rows)), 25.0, rule=NO_BOOT)
    rej = {c.config[0]: c for c in sel.rejected}["offline-gp-mpc"]
    assert rej.criterion == "requirement"
    assert rej.reason.startswith(f"pos_me <= {0.1 * math.sqrt(11):.4g} m (default: 10 position scales")
    assert "0.5 m on lemniscate [sensor-noise] (gp_seed 0, noise_seed 0, repeat 0)" in rej.reason
    assert f"{0.5 - 0.1 * math.sqrt(11):.4g} m over" in rej.reason and "(1 of 4 cells)" in rej.reason
    assert sel.choice.config[0] == "nominal-mpc"
    # the suite's [select.require] replaces the defaults
    suite = 'id = "x"\n[select]\ndeadline_ms = 25.0\nbootstrap = 0\n[select.require]\npos_rmse = 0.03\n'
    sel = select(load_store(write_store(tmp_path / "t", rows, suite=suite)))
    assert sel.choice.config[0] == "offline-gp-mpc"
    rej = {c.config[0]: c for c in sel.rejected}["nominal-mpc"]
    assert rej.reason.startswith("pos_rmse <= 0.03 m (the suite's [select.require]): 0.05 m on lemniscate [ideal]")


# ---- independence ------------------------------------------------------------------------------------------
def _pick_survives_removals(store, rule, deadline=None, target_slowdown=None, limit=None):
    sel = select(store, deadline, rule=rule, target_slowdown=target_slowdown)
    if sel.choice is None:
        return sel, 0
    others = [c for c in sel.candidates if c is not sel.choice][:limit]
    for c in others:
        keep = [r for r in store.runs if not any(r is v for v in c.cells.values())]
        again = select(store, deadline, rule=rule, rows=keep, target_slowdown=target_slowdown)
        assert again.choice.config == sel.choice.config, f"removing {c.label} moved the pick"
        assert again.choice.score == pytest.approx(sel.choice.score)
    return sel, len(others)


@pytest.mark.parametrize(
    "store, deadline, slowdown",
    [
        ("latest", None, None),
        ("latest", 2.0, None),  # the tight deadline of the ladder that something meets (1 ms: nothing, 2026-12-22)
        ("realtime", None, 4.0),
        ("realtime", None, 16.0),
        ("speed", None, None),
    ],
)
def test_removing_a_non_winner_never_changes_the_pick_on_committed_stores(store, deadline, slowdown):
    path = ROOT / "reports" / store
    if not (path / schema.RUNS_CSV).is_file():
        pytest.skip(f"no committed store {path}")
    s = load_store(path)
    sel, n = _pick_survives_removals(s, score.Rule(bootstrap=0), deadline, slowdown)
    assert sel.choice is not None and n >= 3


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    seed=st.integers(0, 10_000),
    n_cfg=st.integers(3, 7),
    aggregate=st.sampled_from(["mean", "worst"]),
)
def test_removing_a_non_winner_never_changes_the_pick_on_random_stores(tmp_path_factory, seed, n_cfg, aggregate):
    import numpy as np

    rng = np.random.default_rng(seed)
    solvers = ["ipopt", "sqp-osqp", "rti-osqp"]
    rows = []
    for i in range(n_cfg):
        ctl = ["offline-gp-mpc", "online-gp-mpc", "nominal-mpc", "pid"][i % 4]
        solver, M = ("", None) if ctl == "pid" else (solvers[i % 3], None if ctl == "nominal-mpc" else 10 + i)
        base = rng.uniform(0.005, 0.06)
        median = float(rng.choice([1.0, 2.0, 3.0]))
        for c in ("ideal", "sensor-noise"):
            for n in (0, 1, 2):
                rows.append(
                    row(
                        "lemniscate",
                        ctl,
                        solver,
                        M,
                        noise_seed=n,
                        condition=c,
                        overrides="{}" if i < 4 else f'{{"horizon": {i}}}',
                        pos_rmse=base * rng.uniform(0.8, 1.2),
                        pos_me=3 * base * rng.uniform(0.8, 1.6),
                        yaw_rmse=rng.uniform(0.005, 0.05),
                        yaw_me=rng.uniform(0.01, 0.2),
                        cycle_ms_median=median,
                        cycle_ms_p99=float(rng.uniform(1.0, 40.0)),
                    )
                )
    path = write_store(tmp_path_factory.mktemp("rand") / "s", rows, problems=("lemniscate",))
    rule = score.Rule(bootstrap=0, aggregate=aggregate)
    _pick_survives_removals(load_store(path), rule, 25.0)
    shutil.rmtree(path)


def test_best_normalisation_is_order_dependent_and_says_so(tmp_path):
    """The previous rule (normalise = "best") divides by the best candidate's value: removing a loser (pid)
    moves the pick; the fixed default does not."""
    rows = (
        _grid("offline-gp-mpc", "ipopt", 20, pos_rmse=0.010, yaw_rmse=0.021)
        + _grid("online-gp-mpc", "ipopt", 20, pos_rmse=0.012, yaw_rmse=0.020)
        + _grid("pid", "", None, pos_rmse=0.5, yaw_rmse=0.001)
    )
    s = load_store(write_store(tmp_path / "s", rows))
    w = (("pos_rmse", 1.0), ("yaw_rmse", 1.0))
    old = score.Rule(bootstrap=0, weights=w, normalise="best", require=())
    no_pid = [r for r in s.runs if r["controller"] != "pid"]
    # with pid (best yaw 0.001): offline (1 + 21) / 2 = 11.0, online (1.2 + 20) / 2 = 10.6, pid (50 + 1) / 2 = 25.5
    with_pid = select(s, 25.0, rule=old)
    assert [c.score for c in with_pid.feasible] == pytest.approx([10.6, 11.0, 25.5])
    # without pid (best yaw 0.020): offline (1 + 1.05) / 2 = 1.025, online (1.2 + 1) / 2 = 1.1
    without = select(s, 25.0, rule=old, rows=no_pid)
    assert (with_pid.choice.config[0], without.choice.config[0]) == ("online-gp-mpc", "offline-gp-mpc")
    assert any("depends on which other candidates ran" in n for n in with_pid.notes)
    fixed = score.Rule(bootstrap=0, weights=w, require=())
    assert select(s, 25.0, rule=fixed).choice.config == select(s, 25.0, rule=fixed, rows=no_pid).choice.config


def test_scores_compare_across_deadlines(tmp_path):
    rows = _grid("offline-gp-mpc", "ipopt", 20, cycle_ms_p99=8.0) + _grid(
        "nominal-mpc", "rti-osqp", None, cycle_ms_p99=0.5
    )
    s = load_store(write_store(tmp_path / "s", rows))
    a = {c.label: c.score for c in select(s, 25.0, rule=NO_BOOT).feasible}
    b = {c.label: c.score for c in select(s, 1.0, rule=NO_BOOT).feasible}
    assert len(a) == 2 and len(b) == 1 and all(b[k] == a[k] for k in b)  # the same configuration, the same score


def test_copy_of_committed_store_selects(tmp_path):
    src = ROOT / "reports" / "latest"
    if not (src / schema.RUNS_CSV).is_file():
        pytest.skip("no committed reports/latest")
    dst = tmp_path / "latest"
    shutil.copytree(src, dst)
    sel = select(load_store(dst))
    assert sel.confidence is not None and sel.choice is not None
    assert Path(dst / schema.RUNS_CSV).is_file()


# ---- the deployment judged alone -------------------------------------------------------------------------
def test_deployment_carries_what_judges_it_alone(tmp_path):
    import tomllib

    from mpcbench.cli.main import main
    from mpcbench.harness.select.deploy import load_deployment

    ov = '{"duration": 3.0, "horizon": 8}'  # a scenario override (kept out) and a configuration one (kept)
    rows = [r | {"overrides": ov, "code_fingerprint": "fp-1"} for r in _grid("offline-gp-mpc", "ipopt", 20)]
    for r in rows:
        r["pos_rmse"] = 0.010 if r["condition"] == "ideal" else 0.014
    path = write_store(tmp_path / "s", rows, suite='id = "x"\n[select]\ndeadline_ms = 25.0\nbootstrap = 0\n')
    cdir = path / "inputs" / "conditions"
    cdir.mkdir(parents=True)
    shutil.copy(ROOT / "conditions" / "sensor-noise.toml", cdir / "sensor-noise.toml")
    assert main(["select", str(path)]) == 0
    doc = tomllib.loads((path / schema.DEPLOYMENT_TOML).read_text())
    assert doc["schema_version"] == 3 and doc["overrides"] == {"horizon": 8}
    assert doc["evidence"]["scenario_overrides"] == '{"duration": 3.0}'
    assert doc["provenance"]["code_fingerprints"] == ["fp-1"] and doc["provenance"]["versions"]["casadi"] == "3.8.2"
    assert doc["conditions"]["sensor-noise"]["sensor"]["position"] == 0.005
    assert doc["conditions"]["ideal"]["note"] == "no snapshot"
    sel = doc["selection"]
    assert sel["weights"] == {"pos_rmse": 1.0, "pos_me": 1.0, "yaw_rmse": 1.0, "yaw_me": 1.0}
    assert sel["scales"]["lemniscate"]["pos_rmse"]["value"] == pytest.approx(0.01 * math.sqrt(11))
    assert [r["metric"] for r in sel["requirements"]] == ["pos_rmse", "pos_me", "yaw_me"]
    vals = {v["condition"]: v for v in doc["values"]}
    assert vals["ideal"]["pos_rmse"] == pytest.approx(0.010) and vals["sensor-noise"]["pos_rmse"] == pytest.approx(
        0.014
    )
    assert vals["sensor-noise"]["noise_seeds"] == [0, 1] and "pos_rmse" not in doc["problems"][0]
    assert load_deployment(path / schema.DEPLOYMENT_TOML).overrides == {"horizon": 8}


def test_timing_from_timed_rows_accuracy_from_all(tmp_path):
    """Untimed accuracy rows (timed = false, e.g. extra seeds run in parallel) do not count as deadline evidence
    beside timed rows; their accuracy counts."""
    rows = _grid("offline-gp-mpc", "ipopt", 20, seeds=(0, 1, 2), pos_rmse=0.010, cycle_ms_p99=4.0)
    for r in rows:
        if r["noise_seed"] > 0:
            r.update(timed=False, cycle_ms_p99=90.0, cycle_ms_median=50.0, pos_rmse=0.013)
    sel = select(load_store(write_store(tmp_path / "s", rows)), 25.0, rule=NO_BOOT)
    ch = sel.choice
    assert ch is not None and ch.cycle_p99_max == 4.0 and ch.cycle_median_mean == 2.0
    assert ch.metrics["pos_rmse"]["ideal"] == pytest.approx((0.010 + 0.013 + 0.013) / 3)


def test_p99_upper_bound_is_the_order_statistic_by_hand():
    import numpy as np

    # P(Binomial(n, 0.99) <= n - 1) = 1 - 0.99^n: >= 0.95 from n = 299 (0.9505) on, so the bound is the maximum there
    a = np.arange(1.0, 300.0)  # 299 samples 1..299
    assert 1 - 0.99**299 >= 0.95 > 1 - 0.99**298
    assert score.p99_upper_bound(a) == 299.0
    assert score.p99_upper_bound(a[:298]) is None  # too few samples for a 95 % bound on the p99
    # n = 1000: the smallest k with P(Bin(1000, 0.99) <= k - 1) >= 0.95 is 996 (searched with the binomial cdf)
    from scipy import stats

    k = next(k for k in range(1, 1001) if stats.binom.cdf(k - 1, 1000, 0.99) >= 0.95)
    assert score.p99_upper_bound(np.arange(1.0, 1001.0)) == float(k)


def test_report_names_the_bound_a_candidate_broke(tmp_path):
    from mpcbench.cli.main import main

    rows = _grid("offline-gp-mpc", "ipopt", 20, pos_rmse=0.010) + _grid("pid", "", None, pos_rmse=0.5)
    path = write_store(tmp_path / "s", rows, suite='id = "x"\n[select]\ndeadline_ms = 25.0\nbootstrap = 0\n')
    assert main(["report", str(path)]) == 0
    md = (path / "report.md").read_text()
    why = md[md.index("## Why this pick") : md.index("## Settings")]
    assert "| pid / - / M=- | **broken** 0.5 (4/4 cells) |" in why
    assert "- pid / - / M=-: pos_rmse <= 0.1658 m (default: 5 position scales (0.03317 m)): 0.5 m on lemniscate" in why
