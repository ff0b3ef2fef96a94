"""Zenoh output: alarms, features, the operating point, status and alarm history on Zenoh.

Keys, with ``<rig>`` the rig name:

- ``gearwatch/<rig>/<channel>/alarm`` — each `Alarm` as JSON (`Alarm.to_dict`);
- ``gearwatch/<rig>/<channel>/features`` — every hop: ``{"channel", "t", "bands", "peak",
  "p2p", "rms"}`` (``t`` in s of stream time, values in the band signal's units);
- ``gearwatch/<rig>/operating`` — the rig's `OperatingPoint` as JSON, at most once per hop;
- ``gearwatch/<rig>/status`` — queryable: ``{"rig", "uptime", "operating", "channels": {name:
  state}, "thresholds": {name: {band: {feature: [alert, danger]}}}, "baselines": {name: {band:
  {feature: level}}}, ...}`` plus the daemon's figures (``baselines``: the healthy level the
  limits stand on, learned or the model's);
- ``gearwatch/<rig>/alarms`` — queryable: the journal's alarm history, oldest first. Selector
  parameters, separated by ``;`` as in every Zenoh selector: ``channel``; ``since`` (alarms
  whose seq is greater: what a receiver missed); ``limit`` (the last N, or with ``since`` the
  first N, to page forward). ``gearwatch/paper/alarms?channel=vs;since=41``;
- ``gearwatch/<rig>/trend`` — queryable, with a trend store among the outputs: one series of
  the trend history (`monitor.trends.query.reply`) for ``channel``, ``band``, ``feature``,
  ``from``, ``to`` (Unix s, ISO time or ``7d`` back from now) and optionally ``level`` and
  ``points``: ``gearwatch/paper/trend?channel=vs;band=d2;feature=peak;from=7d``;
- ``gearwatch/<rig>/ack/<operator>`` — subscriber: a JSON acknowledge request (`ACK_SPEC`,
  ``{}`` for everything) by ``<operator>``, handed to the daemon with ``by = <operator>``;
- ``gearwatch/<rig>/learn/<operator>`` — subscriber: a JSON learn request (`LEARN_SPEC`:
  ``{"channel": "vs"}`` learns the bin the rig is in now, ``{"forget": true}`` drops every
  learned baseline) by ``<operator>``;
- ``gearwatch/<rig>/commands`` — each command's outcome as it is carried out or refused
  (`monitor.outputs.commands`: ``{"rig", "command", "by", "request", "outcome": "done" |
  "refused", "detail", "wall_time"}``, the request with the ``ref`` its sender gave), after it
  is written to the command log (``<output>-commands.jsonl`` in the state folder); and a
  queryable of that log, oldest first (``limit``: the last N);
- ``gearwatch/<rig>/alive`` — liveliness token while the monitor runs.

By default the session is a peer on ``tcp/127.0.0.1:7447`` without multicast scouting: only
processes on this host reach it. ``connect`` adds routers or peers to reach, ``listen`` other
endpoints to accept on; TLS, user/password logins, a Zenoh configuration file and any other
Zenoh setting are passed through, the latter as ``[outputs.zenoh.config]`` entries
``"path/in/zenoh/config" = value``.

A Zenoh sample carries no sender identity, so a command (acknowledge, learn) names its operator
in its key, and with ``operators`` set the session's access control (`access_control`) makes
that name authenticated: every peer allowed to connect may subscribe and query, and only
operator X may put, on ``…/ack/X`` and ``…/learn/X`` alone. Zenoh matches the subject by the
login's user name (``users_file``) or the certificate's common name (``tls.enable_mtls``), and
a put by its key.

An alarm counts as delivered when some subscriber matches its key: with nobody listening
`ZenohOutput.publish_alarm` returns False and the journal sends it again later. A put reaches
whoever listens at that moment; a receiver that was away fetches what it missed with ``since``.
Non-finite numbers are sent as JSON ``null``.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import math
import re
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import zenoh

from monitor.dsp.bands import band_names
from monitor.errors import ConfigError, GearwatchError
from monitor.events import FEATURES, Alarm, ChannelState, OperatingPoint
from monitor.schema import Field, check

from .audit import Audit
from .base import ACK_SPEC, LEARN_SPEC, Output, OutputContext, OutputError
from .commands import CommandLog

log = logging.getLogger(__name__)

_JSON = zenoh.Encoding.APPLICATION_JSON
_NOT_IN_A_KEY = re.compile(r"[/*$?#\s]")
#: Commands an operator may give, each on ``gearwatch/<rig>/<command>/<operator>``.
COMMANDS = ("ack", "learn")
_NOT_AN_OPERATOR = re.compile(r"[/*$?#:\s]")  # ':' ends the user name in a users_file line

TLS_SPEC = {
    k: Field((str, type(None)), default=None, doc="PEM file path")
    for k in (
        "root_ca_certificate",
        "listen_private_key",
        "listen_certificate",
        "connect_private_key",
        "connect_certificate",
    )
} | {
    "enable_mtls": Field(
        (bool, type(None)), default=None, doc="require (and present) client certificates"
    ),
    "verify_name_on_connect": Field(
        (bool, type(None)), default=None, doc="check the server name against its certificate"
    ),
}

#: What an authenticated peer may send the monitor: subscriptions and queries, no data.
_CONSUME = ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]
_EVERY_MESSAGE = [
    "put",
    "delete",
    "declare_subscriber",
    "declare_queryable",
    "query",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]


def peer_config(listen: Sequence[str] = (), connect: Sequence[str] = ()) -> zenoh.Config:
    """A peer that accepts on ``listen`` and reaches ``connect`` only (no multicast scouting,
    no gossip: it connects to no other peer a peer tells it of).

    What a client of the monitor on the same host opens, e.g.
    ``zenoh.open(peer_config(connect=["tcp/127.0.0.1:7447"]))``.
    """
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")  # connects to no peer it is told of
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return cfg


def access_control(
    prefix: str, operators: Sequence[str], *, usernames: bool, cert_common_names: bool
) -> dict:
    """The Zenoh ``access_control`` section that lets only ``operators`` give commands.

    Zenoh's rule: an explicit allow of any subject the peer matches lets a message through,
    default deny stops the rest. Every peer (the empty subject matches all) may declare
    subscribers and send queries, and receives whatever the monitor sends; operator X, matched
    by user name and/or certificate common name, may also put on ``<prefix>/ack/X`` and
    ``<prefix>/learn/X``. Nothing
    else enters: no put, no delete, no queryable, no reply.

    Parameters
    ----------
    prefix : str
        ``"gearwatch/<rig>"``.
    operators : sequence of str
        Operator names: login user names or certificate common names.
    usernames, cert_common_names : bool
        Match operators by the user name of their login, by their certificate, or both (either
        then suffices).
    """
    rules = [
        {"id": "consume", "permission": "allow", "flows": ["ingress"], "messages": _CONSUME,
         "key_exprs": ["**"]},
        {"id": "receive", "permission": "allow", "flows": ["egress"], "messages": _EVERY_MESSAGE,
         "key_exprs": ["**"]},
    ]
    subjects: list[dict] = [{"id": "anyone"}]
    policies = [{"rules": ["consume", "receive"], "subjects": ["anyone"]}]
    for op in operators:
        rules.append({"id": f"commands {op}", "permission": "allow", "flows": ["ingress"],
                      "messages": ["put"],
                      "key_exprs": [f"{prefix}/{c}/{op}" for c in COMMANDS]})
        ids = []
        if usernames:
            subjects.append({"id": f"user {op}", "usernames": [op]})
            ids.append(f"user {op}")
        if cert_common_names:
            subjects.append({"id": f"certificate {op}", "cert_common_names": [op]})
            ids.append(f"certificate {op}")
        policies.append({"rules": [f"commands {op}"], "subjects": ids})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def beyond_loopback(endpoint: str) -> bool:
    """Whether a Zenoh endpoint (``"tcp/127.0.0.1:7447"``) reaches past this host."""
    proto, _, address = endpoint.partition("/")
    if proto.startswith("unixsock") or proto == "unixpipe":
        return False
    host = address.split("#")[0].rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return False
    try:
        return not ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name: assume it leaves the host
        return True


def _json(obj: Any) -> bytes:
    """``obj`` as compact JSON: NaN and ±inf as null (JSON has no NaN), numpy values as
    their numbers."""
    return orjson.dumps(obj, option=orjson.OPT_SERIALIZE_NUMPY)


def _peer(message) -> str:
    """Who sent a query or a sample, as far as Zenoh tells (the sender may not say)."""
    info = getattr(message, "source_info", None)
    source = getattr(info, "source_id", None)
    return f"peer {source.zid}" if source is not None else "a peer"


def _short(exc: Exception) -> str:
    """A Zenoh error without its Rust source location."""
    text = str(exc)
    m = re.search(r'msg: "(.*?)(?: at /[^"]*)?"', text)
    return m.group(1) if m else re.sub(r" at /\S+$", "", text)


class ZenohOutput(Output):
    """The monitor on Zenoh: publishers, queryables, an ack subscriber and a liveliness token.

    Parameters
    ----------
    name : str
    context : OutputContext
        ``context.status``, ``context.history`` and ``context.on_ack`` feed the status and
        alarms queryables and the ack subscriber.
    **options
        See `SPEC`. Relative file paths are relative to the configuration file.
    """

    kind = "zenoh"
    SPEC = {
        "mode": Field(
            str,
            default="peer",
            choices=("peer", "client"),
            doc="peer needs nothing else running; client needs a router",
        ),
        "connect": Field(list, default=[], doc="endpoints to reach, e.g. 'tls/10.0.0.5:7447'"),
        "listen": Field(
            list,
            default=["tcp/127.0.0.1:7447"],
            doc="endpoints to accept on; beyond loopback use tls/ with a login",
        ),
        "multicast_scouting": Field(bool, default=False, doc="find peers by UDP multicast"),
        "gossip": Field(bool, default=False,
                        doc="tell peers of the other peers it knows (then a peer on this host "
                            "can pose as the monitor to its clients)"),
        "tls": Field(dict, default={}, spec=TLS_SPEC, doc="transport/link/tls settings"),
        "user": Field((str, type(None)), default=None, doc="own login toward routers and peers"),
        "password": Field((str, type(None)), default=None, doc="password of 'user'"),
        "users_file": Field(
            (str, type(None)),
            default=None,
            doc="file of 'user:password' lines: the logins accepted from others",
        ),
        "operators": Field(
            list,
            default=[],
            doc="user names or certificate common names allowed to acknowledge (needs a login)",
        ),
        "config_file": Field(
            (str, type(None)), default=None, doc="Zenoh JSON5 configuration to start from"
        ),
        "config": Field(dict, default={}, doc='further Zenoh settings: {"path/in/config": value}'),
        "features": Field(bool, default=True, doc="publish band features every hop"),
    }

    def __init__(self, name: str, context: OutputContext, **options):
        super().__init__(name, context, **options)
        for part in (context.rig, *context.channels):
            if not part or _NOT_IN_A_KEY.search(part):
                raise ConfigError(
                    f"{part!r} cannot be part of a Zenoh key (no '/', '*', '$', "
                    f"'?', '#' or spaces)",
                    self.file,
                    self.key,
                )
        o = self.options
        for key in ("connect", "listen", "operators"):
            for i, v in enumerate(o[key]):
                if not isinstance(v, str) or not v:
                    raise ConfigError(f"expected a string, got {v!r}", self.file,
                                      f"{self.key}.{key}[{i}]")
        for i, op in enumerate(o["operators"]):
            if _NOT_AN_OPERATOR.search(op):
                raise ConfigError(
                    f"{op!r} cannot name an operator (it ends the key gearwatch/<rig>/ack/<name>: "
                    f"no '/', '*', '$', '?', '#', ':' or spaces)",
                    self.file, f"{self.key}.operators[{i}]")
        self.prefix = f"gearwatch/{context.rig}"
        self.session: zenoh.Session | None = None
        self._alarm_pubs: dict[str, zenoh.Publisher] = {}
        self._feature_pubs: dict[str, zenoh.Publisher] = {}
        self._operating_pub: zenoh.Publisher | None = None
        self._entities: list = []
        self._states: dict[str, dict] = {}
        self._thresholds: dict[str, dict] = {}
        self._baselines: dict[str, dict] = {}
        self._outcome_pub: zenoh.Publisher | None = None
        state = context.state_dir
        self.commands = CommandLog(state / f"{name}-commands.jsonl" if state else None)
        self._operating: dict | None = None
        self._opened = 0.0
        self.audit = Audit(log)
        self.config()  # every mistake reported on load, not at the first open

    # -- configuration --------------------------------------------------------------------

    def _file(self, key: str, value: str) -> str:
        """``value`` as an existing file, relative to the configuration file's folder."""
        path = Path(value).expanduser()
        if not path.is_absolute() and self.file:
            path = Path(self.file).parent / path
        if not path.is_file():
            raise ConfigError(f"no such file: {str(path)!r}", self.file, f"{self.key}.{key}")
        return str(path)

    @property
    def login(self) -> bool:
        """Whether peers must authenticate: logins from ``users_file`` or client certificates."""
        return self.options["users_file"] is not None or bool(self.options["tls"]["enable_mtls"])

    def config(self) -> zenoh.Config:
        """The Zenoh configuration the options describe."""
        o = self.options
        tls = {k: (self._file(f"tls.{k}", v) if isinstance(v, str) else v)
               for k, v in o["tls"].items() if v is not None}
        settings: list[tuple[str, str, Any]] = [
            ("mode", "mode", o["mode"]),
            ("connect", "connect/endpoints", o["connect"]),
            ("listen", "listen/endpoints", o["listen"]),
            ("multicast_scouting", "scouting/multicast/enabled", o["multicast_scouting"]),
            ("gossip", "scouting/gossip/enabled", o["gossip"]),
        ]
        settings += [(f"tls.{k}", f"transport/link/tls/{k}", v) for k, v in tls.items()]
        settings += [(k, f"transport/auth/usrpwd/{k}", o[k]) for k in ("user", "password")
                     if o[k] is not None]
        if o["users_file"] is not None:
            settings.append(("users_file", "transport/auth/usrpwd/dictionary_file",
                             self._file("users_file", o["users_file"])))
        if o["operators"]:
            settings.append(("operators", "access_control", self._access_control()))
        settings += [(f"config.{k}", k, v) for k, v in o["config"].items()]

        if o["config_file"] is not None:
            path = self._file("config_file", o["config_file"])
            try:
                cfg = zenoh.Config.from_file(path)
            except zenoh.ZError as exc:
                raise ConfigError(
                    f"not a usable Zenoh configuration: {_short(exc)}",
                    self.file,
                    f"{self.key}.config_file",
                ) from None
        else:
            cfg = zenoh.Config()
        for key, path, value in settings:
            try:
                cfg.insert_json5(path, json.dumps(value))
            except (zenoh.ZError, TypeError) as exc:
                raise ConfigError(
                    f"Zenoh rejects {value!r} for '{path}': {_short(exc)}",
                    self.file,
                    f"{self.key}.{key}",
                ) from None
        return cfg

    def _access_control(self) -> dict:
        o, key = self.options, f"{self.key}.operators"
        if not self.login:
            raise ConfigError(
                "operators must prove who they are: set 'users_file' (their logins) or "
                "'tls.enable_mtls' (their certificates, common name = operator)",
                self.file, key)
        if o["mode"] == "client":
            raise ConfigError(
                "in client mode the router sees the operators, this session only the router: "
                "put the access control on the router (see the README) and leave operators unset",
                self.file, key)
        if any(k.split("/")[0] == "access_control" for k in o["config"]):
            raise ConfigError("operators make the access_control section; give one or the other",
                              self.file, key)
        return access_control(self.prefix, o["operators"], usernames=o["users_file"] is not None,
                              cert_common_names=bool(o["tls"]["enable_mtls"]))

    def exposure(self) -> list[str]:
        """What an endpoint beyond loopback leaves open, one phrase each (empty when nothing)."""
        o = self.options
        remote = [e for e in o["listen"] + o["connect"] if beyond_loopback(e)]
        if not remote:
            return []
        found = []
        plain = [e for e in remote if e.split("/")[0] not in ("tls", "quic")]
        if plain:
            found.append(f"{', '.join(plain)} without TLS (alarms and logins travel in clear)")
        if any(beyond_loopback(e) for e in o["listen"]) and not self.login:
            found.append("no login: any host that reaches it reads status and history")
        if not o["operators"] and o["mode"] == "peer":
            found.append("no operators: any peer that reaches it may acknowledge alarms")
        return found

    # -- Output ---------------------------------------------------------------------------

    def open(self) -> ZenohOutput:
        """Open the session and declare every key."""
        if self.session is not None:
            return self
        for issue in self.exposure():
            log.warning("Zenoh output %s: %s", self.name, issue)
        try:
            self.session = zenoh.open(self.config())
        except zenoh.ZError as exc:
            raise OutputError(f"{self.key}: cannot open the Zenoh session: {_short(exc)}") from None
        s, p = self.session, self.prefix
        try:
            for ch in self.context.channels:
                # alarms are rare and must not be dropped under load; features may be
                self._alarm_pubs[ch] = s.declare_publisher(
                    f"{p}/{ch}/alarm",
                    encoding=_JSON,
                    reliability=zenoh.Reliability.RELIABLE,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    priority=zenoh.Priority.INTERACTIVE_HIGH,
                    express=True,
                )
                self._feature_pubs[ch] = s.declare_publisher(f"{p}/{ch}/features", encoding=_JSON)
            self._operating_pub = s.declare_publisher(f"{p}/operating", encoding=_JSON)
            self._outcome_pub = s.declare_publisher(
                f"{p}/commands", encoding=_JSON, reliability=zenoh.Reliability.RELIABLE,
                congestion_control=zenoh.CongestionControl.BLOCK, express=True)
            self._entities = [
                s.declare_queryable(f"{p}/status", self._on_status),
                s.declare_queryable(f"{p}/alarms", self._on_alarms),
                s.declare_queryable(f"{p}/commands", self._on_commands),
                s.declare_subscriber(f"{p}/ack/*", self._on_ack),
                s.declare_subscriber(f"{p}/learn/*", self._on_learn),
                s.liveliness().declare_token(f"{p}/alive"),
            ]
            if self.context.trend is not None:
                self._entities.append(s.declare_queryable(f"{p}/trend", self._on_trend))
        except zenoh.ZError as exc:
            self.close()
            raise OutputError(f"{self.key}: cannot declare the Zenoh keys: {_short(exc)}") from None
        self._opened = time.monotonic()
        # Zenoh's callback threads are not daemon threads: a session left open (the daemon
        # died before closing it) would keep the interpreter from exiting. This hook runs
        # before the interpreter waits for them.
        threading._register_atexit(self.close)
        return self

    def publish_alarm(self, alarm: Alarm) -> bool:
        if alarm.channel not in self._alarm_pubs:
            raise OutputError(f"alarm {alarm.id}: channel {alarm.channel!r} is not configured")
        pub = self._alarm_pubs[alarm.channel]
        try:
            if not pub.matching_status.matching:
                return False
            pub.put(_json(alarm.to_dict()))
        except zenoh.ZError as exc:
            log.warning("Zenoh output %s: alarm %s not sent: %s", self.name, alarm.id, _short(exc))
            return False
        return True

    def publish_features(self, channel: str, batch) -> None:
        if not self.options["features"] or len(batch.t) == 0:
            return
        pub = self._feature_pubs[channel]
        names = [b.name for b in batch.bands]
        rows = zip(batch.t.tolist(), batch.peak.tolist(), batch.p2p.tolist(),
                   batch.rms.tolist(), strict=True)
        for t, peak, p2p, rms in rows:
            pub.put(_json({"channel": channel, "t": t, "bands": names, "peak": peak,
                           "p2p": p2p, "rms": rms}))

    def publish_operating(self, point: OperatingPoint) -> None:
        self._operating = point.to_dict()
        self._operating_pub.put(_json(self._operating))

    def publish_state(self, states: Sequence[ChannelState]) -> None:
        self._states = self._states | {s.channel: s.to_dict() for s in states}

    def set_thresholds(self, channel: str, alert: np.ndarray, danger: np.ndarray,
                       reference: np.ndarray | None = None) -> None:
        alert, danger = np.asarray(alert), np.asarray(danger)
        ref = np.full(alert.shape, np.nan) if reference is None else np.asarray(reference)
        table, bases = {}, {}
        for band, a_row, d_row, r_row in zip(
            band_names(len(alert) - 1), alert.tolist(), danger.tolist(), ref.tolist(),
            strict=True,
        ):
            watched = [(f, a, d, r) for f, a, d, r in zip(FEATURES, a_row, d_row, r_row,
                                                         strict=True)
                       if math.isfinite(a) or math.isfinite(d)]
            if watched:
                table[band] = {f: [a, d] for f, a, d, _ in watched}
                bases[band] = {f: r for f, _, _, r in watched if math.isfinite(r)}
        self._thresholds = self._thresholds | {channel: table}
        self._baselines = self._baselines | {channel: bases}

    # -- callbacks (Zenoh threads) ----------------------------------------------------------

    def status(self) -> dict:
        """What the status queryable replies: the channel states, merged with the daemon's."""
        reply = {
            "rig": self.context.rig,
            "uptime": time.monotonic() - self._opened,
            "operating": self._operating,
            # every configured channel, stated or not yet: a fleet asks the alarm history
            # of the channels named here
            "channels": {ch: dict(self._states.get(ch, {})) for ch in self.context.channels},
            "thresholds": self._thresholds,
            "baselines": self._baselines,
        }
        extra = self.context.status() if self.context.status is not None else {}
        for key, value in extra.items():
            if key == "channels":
                for ch, figures in value.items():
                    reply["channels"][ch] = reply["channels"].get(ch, {}) | figures
            else:
                reply[key] = value
        return reply

    def _answer(self, query: zenoh.Query, key: str, answer) -> None:
        """Reply to ``query`` on ``<prefix>/<key>`` with what ``answer()`` gives (the query
        may name it with wildcards); a request it refuses (ValueError,
        `GearwatchError`) or cannot answer gets a one-line error reply and an audit line: a
        callback must not raise into Zenoh, and no query may fill the log."""
        try:
            try:
                reply = answer()
            except (ValueError, GearwatchError) as exc:
                reason = str(exc)
            except Exception as exc:  # noqa: BLE001 - the querier learns nothing more from it
                reason = f"cannot be answered ({type(exc).__name__}: {exc})"
            else:
                query.reply(f"{self.prefix}/{key}", _json(reply))
                return
            self.audit.refused(_peer(query), str(query.selector)[:200], f"{key} query", reason)
            query.reply_err(_json({"error": " ".join(reason.split())}))
        except zenoh.ZError as exc:  # the querier is gone
            log.debug("Zenoh %s query: no reply: %s", key, _short(exc))

    def _on_status(self, query: zenoh.Query) -> None:
        self._answer(query, "status", self.status)

    def history_request(self, parameters: dict[str, str]) -> dict:
        """The journal's history arguments from selector parameters; ValueError when wrong."""
        unknown = sorted(set(parameters) - {"channel", "since", "limit"})
        if unknown:
            raise ValueError(f"unknown parameter {unknown[0]!r}: the parameters are channel, "
                             f"since and limit, separated by ';'")
        channel = parameters.get("channel")
        if channel is not None and channel not in self.context.channels:
            raise ValueError(f"unknown channel {channel!r}; channels are "
                             f"{', '.join(self.context.channels)} (parameters are separated "
                             f"by ';')")
        since, limit = parameters.get("since"), parameters.get("limit")
        if since is not None and not re.fullmatch(r"-?\d+", since):
            raise ValueError(f"since must be an alarm seq (a whole number), got {since!r}")
        if limit is not None and not limit.isdigit():
            raise ValueError(f"limit must be a whole number, got {limit!r}")
        return {"channel": channel, "since": None if since is None else int(since),
                "limit": int(limit) if limit else None}

    def _on_alarms(self, query: zenoh.Query) -> None:
        def answer() -> list[dict]:
            request = self.history_request(dict(query.parameters))
            history = self.context.history(**request) if self.context.history else []
            return [a.to_dict() for a in history]
        self._answer(query, "alarms", answer)

    def _on_commands(self, query: zenoh.Query) -> None:
        def answer() -> list[dict]:
            parameters = dict(query.parameters)
            unknown = sorted(set(parameters) - {"limit"})
            if unknown:
                raise ValueError(f"unknown parameter {unknown[0]!r}: the parameter is limit")
            limit = parameters.get("limit")
            if limit is not None and not limit.isdigit():
                raise ValueError(f"limit must be a whole number, got {limit!r}")
            return self.commands.history(int(limit) if limit else None)
        self._answer(query, "commands", answer)

    def _outcome(self, sample: zenoh.Sample, request: dict, outcome: str, detail: str) -> None:
        """Log a command's outcome and publish it (a refusal is audited as well)."""
        key = str(sample.key_expr)
        parts = key.split("/")
        by = request.pop("by", parts[-1])
        if outcome == "refused":
            what = {"ack": "acknowledge"}.get(parts[-2], parts[-2])
            self.audit.refused(by or _peer(sample), key, what, detail)
        entry = {"rig": self.context.rig, "command": parts[-2], "by": by, "request": request,
                 "outcome": outcome, "detail": " ".join(detail.split())[:300],
                 "wall_time": time.time()}
        self.commands.append(entry)
        try:
            self._outcome_pub.put(_json(entry))
        except (zenoh.ZError, AttributeError) as exc:  # closing: the log has it
            log.debug("Zenoh output %s: outcome not sent: %s", self.name, exc)

    def _on_trend(self, query: zenoh.Query) -> None:
        # a bad request, an unknown series, a store down: each a GearwatchError
        self._answer(query, "trend", lambda: self.context.trend(dict(query.parameters)))

    def _command(self, sample: zenoh.Sample, spec: dict) -> tuple[dict | None, dict]:
        """The validated request of a command put, with ``by`` its operator (None, its refusal
        logged and published, when it names no operator or is not a valid request), and
        ``{"ref": …}`` where the sender gave one."""
        key = str(sample.key_expr)
        operator = key.rpartition("/")[2]
        try:
            text = sample.payload.to_bytes().decode() or "{}"
            raw = json.loads(text)
        except ValueError as exc:
            raw, error = {}, f"not JSON: {exc}"
        else:
            error = None
        # the sender's reference, so that it learns of the refusal too
        said = {"ref": raw.get("ref")} if isinstance(raw, dict) and isinstance(
            raw.get("ref"), str) else {}
        # a put on a wildcard (ack/*) reaches this subscriber too: it names nobody
        if _NOT_AN_OPERATOR.search(operator) or (
            self.options["operators"] and operator not in self.options["operators"]
        ):
            self._outcome(sample, {**said, "by": operator}, "refused", "not an operator")
            return None, said
        try:
            if error is not None:
                raise ValueError(error)
            request = check(raw, spec, file=key)
        except (ValueError, ConfigError) as exc:
            self._outcome(sample, {**said, "by": operator}, "refused", str(exc))
            return None, said
        return {**request, "by": operator}, said

    def _carry_out(self, sample: zenoh.Sample, spec: dict, handler, done) -> None:
        """Validate a command, hand it to ``handler`` and publish the outcome (``done(result)``
        says what was done)."""
        request, said = self._command(sample, spec)
        if request is None:
            return
        request.pop("ref")  # the sender's, for its outcome: none of the handler's business
        shown = {k: v for k, v in request.items() if v not in (None, False)} | said
        if handler is None:
            self._outcome(sample, shown, "refused", "this monitor takes no such command")
            return
        try:
            result = handler(dict(request))
        except ConfigError as exc:  # an alarm, a bin or a channel the monitor does not have
            self._outcome(sample, shown, "refused", str(exc))
        except Exception as exc:  # noqa: BLE001 - one line: a peer may send it again and again
            self._outcome(sample, shown, "refused", f"failed ({type(exc).__name__}: {exc})")
        else:
            self._outcome(sample, shown, "done", done(result))

    def _on_ack(self, sample: zenoh.Sample) -> None:
        def done(alarms) -> str:
            n = len(alarms or ())
            return f"{n} latched level{'s' * (n != 1)} released"
        self._carry_out(sample, ACK_SPEC, self.context.on_ack, done)

    def _on_learn(self, sample: zenoh.Sample) -> None:
        by = str(sample.key_expr).rpartition("/")[2]

        def done(lines) -> str:
            for line in lines or ():
                log.info("learn request by %s: %s", by, line)
            return "; ".join(lines or ())
        self._carry_out(sample, LEARN_SPEC, self.context.on_learn, done)

    def close(self) -> None:
        if self.session is None:
            return
        pubs = [*self._alarm_pubs.values(), *self._feature_pubs.values(), self._operating_pub,
                self._outcome_pub]
        for entity in [*self._entities, *pubs]:
            if entity is not None:
                entity.undeclare()
        self._entities, self._alarm_pubs, self._feature_pubs = [], {}, {}
        self._operating_pub = self._outcome_pub = None
        # closing the session is what lets the interpreter exit with callbacks declared
        self.session.close()
        self.session = None
