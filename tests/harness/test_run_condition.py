"""`mpcbench run PROBLEM --condition NAME` (with or without `--config`) reproduces the store's row of that
condition: the position RMSE of a bench cell, to 1e-9, on the same machine."""

import json
from pathlib import Path

import pytest

from mpcbench.cli.main import main
from mpcbench.harness.store import check as store_check
from mpcbench.harness.store import schema

ROOT = Path(__file__).resolve().parents[2]

SUITE = """id = "cond"
problems = ["short"]
controllers = ["offline-gp-mpc"]
solvers = ["rti-daqp"]
support_sizes = [10]
conditions = ["ideal", "sensor-noise"]
repeats = 1
timing = true
[machine]
cores = 1
[select.require]   # a 0.5 s run is mostly its initial transient: the user's own, looser bound
pos_rmse = 1.0
"""


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """A two-cell store (ideal and sensor-noise) of a 0.5 s lemniscate, and its deployment (the pick)."""
    d = tmp_path_factory.mktemp("cond")
    (d / "problems").mkdir()
    text = (ROOT / "problems" / "lemniscate.toml").read_text()
    text = text.replace('id = "lemniscate"', 'id = "short"').replace("[reference]", "duration = 0.5\n\n[reference]", 1)
    (d / "problems" / "short.toml").write_text(text)
    (d / "suites").mkdir()
    (d / "suites" / "cond.toml").write_text(SUITE)
    dirs = ["--problems-dir", str(d / "problems")]
    out = d / "st"
    assert main(["bench", "--suite", "cond", "--suites-dir", str(d / "suites"), "--out", str(out)] + dirs) == 0
    assert main(["select", str(out), "--deadline-ms", "1000"]) == 0
    rows = {r["condition"]: r for r in store_check.read_table(out / schema.RUNS_CSV, schema.RUN_COLUMNS)}
    return d, dirs, out, rows


def _run(d, dirs, tag, *extra):
    js = d / f"{tag}.json"
    assert main(["run", "short", *extra, "--out", str(d / "o"), "--json", str(js), "--no-plot"] + dirs) == 0
    return json.loads(js.read_text())


@pytest.mark.parametrize("condition", ["sensor-noise", "ideal"])
def test_run_config_condition_reproduces_the_store_row(store, condition):
    d, dirs, out, rows = store
    res = _run(d, dirs, f"cfg-{condition}", "--config", str(out / schema.DEPLOYMENT_TOML), "--condition", condition)
    assert res["condition"]["id"] == condition
    assert res["metrics"]["pos_rmse"] == pytest.approx(rows[condition]["pos_rmse"], rel=0, abs=1e-9)
    assert res["metrics"]["yaw_rmse"] == pytest.approx(rows[condition]["yaw_rmse"], rel=0, abs=1e-9)


def test_run_condition_without_config_is_the_bench_cell(store):
    d, dirs, out, rows = store
    cfg = ["--controller", "offline-gp-mpc", "--solver", "rti-daqp", "--support-size", "10"]
    res = _run(d, dirs, "plain-noise", *cfg, "--condition", "sensor-noise")
    assert res["metrics"]["pos_rmse"] == pytest.approx(rows["sensor-noise"]["pos_rmse"], rel=0, abs=1e-9)
    plain = _run(d, dirs, "plain", *cfg)  # no condition: the problem as is, i.e. the ideal row
    assert plain["condition"]["id"] == "ideal"
    assert plain["metrics"]["pos_rmse"] == pytest.approx(rows["ideal"]["pos_rmse"], rel=0, abs=1e-9)
    assert abs(res["metrics"]["pos_rmse"] - plain["metrics"]["pos_rmse"]) > 1e-6  # the condition acted


def test_unknown_condition_is_one_line_with_did_you_mean(capsys, tmp_path):
    assert main(["run", "lemniscate", "--controller", "pid", "--condition", "sensor-nois", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--condition" in err and "did you mean 'sensor-noise'" in err
    assert not any(tmp_path.iterdir())  # nothing written


def test_a_prefix_of_condition_is_not_taken_for_another_flag(tmp_path):
    with pytest.raises(SystemExit) as ei:
        main(["run", "lemniscate", "--controller", "pid", "--conditio", "sensor-noise", "--out", str(tmp_path)])
    assert ei.value.code == 2
