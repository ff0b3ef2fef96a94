"""One visual convention for the monitor's pictures: the replay report and the trend plot.

- a limit's colour is its level (alert orange, danger red, as in the rerun recording), its
  line says the direction it watches: **solid for a rise, dashed for a fall**;
- the learned healthy baseline is a green band (median ± two spreads of one window) around a
  dotted green median; the model's healthy level, which knows no scatter, the median alone;
- the feature is dark blue, a healthy recording beside it grey;
- an alarm is a marker at its value in its level's colour: ▲ a window past a rise limit,
  ▼ past a fall limit, ◆ the CUSUM (a sustained shift: it may lie inside the limits, which
  one window alone would have to cross; its reference, dotted, is what the windows added up
  above), a small ● back down (green: back to normal);
- the windows a baseline was learned from are shaded grey; a labelled onset, a dotted black
  line; the start of a recording (or of a run after a gap), a dotted grey line.
"""

from __future__ import annotations

VALUE = "#1f4e79"
HEALTHY_RECORDING = {"color": "0.6", "lw": 0.8}
COLOURS = {"normal": "#2e8b57", "alert": "#ffa500", "danger": "#dc1e1e", "sensor_fault": "0.5"}
RISE, FALL = "-", "--"
BASELINE_BAND = {"color": "#2e8b57", "alpha": 0.15, "lw": 0}
BASELINE_MEDIAN = {"color": "#2e8b57", "ls": ":", "lw": 1.0}
LEARNING = {"color": "#9e9e9e", "alpha": 0.25, "lw": 0}
ONSET = {"color": "black", "ls": ":", "lw": 1.2}
BOUNDARY = {"color": "0.35", "ls": ":", "lw": 1.0}
#: Spreads of one healthy window either side of the median the baseline band spans.
BAND_SPREADS = 2.0


def limit_style(level: str, direction: str = "rise") -> dict:
    """Line keywords of a ``level`` limit watching a ``direction`` (``rise``, ``fall``)."""
    return {"color": COLOURS[level], "ls": FALL if direction == "fall" else RISE, "lw": 1.4}


def limit_label(level: str, direction: str = "rise") -> str:
    return f"{level} limit ({direction})"


#: Levels in order of severity.
RANK = {"normal": 0, "alert": 1, "danger": 2}


def raised(level: str, previous: str | None) -> bool:
    """Whether an alarm changed to a more severe level (not back down)."""
    return RANK.get(level, 0) > RANK.get(previous or "normal", 0)


def cusum_style(level: str) -> dict:
    """Line keywords of the reference a CUSUM alarm accumulated above (or below)."""
    return {"color": COLOURS[level], "ls": ":", "lw": 1.8}


def cusum_label(direction: str = "rise") -> str:
    return (f"CUSUM reference ({direction}): windows {'above' if direction == 'rise' else 'below'}"
            " it add up")


def alarm_style(level: str, previous: str | None, direction: str | None,
                test: str | None) -> dict:
    """Marker keywords of an alarm that changed from ``previous`` to ``level``."""
    if not raised(level, previous):
        return {"marker": "o", "ms": 5, "color": COLOURS.get(level, "black"), "mec": "black",
                "ls": "none"}
    marker = "D" if test == "cusum" else "v" if direction == "fall" else "^"
    return {"marker": marker, "ms": 7 if test == "cusum" else 8,
            "color": COLOURS.get(level, "black"), "mec": "black", "ls": "none"}


def alarm_label(level: str, previous: str | None, direction: str | None,
                test: str | None) -> str:
    """Legend text of an alarm: its level and what raised it, or that it came back down."""
    if level == "normal":
        return "back to normal"
    if not raised(level, previous):
        return f"back down to {level}"
    how = (f"CUSUM: a sustained {direction or 'rise'}" if test == "cusum" else
           f"a window past the {direction or 'rise'} limit")
    return f"{level} ({how})"
