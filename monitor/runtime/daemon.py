"""The monitor daemon: a `monitor.runtime.rig.RigMonitor` fed by threads.

One reader thread per source opens it, sets its channels up and hands their blocks to each
channel's bounded queue (the readers of on-demand sources, replays and simulations that give
blocks as fast as they are taken, read in turns: each holds the interpreter's lock while it
reads, and many of them waiting for it beside the workers kept the workers waiting); a pool
of worker threads, one per core by default, runs the DSP and the detector; the main thread
retries undelivered alarms, publishes channel states, feeds the systemd watchdog and watches
the sources. SIGTERM and SIGINT (and on Windows Ctrl-Break and a service stop, see
`monitor.runtime.service`) stop it cleanly, flushing every output.

Workers: a channel with blocks waiting is queued once for the pool; the worker that takes it
runs its next blocks, then queues it again behind the others if more wait. So a channel's
blocks run one at a time and in order, whatever the number of workers (its alarms come in the
same sequence), and any idle worker takes whichever channel waits longest. The DSP kernels
release the GIL (numba ``nogil``), so the workers' transforms, features and health checks run
on every core at once; the detector and the outputs, in Python, take turns. A channel of an
on-demand source is queued only once a whole run of its blocks waits (`Handover.holds_run`):
its reader fills the queue as fast as the workers empty it, and an idle worker that took a
block or two at a time paid the detector's and the outputs' work per run that many times
more.

Start-up: the sources open while the numba kernels of the pipeline and of the sources compile
(or load from numba's cache); no block flows and no stall clock runs before they are ready, so
a first run's compilation is never taken for a silent sensor.

Errors are of two kinds:

- **permanent**, found while a source opens and its channels are set up: the configuration or a
  file can never work (a missing recording, a channel the source lacks, a profile or baseline
  that does not fit the channel's rate, levels too deep for it, a window too short). The daemon
  stops and `run` raises it as a `ConfigError`: one line and exit status 2.
- **transient**: a device that does not answer, a file a following source waits for, a live
  feed that fails while running. The source's channels raise a ``sensor_fault``, it is retried
  with backoff while the other sources run on, and the log has one line per change of state
  (a traceback only for what no driver expected). A source that does not open within
  ``stall_seconds``, or delivers nothing for that long, faults its channels too.

A real-time source's lag (how late its blocks are processed, behind the wall clock) is each
channel's `monitor.runtime.rig.ChannelStats.lag`; past ``[health] max_lag`` the channel's
health is ``overload``.
"""

from __future__ import annotations

import logging
import os
import queue
import threading
import time
from collections.abc import Callable, Iterator

from drivers import Block, Source, SourceConfigError, SourceFormatError, source_class
from monitor.errors import ConfigError, GearwatchError
from monitor.outputs import Outputs
from monitor.portable import on_stop

from .config import Config
from .handover import Handover
from .rig import MERGE_SECONDS, RigMonitor, merge
from .sdnotify import notify, watchdog_interval

log = logging.getLogger(__name__)

_END = object()  # queue sentinel: the channel's source is finished
_FAULT = object()  # queue sentinel: the channel's source failed, stalled or does not open


def cores() -> int:
    """Cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def permanent(exc: BaseException, source: Source | None) -> bool:
    """Whether no retry can mend ``exc``, raised while ``source`` was opened and its channels
    set up: a configuration, or a file read on demand, that is wrong. A live source's
    malformed data (an instrument's reply, a file still being written) may come right."""
    if isinstance(exc, (ConfigError, SourceConfigError)):
        return True
    return isinstance(exc, SourceFormatError) and source is not None and not source.realtime


class Daemon:
    """A running monitor for one rig.

    Parameters
    ----------
    config : Config
    outputs : Outputs, optional
        Replaces the configured outputs (the demo brings its own).
    stall_seconds : float
        A source that does not open, or delivers nothing, for this long (once the pipeline is
        ready) raises a sensor fault on its channels, s.
    workers : int, optional
        Worker threads running the channels (at most one per channel); default: one per
        core (`cores`).
    """

    def __init__(self, config: Config, outputs: Outputs | None = None,
                 stall_seconds: float = 5.0, workers: int | None = None):
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be 1 or more, got {workers}")
        self.config = config
        self.rig = RigMonitor(config, outputs)
        self.stall_seconds = stall_seconds
        self.workers = min(len(config.channels), workers or cores())
        self.stop_event = threading.Event()
        self.ready = threading.Event()  # kernels compiled: blocks flow, stall clocks run
        self.fatal: BaseException | None = None  # what stopped the daemon; `run` raises it
        self.ended_by = "stopped"  # why `run` returned (`end_reason`)
        self.queues = {name: Handover(ch["queue_blocks"])
                       for name, ch in config.channels.items()}
        self._ready: queue.Queue[str] = queue.Queue()  # channels for the pool
        self._queued: set[str] = set()  # channels in `_ready` or at a worker now
        self._queued_lock = threading.Lock()
        self.specs = {}
        self._wanted = {name: [c for c, ch in config.channels.items() if ch["source"] == name]
                        for name in config.sources}
        self._open: set[str] = set()  # sources open and set up
        self._on_demand: set[str] = set()  # channels of the open on-demand sources
        self._dropping: set[str] = set()  # channels losing blocks now
        self._reading = threading.Lock()  # the turn of the on-demand sources' readers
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

    def _stop(self, exc: BaseException) -> None:
        """Stop the daemon for ``exc`` (the first one is raised by `run`)."""
        if self.fatal is None:
            self.fatal = exc
        self.stop_event.set()

    # -- threads ------------------------------------------------------------------------------

    def _prepare(self, sources: list[Source]) -> None:
        """Compile the kernels of the pipeline and of the sources, then start every stall
        clock."""
        start = time.monotonic()
        try:
            self.rig.prepare()
            for source in sources:
                source.prepare()
        except BaseException as exc:  # a defect, not a fault: stop and show it
            self._stop(exc)
            return
        now = time.monotonic()
        log.info("pipeline ready in %.1f s", now - start)
        for st in self.rig.stats.values():
            st.last_block = now
        self.ready.set()

    def _read(self, name: str, table: dict) -> None:
        """Reader thread of one source: open it and set its channels up, then hand blocks
        over until it is exhausted or the daemon stops; after a transient failure fault its
        channels and retry with backoff."""
        wanted = self._wanted[name]
        rig, wait, failure, set_up = self.rig, 0.5, None, False
        while not self.stop_event.is_set():
            source = None
            try:
                source = self._sources.get(name) or self._build_source(name, table)
                self._sources[name] = source.open()
                specs = self._set_up(name, source, wanted)
                set_up = True
                with rig.lock:
                    was = rig.source_errors.pop(name, None)
                if was is not None:
                    log.info("source %s: open now (was: %s)", name, was)
                failure = None
                while not self.ready.wait(0.1):
                    if self.stop_event.is_set():
                        return
                now = time.monotonic()
                for c in wanted:
                    st = rig.stats[c]
                    st.last_block, st.stalled, st.clock = now, False, None
                    st.dues.clear()
                self._open.add(name)
                if source.realtime:
                    self._on_demand.difference_update(wanted)
                else:
                    self._on_demand.update(wanted)
                feeds = {c: specs[c] for c in rig.operating_channels if c in specs}
                for block in source if source.realtime else self._in_turn(source):
                    if self.stop_event.is_set():
                        break
                    if block.channel in self.queues:
                        self._enqueue(block, source.realtime)
                    elif block.channel in feeds:  # cheap: a tachometer's edges, a mean
                        rig.handle_operating(block, feeds[block.channel])
                    wait = 0.5
                self._close_source(name)
                break  # exhausted: a finite recording or simulation
            except Exception as exc:  # noqa: BLE001 - sorted here: stop, or fault and retry
                self._close_source(name)
                if self.stop_event.is_set():  # closed under the reader by the stop: no fault
                    break
                if not set_up and permanent(exc, source):
                    where = f"sources.{name}"
                    self._stop(exc if isinstance(exc, ConfigError) else
                               ConfigError(str(exc), self.config.file, where))
                    break
                message = str(exc) or type(exc).__name__
                with rig.lock:
                    rig.source_errors[name] = message
                for c in wanted:
                    self._put(c, _FAULT)
                if message != failure:  # one line per change: not one per retry
                    log.error("source %s: %s; retrying", name, message,
                              exc_info=not isinstance(exc, GearwatchError))
                    failure = message
                self.stop_event.wait(wait)
                wait = min(wait * 2, 30.0)
        for c in wanted:
            self._put(c, _END)

    def _in_turn(self, source: Source) -> Iterator[Block]:
        """The blocks of an on-demand source, read by one such source's reader at a time:
        the others wait for the turn off the interpreter's lock, not for the lock beside the
        workers."""
        blocks = iter(source)
        while True:
            with self._reading:
                block = next(blocks, None)
            if block is None:
                return
            yield block

    def _set_up(self, name: str, source: Source, wanted: list[str]) -> dict:
        """The open source's channel specs, once every channel configured on it has its
        monitor; raises `ConfigError` when one cannot."""
        specs = {s.name: s for s in source.channels}
        missing = [c for c in wanted if c not in specs]
        if missing:
            raise ConfigError(f"source {name!r} has no channel {missing[0]!r}; it has "
                              f"{', '.join(specs)}", self.config.file,
                              f"channels.{missing[0]}.source")
        for c in wanted:
            self.specs[c] = specs[c]
            self.rig.channel(specs[c])
        return specs

    def _close_source(self, name: str) -> None:
        self._open.discard(name)
        source = self._sources.pop(name, None)
        if source is not None:
            try:
                source.close()
            except Exception:
                log.exception("closing source %s", name)

    def _put(self, channel: str, item) -> bool:
        """Queue ``item`` for the channel's worker, waiting for room; False once stopped."""
        q = self.queues[channel]
        while not self.stop_event.is_set():
            if q.put(item, timeout=0.5):
                self._wake(channel)
                return True
        return False

    def _run_seconds(self, channel: str) -> float:
        """The stream time a worker takes of the channel's blocks at once (`merge`)."""
        return MERGE_SECONDS if self.rig.mergeable(channel) else 0.0

    def _waiting(self, channel: str) -> bool:
        """Whether the channel has work for a worker.

        Once the daemon stops: anything queued. Of an on-demand source: a whole run (or a
        sentinel). Of a real-time source: a block; where its blocks merge, the blocks up to
        the stream time of the next one that gives its detectors something to judge
        (`RigMonitor.due`), at most a run. Each block alone cost the detector's and the
        outputs' work again: at 10 ms blocks, ten runs per 0.1 s feature hop instead of
        one to three."""
        q = self.queues[channel]
        if self.stop_event.is_set():
            return bool(q)
        if channel in self._on_demand:
            return q.holds_run(self._run_seconds(channel))
        seconds = self._run_seconds(channel)
        return q.holds_run(seconds, self.rig.due(channel)) if seconds else bool(q)

    def _wake(self, channel: str) -> bool:
        """Queue ``channel`` for the workers if it has work for them (`_waiting`), unless it
        is queued or at a worker already; whether it is now."""
        if channel in self._queued:  # its worker looks again when it lets it go (`_work`)
            return True
        with self._queued_lock:
            if channel not in self._queued and self._waiting(channel):
                self._queued.add(channel)
                self._ready.put(channel)
            return channel in self._queued

    def _enqueue(self, block: Block, realtime: bool) -> None:
        """Bounded hand-over to the channel's worker.

        A real-time source cannot wait: after a second without room the block is counted as
        dropped. An on-demand source (replay, simulation) waits until there is room.
        """
        st = self.rig.stats[block.channel]
        now = time.monotonic()
        if st.stalled:
            log.info("%s: samples again after %.1f s", block.channel, now - st.last_block)
        st.last_block, st.stalled = now, False
        if not realtime:
            self._put(block.channel, block)
            return
        ahead = now - block.t_end  # where this block puts stream time on the wall clock
        st.clock = ahead if st.clock is None else min(st.clock, ahead)
        st.dues.append((block.seq, st.clock + block.t_end))
        if self.queues[block.channel].put(block, timeout=1.0):
            self._wake(block.channel)
        else:
            st.dues.pop()  # the worker takes only the blocks queued before it
            with self.rig.lock:
                st.dropped_samples += block.samples.size
            if block.channel not in self._dropping:
                self._dropping.add(block.channel)
                log.warning("%s: pipeline behind, dropping blocks", block.channel)
            return
        if block.channel in self._dropping:
            self._dropping.discard(block.channel)
            log.warning("%s: pipeline caught up; %d samples dropped since start",
                        block.channel, st.dropped_samples)

    def _work(self) -> None:
        """Worker thread: run the next block of the channel that waits longest, until every
        channel has ended, or the daemon stops and nothing is left queued."""
        while True:
            try:
                channel = self._ready.get(timeout=0.1)
            except queue.Empty:
                if self.stop_event.is_set() or all(st.ended for st in self.rig.stats.values()):
                    # stopping: the blocks short of a run go too (`_waiting`)
                    if not any([self._wake(c) for c in self.queues]):
                        return
                continue
            q = self.queues[channel]
            # queued only with a block waiting, and by one worker; what else waits, up to a run
            items = q.take(self._run_seconds(channel))
            blocks = [b for b in items if isinstance(b, Block)]
            for block in merge(blocks):
                try:
                    self.rig.handle(block, self.specs[channel])
                except Exception:
                    log.exception("%s: block %d at t = %.3f s failed", channel, block.seq,
                                  block.t0)
            item = items[-1]  # a sentinel comes last: the blocks before it go first
            if item is _END:
                self.rig.end(channel)
            elif item is _FAULT:
                self.rig.fault(channel, "source_error")
            with self._queued_lock:
                again = self._waiting(channel)
                if again:
                    self._ready.put(channel)  # behind the channels that wait already
                else:
                    self._queued.discard(channel)
            if not again:  # a block put meanwhile found the channel still queued
                self._wake(channel)

    def _watch_sources(self) -> None:
        """Fault the channels of a source that has not opened, or has delivered nothing to
        them, for ``stall_seconds`` since the pipeline got ready (or it last did)."""
        if not self.ready.is_set():
            return
        now = time.monotonic()
        rig = self.rig
        with rig.lock:
            failing = set(rig.source_errors)  # faulted already; their readers retry
        for name, wanted in self._wanted.items():
            quiet = [c for c in wanted if not (rig.stats[c].stalled or rig.stats[c].ended)
                     and now - rig.stats[c].last_block > self.stall_seconds]
            if not quiet or name in failing:
                continue
            if name in self._open:
                for c in quiet:
                    log.error("%s: no samples for %.1f s", c, now - rig.stats[c].last_block)
            else:
                silent = now - min(rig.stats[c].last_block for c in quiet)
                log.error("source %s: not open after %.1f s; still trying", name, silent)
                with rig.lock:
                    rig.source_errors[name] = f"not open after {silent:.1f} s"
            for c in quiet:
                if not self.queues[c].put(_FAULT):  # blocks wait: the worker is behind
                    continue
                self._wake(c)
                rig.stats[c].stalled = True

    # -- lifecycle ----------------------------------------------------------------------------

    def install_signal_handlers(self) -> None:
        """SIGTERM, SIGINT and Ctrl-Break stop the daemon cleanly (call from the main
        thread)."""
        def stop(*_) -> None:
            self.ended_by = "stopped by a signal"
            self.stop_event.set()

        on_stop(stop)

    def end_reason(self) -> str:
        """Why the last `run` ended: every source ended (and after what, where a source's
        options set its length), or a stop signal."""
        if self.ended_by != "sources":
            return self.ended_by
        ends = []
        for name, table in self.config.sources.items():
            seconds = table["options"].get("duration")
            ends.append(f"{name} after its configured duration of {seconds:g} s"
                        if isinstance(seconds, int | float) else f"{name} at its end")
        return f"every source ended ({', '.join(ends)})"

    def run(self, until_sources_end: bool = True, state_interval: float = 1.0,
            tick: Callable[[], None] | None = None) -> int:
        """Run until stopped, or by default until every source is exhausted.

        ``tick()`` is called every ``state_interval`` s from the main thread (a live view).
        """
        rig = self.rig
        rig.outputs.open()
        try:
            # compiling holds the GIL for seconds: the main thread stays free meanwhile
            threading.Thread(target=self._prepare, args=(list(self._sources.values()),),
                             name="prepare", daemon=True).start()
            readers = [threading.Thread(target=self._read, args=(n, t), name=f"source-{n}",
                                        daemon=True) for n, t in self.config.sources.items()]
            workers = [threading.Thread(target=self._work, name=f"worker-{i}", daemon=True)
                       for i in range(self.workers)]
            self._threads = readers + workers
            for t in self._threads:
                t.start()
            dog = watchdog_interval()
            last_state = last_dog = 0.0
            told_ready = False
            while not self.stop_event.wait(0.05):
                now = time.monotonic()
                if not told_ready and self.ready.is_set():
                    notify("READY=1")
                    told_ready = True
                with rig.lock:
                    rig.outputs.poll(now)
                if now - last_state >= state_interval:
                    rig.publish_state()
                    self._watch_sources()
                    if tick is not None:
                        tick()
                    last_state = now
                if dog is not None and now - last_dog >= dog:
                    notify("WATCHDOG=1")
                    last_dog = now
                if until_sources_end and not any(t.is_alive() for t in workers):
                    self.ended_by = "sources"
                    if tick is not None:  # the last blocks may have come after its last call
                        tick()
                    break
        finally:
            notify("STOPPING=1")
            self.stop_event.set()
            for name in list(self._sources):
                self._close_source(name)
            for t in self._threads:
                t.join(timeout=5.0)
            rig.close()
        if self.fatal is not None:
            raise self.fatal
        return 0
