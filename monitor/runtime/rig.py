"""`RigMonitor`: every channel of a rig, the shared detector, the alarm journal and outputs.

It is the synchronous core: `RigMonitor.handle` runs one `drivers.Block` through its channel's
`monitor.runtime.channel.ChannelMonitor` and sends what came out. The daemon calls it from one
worker thread per channel; `gearwatch replay` calls it in a plain loop, so that replaying a
recording is the same computation as monitoring the rig. Everything shared is touched under
`lock`.

The rig's operating point (`monitor.detection.operating`) is shared by its channels: a
vibration channel's worker feeds it with the speed tracked in its mesh line, or a tachometer's
and a load channel's blocks feed it directly (`RigMonitor.handle_operating`); every new point
goes to the outputs.

State that survives a restart, in ``state_dir``: the alarm journal (``alarms.jsonl``), the
learned baselines per operating bin (``baseline-<channel>.json``) and the detector's levels,
delays and CUSUM evidence (``detector.json``). The journal is written before anything else
(an alarm is journaled before it is sent, and before the detector's state is saved), so it is
the truth: latched levels and each channel's alarm sequence are restored from it, and
``detector.json`` is a cache a crash may leave a step behind.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivers import Block, ChannelSpec
from monitor import atomic
from monitor.detection.detector import Detector, DetectorSettings
from monitor.detection.health import HealthSettings
from monitor.detection.operating import OperatingState, operating_state
from monitor.detection.profile import Profile, builtin_profile, load_profile
from monitor.detection.thresholds import LimitSettings
from monitor.dsp.features import FeatureBatch
from monitor.dsp.speed import MeshSpeed, TachoSpeed
from monitor.errors import ConfigError
from monitor.events import Alarm, ChannelState, OperatingPoint
from monitor.outputs import Journal, Outputs

from .channel import ChannelMonitor, ChannelResult
from .config import Config

log = logging.getLogger(__name__)


def load_rig_profile(config: Config) -> tuple[Profile | None, str | None]:
    """The thresholds profile a configuration names, and its file (None for the built-in);
    no profile for ``"baseline"`` (model-free)."""
    name = config.thresholds["profile"]
    if name == "baseline":
        return None, None
    if name == "builtin":
        return builtin_profile(), None
    path = Path(name)
    if config.file and not path.is_absolute():
        path = Path(config.file).parent / path
    return load_profile(path), str(path)


@dataclass
class ChannelStats:
    """Counters of one channel, reported in the status."""

    blocks: int = 0
    samples: int = 0
    dropped_samples: int = 0
    t: float = 0.0  # stream time just after the last sample, s
    last_block: float = field(default_factory=time.monotonic)  # monotonic s
    stalled: bool = False
    ended: bool = False  # its source is exhausted


class RigMonitor:
    """The monitor of one rig, without threads.

    Parameters
    ----------
    config : Config
        Rig, thresholds, detector, channels and outputs (sources are the daemon's).
    outputs : Outputs, optional
        Replaces the configured outputs; built from ``config.outputs`` if None.
    """

    def __init__(self, config: Config, outputs: Outputs | None = None):
        self.config = config
        self.rig = config.rig["name"]
        self.state_dir = config.state_dir
        self.state_dir.mkdir(parents=True, exist_ok=True)
        self.profile, self.profile_file = load_rig_profile(config)
        self.health = HealthSettings.from_table(config.health, config.file, "health")
        d = config.detector
        self.detector = Detector(self.rig, DetectorSettings(
            on_delay=d["on_delay"], off_delay=d["off_delay"], latch=d["latch"]))
        self.limits = LimitSettings(
            features=tuple(d["features"]), false_alarms_per_hour=d["false_alarms_per_hour"],
            min_shift=d["min_shift"], cusum=d["cusum"], hysteresis=d["hysteresis"],
            hysteresis_spreads=d["hysteresis_spreads"],
            danger_ratio=config.thresholds["danger_ratio"])
        self.speed_channel, self.operating = self._operating_state()
        self.journal = Journal(self.state_dir / "alarms.jsonl")
        self.outputs = outputs or Outputs.from_config(
            config.outputs, rig=self.rig, channels=list(config.channels), journal=self.journal,
            status=self.status, on_ack=self.acknowledge, on_learn=self.learn,
            file=config.file)
        self.lock = threading.RLock()
        self.monitors: dict[str, ChannelMonitor] = {}
        self.stats = {name: ChannelStats() for name in config.channels}
        self.source_errors: dict[str, str] = {}
        self.started = time.time()
        self._saved_state = self._load_detector_state()

    # -- operating state ----------------------------------------------------------------------

    def _operating_state(self) -> tuple[str, OperatingState]:
        """The speed channel's name ("" for none) and the rig's operating state."""
        op, channels = self.config.operating, self.config.channels
        operation = self.profile.operation if self.profile is not None else None
        name = op["speed_channel"]
        if not name and op["speed"] in ("auto", "mesh"):
            kinds = {c: self._profile_kind(c) for c in channels}
            name = next((c for c, k in kinds.items() if k == "vs"), next(iter(channels)))
        kind = ("vs" if name in channels else "tacho") if name else None
        state = operating_state(
            op, teeth=operation.z1 if operation else None,
            nominal_rpm=operation.speed_rpm if operation else None,
            nominal_load=operation.load_torque if operation else None, speed_kind=kind,
            hop=self._hop, file=self.config.file)
        return (name if state.speed_source != "none" else ""), state

    def _profile_kind(self, channel: str) -> str | None:
        if self.profile is None:
            return None
        name = self.config.channels[channel]["profile_channel"] or channel
        ch = self.profile.channels.get(name)
        return ch.kind if ch is not None else None

    @property
    def operating_channels(self) -> tuple[str, ...]:
        """Source channels that feed the operating state only (a tachometer, a load)."""
        return tuple(c for c in (self.speed_channel, self.config.operating["load_channel"])
                     if c and c not in self.config.channels)

    def handle_operating(self, block: Block, spec: ChannelSpec) -> list[OperatingPoint]:
        """Feed a tachometer's or a load channel's block to the operating state."""
        with self.lock:
            op = self.operating
            if block.channel == self.speed_channel:
                if op.tracker is None:
                    ppr = (self.config.operating["pulses_per_rev"]
                           or getattr(spec, "pulses_per_rev", None) or 1)
                    op.tracker = TachoSpeed(spec.fs, ppr, hop=self._hop)
                points = op.feed(block.samples, block.t0)
            else:
                points = op.feed_load(block.samples, block.t0, block.fs)
            if points:
                self.outputs.publish_operating(points[-1])
            return points

    @property
    def _hop(self) -> float:
        return min(ch["hop"] for ch in self.config.channels.values())

    # -- persistent state ---------------------------------------------------------------------

    @property
    def detector_state_path(self) -> Path:
        return self.state_dir / "detector.json"

    def _load_detector_state(self) -> dict | None:
        path = self.detector_state_path
        if not path.exists():
            return None
        try:
            return json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(f"cannot read detector state: {exc}", str(path)) from None

    def save_state(self) -> None:
        with self.lock:
            atomic.write_text(self.detector_state_path, json.dumps(self.detector.state_dict()))

    # -- channels -----------------------------------------------------------------------------

    def channel(self, spec: ChannelSpec) -> ChannelMonitor:
        """The monitor of ``spec``'s channel, created (and its state restored) on first use."""
        mon = self.monitors.get(spec.name)  # every block asks: spared the lock once made
        if mon is not None:
            return mon
        with self.lock:
            mon = self.monitors.get(spec.name)
            if mon is not None:
                return mon
            if spec.name not in self.config.channels:
                raise ConfigError(f"no [channels.{spec.name}] table for the source's channel "
                                  f"{spec.name!r}", self.config.file, "channels")
            table = self.config.channels[spec.name]
            speed = spec.name == self.speed_channel
            if speed and self.operating.speed_source == "mesh":
                op = self.operating
                op.tracker = MeshSpeed(spec.fs, op.teeth, op.bins.nominal_rpm, op.search,
                                       hop=table["hop"])
            mon = ChannelMonitor(spec, table, self.detector, self.profile,
                                 self.config.thresholds, self.limits, self.operating,
                                 self.state_dir / f"baseline-{spec.name}.json",
                                 seq=self.journal.last_seq(spec.name) + 1, health=self.health,
                                 profile_file=self.profile_file,
                                 learn=self.config.operating["learn"], speed=speed)
            if self._saved_state is not None:
                self.detector.load_state(self._saved_state, str(self.detector_state_path))
            self.detector.restore_latches(spec.name, self.journal.latched())
            self.monitors[spec.name] = mon
            log.info("%s: %s channel at %g Hz, %s", spec.name, spec.kind, spec.fs,
                     "learning its baseline" if mon.learning else
                     "absolute levels of the model" if mon.model else
                     f"baselines of {len(mon.baselines)} operating bins")
            return mon

    def handle(self, block: Block, spec: ChannelSpec) -> ChannelResult:
        """Run one block through its channel and send what it produced."""
        mon = self.channel(spec)
        result = mon.process(block)
        with self.lock:
            st = self.stats[block.channel]
            st.blocks += 1
            st.samples += block.samples.size
            st.t = block.t_end
            st.last_block = time.monotonic()
            st.stalled = False
            self.deliver(result.alarms)
            if result.points:
                self.outputs.publish_operating(result.points[-1])
            if result.armed is not None:
                self.outputs.set_thresholds(block.channel, result.armed.alert,
                                            result.armed.danger)
            self.outputs.log_signal(block.channel, block.t0, block.fs, block.samples)
            self.outputs.log_bands(block.channel, mon.pipeline.band_signals)
            if len(result.batch.t):
                self.outputs.publish_features(block.channel, result.batch)
        return result

    def deliver(self, alarms: list[Alarm]) -> None:
        """Journal and send alarms; persist the detector state they changed."""
        with self.lock:
            for alarm in alarms:
                log.info("alarm %s: %s %s %s %s -> %s %s", alarm.id, alarm.channel,
                            alarm.band or "", alarm.feature or "", alarm.previous, alarm.level,
                            alarm.reason)
                self.outputs.publish_alarm(alarm)
            if alarms:
                self.save_state()

    def fault(self, channel: str, health: str, t: float | None = None) -> None:
        """Raise a sensor fault on a channel whose source failed or stalled."""
        with self.lock:
            mon = self.monitors.get(channel)
            if mon is None:
                return
            bands = mon.pipeline.bands
            empty = FeatureBatch(np.empty(0), *(np.empty((0, len(bands))),) * 3, bands)
            self.deliver(self.detector.update(channel, empty, health, t=t))

    def acknowledge(self, request: dict) -> list[Alarm]:
        """Release latched levels (Zenoh's ack key); returns the alarms that released them.

        ``request`` narrows by ``channel``, ``band`` and ``feature``, or names one alarm by
        ``id`` (its channel, band and feature are released).
        """
        with self.lock:
            target = {k: request.get(k) for k in ("channel", "band", "feature")}
            if request.get("id") is not None:
                a = self.journal.find(request["id"])
                if a is None:
                    log.warning("acknowledge: no alarm %s", request["id"])
                    return []
                target = {"channel": a.channel, "band": a.band, "feature": a.feature}
            self.journal.acknowledge(id=request.get("id"), by=request.get("by", ""), **target)
            alarms = self.detector.acknowledge(**target)
            self.deliver(alarms)
            return alarms

    def learn(self, request: dict) -> list[str]:
        """Learn or forget operating bins on command; returns what was done, one line each.

        ``request``: ``channel`` (None: every channel), ``bin`` (a bin label; None: the bin the
        rig is in now, or with ``forget`` every bin) and ``forget`` (drop baselines instead).
        """
        with self.lock:
            names = [request["channel"]] if request.get("channel") else list(self.monitors)
            done = []
            for name in names:
                mon = self.monitors.get(name)
                if mon is None:
                    raise ConfigError(f"no channel {name!r}; channels are "
                                      f"{', '.join(self.monitors) or 'none'}", key="channel")
                if request.get("forget"):
                    n = mon.forget(request.get("bin"))
                    done.append(f"{name}: forgot {n} bin{'s' * (n != 1)}")
                else:
                    label = mon.learn(request.get("bin"))
                    done.append(f"{name}: learning {label}" if label else
                                f"{name}: no steady operating bin to learn now")
            return done

    # -- reporting ----------------------------------------------------------------------------

    def status(self) -> dict:
        """Daemon-wide figures (the Zenoh status queryable)."""
        with self.lock:
            point = self.operating.latest
            return {"rig": self.rig, "uptime": time.time() - self.started,
                    "dropped_samples": sum(s.dropped_samples for s in self.stats.values()),
                    "operating": point.to_dict() if point is not None else None,
                    "source_errors": dict(self.source_errors),
                    "channels": {name: {"blocks": s.blocks, "samples": s.samples,
                                        "dropped_samples": s.dropped_samples, "t": s.t,
                                        "learning": name in self.monitors
                                        and self.monitors[name].learning}
                                 for name, s in self.stats.items()}}

    def channel_states(self) -> list[ChannelState]:
        with self.lock:
            return [self.detector.channel_state(name, self.stats[name].dropped_samples)
                    for name in self.monitors]

    def publish_state(self) -> None:
        self.outputs.publish_state(self.channel_states())

    def flush(self) -> list[Alarm]:
        """Judge and deliver what every channel still holds back for the operating point (the
        streams ended); returns the alarms."""
        with self.lock:
            alarms = [a for mon in self.monitors.values() for a in mon.flush()]
            self.deliver(alarms)
            return alarms

    def close(self) -> None:
        """Judge what is held back, publish the last state, make a last delivery attempt,
        flush and close every output and the journal."""
        with self.lock:
            self.flush()
            self.publish_state()
            self.save_state()
            self.outputs.close()
            self.journal.close()
