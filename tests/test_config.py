from pathlib import Path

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
    assert cfg.detector["features"] == []  # peak, p2p and rms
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


def test_a_baseline_shorter_than_one_feature_window_is_refused_on_load():
    table = _table(thresholds={"baseline_seconds": 0.1},
                   channels={"vs": {"source": "sim", "window": 0.2}})
    with pytest.raises(ConfigError) as info:
        from_dict(table, "rig.toml")
    assert info.value.key == "thresholds.baseline_seconds"
    assert "at least the feature window of channel 'vs', 0.2 s, got 0.1" in str(info.value)
    from_dict(_table(thresholds={"baseline_seconds": 0.2}))  # one window is enough


def test_a_state_dir_that_is_a_file_is_refused_on_load(tmp_path):
    (tmp_path / "state").write_text("not a folder")
    for state_dir in ("state", "state/below"):
        with pytest.raises(ConfigError, match=r"cannot be a folder: '.*state' is a file") as info:
            from_dict(_table(rig={"name": "r", "state_dir": state_dir}),
                      str(tmp_path / "rig.toml"))
        assert info.value.key == "rig.state_dir"


def test_a_state_dir_with_a_nul_character_is_refused_on_load(tmp_path):
    with pytest.raises(ConfigError, match="holds a NUL character") as info:
        from_dict(_table(rig={"name": "r", "state_dir": "st\0ate"}), str(tmp_path / "rig.toml"))
    assert info.value.key == "rig.state_dir" and "rig.toml" in str(info.value)


def test_every_path_is_relative_to_the_config_file(tmp_path, monkeypatch):
    rig = tmp_path / "rig"
    rig.mkdir()
    (rig / "rig.toml").write_text("""
[rig]
name = "r"
state_dir = "state"

[thresholds]
profile = "profiles/rig.json"
baseline_file = "baselines/vs.json"

[sources.file]
driver = "replay"
options = { path = "runs/run1.wav" }

[sources.model]
driver = "simulated"
options = { rig = "/etc/gearwatch/rig.toml" }

[channels.vs]
source = "file"

[outputs.rerun]
path = "recordings/run.rrd"

[outputs.bus]
kind = "can"
interface = "virtual"
log = "logs/can.asc"
""")
    monkeypatch.chdir(tmp_path)  # somewhere else than the file
    cfg = load_config("rig/rig.toml")
    base = Path("rig")
    assert cfg.state_dir == base / "state"
    assert cfg.thresholds["profile"] == str(base / "profiles/rig.json")
    assert cfg.thresholds["baseline_file"] == str(base / "baselines/vs.json")
    assert cfg.sources["file"]["options"]["path"] == str(base / "runs/run1.wav")
    assert cfg.sources["model"]["options"]["rig"] == "/etc/gearwatch/rig.toml"  # absolute
    assert cfg.outputs["rerun"]["path"] == str(base / "recordings/run.rrd")
    assert cfg.outputs["bus"]["log"] == str(base / "logs/can.asc")


def test_a_daemon_writes_where_its_config_says_from_any_folder(tmp_path, monkeypatch):
    import subprocess
    import sys

    import rerun as rr

    rig = tmp_path / "rig"
    (rig / "runs").mkdir(parents=True)
    (rig / "runs" / "run1.csv").write_text("# fs = 10000\nvs\n" + "0.001\n-0.001\n" * 15000)
    (rig / "rig.toml").write_text("""
[rig]
name = "r"

[sources.file]
driver = "replay"
options = { path = "runs/run1.csv" }

[channels.vs]
source = "file"

[outputs.rerun]
path = "recordings/run.rrd"
""")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    proc = subprocess.run([sys.executable, "-m", "monitor", "run", "--config",
                           str(rig / "rig.toml")], cwd=elsewhere, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert list(elsewhere.iterdir()) == []
    recording = rig / "recordings" / "run.rrd"
    assert rr.chunk.RrdReader(str(recording)).recordings()
    assert (rig / "gearwatch-state" / "alarms.jsonl").exists()
