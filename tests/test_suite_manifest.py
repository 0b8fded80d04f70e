"""Issue 35, item 10: a malformed suite manifest is a SuiteError (one line naming the manifest
and the problem), never a KeyError or AttributeError, and a duplicated field id or a normaliser
(std, range) that is 0, NaN or infinite is refused, not used."""

import json
import math
import shutil

import pytest

from evaluation.suite import MANIFEST, SuiteError, load_suite, suite_folder


@pytest.fixture(scope="module")
def shipped():
    return json.loads((suite_folder("v1") / MANIFEST).read_text())


@pytest.fixture
def copy(tmp_path):
    """A copy of suite v1 (its files; the manifest is written by each test)."""
    folder = tmp_path / "suite_v1"
    shutil.copytree(suite_folder("v1"), folder)
    return folder


def refusal(folder, manifest) -> str:
    """The one-line SuiteError of ``load_suite("v1", folder)`` with ``manifest`` written there."""
    (folder / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(SuiteError) as err:
        load_suite("v1", folder)
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(f"field suite v1: {folder / MANIFEST}"), message  # names the file
    return message[len(f"field suite v1: {folder / MANIFEST}"):]


def without(entry: dict, key: str) -> dict:
    return {k: v for k, v in entry.items() if k != key}


def changed(shipped, index: int, **values) -> dict:
    fields = [dict(e) for e in shipped["fields"]]
    fields[index].update(values)
    return {**shipped, "fields": fields}


def test_a_manifest_that_is_not_a_table_is_refused(copy):
    assert refusal(copy, []) == " must hold a JSON object (the suite's table), not a list"  # was: AttributeError
    assert refusal(copy, "v1") == " must hold a JSON object (the suite's table), not a string"


def test_a_missing_or_malformed_fields_list_is_refused(copy, shipped):
    assert refusal(copy, without(shipped, "fields")) == " has no 'fields' (the list of the suite's fields)"  # KeyError
    for value, what in (([], "an empty list"), ({}, "a JSON object"), ("gp-prior-01", "a string")):
        assert refusal(copy, {**shipped, "fields": value}) == \
            f": 'fields' must be a non-empty list of field tables, got {what}"
    fields = [*shipped["fields"][:3], "bumps-02"]
    assert refusal(copy, {**shipped, "fields": fields}) == ": field 4 is not a table but a string"


@pytest.mark.parametrize("key", ["id", "family", "split", "file", "sha256", "maximum", "argmax", "std", "range",
                                 "params"])
def test_a_field_missing_a_key_is_refused(copy, shipped, key):
    fields = [dict(e) for e in shipped["fields"]]
    fields[2] = without(fields[2], key)
    name = "field 3" if key == "id" else "field gp-prior-03"
    assert refusal(copy, {**shipped, "fields": fields}) == f": {name} has no {key!r}"  # was: KeyError


def test_a_field_with_a_terrain_but_no_terrain_sha256_is_refused(copy, shipped):
    fields = [dict(e) for e in shipped["fields"]]
    fields[-1] = without(fields[-1], "terrain_sha256")
    assert refusal(copy, {**shipped, "fields": fields}) == ": field crater-floors-06 has no 'terrain_sha256'"


@pytest.mark.parametrize("key, value, line", [
    ("id", 3, "field 1's id must be a non-empty string, got 3"),
    ("id", "", "field 1's id must be a non-empty string, got ''"),
    ("split", "dev", "field gp-prior-01's split must be train or test, got 'dev'"),
    ("sha256", None, "field gp-prior-01's sha256 must be a non-empty string, got None"),
    ("params", [], "field gp-prior-01's params must be a table, got []"),
    ("maximum", "3.1", "field gp-prior-01's maximum must be a finite number, got '3.1'"),
    ("maximum", math.inf, "field gp-prior-01's maximum must be a finite number, got inf"),
    ("argmax", [1.0], "field gp-prior-01's argmax must be [x, y], two finite numbers, got [1.0]"),
    ("argmax", [1.0, math.nan], "field gp-prior-01's argmax must be [x, y], two finite numbers, got [1.0, nan]"),
])
def test_a_field_key_of_the_wrong_kind_is_refused(copy, shipped, key, value, line):
    assert refusal(copy, changed(shipped, 0, **{key: value})) == f": {line}"


def test_a_duplicated_field_id_is_refused(copy, shipped):
    """Was accepted: two fields of one id, and ``--fields`` picked both."""
    message = refusal(copy, changed(shipped, 5, id="gp-prior-01"))
    assert message == ": field id gp-prior-01 is listed twice (fields 1 and 6)"


@pytest.mark.parametrize("key", ["std", "range"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_a_normaliser_that_is_zero_or_not_finite_is_refused(copy, shipped, key, value):
    """std and range divide the benchmark's RMSE and regret: 0 or NaN was accepted, and every
    score on that field became inf or NaN."""
    message = refusal(copy, changed(shipped, 7, **{key: value}))
    assert message == (f": field gp-prior-08's {key} must be a finite number > 0 (the benchmark's scores are "
                       f"divided by it), got {value!r}")


def test_the_shipped_manifest_passes_every_check(shipped):
    suite = load_suite("v1")
    assert [f.id for f in suite.fields] == [e["id"] for e in shipped["fields"]]
