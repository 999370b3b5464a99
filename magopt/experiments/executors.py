"""Executors of a sweep: in this process, on a local process pool, or on a Dask cluster.

Each executor takes ``run_task(config, task) -> Run`` (built and run inside
the worker, see :mod:`magopt.experiments.tasks`) and feeds every finished run
to a :class:`Sink`, which writes them to part files in chunks. A failed run
raises :class:`TaskFailed` naming its grid cell.
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import multiprocessing
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from magopt.errors import ExperimentError, InvalidInputError
from magopt.experiments import records, store
from magopt.experiments.tasks import Task, warm_worker

if TYPE_CHECKING:
    import xarray

    from magopt.experiments.config import SweepConfig
    from magopt.sim.run import Run

__all__ = ["RunTask", "Sink", "TaskFailed", "dask_client", "run_dask", "run_inline", "run_processes"]

#: ``run_task(config, task) -> Run``: what an executor calls for every task.
RunTask = Callable[["SweepConfig", Task], "Run"]


class Sink:
    """Collect finished runs; write them to parts in chunks.

    Parameters
    ----------
    parts : PartStore or None
        Where parts are written (``None``: in memory only).
    n_time : int
        Padded length of the time axis.
    chunk : int
        Runs per part.
    flush_seconds : float
        Write a part at the latest this long after its first run finished, s.
    bar : tqdm or None
        Progress bar advanced per run.
    """

    def __init__(self, parts: store.PartStore | None, n_time: int, chunk: int, flush_seconds: float,
                 bar: Any) -> None:
        self.parts = parts
        self.n_time = n_time
        self.chunk = chunk
        self.flush_seconds = flush_seconds
        self.bar = bar
        self.buffer: list[tuple[records.TaskKey, Run]] = []
        self.records: list[xarray.Dataset] = []
        self.kept = 0
        self._since = time.monotonic()

    def __call__(self, key: records.TaskKey, run: Run) -> None:
        """Take one finished run; write a part when ``chunk`` runs or ``flush_seconds`` are reached."""
        if not self.buffer:
            self._since = time.monotonic()
        self.buffer.append((key, run))
        if self.bar is not None:
            self.bar.update(1)
        if len(self.buffer) >= self.chunk or time.monotonic() - self._since >= self.flush_seconds:
            self.flush()

    def due_in(self) -> float | None:
        """Seconds until the buffered runs must be written (``None`` when nothing is buffered)."""
        if not self.buffer:
            return None
        return max(0.0, self.flush_seconds - (time.monotonic() - self._since))

    def tick(self) -> None:
        """Write the buffered runs if they waited ``flush_seconds``."""
        if self.buffer and time.monotonic() - self._since >= self.flush_seconds:
            self.flush()

    def flush(self) -> None:
        """Write the buffered runs as one part (and keep them for the final file)."""
        if not self.buffer:
            return
        rec = records.encode_runs(self.buffer, self.n_time)
        if self.parts is not None:
            self.parts.write(rec)
        self.records.append(rec)
        self.kept += len(self.buffer)
        self.buffer = []


class TaskFailed(Exception):
    """A run of the sweep raised ``exc``; ``key`` is its grid cell."""

    def __init__(self, key: records.TaskKey, exc: BaseException) -> None:
        super().__init__(str(exc))
        self.key = key
        self.exc = exc


def run_inline(run_task: RunTask, config: SweepConfig, tasks: Sequence[Task], sink: Sink) -> None:
    """Run the tasks one after the other in this process.

    Parameters
    ----------
    run_task : callable
        ``run_task(config, task) -> Run``.
    config : SweepConfig
        The sweep.
    tasks : sequence of Task
        What to run.
    sink : Sink
        Receives every finished run.
    """
    for t in tasks:
        try:
            run = run_task(config, t)
        except Exception as exc:
            raise TaskFailed(t.key, exc) from exc
        sink(t.key, run)


def _mp_context() -> multiprocessing.context.BaseContext:
    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    return multiprocessing.get_context(method)


def run_processes(run_task: RunTask, config: SweepConfig, tasks: Sequence[Task], sink: Sink, workers: int) -> None:
    """Run the tasks on a local pool of processes (``forkserver``, else ``spawn``).

    Parameters
    ----------
    run_task : callable
        ``run_task(config, task) -> Run``, picklable by reference.
    config : SweepConfig
        The sweep.
    tasks : sequence of Task
        What to run.
    sink : Sink
        Receives every finished run (in the calling process).
    workers : int
        Pool size (>= 1).
    """
    ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=_mp_context(), initializer=warm_worker)
    try:
        futs = {ex.submit(run_task, config, t): t for t in tasks}
        pending = set(futs)
        while pending:
            done, pending = cf.wait(pending, timeout=sink.due_in(), return_when=cf.FIRST_COMPLETED)
            for fut in done:
                t = futs[fut]
                try:
                    run = fut.result()
                except Exception as exc:
                    raise TaskFailed(t.key, exc) from exc
                sink(t.key, run)
            sink.tick()
    finally:
        ex.shutdown(wait=True, cancel_futures=True)


def dask_client(client: Any) -> tuple[Any, bool]:
    """Return a Dask client for ``client`` and whether this call created it (and must close it).

    Parameters
    ----------
    client : dask.distributed.Client or str
        A client, or a scheduler address ``tcp://host:port``.

    Returns
    -------
    client : dask.distributed.Client
        The client.
    own : bool
        Whether the client was connected here.
    """
    try:
        from dask.distributed import Client
    except ImportError as exc:  # 14A: Dask is the optional extra `dask`
        raise ImportError(
            "the Dask executor (--scheduler) needs dask[distributed]: pip install 'magopt[dask]'"
        ) from exc
    if isinstance(client, Client):
        return client, False
    if isinstance(client, str):
        if "://" not in client:
            raise InvalidInputError(f"a Dask scheduler address looks like tcp://HOST:PORT, got {client!r}")
        try:
            return Client(client, timeout="10s"), True
        except Exception as exc:
            raise ExperimentError(f"cannot connect to the Dask scheduler at {client}: {exc}") from exc
    raise InvalidInputError(f"client must be a dask.distributed.Client or a scheduler address, got {client!r}")


def run_dask(run_task: RunTask, config: SweepConfig, tasks: Sequence[Task], sink: Sink, client: Any) -> None:
    """Run the tasks on a Dask cluster.

    Parameters
    ----------
    run_task : callable
        ``run_task(config, task) -> Run``, picklable by reference.
    config : SweepConfig
        The sweep.
    tasks : sequence of Task
        What to run.
    sink : Sink
        Receives every finished run (in the calling process).
    client : dask.distributed.Client
        The cluster's client.
    """
    from dask.distributed import wait

    futs = [client.submit(run_task, config, t, pure=False) for t in tasks]
    by_key = {f.key: t for f, t in zip(futs, tasks, strict=True)}
    try:
        pending = set(futs)
        while pending:
            try:
                done = set(wait(list(pending), timeout=sink.due_in(), return_when="FIRST_COMPLETED").done)
            except (TimeoutError, asyncio.TimeoutError):
                done = set()
            for fut in done:
                t = by_key[fut.key]
                try:
                    run = fut.result()
                except Exception as exc:
                    raise TaskFailed(t.key, exc) from exc
                sink(t.key, run)
                fut.release()
            pending = {f for f in pending if f not in done}
            sink.tick()
    finally:
        left = [f for f in futs if not f.done()]
        if left:
            client.cancel(left)


# ---------------------------------------------------------------------------- the sweep
