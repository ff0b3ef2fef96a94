import pytest

from monitor.errors import ConfigError
from monitor.runtime.config import from_dict, load_config

MINIMAL = """
[rig]
name = "bench-rig"

[sources.sim]
driver = "simulated"

[channels.vs]
source = "sim"
"""


def test_minimal_config_gets_defaults(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(MINIMAL)
    cfg = load_config(path)
    assert cfg.rig["name"] == "bench-rig"
    assert cfg.thresholds["mode"] == "learned" and cfg.thresholds["profile"] == "builtin"
    assert cfg.detector["features"] == ["peak", "p2p"]
    assert cfg.channels["vs"]["levels"] == 6 and cfg.channels["vs"]["window"] == 0.2
    assert cfg.sources["sim"]["options"] == {}
    assert cfg.state_dir == tmp_path / "gearwatch-state"


def _table(**changes):
    t = {"rig": {"name": "r"}, "sources": {"sim": {"driver": "simulated"}},
         "channels": {"vs": {"source": "sim"}}}
    for key, value in changes.items():
        section, _, name = key.partition("__")
        t.setdefault(section, {})
        if name:
            t[section] = {**t[section], name: value}
        else:
            t[section] = value
    return t


@pytest.mark.parametrize("table, key", [
    (_table(rig={"name": "r", "colour": "red"}), "rig.colour"),
    (_table(channels={"vs": {"source": "nowhere"}}), "channels.vs.source"),
    (_table(channels={"vs": {"source": "sim", "levels": "six"}}), "channels.vs.levels"),
    (_table(channels={"vs": {"source": "sim", "window": 0.25, "hop": 0.1}}), "channels.vs.window"),
    (_table(detector={"features": ["kurtosis"]}), "detector.features"),
    (_table(thresholds={"mode": "guess"}), "thresholds.mode"),
    (_table(sources={}), "sources"),
    (_table(outputs={"zenoh": 3}), "outputs.zenoh"),
])
def test_errors_name_the_key(table, key):
    with pytest.raises(ConfigError) as info:
        from_dict(table, "rig.toml")
    assert info.value.key == key
    assert str(info.value).startswith("rig.toml: key '")


@pytest.mark.parametrize("channel, key, words", [
    ({"wavelet": "db99"}, "channels.vs.wavelet", "unknown wavelet"),
    ({"wavelet": "bior2.2"}, "channels.vs.wavelet", "not orthogonal"),
    ({"window": 1e-9, "hop": 1e-9}, "channels.vs.window", "in [1e-06, 3600]"),
    ({"window": float("inf")}, "channels.vs.window", "finite"),
    ({"window": 0.2, "hop": 0.4}, "channels.vs.window", "whole multiple"),
])
def test_channel_settings_are_checked_on_load(channel, key, words):
    with pytest.raises(ConfigError) as info:
        from_dict(_table(channels={"vs": {"source": "sim", **channel}}), "rig.toml")
    assert info.value.key == key and words in str(info.value)


def test_a_state_dir_that_is_a_file_is_refused_on_load(tmp_path):
    (tmp_path / "state").write_text("not a folder")
    for state_dir in ("state", "state/below"):
        with pytest.raises(ConfigError, match=r"cannot be a folder: '.*state' is a file") as info:
            from_dict(_table(rig={"name": "r", "state_dir": state_dir}),
                      str(tmp_path / "rig.toml"))
        assert info.value.key == "rig.state_dir"
