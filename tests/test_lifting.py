"""The lifting factorization derived from pywt's filters, checked against pywt itself."""

import numpy as np
import pytest
import pywt

from monitor.dsp import lifting

DAUBECHIES = [f"db{k}" for k in range(1, 11)]


@pytest.mark.parametrize("name", DAUBECHIES)
def test_daubechies_factorizations_are_well_conditioned_and_match_pywt(name):
    prog = lifting.program(name)
    assert prog.kind == "lifting"
    assert prog.max_coefficient <= 1.5
    assert max(abs(c) for s in prog.steps for c in s.coefs) == pytest.approx(
        prog.max_coefficient, rel=1e-12
    )
    x = np.random.default_rng(7).standard_normal(300)
    ca, cd = prog.apply(x)
    ref_a, ref_d = pywt.dwt(x, name, mode="zero")
    assert np.max(np.abs(ca - ref_a[:150])) < 1e-13 * np.max(np.abs(x))
    assert np.max(np.abs(cd - ref_d[:150])) < 1e-13 * np.max(np.abs(x))


def test_db5_is_six_steps_no_worse_than_the_verified_scheme():
    # The scheme checked in design.md: u = x[2n], v = x[2n+1], cA = K·v[n−4], cD = K'·u[n].
    reference = lifting.Program(
        "db5",
        "lifting",
        2,
        (
            lifting.Step(1, 0, (0,), (0.26514514281158829,)),
            lifting.Step(0, 1, (-1, 0), (-0.99405913432404191, -0.24772929136032969)),
            lifting.Step(1, 0, (1, 2), (0.53412464603734772, -0.21327429818773410)),
            lifting.Step(0, 1, (-3, -2), (-0.22473522485730379, 0.71685571931618737)),
            lifting.Step(1, 0, (3, 4), (0.077553334434268601, -0.012132186617261752)),
            lifting.Step(0, 1, (-4,), (0.035764924645882,)),
        ),
        lifting.Output(1, -4, 1.310184439019051),
        lifting.Output(0, 0, 0.7632513180729812),
        0.99405913432404191,
        0.0,
    )
    x = np.random.default_rng(3).standard_normal(400)
    ref_a, ref_d = pywt.dwt(x, "db5", mode="zero")
    for prog in (reference, lifting.program("db5")):
        ca, cd = prog.apply(x)
        assert np.max(np.abs(ca - ref_a[:200])) < 2e-14 * np.max(np.abs(x))
        assert np.max(np.abs(cd - ref_d[:200])) < 2e-14 * np.max(np.abs(x))
    derived = lifting.program("db5")
    assert len(derived.steps) == 6
    assert derived.max_coefficient <= reference.max_coefficient
    assert derived.support()[0] <= 4  # no more history than the 10-tap filter needs


def test_filterbank_fallback_when_pywt_filters_are_not_paraunitary_enough():
    # pywt's sym filters are orthogonal only to ~1e-12, a lifting factorization has an exactly
    # monomial determinant and so cannot reproduce them to MAX_ERROR.
    prog = lifting.program("sym4")
    assert prog.kind == "filterbank"
    assert prog.n_channels == 4
    x = np.random.default_rng(5).standard_normal(200)
    ca, cd = prog.apply(x)
    ref_a, ref_d = pywt.dwt(x, "sym4", mode="zero")
    np.testing.assert_allclose(ca, ref_a[:100], rtol=0, atol=1e-13 * np.max(np.abs(x)))
    np.testing.assert_allclose(cd, ref_d[:100], rtol=0, atol=1e-13 * np.max(np.abs(x)))


def test_program_is_cached_per_name():
    assert lifting.program("db5") is lifting.program("db5")


@pytest.mark.parametrize("name", ["db0", "nope", "bior2.2"])
def test_unknown_or_biorthogonal_wavelet_is_a_clear_value_error(name):
    with pytest.raises(lifting.WaveletError, match=name.replace(".", r"\.")):
        lifting.program(name)
    assert issubclass(lifting.WaveletError, ValueError)
