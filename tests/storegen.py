"""Synthetic stores in the layout of `mpcbench.harness.store.schema`, for report / select / compare tests.

Every number is made up (chosen by the test); nothing here runs a controller.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np

from mpcbench.harness.store import schema

ROOT = Path(__file__).resolve().parent.parent


def row(
    problem="lemniscate",
    controller="offline-gp-mpc",
    solver="ipopt",
    M=20,
    repeat=0,
    gp_seed=0,
    noise_seed=0,
    overrides="{}",
    **kw,
) -> dict:
    """One runs.csv row with plausible defaults (done, no failures, 2 cores)."""
    r = {c: None for c in schema.RUN_COLUMNS}
    r.update(
        schema_version=schema.SCHEMA_VERSION,
        suite="synthetic",
        problem=problem,
        condition="ideal",
        controller=controller,
        solver=solver if controller != "pid" else "",
        support_size=M if "gp" in controller else None,
        gp_seed=gp_seed,
        noise_seed=noise_seed,
        overrides=overrides,
        repeat=repeat,
        run_id="run-1",
        run_status="done",
        error="",
        steps=200,
        failures=0,
        fallbacks=0,
        saturated_steps=0,
        pos_rmse=0.01,
        pos_me=0.03,
        yaw_rmse=0.05,
        yaw_me=0.1,
        cycle_ms_median=2.0,
        cycle_ms_p99=4.0,
        cycle_ms_max=5.0,
        solve_time_ms_first=20.0,
        solve_time_ms_median=2.0,
        solve_time_ms_p95=3.0,
        solve_time_ms_p99=4.0,
        solve_time_ms_max=5.0,
        deadline_miss_rate=0.0,
        deadline_ms=25.0,
        miss_rate_at_deadline=0.0,
        setup_s=1.5,
        timed=True,
        cores=2,
        affinity="[0,1]",
        threads="1",
        config_hash="h",
        problem_hash=f"ph-{problem}",
        preset_hash="sh",
        git_commit="abc123",
        git_dirty=False,
        host="testhost",
        worker="local",
        started_at="2026-01-01T00:00:00Z",
        finished_at="2026-01-01T00:00:10Z",
        wall_s=10.0,
        statuses=json.dumps({"optimal": 200}),
        iterations_median=5.0,
    )
    r.update(kw)
    return r


def write_csv(path: Path, rows: list[dict], columns: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(list(columns))
        for r in rows:
            w.writerow([schema.format_value(r.get(c)) for c in columns])


def xc_row(
    problem="lemniscate", controller="offline-gp-mpc", M=20, preset="sqp-osqp", verdict="pass", reason="", **kw
) -> dict:
    r = {c: None for c in schema.CROSSCHECK_COLUMNS}
    r.update(
        schema_version=schema.SCHEMA_VERSION,
        suite="synthetic",
        problem=problem,
        condition="ideal",
        controller=controller,
        support_size=M,
        gp_seed=0,
        overrides="{}",
        preset=preset,
        reference="ipopt",
        verdict=verdict,
        reason=reason,
        max_du0_N=1e-5,
        max_defect=1e-9,
        max_bound_violation=0.0,
        run_id="run-1",
    )
    r.update(kw)
    return r


def write_store(
    path,
    rows: list[dict],
    crosschecks: list[dict] | None = None,
    suite: str | None = None,
    presets=("ipopt", "sqp-osqp", "rti-osqp"),
    problems=("lemniscate",),
    dt: float = 0.05,
    steps: int | None = None,
    machine: dict | None = None,
) -> Path:
    """Write runs.csv (+ crosscheck.csv, inputs/, run JSONs; per-step CSVs when ``steps`` is given)."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    for r in rows:
        r.setdefault("run_file", None)
        if not r.get("run_file"):
            r["run_file"] = f"{schema.RUNS_DIR}/{schema.cell_slug(r)}.json"
    write_csv(path / schema.RUNS_CSV, rows, schema.RUN_COLUMNS)
    if crosschecks is not None:
        write_csv(path / schema.CROSSCHECK_CSV, crosschecks, schema.CROSSCHECK_COLUMNS)
    (path / schema.INPUTS_DIR / "solvers").mkdir(parents=True, exist_ok=True)
    (path / schema.INPUTS_DIR / "problems").mkdir(parents=True, exist_ok=True)
    for p in presets:
        shutil.copy(ROOT / "solvers" / f"{p}.toml", path / schema.INPUTS_DIR / "solvers" / f"{p}.toml")
    for p in problems:
        src = ROOT / "problems" / f"{p}.toml"
        if src.is_file():
            shutil.copy(src, path / schema.INPUTS_DIR / "problems" / f"{p}.toml")
    if suite is not None:
        (path / schema.INPUTS_DIR / "suite.toml").write_text(suite, encoding="utf-8")
    (path / schema.MACHINE_JSON).write_text(
        json.dumps(
            machine
            or {
                "cpu": "Synthetic CPU",
                "cores": 2,
                "affinity": [0, 1],
                "threads": {"OMP_NUM_THREADS": "1"},
                "versions": {"mpcbench": "0.1.0", "casadi": "3.8.2"},
                "git_commit": "abc123",
                "git_dirty": False,
            },
            indent=1,
        ),
        encoding="utf-8",
    )
    rng = np.random.default_rng(0)
    for r in rows:
        js = {
            "problem": r["problem"],
            "controller": r["controller"],
            "solver": r["solver"] or None,
            "support_size": r["support_size"],
            "steps": r["steps"],
            "failures": r["failures"],
            "metrics": {
                "pos_rmse": r["pos_rmse"],
                "pos_me": r["pos_me"],
                "yaw_rmse": r["yaw_rmse"],
                "yaw_me": r["yaw_me"],
            },
            "settings": {
                "problem": {
                    "source": f"/nowhere/{r['problem']}.toml",
                    "sha256": "0" * 64,
                    "record": {
                        "id": r["problem"],
                        "dt": dt,
                        "horizon": 5,
                        "gp": {
                            "n_samples": 100,
                            "seed": r["gp_seed"],
                            "support_size": 20,
                            "selection": "greedy_dmin",
                            "online_offline": 15,
                            "online_window": 5,
                            "restarts": 3,
                        },
                    },
                },
                "controller": {"solver": r["solver"]},
            },
        }
        f = path / r["run_file"]
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(json.dumps(js, indent=1), encoding="utf-8")
        if steps:
            base = r["cycle_ms_median"] or 1.0
            with open(f.with_suffix(".csv"), "w", newline="", encoding="utf-8") as fh:
                w = csv.writer(fh)
                w.writerow(["k", "t", "x", "y", "F1", "step_ms", "gp_refit_ms", "status"])
                for k in range(steps):
                    ms = base * (5.0 if k == 0 else float(rng.gamma(8.0, 1 / 8.0)))
                    refit = "" if r["controller"] != "online-gp-mpc" else f"{0.1 * base:.6g}"
                    w.writerow([k, f"{k * dt:.6g}", 0.0, 0.0, 0.0, f"{ms:.6g}", refit, "optimal"])
    return path


def short_problem(tmp_path, base="lemniscate", duration=1.0, pid="lemniscate-short") -> Path:
    """A copy of a shipped problem file with a short duration (written in tmp_path)."""
    text = (ROOT / "problems" / f"{base}.toml").read_text(encoding="utf-8")
    lines = [ln for ln in text.splitlines() if not ln.startswith(("id =", "duration ="))]
    f = Path(tmp_path) / f"{pid}.toml"
    f.write_text(f'id = "{pid}"\nduration = {duration}\n' + "\n".join(lines) + "\n", encoding="utf-8")
    return f


def real_store(path, problem_file: Path, configs, suite: str | None = None) -> Path:
    """A store from real closed-loop runs (`run_config`), written in the schema layout by hand.

    ``configs``: [(controller, solver, M)]. Cycle times are step + refit for k >= 1 (numpy linear percentile).
    """
    from mpcbench.control.run import run_config
    from mpcbench.control.simulate import write_steps_csv
    from mpcbench.spec.problem import load_problem
    from mpcbench.util.io import write_json

    path = Path(path)
    pb = load_problem(problem_file)
    rows = []
    for controller, solver, M in configs:
        res, log, _ = run_config(pb, controller, solver, M)
        cyc = (log.step_s + np.nan_to_num(log.refit_s))[1:] * 1e3
        r = row(
            pb.id,
            controller,
            solver,
            res["support_size"],
            pos_rmse=res["metrics"]["pos_rmse"],
            pos_me=res["metrics"]["pos_me"],
            yaw_rmse=res["metrics"]["yaw_rmse"],
            yaw_me=res["metrics"]["yaw_me"],
            steps=res["steps"],
            failures=res["failures"],
            fallbacks=res["fallbacks"],
            saturated_steps=res["saturated_steps"],
            cycle_ms_median=float(np.median(cyc)),
            cycle_ms_p99=float(np.percentile(cyc, 99)),
            cycle_ms_max=float(np.max(cyc)),
            setup_s=res["setup_s"],
            statuses=json.dumps(res["statuses"]),
            problem_hash=schema.short_hash(pb.settings()),
        )
        r["support_size"] = res["support_size"]
        r["run_file"] = f"{schema.RUNS_DIR}/{schema.cell_slug(r)}.json"
        write_json(path / r["run_file"], res)
        write_steps_csv(path / r["run_file"].replace(".json", ".csv"), pb, log)
        rows.append(r)
    write_csv(path / schema.RUNS_CSV, rows, schema.RUN_COLUMNS)
    for sub in ("solvers", "problems"):
        (path / schema.INPUTS_DIR / sub).mkdir(parents=True, exist_ok=True)
    for s in sorted({c[1] for c in configs if c[1]}):
        shutil.copy(ROOT / "solvers" / f"{s}.toml", path / schema.INPUTS_DIR / "solvers" / f"{s}.toml")
    shutil.copy(problem_file, path / schema.INPUTS_DIR / "problems" / f"{pb.id}.toml")
    if suite is not None:
        (path / schema.INPUTS_DIR / "suite.toml").write_text(suite, encoding="utf-8")
    return path
