"""Where batch work runs: the :class:`Executor` interface and its engines.

Study code (``batch``, ``fit``, ``replicate``) only calls ``submit(fn, *args)`` and
``map(fn, items)``; ``fn`` must be a picklable module-level function and its arguments/results
picklable. Engines:

- :class:`SerialExecutor` — this process (``--workers 1``, tests, debugging);
- :class:`ProcessExecutor` — a local process pool (``--executor process``, the default);
- :class:`RayExecutor` — a Ray cluster (``--executor ray``; the optional extra ``ray``):
  a local one started for the run, or an existing one at ``--address``.

Worker loss: a task whose worker process dies (killed, out of memory, a machine lost) is run
again, up to ``max_retries`` times, by both pool engines (Ray: its own task retries;
:class:`ProcessExecutor`: the broken pool is replaced and every task it lost is resubmitted).
A task that raises an exception is not retried (that is a bug or bad input, not a lost
worker). Tasks must therefore be pure — the batch tasks return their trial log and only the
driver process writes the study database — so a retried task gives the same result.

Commands pick their engine with :func:`add_executor_arguments` (``--executor``,
``--address``) and :func:`executor_from_args`.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import logging
import multiprocessing
import os
import threading
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol, TypeVar, runtime_checkable

__all__ = [
    "EXECUTOR_KINDS",
    "Executor",
    "ProcessExecutor",
    "RayExecutor",
    "SerialExecutor",
    "add_executor_arguments",
    "default_executor",
    "executor_from_args",
    "make_executor",
]

R = TypeVar("R")

EXECUTOR_KINDS = ("process", "ray")
DEFAULT_MAX_RETRIES = 3
"""How often a task whose worker died is run again before its future fails."""


@runtime_checkable
class Executor(Protocol):
    """Runs picklable functions somewhere; results come back as futures."""

    workers: int

    def submit(self, fn: Callable[..., R], *args: Any) -> cf.Future[R]: ...

    def map(self, fn: Callable[..., R], items: Iterable[Any]) -> Iterator[R]:
        """``fn(item)`` for each item; results in item order."""
        ...

    def close(self) -> None: ...


def _map_by_submit(ex: Executor, fn: Callable[..., R], items: Iterable[Any]) -> Iterator[R]:
    futures = [ex.submit(fn, x) for x in items]
    return (f.result() for f in futures)


class SerialExecutor:
    """Runs everything in this process, at ``submit`` time (tests, debugging, ``--workers 1``)."""

    workers = 1

    def submit(self, fn: Callable[..., R], *args: Any) -> cf.Future[R]:
        fut: cf.Future[R] = cf.Future()
        try:
            fut.set_result(fn(*args))
        except BaseException as exc:  # delivered through the future, like a pool would
            fut.set_exception(exc)
        return fut

    def map(self, fn: Callable[..., R], items: Iterable[Any]) -> Iterator[R]:
        return (fn(x) for x in items)

    def close(self) -> None:
        return None

    def __enter__(self) -> SerialExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ProcessExecutor:
    """A local process pool (``concurrent.futures.ProcessPoolExecutor``, ``spawn`` context so
    workers never inherit open SQLite connections or threads).

    A worker that dies breaks a ``ProcessPoolExecutor`` for good (every pending future fails
    with ``BrokenProcessPool``); this class then starts a fresh pool and resubmits each lost
    task, up to ``max_retries`` times per task (see the module docstring)."""

    def __init__(self, workers: int | None = None,
                 max_retries: int = DEFAULT_MAX_RETRIES) -> None:
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self.max_retries = max(0, int(max_retries))
        self.restarts = 0
        """Pools replaced after a worker died (for reports and tests)."""
        self._lock = threading.Lock()
        self._closed = False
        self._pool = self._new_pool()

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(max_workers=self.workers,
                                      mp_context=multiprocessing.get_context("spawn"))

    def _replace(self, broken: cf.ProcessPoolExecutor) -> cf.ProcessPoolExecutor:
        """The current pool, after replacing ``broken`` if it still is the current one."""
        with self._lock:
            if self._pool is broken and not self._closed:
                # No shutdown() of the broken pool: this runs in its manager thread, which is
                # already failing its futures and terminating its workers.
                self._pool = self._new_pool()
                self.restarts += 1
            return self._pool

    def submit(self, fn: Callable[..., R], *args: Any) -> cf.Future[R]:
        outer: cf.Future[R] = cf.Future()
        self._launch(outer, fn, args, 0)
        return outer

    def _launch(self, outer: cf.Future[R], fn: Callable[..., R], args: tuple[Any, ...],
                tries: int) -> None:
        with self._lock:
            pool = self._pool
        try:
            inner = pool.submit(fn, *args)
        except BrokenProcessPool:
            pool = self._replace(pool)
            try:
                inner = pool.submit(fn, *args)
            except BaseException as exc:
                outer.set_exception(exc)
                return
        except BaseException as exc:  # e.g. submit after close
            outer.set_exception(exc)
            return

        def done(f: cf.Future[R]) -> None:
            if outer.cancelled():  # the caller gave up on it
                return
            if f.cancelled():
                outer.cancel()
                return
            exc = f.exception()
            if isinstance(exc, BrokenProcessPool) and tries < self.max_retries \
                    and not self._closed:
                self._replace(pool)
                self._launch(outer, fn, args, tries + 1)
            elif exc is not None:
                outer.set_exception(exc)
            else:
                outer.set_result(f.result())

        inner.add_done_callback(done)

    def map(self, fn: Callable[..., R], items: Iterable[Any]) -> Iterator[R]:
        return _map_by_submit(self, fn, items)

    def close(self) -> None:
        with self._lock:
            self._closed = True
            pool = self._pool
        pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> ProcessExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RayExecutor:
    """Tasks on a Ray cluster (``pip install 'ocu-sim[ray]'``).

    ``address`` None: a local cluster is started for this executor with ``workers`` CPUs (no
    dashboard) and shut down by :meth:`close`; an address (``"auto"``, ``"ray://host:10001"``
    or ``"host:6379"``) connects to a running cluster, which :meth:`close` leaves running.
    When Ray is already initialised in this process (e.g. a test session's cluster) it is used
    as it is and left running. ``workers`` = the cluster's CPUs. Each task asks for one CPU;
    Ray reruns a task whose worker died up to ``max_retries`` times. The ``ocu_server``
    package must be importable on every node (same version)."""

    def __init__(self, workers: int | None = None, address: str | None = None,
                 max_retries: int = DEFAULT_MAX_RETRIES) -> None:
        try:
            import ray
        except ImportError as exc:  # pragma: no cover - the extra is installed in CI
            raise ValueError("--executor ray needs Ray: pip install 'ocu-sim[ray]'") from exc
        self._ray = ray
        self.max_retries = max(0, int(max_retries))
        self._owns = False
        if not ray.is_initialized():
            if address:
                ray.init(address=address, logging_level=logging.WARNING, log_to_driver=True)
            else:
                n = max(1, int(workers or os.cpu_count() or 1))
                ray.init(num_cpus=n, include_dashboard=False, logging_level=logging.WARNING)
                self._owns = True
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._remote: dict[Callable[..., Any], Any] = {}

    def submit(self, fn: Callable[..., R], *args: Any) -> cf.Future[R]:
        rf = self._remote.get(fn)
        if rf is None:
            rf = self._ray.remote(num_cpus=1, max_retries=self.max_retries)(fn)
            self._remote[fn] = rf
        fut: cf.Future[R] = rf.remote(*args).future()
        return fut

    def map(self, fn: Callable[..., R], items: Iterable[Any]) -> Iterator[R]:
        return _map_by_submit(self, fn, items)

    def close(self) -> None:
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()
        self._owns = False

    def __enter__(self) -> RayExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def default_executor(workers: int) -> SerialExecutor | ProcessExecutor:
    """``workers <= 1``: :class:`SerialExecutor`; else a :class:`ProcessExecutor`."""
    return SerialExecutor() if workers <= 1 else ProcessExecutor(workers)


def make_executor(kind: str = "process", workers: int = 1,
                  address: str | None = None) -> Executor:
    """The engine for ``--executor kind`` (``process``: :func:`default_executor`
    ``(workers)``; ``ray``: :class:`RayExecutor`, ``workers`` CPUs for a local cluster, or
    the cluster at ``address``). Raises ValueError for an unknown kind, an ``address`` with
    ``process``, or ``ray`` without Ray installed."""
    if kind not in EXECUTOR_KINDS:
        raise ValueError(f"unknown executor {kind!r}; choose one of {', '.join(EXECUTOR_KINDS)}")
    if kind == "process":
        if address:
            raise ValueError("--address is for --executor ray (a Ray cluster)")
        return default_executor(workers)
    return RayExecutor(workers, address)


def add_executor_arguments(p: argparse.ArgumentParser) -> None:
    """``--executor process|ray`` and ``--address`` (any command that runs an Executor)."""
    p.add_argument("--executor", choices=EXECUTOR_KINDS, default="process",
                   help="where the work runs: local worker processes (default) or a Ray "
                        "cluster (needs the 'ray' extra)")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="with --executor ray: an existing cluster ('auto', host:6379 or "
                        "ray://host:10001); default: a local cluster of --workers CPUs")


def executor_from_args(args: argparse.Namespace) -> Executor:
    """The executor of a command's parsed ``--executor``/``--address``/``--workers`` (ValueError
    for a bad combination; the command's error handler turns it into a one-line message)."""
    return make_executor(getattr(args, "executor", "process"), int(getattr(args, "workers", 1)),
                         getattr(args, "address", None))
