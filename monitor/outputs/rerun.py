"""rerun output: signals, band signals, features with thresholds, alarms and channel states.

Entity paths, for each channel ``<ch>``, all on the timeline ``time`` (stream time, s):

- ``<ch>/signal`` — the raw signal (`rerun.RecordingStream.send_columns`);
- ``<ch>/bands/<band>`` — each band signal;
- ``<ch>/features/<band>`` — three series: Peak, Peak-to-Peak, RMS of the window ending at t;
- ``<ch>/features/<band>/limits`` — the alert and danger limits of the monitored features
  of that band (``"<feature> alert"``, ``"<feature> danger"``), once thresholds are set;
- ``<ch>/alarms`` — every alarm as a text log entry (WARN alert, ERROR danger, CRITICAL
  sensor fault, INFO back to normal), with the way the feature moved, the test that judged it,
  its ratio to the baseline and the operating bin;
- ``<ch>/state/level`` (0 normal … 3 sensor fault), ``<ch>/state/dropped_samples`` and
  ``<ch>/state/progress`` (fraction of the bin's baseline learned);
- ``<ch>/state/mode`` — the channel's mode and bin as text (``"learning at 1100 rpm (0 %)"``),
  each time they change;
- ``operating/speed_rpm`` and ``operating/load`` — the rig's operating point;
- ``operating/bin`` — its bin, whether it is steady and where the speed comes from, as text,
  each time they change.

A blueprint lays out one tab per channel (signal, bands, a grid with one plot per band's
features and limits, the state beside the alarm log and the mode) and one for the operating
point. It is sent again with the next states (once a second) after channels' bands become
known.

Signals faster than ``signal_rate`` are reduced to the minimum and maximum of each group of
samples, so peaks stay visible at a bounded cost (the paper's VS and AE channels with their
bands are 19 signals: about 1 MB/s of recording at the default 2000 points/s each; set
``bands = false`` for long runs); features are sent in batches of
``batch_seconds`` of stream time, and of ten windows a second of it for a slower channel (an
order channel's TSA rows): each send costs the recorder a call per band. Sinks: an ``.rrd``
file, a spawned viewer and/or a gRPC server that a viewer connects to, bound to 127.0.0.1
unless ``bind`` says otherwise. The native viewer needs a desktop (on Linux ``DISPLAY`` or
``WAYLAND_DISPLAY``); without one ``spawn``
refuses to start, ``serve`` lets a viewer elsewhere connect (``rerun --connect
rerun+http://127.0.0.1:<port>/proxy``, over an SSH tunnel from another host), and
``serve_web`` adds rerun's web viewer, served over HTTP on ``web_port``, so that a browser is
all it takes (`monitor.outputs.viewer.WebViewer`).

By default (``process = true``) the recording is made by a process of its own
(`monitor.outputs.recorder`): the rerun SDK's encoding, mostly Python, then runs beside the
channels' work instead of taking turns with it for the interpreter's lock; the monitor's side
only reduces signals to their envelopes and sends the calls down a pipe. ``process = false``
records in the monitor's own process.

Every ``rotate`` seconds of stream time the recording is closed and a new one starts, in the
next file (``run.rrd``, then ``run-1.rrd``, ``run-2.rrd`` …), each with its layout: the rerun
SDK holds on to memory in proportion to what one recording has logged (rerun-io/rerun#12623),
so a monitor that runs for weeks must not keep one recording open.
"""

from __future__ import annotations

import functools
import logging
import math
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from monitor import portable
from monitor.dsp.bands import band_names
from monitor.dsp.pipeline import BandSignals
from monitor.errors import ConfigError, GearwatchError
from monitor.events import FEATURES, Alarm, ChannelState, Level, OperatingPoint
from monitor.net import check_bind, port_in_use, url_host
from monitor.schema import Field

from .base import Output, OutputContext, OutputError
from .envelope import NOGIL_SAMPLES, envelopes, envelopes_held
from .recorder import RecorderProcess
from .viewer import WebViewer

log = logging.getLogger(__name__)

_TEXT_LEVEL = {
    "normal": rr.TextLogLevel.INFO,
    "alert": rr.TextLogLevel.WARN,
    "danger": rr.TextLogLevel.ERROR,
    "sensor_fault": rr.TextLogLevel.CRITICAL,
}
_ALERT, _DANGER = (255, 165, 0), (220, 30, 30)
TIMELINE = "time"
_ONE = np.ones(1)  # a raw signal's scale
#: What rerun accepts as a memory limit: bytes with a unit, or a share of the system's memory.
_MEMORY_LIMIT = re.compile(
    r"\s*(\d+(\.\d+)?\s*(B|kB|KiB|MB|MiB|GB|GiB|TB|TiB)|(?P<percent>\d+(\.\d+)?)%)\s*"
)
_SCALARS = rr.Scalars.descriptor_scalars()


def _index(t: np.ndarray) -> list[rr.TimeColumn]:
    """`rerun.RecordingStream.send_columns`' index of stream times ``t``, s."""
    return [rr.TimeColumn(TIMELINE, duration=np.round(t * 1e9).astype(np.int64).view(
        "timedelta64[ns]"))]


def _scalars(values: np.ndarray) -> list[rr.ComponentColumn]:
    """`rerun.RecordingStream.send_columns`' column of Scalars rows ``values``, (n,) or
    (n, k): what `rr.Scalars.columns` makes, built directly, in half its Python (the recorder
    sends some 900 a second at 16 + 16 channels)."""
    width = 1 if values.ndim == 1 else values.shape[1]
    return [rr.ComponentColumn(_SCALARS, rr.components.ScalarBatch(values.ravel()),
                               offsets=np.arange(0, values.size + 1, width, dtype=np.int32))]


def _recorded(method):
    """A method that the recording's process runs, when it has one (``process = true``);
    True there once it is on its way (an alarm), False once the process has ended."""

    @functools.wraps(method)
    def call(self, *args):
        if self._recorder is None:
            return method(self, *args)
        return self._recorder.send(method.__name__, args)

    return call


#: Feature windows a batch holds per second of ``batch_seconds``, at least.
WINDOWS_PER_SECOND = 10


class RerunOutput(Output):
    """A rerun recording of everything the monitor sees and decides.

    Parameters
    ----------
    name : str
    context : OutputContext
    **options
        See `SPEC`; at least one of ``path``, ``spawn`` and ``serve``.
    """

    kind = "rerun"
    SPEC = {
        "path": Field((str, type(None)), default=None, doc="write an .rrd recording here"),
        "spawn": Field(bool, default=False, doc="start a rerun viewer and stream to it"),
        "serve": Field(
            bool,
            default=False,
            doc="serve the recording over gRPC on 127.0.0.1 for viewers to connect",
        ),
        "serve_web": Field(
            bool, default=False,
            doc="serve the gRPC server and rerun's web viewer for browsers (on web_port)",
        ),
        "port": Field(
            int,
            default=9876,
            minimum=1,
            maximum=65535,
            doc="port of the spawned viewer or of the gRPC server",
        ),
        "web_port": Field(int, default=9090, minimum=1, maximum=65535,
                          doc="port of the web viewer's HTTP server"),
        "bind": Field(str, default="127.0.0.1",
                      doc="IP address the gRPC and web servers listen on"),
        "memory_limit": Field(
            str,
            default="1GiB",
            doc="data the gRPC server keeps for late viewers: bytes with a unit (B, kB, KiB, "
            "MB, MiB, GB, GiB, TB, TiB) or a share of the memory ('25%')",
        ),
        "application_id": Field(str, default="gearwatch", doc="rerun application id"),
        "signals": Field(bool, default=True, doc="log the raw signals"),
        "bands": Field(bool, default=True, doc="log the band signals"),
        "signal_rate": Field(
            float,
            default=2000.0,
            minimum=1.0,
            doc="most points per second logged per signal, Hz (about 25 bytes each in the .rrd)",
        ),
        "batch_seconds": Field(
            float, default=1.0, minimum=0.0,
            doc="stream time of signals and features sent together, s (and at least ten "
                "feature windows a second of it)",
        ),
        "rotate": Field(
            float, default=3600.0, minimum=0.0,
            doc="stream time per recording, s, then the next file starts; 0: one recording",
        ),
        "process": Field(
            bool, default=True,
            doc="record in a process of its own, beside the channels' work instead of "
            "between it",
        ),
    }

    def __init__(self, name: str, context: OutputContext, **options):
        super().__init__(name, context, **options)
        o = self.options
        if o["path"] is None and not (o["spawn"] or o["serve"] or o["serve_web"]):
            raise ConfigError("a rerun output needs a sink: set 'path', 'spawn', 'serve' or "
                              "'serve_web'", self.file, self.key)
        if o["spawn"] and (o["serve"] or o["serve_web"]):
            raise ConfigError(
                f"'spawn' and '{'serve' if o['serve'] else 'serve_web'}' both use 'port'; "
                "choose one", self.file, self.key
            )
        try:
            self.loopback = check_bind(o["bind"])
        except ValueError:
            raise ConfigError(f"expected an IP address such as '127.0.0.1', got {o['bind']!r}",
                              self.file, f"{self.key}.bind") from None
        limit = _MEMORY_LIMIT.fullmatch(o["memory_limit"])
        if limit is None or (limit["percent"] and float(limit["percent"]) > 100):
            raise ConfigError(
                f"expected {self.SPEC['memory_limit'].doc}, got {o['memory_limit']!r}",
                self.file, f"{self.key}.memory_limit")
        if not o["application_id"]:
            raise ConfigError("expected a name, got ''", self.file, f"{self.key}.application_id")
        self.rec: rr.RecordingStream | None = None
        self._recorder: RecorderProcess | None = None  # the recording's process, if it has one
        self.url: str | None = None  # of the gRPC server, for viewers
        self.web: WebViewer | None = None  # its page is ``self.web.url``
        self._bands: dict[str, tuple[str, ...]] = {}
        self._layout_stale = False  # bands declared since the layout was last sent
        self._limits: dict[str, tuple[list[str], np.ndarray]] = {}  # channel -> names, values
        self._pending: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}  # features unsent
        # entity path -> decimated (times, values) pieces not yet sent
        self._series_pending: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
        self._part = 0  # recordings started before the current one
        self._t_start: float | None = None  # stream time the current recording starts at
        self._modes: dict[str, tuple[str, str]] = {}  # channel -> (mode, bin) last logged
        self._operating: tuple | None = None  # (bin, steady, speed source) last logged

    # -- setup ----------------------------------------------------------------------------

    def blueprint(self) -> rrb.Blueprint:
        """One tab per channel: signal, bands, per-band features, state and alarms."""
        tabs = []
        for ch in self.context.channels:
            views: list = [rrb.TimeSeriesView(origin=f"/{ch}/signal", name=f"{ch} signal")]
            if self.options["bands"]:
                views.append(rrb.TimeSeriesView(origin=f"/{ch}/bands", name=f"{ch} bands"))
            if ch in self._bands:
                views.append(
                    rrb.Grid(
                        *[
                            rrb.TimeSeriesView(
                                origin=f"/{ch}/features/{b}", name=f"{ch} {b} features"
                            )
                            for b in self._bands[ch]
                        ]
                    )
                )
            views.append(
                rrb.Horizontal(
                    rrb.TimeSeriesView(origin=f"/{ch}/state", name=f"{ch} state"),
                    rrb.TextLogView(origin=f"/{ch}/alarms", name=f"{ch} alarms"),
                    rrb.TextLogView(origin=f"/{ch}/state/mode", name=f"{ch} mode"),
                )
            )
            tabs.append(rrb.Vertical(*views, name=ch))
        tabs.append(
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/operating/speed_rpm", name="speed, rpm"),
                rrb.TimeSeriesView(origin="/operating/load", name="load"),
                rrb.TextLogView(origin="/operating/bin", name="operating bin"),
                name="operating",
            )
        )
        return rrb.Blueprint(rrb.Tabs(*tabs), collapse_panels=True)

    def open(self) -> RerunOutput:
        if self.rec is not None or self._recorder is not None:
            return self
        o = self.options
        if o["spawn"]:
            self._spawn()
        if o["serve"] or o["serve_web"]:
            self.url = f"rerun+http://{url_host(o['bind'])}:{o['port']}/proxy"
            if not self.loopback:
                log.warning("rerun output %s listens on %s: any host that reaches port %d%s "
                            "sees every signal, band and alarm, without a login", self.name,
                            o["bind"], o["port"], f" or {o['web_port']}" if o["serve_web"]
                            else "")
        if o["serve_web"] and port_in_use(o["bind"], o["web_port"]):
            raise OutputError(f"{self.key}.web_port: {o['bind']}:{o['web_port']} is in use; "
                              "choose another port")
        self._part, self._t_start = 0, None
        if o["process"]:
            self._recorder = RecorderProcess(self.name, self.key, self.context, o, self.url)
        else:
            self._start(o["path"])
        if o["serve_web"]:
            try:
                self.web = WebViewer(self.url, o["bind"], o["web_port"])
            except GearwatchError as exc:
                self._stop_recording()
                raise OutputError(f"{self.key}: {exc}") from None
            log.info("rerun output %s: open %s in a browser", self.name, self.web.url)
        elif self.url:
            log.info("rerun output %s: viewers connect to %s", self.name, self.url)
        return self

    def _spawn(self) -> None:
        """Start a native viewer whose gRPC server listens on 127.0.0.1 (rerun's default is
        every interface), or raise `OutputError` with one line saying why it cannot."""
        port = self.options["port"]
        if not portable.has_desktop():
            raise OutputError(
                f"{self.key}: cannot spawn the rerun viewer: no display (DISPLAY and "
                f"WAYLAND_DISPLAY are unset); set 'serve = true' and connect a viewer to "
                f"rerun+http://127.0.0.1:{port}/proxy, or write a 'path'"
            )
        try:
            rr.Viewer.spawn(port=port, server_memory_limit=self.options["memory_limit"],
                            detach_process=True, extra_args=["--bind", "127.0.0.1"])
        except Exception as exc:  # rerun raises plain exceptions for a viewer that fails
            raise OutputError(
                f"{self.key}: the rerun viewer did not start on 127.0.0.1:{port} ({exc}; its "
                f"own messages say why)"
            ) from None
        self.url = f"rerun+http://127.0.0.1:{port}/proxy"

    def _start(self, path: str | None) -> None:
        """Open a recording on every sink (``path`` for the file), with its layout and the
        series styles already declared."""
        o = self.options
        rec = rr.RecordingStream(o["application_id"])
        sinks = []
        if path is not None:
            try:
                Path(path).parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise OutputError(f"{self.key}: cannot write {path}: {exc.strerror}") from None
            sinks.append(rr.FileSink(path))
        if o["serve"] or o["serve_web"]:
            cors = [] if self.loopback else [f"http://{url_host(o['bind'])}:{o['web_port']}"]
            sinks.append(
                rr.GrpcServerSink(
                    bind_ip=o["bind"], port=o["port"], server_memory_limit=o["memory_limit"],
                    cors_allow_origin=cors,
                )
            )
        if o["spawn"]:
            sinks.append(rr.GrpcSink(self.url))
        try:
            rec.set_sinks(*sinks, default_blueprint=self.blueprint())
            self._layout_stale = False
        except Exception as exc:
            raise OutputError(f"{self.key}: cannot open the rerun sink: {exc}") from None
        self.rec = rec
        for ch in self.context.channels:
            rec.log(f"{ch}/state/level", rr.SeriesLines(names="level"), static=True)
            rec.log(f"{ch}/state/progress", rr.SeriesLines(names="learned"), static=True)
        rec.log("operating/speed_rpm", rr.SeriesLines(names="speed, rpm"), static=True)
        rec.log("operating/load", rr.SeriesLines(names="load"), static=True)
        # a new recording starts without text: repeat the current mode and bin in it
        self._modes.clear()
        self._operating = None
        for ch, names in self._bands.items():
            self._log_band_styles(ch, names)
        for ch, limits in self._limits.items():
            for band, (labels, _) in limits.items():
                self._log_limit_style(ch, band, labels)

    def _at(self, t: float) -> None:
        """Note stream time ``t``; past ``rotate`` s of this recording, start the next."""
        if self._t_start is None:
            self._t_start = t
        elif self.options["rotate"] and t - self._t_start >= self.options["rotate"]:
            self._end()
            self._part += 1
            self._t_start = t
            path = self.options["path"]
            if path is not None:
                p = Path(path)
                path = str(p.with_name(f"{p.stem}-{self._part}{p.suffix}"))
            self._start(path)
            log.info("rerun output %s: recording %d%s", self.name, self._part,
                     f" in {path}" if path else "")

    # -- signals --------------------------------------------------------------------------

    def prepare(self) -> None:
        x, bounds, ones = np.zeros(8), np.array([0, 4, 8]), np.ones(2)
        for kernel in (envelopes, envelopes_held):
            kernel(x, bounds, ones, ones, ones, np.array([4, 1]))

    def _log_series(self, paths: list[str], samples: np.ndarray, bounds: np.ndarray,
                    scales: np.ndarray, t0: np.ndarray, fs: np.ndarray) -> None:
        """Log signals laid out as `envelopes` takes them, one per path, as logged."""
        factors = np.ceil(2.0 * fs / self.options["signal_rate"]).astype(np.int64)
        kernel = envelopes if samples.size >= NOGIL_SAMPLES else envelopes_held
        times, values, ends = kernel(samples, bounds, scales, t0, fs, factors)
        # three arrays cross to the recorder, not two per signal: each costs its pickling
        self._add_series(paths, ends.tolist(), times, values)

    @_recorded
    def _add_series(self, paths: list[str], ends: list[int], times: np.ndarray,
                    values: np.ndarray) -> None:
        """Take signals as logged into the recording: ``paths[k]``'s points are
        ``times[ends[k-1]:ends[k]]`` (s) and ``values[...]``."""
        for path, a, b in zip(paths, [0, *ends[:-1]], ends, strict=True):
            if a == b:
                continue
            self._at(float(times[a]))
            # One send per batch_seconds of stream time, not per block: a 2 MHz channel with
            # its bands comes in ~100 blocks a second, and each send has a fixed cost.
            pieces = self._series_pending.setdefault(path, [])
            pieces.append((times[a:b], values[a:b]))
            if pieces[-1][0][-1] - pieces[0][0][0] >= self.options["batch_seconds"]:
                self._flush_series(path)

    def _flush_series(self, path: str) -> None:
        pieces = self._series_pending.pop(path, [])
        if pieces:
            self.rec.send_columns(path, indexes=_index(np.concatenate([p[0] for p in pieces])),
                                  columns=_scalars(np.concatenate([p[1] for p in pieces])))

    # The envelopes are taken on the monitor's side: the recorder gets what it records.
    def log_signal(self, channel: str, t0: float, fs: float, samples: np.ndarray) -> None:
        if self.options["signals"]:
            x = np.asarray(samples, dtype=np.float64)
            self._log_series([f"{channel}/signal"], x, np.array([0, x.size]), _ONE,
                             np.array([t0]), np.array([fs]))

    @property
    def takes_bands(self) -> bool:
        return self.options["bands"]

    def log_bands(self, channel: str, band_signals: BandSignals) -> None:
        if self.options["bands"] and len(band_signals):
            b = band_signals
            self._log_series([f"{channel}/bands/{band.name}" for band in b.bands], b.samples,
                             b.bounds, b.scales, b.t0, b.fs)

    # -- features, thresholds -------------------------------------------------------------

    def _declare_bands(self, channel: str, names: tuple[str, ...]) -> None:
        if self._bands.get(channel) == names:
            return
        self._bands[channel] = names
        self._log_band_styles(channel, names)
        # sent with the next states (once a second) or at the end: channels that start
        # together get one layout, not one each (each costs as much as every channel)
        self._layout_stale = True

    def _send_layout(self) -> None:
        if self._layout_stale:
            self._layout_stale = False
            self.rec.send_blueprint(self.blueprint())

    def _log_band_styles(self, channel: str, names: tuple[str, ...]) -> None:
        for b in names:
            self.rec.log(
                f"{channel}/features/{b}", rr.SeriesLines(names=list(FEATURES)), static=True
            )

    def _log_limit_style(self, channel: str, band: str, labels: list[str]) -> None:
        self.rec.log(
            f"{channel}/features/{band}/limits",
            rr.SeriesLines(
                names=labels, colors=[_ALERT if c.endswith("alert") else _DANGER for c in labels]
            ),
            static=True,
        )

    @_recorded
    def set_thresholds(self, channel: str, alert: np.ndarray, danger: np.ndarray,
                       reference: np.ndarray | None = None) -> None:
        self._flush_features(channel)
        names = band_names(len(alert) - 1)
        self._declare_bands(channel, names)
        limits = {}
        for i, band in enumerate(names):
            cols = [
                (f"{f} {kind}", float(v[i, k]))
                for k, f in enumerate(FEATURES)
                for kind, v in (("alert", alert), ("danger", danger))
                if math.isfinite(v[i, k])
            ]
            if cols:
                labels = [c for c, _ in cols]
                limits[band] = (labels, np.array([x for _, x in cols]))
                self._log_limit_style(channel, band, labels)
        self._limits[channel] = limits

    def publish_features(self, channel: str, batch) -> None:
        if len(batch.t) == 0:
            return
        self._add_features(channel, tuple(b.name for b in batch.bands), batch.t,
                           np.stack([getattr(batch, f) for f in FEATURES], axis=-1))

    @_recorded
    def _add_features(self, channel: str, bands: tuple[str, ...], t: np.ndarray,
                      values: np.ndarray) -> None:
        """Take the features ``values`` (n, n_bands, 3) of windows ending at ``t`` (s)."""
        self._at(float(t[0]))
        self._declare_bands(channel, bands)
        pending = self._pending.setdefault(channel, [])
        pending.append((t, values))
        # a batch of batch_seconds, and of ten windows for each of its seconds where the
        # windows come slower (an order channel's TSA rows): each send costs the recorder
        # its call per band, whatever the rows it carries
        span, batch = t[-1] - pending[0][0][0], self.options["batch_seconds"]
        if span >= batch and sum(len(p[0]) for p in pending) >= WINDOWS_PER_SECOND * batch:
            self._flush_features(channel)

    def _flush_features(self, channel: str) -> None:
        batches = self._pending.pop(channel, [])
        if not batches:
            return
        t = np.concatenate([t for t, _ in batches])
        index = _index(t)
        values = np.concatenate([v for _, v in batches])  # (n, n_bands, 3)
        limits = self._limits.get(channel, {})
        for i, band in enumerate(self._bands[channel]):
            self.rec.send_columns(f"{channel}/features/{band}", indexes=index,
                                  columns=_scalars(values[:, i, :]))
            if band in limits:
                self.rec.send_columns(f"{channel}/features/{band}/limits", indexes=index,
                                      columns=_scalars(np.tile(limits[band][1], (len(t), 1))))

    # -- alarms, states -------------------------------------------------------------------

    @_recorded
    def publish_alarm(self, alarm: Alarm) -> bool:
        self._at(alarm.t)
        self.rec.set_time(TIMELINE, duration=alarm.t)
        self.rec.log(f"{alarm.channel}/alarms",
                     rr.TextLog(alarm_text(alarm), level=_TEXT_LEVEL[alarm.level]))
        return True

    @_recorded
    def publish_state(self, states: Sequence[ChannelState]) -> None:
        self._send_layout()
        for s in states:
            self._at(s.t)
            self.rec.set_time(TIMELINE, duration=s.t)
            self.rec.log(f"{s.channel}/state/level", rr.Scalars(int(Level.parse(s.level))))
            self.rec.log(f"{s.channel}/state/dropped_samples", rr.Scalars(s.dropped_samples))
            self.rec.log(f"{s.channel}/state/progress", rr.Scalars(s.progress))
            self.rec.log(f"{s.channel}/state/lag", rr.Scalars(s.lag))
            if self._modes.get(s.channel) != (s.mode, s.bin):
                self._modes[s.channel] = (s.mode, s.bin)
                self.rec.log(f"{s.channel}/state/mode", rr.TextLog(s.summary))

    @_recorded
    def publish_operating(self, point: OperatingPoint) -> None:
        self._at(point.t)
        self.rec.set_time(TIMELINE, duration=point.t)
        if point.speed_rpm is not None:
            self.rec.log("operating/speed_rpm", rr.Scalars(point.speed_rpm))
        if point.load is not None:
            self.rec.log("operating/load", rr.Scalars(point.load))
        now = (point.bin, point.steady, point.speed_source)
        if self._operating != now:
            self._operating = now
            self.rec.log("operating/bin", rr.TextLog(
                f"{point.bin or 'not binned'}, {'steady' if point.steady else 'moving'}, "
                f"speed from {point.speed_source}"))

    def close(self) -> None:
        self._stop_recording()
        if self.web is not None:
            self.web.stop()
            self.web = None

    def _stop_recording(self) -> None:
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None
        elif self.rec is not None:
            self._end()

    def _end(self) -> None:
        """Send everything still batched and close the current recording."""
        self._send_layout()
        for ch in list(self._pending):
            self._flush_features(ch)
        for path in list(self._series_pending):
            self._flush_series(path)
        self.rec.flush()
        self.rec.disconnect()
        self.rec = None


def alarm_text(alarm: Alarm) -> str:
    """One line for the alarm log: ``"normal → alert: d3 rms rise 2.5 vs 2 (learned, window,
    ×1.25 at 1487 rpm)"``."""
    where = f"{alarm.band} {alarm.feature}" if alarm.band else "channel"
    text = f"{alarm.previous} → {alarm.level}: {where}"
    if alarm.direction:
        text += f" {alarm.direction}"
    if alarm.value is not None and alarm.threshold is not None:
        how = [alarm.source, alarm.test]
        if alarm.ratio is not None:
            how.append(f"×{alarm.ratio:.3g}" + (f" at {alarm.bin}" if alarm.bin else ""))
        elif alarm.bin:
            how.append(f"at {alarm.bin}")
        text += f" {alarm.value:.4g} vs {alarm.threshold:.4g} ({', '.join(filter(None, how))})"
    if alarm.reason:
        text += f" — {alarm.reason}"
    if alarm.defect:
        text += f" [likely {alarm.defect.get('case')}]"
    return text
