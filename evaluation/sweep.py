"""Sweeps: every (objective, seed) run as an independent task, one results file per run.

Runs go to a local process pool (spawned workers, one BLAS thread each). Each finished run is
written atomically as ``DIR/<objective>_<planner>_<world>_seed<S>.json``; a rerun skips runs
whose file already holds a result for the same config, so a killed sweep resumes and loses
nothing. Leftover temp files of a killed sweep are removed at the start.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from .config import EpisodeConfig
from .results_io import TEMP_MARKER, ensure_writable_dir, read_result, write_json_atomic

SINGLE_THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass(frozen=True)
class SweepSummary:
    ran: list[str]
    skipped: list[str]
    failed: dict[str, str]


def result_path(out_dir: Path, config: EpisodeConfig) -> Path:
    return Path(out_dir) / f"{config.run_name}.json"


def is_finished(out_dir: Path, config: EpisodeConfig) -> bool:
    data = read_result(result_path(out_dir, config))
    return data is not None and data["config"] == config.to_dict()


def run_and_write(config_dict: dict, out_dir: str) -> str:
    """Worker task: run one episode and write its result atomically; returns the run name."""
    from .episode import run_episode

    config = EpisodeConfig.from_dict(config_dict)
    write_json_atomic(result_path(Path(out_dir), config), run_episode(config))
    return config.run_name


def run_sweep(configs: list[EpisodeConfig], out_dir: Path, workers: int = 2,
              show_progress: bool = True) -> SweepSummary:
    """Run every config not already finished in ``out_dir``."""
    out_dir = ensure_writable_dir(Path(out_dir))
    for leftover in out_dir.glob(f"*{TEMP_MARKER}*"):
        leftover.unlink(missing_ok=True)
    for config in configs:
        config.validate()
    todo = [c for c in configs if not is_finished(out_dir, c)]
    skipped = [c.run_name for c in configs if c not in todo]
    ran, failed = [], {}
    if todo:
        saved = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
        os.environ.update(SINGLE_THREAD_ENV)  # inherited by the spawned workers
        try:
            context = multiprocessing.get_context("spawn")
            with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context) as pool:
                futures = {pool.submit(run_and_write, c.to_dict(), str(out_dir)): c for c in todo}
                bar = tqdm(total=len(todo), desc="sweep", unit="run", disable=not show_progress)
                for future in concurrent.futures.as_completed(futures):
                    name = futures[future].run_name
                    try:
                        ran.append(future.result())
                    except Exception as err:  # a run's failure must not stop the others
                        failed[name] = f"{type(err).__name__}: {err}"
                    bar.update()
                bar.close()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
    return SweepSummary(sorted(ran), skipped, failed)
