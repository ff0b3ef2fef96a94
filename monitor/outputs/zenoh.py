"""Zenoh output: alarms, features, status and alarm history on an embedded Zenoh peer.

Keys, with ``<rig>`` the rig name:

- ``gearwatch/<rig>/<channel>/alarm`` — each `Alarm` as JSON (`Alarm.to_dict`);
- ``gearwatch/<rig>/<channel>/features`` — every hop: ``{"channel", "t", "bands", "peak",
  "p2p", "rms"}`` (``t`` in s of stream time, values in the band signal's units);
- ``gearwatch/<rig>/status`` — queryable: ``{"rig", "uptime", "channels": {name: state},
  "thresholds": {name: {band: {feature: [alert, danger]}}}, ...}`` plus the daemon's figures;
- ``gearwatch/<rig>/alarms`` — queryable: the journal's alarm history, oldest first; selector
  parameters ``channel`` and ``limit`` narrow it (``gearwatch/paper/alarms?limit=10``);
- ``gearwatch/<rig>/ack`` — subscriber: a JSON acknowledge request (`ACK_SPEC`, ``{}`` for
  everything) handed to the daemon;
- ``gearwatch/<rig>/alive`` — liveliness token while the monitor runs.

By default the session is a peer that needs nothing else running; ``connect`` adds routers or
peers to reach, ``listen`` the endpoints to accept on. TLS and user/password settings, a
Zenoh configuration file and any other Zenoh setting are passed through, the latter as
``[outputs.zenoh.config]`` entries ``"path/in/zenoh/config" = value``.

An alarm counts as delivered only when some subscriber matches its key: with nobody
listening `ZenohOutput.publish_alarm` returns False and the journal sends it again later.
Non-finite numbers are sent as JSON ``null``.
"""

from __future__ import annotations

import json
import logging
import math
import re
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import zenoh

from monitor.dsp.bands import band_names
from monitor.errors import ConfigError
from monitor.events import FEATURES, Alarm, ChannelState
from monitor.schema import Field, check

from .base import ACK_SPEC, Output, OutputContext, OutputError

log = logging.getLogger(__name__)

_JSON = zenoh.Encoding.APPLICATION_JSON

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
    "enable_mtls": Field((bool, type(None)), default=None, doc="require client certificates"),
    "verify_name_on_connect": Field(
        (bool, type(None)), default=None, doc="check the server name against its certificate"
    ),
}


def peer_config(listen: Sequence[str] = (), connect: Sequence[str] = ()) -> zenoh.Config:
    """A peer that accepts on ``listen`` and reaches ``connect`` only (no multicast scouting).

    What a client of the monitor on the same host opens, e.g.
    ``zenoh.open(peer_config(connect=["tcp/127.0.0.1:7447"]))``.
    """
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return cfg


def _json(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def _clean(x: Any) -> Any:
    """``x`` with non-finite floats replaced by None (JSON has no NaN)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def _row(a: np.ndarray) -> list:
    return [float(v) if math.isfinite(v) else None for v in a.tolist()]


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
        See `SPEC`.
    """

    kind = "zenoh"
    SPEC = {
        "mode": Field(
            str,
            default="peer",
            choices=("peer", "client"),
            doc="peer needs nothing else running; client needs a router",
        ),
        "connect": Field(list, default=[], doc="endpoints to reach, e.g. 'tcp/10.0.0.5:7447'"),
        "listen": Field(
            (list, type(None)),
            default=None,
            doc="endpoints to accept on; default Zenoh's (any interface, any port)",
        ),
        "multicast_scouting": Field(bool, default=True, doc="find peers by UDP multicast"),
        "tls": Field(dict, default={}, spec=TLS_SPEC, doc="transport/link/tls settings"),
        "user": Field((str, type(None)), default=None, doc="user name for usrpwd auth"),
        "password": Field((str, type(None)), default=None, doc="password for usrpwd auth"),
        "users_file": Field(
            (str, type(None)),
            default=None,
            doc="file of 'user:password' lines accepted from others",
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
            if not part or re.search(r"[/*$?#\s]", part):
                raise ConfigError(
                    f"{part!r} cannot be part of a Zenoh key (no '/', '*', '$', "
                    f"'?', '#' or spaces)",
                    self.file,
                    self.key,
                )
        self.prefix = f"gearwatch/{context.rig}"
        self.session: zenoh.Session | None = None
        self._alarm_pubs: dict[str, zenoh.Publisher] = {}
        self._feature_pubs: dict[str, zenoh.Publisher] = {}
        self._entities: list = []
        self._states: dict[str, dict] = {}
        self._thresholds: dict[str, dict] = {}
        self._opened = 0.0

    # -- configuration --------------------------------------------------------------------

    def config(self) -> zenoh.Config:
        """The Zenoh configuration the options describe."""
        o = self.options
        settings: list[tuple[str, str, Any]] = [
            ("mode", "mode", o["mode"]),
            ("connect", "connect/endpoints", o["connect"]),
        ]
        if o["listen"] is not None:
            settings.append(("listen", "listen/endpoints", o["listen"]))
        settings.append(
            ("multicast_scouting", "scouting/multicast/enabled", o["multicast_scouting"])
        )
        settings += [
            (f"tls.{k}", f"transport/link/tls/{k}", v) for k, v in o["tls"].items() if v is not None
        ]
        settings += [
            (k, f"transport/auth/usrpwd/{path}", o[k])
            for k, path in (
                ("user", "user"),
                ("password", "password"),
                ("users_file", "dictionary_file"),
            )
            if o[k] is not None
        ]
        settings += [(f"config.{k}", k, v) for k, v in o["config"].items()]

        if o["config_file"] is not None:
            try:
                cfg = zenoh.Config.from_file(o["config_file"])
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

    # -- Output ---------------------------------------------------------------------------

    def open(self) -> ZenohOutput:
        """Open the session and declare every key."""
        if self.session is not None:
            return self
        cfg = self.config()
        try:
            self.session = zenoh.open(cfg)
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
            self._entities = [
                s.declare_queryable(f"{p}/status", self._on_status),
                s.declare_queryable(f"{p}/alarms", self._on_alarms),
                s.declare_subscriber(f"{p}/ack", self._on_ack),
                s.liveliness().declare_token(f"{p}/alive"),
            ]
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
            pub.put(_json(_clean(alarm.to_dict())))
        except zenoh.ZError as exc:
            log.warning("Zenoh output %s: alarm %s not sent: %s", self.name, alarm.id, _short(exc))
            return False
        return True

    def publish_features(self, channel: str, batch) -> None:
        if not self.options["features"] or len(batch.t) == 0:
            return
        pub = self._feature_pubs[channel]
        names = [b.name for b in batch.bands]
        for i, t in enumerate(batch.t.tolist()):
            pub.put(
                _json(
                    {
                        "channel": channel,
                        "t": t,
                        "bands": names,
                        "peak": _row(batch.peak[i]),
                        "p2p": _row(batch.p2p[i]),
                        "rms": _row(batch.rms[i]),
                    }
                )
            )

    def publish_state(self, states: Sequence[ChannelState]) -> None:
        self._states = self._states | {s.channel: _clean(s.to_dict()) for s in states}

    def set_thresholds(self, channel: str, alert: np.ndarray, danger: np.ndarray) -> None:
        table = {}
        for band, a_row, d_row in zip(
            band_names(len(alert) - 1),
            np.asarray(alert).tolist(),
            np.asarray(danger).tolist(),
            strict=True,
        ):
            limits = {
                f: _clean([a, d])
                for f, a, d in zip(FEATURES, a_row, d_row, strict=True)
                if math.isfinite(a) or math.isfinite(d)
            }
            if limits:
                table[band] = limits
        self._thresholds = self._thresholds | {channel: table}

    # -- callbacks (Zenoh threads) ----------------------------------------------------------

    def status(self) -> dict:
        """What the status queryable replies: the channel states, merged with the daemon's."""
        reply = {
            "rig": self.context.rig,
            "uptime": time.monotonic() - self._opened,
            "channels": {ch: dict(st) for ch, st in self._states.items()},
            "thresholds": self._thresholds,
        }
        extra = self.context.status() if self.context.status is not None else {}
        for key, value in extra.items():
            if key == "channels":
                for ch, figures in value.items():
                    reply["channels"][ch] = reply["channels"].get(ch, {}) | figures
            else:
                reply[key] = value
        return reply

    def _on_status(self, query: zenoh.Query) -> None:
        try:
            query.reply(f"{self.prefix}/status", _json(_clean(self.status())))
        except Exception as exc:  # a callback must not raise into Zenoh
            log.exception("Zenoh status query failed")
            query.reply_err(_json({"error": str(exc)}))

    def _on_alarms(self, query: zenoh.Query) -> None:
        try:
            params = query.parameters
            channel, limit = params.get("channel"), params.get("limit")
            if limit is not None and not limit.isdigit():
                query.reply_err(_json({"error": f"limit must be a whole number, got {limit!r}"}))
                return
            history = (
                self.context.history(channel, int(limit) if limit else None)
                if self.context.history
                else []
            )
            query.reply(f"{self.prefix}/alarms", _json(_clean([a.to_dict() for a in history])))
        except Exception as exc:
            log.exception("Zenoh alarms query failed")
            query.reply_err(_json({"error": str(exc)}))

    def _on_ack(self, sample: zenoh.Sample) -> None:
        try:
            text = sample.payload.to_bytes().decode() or "{}"
            request = check(json.loads(text), ACK_SPEC, file=str(sample.key_expr))
        except (ValueError, ConfigError) as exc:
            log.warning("Zenoh output %s: ignored acknowledge request: %s", self.name, exc)
            return
        if self.context.on_ack is None:
            log.warning(
                "Zenoh output %s: acknowledge request %s but nobody handles it", self.name, request
            )
            return
        try:
            self.context.on_ack(request)
        except Exception:
            log.exception("acknowledge handler failed on %s", request)

    def close(self) -> None:
        if self.session is None:
            return
        for entity in [*self._entities, *self._alarm_pubs.values(), *self._feature_pubs.values()]:
            entity.undeclare()
        self._entities, self._alarm_pubs, self._feature_pubs = [], {}, {}
        # closing the session is what lets the interpreter exit with callbacks declared
        self.session.close()
        self.session = None
