"""Where a result was made (issue 19): every result records its provenance outside its run
identity; pooling results of differing provenance is warned about in one line; a plug-in's
distribution and version are part of the run identity of the runs that use it, and built-in
runs keep their hashes."""

from __future__ import annotations

import copy
import json
import os
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

from evaluation.cli import main
from evaluation.core.config import EpisodeConfig
from evaluation.core.mission import run_episode
from evaluation.core.provenance import PACKAGES, provenance_warning
from evaluation.runs.results_io import result_problem

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = Path(__file__).parent / "data" / "plugin"  # rover_ipp_example and its 0.1 dist-info


@pytest.fixture(scope="module")
def coverage_results():
    """Two real results (the lawnmower, seeds 0 and 1, 5 m): quick, and made by this process."""
    return [run_episode(EpisodeConfig(objective="coverage", seed=seed, budget=5.0)) for seed in (0, 1)]


def write_results(directory: Path, results: list[dict]) -> Path:
    directory.mkdir(parents=True)
    for result in results:
        name = EpisodeConfig.from_dict(result["config"]).result_name(result["run_hash"])
        (directory / f"{name}.json").write_text(json.dumps(result))
    return directory


def warnings_in(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if "warning" in line]


def test_a_result_records_its_provenance_outside_its_identity(coverage_results):
    result = coverage_results[0]
    recorded = result["provenance"]
    assert {name: recorded[name] for name in PACKAGES} == {name: metadata.version(name) for name in PACKAGES}
    assert recorded["python"] == ".".join(map(str, sys.version_info[:3]))
    assert recorded["blas"]["internal_api"] in ("openblas", "mkl", "blis") and recorded["blas"]["version"]
    assert recorded["cpu"] and recorded["cpu"] != "unknown"
    # the identity, and so the hash, holds no provenance: results compare across machines
    assert "provenance" not in result["identity"] and set(result["identity"]) == {"config", "version"}
    assert result["run_hash"] == EpisodeConfig(objective="coverage", seed=0, budget=5.0).run_hash()
    # a file written before provenance was recorded is still a result
    older = {k: v for k, v in result.items() if k != "provenance"}
    assert result_problem(older) is None


def test_plot_warns_once_when_it_pools_results_of_differing_provenance(tmp_path, capsys, coverage_results):
    same = write_results(tmp_path / "same", coverage_results)
    assert main(["plot", str(same)]) == 0
    assert warnings_in(capsys.readouterr().err) == []

    numpy_here = coverage_results[0]["provenance"]["numpy"]
    edited = copy.deepcopy(coverage_results[1])
    edited["provenance"]["numpy"] = "1.26.4"
    mixed = write_results(tmp_path / "mixed", [coverage_results[0], edited])
    assert main(["plot", str(mixed)]) == 0
    (line,) = warnings_in(capsys.readouterr().err)
    assert line.startswith("rover-ipp plot: warning: pooling 2 runs made with differing software or machines: ")
    assert line.endswith(f"numpy {numpy_here} (1 run) / 1.26.4 (1 run)")  # that field, and no other

    older = {k: v for k, v in coverage_results[1].items() if k != "provenance"}
    unknown = write_results(tmp_path / "unknown", [coverage_results[0], older])
    assert main(["plot", str(unknown)]) == 0
    (line,) = warnings_in(capsys.readouterr().err)
    assert line.endswith("provenance recorded (1 run) / unknown (1 run)")


def test_plot_of_a_sensitivity_folder_warns_once_too(tmp_path, capsys):
    """The variants' runs are pooled by the sensitivity table: its one line, not a second."""
    runs = [run_episode(EpisodeConfig(objective="mi", seed=seed, budget=5.0)) for seed in (0, 1)]
    runs[1]["provenance"]["blas"]["architecture"] = "SkylakeX"
    write_results(tmp_path / "study" / "paper", runs[:1])
    write_results(tmp_path / "study" / "paper-again", runs[1:])
    assert main(["plot", str(tmp_path / "study")]) == 0
    (line,) = warnings_in(capsys.readouterr().err)
    here = runs[0]["provenance"]["blas"]["architecture"]
    assert line.startswith("rover-ipp plot: warning: ") and line.endswith(f"blas.architecture {here} (1 run) / SkylakeX (1 run)")


def test_the_warning_counts_each_value_and_names_only_fields_that_differ(coverage_results):
    base = coverage_results[0]
    runs = [base, base, copy.deepcopy(base)]
    runs[2]["provenance"].update(scipy="1.11.0", cpu="Other CPU (family 6, model 85)")
    line = provenance_warning(runs)
    assert line == (f"pooling 3 runs made with differing software or machines: scipy {base['provenance']['scipy']} "
                    f"(2 runs) / 1.11.0 (1 run); cpu {base['provenance']['cpu']} (2 runs) / Other CPU (family 6, model 85) (1 run)")
    assert provenance_warning([base, base]) is None
    assert provenance_warning([{}, {}]) is None  # all unknown alike: nothing to tell apart


def identities(plugin_dir: Path) -> dict:
    """In a fresh process with ``plugin_dir`` on the path: the identity and run hash of a run with
    the plug-in's objective, and the run hash of a built-in run."""
    script = ("import json; from evaluation.core.config import EpisodeConfig as C; p = C(objective='greedy', budget=4.0); "
              "print(json.dumps({'plugin': p.identity(), 'plugin_hash': p.run_hash(), "
              "'builtin_hash': C(objective='coverage', seed=0, budget=5.0).run_hash()}))")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(plugin_dir), str(ROOT)])}
    done = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def sweep_greedy(plugin_dir: Path, out: Path) -> str:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(plugin_dir), str(ROOT)])}
    done = subprocess.run([sys.executable, "-m", "evaluation.cli", "sweep", "--objectives", "greedy", "--seeds", "1",
                           "--budget", "4", "--workers", "1", "--no-progress", "--out", str(out)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_a_plugins_version_is_part_of_the_run_identity_and_a_builtin_runs_is_not(tmp_path):
    newer = tmp_path / "plugin-0.2"
    shutil.copytree(PLUGIN / "rover_ipp_example", newer / "rover_ipp_example",
                    ignore=shutil.ignore_patterns("__pycache__"))
    dist_info = newer / "rover_ipp_example-0.2.dist-info"
    shutil.copytree(PLUGIN / "rover_ipp_example-0.1.dist-info", dist_info)
    meta = (dist_info / "METADATA").read_text()
    assert "Version: 0.1" in meta
    (dist_info / "METADATA").write_text(meta.replace("Version: 0.1", "Version: 0.2"))

    old, new = identities(PLUGIN), identities(newer)
    assert old["plugin"]["plugins"] == {"objective greedy": "rover-ipp-example 0.1"}  # DE and the kinematic world: built in
    assert new["plugin"]["plugins"] == {"objective greedy": "rover-ipp-example 0.2"}
    assert old["plugin"]["config"] == new["plugin"]["config"] and old["plugin_hash"] != new["plugin_hash"]
    # a built-in run's identity has no plug-ins, and its hash is the same with or without them installed
    builtin = EpisodeConfig(objective="coverage", seed=0, budget=5.0)
    assert set(builtin.identity()) == {"config", "version"}
    assert old["builtin_hash"] == new["builtin_hash"] == builtin.run_hash()

    # so a sweep resumes a plug-in's run made by the same version, and redoes one made by another
    out = tmp_path / "sweep"
    assert "sweep: 1 ran, 0 already finished" in sweep_greedy(PLUGIN, out)
    assert "sweep: 0 ran, 1 already finished" in sweep_greedy(PLUGIN, out)
    assert "sweep: 1 ran, 0 already finished" in sweep_greedy(newer, out)
