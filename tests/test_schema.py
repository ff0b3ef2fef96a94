import pytest

from monitor.errors import ConfigError
from monitor.schema import Field, check, load_toml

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
