"""Shared fixtures. Thread counts are pinned before numpy loads, as in the CLI."""
from mpcbench.util.machine import limit_threads

limit_threads()

import pytest  # noqa: E402

from mpcbench.spec.catalog import get_problem  # noqa: E402

PAPER_SCENARIOS = ["circle-1", "circle-2", "l-shape", "lemniscate", "lemniscate-const", "lemniscate-tv",
                   "lemniscate-tv-offset"]


@pytest.fixture(scope="session")
def lemniscate():
    return get_problem("lemniscate")
