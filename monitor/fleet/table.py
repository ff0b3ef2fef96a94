"""The fleet view as a terminal table (rich): one row per rig and channel."""

from __future__ import annotations

from rich.table import Table
from rich.text import Text

from .state import alarm_text

_STYLE = {"normal": "green", "alert": "bold dark_orange", "danger": "bold red",
          "sensor_fault": "bold red"}
COLUMNS = ("rig", "seen", "operating", "channel", "state", "health", "mode", "lag",
           "active alarms")
#: Columns of free text: they wrap at word ends (the widest first) where the width is short.
_TEXT_COLUMNS = ("operating", "health", "mode", "active alarms")


def fleet_table(snapshot: dict) -> Table:
    """The table of a `monitor.fleet.state.Fleet.snapshot`."""
    rigs = snapshot["rigs"]
    active = sum(len(ch["active"]) for r in rigs for ch in r["channels"])
    # no column rules, so the text has the width: short columns keep their words whole,
    # and rich narrows the widest free text first when the terminal is narrower than the rows
    table = Table(title=f"gearwatch fleet: {len(rigs)} rigs, {active} active alarms",
                  box=None, padding=(0, 1, 0, 0), header_style="bold underline")
    for column in COLUMNS:
        table.add_column(column, no_wrap=column not in _TEXT_COLUMNS, overflow="fold",
                         min_width=max(len(word) for word in column.split()))
    for rig in rigs:
        seen = "alive" if rig["alive"] else f"gone {rig['last_seen']:.0f} s"
        for ch in rig["channels"] or [{"channel": "", "active": []}]:
            level = ch.get("level") or ""
            mode = ch.get("mode") or ""
            if mode and ch.get("bin"):
                mode += f" at {ch['bin']}"
            if mode and ch.get("note"):  # why a bin is not armed: "unlearned: load about ×1.2 …"
                mode += f" — {ch['note']}"
            lag = "" if ch.get("lag") is None else f"{ch['lag']:.2f} s"
            worst = ch["active"][0]["level"] if ch["active"] else ""
            health = ", ".join(x for x in (ch.get("health"), ch.get("storage")) if x)
            table.add_row(rig["rig"], seen, rig["operating_text"], ch["channel"],
                          Text(level, style=_STYLE.get(level, "")), health,
                          mode, lag,
                          Text("; ".join(alarm_text(a) for a in ch["active"]),
                               style=_STYLE.get(worst, "")),
                          style=None if rig["alive"] else "dim")
    return table
