"""Regenerate the validation recordings of this folder from the offline model.

    python3 replay_data/make.py

`manifest.toml` lists five recordings at the rig's one operating point: each is the VS channel
(housing acceleration, m/s², 10 kHz, float32) of the simulated paper rig
(`drivers.simulated`), with the sensor noise of the rig file (``vs_noise_rms``) and no more,
as a compressed ``.npz`` with its sampling rate.

`operating.toml` lists four at other operating points, on the rig's speed-controlled drive:
VS, ``tacho`` (gear 1, one 0/5 V pulse per turn) and ``torque`` (output shaft, N·m), all at
10 kHz. VS and torque pass a 16-bit digitiser (±8 m/s², ±8 N·m: steps of 2⁻¹² well below
the noise), which keeps the files small; each schedule is written beside its recording in
the manifest.

Each recording also gets a sidecar ``<file>.toml`` with its channels and labels, so that
``gearwatch replay replay_data/load_120.npz`` alone reads the tacho and the torque as the
manifest does (a file's own columns say no kind).
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from drivers.simulated import SimulatedSource
from offline_model.rig import load_rig

HERE = Path(__file__).resolve().parent
SECONDS = 8.0

#: file -> (defect schedule, labels)
RECORDINGS = {
    "healthy.npz": ([[0.0, "healthy"]], {"condition": "healthy"}),
    "tip_1mm.npz": ([[0.0, "tip_1mm"]],
                    {"condition": "defect", "defect": "tip", "size": 1e-3, "onset": 0.0}),
    "tip_2mm.npz": ([[0.0, "tip_2mm"]],
                    {"condition": "defect", "defect": "tip", "size": 2e-3, "onset": 0.0}),
    "crack.npz": ([[0.0, "crack"]], {"condition": "defect", "defect": "crack", "onset": 0.0}),
    "onset_tip_2mm.npz": ([[0.0, "healthy"], [4.0, "tip_2mm"]],
                          {"condition": "defect", "defect": "tip", "size": 2e-3, "onset": 4.0}),
}

RIG = load_rig()
SPEED, LOAD = RIG.speed_rpm, RIG.load_torque  # the nominal point: 1487 rpm, 1.26 N·m
RANGE, BITS = 8.0, 16
OPERATING_CHANNELS = {
    "vs": {"input_range": RANGE, "adc_bits": BITS},
    "tacho": {"pulses_per_rev": 1},
    "torque": {"input_range": RANGE, "adc_bits": BITS},
}


def _at(t: float, speed: float | None = None, load: float | None = None,
        ramp: float = 0.0) -> dict:
    """One operation entry; speed and load as multiples of the nominal ones."""
    entry = {"at": t, "ramp": ramp}
    if speed is not None:
        entry["speed_rpm"] = round(speed * SPEED, 3)
    if load is not None:
        entry["load_torque_Nm"] = round(load * LOAD, 4)
    return entry


#: file -> (seconds, operation schedule, defect schedule, labels, what it shows)
OPERATING = {
    "speed_075.npz": (SECONDS, [_at(0.0, speed=0.75, load=1.0)], [[0.0, "healthy"]],
                      {"condition": "healthy"}, "healthy at 0.75 × nominal speed"),
    "load_120.npz": (SECONDS, [_at(0.0, speed=1.0, load=1.2)], [[0.0, "healthy"]],
                     {"condition": "healthy"}, "healthy at 1.2 × nominal load"),
    "load_080.npz": (SECONDS, [_at(0.0, speed=1.0, load=0.8)], [[0.0, "healthy"]],
                     {"condition": "healthy"}, "healthy at 0.8 × nominal load"),
    "speed_ramp.npz": (40.0, [_at(0.0, speed=1.0, load=1.0), _at(6.0, speed=0.74, ramp=8.0),
                              _at(9.0, load=1.15), _at(18.0, load=0.85),
                              _at(24.0, speed=1.0, ramp=8.0), _at(28.0, load=1.15),
                              _at(34.0, load=1.0)],
                       [[0.0, "healthy"]], {"condition": "healthy"},
                       "healthy; speed nominal → 0.74 × (6–14 s) → nominal (24–32 s), load "
                       "steps to 1.15 × (9 s), 0.85 × (18 s), 1.15 × (28 s), 1 × (34 s)"),
    "changes_then_tip_1mm.npz": (
        40.0, [_at(0.0, speed=1.0, load=1.0), _at(8.0, speed=0.8, ramp=4.0),
               _at(14.0, load=1.15), _at(18.0, speed=1.0, ramp=4.0), _at(20.0, load=1.0)],
        [[0.0, "healthy"], [28.0, "tip_1mm"]],
        {"condition": "defect", "defect": "tip", "size": 1e-3, "onset": 28.0},
        "healthy at nominal; speed → 0.8 × (8–12 s) and back (18–22 s), load 1.15 × "
        "(14–20 s); nominal again from 22 s; 1 mm tip removal from 28 s"),
}


def source(name: str, seconds: float | None = None) -> SimulatedSource:
    """The simulated rig that records ``name`` (its first ``seconds``, if given)."""
    seed = [*RECORDINGS, *OPERATING].index(name)
    if name in RECORDINGS:
        schedule, _ = RECORDINGS[name]
        return SimulatedSource(schedule=schedule, channels=["vs"], seed=seed,
                               duration=SECONDS if seconds is None else seconds)
    duration, operation, schedule, _, _ = OPERATING[name]
    return SimulatedSource(schedule=schedule, operation=operation, channels=OPERATING_CHANNELS,
                           seed=seed, duration=duration if seconds is None else seconds)


def record(name: str) -> None:
    """Write ``name``: every channel as float32, then the sampling rate."""
    with source(name) as src:
        blocks = list(src)
    arrays = {c.name: np.concatenate([b.samples for b in blocks if b.channel == c.name])
              .astype(np.float32) for c in src.channels}
    np.savez_compressed(HERE / name, **arrays, fs=np.float64(src.channels[0].fs))


def _labels(labels: dict) -> str:
    fields = ", ".join(f"{k} = {v!r}".replace("'", '"') for k, v in labels.items())
    return f"labels = {{ {fields} }}"


#: the [[channels]] table of a recording at the nominal point, and of one with tacho and torque
NOMINAL_TABLE = ["[[channels]]", 'column = "vs"', 'name = "vs"', 'kind = "vs"',
                 'units = "m/s^2"', ""]
OPERATING_TABLE = ["[[channels]]", 'column = "vs"', 'name = "vs"', 'kind = "vs"',
                   'units = "m/s^2"', f"input_range = {RANGE!r}", f"adc_bits = {BITS}", "",
                   "[[channels]]", 'column = "tacho"', 'name = "tacho"', 'kind = "tacho"',
                   'units = "V"', "pulses_per_rev = 1", "",
                   "[[channels]]", 'column = "torque"', 'name = "torque"', 'kind = "load"',
                   'units = "N.m"', f"input_range = {RANGE!r}", f"adc_bits = {BITS}", ""]


def manifest() -> str:
    lines = ["# Validation recordings made by make.py from the offline model (paper rig, VS).",
             "# gearwatch replay replay_data/manifest.toml --baseline-seconds 4", "",
             *NOMINAL_TABLE]
    for name, (_, labels) in RECORDINGS.items():
        lines += ["[[recordings]]", f'file = "{name}"', _labels(labels), ""]
    return "\n".join(lines)


def operating_manifest() -> str:
    lines = ["# Validation recordings at other operating points, made by make.py from the",
             "# offline model: the paper rig on its speed-controlled drive (nominal "
             f"{SPEED:g} rpm, {LOAD:.3g} N·m);",
             f"# VS (16-bit, ±{RANGE:g} m/s²), a once-per-turn tacho of gear 1 and the "
             f"output torque (16-bit, ±{RANGE:g} N·m),",
             "# all at 10 kHz. The operating point of each is its schedule below (the",
             "# SimulatedSource 'operation' option).",
             "", *OPERATING_TABLE]
    for name, (seconds, operation, _, labels, what) in OPERATING.items():
        lines += textwrap.wrap(f"{what}; {seconds:g} s", 92, initial_indent="# ",
                               subsequent_indent="# ")
        lines += ["# operation = ["]
        lines += ["#   {" + ", ".join(f"{k} = {v!r}" for k, v in e.items()) + "},"
                  for e in operation]
        lines += ["# ]", "[[recordings]]", f'file = "{name}"', _labels(labels), ""]
    return "\n".join(lines)


def sidecar(name: str) -> str:
    """The sidecar of recording ``name``: its channels and labels, as its manifest gives them."""
    labels = RECORDINGS[name][1] if name in RECORDINGS else OPERATING[name][3]
    table = NOMINAL_TABLE if name in RECORDINGS else OPERATING_TABLE
    listed = "manifest.toml" if name in RECORDINGS else "operating.toml"
    return "\n".join([f"# {name}, made by make.py; listed in {listed} with the same channels",
                      "", _labels(labels), "", *table])


if __name__ == "__main__":
    for name in (*RECORDINGS, *OPERATING):
        record(name)
        (HERE / f"{name}.toml").write_text(sidecar(name), encoding="utf-8")
        print("wrote", HERE / name, "and its sidecar")
    (HERE / "manifest.toml").write_text(manifest(), encoding="utf-8")
    (HERE / "operating.toml").write_text(operating_manifest(), encoding="utf-8")
