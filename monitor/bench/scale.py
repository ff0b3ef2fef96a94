"""Benchmark suite 'scale': how many channels one daemon keeps in real time, and what a second
worker adds.

The load is N acoustic-emission channels at 2 MHz (then 10 MHz) with as many vibration channels
at 25.6 kHz, each channel its own replay source of a shared recording (noise, then bursts of
impacts: alarms rise and clear) in 10 ms blocks, ``coefficients`` mode, thresholds learned
from the first second (model-free), every output on: a Zenoh peer on 127.0.0.1 with features,
a virtual CAN bus and a rerun recording of signals, bands and features (at 2 MHz also with
rerun recording features, alarms and states only).

- **Held in real time**: the largest N (in steps of `STEP`) whose sources, paced at real time,
  run for `RUN_SECONDS` of stream with no sample dropped and no channel more than `MAX_LAG`
  behind real time after a `WARM_UP`; as a ratio to the 16 channels of each kind the project
  promises at 2 MHz.
- **CPU at the promised load**: the cores the monitor's process and its rerun recorder
  take while 16 + 16 channels run at real time (``--quick``: 2 + 2, no target), the same
  run as the held figure's (target 0.5 cores, with the channels held).
- **Rate**: the same load replayed as fast as it is taken, in stream seconds per wall second
  (a ratio to real time, every channel together) over `RUN_SECONDS` after the same warm-up:
  a daemon's steady state, its baselines learned. With one worker on one core (the whole
  process and its rerun recorder pinned to it), one worker on two cores and two workers on
  two cores; runs alternate and repeat, and the spread is in the note.
  **Parallel efficiency** is the rate of two workers on two cores over twice that of one
  worker on one core, T1 / (2 T2): how much of a second core turns into throughput.
  **A second worker's gain** is the rate of two workers over that of one, both on two cores:
  one worker already uses part of the second core (its readers, Zenoh's threads, the
  recorder), so this ratio stays below two even for work that parallelises perfectly.
  The **serial share** P is the part of one worker's time spent outside the DSP kernels that
  release the GIL (timed around each kernel call in a run of its own with one worker): a
  second worker can multiply the rate by at most 2 / (1 + P), whatever the machine's load.
  The **machine's ceiling** is the same efficiency of the DSP pipeline alone, without the
  GIL in its way (`KERNEL_PUSH` pushes of the AE recording, one pipeline per thread), measured
  beside each alternating pair: how much of a second core this machine gives work that
  parallelises perfectly (two cores share their caches, memory bandwidth and, on a virtual
  machine, the host).

- **Fabric**: `FABRIC_RIGS` rig publishers (each the monitor's own outputs: an alarm journal
  and a Zenoh client session) send features at 10 Hz and alarms in bursts through one Zenoh
  router on 127.0.0.1 to the fleet view (`monitor.fleet`); the router is stopped and started
  again half-way. Figures: the median latency from an alarm's raise to the fleet (the alarms
  raised while the router runs; target 50 ms), and the alarms lost and shown twice (0).

Other processes on a shared machine take cores at any moment, and on a virtual machine the
hypervisor gives part of its cores' time to other machines (steal): each figure notes the CPU
other processes took meanwhile (the whole machine's busy share less the monitor's, whose CPU
includes its rerun recorder's) and the CPU stolen, in cores.
"""

from __future__ import annotations

import contextlib
import os
import random
import statistics
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import psutil
import zenoh

from monitor.bench import Result, cpu_seconds
from monitor.bench.daemon import _recording
from monitor.detection import health
from monitor.dsp import dwt, features
from monitor.dsp.bands import band_table
from monitor.dsp.features import FeatureBatch
from monitor.dsp.pipeline import ChannelPipeline
from monitor.events import Alarm
from monitor.fleet.router import router_config
from monitor.fleet.state import Fleet
from monitor.fleet.watch import Watcher, client_config
from monitor.net import free_port
from monitor.outputs import Journal, Outputs, rerun
from monitor.runtime.config import from_dict
from monitor.runtime.daemon import Daemon

SUITE = "scale"
VS_FS = 25_600.0
BLOCK_SECONDS = 0.01
RECORDING_SECONDS = 4.0  # looped: healthy for 2 s, then bursts one second on, one off
WARM_UP = 3.0  # stream s before lag counts: sources open, baselines learned
RUN_SECONDS = 12.0
MAX_LAG = 1.0  # s behind real time
TARGET = 16  # AE channels at 2 MHz, with as many VS
CPU_TARGET = 0.5  # cores that TARGET + TARGET channels held at real time may take
STEP = 2
CAN_CHANNELS = 16  # what the CAN frames number: a larger rig runs without CAN
KERNEL_PUSH = 0.2  # s of stream per push of the machine's ceiling (`_pipeline_rate`)
KERNEL_SECONDS = 2.0  # wall s of each measure of it
# Alternating pairs of runs the efficiency is the median of: one core's speed changes from
# one run to the next here (one worker on one core 0.70-1.56x real time with the same code),
# and a single pair's efficiency spread from 51 % to 121 %.
PAIRS = 5


@dataclass
class Run:
    """What one daemon run measured."""

    channels: int  # of each kind
    lag: float  # the most any channel lagged behind real time after the warm-up, s
    dropped: int  # samples
    rate: float  # stream s per wall s, every channel
    cpu: float  # the monitor's CPU s (with its rerun recorder's) per wall s
    others: float  # other processes' CPU s per wall s (cores)
    stolen: float  # CPU s per wall s the hypervisor gave other machines (cores)
    serial: float | None = None  # share of the workers' time outside GIL-free kernels

    @property
    def held(self) -> bool:
        return self.dropped == 0 and self.lag < MAX_LAG


#: The DSP kernels that release the GIL, by module: what two workers can run at once.
KERNELS = ((dwt, "_analysis"), (dwt, "_split"), (features, "_advance"),
           (health, "_run_stats"), (rerun, "envelopes"))


@contextlib.contextmanager
def _kernel_clock():
    """Wall time spent in `KERNELS` while the block runs, s (``clock[0]``)."""
    clock, saved = [0.0], [(m, n, getattr(m, n)) for m, n in KERNELS]

    def timed(kernel):
        def call(*args):
            t0 = time.perf_counter()
            try:
                return kernel(*args)
            finally:
                clock[0] += time.perf_counter() - t0
        return call

    for module, name, kernel in saved:
        setattr(module, name, timed(kernel))
    try:
        yield clock
    finally:
        for module, name, kernel in saved:
            setattr(module, name, kernel)


def _pinning() -> str:
    """How this platform puts a process on chosen cores: ``"threads"`` (Linux: the affinity is
    a thread's own), ``"process"`` (Windows and the BSDs: one mask for all its threads, through
    psutil), or ``""`` (macOS: no program chooses its CPUs)."""
    if hasattr(os, "sched_setaffinity") and os.path.isdir("/proc/self/task"):
        return "threads"
    return "process" if hasattr(psutil.Process, "cpu_affinity") else ""


UNPINNED = ("; not pinned to cores: this platform lets no program choose its CPUs, so the "
            "core counts are the runs' workers only")
"""Said in the note of every figure that a platform without `_pinning` could not pin."""


@contextlib.contextmanager
def _on_cores(k: int):
    """Every thread of this process, and the threads and processes it starts meanwhile, on
    the first ``k`` of the CPUs it may use; nothing where the platform cannot (`_pinning`)."""
    how = _pinning()
    if how == "threads":
        allowed = os.sched_getaffinity(0)

        def pin(cpus: set[int]) -> None:
            for tid in os.listdir("/proc/self/task"):
                with contextlib.suppress(OSError):  # a thread that ended meanwhile
                    os.sched_setaffinity(int(tid), cpus)
    elif how == "process":
        allowed = set(psutil.Process().cpu_affinity())

        def pin(cpus: set[int]) -> None:
            psutil.Process().cpu_affinity(sorted(cpus))
    else:
        yield
        return
    pin(set(sorted(allowed)[:k]))
    try:
        yield
    finally:
        pin(allowed)


def _pipeline_rate(ae: Path, ae_fs: float, threads: int) -> float:
    """Stream s per wall s of ``threads`` AE pipelines (9 levels, ``coefficients``), each in a
    thread of its own pushing `KERNEL_PUSH` s of the recording at ``ae`` at a time, for
    `KERNEL_SECONDS`: the DSP alone, whose kernels release the GIL."""
    x = np.load(ae).astype(np.float64)
    step = round(KERNEL_PUSH * ae_fs)
    pushes = [x[i:i + step] for i in range(0, x.size - step + 1, step)]
    pipes = [ChannelPipeline(ae_fs, levels=9, mode="coefficients") for _ in range(threads)]
    for pipe in pipes:  # its first windows and buffers before the clock starts
        pipe.push(pushes[0])
    done, start = [0] * threads, threading.Barrier(threads + 1)
    end = [0.0]

    def run(i: int) -> None:
        start.wait()
        while time.monotonic() < end[0]:
            pipes[i].push(pushes[done[i] % len(pushes)])
            done[i] += 1

    workers = [threading.Thread(target=run, args=(i,)) for i in range(threads)]
    for w in workers:
        w.start()
    t0 = time.monotonic()
    end[0] = t0 + KERNEL_SECONDS
    start.wait()
    for w in workers:
        w.join()
    return sum(done) * KERNEL_PUSH / (time.monotonic() - t0)


def _alias(path: Path, channel: str) -> Path:
    """The recording at ``path`` as channel ``channel``: a link to its samples (one copy in
    memory for every channel) with its own sidecar."""
    link = path.with_name(f"{path.stem}-{channel}{path.suffix}")
    if not link.exists():
        try:
            link.symlink_to(path.name)
        except OSError:  # Windows lets only administrators make symbolic links
            os.link(path, link)
        sidecar = Path(f"{path}.toml").read_text(encoding="utf-8")
        Path(f"{link}.toml").write_text(sidecar.replace(f'name = "{path.stem}"',
                                                        f'name = "{channel}"'),
                                        encoding="utf-8")
    return link


def _config(folder: Path, n: int, ae: Path, ae_fs: float, vs: Path, paced: bool,
            signals: bool = True) -> dict:
    sources, channels = {}, {}
    for kind, path, fs, levels in (("ae", ae, ae_fs, 9), ("vs", vs, VS_FS, 6)):
        for i in range(n):
            name = f"{kind}{i}"
            sources[name] = {"driver": "replay", "options": {
                "path": str(_alias(path, name)),
                "block_size": int(fs * BLOCK_SECONDS), "speed": 1.0 if paced else None,
                "loop": True}}
            channels[name] = {"source": name, "levels": levels, "band_signal": "coefficients"}
    outputs = {
        "zenoh": {"listen": [f"tcp/127.0.0.1:{free_port()}"]},
        "rerun": {"path": str(folder / "scale.rrd"), "signals": signals, "bands": signals},
    }
    if len(channels) <= CAN_CHANNELS:
        outputs["can"] = {"interface": "virtual", "channel": "gearwatch-bench-scale"}
    return {
        "rig": {"name": "scale", "state_dir": str(folder / f"state-{time.monotonic_ns()}")},
        "thresholds": {"profile": "baseline", "baseline_seconds": 1.0},
        "sources": sources,
        "channels": channels,
        "outputs": outputs,
    }


def _run(folder: Path, n: int, ae: Path, ae_fs: float, vs: Path, paced: bool,
         workers: int | None, seconds: float = RUN_SECONDS, signals: bool = True,
         kernels: bool = False) -> Run:
    """One daemon over ``n`` channels of each kind, its sources paced at real time or
    replayed as fast as possible (looping the recordings), measured over ``seconds`` of
    stream after the warm-up (a paced run is stopped early once it drops samples or lags far
    behind); ``signals``: rerun records the raw and band signals too; ``kernels``: time the
    kernels for `Run.serial`."""
    daemon = Daemon(from_dict(_config(folder, n, ae, ae_fs, vs, paced, signals)),
                    workers=workers)
    stats, handle = daemon.rig.stats, daemon.rig.handle
    # wall, stream, own CPU, busy CPU, stolen CPU, in `RigMonitor.handle`, in the kernels: s
    marks: list[tuple[float, ...]] = []
    lag, busy = [0.0], [0.0]  # busy: wall s in `RigMonitor.handle`, every worker

    def timed(block, spec):
        t0 = time.perf_counter()
        try:
            return handle(block, spec)
        finally:
            busy[0] += time.perf_counter() - t0

    daemon.rig.handle = timed
    with _kernel_clock() if kernels else contextlib.nullcontext([0.0]) as clock:

        def mark() -> None:
            t = psutil.cpu_times()
            marks.append((time.monotonic(), min(s.t for s in stats.values()), cpu_seconds(),
                          t.user + t.system + t.nice, getattr(t, "steal", 0.0), busy[0],
                          clock[0]))

        def tick() -> None:  # main thread, every state_interval
            slowest = min(s.t for s in stats.values())
            if not marks and slowest >= WARM_UP:
                mark()
            if paced and marks:
                lag[0] = max([lag[0], *(s.lag for s in stats.values())])
            lost = any(s.dropped_samples for s in stats.values()) or lag[0] > 3 * MAX_LAG
            if marks and (slowest >= WARM_UP + seconds or lost):
                mark()
                daemon.stop_event.set()

        daemon.run(state_interval=0.5, tick=tick)
    if len(marks) < 2:
        raise RuntimeError(f"the daemon ended before its load was measured ({n} channels)")
    (w0, t0, c0, b0, s0, h0, k0), (w1, t1, c1, b1, s1, h1, k1) = marks[0], marks[-1]
    serial = 1.0 - (k1 - k0) / (h1 - h0) if kernels else None
    return Run(n, lag[0], sum(s.dropped_samples for s in stats.values()),
               (t1 - t0) / (w1 - w0), (c1 - c0) / (w1 - w0),
               max(0.0, (b1 - b0 - (c1 - c0)) / (w1 - w0)), (s1 - s0) / (w1 - w0), serial)


def _held(folder: Path, ae: Path, ae_fs: float, vs: Path, start: int, top: int,
          seconds: float, signals: bool = True) -> tuple[Run | None, list[Run]]:
    """The largest N up to ``top`` held in real time: doubled from ``start`` until it is not,
    then bisected to `STEP`; with every run tried, in order."""
    runs: dict[int, Run] = {}

    def held(n: int) -> bool:
        if n not in runs:
            runs[n] = _run(folder, n, ae, ae_fs, vs, paced=True, workers=None, seconds=seconds,
                           signals=signals)
        return runs[n].held

    lo, hi, n = 0, top + STEP, start
    while n <= top:
        if not held(n):
            hi = n
            break
        lo, n = n, (top if n < top < 2 * n else 2 * n)
    while hi - lo > STEP:
        mid = lo + (hi - lo) // (2 * STEP) * STEP
        lo, hi = (mid, hi) if held(mid) else (lo, mid)
    if lo == 0 and start > 1 and held(1):
        lo = 1
    return runs.get(lo), list(runs.values())


def _held_result(ae_fs: float, outputs: str, n: int, tried: list[Run], seconds: float
                 ) -> Result:
    return Result(
        SUITE, f"AE channels at {ae_fs / 1e6:g} MHz (+ as many VS at 25.6 kHz) held in real "
        f"time, {outputs}", n, "channels", f"{TARGET} AE at 2 MHz", n / TARGET,
        1.0 if ae_fs == 2e6 else None,
        note=f"held: 0 dropped, lag < {MAX_LAG:g} s over {seconds:g} s after {WARM_UP:g} s; "
        f"CAN only up to {CAN_CHANNELS} channels; {_note(tried)}")


def _cpu_result(r: Run, seconds: float, quick: bool) -> Result:
    """The CPU of N + N channels at 2 MHz held at real time (the promised 16 + 16 but in
    ``quick``), in cores: the target holds with the channels held."""
    held = (f"held: lag {r.lag:.2f} s, 0 dropped" if r.held else
            f"NOT held: lag {r.lag:.2f} s, dropped {r.dropped}")
    return Result(
        SUITE, f"CPU of {r.channels} AE at 2 MHz + {r.channels} VS at real time, all outputs",
        r.cpu, "cores", "one core", r.cpu, None if quick else CPU_TARGET,
        higher_is_better=False, target_text=f"≤ {CPU_TARGET:g} cores",
        meaning="cores taken", note=f"{held} over {seconds:g} s after {WARM_UP:g} s; the "
        f"monitor's process and its rerun recorder's; others {r.others:.2f}, stolen "
        f"{r.stolen:.2f}")


def _note(runs: list[Run]) -> str:
    return "; ".join(f"N = {r.channels}: {'' if r.held else 'stopped at '}lag {r.lag:.2f} s, "
                     f"dropped {r.dropped}, {r.cpu:.2f} cores, others {r.others:.2f}, stolen "
                     f"{r.stolen:.2f}" for r in runs)


FABRIC_RIGS = 50
FEATURE_RATE = 10.0  # feature messages per rig and second
BURST = 5  # alarms per burst; a rig bursts about every 2 s
OUTAGE = 1.5  # s without a router, half-way


@dataclass
class Fabric:
    """What one load of the fabric measured."""

    rigs: int
    raised: dict[str, float] = field(default_factory=dict)  # alarm id -> raised, Unix s
    shown: list[tuple[str, float]] = field(default_factory=list)  # (id, shown at)
    features: int = 0  # feature messages sent
    outage: tuple[float, float] = (0.0, 0.0)  # router stopped; every rig seen again: Unix s
    cpu: float = 0.0  # this process's CPU s per wall s

    @property
    def lost(self) -> int:
        return len(set(self.raised) - {i for i, _ in self.shown})

    @property
    def twice(self) -> int:
        return len(self.shown) - len({i for i, _ in self.shown})

    @property
    def latencies(self) -> list[float]:
        """Raise to fleet, s, of the alarms raised while every rig reached the fleet."""
        down, up = self.outage
        return [t - self.raised[i] for i, t in self.shown
                if i in self.raised and not down <= self.raised[i] <= up]


def _band_batch(rng: random.Random, t: float) -> FeatureBatch:
    bands = band_table(25_600.0, 6)
    row = np.array([[rng.uniform(0.5, 2.0) for _ in bands]])
    return FeatureBatch(np.array([t]), row, 2 * row, 0.5 * row, bands)


def _publisher(i: int, outputs: Outputs, stop: threading.Event, fabric: Fabric,
               lock: threading.Lock) -> None:
    """One rig: features at `FEATURE_RATE`, a burst of alarms every 2 s or so (levels up and
    back on a band feature), the journal's backlog retried as the daemon does."""
    rng, rig, seq, t = random.Random(i), outputs.outputs[0].context.rig, 0, 0.0
    next_burst = time.monotonic() + rng.uniform(0.2, 2.0)
    while not stop.wait(1.0 / FEATURE_RATE):
        t += 1.0 / FEATURE_RATE
        outputs.publish_features("vs", _band_batch(rng, t))
        with lock:
            fabric.features += 1
        if time.monotonic() >= next_burst:
            for k in range(BURST):
                level, previous = ("alert", "normal") if k % 2 == 0 else ("normal", "alert")
                alarm = Alarm(id=f"{rig}/vs/{seq}", rig=rig, channel="vs", seq=seq, t=t,
                              window=0.2, level=level, previous=previous, band=f"d{k % 3 + 1}",
                              feature="peak", ratio=1.6, wall_time=time.time())
                with lock:
                    fabric.raised[alarm.id] = alarm.wall_time
                outputs.publish_alarm(alarm)
                seq += 1
            next_burst = time.monotonic() + rng.uniform(1.5, 2.5)
        outputs.poll()


def fabric(folder: Path, rigs: int = FABRIC_RIGS, seconds: float = 8.0,
           settle: float = 30.0) -> Fabric:
    """``rigs`` publishers through one router on 127.0.0.1 into a fleet view for ``seconds``,
    the router stopped for `OUTAGE` s half-way; then up to ``settle`` s for the fleet to show
    every alarm raised."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    result, lock, stop = Fabric(rigs), threading.Lock(), threading.Event()

    def shown(alarm: dict, received: float) -> None:
        with lock:
            result.shown.append((alarm["id"], received))

    router = zenoh.open(router_config([endpoint]))
    fleet = Fleet(on_alarm=shown)
    watcher = Watcher(fleet, client_config([endpoint]), poll=1.0, resync=2.0)
    outputs = [Outputs.from_config(
        {"zenoh": {"mode": "client", "connect": [endpoint], "listen": []}},
        rig=f"load-{i:02d}", channels=["vs"], journal=Journal(folder / f"load-{i:02d}.jsonl"))
        for i in range(rigs)]
    threads = []
    cpu0, wall0 = time.process_time(), time.monotonic()
    try:
        for out in outputs:
            out.open()
        deadline = time.monotonic() + settle
        while len(fleet.alive_rigs()) < rigs and time.monotonic() < deadline:
            time.sleep(0.1)
        threads = [threading.Thread(target=_publisher, args=(i, out, stop, result, lock),
                                    daemon=True) for i, out in enumerate(outputs)]
        for th in threads:
            th.start()
        time.sleep(seconds / 2)
        down = time.time()
        router.close()
        time.sleep(OUTAGE)
        router = zenoh.open(router_config([endpoint]))
        while len(fleet.alive_rigs()) < rigs and time.monotonic() < deadline + settle:
            time.sleep(0.05)
        result.outage = (down, time.time())
        time.sleep(seconds / 2)
        stop.set()
        for th in threads:
            th.join(timeout=10.0)
        deadline = time.monotonic() + settle
        while time.monotonic() < deadline:
            with lock:
                if not result.lost:
                    break
            for out in outputs:
                out.poll()
            time.sleep(0.2)
        result.cpu = (time.process_time() - cpu0) / (time.monotonic() - wall0)
    finally:
        stop.set()
        watcher.close()
        for out in outputs:
            out.close()
            out.journal.close()
        router.close()
    return result


def _fabric_results(folder: Path, quick: bool) -> list[Result]:
    f = fabric(folder, seconds=4.0 if quick else 10.0)
    lat = sorted(f.latencies)
    median = statistics.median(lat) if lat else float("nan")
    p95 = lat[int(0.95 * (len(lat) - 1))] if lat else float("nan")
    down, back = f.outage
    note = (f"{len(f.raised)} alarms from {f.rigs} rigs ({len(lat)} raised while the fabric "
            f"was whole), {f.features} feature messages; p95 {1e3 * p95:.1f} ms, max "
            f"{1e3 * max(lat, default=float('nan')):.1f} ms; router down {OUTAGE:g} s, every "
            f"rig back {back - down - OUTAGE:.1f} s later; {f.cpu:.2f} cores for publishers, "
            "router and fleet in this process")
    return [
        Result(SUITE, f"fleet view of {f.rigs} rigs: alarm latency raise → fleet, median",
               1e3 * median, "ms", "50 ms target", median / 0.050, 1.0,
               higher_is_better=False, note=note),
        Result(SUITE, f"fleet view of {f.rigs} rigs: alarms lost or shown twice across a "
               "router restart", f.lost + f.twice, "alarms", "alarms raised",
               (f.lost + f.twice) / max(len(f.raised), 1), 0.0, higher_is_better=False,
               note=f"{f.lost} lost, {f.twice} shown twice"),
    ]


def run(quick: bool = False) -> list[Result]:
    results = []
    unpinned = "" if _pinning() else UNPINNED
    with tempfile.TemporaryDirectory(prefix="gearwatch-bench-scale-") as tmp:
        folder = Path(tmp)
        results += _fabric_results(folder, quick)
        vs = _recording(folder, "vs", "vs", VS_FS, RECORDING_SECONDS, 1)
        seconds = 4.0 if quick else RUN_SECONDS
        for ae_fs, start, top in ((2e6, 2 if quick else TARGET, 2 if quick else 40),
                                  (10e6, 1 if quick else 4, 1 if quick else 16)):
            ae = _recording(folder, f"ae-{ae_fs:g}", "ae", ae_fs, RECORDING_SECONDS, 2)
            best, tried = _held(folder, ae, ae_fs, vs, start, top, seconds)
            n = best.channels if best else 0
            results.append(_held_result(ae_fs, "all outputs", n, tried, seconds))
            if ae_fs == 2e6:
                promised = next(r for r in tried if r.channels == start)
                results.append(_cpu_result(promised, seconds, quick))
                features = _held(folder, ae, ae_fs, vs, start, top, seconds, signals=False)
                results.append(_held_result(
                    ae_fs, "rerun without signals", features[0].channels if features[0] else 0,
                    features[1], seconds))
            # the promised load at 2 MHz, the largest held (or one channel) at 10 MHz
            m = (2 if quick else TARGET) if ae_fs == 2e6 else max(n, 1)
            load = f"{m} AE at {ae_fs / 1e6:g} MHz + {m} VS"
            # workers, cores: alternating, so that load from others weighs on each
            setups = ((1, 1), (1, 2), (2, 2))
            rates: dict[tuple[int, int], list[Run]] = {s: [] for s in setups}
            ceiling: list[float] = []  # the pipeline alone on 2 cores against 1
            for _ in range(1 if quick else PAIRS):
                for w, k in setups:
                    with _on_cores(k):
                        rates[w, k].append(_run(folder, m, ae, ae_fs, vs, paced=False,
                                                workers=w))
                with _on_cores(1):
                    alone = _pipeline_rate(ae, ae_fs, 1)
                with _on_cores(2):
                    ceiling.append(_pipeline_rate(ae, ae_fs, 2) / alone / 2)
            for (w, k), runs in rates.items():
                rate = statistics.median(r.rate for r in runs)
                results.append(Result(
                    SUITE, f"rate of {load} as fast as possible, {w} worker{'s' * (w > 1)} on "
                    f"{k} core{'s' * (k > 1)}", rate, "× real time", "real time", rate,
                    note=f"median of {len(runs)}: " + ", ".join(
                        f"{r.rate:.2f}x at {r.cpu:.2f} cores, others {r.others:.2f}, stolen "
                        f"{r.stolen:.2f}" for r in runs) + unpinned))
            one, two = rates[1, 1], rates[2, 2]
            pairs = [b.rate / a.rate / 2 for a, b in zip(one, two, strict=True)]
            eff = statistics.median(pairs)
            results.append(Result(
                SUITE, f"parallel efficiency, 2 workers on 2 cores against 1 on 1, {load}",
                100 * eff, "%", "twice the rate of one worker on one core", eff,
                0.8 if ae_fs == 2e6 else None,
                note=f"median of {len(pairs)} alternating pairs: "
                f"{', '.join(f'{100 * p:.0f} %' for p in pairs)}; two workers use "
                f"{statistics.median(r.cpu for r in two):.2f} of the 2 cores; the machine's "
                f"ceiling beside them {statistics.median(ceiling) * 100:.0f} %{unpinned}"))
            results.append(Result(
                SUITE, f"this machine's ceiling: parallel efficiency of the AE pipeline alone "
                f"at {ae_fs / 1e6:g} MHz, 2 threads on 2 cores against 1 on 1",
                100 * statistics.median(ceiling), "%", "twice the rate of one thread on one core",
                statistics.median(ceiling),
                note=f"median of {len(ceiling)}, one beside each pair above: "
                f"{', '.join(f'{100 * c:.0f} %' for c in ceiling)}; GIL-free kernels, "
                f"{KERNEL_PUSH:g} s pushes, {KERNEL_SECONDS:g} s each{unpinned}"))
            shared = rates[1, 2]
            gains = [b.rate / a.rate for a, b in zip(shared, two, strict=True)]
            cpu = statistics.median(r.cpu for r in shared)
            results.append(Result(
                SUITE, f"gain of a second worker on 2 cores, {load}", statistics.median(gains),
                "×", "the rate of one worker on 2 cores", statistics.median(gains),
                note=f"median of {len(gains)} alternating pairs: "
                f"{', '.join(f'{g:.2f}x' for g in gains)}; one worker's run already takes "
                f"{cpu:.2f} of the 2 cores (its readers, Zenoh's threads and the rerun "
                f"recorder beside the worker): at most {min(2.0, 2 / cpu):.2f}x here{unpinned}"))
            timed = _run(folder, m, ae, ae_fs, vs, paced=False, workers=1, kernels=True)
            results.append(Result(
                SUITE, f"serial share of one worker's time, {load}", 100 * timed.serial, "%",
                "best gain of a second worker, 2 / (1 + P)", 2.0 / (1.0 + timed.serial),
                note="outside the GIL-free kernels (DWT, features, health, rerun's signal "
                "envelopes): the detector, the outputs, the hand-over"))
    return results
