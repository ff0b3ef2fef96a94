"""The TSA indicators handed out as a channel's features."""

from __future__ import annotations

import numpy as np
from gearsignal import GearboxParams, ToothFault, generate

from monitor.dsp.indicators import MAX_SMEAR, OrderFeatures
from monitor.dsp.order import GearTrain, OrderTracker

TRAIN = GearTrain(((30, 47),))


def test_each_tsa_is_a_row_whose_indicators_stand_in_the_bands_place():
    p = GearboxParams()
    sig = generate(p, 6.0, seed=1)
    features = OrderFeatures(p.fs, TRAIN, 0, p.nominal_rpm, average=10, revolutions=5)
    # the tracker's rows, NaN where the angle's wander smeared a TSA
    reference = OrderTracker(p.fs, TRAIN, 0, p.nominal_rpm, average=10, revolutions=5,
                             max_smear=MAX_SMEAR)
    batches = [features.push(sig.vs[i:i + 1000], i / p.fs) for i in range(0, sig.vs.size, 1000)]
    batches.append(features.flush())
    rows = reference.push(sig.vs, 0.0)
    rows = np.concatenate([rows.values, reference.flush().values])
    peak = np.concatenate([b.peak for b in batches])
    np.testing.assert_allclose(peak, rows, rtol=1e-9)  # NaN where NaN
    assert [b.name for b in batches[0].bands] == list(reference.names)
    assert [str(b) for b in batches[0].bands[:2]] == ["fm0", "fm4"]
    # one number per TSA: no peak-to-peak or RMS of it is measured
    assert all(np.isnan(b.p2p).all() and np.isnan(b.rms).all() for b in batches)


def test_a_row_covers_average_revolutions_and_comes_every_revolutions_turns():
    features = OrderFeatures(10_000.0, TRAIN, 0, 1500.0, average=20, revolutions=10)
    assert features.window == 20 / 25.0 and features.hop == 10 / 25.0
    assert features.trailing.shape == (len(features.bands),) * 2 and not features.trailing.any()


def test_a_baseline_s_variances_normalise_na4_from_then_on():
    p = GearboxParams()
    sig = generate(p, 8.0, faults=[ToothFault(0.0, 1.0)], seed=2)
    plain = OrderFeatures(p.fs, TRAIN, 0, p.nominal_rpm)
    normed = OrderFeatures(p.fs, TRAIN, 0, p.nominal_rpm)
    normed.set_baseline(1e-3, 1e-3)
    a, b = plain.push(sig.vs, 0.0), normed.push(sig.vs, 0.0)
    na4 = [bb.name for bb in a.bands].index("na4")
    # a residual variance far below this one's makes NA4* far above its run-normalised NA4
    assert (b.peak[:, na4] > 10 * a.peak[:, na4]).all()


def test_each_indicator_follows_a_louder_mesh_as_its_load_power_says():
    """The whole signal ×1.2, as a load that scales the mesh and what it excites: each
    indicator moves by 1.2 ** its power (NA4* and NB4* over the baseline's fixed variances)."""
    p = GearboxParams()
    sig = generate(p, 6.0, faults=[ToothFault(0.0, 1.0)], seed=3)
    rows = []
    for a in (1.0, 1.2):
        features = OrderFeatures(p.fs, TRAIN, 0, p.nominal_rpm)
        features.set_baseline(1e-3, 1e-3)
        rows.append(np.concatenate([features.push(a * sig.vs, 0.0).peak,
                                    features.flush().peak]))
    expected = np.broadcast_to(1.2 ** features.load_powers, rows[0].shape)
    np.testing.assert_allclose(rows[1] / rows[0], expected, rtol=1e-6)
