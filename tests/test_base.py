"""ChannelSpec: what a channel measures, checked when it is made."""

from __future__ import annotations

import pytest

from drivers.base import CHANNEL_KINDS, ChannelSpec, SourceConfigError


def test_every_kind_of_channel_is_accepted():
    assert CHANNEL_KINDS == ("vs", "ae", "tacho", "load")
    tacho = ChannelSpec("tacho", "tacho", 10_000.0, "V", pulses_per_rev=60)
    torque = ChannelSpec("torque", "load", 10_000.0, "N.m")
    assert (tacho.pulses_per_rev, torque.pulses_per_rev) == (60, None)
    assert ChannelSpec("t", "tacho", 10_000.0, "V").pulses_per_rev is None  # not known


@pytest.mark.parametrize("kwargs, message", [
    (dict(kind="temperature"), r"kind must be one of 'vs', 'ae', 'tacho', 'load'"),
    (dict(kind="vs", pulses_per_rev=1), r"pulses_per_rev belongs to a tacho channel"),
    (dict(kind="tacho", pulses_per_rev=0), r"pulses_per_rev must be a whole number >= 1"),
    (dict(kind="tacho", pulses_per_rev=1.5), r"pulses_per_rev must be a whole number >= 1"),
])
def test_a_wrong_channel_is_refused_naming_it(kwargs, message):
    with pytest.raises(SourceConfigError, match=message) as err:
        ChannelSpec("ch", fs=1000.0, units="V", **kwargs)
    assert str(err.value).startswith("channel 'ch': ")
