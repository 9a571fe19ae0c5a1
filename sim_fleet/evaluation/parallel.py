"""Independent jobs of one evaluation in forked worker processes, results in job order.

The jobs are closures over a world that is expensive to build and to pickle (traffic, poses,
detections), so the workers are forked: each inherits the jobs as they are, and only the
results travel back, pickled. Where ``fork`` is not available, or one worker is asked for,
the jobs run here, one after the other; either way the results are the same.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import TypeVar

T = TypeVar("T")

_JOBS: Sequence[Callable[[], object]] = ()  # set in each forked worker by its initializer


def available_workers() -> int:
    """The CPUs this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def run_jobs(jobs: Sequence[Callable[[], T]], workers: int) -> list[T]:
    """``[job() for job in jobs]``, in up to ``workers`` forked processes."""
    workers = min(workers, len(jobs))
    if workers <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        return [job() for job in jobs]
    context = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_inherit,
                             initargs=(jobs,)) as pool:
        return list(pool.map(_run, range(len(jobs))))


def _inherit(jobs: Sequence[Callable[[], object]]) -> None:
    global _JOBS
    _JOBS = jobs


def _run(index: int) -> object:
    return _JOBS[index]()
