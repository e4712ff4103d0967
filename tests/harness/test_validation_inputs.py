"""What a user hands the harness is refused at load, in one line (exit 2), the same in ``bench --dry-run``
and ``bench``; what `select` writes runs; the deployed controller's Python API checks its arguments.
See docs/validation.md."""

from __future__ import annotations

import json
import math
import shutil
import tomllib
from concurrent.futures import Future
from pathlib import Path

import numpy as np
import pytest

from mpcbench.cli.main import main
from mpcbench.errors import ProblemError, UserError
from mpcbench.harness.plan import expand
from mpcbench.harness.plan import suites
from tests.storegen import ROOT, row, write_store

PID_SUITE = 'id = "{id}"\nproblems = ["{problem}"]\ncontrollers = ["pid"]\ntiming = false\n'


def _bench(capsys, *args):
    code = main(["bench", *args])
    cap = capsys.readouterr()
    return code, cap.out, cap.err.strip().splitlines()


def _suite(tmp_path, body: str, sid: str = "s") -> Path:
    f = tmp_path / f"{sid}.toml"
    f.write_text(f'id = "{sid}"\n' + body, encoding="utf-8")
    return f


def _one_line_exit_2(code, err, *fragments):
    assert code == 2, (code, err)
    assert len(err) == 1 and err[0].startswith("mpcbench: error: "), err
    for f in fragments:
        assert f in err[0], (f, err[0])


# ---- issue 18 point 3: an axis value that removes every cell of a controller -------------------------
@pytest.mark.parametrize("flag", ["--dry-run", None])
def test_support_size_that_removes_every_gp_cell_is_exit_2(tmp_path, capsys, flag):
    out = tmp_path / "store"
    code, _, err = _bench(
        capsys, "--suite", "quick", "--support-sizes", "501", "--out", str(out), *([flag] if flag else [])
    )
    _one_line_exit_2(code, err, "--support-sizes", "offline-gp-mpc", "gp.n_samples")
    assert "quick.toml" not in err[0]  # the flag is named, not the suite file
    assert not out.exists()


def test_support_size_that_removes_online_only_is_exit_2(tmp_path, capsys):
    code, _, err = _bench(
        capsys, "--suite", "quick", "--support-sizes", "5", "--controllers", "online-gp-mpc", "--dry-run"
    )
    _one_line_exit_2(code, err, "--support-sizes", "online-gp-mpc", "online window")


# ---- issue 18 point 4: unavailable presets ---------------------------------------------------------------
def _acados_unavailable() -> bool:
    from mpcbench.backends import availability
    from mpcbench.backends.presets import get_preset

    return not availability(get_preset("acados-rti"))[0]


@pytest.mark.skipif(not _acados_unavailable(), reason="acados is installed here")
@pytest.mark.parametrize("flag", ["--dry-run", None])
def test_named_unavailable_preset_is_exit_2_with_the_install_hint(tmp_path, capsys, flag):
    out = tmp_path / "store"
    code, _, err = _bench(
        capsys, "--suite", "quick", "--solvers", "acados-rti,ipopt", "--out", str(out), *([flag] if flag else [])
    )
    _one_line_exit_2(code, err, "--solvers", "acados-rti", "peers install acados")
    assert not out.exists()


class _NoSpawn:
    """An executor that must not be asked to run anything (fails the test if it is)."""

    isolates_timing = False
    max_in_flight = 1

    def __init__(self):
        self.submitted: list = []

    def submit(self, fn, spec):
        self.submitted.append(spec)
        f = Future()
        from mpcbench.harness.run import cells

        f.set_result(cells.failed(spec, "error", "not expected to run"))
        return f


@pytest.mark.skipif(not _acados_unavailable(), reason="acados is installed here")
def test_listed_unavailable_preset_is_recorded_without_a_process(tmp_path, capsys):
    from mpcbench.harness.run.runner import dry_run, run_bench
    from mpcbench.harness.store.reader import load_store

    f = _suite(
        tmp_path, 'problems = ["lemniscate"]\ncontrollers = ["nominal-mpc"]\nsolvers = ["acados-rti"]\ntiming = false\n'
    )
    s = suites.load_suite(str(f))
    lines: list = []
    dry_run(s, tmp_path / "none", echo=lambda *a, **k: lines.append(a[0]))
    assert any("acados-rti is unavailable here" in ln and "without running" in ln for ln in lines), lines
    assert any("(unavailable: recorded without running)" in ln for ln in lines)
    ex = _NoSpawn()
    res = run_bench(s, tmp_path / "st", ex, progress="lines", echo=lambda *a, **k: None)
    assert ex.submitted == [] and res["counts"] == {"unavailable": 1}
    rows = load_store(tmp_path / "st").runs
    assert [r["run_status"] for r in rows] == ["unavailable"] and "peers install acados" in rows[0]["error"]


# ---- issue 18 point 9, issue 19 point 15: refused at load, the flag named ----------------------------------
@pytest.mark.parametrize(
    "args,fragment",
    [
        (["--controllers", "pidd"], "--controllers"),
        (["--problems", "nope"], "--problems"),
        (["--solvers", "sqp-qpsolvers-bogus"], "--solvers"),
        (["--repeats", "10000000"], "at most 20000 cells"),
    ],
    ids=["controllers", "problems", "solvers", "repeats-1e7"],
)
def test_cli_axis_errors_name_the_flag(capsys, args, fragment):
    code, _, err = _bench(capsys, "--suite", "quick", *args, "--dry-run")
    _one_line_exit_2(code, err, fragment)
    if fragment.startswith("--"):
        assert err[0].startswith(f"mpcbench: error: {fragment}:"), err


@pytest.mark.parametrize(
    "body,fragments",
    [
        ('problems = ["lemniscate"]\ncontrollers = ["pid"]\nsolvers = ["nope.toml"]\n', ["nope.toml"]),
        ('problems = ["lemniscate"]\ncontrollers = ["pid"]\nsolvers = ["/etc/passwd.toml"]\n', ["/etc/passwd.toml"]),
        (
            'problems = ["lemniscate"]\ncontrollers = ["nominal-mpc"]\nsolvers = ["sqp-qpsolvers-bogus"]\n',
            ["solvers", "qpsolvers finds here"],
        ),
        (
            'problems = ["lemniscate"]\ncontrollers = ["pid"]\nexclude = [{ problem = "lemniscate" }]\n',
            ["exclude", "pid"],
        ),
        ('problems = ["lemniscate"]\ncontrollers = ["pid"]\n[machine]\ncores = 1000\n', ["machine.cores", "1000"]),
        ('problems = ["lemniscate"]\ncontrollers = ["pid"]\nrepeats = 10000000\n', ["at most 20000 cells"]),
        (
            'problems = ["lemniscate"]\ncontrollers = ["pid"]\ngp_seeds = ['
            + ", ".join(map(str, range(1000)))
            + "]\nnoise_seeds = ["
            + ", ".join(map(str, range(10000)))
            + "]\n",
            ["at most 20000 cells"],
        ),
        (
            'problems = ["lemniscate"]\ncontrollers = ["pid"]\n[overrides]\nduration = [1.0, 1]\n',
            ["overrides.duration", "distinct values"],
        ),
        (
            'problems = ["lemniscate"]\ncontrollers = ["pid"]\n[overrides]\nR = [1e-6]\n"weights.R" = [1e-3]\n',
            ["overrides.weights.R", "one axis per problem field"],
        ),
        (
            'problems = ["lemniscate"]\ncontrollers = ["pid"]\n[select]\ndeadline_ms = 1' + "0" * 400 + "\n",
            ["select.deadline_ms", "2^63"],
        ),
        ('problems = ["lemniscate"]\ncontrollers = ["pid"]\nx = ' + "[" * 5000 + "]" * 5000 + "\n", ["nested"]),
        (
            'problems = ["lemniscate"]\ncontrollers = ["pid"]\nx = ' + "{a = " * 5000 + "1" + "}" * 5000 + "\n",
            ["nested"],
        ),
        ('problems = ["lemniscate"]\ncontrollers = ["pid"]\n' + ".".join(["a"] * 3000) + " = 1\n", ["nested"]),
    ],
    ids=[
        "pid-missing-solver",
        "passwd",
        "bogus-generated",
        "exclude-all",
        "cores-1000",
        "repeats-1e7",
        "seeds-1e7",
        "repeat-values",
        "two-axes-one-field",
        "huge-int",
        "deep-array",
        "deep-table",
        "deep-dotted",
    ],
)
@pytest.mark.parametrize("dry", [True, False])
def test_suite_refused_at_load_the_same_in_dry_run_and_bench(tmp_path, capsys, body, fragments, dry):
    f = _suite(tmp_path, body)
    out = tmp_path / "store"
    code, _, err = _bench(capsys, "--suite", str(f), "--out", str(out), *(["--dry-run"] if dry else []))
    _one_line_exit_2(code, err, *fragments)
    assert not out.exists()


# ---- issue 19 point 5: two files with one id ---------------------------------------------------------------
def test_duplicate_problem_ids_are_refused(tmp_path):
    alt = tmp_path / "alt"
    alt.mkdir()
    shutil.copy(ROOT / "problems" / "lemniscate.toml", alt / "lemniscate.toml")
    f = _suite(tmp_path, f'problems = ["lemniscate", "{alt / "lemniscate.toml"}"]\ncontrollers = ["pid"]\n')
    with pytest.raises(ProblemError) as ei:
        suites.load_suite(str(f))
    assert ei.value.key == "problems" and "distinct ids" in ei.value.expected


# ---- issue 19 point 6: what a row means is in its hash ---------------------------------------------------
def test_measurement_settings_change_the_config_hash(tmp_path):
    base = 'problems = ["lemniscate"]\ncontrollers = ["pid", "nominal-mpc"]\n'

    def hashes(extra):
        f = _suite(tmp_path, base + extra)
        return [c.config_hash for c in expand.expand(suites.load_suite(str(f)))[0]]

    h_timed = hashes("timing = true\n[machine]\ncores = 1\n")
    h_untimed = hashes("timing = false\n[machine]\ncores = 1\n")
    h_two = hashes("timing = true\n[machine]\ncores = 2\n")
    h_private = hashes('timing = true\ncompile_cache = "private"\n[machine]\ncores = 1\n')
    assert len({tuple(h) for h in (h_timed, h_untimed, h_two, h_private)}) == 4
    assert all(len(set(col)) == 4 for col in zip(h_timed, h_untimed, h_two, h_private))
    cells = expand.expand(suites.load_suite(str(_suite(tmp_path, base + "timing = true\n"))))[0]
    before = [c.config_hash for c in cells]
    cells = expand.with_isolation(cells, True)
    assert all(a != c.config_hash for a, c in zip(before, cells))


def test_default_measurement_keeps_the_hash_of_older_rows():
    """Defaults (timed, 1 core, shared cache, one at a time) add nothing: stores measured so keep resuming."""
    spec = {
        "controller": "pid",
        "support_size": None,
        "gp_seed": 0,
        "noise_seed": 0,
        "overrides": {},
        "timed": True,
        "cores": 1,
        "compile_cache": "shared",
        "setup_warm": False,
    }
    old = __import__("mpcbench.harness.store.schema", fromlist=["x"]).short_hash(
        {
            "problem": {},
            "preset": None,
            "controller": "pid",
            "support_size": None,
            "gp_seed": 0,
            "noise_seed": 0,
            "overrides": {},
            "versions": {},
        }
    )
    assert expand.config_hash({}, None, spec, {}) == old
    assert expand.config_hash({}, None, dict(spec, cores=2), {}) != old


# ---- issue 18 point 10: why timed cells run one at a time ---------------------------------------------------
def test_runner_says_why_timed_cells_run_one_at_a_time(tmp_path):
    from mpcbench.harness.run.runner import run_bench

    f = _suite(tmp_path, 'problems = ["lemniscate"]\ncontrollers = ["pid"]\ntiming = true\n')
    s = suites.load_suite(str(f))

    class Pool(_NoSpawn):
        max_in_flight = 4

    lines: list = []
    run_bench(s, tmp_path / "st", Pool(), progress="lines", echo=lambda *a, **k: lines.append(a[0]))
    note = [ln for ln in lines if "one at a time" in ln]
    assert note and "4 slots" in note[0] and "disjoint CPUs" in note[0], lines


# ---- issue 18 point 6: default store, foreign stores --------------------------------------------------------
def test_bench_defaults_to_out_suite_and_refuses_a_foreign_store(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    short = tmp_path / "lemniscate-short.toml"
    text = (ROOT / "problems" / "lemniscate.toml").read_text(encoding="utf-8")
    lines = [ln for ln in text.splitlines() if not ln.startswith(("id =", "duration ="))]
    short.write_text('id = "lemniscate-short"\nduration = 0.5\n' + "\n".join(lines) + "\n", encoding="utf-8")
    f = _suite(tmp_path, PID_SUITE.format(id="tiny", problem=short).split("\n", 1)[1], sid="tiny")
    code, out, _ = _bench(capsys, "--suite", str(f))
    assert code == 0 and (tmp_path / "out" / "tiny" / "runs.csv").is_file(), out
    assert not (tmp_path / "reports").exists()
    # report / select / compare default to the one store under out/
    code = main(["report"])
    capsys.readouterr()
    assert code == 0 and (tmp_path / "out" / "tiny" / "report.md").is_file()
    # another machine's store: a stated choice
    mj = tmp_path / "out" / "tiny" / "machine.json"
    m = json.loads(mj.read_text())
    m["host"], m["cpu"] = "elsewhere", "Another CPU"
    mj.write_text(json.dumps(m))
    code, _, err = _bench(capsys, "--suite", str(f), "--rerun")
    _one_line_exit_2(code, err, "--append-foreign", "elsewhere")
    code, _, _ = _bench(capsys, "--suite", str(f), "--rerun", "--append-foreign")
    assert code == 0


def test_default_store_is_refused_when_ambiguous_or_absent(tmp_path, monkeypatch):
    from mpcbench.cli.commands import default_store

    monkeypatch.chdir(tmp_path)
    with pytest.raises(UserError, match="no store under"):
        default_store(None)
    for n in ("a", "b"):
        (tmp_path / "out" / n).mkdir(parents=True)
        (tmp_path / "out" / n / "runs.csv").write_text("x\n")
    with pytest.raises(UserError, match="name one"):
        default_store(None)
    assert default_store("given") == "given"


# ---- issue 18 point 7: select keeps the last good deployment ------------------------------------------------
def _good_store(path):
    rows = [
        row(controller="offline-gp-mpc", solver="ipopt", M=20, cycle_ms_p99=4.0),
        row(controller="nominal-mpc", solver="ipopt", M=None, cycle_ms_p99=3.0, pos_rmse=0.02),
    ]
    return write_store(path, rows, presets=("ipopt",))


def test_select_with_nothing_feasible_keeps_the_last_deployment(tmp_path, capsys):
    st = _good_store(tmp_path / "st")
    assert main(["select", str(st)]) == 0
    dep = st / "deployment.toml"
    good = dep.read_text()
    code = main(["select", str(st), "--deadline-ms", "0.001"])
    out = capsys.readouterr().out
    assert code == 1 and dep.read_text() == good
    failed = st / "selection-failed.txt"
    assert failed.is_file() and "deadline" in failed.read_text() and "kept the last good" in out
    assert main(["select", str(st)]) == 0 and not failed.exists()  # a good selection clears it
    assert main(["select", str(st), "--deadline-ms", "0.001", "--replace"]) == 1 and not dep.exists()


def test_select_names_the_core_filter(tmp_path, capsys):
    st = _good_store(tmp_path / "st")
    code = main(["select", str(st), "--cores", "1"])
    out = capsys.readouterr().out
    assert code == 1 and "--cores 1 excluded every row" in out and "cores = 2" in out, out


# ---- issue 18 point 8: identical copies are not replacements -----------------------------------------------
def test_identical_shadowing_files_are_not_announced(tmp_path, capsys, monkeypatch):
    from mpcbench.spec import catalog

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(catalog, "_ANNOUNCED", set())
    (tmp_path / "problems").mkdir()
    shutil.copy(ROOT / "problems" / "lemniscate.toml", tmp_path / "problems" / "lemniscate.toml")
    shutil.copy(ROOT / "problems" / "circle-1.toml", tmp_path / "problems" / "circle-1.toml")
    with open(tmp_path / "problems" / "circle-1.toml", "a") as fh:
        fh.write("# changed\n")
    found = catalog.index("problems")
    err = capsys.readouterr().err
    assert "lemniscate" not in err and err.count("replaces the shipped") == 1 and "circle-1" in err, err
    assert found["lemniscate"] and catalog.entries("problems")["lemniscate"].shadows == ()


# ---- issue 19 points 7, 9, 11: deployment files -------------------------------------------------------------
OVERRIDE_KINDS = [  # (override as a suite writes it, problem attribute, expected value)
    ("R", 1e-4, "R", (1e-4,) * 6),
    ("weights.R", 1e-4, "R", (1e-4,) * 6),
    ("Q", [2.0, 2.0, 2.0, 2.0, 0.1, 0.1, 0.1, 0.1], "Q", (2.0, 2.0, 2.0, 2.0, 0.1, 0.1, 0.1, 0.1)),
    ("thrust", 30.0, "thrust_limit", 30.0),
    ("limits.thrust", 30.0, "thrust_limit", 30.0),
    ("noise_std", [0.0] * 8, "noise_std", (0.0,) * 8),
    ("plant_substeps", 4, "plant_substeps", 4),
    ("duration", 5.0, "duration", 5.0),
    ("dt", 0.1, "dt", 0.1),
    ("horizon", 8, "horizon", 8),
    ("n_samples", 80, "gp.n_samples", 80),
    ("gp.n_samples", 80, "gp.n_samples", 80),
    ("restarts", 2, "gp.restarts", 2),
    ("online_window", 4, "gp.online_window", 4),
]


@pytest.mark.parametrize("key,value,attr,want", OVERRIDE_KINDS, ids=[k[0] for k in OVERRIDE_KINDS])
def test_what_select_writes_runs(tmp_path, key, value, attr, want):
    """Every override kind a suite accepts, through select -> deployment.toml -> the deployed problem."""
    from mpcbench.harness.select.deploy import deployed_problem, load_deployment
    from mpcbench.harness.select.deployment_file import select_deployment, split_overrides
    from mpcbench.spec.catalog import get_problem

    pb = get_problem("lemniscate")
    # the suite accepts the override (same validation as bench)
    f = _suite(
        tmp_path,
        f'problems = ["lemniscate"]\ncontrollers = ["nominal-mpc"]\n[overrides]\n"{key}" = [{json.dumps(value)}]\n',
    )
    s = suites.load_suite(str(f))
    ov = json.dumps({key: value}, separators=(",", ":"), sort_keys=True)
    assert s.overrides == {key: [value]}
    st = write_store(
        tmp_path / "st", [row(controller="nominal-mpc", solver="ipopt", M=None, overrides=ov)], presets=("ipopt",)
    )
    _, out = select_deployment(st)
    dep = load_deployment(out["deployment"])
    got = deployed_problem(dep, pb)
    obj, own = got, pb
    for part in attr.split("."):
        obj, own = getattr(obj, part), getattr(own, part)
    _, scenario = split_overrides({key: value})
    if scenario:  # a scenario override (issue 28: `duration`, `sensor.*`, `sim.*`, ...) is evidence, not configuration
        assert obj == pytest.approx(own)
        assert json.loads(dep.evidence["scenario_overrides"]) == {key: value}
    else:
        assert obj == pytest.approx(want)


def _deployment(tmp_path, **edit) -> Path:
    """A valid deployment.toml (nominal-mpc / rti-proxqp) with ``edit`` applied (dotted keys)."""
    import tomlkit

    preset = tomllib.loads((ROOT / "solvers" / "rti-proxqp.toml").read_text())
    doc = {
        "schema_version": 1,
        "controller": "offline-gp-mpc",
        "solver": "rti-proxqp",
        "support_size": 10,
        "overrides": {},
        "preset": preset,
        "gp": {"seed": 0},
        "problems": [{"id": "lemniscate"}],
        "evidence": {},
    }
    for k, v in edit.items():
        cur = doc
        parts = k.split("__")
        for p in parts[:-1]:
            cur = cur.setdefault(p, {})
        cur[parts[-1]] = v
    f = tmp_path / "deployment.toml"
    f.write_text(tomlkit.dumps(doc), encoding="utf-8")
    return f


@pytest.mark.parametrize(
    "edit,key",
    [
        ({"schema_version": 99}, "schema_version"),
        ({"schema_version": "one"}, "schema_version"),
        ({"overrides__duration": -1.0}, "overrides.duration"),
        ({"overrides__duration": math.nan}, "overrides.duration"),
        ({"overrides__duration": 1e12}, "overrides.duration"),
        ({"overrides__dt": 0.0}, "overrides.dt"),
        ({"overrides__horizon": 0}, "overrides.horizon"),
        ({"overrides__R": "x"}, "overrides.R"),
        ({"overrides__R": math.nan}, "overrides.R"),
        ({"overrides__nonsense": 1.0}, "overrides.nonsense"),
        ({"gp__n_samples": "many"}, "gp.n_samples"),
        ({"gp__n_samples": 100_000_000}, "gp.n_samples"),
        ({"preset__native__eps_abs": "x"}, "preset.native.eps_abs"),
        ({"preset__native__no_such_setting": 1}, "preset.native.no_such_setting"),
        ({"preset__options__no_such_option": 1}, "preset.options.no_such_option"),
        ({"support_size": 10_000}, "support_size"),
    ],
)
def test_deployment_values_are_validated_before_anything_is_built(tmp_path, monkeypatch, edit, key):
    import mpcbench
    from mpcbench.control import controllers

    f = _deployment(tmp_path, **edit)

    def never(*a, **k):
        raise AssertionError("a controller was built from an invalid deployment")

    monkeypatch.setattr(controllers, "make_controller", never)
    with pytest.raises(UserError) as ei:
        mpcbench.load_controller(f, "lemniscate")
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith(f"{f}: {key}"), msg


def test_a_valid_deployment_file_passes_the_checks(tmp_path):
    from mpcbench.harness.select.deploy import deployed_problem, load_deployment
    from mpcbench.spec.catalog import get_problem

    dep = load_deployment(_deployment(tmp_path, overrides__R=1e-4))
    assert deployed_problem(dep, get_problem("lemniscate")).R == (1e-4,) * 6


def test_deep_deployment_toml_is_one_line(tmp_path, capsys):
    f = tmp_path / "deployment.toml"
    f.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    code = main(["run", "lemniscate", "--config", str(f), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    _one_line_exit_2(code, err, str(f), "nested")


# ---- issue 18 point 5: the Python API checks its arguments ------------------------------------------------
@pytest.fixture(scope="module")
def api_ctl(tmp_path_factory):
    import mpcbench

    d = tmp_path_factory.mktemp("api")
    preset = tomllib.loads((ROOT / "solvers" / "rti-proxqp.toml").read_text())
    import tomlkit

    f = d / "deployment.toml"
    f.write_text(
        tomlkit.dumps(
            {
                "schema_version": 1,
                "controller": "nominal-mpc",
                "solver": "rti-proxqp",
                "overrides": {},
                "preset": preset,
            }
        )
    )
    return mpcbench.load_controller(f, "lemniscate")


@pytest.mark.parametrize(
    "t,x,fragment",
    [
        (0.0, np.zeros(6), "x: expected a finite state vector of shape (8,)"),
        (0.0, np.zeros((8, 1)), "shape (8, 1)"),
        (0.0, [0, 0, 0, 0, 0, 0, 0, math.nan], "non-finite entries at index [7]"),
        (0.0, "state", "x: expected"),
        (math.inf, np.zeros(8), "t: expected a finite time"),
        ("now", np.zeros(8), "t: expected a time in seconds"),
    ],
)
def test_step_checks_shapes_finiteness(api_ctl, t, x, fragment):
    from mpcbench.harness.select.deploy import DeploymentInputError

    api_ctl.reset()
    with pytest.raises(DeploymentInputError) as ei:
        api_ctl.step(t, x)
    assert fragment in str(ei.value) and isinstance(ei.value, (UserError, ValueError))


def test_step_checks_time_order_and_observe_shape(api_ctl):
    from mpcbench.harness.select.deploy import DeploymentInputError

    api_ctl.reset()
    x0 = np.asarray(api_ctl.problem.initial_state, float)
    u = api_ctl.step(0.0, x0)
    assert u.shape == (api_ctl.problem.vehicle.nu,)
    with pytest.raises(DeploymentInputError, match="x_next: expected a finite state vector of shape"):
        api_ctl.observe(np.zeros(3))
    with pytest.raises(DeploymentInputError, match="after the previous step's t = 0 s"):
        api_ctl.step(0.0, x0)
    api_ctl.step(api_ctl.dt, x0)
    api_ctl.reset()
    api_ctl.step(0.0, x0)  # reset starts the clock again
