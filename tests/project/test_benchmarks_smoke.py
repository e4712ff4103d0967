"""The pytest-benchmark suite in benchmarks/ keeps running, and its report section renders right.

The suite lives outside ``testpaths``; these tests run its smallest case (ipopt, M = 0) in a
subprocess so it cannot rot, and check `timing_section` against hand-computed numbers.
"""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import mpcbench
from mpcbench.errors import ProblemError
from mpcbench.harness.run.timing import timing_section

ROOT = Path(__file__).resolve().parents[2]
SMALLEST = "ipopt-M0"  # test_step[ipopt-M0]: nominal-mpc, IPOPT (a core dependency), the cheapest OCP


def _env() -> dict:
    """This process's environment without pytest-xdist's worker variables: pytest-benchmark, seeing
    PYTEST_XDIST_WORKER, would disable itself in the subprocess ("xdist plugin is active")."""
    return {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_XDIST_")}


def _run_suite(*args):
    env = _env()  # the subprocess imports the same mpcbench as this process
    env["PYTHONPATH"] = os.pathsep.join(
        [str(Path(mpcbench.__file__).resolve().parent.parent), env.get("PYTHONPATH", "")]
    ).rstrip(os.pathsep)
    return subprocess.run(
        [sys.executable, "-m", "pytest", "benchmarks", "-k", SMALLEST, "-q", "-p", "no:cacheprovider", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def _passed(out: str) -> int:
    m = re.search(r"(\d+) passed", out)
    return int(m.group(1)) if m else 0


def test_smallest_benchmark_runs_disabled():
    r = _run_suite("--benchmark-disable")
    assert r.returncode == 0, r.stdout + r.stderr
    assert _passed(r.stdout) >= 1, r.stdout
    assert not re.search(r"\d+ (failed|error)", r.stdout), r.stdout


def test_smallest_benchmark_timed_renders(tmp_path):
    """Two timed rounds (--benchmark-min-rounds=2, max-time 0): the JSON carries them and renders."""
    r = _run_suite("--benchmark-min-rounds=2", "--benchmark-max-time=0", f"--benchmark-json={tmp_path / 'timing.json'}")
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads((tmp_path / "timing.json").read_text(encoding="utf-8"))
    (bench,) = doc["benchmarks"]
    assert bench["group"] == "M=0 nominal-mpc"
    assert bench["stats"]["rounds"] == 2 and len(bench["stats"]["data"]) == 2
    e = bench["extra_info"]
    assert e["preset"] == "ipopt" and e["M"] == 0 and sum(e["statuses"].values()) == 2
    mi = doc["machine_info"]["mpcbench"]
    assert mi["threads"]["OMP_NUM_THREADS"] == "1" and mi["affinity"]
    assert all(p["num_threads"] == 1 for p in mi["threadpools"])
    lines = timing_section(tmp_path)
    assert "### M=0 nominal-mpc" in lines
    row = next(ln for ln in lines if ln.startswith("| `ipopt` |"))
    assert (
        row.split(" | ")[2] == "no" and row.split(" | ")[3] == "2"
    )  # compiled (the tests run MPCBENCH_COMPILE=never), rounds


def test_gp_refit_benchmark_runs_disabled():
    """benchmarks/gp_refit.py (run by path, outside the default suite) keeps running."""
    env = _env()
    env["PYTHONPATH"] = os.pathsep.join(
        [str(Path(mpcbench.__file__).resolve().parent.parent), env.get("PYTHONPATH", "")]
    ).rstrip(os.pathsep)
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "benchmarks/gp_refit.py",
            "-k",
            "M20-w5",
            "-q",
            "-p",
            "no:cacheprovider",
            "--benchmark-disable",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert _passed(r.stdout) == 2, r.stdout  # full and cholesky-update


def _bench(group, M, preset, data, *, iqr, with_data=True, statuses=None, iterations=None):
    s = sorted(data)
    stats = {
        "min": s[0],
        "max": s[-1],
        "mean": sum(s) / len(s),
        "stddev": 0.0,
        "rounds": len(s),
        "median": s[len(s) // 2],
        "iqr": iqr,
        "q1": 0.0,
        "q3": iqr,
        "ops": 1.0,
        "total": sum(s),
    }
    if with_data:
        stats["data"] = list(data)
    return {
        "group": group,
        "name": f"test_step[{preset}-M{M}]",
        "param": f"{preset}-M{M}",
        "extra_info": {
            "M": M,
            "preset": preset,
            "backend": "sqp",
            "problem": "lemniscate",
            "step": 19,
            "t_s": 0.95,
            "recorded_with": "ipopt",
            "statuses": statuses or {"optimal": len(s)},
            "iterations": iterations or {"min": 1, "median": 1, "max": 1},
            "qp_iterations": None,
        },
        "stats": stats,
    }


def _write(tmp_path, benchmarks):
    doc = {
        "machine_info": {
            "mpcbench": {
                "cpu": "Test CPU 3000",
                "cores": 2,
                "affinity": [0, 1],
                "threads": {"OMP_NUM_THREADS": "1"},
                "threadpools": [{"internal_api": "openblas", "version": "0.3", "num_threads": 1}],
                "versions": {"casadi": "3.8.2"},
                "unavailable_presets": {"sqp-daqp": "no module daqp"},
            }
        },
        "commit_info": {"id": "0123456789abcdef", "dirty": True},
        "datetime": "2026-01-01T00:00:00",
        "benchmarks": benchmarks,
    }
    (tmp_path / "timing.json").write_text(json.dumps(doc), encoding="utf-8")


def test_timing_section_hand_computed(tmp_path):
    # data [1, 2, 3, 4, 10] ms: median 3; numpy linear p95 at position 0.95*4 = 3.8 -> 4 + 0.8*6 = 8.8,
    # p99 at 3.96 -> 4 + 0.96*6 = 9.76
    _write(
        tmp_path,
        [
            _bench(
                "M=40 offline-gp-mpc",
                40,
                "rti-osqp",
                [0.002, 0.001, 0.004, 0.003, 0.010],
                iqr=0.002,
                statuses={"optimal": 3, "max_iter": 2},
                iterations={"min": 1, "median": 2, "max": 5},
            ),
            _bench("M=5 offline-gp-mpc", 5, "sqp-osqp", [0.0005, 0.0007, 0.0006], iqr=0.0001, with_data=False),
            _bench("M=5 offline-gp-mpc", 5, "ipopt", [0.0100, 0.0120, 0.0110], iqr=0.001),
        ],
    )
    lines = timing_section(tmp_path)
    assert lines == timing_section(tmp_path)  # deterministic
    heads = [ln for ln in lines if ln.startswith("### ")]
    assert heads == ["### M=5 offline-gp-mpc", "### M=40 offline-gp-mpc"]  # by M, not by text
    assert (
        "| `rti-osqp` | sqp | n/a | 5 | 1.000 | 3.000 | 2.000 | 8.800 | 9.760 | 10.000 | max_iter 2, optimal 3 | "
        "1-5 (median 2) | n/a |" in lines
    )
    # no raw data: no percentiles; rows sorted by preset name within a group
    i_ipopt = next(i for i, ln in enumerate(lines) if ln.startswith("| `ipopt` |"))
    assert lines[i_ipopt + 1] == (
        "| `sqp-osqp` | sqp | n/a | 3 | 0.500 | 0.600 | 0.100 | n/a | n/a | 0.700 | optimal 3 | 1 | n/a |"
    )
    # ipopt: p95 of [10, 11, 12] at position 1.9 -> 11.9; p99 at 1.98 -> 11.98
    assert lines[i_ipopt].split(" | ")[7:9] == ["11.900", "11.980"]
    machine = next(ln for ln in lines if ln.startswith("Machine: "))
    assert "Test CPU 3000; 2 cores; affinity {0,1}; threads OMP_NUM_THREADS=1" in machine
    assert "commit 0123456789ab (dirty)" in machine
    assert any("`sqp-daqp` (no module daqp)" in ln for ln in lines)


def test_timing_section_absent_and_malformed(tmp_path):
    assert timing_section(tmp_path) == []
    (tmp_path / "timing.json").write_text("{not json", encoding="utf-8")
    with pytest.raises(ProblemError, match="timing.json: \\(file\\): expected pytest-benchmark JSON"):
        timing_section(tmp_path)
    _write(tmp_path, [_bench("g", 1, "x", [0.001], iqr=0.0)])
    doc = json.loads((tmp_path / "timing.json").read_text(encoding="utf-8"))
    doc["benchmarks"][0]["stats"]["median"] = "fast"
    (tmp_path / "timing.json").write_text(json.dumps(doc), encoding="utf-8")
    with pytest.raises(ProblemError, match=r"stats\.median: expected a finite number"):
        timing_section(tmp_path)
