"""Where a command's runs go: this process, an embedded Dask cluster, or an existing one.

``Engine(workers=0)`` runs every task here, one after another, with the loop's own progress;
``Engine()`` starts a ``dask.distributed.LocalCluster`` of one single-threaded worker process
per core (MuJoCo and numba hold the GIL, so threads would not help); ``Engine(scheduler=
"tcp://HOST:8786")`` uses a cluster started elsewhere (``dask scheduler``, ``dask worker``).
Tasks are plain functions of picklable arguments; what every task needs (the gait template,
the subject) is sent once per worker (``share``), and what is per process (the compiled loop,
the template's sampled blocks, the package metadata) is built once by each worker and reused.
An exception in a task (a user's controller that cannot run: ``InputError``) is raised here
as it was raised there; work the cluster lost (a worker that died or left, a scheduler without
workers) is an ``EngineError``.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator

from fes_mujoco.errors import EngineError, InputError

WAIT_FOR_WORKERS_S = 60  # how long --scheduler waits for a first worker


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _task(fn: Callable, cwd: str, *args, **kwargs):
    """Run ``fn`` on a worker, with the client's folder importable (users' controllers by
    import path resolve there as they did in the command)."""
    if cwd not in sys.path:
        sys.path.append(cwd)
    return fn(*args, **kwargs)


def _lost_work() -> tuple[type[BaseException], ...]:
    """The exceptions by which dask.distributed says it lost a task, not that the task raised."""
    from distributed.client import ClosedClientError, FutureCancelledError
    from distributed.comm.core import CommClosedError
    from distributed.scheduler import KilledWorker

    return FutureCancelledError, KilledWorker, CommClosedError, ClosedClientError


def _result(future):
    """A future's value; its task's own exception as raised there; lost work as EngineError."""
    try:
        return future.result()
    except _lost_work() as exc:
        raise EngineError(
            f"the Dask cluster lost a task ({type(exc).__name__}: {' '.join(str(exc).split())})"
            ": a worker died or left (killed, out of memory, or a crash in the task); a "
            "cohort run again resumes from the batches it has written") from None


def _release(futures: list, i: int) -> None:
    """Let go of future i once its value is taken: the worker holding the value frees it
    (kept, a long cohort's workers grew by every batch's table)."""
    future, futures[i] = futures[i], None
    future.release()


class _workers_ignore_sigint:
    """SIGINT ignored while the local workers start: they inherit it, so Ctrl-C (sent to the
    whole process group by a terminal) reaches only the command, which closes the cluster,
    and the workers print no KeyboardInterrupt tracebacks of their own."""

    def __enter__(self):
        self.previous = None
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        return self

    def __exit__(self, *exc) -> None:
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)


class Engine:
    """A context manager over the runs' executor (see the module docstring). ``workers``: 0
    runs in this process, None one worker per core, N that many (a LocalCluster);
    ``scheduler``: the address of an existing cluster (``workers`` is then ignored)."""

    def __init__(self, workers: int | None = None, scheduler: str | None = None) -> None:
        self.workers = default_workers() if workers is None and scheduler is None else workers
        self.scheduler = scheduler
        self.client = None
        self.cluster = None
        self.start_s = 0.0
        """Seconds to start (or reach) the cluster and see its workers."""

    @property
    def local(self) -> bool:
        """Whether tasks run in this process."""
        return self.scheduler is None and not self.workers

    @property
    def n_workers(self) -> int:
        if self.local:
            return 1
        return len(self.client.scheduler_info(n_workers=-1)["workers"])

    def __enter__(self) -> Engine:
        start = time.perf_counter()
        if not self.local:
            from distributed import Client, LocalCluster

            if self.scheduler is None:
                with _workers_ignore_sigint():
                    # no dashboard; the scheduler's HTTP routes on a free port, not 8787
                    self.cluster = LocalCluster(
                        n_workers=self.workers, threads_per_worker=1, processes=True,
                        dashboard_address=None, scheduler_kwargs={"dashboard_address": ":0"},
                        silence_logs=logging.CRITICAL)
                self.client = Client(self.cluster)
            else:
                try:
                    self.client = Client(self.scheduler, timeout="20s")
                except (OSError, TimeoutError) as exc:
                    raise InputError(f"no Dask scheduler answers at {self.scheduler} ({exc})",
                                     expected="the address of a running `dask scheduler`, "
                                              "tcp://HOST:8786") from None
                try:
                    self.client.wait_for_workers(1, timeout=WAIT_FOR_WORKERS_S)
                except TimeoutError:
                    self.close()
                    raise EngineError(
                        f"no worker joined the Dask scheduler at {self.scheduler} within "
                        f"{WAIT_FOR_WORKERS_S} s; start one there with `dask worker "
                        f"{self.scheduler} --nthreads 1`") from None
        self.start_s = time.perf_counter() - start
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None

    def share(self, value):
        """``value`` as the tasks will get it: here the object, on a cluster a handle to one
        copy on every worker (sent once, not with each task)."""
        if self.local or value is None:
            return value
        return self.client.scatter(value, broadcast=True, hash=False)

    def submit_all(self, fn: Callable, items: Iterable, *args, **kwargs) -> list:
        """``fn(item, *args, **kwargs)`` for every item, submitted at once (a cluster)."""
        cwd = os.getcwd()
        return [self.client.submit(_task, fn, cwd, item, *args, pure=False, **kwargs)
                for item in items]

    def ordered(self, fn: Callable, items: list, *args, progress=None, labels=None,
                **kwargs) -> Iterator:
        """``fn(item, *args, **kwargs)`` for each item, yielded in the items' order. Here each
        call gets ``progress`` (``io.Progress``) as the loop's own, after ``progress.begin``
        with its label; on a cluster the bar moves as each result arrives."""
        labels = labels or [""] * len(items)
        if self.local:
            for item, label in zip(items, labels, strict=True):
                if progress is not None:
                    progress.begin(label)
                value = fn(item, *args, progress=progress, **kwargs)
                if progress is not None:
                    progress.ran()
                yield value
            return
        futures = self.submit_all(fn, items, *args, progress=None, **kwargs)
        try:
            for i in range(len(futures)):
                value = _result(futures[i])
                _release(futures, i)
                if progress is not None:
                    progress.finished(labels[i])
                yield value
        finally:
            self._cancel(futures)

    def unordered(self, fn: Callable, items: list, *args, **kwargs) -> Iterator:
        """(index, ``fn(item, *args, **kwargs)``) for each item as each finishes."""
        if self.local:
            for i, item in enumerate(items):
                yield i, fn(item, *args, **kwargs)
            return
        from distributed import as_completed

        futures = self.submit_all(fn, items, *args, **kwargs)
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for future in as_completed(futures):
                i = index[future.key]
                value = _result(future)
                del future
                _release(futures, i)
                yield i, value
        finally:
            self._cancel(futures)

    def _cancel(self, futures: list) -> None:
        """Drop what is still queued (a consumer that stopped early: an error, a kill)."""
        if self.client is None:  # closed already: the cluster took them with it
            return
        try:
            self.client.cancel([f for f in futures if f is not None and not f.done()])
        except Exception:  # noqa: BLE001 - the client is going away with the error raised
            pass
