"""`make_alarm`: a valid band alarm for output and journal tests (a helper module, not tests)."""

from monitor.events import Alarm


def make_alarm(seq: int, channel: str = "vs", **fields) -> Alarm:
    """Alarm ``seq`` of ``channel`` on rig "paper": d3 RMS over its model threshold, unless
    ``fields`` say otherwise."""
    base = dict(id=f"paper/{channel}/{seq}", rig="paper", channel=channel, seq=seq, t=0.1 * seq,
                window=0.2, level="alert", previous="normal", band="d3", f_lo=625.0,
                f_hi=1250.0, feature="rms", value=2.5, threshold=2.0, source="model")
    return Alarm(**(base | fields))
