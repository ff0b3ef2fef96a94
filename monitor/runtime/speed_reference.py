"""The reference spectrum a `monitor.dsp.speed.SpectrumSpeed` measures the speed against,
kept in the state folder (``speed-reference.json``) beside the baselines learned in the speed
bins it defines: a monitor started again at another speed would otherwise take that speed
for the nominal, and judge it against the nominal's baselines."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from monitor import atomic
from monitor.dsp.speed import SpectrumSpeed
from monitor.errors import GearwatchError

log = logging.getLogger(__name__)

NAME = "speed-reference.json"


class SpeedReference:
    """The reference of ``tracker`` (on channel ``channel``) in ``path``: read at start where
    one was kept, written once the tracker has taken one.

    Raises
    ------
    GearwatchError
        The file is unreadable, or was taken on another channel, rate or nominal speed (its
        bins are not this configuration's).
    """

    def __init__(self, path: Path, tracker: SpectrumSpeed, channel: str):
        self.path, self.tracker, self.channel = path, tracker, channel
        self.saved = False
        self._warned = False
        if path.exists():
            self._read()

    def _describe(self) -> dict:
        t = self.tracker
        return {"channel": self.channel, "fs": t.fs, "nominal_rpm": t.nominal_rpm,
                "cells": int(t.cells)}

    def _read(self) -> None:
        where = f"{self.path}"
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
            kept = {k: data[k] for k in ("channel", "fs", "nominal_rpm", "cells")}
            lines = np.asarray(data["lines"], dtype=np.float64)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise GearwatchError(f"{where}: not a speed reference ({exc}); remove it, and "
                                 "the baselines learned against it, to take a new one") from None
        if kept != self._describe():
            raise GearwatchError(
                f"{where}: the speed reference was taken on channel {kept['channel']!r} at "
                f"{kept['fs']:g} Hz for {kept['nominal_rpm']:g} rpm, not on "
                f"{self.channel!r} at {self.tracker.fs:g} Hz for "
                f"{self.tracker.nominal_rpm:g} rpm: remove it, and the baselines learned "
                "against it, to take a new one")
        try:
            self.tracker.set_reference(lines)
        except ValueError as exc:
            raise GearwatchError(f"{where}: {exc}") from None
        self.saved = True

    def keep(self) -> None:
        """Write the tracker's reference once it has one; a disk that refuses is tried again
        at the next call (one warning)."""
        if self.saved or self.tracker.reference is None:
            return
        data = {**self._describe(), "lines": self.tracker.reference.tolist()}
        try:
            atomic.write_text(self.path, json.dumps(data))
        except OSError as exc:
            if not self._warned:
                log.warning("%s: speed reference not saved (%s): tried again", self.path,
                            exc.strerror or exc)
            self._warned = True
            return
        self.saved = True
