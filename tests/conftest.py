"""Shared fixtures: the real recordings in ``../shared/data`` beside the checkout."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("GEARWATCH_SHARED_DATA", REPO.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Folder of the real recordings; tests needing it skip where it is not laid out."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real recordings not found at {SHARED_DATA} (set GEARWATCH_SHARED_DATA)")
    return SHARED_DATA


@pytest.fixture(scope="session")
def dta(shared_data) -> Path:
    """The real AEwin recording: 8 hits, 8 waveforms of 3072 samples at 10 MHz."""
    return shared_data / "mistras-dta" / "210527-CH1-15.DTA"


@pytest.fixture(scope="session")
def reference(shared_data):
    """Its reference decode by mistrasdta's read_bin: (hit records, waveform records)."""
    import numpy as np

    with np.load(shared_data / "mistras-dta" / "210527-CH1-15.npz") as ref:
        return ref["rec"], ref["wfm"]


def _tiny_profile_dict() -> dict:
    """A valid thresholds profile of one channel "vs" at fs = 1 kHz, 2 levels (d1, d2, a2).

    Healthy levels are peak 1, p2p 2, rms 0.5 in every band; d1 and d2 peak and p2p are
    monitored with alert at ×1.2 and danger at ×1.5; the three defect signatures differ in
    which band rises.
    """
    import math

    names, feats = ("d1", "d2", "a2"), ("peak", "p2p", "rms")
    healthy = {b: {"peak": 1.0, "p2p": 2.0, "rms": 0.5} for b in names}
    rises = {"tip_1mm": {"d1": 1.25, "d2": 1.25}, "tip_2mm": {"d1": 1.6, "d2": 1.6},
             "crack": {"d1": 1.6, "d2": 1.0}}
    ratios = {c: {b: {f: (r.get(b, 1.0) if f != "rms" else 1.0) for f in feats} for b in names}
              for c, r in rises.items()}
    keys = [f"{b}.{f}" for b in ("d1", "d2") for f in ("peak", "p2p")]
    kinds = {"tip_1mm": ("tip_removal", 1e-3), "tip_2mm": ("tip_removal", 2e-3),
             "crack": ("crack", 1e-3)}
    return {
        "schema": "gearwatch.thresholds/1",
        "provenance": {"rig": "tiny", "rig_sha256": "0" * 64, "package_version": "0",
                       "seed": 0, "date": "2026-01-01T00:00:00Z", "duration": 1.0,
                       "transient": 0.1, "dt": 1e-6, "aggregate": "median of windows",
                       "noise_margin": 1.1, "dynamic_range_db": 40.0},
        "wavelet": "db5", "band_signal": "reconstructed", "window": 0.2, "hop": 0.1,
        "cases": list(rises),
        "channels": {"vs": {
            "kind": "vs", "fs": 1000.0, "levels": 2, "units": "m/s^2",
            "bands": [{"band": "d1", "f_lo": 250.0, "f_hi": 500.0},
                      {"band": "d2", "f_lo": 125.0, "f_hi": 250.0},
                      {"band": "a2", "f_lo": 0.0, "f_hi": 125.0}],
            "features": list(feats), "healthy": healthy, "ratios": ratios,
            "thresholds": [{"band": b, "feature": f, "alert_ratio": 1.2, "danger_ratio": 1.5,
                            "alert": 1.2 * healthy[b][f], "danger": 1.5 * healthy[b][f]}
                           for b in ("d1", "d2") for f in ("peak", "p2p")],
            "ranking": [{"band": b, "feature": f, "score": 1.0} for b in names for f in feats],
            "signature_keys": keys,
            "signatures": [{"case": c, "type": kinds[c][0], "size": kinds[c][1], "unit": "m",
                            "vector": [math.log(ratios[c][k.split(".")[0]][k.split(".")[1]])
                                       for k in keys]} for c in rises],
        }},
    }


@pytest.fixture
def tiny_profile_dict() -> dict:
    """A fresh, valid thresholds profile as its JSON dict (see `_tiny_profile_dict`)."""
    return _tiny_profile_dict()
