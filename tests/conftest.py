"""Shared fixtures. Thread counts are pinned before numpy loads, as in the CLI."""
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import pytest  # noqa: E402

from mpcbench.spec.catalog import get_problem  # noqa: E402
from mpcbench.studies.reproduce import PAPER_SCENARIOS  # noqa: E402,F401  (one definition; tests import it from here)


@pytest.fixture(scope="session")
def lemniscate():
    return get_problem("lemniscate")
