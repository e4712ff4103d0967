"""Stand-in cell functions for the executor tests (module-level, so spawned workers import them).

`cell(spec)` sleeps ``spec["sleep"]`` s and returns where and when it ran; with ``pidfile`` it
writes its pid there first (the test kills that process mid-cell; a rerun finds the file and is quick); with ``die`` it kills its own
process with that signal; with ``spawn_child`` it starts a spawned child and reports the child's
pid, parent pid and affinity.
"""

import multiprocessing as mp
import os
import signal
import socket
import time


def exit_at_once(*args):
    """A worker target that dies before doing anything (exit status 3)."""
    os._exit(3)


def _child(conn):
    conn.send({"pid": os.getpid(), "ppid": os.getppid(), "affinity": sorted(os.sched_getaffinity(0))})
    conn.close()


def cell(spec: dict) -> dict:
    sleep = spec.get("sleep", 0.05)
    if spec.get("pidfile") and os.path.exists(spec["pidfile"]):
        sleep = 0.05  # the retry after the kill: be quick
    elif spec.get("pidfile"):
        tmp = spec["pidfile"] + ".tmp"
        with open(tmp, "w") as fh:
            fh.write(str(os.getpid()))
        os.replace(tmp, spec["pidfile"])
    if spec.get("die"):
        os.kill(os.getpid(), getattr(signal, spec["die"]))
        time.sleep(10)
    t0 = time.time()
    time.sleep(sleep)
    child = None
    if spec.get("spawn_child"):
        ctx = mp.get_context("spawn")
        parent, c = ctx.Pipe()
        p = ctx.Process(target=_child, args=(c,))
        p.start()
        child = parent.recv()
        p.join()
    return {
        "row": {
            "i": spec.get("i"),
            "worker": os.environ.get("MPCBENCH_WORKER", "local"),
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "affinity": sorted(os.sched_getaffinity(0)),
            "t0": t0,
            "t1": time.time(),
            "timed": bool(spec.get("timed")),
        },
        "child": child,
    }
