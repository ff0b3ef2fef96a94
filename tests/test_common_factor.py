"""The factor common to a window's band features, and what it allows each band."""

import math

import numpy as np

from monitor.detection.common_factor import allowed, common_factor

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
