"""Accuracy and timing as two roles of a measurement (suite ``roles = "split"``, store column ``role``).

Accuracy cells run untimed at every seed pair on a pool of processes; timed cells run alone, `repeats`
times, at the first seed pair. The independent check: an untimed closed loop in another process gives
the very same tracking metrics as the timed one (accuracy needs no isolation)."""

import json
from collections import Counter

import pytest

from mpcbench.errors import ProblemError
from mpcbench.harness.plan import expand
from mpcbench.harness.plan.suites import load_suite
from mpcbench.harness.run import cells
from mpcbench.harness.run.executors import SerialExecutor
from mpcbench.harness.run.runner import accuracy_workers, run_bench
from mpcbench.harness.store import check as store_check
from mpcbench.harness.store import schema

SPLIT = """id = "split"
problems = ["lemniscate"]
controllers = ["pid", "nominal-mpc", "offline-gp-mpc"]
solvers = ["rti-daqp"]
support_sizes = [10]
gp_seeds = [0, 1, 2]
noise_seeds = [0, 1, 2, 3, 4]
conditions = ["ideal", "sensor-noise"]
repeats = 3
timing = true
roles = "split"
crosscheck = true
crosscheck_samples = 2
[machine]
cores = 1
accuracy_workers = 2
[overrides]
duration = [0.5]
"""


def _suite(tmp_path, body=SPLIT, sid="split"):
    d = tmp_path / "suites"
    d.mkdir(exist_ok=True)
    (d / f"{sid}.toml").write_text(body.replace('id = "split"', f'id = "{sid}"'))
    return load_suite(sid, [str(d)])


def test_split_expansion_times_the_first_seed_pair_and_measures_accuracy_at_every_pair(tmp_path):
    cs, _, checks = expand.expand(_suite(tmp_path), versions={})
    timed = [c for c in cs if c.timed]
    acc = [c for c in cs if not c.timed]
    # timed: the first seed pair (g0, n0), 3 repeats, per condition x configuration (pid, nominal, offline)
    assert {(c.gp_seed, c.noise_seed) for c in timed} == {(0, 0)}
    assert Counter(c.repeat for c in timed) == {0: 6, 1: 6, 2: 6}
    assert {c.role for c in timed if c.repeat == 0} == {"both"} and {c.role for c in timed if c.repeat} == {"timing"}
    # accuracy: every other pair once, untimed; ideal has no noise (one noise seed); no GP seed without a GP
    assert {c.role for c in acc} == {"accuracy"} and {c.repeat for c in acc} == {0}
    for cond, ctl in {(c.condition, c.controller) for c in cs}:
        got = {
            (c.gp_seed, c.noise_seed) for c in cs if c.role != "timing" and c.condition == cond and c.controller == ctl
        }
        gps = range(3) if ctl == "offline-gp-mpc" else [0]
        ns = range(5) if cond == "sensor-noise" else [0]
        assert got == {(g, n) for g in gps for n in ns}
    n_acc = sum(1 for c in cs if c.role in ("accuracy", "both"))
    assert n_acc == (1 + 1 + 3) + (5 + 5 + 15)  # ideal: pid, nominal, 3 GP seeds; sensor-noise: x 5 noise seeds
    assert len({c.key for c in cs}) == len(cs)  # the store key stays unique (roles differ by seed pair or repeat)
    assert {c.gp_seed for c in checks} == {0}  # cross-checks at the timed GP seed only
    assert len({c.config_hash for c in acc}) == len(acc)  # untimed cells hash apart from timed ones


def test_joint_suites_keep_one_role_per_row(tmp_path):
    body = SPLIT.replace('roles = "split"\n', "").replace("gp_seeds = [0, 1, 2]", "gp_seeds = [0, 1]")
    cs, _, _ = expand.expand(_suite(tmp_path, body), versions={})
    assert {c.role for c in cs} == {"both"} and all(c.timed for c in cs)
    assert {c.gp_seed for c in cs if c.controller == "pid"} == {0}  # no GP: measured at the first GP seed only
    untimed = body.replace("timing = true", "timing = false")
    assert {c.role for c in expand.expand(_suite(tmp_path, untimed, "u"), versions={})[0]} == {"accuracy"}


@pytest.mark.parametrize(
    "old, new, key",
    [
        ('roles = "split"', 'roles = "spilt"', "roles"),
        ('roles = "split"', "roles = 1", "roles"),
        ("accuracy_workers = 2", "accuracy_workers = 0", "machine.accuracy_workers"),
        ("timing = true", "timing = false", "roles"),  # nothing timed to split from
    ],
)
def test_bad_role_settings_are_one_line_errors(tmp_path, old, new, key):
    with pytest.raises(ProblemError, match=key) as ei:
        _suite(tmp_path, SPLIT.replace(old, new))
    assert "\n" not in str(ei.value)
    if "spilt" in new:
        assert "did you mean 'split'" in str(ei.value)


def test_accessors_read_each_role():
    rows = [
        {"role": "accuracy", "timed": False},
        {"role": "both", "timed": True},
        {"role": "timing", "timed": True},
        {"role": None, "timed": True},  # not migrated: both
        {"role": None, "timed": False},
        {"role": None, "timed": True, "rt_policy": "hold"},
    ]
    assert [schema.role_of(r) for r in rows] == ["accuracy", "both", "timing", "both", "accuracy", "both"]
    assert schema.accuracy_rows(rows) == [rows[0], rows[1], rows[3], rows[4], rows[5]]
    assert schema.timing_rows(rows) == [rows[1], rows[2], rows[3], rows[5]]
    assert schema.migrate_row({"timed": True}, 3)["role"] == "both"
    assert schema.migrate_row({"timed": False}, 3)["role"] == "accuracy"


def test_split_bench_runs_accuracy_on_a_pool_and_matches_the_timed_closed_loop(tmp_path):
    body = (
        SPLIT.replace('controllers = ["pid", "nominal-mpc", "offline-gp-mpc"]', 'controllers = ["nominal-mpc"]')
        .replace("noise_seeds = [0, 1, 2, 3, 4]", "noise_seeds = [0, 1]")
        .replace('conditions = ["ideal", "sensor-noise"]', 'conditions = ["sensor-noise"]')
        .replace("repeats = 3", "repeats = 2")
        .replace("crosscheck = true", "crosscheck = false")
    )
    suite = _suite(tmp_path, body)
    assert accuracy_workers(suite, SerialExecutor()) == 2
    out = tmp_path / "st"
    res = run_bench(suite, out, SerialExecutor(), echo=lambda *a, **k: None, progress="lines")
    assert res["counts"] == {"done": 3}
    rows = store_check.read_table(out / schema.RUNS_CSV, schema.RUN_COLUMNS)
    by = {(r["controller"], r["noise_seed"], r["repeat"]): r for r in rows}
    assert Counter(r["role"] for r in rows) == {"both": 1, "timing": 1, "accuracy": 1}
    for r in rows:  # accuracy rows ran in the pool's processes, timed rows in fresh children of this one
        assert r["timed"] == (r["role"] != "accuracy")
        assert r["worker"].startswith("accuracy-") == (r["role"] == "accuracy")
    machine = json.loads((out / schema.MACHINE_JSON).read_text())
    assert machine["executor"]["accuracy_pool"]["workers"] == 2
    # the timed repeats of one seed pair have one trajectory; an untimed run of that pair gives the same
    for ctl in ("nominal-mpc",):
        assert by[(ctl, 0, 0)]["pos_rmse"] == by[(ctl, 0, 1)]["pos_rmse"]
        assert by[(ctl, 1, 0)]["pos_rmse"] != by[(ctl, 0, 0)]["pos_rmse"]  # the noise seed varies
    spec = next(c for c in expand.expand(suite, versions={})[0] if c.controller == "nominal-mpc" and c.role == "both")
    again = cells.run_cell(spec.replace(timed=False).to_dict())["row"]  # untimed, in this process
    ref = by[("nominal-mpc", 0, 0)]
    for m in ("pos_rmse", "pos_me", "yaw_rmse", "yaw_me"):
        assert again[m] == pytest.approx(ref[m], rel=1e-12, abs=0)
    assert schema.accuracy_rows(rows) and all(r["noise_seed"] in (0, 1) for r in schema.accuracy_rows(rows))
    assert {r["repeat"] for r in schema.timing_rows(rows)} == {0, 1}


def test_dry_run_counts_roles_and_splits_the_estimate(tmp_path):
    from mpcbench.harness.run.runner import dry_run

    suite = _suite(tmp_path)
    lines: list = []
    res = dry_run(suite, tmp_path / "none", echo=lambda *a, **k: lines.append(" ".join(map(str, a))))
    head = next(x for x in lines if x.startswith("suite split:"))
    cs = expand.expand(suite, versions={})[0]
    n = Counter(c.role for c in cs)
    assert f"roles accuracy {n['accuracy']}, timing {n['timing']}, both {n['both']}" in head
    assert "on 2 processes, then timed cells alone" in head
    from mpcbench.harness.plan.estimates import estimate_crosscheck_s, estimate_s

    timed = sum(estimate_s(c) for c in cs if c.timed)
    untimed = sum(estimate_s(c) for c in cs if not c.timed)
    cc = sum(estimate_crosscheck_s(s, cs) for s in expand.expand(suite, versions={})[2])
    assert res["estimate_s"] == pytest.approx(timed + (untimed + cc) / 2)  # two processes share the untimed part
    assert not (tmp_path / "none").exists()


def test_a_planned_cells_key_is_the_key_of_the_row_it_writes(tmp_path):
    """Resume matches a planned cell to its stored row by key: `expand.spec_key` (the planner's) must equal
    the key of the row the cell writes (`cells.base_row`, read back as a `RunKey`), and the cross-check's
    key the group of its rows (`schema.CROSSCHECK_GROUP`); keys are derived from `schema.KEY`, not by position."""
    from mpcbench.harness.store.rows import CrosscheckKey, RunKey

    body = SPLIT + '[realtime]\npolicy = ["hold"]\ntarget_slowdown = [2.0]\n'
    cs, _, checks = expand.expand(_suite(tmp_path, body), versions={})
    assert any(c.rt_policy for c in cs) and any(c.controller == "pid" for c in cs) and checks
    for c in cs:
        assert isinstance(c.key, RunKey) and c.key == RunKey.of(cells.base_row(c))
        assert c.key.cell == tuple(getattr(c.key, k) for k in schema.KEY if k not in ("suite", "repeat"))
    for x in checks:
        row = dict(x.to_dict(), overrides=x.overrides_json, preset=x.presets[0])
        assert x.key == CrosscheckKey.of(row).group and len(x.key) == len(schema.CROSSCHECK_KEY) - 1


def test_one_provenance_for_done_failure_and_crosscheck_rows(tmp_path):
    """Every row kind takes its key and provenance columns from `store.provenance.provenance`: a failure row
    (`cells.failed`) carries the planned cell's key, hashes and fingerprint; a cross-check's rows (computed
    or an error) carry the cross-check's group key and hash."""
    from mpcbench.harness.run.crosscheck_cell import _adopt
    from mpcbench.harness.store.fingerprint import code_fingerprint
    from mpcbench.harness.store.provenance import provenance
    from mpcbench.harness.store.rows import CrosscheckKey, RunKey

    cs, _, checks = expand.expand(_suite(tmp_path), versions={})
    for c in (cs[0], cs[-1]):
        row = cells.failed(c, "error", "boom").row
        assert RunKey.of(row) == c.key and row["config_hash"] == c.config_hash and row["run_status"] == "error"
        assert row["code_fingerprint"] == code_fingerprint() and row["schema_version"] == schema.SCHEMA_VERSION
        assert row["preset_hash"] == c.preset_hash and row["problem_hash"] == c.problem_hash
        assert set(row) == set(schema.RUN_COLUMNS)
    x = checks[0]
    rows = _adopt([{"preset": p, "verdict": "pass"} for p in x.presets], x)
    assert [CrosscheckKey.of(r).group for r in rows] == [x.key] * len(x.presets)
    assert {r["config_hash"] for r in rows} == {x.config_hash} and {r["code_fingerprint"] for r in rows} == {
        code_fingerprint()
    }
    lost = provenance("crosscheck", x)  # the runner's rows for a cross-check that returned nothing
    assert tuple(lost[k] for k in schema.CROSSCHECK_GROUP) == x.key and lost["code_fingerprint"] is None
    assert provenance("runs", run_id="r1", git=("abc", False)) == {
        "run_id": "r1",
        "git_commit": "abc",
        "git_dirty": False,
    }
