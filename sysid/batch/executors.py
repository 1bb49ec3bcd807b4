"""Where tasks run: a pool of local processes, or an existing dask.distributed cluster.

Both take a task function and plain-data arguments and return futures of a `TaskOutcome` (a
picklable record of plain data): a task's failure becomes a value (`guarded`), so one bad log
never stops the batch. The workers are the
parallelism, so each one runs torch and the BLAS libraries on one thread.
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

from sysid.batch.config import PipelineError
from sysid.errors import SysidError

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
    """Tasks sent to an existing dask.distributed scheduler (connecting within `timeout_s`)."""

    def __init__(self, address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        try:
            import distributed
        except ImportError as err:
            raise PipelineError(
                f'a scheduler ({address}) needs dask.distributed: pip install "dask[distributed]"'
            ) from err
        self._distributed = distributed
        try:
            self.client = distributed.Client(address, timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError) as err:
            raise PipelineError(
                f"cannot reach the Dask scheduler at {address} within {timeout_s:g} s ({err}); "
                f"start one (`dask scheduler`), check the address, or leave out --scheduler "
                f"and {SCHEDULER_ENV} to run on local processes"
            ) from err

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        return self.client.submit(guarded, fn, *args, pure=False)

    def as_completed(self, futures: Sequence[Any]) -> Iterator[Any]:
        return iter(self._distributed.as_completed(list(futures), loop=self.client.loop))

    def close(self) -> None:
        self.client.close()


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
        return TaskOutcome(ok=False, error=f"task lost: {type(err).__name__}: {err}")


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
    """
    address = scheduler or os.environ.get(SCHEDULER_ENV) or None
    if workers is not None and workers < 1:
        raise PipelineError(f"workers must be at least 1, not {workers}")
    if address:
        return DaskExecutor(address)
    return LocalExecutor(workers or default_workers())
