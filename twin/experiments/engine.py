"""The parallel-run engine of ``twin sweep`` and ``twin faults``: picklable tasks in, one result row each out.

A `Batch` names what runs: its tasks (picklable), the task function (``run(task) -> row``, module-level so
worker processes and Dask pickle it by reference), each task's stable key, and the row of a task that gave
none (``failed(task, error, wall_time) -> row``: an exception in the task function, a worker that died
`MAX_ATTEMPTS` times under it, a task Dask gave up on). The failure of one task is its failed row, never
the end of the batch. `run_batch` runs a batch

- in this process (``inline``),
- on worker processes that import the stack once, each fed one task at a time over its own pipe (a killed
  worker's task is started again on a fresh worker), forked from a fork server on Linux (`_context`),
- or on Dask: a `distributed.LocalCluster` of single-threaded processes on 127.0.0.1, or the scheduler at
  an address (its workers need ``twin`` importable).

The rows are the same on every engine. ``Batch.reuse_models``: a worker's runs of the same robot share one
compiled model (`twin.robot.sim.reusing_models`; the same physics bit for bit).

`run_journalled` adds the journal: each row is appended to a JSON-lines file as it finishes (flushed and
synced), a rerun with the same journal skips the tasks whose rows are in it, a progress bar shows on a
terminal and stays quiet in CI (`twin.progress`), and Ctrl-C or SIGTERM ends the batch keeping every row
recorded (`Outcome.interrupted`, for the caller to write its files and re-raise or report).
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

Row = dict[str, Any]
OnRow = Callable[[Row], None]

MAX_ATTEMPTS = 3
"""Times a task is started before a worker dying under it counts as the task's failure."""
WORKER_IMPORTS = (
    "twin.experiments.record",
    "twin.robot.sim",
    "twin.robot.plants",
    "twin.control.mpc",
    "twin.control.pid",
    "twin.planning",
)
"""What a worker imports before its first task."""
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""One BLAS thread per worker (the workers are the parallelism; Dask's nanny sets the same)."""


@dataclass(frozen=True)
class Batch:
    """What to run.

    Attributes:
        tasks: The tasks (picklable), in plan order.
        run: ``run(task) -> row``, a module-level function.
        key: ``key(task) -> str``, stable across processes and reruns (called in this process only).
        failed: ``failed(task, error, wall_time) -> row`` of a task that gave no row (module-level).
        reuse_models: Share compiled models between a worker's runs of the same robot.
    """

    tasks: Sequence[Any]
    run: Callable[[Any], Row]
    key: Callable[[Any], str]
    failed: Callable[[Any, str, float | None], Row]
    reuse_models: bool = True


@dataclass(frozen=True)
class _Job:
    """One task as it travels to a worker."""

    key: str
    task: Any
    run: Callable[[Any], Row]
    failed: Callable[[Any, str, float | None], Row]
    reuse_models: bool


def one_line(e: BaseException) -> str:
    """``Type: message`` on one line."""
    return " ".join(f"{type(e).__name__}: {e}".split())


def run_job(job: _Job) -> Row:
    """Run one job where it is (a worker, Dask, this process); an exception in the task is its failed row."""
    from twin.robot.sim import reusing_models

    t0 = time.perf_counter()
    try:
        with reusing_models() if job.reuse_models else contextlib.nullcontext():
            return job.run(job.task)
    except Exception as e:  # one failing task is recorded, never stops the batch
        return job.failed(job.task, one_line(e), time.perf_counter() - t0)


def _jobs(batch: Batch) -> list[_Job]:
    return [_Job(batch.key(t), t, batch.run, batch.failed, batch.reuse_models) for t in batch.tasks]


def run_batch(
    batch: Batch,
    on_row: OnRow,
    *,
    workers: int = 1,
    dask: bool = False,
    scheduler: str | None = None,
    inline: bool = False,
) -> int:
    """Run every task of ``batch``, handing each row to ``on_row`` as it finishes (in finishing order):
    in this process (``inline``), on Dask (``dask``: a local cluster of ``workers``; ``scheduler``: at that
    address), else on ``workers`` local processes. Returns the tasks started again after their worker died
    (local workers; Dask re-runs lost tasks itself and does not say)."""
    jobs = _jobs(batch)
    if not jobs:
        return 0
    if inline:
        for job in jobs:
            on_row(run_job(job))
        return 0
    if dask or scheduler is not None:
        return run_dask(jobs, on_row, workers=workers, scheduler=scheduler)
    return run_local(jobs, workers, on_row)


# ---------------------------------------------------------------------------------- local workers
def _worker_main(conn: Any) -> None:
    """A worker process: import the stack once, then run the jobs sent over ``conn`` until None."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C and SIGTERM are the parent's to handle
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    import importlib

    for name in WORKER_IMPORTS:  # already there when forked from the fork server
        importlib.import_module(name)

    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        conn.send(run_job(job))


class _Slot:
    """One worker process and the job it holds."""

    def __init__(self, ctx: Any) -> None:
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child,), daemon=True)
        self.proc.start()
        child.close()
        self.job: _Job | None = None

    def close(self, timeout: float = 2.0) -> None:
        """End the worker: an idle one is told to stop, a busy one (its run is lost either way) killed."""
        if self.job is None:
            with contextlib.suppress(OSError, ValueError):
                self.conn.send(None)
            self.proc.join(timeout)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(timeout)
        self.conn.close()


def _context() -> Any:
    """Where workers come from: a fork server that has imported the stack once (Linux), so a new or
    replacement worker starts in milliseconds; elsewhere a fresh interpreter per worker."""
    import multiprocessing as mp

    if "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    from multiprocessing import forkserver

    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(list(WORKER_IMPORTS))
    saved = {k: os.environ.get(k) for k in WORKER_ENV}
    os.environ.update(WORKER_ENV)  # read by the fork server's numpy at its import, then restored here
    try:
        forkserver.ensure_running()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return ctx


def _collect(slot: _Slot, ready: set[Any]) -> Row | None:
    """The row ``slot``'s worker sent, if it sent one."""
    if slot.job is None or not (slot.conn in ready or slot.proc.sentinel in ready) or not slot.conn.poll():
        return None
    try:
        return slot.conn.recv()
    except (EOFError, OSError):
        return None


def run_local(jobs: Sequence[_Job], workers: int, on_row: OnRow) -> int:
    """Run ``jobs`` on ``workers`` processes (each imports the stack once); returns the retries.

    Each worker holds one job at a time. A worker that dies (killed, crashed) is replaced and its job
    started again, at most `MAX_ATTEMPTS` times in all, then recorded as failed.
    """
    from multiprocessing.connection import wait

    ctx = _context()
    pending = deque(jobs)
    attempts: dict[str, int] = {}
    retries = 0
    slots = [_Slot(ctx) for _ in range(min(workers, len(jobs)))]
    try:
        while pending or any(s.job is not None for s in slots):
            for s in slots:
                if s.job is None and pending:
                    s.job = pending.popleft()
                    attempts[s.job.key] = attempts.get(s.job.key, 0) + 1
                    s.conn.send(s.job)
            busy = [s for s in slots if s.job is not None]
            ready = set(wait([s.conn for s in busy] + [s.proc.sentinel for s in slots]))
            alive = []
            for s in slots:
                row = _collect(s, ready)
                if row is not None:
                    s.job = None
                    on_row(row)
                if s.proc.sentinel not in ready and s.proc.is_alive():
                    alive.append(s)
                    continue
                s.proc.join()
                if s.job is not None:
                    job, s.job = s.job, None
                    if attempts[job.key] >= MAX_ATTEMPTS:
                        code = s.proc.exitcode
                        error = f"the worker running it died {MAX_ATTEMPTS} times (last exit code {code})"
                        on_row(job.failed(job.task, error, None))
                    else:
                        retries += 1
                        pending.appendleft(job)
                s.conn.close()
                if pending:
                    alive.append(_Slot(ctx))
            slots = alive
    finally:
        for s in slots:
            s.close()
    return retries


# ------------------------------------------------------------------------------------------- Dask
def _dask_client(workers: int, scheduler: str | None) -> tuple[Any, Any]:
    """(client, the local cluster or None): a `distributed.LocalCluster` or the scheduler at an address."""
    import logging

    from distributed import Client, LocalCluster

    from twin.errors import ConfigError

    if scheduler is not None:
        try:
            return Client(scheduler, timeout=10), None
        except (OSError, TimeoutError, ValueError) as e:
            raise ConfigError(f"--scheduler {scheduler!r}: cannot connect ({e})") from None
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=logging.ERROR,
    )
    try:
        return Client(cluster), cluster
    except BaseException:
        cluster.close()
        raise


def run_dask(jobs: Sequence[_Job], on_row: OnRow, *, workers: int, scheduler: str | None = None) -> int:
    """Run ``jobs`` on Dask: at ``scheduler`` (``tcp://HOST:PORT``) or a `distributed.LocalCluster` of
    ``workers`` single-threaded processes on 127.0.0.1. Dask re-runs a lost worker's tasks itself; a task
    it gives up on (``KilledWorker``) is recorded as failed. Returns 0 (Dask does not report retries)."""
    import uuid

    from distributed import as_completed

    client, cluster = _dask_client(workers, scheduler)
    token = uuid.uuid4().hex[:8]
    futures = {}
    try:
        for job in jobs:
            futures[client.submit(run_job, job, key=f"twin-run-{job.key}-{token}", pure=False)] = job
        for fut in as_completed(futures):
            try:
                row = fut.result()
            except Exception as e:  # KilledWorker, a lost scheduler, ...
                job = futures[fut]
                row = job.failed(job.task, f"dask: {one_line(e)}", None)
            on_row(row)
    finally:
        with contextlib.suppress(Exception):
            client.cancel(list(futures))
        client.close()
        if cluster is not None:
            cluster.close()
    return 0


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


# ---------------------------------------------------------------------------------------- journal
def _run_column(row: Mapping[str, Any]) -> Any:
    return row.get("run")


def load_journal(path: Path, key: Callable[[Mapping[str, Any]], Any] = _run_column) -> dict[str, Row]:
    """Rows by key (default: their ``run`` column) from a JSON-lines journal (later lines win; unreadable
    lines, e.g. a partial last line after a kill, and rows without a key are skipped)."""
    rows: dict[str, Row] = {}
    if not path.is_file():
        return rows
    with path.open(encoding="utf-8") as f:
        for line in f:
            try:
                row = json.loads(line)
                k = key(row) if isinstance(row, dict) else None
            except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                continue
            if isinstance(k, str):
                rows[k] = row
    return rows


class Journal:
    """Appends rows to a JSON-lines file, one flushed and synced line per finished task."""

    def __init__(self, path: Path) -> None:
        self.path = path
        needs_newline = path.is_file() and path.stat().st_size > 0 and not path.read_bytes().endswith(b"\n")
        self.f = path.open("a", encoding="utf-8")
        if needs_newline:  # a partial line from a killed batch stays a line of its own
            self.f.write("\n")

    def write(self, row: Mapping[str, Any]) -> None:
        self.f.write(json.dumps(row, default=str) + "\n")
        self.f.flush()
        os.fsync(self.f.fileno())

    def close(self) -> None:
        self.f.close()


@dataclass
class Outcome:
    """What `run_journalled` did.

    Attributes:
        rows: Every finished row of the plan by task key: found in the journal, then those of this call.
        skipped: Tasks of the plan found finished in the journal and not run again.
        ran: Rows recorded by this call.
        retried: Tasks started again after their worker died (local workers).
        wall: Wall time of this call [s].
        interrupted: The Ctrl-C or SIGTERM (`twin.interrupts.Terminated`) that ended the batch, or None.
    """

    rows: dict[str, Row] = field(default_factory=dict)
    skipped: int = 0
    ran: int = 0
    retried: int = 0
    wall: float = 0.0
    interrupted: KeyboardInterrupt | None = None

    def ordered(self, keys: Sequence[str]) -> list[Row]:
        """The finished rows of ``keys`` (the plan's task keys), in that order."""
        return [self.rows[k] for k in keys if k in self.rows]


def _failed_count(rows: Mapping[str, Row]) -> int:
    return sum(1 for r in rows.values() if r.get("failed") or r.get("error"))


def run_journalled(
    batch: Batch,
    journal: Path | None,
    *,
    row_key: Callable[[Mapping[str, Any]], Any] = _run_column,
    redo: Callable[[Row], bool] | None = None,
    progress: str | None = None,
    on_row: OnRow | None = None,
    **engine: Any,
) -> Outcome:
    """`run_batch` the tasks of ``batch`` whose rows are not in ``journal`` (read with ``row_key``, the
    key of a row; a journalled row for which ``redo`` is true runs again), appending each new row to it as
    it finishes (None: no journal); ``engine``: `run_batch`'s options. ``progress``: a bar with this
    title (shown on a terminal only). ``on_row`` sees each new row after it is journalled. Ctrl-C or
    SIGTERM stops the batch: the rows recorded are kept and the interrupt is in `Outcome.interrupted`,
    not raised."""
    keys = [batch.key(t) for t in batch.tasks]
    plan = set(keys)
    done = load_journal(journal, row_key) if journal is not None else {}
    out = Outcome({k: r for k, r in done.items() if k in plan and not (redo is not None and redo(r))})
    todo = {}
    for k, t in zip(keys, batch.tasks, strict=True):
        if k not in out.rows:
            todo.setdefault(k, t)  # a task given twice runs once
    out.skipped = sum(1 for k in keys if k in out.rows)
    t0 = time.perf_counter()
    log = Journal(journal) if journal is not None else None
    bar = None
    if progress is not None and todo:
        from twin.progress import progress as progress_bar

        bar = progress_bar(len(todo), progress, unit="run")

    def record(row: Row) -> None:
        k = row_key(row)
        if k in out.rows:  # a task reported twice (e.g. Dask re-ran a finished one): keep the first
            return
        # the caller's table is built from `out.rows`, a rerun from the journal: a Ctrl-C between the two
        # lines leaves the row in the table and out of the journal (run again later), never the other way
        out.rows[k] = row
        if log is not None:
            log.write(row)
        out.ran += 1
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"{_failed_count(out.rows)} failed")
        if on_row is not None:
            on_row(row)

    try:
        out.retried = run_batch(replace(batch, tasks=list(todo.values())), record, **engine)
    except KeyboardInterrupt as e:
        out.interrupted = e
    finally:
        if log is not None:
            log.close()
        if bar is not None:
            bar.close()
        out.wall = time.perf_counter() - t0
    return out
