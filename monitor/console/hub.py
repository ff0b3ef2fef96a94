"""The console's link to the rigs: the fleet, the queryables, the commands and their outcomes.

`Hub` shares the fleet view's Zenoh session (`monitor.fleet.watch.Watcher`) and adds what the
pages ask for:

- the queryables of one rig or of all (``gearwatch/<rig>/trend``, ``…/alarms``,
  ``…/commands``), answered on the caller's thread (the web server runs them in its pool);
- the band features of a rig while a page of it is open: ``gearwatch/<rig>/*/features`` is
  subscribed on the first page's request and undeclared when the last one goes, so a hall of
  50 rigs costs nothing for the rigs nobody looks at;
- commands (acknowledge, learn, forget) put on ``gearwatch/<rig>/<command>/<operator>`` with
  a reference the rig echoes in the outcome it publishes on ``gearwatch/<rig>/commands``;
  every outcome heard (this console's or another's) is kept, newest last, for the pages.
"""

from __future__ import annotations

import json
import logging
import re
import secrets
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import orjson
import zenoh

from monitor.events import Level
from monitor.fleet.state import Fleet
from monitor.fleet.watch import PREFIX

log = logging.getLogger(__name__)

#: Commands a page may give: the Zenoh command key and the request's fixed fields.
COMMANDS = {"ack": ("ack", {}), "learn": ("learn", {}), "forget": ("learn", {"forget": True})}
#: Request fields a page may set, per command.
FIELDS = {"ack": ("id", "channel", "band", "feature"), "learn": ("channel", "bin"),
          "forget": ("channel", "bin")}
OUTCOMES_KEPT = 200
_NOT_IN_A_KEY = re.compile(r"[/*$?#\s]")
_NOT_IN_A_VALUE = re.compile(r"[;=?#*]")


class QueryError(Exception):
    """A rig refused a query or none answered; the message says which and why."""


@dataclass
class _Features:
    subscriber: object
    pages: int = 1
    latest: dict[str, dict] = field(default_factory=dict)  # channel -> its latest message


class Hub:
    """What the console's pages read and command, over ``session``.

    Parameters
    ----------
    fleet : Fleet
        Fed by the watcher that owns ``session``.
    session : zenoh.Session
    timeout : float
        Longest wait for the replies of a query and for a command's outcome, s.
    """

    def __init__(self, fleet: Fleet, session: zenoh.Session, timeout: float = 2.0):
        self.fleet, self.session, self.timeout = fleet, session, timeout
        self.lock = threading.Lock()
        self.outcomes: deque[dict] = deque(maxlen=OUTCOMES_KEPT)
        self.outcome_version = 0
        self._awaited: dict[str, threading.Event] = {}
        self._answers: dict[str, dict] = {}
        self._features: dict[str, _Features] = {}
        self._subscriber = session.declare_subscriber(f"{PREFIX}/*/commands", self._on_outcome)

    # -- queries ---------------------------------------------------------------------------

    def replies(self, selector: str, one: bool = False) -> list[bytes]:
        """The payloads of the replies to ``selector``; `QueryError` when ``one`` rig is asked
        and it refuses or does not answer (with wildcards a refusal is only logged)."""
        ok, errors = [], []
        for reply in self.session.get(selector, timeout=self.timeout):
            if reply.ok is not None:
                ok.append(reply.ok.payload.to_bytes())
            else:
                errors.append(_error_text(reply.err.payload.to_bytes()))
        if one and not ok:
            raise QueryError(errors[0] if errors else
                             f"no answer to {selector.split('?')[0]} within {self.timeout:g} s")
        for e in errors:
            log.info("console: %s: %s", selector, e)
        return ok

    def trend(self, rig: str, parameters: dict[str, str]) -> bytes:
        """The trend queryable's reply for one series, as the rig sent it (JSON); ValueError
        for a name or value that would change the selector."""
        key_part(rig, "rig")
        for key, value in parameters.items():
            if value and _NOT_IN_A_VALUE.search(value):
                raise ValueError(f"{key} cannot hold ';', '=', '?', '#' or '*': {value[:40]!r}")
        selector = f"{PREFIX}/{rig}/trend?" + ";".join(f"{k}={v}" for k, v in
                                                       parameters.items() if v)
        return self.replies(selector, one=True)[0]

    def history(self, rig: str | None = None, channel: str | None = None,
                level: str | None = None, start: float | None = None,
                end: float | None = None, commands: bool = True) -> list[dict]:
        """Alarms (``{"kind": "alarm", ...}``) and commands (``{"kind": "command", ...}``) of
        ``rig`` (None: every rig) kept in the rigs' journals, filtered, newest first.

        ``level`` keeps alarms of that level and leaves out the commands; ``start`` and
        ``end`` (Unix s) bound the time they were raised or given.
        """
        if channel is not None:
            key_part(channel, "channel")
        where = key_part(rig, "rig") if rig else "*"
        selector = f"{PREFIX}/{where}/alarms" + (f"?channel={channel}" if channel else "")
        items = [{"kind": "alarm", **a} for p in self.replies(selector, one=rig is not None)
                 for a in orjson.loads(p)]
        if level is not None:
            Level.parse(level)  # KeyError for a level that is not one
            items = [a for a in items if a["level"] == level]
        elif commands:
            for p in self.replies(f"{PREFIX}/{where}/commands"):
                items += [{"kind": "command", **c} for c in orjson.loads(p)
                          if channel is None or (c.get("request") or {}).get("channel")
                          in (None, channel)]
        lo = -float("inf") if start is None else start
        hi = float("inf") if end is None else end
        items = [a for a in items if lo <= a.get("wall_time", 0.0) < hi]
        items.sort(key=lambda a: a.get("wall_time", 0.0), reverse=True)
        return items

    # -- live features of the rigs with a page open ---------------------------------------

    def watch_features(self, rig: str) -> None:
        """A page of ``rig`` opened: subscribe to its features (once for every page);
        ValueError for a name that is no rig's (a wildcard would bring every rig's)."""
        key_part(rig, "rig")
        with self.lock:
            entry = self._features.get(rig)
            if entry is not None:
                entry.pages += 1
                return
            entry = self._features[rig] = _Features(None)
        entry.subscriber = self.session.declare_subscriber(
            f"{PREFIX}/{rig}/*/features", lambda s, e=entry: self._on_features(e, s))

    def unwatch_features(self, rig: str) -> None:
        with self.lock:
            entry = self._features.get(rig)
            if entry is None:
                return
            entry.pages -= 1
            if entry.pages > 0:
                return
            del self._features[rig]
        entry.subscriber.undeclare()

    def features(self, rig: str) -> dict[str, dict]:
        """The latest band features of each channel of ``rig`` (while watched)."""
        with self.lock:
            entry = self._features.get(rig)
            return dict(entry.latest) if entry is not None else {}

    @staticmethod
    def _on_features(entry: _Features, sample: zenoh.Sample) -> None:
        try:
            message = orjson.loads(sample.payload.to_bytes())
            entry.latest[message["channel"]] = message
        except (ValueError, KeyError, TypeError) as exc:
            log.warning("console: ignored %s: %s", sample.key_expr, exc)

    # -- commands --------------------------------------------------------------------------

    def command(self, rig: str, command: str, request: dict, operator: str,
                session: zenoh.Session | None = None) -> dict:
        """Give ``command`` (a key of `COMMANDS`) to ``rig`` as ``operator`` and wait for the
        rig's outcome: ``{"outcome": "done" | "refused", "detail", ...}``, or ``"unanswered"``
        when none comes within `timeout` (the rig is away, or the network's access control
        dropped the put).

        ``session``: the operator's own Zenoh session (logged in as them), else the console's.
        """
        key, fixed = COMMANDS[command]
        key_part(rig, "rig")
        unknown = sorted(set(request) - set(FIELDS[command]))
        if unknown:
            raise ValueError(f"{command} takes {', '.join(FIELDS[command])}; "
                             f"not {unknown[0]!r}")
        ref = secrets.token_hex(8)
        body = {**{k: v for k, v in request.items() if v not in (None, "")}, **fixed, "ref": ref}
        answered = threading.Event()
        with self.lock:
            self._awaited[ref] = answered
        try:
            # ahead of the features that fill the links, as the rigs send their alarms
            sent = time.time()
            try:
                (session or self.session).put(
                    f"{PREFIX}/{rig}/{key}/{operator}", json.dumps(body),
                    priority=zenoh.Priority.INTERACTIVE_HIGH,
                    congestion_control=zenoh.CongestionControl.BLOCK, express=True)
            except zenoh.ZError as exc:
                raise QueryError(f"the command was not sent: {exc}") from None
            if answered.wait(self.timeout):
                with self.lock:
                    return self._answers.pop(ref)
        finally:
            with self.lock:
                self._awaited.pop(ref, None)
        return {"rig": rig, "command": key, "by": operator, "request": body,
                "outcome": "unanswered", "wall_time": sent,
                "detail": f"no answer from {rig} within {self.timeout:g} s: it is away, or the "
                          f"network refused the command"}

    def _on_outcome(self, sample: zenoh.Sample) -> None:
        try:
            outcome = orjson.loads(sample.payload.to_bytes())
            ref = (outcome.get("request") or {}).get("ref")
        except (ValueError, AttributeError) as exc:
            log.warning("console: ignored %s: %s", sample.key_expr, exc)
            return
        with self.lock:
            self.outcomes.append(outcome)
            self.outcome_version += 1
            waiting = self._awaited.get(ref)
            if waiting is not None:
                self._answers[ref] = outcome
                waiting.set()

    def recent(self, after: int) -> tuple[int, list[dict]]:
        """The outcomes heard after version ``after`` (at most `OUTCOMES_KEPT`), and the
        version now."""
        with self.lock:
            n = min(self.outcome_version - after, len(self.outcomes))
            return self.outcome_version, list(self.outcomes)[len(self.outcomes) - n:] \
                if n > 0 else []

    def close(self) -> None:
        with self.lock:
            entries, self._features = list(self._features.values()), {}
        for entry in entries:
            entry.subscriber.undeclare()
        self._subscriber.undeclare()


def key_part(text: str, what: str) -> str:
    """``text`` where it can be part of a Zenoh key; ValueError naming ``what`` otherwise."""
    if not text or _NOT_IN_A_KEY.search(text):
        raise ValueError(f"{what} {text[:40]!r} cannot be part of a Zenoh key (no '/', '*', "
                         "'$', '?', '#' or spaces)")
    return text


def _error_text(payload: bytes) -> str:
    """The message of a rig's error reply (``{"error": ...}``), or its bytes as text."""
    try:
        return str(orjson.loads(payload)["error"])
    except (ValueError, KeyError, TypeError):
        return payload.decode(errors="replace")
