"""`RigMonitor`: every channel of a rig, the shared detector, the alarm journal and outputs.

It is the synchronous core: `RigMonitor.handle` runs one `drivers.Block` through its channel's
`monitor.runtime.channel.ChannelMonitor` and sends what came out. The daemon calls it from one
worker thread per channel; `gearwatch replay` calls it in a plain loop, so that replaying a
recording is the same computation as monitoring the rig. Everything shared is touched under
`lock`; whatever changes a channel's detector (its blocks, a sensor fault, an acknowledgement)
also holds that channel's own lock, so its alarms are numbered and journaled in order.

The rig's operating point (`monitor.detection.operating`) is shared by its channels: a
vibration channel's worker feeds it with the speed tracked in its mesh line, or a tachometer's
and a load channel's blocks feed it directly (`RigMonitor.handle_operating`); every new point
goes to the outputs.

State that survives a restart, in ``state_dir``: the alarm journal (``alarms.jsonl``), the
learned baselines per operating bin (``baseline-<channel>.json``), the spectrum their speed
bins are measured against where the speed comes from it (``speed-reference.json``) and the
detector's levels, delays and CUSUM evidence (``detector.json``). The journal is written
before anything else (an alarm is journaled before it is sent, and before the detector's
state is saved), so it is the truth: latched levels and each channel's alarm sequence are
restored from it, and ``detector.json`` is a cache a crash may leave a step behind. So is a
channel's sensor fault: a channel whose source has not opened yet (nothing is known of it
but its name) gets its ``sensor_fault`` alarm here, and a channel starts in the fault the
journal leaves it in.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import threading
import time
from collections import deque
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path

import numba as nb
import numpy as np

from drivers import Block, ChannelSpec
from monitor import atomic
from monitor.detection.detector import Detector, DetectorSettings
from monitor.detection.health import ChannelHealth, HealthSettings
from monitor.detection.operating import OperatingState, operating_state
from monitor.detection.profile import Profile, builtin_profile, load_profile
from monitor.detection.thresholds import LimitSettings
from monitor.detection.window_tests import prepare as prepare_detector
from monitor.dsp.features import FeatureBatch
from monitor.dsp.indicators import OrderFeatures
from monitor.dsp.pipeline import ChannelPipeline
from monitor.dsp.speed import MeshSpeed, SpectrumSpeed, TachoSpeed
from monitor.errors import ConfigError
from monitor.events import FEATURES, Alarm, ChannelState, Level, OperatingPoint
from monitor.kernels import announce_compile
from monitor.outputs import Journal, Outputs

from .channel import LEAST_TSAS, ChannelMonitor, ChannelResult
from .config import ORDER_SUFFIX, Config
from .handover import within
from .speed_reference import NAME as SPEED_REFERENCE
from .speed_reference import SpeedReference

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


#: Most stream time of a channel's waiting blocks that `merge` joins into one, s.
MERGE_SECONDS = 0.2


@dataclass(frozen=True)
class BlockRun(Block):
    """Blocks of one channel that follow on, as one block; ``parts``: the blocks."""

    parts: tuple[Block, ...] = ()


def merge(blocks: list[Block], seconds: float = MERGE_SECONDS) -> list[Block]:
    """Consecutive blocks of one channel joined where each follows on from the one before
    (no new segment, no gap), into runs of at most ``seconds`` of stream.

    The pipeline and the detector give the same windows and alarms whatever the block sizes,
    and `RigMonitor.handle` still judges each part's health on its own, so a run changes
    only the cost: the per-block work (detector, outputs) is done once for the run.
    """
    out: list[list[Block]] = []
    for b in blocks:
        run = out[-1] if out else None
        if (run is None or b.new_segment or b.fs != run[-1].fs
                or abs(b.t0 - run[-1].t_end) > 0.5 / b.fs
                or not within(run[0], b, seconds)):
            out.append([b])
        else:
            run.append(b)
    return [r[0] if len(r) == 1 else _joined(r) for r in out]


def _due(st: ChannelStats, block: Block) -> float:
    """When ``block``'s last sample was due, monotonic s: as its source's clock stood when
    the block came in. A block that came in later and more punctually moves the clock back;
    judged by that, the blocks before it in the queue would be late after the fact: a file
    written all at once runs ahead of real time, and the clock falls by its whole length."""
    due = None
    while st.dues and st.dues[0][0] <= block.seq:
        due = st.dues.popleft()[1]
    return st.clock + block.t_end if due is None else due


@nb.njit(cache=True)  # holds the GIL: numpy's copy of a part lets go of it, and waits for it
def _copy(out, start, part):  # again while the other worker runs Python, for every part
    out[start:start + part.size] = part


def _address(a: np.ndarray) -> int:
    return a.__array_interface__["data"][0]


def _adjoining(parts: list[Block]) -> np.ndarray | None:
    """The parts' samples as one view, when they lie one after the other in one array (a
    replay reads many blocks at once: `drivers.replay.READ_SECONDS`); else None.

    Parts that follow on in time, each contiguous in the same array, lie one after the
    other when the first's start and the last's end are as far apart as their samples: a
    gap or an overlap between two of them moves the last one, and only a gap and an overlap
    of the same size, which a source of the stream in order never makes, would cancel. So
    only the first and the last part's addresses are taken (1.5 µs each)."""
    buffer = parts[0].samples.base
    if not (isinstance(buffer, np.ndarray) and buffer.ndim == 1
            and buffer.dtype == np.float64 and buffer.flags.c_contiguous):
        return None
    size = 0
    for p in parts:
        if p.samples.base is not buffer or (p.samples.size > 1
                                            and p.samples.strides[0] != buffer.itemsize):
            return None
        size += p.samples.size
    start = _address(parts[0].samples)
    if _address(parts[-1].samples) + parts[-1].samples.nbytes - start != size * buffer.itemsize:
        return None
    first = (start - _address(buffer)) // buffer.itemsize
    return buffer[first:first + size]


def _joined(parts: list[Block]) -> BlockRun:
    first = parts[0]
    samples = _adjoining(parts)
    if samples is None:
        samples = np.empty(sum(p.samples.size for p in parts))
        start = 0
        for p in parts:
            _copy(samples, start, p.samples)
            start += p.samples.size
    return BlockRun(first.channel, first.t0, first.fs, samples, parts[-1].seq,
                    first.new_segment, sum(p.n_nonfinite for p in parts), tuple(parts))


#: Sampling rate of the warm-up runs that compile the DSP kernels, Hz (kernels do not depend on it).
_WARM_FS = 1000.0


@dataclass
class ChannelStats:
    """Counters and clocks of one channel, reported in the status."""

    blocks: int = 0
    samples: int = 0
    dropped_samples: int = 0
    t: float = 0.0  # stream time just after the last sample processed, s
    # when its source last gave it a block, or opened, or the pipeline got ready: monotonic s
    last_block: float = field(default_factory=time.monotonic)
    stalled: bool = False
    ended: bool = False  # its source is exhausted
    # monotonic s minus stream s of the most punctual block of a real-time source since it
    # opened: where stream time stands on the wall clock; None for an on-demand source
    clock: float | None = None
    # (seq, due) of its queued blocks: when each block's last sample was due, monotonic s, by
    # the clock as it stood when the block came in
    dues: deque = field(default_factory=deque)
    lag: float = 0.0  # how late the last block was processed, behind real time, s
    overload: bool = False  # lag beyond [health] max_lag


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
            features=tuple(d["features"]) or FEATURES,
            false_alarms_per_hour=d["false_alarms_per_hour"],
            min_shift=d["min_shift"], cusum=d["cusum"], hysteresis=d["hysteresis"],
            hysteresis_spreads=d["hysteresis_spreads"],
            danger_ratio=config.thresholds["danger_ratio"])
        self.speed_channel, self.operating = self._operating_state()
        self.journal = Journal(self.state_dir / "alarms.jsonl")
        self.outputs = outputs or Outputs.from_config(
            config.outputs, rig=self.rig, channels=list(config.monitored), journal=self.journal,
            status=self.status, on_ack=self.acknowledge, on_learn=self.learn,
            file=config.file)
        self.lock = threading.RLock()
        self._busy = {name: threading.Lock() for name in config.monitored}
        self.monitors: dict[str, ChannelMonitor] = {}
        self.orders: dict[str, ChannelMonitor] = {}  # order channels, by their channel's name
        self._reference: SpeedReference | None = None  # a spectrum speed tracker's, kept
        self.stats = {name: ChannelStats() for name in config.monitored}
        self.source_errors: dict[str, str] = {}
        # sensor faults of channels without a monitor yet, as the journal says: health
        self._faults = {c: f for c in config.channels if (f := self._journal_fault(c))}
        self.started = time.time()
        self._saved_state = self._load_detector_state()
        self._state_text: dict[str, str] = {}  # each channel's state as last written, JSON
        self._state_lock = threading.Lock()  # writes of detector.json, in order
        self._state_taken = self._state_written = 0  # numbers of the states encoded, written
        self._state_unsaved = False  # the last write of detector.json failed

    # -- operating state ----------------------------------------------------------------------

    def _operating_state(self) -> tuple[str, OperatingState]:
        """The speed channel's name ("" for none) and the rig's operating state."""
        op, channels = self.config.operating, self.config.channels
        operation = self.profile.operation if self.profile is not None else None
        name = op["speed_channel"]
        if not name and op["speed"] in ("auto", "mesh"):
            kinds = {c: self._profile_kind(c) for c in channels}
            # without a model's kinds: the vibration the gear data is for (its TSA), if any
            name = next((c for c, k in kinds.items() if k == "vs"),
                        next((c for c, t in channels.items() if t["order"]), next(iter(channels))))
        kind = ("vs" if name in channels else "tacho") if name else None
        state = operating_state(
            op, teeth=operation.z1 if operation else None,
            nominal_rpm=operation.speed_rpm if operation else self._input_rpm(),
            nominal_load=operation.load_torque if operation else None, speed_kind=kind,
            hop=self._hop, file=self.config.file)
        return (name if state.speed_source != "none" else ""), state

    def _input_rpm(self) -> float | None:
        """The input shaft's nominal speed, rpm, as ``[rig.gears]`` gives it (None where it
        does not): where no model knows the rig, a gear train's speed is what the spectrum's
        lines are followed against (``speed = "auto"``), as a replay does around a gear it
        found. Not its teeth: the mesh line's level taken for the load would take a broken
        tooth, which spreads that line into its sidebands, for a lighter load."""
        g, train = self.config.rig["gears"], self.config.gear_train()
        if train is None or not g["nominal_rpm"]:
            return None
        return g["nominal_rpm"] / train.ratio(g["shaft"])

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
                points = op.feed(block.samples, block.t0, block.new_segment)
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
        except OSError as exc:
            raise ConfigError(f"cannot read detector state: {exc}", str(path)) from None
        except ValueError as exc:  # damaged: a cache of what the journal holds, started anew
            aside = path.with_name(path.name + ".damaged")
            path.replace(aside)
            log.warning("%s: damaged (%s); moved to %s, levels and delays start anew (latches "
                        "come from the journal)", path, exc, aside)
            return None

    def save_state(self, changed: set[str] | None = None) -> None:
        """Write the detector state file, every channel in it; only the ``changed`` channels'
        states (default: all) encoded anew, so an alarm costs the same whatever the number
        of channels."""
        self._write_state(self._encode_state(changed))

    def _encode_state(self, changed: set[str] | None) -> tuple[int, str]:
        """The detector state file's text, numbered in the order the states were taken."""
        with self.lock:
            known = set(self.detector.channels)  # a source that never opened has none yet
            fresh = None if changed is None else (changed | known - set(self._state_text)) & known
            d = self.detector.state_dict(fresh)
            self._state_text.update((n, json.dumps(v)) for n, v in d["channels"].items())
            body = ", ".join(f"{json.dumps(n)}: {text}" for n, text in self._state_text.items())
            self._state_taken += 1
            return self._state_taken, (f'{{"schema": {json.dumps(d["schema"])}, '
                                       f'"rig": {json.dumps(d["rig"])}, "channels": {{{body}}}}}')

    def _write_state(self, state: tuple[int, str] | None) -> None:
        """Write a state `_encode_state` took, unless a newer one is written already.

        Under a lock of its own, not the rig's: its two fsyncs take milliseconds, in which the
        other channels' workers send their results. The channel whose alarms changed the state
        still waits for it (its worker holds the channel), so the file is never further behind
        the journal than one alarm's delivery, as when it was written under the rig's lock.
        """
        if state is None:
            return
        number, text = state
        with self._state_lock:
            if number > self._state_written:
                try:
                    atomic.write_text(self.detector_state_path, text)
                except OSError as exc:  # the journal holds the latches: it is the truth
                    if not self._state_unsaved:
                        log.warning("%s not saved (%s): saved again with the next change",
                                    self.detector_state_path, exc.strerror or exc)
                    self._state_unsaved = True
                    return
                if self._state_unsaved:
                    log.info("%s saved again", self.detector_state_path)
                self._state_unsaved = False
                self._state_written = number

    # -- channels -----------------------------------------------------------------------------

    def prepare(self) -> None:
        """Compile the numba kernels every configured channel and output runs (or load them
        from numba's cache), so that no block waits for them. Kernels depend on the band-signal
        mode, not on the rate, levels or window: a small pipeline of each mode in use compiles
        them all. A cold numba cache is announced on stderr (`monitor.kernels`)."""
        with announce_compile("signal"):
            for wavelet, mode in sorted({(ch["wavelet"], ch["band_signal"])
                                         for ch in self.config.channels.values()}):
                pipe = ChannelPipeline(_WARM_FS, levels=2, wavelet=wavelet, mode=mode)
                second = np.zeros(round(_WARM_FS))
                pipe.push(second, 0.0, new_segment=True)
                pipe.push(second, 1.0)
            ChannelHealth(_WARM_FS, 1.0, 1e-3).update_run(np.zeros(16), np.array([0, 8, 16]),
                                                          [0.0, 0.008])
            prepare_detector()
            _copy(np.zeros(2), 1, np.zeros(1))
            self.outputs.prepare()

    def channel(self, spec: ChannelSpec) -> ChannelMonitor:
        """The monitor of ``spec``'s channel, created (and its state restored) on first use.

        Raises `ConfigError` naming the channel's table when its configuration does not fit
        the channel (levels too deep for its rate, a window too short, a profile or baseline
        of another rate).
        """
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
            key = f"channels.{spec.name}"
            try:
                mon = self._new_monitor(spec)
            except ConfigError as exc:
                if exc.file is not None:  # a profile or baseline file: it names itself
                    raise
                inner = exc.key if (exc.key or "").startswith(f"{key}.") else key
                raise ConfigError(exc.message, self.config.file, inner) from None
            except ValueError as exc:  # the DSP's own checks of levels and window against fs
                raise ConfigError(str(exc), self.config.file, key) from None
            self._restore(spec.name)
            self._faults.pop(spec.name, None)
            self.monitors[spec.name] = mon
            log.info("%s: %s channel at %g Hz, %s", spec.name, spec.kind, spec.fs,
                     "learning its baseline" if mon.learning else
                     "absolute levels of the model" if mon.model else
                     f"baselines of {len(mon.baselines)} operating bins")
            if self.config.channels[spec.name]["order"]:
                try:
                    order = self._order_monitor(spec)
                except ConfigError:
                    raise
                except ValueError as exc:  # the gear train against the channel's rate
                    raise ConfigError(str(exc), self.config.file, "rig.gears") from None
                self._restore(order.name)
                self.monitors[order.name] = self.orders[spec.name] = order
                log.info("%s: TSA indicators of shaft %d every %d revolutions, %s",
                         order.name, self.config.rig["gears"]["shaft"],
                         order.order.tracker.revolutions, "learning its baseline"
                         if order.learning else f"baselines of {len(order.baselines)} bins")
            return mon

    def _new_monitor(self, spec: ChannelSpec) -> ChannelMonitor:
        table = self.config.channels[spec.name]
        speed = spec.name == self.speed_channel
        op = self.operating
        if speed and op.speed_source == "mesh":
            op.tracker = MeshSpeed(spec.fs, op.teeth, op.bins.nominal_rpm, op.search,
                                   hop=table["hop"])
        elif speed and op.speed_source == "spectrum":
            op.tracker = SpectrumSpeed(spec.fs, op.bins.nominal_rpm, op.search, hop=table["hop"])
            self._reference = SpeedReference(self.state_dir / SPEED_REFERENCE, op.tracker,
                                             spec.name)
        # with a tachometer, the first vibration channel's mesh line gives the load
        level = (op.estimated_load and op.speed_source == "tacho" and op.level_tracker is None
                 and spec.kind == "vs")
        if level:
            op.level_tracker = MeshSpeed(spec.fs, op.teeth, op.bins.nominal_rpm, op.search,
                                         hop=table["hop"])
        return ChannelMonitor(spec, table, self.detector, self.profile,
                              self.config.thresholds, self.limits, self.operating,
                              self.state_dir / f"baseline-{spec.name}.json",
                              seq=self.journal.last_seq(spec.name) + 1, health=self.health,
                              profile_file=self.profile_file,
                              learn=self.config.operating["learn"], speed=speed,
                              level=level)

    def _order_monitor(self, spec: ChannelSpec) -> ChannelMonitor:
        """The order channel of ``spec``'s samples (``[rig.gears]``)."""
        g, train = self.config.rig["gears"], self.config.gear_train()
        nominal = g["nominal_rpm"]
        if not nominal:
            if not self.operating.bins.nominal_rpm or self.operating.bins.relative_speed:
                raise ConfigError("the order-domain indicators need the shaft's nominal speed: "
                                  "give [rig.gears] nominal_rpm or [operating] nominal_rpm",
                                  self.config.file, "rig.gears.nominal_rpm")
            nominal = self.operating.bins.nominal_rpm * train.ratio(g["shaft"])
        features = OrderFeatures(spec.fs, train, g["shaft"], nominal, average=g["average"],
                                 revolutions=g["revolutions"], harmonics=g["harmonics"])
        least, learn = LEAST_TSAS * features.window, self.config.thresholds["baseline_seconds"]
        if learn < least * (1 - 1e-9):
            raise ConfigError(f"the TSA of channel {spec.name!r} ({g['average']} revolutions, "
                              f"{features.window:.3g} s at {nominal:.0f} rpm) needs a learning "
                              f"time of {LEAST_TSAS} TSAs that share no revolution to measure "
                              f"its indicators' scatter: {least:.3g} s or more, got {learn:g} s",
                              self.config.file, "thresholds.baseline_seconds")
        name = spec.name + ORDER_SUFFIX
        # its indicators are ratios, amplitudes and energies: no one unit of the signal's
        return ChannelMonitor(replace(spec, name=name, units=""),
                              self.config.channels[spec.name], self.detector, None,
                              self.config.thresholds, self.limits, self.operating,
                              self.state_dir / f"baseline-{name}.json",
                              seq=self.journal.last_seq(name) + 1, health=self.health,
                              learn=self.config.operating["learn"], order=features)

    def _restore(self, channel: str) -> None:
        """Resume the channel's detector: its levels, delays and evidence from
        ``detector.json``, its latches and sensor fault from the journal."""
        saved = self._saved_state
        if isinstance(saved, dict) and isinstance(saved.get("channels"), dict):
            # this channel's part only: the others run on, and their state is newer
            saved = {**saved, "channels": {k: v for k, v in saved["channels"].items()
                                           if k == channel}}
        if saved is not None:
            self.detector.load_state(saved, str(self.detector_state_path))
        self.detector.restore_latches(channel, self.journal.latched())
        self._resume_fault(channel)

    def _journal_fault(self, channel: str) -> str | None:
        """The health of the sensor fault the journal leaves ``channel`` in, None for none."""
        for a in reversed(self.journal.history(channel)):
            if a.band is None:  # a channel-wide alarm: a fault, or its end
                return a.reason if a.level == "sensor_fault" else None
        return None

    def _resume_fault(self, channel: str) -> None:
        """Put the detector in the sensor fault the journal says the channel is in: after a
        crash between the two, ``detector.json`` may say otherwise."""
        state = self.detector.state_dict([channel])  # not every channel's: each one starts so
        mine = state["channels"][channel]
        fault = self._journal_fault(channel)
        if mine["fault"] != fault:
            mine["fault"] = fault
            self.detector.load_state(state)

    def end(self, channel: str) -> None:
        """The source of ``channel`` is exhausted: so is its order channel."""
        for name in (channel, channel + ORDER_SUFFIX):
            if name in self.stats:
                self.stats[name].ended = True

    def mergeable(self, channel: str) -> bool:
        """Whether the channel's blocks may be handed over merged (`merge`): not those of the
        channel whose samples feed the speed tracker, which takes them one by one."""
        mon = self.monitors.get(channel)
        return mon is not None and not mon.speed

    def due(self, channel: str) -> float:
        """Stream time, s, before which the channel's blocks give its detectors nothing to
        judge (`ChannelMonitor.due`, its order channel's too); −inf before its first block."""
        mon = self.monitors.get(channel)
        if mon is None:
            return -math.inf
        order = self.orders.get(channel)
        return mon.due if order is None else min(mon.due, order.due)

    def handle(self, block: Block, spec: ChannelSpec) -> ChannelResult:
        """Run one block (or a `BlockRun`) through its channel (and its order channel) and
        send what it produced; returns the result of its last part of one health, with the
        order channel's in its ``order``."""
        mon = self.channel(spec)
        with self._busy[block.channel]:
            order = self.orders.get(block.channel)
            for part, health in self._by_health(mon, block):
                result = mon.process(part, health)
                if mon.speed and self._reference is not None:
                    self._reference.keep()
                # the channel's own work stays outside the rig's lock, its signals' logging
                # too (an output reduces them first): other workers run meanwhile
                self.outputs.log_signal(part.channel, part.t0, part.fs, part.samples)
                if self.outputs.takes_bands:  # put together for an output that takes them
                    self.outputs.log_bands(part.channel, mon.pipeline.band_signals)
                self._send(part, result)
                if order is not None:
                    with self._busy[order.name]:
                        result.order = order.process(part, result.health)
                    self._send(part, result.order, order.name)
        return result

    @staticmethod
    def _by_health(mon: ChannelMonitor, block: Block):
        """(block, health) pairs: ``block`` alone with its health to judge, or a run's parts
        judged one by one and joined again where their health is the same."""
        parts = getattr(block, "parts", ())
        if not parts:
            yield block, None
            return
        bounds = np.fromiter(itertools.accumulate((p.samples.size for p in parts), initial=0),
                             np.int64, len(parts) + 1)
        healths = mon.health.update_run(block.samples, bounds, [p.t0 for p in parts],
                                        parts[0].new_segment)
        start = 0
        for i in range(1, len(parts) + 1):
            if i == len(parts) or healths[i] != healths[start]:
                group = parts[start:i]
                whole = block if len(group) == len(parts) else _joined(list(group))
                yield (group[0] if len(group) == 1 else whole), healths[start]
                start = i

    def _send(self, block: Block, result: ChannelResult, channel: str | None = None) -> None:
        """Count ``block`` and send what it produced, as ``channel`` (default its own)."""
        done = time.monotonic()
        channel = channel or block.channel
        with self.lock:
            st = self.stats[channel]
            st.blocks += len(getattr(block, "parts", ())) or 1
            st.samples += block.samples.size
            st.t = block.t_end
            if st.clock is not None:
                self._lag(channel, st, done - _due(st, block))
            state = self._publish(result.alarms)
            if result.points:
                self.outputs.publish_operating(result.points[-1])
            if result.armed is not None:
                self.outputs.set_thresholds(channel, result.armed.alert, result.armed.danger,
                                            result.armed.reference)
            if len(result.batch.t):
                self.outputs.publish_features(channel, result.batch)
        self._write_state(state)  # outside the rig's lock

    def _lag(self, channel: str, st: ChannelStats, lag: float) -> None:
        """Record how late a block of a real-time source was processed; past ``max_lag`` the
        channel is overloaded (one log line each way)."""
        st.lag = max(0.0, lag)
        limit = self.health.max_lag
        if (st.lag > limit) != st.overload:
            st.overload = not st.overload
            if st.overload:
                log.warning("%s: processing lags %.1f s behind real time, more than max_lag "
                            "%g s: overload", channel, st.lag, limit)
            else:
                log.info("%s: processing back within max_lag %g s of real time (%.1f s)",
                         channel, limit, st.lag)

    def deliver(self, alarms: list[Alarm]) -> None:
        """Journal and send alarms; persist the detector state they changed."""
        self._write_state(self._publish(alarms))

    def _publish(self, alarms: list[Alarm]) -> tuple[int, str] | None:
        """Journal and send alarms; the detector state they changed, for `_write_state`
        (None without alarms)."""
        with self.lock:
            for alarm in alarms:
                log.info("alarm %s: %s %s %s %s -> %s %s", alarm.id, alarm.channel,
                            alarm.band or "", alarm.feature or "", alarm.previous, alarm.level,
                            alarm.reason)
                self.outputs.publish_alarm(alarm)
            return self._encode_state({a.channel for a in alarms}) if alarms else None

    def fault(self, channel: str, health: str, t: float | None = None) -> None:
        """Raise a sensor fault on a channel whose source failed, stalled or never opened.

        ``t`` is the stream time it stands at, s (default: the channel's last). A channel
        without a monitor yet gets a ``sensor_fault`` alarm of its own, once: its detector
        takes the fault up from the journal when its source opens.
        """
        with self._busy[channel], self.lock:
            t = self.stats[channel].t if t is None else t
            mon = self.monitors.get(channel)
            if mon is None:
                if channel not in self._faults:
                    self._faults[channel] = health
                    self.deliver([self._unopened_fault(channel, health, t)])
                return
            for m in (mon, self.orders.get(channel)):
                if m is None:
                    continue
                bands = m.pipeline.bands
                empty = FeatureBatch(np.empty(0), *(np.empty((0, len(bands))),) * 3, bands)
                self.deliver(self.detector.update(m.name, empty, health, t=t))

    def _unopened_fault(self, channel: str, health: str, t: float) -> Alarm:
        """The sensor fault alarm of a channel whose detector does not exist yet; from the
        level its latched alarms hold."""
        held = [Level.parse(a.level) for a in self.journal.latched() if a.channel == channel]
        seq = self.journal.last_seq(channel) + 1
        return Alarm(id=f"{self.rig}/{channel}/{seq}", rig=self.rig, channel=channel, seq=seq,
                     t=float(t), window=self.config.channels[channel]["window"],
                     level=Level.SENSOR_FAULT.label,
                     previous=max(held, default=Level.NORMAL).label, reason=health,
                     wall_time=time.time())

    def acknowledge(self, request: dict) -> list[Alarm]:
        """Release latched levels (Zenoh's ack key); returns the alarms that released them.

        ``request`` narrows by ``channel``, ``band`` and ``feature``, or names one alarm by
        ``id`` (its channel, band and feature are released); `ConfigError` for an ``id`` the
        journal does not know.
        """
        with ExitStack() as held:
            for lock in self._busy.values():  # in one order: no two callers deadlock
                held.enter_context(lock)
            held.enter_context(self.lock)
            target = {k: request.get(k) for k in ("channel", "band", "feature")}
            if request.get("id") is not None:
                a = self.journal.find(request["id"])
                if a is None:
                    raise ConfigError(f"no alarm {request['id']!r} (among the last ones and "
                                      f"the latest of every band feature)", key="id")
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
        with ExitStack() as held:
            for lock in self._busy.values():  # a worker learns from its blocks meanwhile
                held.enter_context(lock)
            held.enter_context(self.lock)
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
                    "storage": ", ".join(self.outputs.trouble()),
                    "dropped_samples": sum(s.dropped_samples for s in self.stats.values()),
                    "operating": point.to_dict() if point is not None else None,
                    "source_errors": dict(self.source_errors),
                    "channels": {name: {"blocks": s.blocks, "samples": s.samples,
                                        "dropped_samples": s.dropped_samples, "t": s.t,
                                        "learning": name in self.monitors
                                        and self.monitors[name].learning}
                                 for name, s in self.stats.items()}}

    def channel_states(self) -> list[ChannelState]:
        """The state of every channel with a monitor, or in a sensor fault before it has one
        (mode ``waiting``: for its source)."""
        with self.lock:
            states = []
            storage = ", ".join(self.outputs.trouble())
            for name, st in self.stats.items():
                if name in self.monitors:
                    s = self.detector.channel_state(name, st.dropped_samples, st.lag)
                    if st.overload and s.health == "ok":
                        s = replace(s, health="overload")
                elif name in self._faults:
                    s = ChannelState(name, st.t, Level.SENSOR_FAULT.label, self._faults[name],
                                     st.dropped_samples, mode="waiting", progress=0.0)
                else:
                    continue
                states.append(replace(s, storage=storage) if storage else s)
            return states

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
        """Judge what is held back, say which order channels' angle smeared many TSAs,
        publish the last state, make a last delivery attempt, flush and close every output
        and the journal."""
        with self.lock:
            self.flush()
            for order in self.orders.values():
                order.report_smear()
            self.publish_state()
            self.save_state()
            self.outputs.close()
            self.journal.close()
