"""Real-time emulation (overrun policies, replay, slowdown), streaks and recovery, calibration and busy cells.

The policy example is computed by hand (also in docs/realtime.md): dt = 50 ms, deadline 25 ms,
scripted latencies [10, 30, 5, 70, 20, 10] ms, a stub controller whose u_k = k + 1 and whose
plan after step k holds 10 (k + 1) + j for j = 1, 2, 3 steps ahead.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from mpcbench.cli.main import main
from mpcbench.control import realtime as rtm
from mpcbench.control.realtime import RealtimeSpec, simulate_realtime, streaks
from mpcbench.harness.store import schema
from mpcbench.harness.store import check as store_check
from mpcbench.spec.catalog import get_problem
from mpcbench.util.busy import busy_verdict

LAT = [0.010, 0.030, 0.005, 0.070, 0.020, 0.010]  # [s]


class Stub:
    """u_k = k + 1 on every input; plan after step k: 10 (k + 1) + j, j = 1.. (the next inputs)."""

    def __init__(self, nu):
        self.nu, self.plan, self.steps = nu, None, []

    def step(self, k, t, x):
        self.steps.append(k)
        self.plan = [10.0 * (k + 1) + j for j in (1, 2, 3)]
        return np.full(self.nu, k + 1.0), {"status": "ok"}

    def snapshot(self):
        return None if self.plan is None else list(self.plan)

    def restore(self, snap):
        self.plan = snap

    def rt_shift(self, x):
        if not self.plan:
            return None
        return np.full(self.nu, self.plan.pop(0))


@pytest.fixture(scope="module")
def short():
    pb = get_problem("lemniscate").replace(duration=0.3)
    assert pb.steps == 6 and pb.dt == 0.05
    return pb


def _run(pb, policy):
    ctl = Stub(pb.vehicle.nu)
    log, tr = simulate_realtime(pb, ctl, RealtimeSpec(policy, 1.0, 0.025, "replay:test", list(LAT)))
    segs = [[(round(a * 1e3, 9), round(b * 1e3, 9), float(u[0])) for a, b, u in s] for s in tr.segments]
    return ctl, log, tr, segs


def test_hold_applies_the_previous_input_for_a_missed_period(short):
    ctl, log, tr, segs = _run(short, "hold")
    assert segs == [
        [(0, 10, 0.0), (10, 50, 1.0)],
        [(0, 50, 1.0)],  # 30 ms > 25 ms: dropped, u_0 held
        [(0, 5, 1.0), (5, 50, 3.0)],
        [(0, 50, 3.0)],  # 70 ms: dropped
        [(0, 20, 3.0), (20, 50, 5.0)],
        [(0, 10, 5.0), (10, 50, 6.0)],
    ]
    assert ctl.steps == [0, 1, 2, 3, 4, 5]
    assert tr.miss.tolist() == [False, True, False, True, False, False]
    assert log.U[:, 0].tolist() == [1.0, 1.0, 3.0, 3.0, 5.0, 6.0]


def test_shift_applies_the_previous_plans_next_input_from_the_deadline(short):
    ctl, log, tr, segs = _run(short, "shift")
    assert segs == [
        [(0, 10, 0.0), (10, 50, 1.0)],
        [(0, 25, 1.0), (25, 50, 11.0)],  # plan of step 0, one step ahead
        [(0, 5, 11.0), (5, 50, 3.0)],
        [(0, 25, 3.0), (25, 50, 31.0)],  # plan of step 2 (the late step 3 result dropped)
        [(0, 20, 31.0), (20, 50, 5.0)],
        [(0, 10, 5.0), (10, 50, 6.0)],
    ]
    assert tr.dropped.tolist() == [False, True, False, True, False, False]


def test_late_applies_the_late_input_on_arrival_across_two_periods(short):
    ctl, log, tr, segs = _run(short, "late")
    assert segs == [
        [(0, 10, 0.0), (10, 50, 1.0)],
        [(0, 30, 1.0), (30, 50, 2.0)],  # 30 ms: late but inside the period
        [(0, 5, 2.0), (5, 50, 3.0)],
        [(0, 50, 3.0)],  # 70 ms: spans periods 3 and 4
        [(0, 20, 3.0), (20, 50, 4.0)],  # u_3 arrives at t_3 + 70 ms = t_4 + 20 ms
        [(0, 10, 4.0), (10, 50, 6.0)],
    ]  # next solve at t_5
    assert ctl.steps == [0, 1, 2, 3, 5]  # no solve started at t_4
    assert tr.miss.tolist() == [False, True, False, True, True, False]
    assert log.records[4]["status"] == "skipped"
    from mpcbench.control.simulate import summarize

    res = summarize(short, type("C", (), {"name": "pid", "settings": lambda self: {}})(), log, 0.0, 0.025)
    assert res["failures"] == 0 and res["streaks"]["misses"] == 3 and res["streaks"]["miss_streak_max"] == 2


def test_plant_segments_equal_two_plant_steps(short):
    """A period split at L integrates as the vehicle's own RK4 step over L, then over dt - L."""
    _, log, tr, _ = _run(short, "hold")
    veh, subst, L, dt = short.vehicle, short.plant_substeps, 0.010, short.dt
    D1 = short.disturbance.plant_samples(0.0, L, subst)
    D2 = short.disturbance.plant_samples(L, dt - L, subst)
    x = np.asarray(veh.plant_step(subst, L)(log.X[0], np.zeros(veh.nu), D1, short.disturbance.body)).ravel()
    x = np.asarray(veh.plant_step(subst, dt - L)(x, np.ones(veh.nu), D2, short.disturbance.body)).ravel()
    assert np.max(np.abs(x - log.X[1])) < 1e-12
    # a period with one input (k = 1, held) is the ideal loop's plant step
    D = short.disturbance.plant_samples(dt, dt, subst)
    x2 = np.asarray(veh.plant_step(subst, dt)(log.X[1], np.ones(veh.nu), D, short.disturbance.body)).ravel()
    assert np.array_equal(x2, log.X[2])


def test_streaks_and_recovery_counted_by_hand():
    K = 30
    e = np.full(K, 0.01)
    miss, fail = np.zeros(K, bool), np.zeros(K, bool)
    miss[[22, 23]] = True
    fail[24] = True
    e[22:28] = 0.05
    e[28] = 0.015  # < 0.01 (mean of the 20 steps before) + 0.01
    s = streaks(miss, fail, e)
    assert s == {"misses": 2, "miss_streak_max": 2, "failure_streak_max": 1, "recovery_steps_max": 6}
    miss[29] = True  # a streak at the last step: it never recovers
    e[29] = 0.05
    assert streaks(miss, fail, e)["recovery_steps_max"] is None
    assert streaks(np.zeros(K, bool), np.zeros(K, bool), e)["recovery_steps_max"] == 0


def test_replay_reproduces_a_recorded_run(tmp_path):
    from mpcbench.control.run import run_config
    from mpcbench.util.io import write_json

    pb = get_problem("lemniscate").replace(duration=1.0)
    rt = RealtimeSpec("late", 1.0, pb.dt / 2)  # every result applied, each at its own measured latency
    res, log, _ = run_config(pb, "nominal-mpc", "ipopt", realtime=rt)
    f = tmp_path / "run.json"
    write_json(f, res)
    rep = rtm.load_replay(str(f), "test")
    trace = rtm.match_replay(
        rep,
        {
            "problem": pb.id,
            "controller": "nominal-mpc",
            "preset": "ipopt",
            "support_size": None,
            "gp_seed": pb.gp.seed,
            "noise_seed": pb.noise_seed,
            "overrides": {},
            "steps": pb.steps,
        },
        "test",
    )
    res2, log2, _ = run_config(
        pb, "nominal-mpc", "ipopt", realtime=RealtimeSpec("late", 1.0, pb.dt / 2, "replay:" + str(f), trace)
    )
    assert np.max(np.abs(log2.X - log.X)) <= 1e-12
    assert np.array_equal(log2.realtime.miss, log.realtime.miss)
    assert res2["streaks"] == res["streaks"]
    # the trajectory does depend on the latencies: another trace (1 ms each step) moves it
    _, log3, _ = run_config(
        pb, "nominal-mpc", "ipopt", realtime=RealtimeSpec("late", 1.0, pb.dt / 2, "replay:x", [0.001] * pb.steps)
    )
    assert np.max(np.abs(log3.X - log.X)) > 1e-6
    with pytest.raises(Exception, match="controller"):
        rtm.match_replay(
            rep,
            {
                "problem": pb.id,
                "controller": "pid",
                "preset": "",
                "support_size": None,
                "gp_seed": pb.gp.seed,
                "noise_seed": pb.noise_seed,
                "overrides": {},
                "steps": pb.steps,
            },
            "test",
        )


def test_slowdown_one_with_tiny_latencies_gives_the_ideal_rmse():
    """Latency 0.4 ms (0.8 % of the 50 ms period): position RMSE within 2 % of the ideal run's."""
    from mpcbench.control.controllers import make_controller
    from mpcbench.control.simulate import simulate, summarize

    pb = get_problem("lemniscate")
    ctl = make_controller(pb, "pid")
    ideal = summarize(pb, ctl, simulate(pb, ctl), 0.0)["metrics"]["pos_rmse"]
    ctl.reset()
    log = simulate(pb, ctl, realtime=RealtimeSpec("hold", 1.0, pb.dt / 2, "replay:x", [0.0004] * pb.steps))
    emu = summarize(pb, ctl, log, 0.0)["metrics"]["pos_rmse"]
    assert abs(emu / ideal - 1) < 0.02, (emu, ideal)
    assert not log.realtime.miss.any()


def test_realtime_loop_runs_the_plant_of_the_condition():
    """Zero latency: the emulated loop takes the ideal loop's plant step, so on a model-mismatch plant
    (the condition's [plant] multipliers) it reproduces the ideal run exactly, and differs from the run
    on the undisturbed plant (the multipliers act on the emulated vehicle too)."""
    from pathlib import Path

    from mpcbench.control.controllers import make_controller
    from mpcbench.control.simulate import simulate
    from mpcbench.spec.conditions import apply_condition, get_condition
    from mpcbench.spec.problem import parse_problem
    from mpcbench.spec.strict import parse_toml

    base = get_problem("lemniscate")
    data = apply_condition(parse_toml(Path(base.source).read_text(), base.source), get_condition("model-mismatch"))
    pb = parse_problem(data, base.source)
    spec = RealtimeSpec("hold", 1.0, pb.dt / 2, "replay:x", [0.0] * pb.steps)
    ideal = simulate(pb, make_controller(pb, "pid"))
    emu = simulate(pb, make_controller(pb, "pid"), realtime=spec)
    np.testing.assert_allclose(emu.X, ideal.X, rtol=0, atol=1e-12)
    np.testing.assert_allclose(emu.Y, ideal.Y, rtol=0, atol=1e-12)  # the same measurements, recorded
    nominal_plant = simulate(base, make_controller(base, "pid"), realtime=spec)
    assert np.max(np.abs(nominal_plant.X - emu.X)) > 1e-3


# ---- malformed keys: exit 2, one line, nothing written ------------------------------------------------
BASE = """id = "{id}"
problems = ["lemniscate"]
controllers = ["pid"]
timing = {timing}
[realtime]
{rt}
"""


@pytest.mark.parametrize(
    "timing,rt,what",
    [
        ("false", 'policy = ["hold"]', "realtime: expected only in a timed suite"),
        ("true", 'policy = ["drop"]', "realtime.policy: expected overrun policies"),
        (
            "true",
            'policy = ["hold"]\ntarget_slowdown = [0]',
            "realtime.target_slowdown: expected a non-empty list of numbers > 0",
        ),
        ("true", 'policy = ["hold"]\ntarget_slowdown = [-2.0]', "realtime.target_slowdown"),
        ("true", 'policy = ["hold"]\nlatency = "guess"', "realtime.latency"),
        ("true", 'policy = ["hold"]\nspeed = 2', "realtime.speed: expected no such key"),
        ("true", 'policy = ["hold"]\nlatency = "replay:{replay}"', "replay: expected a run of this cell (problem"),
    ],
)
def test_malformed_realtime_keys_exit_2_and_write_nothing(tmp_path, capsys, timing, rt, what):
    rep = tmp_path / "other.json"
    rep.write_text(
        json.dumps(
            {
                "realtime": {
                    "policy": "hold",
                    "measured_ms": [1.0] * 200,
                    "cell": {
                        "problem": "lemniscate-tv",
                        "controller": "pid",
                        "preset": "",
                        "support_size": None,
                        "gp_seed": 0,
                        "noise_seed": 0,
                        "overrides": {},
                        "steps": 200,
                    },
                }
            }
        )
    )
    d = tmp_path / "suites"
    d.mkdir()
    (d / "rt.toml").write_text(BASE.format(id="rt", timing=timing, rt=rt.format(replay=rep)))
    out = tmp_path / "store"
    assert main(["bench", "--suite", "rt", "--suites-dir", str(d), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and what in err[0], err
    assert not out.exists()


def test_run_flags_checked_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "o"
    for argv, what in (
        (["--realtime", "drop"], "--realtime: expected one of hold, shift, late, cut"),
        (["--realtime", "hold", "--target-slowdown", "0"], "--target-slowdown: expected a number > 0"),
        (["--target-slowdown", "2"], "--target-slowdown: expected only with --realtime"),
        (
            ["--realtime", "cut", "--controller", "nominal-mpc", "--solver", "cvxpy-osqp"],
            "cut: expected a preset with a time limit",
        ),
    ):
        assert main(["run", "lemniscate", "--out", str(out), *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and what in err[0], err
    assert not out.exists()


# ---- busy cells --------------------------------------------------------------------------------------------
def test_busy_verdict_on_synthetic_readings():
    quiet = busy_verdict(
        {"loadavg": 0.5, "probe_ms": 16.0, "jiffies": (0, 1000)},
        {"probe_ms": 17.0, "jiffies": (10, 2000)},
        16.0,
        ncpu=2,
    )
    assert quiet["busy"] is False and quiet["cpu_steal"] == pytest.approx(0.01) and quiet["busy_reason"] is None
    slow = busy_verdict({"loadavg": 0.5, "probe_ms": 16.0, "jiffies": None}, {"probe_ms": 25.0}, 16.0, ncpu=2)
    assert slow["busy"] is True and "calibration probe 25.0 ms > 1.5 x reference 16.0 ms" in slow["busy_reason"]
    steal = busy_verdict(
        {"loadavg": 0.5, "probe_ms": 16.0, "jiffies": (0, 1000)},
        {"probe_ms": 16.0, "jiffies": (100, 2000)},
        16.0,
        ncpu=2,
    )
    assert steal["busy"] is True and "CPU steal 10.0%" in steal["busy_reason"]
    load = busy_verdict({"loadavg": 3.0, "probe_ms": 16.0}, {"probe_ms": 16.0}, 16.0, ncpu=2)
    assert load["busy"] is True and "load average 3.00 > 2.5 (2 CPUs, 1 for the cell)" in load["busy_reason"]
    assert busy_verdict({}, {}, None)["busy"] is None


SUITE = """id = "rt"
problems = ["lemniscate"]
controllers = ["pid"]
timing = true
[machine]
cores = 1
[overrides]
duration = [0.5]
[realtime]
policy = ["hold"]
target_slowdown = [1.0, 4.0]
"""


def test_bench_flags_busy_cells_select_refuses_and_remeasure_reruns(tmp_path):
    d = tmp_path / "suites"
    d.mkdir()
    (d / "rt.toml").write_text(SUITE)
    out = tmp_path / "store"
    cal = tmp_path / "cal.json"
    from mpcbench.harness.run import calibrate

    cal.write_text(json.dumps(dict(calibrate.measure(2, probes=2), value_ms=10.0, quiet=True)))  # a quiet profile
    from faults import bench_cmd  # every cell reads a machine with 20 % CPU steal

    cmd = [sys.executable, "-m", "mpcbench", "bench", "--suite", "rt", "--suites-dir", str(d), "--out", str(out)]
    env = dict(os.environ, MPCBENCH_CALIBRATION=str(cal))
    r = subprocess.run(
        bench_cmd("busy-machine", *cmd[3:], "--busy-retries", "2"), capture_output=True, text=True, timeout=600, env=env
    )
    assert r.returncode == 0, r.stderr
    # measured again twice by default (bounded), then listed as still busy
    assert "re-measuring 3 cell(s) flagged busy (attempt 2 of at most 3" in r.stdout, r.stdout
    assert "attempt 3 of at most 3" in r.stdout and "note: 3 cell(s) still busy after 3 attempt(s)" in r.stdout
    rows = store_check.read_table(out / schema.RUNS_CSV, schema.RUN_COLUMNS)
    assert len(rows) == 9 and all("(attempt" in (x["busy_reason"] or "") for x in rows[3:])
    rows = schema.latest(rows)
    assert len(rows) == 3  # the ideal run and policy hold at F = 1 and 4
    assert {(x["rt_policy"], x["target_slowdown"]) for x in rows} == {(None, None), ("hold", 1.0), ("hold", 4.0)}
    assert all(x["busy"] is True and "CPU steal 20.0%" in x["busy_reason"] and x["calib_ref_ms"] == 10.0 for x in rows)
    rt = [x for x in rows if x["rt_policy"]]
    assert all(x["timing_dependent"] is True and x["misses"] is not None and x["latency_ms_p99"] > 0 for x in rt)
    js = json.loads((out / rt[0]["run_file"]).read_text())
    assert js["realtime"]["emulated"] is True and len(js["realtime"]["measured_ms"]) == rows[0]["steps"]
    machine = json.loads((out / schema.MACHINE_JSON).read_text())
    assert machine["calibration"]["value_ms"] == 10.0
    # the report lists them; the emulated section is there
    assert main(["report", str(out)]) == 0
    md = (out / schema.REPORT_MD).read_text()
    assert "## Cells timed on a busy machine" in md and "3 of 3 timed cell(s)" in md
    assert "## Real-time emulation" in md
    # resumed without --remeasure-busy: nothing runs; with it, the flagged cells run again
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert "3 already recorded" in r.stdout, r.stdout
    r = subprocess.run(
        cmd + ["--remeasure-busy", "--busy-retries", "0"], capture_output=True, text=True, timeout=600, env=env
    )
    assert r.returncode == 0 and "3 to run" in r.stdout and "re-measuring" not in r.stdout, r.stdout


def test_select_warns_on_busy_cells_and_require_quiet_refuses(tmp_path, capsys):
    from storegen import row, write_store

    rows = [
        row(p, "offline-gp-mpc", "ipopt", 20, pos_rmse=0.01, busy=(p == "lemniscate"), busy_reason="CPU steal")
        for p in ("lemniscate", "lemniscate-const")
    ]
    rows += [
        row(p, "offline-gp-mpc", "sqp-osqp", 20, pos_rmse=0.02, busy=False) for p in ("lemniscate", "lemniscate-const")
    ]
    st = write_store(tmp_path / "s", rows, [], problems=("lemniscate", "lemniscate-const"))
    assert main(["select", str(st), "--deadline-ms", "25"]) == 0
    text = capsys.readouterr().out
    assert "WARNING: the choice offline-gp-mpc / ipopt / M=20 rests on 1 of 2 cell(s) flagged busy" in text
    import tomllib

    dep = tomllib.loads((st / schema.DEPLOYMENT_TOML).read_text())
    assert dep["evidence"]["busy_cells"] == 1 and "busy_warning" in dep["evidence"]
    (st / schema.DEPLOYMENT_TOML).unlink()
    assert main(["select", str(st), "--deadline-ms", "25", "--require-quiet"]) == 1
    assert "--require-quiet: refused" in capsys.readouterr().out
    assert not (st / schema.DEPLOYMENT_TOML).exists()


def test_select_target_slowdown_and_streak_limits(tmp_path, capsys):
    from storegen import row, write_store

    rows = []
    for p in ("lemniscate", "lemniscate-const"):
        rows.append(row(p, "offline-gp-mpc", "ipopt", 20, pos_rmse=0.010, cycle_ms_p99=4.0))
        rows.append(row(p, "offline-gp-mpc", "rti-osqp", 20, pos_rmse=0.012, cycle_ms_p99=1.0))
        # emulated x16: ipopt's latency now misses (p99 on this machine is irrelevant), rti holds
        rows.append(
            row(
                p,
                "offline-gp-mpc",
                "ipopt",
                20,
                rt_policy="hold",
                target_slowdown=16.0,
                pos_rmse=0.05,
                miss_streak_max=12,
                misses=12,
                cycle_ms_p99=4.0,
            )
        )
        rows.append(
            row(
                p,
                "offline-gp-mpc",
                "rti-osqp",
                20,
                rt_policy="hold",
                target_slowdown=16.0,
                pos_rmse=0.013,
                miss_streak_max=0,
                misses=0,
                cycle_ms_p99=1.0,
            )
        )
        rows.append(
            row(
                p,
                "offline-gp-mpc",
                "ipopt",
                20,
                rt_policy="shift",
                target_slowdown=16.0,
                pos_rmse=0.011,
                miss_streak_max=12,
                misses=12,
                cycle_ms_p99=4.0,
            )
        )
    suite = 'id = "s"\nproblems = ["lemniscate"]\n[select]\ndeadline_ms = 25.0\n'
    st = write_store(tmp_path / "s", rows, [], problems=("lemniscate", "lemniscate-const"), suite=suite)
    from mpcbench.harness.select.selection import select
    from mpcbench.harness.store.reader import load_store

    ideal = select(load_store(st))
    assert ideal.choice.label == "offline-gp-mpc / ipopt / M=20"
    emu = select(load_store(st), target_slowdown=16.0)
    assert emu.choice.label == "offline-gp-mpc / ipopt / M=20 / policy shift"
    # a real-time row that misses every period is infeasible under the default requirements
    for r in rows:
        if r.get("rt_policy") == "shift":
            r.update(misses=r["steps"], miss_streak_max=r["steps"])
    allmiss = select(
        load_store(write_store(tmp_path / "m", rows, [], problems=("lemniscate", "lemniscate-const"), suite=suite)),
        target_slowdown=16.0,
    )
    rej = {c.label: c for c in allmiss.rejected}["offline-gp-mpc / ipopt / M=20 / policy shift"]
    assert rej.criterion == "requirement" and rej.reason.startswith("miss_rate <= 0.5 (default")
    assert ": 1 on lemniscate" in rej.reason and "(2 of 2 cells)" in rej.reason
    for r in rows:
        if r.get("rt_policy") == "shift":
            r.update(misses=12, miss_streak_max=12)
    assert emu.runner_up.label == "offline-gp-mpc / rti-osqp / M=20 / policy hold"
    (st / "inputs" / "suite.toml").write_text(suite + "max_miss_streak = 5\n")
    lim = select(load_store(st), target_slowdown=16.0)
    assert lim.choice.label == "offline-gp-mpc / rti-osqp / M=20 / policy hold"
    rej = {c.label: c for c in lim.rejected}
    assert rej["offline-gp-mpc / ipopt / M=20 / policy shift"].criterion == "streak"
    assert main(["select", str(st), "--target-slowdown", "3"]) == 2
    assert "expected one of the store's emulated slowdowns (16)" in capsys.readouterr().err


def test_calibrate_prints_one_number_and_stores_it(tmp_path, capsys, monkeypatch):
    user = tmp_path / "cfg" / "calibration.json"
    monkeypatch.setenv("MPCBENCH_CALIBRATION", str(user))
    assert main(["calibrate", "--repeats", "3", "--force"]) == 0  # --force: the shared test machine is rarely quiet
    out = capsys.readouterr().out.splitlines()
    value = float(out[0])
    rec = json.loads(user.read_text())
    assert value > 0 and rec["value_ms"] == pytest.approx(value, abs=1e-3) and rec["repeats"] == 3
    assert len(rec["probes_ms"]) == 3 and rec["spread"] >= 0 and isinstance(rec["quiet"], bool)
    assert rec["median_ms"] >= rec["value_ms"]
    # into a store's machine.json, its other keys kept
    from storegen import row, write_store

    st = write_store(tmp_path / "s", [row()], [])
    assert main(["calibrate", "--repeats", "2", "--store", str(st), "--force"]) == 0
    m = json.loads((st / schema.MACHINE_JSON).read_text())
    assert m["cpu"] == "Synthetic CPU" and m["calibration"]["value_ms"] > 0
    capsys.readouterr()
    assert main(["calibrate", "--store", str(tmp_path / "nothing")]) == 2
    assert "--store: expected a store directory" in capsys.readouterr().err
    assert not (tmp_path / "nothing").exists()


def test_a_streak_to_the_end_of_the_run_never_recovers():
    """Issue 30 point 5: every step missed (a streak from k = 0 to the end) was counted as 'recovery 0'."""
    K = 10
    e = np.full(K, 0.05)
    s = streaks(np.ones(K, bool), np.zeros(K, bool), e)
    assert s["miss_streak_max"] == K and s["recovery_steps_max"] is None
    fail = np.zeros(K, bool)
    fail[:3] = True  # a streak at k = 0 that ends: no baseline, no count (as before)
    assert streaks(np.zeros(K, bool), fail, e)["recovery_steps_max"] == 0


def test_run_output_says_which_misses_are_measured_and_which_emulated(tmp_path, capsys):
    from storegen import short_problem

    pb = short_problem(tmp_path, duration=0.5)
    argv = ["run", str(pb), "--controller", "pid", "--no-plot", "--out", str(tmp_path / "o")]
    assert main([*argv, "--realtime", "hold", "--deadline-ms", "0.0001"]) == 0
    out = capsys.readouterr().out
    assert "measured deadline misses (this machine: step + GP refit > dt)" in out
    assert "emulated misses 10 of 10 steps, longest emulated miss streak 10" in out
    assert "never recovered" in out and "recovery 0" not in out


def test_select_says_when_every_cell_is_flagged_busy(tmp_path, capsys):
    """Issue 30 point 6: 'nothing feasible' without naming the busy flags."""
    from storegen import row, write_store

    rows = [row("lemniscate", "offline-gp-mpc", s, 20, busy=True, busy_reason="load 2.1 > 1.5") for s in ("ipopt",)]
    st = write_store(tmp_path / "s", rows, [])
    assert main(["select", str(st), "--deadline-ms", "1"]) == 1
    out = capsys.readouterr().out
    assert "every one of the 1 finished cell(s)" in out and "flagged busy" in out and "load 2.1 > 1.5" in out
    rows.append(row("lemniscate", "offline-gp-mpc", "sqp-osqp", 20, busy=False))
    st = write_store(tmp_path / "t", rows, [])
    main(["select", str(st), "--deadline-ms", "1"])
    assert "every one of" not in capsys.readouterr().out
