"""One channel's chain: health → pipeline → operating bin → baseline or limits → detector.

`ChannelMonitor` is what both the daemon (one per channel, in its worker thread) and
`gearwatch replay` (synchronously) run on every `drivers.Block`, so live monitoring and
validation on recordings are the same computation.

Every whole window is placed in its operating bin (`monitor.detection.operating`). A bin with
a learned baseline judges its windows against that baseline's limits; a bin without one learns
it from them (``learn = "auto"``) or holds them until told to learn (``learn = "command"``,
`ChannelMonitor.learn`); a window whose operating point moves is neither judged nor learned
from. With absolute (``model``) levels every bin is armed from the start.

A new bin's baseline is accepted only when it agrees with the bins learned before it
(`monitor.detection.acceptance`), and, learned across visits, when its last visit agrees with
the ones before: one that does not is refused with a notice (an alarm of test ``"learning"``,
journaled and sent), and the bin waits for an operator's command to learn it.
A bin not learned says how far its load lies from the learned ones where the load is
estimated from the mesh line ("unlearned: load about ×1.3 of the learned bins"). There a
window whose mesh level left a learned bin for one not learned, but whose bands the mesh
harmonics fill did not follow as a load change would move them, or whose mesh harmonics
moved apart (one up, another down), is no load change: it is
judged in the learned bin (`ChannelMonitor._placed`, said once in the log; the rig's other
channels, which cannot read the level, follow its verdict), and what the bin
it did not enter has learned so far is dropped: a band's scatter lets a window through now
and then, and over minutes of a defect those windows alone would fill a baseline. Nor does
that bin learn while the check has kept more of the windows since the point entered it than
it let through: a load change passes from its fifth window on, a defect only by luck.

An **order channel** (``"<name>.tsa"``, `monitor.dsp.indicators.OrderFeatures` in the
pipeline's place) is a monitor of the same blocks whose "bands" are a shaft's TSA indicators
(FM0, FM4, NA4, NB4, energy ratio, mesh harmonics and sidebands): it learns its baselines in
the same operating bins, whatever the thresholds' mode (no model predicts the indicators),
judges their values (the ``peak`` column), and once a bin is learned normalises NA4 and NB4
by that baseline's variances (NA4*, NB4*). It learns over ``baseline_seconds`` as the bands
do; fewer than 20 TSAs that share no revolution make wide limits (a warning says so), and
a learning time shorter than `LEAST_TSAS` of them is refused.

Where the operating point is measured, a window waits until it is known a margin past the
window's end (`OperatingState.margin`, half the settling time): the features change from the
first instant of a ramp or a load step, before the estimates do. Its alarms come that much
later; without a measured operating point nothing waits.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivers import Block, ChannelSpec
from monitor.detection.acceptance import between_visits, disagreement, nearest
from monitor.detection.baseline import Baseline, BaselineLearner, BaselineSet, load_baselines
from monitor.detection.common_factor import LoadResponse
from monitor.detection.detector import Context, Detector
from monitor.detection.health import ChannelHealth, HealthSettings
from monitor.detection.operating import Bin, Key, OperatingState
from monitor.detection.profile import Profile
from monitor.detection.thresholds import LimitSettings, Thresholds, build_thresholds, check_profile
from monitor.dsp.features import FeatureBatch
from monitor.dsp.indicators import OrderFeatures
from monitor.dsp.pipeline import ChannelPipeline
from monitor.dsp.speed import SpectrumSpeed
from monitor.errors import ConfigError
from monitor.events import FEATURES, Alarm, OperatingPoint

log = logging.getLogger(__name__)

RMS = FEATURES.index("rms")  # a feature row's column of the band's RMS

#: A pause between two of a bin's learning windows longer than this (s) starts a new visit;
#: a visit of fewer windows than this is not compared with the others (too few for a median).
VISIT_GAP, VISIT_WINDOWS = 2.0, 10
#: TSAs that share no revolution an order channel's learning time must hold: fewer cannot
#: measure the indicators' scatter (one TSA has none), and limits set from it raise alarms
#: on the next TSAs of a healthy gear.
LEAST_TSAS = 4
#: The share of an order channel's TSAs its angle smeared (`OrderTracker.smeared`) beyond
#: which the monitor says so as it closes (`ChannelMonitor.report_smear`).
SMEARED_NOTICE = 0.25
#: The least share of the change a load change would give a band its mesh harmonics fill
#: (log RMS) the band must show, over the median of its last `FOLLOWED` windows, for a window
#: to leave a learned bin for one not yet learned (`ChannelMonitor._placed`), where that
#: change is at least `TELLING` of its spreads.
CONFIRMS, TELLING, FOLLOWED = 0.3, 2.0, 5
#: A mesh harmonic up by this ratio or more from a learned bin's while another is down by as
#: much is no load change (`ChannelMonitor._placed`): a heavier torque lifts every mesh
#: harmonic, some more than others; the measured broken tooth lifted the first ×1.76 and
#: lowered the third to ×0.11. The harmonics the level is read from are taken over the bin's
#: first `LINES_SEEN` windows (`ChannelMonitor._see_lines`), and kept with its baseline.
APART, LINES_SEEN = 1.5, 20
#: Windows a bin's spectrum lines are taken over (`ChannelMonitor._line_shift`): their
#: height above the floor scatters by several per cent from one span to the next.
RATIO_SEEN = 80


@dataclass
class _Visit:
    """The bin of the last whole window and, of the windows `ChannelMonitor._placed`
    weighed since the point entered it, how many it kept in a learned bin and how many it
    let through."""

    key: Key | None = None
    kept: int = 0
    passed: int = 0

    @property
    def refused(self) -> bool:
        """Most of the visit was no load change: a run that passed is luck."""
        return self.kept > self.passed


@dataclass
class ChannelResult:
    """What one block produced."""

    batch: FeatureBatch
    alarms: list[Alarm] = field(default_factory=list)
    health: str = "ok"
    armed: Thresholds | None = None  # set on the block whose windows changed the limits
    points: list[OperatingPoint] = field(default_factory=list)  # speed estimates it gave
    order: ChannelResult | None = None  # what the channel's order channel made of the block


class ChannelMonitor:
    """Runs one channel's blocks through health, pipeline, operating bins and detector.

    Parameters
    ----------
    spec : ChannelSpec
        The channel as its source describes it (fs, range, ADC resolution).
    settings : dict
        The channel's validated ``[channels.<name>]`` table (`monitor.runtime.config.CHANNEL`).
    detector : Detector
        Shared by the rig's channels; this monitor adds its channel.
    profile : Profile or None
        None: the model-free ``baseline`` profile.
    thresholds : dict
        The validated ``[thresholds]`` table.
    limits : LimitSettings
    operating : OperatingState
        The rig's operating point (shared by its channels).
    baseline_path : Path
        Where the learned baselines of this channel are stored (and read on restart).
    seq : int
        Sequence number of the channel's next alarm (the journal's last + 1).
    health : HealthSettings, optional
    profile_file : str, optional
        Named in errors about the profile.
    learn : {"auto", "command"}
        Learn a bin not yet learned on its own, or only when told to.
    speed : bool
        This channel's samples feed the operating state's speed tracker.
    level : bool
        This channel's samples feed the operating state's mesh level tracker (the load
        estimated where a tachometer gives the speed).
    order : OrderFeatures, optional
        Makes this the order channel of ``spec``'s samples (module docstring): its name is
        ``spec.name``, its window and hop the indicators'.
    """

    def __init__(self, spec: ChannelSpec, settings: dict, detector: Detector,
                 profile: Profile | None, thresholds: dict, limits: LimitSettings,
                 operating: OperatingState, baseline_path: Path, seq: int = 0,
                 health: HealthSettings | None = None, profile_file: str | None = None,
                 learn: str = "auto", speed: bool = False, level: bool = False,
                 order: OrderFeatures | None = None):
        self.spec, self.detector = spec, detector
        self.name = spec.name
        self.order = order
        self._names = None  # the indicators of an order channel
        if order is None:
            self.pipeline = ChannelPipeline(spec.fs, levels=settings["levels"],
                                            wavelet=settings["wavelet"],
                                            mode=settings["band_signal"],
                                            window=settings["window"], hop=settings["hop"])
        else:
            self.pipeline = order
            self._names = tuple(b.name for b in order.bands)
            settings = {**settings, "levels": 0, "band_signal": "order",
                        "window": order.window, "hop": order.hop, "profile_channel": ""}
            profile = None
            limits = dataclasses.replace(limits, features=("peak",))
            thresholds = {**thresholds, "mode": "learned"}
        self.settings = settings
        self.health = ChannelHealth(spec.fs, spec.input_range, spec.lsb,
                                    health or HealthSettings())
        self.profile, self.profile_file, self.limits = profile, profile_file, limits
        self.operating, self.learn_mode, self.speed = operating, learn, speed
        self.level = level
        self.model = thresholds["mode"] == "model"
        self.seconds = thresholds["baseline_seconds"]
        self.baseline_path = Path(baseline_path)
        self._restart = True  # the next block the pipeline sees starts a segment
        self._cache: dict[Key, Thresholds] = {}
        self._learners: dict[Key, BaselineLearner] = {}
        self._allowed: set[Key] = set()  # bins told to learn (learn = "command")
        self._refused: dict[Key, str] = {}  # bins whose baseline was refused, and why
        self._notices: list[Alarm] = []  # refusals not yet handed out
        self._kept: tuple[Key, Key] | None = None  # the last (bin, learned bin) `_placed` kept
        #: the bins `_placed` weighs a window between, the bands' log RMS ratios of its last
        #: windows there and whether each left the learned bin
        self._moves: tuple[tuple[Key, Key], deque[np.ndarray], deque[bool]] | None = None
        self._visit = _Visit()
        #: per bin, the lines a load change moves over its first windows (`_see_lines`)
        self._lines: dict[Key, list[np.ndarray]] = {}
        self._armed: Thresholds | None = None  # limits last handed to the outputs
        self._waiting: list[tuple[FeatureBatch, str, float]] = []  # (batch, health, t0)
        self._health = ""  # the health of the last block handed to the detector
        self._unsaved = False  # the last write of the baselines failed
        #: end of every window judged by limits, s, when a list (a replay's false alarms are
        #: per hour judged); None keeps none (a daemon runs for months)
        self.judged: list[float] | None = None
        # where the load is estimated, not measured, a vibration channel's windows are judged
        # over their common factor, as far as a load change within a bin goes
        self._normalise = operating.common_bound if spec.kind == "vs" else 0.0
        # an order channel's few mesh harmonics carry its common factor: learned over it, their
        # own scatter would be taken out, so its baseline is learned as the windows come
        self._response = (None if order is None else
                          LoadResponse(self.order.load_powers, self.order.load_carriers))
        if self.model and profile is None:
            raise ConfigError("absolute levels need a model: mode = 'model' does not go with "
                              "profile = 'baseline'", key="thresholds.mode")
        detector.add_channel(self.name, self.pipeline.bands, settings["window"],
                             settings["hop"], seq=seq, trailing=self.pipeline.trailing,
                             floor=0.5 * spec.lsb if spec.lsb and order is None else 0.0,
                             normalise=self._normalise, response=self._response)
        self.baselines = self._load_baselines(thresholds)

    # -- baselines and limits -----------------------------------------------------------------

    def _config(self) -> dict:
        s = self.settings
        return {"fs": self.spec.fs, "levels": s["levels"], "mode": s["band_signal"],
                "window": s["window"]}

    def _load_baselines(self, thresholds: dict) -> BaselineSet:
        s, grid = self.settings, self.operating.bins.to_dict()
        if self.profile is not None:
            # the profile must fit the channel now, not only when learning ends
            check_profile(self.profile, s["profile_channel"] or self.name, **self._config(),
                          wavelet=s["wavelet"], absolute=self.model, file=self.profile_file)
        empty = BaselineSet(self.name, self.spec.fs, s["levels"], s["band_signal"],
                            s["window"], s["hop"], grid, self._names)
        if self.model:
            return empty
        stored = Path(thresholds["baseline_file"]) if thresholds["baseline_file"] else None
        path = stored or self.baseline_path
        if not path.exists():
            if stored is not None:
                raise ConfigError("baseline file not found", str(stored),
                                  "thresholds.baseline_file")
            return empty
        found = load_baselines(path, grid, s["hop"])
        bins = self.operating.bins
        if bins.floating and found.grid.get("load_scale") == "log" and found.baselines:
            bins.anchor(found.grid["nominal_load"])  # the mesh level the bins were learned on
            grid = bins.to_dict()
        found.require(self.name, **self._config(), grid=grid, file=str(path),
                      names=self._names)
        for b in found.baselines.values():
            self._normalise_by(b)
        log.info("%s: learned baselines loaded from %s (bins: %s)", self.name, path,
                 ", ".join(b.label for b in found.baselines.values()) or "none")
        return found

    def _normalise_by(self, baseline: Baseline) -> None:
        """An order channel's NA4 and NB4 are normalised by its first learned baseline's
        residual and envelope variances from then on (NA4*, NB4*)."""
        if self.order is None or self.order.tracker.baseline is not None:
            return
        i, j = (self._names.index(n) for n in ("residual_var", "envelope_var"))
        res, env = baseline.median[i, 0], baseline.median[j, 0]
        if res > 0 and env > 0:
            self.order.set_baseline(res, env)

    def _save_baselines(self) -> None:
        """Write the learned baselines; a disk that refuses keeps them in memory only, until
        the next change writes them (one warning each way). The grid goes with them as it
        stands now: a floating load grid is anchored once the stream starts."""
        self.baselines.grid = self.operating.bins.to_dict()
        try:
            self.baselines.save(self.baseline_path)
        except OSError as exc:
            if not self._unsaved:
                log.warning("%s: baselines not saved to %s (%s): they are kept in memory and "
                            "saved with the next change", self.name, self.baseline_path,
                            exc.strerror or exc)
            self._unsaved = True
            return
        if self._unsaved:
            log.info("%s: baselines saved to %s again", self.name, self.baseline_path)
        self._unsaved = False

    def thresholds_for(self, b: Bin) -> Thresholds | None:
        """The limits of bin ``b``: from its baseline, or the model's; None if not learned."""
        th = self._cache.get(b.key)
        if th is not None:
            return th
        baseline = self.baselines.get(b.key)
        if baseline is None and not self.model:
            return None
        s = self.settings
        th = build_thresholds(self.profile, self.name, **self._config(), hop=s["hop"],
                              wavelet=s["wavelet"], baseline=baseline, settings=self.limits,
                              profile_file=self.profile_file,
                              baseline_file=str(self.baseline_path),
                              profile_channel=s["profile_channel"] or None, bin=b,
                              names=self._names)
        self._cache[b.key] = th
        if th.unseen is not None and th.unseen.any():
            self._say_unseen(th, b)
        if baseline is not None and baseline.n_independent < 20:
            log.warning("%s, %s: a baseline of %d windows that share no sample is short: its "
                        "limits are wide and its false-alarm rate uncertain; 20 or more (%g s "
                        "of stream) hold the setting", self.name, b.label,
                        baseline.n_independent, 20 * s["window"])
        return th

    def _say_unseen(self, th: Thresholds, b: Bin) -> None:
        """Name the band features one window of a predicted defect does not lift past their
        limit, and what would: a longer baseline, where one would narrow the limits enough.
        A note while the CUSUM watches them (it sees those defects, later); a warning when
        it does not, for then nothing does."""
        def names(where):
            return ", ".join(f"{th.bands[i].name} {FEATURES[j]}" for i, j in np.argwhere(where))

        watched = self.limits.cusum
        say = log.info if watched else log.warning
        then = ("the CUSUM sees them, over several windows" if watched else
                "nothing sees them (detector.cusum = true would)")
        curable = th.unseen & np.isfinite(th.unseen_until)
        if curable.any():
            need = 10.0 * math.ceil(np.nanmax(np.where(curable, th.unseen_until, np.nan)) / 10)
            say("%s, %s: one window of the defects the model predicts stays within the limits "
                "of %s, widened for a short baseline: %s; a baseline of %g s or more "
                "(thresholds.baseline_seconds) sees them in one window", self.name, b.label,
                names(curable), then, need)
        inherent = th.unseen & ~curable
        if inherent.any():
            say("%s, %s: %s scatter more on the healthy gear than the defects the model "
                "predicts lift them: %s", self.name, b.label, names(inherent), then)

    @property
    def learning(self) -> bool:
        """True while no bin of this channel is armed."""
        return not self.model and len(self.baselines) == 0

    def _may_learn(self, key: Key) -> bool:
        return self.learn_mode == "auto" or key in self._allowed

    def learn(self, label: str | None = None) -> str | None:
        """Learn bin ``label`` (default: the bin the rig is in now) from its next windows,
        replacing a baseline it has; returns the bin's label, None when there is no bin now.
        """
        b = self._bin(label)
        if b is None:
            return None
        self._allowed.add(b.key)
        self._refused.pop(b.key, None)
        self._learners.pop(b.key, None)
        if self.baselines.forget(b.key):
            self._cache.pop(b.key, None)
            self._save_baselines()
        log.info("%s: learning %s on command", self.name, b.label)
        return b.label

    def forget(self, label: str | None = None) -> int:
        """Drop the baseline of bin ``label`` (every bin when None); returns how many."""
        key = None if label is None else self._bin(label).key
        n = self.baselines.forget(key)
        self._cache.clear() if key is None else self._cache.pop(key, None)
        if n:
            self._save_baselines()
            log.info("%s: forgot the baseline of %s", self.name, label or "every bin")
        return n

    def _bin(self, label: str | None) -> Bin | None:
        if label is None:
            point = self.operating.latest
            regime = self.operating.regime(point.t if point else 0.0)
            return regime.bin
        known = [self.operating.bins.bin(k)
                 for k in {*self.baselines.baselines, *self._learners, *self._allowed}]
        for b in known:
            if b.label == label:
                return b
        raise ConfigError(f"channel {self.name!r} has no bin {label!r}; its bins are "
                          f"{', '.join(sorted(b.label for b in known)) or 'none'}", key="bin")

    def _placements(self, batch: FeatureBatch) -> dict[float, Bin]:
        """The bin of each window of ``batch`` (its whole rows and its lead rows) that
        `_placed` keeps in a learned bin its operating point left; on a channel the level
        is not read from, the bin the one it is read from keeps its windows in
        (`OperatingState.held`)."""
        out = {}
        if self.model or not len(self.baselines):
            return out
        reads = (self._normalise > 0 and self._response is None
                 and bool(self.speed or self.level))
        window = self.settings["window"]
        for part in (batch, batch.lead):
            if part is None or len(part.t) == 0:
                continue
            values = None
            for i, t in enumerate(np.asarray(part.t, dtype=np.float64).tolist()):
                regime = self.operating.regime(t, window)
                b = regime.bin
                if b is not None and b.key != self._visit.key and part is batch:
                    self._visit = _Visit(b.key)  # the point entered another bin
                if (b is None or b.key in self.baselines.baselines or b.key[1] is None
                        or b.key in self._allowed):  # an operator's learn: as the level says
                    continue
                held = self.operating.held
                if not reads:
                    kept = (self.operating.bins.bin(held[1]) if held and held[0] == b.key
                            and held[1] in self.baselines.baselines else b)
                else:
                    if values is None:
                        values = np.stack([np.asarray(getattr(part, f), dtype=np.float64)
                                           for f in FEATURES], axis=-1)
                    # a lead row's window comes again as a whole row: its verdict counts then
                    kept = self._placed(b, regime.point, values[i], part is batch)
                    if part is batch and kept is not b:
                        self.operating.held = (b.key, kept.key)
                    elif part is batch and held and held[0] == b.key:
                        self.operating.held = None  # the bands now say a load change
                if kept is not b:
                    out[t] = kept
                if part is batch and kept is b:
                    self._visit.passed += 1
                elif part is batch:
                    self._visit.kept += 1
        return out

    def _placed(self, b: Bin, point: OperatingPoint, v: np.ndarray, keep: bool = True
                ) -> Bin:
        """``b``, or the learned bin at ``b``'s speed nearest in load when a band the mesh
        harmonics of the load estimate fill did not follow the level's change from there.

        A load change lifts or lowers every mesh harmonic, and each band as far as they fill
        it; a change of the band of the strongest harmonic alone (a defect in it) moves the
        mesh level the load is estimated from and leaves the other harmonics' bands as they
        were: taken for a load change, it would be learned as healthy in a bin of its own.
        Under a load change of the level's ratio ``g`` a band of power ``P`` in the learned
        bin's baseline whose harmonics hold ``H`` now holds ``P + H (1 − 1/g²)``: each band
        whose expected change of RMS is `TELLING` of its spreads or more must have moved at
        least `CONFIRMS` of it over its last `FOLLOWED` windows, and so in each of those
        windows, for the window to leave the learned bin. A gear's harmonics need not
        follow the load alike (the offline model's first one hardly does), hence the small
        share. Nor does a window leave it whose mesh harmonics moved apart from the learned
        bin's (`_apart`): a torque moves them all one way. Only the channel the level is
        read from knows ``H`` in its units. A window
        kept in the learned bin also drops what ``b`` has learned so far (`_learn`). With
        ``keep`` False the window is judged with the last ones but not counted among them
        (a lead row, which comes again whole)."""
        same = [k for k in self.baselines.baselines
                if k[0] == b.key[0] and k[1] is not None and k != b.key]
        lines = self.operating.mesh_lines(point.speed_rpm) if self.speed or self.level else []
        if not same or not lines or point.load is None or not point.load > 0:
            return b
        key = min(same, key=lambda k: abs(k[1] - b.key[1]))
        near, baseline = self.operating.bins.bin(key), self.baselines.get(key)
        shift = math.log(point.load / near.load)
        bands = self.pipeline.bands
        harmonics = np.zeros(len(bands))  # power of the mesh lines in each band
        for f, a in lines:
            harmonics += [0.5 * a * a if band.f_lo <= f < band.f_hi else 0.0 for band in bands]
        rms = baseline.median[:, RMS]
        power = np.square(rms)
        if self.settings["band_signal"] == "coefficients":  # orthonormal: a level's share
            power /= 2.0 ** np.array([band.level for band in bands])
        with np.errstate(divide="ignore", invalid="ignore"):
            expected = 0.5 * np.log(np.maximum(
                1.0 + harmonics * -np.expm1(-2.0 * shift) / power, 1e-12))
            moved = np.log(v[:, RMS] / rms)
        if self._moves is None or self._moves[0] != (b.key, key):
            moves, verdicts = deque(maxlen=FOLLOWED), deque(maxlen=FOLLOWED)
            if keep:
                self._moves = ((b.key, key), moves, verdicts)
        else:
            _, moves, verdicts = self._moves
        if not keep:
            moves, verdicts = deque(moves, FOLLOWED), deque(verdicts, FOLLOWED)
        moves.append(moved)
        moved = np.median(np.array(moves), axis=0)
        expected = np.clip(np.nan_to_num(expected), min(shift, 0.0), max(shift, 0.0))
        telling = np.isfinite(moved) & (np.abs(expected) >= TELLING * baseline.spread[:, RMS])
        followed = moved * math.copysign(1.0, shift)
        short = telling & (followed < CONFIRMS * np.abs(expected))
        apart = self._apart(key, np.array([a for _, a in lines]))
        told = telling.sum() >= 2 and short.any()
        verdicts.append(not told and apart is None)
        if all(verdicts):  # a band's scatter passing the test once does not leave the bin
            return b
        if self._kept != (b.key, key) and told:
            self._kept = (b.key, key)
            slow = int(np.argmax(np.where(short, np.abs(expected) - followed, -np.inf)))
            log.warning("%s: the mesh level moved to %s (×%.3g of %s), but %s did not "
                        "follow (RMS ×%.3g where a load change gives ×%.3g): not a load "
                        "change; judged in %s", self.name, b.label, math.exp(shift),
                        near.label, bands[slow].name, math.exp(moved[slow]),
                        math.exp(expected[slow]), near.label)
        elif self._kept != (b.key, key) and apart is not None:
            self._kept = (b.key, key)
            log.warning("%s: the mesh level moved to %s (×%.3g of %s), but its harmonics "
                        "moved apart (%s): not a load change; judged in %s", self.name,
                        b.label, math.exp(shift), near.label, apart, near.label)
        return near

    def _apart(self, key: Key, amps: np.ndarray) -> str | None:
        """How the mesh harmonics ``amps`` moved apart from those of learned bin ``key``
        (``"1st ×1.76, 3rd ×0.11"``), one up and another down by `APART` or more; None
        where they did not, or where the bin's are not known."""
        ref = self._bin_lines(key)
        if ref is None or amps.size != ref.size:
            return None
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = amps / ref
        if not np.all(np.isfinite(ratio)) or not (ratio.max() >= APART
                                                   and ratio.min() <= 1.0 / APART):
            return None
        up, down = int(np.argmax(ratio)), int(np.argmin(ratio))
        order = ("1st", "2nd", "3rd") + tuple(f"{h}th" for h in range(4, 51))
        return f"{order[up]} ×{ratio[up]:.3g}, {order[down]} ×{ratio[down]:.3g}"

    @property
    def _spectrum_lines(self) -> bool:
        """The lines a load change moves are the spectrum's (`_window_lines`): its speed is
        followed by them, and its windows are judged over their bands' common factor."""
        return (self._normalise > 0 and self._response is None
                and isinstance(self.operating.tracker, SpectrumSpeed))

    def _window_lines(self, t: float, point: OperatingPoint) -> list[float]:
        """The lines a load change moves, in the window ending at ``t``: how far the
        spectrum's lines stand above its floor (a ratio, `_spectrum_lines`), or the mesh
        harmonics' amplitudes where the load is read from them (on the channel they are
        read from); none where neither is known."""
        if self._spectrum_lines:
            f = self.operating.line_factor(t, self.settings["window"])
            return [] if f is None else [math.exp(f)]
        if self.speed or self.level:
            return [a for _, a in self.operating.mesh_lines(point.speed_rpm)]
        return []

    def _see_lines(self, b: Bin, t: float, point: OperatingPoint) -> None:
        """Note the lines of a window ending at ``t`` in bin ``b`` (learned or learning), up
        to `LINES_SEEN` windows (`RATIO_SEEN` of the spectrum's): what `_apart` and
        `_line_shift` compare a window of it with. Over a bin's first windows, not its
        latest: a defect that grows within the bin must not become its reference. Their
        median is kept with the bin's baseline, so a restart does not take them again from
        what the gear has become since."""
        seen = self._lines.setdefault(b.key, [])
        if len(seen) >= self._seen_enough:
            return
        baseline = self.baselines.get(b.key)
        if baseline is not None and baseline.lines is not None:
            return
        amps = self._window_lines(t, point)
        if amps and (not seen or len(amps) == seen[0].size):
            seen.append(np.array(amps))
        if baseline is not None and len(seen) == self._seen_enough:  # learned before that
            self.baselines.add(dataclasses.replace(baseline, lines=self._bin_lines(b.key)))
            self._save_baselines()

    @property
    def _seen_enough(self) -> int:
        """The windows a bin's lines are taken over."""
        return RATIO_SEEN if self._spectrum_lines else LINES_SEEN

    def _bin_lines(self, key: Key) -> np.ndarray | None:
        """The lines of bin ``key`` (`_window_lines`) as its baseline keeps them, or the
        median of its first `LINES_SEEN` (`RATIO_SEEN`) windows; None before that many."""
        baseline = self.baselines.get(key)
        if baseline is not None and baseline.lines is not None:
            return baseline.lines
        seen = self._lines.get(key, [])
        return np.median(np.array(seen), axis=0) if len(seen) >= self._seen_enough else None

    def _line_shift(self, b: Bin, t: float) -> float | None:
        """Log of how far the spectrum's lines moved above its floor in the window ending
        at ``t`` against bin ``b``'s first windows (`Context.lines`); None where either is
        not known."""
        ref = self._bin_lines(b.key) if self._spectrum_lines else None
        if ref is None:
            return None
        f = self.operating.line_factor(t, self.settings["window"])
        return None if f is None else f - math.log(ref[0])

    def _learn(self, batch: FeatureBatch, placed: dict[float, Bin]) -> dict[Key, float]:
        """Feed the whole rows of ``batch`` to the learners of their bins (but those
        ``placed`` in a learned bin, which drop what their point's bin has learned so far,
        and those of a bin whose visit `_placed` kept more of than it let through); return
        the bins that finished, with the stream time of the window that finished them."""
        done = {}
        if self.model or len(batch.t) == 0:
            return done
        values = None  # (n, n_bands, 3), once a window is to be learned from
        s = self.settings
        window = self.settings["window"]
        for i, t in enumerate(np.asarray(batch.t, dtype=np.float64).tolist()):
            regime = self.operating.regime(t, window)
            b = regime.bin
            if b is not None and t in placed:
                # the bands said the point's move was no load change: what the bin has
                # learned so far came from windows a band's scatter let through
                self._learners.pop(b.key, None)
                continue
            if b is not None and regime.point is not None and (
                    b.key in self.baselines.baselines or b.key in self._learners):
                self._see_lines(b, t, regime.point)
            if (b is not None and self._visit.key == b.key and self._visit.refused
                    and b.key not in self._allowed):
                continue
            if (b is None or b.key in self.baselines.baselines
                    or b.key in self._refused or not self._may_learn(b.key)):
                continue
            if values is None:
                values = np.stack([np.asarray(getattr(batch, f), dtype=np.float64)
                                   for f in FEATURES], axis=-1)
            ln = self._learners.get(b.key)
            if ln is None:
                ln = self._learners[b.key] = BaselineLearner(
                    self.name, self.spec.fs, s["levels"], s["band_signal"], s["window"],
                    s["hop"], self.seconds, key=b.key, label=b.label,
                    normalise=self._normalise > 0 and self._response is None,
                    names=self._names)
            if ln.push_rows(np.array([t]), values[i:i + 1]):
                baseline = ln.result()
                del self._learners[b.key]
                commanded = b.key in self._allowed
                self._allowed.discard(b.key)
                why = None if commanded else (self._disagreement(baseline)
                                              or self._between_visits(ln))
                if why is not None:
                    self._refuse(b, t, why)
                    continue
                baseline = dataclasses.replace(baseline, lines=self._bin_lines(b.key))
                self.baselines.add(baseline)
                self._normalise_by(baseline)
                self._cache.pop(b.key, None)
                self._save_baselines()
                done[b.key] = t
                log.info("%s: baseline of %s learned over %.1f s, saved to %s", self.name,
                         b.label, baseline.seconds, self.baseline_path)
        return done

    def _disagreement(self, baseline: Baseline) -> str | None:
        """Why a bin's new baseline disagrees with the bins learned before, or None."""
        learned = list(self.baselines.baselines.values())
        ref = nearest(baseline.key, learned)
        if ref is None:
            return None
        expected = None
        if self.profile is not None:
            ch = self.profile.channel(self.settings["profile_channel"] or self.name)
            if ch.grid is not None:
                new, old = (self.operating.bins.bin(k) for k in (baseline.key, ref.key))
                with np.errstate(divide="ignore", invalid="ignore"):
                    expected = (ch.healthy_array(new.speed_rpm, new.torque)
                                / ch.healthy_array(old.speed_rpm, old.torque))
        return disagreement(baseline, learned, expected)

    def _between_visits(self, learner: BaselineLearner) -> str | None:
        """Why a bin learned across visits disagrees with itself (`between_visits`), or
        None."""
        parts = learner.visits(VISIT_GAP, VISIT_WINDOWS)
        if parts is None:
            return None
        why = between_visits(*parts)
        return None if why is None else f"the visit from {parts[1].t_start:.1f} s: {why}"

    def _refuse(self, b: Bin, t: float, why: str) -> None:
        self._refused[b.key] = why
        point = self.operating.regime(t, self.settings["window"]).point
        reason = (f"baseline of {b.label} refused: {why}; if the gear is healthy there, "
                  f"command the learn of this bin")
        log.warning("%s: %s", self.name, reason)
        self._notices.append(self.detector.notice(self.name, t, reason, point))

    def unlearned(self, b: Bin, point: OperatingPoint | None = None) -> str:
        """How a bin not learned lies from the learned ones: ``"unlearned: load about ×1.3
        of the learned bins"`` where the load is estimated from the mesh line (the load of
        ``point``, else the bin's centre, against the nearest learned bin's centre), else
        ``"unlearned"``; with the reason where its baseline was refused."""
        text = "unlearned"
        learned = [self.operating.bins.bin(k) for k in self.baselines.baselines]
        loads = [c.load for c in learned if c.load is not None]
        load = point.load if point is not None and point.load is not None else b.load
        if self.operating.estimated_load and load is not None and loads:
            near = min(loads, key=lambda v: abs(np.log(load / v)))
            text += f": load about ×{load / near:.2g} of the learned bins"
        if b.key in self._refused:
            text += f" (baseline refused: {self._refused[b.key]})"
        return text

    def drop_learning(self) -> list[BaselineLearner]:
        """Drop the learning of every bin not yet finished (a replayed recording ended: a
        baseline is learned within one recording); returns the learners dropped."""
        dropped = list(self._learners.values())
        self._learners.clear()
        return dropped

    def _context(self, just_learned: dict[Key, float], placed: dict[float, Bin]):
        window = self.settings["window"]

        def context(t: float) -> Context:
            regime = self.operating.regime(t, window)
            b = regime.bin
            if b is None:
                return Context(None, "transient", regime.point, 0.0)
            if t in placed:  # judged in the learned bin it did not leave (`_placed`)
                b = placed[t]
                regime = dataclasses.replace(
                    regime, point=dataclasses.replace(regime.point, bin=b.label))
            th = self.thresholds_for(b)
            if th is not None and t > just_learned.get(b.key, -np.inf):
                if self.judged is not None:
                    self.judged.append(t)
                return Context(th, "armed", regime.point, 1.0, lines=self._line_shift(b, t))
            note = self.unlearned(b, regime.point) if th is None and len(self.baselines) else ""
            ln = self._learners.get(b.key)
            if th is not None or ln is not None or (
                    self._may_learn(b.key) and b.key not in self._refused):
                return Context(None, "learning", regime.point,
                               1.0 if th is not None else ln.progress if ln else 0.0, note)
            return Context(None, "waiting", regime.point, 0.0, note)
        return context

    # -- blocks -------------------------------------------------------------------------------

    @property
    def due(self) -> float:
        """Stream time, s, before which a block gives the detector nothing new to judge: no
        feature row (`ChannelPipeline.next_row_at`), and the oldest waiting batch not yet
        judgeable (its operating point known `OperatingState.margin` past it). A real-time
        source's blocks may wait for it and go through as one (`monitor.runtime.rig.merge`).
        """
        due = self.pipeline.next_row_at
        if self._waiting:
            batch, _, t0 = self._waiting[0]
            due = min(due, _last_end(batch, t0) + self.operating.margin)
        return due

    def process(self, block: Block, health: str | None = None) -> ChannelResult:
        """Judge, transform and evaluate one block of this channel.

        ``health``: the block's health when the caller judged it already, block by block, for
        blocks it merged into this one (`monitor.runtime.rig.merge`).
        """
        if health is None:
            health = self.health.update(block.samples, block.t0, block.new_segment)
        points = (self.operating.feed(block.samples, block.t0, block.new_segment)
                  if self.speed else [])
        if self.level:
            self.operating.feed_level(block.samples, block.t0, block.new_segment)
        if block.n_nonfinite:
            # Nothing is invented for the lost samples: the pipeline skips the block and
            # starts a new segment at the next clean one.
            self._restart = True
            batch = self.pipeline.push(np.empty(0), block.t0, new_segment=True)
        else:
            batch = self.pipeline.push(block.samples, block.t0,
                                       new_segment=block.new_segment or self._restart)
            self._restart = False
        result = ChannelResult(batch, health=health, points=points)
        if (health == self._health == "ok" and not self._waiting and not len(batch.t)
                and batch.lead is None):
            return result  # no window, no change of health: nothing for the detector
        self._health = health
        self._waiting.append((batch, health, block.t0))
        result.alarms = self._judge(self.operating.covered - self.operating.margin)
        armed = self.detector.thresholds(self.name)
        if armed is not None and armed is not self._armed:
            self._armed = result.armed = armed
        return result

    def _judge(self, until: float) -> list[Alarm]:
        """Learn from and judge, in order, the waiting batches whose windows end by ``until``
        (or that waited so long the operating point's source must have stalled)."""
        alarms = []
        while self._waiting:
            batch, health, t0 = self._waiting[0]
            last = _last_end(batch, t0)
            newest = self._waiting[-1][2]
            if last > until and newest - t0 < self.operating.stale + self.operating.margin:
                break
            self._waiting.pop(0)
            placed = self._placements(batch) if health == "ok" else {}
            learned = self._learn(batch, placed) if health == "ok" else {}
            alarms += self._notices
            self._notices = []
            alarms += self.detector.update(self.name, batch, health, t=t0,
                                           context=self._context(learned, placed))
        return alarms

    def flush(self) -> list[Alarm]:
        """Judge every waiting batch with what is known of the operating point (the stream
        ended)."""
        return self._judge(np.inf)

    def report_smear(self) -> None:
        """An order channel whose angle smeared many of its TSAs says so (the monitor
        closes)."""
        tracker = None if self.order is None else self.order.tracker
        if tracker is not None and tracker.smeared > SMEARED_NOTICE * tracker.tsas:
            log.warning("%s: %d of its %d TSAs (%.0f %%) measured nothing: the shaft angle "
                        "wandered over their revolutions (a tachometer channel gives a "
                        "steadier angle than a mesh phase)", self.name, tracker.smeared,
                        tracker.tsas, 100.0 * tracker.smeared / tracker.tsas)


def _last_end(batch: FeatureBatch, t0: float) -> float:
    """Stream time of the last window end a waiting batch holds, s (its block's start when it
    holds none: a change of health only)."""
    ends = np.concatenate([batch.t, batch.lead.t if batch.lead is not None else []])
    return float(ends.max()) if ends.size else t0
