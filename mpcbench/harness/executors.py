"""Executors behind the harness's seam: anything shaped like `concurrent.futures.Executor`.

The runner calls ``executor.submit(run_cell, spec)`` and collects the futures. Optional
attributes an executor may declare:

- ``isolates_timing = True``: it gives each timed cell cores of its own, so the runner may
  have several timed cells in flight (default False: one timed cell at a time);
- ``max_in_flight``: how many cells the runner keeps submitted at once (default 1).

`make_executor(kind, **opts)` returns a context manager yielding one.
"""
from __future__ import annotations

import contextlib
from concurrent.futures import Executor, Future

EXECUTORS = ("serial",)


class SerialExecutor(Executor):
    """Runs each submitted call at once, in the caller, one at a time."""

    isolates_timing = False
    max_in_flight = 1

    def submit(self, fn, /, *args, **kwargs) -> Future:
        fut: Future = Future()
        fut.set_running_or_notify_cancel()
        try:
            fut.set_result(fn(*args, **kwargs))
        except KeyboardInterrupt:
            raise
        except BaseException as exc:   # what a dead worker looks like to the runner
            fut.set_exception(exc)
        return fut


@contextlib.contextmanager
def make_executor(kind: str = "serial", **opts):
    """The executor named ``kind``, as a context manager (shut down on exit)."""
    if kind != "serial":
        from mpcbench.errors import UserError
        raise UserError(f"--executor: expected one of {', '.join(EXECUTORS)}, got {kind!r}")
    ex = SerialExecutor()
    try:
        yield ex
    finally:
        ex.shutdown(wait=True)
