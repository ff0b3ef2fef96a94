"""A band lifted 15 % on a gearbox signal of a generator of its own; the table of
docs/validation.md, section "A band lifted on a signal made apart".

    python3 docs/band_lift.py        # about three minutes on two cores
    python3 docs/band_lift.py --harmonics 1,0.2,0.08,0.05,0.03   # weaker higher harmonics
    python3 docs/band_lift.py --shapes   # four gearboxes of other shapes, some 8 minutes

The signal shares no code with the offline model or `tests/gearsignal.py`: a 27-tooth pinion
at 1500 rpm, 10 kHz; five mesh harmonics (1, 0.55, 0.3, 0.18, 0.1) growing linearly with the
load and with the square of the speed, modulated 5 % at the shaft speed; the shaft's speed
a slow random walk (some 0.1 %); white noise through one resonance at 0.3 × fs (Q 8), its
level as the square root of the load; white sensor noise. The load changes through a
first-order lag of 50 ms, the speed by linear ramps. Recordings of 40 s, the first 8 s
learned, every one replayed twice, as a user without a profile
(``gearwatch replay FILE --baseline-seconds 8``: the built-in profile, the paper rig's
model) and without a model (``--profile baseline``):

- healthy at the nominal point; the load down 15 % or up 20 % at 20 s; load steps to
  1.2 ×, 0.8 × and back at 14, 22 and 30 s; a ramp to 0.7 × speed and back (12–18 s and
  24–30 s): the false alarms over the judged time;
- two seeds at the nominal point, with band d1, d2, d3 or d4 grown from 20 s so that its
  median Peak is 1.15 × what it was (`gearsignal.lift_band`, the tests' own band lift, a
  Butterworth band cut out and added back): the detection delay;
- the same d3 lift in recordings of 240 s: the delay and the share of the 220 s lifted in
  which some band stands in alert or danger.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy import signal

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the band lift lives with the tests that use it

import gearsignal as gs  # noqa: E402

FS, SECONDS, ONSET, LEARNED, LONG = 10_000.0, 40.0, 20.0, 8.0, 240.0
TEETH, RPM = 27, 1500.0
HARMONICS = (1.0, 0.55, 0.3, 0.18, 0.1)
HEALTHY = {"healthy": {}, "load −15 %": {"load": [(20.0, 0.85)]},
           "load +20 %": {"load": [(20.0, 1.2)]},
           "load steps": {"load": [(14.0, 1.2), (22.0, 0.8), (30.0, 1.0)]},
           "speed ramp": {"speed": [(12.0, 0.7, 6.0), (24.0, 1.0, 6.0)]}}
SEEDS = (11, 12)
PROFILES = {"built-in profile": [], "no model": ["--profile", "baseline"]}


#: Gearboxes of other shapes (``--shapes``): sampling rate, Hz; pinion teeth; speed, rpm;
#: mesh harmonics; the resonance's centre, a fraction of the sampling rate, and its Q.
SHAPES = {"A": (25_600.0, 19, 900.0, (1.0, 0.5, 0.25), 0.15, 5.0),
          "B": (20_000.0, 41, 3000.0, (1.0, 0.3, 0.1), 0.4, 15.0),
          "C": (10_000.0, 23, 1200.0, (1.0, 0.7, 0.5, 0.3), 0.2, 4.0),
          "D": (51_200.0, 32, 1800.0, (1.0, 0.4, 0.2), 0.05, 10.0)}


def vibration(seed: int, load=(), speed=(), harmonics=HARMONICS, seconds=SECONDS,
              shape=(FS, TEETH, RPM, None, 0.3, 8.0)) -> np.ndarray:
    """``seconds`` of the gearbox; ``load``: (at, factor) steps; ``speed``: (at, factor,
    ramp); ``harmonics``: the mesh harmonics' amplitudes at the nominal point; ``shape``: a
    `SHAPES` entry (its harmonics, where not None, in the place of ``harmonics``)."""
    fs, teeth, rpm, own, centre, q = shape
    harmonics = harmonics if own is None else own
    rng = np.random.default_rng(seed)
    n = int(fs * seconds)
    t = np.arange(n) / fs
    torque = np.ones(n)
    for at, value in load:
        torque = np.where(t >= at, value, torque)
    lag = np.exp(-1.0 / (0.05 * fs))
    torque = signal.lfilter([1 - lag], [1, -lag], torque, zi=[torque[0] * lag])[0]
    rate = np.ones(n)
    for at, value, ramp in speed:
        start = rate[np.searchsorted(t, at)]
        rate = np.where(t >= at, start + (value - start) * np.clip((t - at) / ramp, 0, 1), rate)
    walk = np.cumsum(rng.standard_normal(n)) * 2e-6
    theta = 2 * np.pi * np.cumsum(rpm / 60.0 * rate * (1 + walk - walk.mean())) / fs
    x = np.zeros(n)
    for h, a in enumerate(harmonics, start=1):
        x += a * torque * rate ** 2 * (1 + 0.05 * np.cos(theta + 0.3)) * np.cos(
            h * teeth * theta + 0.7 * h)
    b, a = signal.iirpeak(centre * fs, q, fs)
    x += 3 * signal.lfilter(b, a, 0.6 * np.sqrt(torque) * rng.standard_normal(n))
    return x + 0.05 * rng.standard_normal(n)


def write(folder: Path, name: str, x: np.ndarray, labels: str, fs: float = FS) -> Path:
    path = folder / f"{name}.npz"
    np.savez(path, vs=x.astype(np.float32), fs=np.float64(fs))
    path.with_name(path.name + ".toml").write_text(
        f"labels = {{ {labels} }}\n\n[[channels]]\ncolumn = \"vs\"\nname = \"vs\"\n"
        "kind = \"vs\"\nunits = \"m/s^2\"\n", encoding="utf-8")
    return path


def replay(path: Path, options: list[str]) -> dict:
    """The replay's output (`gearwatch replay PATH --baseline-seconds 8 OPTIONS --json`)."""
    out = path.with_name(f"{path.stem}{''.join(options)}.json")
    subprocess.run([sys.executable, "-m", "monitor", "replay", str(path), "--baseline-seconds",
                    str(LEARNED), "--json", str(out), *options], check=True,
                   capture_output=True, cwd=ROOT)
    return json.loads(out.read_text())


def held(alarms: list[dict], start: float, end: float) -> float:
    """Share of ``start``–``end`` s during which some band feature stood in alert or
    danger."""
    level, on, since = {}, 0.0, start
    for a in sorted((a for a in alarms if a.get("band")), key=lambda a: a["t"]):
        t = min(max(a["t"], start), end)
        if any(v in ("alert", "danger") for v in level.values()):
            on += t - since
        since = t
        level[(a["band"], a["feature"])] = a["level"]
    if any(v in ("alert", "danger") for v in level.values()):
        on += end - since
    return on / (end - start)


def main(harmonics=HARMONICS) -> int:
    folder = Path(tempfile.mkdtemp(prefix="gearwatch-lift-"))
    rows = ["| recording | " + " | ".join(PROFILES) + " |",
            "|---|" + "---|" * len(PROFILES)]
    for i, (name, changes) in enumerate(HEALTHY.items()):
        path = write(folder, f"healthy{i}", vibration(i, **changes, harmonics=harmonics),
                     'condition = "healthy"')
        cells = []
        for options in PROFILES.values():
            s = replay(path, options)["summary"]
            cells.append(f"{s['false_alarms']} FA in {s['judged_hours'] * 3600:.0f} s")
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    for band in (1, 2, 3, 4):
        cells = {p: [] for p in PROFILES}
        for seed in SEEDS:
            x = gs.lift_band(vibration(seed, harmonics=harmonics), FS, band, 1.15, ONSET)
            path = write(folder, f"d{band}_{seed}", x,
                         f'condition = "defect", defect = "band lift", onset = {ONSET}')
            for profile, options in PROFILES.items():
                s = replay(path, options)["summary"]
                cells[profile].append("missed" if not s["detection_rate"] else
                                      f"{s['median_delay']:.1f} s")
        rows.append(f"| d{band} Peak median ×1.15 | " + " | ".join(
            ", ".join(c) for c in cells.values()) + " |")
    # a lift that lasts: windows a band's scatter lets through must not become a baseline
    cells = {p: [] for p in PROFILES}
    for seed in SEEDS:
        x = gs.lift_band(vibration(seed, harmonics=harmonics, seconds=LONG), FS, 3, 1.15,
                         ONSET)
        path = write(folder, f"long_d3_{seed}", x,
                     f'condition = "defect", defect = "band lift", onset = {ONSET}')
        for profile, options in PROFILES.items():
            out = replay(path, options)
            s = out["summary"]
            cells[profile].append("missed" if not s["detection_rate"] else
                                  f"{s['median_delay']:.1f} s · "
                                  f"{100 * held(out['alarms'], ONSET, LONG):.0f} % held")
    rows.append(f"| d3 Peak median ×1.15 for {LONG - ONSET:.0f} s | " + " | ".join(
        ", ".join(c) for c in cells.values()) + " |")
    print("\n".join(rows))
    return 0


def shapes() -> int:
    """The healthy rows and the d1–d3 lifts (seed 11) of each of `SHAPES`."""
    folder = Path(tempfile.mkdtemp(prefix="gearwatch-shapes-"))
    rows = ["| shape | recording | " + " | ".join(PROFILES) + " |",
            "|---|---|" + "---|" * len(PROFILES)]
    for key, shape in SHAPES.items():
        fs = shape[0]
        for i, (name, changes) in enumerate(HEALTHY.items()):
            path = write(folder, f"{key}_healthy{i}", vibration(i, **changes, shape=shape),
                         'condition = "healthy"', fs)
            cells = []
            for options in PROFILES.values():
                s = replay(path, options)["summary"]
                cells.append(f"{s['false_alarms']} FA in {s['judged_hours'] * 3600:.0f} s")
            rows.append(f"| {key} | {name} | " + " | ".join(cells) + " |")
        for band in (1, 2, 3):
            x = gs.lift_band(vibration(SEEDS[0], shape=shape), fs, band, 1.15, ONSET)
            path = write(folder, f"{key}_d{band}", x,
                         f'condition = "defect", defect = "band lift", onset = {ONSET}', fs)
            cells = []
            for options in PROFILES.values():
                s = replay(path, options)["summary"]
                cells.append("missed" if not s["detection_rate"] else
                             f"{s['median_delay']:.1f} s")
            rows.append(f"| {key} | d{band} Peak median ×1.15 | " + " | ".join(cells) + " |")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    if "--shapes" in sys.argv:
        raise SystemExit(shapes())
    given = sys.argv[sys.argv.index("--harmonics") + 1] if "--harmonics" in sys.argv else None
    raise SystemExit(main(tuple(float(a) for a in given.split(",")) if given else HARMONICS))
