"""Where batch work runs: the :class:`Executor` interface and its local engines.

Study code (``batch``, ``fit``) only calls ``submit(fn, *args)`` and ``map(fn, items)``;
``fn`` must be a picklable module-level function and its arguments/results picklable, so a
cluster engine (Dask, Ray, SLURM, ...) can be plugged in later by implementing the same two
methods (and ``close``) without touching the study code.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any, Protocol, TypeVar, runtime_checkable

__all__ = ["Executor", "ProcessExecutor", "SerialExecutor", "default_executor"]

R = TypeVar("R")


@runtime_checkable
class Executor(Protocol):
    """Runs picklable functions somewhere; results come back as futures."""

    def submit(self, fn: Callable[..., R], *args: Any) -> cf.Future[R]: ...

    def map(self, fn: Callable[..., R], items: Iterable[Any]) -> Iterator[R]:
        """``fn(item)`` for each item; results in item order."""
        ...

    def close(self) -> None: ...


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
    workers never inherit open SQLite connections or threads)."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self._pool = cf.ProcessPoolExecutor(max_workers=self.workers,
                                            mp_context=multiprocessing.get_context("spawn"))

    def submit(self, fn: Callable[..., R], *args: Any) -> cf.Future[R]:
        return self._pool.submit(fn, *args)

    def map(self, fn: Callable[..., R], items: Iterable[Any]) -> Iterator[R]:
        return self._pool.map(fn, items)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> ProcessExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def default_executor(workers: int) -> SerialExecutor | ProcessExecutor:
    """``workers <= 1``: :class:`SerialExecutor`; else a :class:`ProcessExecutor`."""
    return SerialExecutor() if workers <= 1 else ProcessExecutor(workers)
