"""Suite files: shipped suites load; every malformed class is one line, exit 2, nothing written."""

import subprocess
import sys
from functools import lru_cache

import pytest

from mpcbench.errors import UserError
from mpcbench.harness.plan import expand
from mpcbench.harness.plan import suites

GOOD = """id = "{id}"
problems = ["lemniscate"]
controllers = ["pid", "offline-gp-mpc", "online-gp-mpc"]
solvers = ["ipopt"]
support_sizes = [5, 10]
timing = false
[overrides]
duration = [0.5]
"""


def _bench(args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "mpcbench", "bench", *args], capture_output=True, text=True, cwd=cwd, timeout=300
    )


class _Result:
    def __init__(self, code, out, err):
        self.returncode, self.stdout, self.stderr = code, out, err


def _bench_in_process(capsys, args):
    """`mpcbench bench ARGS` through the CLI's own main (exit code and streams as a user sees them)."""
    from mpcbench.cli.main import main

    code = main(["bench", *args])
    cap = capsys.readouterr()
    return _Result(code, cap.out, cap.err)


@lru_cache(maxsize=None)
def _shipped(name):
    """A shipped suite and its expansion, once per process (the paper suite's takes seconds; tests only read)."""
    s = suites.load_suite(name)
    return s, *expand.expand(s)


@pytest.mark.parametrize("name", ["quick", "paper", "paper-tables", "speed"])
def test_shipped_suites_load_and_expand(name):
    s, cs, notes, checks = _shipped(name)
    assert cs and len({tuple(c.key) for c in cs}) == len(cs)  # keys unique
    assert all(c.config_hash for c in cs)


def test_quick_covers_every_controller_with_seeds_that_vary():
    """The main job (issue 28): RTI for every controller, cross-checked against IPOPT, >= 3 GP seeds for every
    GP configuration, >= 5 noise seeds under sensor-noise, >= 3 timed repeats (IPOPT as a candidate, SQP, CVXPY
    and M = 10, 40 are in `paper`: the main command must fit 10 minutes)."""
    s, cs, _, checks = _shipped("quick")
    from mpcbench.harness.plan.estimates import _spec_family

    fams = {_spec_family(c) for c in cs}
    assert "rti" in fams
    assert checks and all(x.reference == "ipopt" for x in checks)
    assert {(x.problem, x.condition, x.controller) for x in checks} == {
        (c.problem, c.condition, c.controller) for c in cs if c.controller != "pid"
    }
    assert set(s.controllers) == {"pid", "nominal-mpc", "offline-gp-mpc", "online-gp-mpc"}
    acc = [c for c in cs if c.role in ("accuracy", "both")]
    cfgs: dict = {}
    for c in acc:
        cfgs.setdefault((c.problem, c.condition, c.controller, c.preset, c.support_size), set()).add(
            (c.gp_seed, c.noise_seed)
        )
    for (p, cond, ctl, _, _), pairs in cfgs.items():
        if ctl in ("offline-gp-mpc", "online-gp-mpc"):
            assert len({g for g, _ in pairs}) >= 3, (p, cond, ctl)
        if cond == "sensor-noise":
            assert len({n for _, n in pairs}) >= 5, (p, cond, ctl)
    timed: dict = {}
    for c in cs:
        if c.timed:
            timed.setdefault((c.problem, c.condition, c.controller, c.preset, c.support_size), set()).add(c.repeat)
    assert set(timed) == set(cfgs) and min(len(v) for v in timed.values()) >= 3
    dist = {c.problem: s.problem_data[c.problem].get("disturbance", {}).get("kind", "none") for c in cs}
    assert "none" in dist.values() and any(v != "none" for v in dist.values())


def test_paper_suite_axes():
    s, cs, notes, _ = _shipped("paper")
    assert len(s.problems) == 7 and len(s.controllers) == 5 and s.repeats == 3
    from mpcbench.spec.catalog import index

    assert set(s.solvers) == set(index("solvers"))
    assert {c.support_size for c in cs if c.controller == "offline-gp-mpc"} == {10, 20, 40, 80}


def test_expansion_counts_and_interleaving(tmp_path):
    f = tmp_path / "t1.toml"
    f.write_text(GOOD.format(id="t1").replace("timing = false", "timing = false\nrepeats = 2"))
    s = suites.load_suite(str(f))
    cs, notes, _ = expand.expand(s)
    # pid once, offline for M = 5 and 10, online only for M = 10 (window 5): 4 configurations x 2 repeats
    assert len(cs) == 8
    assert [c.repeat for c in cs] == [0] * 4 + [1] * 4
    assert [c.key[2:5] for c in cs[:4]] == [c.key[2:5] for c in cs[4:]]
    assert any("online-gp-mpc M = 5" in n and "window" in n for n in notes)
    pid = [c for c in cs if c.controller == "pid"]
    assert all(c.preset == "" and c.support_size is None for c in pid)
    # the hash covers the overrides: another duration, another hash; the repeat does not change it
    f2 = tmp_path / "t2.toml"
    f2.write_text(GOOD.format(id="t2").replace("[0.5]", "[0.5, 1.0]"))
    cs2, _, _ = expand.expand(suites.load_suite(str(f2)))
    h = {(c.controller, c.support_size, c.overrides_json): c.config_hash for c in cs2}
    assert h[("pid", None, '{"duration":0.5}')] != h[("pid", None, '{"duration":1.0}')]
    assert cs[0].config_hash == cs[4].config_hash


def test_exclude_and_axes_from_the_command_line(tmp_path):
    f = tmp_path / "t3.toml"
    f.write_text(
        GOOD.format(id="t3").replace("[overrides]", 'exclude = [{ controller = "online-gp-mpc" }]\n[overrides]')
    )
    cs, _, _ = expand.expand(suites.load_suite(str(f)))
    assert "online-gp-mpc" not in {c.controller for c in cs}
    cs, _, _ = expand.expand(suites.load_suite(str(f), axes={"support_sizes": [7], "controllers": ["offline-gp-mpc"]}))
    assert [(c.controller, c.support_size) for c in cs] == [("offline-gp-mpc", 7)]
    with pytest.raises(UserError, match="--controllers"):
        suites.load_suite(str(f), axes={"controllers": ["nominal"]})


def test_exclude_matches_override_values_and_lists(tmp_path):
    """A horizon sweep at one M only: exclude entries name an [overrides] axis, values may be lists (any of)."""
    f = tmp_path / "t4.toml"
    f.write_text(
        'id = "t4"\nproblems = ["lemniscate"]\ncontrollers = ["offline-gp-mpc"]\nsolvers = ["ipopt", "rti-daqp"]\n'
        "support_sizes = [10, 20]\ntiming = false\n"
        'exclude = [{ horizon = [10, 20], support_size = 10 }, { horizon = 20, solver = "ipopt" }]\n'
        "[overrides]\nhorizon = [5, 10, 20]\nduration = [0.5]\n"
    )
    cs, _, _ = expand.expand(suites.load_suite(str(f)))
    got = sorted((c.overrides["horizon"], c.support_size, c.preset) for c in cs)
    assert got == [
        (5, 10, "ipopt"),
        (5, 10, "rti-daqp"),
        (5, 20, "ipopt"),
        (5, 20, "rti-daqp"),
        (10, 20, "ipopt"),
        (10, 20, "rti-daqp"),
        (20, 20, "rti-daqp"),
    ]


BAD = [
    ("unknown key", 'problem = ["lemniscate"]\n', "problem: expected no such key (did you mean 'problems'?)"),
    ("wrong type", 'problems = ["lemniscate"]\nrepeats = "3"\n', "repeats: expected an integer >= 1, got '3'"),
    ("empty axis", "problems = []\n", "problems: expected a non-empty list"),
    ("unknown problem", 'problems = ["lemniscat"]\n', "did you mean 'lemniscate'"),
    ("unknown controller", 'problems = ["lemniscate"]\ncontrollers = ["gp-mpc"]\n', "controllers: expected controller"),
    (
        "unknown preset",
        'problems = ["lemniscate"]\ncontrollers = ["nominal-mpc"]\nsolvers = ["ipopt2"]\n',
        "solvers: expected solver preset names",
    ),
    ("bad M", 'problems = ["lemniscate"]\nsupport_sizes = [0]\n', "support_sizes: expected integers >= 1, got 0"),
    ("repeated value", 'problems = ["lemniscate", "lemniscate"]\n', "without repeats"),
    ("bad override value", 'problems = ["lemniscate"]\n[overrides]\nhorizon = [0]\n', "overrides.horizon: expected"),
    ("unknown override", 'problems = ["lemniscate"]\n[overrides]\nhorizn = [5]\n', "did you mean 'horizon'"),
    (
        "override not a list",
        'problems = ["lemniscate"]\n[overrides]\nhorizon = 5\n',
        "overrides.horizon: expected a non-empty list",
    ),
    ("bad cores", 'problems = ["lemniscate"]\n[machine]\ncores = 0\n', "machine.cores: expected an integer >= 1"),
    ("unknown machine key", 'problems = ["lemniscate"]\n[machine]\ncpus = 1\n', "machine.cpus: expected no such key"),
    (
        "bad deadline",
        'problems = ["lemniscate"]\n[select]\ndeadline_ms = -1\n',
        "select.deadline_ms: expected a number > 0",
    ),
    ("bad exclude", 'problems = ["lemniscate"]\nexclude = [{ problme = "lemniscate" }]\n', "exclude[0].problme"),
    (
        "exclude unknown problem",
        'problems = ["lemniscate"]\nexclude = [{ problem = "lemniscat" }]\n',
        "exclude[0].problem: expected a problem name",
    ),
    (
        "exclude override value not on the axis",
        'problems = ["lemniscate"]\nexclude = [{ horizon = 7 }]\n[overrides]\nhorizon = [5, 10]\n',
        "exclude[0].horizon: expected a value of overrides.horizon",
    ),
    (
        "exclude key neither axis nor override",
        'problems = ["lemniscate"]\nexclude = [{ horizon = 5 }]\n',
        "exclude[0].horizon: expected no such key",
    ),
    (
        "exclude empty list",
        'problems = ["lemniscate"]\nexclude = [{ solver = [] }]\n',
        "exclude[0].solver: expected a value or a non-empty list",
    ),
    (
        "exclude list with a bad name",
        'problems = ["lemniscate"]\nexclude = [{ solver = ["ipopt", "ipot"] }]\n',
        "exclude[0].solver: expected a solver preset name",
    ),
    ("bad bool", 'problems = ["lemniscate"]\ntiming = "yes"\n', "timing: expected true or false"),
    ("syntax", 'problems = ["lemniscate"\n', "(syntax): expected valid TOML"),
]


@pytest.mark.parametrize("label,body,fragment", BAD, ids=[b[0] for b in BAD])
def test_malformed_suite_is_one_line_exit_2_nothing_written(tmp_path, capsys, label, body, fragment):
    f = tmp_path / "bad.toml"
    f.write_text('id = "bad"\n' + body)
    out = tmp_path / "store"
    r = _bench_in_process(capsys, ["--suite", str(f), "--out", str(out)])
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert str(f) in lines[0] and fragment in lines[0], lines[0]
    assert not out.exists()


def test_non_utf8_suite_and_id_mismatch_and_bad_flags(tmp_path, capsys):
    f = tmp_path / "enc.toml"
    f.write_bytes(b'id = "enc"\nproblems = ["lemniscate"]\ndescription = "\xff"\n')
    r = _bench(["--suite", str(f), "--out", str(tmp_path / "s")])
    assert r.returncode == 2 and "expected a UTF-8 text file" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    f = tmp_path / "named.toml"
    f.write_text('id = "other"\nproblems = ["lemniscate"]\n')
    r = _bench_in_process(capsys, ["--suite", str(f), "--out", str(tmp_path / "s")])
    assert r.returncode == 2 and "id: expected the file's stem 'named'" in r.stderr
    good = tmp_path / "ok.toml"
    good.write_text(GOOD.format(id="ok"))
    for flags, frag in (
        (["--support-sizes", "ten"], "--support-sizes: expected comma-separated integers"),
        (["--repeats", "0"], "--repeats: expected an integer >= 1"),
        (["--problems", "nowhere"], "--problems: expected problem names"),
        (["--suite", "nosuch"], "--suite: expected a suite name"),
    ):
        args = ["--suite", str(good), "--out", str(tmp_path / "s")] + flags
        r = _bench_in_process(capsys, args)
        assert r.returncode == 2 and frag in r.stderr and len(r.stderr.strip().splitlines()) == 1, (flags, r.stderr)
    assert not (tmp_path / "s").exists()


def test_suites_dir_and_dry_run_write_nothing(tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "mysuite.toml").write_text(GOOD.format(id="mysuite"))
    out = tmp_path / "store"
    r = _bench(["--suite", "mysuite", "--suites-dir", str(d), "--out", str(out), "--dry-run"])
    assert r.returncode == 0, r.stderr
    assert "[4/4]" in r.stdout and "[5/" not in r.stdout  # pid, offline M = 5 and 10, online M = 10
    assert "online-gp-mpc M = 5 left out" in r.stdout and "estimated" in r.stdout
    assert not out.exists()


def test_shipped_suites_found_outside_checkout(tmp_path):
    code = "from mpcbench.harness.plan.suites import index; print(sorted(index()))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0 and all(n in r.stdout for n in ("quick", "paper", "paper-tables")), r.stderr


def test_more_cores_than_available_is_refused_before_anything_is_written(tmp_path, capsys):
    import os

    f = tmp_path / "big.toml"
    n = len(os.sched_getaffinity(0))
    f.write_text(f'id = "big"\nproblems = ["lemniscate"]\ncontrollers = ["pid"]\n[machine]\ncores = {n + 1}\n')
    r = _bench_in_process(capsys, ["--suite", str(f), "--out", str(tmp_path / "s")])
    assert r.returncode == 2 and f"machine.cores: expected at most the {n} CPU(s)" in r.stderr
    assert not (tmp_path / "s").exists()
