"""The measured broken tooth as other sensor positions would see it; the table of
docs/validation.md, section "Other sensor positions".

    python3 docs/positions.py           # about ten minutes on two cores

A sensor elsewhere on the same gearbox hears the same gear through another structural path
and with its own noise. Each position here passes both files of the measured SpectraQuest
pair (``replay_data/spectraquest.toml``, one accelerometer) through one path of its own: 2 to
5 resonances between 300 Hz and 6 kHz (``scipy.signal.iirpeak``, Q 3 to 30, random gains)
beside a direct path of 0 to 0.5, and adds white noise 0 to 20 dB below the healthy file's
filtered level, all drawn from the position's seed. The break is kept whole (``f = 1``) or
with 0.3 of its band change left (``docs/weakened.py``'s weakening, applied before the path).
Every detector of ``docs/classics.py`` runs on each case as it does there: the first half of
the healthy file learned, the classics' limits mean ± 4.69 std of that span, the monitor's
bands as ``gearwatch replay --profile baseline --gears none``, its order channel with the
gearbox's data, and "monitor, gear found" as the replay runs by default.

Then the mesh search alone (`monitor.dsp.mesh_search.find_mesh`, on the first 4 s of each
file, as a replay searches) at 20 such positions.

What this measures is how the monitor and the classics hold when the path and the noise
change, for this gearbox's break; a break that another load changes in other proportions is
not simulated.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy import signal
from scipy.io import wavfile

sys.path.insert(0, str(Path(__file__).resolve().parent))

import classics as cl  # noqa: E402
import weakened as wk  # noqa: E402

from monitor.dsp.mesh_search import find_mesh  # noqa: E402

POSITIONS = 10
FRACTIONS = (1.0, 0.3)
MESH_POSITIONS = 20  # the mesh search alone, at more positions


def path(seed: int, fs: float):
    """A position's structural path and its noise level below the signal, dB."""
    rng = np.random.default_rng(1000 + seed)
    modes = []
    for _ in range(rng.integers(2, 6)):
        f0 = float(np.exp(rng.uniform(np.log(300.0), np.log(6000.0))))
        b, a = signal.iirpeak(f0, rng.uniform(3.0, 30.0), fs)
        modes.append((rng.uniform(0.2, 1.0), b, a))
    direct = rng.uniform(0.0, 0.5)
    snr = rng.uniform(0.0, 20.0)

    def apply(x: np.ndarray) -> np.ndarray:
        return direct * x + sum(g * signal.lfilter(b, a, x) for g, b, a in modes)

    return apply, snr, rng


def cases(folder: Path) -> list[tuple[int, float, float, cl.Case]]:
    spans, signals = cl.vibration(cl.DATA / "spectraquest.toml")
    (healthy_span, _), (healthy, broken) = spans, signals
    fs = healthy.fs
    half = (healthy_span.t_end - healthy_span.t_start) / 2
    out = []
    for seed in range(POSITIONS):
        for f in FRACTIONS:
            apply, snr, rng = path(seed, fs)
            h = apply(healthy.vs)
            b = apply(wk.weakened(healthy.vs, broken.vs, f))
            sigma = np.std(h) * 10 ** (-snr / 20)
            files = []
            for name, y in (("healthy", h), ("broken", b)):
                wav = folder / f"p{seed}_{f:g}_{name}.wav"
                y = y + rng.standard_normal(y.size) * sigma
                wavfile.write(wav, int(fs), y.astype(np.float32))
                files.append(wav)
            manifest = wk.pair_manifest(folder / f"p{seed}_{f:g}.toml", fs, *files)
            out.append((seed, f, snr, cl.Case(f"p{seed}_{f:g}", f"position {seed}", manifest,
                                               half, wk.SQ, figure=False)))
    return out


def main() -> int:
    made = cl.cases_in_folder("gearwatch-positions-", cases)
    if made is None:
        return 1
    tmp, runs = made
    rows, names = [], None
    for seed, f, snr, case in runs:
        r = cl.measure(case, tmp)
        names = names or cl.ordered(r.methods)
        healthy, broken = r.spans
        rows.append((seed, f, snr, {n: (cl.score_one(m, healthy), cl.score_one(m, broken))
                                    for n, m in r.methods.items()}))
    print("| position | noise | change left | " + " | ".join(names) + " |")
    print("|---" * (3 + len(names)) + "|")
    found = {n: [0, 0] for n in names}  # per method: detections, false alarms
    for seed, f, snr, scores in rows:
        cells = []
        for n in names:
            healthy, broken = scores.get(n, (None, None))
            if broken is None:
                cells.append("·")
                continue
            found[n][0] += bool(broken.detected)
            found[n][1] += healthy.false_alarms
            text = f"{broken.delay:.1f} s" if broken.detected else "missed"
            cells.append(text + (f" · {healthy.false_alarms} FA" if healthy.false_alarms
                                 else ""))
        print(f"| {seed} | −{snr:.0f} dB | {f:g} | " + " | ".join(cells) + " |")
    print("| all | | | " + " | ".join(f"{d} of {len(rows)} · {fa} FA"
                                       for d, fa in found.values()) + " |")
    print()
    mesh_search()
    return 0


def mesh_search(positions: int = MESH_POSITIONS) -> None:
    """What `find_mesh` finds in the first 4 s of each file at ``positions`` positions."""
    spans, signals = cl.vibration(cl.DATA / "spectraquest.toml")
    print("| position | noise | healthy file | broken file |")
    print("|---|---|---|---|")
    right = [0, 0]
    for seed in range(positions):
        cells = []
        for i, sig in enumerate(signals):
            apply, snr, rng = path(seed, sig.fs)
            y = apply(sig.vs)
            y = y + rng.standard_normal(y.size) * np.std(y) * 10 ** (-snr / 20)
            m = find_mesh(y[: int(4 * sig.fs)], sig.fs)
            ok = m is not None and m.teeth == 32 and abs(m.shaft_hz / 29.62 - 1) < 2e-3
            right[i] += ok
            cells.append("–" if m is None else f"{m.teeth} @ {m.shaft_hz:.2f} Hz")
        print(f"| {seed} | −{snr:.0f} dB | " + " | ".join(cells) + " |")
    print(f"| the 32-tooth pinion at 29.62 Hz | | {right[0]} of {positions} | "
          f"{right[1]} of {positions} |")


if __name__ == "__main__":
    sys.exit(main())
