"""The command log: every command an operator gave the rig, carried out or refused.

A JSON-lines file beside the alarm journal (``commands.jsonl`` in the state folder), one
outcome a line, each written whole and synced before the outcome is published::

    {"rig": "paper", "command": "ack", "by": "alice", "request": {"channel": "vs", ...},
     "outcome": "done", "detail": "released 2 latched levels", "wall_time": 1766500000.0}

``outcome`` is ``"done"`` or ``"refused"``; ``detail`` says what was done or why not. The log
holds the last `CommandLog.keep` outcomes in memory (what the ``commands`` queryable pages);
once the file has twice that many lines it is rewritten with them (beside it, synced, renamed
over it), so it stays bounded however long the rig runs. A file that cannot be written (a full
disk) leaves the outcome in memory and logs one line: commands go on. A line a crash cut
short is dropped when the log is opened.
"""

from __future__ import annotations

import json
import logging
import os
import threading
from collections import deque
from pathlib import Path

from monitor import atomic, portable

log = logging.getLogger(__name__)

OUTCOMES = ("done", "refused")
# binary on Windows too, where os.open's default text mode would turn the newlines
_APPEND = os.O_WRONLY | os.O_APPEND | os.O_CREAT


class CommandLog:
    """The outcomes of the rig's commands, newest last.

    Parameters
    ----------
    path : Path or None
        The file; None keeps them in memory only.
    keep : int
        Outcomes held in memory and kept on rewrite.
    """

    def __init__(self, path: Path | None, keep: int = 1000):
        self.path, self.keep = (Path(path) if path is not None else None), keep
        self._lock = threading.Lock()
        self._recent: deque[dict] = deque(maxlen=keep)
        self._lines = 0
        self._failing = False
        if self.path is not None and self.path.exists():
            torn = False
            for line in self.path.read_text(encoding="utf-8", errors="replace").splitlines():
                try:
                    self._recent.append(json.loads(line))
                except ValueError:  # a line a crash cut short: the ones before it stand
                    torn = True
                    continue
                self._lines += 1
            if torn:  # cut out, so that the next line starts a line of its own
                atomic.write_text(self.path,
                                  "".join(json.dumps(o) + "\n" for o in self._recent))
                self._lines = len(self._recent)

    def append(self, outcome: dict) -> None:
        """Record ``outcome`` (on disk first, where there is a file)."""
        with self._lock:
            self._recent.append(outcome)
            if self.path is None:
                return
            try:
                if self._lines >= 2 * self.keep:
                    atomic.write_text(self.path,
                                      "".join(json.dumps(o) + "\n" for o in self._recent))
                    self._lines = len(self._recent)
                else:
                    fd = os.open(self.path, _APPEND | portable.BINARY, 0o600)
                    try:
                        os.write(fd, (json.dumps(outcome) + "\n").encode())
                        os.fsync(fd)
                    finally:
                        os.close(fd)
                    self._lines += 1
            except OSError as exc:
                if not self._failing:
                    log.warning("command log %s cannot be written (%s): outcomes kept in "
                                "memory", self.path, exc.strerror)
                self._failing = True
                return
            if self._failing:
                log.info("command log %s written again", self.path)
                self._failing = False

    def history(self, limit: int | None = None) -> list[dict]:
        """The last ``limit`` outcomes (all held when None), oldest first."""
        with self._lock:
            items = list(self._recent)
        return items if limit is None else items[max(0, len(items) - limit):]
