"""The roofline's arithmetic: what a DWT needs per sample, and the FMA kernel's own result."""

import numpy as np
import pytest

from monitor.bench import roofline
from monitor.dsp import lifting


def test_db5_needs_twelve_multiply_adds_per_pair_and_level():
    # six lifting steps of 10 taps in all, then one scaling per output
    db5 = lifting.program("db5")
    assert roofline.dwt_fmas_per_sample(db5, 1) == pytest.approx(12 / 2)
    assert roofline.dwt_fmas_per_sample(db5, 9) == pytest.approx(12 * (1 - 2**-9))


def test_the_filter_bank_fallback_counts_its_own_taps():
    sym4 = lifting.program("sym4")  # four 4-tap polyphase filters
    assert sym4.kind == "filterbank"
    assert roofline.dwt_fmas_per_sample(sym4, 1) == pytest.approx((16 + 2) / 2)


def test_the_chains_compute_four_dot_products():
    x = np.random.default_rng(2).standard_normal(100)
    c = np.array([0.5, -1.0, 2.0, 0.25])
    assert roofline._chains(x, 3, c) == pytest.approx(3 * x.sum() * c.sum(), rel=1e-12)
    assert roofline.fma_rate(quick=True) > 1e6
