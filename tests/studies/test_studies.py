"""Studies: the table renderer, crosscheck verdicts and rows, the paper report from stored records.

Each test here pins one behaviour: RTI judged one-sided with a reason for every
failed check, an RTI reference refused, rows in the store's crosscheck columns, the
crosscheck README's facts and conclusion, the paper report's claims judged in full, a
byte-stable `--render-only` that reads records only, an empty `--out` refused cleanly, and
log-scale error panels that do not start at an exact 0.
"""

import copy
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from mpcbench.harness.store.schema import CROSSCHECK_COLUMNS
from mpcbench.control.crosscheck import CrossTolerance, crosscheck_rows, judge
from mpcbench.util.tables import markdown_table, text_table

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "reports" / "paper"
CROSS = ROOT / "reports" / "crosscheck"


# ---- tables ------------------------------------------------------------------------------------
def test_text_table_pads_columns_and_formats_cells():
    out = text_table(["a", "bb"], [[1.23456, None], ["xyz", 7]])
    assert out.splitlines() == ["a      bb", "-----  --", "1.235  -", "xyz    7"]


def test_markdown_table_has_title_and_escapes_pipes():
    out = markdown_table(["k", "v"], [["a|b", 0.5]], title="One line")
    assert out.splitlines() == ["**One line**", "", "| k | v |", "|---|---|", "| a\\|b | 0.5 |"]


# ---- crosscheck verdicts -------------------------------------------------------------------------
def _entry(mode, pos_rmse=None, failures=0, du0=1e-5, statuses=None):
    b = {
        "mode": mode,
        "max_abs_du0_N": du0,
        "median_abs_du0_N": du0,
        "failed_samples": 0,
        "max_abs_dU_N": du0,
        "rel_objective": 1e-9,
        "max_dynamics_residual": 1e-12,
        "max_bound_violation": 0.0,
        "statuses": statuses or {"optimal": 20},
        "du0_limit_N": 0.012,
        "thrust_range_N": 120.0,
    }
    if pos_rmse is not None:
        b["closed_loop"] = {
            "pos_rmse": pos_rmse,
            "reference_pos_rmse": 0.0170,
            "yaw_rmse": 0.01,
            "reference_yaw_rmse": 0.01,
            "failures": failures,
            "statuses": {"optimal": 200},
            "solve_time_ms": {"median": 1.0, "p99": 2.0},
        }
    return b


def _record(backends):
    return {
        "problem": "p",
        "controller": "nominal-mpc",
        "support_size": None,
        "reference": "ipopt",
        "samples": 20,
        "tolerances": CrossTolerance().__dict__,
        "reference_metrics": {"pos_rmse": 0.0170, "yaw_rmse": 0.01},
        "backends": backends,
        "qp_agreement": {"passed": True, "max_abs_du_scaled": 1e-9, "tolerance": 1e-6},
    }


def test_rti_tracking_better_than_the_reference_passes():
    """rti-osqp 0.0160 against a reference 0.0170 fails a symmetric 5 % band; the one-sided band passes it."""
    rec = judge(_record({"rti-osqp": _entry("rti", 0.0160)}))
    assert rec["backends"]["rti-osqp"]["verdict"] == "pass" and rec["passed"] is True


def test_rti_worse_than_reference_plus_band_fails_with_a_stored_reason():
    rec = judge(_record({"rti-osqp": _entry("rti", 0.0170 + 0.0011)}))  # band = max(5 % = 0.00085, 1 mm)
    b = rec["backends"]["rti-osqp"]
    assert b["verdict"] == "fail" and b["passed"] is False and rec["passed"] is False
    assert "0.0181" in b["reason"] and "band 0.0010" in b["reason"] and "rti-osqp" in rec["reason"]


def test_rti_band_widens_to_the_converged_spread():
    """Converged backends spreading 0.0165-0.0176 widen the band to 0.0011 m."""
    backends = {
        "sqp-a": _entry("converged", 0.0165),
        "sqp-b": _entry("converged", 0.0176),
        "rti-osqp": _entry("rti", 0.0170 + 0.00105),
    }
    rec = judge(_record(backends))
    assert rec["rti_band"]["converged_spread_m"] == pytest.approx(0.0011)
    assert rec["rti_band"]["band_m"] == pytest.approx(0.0011)
    assert rec["backends"]["rti-osqp"]["verdict"] == "pass"
    backends["rti-osqp"] = _entry("rti", 0.0170 + 0.0012)
    assert judge(_record(backends))["backends"]["rti-osqp"]["verdict"] == "fail"


def test_a_converged_closed_loop_with_failed_steps_does_not_widen_the_band():
    backends = {"sqp-a": _entry("converged", 0.0165), "sqp-b": _entry("converged", 0.0300, failures=3)}
    assert judge(_record(backends))["rti_band"]["converged_spread_m"] == pytest.approx(0.0005)


def test_every_failed_check_has_a_reason():
    backends = {
        "loose": _entry("converged", du0=0.5),
        "rti": _entry("rti", 0.0170, failures=2),
        "defect": {**_entry("converged"), "max_dynamics_residual": 1e-3},
    }
    rec = judge(_record(backends))
    reasons = {n: b["reason"] for n, b in rec["backends"].items()}
    assert "max |du0| 5.00e-01 N > limit 1.20e-02 N" in reasons["loose"]
    assert "2 closed-loop step(s) without a usable solution" in reasons["rti"]
    assert "RK4 defect 1.00e-03 > 1e-06" in reasons["defect"]
    assert all(b["verdict"] == "fail" for b in rec["backends"].values())


def test_rti_reference_is_refused_with_exit_2(capsys):
    from mpcbench.cli.main import main

    assert main(["crosscheck", "lemniscate", "--controller", "nominal-mpc", "--reference", "rti-osqp"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--reference rti-osqp: expected a converged preset" in err[0]


def test_crosscheck_rows_use_the_store_columns():
    rec = judge(json.loads((CROSS / "lemniscate-tv-offset_nominal-mpc.json").read_text()))
    rows = crosscheck_rows(rec)
    assert [r["preset"] for r in rows] == ["ipopt"] + list(rec["backends"])
    for r in rows:
        assert set(r) <= set(CROSSCHECK_COLUMNS), set(r) - set(CROSSCHECK_COLUMNS)
        assert r["verdict"] in ("pass", "fail", "skipped", "reference", "reported")
        assert r["reference_pos_rmse"] == rec["reference_metrics"]["pos_rmse"]
    cv = next(r for r in rows if r["preset"] == "cvxpy-osqp")
    b = rec["backends"]["cvxpy-osqp"]
    assert cv["max_du0_N"] == b["max_abs_du0_N"] and cv["closed_loop_pos_rmse"] == b["closed_loop"]["pos_rmse"]
    assert cv["max_defect"] == b["max_dynamics_residual"]


def test_crosscheck_readme_reports_failed_steps_inaccurate_counts_and_a_conclusion(tmp_path):
    from mpcbench.studies.crosscheck_report import regenerate

    for f in CROSS.glob("*.json"):
        shutil.copy(f, tmp_path / f.name)
    text = regenerate(tmp_path).read_text()
    assert "{'" not in text and '{"' not in text  # no raw Python dicts or JSON
    assert "cvxpy-osqp 3 in lemniscate-tv-offset / nominal-mpc" in text  # closed-loop failed steps, stored
    assert "sqp-proxqp 126 of 280" in text  # inaccurate count (the stored records)
    assert text.rstrip().splitlines()[-1].startswith("What to conclude:")
    assert "## Conclusion" in text


# ---- the paper report from stored records ---------------------------------------------------------
SUBSET = ["lemniscate", "lemniscate-const", "pool-figure"]


def _store(tmp_path, problems=SUBSET, facts_edit=None):
    """A copy of the committed reports/paper store holding only ``problems``: their runs.csv rows,
    the run files those rows name, machine.json and inputs/, and facts.json (edited by ``facts_edit``)."""
    import csv
    from mpcbench.harness.store.schema import RUNS_CSV

    out = tmp_path / "paper"
    (out / "runs").mkdir(parents=True)
    with open(PAPER / RUNS_CSV, newline="", encoding="utf-8") as fh:
        header, *rows = list(csv.reader(fh))
    rows = [r for r in rows if r[header.index("problem")] in problems]  # the committed lines, unchanged
    assert rows, "the committed store has no rows for " + ", ".join(problems)
    for r in rows:
        for ext in (".json", ".csv"):
            f = (PAPER / r[header.index("run_file")]).with_suffix(ext)
            shutil.copy(f, out / "runs" / f.name)
    with open(out / RUNS_CSV, "w", newline="", encoding="utf-8") as fh:
        csv.writer(fh, lineterminator="\n").writerows([header] + rows)
    shutil.copy(PAPER / "machine.json", out / "machine.json")
    shutil.copytree(PAPER / "inputs", out / "inputs")
    facts = json.loads((PAPER / "facts.json").read_text())
    facts["problems"] = {k: v for k, v in facts["problems"].items() if k in problems}
    if facts_edit:
        facts_edit(facts)
    (out / "facts.json").write_text(json.dumps(facts))
    return out


def _forbid_rereads(monkeypatch):
    import mpcbench.model.residual as residual
    import mpcbench.spec.catalog as catalog
    import mpcbench.spec.problem as problem

    def boom(*a, **k):
        raise AssertionError("rendering must read stored records only")

    for mod, name in (
        (catalog, "get_problem"),
        (catalog, "index"),
        (problem, "load_problem"),
        (residual, "fit_residual_model"),
        (residual, "_fit_cached"),
    ):
        monkeypatch.setattr(mod, name, boom)


def test_render_only_reads_only_records_and_is_byte_stable(tmp_path, monkeypatch):
    from mpcbench.studies.paper_report import render_report

    _forbid_rereads(monkeypatch)
    out = _store(tmp_path)
    first = {p.relative_to(out): p.read_bytes() for p in [render_report(out)] + sorted((out / "figures").glob("*"))}
    second = {p.relative_to(out): p.read_bytes() for p in [render_report(out)] + sorted((out / "figures").glob("*"))}
    assert first == second and len(first) == 1 + 3 + 1  # report, three scenario figures, the online/offline bars


def test_every_headline_claim_is_judged_and_the_nominal_gap_is_computed(tmp_path, monkeypatch):
    from mpcbench.studies.paper_report import render_markdown
    from mpcbench.studies.reproduce import PAPER_SCENARIOS, load_study

    _forbid_rereads(monkeypatch)
    text = render_markdown(load_study(PAPER))
    pid_table = text[text.index("**GP-MPC >= 40 % below PID**") :].split("\n\n")[1].splitlines()[2:]
    assert len(pid_table) == 4 * len(PAPER_SCENARIOS)
    # circle-1: offline GP-MPC 0.0130 m against PID 0.0076 m (stored records): the PID half fails there
    assert any(
        r.startswith("| circle-1 | pos_rmse | offline-gp-mpc | 0.0130 | 0.0076 |") and r.endswith("FAIL |")
        for r in pid_table
    )
    assert "of 62 claims hold" in text
    assert "m44 = 0.43 (2.87x" in text  # 0.43 / 0.15, from the stored vehicle parameters
    assert "without the current" in text and "lemniscate-const (0.010 vs 0.036 m)" in text
    assert text.rstrip().splitlines()[-1].startswith("What a reader should conclude:")

    # the gap is computed from the stored parameters, not written in: change Iz, the text follows
    def bigger_iz(facts):
        for pf in facts["problems"].values():
            pf["vehicle_params"]["Iz"] = 0.215

    out = _store(tmp_path, PAPER_SCENARIOS + ["pool-circle", "pool-figure"], bigger_iz)
    assert "m44 = 0.43 (2.00x" in render_markdown(load_study(out))


@pytest.mark.parametrize("make", [True, False], ids=["empty-dir", "missing-dir"])
def test_render_only_without_records_is_one_line_exit_2_and_creates_nothing(tmp_path, capsys, make):
    from mpcbench.cli.main import main

    out = tmp_path / "emptydir"
    if make:
        out.mkdir()
    assert main(["reproduce", "--render-only", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out) in err[0] and "Traceback" not in err[0]
    assert (list(out.iterdir()) == []) if make else not out.exists()


def test_a_row_without_its_run_json_is_one_line_exit_2(tmp_path, capsys):
    from mpcbench.cli.main import main

    out = _store(tmp_path)
    victim = next((out / "runs").glob("lemniscate__*pid__*.json"))  # slugs with or without the condition
    victim.unlink()
    assert main(["reproduce", "--render-only", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and victim.name in err[0] and "lemniscate / pid row of runs.csv" in err[0]
    assert not (out / "report.md").exists()


def test_study_rows_take_the_last_finished_row_per_scenario_and_controller():
    """Two presets for one (problem, controller): the later finished one is reported; failed rows never."""
    from types import SimpleNamespace
    from mpcbench.studies.reproduce import study_rows

    rows = [
        {
            "problem": "p",
            "controller": "nominal-mpc",
            "solver": "sqp-osqp",
            "run_status": "done",
            "finished_at": "2026-12-16T10:00:02",
        },
        {
            "problem": "p",
            "controller": "nominal-mpc",
            "solver": "ipopt",
            "run_status": "done",
            "finished_at": "2026-12-16T10:00:01",
        },
        {"problem": "p", "controller": "pid", "solver": None, "run_status": "done", "finished_at": "2026-12-16T09"},
        {"problem": "p", "controller": "oracle-mpc", "solver": "ipopt", "run_status": "error", "finished_at": "x"},
    ]
    got = study_rows(SimpleNamespace(runs=rows))
    assert {k: r["solver"] for k, r in got.items()} == {("p", "nominal-mpc"): "sqp-osqp", ("p", "pid"): None}


def test_reproduce_axes_map_onto_the_paper_tables_suite():
    """--problems / --solver / --no-pool replace the suite's axes; the suite's excludes still hold."""
    from mpcbench.harness.plan.expand import expand
    from mpcbench.studies.reproduce import PAPER_SCENARIOS, study_suite

    suite = study_suite(["lemniscate", "pool-circle"], "sqp-osqp", no_pool=True)
    assert suite.id == "paper-tables" and suite.problems == ["lemniscate"] and suite.solvers == ["sqp-osqp"]
    cells, _, _ = expand(suite)
    assert [(c.controller, c.preset) for c in cells] == [
        ("pid", ""),
        ("nominal-mpc", "sqp-osqp"),
        ("offline-gp-mpc", "sqp-osqp"),
        ("online-gp-mpc", "sqp-osqp"),
        ("oracle-mpc", "sqp-osqp"),
    ]
    full, _, _ = expand(study_suite())
    assert len(full) == 7 * 5 + 2 * 4 and {c.preset for c in full} == {"", "ipopt"}  # pool: no online GP
    assert not any(c.problem.startswith("pool") and c.controller == "online-gp-mpc" for c in full)
    assert study_suite(no_pool=True).problems == PAPER_SCENARIOS


def test_reproduce_bad_solver_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys):
    from mpcbench.cli.main import main

    out = tmp_path / "paper"
    assert main(["reproduce", "--out", str(out), "--solver", "ipoptt", "--problems", "lemniscate"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ": --solver: expected" in err[0] and "did you mean 'ipopt'" in err[0]
    assert not out.exists()


@pytest.mark.slow
def test_reproduce_writes_a_bench_store_resumes_it_and_renders_from_it(tmp_path, capsys):
    """A 1-s lemniscate (shadowing the shipped one) through `reproduce`: the store has the bench layout,
    --resume runs nothing, --render-only gives the same bytes, and the report's numbers are the rows'."""
    from mpcbench.cli.main import main
    from mpcbench.harness.store.check import read_table
    from mpcbench.harness.store.schema import RUN_COLUMNS, cell_slug, latest

    src = (ROOT / "problems" / "lemniscate.toml").read_text()
    (tmp_path / "problems").mkdir()
    (tmp_path / "problems" / "lemniscate.toml").write_text(
        src.replace("\n[reference]", "duration = 1.0\n\n[reference]", 1)
    )
    out = tmp_path / "paper"
    args = ["reproduce", "--out", str(out), "--problems", "lemniscate", "--problems-dir", str(tmp_path / "problems")]
    assert main(args) == 0
    rows = read_table(out / "runs.csv", RUN_COLUMNS)
    assert [(r["suite"], r["problem"], r["controller"], r["solver"], r["run_status"], r["steps"]) for r in rows] == [
        ("paper-tables", "lemniscate", c, None if c == "pid" else "ipopt", "done", 20)
        for c in ("pid", "nominal-mpc", "offline-gp-mpc", "online-gp-mpc", "oracle-mpc")
    ]
    for r in rows:
        assert r["run_file"] == f"runs/{cell_slug(r)}.json"
        rec = json.loads((out / r["run_file"]).read_text())
        assert rec["metrics"]["pos_rmse"] == r["pos_rmse"] and (out / r["run_file"]).with_suffix(".csv").is_file()
    assert (out / "machine.json").is_file() and (out / "inputs" / "problems" / "lemniscate.toml").read_text() == (
        tmp_path / "problems" / "lemniscate.toml"
    ).read_text()
    facts = json.loads((out / "facts.json").read_text())
    assert set(facts["problems"]) == {"lemniscate"} and facts["gp_fit"]["problem"] == "lemniscate"
    assert set(facts["nominal_variants"]["lemniscate"])
    assert sorted(
        f.name for f in (out / "runs").iterdir()
    ) == sorted(  # only the bench layout, no PROBLEM_CONTROLLER.json
        f"{cell_slug(r)}{ext}" for r in rows for ext in (".json", ".csv")
    )
    report = (out / "report.md").read_bytes()
    off = next(r for r in rows if r["controller"] == "offline-gp-mpc")
    assert f"| offline-gp-mpc | {off['pos_rmse']:.3f} / 0.007".encode() in report
    capsys.readouterr()
    assert main(args + ["--resume"]) == 0  # resumed: nothing rerun
    assert "0 to run" in capsys.readouterr().out
    assert read_table(out / "runs.csv", RUN_COLUMNS) == rows
    assert main(["reproduce", "--out", str(out), "--render-only"]) == 0
    assert (out / "report.md").read_bytes() == report
    assert main(args) == 0  # no --resume: every run again
    again = read_table(out / "runs.csv", RUN_COLUMNS)
    assert len(again) == 10 and len(latest(again)) == 5
    assert [r["pos_rmse"] for r in again[5:]] == [r["pos_rmse"] for r in rows]  # deterministic runs


# ---- figures -------------------------------------------------------------------------------------
def test_log_error_panels_do_not_start_at_an_exact_zero(monkeypatch, tmp_path, lemniscate):
    """The error is exactly 0 at t = 0; on a log axis that zero must not set the range."""
    from mpcbench.control.simulate import RunLog
    from mpcbench.control import plots

    figs = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: figs.append(fig))
    t = 0.05 * np.arange(40)
    xref = lemniscate.reference.at(t)
    states = np.vstack([xref, xref[-1:]]).copy()
    states[1:, 0] += 0.01 * np.arange(1, len(states))  # error 0 at k = 0, then growing
    states[1:, 3] += 0.001 * np.arange(1, len(states))
    log = RunLog(t, states, xref, np.zeros((40, 6)), np.zeros(40), np.full(40, np.nan), [])
    plots.run_figure(tmp_path / "f.png", lemniscate, {"c": copy.deepcopy(log)})
    error_axes = [ax for ax in figs[0].axes if ax.get_yscale() == "log"]
    assert len(error_axes) == 2
    for ax in error_axes:
        for line in ax.get_lines():
            y = np.asarray(line.get_ydata(), float)
            assert np.asarray(line.get_xdata())[0] > 0 and np.nanmin(y) > 0
    assert error_axes[0].get_ylim()[0] > 1e-3  # position panel: range set by the errors, not by a 0 at t = 0
