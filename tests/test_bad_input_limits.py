"""Bad input that used to escape as a traceback or a crash (issue 19): a damaged planning-rates
cache is set aside with one warning, a video larger than the offscreen framebuffer is refused
before anything is written (and a film that fails leaves no file), and every size setting has
an upper bound that keeps memory in hand: one line on stderr, exit status 2, nothing written."""

import json
import math
from pathlib import Path

import pytest

from evaluation.cli import main
from evaluation.core.config import ConfigError, EpisodeConfig
from planners.calibration import CACHE_ENV, planning_rates

ROOT = Path(__file__).resolve().parents[1]
GOOD = {"plans_per_second": 40000.0, "plans_per_start": 200.0, "plans_per_ipopt_start": 400.0}


def one_line(err: str) -> bool:
    return err.count("\n") == 1 and "Traceback" not in err


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """The rates file of a private cache directory (never the user's)."""
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    (tmp_path / "cache").mkdir()
    return tmp_path / "cache" / "planning_rates.json"


# ------------------------------------------------------------------------------------------
# the planning-rates cache
DAMAGED_ENTRIES = [
    ({**GOOD, "extra": 1}, "unknown key 'extra'; allowed: plans_per_second, plans_per_start, plans_per_ipopt_start"),
    ({"plans_per_second": 40000.0, "plans_per_ipopt_start": 400.0}, "plans_per_start is missing"),
    ({**GOOD, "plans_per_start": "fast"}, "plans_per_start must be a finite number > 0, got 'fast'"),
    ({**GOOD, "plans_per_second": -5}, "plans_per_second must be a finite number > 0, got -5"),
    ({**GOOD, "plans_per_start": 0}, "plans_per_start must be a finite number > 0, got 0"),
    ({**GOOD, "plans_per_second": math.inf}, "plans_per_second must be a finite number > 0, got inf"),
    ({**GOOD, "plans_per_start": True}, "plans_per_start must be a finite number > 0, got True"),
    ([40000.0, 200.0], "must be an object of plans_per_second"),
]


@pytest.mark.parametrize("entry, message", DAMAGED_ENTRIES)
def test_a_damaged_cache_entry_is_set_aside_with_one_warning_and_the_sound_ones_kept(cache, capsys, entry, message):
    """Entry 5 is damaged, entry 3 (the one asked for) is sound: nothing is measured, the file
    is kept as it was under ``.damaged`` and the fresh file holds the sound entry alone."""
    text = json.dumps({"3": GOOD, "5": entry})
    cache.write_text(text)
    assert planning_rates(3).plans_per_start == 200.0
    err = capsys.readouterr().err
    assert one_line(err) and err.startswith("rover-ipp: warning: planning-rates cache ")
    assert str(cache) in err and f"entry '5': {message}" in err and "set aside as planning_rates.json.damaged" in err
    assert cache.with_name("planning_rates.json.damaged").read_text() == text
    assert json.loads(cache.read_text()) == {"3": GOOD}
    planning_rates(3)  # the fresh file is sound: no second warning
    assert capsys.readouterr().err == ""


def test_a_second_damaged_cache_does_not_overwrite_the_first_set_aside(cache, capsys):
    for k, text in enumerate(['{"3": ' + json.dumps(GOOD) + ', "x": 1}', '{"3": ' + json.dumps(GOOD) + ', "0": {}}']):
        cache.write_text(text)
        planning_rates(3)
        aside = cache.with_name("planning_rates.json.damaged" + (f".{k}" if k else ""))
        assert aside.read_text() == text and aside.name in capsys.readouterr().err
    assert sorted(p.name for p in cache.parent.iterdir()) == [
        "planning_rates.json", "planning_rates.json.damaged", "planning_rates.json.damaged.1"]


def test_calibrate_sets_a_cache_holding_a_json_list_aside_and_measures(cache, capsys):
    cache.write_text("[1, 2]")  # was: AttributeError: 'list' object has no attribute 'get'
    assert main(["calibrate", "--horizons", "2"]) == 0
    captured = capsys.readouterr()
    assert one_line(captured.err) and "must be a JSON object of horizon -> rates, got an array" in captured.err
    assert cache.with_name("planning_rates.json.damaged").read_text() == "[1, 2]"
    measured = json.loads(cache.read_text())["2"]
    assert set(measured) == set(GOOD) and all(v > 0 for v in measured.values())
    assert f"rates -> {cache}" in captured.out


def test_a_planning_time_run_remeasures_a_damaged_entry_it_needs(cache, capsys, tmp_path):
    """The entry the run needs has an extra key (was: TypeError from PlanningRates(**entry)):
    set aside, measured anew, and the run records the new rates."""
    text = json.dumps({"2": {**GOOD, "note": "hand-edited"}})
    cache.write_text(text)
    out = tmp_path / "out"
    assert main(["run", "--planning-time", "0.01", "--horizon", "2", "--budget", "2", "--no-progress",
                 "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert one_line(err) and "entry '2': unknown key 'note'" in err
    assert cache.with_name("planning_rates.json.damaged").read_text() == text
    measured = json.loads(cache.read_text())["2"]
    assert set(measured) == set(GOOD) and measured != GOOD
    (result,) = out.glob("*.json")
    assert json.loads(result.read_text())["config"]["planning_rates"] == measured


def test_a_recorded_config_with_damaged_rates_is_a_config_error(cache):
    with pytest.raises(ConfigError, match=r"planning_rates \(a recorded run's rates\): plans_per_second must be "
                                          r"a finite number > 0, got 'x'"):
        EpisodeConfig(planning_time=0.05, planning_rates={**GOOD, "plans_per_second": "x"}).validate()


# ------------------------------------------------------------------------------------------
# videos
@pytest.mark.parametrize("size, message", [
    ("100000x100000", "video width must be a multiple of 16 from 64 to 1280 pixels (the offscreen framebuffer "
                      "of mars_world.xml is 1280 x 960), got 100000"),
    ("640x1280", "video height must be a multiple of 16 from 64 to 960 pixels"),  # was: ValueError, an empty .mp4
])
def test_a_video_larger_than_the_framebuffer_is_refused_before_anything_is_written(tmp_path, capsys, size, message):
    video, out = tmp_path / "film" / "x.mp4", tmp_path / "out"
    assert main(["run", "--world", "mujoco", "--budget", "1", "--video", str(video), "--video-size", size,
                 "--no-progress", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert one_line(err) and message in err
    assert not video.parent.exists() and not out.exists()


def test_the_video_bound_is_the_compiled_models_framebuffer():
    from rover_env.cameras import offscreen_size
    from rover_env.rover import read_model

    view = read_model().model.vis.global_
    assert offscreen_size() == (view.offwidth, view.offheight)


def test_a_view_the_framebuffer_cannot_hold_leaves_the_file_at_the_path_as_it_was(tmp_path):
    import rover_env
    from rover_env.rendering import ExploreVideo

    env = rover_env.load("explore", task_kwargs={"random": 0, "terrain": "flat", "budget": 4.0})
    env.reset()
    callbacks = list(env.task.tick_callbacks)
    path = tmp_path / "drive.mp4"
    path.write_bytes(b"an earlier video")
    width, height = env.physics.model.vis.global_.offwidth, env.physics.model.vis.global_.offheight
    with pytest.raises(ValueError, match=f"does not fit the model's {width} x {height} offscreen framebuffer"):
        ExploreVideo(env, path, camera="top_down", width=width, height=height + 16)
    assert path.read_bytes() == b"an earlier video" and [p.name for p in tmp_path.iterdir()] == ["drive.mp4"]

    def broken_panel(physics):
        raise RuntimeError("no panel today")

    with pytest.raises(RuntimeError, match="no panel today"):  # after the file was opened: it is removed
        ExploreVideo(env, path, camera="top_down", width=128, height=96, side_panel=broken_panel, panel_width=96)
    assert path.read_bytes() == b"an earlier video" and [p.name for p in tmp_path.iterdir()] == ["drive.mp4"]
    assert env.task.tick_callbacks == callbacks


@pytest.fixture
def breaking_planner():
    """A plug-in planner that plans its first cycle as DE and fails in its second, after the
    video has been opened and has frames."""
    from planners import PLANNERS
    from planners.de import DEPlanner

    class BreaksInCycleTwo:
        def __init__(self):
            self.de, self.cycles = DEPlanner(), 0

        def plan(self, scorer, rng):
            self.cycles += 1
            if self.cycles == 2:
                raise RuntimeError("the planner broke in cycle 2")
            return self.de.plan(scorer, rng)

    PLANNERS.register("breaks", factory=BreaksInCycleTwo)
    try:
        yield "breaks"
    finally:
        PLANNERS._components.pop("breaks")


def test_an_episode_that_fails_while_filming_leaves_no_video_and_keeps_the_earlier_one(tmp_path, breaking_planner):
    from evaluation.core.mission import run_episode
    from evaluation.reports.filming import VideoRecorder
    from evaluation.reports.video import VideoOptions

    path, still = tmp_path / "episode.mp4", tmp_path / "last.png"
    path.write_bytes(b"an earlier video")
    options = VideoOptions(path, camera="top_down", timelapse=12, width=160, height=128, still=still).validate()
    with pytest.raises(RuntimeError, match="the planner broke in cycle 2"):
        run_episode(EpisodeConfig(planner=breaking_planner, world="mujoco", budget=8.0), observers=[VideoRecorder(options)])
    assert path.read_bytes() == b"an earlier video"  # was: replaced by the failed episode's partial film
    assert [p.name for p in tmp_path.iterdir()] == ["episode.mp4"]  # no still, no partial file
    # an episode that finishes replaces it with its film, and leaves no partial file either
    result = run_episode(EpisodeConfig(world="mujoco", budget=3.0), observers=[VideoRecorder(options)])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode.mp4", "last.png"]
    assert path.read_bytes()[4:8] == b"ftyp" and result["video"]["frames"] > 1


# ------------------------------------------------------------------------------------------
# size settings
BAD_SIZES = [
    (["run", "--config", "{resolution}"], "metric_resolution must be an integer from 2 to 1000, got 100000"),
    (["sweep", "--seeds", str(10**12)], "--seeds must be from 1 to 100000"),
    (["sweep", "--config", "{seeds}"], "seeds must be a count from 1 to 100000 or a list of at most 100000 "
                                       "seeds >= 0 (each run's config is held in memory), got 1000000000000"),
    (["sweep", "--config", "{grid}"], "the experiment describes up to 2000000 runs"),
    (["sweep", "--seeds", "1", "--workers", "100000"], "--workers must be from 1 to 64"),
    (["sensitivity", "--seeds", str(10**12)], "--seeds must be from 1 to 100000"),
    (["sensitivity", "--seeds", "1", "--workers", "1000"], "--workers must be from 1 to 64"),
    (["horizons", "--seeds", str(10**12)], "--seeds must be from 1 to 100000"),
    (["horizons", "--replay-seeds", str(10**9)], "--replay-seeds must be from 1 to 100000"),
    (["fleet", "--workers", "1000"], "--workers must be from 1 to 64"),
    (["compare-planners", "--seeds", "1", "--casadi-starts", str(10**6)], "--casadi-starts must be from 1 to 256"),
    (["run", "--planner", "casadi", "--planner-param", "starts=100000"], "starts must be an integer from 1 to 256"),
    (["run", "--planner-param", "popsize=100000"], "popsize must be an integer from 1 to 1000"),
    (["run", "--planner", "casadi", "--planning-time", "100"],
     "--planning-time 100 s buys more work than planner casadi allows at this machine's rates: planner casadi: "
     "starts must be an integer from 1 to 256, got 20000"),  # 100 s x 40000 / 200 a start
    (["run", "--num-initial", "100000"], "--num-initial must be an integer from 1 to 500"),
    (["run", "--rovers", "100000"], "--rovers must be an integer from 1 to 8"),
]


@pytest.mark.parametrize("args, message", BAD_SIZES)
def test_a_size_beyond_its_bound_is_one_line_exit_2_and_writes_nothing(tmp_path, cache, capsys, args, message):
    cache.write_text(json.dumps({"3": GOOD}))
    files = {"resolution": tmp_path / "resolution.toml", "seeds": tmp_path / "seeds.toml", "grid": tmp_path / "grid.toml"}
    files["resolution"].write_text("metric_resolution = 100000\n")
    files["seeds"].write_text(f"seeds = {10**12}\n")
    files["grid"].write_text("objectives = ['aefe']\nseeds = 100000\nbudget = [" + ", ".join(
        str(10 + b) for b in range(20)) + "]\n")
    out = tmp_path / "out"
    assert main([*(a.format(**files) for a in args), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert one_line(err) and message in err
    assert not out.exists()


# ------------------------------------------------------------------------------------------
# small defects
def test_the_kinematic_world_is_described_with_its_clock(capsys):
    assert main(["components", "--kind", "world"]) == 0
    kinematic = next(line for line in capsys.readouterr().out.splitlines() if line.strip().startswith("kinematic"))
    assert "no clock" not in kinematic and "the speed model's clock" in kinematic


def test_no_wheel_files_are_kept_in_the_repository_root():
    assert not list(ROOT.glob("*.whl"))
