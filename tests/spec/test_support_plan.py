"""`SupportPlan`: what the support size M means (offline: M points of gp.n_samples; online: offline points +
window), checked at each bound by hand, and asked by every caller (suite expansion, `run --support-size`
and the controllers, a problem file's defaults) with errors naming the flag or the file and key."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from mpcbench.errors import UserError
from mpcbench.spec.support import MAX_SUPPORT, OFFLINE, ONLINE, SupportPlan

GP = SimpleNamespace(n_samples=100, online_window=5, support_size=20, online_offline=15)

# (controller, M, the plan (M, offline, window) or the start of what was expected) -- each bound from both sides
CASES = [
    (OFFLINE, 1, (1, 1, 0)),
    (OFFLINE, 0, "an integer >= 1"),
    (OFFLINE, True, "an integer >= 1"),
    (OFFLINE, 2.0, "an integer >= 1"),
    (OFFLINE, 100, (100, 100, 0)),
    (OFFLINE, 101, "at most gp.n_samples = 100"),
    (ONLINE, 5, "more than gp.online_window = 5 for online-gp-mpc"),
    (ONLINE, 6, (6, 1, 5)),
    (ONLINE, 105, (105, 100, 5)),
    (ONLINE, 106, "at most gp.n_samples + gp.online_window = 105 for online-gp-mpc"),
    ("nominal-mpc", 20, "only with a GP controller"),
]


@pytest.mark.parametrize("controller,M,want", CASES, ids=[f"{c}-{m}" for c, m, _ in CASES])
def test_each_bound(controller, M, want):
    if isinstance(want, tuple):
        plan = SupportPlan.of(GP, controller, M)
        assert (plan.M, plan.offline, plan.window) == want and plan.controller == controller
        assert SupportPlan.problem(GP, controller, M) is None
    else:
        with pytest.raises(UserError) as err:
            SupportPlan.of(GP, controller, M, where="dep.toml: support_size")
        got = f"it with {controller}" if controller == "nominal-mpc" else M
        assert str(err.value).startswith(f"dep.toml: support_size: expected {want}")
        assert str(err.value).endswith(f", got {got}") and "\n" not in str(err.value)


def test_the_documented_limit_and_the_defaults():
    big = SimpleNamespace(n_samples=1000, online_window=5, support_size=20, online_offline=15)
    assert SupportPlan.of(big, OFFLINE, MAX_SUPPORT).M == 500
    with pytest.raises(UserError, match=r"^--support-size: expected at most 500 \(the documented limit\), got 501$"):
        SupportPlan.of(big, OFFLINE, 501)
    assert SupportPlan.of(GP, OFFLINE) == SupportPlan(OFFLINE, 20, 20, 0)  # gp.support_size
    assert SupportPlan.of(GP, ONLINE) == SupportPlan(ONLINE, 20, 15, 5)  # gp.online_offline + gp.online_window


def test_every_caller_asks_the_plan(tmp_path):
    """The suite's expansion leaves out exactly the M the plan refuses (with its reason), and the controllers'
    check (`run --support-size`, a deployment) refuses them with the flag or the file and key named."""
    from mpcbench.control.controllers import check_support_size, make_controller
    from mpcbench.harness.plan import expand, suites
    from mpcbench.spec.catalog import get_problem

    pb = get_problem("lemniscate")
    assert (pb.gp.n_samples, pb.gp.online_window) == (100, 5)  # the bounds below are these
    f = tmp_path / "m.toml"
    f.write_text(
        'id = "m"\nproblems = ["lemniscate"]\ncontrollers = ["offline-gp-mpc", "online-gp-mpc"]\n'
        'solvers = ["rti-osqp"]\nsupport_sizes = [5, 6, 100, 101, 105, 106]\ntiming = false\n'
    )
    cells, notes, _ = expand.expand(suites.load_suite(str(f)))
    got = {(c.controller, c.support_size) for c in cells}
    assert got == {(OFFLINE, 5), (OFFLINE, 6), (OFFLINE, 100), (ONLINE, 6), (ONLINE, 100), (ONLINE, 101), (ONLINE, 105)}
    assert sorted(notes) == sorted(
        [
            "lemniscate: offline-gp-mpc M = 101 left out: expected at most gp.n_samples = 100",
            "lemniscate: offline-gp-mpc M = 105 left out: expected at most gp.n_samples = 100",
            "lemniscate: offline-gp-mpc M = 106 left out: expected at most gp.n_samples = 100",
            "lemniscate: online-gp-mpc M = 5 left out: expected more than gp.online_window = 5 for online-gp-mpc "
            "(M = offline points + online window)",
            "lemniscate: online-gp-mpc M = 106 left out: expected at most gp.n_samples + gp.online_window = 105 "
            "for online-gp-mpc (M - window offline points of the gp.n_samples = 100)",
        ]
    )
    check_support_size(pb, ONLINE, 105)  # what the expansion keeps, the controller accepts
    with pytest.raises(UserError, match=r"^x\.toml: support_size: expected at most gp\.n_samples = 100, got 101$"):
        check_support_size(pb, OFFLINE, 101, "x.toml: support_size")
    with pytest.raises(UserError, match=r"^--support-size: expected more than gp\.online_window = 5 "):
        make_controller(pb, ONLINE, None, 5)  # refused before any GP fit or backend
