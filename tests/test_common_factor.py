"""The factor common to a window's features, and what it allows each feature."""

import math

import numpy as np
import pytest

from monitor.detection.common_factor import LoadResponse, allowed, common_factor

REFERENCE = np.array([[1.0, 2.0], [4.0, 8.0], [0.5, 0.25]])


def test_the_common_factor_is_the_median_log_ratio_of_the_measured_features():
    v = REFERENCE * np.array([[1.1, 1.1], [1.2, 1.0], [np.nan, 1.1]])
    assert math.isclose(common_factor(v, REFERENCE), math.log(1.1))
    assert common_factor(np.full_like(REFERENCE, np.nan), REFERENCE) == 0.0


def test_a_band_is_allowed_from_nothing_to_twice_the_common_factor():
    c = math.log(1.1)
    # a band that did not follow the load, one that followed it twice: both at the reference
    v = REFERENCE * np.array([[1.0, 1.21], [1.1, 1.1], [1.1, 1.1]])
    np.testing.assert_allclose(allowed(v, REFERENCE, c), REFERENCE)
    # beyond that, what is left of the ratio is judged
    lifted = REFERENCE * np.array([[1.1 * 1.1 * 1.5, 1.1], [1.1, 1.1], [1.1, 1.1]])
    assert math.isclose(allowed(lifted, REFERENCE, c)[0, 0] / REFERENCE[0, 0], 1.5)
    # at a steady load nothing is allowed, and what is not measured stays as it is
    v = np.array([[1.3, np.nan], [0.0, 8.0], [0.5, 0.25]])
    out = allowed(v, REFERENCE, 0.0)
    np.testing.assert_allclose(out[[0, 1, 2], [0, 1, 0]], [1.3, 8.0, 0.5])
    assert np.isnan(out[0, 1]) and out[1, 0] == 0.0


def test_an_order_channel_s_indicators_follow_the_load_as_their_powers_say():
    """A load that scales the mesh by 1.1 moves a variance by 1.21 and NA4* by 1.1⁴; the
    common factor is read off the mesh harmonics (the carriers) alone, and each indicator is
    allowed what its power of it explains."""
    names = ("fm0", "na4", "mesh30_1x", "mesh30_2x", "residual_var")
    response = LoadResponse(np.array([0.0, 4.0, 1.0, 1.0, 2.0]),
                            np.array([False, False, True, True, False]))
    reference = np.array([[5.0], [3.0], [1.0], [0.4], [0.02]])
    a = 1.1
    loaded = reference * np.array([[1.0], [a ** 4], [a], [a], [a ** 2]])
    c = common_factor(loaded, reference, response)
    assert math.isclose(c, math.log(a))
    np.testing.assert_allclose(allowed(loaded, reference, c, response), reference)
    # a defect lifts NA4* far beyond what 1.1 of the mesh explains (from nothing to 1.1⁸):
    # the rest is judged
    defect = loaded.copy()
    defect[names.index("na4")] *= 10.0
    assert common_factor(defect, reference, response) == c  # not read off NA4*
    assert allowed(defect, reference, c, response)[1, 0] / reference[1, 0] == pytest.approx(
        10 / a ** 4)
    # FM0, a ratio, is allowed ±c either way; beyond it, it is judged
    ratio = reference * np.array([[a ** 2], [1.0], [a], [a], [1.0]])
    assert allowed(ratio, reference, c, response)[0, 0] / reference[0, 0] == pytest.approx(a)


def test_a_load_on_the_move_is_allowed_every_factor_to_as_far_again():
    c, on = math.log(0.95), math.log(0.9 / 0.95)  # at ×0.95 and moving on to ×0.9
    v = REFERENCE * np.array([[0.81, 1.0], [0.9, 0.95], [0.85, 0.82]])
    np.testing.assert_allclose(allowed(v, REFERENCE, c, moving=on), REFERENCE)
    assert allowed(v, REFERENCE, c)[0, 0] / REFERENCE[0, 0] == pytest.approx(0.81 / 0.95 ** 2)
    # beyond twice the furthest factor, what is left is judged; a rise is allowed nothing
    v = REFERENCE * np.array([[0.81 * 0.9, 1.1], [1.0, 1.0], [1.0, 1.0]])
    out = allowed(v, REFERENCE, c, moving=on) / REFERENCE
    assert out[0, 0] == pytest.approx(0.9) and out[0, 1] == pytest.approx(1.1)
