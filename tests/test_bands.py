import pytest

from monitor.dsp.bands import band_names, band_table


def test_vs_bands_follow_the_paper():
    bands = {b.name: (b.f_lo, b.f_hi) for b in band_table(10_000, 6)}
    assert bands["d1"] == (2500, 5000)
    assert bands["d2"] == (1250, 2500)
    assert bands["d6"] == pytest.approx((78.125, 156.25))
    assert bands["a6"] == pytest.approx((0, 78.125))


def test_ae_bands_follow_the_paper():
    bands = {b.name: (b.f_lo, b.f_hi) for b in band_table(100_000, 9)}
    assert bands["d1"] == (25_000, 50_000)
    assert bands["d4"] == (3125, 6250)
    assert bands["d6"] == pytest.approx((781.25, 1562.5))


def test_order_and_names():
    assert [b.name for b in band_table(1000, 3)] == list(band_names(3)) == ["d1", "d2", "d3", "a3"]


@pytest.mark.parametrize("fs, levels", [(0, 3), (-1, 3), (1000, 0), (1000, 2.5)])
def test_bad_arguments(fs, levels):
    with pytest.raises(ValueError):
        band_table(fs, levels)
