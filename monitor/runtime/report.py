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

from monitor import plotstyle as style
from monitor.detection.thresholds import Thresholds
from monitor.events import FEATURES

from .featurelog import FeatureLog
from .validation import RecordingScore, ReplayReport, describe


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


def _healthy_beside(report: ReplayReport, r: RecordingScore) -> RecordingScore | None:
    """The recording labelled healthy to draw beside a defect recording ``r`` (the first)."""
    if r.labels is None or r.labels.condition != "defect":
        return None
    return next((h for h in report.recordings
                 if h.labels is not None and h.labels.condition == "healthy"), None)


def _title(report: ReplayReport, r: RecordingScore, channel: str, armed: bool,
           limits: list) -> str:
    """What happened to ``r`` on ``channel``: its labels and result, its alarms and by what
    limits it was judged."""
    raised = [a for a in report.alarms if a.channel == channel and r.t_start <= a.t < r.t_end
              and a.band is not None and a.previous == "normal"]
    cusum = sum(a.test == "cusum" for a in raised)
    alarms = (f"{len(raised)} alarm{'s' if len(raised) != 1 else ''}"
              + (f" ({cusum} by the CUSUM)" if cusum else ""))
    sources = sorted({th.source for _, _, th in limits})
    learned = [x.text(channel).split(" learned over ", 1)[1]
               for x in report.learning.get(channel, ()) if x.done]
    by = ("" if not sources else
          f"; limits learned over {', '.join(learned)}" if "learned" in sources and learned
          else "; the model's absolute levels" if sources == ["model"]
          else f"; limits: {', '.join(sources)}")
    if not armed and not raised:
        by = "; never armed: no limits were in force"
    return f"{Path(r.file).name}, {describe(r)} — {alarms}{by}"


def _plot(report: ReplayReport, features: FeatureLog, r: RecordingScore, channel: str,
          path: Path, detector_features: Sequence[str]) -> bool:
    """One recording's band features of ``channel`` as the PNG ``path``; False: no window."""
    import matplotlib.pyplot as plt

    fig = figure(report, features, r, channel, detector_features)
    if fig is None:
        return False
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True


def figure(report: ReplayReport, features: FeatureLog, r: RecordingScore, channel: str,
           detector_features: Sequence[str]):
    """One recording's band features of ``channel``, one panel each, as a matplotlib
    figure; None without a window."""
    import matplotlib.pyplot as plt

    t, values = features.series(channel)
    inside = (t >= r.t_start) & (t < r.t_end)
    if not inside.any():
        return None
    healthy = _healthy_beside(report, r)
    beside = (t >= healthy.t_start) & (t < healthy.t_end) if healthy else None
    ht, hvalues = ((t[beside] - healthy.t_start, values[beside]) if healthy is not None
                   else (None, None))
    t, values = t[inside] - r.t_start, values[inside]
    names = features.bands[channel]
    units = features.units.get(channel, "")
    armed = features.armed(channel)
    # nothing armed: the features the detector would watch, where they were measured (an
    # order channel measures its indicators' values only)
    panels = armed or [(i, j) for i in range(len(names)) for j, f in enumerate(FEATURES)
                       if (f in detector_features or not detector_features)
                       and np.isfinite(values[:, i, j]).any()]
    if not panels:
        return None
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
    fig, axes = plt.subplots(rows, cols, figsize=(7.5 * cols, 1.9 * rows + 1.1), sharex=True,
                             squeeze=False)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    for ax, (i, j) in zip(axes.flat, panels, strict=False):
        band, feature = names[i], FEATURES[j]
        if ht is not None and len(ht):
            ax.plot(ht, hvalues[:, i, j], **style.HEALTHY_RECORDING,
                    label=f"{Path(healthy.file).name} (healthy)")
        ax.plot(t, values[:, i, j], color=style.VALUE, lw=0.9, label=feature)
        for k, (a, b) in enumerate(learned):
            ax.axvspan(a, b, **style.LEARNING, label="baseline learned" if k == 0 else None)
        for a, b, th in limits:
            x = [a - r.t_start, b - r.t_start]
            ref = th.reference[i, j] if i < len(th.reference) else math.nan
            if np.isfinite(ref) and th.scatter is not None and np.isfinite(th.scatter[i, j]):
                wide = math.exp(style.BAND_SPREADS * th.scatter[i, j])
                ax.fill_between(x, ref / wide, ref * wide, **style.BASELINE_BAND,
                                label=f"baseline: median ± {style.BAND_SPREADS:g} spreads")
                ax.plot(x, [ref] * 2, **style.BASELINE_MEDIAN)
            elif np.isfinite(ref):
                ax.plot(x, [ref] * 2, **style.BASELINE_MEDIAN, label="the model's healthy level")
            for arr, level, direction in ((th.alert, "alert", "rise"),
                                          (th.danger, "danger", "rise"),
                                          (th.alert_low, "alert", "fall"),
                                          (th.danger_low, "danger", "fall")):
                if i < len(arr) and np.isfinite(arr[i, j]):
                    ax.plot(x, [arr[i, j]] * 2, **style.limit_style(level, direction),
                            label=style.limit_label(level, direction))
        if onset is not None:
            ax.axvline(onset, **style.ONSET, label="labelled onset")
        for a in alarms:
            if a.band == band and a.feature == feature and a.value is not None:
                how = (a.level, a.previous, a.direction, a.test)
                ax.plot(a.t - r.t_start, a.value, **style.alarm_style(*how),
                        label=style.alarm_label(*how))
        positive = values[:, i, j][values[:, i, j] > 0]
        if positive.size:
            ax.set_yscale("log")
        ax.set_title(f"{channel} {band} {feature}", fontsize=9, loc="left")
        ax.set_ylabel(units, fontsize=8)
        ax.tick_params(labelsize=8)
    legend: dict = {}
    for ax in axes.flat[:len(panels)]:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            legend.setdefault(label if label not in FEATURES else "feature", h)
    for ax in axes[-1]:
        ax.set_xlabel("time in the recording, s")
    fig.suptitle(_title(report, r, channel, bool(armed), limits), fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 1 - 1.0 / fig.get_figheight()))
    fig.legend(legend.values(), legend.keys(), loc="upper center", ncol=min(len(legend), 5),
               fontsize=8, bbox_to_anchor=(0.5, 1 - 0.3 / fig.get_figheight()), frameon=False)
    return fig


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
<p>Each plot: a band feature over the recording's time (a defect recording beside the first
healthy one, grey), with the learned baseline (green: median ± two spreads of a window), the
alert and danger limits in force (solid: rises, dashed: falls; they step where the operating
bin changes), the labelled onset (dotted), the alarms raised (▲ ▼ a window past a limit,
◆ the CUSUM, ● back to normal) and, shaded, the windows the baseline was learned from.</p>
{''.join(plots)}
</body></html>
"""
