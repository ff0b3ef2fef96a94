"""Where the monitor's results go: Zenoh, CAN, rerun, behind a durable alarm journal.

`Outputs` is what the daemon holds: every configured `Output`, with the `Journal` in front of
alarm delivery. An alarm is journaled before any send; an output that cannot deliver it is
retried with exponential backoff (from `Outputs.poll`, which the daemon calls regularly) and
gets its backlog in journal order, so every alarm reaches every output once the link is back.
A failing output never stops the others, nor the monitor.

Examples
--------
>>> journal = Journal("state/alarms.jsonl")                                 # doctest: +SKIP
>>> outs = Outputs.from_config(cfg["outputs"], rig="paper", channels=("vs",),
...                            journal=journal, file="rig.toml")             # doctest: +SKIP
>>> with outs:                                                               # doctest: +SKIP
...     outs.publish_alarm(alarm)       # journaled, then sent
...     outs.poll()                     # later: resend what could not be delivered
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Sequence

import numpy as np

from monitor.errors import ConfigError
from monitor.events import Alarm, ChannelState, OperatingPoint

from .base import (
    ACK_SPEC,
    BUILTIN,
    LEARN_SPEC,
    Output,
    OutputContext,
    OutputError,
    create_output,
)
from .journal import Journal, JournalError, JournalFull

__all__ = [
    "ACK_SPEC",
    "BUILTIN",
    "LEARN_SPEC",
    "Journal",
    "JournalError",
    "JournalFull",
    "Output",
    "OutputContext",
    "OutputError",
    "Outputs",
    "create_output",
]

log = logging.getLogger(__name__)


class Outputs:
    """The set of outputs of a running monitor, fed through the alarm journal.

    Parameters
    ----------
    outputs : sequence of Output
        Built, not yet opened (`open` opens them).
    journal : Journal
    retry_initial, retry_max : float
        First and longest wait between delivery attempts to an output that failed, s.
    """

    def __init__(
        self,
        outputs: Sequence[Output],
        journal: Journal,
        retry_initial: float = 0.2,
        retry_max: float = 5.0,
    ):
        names = [o.name for o in outputs]
        if len(set(names)) != len(names):
            raise ConfigError(f"output names must be unique, got {names}")
        self.outputs = list(outputs)
        self.journal = journal
        self.retry_initial, self.retry_max = retry_initial, retry_max
        self._wait: dict[str, float] = {}
        self._next_try: dict[str, float] = {}
        self._reported: set[tuple[str, str]] = set()
        self._overflow = 0  # alarms sent but neither journaled nor held, this disk full

    @classmethod
    def from_config(
        cls,
        table: dict,
        *,
        rig: str,
        channels: Sequence[str],
        journal: Journal,
        status: Callable[[], dict] | None = None,
        on_ack: Callable[[dict], None] | None = None,
        on_learn: Callable[[dict], list[str]] | None = None,
        file: str | None = None,
        prefix: str = "outputs",
        **retry: float,
    ) -> Outputs:
        """Build every output of the ``[outputs]`` table (``{name: options}``).

        The alarm history (Zenoh) and the last seq per channel (CAN state frames) come from
        ``journal``, and the state folder is the journal's; ``status``, ``on_ack`` and
        ``on_learn`` are passed on through `OutputContext`. Trend stores are built first: the
        first one answers the others' trend queries (``OutputContext.trend``).
        """
        if not isinstance(table, dict):
            raise ConfigError(f"expected a table of outputs, got {table!r}", file, prefix)
        context = OutputContext(
            rig=rig,
            channels=tuple(channels),
            status=status,
            history=journal.history,
            on_ack=on_ack,
            on_learn=on_learn,
            last_seq=journal.last_seq,
            state_dir=journal.path.parent,
        )

        def trends(name: str) -> bool:
            return isinstance(table[name], dict) and table[name].get("kind", name) == "trends"

        built = {name: create_output(name, table[name], context, file, prefix)
                 for name in table if trends(name)}
        if built:
            context = dataclasses.replace(context, trend=next(iter(built.values())).query)
        built |= {name: create_output(name, table[name], context, file, prefix)
                  for name in table if not trends(name)}
        return cls([built[name] for name in table], journal, **retry)

    # -- lifecycle ------------------------------------------------------------------------

    def open(self) -> Outputs:
        """Open every output (closing those already open if one fails) and send the backlog."""
        opened = []
        try:
            for out in self.outputs:
                opened.append(out.open())
                self.journal.register(out.name)
        except BaseException:
            for out in reversed(opened):
                self._guard(out, "close")
            raise
        self.poll()
        return self

    def prepare(self) -> None:
        """Compile the outputs' kernels (`Output.prepare`)."""
        for out in self.outputs:
            out.prepare()

    def close(self) -> None:
        """Try a last delivery of every backlog, then flush and close every output."""
        self._next_try.clear()
        self.poll()
        for out in self.outputs:
            self._guard(out, "close")

    def __enter__(self) -> Outputs:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- alarms ---------------------------------------------------------------------------

    def publish_alarm(self, alarm: Alarm) -> bool:
        """Journal ``alarm``, then send it everywhere; True when every output has it.

        While the disk refuses, the journal holds it in memory and it is sent all the same;
        beyond what the journal holds (`JournalFull`) it is sent once, as it is, to every
        output that takes it now."""
        now = time.monotonic()
        try:
            self.journal.append(alarm)
        except JournalFull:
            if not self._overflow:
                log.error("journal %s: %d alarms wait for the disk already: further alarms "
                          "are sent once and not journaled", self.journal.path,
                          self.journal.hold)
            self._overflow += 1
            return all([self._send_once(out, alarm) for out in self.outputs])
        return all([self._flush(out, now) for out in self.outputs])

    def _send_once(self, out: Output, alarm: Alarm) -> bool:
        try:
            return out.publish_alarm(alarm)
        except Exception:
            log.exception("output %s cannot send alarm %s; skipped", out.name, alarm.id)
            return False

    def trouble(self) -> list[str]:
        """What keeps the monitor from storing now, one phrase each (``"disk full"``,
        ``"history degraded"``); empty when nothing."""
        found = [self.journal.trouble] if self.journal.trouble else []
        for out in self.outputs:
            text = out.trouble()
            if text and text not in found:
                found.append(text)
        return found

    def poll(self, now: float | None = None) -> int:
        """Retry outputs with a backlog whose backoff has expired; return alarms still pending.

        ``now`` is `time.monotonic` time, s.
        """
        now = time.monotonic() if now is None else now
        if self.journal.trouble is not None and self.journal.retry() and self._overflow:
            log.error("journal %s: %d alarms were sent but not journaled while the disk was "
                      "full", self.journal.path, self._overflow)
            self._overflow = 0
        pending = 0
        for out in self.outputs:
            if self.journal.pending(out.name):
                self._flush(out, now)
                pending += self.journal.pending(out.name)
        return pending

    def pending(self, output: str) -> int:
        """Number of alarms the output ``output`` has not had yet."""
        return self.journal.pending(output)

    def _flush(self, out: Output, now: float) -> bool:
        if now < self._next_try.get(out.name, 0.0):
            return False
        # a long backlog comes back from the journal's file a history's length at a time
        while batch := self.journal.undelivered(out.name, limit=self.journal.keep):
            for alarm in batch:
                try:
                    ok = out.publish_alarm(alarm)
                except Exception:
                    # not a link problem: this output can never carry it, so it must not
                    # block the alarms behind it
                    log.exception("output %s cannot send alarm %s; skipped", out.name, alarm.id)
                    ok = True
                if not ok:
                    wait = min(self.retry_max,
                               self._wait.get(out.name, self.retry_initial / 2) * 2)
                    self._wait[out.name] = wait
                    self._next_try[out.name] = now + wait
                    log.debug("output %s: alarm %s not delivered, next try in %.2f s",
                              out.name, alarm.id, wait)
                    return False
                self.journal.mark_delivered(out.name, alarm)
        self._wait.pop(out.name, None)
        self._next_try.pop(out.name, None)
        return True

    # -- everything else: best effort, one failing output does not stop the others ------

    def _guard(self, out: Output, method: str, *args) -> None:
        try:
            getattr(out, method)(*args)
        except Exception:
            if (out.name, method) not in self._reported:
                self._reported.add((out.name, method))
                log.exception("output %s failed in %s (reported once)", out.name, method)

    def publish_features(self, channel: str, batch) -> None:
        for out in self.outputs:
            self._guard(out, "publish_features", channel, batch)

    def publish_state(self, states: Sequence[ChannelState]) -> None:
        for out in self.outputs:
            self._guard(out, "publish_state", states)

    def publish_operating(self, point: OperatingPoint) -> None:
        for out in self.outputs:
            self._guard(out, "publish_operating", point)

    def set_thresholds(self, channel: str, alert: np.ndarray, danger: np.ndarray,
                       reference: np.ndarray | None = None) -> None:
        for out in self.outputs:
            self._guard(out, "set_thresholds", channel, alert, danger, reference)

    def log_signal(self, channel: str, t0: float, fs: float, samples: np.ndarray) -> None:
        for out in self.outputs:
            self._guard(out, "log_signal", channel, t0, fs, samples)

    @property
    def takes_bands(self) -> bool:
        """Whether some output records band signals (`Output.takes_bands`)."""
        return any(out.takes_bands for out in self.outputs)

    def log_bands(self, channel: str, band_signals: Sequence) -> None:
        for out in self.outputs:
            self._guard(out, "log_bands", channel, band_signals)
