"""The gear a replay finds by itself, on gearboxes whose teeth and speeds are known; the
table of docs/validation.md, section "The gear a replay finds".

    python3 docs/found_gear.py          # about ten minutes on two cores

For each of five gearboxes of the phenomenological generator (``tests/gearsignal.py``: one
or two stages, 17 to 41 teeth on the input, 900 to 3000 rpm, 10 to 25.6 kHz) and each of
`SEEDS` seeds, 12 s of the healthy gearbox at a steady point are written as a recording and
replayed as a user without gear data replays it:
``gearwatch replay FILE --profile baseline --baseline-seconds 4`` (the first 4 s learned,
the other 8 judged). The table gives what the replay said it found against the gearbox's
meshes, and the false alarms its bands and its found gear's TSA raised on the judged time.
"""

from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the generator lives with the tests that use it

import gearsignal as gs  # noqa: E402

#: (stages, input rpm, sampling rate Hz)
GEARBOXES = (
    (((30, 47),), 1487.0, 10_000.0),
    (((23, 61),), 1800.0, 25_600.0),
    (((17, 29),), 3000.0, 12_800.0),
    (((41, 67), (19, 53)), 900.0, 20_000.0),
    (((32, 80), (48, 64)), 1776.0, 12_800.0),
)
SEEDS = 8
SECONDS, LEARNED = 12.0, 4.0
FOUND = re.compile(r"a gear mesh at ([\d.]+) Hz .*?, (\d+) teeth on a shaft at ([\d.]+) Hz")


def meshes(stages, rpm: float) -> list[tuple[int, float]]:
    """(teeth, shaft Hz) of every gear of a train: each mesh as seen from either shaft."""
    out, hz = [], rpm / 60.0
    for driving, driven in stages:
        out += [(driving, hz), (driven, hz * driving / driven)]
        hz *= driving / driven
    return out


def main() -> int:
    tmp = Path(tempfile.mkdtemp(prefix="gearwatch-found-"))
    rows = []
    for stages, rpm, fs in GEARBOXES:
        params = dataclasses.replace(gs.GearboxParams(), stages=stages, nominal_rpm=rpm, fs=fs)
        found, right, band_fa, tsa_fa, judged = [], 0, 0, 0, 0.0
        for seed in range(SEEDS):
            path = gs.write_recording(gs.generate(params, SECONDS, seed=seed),
                                      tmp / f"{len(rows)}_{seed}.npz", {"condition": "healthy"})
            run = subprocess.run([sys.executable, "-m", "monitor", "replay", str(path),
                                  "--profile", "baseline", "--baseline-seconds", str(LEARNED),
                                  "--json", "-"], capture_output=True, text=True, check=True)
            report = json.loads(run.stdout)
            m = FOUND.search(run.stderr)
            if m and "too few TSAs" not in run.stderr:
                teeth, shaft = int(m.group(2)), float(m.group(3))
                found.append(f"{teeth} @ {shaft:.2f} Hz")
                right += any(z == teeth and abs(shaft / f - 1) < 2e-3
                             for z, f in meshes(stages, rpm))
            rising = [a for a in report["alarms"] if a["level"] in ("alert", "danger")]
            band_fa += sum(a["channel"] == "vs" for a in rising)
            tsa_fa += sum(a["channel"] == "vs.tsa" for a in rising)
            judged += SECONDS - LEARNED
        stages_text = ", ".join(f"{a}:{b}" for a, b in stages)
        rows.append(f"| {stages_text} at {rpm:g} rpm, {fs / 1000:g} kHz | "
                    f"{len(found)} of {SEEDS} | {right} of {len(found)} | "
                    f"{', '.join(sorted(set(found))) or '–'} | {band_fa} | {tsa_fa} | "
                    f"{judged / 60:.1f} min |")
        print(rows[-1], file=sys.stderr)
    print("| gearbox | TSA watched | a mesh of the gearbox | found | bands' false alarms | "
          "TSA's false alarms | judged |")
    print("|---" * 7 + "|")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
