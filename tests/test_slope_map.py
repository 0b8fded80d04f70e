"""The slope map: the ground steeper than the slope limit for the Husky's footprint, under the
paths of the run figure and the video's belief panel."""

import math

import numpy as np
import pytest

from evaluation.core.components import build_field
from evaluation.core.config import EpisodeConfig
from evaluation.core.settings import DEFAULT_MAX_SLOPE_DEG
from evaluation.core.mission import episode_seeds, make_world, run_episode
from evaluation.core.planning import HUSKY_FOOTPRINT, terrain_grid
from evaluation.reports.slope_map import config_terrain, result_slope_map, slope_map
from planners.energy import TerrainGrid
from rover_env.terrain import ELEVATION_RANGE, EXTENT, SPACING, crater_heights, crater_layout, ramp_heights

DOMAIN = [[0.0, 20.0], [0.0, 20.0]]
RAMP_START = 8.0  # m: ramp_heights' default foot
# Every wheel lies within the footprint's half-diagonal of its centre, whatever the heading.
REACH = math.hypot(HUSKY_FOOTPRINT.half_length, HUSKY_FOOTPRINT.half_width)


def ramp(slope_deg):
    return TerrainGrid(ramp_heights(slope_deg), (EXTENT, EXTENT))


def ramp_zones(slope_map_, slope_deg):
    """Masks of the grid points whose footprint lies wholly on the ramp's plane (every wheel a
    grid cell clear of its foot and its top) and of those wholly on the flat before it or the
    plateau after it."""
    top = RAMP_START + ELEVATION_RANGE / math.tan(math.radians(slope_deg))
    x = np.broadcast_to(slope_map_.xs, slope_map_.tilt_deg.shape)
    on_ramp = (x >= RAMP_START + REACH + SPACING) & (x <= top - REACH - SPACING)
    off_ramp = (x <= RAMP_START - REACH - SPACING) | (x >= top + REACH + SPACING)
    return on_ramp, off_ramp


def test_a_planar_ramps_footprint_tilt_is_its_slope_and_below_the_limit_forbids_nothing():
    slope = slope_map(ramp(15.0), 20.0, DOMAIN)
    on_ramp, off_ramp = ramp_zones(slope, 15.0)
    assert on_ramp.sum() > 20 * len(slope.ys) and off_ramp.sum() > 20 * len(slope.ys)
    # On a plane of gradient g the footprint tilts by atan|g| at every heading (bilinear
    # interpolation of a plane is exact); on the level ground it does not tilt.
    np.testing.assert_allclose(slope.tilt_deg[on_ramp], 15.0, atol=1e-9)
    np.testing.assert_allclose(slope.tilt_deg[off_ramp], 0.0, atol=1e-9)
    assert slope.limited and slope.limit_deg == 20.0
    assert not slope.forbidden.any() and not slope.any_forbidden


def test_a_ramp_steeper_than_the_limit_is_forbidden_where_the_footprint_stands_on_it():
    slope = slope_map(ramp(25.0), 20.0, DOMAIN)
    on_ramp, off_ramp = ramp_zones(slope, 25.0)
    np.testing.assert_allclose(slope.tilt_deg[on_ramp], 25.0, atol=1e-9)
    assert slope.forbidden[on_ramp].all() and not slope.forbidden[off_ramp].any()
    # between the two, the footprint straddles the ramp's foot or top: forbidden at most a
    # footprint's reach beyond the plane
    x = np.broadcast_to(slope.xs, slope.tilt_deg.shape)
    top = RAMP_START + ELEVATION_RANGE / math.tan(math.radians(25.0))
    assert x[slope.forbidden].min() > RAMP_START - REACH and x[slope.forbidden].max() < top + REACH
    assert slope.label == "steeper than 20°"


def test_without_a_limit_the_ground_steeper_than_the_default_limit_is_shown_and_labelled_so():
    limited, free = slope_map(ramp(25.0), DEFAULT_MAX_SLOPE_DEG, DOMAIN), slope_map(ramp(25.0), 90.0, DOMAIN)
    assert not free.limited and free.limit_deg == DEFAULT_MAX_SLOPE_DEG
    np.testing.assert_array_equal(free.forbidden, limited.forbidden)
    assert free.label == f"steeper than {DEFAULT_MAX_SLOPE_DEG:g}° (the default limit; this run had none)"


def test_flat_ground_has_no_slope_map():
    assert slope_map(None, 20.0, DOMAIN) is None
    assert slope_map(ramp(0.0), 20.0, DOMAIN) is None  # every height equal
    assert result_slope_map({"config": {"terrain": "flat", "seed": 0, "max_slope": 20.0}}, DOMAIN) is None
    assert result_slope_map({"config": {"seed": 0}}, DOMAIN) is None  # an older version's: no terrain recorded


@pytest.mark.parametrize("bad, message", [(0.0, r"max_slope must be .* in \(0, 90\]"), (95.0, "got 95.0")])
def test_a_bad_limit_is_a_one_line_error(bad, message):
    with pytest.raises(ValueError, match=message):
        slope_map(ramp(25.0), bad, DOMAIN)


@pytest.fixture(scope="module")
def craters():
    return slope_map(TerrainGrid(crater_heights(), (EXTENT, EXTENT)), 20.0, DOMAIN)


def polar(slope, crater):
    """``(r / R, bearing from the breach in (-pi, pi])`` of every grid point about ``crater``."""
    gx, gy = np.meshgrid(slope.xs, slope.ys)
    dx, dy = gx - crater.centre[0], gy - crater.centre[1]
    bearing = np.arctan2(dy, dx) - crater.breach
    return np.hypot(dx, dy) / crater.radius, np.arctan2(np.sin(bearing), np.cos(bearing))


@pytest.mark.parametrize("index", range(len(crater_layout())))
def test_on_the_craters_the_walls_are_forbidden_and_the_floors_and_breaches_are_not(craters, index):
    crater = crater_layout()[index]
    r, bearing = polar(craters, crater)
    near = r <= 1.2
    forbidden = craters.forbidden & near
    # The wall falls as a smoothstep from the rim (r = R) to the floor (0.55 R), steepest half way
    # (26-31 degrees by design); the footprint, 0.38 m each way, averages it, so the forbidden
    # ground is a band of the wall about its middle, closed all round but for the breach.
    wall = (r >= 0.65) & (r <= 0.9) & (np.abs(bearing) > 2 * 0.5)
    assert (craters.forbidden & wall).sum() * (craters.xs[1] - craters.xs[0]) ** 2 > 3.0  # m^2
    assert r[forbidden].min() > 0.55 and r[forbidden].max() < 1.05
    for off_breach in np.linspace(1.2, 2 * np.pi - 1.2, 24):  # every bearing off the breach crosses forbidden ground
        ray = near & (np.abs(np.angle(np.exp(1j * (bearing - off_breach)))) < 0.05)
        assert craters.forbidden[ray].any()
    assert not craters.forbidden[near & (r <= 0.5)].any()  # the floor, where the ice is
    assert not craters.forbidden[near & (np.abs(bearing) <= 0.25)].any()  # the breach: the way in
    assert craters.tilt_deg[near & (r <= 0.5)].max() < 18.0  # within the planners' limit less its margin


def test_on_the_craters_only_the_walls_are_forbidden(craters):
    on_a_crater = np.any([polar(craters, crater)[0] <= 1.2 for crater in crater_layout()], axis=0)
    assert craters.forbidden.any() and not craters.forbidden[~on_a_crater].any()  # nor the swells, ejecta, boulders


def test_on_the_craters_the_default_start_is_not_forbidden(craters):
    i, j = np.argmin(np.abs(craters.ys - 10.0)), np.argmin(np.abs(craters.xs - 10.0))
    near_start = (np.abs(craters.ys - 10.0)[:, None] <= 1.0) & (np.abs(craters.xs - 10.0)[None, :] <= 1.0)
    assert not craters.forbidden[near_start].any() and craters.tilt_deg[i, j] < 5.0


def test_a_results_terrain_is_the_ground_its_world_drove_on():
    config = EpisodeConfig(terrain="procedural", seed=4).validate()
    world = make_world(config, build_field(config.field, config.field_params), episode_seeds(config.seed)[0])
    ground = terrain_grid(world)
    recorded = config_terrain(config.to_dict())  # what a result's "config" holds
    np.testing.assert_array_equal(recorded.heights, ground.heights)
    assert recorded.extent == ground.extent


# The run figure: a short kinematic run on the craters, and the same on flat ground.
SHORT_CRATERS = dict(world="kinematic", terrain="craters", field="crater-ice", objective="aefe", seed=1, budget=12.0)


@pytest.fixture(scope="module")
def crater_run():
    return run_episode(EpisodeConfig(**SHORT_CRATERS))


def overlays(fig, shape):
    """The RGBA images of ``shape + (4,)`` drawn on ``fig``'s axes: ``[(axes, image)]``."""
    return [(ax, im) for ax in fig.axes for im in ax.get_images() if im.get_array().shape == shape + (4,)]


def test_the_run_figure_shows_the_forbidden_ground_under_the_paths(crater_run):
    from evaluation.reports.plots import run_plot

    fig = run_plot(crater_run)
    slope = result_slope_map(crater_run, DOMAIN)
    assert slope.any_forbidden
    shown = overlays(fig, slope.forbidden.shape)
    titles = {ax.get_title() for ax, _ in shown}
    assert titles == {"Posterior std", "Sample order"}
    for ax, image in shown:
        assert tuple(image.get_extent()) == slope.extent
        np.testing.assert_array_equal(np.asarray(image.get_array())[..., 3] > 0, slope.forbidden)
        assert image.get_zorder() < min(line.get_zorder() for line in ax.get_lines())  # under the paths
        assert "steeper than 20°" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_a_limit_free_runs_figure_labels_the_default_limit(crater_run):
    from evaluation.reports.plots import run_plot

    free = {**crater_run, "config": {**crater_run["config"], "max_slope": 90.0}}
    fig = run_plot(free)
    labels = {t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()}
    assert f"steeper than {DEFAULT_MAX_SLOPE_DEG:g}° (the default limit; this run had none)" in labels


def test_a_flat_runs_figure_draws_no_slope_map():
    from evaluation.reports.plots import run_plot

    flat = run_episode(EpisodeConfig(**{**SHORT_CRATERS, "terrain": "flat"}))
    fig = run_plot(flat)
    assert not [im for ax in fig.axes for im in ax.get_images() if im.get_array().ndim == 3]
    assert not any("steeper" in t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts())


def test_a_terrain_files_run_is_mapped_from_the_file_and_not_once_it_is_gone(tmp_path):
    from evaluation.reports.plots import run_plot

    path = tmp_path / "ramp.npy"
    np.save(path, ramp_heights(25.0, start_x=12.0))  # the default start (10, 10) stays level
    result = run_episode(EpisodeConfig(world="kinematic", terrain=str(path), seed=1, budget=6.0))
    slope = result_slope_map(result, DOMAIN)
    x = np.broadcast_to(slope.xs, slope.tilt_deg.shape)
    assert slope.forbidden[(x > 12.0 + REACH + SPACING) & (x < 15.0)].all() and not slope.forbidden[x < 11.0].any()
    assert overlays(run_plot(result), slope.forbidden.shape)
    path.unlink()
    fig = run_plot(result)
    assert not overlays(fig, slope.forbidden.shape)
    assert f"slope map not drawn: terrain {path}: " in fig._suptitle.get_text()
