"""`monitor.console.users`: hashed passwords, the users file, the logins."""

from __future__ import annotations

import pytest

from monitor.console.users import Logins, check_password, hash_password, load_users
from monitor.errors import ConfigError


def test_a_password_checks_against_its_hash_and_no_other():
    stored = hash_password("alice-secret")
    assert stored.startswith("scrypt$16384$8$1$")
    assert check_password("alice-secret", stored)
    assert not check_password("alice-secreT", stored)
    assert hash_password("alice-secret") != stored  # a salt of its own each time


def test_the_users_file_maps_users_to_operators(tmp_path):
    path = tmp_path / "users.toml"
    path.write_text(f'[users.alice]\npassword = "{hash_password("a")}"\n'
                    f'[users.night-shift]\npassword = "{hash_password("b")}"\n'
                    'operator = "bob"\n')
    users = load_users(path)
    assert {u.name: u.operator for u in users.values()} == {"alice": "alice",
                                                            "night-shift": "bob"}


@pytest.mark.parametrize("text, key, message", [
    ('[users.alice]\npassword = "hunter2"\n', "users.alice.password", "expected a hash"),
    (f'[users.alice]\npassword = "{hash_password("a")}"\noperator = "a/b"\n',
     "users.alice.operator", "cannot name an operator"),
    (f'[users.alice]\npassword = "{hash_password("a")}"\nrole = "admin"\n',
     "users.alice.role", "unknown key"),
    ('[people.alice]\n', "people", "unknown table"),
], ids=["plain password", "operator", "unknown key", "unknown table"])  # a hash is salted
def test_a_mistake_in_the_users_file_names_the_file_and_key(tmp_path, text, key, message):
    path = tmp_path / "users.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_users(path)
    assert str(path) in str(err.value) and key in str(err.value) and message in str(err.value)


def test_a_login_lasts_its_time_and_ends_on_logout(tmp_path, monkeypatch):
    path = tmp_path / "users.toml"
    path.write_text(f'[users.alice]\npassword = "{hash_password("a")}"\n')
    logins = Logins(load_users(path), seconds=60.0)
    assert logins.check("alice", "wrong") is None and logins.check("nobody", "a") is None
    token = logins.start(logins.check("alice", "a"))
    assert logins.get(token).operator == "alice"
    assert logins.get("not-a-token") is None
    logins.end(token)
    assert logins.get(token) is None
    token = logins.start(logins.check("alice", "a"))
    import time

    later = time.time() + 61.0
    monkeypatch.setattr(time, "time", lambda: later)
    assert logins.get(token) is None  # expired
