"""Atomic file replacement: whole files, readable by their owner only."""

from __future__ import annotations

import os

from monitor import atomic


def test_write_text_replaces_the_file_whole_and_owner_only(tmp_path):
    path = tmp_path / "baseline-vs.json"
    path.write_text("old")
    os.chmod(path, 0o644)
    atomic.write_text(path, '{"new": true}')
    assert path.read_text() == '{"new": true}'
    assert os.stat(path).st_mode & 0o777 == 0o600
    assert [p.name for p in tmp_path.iterdir()] == ["baseline-vs.json"]  # no temporary left
