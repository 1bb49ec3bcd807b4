"""A Dask cluster started the way users start one: ``dask scheduler`` and ``dask worker``.

Shared by the cluster tests (tests/batch/test_cluster.py) and the batch benchmark
(bench/batch.py). Every process listens on 127.0.0.1 only; the scheduler picks a free port and
writes it to its scheduler file. Every wait is bounded, and `CliCluster.stop` always ends the
processes it started (terminate, then kill after a timeout).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

START_TIMEOUT_S = 120.0  # generous: a loaded 2-core machine imports numpy and torch slowly
STOP_TIMEOUT_S = 30.0
REPO = Path(__file__).resolve().parents[2]


def _drain(stream: IO[str], log: Path, pattern: str, seen: threading.Event) -> None:
    """Copy a process's output to `log`; set `seen` at `pattern` and when the output ends."""
    with open(log, "w") as out:
        for line in stream:
            out.write(line)
            out.flush()
            if pattern in line:
                seen.set()
    seen.set()  # the process closed its output (it ended): the waiter checks poll()


class CliCluster:
    """A scheduler and `workers` worker processes (one thread each, under a nanny).

    Parameters
    ----------
    folder
        Where the scheduler file, the processes' logs and the workers' scratch space go.
    workers
        Worker processes to start.
    worker_env
        Environment variables for the workers only (a test hook), on top of this process's.
    """

    def __init__(
        self, folder: Path, workers: int = 2, worker_env: Mapping[str, str] | None = None
    ) -> None:
        self.folder = folder
        self.n_workers = workers
        self.worker_env = dict(worker_env or {})
        self.scheduler_file = folder / "scheduler.json"
        self.procs: list[subprocess.Popen[str]] = []
        self.scheduler: subprocess.Popen[str] | None = None
        self.address = ""

    def _env(self, extra: Mapping[str, str] | None = None) -> dict[str, str]:
        # The processes import this checkout, not another installed copy of sysid.
        path = os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p)
        return {**os.environ, "PYTHONPATH": path, **(extra or {})}

    def _spawn(self, name: str, args: list[str], env: dict[str, str], pattern: str) -> Any:
        proc = subprocess.Popen(
            [sys.executable, "-m", *args],
            env=env,
            cwd=self.folder,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,  # its own process group: stop() can end its children too
        )
        self.procs.append(proc)
        seen = threading.Event()
        log = self.folder / f"{name}.log"
        assert proc.stdout is not None
        threading.Thread(target=_drain, args=(proc.stdout, log, pattern, seen), daemon=True).start()
        return proc, seen, log

    def start(self) -> str:
        """Start the scheduler, then the workers; wait until all are connected.

        Returns
        -------
        str
            The scheduler's address (``tcp://127.0.0.1:<port>``).
        """
        import distributed

        self.folder.mkdir(parents=True, exist_ok=True)
        self.scheduler, seen, log = self._spawn(
            "scheduler",
            [
                "distributed.cli.dask_scheduler",
                "--host", "127.0.0.1",
                "--port", "0",
                "--no-dashboard",
                "--scheduler-file", str(self.scheduler_file),
            ],
            self._env(),
            "Scheduler at:",
        )  # fmt: skip
        if not seen.wait(START_TIMEOUT_S) or self.scheduler.poll() is not None:
            raise RuntimeError(f"dask scheduler did not start; see {log}:\n{log.read_text()}")
        for i in range(self.n_workers):
            self._spawn(
                f"worker-{i}",
                [
                    "distributed.cli.dask_worker",
                    "--scheduler-file", str(self.scheduler_file),
                    "--host", "127.0.0.1",
                    "--nworkers", "1",
                    "--nthreads", "1",
                    "--no-dashboard",
                    "--death-timeout", "60",  # a worker whose scheduler is gone ends itself
                    "--local-directory", str(self.folder / f"worker-{i}"),
                ],
                self._env(self.worker_env),
                "Starting established connection",
            )  # fmt: skip
        # The file is written right after the scheduler logs its address.
        with distributed.Client(
            scheduler_file=str(self.scheduler_file), timeout=START_TIMEOUT_S
        ) as client:
            client.wait_for_workers(self.n_workers, timeout=START_TIMEOUT_S)
        self.address = json.loads(self.scheduler_file.read_text())["address"]
        return self.address

    def stop_scheduler(self) -> None:
        """End the scheduler process (and wait for it), leaving the workers."""
        if self.scheduler is not None:
            _end(self.scheduler)

    def stop(self) -> None:
        """End every process started, workers first; bounded waits, kill on timeout."""
        for proc in reversed(self.procs):
            _end(proc)


def _end(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is not None:
        return
    proc.terminate()  # the nanny closes its worker; the scheduler removes its file
    try:
        proc.wait(STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # this process's own group, started by us
        proc.wait(STOP_TIMEOUT_S)


@contextmanager
def cli_cluster(
    folder: Path, workers: int = 2, worker_env: Mapping[str, str] | None = None
) -> Iterator[CliCluster]:
    """A started `CliCluster`, stopped on exit whatever happened.

    Parameters
    ----------
    folder, workers, worker_env
        As for `CliCluster`.
    """
    cluster = CliCluster(folder, workers, worker_env)
    try:
        cluster.start()
        yield cluster
    finally:
        cluster.stop()
