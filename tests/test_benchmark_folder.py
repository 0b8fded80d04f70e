"""A benchmark's folder: another benchmark's settings are refused before anything is written, a
folder a live sweep holds is refused, and a budget of more than 50 diagonals is warned about as
``run`` warns."""

import json
import signal
import subprocess
import sys
from pathlib import Path

from evaluation.cli import main
from evaluation.core.mission import run_episode
from evaluation.runs.results_io import LOCK_NAME, write_json_atomic
from evaluation.runs.sweep import result_path
from evaluation.reports import scores as bs  # the benchmark's statistics
from evaluation.studies import benchmark as bm

ROOT = Path(__file__).resolve().parents[1]
FIELD = "bumps-02"


def benchmark_args(out: Path, budget: str, *more: str) -> list[str]:
    return ["benchmark", "--parts", "paper", "--fields", FIELD, "--methods", "coverage", "--seeds", "1",
            "--budget", budget, "--workers", "1", "--no-progress", "--out", str(out), *more]


def snapshot(folder: Path) -> dict:
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def finished_benchmark(out: Path, budget: float) -> None:
    """A benchmark of its one Coverage mission, run here (no pool), then reported by the command."""
    (config,) = bm.paper_configs("test", 1, ("coverage",), budget=budget, only=[FIELD])
    (out / "paper" / "missions").mkdir(parents=True)
    write_json_atomic(result_path(out / "paper" / "missions", config), run_episode(config))
    assert main(benchmark_args(out, f"{budget:g}")) == 0  # every mission finished: only the report


def test_another_benchmarks_settings_are_refused_in_one_line_and_the_folder_is_left_as_it_was(tmp_path, capsys):
    out = tmp_path / "bench"
    finished_benchmark(out, 4.0)
    assert json.loads((out / bs.SETTINGS_FILE).read_text())["parts"]["paper"]["budget"] == 4.0
    report = (out / "benchmark.md").read_text()
    before = snapshot(out)
    capsys.readouterr()
    assert main(benchmark_args(out, "6", "--seeds", "2")) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"rover-ipp benchmark: error: {out} holds another benchmark: its paper part ran with budget 4, "
                   "seeds 1, not budget 6, seeds 2; rerun with its settings to resume it, or give another --out"]
    assert snapshot(out) == before  # benchmark.json and every result untouched
    assert main(["plot", str(out)]) == 0 and (out / "benchmark.md").read_text() == report
    # the same settings resume it (nothing left to run)
    assert main(benchmark_args(out, "4")) == 0
    assert "benchmark paper: 0 ran, 1 already finished, 0 failed" in capsys.readouterr().out


def test_a_benchmark_into_a_folder_a_live_sweep_holds_is_refused(tmp_path, capsys):
    out = tmp_path / "shared"
    sweep = subprocess.Popen([sys.executable, "-m", "evaluation.cli", "sweep", "--objectives", "ucb", "--seeds", "1",
                              "--budget", "200", "--workers", "1", "--no-progress", "--out", str(out)],
                             cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                             start_new_session=True)
    try:
        from tests.test_sweep import wait_until

        assert wait_until(lambda: (out / LOCK_NAME).exists(), 120), "the sweep should hold its folder"
        assert main(benchmark_args(out, "4")) == 2
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1 and err[0].startswith("rover-ipp benchmark: error: another rover-ipp (PID "
                                                   f"{sweep.pid} on ") and f"is writing into {out};" in err[0]
        assert not (out / bs.SETTINGS_FILE).exists() and not (out / "paper").exists()
    finally:
        sweep.send_signal(signal.SIGINT)
        sweep.communicate(timeout=60)


def test_a_budget_of_more_than_50_diagonals_is_warned_about_as_a_run_warns(tmp_path, capsys):
    from evaluation.core.config import EpisodeConfig

    (config,) = bm.paper_configs("test", 1, ("coverage",), budget=1e12, only=[FIELD])
    (warning,) = EpisodeConfig.from_dict(config.to_dict()).warnings()
    assert "more than 50 diagonals" in warning
    taken = tmp_path / "a-file"
    taken.write_text("")
    assert main(benchmark_args(taken, "1e12")) == 2  # refused for its --out, after its input was checked
    assert capsys.readouterr().err.splitlines() == [
        f"rover-ipp: warning: {warning}", f"rover-ipp benchmark: error: --out {taken} is a file, not a folder"]
