"""The paper's published ratios, and how far the model lies from them.

Skrickij et al. give ratios of a band feature with 1 mm and 2 mm of tip removed to the
healthy gear's, from their model (§4, Figs. 6–7) and from their rig (Figs. 8–13, Table 1).
They are transcribed here per (source, channel, band, feature) as ``(1 mm, 2 mm)``; a band is
named by its edges in Hz, so any acquisition whose octave edges coincide compares with it (the
paper's AE at 100 kHz, d1 25–50 kHz, is the d2 of an AE channel at 200 kHz), and ``None``
stands for the undecomposed ("raw") signal. Where the paper gives no number, the entry is a
word instead: ``"decreased"`` or ``"not significant"``.

Reading notes (where the printed text is ambiguous):

- §4 names 1250–2500 Hz "d1" and 2500–5000 Hz "d2" when it reports the rig (Figs. 8–9);
  Table 1 settles it: the 2.15/2.40 Peak ratios are those of 1250–2500 Hz (d2).
- The AE X3 values for 2 mm list "d5" twice (1.19, then 1.32); the first is read as d4.
- "In d1 and d2 parameter X1 decreased" (AE, 2 mm) is read as a ratio below 1.

`distance` is the mean |ln(model / paper)| over the numbers a reference gives; the null model,
which predicts no change at all (every ratio 1), is the mean |ln(paper)|.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass

import numpy as np

from monitor.events import FEATURES

from .diagnostics import NOISE_MARGIN, ChannelSetup, Study

Ratio = float | str
#: (f_lo, f_hi) of a band in Hz; None: the raw signal
BandEdges = tuple[float, float] | None
CASES = ("tip_1mm", "tip_2mm")

_VS = {"d1": (2500.0, 5000.0), "d2": (1250.0, 2500.0)}
_AE = {f"d{k}": (50_000.0 / 2**k, 100_000.0 / 2**k) for k in range(1, 10)}

#: source -> channel kind -> band edges -> feature -> (1 mm, 2 mm)
PUBLISHED: dict[str, dict[str, dict[BandEdges, dict[str, tuple[Ratio, Ratio]]]]] = {
    "model": {  # Figs. 6–7
        "vs": {
            _VS["d1"]: {"peak": (1.25, 1.43), "p2p": (1.14, 1.28),
                        "rms": ("not significant", "not significant")},
            _VS["d2"]: {"peak": (1.51, 1.85), "p2p": (1.45, 1.80),
                        "rms": ("not significant", "not significant")},
        },
    },
    "experiment": {
        "vs": {  # Figs. 8–9 and Table 1
            _VS["d1"]: {"peak": (1.53, 1.67), "p2p": (1.56, 1.71)},
            _VS["d2"]: {"peak": (2.15, 2.40), "p2p": (2.19, 2.38), "rms": (1.05, 1.04)},
            None: {"peak": (1.69, 1.94), "p2p": (1.92, 2.17), "rms": (0.79, 0.80)},
        },
        "ae": {  # Figs. 11–13
            _AE["d1"]: {"peak": (2.64, "decreased"), "p2p": (2.41, "decreased"),
                        "rms": (2.49, 1.69)},
            _AE["d2"]: {"peak": (3.88, "decreased"), "p2p": (3.57, "decreased"),
                        "rms": (1.18, 1.64)},
            _AE["d3"]: {"p2p": (1.02, 1.79)},
            _AE["d4"]: {"peak": (1.20, 1.36), "p2p": (1.19, 1.30), "rms": (1.09, 1.19)},
            _AE["d5"]: {"peak": (1.11, 1.36), "p2p": (1.09, 1.39), "rms": (1.13, 1.32)},
            _AE["d6"]: {"peak": (1.08, 1.16), "p2p": (1.11, 1.18), "rms": (1.03, 1.15)},
        },
    },
}


@dataclass(frozen=True)
class Entry:
    """One published ratio: where it comes from and what it says."""

    source: str
    kind: str
    band: BandEdges
    feature: str
    case: str
    value: Ratio

    @property
    def numeric(self) -> bool:
        return isinstance(self.value, float)


def entries(source: str, kind: str) -> Iterator[Entry]:
    """Every published ratio of ``source`` ("model", "experiment") for channel ``kind``."""
    for band, features in PUBLISHED.get(source, {}).get(kind, {}).items():
        for feature, pair in features.items():
            for case, value in zip(CASES, pair, strict=True):
                yield Entry(source, kind, band, feature, case, value)


def band_label(band: BandEdges) -> str:
    """``"2500–5000 Hz"``, or ``"raw"``."""
    return "raw" if band is None else f"{band[0]:g}–{band[1]:g} Hz"


#: a model's ratio for (band edges or None, feature, case), or None where it has none
Lookup = Callable[[BandEdges, str, str], float | None]


def agrees(value: Ratio, ratio: float) -> bool:
    """Whether a model ratio agrees with a word of the paper (numbers are not words)."""
    if value == "decreased":
        return ratio < 1.0
    if value == "not significant":
        return abs(math.log(ratio)) < math.log(1.2)  # the profile's noise margin
    raise ValueError(f"not a word of the paper: {value!r}")


@dataclass(frozen=True)
class Comparison:
    """How a model compares with one source of the paper on one channel.

    Attributes
    ----------
    distance : float
        Mean |ln(model / paper)| over the numeric entries the model has (nan without any).
    null : float
        The same for a model predicting no change (every ratio 1).
    count : int
        Numeric entries compared.
    words : tuple of (Entry, float, bool)
        The paper's words with the model's ratio and whether they agree.
    """

    distance: float
    null: float
    count: int
    words: tuple[tuple[Entry, float, bool], ...]


def compare(lookup: Lookup, source: str, kind: str, bands_only: bool = True) -> Comparison:
    """Compare a model's ratios (``lookup``) with the paper's ``source`` for ``kind``;
    ``bands_only`` leaves the raw signal out of the distance."""
    logs, null, words = [], [], []
    for e in entries(source, kind):
        if bands_only and e.band is None:
            continue
        r = lookup(e.band, e.feature, e.case)
        if r is None:
            continue
        if e.numeric:
            logs.append(abs(math.log(r / e.value)))
            null.append(abs(math.log(e.value)))
        else:
            words.append((e, r, agrees(e.value, r)))
    return Comparison(_mean(logs), _mean(null), len(logs), tuple(words))


def _mean(x: list[float]) -> float:
    return sum(x) / len(x) if x else math.nan


def paper_lookup(source: str, kind: str) -> Lookup:
    """The paper's own numbers of ``source`` as a lookup (to compare its model with its rig)."""
    table = PUBLISHED[source][kind]

    def lookup(band: BandEdges, feature: str, case: str) -> float | None:
        value = table.get(band, {}).get(feature, (None, None))[CASES.index(case)]
        return value if isinstance(value, float) else None

    return lookup


def table_lookup(ratios: Mapping[str, Mapping[tuple[float, float] | None, Mapping[str, float]]]
                 ) -> Lookup:
    """A lookup over ``{case: {band edges or None: {feature: ratio}}}``; bands are matched
    by their edges to 1e-6."""

    def lookup(band: BandEdges, feature: str, case: str) -> float | None:
        for edges, row in ratios.get(case, {}).items():
            if edges is None or band is None:
                if edges is band:
                    return row.get(feature)
            elif math.isclose(edges[0], band[0], rel_tol=1e-6) and math.isclose(
                    edges[1], band[1], rel_tol=1e-6):
                return row.get(feature)
        return None

    return lookup


# -- a study against the paper ------------------------------------------------------------

#: The cases and channels `gearwatch model compare` simulates: the paper's two tip removals
#: and an added unbalance; VS as the paper, AE as the paper (100 kHz) and at 200 kHz, where
#: the R15a's 75 kHz resonance lies inside d1 and d2 … d10 are the paper's d1 … d9.
COMPARE_CASES = ("tip_1mm", "tip_2mm", "imbalance")
COMPARE_CHANNELS = {"vs": ChannelSetup("vs", 10_000.0, 6),
                    "ae@200k": ChannelSetup("ae", 200_000.0, 10),
                    "ae": ChannelSetup("ae", 100_000.0, 9)}


def study_ratios(study: Study, channel: str, side: str = "ratio") -> dict:
    """``{case: {band edges or None: {feature: ratio}}}`` of a study's channel, the raw
    signal under None; ``side`` "low" or "high" takes its `Envelope` instead."""
    bands = study.channels[channel].bands
    out = {}
    for c in study.cases:
        if side == "ratio":
            r, raw = study.ratios(channel, c), study.raw_ratios(channel, c)
        else:
            e = study.envelope
            r = (e.low if side == "low" else e.high)[channel][c]
            raw = (e.raw_low if side == "low" else e.raw_high)[channel][c]
        out[c] = {(b.f_lo, b.f_hi): dict(zip(FEATURES, map(float, r[i]), strict=True))
                  for i, b in enumerate(bands)}
        out[c][None] = dict(zip(FEATURES, map(float, raw), strict=True))
    return out


def study_lookup(study: Study, channel: str, side: str = "ratio") -> Lookup:
    """`table_lookup` of `study_ratios`."""
    return table_lookup(study_ratios(study, channel, side))


@dataclass(frozen=True)
class Claim:
    """One conclusion of the paper, checked against a study.

    ``status`` is "reproduced", "not reproduced" or "not tested"; ``evidence`` says with
    which numbers (or why not tested).
    """

    text: str
    where: str
    status: str
    evidence: str


def _pct(r: float) -> str:
    return f"{(r - 1) * 100:+.0f} %"


def claims(study: Study, vs: str = "vs", ae: str = "ae@200k") -> list[Claim]:
    """The paper's conclusions, each checked on ``study`` (the cases of `COMPARE_CASES`,
    the channels of `COMPARE_CHANNELS`)."""
    lk = study_lookup(study, vs)
    feats = ("peak", "p2p")
    vs_bands = (_VS["d1"], _VS["d2"])
    out = []

    r = {(b, f, c): lk(b, f, c) for b in vs_bands for f in feats for c in CASES}
    grows = all(r[b, f, "tip_1mm"] > 1 and r[b, f, "tip_2mm"] > r[b, f, "tip_1mm"]
                for b in vs_bands for f in feats)
    out.append(Claim(
        "Peak and Peak-to-Peak in 1250–5000 Hz rise with the tip removal and with its size",
        "§4, Fig. 6", "reproduced" if grows else "not reproduced",
        "; ".join(f"{band_label(b)} {f} ×{r[b, f, 'tip_1mm']:.2f} / ×{r[b, f, 'tip_2mm']:.2f}"
                  for b in vs_bands for f in feats)))

    setup = study.channels[vs]
    score = {b.name: np.mean([np.log(study.ratios(vs, c)[i, FEATURES.index(f)])
                              for c in CASES for f in feats])
             for i, b in enumerate(setup.bands)}
    top = max(score, key=score.get)
    out.append(Claim(
        "1250–2500 Hz (d2) is the most sensitive band", "§4, conclusion 3",
        "reproduced" if top == "d2" else "not reproduced",
        "mean log ratio of Peak and Peak-to-Peak over both sizes: " + ", ".join(
            f"{b} {math.exp(v):.2f}" for b, v in sorted(score.items(), key=lambda x: -x[1])[:3])))

    rms = [lk(b, "rms", c) for b in vs_bands for c in CASES]
    out.append(Claim(
        "RMS in 1250–5000 Hz changes not significantly", "§4, Fig. 7",
        "reproduced" if all(agrees("not significant", x) for x in rms) else "not reproduced",
        "RMS ×" + " / ×".join(f"{x:.2f}" for x in rms) + " (d1 1 mm, 2 mm, d2 1 mm, 2 mm)"))

    gains = {(f, c): (lk(_VS["d2"], f, c) - lk(None, f, c)) * 100 for f in feats for c in CASES}
    paper = {(f, c): (PUBLISHED["experiment"]["vs"][_VS["d2"]][f][k]
                      - PUBLISHED["experiment"]["vs"][None][f][k]) * 100
             for f in feats for k, c in enumerate(CASES)}
    out.append(Claim(
        "The band 1250–2500 Hz is more sensitive than the raw signal (by 21–47 points of "
        "increase)", "§4, Table 1, conclusion 3",
        "reproduced" if all(g > 0 for g in gains.values()) else "not reproduced",
        "; ".join(f"{f} {c.replace('tip_', '')}: d2 {_pct(lk(_VS['d2'], f, c))} against raw "
                  f"{_pct(lk(None, f, c))} ({gains[f, c]:+.0f} points; paper "
                  f"{paper[f, c]:+.0f})" for f in feats for c in CASES)))

    raw_rms = [lk(None, "rms", c) for c in CASES]
    out.append(Claim(
        "The raw signal's RMS falls by about 20 % with the defect", "Table 1",
        "reproduced" if all(x < 0.9 for x in raw_rms) else "not reproduced",
        "raw RMS " + " / ".join(_pct(x) for x in raw_rms)))

    if ae in study.channels:
        la = study_lookup(study, ae)
        low = [_AE["d4"], _AE["d5"], _AE["d6"]]
        vals = [la(b, f, c) for b in low for f in feats for c in CASES]
        out.append(Claim(
            "AE Peak and Peak-to-Peak rise in 781–6250 Hz with both sizes (\"no errors in "
            "detecting defects\")", "§4, Figs. 11–12, conclusion 3",
            "reproduced" if all(v > 1.0 for v in vals) else "not reproduced",
            f"{min(vals):.2f}–{max(vals):.2f} over d4–d6 of the paper's AE bands"))
        rms = [la(b, "rms", c) for b in (_AE["d1"], _AE["d2"], *low) for c in CASES]
        out.append(Claim(
            "AE RMS rises with the defect, unlike the VS RMS", "§4, Fig. 13",
            "reproduced" if np.mean(np.log(rms)) > math.log(1.1) else "not reproduced",
            f"AE RMS ×{min(rms):.2f}–×{max(rms):.2f} in the paper's d1, d2, d4–d6 (paper "
            "×1.03–×2.49)"))
        top = [la(b, f, "tip_1mm") for b in (_AE["d1"], _AE["d2"]) for f in feats]
        fall = [la(b, f, "tip_2mm") for b in (_AE["d1"], _AE["d2"]) for f in feats]
        out.append(Claim(
            "AE gains most above 12.5 kHz at 1 mm (×2.4–×3.9) and falls there at 2 mm",
            "§4, Figs. 11–12", "reproduced" if min(top) > 2 and max(fall) < 1 else
            "not reproduced",
            f"1 mm ×{min(top):.2f}–×{max(top):.2f}, 2 mm ×{min(fall):.2f}–×{max(fall):.2f} "
            "in the paper's d1–d2"))

    if "imbalance" in study.cases:
        r = [lk(b, f, "imbalance") for b in vs_bands for f in feats]
        low = study.ratios(vs, "imbalance")[-1, FEATURES.index("peak")]
        out.append(Claim(
            "With shaft imbalance in the model, Peak and Peak-to-Peak of 1250–5000 Hz are the "
            "features sensitive to the tooth defect", "conclusion 2",
            "reproduced" if all(abs(math.log(x)) < math.log(NOISE_MARGIN) for x in r)
            else "not reproduced",
            f"an added 250 g·mm (G45) moves them by ×{min(r):.2f}–×{max(r):.2f} and the "
            f"{setup.bands[-1].name} (0–{setup.bands[-1].f_hi:g} Hz) Peak by ×{low:.2f}: it "
            "does not pass for a tooth defect"))

    out.append(Claim(
        "The frequency intervals of other gear ratios follow from the model", "conclusion 4",
        "not tested", "the model runs any rig file, but no measurement of another gear set "
        "is at hand"))
    return out


def _pair(values: tuple) -> str:
    return " / ".join("—" if v is None else (f"×{v:.2f}" if isinstance(v, float) else v)
                      for v in values)


def comparisons(study: Study) -> tuple[list[dict], list[dict]]:
    """The side-by-side table and the distances of a study of `COMPARE_CHANNELS`.

    Returns
    -------
    rows : list of dict
        One per (channel kind, band, feature) the paper reports: ``kind``, ``band``,
        ``feature`` and ``model``, ``paper_model``, ``paper_experiment`` as "×1 mm / ×2 mm"
        text (with the envelope's range when the study has one).
    scores : list of dict
        ``channel``, ``against``, ``count``, ``distance`` and ``null`` of each model channel
        against each source that reports its kind (`compare`; the raw signal apart).
    """
    model_of = {"vs": "vs", "ae": "ae@200k"}
    rows = []
    for kind, channel in model_of.items():
        lk = study_lookup(study, channel)
        lo = study_lookup(study, channel, "low") if study.envelope else None
        hi = study_lookup(study, channel, "high") if study.envelope else None
        keys = dict.fromkeys((e.band, e.feature) for src in PUBLISHED
                             for e in entries(src, kind))
        for band, feature in keys:
            def model(case, band=band, feature=feature, lk=lk, lo=lo, hi=hi) -> str:
                text = f"×{lk(band, feature, case):.2f}"
                if lo is not None:
                    text += f" [{lo(band, feature, case):.2f}–{hi(band, feature, case):.2f}]"
                return text

            published = {src: tuple(PUBLISHED[src].get(kind, {}).get(band, {}).get(
                feature, (None, None))) for src in PUBLISHED}
            rows.append({"kind": kind, "band": band_label(band), "feature": feature,
                         "model": " / ".join(model(c) for c in CASES),
                         "paper_model": _pair(published["model"]),
                         "paper_experiment": _pair(published["experiment"])})
    scores = []
    for channel in ("vs", "ae@200k", "ae"):
        if channel not in study.channels:
            continue
        kind = study.channels[channel].kind
        for src in PUBLISHED:
            c = compare(study_lookup(study, channel), src, kind)
            if c.count:
                scores.append({"channel": channel, "against": src, "count": c.count,
                               "distance": c.distance, "null": c.null})
    c = compare(paper_lookup("model", "vs"), "experiment", "vs")
    scores.append({"channel": "the paper's model (vs)", "against": "experiment",
                   "count": c.count, "distance": c.distance, "null": c.null})
    return rows, scores
