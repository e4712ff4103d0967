"""Issue 30 point 7: the report's Settings table says the sensor noise per condition, and that `ideal` cells of a
problem with its own sensor noise keep it."""

import json

from mpcbench.cli.main import main
from mpcbench.harness.store import schema

import storegen


def _set_noise(store, row, noise, data=None):
    f = store / row["run_file"]
    js = json.loads(f.read_text())
    rec = js["settings"]["problem"]["record"]
    rec["sensor"] = {"noise_std": noise}
    if data is not None:
        rec["gp"]["data"] = data
    f.write_text(json.dumps(js))


def _settings_row(store, problem="lemniscate") -> str:
    text = (store / schema.REPORT_MD).read_text()
    sec = text.split("## Settings", 1)[1].split("\n## ", 1)[0]
    return next(ln for ln in sec.splitlines() if ln.startswith(f"| {problem} |")), sec


def test_noise_only_under_one_condition_is_said_per_condition(tmp_path, capsys):
    rows = [storegen.row(), storegen.row(condition="sensor-noise")]
    st = storegen.write_store(tmp_path / "s", rows)
    _set_noise(st, rows[0], [0.0] * 6)
    _set_noise(st, rows[1], [0.02] * 6)
    assert main(["report", str(st)]) == 0
    line, sec = _settings_row(st)
    assert "| ideal: no, sensor-noise: yes |" in line
    assert "keep the problem's own sensor noise" not in sec


def test_ideal_cells_of_a_noisy_log_trained_problem_say_they_keep_its_noise(tmp_path, capsys):
    rows = [storegen.row()]
    st = storegen.write_store(tmp_path / "s", rows)
    _set_noise(st, rows[0], [0.01] * 6, data=[{"file": "logs/vehicle.csv", "sha256": "0" * 64}])
    assert main(["report", str(st)]) == 0
    line, sec = _settings_row(st)
    assert "| yes |" in line
    assert "`ideal` cells of `lemniscate` keep the problem's own sensor noise" in sec
    assert "training logs were recorded under" in sec
