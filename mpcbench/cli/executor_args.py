"""``bench``'s executor flags: ``--executor {serial,process,dask} --workers N --scheduler ADDR
--scheduler-file FILE --dashboard ADDR``. Wiring (two lines in cli/): ``add_executor_args(p)`` on
the bench parser; ``with executor_from_args(args, cores=suite_cores) as ex: ...`` in the command.
"""

from __future__ import annotations

import argparse


def add_executor_args(parser: argparse.ArgumentParser) -> None:
    """Add the executor flags to `parser` (a group titled "executor")."""
    g = parser.add_argument_group("executor", "where cells run (see docs/distributed.md)")
    g.add_argument(
        "--executor",
        choices=("serial", "process", "dask"),
        default="serial",
        help="serial: one cell at a time (default); process: a pool of spawned processes; "
        "dask: a Dask cluster (local, or joined with --scheduler/--scheduler-file; needs mpcbench[dask])",
    )
    g.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes for --executor process or a local Dask cluster (default: one per CPU)",
    )
    g.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDR",
        help="join the Dask scheduler at ADDR, e.g. tcp://10.0.0.5:8786 (--executor dask)",
    )
    g.add_argument(
        "--scheduler-file",
        default=None,
        metavar="FILE",
        help="join the Dask scheduler described by FILE (`dask scheduler --scheduler-file FILE`)",
    )
    g.add_argument(
        "--dashboard",
        default=None,
        metavar="ADDR",
        help="serve the local Dask cluster's dashboard at ADDR, e.g. 127.0.0.1:8787 (needs bokeh)",
    )


def executor_from_args(args: argparse.Namespace, cores: int | None = None):
    """Validate the flags now (UserError: one line, exit 2) and return the executor's context
    manager (not yet entered). `cores`: the CPUs each timed cell is confined to (the suite's
    ``[machine] cores``), used to pin workers to disjoint CPUs where they fit."""
    from mpcbench.harness.run.executors import make_executor

    opts = {
        "workers": args.workers,
        "scheduler": args.scheduler,
        "scheduler_file": args.scheduler_file,
        "dashboard": args.dashboard,
    }
    if args.executor != "serial":
        opts["cores"] = cores
    return make_executor(args.executor, **{k: v for k, v in opts.items() if v is not None})
