"""Executors behind the harness's seam: ``make_executor(kind, **opts)`` -> context manager.

kind "serial" (default, no dependency): one cell at a time in this process. "process" and "dask"
live in `mpcbench.harness.distributed` (opts: workers, cores, scheduler, scheduler_file, dashboard).
The runner reads two optional attributes: ``isolates_timing = True`` (it gives each timed cell
cores of its own, so several timed cells may be in flight; default False: one at a time) and
``max_in_flight`` (how many cells the runner keeps submitted at once; default 1).
"""
from __future__ import annotations

import concurrent.futures as cf
from contextlib import contextmanager

from mpcbench.errors import UserError

KINDS = ("serial", "process", "dask")


class SerialExecutor(cf.Executor):
    """Runs each cell when it is submitted, in this process; the future is already done."""

    isolates_timing = False  # one cell at a time anyway; False keeps the runner's cores-vs-CPUs check
    max_in_flight = 1

    def describe(self) -> dict:
        """Plain facts for machine.json."""
        return {"executor": "serial", "workers": 1, "isolates_timing": False}

    def submit(self, fn, /, *args, **kwargs):
        fut = cf.Future()
        fut.set_running_or_notify_cancel()
        try:
            fut.set_result(fn(*args, **kwargs))
        except KeyboardInterrupt:
            raise
        except Exception as exc:   # what a dead worker looks like to the runner
            fut.set_exception(exc)
        return fut


def make_executor(kind: str = "serial", **opts):
    """Validate `kind` and `opts` now (UserError, one line) and return a context manager yielding the
    executor; see `mpcbench.harness.distributed.make_distributed_executor` for process and dask."""
    if kind in ("process", "dask"):
        from mpcbench.harness.distributed import make_distributed_executor
        return make_distributed_executor(kind, **opts)
    if kind != "serial":
        raise UserError(f"--executor: expected one of {', '.join(KINDS)}, got {kind!r}")
    for key in ("scheduler", "scheduler_file", "dashboard"):
        if opts.get(key):
            raise UserError(f"--{key.replace('_', '-')}: only with --executor dask")
    if opts.get("workers") not in (None, 1):
        raise UserError("--workers: only with --executor process or dask (serial runs one cell at a time)")
    return _serial()


@contextmanager
def _serial():
    ex = SerialExecutor()
    try:
        yield ex
    finally:
        ex.shutdown(wait=True)
