"""benchmarks/scale_harness.py keeps running (tiny sizes; its numbers are not checked, its bookkeeping is)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import mpcbench

ROOT = Path(__file__).resolve().parents[2]


def test_scale_harness_measures_through_the_runner_and_extrapolates_what_does_not_fit(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(Path(mpcbench.__file__).resolve().parent.parent))
    out = tmp_path / "scale.json"
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "scale_harness.py"),
            "--sizes",
            "8,16",
            "--executors",
            "serial,process",
            "--workers",
            "2",
            "--no-empty",
            "--budget-s",
            "1",
            "--workdir",
            str(tmp_path / "w"),
            "--json",
            str(out),
            "--table",
            str(tmp_path / "t.md"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads(out.read_text())
    got = {(m["executor"], m["cells"]): m for m in doc["results"]}
    assert set(got) == {("serial", 8), ("process", 8), ("serial", 16), ("process", 16)}
    for kind, w in (("serial", 1), ("process", 2)):
        m = got[(kind, 8)]  # measured: every cell a real, stored, done row
        assert not m.get("extrapolated") and m["rows"] == 8 and m["statuses"] == {"done": 8} and m["workers"] == w
        assert m["cell_wall_ms_mean"] > 0 and m["client_peak_rss_mib"] > 0
        assert abs(m["cells_per_s"] - 8 / m["wall_s"]) < 0.01 * m["cells_per_s"] + 0.01
        assert (
            abs(m["overhead_ms_per_cell"] - (1e3 * m["wall_s"] * w / 8 - m["cell_wall_ms_mean"]))
            <= 1e3 * 0.0005 * w / 8 + 0.002
        )  # wall_s is rounded to 1 ms
        p = m["projection_100"]
        assert p["cells_per_s"] == round(min(100e3 / p["t_worker_ms"], 1e3 / p["t_client_ms"]), 1)
        assert got[(kind, 16)]["extrapolated"] is True  # over the 1 s budget: skipped, extrapolated
    assert "skipped" in r.stdout and "(extrapolated)" in (tmp_path / "t.md").read_text()
    assert not any((tmp_path / "w").glob("store-*"))  # stores removed after measuring
