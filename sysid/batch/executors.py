"""Where tasks run: a pool of local processes, or an existing dask.distributed cluster.

Both take a task function and plain-data arguments and return futures of a `TaskOutcome` (a
picklable record of plain data): a task's failure becomes a value (`guarded`), so one bad log
never stops the batch. The workers are the
parallelism, so each one runs torch and the BLAS libraries on one thread.

On a cluster, a task whose worker dies is run again on another worker by the scheduler (up to
``distributed.scheduler.allowed-failures`` times, then it is a failed step); the tasks write
their outputs by rename (`sysid.atomic`), so a lost task leaves no partial output in place. A
scheduler that goes away is a `SchedulerLostError`, workers of another sysid version a
`WorkerVersionError` at connect time.
"""

from __future__ import annotations

import os
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures import as_completed as _futures_as_completed
from dataclasses import dataclass
from typing import Any, Protocol

from sysid.batch.config import PipelineError, SchedulerLostError, WorkerVersionError
from sysid.errors import SysidError
from sysid.progress import ProgressEvent

SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
CONNECT_TIMEOUT_S = 5.0
THREAD_ENV_VARS = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
)


class Executor(Protocol):
    """What the run needs of an executor."""

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any: ...

    def as_completed(self, futures: Sequence[Any]) -> Iterator[Any]: ...

    def describe(self) -> ProgressEvent: ...

    def close(self) -> None: ...


def limit_threads() -> None:
    """One thread per worker for torch and the BLAS libraries: the workers are the parallelism."""
    for var in THREAD_ENV_VARS:
        os.environ[var] = "1"
    try:  # BLAS already loaded (a Dask worker): limit it in place where threadpoolctl is there
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:
        pass
    import torch

    if torch.get_num_threads() != 1:
        torch.set_num_threads(1)


def _worker_init() -> None:
    for var in THREAD_ENV_VARS:
        os.environ[var] = "1"
    limit_threads()


def error_message(err: BaseException) -> str:
    """A sysid error's own message; any other error prefixed with its type."""
    return f"{err}" if isinstance(err, SysidError) else f"{type(err).__name__}: {err}"


@dataclass(frozen=True)
class TaskOutcome:
    """What one task came to: its value, or its error. Module-level and of plain data, so
    that it pickles from a spawned process or a Dask worker.

    Attributes
    ----------
    ok
        Whether the task returned.
    value
        Its return value (plain data) when ok, else None.
    error
        Its error message (`error_message`) when not ok, else None.
    traceback
        The last frames of the failure, where there was one.
    seconds
        The task's wall time (s); 0 for a lost task.
    """

    ok: bool
    value: Any = None
    error: str | None = None
    traceback: str | None = None
    seconds: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """``{"ok": True, "value", "seconds"}`` or ``{"ok": False, "error", "traceback",
        "seconds"}`` (no traceback where none was recorded)."""
        if self.ok:
            return {"ok": True, "value": self.value, "seconds": self.seconds}
        out: dict[str, Any] = {"ok": False, "error": self.error}
        if self.traceback is not None:
            out["traceback"] = self.traceback
        out["seconds"] = self.seconds
        return out

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> TaskOutcome:
        """An outcome from what `to_json` wrote.

        Parameters
        ----------
        record
            The outcome's JSON.
        """
        return cls(
            ok=bool(record["ok"]),
            value=record.get("value"),
            error=record.get("error"),
            traceback=record.get("traceback"),
            seconds=float(record.get("seconds", 0.0)),
        )


def guarded(fn: Callable[..., Any], *args: Any) -> TaskOutcome:
    """Run a task; its failure becomes a value, so one bad log never stops the batch.

    Parameters
    ----------
    fn
        The task (a module-level function of `sysid.batch.tasks`).
    *args
        Its arguments, plain data.

    Returns
    -------
    TaskOutcome
        The value, or the error and its traceback; and the task's wall time (s).
    """
    limit_threads()
    start = time.perf_counter()
    try:
        value = fn(*args)
    except Exception as err:  # noqa: BLE001 - recorded per task, the batch goes on
        return TaskOutcome(
            ok=False,
            error=error_message(err),
            traceback=traceback.format_exc(limit=8),
            seconds=time.perf_counter() - start,
        )
    return TaskOutcome(ok=True, value=value, seconds=time.perf_counter() - start)


class LocalExecutor:
    """A lazily started pool of spawned worker processes, one BLAS/OpenMP/torch thread each.

    The thread variables are set in this process's environment while the pool lives, so that
    each worker starts with them: BLAS reads them when numpy is first imported, which happens
    in a spawned worker before its initializer runs.
    """

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None
        self._saved_env: dict[str, str | None] = {}

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        if self._pool is None:
            import multiprocessing

            self._saved_env = {var: os.environ.get(var) for var in THREAD_ENV_VARS}
            os.environ.update({var: "1" for var in THREAD_ENV_VARS})
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_worker_init,
            )
        return self._pool.submit(guarded, fn, *args)

    def as_completed(self, futures: Sequence[Any]) -> Iterator[Any]:
        return _futures_as_completed(futures)

    def describe(self) -> ProgressEvent:
        """An ``info`` event: how many local processes run the tasks."""
        n = self.workers
        return ProgressEvent("workers", "local processes", "info", n, n, {"workers": n})

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
            for var, value in self._saved_env.items():
                if value is None:
                    os.environ.pop(var, None)
                else:
                    os.environ[var] = value


class DaskExecutor:
    """Tasks sent to an existing dask.distributed scheduler (connecting within `timeout_s`).

    At connect time every worker's sysid version is compared with this process's: a task
    pickles by reference to ``sysid.batch.tasks``, so a worker of another version would run
    other code than the client planned and cached for.
    """

    def __init__(self, address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        try:
            import distributed
        except ImportError as err:
            raise PipelineError(
                f'a scheduler ({address}) needs dask.distributed: pip install "dask[distributed]"'
            ) from err
        self._distributed = distributed
        self.address = address
        try:
            self.client = distributed.Client(address, timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError) as err:
            raise PipelineError(
                f"cannot reach the Dask scheduler at {address} within {timeout_s:g} s ({err}); "
                f"start one (`dask scheduler`), check the address, or leave out --scheduler "
                f"and {SCHEDULER_ENV} to run on local processes"
            ) from err
        try:
            self.versions = self._check_versions()
            self.threads = sum(self.client.nthreads().values())
        except BaseException:
            self.client.close()
            raise

    def _check_versions(self) -> dict[str, str | None]:
        """Worker address -> its sysid version (None: sysid does not import there)."""
        import sysid

        mine = sysid.__version__
        try:
            versions = self.client.run(_version_probe())
        except (OSError, TimeoutError) as err:
            raise self._lost(err) from err
        other = {addr: v for addr, v in sorted(versions.items()) if v != mine}
        if other:
            found = ", ".join(
                f"{addr}: {'no sysid' if v is None else 'sysid ' + v}" for addr, v in other.items()
            )
            raise WorkerVersionError(
                f"{len(other)} of the {len(versions)} Dask workers at {self.address} run "
                f"another sysid than this client's {mine} ({found}); install sysid {mine} in "
                "the workers' environment and restart them (`dask worker ...`), or leave out "
                "--scheduler to run on local processes"
            )
        return versions

    def _lost(self, err: BaseException | None = None) -> SchedulerLostError:
        cause = f" ({type(err).__name__}: {err})" if err is not None else ""
        return SchedulerLostError(
            f"lost the Dask scheduler at {self.address} mid-run{cause}; restart the scheduler "
            "and its workers and run the same command again: the steps that finished are "
            "cached and will not run again"
        )

    def _connected(self) -> bool:
        return self.client.status == "running"

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        return self.client.submit(guarded, fn, *args, pure=False)

    def as_completed(self, futures: Sequence[Any]) -> Iterator[Any]:
        """The futures as they finish; a `SchedulerLostError` once the scheduler is gone.

        A lost scheduler cancels every future (and may break the iteration itself), which
        would otherwise read as one "task lost" failure per step.
        """
        try:
            for future in self._distributed.as_completed(list(futures), loop=self.client.loop):
                if future.status == "cancelled" and not self._connected():
                    raise self._lost()
                yield future
        except SchedulerLostError:
            raise
        except Exception as err:
            if not self._connected():
                raise self._lost(err) from err
            raise

    def describe(self) -> ProgressEvent:
        """An ``info`` event: the scheduler's address, its workers and their threads."""
        n = len(self.versions)
        return ProgressEvent(
            "workers", self.address, "info", n, n, {"workers": n, "threads": self.threads}
        )

    def close(self) -> None:
        self.client.close()


def _version_probe() -> Callable[[], str | None]:
    """A function that returns the sysid version where it runs (None: no sysid there).

    Made inside a function so that cloudpickle sends it by value: a worker without sysid can
    still run it and say so.
    """

    def probe() -> str | None:
        try:
            import sysid
        except ImportError:
            return None
        return sysid.__version__

    return probe


def result_of(future: Any) -> TaskOutcome:
    """A finished future's `guarded` outcome; a lost task or dead worker is a failure too.

    Parameters
    ----------
    future
        A future of `Executor.submit`.
    """
    try:
        return future.result()
    except Exception as err:  # noqa: BLE001 - a worker that died, a lost task
        hint = ""
        if type(err).__name__ == "KilledWorker":  # its worker died each time it ran it
            hint = (
                "; the task's workers died while running it as many times as the scheduler's "
                "distributed.scheduler.allowed-failures allows (out of memory?)"
            )
        return TaskOutcome(ok=False, error=f"task lost: {type(err).__name__}: {err}{hint}")


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def make_executor(scheduler: str | None, workers: int | None) -> Executor:
    """A Dask executor for `scheduler` (or ``$DASK_SCHEDULER_ADDRESS``), else local processes.

    Raises
    ------
    PipelineError
        `workers` below 1, or a scheduler that cannot be reached.
    WorkerVersionError
        A scheduler whose workers run another sysid version than this process.
    """
    address = scheduler or os.environ.get(SCHEDULER_ENV) or None
    if workers is not None and workers < 1:
        raise PipelineError(f"workers must be at least 1, not {workers}")
    if address:
        return DaskExecutor(address)
    return LocalExecutor(workers or default_workers())
