"""The pytest-benchmark side of the regression gate: ``--benchmark-autosave`` saves a baseline,
``--benchmark-compare --benchmark-compare-fail=median:10%`` fails a later run whose median is more
than 10 % slower. A tiny synthetic benchmark (a sleep of known length, so CPU contention barely
moves its median) is run in subprocesses: once saved, once unchanged, once with a seeded 1.5x
slowdown of its case."""

import os
import subprocess
import sys

import pytest

BENCH = """import os
import time

SLOWDOWN = float(os.environ.get("GATE_SLOWDOWN", "1.0"))


def test_case(benchmark):
    benchmark(time.sleep, 0.05 * SLOWDOWN)
"""


def _pytest(tmp_path, *args, slowdown=1.0):
    # without pytest-xdist's worker variables: pytest-benchmark would disable itself ("xdist plugin is active")
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_XDIST_")}
    env["GATE_SLOWDOWN"] = str(slowdown)
    cmd = [
        sys.executable,
        "-m",
        "pytest",
        "bench_case.py",
        "-q",
        "-p",
        "no:cacheprovider",
        "-c",
        "bench.ini",
        "--rootdir",
        str(tmp_path),
        f"--benchmark-storage=file://{tmp_path / 'storage'}",
        "--benchmark-min-rounds=10",
        "--benchmark-max-time=0.01",
        "--benchmark-warmup=off",
        *args,
    ]
    return subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)


@pytest.mark.alone  # an unchanged run must stay within 10 %: wake-up delays of a loaded machine are not
def test_a_seeded_slowdown_trips_benchmark_compare_fail(tmp_path):
    (tmp_path / "bench_case.py").write_text(BENCH)
    (tmp_path / "bench.ini").write_text("[pytest]\n")
    base = _pytest(tmp_path, "--benchmark-autosave")
    assert base.returncode == 0, base.stdout + base.stderr
    saved = list((tmp_path / "storage").rglob("0001_*.json"))
    assert len(saved) == 1
    gate = ("--benchmark-compare", "--benchmark-compare-fail=median:10%")
    same = _pytest(tmp_path, *gate)
    assert same.returncode == 0, same.stdout + same.stderr
    slow = _pytest(tmp_path, *gate, slowdown=1.5)
    assert slow.returncode != 0, slow.stdout + slow.stderr
    assert "Performance has regressed" in slow.stdout + slow.stderr
    assert "test_case" in slow.stdout + slow.stderr
