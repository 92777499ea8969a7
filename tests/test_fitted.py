"""The fitted presets' table as data (swarm_gym/fitted.py): read without running code, every field
checked with a one-line error naming it, written atomically in one canonical spelling."""

from __future__ import annotations

import copy
import dataclasses
import json
import os

import pytest

from swarm_gym.fitted import (
    FITTED_PATH,
    FittedPresetsError,
    dumps_fitted,
    fitted_presets,
    preset_key,
    read_fitted,
    to_json_value,
    write_fitted,
)
from swarm_gym.scenario import PRESET_OBSTACLES, PRESET_SIZES, preset


def test_the_committed_table_is_in_its_canonical_spelling():
    """Reading the package's file and writing it again gives the same bytes, so a refit's diff
    shows only the values that moved."""
    assert dumps_fitted(read_fitted()) == FITTED_PATH.read_text(encoding="utf-8")
    table = fitted_presets()
    assert set(table.presets) == {(n, k) for n in PRESET_SIZES for k in PRESET_OBSTACLES}
    assert table.fit.bands == {4: (0.6, 0.8), 8: (0.55, 0.85)}


def test_the_presets_take_their_fitted_fields_from_the_table():
    for (n, k), fitted in fitted_presets().presets.items():
        cfg = preset(preset_key(n, k))
        assert (cfg.capture_radius_scale, cfg.max_steps) == (fitted.capture_radius_scale, fitted.max_steps)
        assert cfg.name == preset_key(n, k) and cfg.n_obstacles == k
        assert type(cfg.capture_radius_scale) is float and type(cfg.max_steps) is int


def test_a_table_round_trips(tmp_path):
    """Write then read gives the same table; floats keep every digit, whole numbers stay floats."""
    table = fitted_presets()
    first = next(iter(table.presets))
    odd = dataclasses.replace(table.presets[first], capture_radius_scale=1,
                              strongest=dataclasses.replace(table.presets[first].strongest, win_rate=0.1 + 0.2))
    table = dataclasses.replace(table, presets={**table.presets, first: odd})
    path = write_fitted(table, tmp_path / "fitted.json")
    back = read_fitted(path)
    assert back == table
    assert back.presets[first].strongest.win_rate == 0.30000000000000004
    assert type(back.presets[first].capture_radius_scale) is float
    text = path.read_text()
    assert '"capture_radius_scale": 1.0,' in text and '"win_rate": 0.30000000000000004' in text
    assert write_fitted(back, tmp_path / "again.json").read_text() == text       # stable: same bytes again
    assert list(json.loads(text)) == sorted(json.loads(text))                   # keys sorted


def _broken(edit) -> dict:
    data = copy.deepcopy(to_json_value(fitted_presets()))
    edit(data)
    return data


def _set(path: str, value):
    def edit(data):
        *parents, last = path.split("/")
        for key in parents:
            data = data[key]
        data[last] = value
    return edit


def _drop(path: str):
    def edit(data):
        *parents, last = path.split("/")
        for key in parents:
            data = data[key]
        del data[last]
    return edit


def _rename(path: str, new: str):
    def edit(data):
        *parents, last = path.split("/")
        for key in parents:
            data = data[key]
        data[new] = data.pop(last)
    return edit


BROKEN = [
    (_set("presets/V10/max_steps", "300"), "presets.V10.max_steps must be an integer >= 1, got '300'"),
    (_set("presets/V10/max_steps", 300.0), "presets.V10.max_steps must be an integer >= 1, got 300.0"),
    (_set("presets/V35-O8/max_steps", 0), "presets.V35-O8.max_steps must be an integer >= 1, got 0"),
    (_set("presets/V20/capture_radius_scale", -0.5), "presets.V20.capture_radius_scale must be a number in (0.0, inf]"),
    (_set("presets/V20/capture_radius_scale", True), "presets.V20.capture_radius_scale must be a number"),
    (_set("presets/V20/capture_radius_scale", float("nan")), "presets.V20.capture_radius_scale must be a number"),
    (_set("presets/V20-O8/strongest/win_rate", 1.5), "presets.V20-O8.strongest.win_rate must be a number in [0.0, 1"),
    (_set("presets/V15/strongest/policy", 3), "presets.V15.strongest.policy must be a policy name, got 3"),
    (_drop("presets/V15/strongest/subset_win_rate"), "presets.V15.strongest.subset_win_rate is missing"),
    (_drop("presets/V25/max_steps"), "presets.V25.max_steps is missing"),
    (_set("presets/V10/max_step", 300), "presets.V10 has unknown field(s) 'max_step'"),
    (_set("presets/V10", [0.75, 300]), "presets.V10 must be a JSON object, got [0.75, 300]"),
    (_rename("presets/V20-O8", "V20-O4"), "presets.V20-O4 must be named as a preset"),
    (_rename("presets/V20", "v20"), "presets.v20 must be named as a preset"),
    (_set("fit/bands/4", [0.8, 0.6]), "fit.bands.4 must have low <= high, got [0.8, 0.6]"),
    (_set("fit/bands/8", [0.55]), "fit.bands.8 must be a [low, high] pair, got [0.55]"),
    (_set("fit/bands/x", [0.5, 0.6]), "fit.bands.x must be named by an obstacle count"),
    (_set("fit/seed", -1), "fit.seed must be an integer >= 0, got -1"),
    (_drop("fit/target"), "fit.target is missing"),
    (_set("format", 2), "format must be 1, got 2"),
    (_drop("presets"), "presets is missing"),
    (_set("comment", "hand-edited"), "the file has unknown field(s) 'comment'"),
]


@pytest.mark.parametrize("edit, message", BROKEN, ids=[m.split(" ")[0] + "-" + str(i) for i, (_, m) in
                                                       enumerate(BROKEN)])
def test_a_malformed_table_is_one_line_naming_the_field(tmp_path, edit, message):
    path = tmp_path / "fitted.json"
    path.write_text(json.dumps(_broken(edit)))
    with pytest.raises(FittedPresetsError) as exc:
        read_fitted(path)
    assert "\n" not in str(exc.value) and isinstance(exc.value, ValueError)
    assert str(exc.value).startswith(f"{path}: {message}"), str(exc.value)


@pytest.mark.parametrize("text, message", [
    ('{"format": 1,', "not valid JSON (Expecting property name"),
    ('{"format": 1, "format": 1}', "the key 'format' appears twice"),
    ("[]", "the file must be a JSON object, got []"),
])
def test_a_file_that_is_no_table_is_one_line(tmp_path, text, message):
    path = tmp_path / "fitted.json"
    path.write_text(text)
    with pytest.raises(FittedPresetsError) as exc:
        read_fitted(path)
    assert "\n" not in str(exc.value) and str(exc.value).startswith(f"{path}: {message}"), str(exc.value)


def test_a_bad_table_is_refused_before_anything_is_written(tmp_path):
    """The writer checks what it writes as the reader would: the old file stays, whole."""
    table = fitted_presets()
    path = write_fitted(table, tmp_path / "fitted.json")
    before = path.read_text()
    key = next(iter(table.presets))
    bad = dataclasses.replace(table, presets={**table.presets,
                                              key: dataclasses.replace(table.presets[key], max_steps=0)})
    with pytest.raises(FittedPresetsError, match=rf"presets\.{preset_key(*key)}\.max_steps must be an integer"):
        write_fitted(bad, path)
    assert path.read_text() == before and os.listdir(tmp_path) == ["fitted.json"]

