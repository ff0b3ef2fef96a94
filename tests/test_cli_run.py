"""``gearwatch run`` on the simulated-rig example: where its state goes, and why it ended."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "simulated-rig.toml"


def test_the_example_keeps_its_state_in_the_users_data_folder_and_says_why_it_ended(tmp_path):
    # the example as shipped, only faster: 3 s of simulated rig, not paced, its own ports
    text = EXAMPLE.read_text(encoding="utf-8")
    text = re.sub(r"(?m)^duration = 60\.0", "duration = 3.0", text)
    text = re.sub(r"(?m)^realtime = true", "realtime = false", text)
    text = text.replace("tcp/127.0.0.1:7447", "tcp/127.0.0.1:17447")
    text = text.replace('channel = "gearwatch"', 'channel = "gearwatch-run-test"')
    config = tmp_path / "checkout" / "simulated-rig.toml"
    config.parent.mkdir()
    config.write_text(text, encoding="utf-8")
    from monitor import kernels

    home = tmp_path / "home"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(kernels.cache_dir()),  # compiled already
           "HOME": str(home), "USERPROFILE": str(home),
           "XDG_DATA_HOME": str(home / "data"), "LOCALAPPDATA": str(home / "AppData")}
    proc = subprocess.run([sys.executable, "-m", "monitor", "run", "--config", str(config)],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert list(config.parent.iterdir()) == [config], "nothing is written beside the example"
    journals = list(home.rglob("alarms.jsonl"))
    assert len(journals) == 1 and journals[0].parent.name == "sim-rig"
    assert list(home.rglob("sim-rig.rrd"))
    last = proc.stderr.strip().splitlines()[-1]
    assert last == (f"gearwatch: the run ended: every source ended (rig after its configured "
                    f"duration of 3 s); journal and baselines in {journals[0].parent}")
