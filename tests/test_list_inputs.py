"""Issue 35, item 8: lists and empty inputs. A comma list on the command line (``--objectives``,
``--world``, ``--planners``, benchmark's ``--fields``, ``--methods`` and ``--parts``, the
studies' lists, calibrate's ``--horizons``) is names separated by single commas, each once:
an empty item (``aefe,``, ``kinematic,,mujoco``, ``--fields=``) or one given twice is one line
and exit 2, before any mission starts and with nothing in ``--out`` changed. An experiment
file refuses a seed, a name or a grid value given twice, and a file with no settings (which
would run the whole default sweep)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from evaluation.cli import main
from evaluation.core.config import ConfigError
from evaluation.core.experiment import experiment_configs, read_experiment
from evaluation.studies.base import comma_list
from planners.calibration import CACHE_ENV

SMALL = ["--budget", "3", "--seeds", "1", "--workers", "1", "--no-progress"]  # were a mission to start: a short one


def files(folder: Path) -> dict[str, bytes]:
    """Every file below ``folder``, by relative path."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def refused(capsys, args: list[str], out: Path) -> str:
    """The one error line of ``rover-ipp ARGS --out OUT`` (exit status 2, no traceback), ``OUT``
    already holding a file, and nothing in it changed."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "kept.txt").write_text("written before\n")
    before = files(out)
    assert main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert files(out) == before
    return err.rstrip("\n")


# ------------------------------------------------------------------------------------------
# the command line's comma lists
EMPTY_OR_TWICE = [
    (["sweep", "--objectives", "aefe,", *SMALL],
     "rover-ipp sweep: error: --objectives: empty item in 'aefe,' (give names separated by single commas)"),
    (["sweep", "--objectives", "aefe", "--world", "kinematic,,mujoco", *SMALL],
     "rover-ipp sweep: error: --world: empty item in 'kinematic,,mujoco' (give names separated by single commas)"),
    (["sweep", "--objectives", ",aefe", *SMALL],
     "rover-ipp sweep: error: --objectives: empty item in ',aefe' (give names separated by single commas)"),
    (["sweep", "--objectives", "aefe", "--planners", "", *SMALL],
     "rover-ipp sweep: error: --planners is empty (give names separated by single commas)"),
    (["sweep", "--objectives", "aefe,aefe", *SMALL], "rover-ipp sweep: error: --objectives: aefe is given twice"),
    (["sweep", "--objectives", "aefe, mi,aefe", *SMALL], "rover-ipp sweep: error: --objectives: aefe is given twice"),
    (["sweep", "--objectives", "aefe", "--world", "kinematic,kinematic", *SMALL],
     "rover-ipp sweep: error: --world: kinematic is given twice"),
    (["sweep", "--objectives", "aefe", "--planners", "de,de", *SMALL],
     "rover-ipp sweep: error: --planners: de is given twice"),
    (["benchmark", "--fields=", "--parts", "paper", "--methods", "mi", *SMALL],
     "rover-ipp benchmark: error: --fields is empty (give names separated by single commas)"),
    (["benchmark", "--fields", "bumps-02,", "--parts", "paper", "--methods", "mi", *SMALL],
     "rover-ipp benchmark: error: --fields: empty item in 'bumps-02,' (give names separated by single commas)"),
    (["benchmark", "--fields", "bumps-02,bumps-02", "--parts", "paper", "--methods", "mi", *SMALL],
     "rover-ipp benchmark: error: --fields: bumps-02 is given twice"),
    (["benchmark", "--fields", "bumps-02", "--parts", "paper", "--methods", "aefe,aefe", *SMALL],
     "rover-ipp benchmark: error: --methods: aefe is given twice"),
    (["benchmark", "--fields", "bumps-02", "--parts", "paper,paper", "--methods", "mi", *SMALL],
     "rover-ipp benchmark: error: --parts: paper is given twice"),
    (["benchmark", "--fields", "bumps-02", "--parts", "paper", "--methods", "mi,", *SMALL],
     "rover-ipp benchmark: error: --methods: empty item in 'mi,' (give names separated by single commas)"),
    (["benchmark", "--fields", "bumps-02", "--parts", "paper", "--methods", "mi", "--planners", "de,de", *SMALL],
     "rover-ipp benchmark: error: --planners: de is given twice"),
]


@pytest.mark.parametrize("args, line", EMPTY_OR_TWICE,
                         ids=[" ".join(a[:a.index("--budget")]) for a, _ in EMPTY_OR_TWICE])
def test_an_empty_item_or_a_name_given_twice_is_one_line_and_changes_nothing(tmp_path, capsys, args, line):
    assert refused(capsys, args, tmp_path / "out") == line  # was: dropped silently, and the missions ran


# The studies' lists share the parser; each is checked before the study's other flags (a
# refusal of ``--seeds 0`` here would mean the list was taken as it was).
STUDY_LISTS = [
    (["sensitivity", "--variants", "paper,paper", "--seeds", "0"], "--variants: paper is given twice"),
    (["sensitivity", "--variants", "paper,,fixed-noise", "--seeds", "0"],
     "--variants: empty item in 'paper,,fixed-noise' (give names separated by single commas)"),
    (["energy", "--worlds", "kinematic,kinematic", "--seeds", "0"], "--worlds: kinematic is given twice"),
    (["energy", "--worlds", "kinematic,", "--seeds", "0"],
     "--worlds: empty item in 'kinematic,' (give names separated by single commas)"),
]


@pytest.mark.parametrize("args, message", STUDY_LISTS, ids=[" ".join(a[:3]) for a, _ in STUDY_LISTS])
def test_the_studies_lists_refuse_empty_items_and_repeats(tmp_path, capsys, args, message):
    assert refused(capsys, args, tmp_path / "out") == f"rover-ipp {args[0]}: error: {message}"


def test_bench_only_refuses_a_benchmark_given_twice(tmp_path, capsys):
    """``bench --only`` names the flag the user typed; its ``--out`` (a JSON file) is not written."""
    out = tmp_path / "missing" / "bench.json"  # a folder that does not exist: refused after the list, were it taken
    assert main(["bench", "--only", "cli_startup,cli_startup", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err == "rover-ipp bench: error: --only: cli_startup is given twice\n"
    assert not out.parent.exists()


def test_calibrate_refuses_a_horizon_given_twice_before_measuring(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    (tmp_path / "cache").mkdir()
    rates = tmp_path / "cache" / "planning_rates.json"
    rates.write_text(json.dumps({"3": {"plans_per_second": 1.0, "plans_per_start": 1.0, "plans_per_ipopt_start": 1.0}}))
    before = rates.read_bytes()
    assert main(["calibrate", "--horizons", "3,3"]) == 2
    assert capsys.readouterr().err == "rover-ipp calibrate: error: --horizons: 3 is given twice\n"
    assert main(["calibrate", "--horizons", "3,"]) == 2
    assert capsys.readouterr().err == ("rover-ipp calibrate: error: --horizons: empty item in '3,' "
                                       "(give integers separated by single commas)\n")
    assert rates.read_bytes() == before  # nothing measured


def test_the_rule_names_separated_by_single_commas_each_once():
    """The one parser: spaces around a name are allowed; ``all`` is every name, in order."""
    from evaluation.core.flags import comma_items

    assert comma_items(" aefe , mi ", "--objectives") == ["aefe", "mi"]
    assert comma_items("bumps-02", "--fields") == ["bumps-02"]
    assert comma_list("all", ("paper", "teams"), "part") == ["paper", "teams"]
    assert comma_list("teams,paper", ("paper", "teams"), "part") == ["teams", "paper"]
    for text, message in ((",", "--parts: empty item in ','"), (" ", "--parts is empty"),
                          ("paper, paper", "--parts: paper is given twice")):
        with pytest.raises(ConfigError, match=f"^{message}"):
            comma_list(text, ("paper", "teams"), "part")
    with pytest.raises(ConfigError, match="^unknown part 'tune'; allowed"):
        comma_list("paper,tune", ("paper", "teams"), "part")


# ------------------------------------------------------------------------------------------
# experiment files
def write(tmp_path: Path, text: str, name: str = "exp.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


REPEATS = [
    ('objectives = ["mi"]\nseeds = [0, 0, 1]\nbudget = 3.0\n', "seeds: 0 is given twice"),
    ('objectives = ["mi", "aefe", "mi"]\nseeds = 1\nbudget = 3.0\n', "objectives: mi is given twice"),
    ('objectives = ["mi"]\nworlds = ["kinematic", "kinematic"]\nseeds = 1\nbudget = 3.0\n',
     "worlds: kinematic is given twice"),
    ('objectives = ["mi"]\nseeds = 1\nbudget = [3.0, 4.0, 3.0]\n', "budget: 3.0 is given twice"),
    ('objectives = ["mi"]\nseeds = 1\nbudget = 3.0\nstart = [[4, 4], [6, 6], [4.0, 4.0]]\n',
     "start: [4.0, 4.0] is given twice"),
    ('objectives = ["ucb"]\nseeds = 1\nbudget = 3.0\n[objective_params.ucb]\nbeta = [1.0, 2.0, 1]\n',
     "[objective_params.ucb] beta: 1 is given twice"),
]


@pytest.mark.parametrize("toml, message", REPEATS, ids=[m.split(":")[0] for _, m in REPEATS])
def test_an_experiment_file_refuses_a_value_given_twice(tmp_path, capsys, toml, message):
    path = write(tmp_path, toml)
    line = refused(capsys, ["sweep", "--config", str(path), "--workers", "1", "--no-progress"], tmp_path / "out")
    assert line == f"rover-ipp sweep: error: experiment {path}: {message}"  # was: deduplicated silently


@pytest.mark.parametrize("text", ["", "# nothing but a comment\n", 'out = "results/x"\n',
                                  "[objective_params]\n", "[objective_params.aefe]\n"],
                         ids=["empty", "comment", "only-out", "empty-table", "empty-params"])
def test_an_experiment_file_with_no_settings_is_refused(tmp_path, capsys, text):
    """An empty file ran the whole default sweep (every method x 20 seeds)."""
    path = write(tmp_path, text)
    for command, more in (("sweep", ["--seeds", "1", "--workers", "1"]), ("run", [])):
        line = refused(capsys, [command, "--config", str(path), "--budget", "3", *more, "--no-progress"],
                       tmp_path / "out")
        assert line == (f"rover-ipp {command}: error: experiment {path}: holds no settings (it would run every "
                        "default); give objectives, planners, worlds, seeds or an episode setting")


def test_an_experiment_without_repeats_is_still_expanded(tmp_path):
    toml = 'objectives = ["mi"]\nseeds = 1\nbudget = 3.0\n[objective_params.mi]\n'  # an empty table beside settings
    configs = experiment_configs(read_experiment(write(tmp_path, toml)))
    assert [(c.objective, c.seed, c.budget) for c in configs] == [("mi", 0, 3.0)]
    configs = experiment_configs(read_experiment(write(tmp_path, 'objectives = ["mi"]\nseeds = [2, 0]\n'
                                                                 'budget = [3.0, 4.0]\n')))
    assert sorted((c.seed, c.budget) for c in configs) == [(0, 3.0), (0, 4.0), (2, 3.0), (2, 4.0)]


@pytest.mark.parametrize("value", ["tau2=5,,beta=1", "tau2=5,", ""])
def test_a_parameter_list_with_an_empty_item_is_refused(tmp_path, capsys, value):
    err = refused(capsys, ["run", "--objective", "efe", "--budget", "3", "--objective-param", value], tmp_path / "o")
    assert err == (f"rover-ipp run: error: --objective-param: empty item in {value!r} (give NAME=VALUE pairs "
                   "separated by single commas)")
