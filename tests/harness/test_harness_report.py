"""`mpcbench report` and `mpcbench compare` on a synthetic store: deterministic, store-only."""

import hashlib
import shutil
import sys
import types


from mpcbench.cli.main import main
from storegen import row, write_store, xc_row

PROBLEMS = ("lemniscate", "lemniscate-const")
PRESETS = ("ipopt", "sqp-osqp", "rti-osqp")
SPEED = {"ipopt": 6.0, "sqp-osqp": 2.0, "rti-osqp": 0.5}  # made-up median cycle [ms] per preset
ACC = {"ipopt": 1.0, "sqp-osqp": 1.0, "rti-osqp": 1.3}  # made-up RMSE factor per preset


def rich_rows():
    rows = []
    for p_i, p in enumerate(PROBLEMS):
        base = 0.01 * (1 + p_i)
        for rep in range(2):
            rows.append(row(p, "pid", "", None, repeat=rep, pos_rmse=3 * base, cycle_ms_median=0.05, cycle_ms_p99=0.1))
            for s in PRESETS:
                med = SPEED[s]
                rows.append(
                    row(
                        p,
                        "nominal-mpc",
                        s,
                        None,
                        repeat=rep,
                        pos_rmse=2.5 * base * ACC[s],
                        cycle_ms_median=med,
                        cycle_ms_p99=2 * med,
                    )
                )
                rows.append(
                    row(
                        p,
                        "oracle-mpc",
                        s,
                        None,
                        repeat=rep,
                        pos_rmse=0.5 * base,
                        cycle_ms_median=med,
                        cycle_ms_p99=2 * med,
                    )
                )
                for M in (10, 20, 40):
                    for c in ("offline-gp-mpc", "online-gp-mpc"):
                        f = (1.2 if M == 10 else 1.0) * (0.95 if c == "online-gp-mpc" else 1.0)
                        rows.append(
                            row(
                                p,
                                c,
                                s,
                                M,
                                repeat=rep,
                                pos_rmse=base * ACC[s] * f,
                                cycle_ms_median=med * (1 + M / 40),
                                cycle_ms_p99=2 * med * (1 + M / 40),
                                gp_refit_ms_median=0.3 if c == "online-gp-mpc" else None,
                                split_linearize_ms=0.4 if s != "ipopt" else None,
                            )
                        )
    bad = next(
        r for r in rows if r["controller"] == "online-gp-mpc" and r["solver"] == "rti-osqp" and r["support_size"] == 10
    )
    bad.update(failures=2, fallbacks=2, statuses='{"optimal":198,"max_iter":2}')
    err = next(
        r for r in rows if r["controller"] == "offline-gp-mpc" and r["solver"] == "ipopt" and r["support_size"] == 40
    )
    err.update(run_status="error", error="ValueError: synthetic", pos_rmse=None)
    rows[-1]["git_commit"] = "def456"
    rows[-2]["cores"] = 1
    return rows


def rich_store(path):
    xcs = [xc_row("lemniscate", "offline-gp-mpc", 20, s, "reference" if s == "ipopt" else "pass") for s in PRESETS[:2]]
    xcs.append(xc_row("lemniscate", "offline-gp-mpc", 20, "rti-osqp", "reported", "RTI: per-step |du0| only"))
    xcs.append(xc_row("lemniscate-const", "online-gp-mpc", 40, "sqp-osqp", "fail", "max |du0| 2.5 N > 0.01 N"))
    suite = (
        'id = "synthetic"\ndescription = "made-up numbers for the report tests"\n[machine]\ncores = 2\n'
        "[select]\ndeadline_ms = 25.0\n"
    )
    return write_store(path, rich_rows(), crosschecks=xcs, suite=suite, presets=PRESETS, problems=PROBLEMS, steps=40)


def digest(store):
    files = [store / "report.md"] + sorted((store / "figures").glob("*.png"))
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in files}


def test_report_twice_byte_identical(tmp_path, capsys):
    st = rich_store(tmp_path / "store")
    assert main(["report", str(st)]) == 0
    first = digest(st)
    assert set(first) == {"report.md", "sweep.png", "pareto.png"}
    for f in [st / "report.md", *(st / "figures").glob("*.png")]:
        f.unlink()
    assert main(["report", str(st)]) == 0
    assert digest(st) == first
    other = tmp_path / "elsewhere" / "store"  # same store, another place: same bytes
    shutil.copytree(st, other)
    (other / "report.md").unlink()
    assert main(["report", str(other)]) == 0
    assert digest(other) == first
    assert "wrote" in capsys.readouterr().out


def test_report_byte_identical_across_processes(tmp_path):
    """Two fresh interpreters with different hash seeds (set and dict order of strings) give the same bytes."""
    import os
    import subprocess
    from pathlib import Path

    st = rich_store(tmp_path / "store")
    root = Path(__file__).resolve().parents[2]
    digests = []
    for seed in ("1", "2"):
        env = dict(os.environ, PYTHONHASHSEED=seed, PYTHONPATH=str(root))
        subprocess.run(
            [sys.executable, "-m", "mpcbench", "report", str(st)],
            check=True,
            env=env,
            cwd=tmp_path,
            capture_output=True,
        )
        digests.append(digest(st))
    assert digests[0] == digests[1]


def test_report_needs_no_problem_file_and_no_gp_fit(tmp_path, monkeypatch):
    st = rich_store(tmp_path / "store")

    def boom(*a, **k):
        raise AssertionError("the report must not read problem files or fit a GP")

    import mpcbench.model.gp as gp
    import mpcbench.model.residual as residual
    import mpcbench.backends.presets as presets
    import mpcbench.spec.catalog as catalog
    import mpcbench.spec.problem as problem

    for mod, name in (
        (problem, "load_problem"),
        (problem, "parse_problem"),
        (catalog, "get_problem"),
        (presets, "load_preset"),  # presets are owned by backends.presets
        (residual, "fit_residual_model"),
        (gp, "fit_hyperparameters"),
        (gp, "fit_alpha"),
    ):
        monkeypatch.setattr(mod, name, boom)
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.chdir(empty)
    assert main(["report", str(st)]) == 0
    assert list(empty.iterdir()) == []  # wrote nothing outside the store


def test_report_content(tmp_path):
    st = rich_store(tmp_path / "store")
    assert main(["report", str(st)]) == 0
    md = (st / "report.md").read_text()
    for title in (
        "## Settings",
        "## Tracking per scenario",
        "## Timing",
        "## Reliability",
        "## Support-set sweep",
        "## Accuracy against p99 cycle time",
        "## Selection for a ladder of deadlines",
        "## Rows from other commits or core budgets",
        "## Machine",
        "## Known limitations",
        "## What to conclude",
    ):
        assert title in md
    lines = md.splitlines()
    for i, ln in enumerate(lines):  # every table has a one-line title before it
        if ln.startswith("| ") and not lines[i - 1].startswith("|"):
            assert lines[i - 1] == "" and lines[i - 2].strip(), lines[i - 2 : i + 1]
    assert "| native | eps_abs | 1e-06 |" in md  # explicit solver options from the snapshot
    assert "Tracking on `lemniscate` (paper Table 4)" in md  # paper numbers beside ours
    assert "| offline-gp-mpc | sqp-osqp | 20 | - | 2 | 0.0100 |" in md and "| 0.007 | 0.069 |" in md
    assert "max \\|du0\\| 2.5 N" in md and "ValueError: synthetic" in md
    assert "commit def456 (store: abc123)" in md and "cores = 1 (budget: 2)" in md
    # the ladder: at 25 ms (default) and 1 ms the choices follow from the made-up numbers
    ladder = {ln.split(" | ")[0][2:]: ln for ln in lines if ln.startswith(("| 25 (default) |", "| 5 |", "| 1 |"))}
    assert len(ladder) == 3
    # hand-derived from the made-up numbers: at 25 ms online sqp-osqp M=20 ties ipopt M=20 on accuracy and is
    # faster; at 5 ms only M=10 of sqp-osqp fits (p99 2*2*1.25 = 5.0) and beats rti-osqp (RMSE x1.3);
    # at 1 ms only pid (p99 0.1) fits: nominal rti-osqp's cells record p99 1.0 ms, but the deadline criterion pools
    # every step of its per-step files (median 0.5 ms, gamma-distributed), and that p99 is 1.017 ms > 1 ms
    assert "| online-gp-mpc / sqp-osqp / M=20 | 6.000 |" in ladder["25 (default)"]
    assert "| online-gp-mpc / sqp-osqp / M=10 | 5.000 |" in ladder["5"]
    assert "| pid / - / M=- | 0.100 |" in ladder["1"] and ladder["1"].endswith("| 1 | - |")
    # why the pick: scales from the reference extent, contributions, requirements, sensitivity, one-seed caveat
    why = md[md.index("## Why this pick") : md.index("## Settings")]
    assert md.index("## Head to head") < md.index("## Why this pick")  # the head-to-head table stays first
    assert "| lemniscate | pos_rmse | 0.03317 | m | 1 % of the reference extent 3.317 m |" in why
    assert (
        "| ideal | pos_rmse | 0.3044 | 0.3044 | +0.0000 |" in why
    )  # mean of 0.0095 / (0.01 sqrt 11) = 0.2864 and 0.019 / 0.05895 = 0.3223
    assert "confidence: not measurable (1 GP seed, 1 noise seed)" in why and "resamples" not in why
    assert "| pid / - / M=- | met (0.03) | met (0.03) | met (0.1) |" in why
    assert "| yaw_rmse | pid / - / M=- | 1.0000 |" in why  # pid's yaw RMSE 0.05 rad over the 0.05 rad scale


def test_pareto_front_is_non_dominated(tmp_path):
    from mpcbench.harness.report.context import Ctx
    from mpcbench.harness.report.decision import _pareto_points
    from mpcbench.harness.store.reader import load_store

    pts, front = _pareto_points(Ctx(load_store(rich_store(tmp_path / "store"))))
    assert front and len(pts) > len(front)
    for i, p in enumerate(pts):  # on the front <=> no other point is at least as good on both and better on one
        dominated = any(
            (q["p99"] <= p["p99"] and q["score"] <= p["score"]) and (q["p99"] < p["p99"] or q["score"] < p["score"])
            for q in pts
        )
        assert (i in front) == (not dominated), p
    labels = {p["label"] for p in pts}
    assert not any(lab.startswith("oracle-mpc") for lab in labels)  # the reference never a point
    assert any(lab.startswith("pid") for lab in labels)  # pid: a candidate like any
    assert "online-gp-mpc / rti-osqp / M=10" not in labels  # failures: not a point


def test_timing_section_seam(tmp_path, monkeypatch):
    st = rich_store(tmp_path / "store")
    fake = types.ModuleType("mpcbench.harness.run.timing")
    seen = []
    fake.timing_section = lambda store_dir: (
        seen.append(store_dir) or ["## pytest-benchmark timing", "", "stub line from the timing module"]
    )
    monkeypatch.setitem(sys.modules, "mpcbench.harness.run.timing", fake)
    assert main(["report", str(st)]) == 0
    assert "stub line from the timing module" in (st / "report.md").read_text() and seen == [st]


def test_report_missing_store_exit_2(tmp_path, capsys):
    assert main(["report", str(tmp_path / "none")]) == 2
    assert "runs.csv: expected a store" in capsys.readouterr().err


def test_compare(tmp_path, capsys):
    a = rich_store(tmp_path / "a")
    rows = rich_rows()
    for r in rows:
        if r["solver"] == "sqp-osqp":
            r["cycle_ms_median"] *= 0.5
            r["cycle_ms_p99"] *= 0.25
        if r["controller"] == "pid":
            r["pos_rmse"] += 0.001
    rows = [r for r in rows if not (r["controller"] == "oracle-mpc" and r["solver"] == "ipopt")]
    b = write_store(tmp_path / "b", rows, presets=PRESETS, problems=PROBLEMS)
    assert main(["compare", str(a), str(b)]) == 1  # cells of A missing in B: undecided
    assert "only in A (missing in B)" in capsys.readouterr().out
    # faster and a change within the RMSE tolerance: no regression
    assert main(["compare", str(a), str(b), "--allow-missing-cells", "--timing-metrics", "median,p99"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("lemniscate | offline-gp-mpc | sqp-osqp | M=20 |"))
    assert "0.500 [0.50, 0.50] faster" in line and "0.250 [0.25, 0.25] faster" in line  # 2 identical repeats
    line = next(ln for ln in out.splitlines() if ln.startswith("lemniscate | pid |"))
    assert "+0.0010 same" in line  # tolerance 0.0005 m + 5 % of 0.03 m
    assert "only in A" in out and "oracle-mpc | ipopt" in out


def _conclusion(md: str) -> str:
    return md.split("## What to conclude", 1)[1].split("\n## ", 1)[0]


def test_conclusion_says_when_every_timed_cell_was_busy(tmp_path):
    """The conclusion names busy timing: all cells flagged -> no timing trusted; some -> how many; none -> silent."""
    every = [dict(r, busy=True, busy_reason="load 3.1 > 2.5") for r in rich_rows()]
    st = write_store(tmp_path / "all", every, presets=PRESETS, problems=PROBLEMS, steps=40)
    assert main(["report", str(st)]) == 0
    text = _conclusion((st / "report.md").read_text())
    assert f"**Every timed cell ({len(every)}) was timed on a busy machine**" in text
    some = [dict(r, busy=(i == 0)) for i, r in enumerate(rich_rows())]
    st = write_store(tmp_path / "some", some, presets=PRESETS, problems=PROBLEMS, steps=40)
    assert main(["report", str(st)]) == 0
    assert f"1 of {len(some)} timed cells were timed on a busy machine" in _conclusion((st / "report.md").read_text())
    quiet = [dict(r, busy=False) for r in rich_rows()]
    st = write_store(tmp_path / "quiet", quiet, presets=PRESETS, problems=PROBLEMS, steps=40)
    assert main(["report", str(st)]) == 0
    assert "busy machine" not in _conclusion((st / "report.md").read_text())
