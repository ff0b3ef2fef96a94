"""The window kernels: the spread a feature shows now."""

import warnings

import numpy as np

from monitor.detection.window_tests import RECENT, _spread


def test_the_spread_a_feature_shows_now_is_numpys_nanstd_to_the_bit():
    rng = np.random.default_rng(7)
    history = rng.normal(0.0, 0.3, (RECENT, 10, 3))
    history[rng.random(history.shape) < 0.3] = np.nan
    history[:, 0, 0] = np.nan  # a feature with no value yet
    out = np.empty((10, 3))
    _spread(history, out)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        assert np.array_equal(out, np.nan_to_num(np.nanstd(history, axis=0)))
    assert out[0, 0] == 0.0
