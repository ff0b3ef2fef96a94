import pytest

from monitor.errors import ConfigError
from monitor.schema import Field, check, load_json, load_toml, parse_json

SPEC = {
    "fs": Field(float, minimum=0, exclusive=True, doc="sampling rate, Hz"),
    "levels": Field(int, minimum=1, maximum=20, default=6),
    "mode": Field(str, choices=("reconstructed", "coefficients"), default="reconstructed"),
    "sensor": Field(dict, default=None, spec={"sensitivity": Field(float)}),
}


def test_defaults_filled_and_ints_become_floats():
    assert check({"fs": 10000}, SPEC) == {"fs": 10000.0, "levels": 6, "mode": "reconstructed",
                                          "sensor": None}


@pytest.mark.parametrize("table, key, words", [
    ({"fs": 1, "lvls": 3}, "ch.lvls", "unknown key"),
    ({}, "ch.fs", "missing"),
    ({"fs": "fast"}, "ch.fs", "a number"),
    ({"fs": 0}, "ch.fs", "> 0"),
    ({"fs": 1, "levels": True}, "ch.levels", "whole number"),
    ({"fs": 1, "mode": "raw"}, "ch.mode", "one of"),
    ({"fs": 1, "sensor": {"sensitivity": "x"}}, "ch.sensor.sensitivity", "a number"),
])
def test_errors_name_file_key_and_expectation(table, key, words):
    with pytest.raises(ConfigError) as info:
        check(table, SPEC, file="rig.toml", prefix="ch")
    assert info.value.key == key and info.value.file == "rig.toml"
    assert words in str(info.value) and "rig.toml" in str(info.value)


def test_toml_syntax_error_names_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("fs = = 3\n")
    with pytest.raises(ConfigError, match="bad.toml.*not valid TOML"):
        load_toml(bad)
    with pytest.raises(ConfigError, match="file not found"):
        load_toml(tmp_path / "missing.toml")


@pytest.mark.parametrize("value, words", [
    (float("inf"), "expected a finite number"),
    (float("nan"), "expected a finite number"),
    (1e300, r"magnitude at most 1e\+15"),
    (10**400, "an integer beyond"),
])
def test_non_finite_and_absurd_numbers_are_refused_like_nan(value, words):
    with pytest.raises(ConfigError, match=words) as info:
        check({"fs": value}, SPEC, file="rig.toml")
    assert info.value.key == "fs"


def test_a_field_may_allow_infinity_or_a_larger_limit():
    spec = {"limit": Field(float, finite=False), "big": Field(float, maximum=1e300)}
    assert check({"limit": float("inf"), "big": 1e300}, spec) == {"limit": float("inf"),
                                                                  "big": 1e300}


@pytest.mark.parametrize("data, words", [
    (b'name = "\xff"\n', "not UTF-8 text: byte 0xff at byte offset 8"),
    (b"x = " + b"[" * 5000 + b"]" * 5000, "nested too deeply"),
])
def test_unreadable_toml_is_one_error_naming_the_file(tmp_path, data, words):
    path = tmp_path / "rig.toml"
    path.write_bytes(data)
    with pytest.raises(ConfigError, match=words) as info:
        load_toml(path)
    assert info.value.file == str(path)


def test_a_folder_in_place_of_a_file_is_an_error(tmp_path):
    with pytest.raises(ConfigError, match="is a folder, not a file"):
        load_toml(tmp_path)
    with pytest.raises(ConfigError, match="is a folder, not a file"):
        load_json(tmp_path)


@pytest.mark.parametrize("text, words", [
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    ("1" * 5000, "Exceeds the limit"),
    ('{"a": 1', "line 1 column 8"),
])
def test_bad_json_is_one_error_naming_the_file(text, words):
    with pytest.raises(ConfigError, match=words) as info:
        parse_json(text, "profile.json")
    assert info.value.file == "profile.json"
