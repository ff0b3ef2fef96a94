"""The MTX 1054 source against a real SCPI server on 127.0.0.1 and pyvisa-sim dialogues."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
from scpi_server import ScopeServer

from drivers import open_source
from drivers.base import (
    G,
    SourceConfigError,
    SourceConnectionError,
    SourceFormatError,
)
from drivers.mtx1054 import (
    AS065_SENSITIVITY,
    InstrumentError,
    MTX1054Source,
    default_commands_path,
    load_commands,
)
from monitor.errors import ConfigError

SIM = f"{Path(__file__).with_name('mtx1054.yaml')}@sim"
FAST = dict(fs=10_000.0, record_length=500, timeout=1.0, backoff=0.01)


@pytest.fixture
def scope():
    with ScopeServer() as server:
        yield server


def _table(tmp_path, old: str, new: str) -> Path:
    text = default_commands_path().read_text()
    assert old in text
    path = tmp_path / "my_scope.toml"
    path.write_text(text.replace(old, new))
    return path


# -- the command table --------------------------------------------------------------------

def test_shipped_table():
    t = load_commands()
    assert t.model["adc_bits"] == 10 and t.model["inputs"] == 4
    assert t.format("fetch", channel=3) == "TRAC? INT3"
    assert t.format("vertical_scale", channel=1, volts_per_div="0.5") == "DISP:TRAC:Y:PDIV1 0.5"
    assert "FORM:DINT ON" in t.commands["setup"]
    assert t.dtype == np.dtype("<i2")


@pytest.mark.parametrize("old, new, key, message", [
    ('arm = "INIT"', 'arm = "INIT"\nfire = "TRIG"', "commands.fire", "unknown key"),
    ('fetch = "TRAC? INT{channel}"', 'fetch = "TRAC? INT{input}"', "commands.fetch",
     "unknown placeholder {input}; this command takes {channel}"),
    ('arm = "INIT"', 'arm = "INIT {points}"', "commands.arm", "takes none"),
    ('identify = "*IDN?"\n', "", "commands.identify", "missing"),
    ('sample_format = "<i2"', 'sample_format = "<f4"', "dif.sample_format", "integer dtype"),
    ("(?P<value>[-+0-9.eE]+)'\nsample_count", "([-+0-9.eE]+)'\nsample_count",
     "dif.sample_interval", "group named 'value'"),
    ("adc_bits = 10", "adc_bits = 0", "model.adc_bits", "in [1, 32]"),
])
def test_bad_table_names_file_and_key(tmp_path, old, new, key, message):
    path = _table(tmp_path, old, new)
    with pytest.raises(ConfigError) as err:
        load_commands(path)
    assert err.value.file == str(path) and err.value.key == key
    assert message in str(err.value)


# -- waveforms over the raw socket and pyvisa-py ------------------------------------------

@pytest.mark.parametrize("kind", ["socket", "visa"])
def test_frames_decode_exactly(scope, kind):
    resource = scope.resource if kind == "socket" else scope.visa_resource
    with MTX1054Source(resource, channels={"vs": 1, "vs_axial": 3}, frames=3, **FAST) as src:
        assert src.idn == scope.idn
        blocks = list(src)
    assert [(b.channel, b.seq) for b in blocks] == [
        ("vs", 0), ("vs_axial", 0), ("vs", 1), ("vs_axial", 1), ("vs", 2), ("vs_axial", 2)]
    for b in blocks:
        inp = 1 if b.channel == "vs" else 3
        assert np.array_equal(b.samples, scope.expected(inp, AS065_SENSITIVITY))
        assert b.samples.dtype == np.float64 and b.fs == pytest.approx(10_000.0)
        assert b.new_segment and b.n_nonfinite == 0
    t0 = [b.t0 for b in blocks[::2]]
    assert all(b >= a + 500 / 10_000.0 for a, b in zip(t0, t0[1:], strict=False))


def test_configuration_follows_options(scope):
    src = MTX1054Source(scope.resource, channels=["vs"], sensitivity=0.01, input_range=40.0,
                        frames=1, **FAST)
    with src:
        (block,) = list(src)
    # ±40 m/s² at 10 mV/(m/s²) is ±0.4 V over 8 divisions; 500 samples at 10 kHz over 10.
    assert "DISP:TRAC:Y:PDIV1 0.1" in scope.log and "DISP:TRAC:X:PDIV 0.005" in scope.log
    assert "ACQ:POIN 500" in scope.log and "FORM:DINT ON" in scope.log
    assert scope.points == 500
    spec = src.channels[0]
    assert (spec.name, spec.kind, spec.units, spec.adc_bits) == ("vs", "vs", "m/s^2", 10)
    assert spec.input_range == 40.0 and spec.sensitivity == 0.01
    # a 10-bit count is 0.8 V / 1024 = 0.78 mV, i.e. 0.078 m/s² at this sensitivity
    steps = np.unique(np.diff(np.unique(block.samples)))
    assert steps.min() == pytest.approx(0.8 / 1024 / 0.01)
    assert np.abs(block.samples).max() <= 40.0


def test_user_table_without_code_changes(scope, tmp_path):
    # A firmware sending unsigned big-endian counts with an offset: only the table changes.
    path = _table(tmp_path, 'sample_format = "<i2"', 'sample_format = ">u2"')
    with ScopeServer(commands=path) as other:
        with MTX1054Source(other.resource, commands=path, frames=1, **FAST) as src:
            (block,) = list(src)
        assert np.array_equal(block.samples, other.expected(1, AS065_SENSITIVITY))


def test_registry_opens_mtx1054(scope):
    src = open_source("mtx1054", resource=scope.resource, frames=1, **FAST)
    try:
        assert isinstance(src, MTX1054Source) and src.idn == scope.idn
        assert len(list(src)) == 1
    finally:
        src.close()


# -- text dialogue with pyvisa-sim ---------------------------------------------------------

SIM_OPTIONS = dict(backend=SIM, sensitivity=0.01, input_range=40.0, fs=10_000.0,
                   record_length=10_000, timeout=0.5)


@pytest.mark.parametrize("resource", ["TCPIP0::127.0.0.1::5025::SOCKET", "ASRL1::INSTR"])
def test_sim_identify_and_configure(resource):
    with MTX1054Source(resource, **SIM_OPTIONS) as src:
        assert src.idn == "METRIX,MTX1054,000123,V1.00"


def test_sim_instrument_error_names_command():
    resource = "TCPIP0::127.0.0.1::5026::SOCKET"
    with pytest.raises(InstrumentError) as err:
        MTX1054Source(resource, **SIM_OPTIONS).open()
    assert str(err.value) == (f"{resource}: instrument reported -113 'Undefined header' "
                              f"after 'ACQ:POIN 10000'")


def test_sim_other_instrument_is_refused():
    with pytest.raises(SourceConfigError, match=r"'\*IDN\?' answered 'KEITHLEY.*not a Metrix"):
        MTX1054Source("TCPIP0::127.0.0.1::5027::SOCKET", **SIM_OPTIONS).open()


# -- faults -------------------------------------------------------------------------------

def test_instrument_error_after_configuration(scope):
    scope.reject = {"timebase"}
    with pytest.raises(InstrumentError) as err:
        MTX1054Source(scope.resource, **FAST).open()
    assert str(err.value) == (f"{scope.resource}: instrument reported -222 'Data out of range' "
                              f"after 'DISP:TRAC:X:PDIV 0.005'")


def test_timeout_mid_frame(scope):
    src = MTX1054Source(scope.resource, frames=1, retries=0, **{**FAST, "timeout": 0.2})
    with src:
        scope.stall_after = 300  # the DIF header and part of the block, then silence
        with pytest.raises(SourceConnectionError) as err:
            list(src)
    assert str(err.value) == (f"{scope.resource}: no reply to 'TRAC? INT1' within 0.2 s "
                              f"(gave up after 0 reconnect attempts)")


def test_reconnect_after_lost_connection(scope):
    with MTX1054Source(scope.resource, frames=2, retries=2, **FAST) as src:
        scope.drop_fetches = 1
        blocks = list(src)
    assert scope.connections == 2
    assert [b.seq for b in blocks] == [0, 1]
    for b in blocks:
        assert np.array_equal(b.samples, scope.expected(1, AS065_SENSITIVITY))


def test_gives_up_after_bounded_retries(scope):
    with MTX1054Source(scope.resource, frames=1, retries=2, **FAST) as src:
        scope.drop_fetches = 10
        with pytest.raises(SourceConnectionError) as err:
            list(src)
    assert scope.connections == 3
    assert str(err.value) == (f"{scope.resource}: connection closed by the instrument during "
                              f"'TRAC? INT1' (gave up after 2 reconnect attempts)")


def test_close_from_another_thread_ends_a_stalled_frame(scope):
    src = MTX1054Source(scope.resource, retries=5, **{**FAST, "timeout": 2.0}).open()
    scope.stall_after = 300
    result = []
    reader = threading.Thread(target=lambda: result.append(list(src)))
    reader.start()
    for _ in range(200):  # until the reader waits on the stalled fetch
        if "TRAC? INT1" in scope.log:
            break
        time.sleep(0.01)
    src.close()
    reader.join(timeout=2.0)
    assert not reader.is_alive() and result == [[]]
    assert scope.connections == 1  # no reconnect after close


def test_reply_that_is_no_waveform_reports_error_queue(scope):
    with MTX1054Source(scope.resource, frames=1, **FAST) as src:
        scope.fetch_reply = b'(DIF (VERsion 1999.1) DATA(CURVe (#10)))\n'
        scope.errors.append('-230,"Data corrupt or stale"')
        with pytest.raises(SourceFormatError) as err:
            list(src)
    text = str(err.value)
    assert text.startswith(f"{scope.resource}: reply to 'TRAC? INT1' is not a waveform")
    assert "lacks sample_interval" in text
    assert text.endswith("instrument error queue: -230 'Data corrupt or stale'")


@pytest.mark.parametrize("edit, words", [
    (lambda r: r.replace(b"#41000", b"#9999999999", 1), "announces a block of 999999999 bytes"),
    (lambda r: r.replace(b"(DIMension=Y (SCALe ", b"(DIMension=Y (SCALe 1e400 X", 1),
     "volts per count inf"),
    (lambda r: r.replace(b"OFFSet 0", b"OFFSet 1e300", 1), r"DIF offset 1e\+300 counts"),
])
def test_a_reply_with_absurd_sizes_or_scales_is_refused(scope, edit, words):
    with MTX1054Source(scope.resource, frames=1, **FAST) as src:
        scope.fetch_reply = edit(scope.waveform_reply(1))
        with pytest.raises(SourceFormatError, match=words) as err:
            list(src)
    assert str(err.value).startswith(scope.resource)


def test_sampling_rate_the_instrument_did_not_take(scope, tmp_path):
    # Without a record-length command the instrument keeps its 1000 points: a 2000-sample
    # timebase then samples at 5 kHz, which must not pass for 10 kHz.
    path = _table(tmp_path, 'record_length = "ACQ:POIN {points}"', 'record_length = ""')
    with ScopeServer(commands=path) as other:
        src = MTX1054Source(other.resource, commands=path, frames=1,
                            **{**FAST, "record_length": 2000})
        with src, pytest.raises(SourceConfigError, match=r"samples at 5000 Hz, not the "
                                                           r"configured fs=10000 Hz"):
            list(src)
        assert not any(c.startswith("ACQ:POIN") for c in other.log)


@pytest.mark.parametrize("options, message", [
    (dict(fs=-1.0), r"option fs: expected a number in \(0, 1e\+09\)"),
    (dict(fs=float("inf")), r"option fs: expected a finite number"),
    (dict(commands="gone.toml"), r"option commands: gone.toml: file not found"),
    (dict(channels={"vs": 5}), r"'vs' -> 5; expected a name and an input 1..4"),
    (dict(channels={"a": 1, "b": 1}), r"an input is used twice"),
    (dict(channels={"vs": 1}, sensitivity={"other": 0.01}), r"one value for each of \['vs'\]"),
    (dict(sensitivity=0.0), r"expected V per m/s² > 0"),
    (dict(transport="usb"), r"option transport: expected one of"),
])
def test_bad_options(options, message):
    with pytest.raises(SourceConfigError, match=message):
        MTX1054Source("tcp://127.0.0.1:1", **options)


def test_default_sensitivity_is_as065():
    assert AS065_SENSITIVITY == pytest.approx(0.1 / G)
    assert MTX1054Source("tcp://127.0.0.1:1").channels[0].sensitivity == AS065_SENSITIVITY


def test_a_tachometer_input_comes_in_volts(scope):
    src = MTX1054Source(scope.resource, channels={"vs": 1}, tacho={"tacho": 4},
                        tacho_range=10.0, pulses_per_rev=2, frames=1, **FAST)
    with src:
        blocks = {b.channel: b for b in src}
    vs, tacho = src.channels
    assert (tacho.name, tacho.kind, tacho.units, tacho.pulses_per_rev) == ("tacho", "tacho",
                                                                           "V", 2)
    assert tacho.sensitivity is None and tacho.input_range == 10.0 and vs.kind == "vs"
    assert np.array_equal(blocks["tacho"].samples, scope.expected(4, 1.0))  # volts as they are
    assert "DISP:TRAC:Y:PDIV4 2.5" in scope.log  # ±10 V over 8 divisions
    with pytest.raises(SourceConfigError, match="option tacho"):
        MTX1054Source(scope.resource, channels={"vs": 1}, tacho={"tacho": 1})
