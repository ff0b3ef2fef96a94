"""The monitor daemon: a `monitor.runtime.rig.RigMonitor` fed by threads.

One reader thread per source opens it, retries with backoff after a failure (its channels
raise ``source_error`` meanwhile; the other sources run on) and hands blocks to each
channel's bounded queue; one worker thread per channel runs the DSP and the detector; the
main thread retries undelivered alarms, publishes channel states, feeds the systemd watchdog
and reports stalled sources. SIGTERM and SIGINT stop it cleanly, flushing every output.
"""

from __future__ import annotations

import logging
import queue
import signal
import threading
import time
from collections.abc import Callable

from drivers import Block, Source, SourceConfigError, SourceError, source_class
from monitor.errors import ConfigError
from monitor.outputs import Outputs

from .config import Config
from .rig import RigMonitor
from .sdnotify import notify, watchdog_interval

log = logging.getLogger(__name__)

_END = object()  # queue sentinel: the channel's source is finished


class Daemon:
    """A running monitor for one rig.

    Parameters
    ----------
    config : Config
    outputs : Outputs, optional
        Replaces the configured outputs (the demo brings its own).
    stall_seconds : float
        A source that delivers nothing for this long raises a sensor fault, s.
    """

    def __init__(self, config: Config, outputs: Outputs | None = None,
                 stall_seconds: float = 5.0):
        self.config = config
        self.rig = RigMonitor(config, outputs)
        self.stall_seconds = stall_seconds
        self.stop_event = threading.Event()
        self.queues = {name: queue.Queue(maxsize=ch["queue_blocks"])
                       for name, ch in config.channels.items()}
        self.specs = {}
        # Built now so that bad driver options stop the start with a clear message.
        self._sources: dict[str, Source] = {
            name: self._build_source(name, t) for name, t in config.sources.items()}
        self._threads: list[threading.Thread] = []

    def _build_source(self, name: str, table: dict) -> Source:
        try:
            return source_class(table["driver"])(**table["options"])
        except SourceConfigError as exc:
            raise ConfigError(str(exc), self.config.file, f"sources.{name}") from None
        except TypeError as exc:  # an option the driver does not take
            raise ConfigError(str(exc), self.config.file, f"sources.{name}.options") from None

    # -- threads ------------------------------------------------------------------------------

    def _read(self, name: str, table: dict) -> None:
        """Reader thread of one source: open, read, retry with backoff, until stopped."""
        wanted = [c for c, ch in self.config.channels.items() if ch["source"] == name]
        rig, wait = self.rig, 0.5
        while not self.stop_event.is_set():
            try:
                source = self._sources.get(name) or self._build_source(name, table)
                self._sources[name] = source.open()
                specs = {s.name: s for s in source.channels}
                missing = [c for c in wanted if c not in specs]
                if missing:
                    raise ConfigError(f"source {name!r} has no channel {missing[0]!r}; it has "
                                      f"{', '.join(specs)}", self.config.file,
                                      f"channels.{missing[0]}.source")
                for c in wanted:
                    self.specs[c] = specs[c]
                    rig.channel(specs[c])
                with rig.lock:
                    rig.source_errors.pop(name, None)
                feeds = {c: specs[c] for c in rig.operating_channels if c in specs}
                for block in source:
                    if self.stop_event.is_set():
                        break
                    if block.channel in self.queues:
                        self._enqueue(block, source.realtime)
                    elif block.channel in feeds:  # cheap: a tachometer's edges, a mean
                        rig.handle_operating(block, feeds[block.channel])
                    wait = 0.5
                self._close_source(name)
                break  # exhausted: a finite recording or simulation
            except (ConfigError, SourceConfigError) as exc:
                log.error("%s", exc)
                with rig.lock:
                    rig.source_errors[name] = str(exc)
                self._close_source(name)
                break
            except Exception as exc:  # noqa: BLE001 - any source failure is retried
                if not isinstance(exc, SourceError):
                    log.exception("source %s failed", name)
                with rig.lock:
                    rig.source_errors[name] = str(exc)
                for c in wanted:
                    rig.fault(c, "source_error")
                log.error("source %s: %s; retrying in %.1f s", name, exc, wait)
                self._close_source(name)
                self.stop_event.wait(wait)
                wait = min(wait * 2, 30.0)
        for c in wanted:
            self.queues[c].put(_END)

    def _close_source(self, name: str) -> None:
        source = self._sources.pop(name, None)
        if source is not None:
            try:
                source.close()
            except Exception:
                log.exception("closing source %s", name)

    def _enqueue(self, block: Block, realtime: bool) -> None:
        """Bounded hand-over to the channel's worker.

        A real-time source cannot wait: after a second without room the block is counted as
        dropped. An on-demand source (replay, simulation) waits until there is room.
        """
        q = self.queues[block.channel]
        if not realtime:
            while not self.stop_event.is_set():
                try:
                    q.put(block, timeout=0.5)
                    return
                except queue.Full:
                    continue
            return
        try:
            q.put(block, timeout=1.0)
        except queue.Full:
            with self.rig.lock:
                self.rig.stats[block.channel].dropped_samples += block.samples.size
            log.warning("%s: pipeline behind, %d samples dropped", block.channel,
                        block.samples.size)

    def _work(self, channel: str) -> None:
        """Worker thread of one channel; drains its queue before it stops."""
        q = self.queues[channel]
        while True:
            try:
                block = q.get(timeout=0.1)
            except queue.Empty:
                if self.stop_event.is_set():
                    return
                continue
            if block is _END:
                self.rig.stats[channel].ended = True
                return
            try:
                self.rig.handle(block, self.specs[channel])
            except Exception:
                log.exception("%s: block %d at t = %.3f s failed", channel, block.seq, block.t0)

    def _watch_stalls(self) -> None:
        now = time.monotonic()
        for name, st in self.rig.stats.items():
            quiet = now - st.last_block > self.stall_seconds
            if name in self.rig.monitors and quiet and not (st.stalled or st.ended):
                st.stalled = True
                log.error("%s: no samples for %.1f s", name, now - st.last_block)
                self.rig.fault(name, "source_error", st.t)

    # -- lifecycle ----------------------------------------------------------------------------

    def install_signal_handlers(self) -> None:
        """SIGTERM and SIGINT stop the daemon cleanly (call from the main thread)."""
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: self.stop_event.set())

    def run(self, until_sources_end: bool = True, state_interval: float = 1.0,
            tick: Callable[[], None] | None = None) -> int:
        """Run until stopped, or by default until every source is exhausted.

        ``tick()`` is called every ``state_interval`` s from the main thread (a live view).
        """
        rig = self.rig
        rig.outputs.open()
        try:
            readers = [threading.Thread(target=self._read, args=(n, t), name=f"source-{n}",
                                        daemon=True) for n, t in self.config.sources.items()]
            workers = [threading.Thread(target=self._work, args=(c,), name=f"channel-{c}",
                                        daemon=True) for c in self.config.channels]
            self._threads = readers + workers
            for t in self._threads:
                t.start()
            notify("READY=1")
            dog = watchdog_interval()
            last_state = last_dog = 0.0
            while not self.stop_event.wait(0.05):
                now = time.monotonic()
                with rig.lock:
                    rig.outputs.poll(now)
                if now - last_state >= state_interval:
                    rig.publish_state()
                    self._watch_stalls()
                    if tick is not None:
                        tick()
                    last_state = now
                if dog is not None and now - last_dog >= dog:
                    notify("WATCHDOG=1")
                    last_dog = now
                if until_sources_end and not any(t.is_alive() for t in workers):
                    break
        finally:
            notify("STOPPING=1")
            self.stop_event.set()
            for name in list(self._sources):
                self._close_source(name)
            for t in self._threads:
                t.join(timeout=5.0)
            rig.close()
        return 0
