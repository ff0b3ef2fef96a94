"""Gearboxes nobody described, through load steps and a speed ramp; the table of
docs/validation.md, section "A gearbox nobody described".

    python3 docs/unknown_gearbox.py     # about two minutes on two cores

For each gearbox of `found_gear.GEARBOXES` (the phenomenological generator's, one or two
stages, 17 to 41 teeth on the input, 900 to 3000 rpm, 10 to 25.6 kHz) six recordings
without a tachometer or load channel are written and replayed as a user without gear data
or a model replays them: ``gearwatch replay FILE --profile baseline --baseline-seconds 8``.
Three hold the nominal speed through load steps to 1.2 ×, 0.8 × and back to 1 × (`LOAD`,
44 s), healthy, then with a tooth's impacts (severity 1) or a tooth losing 30 % of its mesh
from 36 s; one ramps the speed to 0.7 × and back (`SPEED`, 40 s); one holds the nominal
point for 40 s with its d1 band's Peak median lifted 15 % from 20 s, and the same with the
band that holds the first mesh fundamental lifted instead (`mesh_band`). The table gives, per
gearbox, the false alarms over each schedule's judged healthy time (after the learned 8 s,
before an onset) and each fault's detection delay.

    python3 docs/unknown_gearbox.py --builtin

does the same at the built-in profile's 10 kHz, replayed as a user who gives no profile at
all does: ``gearwatch replay FILE --baseline-seconds 8`` (the paper rig's model; the replay
looks for the gear just the same).

    python3 docs/unknown_gearbox.py --gears

replays them as a user who knows the gearbox: ``--profile baseline --gears Z:Z[,Z:Z] --rpm
RPM`` (no model; the speed and the load followed by the input pinion's mesh line).
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the generator lives with the tests that use it
sys.path.insert(0, str(ROOT / "docs"))

import gearsignal as gs  # noqa: E402
from found_gear import FOUND, GEARBOXES  # noqa: E402

LEARNED = 8.0
SEED = 5
# a brake's torque takes a moment to change: steps of 0.2 s, 8 s apart
LOAD = [gs.Change(14.0, 1.2, ramp=0.2), gs.Change(22.0, 0.8, ramp=0.2),
        gs.Change(30.0, 1.0, ramp=0.2)]
SPEED = [gs.Change(12.0, 0.7, ramp=6.0), gs.Change(24.0, 1.0, ramp=6.0)]
ONSET = 36.0  # s, 6 s after the last load step
FAULTS = {"impacts": ([gs.ToothFault(ONSET, 1.0)], {"defect": "tip"}),
          "stiffness": ([gs.ToothFault(ONSET, 0.3, kind="stiffness")], {"defect": "crack"})}


def recordings(params: gs.GearboxParams, folder: Path) -> dict[str, Path]:
    """The six recordings of one gearbox, by name."""
    healthy = {"condition": "healthy"}
    out = {"load steps": gs.write_recording(
        gs.generate(params, 44.0, load=LOAD, seed=SEED), folder / "load.npz", healthy)}
    out["speed ramp"] = gs.write_recording(gs.generate(params, 40.0, speed=SPEED, seed=SEED),
                                           folder / "speed.npz", healthy)
    for name, (faults, labels) in FAULTS.items():
        sig = gs.generate(params, 44.0, load=LOAD, faults=faults, seed=SEED)
        out[name] = gs.write_recording(sig, folder / f"{name}.npz",
                                       {"condition": "defect", "onset": ONSET, **labels})
    steady = gs.generate(params, 40.0, seed=SEED + 1)
    lifted = gs.lift_band(steady.vs, params.fs, band=1, ratio=1.15, onset=20.0)
    out["d1 +15 %"] = gs.write_recording(dataclasses.replace(steady, vs=lifted),
                                         folder / "shift.npz",
                                         {"condition": "defect", "defect": "tip",
                                          "onset": 20.0})
    band = mesh_band(params)
    lifted = gs.lift_band(steady.vs, params.fs, band=band, ratio=1.15, onset=20.0)
    out[f"d{band} +15 %"] = gs.write_recording(dataclasses.replace(steady, vs=lifted),
                                               folder / "mesh_shift.npz",
                                               {"condition": "defect", "defect": "band lift",
                                                "onset": 20.0})
    return out


def mesh_band(params: gs.GearboxParams) -> int:
    """The octave band d1, d2, … that holds the first stage's mesh fundamental."""
    teeth, _ = params.stages[0]
    return int(math.log2(params.fs / (teeth * params.nominal_rpm / 60.0)))


#: The built-in profile's sampling rate, Hz (`--builtin`).
BUILTIN_FS = 10_000.0


def replayed(path: Path, builtin: bool = False, gears: list[str] = ()) -> tuple[dict, str]:
    """The replay's one recording (its ``--json`` entry) and what it said on stderr; with no
    profile given where ``builtin``; ``gears``: more options (``--gears … --rpm …``)."""
    profile = [] if builtin else ["--profile", "baseline"]
    run = subprocess.run([sys.executable, "-m", "monitor", "replay", str(path), *profile,
                          "--baseline-seconds", str(LEARNED), "--json", "-", *gears],
                         capture_output=True, text=True, check=True)
    (rec,) = json.loads(run.stdout)["recordings"]
    return rec, run.stderr


def main(builtin: bool = False, given: bool = False) -> int:
    tmp = Path(tempfile.mkdtemp(prefix="gearwatch-unknown-"))
    rows = [f"| gearbox | {'gears given' if given else 'mesh found'} | load steps, healthy | "
            "speed ramp, healthy | "
            "impacts after the steps | stiffness loss after the steps | d1 +15 % | "
            "mesh fundamental's band +15 % |",
            "|---|---|---|---|---|---|---|---|"]
    for stages, rpm, fs in GEARBOXES:
        fs = BUILTIN_FS if builtin else fs
        params = dataclasses.replace(gs.GearboxParams(), stages=stages, nominal_rpm=rpm, fs=fs)
        folder = tmp / f"{stages[0][0]}_{rpm:g}"
        folder.mkdir()
        text = ", ".join(f"{a}:{b}" for a, b in stages)
        gears = ["--gears", text.replace(" ", ""), "--rpm", f"{rpm:g}"] if given else []
        cells, found = [], "–"
        for name, path in recordings(params, folder).items():
            rec, said = replayed(path, builtin, gears)
            if given:
                found = f"--gears {gears[1]} --rpm {rpm:g}"
            elif name == "load steps":
                m = FOUND.search(said)
                found = f"{m.group(2)} @ {float(m.group(3)):.2f} Hz" if m else "none"
            fa = f"{rec['false_alarms']} FA"
            if rec["labels"]["condition"] == "healthy":
                cells.append(f"{fa} in {rec['judged_seconds']:.0f} s")
            else:
                hit = f"{rec['delay']:.1f} s" if rec["delay"] is not None else "missed"
                if name.startswith("d") and name != "d1 +15 %":
                    hit = f"{name.split()[0]}: {hit}"
                cells.append(hit + (f" · {fa}" if rec["false_alarms"] else ""))
        rows.append(f"| {text} at {rpm:g} rpm, {fs / 1000:g} kHz | {found} | "
                    + " | ".join(cells) + " |")
        print(rows[-1], file=sys.stderr)
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main(builtin="--builtin" in sys.argv[1:], given="--gears" in sys.argv[1:]))
