"""The order domain: shaft angle, angular resampling, the TSA and the gear indicators on it."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.io import wavfile

from monitor.dsp.order import (
    SMEAR_SPAN,
    GearTrain,
    MeshPhase,
    OrderTracker,
    difference_signal,
    energy_ratio,
    fm0,
    fm4,
    interpolate,
    mesh_amplitudes,
    mesh_angle,
    mesh_envelope,
    na4,
    nb4,
    order_amplitudes,
    regular_signal,
    resample,
    residual_signal,
    revolution_samples,
    sideband_energy,
    tacho_angle,
    tsa,
)

N = 512  # samples per revolution of the synthetic TSAs
THETA = 2 * np.pi * np.arange(N) / N
ONE_STAGE = GearTrain(((30, 30),))
SIZES = [7, 333, 1000, 61, 4096]


def sinusoids(orders_amplitudes, phase_seed=0):
    """One revolution holding the given {order: amplitude}, at random phases."""
    rng = np.random.default_rng(phase_seed)
    return sum(a * np.cos(o * THETA + rng.uniform(0, 2 * np.pi))
               for o, a in orders_amplitudes.items())


def without_orders(x, orders):
    """``x`` minus its least-squares fit on cos/sin of ``orders`` (and the mean): a plain
    projection, computed apart from the module's order-spectrum masks."""
    cols = [np.ones(N)] + [f(o * THETA) for o in orders for f in (np.cos, np.sin)]
    a = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(a, x, rcond=None)
    return x - a @ coef


def gear_signal(fs, shaft_hz, seconds, teeth=30, fault=0.0, noise=0.05, seed=0, swell=0.0):
    """Vibration of a mesh (three harmonics, a little 1× modulation) whose shaft speed
    follows ``shaft_hz`` (one value or a function of time), with optional faults once per
    revolution: an impact of amplitude ``fault`` (a ringing burst where one tooth meets) and
    a mesh that swells by ``swell`` over that tooth (a cracked tooth's softer mesh). Also a
    tachometer (a steep pulse a turn, rising at whole turns) and the true angle, revs."""
    t = np.arange(int(seconds * fs)) / fs
    f = shaft_hz(t) if callable(shaft_hz) else np.full(t.size, float(shaft_hz))
    angle = np.concatenate([[0.0], np.cumsum(f[:-1]) / fs])
    phi = 2 * np.pi * angle
    where = (angle - 0.3) % 1.0  # from the faulty tooth on, revs
    tooth = np.exp(-0.5 * ((where + 0.5) % 1.0 - 0.5) ** 2 / (0.5 / teeth) ** 2)
    x = (1 + 0.1 * np.cos(phi) + swell * tooth) * (
        np.sin(teeth * phi) + 0.4 * np.sin(2 * teeth * phi + 1)
        + 0.2 * np.sin(3 * teeth * phi + 2))
    x += fault * np.exp(-where / 0.01) * np.sin(2 * np.pi * 3.3 * teeth * angle)
    x += noise * np.random.default_rng(seed).standard_normal(t.size)
    tacho = 2.5 * (1 + np.tanh(100 * np.sin(phi)))
    return x, tacho, angle


def push_in_blocks(tracker, x, fs, tacho=None, sizes=SIZES):
    t, rows, start, k = [], [], 0, 0
    while start < x.size:
        n = sizes[k % len(sizes)]
        out = tracker.push(x[start:start + n], start / fs,
                           tacho=None if tacho is None else tacho[start:start + n])
        t.append(out.t)
        rows.append(out.values)
        start, k = start + n, k + 1
    last = tracker.flush()  # the end of the stream: what short blocks left queued
    return np.concatenate(t + [last.t]), np.concatenate(rows + [last.values])


# -- gear train ---------------------------------------------------------------------------

def test_a_gear_train_knows_its_shafts_speeds_and_meshes():
    train = GearTrain.from_table([[32, 80], {"driving": 48, "driven": 64}])
    assert train.stages == ((32, 80), (48, 64))
    assert train.shafts == 3
    assert [train.ratio(s) for s in range(3)] == pytest.approx([1.0, 0.4, 0.3])
    assert train.gears_on(0) == (32,) and train.gears_on(1) == (80, 48)
    assert train.gears_on(2) == (64,)
    assert train.mesh_order(0, 0) == 32 and train.mesh_order(0, 1) == 80
    assert train.mesh_order(1, 0) == pytest.approx(19.2)  # the SpectraQuest 2nd stage line


@pytest.mark.parametrize("stages, message", [
    ([], r"rig\.stages: expected a non-empty list"),
    ([[32, 0]], r"rig\.stages\[0\]\.driven: teeth must be a whole number >= 1, got 0"),
    ([[32, 80], [48.5, 64]], r"rig\.stages\[1\]\.driving: teeth must be a whole number"),
    ([[True, 80]], r"rig\.stages\[0\]\.driving"),
    ([[32, 80, 7]], r"rig\.stages\[0\]: a stage is \[driving, driven\]"),
    ([{"driving": 32, "driven": 80, "teeth": 3}], r"rig\.stages\[0\]: unknown key 'teeth'"),
    ([{"driving": 32}], r"rig\.stages\[0\]: missing 'driven'"),
    ("32/80", r"rig\.stages: expected a non-empty list"),
])
def test_a_bad_gear_table_is_refused_naming_the_entry(stages, message):
    with pytest.raises(ValueError, match=message):
        GearTrain.from_table(stages, "rig.stages")


def test_shafts_and_stages_out_of_the_train_are_refused():
    train = GearTrain(((32, 80),))
    with pytest.raises(ValueError, match="shaft must be a whole number from 0 .* to 1"):
        train.ratio(2)
    with pytest.raises(ValueError, match="stage must be a whole number from 0 to 0"):
        train.mesh_order(1, 0)
    with pytest.raises(ValueError, match=r"stages\[0\]\.driven"):
        GearTrain(((32, -1),))


# -- order spectrum and the signals of a TSA ----------------------------------------------

def test_mesh_harmonic_amplitudes_are_those_of_the_sinusoids():
    x = sinusoids({30: 1.5, 60: 0.7, 90: 0.25, 5: 0.3}) + 0.2
    assert mesh_amplitudes(x, [30]).tolist() == [pytest.approx([1.5, 0.7, 0.25])]
    amp = order_amplitudes(x)
    assert amp[0] == pytest.approx(0.2) and amp[5] == pytest.approx(0.3)
    assert amp[[1, 29, 31, 100]] == pytest.approx(np.zeros(4), abs=1e-12)


def test_sideband_energy_of_an_amplitude_modulated_mesh_is_m_squared_over_four():
    for depth in (0.1, 0.35):
        x = 2.0 * (1 + depth * np.cos(THETA)) * np.cos(30 * THETA)
        side = sideband_energy(x, [30], harmonics=1, sidebands=3)
        # two sidebands of amplitude 2·m/2, each contributing A²/2
        assert side[0, 0] == pytest.approx(2 * (2.0 * depth / 2) ** 2 / 2)
        assert mesh_amplitudes(x, [30], harmonics=1)[0, 0] == pytest.approx(2.0)


def test_regular_residual_and_difference_signals_split_the_tsa_as_defined():
    rng = np.random.default_rng(1)
    shaft = {1: 0.8, 2: 0.3, 3: 0.1}
    mesh = {30: 1.0, 60: 0.5, 90: 0.2}
    first_sidebands = {29: 0.2, 31: 0.15, 59: 0.1, 61: 0.05, 89: 0.03, 91: 0.02}
    x = (sinusoids(shaft, 2) + sinusoids(mesh, 3) + sinusoids(first_sidebands, 4)
         + 0.3 * rng.standard_normal(N) + 1.0)
    removed_res = list(shaft) + list(mesh)
    removed_diff = removed_res + list(first_sidebands)
    residual = residual_signal(x, [30])
    difference = difference_signal(x, [30])
    assert residual == pytest.approx(without_orders(x, removed_res), abs=1e-9)
    assert difference == pytest.approx(without_orders(x, removed_diff), abs=1e-9)
    regular = regular_signal(x, [30])
    assert regular + difference == pytest.approx(x - x.mean(), abs=1e-9)


def test_fm4_na4_and_nb4_are_the_normalised_fourth_moments():
    x = sinusoids({30: 1.0, 60: 0.4, 1: 0.2})
    x[100:104] += [0.5, 1.5, -1.2, 0.4]  # one impulsive tooth
    d = difference_signal(x, [30])
    r = residual_signal(x, [30])
    assert fm4(d) == pytest.approx(stats.kurtosis(d, fisher=False))
    assert na4(r) == pytest.approx(stats.kurtosis(r, fisher=False))
    assert na4(r, mean_variance=0.02) == pytest.approx(stats.moment(r, 4) / 0.02 ** 2)
    env = mesh_envelope(x, 30, 15)
    assert nb4(env, 0.5) == pytest.approx(stats.moment(env, 4) / 0.25)
    assert fm4(d) > 20  # the tooth stands out of the difference signal


def test_the_envelope_of_a_modulated_mesh_is_its_modulation():
    x = 1.5 * (1 + 0.4 * np.cos(2 * THETA + 0.3)) * np.cos(30 * THETA + 1.0)
    assert mesh_envelope(x, 30, 3) == pytest.approx(1.5 * (1 + 0.4 * np.cos(2 * THETA + 0.3)))


def test_fm0_and_energy_ratio_of_known_components():
    mesh = sinusoids({30: 1.0, 60: 0.5, 90: 0.25}, 5)
    rest = sinusoids({7: 0.3, 45: 0.2, 120: 0.1}, 6)
    x = mesh + rest
    assert fm0(x, [30]) == pytest.approx((x.max() - x.min()) / 1.75)
    rms = np.sqrt(np.mean(rest ** 2)) / np.sqrt(np.mean(mesh ** 2))
    assert energy_ratio(difference_signal(x, [30]), regular_signal(x, [30])) \
        == pytest.approx(rms)


def test_a_mesh_that_does_not_fit_the_tsa_is_refused():
    with pytest.raises(ValueError, match="does not fit a TSA of 512 samples"):
        residual_signal(np.zeros(N), [300])
    with pytest.raises(ValueError, match="whole numbers >= 1"):
        fm0(np.zeros(N), [30.5])


# -- angle, resampling, TSA ---------------------------------------------------------------

def test_the_tachometer_angle_follows_a_speed_ramp():
    fs = 10_000.0
    x, tacho, true = gear_signal(fs, lambda t: 20.0 + 10.0 * t / 3, 3.0)  # 1200 → 1800 rpm
    angle = tacho_angle(tacho, fs)
    known = ~np.isnan(angle)
    assert known.mean() > 0.95
    # its zero is the first rising edge, one whole turn of the true angle
    err = angle[known] - (true[known] - np.round(true[known][0]))
    # linear between edges: off by a·T²/8 under the ramp's a = 3.3 rev/s² (1.0e-3 revs over
    # the first 50 ms periods), plus a fraction of a sample where the edges are interpolated
    assert np.abs(err).max() < 1.5e-3
    assert np.median(np.abs(err)) < 5e-4


def test_the_mesh_phase_gives_the_angle_modulo_one_tooth():
    fs, teeth = 10_000.0, 30
    speed = lambda t: 24.0 + 0.5 * t  # noqa: E731 (a slow ramp)
    x, _, true = gear_signal(fs, speed, 4.0, teeth=teeth, noise=0.2)
    angle = mesh_angle(x, fs, teeth, speed(np.arange(x.size) / fs))
    known = ~np.isnan(angle)
    assert known.mean() > 0.85  # all but the low-pass's settling at the start
    tooth = 1.0 / teeth
    offset = (angle[known] - true[known]) % tooth
    centred = (offset - offset[0] + tooth / 2) % tooth - tooth / 2
    assert np.abs(centred).max() < 0.02 * tooth  # a constant offset, to 2 % of a tooth


def test_the_mesh_phase_in_blocks_of_any_size_is_the_phase_of_the_whole():
    fs, teeth = 10_000.0, 30
    speed = lambda t: 24.0 + 0.5 * t  # noqa: E731
    x, _, _ = gear_signal(fs, speed, 3.0, teeth=teeth, noise=0.2)
    carrier = teeth * speed(np.arange(x.size) / fs)
    whole = MeshPhase(fs, 6.0).push(x, carrier)
    blocks = MeshPhase(fs, 6.0)
    # the carrier's cosine and sine are taken anew every 8 samples of the stream, not of
    # the block: the same operations, the same bits
    parts = [blocks.push(x[i:i + 997], carrier[i:i + 997]) for i in range(0, x.size, 997)]
    assert np.array_equal(np.concatenate(parts), whole)


def test_interpolation_is_accurate_to_a_fraction_of_a_permille_up_to_0_3_fs():
    n = np.arange(4000)
    at = np.linspace(20, 3900, 7777) + 0.37
    for nu in (0.01, 0.1, 0.2, 0.3):
        got = interpolate(np.sin(2 * np.pi * nu * n + 0.4), at)
        assert np.abs(got - np.sin(2 * np.pi * nu * at + 0.4)).max() < 2e-4


def test_the_tsa_equals_the_plain_mean_of_whole_revolutions():
    fs = 12_800.0  # 25 Hz: 512 samples per revolution exactly
    x, _, _ = gear_signal(fs, 25.0, 2.0, noise=0.3)
    tacho = np.zeros(x.size)
    for k in range(40, x.size, N):  # a pulse whose mid-level crossing lies on sample k
        tacho[k], tacho[k + 1: k + 100] = 2.5, 5.0
    revs = resample(x, tacho_angle(tacho, fs), N)
    loop = np.zeros(N)
    for r in range(revs.shape[0]):
        loop += x[40 + r * N: 40 + (r + 1) * N]
    loop /= revs.shape[0]
    assert revs.shape[0] == 49  # between the 50 pulses
    assert tsa(revs) == pytest.approx(loop, abs=1e-12)
    # the tracker's TSA over 20 of them gives the indicators of that plain mean
    tracker = OrderTracker(fs, ONE_STAGE, 0, 1500.0, tacho_shaft=0, average=20,
                           revolutions=20, baseline=(1.0, 1.0))
    assert tracker.samples_per_rev == N
    row = tracker.push(x, 0.0, tacho=tacho).values[0]
    plain = x[40: 40 + 20 * N].reshape(20, N).mean(axis=0)
    names = tracker.names
    assert row[names.index("fm4")] == pytest.approx(fm4(difference_signal(plain, [30])))
    assert row[names.index("mesh30_2x")] == pytest.approx(mesh_amplitudes(plain, [30])[0, 1])


def test_a_tsa_the_angles_wander_smeared_measures_nothing():
    fs = 12_800.0  # 25 Hz: 512 samples per revolution exactly
    tacho = np.zeros(int(8 * fs))
    for k in range(40, tacho.size - N, N):
        tacho[k], tacho[k + 1: k + 100] = 2.5, 5.0
    i = np.arange(tacho.size)

    def vibration(slip):
        """A mesh that slips ``slip`` of a tooth behind the tachometer around 4 s."""
        behind = slip / 30 * np.exp(-0.5 * ((i - 4.0 * fs) / (0.3 * N)) ** 2)
        phi = 2 * np.pi * ((i - 40) / N + behind)
        return (np.sin(30 * phi) + 0.4 * np.sin(60 * phi + 1) + 0.2 * np.sin(90 * phi + 2)
                + 0.05 * np.random.default_rng(3).standard_normal(i.size))

    def rows(x, max_smear):
        tracker = OrderTracker(fs, ONE_STAGE, 0, 1500.0, tacho_shaft=0, average=10,
                               revolutions=5, baseline=(1.0, 1.0), max_smear=max_smear)
        return tracker, tracker.push(x, 0.0, tacho=tacho)

    x = vibration(0.25)
    everything = rows(x, None)[1]
    gated, kept = rows(x, 0.1)
    # the coherence of the first mesh harmonic over each row's revolutions, computed here
    spectra = np.fft.rfft(resample(x, tacho_angle(tacho, fs), N), axis=1)[:, 30]
    coherence = np.array([abs(spectra[5 * k: 5 * k + 10].sum())
                          / abs(spectra[5 * k: 5 * k + 10]).sum()
                          for k in range(len(everything.t))])
    # the third harmonic kept less than 90 % of what the median TSA before it keeps
    typical = [np.median(coherence[max(0, k - SMEAR_SPAN): k]) if k >= SMEAR_SPAN // 4
               else np.nan for k in range(coherence.size)]
    smeared = (coherence / typical) ** 9 < 0.9
    assert 1 <= gated.smeared == smeared.sum() < len(everything.t) // 4
    assert np.all(np.abs(everything.t[smeared] - 4.0) < 10 / 25.0 + 0.1)  # the slip's TSAs
    assert kept.t == pytest.approx(everything.t)  # a row every 5 revolutions still
    assert np.isnan(kept.values[smeared]).all()  # which measured nothing where smeared
    assert kept.values[~smeared] == pytest.approx(everything.values[~smeared])
    assert rows(vibration(0.0), 0.1)[0].smeared == 0
    with pytest.raises(ValueError, match="max_smear must be a share between 0 and 1"):
        OrderTracker(fs, ONE_STAGE, 0, 1500.0, max_smear=1.0)


def test_samples_per_revolution_are_a_power_of_two_holding_both_needs():
    assert revolution_samples(12_800.0, 29.6, 99) == 512  # max(396, 432)
    assert revolution_samples(25_600.0, 24.78, 93) == 2048  # 1033 per turn
    assert revolution_samples(2_000.0, 10.0, 10) == 256  # 200 per turn
    with pytest.raises(ValueError, match="lies above 0.45 of the sampling rate"):
        revolution_samples(2_000.0, 10.0, 95)


# -- streaming ----------------------------------------------------------------------------

@pytest.mark.parametrize("tacho", [True, False], ids=["tachometer", "mesh phase"])
def test_blocks_of_any_size_give_the_one_shot_rows(tacho):
    fs = 10_000.0
    x, pulses, _ = gear_signal(fs, lambda t: 24.0 + 0.3 * t, 6.0, fault=0.5)
    kw = {"tacho_shaft": 0} if tacho else {}
    one = OrderTracker(fs, ONE_STAGE, 0, 1440.0, **kw).push(x, 0.0,
                                                          tacho=pulses if tacho else None)
    t, rows = push_in_blocks(OrderTracker(fs, ONE_STAGE, 0, 1440.0, **kw), x, fs,
                             pulses if tacho else None)
    assert len(one.t) >= 10
    assert t == pytest.approx(one.t, abs=1e-9)
    assert rows == pytest.approx(one.values, rel=1e-7, abs=1e-9)
    assert np.diff(one.t) == pytest.approx(np.full(len(one.t) - 1, 10 / 25.0), rel=0.05)


def test_through_a_steady_ramp_the_mesh_phase_averages_as_well_as_a_tachometer():
    fs = 10_000.0
    speed = lambda t: 24.78 - 64 / 60 * np.maximum(t - 1.0, 0.0)  # noqa: E731 (-64 rpm/s)
    x, pulses, _ = gear_signal(fs, speed, 6.0, noise=0.3)
    by_tacho = OrderTracker(fs, ONE_STAGE, 0, 1487.0, tacho_shaft=0).push(x, tacho=pulses)
    by_mesh = OrderTracker(fs, ONE_STAGE, 0, 1487.0).push(x)
    names = by_mesh.names
    cols = [names.index(f"mesh30_{h}x") for h in (1, 2, 3)]
    # the TSAs wholly in the ramp, a second after it began
    steady = by_mesh.values[by_mesh.t > 2.3][:, cols]
    reference = by_tacho.values[by_tacho.t > 2.3][:, cols]
    assert len(steady) >= 6
    assert np.abs(steady.mean(axis=0) / reference.mean(axis=0) - 1).max() < 0.05
    assert (steady.min(axis=0) > 0.9 * np.array([1.0, 0.4, 0.2])).all()  # the true ones


@pytest.mark.parametrize("tacho", [True, False], ids=["tachometer", "mesh phase"])
@pytest.mark.parametrize("fault, lifted", [
    ({"fault": 1.0}, ("fm4", "na4")),  # an impact: the residual and difference are peaked
    ({"swell": 0.8}, ("nb4",)),  # the mesh swells over one tooth: its envelope is peaked
], ids=["impact", "swelling mesh"])
def test_a_fault_once_a_revolution_lifts_its_indicators_above_every_healthy_tsa(
        tacho, fault, lifted):
    fs = 10_000.0
    kw = {"tacho_shaft": 0} if tacho else {}

    def rows(seed, baseline=None, **fault):
        x, pulses, _ = gear_signal(fs, 24.0, 8.0, noise=0.3, seed=seed, **fault)
        tr = OrderTracker(fs, ONE_STAGE, 0, 1440.0, average=20, revolutions=20,
                          baseline=baseline, **kw)
        return tr.push(x, 0.0, tacho=pulses if tacho else None)

    healthy = rows(1)
    names = healthy.names
    var = healthy.values[:, [names.index("residual_var"), names.index("envelope_var")]]
    faulty = rows(2, tuple(var.mean(axis=0)), **fault)  # NA4*, NB4*: the healthy baseline
    assert len(healthy.t) == len(faulty.t) >= 8
    for name in lifted:
        i = names.index(name)
        assert faulty.values[:, i].min() > 2.5 * healthy.values[:, i].max(), name
    i = names.index("fm4")
    assert np.abs(healthy.values[:, i] - 3.0).max() < 0.6  # Gaussian-like when healthy


def test_na4_is_normalised_by_the_runs_mean_residual_variance_or_the_baseline():
    fs = 10_000.0
    x, pulses, _ = gear_signal(fs, 25.0, 6.0, fault=0.3, noise=0.3)
    run = OrderTracker(fs, ONE_STAGE, 0, 1500.0, tacho_shaft=0).push(x, tacho=pulses)
    star = OrderTracker(fs, ONE_STAGE, 0, 1500.0, tacho_shaft=0,
                        baseline=(0.05, 0.02)).push(x, tacho=pulses)
    names = run.names
    var = run.values[:, names.index("residual_var")]
    running_mean = np.cumsum(var) / np.arange(1, var.size + 1)
    ratio = run.values[:, names.index("na4")] / star.values[:, names.index("na4")]
    assert ratio == pytest.approx((0.05 / running_mean) ** 2)


def test_a_gap_starts_the_angle_and_the_average_afresh():
    fs = 10_000.0
    x, pulses, _ = gear_signal(fs, 25.0, 4.0)
    tr = OrderTracker(fs, ONE_STAGE, 0, 1500.0, tacho_shaft=0, average=20, revolutions=20)
    first = tr.push(x, 0.0, tacho=pulses)
    after = tr.push(x, 100.0, tacho=pulses)  # a jump in stream time: a new segment
    assert len(first.t) == len(after.t) == 4
    assert after.t - 100.0 == pytest.approx(first.t)
    assert after.values[:, :2] == pytest.approx(first.values[:, :2])


def test_a_revolution_with_a_non_finite_sample_clears_the_average():
    fs = 10_000.0
    x, pulses, _ = gear_signal(fs, 25.0, 4.0)
    x[int(1.0 * fs)] = np.nan  # in the 25th revolution
    out = OrderTracker(fs, ONE_STAGE, 0, 1500.0, tacho_shaft=0, average=20,
                       revolutions=20).push(x, 0.0, tacho=pulses)
    assert np.isfinite(out.values).all()
    assert out.t[0] < 1.0 and out.t[1] > 1.0 + 20 / 25.0  # 20 clean turns after the hole


def test_a_shaft_with_two_gears_reports_both_meshes():
    fs = 12_800.0
    tr = OrderTracker(fs, GearTrain(((32, 80), (48, 64))), 1, 710.0, tacho_shaft=0)
    assert tr.teeth == (80, 48)
    assert tr.names[5:9] == ("mesh80_1x", "mesh80_2x", "mesh80_3x", "mesh48_1x")
    assert tr.envelope_orders == 15  # the 80-tooth mesh's band stops short of 2 × 48
    # the input's tachometer: the middle shaft turns 0.4 revolutions per pulse
    x, pulses, _ = gear_signal(fs, 710.0 / 60 / 0.4, 6.0, teeth=32)
    out = tr.push(x, 0.0, tacho=pulses)
    i = tr.names.index("mesh80_1x")
    # the input pinion's 32-tooth mesh is order 80 of the middle shaft
    assert out.values[:, i] == pytest.approx(np.ones(len(out.t)), rel=0.02)


def test_a_stopped_shaft_starts_the_angle_afresh_and_holds_no_samples_meanwhile():
    fs = 10_000.0
    x, pulses, _ = gear_signal(fs, 25.0, 2.0)
    tr = OrderTracker(fs, ONE_STAGE, 0, 1500.0, tacho_shaft=0, average=20, revolutions=20)
    before = tr.push(x, 0.0, tacho=pulses)
    still = np.zeros(int(3 * fs))
    quiet = tr.push(0.01 * np.random.default_rng(3).standard_normal(still.size),
                    tacho=still)
    held = tr.state_bytes - 20 * tr.samples_per_rev * 8  # besides the average's turns
    after = tr.push(x, tacho=pulses)
    assert len(before.t) == len(after.t) == 2 and len(quiet.t) == 0
    assert held < 1000  # bytes: nothing piles up while nothing tells the angle
    # the first row after the stop averages 20 turns after it, not across it
    assert after.t[0] - 5.0 == pytest.approx(before.t[0], abs=0.05)


def test_bad_tracker_settings_and_pushes_are_refused():
    with pytest.raises(ValueError, match="average must be a whole number >= 1"):
        OrderTracker(10_000.0, ONE_STAGE, 0, 1500.0, average=0)
    with pytest.raises(ValueError, match="lies above 0.45 of the sampling rate"):
        OrderTracker(1_000.0, ONE_STAGE, 0, 1500.0)
    with pytest.raises(ValueError, match="samples_per_rev must be a power of two"):
        OrderTracker(10_000.0, ONE_STAGE, 0, 1500.0, samples_per_rev=300)
    with pytest.raises(ValueError, match="envelope_orders must be from 1 to 29"):
        OrderTracker(10_000.0, ONE_STAGE, 0, 1500.0, envelope_orders=30)
    with pytest.raises(ValueError, match="shaft must be a whole number"):
        OrderTracker(10_000.0, ONE_STAGE, 2, 1500.0)
    with pytest.raises(ValueError, match="with a tachometer .* there is none to pick"):
        OrderTracker(10_000.0, ONE_STAGE, 0, 1500.0, tacho_shaft=0, stage=0)
    with_tacho = OrderTracker(10_000.0, ONE_STAGE, 0, 1500.0, tacho_shaft=0)
    with pytest.raises(ValueError, match="push its samples as tacho="):
        with_tacho.push(np.zeros(100))
    with pytest.raises(ValueError, match=r"tacho must have the vibration's shape \(100,\)"):
        with_tacho.push(np.zeros(100), tacho=np.zeros(99))
    with pytest.raises(ValueError, match="no tacho samples expected"):
        OrderTracker(10_000.0, ONE_STAGE, 0, 1500.0).push(np.zeros(10), tacho=np.zeros(10))
    with pytest.raises(ValueError, match="residual_variance must be a positive number"):
        with_tacho.set_baseline(0.0, 1.0)


# -- a real gearbox -----------------------------------------------------------------------

def test_the_broken_spectraquest_tooth_shows_in_the_input_shafts_tsa(shared_data):
    folder = shared_data / "spectraquest-gfd"
    if not folder.is_dir():
        pytest.skip(f"{folder} is not here")
    train = GearTrain(((32, 80), (48, 64)))

    def rows(state, baseline=None):
        fs, x = wavfile.read(folder / f"gfd_{state}_30hz_load90_a1.wav")
        tr = OrderTracker(float(fs), train, 0, 1776.0, average=20, revolutions=20,
                          baseline=baseline)
        return tr.push(x.astype(np.float64))

    healthy = rows("healthy")
    names = healthy.names
    learned = healthy.values[:, [names.index("residual_var"), names.index("envelope_var")]]
    healthy = rows("healthy", tuple(learned.mean(axis=0)))
    broken = rows("broken", tuple(learned.mean(axis=0)))
    assert len(healthy.t) == len(broken.t) == 10  # 20 turns each, from the mesh phase

    def col(batch, name):
        return batch.values[:, names.index(name)]

    # a broken tooth lifts the TSA's peak-to-peak over the mesh lines and the modulation of
    # the mesh (NB4 against the healthy envelope variance) beyond every healthy TSA
    assert col(broken, "fm0").min() > col(healthy, "fm0").max()
    assert col(broken, "nb4").min() > 5 * col(healthy, "nb4").max()
    assert col(broken, "mesh32_3x").max() < 0.3 * col(healthy, "mesh32_3x").min()
