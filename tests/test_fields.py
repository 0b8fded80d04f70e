"""Hidden fields: standardisation, sources and error messages."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.interpolate
import scipy.optimize

from rover_env.fields import (
    DEFAULT_BUMPS,
    FieldError,
    default_field,
    gaussian_bumps_field,
    grid_field,
    load_field,
)


def cell_centres(domain, n):
    domain = np.asarray(domain, dtype=float)
    xs = domain[0, 0] + (np.arange(n) + 0.5) * (domain[0, 1] - domain[0, 0]) / n
    ys = domain[1, 0] + (np.arange(n) + 0.5) * (domain[1, 1] - domain[1, 0]) / n
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx, gy], axis=-1)


# ------------------------------------------------------------------------------------------
# the default field
def test_default_field_is_standardised_over_the_domain():
    field = default_field()
    values = field(cell_centres(field.domain, 256))
    assert abs(values.mean()) < 1e-10 and abs(values.std() - 1.0) < 1e-10
    finer = field(cell_centres(field.domain, 512))
    assert abs(finer.mean()) < 1e-2 and abs(finer.std() - 1.0) < 1e-2


def test_default_field_is_the_two_bump_formula_standardised():
    field = default_field()
    centres = np.array([b["center"] for b in DEFAULT_BUMPS])
    sigmas = np.array([b["sigma"] for b in DEFAULT_BUMPS])
    heights = np.array([b["height"] for b in DEFAULT_BUMPS])

    def raw(p):
        d2 = ((p[..., None, :] - centres) ** 2).sum(-1)
        return (heights * np.exp(-0.5 * d2 / sigmas**2)).sum(-1)

    grid = raw(cell_centres([[0, 20], [0, 20]], 256))
    rng = np.random.default_rng(0)
    points = rng.uniform(0.0, 20.0, size=(100, 2))
    np.testing.assert_allclose(field(points), (raw(points) - grid.mean()) / grid.std(), atol=1e-12)


def test_default_field_has_a_unique_global_maximum_near_5_6():
    field = default_field()
    xs, ys, values = field.grid(401)  # 5 cm spacing
    i, j = np.unravel_index(np.argmax(values), values.shape)
    assert abs(xs[j] - 5.0) <= 0.05 and abs(ys[i] - 6.0) <= 0.05
    peak = scipy.optimize.minimize(lambda p: -field(p), [xs[j], ys[i]], method="Nelder-Mead",
                                   options={"xatol": 1e-6, "fatol": 1e-12})
    # on x = 5 the peak solves d/dy [e^{-(y-6)^2 / 12.5} + 0.7 e^{-(y-16)^2 / 18}] = 0; the
    # second bump pulls it about 0.7 e^{-100/18} (10/9) / (1/6.25) = 1.9 cm toward y = 16
    def slope(y):
        return (-(y - 6.0) / 6.25 * np.exp(-((y - 6.0) ** 2) / 12.5)
                - 0.7 * (y - 16.0) / 9.0 * np.exp(-((y - 16.0) ** 2) / 18.0))

    y_peak = scipy.optimize.brentq(slope, 5.9, 6.2, xtol=1e-12)
    assert 0.015 < y_peak - 6.0 < 0.025
    np.testing.assert_allclose(peak.x, [5.0, y_peak], atol=1e-4)
    # the other bump is a strictly lower local maximum; away from (5, 6) nothing comes close
    second = scipy.optimize.minimize(lambda p: -field(p), [5.0, 16.0], method="Nelder-Mead")
    assert np.linalg.norm(second.x - [5.0, 16.0]) < 0.02
    assert -second.fun < -peak.fun - 0.1
    gx, gy = np.meshgrid(xs, ys)
    far = np.hypot(gx - 5.0, gy - 6.0) > 1.0
    assert values[far].max() < -peak.fun - 0.05


def test_grid_returns_values_indexed_row_y_column_x():
    field = default_field()
    xs, ys, values = field.grid(5)
    np.testing.assert_array_equal(xs, [0, 5, 10, 15, 20])
    assert values[1, 3] == pytest.approx(float(field(np.array([15.0, 5.0]))))
    assert field.contains(np.array([[0.0, 20.0], [20.0, 20.0], [20.01, 5.0]])).tolist() == [
        True, True, False]


# ------------------------------------------------------------------------------------------
# JSON bump files
def test_json_bump_file_round_trips_to_gaussian_bumps_field(tmp_path):
    domain = [[-2.0, 8.0], [1.0, 5.0]]
    bumps = [{"center": [0.0, 2.0], "sigma": 1.5, "height": 2.0},
             {"center": [6.0, 4.0], "sigma": 0.7, "height": -1.0}]
    path = tmp_path / "bumps.json"
    path.write_text(json.dumps({"domain": domain, "bumps": bumps}))
    loaded = load_field(path)
    direct = gaussian_bumps_field(domain, bumps)
    rng = np.random.default_rng(1)
    points = rng.uniform([-2.0, 1.0], [8.0, 5.0], size=(200, 2))
    np.testing.assert_array_equal(loaded(points), direct(points))
    np.testing.assert_array_equal(loaded.domain, domain)
    assert str(path) in loaded.description


def test_load_field_default_spellings():
    points = np.random.default_rng(2).uniform(0, 20, size=(10, 2))
    np.testing.assert_array_equal(load_field(None)(points), default_field()(points))
    np.testing.assert_array_equal(load_field("default")(points), default_field()(points))


# ------------------------------------------------------------------------------------------
# .npy grids
GRID = np.array([[0.0, 1.0, 4.0, 2.0],
                 [3.0, -1.0, 0.5, 5.0],
                 [2.0, 2.0, -3.0, 1.0]])  # rows along y (3), columns along x (4)


def grid_reference(values, domain=((0.0, 20.0), (0.0, 20.0))):
    """Bilinear interpolation by scipy, standardised on the 256 x 256 cell centres."""
    rows, cols = values.shape
    xs = np.linspace(domain[0][0], domain[0][1], cols)
    ys = np.linspace(domain[1][0], domain[1][1], rows)
    interp = scipy.interpolate.RegularGridInterpolator((ys, xs), values, method="linear")

    def raw(points):
        return interp(np.asarray(points)[..., ::-1])

    grid = raw(cell_centres(domain, 256))
    return xs, ys, lambda p: (raw(p) - grid.mean()) / grid.std(), grid.mean(), grid.std()


def test_npy_grid_is_exact_at_nodes(tmp_path):
    path = tmp_path / "grid.npy"
    np.save(path, GRID)
    field = load_field(path)
    xs, ys, _, offset, scale = grid_reference(GRID)
    np.testing.assert_allclose(xs, [0, 20 / 3, 40 / 3, 20])
    np.testing.assert_allclose(ys, [0, 10, 20])
    gx, gy = np.meshgrid(xs, ys)
    nodes = np.stack([gx, gy], axis=-1)
    np.testing.assert_allclose(field(nodes), (GRID - offset) / scale, atol=1e-12)
    assert str(path) in field.description


def test_npy_grid_is_bilinear_between_nodes(tmp_path):
    path = tmp_path / "grid.npy"
    np.save(path, GRID)
    field = load_field(path)
    _, _, reference, offset, scale = grid_reference(GRID)
    rng = np.random.default_rng(3)
    points = rng.uniform(0.0, 20.0, size=(300, 2))
    np.testing.assert_allclose(field(points), reference(points), atol=1e-12)
    # by hand: x = 10 (half-way between columns 1 and 2), y = 5 (half-way between rows 0 and 1)
    raw = 0.25 * (GRID[0, 1] + GRID[0, 2] + GRID[1, 1] + GRID[1, 2])  # = 1.125
    assert float(field(np.array([10.0, 5.0]))) == pytest.approx((1.125 - offset) / scale, abs=1e-12)
    assert raw == 1.125
    # along an edge the field is linear: x = 20 / 3 + 0.3 * 20 / 3 on row 2 (y = 20)
    x = 20 / 3 * 1.3
    expected = 0.7 * GRID[2, 1] + 0.3 * GRID[2, 2]
    assert float(field(np.array([x, 20.0]))) == pytest.approx((expected - offset) / scale, abs=1e-12)


def test_grid_field_standardises_over_cell_centres():
    field = grid_field(GRID)
    values = field(cell_centres(field.domain, 256))
    assert abs(values.mean()) < 1e-12 and abs(values.std() - 1.0) < 1e-12


# ------------------------------------------------------------------------------------------
# errors
def _write(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "name, content",
    [
        ("missing.json", None),
        ("missing.npy", None),
        ("bad.json", "{not json"),
        ("empty_domain.json", json.dumps({"domain": [[0, 0], [0, 20]],
                                          "bumps": [{"center": [1, 1], "sigma": 1, "height": 1}]})),
        ("negative_sigma.json", json.dumps({"domain": [[0, 20], [0, 20]],
                                            "bumps": [{"center": [1, 1], "sigma": -1, "height": 1}]})),
        ("wrong_keys.json", json.dumps({"domain": [[0, 20], [0, 20]], "bump": []})),
        ("extra_key.json", json.dumps({"domain": [[0, 20], [0, 20]], "bumps": [], "x": 1})),
        ("missing_height.json", json.dumps({"domain": [[0, 20], [0, 20]],
                                            "bumps": [{"center": [1, 1], "sigma": 1}]})),
        ("no_bumps.json", json.dumps({"domain": [[0, 20], [0, 20]], "bumps": []})),
        ("bad_domain.json", json.dumps({"domain": [0, 20], "bumps": []})),
        ("wrong.txt", "hello"),
    ],
)
def test_bad_field_files_raise_field_error_naming_the_file(tmp_path, name, content):
    path = tmp_path / name
    if content is not None:
        path.write_text(content)
    with pytest.raises(FieldError) as info:
        load_field(path)
    assert str(path) in str(info.value)
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize("array", [np.arange(5.0), np.zeros((2, 2, 2)), np.ones((3, 3)),
                                   np.array([[1.0, np.nan], [0.0, 1.0]]), np.zeros((1, 4))])
def test_bad_npy_grids_raise_field_error_naming_the_file(tmp_path, array):
    path = tmp_path / "grid.npy"
    np.save(path, array)
    with pytest.raises(FieldError) as info:
        load_field(path)
    assert str(path) in str(info.value)


def test_unreadable_npy_raises_field_error_naming_the_file(tmp_path):
    path = _write(tmp_path / "broken.npy", "not an npy file")
    with pytest.raises(FieldError, match="broken.npy"):
        load_field(path)
