"""SCPI transports against a real SCPI server on 127.0.0.1 (tests/scpi_server.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scpi_server import ScopeServer

from drivers.base import SourceConnectionError, SourceFormatError
from drivers.scpi import SocketTransport, VisaTransport, open_transport
from monitor.net import free_port


@pytest.fixture
def scope():
    with ScopeServer() as server:
        yield server


@pytest.mark.parametrize("kind", ["socket", "visa"])
def test_query_and_binary_block(scope, kind):
    resource = scope.resource if kind == "socket" else scope.visa_resource
    link = open_transport(resource, timeout=2.0)
    try:
        assert isinstance(link, SocketTransport if kind == "socket" else VisaTransport)
        assert link.query("*IDN?") == scope.idn
        link.write("TRAC? INT2")
        header = link.read_until(b"#", 4096).decode()
        data = link.read_block()
        assert link.read_line() == ")))"
        assert header.startswith("(DIF (VERsion 1999.1)") and header.endswith("(CURVe (")
        counts = np.frombuffer(data, "<i2")
        assert np.array_equal(counts, scope.counts(2))
        assert max(data) > 0x7F  # negative counts: the block is truly binary
        assert link.query("SYST:ERR?") == '0,"No error"'  # the stream stayed in step
    finally:
        link.close()


def test_visa_socket_resource_over_raw_socket(scope):
    link = open_transport(scope.visa_resource, timeout=2.0, transport="socket")
    try:
        assert isinstance(link, SocketTransport)
        assert link.query("*IDN?") == scope.idn
    finally:
        link.close()


@pytest.mark.parametrize("kind", ["socket", "visa"])
def test_timeout_names_resource_and_command(scope, kind):
    scope.stall_after = 40  # inside the DIF header
    resource = scope.resource if kind == "socket" else scope.visa_resource
    link = open_transport(resource, timeout=0.2)
    try:
        link.write("TRAC? INT1")
        with pytest.raises(SourceConnectionError) as err:
            link.read_until(b"#", 4096)
        assert str(err.value) == f"{resource}: no reply to 'TRAC? INT1' within 0.2 s"
    finally:
        link.close()


def test_connection_closed_by_instrument(scope):
    scope.drop_fetches = 1
    link = open_transport(scope.resource, timeout=1.0)
    try:
        link.write("TRAC? INT1")
        with pytest.raises(SourceConnectionError,
                           match=r"connection closed by the instrument during 'TRAC\? INT1'"):
            link.read_until(b"#", 4096)
    finally:
        link.close()


@pytest.mark.parametrize("resource", ["tcp://127.0.0.1:{port}",
                                      "TCPIP0::127.0.0.1::{port}::SOCKET"])
def test_connection_refused(resource):
    resource = resource.format(port=free_port())
    link = None
    with pytest.raises(SourceConnectionError) as err:
        # pyvisa-py connects on first use, the raw socket at once: both fail by then.
        link = open_transport(resource, timeout=0.5)
        link.query("*IDN?")
    if link is not None:
        link.close()
    assert str(err.value).startswith(f"{resource}: ")
    assert "refused" in str(err.value)


def test_a_visa_resource_that_cannot_be_opened_is_a_connection_error():
    # pyvisa-py raises a bare Exception here, as for a host name it cannot resolve
    with pytest.raises(SourceConnectionError, match="cannot open: could not connect"):
        VisaTransport("TCPIP0::127.0.0.1::99999::SOCKET", timeout=0.5)


def test_not_a_socket_resource():
    with pytest.raises(SourceConnectionError, match="not a socket resource"):
        SocketTransport("USB0::0x1234::0x5678::SN1::INSTR", timeout=0.5)


@pytest.mark.parametrize("reply, message", [
    (b"#A1234\n", r"'#' followed by b'A' instead of a digit 1-9"),
    (b"#0\n", r"'#' followed by b'0'"),
    (b"#3x12abc\n", r"block length field b'x12' is not a number"),
])
def test_malformed_block(scope, reply, message):
    scope.fetch_reply = reply
    link = open_transport(scope.resource, timeout=1.0)
    try:
        link.write("TRAC? INT1")
        link.read_until(b"#", 16)
        with pytest.raises(SourceFormatError, match=message) as err:
            link.read_block()
        assert scope.resource in str(err.value) and "TRAC? INT1" in str(err.value)
    finally:
        link.close()


def test_a_block_longer_than_the_limit_is_refused_before_its_data(scope):
    scope.fetch_reply = b"#9100000000" + b"\0" * 400 + b"\n"  # claims 100 MB, sends 400 B
    link = open_transport(scope.resource, timeout=1.0)
    try:
        link.write("TRAC? INT1")
        link.read_until(b"#", 16)
        with pytest.raises(SourceFormatError, match="announces a block of 100000000 bytes, "
                                                    "more than the 4000 expected at most"):
            link.read_block(limit=4000)
    finally:
        link.close()


def test_header_without_block_marker(scope):
    scope.fetch_reply = b"(DIF " + b"x" * 200 + b"\n"
    link = open_transport(scope.resource, timeout=1.0)
    try:
        link.write("TRAC? INT1")
        with pytest.raises(SourceFormatError, match=r"has no b'#' within 64 bytes"):
            link.read_until(b"#", 64)
    finally:
        link.close()
