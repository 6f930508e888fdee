"""Where independent jobs run: a local process pool, or Ray tasks on a (local or remote) cluster.

A backend maps a picklable module-level function over jobs and yields the results as they
finish (any order). ``generate`` runs one job per episode, ``eval-shield`` one per cell. Jobs
write their own files, atomically, under the run's output folder, so on a Ray cluster that
folder must be a path every node can reach (a shared file system; on one machine any folder
is); :func:`require_dir` makes a job fail loudly on a node where it is missing instead of
writing files nobody will read. A killed run leaves only whole files, and a rerun skips them.

- ``local``: ``workers`` processes (``multiprocessing``, fork or spawn); with one worker the
  jobs run in this process, one after the other.
- ``ray``: one Ray task (1 CPU) per job, at most ``workers`` in flight (default: every CPU of
  the cluster); a task whose worker dies is retried (``retries``). Without an address a local
  Ray is started with ``workers`` CPUs and shut down afterwards; ``address`` ("auto", or
  "HOST:6379" of a running head node) joins an existing cluster and leaves it running. Needs
  the optional extra: ``pip install -e ".[distributed]"``.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any, Protocol

BACKENDS = ("local", "ray")


class Backend(Protocol):
    """Runs jobs; ``workers``: how many run at once."""

    workers: int

    def map_unordered(self, fn: Callable[[Any], Any], jobs: Iterable[Any]) -> Iterator[Any]:
        """``fn(job)`` for every job, yielded as each finishes."""

    def close(self) -> None:
        """Release the processes or the Ray connection this backend started."""


class LocalBackend:
    """``workers`` local processes started with ``start_method`` ("fork" or "spawn"), each
    running ``initializer()`` first; one worker runs the jobs in this process."""

    def __init__(self, workers: int = 1, start_method: str = "spawn",
                 initializer: Callable[[], None] | None = None) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers, self.start_method, self.initializer = workers, start_method, initializer

    def map_unordered(self, fn: Callable[[Any], Any], jobs: Iterable[Any]) -> Iterator[Any]:
        if self.workers == 1:
            yield from map(fn, jobs)
            return
        context = mp.get_context(self.start_method)
        with context.Pool(self.workers, initializer=self.initializer) as pool:
            yield from pool.imap_unordered(fn, jobs)

    def close(self) -> None:
        pass


def _import_ray():
    try:
        import ray
    except ImportError as err:
        raise ValueError('--backend ray needs Ray, an optional extra: pip install -e '
                         '".[distributed]"') from err
    return ray


class RayBackend:
    """Ray tasks of 1 CPU each, at most ``workers`` in flight (None: the cluster's CPUs)."""

    def __init__(self, workers: int | None = None, address: str | None = None,
                 retries: int = 3) -> None:
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        ray = self._ray = _import_ray()
        self._started = not ray.is_initialized()
        if self._started:
            ray.init(address=address, num_cpus=workers if address is None else None,
                     include_dashboard=False, logging_level="ERROR")
        self.workers = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.retries = retries

    def map_unordered(self, fn: Callable[[Any], Any], jobs: Iterable[Any]) -> Iterator[Any]:
        ray = self._ray
        task = ray.remote(num_cpus=1, max_retries=self.retries)(fn)
        todo, pending = iter(jobs), []
        try:
            while True:
                pending += [task.remote(job) for job in _take(todo, self.workers - len(pending))]
                if not pending:
                    return
                done, pending = ray.wait(pending, num_returns=1)
                yield ray.get(done[0])
        finally:
            for ref in pending:  # an abandoned or failed map stops its other tasks
                ray.cancel(ref, force=True)

    def close(self) -> None:
        if self._started:
            self._ray.shutdown()


def _take(items: Iterator[Any], n: int) -> list[Any]:
    return [item for _, item in zip(range(n), items, strict=False)]


def make_backend(name: str = "local", workers: int | None = 1, address: str | None = None,
                 **local: Any) -> Backend:
    """The backend ``name`` ("local" or "ray") with ``workers`` (for Ray None = every CPU of
    the cluster) and, for Ray, the cluster ``address``; ``local``: LocalBackend's options."""
    if name == "local":
        if address is not None:
            raise ValueError("--ray-address applies to --backend ray only")
        return LocalBackend(1 if workers is None else workers, **local)
    if name == "ray":
        return RayBackend(workers, address)
    raise ValueError(f"backend must be one of {BACKENDS}, got {name!r}")


def require_dir(path: str) -> None:
    """FileNotFoundError if folder ``path`` (made by the driver) is missing on this node."""
    if not os.path.isdir(path):
        raise FileNotFoundError(f"output folder {path} does not exist on node {os.uname()[1]}: "
                                "jobs write their files there, so on a cluster it must be a "
                                "shared path every node can reach")
