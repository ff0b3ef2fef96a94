"""Ports and addresses for the servers the monitor starts, tried on this machine's loopback."""

from __future__ import annotations

import socket

import pytest

from monitor.net import check_bind, free_port, port_in_use, url_host


def test_a_free_port_takes_a_server_and_is_in_use_while_it_listens():
    port = free_port()
    assert not port_in_use("127.0.0.1", port)
    with socket.create_server(("127.0.0.1", port)):
        assert port_in_use("127.0.0.1", port)
    assert not port_in_use("127.0.0.1", port)  # free again once closed


@pytest.mark.parametrize("bind, loopback", [
    ("127.0.0.1", True), ("127.0.0.2", True), ("::1", True),
    ("0.0.0.0", False), ("::", False), ("192.168.1.20", False),
])
def test_only_loopback_addresses_keep_a_server_to_this_machine(bind, loopback):
    assert check_bind(bind) is loopback


def test_a_host_name_is_no_address_to_bind():
    with pytest.raises(ValueError):
        check_bind("localhost")


def test_browsers_reach_every_interface_by_the_machines_name_and_ipv6_in_brackets():
    assert url_host("127.0.0.1") == "127.0.0.1"
    assert url_host("::1") == "[::1]"
    assert url_host("0.0.0.0") == socket.getfqdn()
