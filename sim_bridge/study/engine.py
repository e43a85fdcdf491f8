"""Where a study's runs execute: worker processes here, or an existing Dask cluster.

Both engines take the same list of tasks, argument tuples for one module-level function,
and return the results in task order, whatever order the runs finish in. A run is seeded,
so the results are the same on either engine and with any number of workers.

``LocalEngine(jobs)`` is a spawn-context process pool on this machine. ``DaskEngine(address)``
connects to the scheduler of a running Dask cluster (``--cluster tcp://host:port``); its
workers need this project importable at the same version, since tasks name their
function by module.

Why Dask rather than Ray, for this much: dask and distributed are pure-Python wheels from
pip (what they need compiled, psutil, msgpack, tornado and PyYAML, comes as small binary
wheels); a test can start a ``LocalCluster`` in-process, bound to 127.0.0.1 with no
dashboard; ``Client.submit`` returns futures much like those of the ``concurrent.futures``
pool the local engine uses; and Optuna's ``DaskStorage`` (now in the optuna-integration
package) is there should trials themselves ever have to run on the cluster. Ray's wheels
carry tens of megabytes of compiled binaries, and a Ray cluster runs processes of its own
(the GCS on the head node, a raylet with its shared-memory object store on every node):
more than fanning out seeded runs needs.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import os
import signal
from abc import ABC, abstractmethod
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from types import TracebackType
from typing import Any, Self

from protocol.errors import InputError

CONNECT_TIMEOUT_S = 3.0  # how long a --cluster address has to answer as a Dask scheduler

Progress = Callable[[], None]


class Engine(ABC):
    """Runs ``fn(*task)`` for every task; a context manager that frees what it holds."""

    @property
    @abstractmethod
    def workers(self) -> int:
        """How many runs can execute at once."""

    @abstractmethod
    def describe(self) -> str:
        """Where the runs execute, for a summary line: "4 local worker processes"."""

    @abstractmethod
    def map(
        self, fn: Callable[..., Any], tasks: list[tuple], progress: Progress | None = None
    ) -> list:
        """``[fn(*t) for t in tasks]``, in task order, computed by the workers; ``progress``
        is called once per finished task. The first failed task raises its exception,
        after the tasks not yet started are cancelled."""

    @abstractmethod
    def close(self) -> None:
        """Free the workers or the connection; the engine is unusable after."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class LocalEngine(Engine):
    """A pool of ``jobs`` worker processes on this machine (spawned, never forked: the
    parent may hold threads). Workers ignore SIGINT, so Ctrl-C reaches only the parent,
    which cancels what has not started and waits for the runs under way. The pool starts
    on the first ``map`` and serves every later one."""

    def __init__(self, jobs: int) -> None:
        if jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {jobs}")
        self.jobs = jobs
        self._pool: ProcessPoolExecutor | None = None

    @property
    def workers(self) -> int:
        return self.jobs

    def describe(self) -> str:
        return f"{self.jobs} local worker process{'es' if self.jobs != 1 else ''}"

    def map(
        self, fn: Callable[..., Any], tasks: list[tuple], progress: Progress | None = None
    ) -> list:
        if not tasks:
            return []
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self.jobs,  # started as tasks arrive, up to this many
                mp_context=multiprocessing.get_context("spawn"),
                initializer=signal.signal,
                initargs=(signal.SIGINT, signal.SIG_IGN),
            )
        futures: list[Future] = [self._pool.submit(fn, *task) for task in tasks]
        try:
            for fut in as_completed(futures):
                fut.result()  # a failed run raises here, before the rest are waited for
                if progress is not None:
                    progress()
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
        return [fut.result() for fut in futures]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None


class DaskEngine(Engine):
    """The workers of a running Dask cluster, through its scheduler at ``address``
    (``tcp://host:port``). An address where no scheduler answers within
    ``connect_timeout_s`` raises InputError naming ``--cluster``."""

    def __init__(self, address: str, *, connect_timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        self.address = address
        _check_scheduler(address, connect_timeout_s)
        from distributed import Client  # here: the local engine never pays for the import

        try:
            self._client: Any = Client(
                address, timeout=max(connect_timeout_s, 10.0), set_as_default=False
            )
        except Exception as exc:  # it answered the probe a moment ago: say what changed
            raise _cluster_error(address, f"cannot connect a client ({_one_line(exc)})") from None

    @property
    def workers(self) -> int:
        return sum(self._client.nthreads().values())

    def describe(self) -> str:
        n = self.workers
        return f"the Dask cluster at {self.address} ({n} worker thread{'s' if n != 1 else ''})"

    def map(
        self, fn: Callable[..., Any], tasks: list[tuple], progress: Progress | None = None
    ) -> list:
        from distributed import as_completed as dask_completed

        if not tasks:
            return []
        # pure=False: every task is its own run, even two with equal arguments
        futures = [self._client.submit(fn, *task, pure=False) for task in tasks]
        try:
            for fut in dask_completed(futures, loop=self._client.loop):
                if fut.status != "finished":
                    fut.result()  # raises the run's exception (or the cancellation)
                if progress is not None:
                    progress()
            return self._client.gather(futures)
        except BaseException:
            self._client.cancel(futures)
            raise

    def close(self) -> None:
        self._client.close()  # the cluster itself keeps running: it is not ours


def make_engine(cluster: str | None, jobs: int) -> Engine:
    """The Dask cluster at ``cluster`` when one is named (``jobs`` then means nothing: the
    cluster has its own workers), else ``jobs`` local worker processes (below 1: as many
    as this machine has CPUs)."""
    if cluster is None:
        return LocalEngine(jobs if jobs >= 1 else os.cpu_count() or 1)
    return DaskEngine(cluster)


def _check_scheduler(address: str, timeout_s: float) -> None:
    """Ask ``address`` who it is, within ``timeout_s`` in all: ``Client`` alone would wait
    without end on a peer that accepts the connection and never speaks."""
    from distributed.core import rpc

    async def identity() -> dict:
        async with rpc(address, timeout=timeout_s) as remote:
            return await remote.identity()  # a worker's takes no arguments

    async def bounded() -> dict:
        return await asyncio.wait_for(identity(), timeout_s)

    try:  # on a thread of its own: asyncio.run refuses a thread whose loop is running
        with ThreadPoolExecutor(1) as probe:
            info = probe.submit(asyncio.run, bounded()).result()
    except OSError as exc:  # TimeoutError among them
        reason = f"no Dask scheduler answered within {timeout_s:g} s"
        if not isinstance(exc, TimeoutError) and not str(exc).startswith("Timed out"):
            reason = f"no Dask scheduler answered ({_one_line(exc)})"  # e.g. a reset
        raise _cluster_error(address, reason) from None
    except ValueError as exc:
        reason = f"not an address of a Dask scheduler, tcp://host:port ({_one_line(exc)})"
        raise _cluster_error(address, reason) from None
    except Exception as exc:  # something answered, in another protocol
        reason = f"what answered is not a Dask scheduler ({_one_line(exc)})"
        raise _cluster_error(address, reason) from None
    kind = info.get("type") if isinstance(info, dict) else None
    if kind != "Scheduler":
        reason = f"that is a Dask {kind or 'server'}, not the cluster's scheduler"
        raise _cluster_error(address, reason)


def _cluster_error(address: str, reason: str) -> InputError:
    return InputError(f"--cluster {address}: {reason}")


def _one_line(exc: BaseException, limit: int = 160) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."
