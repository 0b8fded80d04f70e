"""Every study behind one interface (:class:`evaluation.studies.base.Study`): each module holding
a ``STUDY`` is found, each keeps the interface, a new study is one module (its command and its
plot come with it), ``holds`` tells the study folders apart, and ``plot`` on a study's folder is
that study's report."""

from __future__ import annotations

import ast
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

import evaluation.cli as cli
from evaluation.reports import plot_command
import evaluation.studies as studies
from evaluation.cli import main
from evaluation.studies.base import Study

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "evaluation" / "studies"
SHIPPED = {"bench", "benchmark", "botorch_check", "calibrate-energy", "calibrate-rover", "compare-planners", "energy", "fleet",
           "horizons", "sensitivity", "slope-limits"}
WITH_FOLDERS = ("compare-planners", "energy", "fleet", "horizons", "sensitivity")


def modules_assigning_study() -> set[str]:
    """The package's modules that assign ``STUDY`` at their top level, read from their source."""
    out = set()
    for path in PACKAGE.glob("*.py"):
        tree = ast.parse(path.read_text())
        if any(isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "STUDY" for t in node.targets)
               for node in tree.body):
            out.add(path.stem)
    return out


@pytest.fixture
def by_name() -> dict[str, Study]:
    return {study.name: study for study in studies.all_studies()}


def test_every_module_holding_a_study_is_found_and_keeps_the_interface(by_name):
    found = studies.all_studies()
    assert [s.name for s in found] == [studies.study_of(m).name for m in sorted(modules_assigning_study())]
    assert set(by_name) == SHIPPED and len(found) == len(SHIPPED)  # one study a module, names unique
    for study in found:
        assert isinstance(study, Study) and study.name and study.help and "\n" not in study.help
        assert callable(study.configs) and callable(study.run) and callable(study.holds)
        for optional in (study.report, study.figure):
            assert optional is None or callable(optional)
        assert isinstance(study.outputs, tuple) and all(isinstance(n, str) and n for n in study.outputs)
        assert isinstance(study.modes, tuple) and all(isinstance(m, str) and m for m in study.modes)
        assert (study.add_arguments is None) == (study.command is None)
        assert study.add_arguments is None or callable(study.add_arguments) and callable(study.command)
        assert bool(study.outputs) == (study.report is not None)  # a report writes its outputs
        with pytest.raises(dataclasses.FrozenInstanceError):
            study.name = "other"
    assert {s.name for s in found if s.figure is None} == {"bench", "botorch_check", "calibrate-energy", "calibrate-rover",
                                                          "compare-planners", "slope-limits"}
    assert {s.name for s in found if s.command is None} == {"botorch_check"}
    assert by_name["horizons"].modes == ("default", "equal-time")
    assert by_name["fleet"].modes == ("fantasies-on", "fantasies-off")
    assert by_name["energy"].modes == ("kinematic", "mujoco")
    assert by_name["benchmark"].modes == ("paper", "tuning", "tuned", "teams")


def test_a_study_declares_its_command_and_its_arguments_together():
    with pytest.raises(TypeError, match="add_arguments and command come together"):
        Study("half", "a study with arguments and no command", configs=lambda: [], run=lambda: 0, report=None,
              figure=None, add_arguments=lambda parser: None)
    with pytest.raises(TypeError, match="outputs are what its report writes"):
        Study("mute", "outputs without a report", configs=lambda: [], run=lambda: 0, report=None, figure=None,
              outputs=("mute.md",))


def test_each_studys_configs_are_its_missions(by_name, tmp_path, monkeypatch):
    from evaluation.core.config import EpisodeConfig
    from planners.calibration import CACHE_ENV

    monkeypatch.setenv(CACHE_ENV, str(tmp_path))  # known rates: the equal-time missions measure nothing
    rates = {"plans_per_second": 30000.0, "plans_per_start": 300.0, "plans_per_ipopt_start": 600.0}
    (tmp_path / "planning_rates.json").write_text(json.dumps({str(n): rates for n in (2, 3, 5, 8)}))
    counts = {"fleet": by_name["fleet"].configs(seeds=1), "sensitivity": by_name["sensitivity"].configs(seeds=1),
              "compare-planners": by_name["compare-planners"].configs(),
              "horizons": by_name["horizons"].configs(seeds=1, replay_seeds=1),
              "bench": by_name["bench"].configs(), "botorch_check": by_name["botorch_check"].configs(),
              "energy": by_name["energy"].configs(seeds=2, mujoco_seeds=1),
              "benchmark": by_name["benchmark"].configs(seeds=1)}
    for name, configs in counts.items():
        assert isinstance(configs, list) and all(isinstance(c, EpisodeConfig) for c in configs), name
    assert {k: len(v) for k, v in counts.items()} == {
        "fleet": 5,  # K = 1, 2, 4 with fantasies, 2 and 4 without
        "sensitivity": 4 * 10,  # the methods x the variants
        "compare-planners": 2 * 5,  # aEFE and EFE x 5 seeds
        "horizons": 2 * (2 * 3 * 4) + 2 * 4 * 2,  # the modes' missions, then the replayed DE episodes
        "bench": 0, "botorch_check": 0,
        "energy": 2 * 3 * (2 + 1),  # aEFE and EFE x the three arms x the kinematic and the MuJoCo seeds
        # 7 methods x 20 test fields x 1 seed; (17 aEFE + 7 EFE settings) x 20 train fields x 2 seeds; 6 teams x 20 x 3
        "benchmark": 7 * 20 + (17 + 7) * 20 * 2 + 6 * 20 * 3}
    assert {c.rovers for c in counts["fleet"]} == {1, 2, 4}
    assert {c.planner for c in counts["compare-planners"]} == {"de"}
    arms = {(c.plan_cost, c.max_slope) for c in counts["energy"]}
    assert arms == {("distance", 90.0), ("energy", 90.0), ("energy", 20.0)}
    assert {(c.terrain, c.field, c.budget_kind) for c in counts["energy"]} == {("craters", "crater-ice", "energy")}


def test_the_cli_lists_every_study_command_from_the_light_table_importing_none():
    """``LISTED`` is what each module's STUDY says, and listing the commands (``rover-ipp
    --help``, any command's parser) imports no study module, nor numpy."""
    for module in studies.study_modules():
        study = studies.study_of(module)
        if study is None:
            assert module not in studies.LISTED
            continue
        assert module in studies.LISTED, f"add {module!r} to evaluation.studies.LISTED"
        expected = None if study.command is None else (study.name, study.help)
        assert studies.LISTED[module] == expected, f"evaluation.studies.LISTED[{module!r}] should be {expected!r}"
    script = ("import sys, contextlib, io\n"
              "from evaluation.cli import main\n"
              "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
              "    try: main(['--help'])\n"
              "    except SystemExit: pass\n"
              "loaded = sorted(m for m in sys.modules if m.startswith('evaluation.studies.') or m == 'numpy')\n"
              "print(loaded, all(name in out.getvalue() for name in ('horizons', 'fleet', 'sensitivity', "
              "'compare-planners', 'bench')))\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT)
    assert done.stdout.strip() == "[] True", done.stderr


def test_importing_the_study_modules_is_light():
    script = ("import sys\nimport evaluation.studies as s\nassert 'numpy' not in sys.modules\n"
              "s.all_studies()\n"
              "print(sorted(m for m in ('numpy', 'matplotlib', 'mujoco', 'planners', 'rover_env', "
              "'evaluation.core.config', 'evaluation.cli') if m in sys.modules))\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT)
    assert done.stdout.strip() == "[]", done.stderr


TINY = '''"""A tiny study, for the test: one module, nothing else edited."""
from pathlib import Path

from evaluation.studies.base import Study, no_configs


def run(out, seeds=1, **settings):
    out.mkdir(parents=True, exist_ok=True)
    (out / "tiny.json").write_text("{}")
    return 0


def report(out, seeds=None):
    text = "| tiny | report |\\n"
    (out / "tiny.md").write_text(text)
    return text


def add_arguments(parser):
    parser.add_argument("--greeting", default="hello", help="what the tiny study says (default %(default)s)")
    parser.add_argument("--out", type=Path, required=True, help="output directory")


def command(args):
    print(f"tiny says {args.greeting}")
    run(args.out)
    print(report(args.out), end="")
    return 0


STUDY = Study(name="tiny", help="a tiny study, one module", configs=no_configs, run=run, report=report,
              figure=None, outputs=("tiny.md",), holds=lambda d: (Path(d) / "tiny.json").is_file(),
              add_arguments=add_arguments, command=command)
'''


@pytest.fixture
def tiny_study(tmp_path, monkeypatch):
    """The package's path extended with a folder holding one more study module."""
    folder = tmp_path / "more_studies"
    folder.mkdir()
    (folder / "tinystudy.py").write_text(TINY)
    monkeypatch.setattr(studies, "__path__", [*studies.__path__, str(folder)])
    monkeypatch.setattr(cli, "_COMMANDS", {})  # found again, with the new one
    yield folder
    sys.modules.pop("evaluation.studies.tinystudy", None)


def test_a_new_study_is_one_module_its_command_and_plot_come_with_it(tiny_study, tmp_path, capsys):
    assert "tiny" in [s.name for s in studies.all_studies()]
    assert studies.study_commands()["tiny"] == ("tinystudy", "a tiny study, one module")
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0 and "a tiny study, one module" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["tiny", "--help"])
    assert "what the tiny study says (default hello)" in capsys.readouterr().out

    out = tmp_path / "tiny-out"
    assert main(["tiny", "--greeting", "hi", "--out", str(out)]) == 0
    assert capsys.readouterr().out == "tiny says hi\n| tiny | report |\n"
    assert main(["tiny", "--out", str(out), "--loud"]) == 2
    assert capsys.readouterr().err == "rover-ipp tiny: error: unrecognized arguments: --loud\n"

    (out / "tiny.md").unlink()
    assert main(["plot", str(out)]) == 0  # its folder: its report, rewritten
    assert capsys.readouterr().out == f"| tiny | report |\ntiny -> {out / 'tiny.md'}\n"
    assert (out / "tiny.md").is_file()


def fake_folders(root: Path) -> dict[str, Path]:
    """Small folders shaped like each study's output (and two that are no study's)."""
    folders = {name: root / name for name in (*WITH_FOLDERS, "sweep", "empty")}
    (folders["horizons"] / "default" / "missions").mkdir(parents=True)
    (folders["horizons"] / "default" / "missions" / "aefe_de_kinematic_seed000_abc.json").write_text("{}")
    (folders["horizons"] / "equal-time" / "cycles-n2").mkdir(parents=True)
    (folders["fleet"] / "fantasies-off" / "missions").mkdir(parents=True)
    (folders["energy"] / "mujoco" / "missions").mkdir(parents=True)
    folders["compare-planners"].mkdir()
    (folders["compare-planners"] / "replay_aefe_seed000_abc.json").write_text("{}")
    (folders["compare-planners"] / "summary.json").write_text("{}")
    (folders["sensitivity"] / "paper").mkdir(parents=True)
    (folders["sensitivity"] / "paper" / "aefe_de_kinematic_seed000_abc.json").write_text("{}")
    folders["sweep"].mkdir()
    (folders["sweep"] / "aefe_de_kinematic_seed000_abc.json").write_text("{}")
    folders["empty"].mkdir()
    return folders


def test_holds_tells_the_study_folders_apart(by_name, tmp_path):
    folders = fake_folders(tmp_path)
    for kind, folder in folders.items():
        holders = {name for name, study in by_name.items() if study.holds(folder)}
        assert holders == ({kind} if kind in WITH_FOLDERS else set()), kind
        assert plot_command.study_holding(folder) == ((by_name[kind], None) if kind in WITH_FOLDERS else (None, None))
    mode = folders["horizons"] / "default"
    assert by_name["sensitivity"].holds(mode)  # its missions folder holds results, as a variant would...
    assert plot_command.study_holding(mode) == (by_name["horizons"], "default")  # ...but it is a mode's folder first
    assert [s.mode_of(folders["fleet"] / "fantasies-off") for s in by_name.values()].count("fantasies-off") == 1
    assert by_name["fleet"].mode_of(folders["fleet"] / "fantasies-on") is None  # no missions there


def test_a_folder_of_sweeps_holding_results_of_its_own_is_a_sweep_not_the_sensitivity_study(by_name, tmp_path):
    from evaluation.core.config import EpisodeConfig
    from evaluation.core.mission import run_episode

    folder = tmp_path / "sweep"
    (folder / "videos").mkdir(parents=True)
    (folder / "videos" / "notes.json").write_text("{}")
    (folder / "notes.json").write_text("{}")  # not a result: still a folder of sweeps
    assert by_name["sensitivity"].holds(folder)
    (folder / "mi_seed000.json").write_text(json.dumps(run_episode(EpisodeConfig(objective="mi", budget=3.0))))
    assert not by_name["sensitivity"].holds(folder)


@pytest.mark.parametrize("kind", WITH_FOLDERS)
def test_plot_on_a_study_folder_is_that_studys_report(kind, by_name, tmp_path, monkeypatch, capsys):
    folder = fake_folders(tmp_path)[kind]
    module = sys.modules[by_name[kind].report.__module__]
    seen = []

    def report(out, *args):
        seen.append(Path(out))
        return f"| {kind} | table |\n"

    monkeypatch.setattr(module, "STUDY", dataclasses.replace(by_name[kind], report=report))
    assert main(["plot", str(folder)]) == 0
    written = ", ".join(str(folder / name) for name in by_name[kind].outputs)
    assert capsys.readouterr().out == f"| {kind} | table |\n{kind} -> {written}\n" and seen == [folder]

    def refuses(out, *args):
        raise ValueError(f"{out} mixes runs made with other settings")

    monkeypatch.setattr(module, "STUDY", dataclasses.replace(by_name[kind], report=refuses))
    assert main(["plot", str(folder)]) == 2
    assert capsys.readouterr().err == f"rover-ipp plot: error: {folder} mixes runs made with other settings\n"


@pytest.mark.parametrize("kind", ["horizons", "fleet"])
def test_the_mission_studies_share_run_then_report(kind, by_name, tmp_path, monkeypatch, capsys):
    """horizons and fleet: the study run with the flags, its report of those seeds printed, the
    files named; a failed run is exit status 1, a folder of another study's runs one line, exit 2."""
    module = sys.modules[by_name[kind].run.__module__]
    calls = []

    def run(out, seeds, **settings):
        calls.append((out, seeds, settings))
        return 1

    monkeypatch.setattr(module, "STUDY", dataclasses.replace(
        by_name[kind], run=run, report=lambda out, seeds=None: f"report of {seeds} seeds\n"))
    out = tmp_path / kind
    assert main([kind, "--seeds", "3", "--budget", "7", "--workers", "1", "--no-progress", "--out", str(out)]) == 1
    written = ", ".join(str(out / name) for name in by_name[kind].outputs)
    assert capsys.readouterr().out == f"report of 3 seeds\n{kind} -> {written}\n"
    ((where, seeds, settings),) = calls
    assert where == out and seeds == 3 and settings["budget"] == 7.0 and settings["workers"] == 1
    assert settings["show_progress"] is False and settings.get("world", "kinematic") == "kinematic"

    def refuses(out, seeds, **settings):
        raise ValueError(f"{out} holds another study's missions")

    monkeypatch.setattr(module, "STUDY", dataclasses.replace(by_name[kind], run=refuses))
    assert main([kind, "--seeds", "1", "--out", str(out)]) == 2
    assert capsys.readouterr().err == f"rover-ipp {kind}: error: {out} holds another study's missions\n"


def test_the_botorch_check_still_runs_as_a_module():
    done = subprocess.run([sys.executable, "-m", "evaluation.studies.botorch_check", "--help"],
                          capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0 and "python -m evaluation.studies.botorch_check" in done.stdout
    try:
        import botorch  # noqa: F401
    except ImportError:
        done = subprocess.run([sys.executable, "-m", "evaluation.studies.botorch_check"],
                              capture_output=True, text=True, cwd=ROOT)
        assert done.returncode == 2 and done.stdout == "botorch_check: needs torch and botorch (pip install torch botorch)\n"
