"""The fleet view's Zenoh session: the rigs' alarms, operating points and states into a
`Fleet`.

- subscribers take each rig's alarms (``gearwatch/*/*/alarm``) and its operating point
  (``gearwatch/*/operating``); not its features, which every channel sends every hop and the
  fleet has no use for (a console subscribes to one rig's while a page shows them);
- a liveliness subscriber on ``gearwatch/*/alive`` (with history) tells when a rig appears and
  vanishes; each time one appears (at start, after its restart, after a router or link
  outage) the fleet asks its ``alarms`` queryable for what came after the last seq it has of
  each channel (``since``), and every `resync` s it asks every rig so, in case a put was lost
  on a link that was going down;
- every `poll` s one query on ``gearwatch/*/status`` brings every rig's channel states (level,
  health, mode, bin, lag).

Queries run on the watcher's own thread, never in a Zenoh callback.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time

import zenoh

from .state import Fleet

log = logging.getLogger(__name__)

PREFIX = "gearwatch"


def client_config(connect: list[str]) -> zenoh.Config:
    """A client session that reaches the given routers only (no multicast scouting)."""
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("connect/endpoints", json.dumps(connect))
    return cfg


class Watcher:
    """Feeds ``fleet`` from a Zenoh session until `close`.

    Parameters
    ----------
    fleet : Fleet
    config : zenoh.Config
        How to reach the network (`client_config`, or a person's file with TLS and login).
    poll : float
        Interval of the status query, s.
    resync : float
        Interval of the catch-up query to every rig, s.
    timeout : float
        Wait for the replies of one query, s.
    """

    def __init__(self, fleet: Fleet, config: zenoh.Config, poll: float = 1.0,
                 resync: float = 10.0, timeout: float = 2.0):
        self.fleet, self.poll, self.resync, self.timeout = fleet, poll, resync, timeout
        self._stop = threading.Event()
        self._due: queue.SimpleQueue[str] = queue.SimpleQueue()  # rigs to catch up
        self.session = zenoh.open(config)
        try:
            self._entities = [
                self.session.declare_subscriber(f"{PREFIX}/*/*/alarm", self._on_sample),
                self.session.declare_subscriber(f"{PREFIX}/*/operating", self._on_sample),
                self.session.liveliness().declare_subscriber(
                    f"{PREFIX}/*/alive", self._on_alive, history=True),
            ]
        except BaseException:
            self.session.close()
            raise
        self._thread = threading.Thread(target=self._run, name="fleet-watch", daemon=True)
        self._thread.start()

    # -- Zenoh callbacks ------------------------------------------------------------------

    def _on_sample(self, sample: zenoh.Sample) -> None:
        parts = str(sample.key_expr).split("/")
        try:
            if len(parts) == 4 and parts[3] == "alarm":
                self.fleet.alarm(json.loads(sample.payload.to_bytes()))
            elif len(parts) == 3 and parts[2] == "operating":
                self.fleet.operating(parts[1], json.loads(sample.payload.to_bytes()))
        except (ValueError, KeyError, TypeError) as exc:
            log.warning("fleet: ignored %s: %s", sample.key_expr, exc)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        rig = str(sample.key_expr).split("/")[1]
        appeared = sample.kind == zenoh.SampleKind.PUT
        self.fleet.alive(rig, appeared)
        if appeared:
            self._due.put(rig)

    # -- queries (own thread) -------------------------------------------------------------

    def _replies(self, selector: str) -> list[bytes]:
        out = []
        for reply in self.session.get(selector, timeout=self.timeout):
            if reply.ok is not None:
                out.append(reply.ok.payload.to_bytes())
            else:
                log.warning("fleet: %s: %s", selector, reply.err.payload.to_bytes().decode())
        return out

    def catch_up(self, rig: str) -> int:
        """Fetch the alarms of ``rig`` after the last seq the fleet has of each channel (the
        channels its status names); returns how many were new."""
        new = 0
        channels = set()
        for payload in self._replies(f"{PREFIX}/{rig}/status"):
            status = json.loads(payload)
            self.fleet.status(status)
            channels |= set(status.get("channels") or {})
        upto = self.fleet.upto(rig)
        for ch in sorted(channels | set(upto)):
            selector = f"{PREFIX}/{rig}/alarms?channel={ch};since={upto.get(ch, -1)}"
            for payload in self._replies(selector):
                new += sum(self.fleet.alarm(a) for a in json.loads(payload))
        return new

    def _statuses(self) -> None:
        for payload in self._replies(f"{PREFIX}/*/status"):
            self.fleet.status(json.loads(payload))

    def _run(self) -> None:
        next_poll = next_sync = time.monotonic()
        while not self._stop.is_set():
            try:
                try:
                    rig = self._due.get(timeout=0.05)
                except queue.Empty:
                    rig = None
                if rig is not None:
                    self.catch_up(rig)
                now = time.monotonic()
                if now >= next_poll:
                    self._statuses()
                    next_poll = now + self.poll
                if now >= next_sync:
                    for name in self.fleet.alive_rigs():
                        self.catch_up(name)
                    next_sync = now + self.resync
            except zenoh.ZError as exc:  # the session is closing, or a link is down
                if not self._stop.is_set():
                    log.warning("fleet: %s", exc)
            except (ValueError, KeyError, TypeError) as exc:  # a malformed reply
                log.warning("fleet: ignored a reply: %s", exc)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        for entity in self._entities:
            entity.undeclare()
        self.session.close()

    def __enter__(self) -> Watcher:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
