"""How small a change of the measured broken tooth the monitor and the classics still find;
the table of docs/validation.md, section "A weaker break".

    python3 docs/weakened.py            # about five minutes on two cores
    python3 docs/weakened.py --gain 1.25    # the broken file also 1.25 times as loud

The measured SpectraQuest pair (``replay_data/spectraquest.toml``) differs mostly in how its
energy lies between the octave bands. Each case here keeps the healthy recording and replaces
the broken one by the same recording with every band's level moved back towards the healthy
one's, so that only a fraction ``f`` of the measured change in each band is left: the broken
file's db5 bands (d1 … d6, a6, reconstructed with pywt) are each scaled by ``(healthy RMS /
broken RMS) ** (1 − f)`` and summed again. ``f = 1`` is the measured broken file, ``f = 0``
the broken file with the healthy file's band levels (what is left is its shape within each
band, and its time structure). Every detector of ``docs/classics.py`` then runs on each case
as it does there: the first half of the healthy file learned, the classics' limits mean ±
4.69 std of that span, the monitor's bands as ``gearwatch replay --profile baseline
--gears none`` and its order channel with the gearbox's data (32:80, 48:64 at 1776 rpm).
The column "monitor, gear found" is ``gearwatch replay --profile baseline`` as it runs by
default (`classics.found_gear`): the bands, and the TSA of the 32-tooth gear at 29.6 Hz it
finds in the learned span.

``--gain G`` scales each weakened broken file by ``G`` as well: every band of it ``G`` times
as loud as the learned baseline, as a change of load would make it without a load channel
(the healthy file is learned and judged as it is).

What this measures is the detection limit on one real gearbox and sensor position for a
change of this kind; a weaker break at another position or load may change the bands in
other proportions.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import pywt
from scipy.io import wavfile

sys.path.insert(0, str(Path(__file__).resolve().parent))

import classics as cl  # noqa: E402

FRACTIONS = (1.0, 0.5, 0.3, 0.2, 0.15, 0.1, 0.05, 0.0)
LEVELS = 6  # the monitor's bands at 12.8 kHz: d1 … d6, a6
SQ = cl.Gears(cl.GearTrain(((32, 80), (48, 64))), 1776.0)  # as classics.py takes them


def bands(x: np.ndarray) -> list[np.ndarray]:
    """The db5 band signals of ``x`` (aL, dL … d1), each reconstructed at the input rate."""
    c = pywt.wavedec(x, "db5", level=LEVELS)
    out = []
    for i in range(len(c)):
        keep = [a if j == i else np.zeros_like(a) for j, a in enumerate(c)]
        out.append(pywt.waverec(keep, "db5")[: x.size])
    return out


def weakened(healthy: np.ndarray, broken: np.ndarray, f: float) -> np.ndarray:
    """``broken`` with a fraction ``f`` of its band levels' change from ``healthy`` left."""
    h, b = bands(healthy), bands(broken)
    return sum(y * (np.std(x) / np.std(y)) ** (1.0 - f) for x, y in zip(h, b, strict=True))


def pair_manifest(path: Path, fs: float, healthy: Path, broken: Path) -> Path:
    """A manifest at ``path`` of one vibration channel: ``healthy``, then ``broken`` (the
    broken tooth from its start)."""
    path.write_text(
        f'fs = {fs!r}\n[[channels]]\ncolumn = 0\nname = "vs"\nkind = "vs"\n'
        f'units = "unknown"\n\n[[recordings]]\nfile = "{healthy.as_posix()}"\n'
        'labels = { condition = "healthy" }\n\n[[recordings]]\n'
        f'file = "{broken.as_posix()}"\n'
        'labels = { condition = "defect", defect = "broken tooth", onset = 0.0 }\n',
        encoding="utf-8")
    return path


def cases(folder: Path, gain: float = 1.0) -> list[tuple[float, cl.Case]]:
    """One case per fraction: a manifest of the healthy file and the weakened broken one,
    times ``gain``."""
    spans, signals = cl.vibration(cl.DATA / "spectraquest.toml")
    (healthy_span, _), (healthy, broken) = spans, signals
    fs = healthy.fs
    out = []
    for f in FRACTIONS:
        wav = folder / f"broken_{f:g}.wav"
        y = gain * weakened(healthy.vs, broken.vs, f)
        wavfile.write(wav, int(fs), y.astype(np.float32))
        manifest = pair_manifest(folder / f"weakened_{f:g}.toml", fs,
                                 Path(healthy_span.recording.path), wav)
        half = (healthy_span.t_end - healthy_span.t_start) / 2
        out.append((f, cl.Case(f"weakened_{f:g}", f"{f:g} of the measured change", manifest,
                               half, SQ, figure=False)))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--gain", type=float, default=1.0,
                        help="scale each broken file by this factor too (default 1)")
    gain = parser.parse_args().gain
    if not (math.isfinite(gain) and gain > 0):
        parser.error(f"--gain: expected a positive factor, got {gain:g}")
    made = cl.cases_in_folder("gearwatch-weakened-", lambda folder: cases(folder, gain))
    if made is None:
        return 1
    tmp, runs = made
    rows, names = [], None
    for f, case in runs:
        r = cl.measure(case, tmp)
        names = names or cl.ordered(r.methods)
        healthy, broken = r.spans
        scores = {n: (cl.score_one(m, healthy), cl.score_one(m, broken))
                  for n, m in r.methods.items()}
        rows.append((f, scores))
    print("| change left | " + " | ".join(names) + " |")
    print("|---" * (1 + len(names)) + "|")
    for f, scores in rows:
        cells = []
        for n in names:
            healthy, broken = scores[n]
            found = f"{broken.delay:.1f} s" if broken.detected else "missed"
            false = "" if not healthy.false_alarms else f" · {healthy.false_alarms} FA"
            cells.append(found + false)
        print(f"| {f:g} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
