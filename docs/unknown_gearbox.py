"""Gearboxes nobody described, through speed and load changes; the table of
docs/validation.md, section "A gearbox nobody described".

    python3 docs/unknown_gearbox.py     # about five minutes on two cores

For each gearbox of `found_gear.GEARBOXES` (the phenomenological generator's, one or two
stages, 17 to 41 teeth on the input, 900 to 3000 rpm, 10 to 25.6 kHz) four recordings
without a tachometer or load channel are written and replayed as a user without gear data
or a model replays them: ``gearwatch replay FILE --profile baseline --baseline-seconds 8``.
Three run the schedule of docs/classics.py (60 s: a ramp to 0.7 × speed and back, load
steps to 1.2 ×, 0.8 × and 1 ×), healthy, then with a tooth's impacts (severity 1) or a
tooth losing 30 % of its mesh from 52 s; the fourth holds the nominal point for 40 s with
its d1 band's Peak median lifted 15 % from 20 s. The table gives, per gearbox, the false
alarms of the four over their judged healthy time (before each onset, after the learned 8 s)
and each fault's detection delay.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the generator lives with the tests that use it
sys.path.insert(0, str(ROOT / "docs"))

import gearsignal as gs  # noqa: E402
from classics import LOAD, ONSET, SPEED  # noqa: E402
from found_gear import GEARBOXES  # noqa: E402

LEARNED = 8.0
SEED = 5
FAULTS = {"impacts": ([gs.ToothFault(ONSET, 1.0)], {"defect": "tip"}),
          "stiffness": ([gs.ToothFault(ONSET, 0.3, kind="stiffness")], {"defect": "crack"})}


def recordings(params: gs.GearboxParams, folder: Path) -> dict[str, Path]:
    """The four recordings of one gearbox, by name."""
    out = {"healthy": gs.write_recording(
        gs.generate(params, 60.0, speed=SPEED, load=LOAD, seed=SEED),
        folder / "healthy.npz", {"condition": "healthy"})}
    for name, (faults, labels) in FAULTS.items():
        sig = gs.generate(params, 60.0, speed=SPEED, load=LOAD, faults=faults, seed=SEED)
        out[name] = gs.write_recording(sig, folder / f"{name}.npz",
                                       {"condition": "defect", "onset": ONSET, **labels})
    steady = gs.generate(params, 40.0, seed=SEED + 1)
    lifted = gs.lift_band(steady.vs, params.fs, band=1, ratio=1.15, onset=20.0)
    out["d1 +15 %"] = gs.write_recording(dataclasses.replace(steady, vs=lifted),
                                         folder / "shift.npz",
                                         {"condition": "defect", "defect": "tip",
                                          "onset": 20.0})
    return out


def replayed(path: Path) -> tuple[dict, str]:
    """The replay's one recording (its ``--json`` entry) and what it said on stderr."""
    run = subprocess.run([sys.executable, "-m", "monitor", "replay", str(path), "--profile",
                          "baseline", "--baseline-seconds", str(LEARNED), "--json", "-"],
                         capture_output=True, text=True, check=True)
    (rec,) = json.loads(run.stdout)["recordings"]
    return rec, run.stderr


def main() -> int:
    tmp = Path(tempfile.mkdtemp(prefix="gearwatch-unknown-"))
    names = ["healthy", *FAULTS, "d1 +15 %"]
    rows = ["| gearbox | speed from | false alarms | judged healthy | "
            + " | ".join(n for n in names[1:]) + " |",
            "|---|---|---|---|" + "---|" * (len(names) - 1)]
    for stages, rpm, fs in GEARBOXES:
        params = dataclasses.replace(gs.GearboxParams(), stages=stages, nominal_rpm=rpm, fs=fs)
        folder = tmp / f"{stages[0][0]}_{rpm:g}"
        folder.mkdir()
        fa, judged, healthy, cells, how = 0, 0.0, 0.0, [], "–"
        for name, path in recordings(params, folder).items():
            rec, said = replayed(path)
            fa += rec["false_alarms"]
            judged += rec["judged_seconds"]
            healthy += rec["healthy_seconds"]
            if name == "healthy":
                how = ("the mesh found" if "speed is tracked on that mesh line" in said
                       else "none (no mesh found)")
            else:
                cells.append(f"{rec['delay']:.1f} s" if rec["delay"] is not None else "missed")
        text = ", ".join(f"{a}:{b}" for a, b in stages)
        rows.append(f"| {text} at {rpm:g} rpm, {fs / 1000:g} kHz | {how} | {fa} | "
                    f"{judged:.0f} s of {healthy:.0f} s | " + " | ".join(cells) + " |")
        print(rows[-1], file=sys.stderr)
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
