"""Shared fixtures. Thread counts are pinned before numpy loads, as in the CLI."""
from mpcbench.util.machine import limit_threads

limit_threads()

import pytest  # noqa: E402

from mpcbench.spec.catalog import get_problem  # noqa: E402
from mpcbench.studies.reproduce import PAPER_SCENARIOS  # noqa: E402,F401  (one definition; tests import it from here)


@pytest.fixture(scope="session")
def lemniscate():
    return get_problem("lemniscate")
