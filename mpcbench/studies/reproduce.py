"""`mpcbench reproduce`: the paper's tables (2-11) reproduced, ours beside the paper's.

`run_study` runs every (scenario, controller), stores each run as a plain record
(``runs/PROBLEM_CONTROLLER.json``, spec section 12, and ``runs/PROBLEM_CONTROLLER.csv``, the
per-step table) and the facts the report needs about each problem and the GP fit
(``facts.json``). `render_report` regenerates ``report.md`` and ``figures/`` from those
files alone: no problem file is read and no GP is fitted, so rendering is byte-stable.
"""
from __future__ import annotations

import csv
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mpcbench.control.controllers import CONTROLLER_NAMES
from mpcbench.errors import UserError

PAPER_SCENARIOS = ["circle-1", "circle-2", "l-shape", "lemniscate", "lemniscate-const", "lemniscate-tv",
                   "lemniscate-tv-offset"]
POOL_SCENARIOS = ["pool-circle", "pool-figure"]
UNDISTURBED = ["circle-1", "circle-2", "l-shape", "lemniscate"]
DISTURBED = ["lemniscate-const", "lemniscate-tv", "lemniscate-tv-offset"]
CONTROLLERS = list(CONTROLLER_NAMES)
POOL_CONTROLLERS = [c for c in CONTROLLERS if c != "online-gp-mpc"]
GP_FIT_PROBLEM = "lemniscate"   # the GP section reports the fit of this scenario (every AUV scenario shares it)
FACTS_JSON = "facts.json"
# nominal-model variants: nominal parameter -> the true parameter it is given
NOMINAL_VARIANTS = {"true yaw inertia (Iz = m44)": {"Iz": "m44"},
                    "true yaw inertia and surge mass (Iz = m44, m = m11)": {"Iz": "m44", "m": "m11"}}
RUNS_DIR = "runs"


# ---- running and storing -----------------------------------------------------------------------
def problem_facts(problem) -> dict:
    """What the report needs to know about a problem, as a plain record."""
    return {"id": problem.id, "description": problem.description, "vehicle": problem.vehicle.kind,
            "vehicle_params": asdict(problem.vehicle.params), "thrust_limit": problem.thrust_limit,
            "paper": problem.paper}


def gp_fit_facts(problem) -> dict:
    """The GP residual model of ``problem``: hyperparameters, parameters at a bound, support
    selection, and held-out RMSE per output on 1000 fresh LHS points (seed gp.seed + 1000) for
    M = 20 and all samples. Deterministic (fixed seeds); no timing."""
    from mpcbench.model import gp
    from mpcbench.model.residual import fit_residual_model, residual_targets, sampling_box
    rm = fit_residual_model(problem)
    gps, veh = problem.gp, problem.vehicle
    lo, hi = sampling_box(problem)
    x_test = gp.lhs_box(lo, hi, 1000, seed=gps.seed + 1000)   # held-out test set, independent seed
    y_test = residual_targets(veh, x_test)
    held_out = {}
    for m in (20, gps.n_samples):
        xs, ys, _ = rm.support(m, gps.selection)
        pred = gp.predict_mean(x_test, xs, gp.fit_alpha(xs, ys, rm.hyper), rm.hyper)
        held_out[str(m)] = np.sqrt(np.mean((pred - y_test) ** 2, axis=0)).tolist()
    selection = {str(m): rm.support(m, gps.selection)[2] for m in sorted({gps.support_size, gps.online_offline})}
    return {"problem": problem.id, "n_samples": gps.n_samples, "seed": gps.seed, "restarts": gps.restarts,
            "thrust_limit": problem.thrust_limit, "test_points": 1000, "test_seed": gps.seed + 1000,
            "inputs": list(veh.gp_input_names), "outputs": [f"d{n}" for n in veh.state_names[veh.npos + 1:]],
            "lengthscales": np.asarray(rm.hyper.lengthscales).tolist(), "sf2": np.asarray(rm.hyper.sf2).tolist(),
            "sn2": np.asarray(rm.hyper.sn2).tolist(), "at_bound": rm.report.at_bound,
            "target_std": y_test.std(axis=0).tolist(), "held_out_rmse": held_out, "selection": selection}


def nominal_variants(problem, solver: str, solvers_dir=None) -> dict:
    """Why our nominal MPC is far from the paper's, measured: nominal MPC rerun with parts of the
    true model given to its nominal model (the plant is unchanged: it uses m11..m44, not m, Iz)."""
    from mpcbench.control.run import run_config
    from mpcbench.model.vehicle import make_vehicle
    vp = asdict(problem.vehicle.params)
    out = {}
    for label, changes in NOMINAL_VARIANTS.items():
        overrides = {k: vp[v] for k, v in changes.items()}
        pb = problem.replace(vehicle=make_vehicle(problem.vehicle.kind, {**vp, **overrides}))
        res, _, _ = run_config(pb, "nominal-mpc", solver, None, solvers_dir)
        out[label] = {"overrides": overrides, "pos_rmse": res["metrics"]["pos_rmse"],
                      "yaw_rmse": res["metrics"]["yaw_rmse"], "failures": res["failures"]}
    return out


def store_facts(out: Path, problems: list, solver: str = "ipopt", solvers_dir=None,
                written_by: str = "mpcbench reproduce") -> Path:
    """Merge into ``out/facts.json`` the facts of ``problems``, the GP fit (if GP_FIT_PROBLEM is
    among them) and the nominal-model variants of the AUV paper scenarios; ``written_by`` is the
    command, recorded for the report's header."""
    from mpcbench.util.io import write_json
    path = Path(out) / FACTS_JSON
    facts = json.loads(path.read_text()) if path.is_file() else {}
    facts.setdefault("problems", {})
    facts.setdefault("nominal_variants", {})
    for pb in problems:
        facts["problems"][pb.id] = problem_facts(pb)
        if pb.id == GP_FIT_PROBLEM:
            facts["gp_fit"] = gp_fit_facts(pb)
        if pb.id in PAPER_SCENARIOS:
            facts["nominal_variants"][pb.id] = nominal_variants(pb, solver, solvers_dir)
    facts["written_by"] = written_by
    write_json(path, facts)
    return path


def run_study(out: Path, solver: str, problems: list[str], solvers_dir=None, problems_dir=None, progress=None):
    """Run every controller on every problem in ``problems``; store the records and the facts.

    ``progress(line)`` is called once per finished run (e.g. ``print``)."""
    from mpcbench.control.run import run_config
    from mpcbench.control.simulate import write_steps_csv
    from mpcbench.spec.catalog import get_problem
    from mpcbench.util.io import write_json
    runs = Path(out) / RUNS_DIR
    loaded = [get_problem(name, problems_dir) for name in problems]   # every file validated before anything runs
    for pb in loaded:
        for c in (POOL_CONTROLLERS if pb.vehicle.kind == "surface" else CONTROLLERS):
            t0 = time.perf_counter()
            res, log, _ = run_config(pb, c, None if c == "pid" else solver, None, solvers_dir)
            write_steps_csv(runs / f"{pb.id}_{c}.csv", pb, log)
            write_json(runs / f"{pb.id}_{c}.json", res)
            if progress:
                met = res["metrics"]
                progress(f"{pb.id:22s} {c:15s} pos_rmse {met['pos_rmse']:.4f} m  yaw_rmse {met['yaw_rmse']:.4f} rad  "
                         f"failures {res['failures']}  ({time.perf_counter() - t0:.1f} s)")
    store_facts(out, loaded, solver, solvers_dir,
                f"mpcbench reproduce --out {out} --solver {solver} --problems {','.join(problems)}")


# ---- loading stored records -------------------------------------------------------------------
@dataclass(frozen=True)
class StoredProblem:
    """A problem as the report knows it: from ``facts.json``, never from a problem file."""

    id: str
    description: str
    vehicle: object          # mpcbench.model.vehicle.Vehicle (layout and names)
    paper: dict
    vehicle_params: dict
    thrust_limit: float


@dataclass
class Study:
    """Everything `render_report` reads: run records, problem facts, GP-fit facts."""

    out: Path
    runs: dict               # {(problem, controller): run record}
    problems: dict           # {id: StoredProblem}
    gp_fit: dict | None
    nominal_variants: dict   # {problem: {variant: {overrides, pos_rmse, yaw_rmse, failures}}}
    facts_written_by: str

    def has(self, problem: str, controller: str) -> bool:
        return (problem, controller) in self.runs

    def metrics(self, problem: str, controller: str) -> dict | None:
        rec = self.runs.get((problem, controller))
        return rec["metrics"] if rec else None


def load_study(out) -> Study:
    """The stored records of a study directory; `UserError` (nothing created) when there are none."""
    from mpcbench.model.vehicle import make_vehicle
    out = Path(out)
    files = sorted((out / RUNS_DIR).glob("*.json")) if (out / RUNS_DIR).is_dir() else []
    if not files or not (out / FACTS_JSON).is_file():
        raise UserError(f"{out}: expected the records of `mpcbench reproduce` ({RUNS_DIR}/*.json and {FACTS_JSON}), "
                        f"got {'no ' + FACTS_JSON if files else 'no run records'}; run "
                        f"`mpcbench reproduce --out {out}` first")
    runs = {}
    for f in files:
        rec = json.loads(f.read_text())
        runs[(rec["problem"], rec["controller"])] = rec
    facts = json.loads((out / FACTS_JSON).read_text())
    problems = {pid: StoredProblem(pid, pf["description"], make_vehicle(pf["vehicle"], pf["vehicle_params"]),
                                   pf["paper"], pf["vehicle_params"], pf["thrust_limit"])
                for pid, pf in facts["problems"].items()}
    missing = sorted({p for p, _ in runs} - set(problems))
    if missing:
        raise UserError(f"{out / FACTS_JSON}: problems: expected facts for every stored run, got none for "
                        + ", ".join(missing))
    return Study(out, runs, problems, facts.get("gp_fit"), facts.get("nominal_variants", {}),
                 facts.get("written_by", "?"))


def load_log(study: Study, problem: str, controller: str):
    """The per-step table of one stored run as a `RunLog` (true states, reference, thrusts)."""
    from mpcbench.control.simulate import RunLog
    veh = study.problems[problem].vehicle
    with open(study.out / RUNS_DIR / f"{problem}_{controller}.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t"]) for r in rows])
    states = np.array([[float(r[n]) for n in veh.state_names] for r in rows])
    refs = np.array([[float(r[n + "_ref"]) for n in veh.state_names] for r in rows])
    thrusts = np.array([[float(r[n]) for n in veh.input_names] for r in rows])
    states = np.vstack([states, states[-1:]])
    return RunLog(t, states, refs, thrusts, np.zeros(len(t)), np.full(len(t), np.nan), [])


def render_report(out) -> Path:
    """Regenerate ``report.md`` and ``figures/`` from the stored records of ``out`` alone."""
    from mpcbench.studies.paper_report import write_report
    return write_report(load_study(out))


def machine_text(machine: dict) -> str:
    """CPU, cores, affinity and thread settings of a run record's ``machine``, as prose."""
    threads = ", ".join(f"{k}={'unset' if v is None else v}" for k, v in machine["threads"].items())
    return f"{machine['cpu']}, {machine['cores']} cores, affinity {machine['affinity']}, threads {threads}"


# ---- the backend timing table (reports/backends-*/README.md) -------------------------------------
def render_runs_table(directory, title: str = "Run results") -> str:
    """Markdown table of every run-result JSON in ``directory`` (spec section 12 records), one row each.

    Regenerates e.g. ``reports/backends-lemniscate-m20/README.md`` from its records.
    """
    from mpcbench.util.tables import counts_text, markdown_table
    runs = [json.loads(f.read_text()) for f in sorted(Path(directory).glob("*.json"))]
    rows = []
    for rec in runs:
        times, met = rec["solve_time_ms"], rec["metrics"]
        split = ", ".join(f"{k} {v['median']:.2f}" for k, v in rec.get("time_split_ms", {}).items())
        rows.append([rec["problem"], rec["controller"], rec["support_size"] or "-", rec["solver"] or "-",
                     f"{times['median']:.2f}", f"{times['p95']:.2f}", f"{times['p99']:.2f}", f"{times['max']:.2f}",
                     f"{times['first']:.1f}", rec["failures"], counts_text(rec["statuses"]), f"{met['pos_rmse']:.5f}",
                     f"{met['yaw_rmse']:.5f}", split])
    lines = [f"# {title}", "",
             "Regenerate with `python -c \"from mpcbench.studies.reproduce import render_runs_table; "
             f"print(render_runs_table('{directory}', '{title}'), end='')\" > {directory}/README.md`. "
             "Each JSON was written by `mpcbench run PROBLEM --controller C [--support-size M] --solver PRESET "
             "--no-plot --json PRESET.json`, one run after another on an otherwise idle machine. Step time = "
             "controller step from x_k in to u_k out, steps k >= 1 (`first` is step 0); split = per-step medians "
             "inside the backend (linearize, qp_build, qp_solve, nlp_solve, other). Single runs on a shared machine: "
             "compare within the table.", "",
             markdown_table(["problem", "controller", "M", "preset", "median ms", "p95", "p99", "max", "first",
                             "failures", "statuses", "pos RMSE m", "yaw RMSE rad", "split medians ms"], rows)]
    if runs:
        mc = runs[-1]["machine"]
        lines += ["", f"Machine: {machine_text(mc)}."]
    return "\n".join(lines) + "\n"
