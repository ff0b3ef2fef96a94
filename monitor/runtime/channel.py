"""One channel's chain: health → pipeline → baseline or thresholds → detector.

`ChannelMonitor` is what both the daemon (one per channel, in its worker thread) and
`gearwatch replay` (synchronously) run on every `drivers.Block`, so live monitoring and
validation on recordings are the same computation.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivers import Block, ChannelSpec
from monitor.detection.baseline import BaselineLearner, load_baseline
from monitor.detection.detector import Detector
from monitor.detection.health import ChannelHealth, HealthSettings
from monitor.detection.profile import Profile
from monitor.detection.thresholds import Thresholds, build_thresholds, check_profile
from monitor.dsp.features import FeatureBatch
from monitor.dsp.pipeline import ChannelPipeline
from monitor.errors import ConfigError
from monitor.events import Alarm

log = logging.getLogger(__name__)


@dataclass
class ChannelResult:
    """What one block produced."""

    batch: FeatureBatch
    alarms: list[Alarm] = field(default_factory=list)
    health: str = "ok"
    armed: Thresholds | None = None  # set on the block that armed the detector


class ChannelMonitor:
    """Runs one channel's blocks through health, pipeline and detector.

    Parameters
    ----------
    spec : ChannelSpec
        The channel as its source describes it (fs, range, ADC resolution).
    settings : dict
        The channel's validated ``[channels.<name>]`` table (`monitor.runtime.config.CHANNEL`).
    detector : Detector
        Shared by the rig's channels; this monitor adds its channel.
    profile : Profile
    thresholds : dict
        The validated ``[thresholds]`` table.
    baseline_path : Path
        Where the learned baseline of this channel is stored (and read on restart).
    seq : int
        Sequence number of the channel's next alarm (the journal's last + 1).
    health : HealthSettings, optional
    profile_file : str, optional
        Named in errors about the profile.
    """

    def __init__(self, spec: ChannelSpec, settings: dict, detector: Detector, profile: Profile,
                 thresholds: dict, baseline_path: Path, seq: int = 0,
                 health: HealthSettings | None = None, profile_file: str | None = None):
        self.spec, self.settings, self.detector = spec, settings, detector
        self.name = spec.name
        self.pipeline = ChannelPipeline(spec.fs, levels=settings["levels"],
                                        wavelet=settings["wavelet"],
                                        mode=settings["band_signal"], window=settings["window"],
                                        hop=settings["hop"])
        self.health = ChannelHealth(spec.fs, spec.input_range, spec.lsb,
                                    health or HealthSettings())
        self.profile, self.profile_file = profile, profile_file
        self.baseline_path = Path(baseline_path)
        self.learner: BaselineLearner | None = None
        self._restart = True  # the next block the pipeline sees starts a segment
        detector.add_channel(self.name, self.pipeline.bands, settings["window"], seq=seq,
                             trailing=self.pipeline.trailing)
        self._arm_at_start(thresholds)

    # -- thresholds ---------------------------------------------------------------------------

    def _build(self, baseline=None, baseline_file=None) -> Thresholds:
        s = self.settings
        return build_thresholds(self.profile, self.name, fs=self.spec.fs, levels=s["levels"],
                                mode=s["band_signal"], window=s["window"], wavelet=s["wavelet"],
                                baseline=baseline, profile_file=self.profile_file,
                                baseline_file=baseline_file,
                                profile_channel=s["profile_channel"] or None)

    def _arm_at_start(self, thresholds: dict) -> None:
        s = self.settings
        if thresholds["mode"] == "model":
            self.detector.set_thresholds(self.name, self._build())
            return
        stored = Path(thresholds["baseline_file"]) if thresholds["baseline_file"] else None
        path = stored or self.baseline_path
        if path.exists():
            self.detector.set_thresholds(self.name, self._build(load_baseline(path), str(path)))
            log.info("%s: baseline loaded from %s", self.name, path)
        elif stored is not None:
            raise ConfigError("baseline file not found", str(stored), "thresholds.baseline_file")
        else:
            self.learner = BaselineLearner(self.name, self.spec.fs, s["levels"],
                                           s["band_signal"], s["window"],
                                           thresholds["baseline_seconds"])
            # the profile must fit the channel now, not only when learning ends
            check_profile(self.profile, s["profile_channel"] or self.name, fs=self.spec.fs,
                          levels=s["levels"], mode=s["band_signal"], window=s["window"],
                          wavelet=s["wavelet"], absolute=False, file=self.profile_file)

    @property
    def learning(self) -> bool:
        return self.learner is not None

    # -- blocks -------------------------------------------------------------------------------

    def process(self, block: Block) -> ChannelResult:
        """Judge, transform and evaluate one block of this channel."""
        health = self.health.update(block.samples, block.t0, block.new_segment)
        if block.n_nonfinite:
            # Nothing is invented for the lost samples: the pipeline skips the block and
            # starts a new segment at the next clean one.
            self._restart = True
            batch = self.pipeline.push(np.empty(0), block.t0, new_segment=True)
        else:
            batch = self.pipeline.push(block.samples, block.t0,
                                       new_segment=block.new_segment or self._restart)
            self._restart = False
        result = ChannelResult(batch, health=health)
        if self.learner is not None and health == "ok" and len(batch.t):
            if self.learner.push(batch):
                baseline = self.learner.result()
                baseline.save(self.baseline_path)
                self.learner = None
                result.armed = self._build(baseline, str(self.baseline_path))
                self.detector.set_thresholds(self.name, result.armed)
                log.info("%s: baseline learned over %.1f s, saved to %s", self.name,
                         baseline.seconds, self.baseline_path)
        result.alarms = self.detector.update(self.name, batch, health, t=block.t0)
        return result
