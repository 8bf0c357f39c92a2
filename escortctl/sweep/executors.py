"""Where a sweep's batches run: this process, local worker processes, or a Dask cluster.

Every executor runs the same :func:`escortctl.sweep.spec.run_batch` on the same batches, so the
rows do not depend on the executor (a test checks it); they differ only in where the work
happens and in the order rows arrive.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from escortctl.sweep.spec import BatchJob, run_batch

Rows = list[dict[str, Any]]


def run_in_process(jobs: Sequence[BatchJob], on_rows: Callable[[Rows], None]) -> None:
    """One batch after another, here."""
    for job in jobs:
        on_rows(run_batch(job))


def _run_batch_armed(job: BatchJob) -> Rows:
    """:func:`run_batch` in a worker process, where SIGTERM stops it (and only it)."""
    from escortctl import interrupts

    with interrupts.armed():
        return run_batch(job)


def _one_thread() -> None:
    # Worker processes share the cores between them: each kernel runs on one thread. SIGTERM
    # stops a worker's batch as Ctrl-C does (escortctl.interrupts).
    from escortctl import interrupts

    interrupts.worker_init()
    try:
        import numba
    except ImportError:
        return
    numba.set_num_threads(1)


#: What a sweep says when a worker process died: most often, from Python, a script that calls
#: ``ec.sweep(..., jobs=N)`` at its top level, which each spawned worker imports again.
WORKER_DIED = ("a worker process of the sweep stopped before its batch was done (killed, or "
               "out of memory; from a Python script, put the call to ec.sweep(..., jobs=N) "
               "under `if __name__ == \"__main__\":`, since each worker process imports the "
               "script again)")


def run_in_processes(jobs: Sequence[BatchJob], workers: int,
                     on_rows: Callable[[Rows], None]) -> None:
    """``workers`` local processes (spawned, so no thread state is forked)."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context,
                             initializer=_one_thread) as pool:
        pending = {pool.submit(_run_batch_armed, job) for job in jobs}
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    on_rows(future.result())
        except BrokenProcessPool:
            for future in pending:
                future.cancel()
            pool.shutdown(wait=False, cancel_futures=True)
            raise RuntimeError(WORKER_DIED) from None
        except BaseException:
            for future in pending:
                future.cancel()
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def check_scheduler(address: str) -> None:
    """Raise :class:`escortctl.files.UsageError` when ``address`` is not a scheduler's address
    as Dask parses it (``tcp://host:8786``, ``host:8786``), before a sweep writes anything.
    Without Dask, :func:`run_on_dask` says what to install."""
    try:
        from distributed.comm.addressing import parse_address, parse_host_port
    except ImportError:
        return
    try:
        scheme, location = parse_address(address)
        if scheme in ("tcp", "tls"):
            _, port = parse_host_port(location)
            if not 0 < int(port) < 65536:
                raise ValueError(f"port {port} is not between 1 and 65535")
    except ValueError as exc:
        from escortctl import files

        raise files.UsageError(f"--scheduler {address}: not a scheduler's address ({exc}); "
                               "give one such as tcp://host:8786") from None


def run_on_dask(jobs: Sequence[BatchJob], scheduler: str,
                on_rows: Callable[[Rows], None]) -> None:
    """A running Dask distributed scheduler, e.g. ``tcp://host:8786`` (extra ``dask``).

    Its workers need escortctl installed (the same version); the jobs carry the scenario's
    bytes, so the workers need no files.
    """
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise RuntimeError("--scheduler needs Dask distributed: pip install "
                           "'escortctl[dask]'") from None
    with Client(scheduler, timeout="30s") as client:
        futures = client.map(run_batch, list(jobs), pure=False)
        try:
            for future in as_completed(futures):
                on_rows(future.result())
        except BaseException:
            client.cancel(futures)
            raise
