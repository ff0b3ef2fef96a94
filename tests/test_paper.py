"""The paper's published ratios, distances to them and its conclusions checked."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offline_model.diagnostics import HEALTHY, CaseRun, Settings, Study
from offline_model.paper import (
    COMPARE_CASES,
    COMPARE_CHANNELS,
    agrees,
    claims,
    compare,
    comparisons,
    entries,
    paper_lookup,
    table_lookup,
)


def test_the_papers_model_lies_0_28_from_its_own_rig():
    """So no model can be within 0.10 of the one and 0.15 of the other: entry by entry
    |ln m/e| >= |ln p/e| - |ln m/p|, and averaged 0.28 - 0.10 = 0.18 > 0.15."""
    c = compare(paper_lookup("model", "vs"), "experiment", "vs")
    assert c.count == 8 and c.distance == pytest.approx(0.283, abs=1e-3)


def test_a_model_predicting_no_change_scores_0_37_against_the_ae_experiment():
    c = compare(lambda band, feature, case: 1.0, "experiment", "ae")
    assert c.count == 28 and c.distance == c.null == pytest.approx(0.366, abs=1e-3)
    # the four AE ratios the paper calls "decreased" (2 mm, the two top bands)
    words = [(e.band, e.feature) for e, _, _ in c.words]
    assert words == [((25_000.0, 50_000.0), "peak"), ((25_000.0, 50_000.0), "p2p"),
                     ((12_500.0, 25_000.0), "peak"), ((12_500.0, 25_000.0), "p2p")]


def test_bands_are_matched_by_their_edges_so_a_faster_ae_channel_compares_too():
    # a 200 kHz channel's d2 is the paper's AE d1 (25–50 kHz)
    lookup = table_lookup({"tip_1mm": {(25_000.0, 50_000.0): {"peak": 2.64}, None: {}}})
    assert lookup((25_000.0, 50_000.0), "peak", "tip_1mm") == 2.64
    assert lookup((12_500.0, 25_000.0), "peak", "tip_1mm") is None
    assert lookup(None, "peak", "tip_1mm") is None
    raw = [e for e in entries("experiment", "vs") if e.band is None]
    assert [(e.feature, e.value) for e in raw if e.case == "tip_1mm"] == [
        ("peak", 1.69), ("p2p", 1.92), ("rms", 0.79)]


def test_words_of_the_paper():
    assert agrees("decreased", 0.9) and not agrees("decreased", 1.02)
    assert agrees("not significant", 1.1) and not agrees("not significant", 1.3)
    with pytest.raises(ValueError):
        agrees("doubled", 2.0)


def handmade() -> Study:
    """A study of `COMPARE_CHANNELS` whose VS d2 rises ×1.5 / ×2 and raw Peak ×1.2 / ×1.4."""
    levels = {ch: np.ones((s.levels + 1, 3)) for ch, s in COMPARE_CHANNELS.items()}
    runs = {HEALTHY: CaseRun(HEALTHY, levels, levels, {}, {},
                             {ch: np.ones(3) for ch in COMPARE_CHANNELS})}
    for k, case in enumerate(COMPARE_CASES):
        lv = {ch: a.copy() for ch, a in levels.items()}
        raw = {ch: np.ones(3) for ch in COMPARE_CHANNELS}
        if case != "imbalance":
            lv["vs"][0, :2] = (1.2, 1.6)[k]  # d1 Peak and Peak-to-Peak
            lv["vs"][1, :2] = (1.5, 2.0)[k]  # d2
            raw["vs"] = np.array([(1.2, 1.4)[k]] * 2 + [0.8])
        else:
            lv["vs"][-1, 0] = 3.0  # a6 Peak: the shaft frequency
        runs[case] = CaseRun(case, lv, lv, {}, {}, raw)
    return Study("hand", "0" * 64, dict(COMPARE_CHANNELS), COMPARE_CASES, Settings(), runs)


def test_claims_are_checked_on_the_study():
    found = {c.text: c for c in claims(handmade())}
    band_vs_raw = found["The band 1250–2500 Hz is more sensitive than the raw signal (by "
                        "21–47 points of increase)"]
    assert band_vs_raw.status == "reproduced" and "+30 points" in band_vs_raw.evidence
    assert found["The raw signal's RMS falls by about 20 % with the defect"].status == (
        "reproduced")
    rises = found["Peak and Peak-to-Peak in 1250–5000 Hz rise with the tip removal and with "
                  "its size"]
    assert rises.status == "reproduced"
    assert found["1250–2500 Hz (d2) is the most sensitive band"].status == "reproduced"
    ae = [c for c in claims(handmade()) if c.text.startswith("AE")]
    assert len(ae) == 3 and all(c.status == "not reproduced" for c in ae)  # AE unmoved
    unbalance = [c for c in found.values() if c.where == "conclusion 2"][0]
    assert unbalance.status == "reproduced" and "×3.00" in unbalance.evidence
    assert [c.status for c in found.values()].count("not tested") == 1


def test_comparisons_put_the_model_beside_both_sources():
    rows, scores = comparisons(handmade())
    d2 = [r for r in rows if r["kind"] == "vs" and r["band"] == "1250–2500 Hz"
          and r["feature"] == "peak"][0]
    assert d2 == {"kind": "vs", "band": "1250–2500 Hz", "feature": "peak",
                  "model": "×1.50 / ×2.00", "paper_model": "×1.51 / ×1.85",
                  "paper_experiment": "×2.15 / ×2.40"}
    ae = {(s["channel"], s["against"]): s for s in scores}
    assert ae["ae@200k", "experiment"]["distance"] == pytest.approx(ae["ae@200k",
                                                                       "experiment"]["null"])
    vs = ae["vs", "model"]
    assert vs["count"] == 8 and math.isfinite(vs["distance"])
    assert ae["the paper's model (vs)", "experiment"]["distance"] == pytest.approx(0.283,
                                                                                   abs=1e-3)
