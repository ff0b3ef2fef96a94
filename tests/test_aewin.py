"""The AEwin DTA parser against a real recording and its reference decode."""

from __future__ import annotations

import random
import struct

import MistrasDTA
import numpy as np
import pytest

from drivers.base import SourceFormatError
from drivers.formats.aewin import (
    Control,
    DTAParser,
    DTAReader,
    Hit,
    Setup,
    TimeDriven,
    Waveform,
)

#: reference field -> (our feature, factor from the reference's unit to SI)
REF_FIELDS = {
    "RISE": ("rise_time", 1e-6),
    "COUN": ("counts", 1.0),
    "ENER": ("energy", 1.0),
    "DURATION": ("duration", 1e-6),
    "AMP": ("amplitude", 1.0),
    "ABS-ENERGY": ("abs_energy", 1e-18),
    "FRQ-C": ("frequency_centroid", 1e3),
    "P-FRQ": ("peak_frequency", 1e3),
}


@pytest.fixture(scope="module")
def records(dta):
    parser = DTAParser(str(dta))
    out = parser.feed(dta.read_bytes())
    parser.close()
    return out


def message(mid: int, body: bytes) -> bytes:
    """One DTA message: length of id + body, the id, the body."""
    return struct.pack("<H", len(body) + 1) + bytes([mid]) + body


def tot(seconds: float) -> bytes:
    return round(seconds / 0.25e-6).to_bytes(6, "little")


def header(dta) -> bytes:
    """The real file up to its start-of-test message: product, date, hardware setup."""
    data = dta.read_bytes()
    return data[:82504]


def test_every_hit_equals_the_reference(records, reference):
    rec, _ = reference
    hits = [r for r in records if isinstance(r, Hit)]
    assert len(hits) == len(rec) == 8
    for hit, ref in zip(hits, rec, strict=True):
        assert hit.t == ref["SSSSSSSS.mmmuuun"]
        assert hit.channel == ref["CH"]
        for field, (name, factor) in REF_FIELDS.items():
            assert hit.features[name] == pytest.approx(ref[field] * factor, rel=1e-12), field


def test_every_waveform_equals_the_reference(records, reference):
    _, wfm = reference
    waves = [r for r in records if isinstance(r, Waveform)]
    assert len(waves) == len(wfm) == 8
    for wave, ref in zip(waves, wfm, strict=True):
        assert wave.t == ref["SSSSSSSS.mmmuuun"]
        assert wave.channel == ref["CH"]
        assert wave.fs == ref["SRATE"] == 10e6
        assert wave.t0 == wave.t + ref["TDLY"] / ref["SRATE"]
        assert wave.samples.dtype == np.float64 and wave.samples.size == 3072
        np.testing.assert_array_equal(wave.samples, np.frombuffer(ref["WAVEFORM"]))


def test_agrees_with_mistrasdta_read_bin(dta, records):
    rec, wfm = MistrasDTA.read_bin(str(dta))
    hits = [r for r in records if isinstance(r, Hit)]
    assert [h.channel for h in hits] == list(rec["CH"])
    assert [h.features["counts"] for h in hits] == list(rec["COUN"])
    waves = [r for r in records if isinstance(r, Waveform)]
    assert [w.t for w in waves] == list(wfm["SSSSSSSS.mmmuuun"])


def test_setup_start_time_and_test_control(records):
    setup = next(r for r in records if isinstance(r, Setup))
    assert sorted(setup.waveforms) == list(range(1, 16))
    w = setup.waveforms[7]
    assert (w.fs, w.delay, w.length, w.max_input) == (10e6, -1280, 3072, 10.0)
    assert setup.gains[7] == 0.0
    controls = [(c.action, c.t) for c in records if isinstance(c, Control)]
    assert [a for a, _ in controls] == ["resume", "pause", "stop"]
    assert controls[-1][1] == pytest.approx(26724.768951)
    timed = [r for r in records if isinstance(r, TimeDriven)]
    assert len(timed) == 26721 and sorted(timed[0].channels) == list(range(1, 16))


def test_start_time_is_parsed(dta):
    parser = DTAParser(str(dta))
    parser.feed(dta.read_bytes()[:200])
    assert parser.start_time.time.isoformat() == "2021-05-27T10:53:54"


def test_random_pieces_give_the_same_records(dta, records):
    data = dta.read_bytes()
    rng = random.Random(4)
    parser, out, i = DTAParser(str(dta)), [], 0
    while i < len(data):
        n = rng.randint(1, 9000)
        out += parser.feed(data[i:i + n])
        i += n
    parser.close()
    assert len(out) == len(records)
    for a, b in zip(out, records, strict=True):
        assert type(a) is type(b) and a.offset == b.offset
        if isinstance(a, Waveform):
            np.testing.assert_array_equal(a.samples, b.samples)
        elif isinstance(a, Hit):
            assert a == b


def test_half_written_message_waits_for_the_rest(dta):
    data = header(dta)
    parser = DTAParser(str(dta))
    parser.feed(data[:-5])  # the last message, the start of test, is cut
    assert parser.pending == 4 and parser.offset == len(data) - 9
    assert parser.feed(data[-5:]) == [Control(len(data) - 9, 0.0, "resume")]
    assert parser.pending == 0 and parser.offset == len(data)


def test_reader_gives_each_waveform_as_a_new_segment(dta, reference):
    hits = []
    with DTAReader(dta, on_record=lambda r: isinstance(r, Hit) and hits.append(r)) as reader:
        assert [c.name for c in reader.columns] == [f"ae{n}" for n in range(1, 16)]
        chunks = list(reader.chunks())
    _, wfm = reference
    assert len(chunks) == 8 and len(hits) == 8
    assert all(c.new_segment for c in chunks)
    assert [reader.columns[c.column].name for c in chunks] == [f"ae{n}" for n in wfm["CH"]]


def test_contiguous_streaming_waveforms_join(dta, tmp_path):
    fs, n = 10e6, 2560  # 256 µs: a whole number of 0.25 µs ticks
    samples = np.arange(n, dtype="<i2").tobytes()
    delay = -1280 / fs  # the setup's pre-trigger
    body = b"".join(message(173, b"\x01" + tot(t0 - delay) + bytes([3, 0]) + samples)
                    for t0 in [1.0, 1.0 + n / fs, 1.0 + 2 * n / fs, 2.0])
    path = tmp_path / "stream.DTA"
    path.write_bytes(header(dta) + body)
    with DTAReader(path) as reader:
        chunks = list(reader.chunks())
    assert [c.new_segment for c in chunks] == [True, False, False, True]
    assert chunks[1].t0 == pytest.approx(1.0 + n / fs, abs=1e-9)
    np.testing.assert_allclose(chunks[0].values[:3], np.arange(3) * 10 / 32768)


def test_truncated_file_names_file_and_offset(dta):
    data = dta.read_bytes()
    parser = DTAParser(str(dta))
    parser.feed(data[:90076 + 10])  # ends inside the first hit message
    with pytest.raises(SourceFormatError) as err:
        parser.close()
    assert err.value.offset == 90076
    assert str(dta) in str(err.value) and "at byte 90076" in str(err.value)
    assert "truncated" in str(err.value)


@pytest.mark.parametrize("bad, what", [
    (message(1, tot(1.0) + b"\x07" + b"\x00" * 4), "impossible length"),  # hit too short
    (message(173, b"\x01" + tot(1.0) + b"\x07\x00" + b"\x00" * 3), "impossible length"),
    (b"\x00\x00", "impossible message length 0"),
    (message(0, b"abc"), "illegal message id 0"),
    (message(42, b"\x00\x67\x00" + struct.pack("<H", 50) + b"\x05\x00"), "sub-message"),
    (message(42, b"\x00\x67\x00" + struct.pack("<H", 3) + b"\x05\x01\x63"),
     "unknown hit feature id 99"),
])
def test_corrupt_messages_name_the_byte_offset(dta, bad, what):
    head = header(dta)
    parser = DTAParser("bad.DTA")
    with pytest.raises(SourceFormatError, match=what) as err:
        parser.feed(head + bad)
    assert err.value.offset == len(head) and err.value.where == "bad.DTA"


def test_hit_before_the_setup_is_an_error():
    parser = DTAParser("nosetup.DTA")
    with pytest.raises(SourceFormatError, match="before the hardware setup"):
        parser.feed(message(1, tot(1.0) + b"\x01" + b"\x00" * 19))


def test_file_without_setup_is_an_error(tmp_path):
    path = tmp_path / "empty.DTA"
    path.write_bytes(message(7, b"label\x00"))
    with pytest.raises(SourceFormatError, match="no hardware setup"):
        DTAReader(path)


def test_gain_change_during_the_test_rescales_later_waveforms(dta):
    wave = message(173, b"\x01" + tot(5.0) + bytes([3, 0]) + struct.pack("<h", 16384))
    parser = DTAParser(str(dta))
    records = parser.feed(header(dta) + wave + message(23, bytes([3, 20, 0x14])) + wave)
    first, setup, second = records[-3:]
    assert setup.gains[3] == 20.0 and parser.setup is setup
    assert first.samples[0] == pytest.approx(5.0)  # half of the 10 V full scale at 0 dB
    assert second.samples[0] == pytest.approx(0.5)  # the same counts at 20 dB gain


@pytest.mark.parametrize("sid, need", [(5, 1), (6, 1), (23, 2), (173, 1)])
def test_a_hardware_sub_message_too_short_for_its_id_is_an_error(sid, need):
    # id 42, second id byte 0, 2-byte version, then one sub-message of its id alone
    msg = struct.pack("<HBBHHB", 7, 42, 0, 0x0401, 1, sid)
    parser = DTAParser("short.DTA")
    with pytest.raises(SourceFormatError, match=f"short.DTA at byte 0: hardware sub-message "
                                                f"{sid} of 0 body bytes at byte 6, expected "
                                                f"at least {need}"):
        parser.feed(msg)
