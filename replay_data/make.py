"""Regenerate the validation recordings of this folder from the offline model.

    python3 replay_data/make.py

Each recording is the VS channel (housing acceleration, m/s², 10 kHz, float32) of the
simulated paper rig (`drivers.simulated`), with sensor noise, as a compressed ``.npz`` with
its sampling rate; `manifest.toml` lists them in replay order with their labels.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drivers.simulated import SimulatedSource

HERE = Path(__file__).resolve().parent
SECONDS = 8.0
NOISE = 0.01  # m/s² RMS added by the channel, on top of the model's own sensor noise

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


def record(name: str, schedule: list, seed: int) -> None:
    src = SimulatedSource(schedule=schedule, channels={"vs": {"noise": NOISE}}, seed=seed,
                          duration=SECONDS)
    with src:
        x = np.concatenate([b.samples for b in src]).astype(np.float32)
    np.savez_compressed(HERE / name, vs=x, fs=np.float64(src.channels[0].fs))


def manifest() -> str:
    lines = ["# Validation recordings made by make.py from the offline model (paper rig, VS).",
             "# gearwatch replay replay_data/manifest.toml --baseline-seconds 4", "",
             "[[channels]]", 'column = "vs"', 'name = "vs"', 'kind = "vs"', 'units = "m/s^2"',
             ""]
    for name, (_, labels) in RECORDINGS.items():
        fields = ", ".join(f"{k} = {v!r}".replace("'", '"') for k, v in labels.items())
        lines += ["[[recordings]]", f'file = "{name}"', f"labels = {{ {fields} }}", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    for i, (name, (schedule, _)) in enumerate(RECORDINGS.items()):
        record(name, schedule, seed=i)
        print("wrote", HERE / name)
    (HERE / "manifest.toml").write_text(manifest(), encoding="utf-8")
