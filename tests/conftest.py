"""Shared fixtures. Thread counts are pinned before numpy loads, as in the CLI.

The suite runs the interpreted CasADi path (``MPCBENCH_COMPILE=never``, inherited by every
child process), so it stays within its budget with an empty compile cache; the compiled path
is tested in ``test_compiled.py`` with a private cache (and recorded as interpreted elsewhere).
"""
import os

os.environ["MPCBENCH_COMPILE"] = "never"

from mpcbench.util.machine import limit_threads  # noqa: E402

limit_threads()

import pytest  # noqa: E402

from mpcbench.spec.catalog import get_problem  # noqa: E402
from mpcbench.studies.reproduce import PAPER_SCENARIOS  # noqa: E402,F401  (one definition; tests import it from here)


@pytest.fixture(scope="session")
def lemniscate():
    return get_problem("lemniscate")
