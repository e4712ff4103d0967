"""Executors behind the harness's seam: ``make_executor(kind, **opts)`` -> context manager.

kind "serial" (default, no dependency): one cell at a time in this process; "process": the pool of
`mpcbench.harness.run.process_pool`; "dask": `mpcbench.harness.run.dask_executor` (opts: workers, cores,
scheduler, scheduler_file, dashboard).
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
        except Exception as exc:  # what a dead worker looks like to the runner
            fut.set_exception(exc)
        return fut


def make_executor(kind: str = "serial", **opts):
    """Validate `kind` and `opts` now (UserError, one line) and return a context manager yielding the
    executor; see `make_distributed_executor` for process and dask."""
    if kind in ("process", "dask"):
        return make_distributed_executor(kind, **opts)
    if kind != "serial":
        raise UserError(f"--executor: expected one of {', '.join(KINDS)}, got {kind!r}")
    for key in ("scheduler", "scheduler_file", "dashboard"):
        if opts.get(key):
            raise UserError(f"--{key.replace('_', '-')}: only with --executor dask")
    if opts.get("workers") not in (None, 1):
        raise UserError("--workers: only with --executor process or dask (serial runs one cell at a time)")
    return _managed(SerialExecutor)


def make_distributed_executor(
    kind: str,
    *,
    workers: int | None = None,
    cores: int | None = None,
    scheduler: str | None = None,
    scheduler_file: str | None = None,
    dashboard: str | None = None,
):
    """Validate the options now (UserError, one line) and return a context manager yielding a
    `ProcessExecutor` (kind "process") or `DaskExecutor` (kind "dask"). Leaving the block normally
    waits for every submitted cell; leaving it by an exception (Ctrl-C) cancels and stops workers."""
    if kind not in ("process", "dask"):
        raise UserError(f"--executor: expected one of serial, process, dask, got {kind!r}")
    if workers is not None and int(workers) < 1:
        raise UserError(f"--workers: expected an integer >= 1, got {workers}")
    if cores is not None and int(cores) < 1:
        raise UserError(f"cores: expected an integer >= 1, got {cores}")
    from mpcbench.harness.run.dask_executor import (
        DaskExecutor,
        check_scheduler_address,
        check_scheduler_file,
        require_distributed,
    )
    from mpcbench.harness.run.process_pool import ProcessExecutor

    if kind == "process":
        if scheduler or scheduler_file or dashboard:
            flag = "--scheduler" if scheduler else "--scheduler-file" if scheduler_file else "--dashboard"
            raise UserError(f"{flag}: only with --executor dask")
        return _managed(lambda: ProcessExecutor(workers=workers, cores=cores))
    require_distributed()
    if scheduler and scheduler_file:
        raise UserError("--scheduler and --scheduler-file: give one of them, not both")
    if (scheduler or scheduler_file) and workers is not None:
        raise UserError(
            "--workers: the size of an existing cluster is its own; drop --workers with "
            + ("--scheduler" if scheduler else "--scheduler-file")
        )
    if (scheduler or scheduler_file) and dashboard:
        raise UserError("--dashboard: only for the local cluster (the scheduler you join serves its own)")
    if scheduler:
        check_scheduler_address(scheduler)
    if scheduler_file:
        check_scheduler_file(scheduler_file)
    return _managed(
        lambda: DaskExecutor(
            workers=workers, cores=cores, scheduler=scheduler, scheduler_file=scheduler_file, dashboard=dashboard
        )
    )


@contextmanager
def _managed(factory):
    ex = factory()
    try:
        yield ex
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    else:
        ex.shutdown(wait=True)
