"""numba's compiled kernels go to the user's cache folder, and a cold cache is announced."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ANNOUNCED = "compiling the signal kernels (first run only, about a minute)…"


def _env(tmp_path: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    home = tmp_path / "home"
    # where platformdirs looks on Linux, Windows and macOS
    return {**env, "HOME": str(home), "USERPROFILE": str(home),
            "XDG_CACHE_HOME": str(home / ".cache"), "LOCALAPPDATA": str(home / "AppData")}


def _compiled_beside_sources() -> set[Path]:
    return {p for package in ("monitor", "drivers", "offline_model")
            for p in (ROOT / package).rglob("*.nbi")}


def test_the_cache_is_the_users_and_a_cold_one_is_announced_once(tmp_path):
    env = _env(tmp_path)
    folder = Path(subprocess.run(
        [sys.executable, "-c", "import os, monitor; print(os.environ['NUMBA_CACHE_DIR'])"],
        capture_output=True, text=True, env=env, timeout=60, check=True).stdout.strip())
    assert folder.is_relative_to(tmp_path / "home") and folder.name == "numba"
    before = _compiled_beside_sources()
    replay = [sys.executable, "-m", "monitor", "replay", str(ROOT / "replay_data/healthy.npz")]
    first = subprocess.run(replay, capture_output=True, text=True, env=env, timeout=600)
    assert first.returncode == 0, first.stderr
    assert first.stderr.count(ANNOUNCED) == 1
    assert any(folder.rglob("*.nbi")), "the kernels are in the user's cache folder"
    assert _compiled_beside_sources() == before, "nothing is written beside the sources"
    second = subprocess.run(replay, capture_output=True, text=True, env=env, timeout=600)
    assert second.returncode == 0, second.stderr
    assert ANNOUNCED not in second.stderr


def test_a_cache_folder_the_user_names_is_kept(tmp_path):
    env = {**_env(tmp_path), "NUMBA_CACHE_DIR": str(tmp_path / "mine")}
    out = subprocess.run(
        [sys.executable, "-c", "import os, monitor; print(os.environ['NUMBA_CACHE_DIR'])"],
        capture_output=True, text=True, env=env, timeout=60, check=True).stdout.strip()
    assert out == str(tmp_path / "mine")


def test_a_cache_marked_for_another_numba_is_cold(tmp_path, monkeypatch):
    from monitor import kernels

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    assert not kernels.is_warm("signal")
    with kernels.announce_compile("signal") as cold:
        assert cold
    assert kernels.is_warm("signal")
    marker = tmp_path / "cache" / "gearwatch-signal.warm"
    marker.write_text(marker.read_text().replace("numba ", "numba 0.0.0-", 1))
    assert not kernels.is_warm("signal")
