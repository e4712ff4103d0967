"""Shared fixtures. Thread counts are pinned before numpy loads, as in the CLI.

The suite runs the interpreted CasADi path (``MPCBENCH_COMPILE=never``, inherited by every
child process), so it stays within its budget with an empty compile cache; the compiled path
is tested in ``test_compiled.py`` with a private cache (and recorded as interpreted elsewhere).
GP fits go to a GP cache of the session's own (``MPCBENCH_GP_CACHE``), removed at exit.
"""

import atexit
import os
import shutil
import tempfile

os.environ["MPCBENCH_COMPILE"] = "never"
# cells flagged busy are not re-measured (row counts do not depend on the machine's load), unless a test asks
os.environ.setdefault("MPCBENCH_BUSY_RETRIES", "0")
# nor do benches wait for the load average to settle before their timed cells (the test workers keep it up)
os.environ.setdefault("MPCBENCH_SETTLE_S", "0")
# GP fits are cached in a directory of this session (inherited by child processes), never the user's
if "MPCBENCH_GP_CACHE" not in os.environ:
    _gp_cache = tempfile.mkdtemp(prefix="mpcbench-test-gp-fits-")
    os.environ["MPCBENCH_GP_CACHE"] = _gp_cache
    atexit.register(shutil.rmtree, _gp_cache, True)

from mpcbench.util.machine import limit_threads  # noqa: E402

limit_threads()

import pytest  # noqa: E402

from mpcbench.spec.catalog import get_problem  # noqa: E402
from mpcbench.studies.reproduce import PAPER_SCENARIOS  # noqa: E402,F401  (one definition; tests import it from here)


@pytest.fixture(scope="session")
def lemniscate():
    return get_problem("lemniscate")


# ---- sharing the machine between pytest-xdist workers (pyproject: addopts -n 2) -------------------------
# Every test holds a shared lock on one file for its whole protocol (fixtures included); a test marked
# `alone` (its verdict depends on the machine's load, or it loads the machine itself) holds it exclusively,
# so no other worker's test runs beside it. Without xdist (one process) there is nothing to share.
_LOCK_FILE = os.path.join(tempfile.gettempdir(), f"mpcbench-tests-{os.environ.get('PYTEST_XDIST_TESTRUNUID', '')}.lock")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        yield
        return
    import fcntl

    fd = os.open(_LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX if item.get_closest_marker("alone") else fcntl.LOCK_SH)
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


# ---- balancing the two workers (pyproject: --dist loadscope) --------------------------------------------
# loadscope keeps a module on one worker and deals modules largest-first by test count, so a module of a few
# long tests (the C step's builds, the exports) started last and ran alone on one core at the end. Here the
# slow modules whose tests share no module-scoped fixture are split into smaller scopes (one per test, or per
# cached case), and the scopes are dealt slowest-first (LPT order) from the weights below: measured module
# wall seconds of one run (2026-12-22, a loaded run scaled to a quiet machine; a stale weight only changes the
# order, never what runs). Without xdist nothing here applies.
MODULE_S = {  # [s] per module, one run
    "test_cstep.py": 198,
    "test_crosscheck.py": 127,
    "test_export.py": 123,
    "test_soft_bounds.py": 95,
    "test_acados_peer.py": 94,
    "test_harness_runner.py": 68,
    "test_gp_mpc.py": 65,
    "test_studies.py": 65,
    "test_harness_report.py": 65,
    "test_closed_loop.py": 64,
    "test_sqp_kkt.py": 45,
    "test_bench_executors.py": 45,
    "test_compiled.py": 40,
    "test_cli_misc.py": 37,
    "test_logs.py": 35,
    "test_bench_faults.py": 34,
    "test_suites.py": 32,
    "test_realtime.py": 30,
    "test_selection_rule.py": 30,
    "test_executors.py": 27,
    "test_compare_gate.py": 24,
    "test_gp_fit.py": 24,
    "test_figures_readable.py": 19,
    "test_claims.py": 19,
    "test_wheel.py": 18,
    "test_benchmarks_smoke.py": 18,
    "test_docs.py": 17,
}
TEST_S = {  # [s] single tests longer than ~20 s in that run (the first of each scope is dealt first)
    "test_compiled_paths_match_the_soft_ocp": 75,
    "test_peer_dynamics_equal_mpcbench_at_random_points": 56,
    "test_gp_mpc_and_nominal_exports_replay_within_1e9": 55,
    "test_reproduce_writes_a_bench_store_resumes_it_and_renders_from_it": 47,
    "test_backend_agrees_with_reference": 40,  # the first test of each cross-check case computes the case
    "test_dask_local_cluster_gives_the_serial_rows_and_timed_cells_spawn_in_workers": 34,
    "test_report_byte_identical_across_processes": 25,
    "test_offline_gp_mpc_beats_nominal_on_lemniscate": 25,
    "test_sigkill_mid_sweep_then_resume_equals_an_uninterrupted_run": 24,
    "test_compiled_residuals_equal_the_numpy_form": 24,
    "test_closed_loop_equals_python_offline_gp": 20,
}
# modules split into one scope per test: no module-scoped fixture, no module-level cache shared by tests
# (test_cstep's compile cache is shared by the workers: `_cstep_cache` in that module)
SPLIT_PER_TEST = {
    "test_cstep.py",
    "test_closed_loop.py",
    "test_soft_bounds.py",
    "test_harness_runner.py",
    "test_gp_mpc.py",
    "test_harness_report.py",
    "test_studies.py",
    "test_compiled.py",
    "test_bench_executors.py",
    "test_bench_faults.py",
}
# test_crosscheck.py caches one cross-check per (problem, controller) case (`_result`): one scope per case
CROSSCHECK_CASES = (
    "lemniscate-nominal-mpc",
    "lemniscate-offline-gp-mpc",
    "circle-2-nominal-mpc",
    "circle-2-offline-gp-mpc",
)


def _scope(nodeid: str) -> str:
    """The xdist scope of a test id: its module, a case of test_crosscheck.py, or the test itself."""
    module, _, rest = nodeid.partition("::")
    base = os.path.basename(module)
    if base in SPLIT_PER_TEST:
        return nodeid
    if base == "test_crosscheck.py":
        param = rest.partition("[")[2]
        case = next((c for c in CROSSCHECK_CASES if param.startswith(c)), None)
        return f"{module}::{case}" if case else nodeid
    return module


def _weight(nodeid: str) -> float:
    module, _, rest = nodeid.partition("::")
    base = os.path.basename(module)
    name = rest.partition("[")[0]
    if _scope(nodeid) == module:
        return MODULE_S.get(base, 0.0)
    return TEST_S.get(name, MODULE_S.get(base, 0.0) / 10)


def pytest_collection_modifyitems(config, items):
    """Under xdist: the tests ordered by their scope's weight, slowest first (ties: the order of collection);
    a scope's tests keep their order. The scheduler deals the scopes in this order."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    first: dict = {}
    weight: dict = {}
    for i, item in enumerate(items):
        s = _scope(item.nodeid)
        first.setdefault(s, i)
        weight[s] = max(weight.get(s, 0.0), _weight(item.nodeid))
    count: dict = {}
    for item in items:
        s = _scope(item.nodeid)
        count[s] = count.get(s, 0) + 1
    order = {i: n for n, i in enumerate(items)}
    items.sort(
        key=lambda it: (-weight[_scope(it.nodeid)], -count[_scope(it.nodeid)], first[_scope(it.nodeid)], order[it])
    )


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    """loadscope with the scopes of `_scope`, dealt in the workers' (sorted) collection order."""
    if config.getvalue("dist") != "loadscope":
        return None
    from xdist.scheduler import LoadScopeScheduling

    class Balanced(LoadScopeScheduling):
        def _split_scope(self, nodeid: str) -> str:
            return _scope(nodeid)

    config.option.loadscopereorder = False  # the order is `pytest_collection_modifyitems`'s
    return Balanced(config, log)
