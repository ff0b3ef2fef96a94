"""Benchmark suite 'daemon': the whole monitor at rated load, alarm latency, memory over time.

Rated load is a VS channel at 25.6 kHz and a continuous AE channel at 2 MHz, replayed from
precomputed recordings paced at real time (10 ms blocks), with every output on (Zenoh peer on
127.0.0.1, virtual CAN bus, rerun file). Both channels run in ``coefficients`` mode under a
profile with the same ratios on every band around the healthy levels the pipeline measures on
the first half (`monitor.detection.profile.uniform_profile`); the recordings turn from noise
to noise with bursts of impacts half-way, so alarms are raised and cleared again.

- CPU: process CPU time / wall time while the daemon keeps pace, the median over one-second
  windows (target ≤ 10 % of one core), and the dropped-samples counter (target 0).
- Latency: from the moment the last sample of the window that crossed a threshold was
  acquired (real-time pacing maps stream time to wall time) to the alarm's arrival at a second
  Zenoh session, median (target ≤ 20 ms).
- The order channel: the same rated load with the VS channel's TSA indicators on (``order =
  true``, one 30/30 pair at 1487 rpm, the angle from the mesh phase), its CPU share and
  latency each as a ratio to a run without it side by side, each daemon in a process of its
  own, two such pairs (target ≤ 1.2), measured once every channel is armed; they learn over
  `ORDER_LEARN` (the order channel's fewest TSAs), on recordings of `PAIR_SECONDS` at least.
  The VS recording carries that gear's mesh (three harmonics, modulated at the shaft speed)
  under its noise, so the TSA tracks and averages as on a rig.
- Memory: resident set growth of the daemon over one hour of stream time, its sources
  looping the recordings as fast as it takes them, after a warm-up (target < 5 MB;
  ``--quick``: five minutes); with Zenoh and CAN, then also with a rerun recording of
  features, alarms and states rotated every 10 minutes.
"""

from __future__ import annotations

import json
import logging
import math
import multiprocessing
import statistics
import tempfile
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zenoh

from monitor.bench import Result, cpu_seconds, resident_bytes
from monitor.detection.profile import uniform_profile
from monitor.dsp.pipeline import ChannelPipeline
from monitor.events import FEATURES
from monitor.net import free_port
from monitor.outputs.zenoh import peer_config
from monitor.runtime.channel import LEAST_TSAS
from monitor.runtime.config import GEARS, from_dict
from monitor.runtime.daemon import Daemon

SUITE = "daemon"
VS_FS, AE_FS = 25_600.0, 2e6
BLOCK_SECONDS = 0.01
WARM_UP = 1.5  # stream s before the CPU share is measured: kernels loaded, baseline learned
TEETH, RPM = 30, 1487.0  # the VS recording's gear mesh: the paper rig's pair
#: Learning time of the runs side by side, s: the order channel's fewest TSAs (of the
#: default `average` revolutions) that share no revolution, and a hop to spare.
ORDER_LEARN = math.ceil(LEAST_TSAS * GEARS["average"].default * 60.0 / RPM * 10 + 1) / 10
#: Stream time of the runs side by side at least, s: their healthy half holds the learning.
PAIR_SECONDS = 14.0


def _recording(folder: Path, name: str, kind: str, fs: float, seconds: float, seed: int) -> Path:
    """Noise, then from half-way noise with bursts of decaying impacts (25 Hz), one second
    on and one off so that alarms rise and clear again, as .npy."""
    rng = np.random.default_rng(seed)
    n = int(seconds * fs)
    x = rng.standard_normal(n).astype(np.float32)
    if kind == "vs":  # a gear's mesh, for the order channel to track
        turns = RPM / 60.0 * np.arange(n) / fs
        am = 1.0 + 0.1 * np.cos(2 * np.pi * turns)
        for h, a in enumerate((2.0, 1.0, 0.5), start=1):
            x += (a * am * np.sin(2 * np.pi * h * TEETH * turns)).astype(np.float32)
    period = int(fs / 25.0)
    ring = (
        8.0
        * np.exp(-np.arange(period // 8) / (period / 64))
        * np.sin(2 * np.pi * 0.2 * np.arange(period // 8))
    ).astype(np.float32)
    for start in range(n // 2, n - ring.size, period):
        if (start - n // 2) // int(fs) % 2 == 0:
            x[start : start + ring.size] += ring
    path = folder / f"{name}.npy"
    np.save(path, x)
    units = "m/s^2" if kind == "vs" else "V"
    Path(f"{path}.toml").write_text(
        f'fs = {fs}\n[[channels]]\ncolumn = 0\nname = "{name}"\n'
        f'kind = "{kind}"\nunits = "{units}"\n', encoding="utf-8"
    )
    return path


def _healthy_levels(path: Path, fs: float, levels: int) -> np.ndarray:
    """Median window features of the first (healthy) half of a recording, (levels + 1, 3)."""
    x = np.load(path, mmap_mode="r")
    batch = ChannelPipeline(fs, levels, mode="coefficients").push(np.asarray(x[: x.size // 2]))
    return np.stack([np.median(getattr(batch, f), axis=0) for f in FEATURES], axis=1)


def _config(folder: Path, vs: Path, ae: Path, port: int, speed: float | None,
            order: bool = False, tag: str = "run", learn: float = 1.0) -> dict:
    """The daemon's configuration, learning over ``learn`` s; ``tag`` names its state
    folder and recording, so that runs side by side share neither."""
    block = {"vs": int(VS_FS * BLOCK_SECONDS), "ae": int(AE_FS * BLOCK_SECONDS)}
    return {
        "rig": {"name": "bench", "state_dir": str(folder / f"state-{tag}"),
                "gears": {"stages": [[TEETH, TEETH]], "nominal_rpm": RPM}},
        "thresholds": {
            "profile": str(folder / "profile.json"),
            "mode": "learned",
            "baseline_seconds": learn,
        },
        # a rig held at its speed, whose speed nothing follows (the gear train's nominal
        # speed would have the spectrum's lines followed against it, 2 s to set)
        "operating": {"speed": "none"},
        "sources": {
            n: {
                "driver": "replay",
                "options": {"path": str(p), "speed": speed, "block_size": block[n]},
            }
            for n, p in (("vs", vs), ("ae", ae))
        },
        "channels": {
            "vs": {"source": "vs", "levels": 6, "band_signal": "coefficients",
                   "order": order},
            "ae": {"source": "ae", "levels": 9, "band_signal": "coefficients"},
        },
        "outputs": {
            "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"], "multicast_scouting": False},
            "can": {"interface": "virtual", "channel": "gearwatch-bench"},
            "rerun": {"path": str(folder / f"bench-{tag}.rrd")},
        },
    }


@dataclass
class _Run:
    """What one rated-load run measured."""

    shares: list[float]  # process CPU / wall, per second past the warm-up
    mean: float  # over the whole measured span
    dropped: int
    total: int  # samples acquired
    latencies: dict[str, list[float]]  # per channel, s

    @property
    def share(self) -> float:
        return statistics.median(self.shares)

    @property
    def latency(self) -> float:
        every = [x for v in self.latencies.values() for x in v]
        return statistics.median(every) if every else float("nan")


def _rated_load(folder: Path, seconds: float) -> list[Result]:
    vs = _recording(folder, "vs", "vs", VS_FS, seconds, 1)
    ae = _recording(folder, "ae", "ae", AE_FS, seconds, 2)
    healthy = {name: (name, fs, levels, _healthy_levels(path, fs, levels))
               for name, path, fs, levels in (("vs", vs, VS_FS, 6), ("ae", ae, AE_FS, 9))}
    uniform_profile(healthy, seconds=seconds / 2, alert_ratio=1.5, danger_ratio=2.5,
                    band_signal="coefficients", window=0.2, hop=0.1).save(folder / "profile.json")
    plain = _rated_run(folder, vs, ae, order=False, tag="alone")
    # The order channel's cost: the runs without and with it side by side, each in a process
    # of its own, so that both meet the same state of the shared machine (run one after the
    # other, even as without, with, with, without, their ratio read 1.02–1.46× over runs
    # of the same code, as other work on the machine came and went). They learn long enough
    # for the order channel's baseline, on recordings whose healthy half outlasts it, and
    # are measured once every channel is armed.
    if seconds < PAIR_SECONDS:  # else the run alone's recordings are long enough
        (folder / "pairs").mkdir()
        vs, ae = (_recording(folder / "pairs", n, n, fs, PAIR_SECONDS, seed)
                  for n, fs, seed in (("vs", VS_FS, 1), ("ae", AE_FS, 2)))
    spawn = multiprocessing.get_context("spawn")
    pairs = []
    with ProcessPoolExecutor(2, mp_context=spawn, initializer=_quiet) as pool:
        for pair in range(2):  # two pairs: twice the one-second shares
            runs = [pool.submit(_rated_run, folder, vs, ae, order, f"side{pair}", ORDER_LEARN)
                    for order in (False, True)]
            pairs.append([r.result() for r in runs])
    beside, order = (_joined(a, b) for a, b in zip(*pairs, strict=True))
    return _rated_results(plain) + _order_results(beside, order)


def _joined(a: _Run, b: _Run) -> _Run:
    """Two runs of the same load as one."""
    span = a.total + b.total
    return _Run(a.shares + b.shares, (a.mean * a.total + b.mean * b.total) / span,
                a.dropped + b.dropped, span,
                {c: a.latencies[c] + b.latencies[c] for c in a.latencies})


def _quiet() -> None:
    """A side-by-side run's process logs errors only: the run alone says the rest."""
    logging.basicConfig(level=logging.ERROR)


def _rated_run(folder: Path, vs: Path, ae: Path, order: bool, tag: str,
               learn: float = 1.0) -> _Run:
    port = free_port()
    daemon = Daemon(from_dict(_config(folder, vs, ae, port, speed=1.0, order=order,
                                      tag=f"{tag}{'-order' * order}", learn=learn)))
    monitors = daemon.rig.monitors
    armed = [False]  # every channel's baseline learned, its order channel's too
    # channel -> (wall s, stream s) of its first block as the source delivered it: the
    # replay paces every later block from that moment
    first: dict[str, tuple[float, float]] = {}
    enqueue, handle = daemon._enqueue, daemon.rig.handle

    def acquired(block, realtime):
        first.setdefault(block.channel, (time.time(), block.t_end))
        enqueue(block, realtime)

    daemon._enqueue = acquired
    # CPU s (the rerun recorder's with the monitor's), wall s: each second past warm-up
    marks: list[tuple[float, float]] = []
    # Both workers mark: without the lock they could mark the same second twice, a
    # share over a few ms of wall time, as much as the cores ran then (up to a whole core)
    marking = threading.Lock()

    def timed(block, spec):
        result = handle(block, spec)
        if not armed[0] and block.t_end >= WARM_UP:  # compiled kernels loaded
            armed[0] = (len(monitors) == 2 + order
                        and not any(m.learning for m in list(monitors.values())))
        if armed[0]:
            with marking:
                now = time.perf_counter()
                if not marks or now - marks[-1][1] >= 1.0:
                    marks.append((cpu_seconds(), now))
        return result

    daemon.rig.handle = timed
    arrivals: list[tuple[float, dict]] = []
    with zenoh.open(peer_config(connect=[f"tcp/127.0.0.1:{port}"])) as session:
        sub = session.declare_subscriber(
            "gearwatch/bench/*/alarm",
            lambda s: arrivals.append((time.time(), json.loads(s.payload.to_bytes()))),
        )
        daemon.run()
        sub.undeclare()
    if len(marks) < 3:
        raise RuntimeError("the daemon took blocks for under 2 s past its warm-up: too short "
                           "to measure its CPU (the log above says why)")
    # Per second, so that a burst of load from a neighbour on a shared machine shows as an
    # outlier second rather than shifting the figure; the mean is in the note.
    shares = [(c1 - c0) / (w1 - w0)
              for (c0, w0), (c1, w1) in zip(marks, marks[1:], strict=False)]
    mean = (marks[-1][0] - marks[0][0]) / (marks[-1][1] - marks[0][1])
    sensors = ("vs", "ae")  # the samples acquired: an order channel's are the VS channel's
    total = sum(daemon.rig.stats[c].samples for c in sensors)
    dropped = sum(daemon.rig.stats[c].dropped_samples for c in sensors)
    latencies: dict[str, list[float]] = {"vs": [], "ae": []}
    for wall_rx, a in arrivals:
        # the bands' alarms: the order channel's come a TSA (20 revolutions) late by design
        if a["band"] is None or a["level"] not in ("alert", "danger") or a["channel"] not in first:
            continue
        w0, t0 = first[a["channel"]]
        latencies[a["channel"]].append(wall_rx - (w0 + a["t"] - t0))
    return _Run(shares, mean, dropped, total, latencies)


def _rated_results(run: _Run) -> list[Result]:
    shares, share, mean, median = run.shares, run.share, run.mean, run.latency
    dropped, total, latencies = run.dropped, run.total, run.latencies
    every = [x for v in latencies.values() for x in v]
    per_channel = ", ".join(f"{ch} {1e3 * statistics.median(v):.1f} ms" for ch, v in
                            latencies.items() if v)
    return [
        Result(
            SUITE,
            "rated load CPU: VS 25.6 kHz + AE 2 MHz at real time, all outputs",
            100 * share,
            "% of a core",
            "one core at real time",
            share,
            0.10,
            higher_is_better=False,
            target_text="≤ 10 % of a core",
            meaning="share of one core",
            note=f"median of {len(shares)} one-second shares of process CPU after a "
            f"{WARM_UP:g} s warm-up (mean {100 * mean:.1f} %, {100 * min(shares):.1f}–"
            f"{100 * max(shares):.1f} %)",
        ),
        Result(
            SUITE,
            "rated load dropped samples",
            dropped,
            "samples",
            "samples acquired",
            dropped / max(total, 1),
            0.0,
            higher_is_better=False,
            target_text="none dropped",
            meaning="dropped ÷ acquired",
        ),
        Result(
            SUITE,
            "alarm latency window end → Zenoh, median",
            1e3 * median,
            "ms",
            "20 ms target",
            median / 0.020,
            1.0,
            higher_is_better=False,
            target_text="≤ 20 ms",
            meaning="÷ 20 ms",
            note=f"{len(every)} alarms; median {per_channel}; each band is judged once its "
            "filter has seen the window's end (VS a6 17.5 ms, d2 0.3 ms past it)",
        ),
    ]


def _order_results(plain: _Run, order: _Run) -> list[Result]:
    """The rated load with the VS order channel on, against the run without."""
    return [
        Result(
            SUITE,
            "rated load CPU with the VS order channel (TSA indicators)",
            100 * order.share,
            "% of a core",
            "the same load without it",
            order.share / plain.share,
            1.2,
            higher_is_better=False,
            target_text="≤ 1.2× without",
            meaning="× without",
            note=f"median of {len(order.shares)} one-second shares, against "
            f"{100 * plain.share:.1f} % without in a run side by side with it, each in a "
            f"process of its own; {order.dropped} samples dropped",
        ),
        Result(
            SUITE,
            "alarm latency with the VS order channel, median",
            1e3 * order.latency,
            "ms",
            "the same load without it",
            order.latency / plain.latency,
            1.2,
            higher_is_better=False,
            target_text="≤ 1.2× without",
            meaning="× without",
            note=f"the bands' alarms, against {1e3 * plain.latency:.1f} ms without",
        ),
    ]


def _memory(folder: Path, hours: float, rotate: float | None) -> Result:
    """RSS growth of the daemon over ``hours`` of stream time, its sources looping the
    recordings as fast as the workers take them; with Zenoh and CAN, and with a rerun
    recording of features, alarms and states rotated every ``rotate`` s (None: no rerun)."""
    table = _config(folder, folder / "vs.npy", folder / "ae.npy", free_port(), speed=None)
    table["rig"]["state_dir"] = str(folder / f"memory-state-{rotate}")
    for source in table["sources"].values():
        source["options"]["loop"] = True
    if rotate is None:
        del table["outputs"]["rerun"]
    else:  # an hour of raw and band signals would make gigabytes of recording
        table["outputs"]["rerun"].update(path=str(folder / f"memory-{rotate:g}.rrd"),
                                         signals=False, bands=False, rotate=rotate)
    daemon = Daemon(from_dict(table))
    end = hours * 3600
    reached: dict[str, float] = {}
    rss: list[tuple[float, float]] = []  # stream s (slowest channel), bytes
    handle = daemon.rig.handle

    def sampled(block, spec):
        result = handle(block, spec)
        reached[block.channel] = block.t_end
        t = min(reached.values()) if len(reached) == 2 else 0.0
        # the channels keep within 5 s of stream time of each other, as live ones would
        for _ in range(1000):
            if reached[block.channel] - t <= 5.0 or daemon.stop_event.wait(0.01):
                break
            t = min(reached.values()) if len(reached) == 2 else 0.0
        if not rss or t - rss[-1][0] >= 10:
            rss.append((t, resident_bytes()))
        if t >= end:
            daemon.stop_event.set()
        return result

    daemon.rig.handle = sampled
    daemon.run()
    # what the daemon holds for good: the median RSS of the last tenth of the run over that
    # of the tenth after the warm-up, so that a transient peak (a buffer allocated and freed
    # between two samples, which glibc may hand back to the system at once) is not growth
    warm = statistics.median(r for t, r in rss if 0.05 * end <= t < 0.15 * end)
    last = statistics.median(r for t, r in rss if t >= 0.9 * end)
    peak = (max(r for _, r in rss) - warm) / 2**20
    growth = (last - warm) / 2**20
    raised = sum(daemon.rig.journal.last_seq(c) + 1 for c in ("vs", "ae"))
    what = "Zenoh + CAN" if rotate is None else f"Zenoh + CAN + rerun rotated every {rotate:g} s"
    return Result(
        SUITE,
        f"resident memory growth over {hours * 60:g} min of daemon run, {what}",
        growth,
        "MiB",
        "5 MiB target",
        growth / 5.0,
        1.0,
        higher_is_better=False,
        target_text="≤ 5 MiB",
        meaning="÷ 5 MiB",
        note=f"median of the last tenth over that of 5–15 % of the run (the highest sample "
        f"{peak:.1f} MiB above it); {raised} alarms raised, "
        + (f"{len(daemon.rig.journal)} held" if rotate is None else
           "rerun logs features, alarms and states; without rotation the rerun SDK grows "
           "with what one recording logged (rerun-io/rerun#12623)"),
    )


def run(quick: bool = False) -> list[Result]:
    with tempfile.TemporaryDirectory(prefix="gearwatch-bench-") as tmp:
        folder = Path(tmp)
        seconds = 5.0 if quick else 15.0
        results = _rated_load(folder, seconds)
        hours = 5 / 60 if quick else 1.0
        results += [_memory(folder, hours, None), _memory(folder, hours, 600.0)]
    return results
