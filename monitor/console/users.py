"""Who may give commands from the console: a TOML file of users with hashed passwords, and the
logins of the people using it now.

The file, one table per user::

    [users.alice]
    password = "scrypt$16384$8$1$<salt>$<hash>"   # gearwatch console --hash-password
    operator = "alice"                             # the name the rigs know; default the user

``operator`` is the name the command keys carry (``gearwatch/<rig>/ack/<operator>``) and the
rigs' and router's access control match: the same names as ``operators`` of
``[outputs.zenoh]`` or the router's ``usernames``. Passwords are stored as scrypt hashes
(`hash_password`); the file is read once, at start.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import re
import secrets
import threading
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from monitor.errors import ConfigError

#: scrypt's cost (n, r, p): about 50 ms and 16 MB a login on this machine.
SCRYPT = (16384, 8, 1)
_NOT_AN_OPERATOR = re.compile(r"[/*$?#:\s]")
SESSION_SECONDS = 12 * 3600.0


def hash_password(password: str, salt: bytes | None = None) -> str:
    """``"scrypt$n$r$p$<salt>$<hash>"`` of ``password`` (base64 salt and hash)."""
    salt = salt or secrets.token_bytes(16)
    n, r, p = SCRYPT
    digest = hashlib.scrypt(password.encode(), salt=salt, n=n, r=r, p=p, dklen=32)
    return "$".join(["scrypt", str(n), str(r), str(p), base64.b64encode(salt).decode(),
                     base64.b64encode(digest).decode()])


def check_password(password: str, stored: str) -> bool:
    """Whether ``password`` is the one ``stored`` (`hash_password`) was made of."""
    _, n, r, p, salt, digest = stored.split("$")
    mine = hashlib.scrypt(password.encode(), salt=base64.b64decode(salt), n=int(n), r=int(r),
                          p=int(p), dklen=32)
    return hmac.compare_digest(mine, base64.b64decode(digest))


@dataclass(frozen=True)
class User:
    name: str
    operator: str
    password: str  # its hash


def load_users(path: Path) -> dict[str, User]:
    """The users of a file (see the module); `ConfigError` naming the file and key."""
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read the users file: {exc.strerror}", str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not TOML: {exc}", str(path)) from None
    unknown = sorted(set(data) - {"users"})
    if unknown:
        raise ConfigError("unknown table; the file has [users.<name>] tables only", str(path),
                          unknown[0])
    users = {}
    for name, entry in (data.get("users") or {}).items():
        key = f"users.{name}"
        if not isinstance(entry, dict):
            raise ConfigError("expected a table with password and operator", str(path), key)
        extra = sorted(set(entry) - {"password", "operator"})
        if extra:
            raise ConfigError("unknown key; a user has password and operator", str(path),
                              f"{key}.{extra[0]}")
        stored = entry.get("password")
        if not isinstance(stored, str) or not re.fullmatch(
                r"scrypt\$\d+\$\d+\$\d+\$[A-Za-z0-9+/=]+\$[A-Za-z0-9+/=]+", stored):
            raise ConfigError("expected a hash made by 'gearwatch console --hash-password' "
                              "(scrypt$…)", str(path), f"{key}.password")
        operator = entry.get("operator", name)
        if not isinstance(operator, str) or not operator or _NOT_AN_OPERATOR.search(operator):
            raise ConfigError(f"{operator!r} cannot name an operator (no '/', '*', '$', '?', "
                              "'#', ':' or spaces)", str(path), f"{key}.operator")
        users[name] = User(name, operator, stored)
    return users


@dataclass
class Login:
    """One person logged in to the console."""

    user: str
    operator: str
    expires: float
    session: object | None = None  # their own Zenoh session, where the console opens one


@dataclass
class Logins:
    """The logins of the people using the console, by the token of their cookie."""

    users: dict[str, User]
    seconds: float = SESSION_SECONDS
    _by_token: dict[str, Login] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def check(self, user: str, password: str) -> User | None:
        """The user whose name and password these are, None otherwise (same work either
        way, so a wrong name takes as long as a wrong password)."""
        known = self.users.get(user)
        stored = known.password if known else _DUMMY
        return known if check_password(password, stored) and known else None

    def start(self, user: User, session: object | None = None) -> str:
        """A new login of ``user``; its token."""
        token = secrets.token_urlsafe(32)
        with self._lock:
            self._by_token[token] = Login(user.name, user.operator, time.time() + self.seconds,
                                          session)
        return token

    def get(self, token: str | None) -> Login | None:
        """The login of ``token`` while it lasts."""
        if not token:
            return None
        with self._lock:
            login = self._by_token.get(token)
            if login is not None and login.expires < time.time():
                del self._by_token[token]
                _close(login)
                return None
            return login

    def end(self, token: str | None) -> None:
        with self._lock:
            login = self._by_token.pop(token or "", None)
        if login is not None:
            _close(login)

    def close(self) -> None:
        with self._lock:
            logins, self._by_token = list(self._by_token.values()), {}
        for login in logins:
            _close(login)


def _close(login: Login) -> None:
    if login.session is not None:
        login.session.close()


_DUMMY = hash_password("not a password", b"0" * 16)
