"""What plot and the study tables say is what ran (issue 26, items 3, 4, and parts of 5 and 8):
a checked field, values only where runs reached, fallback counts, one-line failures, study
folders, older results, readable ticks, and ``--out`` naming a file."""

import copy
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from evaluation.cli import main
from evaluation.runs.results_io import TEMP_MARKER

ROOT = Path(__file__).resolve().parents[1]
FIELD = ROOT / "assets" / "fields" / "wide_bumps.json"
BUDGET = 6.0  # m: every run here is far shorter than the tables' 50 / 100 / 150 m


def rover_ipp(*args, cwd=ROOT):
    """The CLI as a user runs it: a real process."""
    return subprocess.run([sys.executable, "-m", "evaluation.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


def sweep(out, *args):
    return main(["sweep", "--workers", "1", "--no-progress", "--budget", str(BUDGET), "--out", str(out), *args])


@pytest.fixture(scope="module")
def runs_dir(tmp_path_factory):
    """aEFE and EI, seeds 0 and 1, 6 m each, on a copy of a field file: a folder to copy."""
    base = tmp_path_factory.mktemp("runs")
    field = base / "field.json"
    shutil.copy(FIELD, field)
    assert sweep(base / "out", "--objectives", "aefe,ei", "--seeds", "2", "--field", str(field)) == 0
    return base


@pytest.fixture
def runs(tmp_path, runs_dir):
    """A fresh copy of :func:`runs_dir` (its field file beside it): ``(results folder, field)``."""
    shutil.copytree(runs_dir, tmp_path / "copy")
    out, field = tmp_path / "copy" / "out", tmp_path / "copy" / "field.json"
    for path in out.glob("*.json"):  # the copies name their own field file
        data = json.loads(path.read_text())
        data["config"]["field"] = str(field)
        path.write_text(json.dumps(data))
    return out, field


def results_in(folder):
    return [json.loads(p.read_text()) for p in sorted(Path(folder).glob("*.json"))]


def written(folder):
    return sorted(p.name for p in Path(folder).iterdir() if p.suffix in (".png", ".md"))


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# 1. plot trusts only what it can check ---------------------------------------------------------
def test_plot_refuses_a_field_changed_or_gone_since_the_run_and_writes_nothing(runs, capsys):
    out, field = runs
    bumps = json.loads(field.read_text())
    bumps["bumps"][0]["height"] += 1.0
    field.write_text(json.dumps(bumps))
    assert main(["plot", str(out)]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert line.startswith("rover-ipp plot: error: the field ") and str(field) in line and "aefe_de_kinematic_seed000_" in line
    assert "content changed" in line and "--no-run-figure" in line
    assert written(out) == []  # nothing, not even the comparison figure and table

    field.unlink()
    assert main(["plot", str(out), "--run", "ei_de_kinematic_seed001"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "ei_de_kinematic_seed001_" in line and "no such file" in line
    assert written(out) == []

    # the tables and the comparison figure need no field: they still work from the metrics
    assert main(["plot", str(out), "--no-run-figure"]) == 0
    assert written(out) == ["comparison.md", "comparison.png"]


def test_plot_draws_a_field_whose_content_still_matches(runs, capsys):
    out, field = runs
    shutil.copy(field, field.with_suffix(".bak"))
    field.write_text(field.with_suffix(".bak").read_text())  # rewritten, the same content
    assert main(["plot", str(out)]) == 0
    assert any(name.startswith("aefe_de_kinematic_seed000_") for name in written(out))


# 2. honest curves and tables ------------------------------------------------------------------
def test_comparison_tables_show_values_only_where_every_run_reached(runs, capsys):
    from evaluation.reports.plots import along_table, curves_on_grid, reached_cell

    out, _ = runs
    assert main(["plot", str(out), "--no-run-figure"]) == 0
    table = (out / "comparison.md").read_text()
    # read at a quarter, a half and three quarters of the 6 m budget, which every completed run reached
    assert "| method | RMSE at 1.5 m | 3 m | 4.5 m | regret at 1.5 m | 3 m | 4.5 m |" in table
    along = table[table.index("| method | RMSE at"):]
    row = next(line for line in along.splitlines() if line.startswith("| aEFE |"))
    assert row.count(" ± ") == 6 and "reached" not in row
    assert "shown only where every pooled run reached it" in table

    results = [r for r in results_in(out) if r["config"]["objective"] == "aefe"]
    assert all(r["status"] == "completed" for r in results)
    at_3 = np.array([r["metrics"]["rmse"][np.searchsorted(r["metrics"]["path_length"], 3.0, side="right") - 1]
                     for r in results])
    text = along_table(results, lengths=(3.0, 50.0))
    assert f"{at_3.mean():.3f} ± {at_3.std(ddof=1) / np.sqrt(2):.3f} | — (0/2 reached)" in text

    # a run that ended early reached only where it stopped
    early = copy.deepcopy(results[1])
    early["status"] = "stuck: wheels spinning"
    keep = np.asarray(early["metrics"]["path_length"]) <= 2.0
    early["metrics"] = {k: list(np.asarray(v)[keep]) for k, v in early["metrics"].items()}
    values = curves_on_grid([results[0], early], "rmse", np.array([1.0, 4.0]))
    assert np.isfinite(values[:, 0]).all() and np.isfinite(values[0, 1]) and np.isnan(values[1, 1])
    assert reached_cell(values[:, 1]) == "— (1/2 reached)"


def test_a_groups_curve_ends_where_its_runs_end(tmp_path, runs, capsys):
    from evaluation.reports.plots import comparison_plot

    out, field = runs
    assert sweep(out, "--objectives", "aefe", "--seeds", "2", "--field", str(field), "--budget", "12") == 0
    fig = comparison_plot(results_in(out))
    ax = fig.axes[0]
    drawn = {}
    for line in ax.get_lines():
        x, y = np.asarray(line.get_xdata()), np.asarray(line.get_ydata(), dtype=float)
        drawn[line.get_label()] = x[np.isfinite(y)].max()
    short = [v for k, v in drawn.items() if k.startswith("aEFE {budget=6.0") or (k.startswith("EI") and "n=2" in k)]
    assert short and all(v <= BUDGET for v in short)  # not held flat to the 12 m budget
    assert max(drawn.values()) > BUDGET


def test_world_sensitivity_horizon_and_fleet_tables_blank_what_no_run_reached(runs, tmp_path, capsys):
    from evaluation.studies import horizons
    from evaluation.studies.compare import replay_all
    from evaluation.core.experiment import experiment_configs
    from evaluation.reports.plots import fallbacks_cell
    from evaluation.reports.worlds_table import world_table
    from evaluation.studies.sensitivity import sensitivity_table

    out, _ = runs
    results = results_in(out)
    kinematic = [r for r in results if r["config"]["objective"] == "aefe"]
    physics = copy.deepcopy(kinematic)  # the same runs, said to be another world's: only the labels differ
    for r in physics:  # on its own ground, as each world's runs are
        r["config"]["world"] = "mujoco"
        for config in (r["config"], r["identity"]["config"]):
            config["terrain"] = "procedural"
    worlds = world_table(kinematic + physics)
    assert "| RMSE at 100 m | — (0/2 reached) | — (0/2 reached) | — |" in worlds
    assert "| fallbacks (cycles a run) |" in worlds

    sensitivity = sensitivity_table({"paper": results})
    assert f"| — (0/2 reached) | {fallbacks_cell(kinematic)} |" in sensitivity and "| fallbacks (cycles) |" in sensitivity

    # a horizons study folder: missions at n = 2, and DE cycles replayed
    study = tmp_path / "study"
    experiment = {"objectives": ["efe"], "planners": ["de"], "horizon": 2, "seeds": 2, "budget": 4.0}
    assert main(["sweep", "--workers", "1", "--no-progress", "--objectives", "efe", "--horizon", "2", "--seeds", "2",
                 "--budget", "4", "--out", str(study / "default" / "missions")]) == 0
    replay_all(experiment_configs({**experiment, "seeds": 1}), study / "default" / "cycles-n2", starts=1, warn_as=None)
    text = horizons.horizon_report(study)
    missions = results_in(study / "default" / "missions")
    row = next(line for line in text.splitlines() if line.startswith("| efe | 2 | de | 2 |"))
    assert "| — (0/2 reached) |" in row and row.endswith(f"| {fallbacks_cell(missions)} |")
    summary = json.loads((study / "default" / "cycles-n2" / "summary.json").read_text())
    de_row = next(line for line in text.splitlines() if line.startswith("| 2 | de | 1 |"))
    assert de_row.endswith(f"| {summary['de']['fallbacks']} of {summary['cycles']} |")


def test_the_fleet_study_blanks_times_no_mission_lasted_and_plot_reads_its_folder(tmp_path, capsys):
    out = tmp_path / "fleet"
    assert main(["fleet", "--seeds", "1", "--budget", "4", "--workers", "1", "--no-progress", "--out", str(out)]) == 0
    text = (out / "fleet.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith("| K = ")]
    assert len(rows) == 5
    for row in rows:  # 4 m missions last seconds: nothing at 120, 240 or 360 s
        assert row.count("— (0/1 reached)") == 6
    assert "fallbacks (cycles)" in text
    (out / "fleet.md").unlink()
    capsys.readouterr()
    # 6. plot reads the study's folder: the report again, nothing rerun
    assert main(["plot", str(out)]) == 0
    assert (out / "fleet.md").read_text() == text
    assert "fleet -> " in capsys.readouterr().out


# 3. fallback counts in every table -------------------------------------------------------------
def test_every_table_counts_the_fallback_cycles(runs, capsys):
    from evaluation.reports.plots import fallbacks_cell, final_table

    out, _ = runs
    results = [r for r in results_in(out) if r["config"]["objective"] == "aefe"]
    assert all(isinstance(r["fallbacks"], int) for r in results)
    edited = copy.deepcopy(results)
    edited[0]["fallbacks"] = 3
    edited[1]["fallbacks"] = 0
    assert fallbacks_cell(edited) == "3 (in 1 of 2 runs)"
    no_total = copy.deepcopy(results[0])  # counted from the plans' marks
    del no_total["fallbacks"]
    for k, plan in enumerate(no_total["plans"]):
        plan["fallback"] = k < 2
    assert fallbacks_cell([no_total]) == "2 (in 1 of 1 runs)"
    for plan in no_total["plans"]:  # an older version's: neither
        del plan["fallback"]
    assert fallbacks_cell([no_total, results[1]]) == "n/a (not recorded in 1 run)"
    table = final_table(edited)
    assert table.splitlines()[0].endswith("| fallbacks (cycles) |")
    assert "| 3 (in 1 of 2 runs) |" in table and "total over the pooled runs" in table


def test_the_compare_planners_summary_counts_fallbacks_and_plot_reads_its_folder(tmp_path, capsys):
    out = tmp_path / "compare"
    assert main(["compare-planners", "--objectives", "aefe", "--seeds", "1", "--budget", "4", "--casadi-starts", "1",
                 "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    table = (out / "summary.md").read_text()
    assert table.splitlines()[0].endswith("| fallbacks (cycles) |")
    for name in ("de", "casadi", "de+casadi"):
        assert isinstance(summary[name]["fallbacks"], int)
        assert f" {summary[name]['fallbacks']} of {summary['cycles']} |" in table
    (out / "summary.md").unlink()
    assert main(["plot", str(out)]) == 0
    assert (out / "summary.md").read_text() == table


# 4. plot on a disk that refuses the write is one line --------------------------------------------
def test_plot_that_cannot_write_a_figure_is_one_line_and_leaves_no_partial_file(runs):
    out, _ = runs
    (out / "comparison.png").mkdir()  # the figure's name is taken: the write fails for real
    plot = rover_ipp("plot", out)
    assert plot.returncode == 2, plot.stderr
    line = one_error_line(plot.stderr)
    assert line.startswith("rover-ipp plot: error: cannot write ") and "comparison.png" in line
    assert not list(out.glob(f"*{TEMP_MARKER}*")) and written(out) == ["comparison.png"]  # the folder only


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root writes into a read-only folder")
def test_plot_into_a_read_only_folder_is_one_line(runs):
    out, _ = runs
    os.chmod(out, 0o555)
    try:
        plot = rover_ipp("plot", out)
    finally:
        os.chmod(out, 0o755)
    assert plot.returncode == 2
    assert one_error_line(plot.stderr).startswith("rover-ipp plot: error: ") and written(out) == []


# 5. an ambiguous --run prefix ----------------------------------------------------------------------
def test_plot_run_refuses_a_prefix_that_several_runs_have(runs, capsys):
    out, field = runs
    assert sweep(out, "--objectives", "aefe", "--seeds", "1", "--field", str(field), "--budget", "5") == 0
    stems = sorted(p.stem for p in out.glob("aefe_de_kinematic_seed000_*.json"))
    assert len(stems) == 2
    assert main(["plot", str(out), "--run", "aefe_de_kinematic_seed000"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "matches 2 runs" in line and all(stem in line for stem in stems)
    assert written(out) == []
    assert main(["plot", str(out), "--run", stems[1]]) == 0  # a whole name is never ambiguous
    assert f"{stems[1]}.png" in written(out)


# 6. study folders and older results ---------------------------------------------------------------
def test_plot_of_a_horizons_mode_folder_names_what_to_plot(tmp_path, capsys):
    mode = tmp_path / "study" / "default"
    (mode / "missions").mkdir(parents=True)
    (mode / "cycles-n2").mkdir()
    assert main(["plot", str(mode)]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "one mode of a horizons study" in line and str(mode.parent) in line


def test_plot_skips_results_of_an_older_version_with_one_note(runs, capsys):
    out, _ = runs
    results = {p: json.loads(p.read_text()) for p in sorted(out.glob("aefe_*.json"))}
    (first, a), (second, b) = results.items()
    del a["fallbacks"]
    for plan in a["plans"]:
        plan.pop("fallback", None)
    (out / "old_a.json").write_text(json.dumps(a))
    del b["identity"]["config"]["planning_time"]  # a setting that older versions did not have
    (out / "old_b.json").write_text(json.dumps(b))
    capsys.readouterr()
    assert main(["plot", str(out), "--no-run-figure"]) == 0
    notes = capsys.readouterr().err.strip().splitlines()
    assert len(notes) == 1 and notes[0].startswith("rover-ipp plot: note: skipped 2 results of an older rover-ipp")
    table = (out / "comparison.md").read_text()
    assert "None" not in table and "| aEFE | 2 |" in table


# 7. readable regret ticks ------------------------------------------------------------------------
def test_the_regret_axis_labels_ticks_within_one_decade(runs):
    from evaluation.reports.plots import comparison_plot

    out, _ = runs
    results = results_in(out)
    for k, r in enumerate(results):  # regrets between 0.2 and 0.5: less than a decade
        n = len(r["metrics"]["simple_regret"])
        r["metrics"]["simple_regret"] = list(np.linspace(0.5, 0.2 + 0.01 * k, n))
    fig = comparison_plot(results)
    fig.canvas.draw()
    ax = fig.axes[1]
    lo, hi = ax.get_ylim()
    labels = [t.get_text() for t, loc in zip(ax.get_yticklabels(), ax.get_yticks()) if lo <= loc <= hi]
    assert len(labels) >= 2 and all(isinstance(s, str) and s.strip() for s in labels), labels


# 8. --out that is a file ---------------------------------------------------------------------------
@pytest.mark.parametrize("command", [
    ["run", "--budget", "3"], ["sweep", "--objectives", "ei", "--seeds", "1", "--budget", "3"],
    ["sensitivity", "--variants", "paper", "--seeds", "1", "--budget", "3"],
    ["compare-planners", "--seeds", "1", "--budget", "3"], ["horizons", "--seeds", "1", "--budget", "3"],
    ["fleet", "--seeds", "1", "--budget", "3"], ["demo", "--budget", "3"]], ids=lambda c: c[0])
def test_an_out_that_is_a_file_is_said_so(tmp_path, capsys, command):
    target = tmp_path / "results.txt"
    target.write_text("mine\n")
    assert main([*command, "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.rstrip().endswith(f"--out {target} is a file, not a folder"), err
    assert target.read_text() == "mine\n"
