"""Sweeps: every run (objective, planner, world, seed) an independent task, one file per run.

Two executors run the same task function, :func:`run_config`, so a sweep gives the same
results on either:

* ``local`` (the default): a pool of spawned worker processes on this machine, one BLAS
  thread each. If a worker process dies (killed, out of memory), the pool breaks: the runs
  that had not started go to a fresh pool, and those that had are rerun one at a time, so a
  run that kills its worker alone :data:`MAX_ATTEMPTS` times is reported failed without
  taking the others down.
* ``dask``: a Dask cluster, either one started here (a ``LocalCluster`` of ``workers``
  single-threaded worker processes) or an existing one at ``scheduler`` (``tcp://host:8786``).
  The scheduler itself reschedules the tasks of a lost worker (``distributed.scheduler.
  allowed-failures``, 3 by default, then ``KilledWorker``).

Results travel back to this process, which writes each finished run atomically as
``DIR/<objective>_<planner>_<world>_seed<S>_<hash>.json``, so workers need no shared disk and
every run is written exactly once. ``<hash>`` is the start of the run hash
(:meth:`~evaluation.core.config.EpisodeConfig.run_hash`: every setting, the input files' contents,
the package version), so runs of different configurations never share a file. A rerun skips
runs whose file holds a valid result with the same hash, so a killed sweep resumes and loses
nothing; leftover temp files are removed first. A lock file keeps a second sweep out of the
folder while one runs. A
run that raises is reported and the others go on; a write that fails (a full disk) stops the
sweep with :class:`~evaluation.runs.results_io.OutputError`, leaving every finished file intact.
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import json
import logging
import multiprocessing
import os
from collections import Counter
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from .. import interrupt_taken
from ..core.config import EpisodeConfig
from .results_io import (TEMP_MARKER, OutputError, directory_lock, ensure_writable_dir, read_result,
                         write_json_atomic)
from .workers import report_start_then, worker_init

SINGLE_THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
EXECUTORS = ("local", "dask")
MAX_WORKERS = 64  # worker processes: each holds numpy, scipy and MuJoCo, 150 to 400 MB, so 64 fit in 24 GB
MAX_ATTEMPTS = 3  # local executor: runs whose worker died this often are reported failed
CONNECT_TIMEOUT_S = 10.0
STOP_TIMEOUT_S = 5.0  # local executor, interrupted: the longest wait for a worker, then for the pool's thread


class SweepError(RuntimeError):
    """A sweep that cannot start (an unreachable scheduler); the message is one line."""


@dataclass(frozen=True)
class SweepSummary:
    """What a sweep did: ``ran`` and ``skipped`` list run names; ``failed`` maps each run that
    failed, by its result name (its file's stem, ``<run name>_<hash>``: runs on different
    field files share a run name; the run name alone where its input file could not be read)
    to why, and ``ended_early`` each run whose episode stopped before the budget was spent (a
    flipped rover) to its status; those are results and are written.
    ``rerun_after_worker_died`` counts runs started again because their worker process died
    under them (local executor; Dask's scheduler does its own)."""

    ran: list[str]
    skipped: list[str]
    failed: dict[str, str]
    ended_early: dict[str, str] = field(default_factory=dict)
    rerun_after_worker_died: int = 0


def result_path(out_dir: Path, config: EpisodeConfig, run_hash: str | None = None) -> Path:
    """``DIR/<run_name>_<short run hash>.json``."""
    return Path(out_dir) / f"{config.result_name(run_hash)}.json"


def is_finished(out_dir: Path, config: EpisodeConfig, run_hash: str | None = None) -> bool:
    """Whether ``out_dir`` holds a valid result of this very run (same run hash)."""
    run_hash = run_hash or config.run_hash()
    data = read_result(result_path(out_dir, config, run_hash))
    return data is not None and data.get("run_hash") == run_hash


def run_config(config_dict: dict) -> dict:
    """The task of every executor: one episode's results for ``config_dict``."""
    from ..core.mission import run_episode

    return run_episode(EpisodeConfig.from_dict(config_dict))


class _Collector:
    """Writes finished runs as they arrive and keeps the tallies."""

    def __init__(self, out_dir: Path, total: int, show_progress: bool, hashes: dict):
        self.out_dir, self.hashes = out_dir, hashes
        self.ran, self.failed, self.ended_early = [], {}, {}
        from tqdm import tqdm

        self.bar = tqdm(total=total, desc="sweep", unit="run", disable=not show_progress)

    def finished(self, config: EpisodeConfig, result: dict) -> None:
        try:
            write_json_atomic(result_path(self.out_dir, config, self.hashes[config]), result)
        except OutputError as err:
            raise OutputError(f"{err}; the {len(self.ran)} results written by this sweep and every "
                              f"earlier one are intact: free space and rerun to resume") from None
        except ValueError as err:  # a result that is not JSON (a NaN): this run's failure only
            self.fail(config, f"its result cannot be written as JSON ({err})")
            return
        self.ran.append(config.run_name)
        if not result["status"].startswith("completed"):
            self.ended_early[self.name(config)] = result["status"]
        self.bar.update()

    def fail(self, config: EpisodeConfig, message: str) -> None:
        self.failed[self.name(config)] = message
        self.bar.update()

    def name(self, config: EpisodeConfig) -> str:
        """The key of a failed or early-ended run: its result name (its run name and hash: runs
        on different field files share a run name, and the file has this name), or its run
        name where it has no hash (an input file it cannot read)."""
        return config.result_name(self.hashes[config]) if config in self.hashes else config.run_name


def run_sweep(configs: list[EpisodeConfig], out_dir: Path, workers: int = 2,
              show_progress: bool = True, executor: str = "local",
              scheduler: str | None = None, task=run_config) -> SweepSummary:
    """Run every config not already finished in ``out_dir`` on ``executor``.

    ``task`` is the module-level function a worker calls with each config's dict
    (:func:`run_config`; the tests pass one that kills its worker for some runs).

    Raises:
        SweepError: the Dask scheduler cannot be reached.
        OutputError: ``out_dir`` cannot be written (checked first, and at every result).
    """
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; allowed: {', '.join(EXECUTORS)}")
    if scheduler is not None and executor != "dask":
        raise ValueError("a scheduler address needs the dask executor")
    out_dir = ensure_writable_dir(Path(out_dir))
    for leftover in out_dir.glob(f"*{TEMP_MARKER}*"):
        leftover.unlink(missing_ok=True)
    configs = [config.validate() for config in configs]
    same = Counter(json.dumps(c.to_dict(), sort_keys=True) for c in configs)
    if max(same.values(), default=1) > 1:
        twice = sorted({c.run_name for c in configs if same[json.dumps(c.to_dict(), sort_keys=True)] > 1})
        raise ValueError(f"a sweep runs each run once; given more than once: {', '.join(twice)}")
    with directory_lock(out_dir):
        hashes, unidentified = {}, {}
        for c in configs:
            try:
                hashes[c] = c.run_hash()
            except Exception as err:  # an input file gone or unreadable: this run fails alone
                unidentified[c] = _one_line(err)
        todo = [c for c in hashes if not is_finished(out_dir, c, hashes[c])]
        skipped = [c.run_name for c in hashes if c not in todo]
        collector = _Collector(out_dir, len(todo) + len(unidentified), show_progress, hashes)
        for config, why in unidentified.items():
            collector.fail(config, why)
        rerun = 0
        try:
            if todo:
                with _worker_environment():
                    if executor == "local":
                        rerun = _run_local(todo, workers, collector, task)
                    else:
                        _run_dask(todo, workers, scheduler, collector, task)
        finally:
            collector.bar.close()
    return SweepSummary(sorted(collector.ran), skipped, collector.failed, collector.ended_early, rerun)


@contextmanager
def _worker_environment():
    """Workers started in this block inherit one BLAS thread (bit-identical results) and,
    unless it is set already, Dask logging at warning level (a local cluster's workers would
    print a dozen INFO lines each)."""
    quiet = os.environ.get("DASK_LOGGING__DISTRIBUTED", "warning")
    settings = {**SINGLE_THREAD_ENV, "DASK_LOGGING__DISTRIBUTED": quiet}
    saved = {k: os.environ.get(k) for k in settings}
    os.environ.update(settings)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _run_local(todo: list[EpisodeConfig], workers: int, collector: _Collector, task) -> int:
    """Process-pool executor; returns how many runs were rerun because their worker died.

    When a worker dies, the pool breaks and every unfinished run comes back lost. Runs that
    had not started are resubmitted as they are. Runs that had started (the culprit, and
    whatever ran beside it) are rerun one at a time in a pool of their own, so a run that kills
    its worker alone is known to be the culprit: after :data:`MAX_ATTEMPTS` such deaths it is
    reported failed, and it takes no other run down with it.
    """
    context = multiprocessing.get_context("spawn")
    pending, suspects = list(todo), []
    deaths: Counter = Counter()
    rerun, barren = 0, 0  # barren: pools in a row whose workers died before starting any run
    while pending or suspects:
        if suspects:
            config = suspects.pop(0)
            started, unstarted = _pool_pass([config], 1, collector, context, task)
            if started or unstarted:  # it did not finish: its worker died, alone with it
                deaths[config.run_name] += 1
                if deaths[config.run_name] >= MAX_ATTEMPTS:
                    collector.fail(config, f"its worker process died each of the {MAX_ATTEMPTS} "
                                           "times it ran alone")
                else:
                    suspects.insert(0, config)
                    rerun += 1
        else:
            before = len(pending)
            started, pending = _pool_pass(pending, workers, collector, context, task)
            suspects += started
            rerun += len(started)
            barren = barren + 1 if not started and len(pending) == before else 0
            if barren >= MAX_ATTEMPTS:
                for config in pending:
                    collector.fail(config, "the worker processes died before they could start a run")
                pending = []
    return rerun


def _pool_pass(configs: list[EpisodeConfig], workers: int, collector: _Collector, context,
               task) -> tuple[list[EpisodeConfig], list[EpisodeConfig]]:
    """Run ``configs`` in one fresh pool until they finish or a worker dies. Returns the runs
    lost to a dead worker: ``(started, not started)``."""
    # One flag a run, set by the worker that starts it: a queue of names read only at the end
    # filled its pipe (64 KiB) after about 1,400 runs, and every worker then waited on it.
    started = context.Array("b", len(configs), lock=False)
    pool = concurrent.futures.ProcessPoolExecutor(min(workers, len(configs)), mp_context=context,
                                                  initializer=worker_init, initargs=(started, os.getpid()))
    futures, lost = {}, []
    try:
        for index, config in enumerate(configs):
            try:
                futures[pool.submit(report_start_then, task, config.to_dict(), index)] = index
            except BrokenProcessPool:  # a worker died while runs were still being submitted
                break
        for future in concurrent.futures.as_completed(futures):
            config = configs[futures[future]]
            try:
                result = future.result()
            except BrokenProcessPool:
                lost.append(futures[future])
            except Exception as err:  # a run's failure must not stop the others
                collector.fail(config, _one_line(err))
            else:
                collector.finished(config, result)
    except BaseException:  # a write that failed, or Ctrl-C: stop the workers now
        interrupt_taken()  # a Ctrl-C is being handled: not delivered again mid-clean-up
        _terminate(pool)
        raise
    pool.shutdown(wait=True)
    lost += [index for index in range(len(configs)) if index not in set(futures.values())]
    # by position, not by name: runs on different field files share a run name
    return [configs[i] for i in lost if started[i]], [configs[i] for i in lost if not started[i]]


def _terminate(pool: concurrent.futures.ProcessPoolExecutor) -> None:
    """Cancel what has not started and kill the worker processes (their runs are lost and will
    rerun on resume), then wait for the pool's manager thread, which closes its queues: once it
    has ended nothing holds them, so their semaphores are unlinked here and now. A Ctrl-C ends
    the process with ``os._exit``, which skips the exit handlers that would do it later, and
    multiprocessing's resource tracker then warned of "leaked semaphore objects". The wait is
    bounded (:data:`STOP_TIMEOUT_S` each): a manager thread stuck on a half-sent result must
    not hold up an interrupt."""
    processes = list((getattr(pool, "_processes", None) or {}).values())  # shutdown forgets them
    manager = getattr(pool, "_executor_manager_thread", None)  # likewise
    for process in processes:
        process.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.join(timeout=STOP_TIMEOUT_S)
        if process.is_alive():
            process.kill()
            process.join(timeout=STOP_TIMEOUT_S)
    if manager is not None:
        manager.join(timeout=STOP_TIMEOUT_S)


def _run_dask(todo: list[EpisodeConfig], workers: int, scheduler: str | None,
              collector: _Collector, task) -> None:
    from distributed import Client, LocalCluster

    # The scheduler of a LocalCluster lives in this process: keep its INFO lines off stderr.
    logging.getLogger("distributed").setLevel(logging.WARNING)
    cluster = client = None
    try:
        if scheduler is None:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.WARNING)
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError, ValueError) as err:
                raise SweepError(f"cannot reach the Dask scheduler at {scheduler} ({_one_line(err)}); "
                                 "start one with `dask scheduler` or leave out --scheduler for a "
                                 "local cluster") from None
            try:
                client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
            except TimeoutError:
                raise SweepError(f"the Dask scheduler at {scheduler} has no workers (none joined "
                                 f"in {CONNECT_TIMEOUT_S:.0f} s); start some with "
                                 f"`dask worker {scheduler}`") from None
        _submit_and_collect(client, todo, collector, task)
    except BaseException:
        interrupt_taken()  # a Ctrl-C is being handled: not delivered again mid-clean-up
        if cluster is not None:  # our own workers: their runs are lost anyway, stop them now
            _kill_local_workers(cluster)
        raise
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def _kill_local_workers(cluster) -> None:
    """SIGKILL the worker processes of a LocalCluster this sweep started (its nannies would
    wait seconds for workers busy in a run), each nanny told first not to start another: a
    worker it restarted would be stopped mid-start by the cluster's close, and print a
    traceback after the interrupted line (seen under load)."""
    import signal

    for nanny in list(getattr(cluster, "workers", {}).values()):
        close_gracefully = getattr(nanny, "close_gracefully", None)
        if callable(close_gracefully):
            close_gracefully(reason="rover-ipp sweep interrupted")
        pid = getattr(nanny, "pid", None)
        if pid:
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass


def _submit_and_collect(client, todo: list[EpisodeConfig], collector: _Collector, task) -> None:
    from distributed import as_completed

    futures = {}
    try:
        for config in todo:
            futures[client.submit(task, config.to_dict(), key=_task_key(config))] = config
        # On this client's loop: as_completed would take the process's default client's, and a
        # caller may hold another client (a future's event bound to two loops fails its result).
        for future in as_completed(list(futures), loop=client.loop):
            config = futures[future]
            try:
                result = future.result()
            except Exception as err:  # KilledWorker after repeated losses, or the run's own error
                collector.fail(config, _one_line(err))
            else:
                collector.finished(config, result)
            future.release()
    except BaseException:
        client.cancel(list(futures))
        raise


def _task_key(config: EpisodeConfig) -> str:
    """A Dask key naming the run and its whole config, so sweeps sharing a cluster never
    mistake each other's tasks for their own."""
    digest = hashlib.sha256(json.dumps(config.to_dict(), sort_keys=True).encode()).hexdigest()[:16]
    return f"rover-ipp-{config.run_name}-{digest}"


def _one_line(err: BaseException) -> str:
    text = (str(err).strip().splitlines() or [""])[0]
    return f"{type(err).__name__}: {text}" if text else type(err).__name__
