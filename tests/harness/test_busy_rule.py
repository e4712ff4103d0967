"""The busy-machine rule (`mpcbench.util.busy`) at each threshold on synthetic readings and rows; the
calibration's quiet check on synthetic records and against a real CPU hog on every core; the bench's
calibration reference never comes from a probe taken at bench start."""

import json
import os
import subprocess
import sys
import time

import pytest

from mpcbench.cli.main import main
from mpcbench.harness.run import calibrate
from mpcbench.util import busy


def _judge(**kw):
    args = dict(probe_before=16.0, probe_after=16.0, reference_ms=16.0, steal=0.0, share=1.0, load=0.2, cores=1, ncpu=2)
    args.update(kw)
    return busy.judge(**args)


def test_each_threshold_is_a_strict_bound():
    assert _judge() == (False, [])
    # probe: 1.5 x 16 = 24 ms
    assert _judge(probe_after=23.9)[0] is False and _judge(probe_after=24.1)[0] is True
    assert "calibration probe 24.1 ms > 1.5 x reference 16.0 ms" in _judge(probe_after=24.1)[1][0]
    assert _judge(probe_after=100.0, reference_ms=None)[0] is False  # no quiet reference: the probe test is off
    # steal: 5 %
    assert _judge(steal=0.049)[0] is False and "CPU steal 5.1% > 5%" in _judge(steal=0.051)[1][0]
    # CPU share: 0.85 of a CPU
    assert _judge(share=0.86)[0] is False and "CPU share 0.84 < 0.85" in _judge(share=0.84)[1][0]
    # load: 2 CPUs, a 1-core cell -> the other core + the bench itself + 0.5; a 2-core cell -> 0 + 1 + 0.5
    assert _judge(load=2.49)[0] is False and "load average 2.51 > 2.5" in _judge(load=2.51)[1][0]
    assert _judge(load=1.6, cores=2)[0] is True and _judge(load=1.4, cores=2)[0] is False
    assert busy.judge(None, None, None, None, None, None) == (None, [])
    # others: processes outside the cell's tree, 0.5 of a CPU
    assert _judge(others=0.49)[0] is False and "other processes used 0.51 CPUs > 0.5" in _judge(others=0.51)[1][0]
    assert busy.judge(None, None, None, None, None, None, others=0.0) == (False, [])


def test_others_cpu_counts_a_hog_but_not_the_cells_own_live_child():
    """A busy loop in an unrelated process is "others" (about one CPU); the same loop in a live child of
    this process (a peer's worker, say) is the cell's own tree, not others: the tree's CPU time has it."""
    if not os.path.exists("/proc/stat"):
        pytest.skip("needs Linux /proc")
    loop = "import time\nt = time.perf_counter()\nwhile time.perf_counter() - t < 1.2: pass\n"

    def measure(detached: bool) -> tuple:
        cmd = [sys.executable, "-c", loop]
        if detached:  # a grandchild reparented away from us: setsid + double fork through sh
            cmd = ["sh", "-c", f"{sys.executable} -c '{loop}' > /dev/null 2>&1 &"]
        p = subprocess.Popen(cmd)
        time.sleep(0.15)
        a = busy.reading()
        time.sleep(0.8)
        b = busy.reading()
        p.wait()
        if detached:
            time.sleep(0.5)
        return busy.others_cpu(a, b), b["tree_cpu_s"] - a["tree_cpu_s"]

    # (bounds loose enough for a machine that other jobs share: they only add to "others")
    others, tree = measure(detached=False)
    assert tree > 0.25, (others, tree)  # the live child's CPU time is the cell's own tree
    others, tree = measure(detached=True)
    assert others > 0.5 and tree < 0.2, (others, tree)  # an unrelated process is others, not the tree


def test_busy_verdict_measures_the_cpu_share_including_children():
    before = {"cpu_s": 10.0, "wall_s": 100.0, "loadavg": 0.3, "jiffies": (0, 1000), "probe_ms": 16.0}
    after = {"cpu_s": 10.6, "wall_s": 101.0, "loadavg": 0.3, "jiffies": (0, 2000), "probe_ms": 16.5}
    v = busy.busy_verdict(before, after, 16.0, ncpu=2)
    assert v["cpu_share"] == pytest.approx(0.6) and v["busy"] is True and "CPU share 0.60" in v["busy_reason"]
    # RUSAGE_CHILDREN: a waited-for child's CPU time counts
    c0 = busy.cpu_s_with_children()
    subprocess.run([sys.executable, "-c", "x = sum(i * i for i in range(3_000_000))"], check=True)
    assert busy.cpu_s_with_children() - c0 > 0.05


def test_cpu_share_counts_a_live_worker_of_the_cell():
    """The share is the cell's tree: the cell blocked on a live child (as an acados cell on its worker's pipe)
    while the child computes is not "others running on its core". Hand-made readings: the process alone got
    0.3 of a CPU, its tree 0.95 -> not busy; without tree readings (no /proc) the process's own share."""
    before = {"cpu_s": 10.0, "tree_cpu_s": 20.0, "wall_s": 100.0, "loadavg": 0.3, "jiffies": (0, 1000)}
    after = {"cpu_s": 10.3, "tree_cpu_s": 20.95, "wall_s": 101.0, "loadavg": 0.3, "jiffies": (0, 2000)}
    assert busy.cpu_share(before, after) == pytest.approx(0.95)
    assert busy.busy_verdict(before, after, None, ncpu=2)["busy"] is False
    no_proc = {k: v for k, v in before.items() if k != "tree_cpu_s"}
    assert busy.cpu_share(no_proc, after) == pytest.approx(0.3)
    # measured: the parent blocked on a live child that computes for ~0.4 s still gets ~1 CPU as a tree
    a = busy.reading()
    child = subprocess.Popen([sys.executable, "-c", "x = sum(i * i for i in range(6_000_000))"])
    while child.poll() is None:
        b = busy.reading()  # taken while the child is alive: its CPU is in the tree, not yet in RUSAGE_CHILDREN
        time.sleep(0.02)
    assert busy.cpu_share(a, b) > busy.cpu_share({**a, "tree_cpu_s": None}, {**b, "tree_cpu_s": None})


def test_a_row_is_judged_again_with_the_quiet_reference():
    """reports/latest's case: the reference fell back to 32.6 ms taken at bench start on a loaded machine,
    so a 30 ms probe passed; with the quiet 16.1 ms it is busy."""
    row = {"calib_before_ms": 29.0, "calib_after_ms": 30.0, "calib_ref_ms": 32.6, "cpu_steal": 0.0, "load_avg": 0.5}
    assert busy.row_busy(dict(row, busy=False)) is False
    assert busy.row_busy(dict(row, busy=False), reference_ms=16.1) is True
    assert busy.row_busy({"busy": True}) is True  # recorded at bench time (CPU share included)
    assert busy.row_busy({}) is None  # an untimed row


def test_quiet_problems_of_a_calibration_record():
    quiet = {"cpu_share": 0.99, "spread": 0.03, "load_avg": 0.2, "probes_ms": [16.0] * 5}
    assert calibrate.quiet_problems(quiet, ncpu=2) == []
    assert "0.70 of a CPU" in calibrate.quiet_problems(dict(quiet, cpu_share=0.7), ncpu=2)[0]
    assert "probes differ by 20 %" in calibrate.quiet_problems(dict(quiet, spread=0.2), ncpu=2)[0]
    assert calibrate.quiet_problems(dict(quiet, load_avg=2.4), ncpu=2) == []
    assert "load average was 2.80" in calibrate.quiet_problems(dict(quiet, load_avg=2.8), ncpu=2)[0]
    assert calibrate.quiet_problems(dict(quiet, others_cpu=0.49), ncpu=2) == []
    assert "other processes used 0.51 CPUs" in calibrate.quiet_problems(dict(quiet, others_cpu=0.51), ncpu=2)[0]


def test_a_profile_of_another_machine_or_an_older_format_is_not_used():
    rec = calibrate.measure(2, probes=2)
    assert calibrate.profile_problem(dict(rec, quiet=True)) is None
    assert "older" in calibrate.profile_problem({"value_ms": 16.0})
    assert "not this machine" in calibrate.profile_problem(dict(rec, host="elsewhere"))
    assert "loaded machine" in calibrate.profile_problem(dict(rec, quiet=False))


def test_the_bench_reference_is_never_a_bench_start_probe(tmp_path, monkeypatch):
    from mpcbench.harness.run.runner import calibration_reference
    from mpcbench.harness.store.writer import Store

    said = []
    monkeypatch.setenv("MPCBENCH_CALIBRATION", str(tmp_path / "none.json"))
    ref = calibration_reference(Store(tmp_path / "s"), said.append)
    assert ref["value_ms"] is None and "no machine profile" in said[0] and "probe test is off" in said[0]
    (tmp_path / "old.json").write_text(json.dumps({"value_ms": 16.0}))  # another process's older file
    monkeypatch.setenv("MPCBENCH_CALIBRATION", str(tmp_path / "old.json"))
    said.clear()
    assert calibration_reference(Store(tmp_path / "s2"), said.append)["value_ms"] is None and "older" in said[0]
    good = dict(calibrate.measure(2, probes=2), quiet=True)
    (tmp_path / "good.json").write_text(json.dumps(good))
    monkeypatch.setenv("MPCBENCH_CALIBRATION", str(tmp_path / "good.json"))
    said.clear()
    ref = calibration_reference(Store(tmp_path / "s3"), said.append)
    assert ref["value_ms"] == good["value_ms"] and "from the machine profile" in said[0]


@pytest.mark.alone
def test_calibrate_refuses_a_machine_loaded_by_a_cpu_hog(tmp_path, monkeypatch, capsys):
    """One busy-loop process per CPU beside the calibration: its process gets about n / (n + 1) of a CPU."""
    target = tmp_path / "cal.json"
    monkeypatch.setenv("MPCBENCH_CALIBRATION", str(target))
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(os.cpu_count() or 1)]
    try:
        time.sleep(0.5)
        code = main(["calibrate", "--repeats", "10"])
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    out = capsys.readouterr().out
    assert code == 1 and "calibrate: refused, the machine is visibly loaded" in out and "of a CPU" in out
    assert not target.exists()


def test_settle_waits_for_the_lagging_load_average_and_is_bounded(monkeypatch):
    """After the bench's accuracy pool the 1-minute load average still counts its finished processes (measured
    in reports/latest before this wait: 11 of 84 quiet timed cells flagged at loads 1.51-1.92 > 1.5)."""
    clock = {"t": 0.0}
    monkeypatch.setattr(busy.time, "monotonic", lambda: clock["t"])
    monkeypatch.setattr(busy.time, "sleep", lambda s: clock.__setitem__("t", clock["t"] + s))
    loads = iter([1.92, 1.84, 1.71, 1.55, 1.49, 1.40])
    monkeypatch.setattr(busy.os, "getloadavg", lambda: (next(loads), 0.0, 0.0))
    monkeypatch.setattr(busy.os, "cpu_count", lambda: 2)
    assert busy.load_bound(2) == 1.5 and busy.load_bound(1) == 2.5
    waited, l0, l1 = busy.settle(2, max_wait_s=90, poll_s=2)
    assert (waited, l0, l1) == (8.0, 1.92, 1.49)  # four polls, stopped at the first load under the bound
    monkeypatch.setattr(busy.os, "getloadavg", lambda: (3.0, 0.0, 0.0))  # a machine that stays loaded
    clock["t"] = 0.0
    waited, l0, l1 = busy.settle(2, max_wait_s=10, poll_s=2)
    assert waited == 10.0 and l0 == l1 == 3.0  # bounded: the cells then run and are judged by the rule
    assert busy.settle(2, max_wait_s=0)[0] == 0.0  # MPCBENCH_SETTLE_S=0 (the test suite) never waits
    assert busy.judge(None, None, None, None, None, 1.6, 2, 2)[0] is True  # the bound is the rule's
