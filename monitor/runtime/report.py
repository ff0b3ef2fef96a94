"""The replay report (``gearwatch replay … --report DIR``): what the monitor saw, as plots.

`FeatureLog` keeps, while `monitor.runtime.validation.replay` runs, every window's band
features and the limits each channel was judged by (in bounded memory); `write_report` then
draws, for each recording and channel, every armed band feature against the recording's time
with its alert and danger limits as step lines (they change with the operating bin), the
labelled onset, the alarms raised and the stretches the baseline was learned over, and writes
``index.html``: detection rate, false alarms per hour and delays, per recording and overall,
with the plots below.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from monitor.detection.thresholds import Thresholds
from monitor.events import FEATURES

from .featurelog import FeatureLog
from .validation import RecordingScore, ReplayReport, describe

#: colours of the limits and levels, as in the rerun recording
_ALERT, _DANGER, _LEARN = "#ffa500", "#dc1e1e", "#9e9e9e"


def write_report(report: ReplayReport, features: FeatureLog, out: str | Path,
                 detector_features: Sequence[str]) -> list[Path]:
    """Write the plots and ``index.html`` into folder ``out``; return their paths.

    Parameters
    ----------
    report : ReplayReport
    features : FeatureLog
        Filled by the same replay.
    out : path
    detector_features : sequence of str
        The features the detector judges: drawn for every band of a channel never armed.
    """
    import matplotlib

    matplotlib.use("Agg")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pictures: dict[int, list[Path]] = {}
    for k, r in enumerate(report.recordings):
        for channel in features.channels:
            path = out / f"{k:02d}-{Path(r.file).stem}-{channel}.png"
            if _plot(report, features, r, channel, path, detector_features):
                pictures.setdefault(k, []).append(path)
    index = out / "index.html"
    index.write_text(_html(report, pictures), encoding="utf-8")
    return [index, *(p for k in sorted(pictures) for p in pictures[k])]


def _segments(limits: list[tuple[float, Thresholds | None]], t0: float, t1: float):
    """``(start, end, limits)`` of the stretches of ``[t0, t1)`` each limit was in force."""
    for i, (t, th) in enumerate(limits):
        end = limits[i + 1][0] if i + 1 < len(limits) else math.inf
        a, b = max(t, t0), min(end, t1)
        if a < b and th is not None:
            yield a, b, th


def _plot(report: ReplayReport, features: FeatureLog, r: RecordingScore, channel: str,
          path: Path, detector_features: Sequence[str]) -> bool:
    """One recording's band features of ``channel``, one panel each; False: no window."""
    import matplotlib.pyplot as plt

    t, values = features.series(channel)
    inside = (t >= r.t_start) & (t < r.t_end)
    if not inside.any():
        return False
    t, values = t[inside] - r.t_start, values[inside]
    names = features.bands[channel]
    armed = features.armed(channel)
    panels = armed or [(i, FEATURES.index(f)) for i in range(len(names))
                       for f in detector_features]
    limits = list(_segments(features.limits.get(channel, []), r.t_start, r.t_end))
    learned = [(max(x.t_start, r.t_start) - r.t_start, min(x.t_end, r.t_end) - r.t_start)
               for x in report.learning.get(channel, ())
               if x.done and x.t_end > r.t_start and x.t_start < r.t_end]
    alarms = [a for a in report.alarms if a.channel == channel and r.t_start <= a.t < r.t_end
              and a.band is not None and a.previous != a.level]
    onset = (r.labels.onset if r.labels is not None and r.labels.condition == "defect"
             else None)
    cols = 2 if len(panels) > 3 else 1
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(7.5 * cols, 1.9 * rows + 0.9), sharex=True,
                             squeeze=False)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    for ax, (i, j) in zip(axes.flat, panels, strict=False):
        band, feature = names[i], FEATURES[j]
        ax.plot(t, values[:, i, j], color="#1f4e79", lw=0.9, label=feature)
        for k, (a, b) in enumerate(learned):
            ax.axvspan(a, b, color=_LEARN, alpha=0.25, lw=0,
                       label="baseline learned" if k == 0 else None)
        for a, b, th in limits:
            for arr, colour, style, name in ((th.alert, _ALERT, "-", "alert"),
                                             (th.danger, _DANGER, "-", "danger"),
                                             (th.alert_low, _ALERT, "--", "alert (fall)"),
                                             (th.danger_low, _DANGER, "--", "danger (fall)")):
                if i < len(arr) and np.isfinite(arr[i, j]):
                    ax.plot([a - r.t_start, b - r.t_start], [arr[i, j]] * 2, color=colour,
                            ls=style, lw=1.6, label=name)
        if onset is not None:
            ax.axvline(onset, color="black", ls=":", lw=1.2, label="labelled onset")
        for a in alarms:
            if a.band == band and a.feature == feature and a.value is not None:
                back = a.level == "normal"
                ax.plot(a.t - r.t_start, a.value,
                        marker="o" if back else "v" if a.direction == "fall" else "^",
                        color={"alert": _ALERT, "danger": _DANGER}.get(a.level, "green"),
                        ms=5 if back else 8, mec="black", ls="none",
                        label="back to normal" if back else f"{a.level} raised")
        positive = values[:, i, j][values[:, i, j] > 0]
        if positive.size:
            ax.set_yscale("log")
        ax.set_title(f"{channel} {band} {feature}", fontsize=9, loc="left")
        ax.tick_params(labelsize=8)
    legend: dict = {}
    for ax in axes.flat[:len(panels)]:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            legend.setdefault(label if label not in FEATURES else "feature", h)
    for ax in axes[-1]:
        ax.set_xlabel("time in the recording, s")
    state = ("" if armed else " — never armed: no limits were in force")
    fig.suptitle(f"{Path(r.file).name}, {describe(r)}{state}", fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.75 / fig.get_figheight()))
    fig.legend(legend.values(), legend.keys(), loc="upper center", ncol=min(len(legend), 6),
               fontsize=8, bbox_to_anchor=(0.5, 1 - 0.3 / fig.get_figheight()), frameon=False)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True


def _fmt(v, f: str = "{:.3g}") -> str:
    return "n/a" if v is None else f.format(v)


def _html(report: ReplayReport, pictures: dict[int, list[Path]]) -> str:
    s = report.summary
    rows = []
    for r in report.recordings:
        result = ("" if r.detected is None else
                  f"detected after {r.delay:.2f} s" if r.detected else "<b>missed</b>")
        rows.append(f"<tr><td>{html.escape(Path(r.file).name)}</td>"
                    f"<td>{html.escape(describe(r, result=False))}</td><td>{r.alarms}</td>"
                    f"<td>{r.false_alarms}</td><td>{r.healthy_seconds:.1f}</td>"
                    f"<td>{r.judged_seconds:.1f}</td>"
                    f"<td>{result}</td></tr>")
    warnings = "".join(f"<li>{html.escape(w)}</li>" for w in report.warnings)
    learning = "".join(f"<li>{html.escape(x.text(channel))}</li>"
                       for channel, spans in report.learning.items() for x in spans)
    plots = []
    for k in sorted(pictures):
        for p in pictures[k]:
            plots.append(f'<h3>{html.escape(p.stem)}</h3><img src="{html.escape(p.name)}" '
                         f'alt="{html.escape(p.stem)}" style="max-width:100%">')
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>gearwatch replay report</title>
<style>body{{font-family:sans-serif;margin:2em}} td,th{{padding:0.2em 0.8em;text-align:left}}
tr:nth-child(even){{background:#f2f2f2}}</style></head><body>
<h1>gearwatch replay report</h1>
<p>Detection rate <b>{_fmt(s['detection_rate'], '{:.0%}')}</b> of
{s['defect_recordings']} defect recordings; false alarms per hour
<b>{_fmt(s['false_alarms_per_hour'])}</b> ({s['false_alarms']} in
{s['judged_hours']:.4f} h judged of {s['healthy_hours']:.4f} h of healthy gear: learning,
transients and waiting are not judged); median delay <b>{_fmt(s['median_delay'])} s</b>;
sensor faults {s['sensor_faults']}.</p>
{f'<ul class="warnings">{warnings}</ul>' if warnings else ''}
{f'<ul class="learning">{learning}</ul>' if learning else ''}
<table><tr><th>recording</th><th>labels, operating point</th><th>alarms</th>
<th>false alarms</th><th>healthy, s</th><th>judged, s</th><th>result</th></tr>
{''.join(rows)}</table>
<p>Each plot: a band feature over the recording's time, with the alert and danger limits in
force (solid: rises, dashed: falls; they step where the operating bin changes), the labelled
onset (dotted), the alarms raised (triangles) and, shaded, the windows the baseline was
learned from.</p>
{''.join(plots)}
</body></html>
"""
