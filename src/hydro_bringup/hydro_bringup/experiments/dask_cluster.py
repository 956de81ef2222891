"""A Dask cluster on this machine, from Dask's own commands: ``dask scheduler`` and ``dask
worker`` processes on 127.0.0.1 (what a design study starts on several machines), for the
sweep's tests and benchmarks."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ..launcher import free_port

__all__ = ["dask_command", "local_dask_cluster"]


def dask_command() -> str | None:
    """The ``dask`` command of this Python environment (None: Dask is not installed)."""
    return shutil.which("dask", path=str(Path(sys.executable).parent))


@contextmanager
def local_dask_cluster(workers: int = 2, timeout_s: float = 60.0) -> Iterator[str]:
    """Start a scheduler and ``workers`` single-threaded workers on 127.0.0.1; yields the
    scheduler's address once every worker has joined; stops them all on exit."""
    dask = dask_command()
    if dask is None:
        raise RuntimeError("the dask command is not installed in this environment")
    port = free_port()
    addr = f"tcp://127.0.0.1:{port}"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [
        subprocess.Popen(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
             "--dashboard-address", ":0", "--no-show"],
            **quiet,
        )
    ]  # fmt: skip
    try:
        from dask.distributed import Client

        end = time.monotonic() + timeout_s
        while True:  # the scheduler takes a few seconds to listen
            try:
                with Client(addr, timeout="2s"):
                    break
            except OSError:
                if time.monotonic() > end or procs[0].poll() is not None:
                    raise RuntimeError(f"no Dask scheduler at {addr}") from None
                time.sleep(0.5)
        for _ in range(workers):
            procs.append(
                subprocess.Popen(
                    [dask, "worker", addr, "--nthreads", "1", "--nworkers", "1",
                     "--no-dashboard", "--host", "127.0.0.1"],
                    **quiet,
                )
            )  # fmt: skip
        with Client(addr, timeout="30s") as c:
            c.wait_for_workers(workers, timeout=max(1.0, end - time.monotonic()))
        yield addr
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
