"""The benchmark's field suite: the manifest against the files, the split, the statistics, the
generator, and the refusal of a changed file."""

import json
import shutil

import numpy as np
import pytest

from evaluation.core.inputs import file_sha256
from evaluation.suite import (FAMILIES, MANIFEST, METRIC_RESOLUTION, SuiteError, generate_suite, gp_prior_grid,
                              load_suite, suite_folder)
from rover_env.fields import load_field


@pytest.fixture(scope="module")
def manifest():
    return json.loads((suite_folder("v1") / MANIFEST).read_text())


def test_every_file_is_present_and_matches_its_sha256(manifest):
    folder = suite_folder("v1")
    listed = set()
    for entry in manifest["fields"]:
        assert file_sha256(folder / entry["file"]) == entry["sha256"]
        listed.add(entry["file"])
        if entry["terrain"]:
            assert file_sha256(folder / entry["terrain"]) == entry["terrain_sha256"]
            listed.add(entry["terrain"])
    assert {p.name for p in folder.iterdir()} == listed | {MANIFEST}  # nothing unlisted ships beside them
    assert len(load_suite().fields) == 40


def test_families_and_the_split_are_as_documented(manifest):
    entries = manifest["fields"]
    assert {f: sum(e["family"] == f for e in entries) for f in FAMILIES} == FAMILIES
    for family in FAMILIES:
        members = [e for e in entries if e["family"] == family]
        # alternating in generation order: even index train, odd test
        assert [e["split"] for e in members] == ["train" if k % 2 == 0 else "test" for k in range(len(members))]
    suite = load_suite()
    assert len(suite.select("train")) == len(suite.select("test")) == 20
    assert {f.id for f in suite.select("train")}.isdisjoint(f.id for f in suite.select("test"))
    lengthscales = [e["params"]["lengthscale_m"] for e in entries if e["family"] == "gp-prior"]
    assert lengthscales[0] == 1.5 and lengthscales[-1] == 5.0 and np.all(np.diff(lengthscales) > 0)
    assert all(2 <= e["params"]["bumps"] <= 6 for e in entries if e["family"] == "bumps")
    assert all(e["terrain"] for e in entries if e["family"] == "crater-floors")
    assert not any(e["terrain"] for e in entries if e["family"] != "crater-floors")


def test_recorded_statistics_are_the_fields_own(manifest):
    """The maximum, where it is, std and range, recomputed from each file on the metrics grid."""
    folder = suite_folder("v1")
    for entry in manifest["fields"]:
        xs, ys, values = load_field(folder / entry["file"]).grid(METRIC_RESOLUTION)
        i, j = np.unravel_index(np.argmax(values), values.shape)
        assert entry["maximum"] == pytest.approx(values.max(), abs=1e-12)
        assert entry["argmax"] == pytest.approx([xs[j], ys[i]], abs=1e-12)
        assert entry["std"] == pytest.approx(values.std(), abs=1e-12)
        assert entry["range"] == pytest.approx(values.max() - values.min(), abs=1e-12)


def test_bump_fields_have_one_clear_maximum(manifest):
    folder = suite_folder("v1")
    for entry in (e for e in manifest["fields"] if e["family"] == "bumps"):
        bumps = json.loads((folder / entry["file"]).read_text())["bumps"]
        tallest = max(bumps, key=lambda b: b["height"])
        assert np.linalg.norm(np.array(entry["argmax"]) - tallest["center"]) <= 1.0 + 0.3  # a grid step of slack
        others = sorted(b["height"] for b in bumps)[:-1]
        assert tallest["height"] == 1.0 and all(h <= 0.8 for h in others)


def test_crater_floor_fields_peak_in_a_crater_floor(manifest):
    """Where the terrain makes it costly: each crater field's maximum lies in the floor of a
    crater of its own layout, and the terrain file is that layout's ground."""
    from rover_env.terrain import CRATER_FLOOR, crater_heights, crater_layout

    folder = suite_folder("v1")
    for entry in (e for e in manifest["fields"] if e["family"] == "crater-floors"):
        seed = entry["params"]["crater_layout_seed"]
        np.testing.assert_array_equal(np.load(folder / entry["terrain"]), crater_heights(seed).astype(np.float32))
        gaps = [np.linalg.norm(np.array(entry["argmax"]) - c.centre) / c.radius for c in crater_layout(seed)]
        assert min(gaps) < CRATER_FLOOR + 0.05


def test_the_gp_prior_draws_have_the_kernel_they_claim():
    """The Kronecker draw's empirical covariance between grid nodes d apart is exp(-d^2 / 2 l^2)."""
    random = np.random.RandomState(0)
    draws = np.array([gp_prior_grid(3.0, random) for _ in range(1000)])
    xs = np.linspace(0.0, 20.0, 101)
    for lag in (0, 5, 10, 20):
        products = draws[:, 50, 30] * draws[:, 50, 30 + lag]
        expected = np.exp(-0.5 * (xs[lag] ** 2) / 9.0)
        assert products.mean() == pytest.approx(expected, abs=0.12)  # about 2.7 standard errors (seeded)
    assert draws[:, 50, 50].var() == pytest.approx(1.0, abs=0.12)


def test_the_generator_reproduces_the_shipped_suite(tmp_path, manifest):
    regenerated = json.loads(generate_suite(tmp_path).read_text())
    shipped = suite_folder("v1")
    for new, old in zip(regenerated["fields"], manifest["fields"]):
        assert new["id"] == old["id"] and new["split"] == old["split"] and new["params"] == old["params"]
        for key in ("file", "terrain"):
            if old[key] is None:
                continue
            if old[key].endswith(".json"):
                assert (tmp_path / new[key]).read_text() == (shipped / old[key]).read_text()
            else:  # eigen-decompositions may differ in the last bits across BLAS builds: float32 hides most
                np.testing.assert_allclose(np.load(tmp_path / new[key]), np.load(shipped / old[key]), atol=1e-5)


def _copy(tmp_path):
    folder = tmp_path / "suite_v1"
    shutil.copytree(suite_folder("v1"), folder)
    return folder


def test_a_changed_file_is_refused(tmp_path):
    folder = _copy(tmp_path)
    values = np.load(folder / "gp-prior-02.npy")
    values[3, 4] += 1e-3
    np.save(folder / "gp-prior-02.npy", values)
    with pytest.raises(SuiteError, match="gp-prior-02's field file gp-prior-02.npy has changed") as err:
        load_suite("v1", folder)
    assert "\n" not in str(err.value)


def test_a_changed_terrain_and_a_missing_file_are_refused(tmp_path):
    folder = _copy(tmp_path)
    heights = np.load(folder / "crater-floors-03-terrain.npy")
    np.save(folder / "crater-floors-03-terrain.npy", heights * 0.99)
    with pytest.raises(SuiteError, match="crater-floors-03's terrain file .* has changed"):
        load_suite("v1", folder)
    folder = _copy(tmp_path / "again")
    (folder / "bumps-05.json").unlink()
    with pytest.raises(SuiteError, match="bumps-05's field file .* is missing"):
        load_suite("v1", folder)


def test_the_manifest_is_pinned_and_a_suite_is_never_regenerated_in_place(tmp_path, monkeypatch):
    import evaluation.suite as suite_module

    assert file_sha256(suite_folder("v1") / MANIFEST) == suite_module.MANIFEST_SHA256["v1"]
    monkeypatch.setitem(suite_module.MANIFEST_SHA256, "v1", "0" * 64)
    with pytest.raises(SuiteError, match="manifest.json has changed"):
        load_suite("v1")
    monkeypatch.undo()
    folder = _copy(tmp_path)
    before = (folder / MANIFEST).read_bytes()
    with pytest.raises(SuiteError, match="already holds a suite"):
        generate_suite(folder)
    assert (folder / MANIFEST).read_bytes() == before


def test_an_unknown_suite_or_split_is_refused():
    with pytest.raises(SuiteError, match="unknown field suite 'v9'; allowed: v1"):
        load_suite("v9")
    with pytest.raises(SuiteError, match="unknown split 'dev'; allowed: train, test, all"):
        load_suite().select("dev")


def test_benchmark_refuses_a_changed_field_and_writes_nothing(tmp_path, monkeypatch, capsys):
    """``rover-ipp benchmark`` on a suite with a changed file: exit 2, one line, no output folder."""
    import evaluation.suite as suite_module
    from evaluation.cli import main

    folder = _copy(tmp_path)
    (folder / "bumps-04.json").write_text((folder / "bumps-04.json").read_text().replace('"height": 1.0',
                                                                                       '"height": 1.5', 1))
    monkeypatch.setattr(suite_module, "SUITES_DIR", tmp_path)
    out = tmp_path / "out"
    assert main(["benchmark", "--out", str(out), "--no-progress", "--parts", "paper"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bumps-04's field file bumps-04.json has changed" in err[0]
    assert not out.exists()


def test_crater_layouts_that_never_started_over_are_unchanged_and_every_seed_ends():
    """The energy study's layout (seed 0) is the one it was recorded with; a seed whose first
    craters left no room (3 looped forever) now starts over and ends."""
    from rover_env.terrain import CRATER_COUNT, crater_layout

    layout = crater_layout(0)
    np.testing.assert_allclose([c.centre for c in layout], [(14.280051699508046, 15.06543478524413),
                                                        (5.186783150667387, 4.406740677479252),
                                                        (13.922120145154084, 5.312399932925454),
                                                        (4.9001953079699945, 13.495637180939305)], atol=1e-12)
    for seed in range(30):
        craters = crater_layout(seed)
        assert len(craters) == CRATER_COUNT
        for a in range(CRATER_COUNT):
            for b in range(a):
                gap = np.linalg.norm(np.subtract(craters[a].centre, craters[b].centre))
                assert gap >= craters[a].radius + craters[b].radius + 2.0
