"""Prony-series fits recover known parameters from noisy synthetic data, with honest errors."""
import numpy as np
import pytest

from ase_vdwcomposite.analysis import constant_segments, fit_prony, prony_series


def paper_protocol():
    """280 steps of 1 s: 20 ramp to 50 %, 120 hold, 20 release, 120 hold (the paper's)."""
    strain = np.concatenate([np.linspace(0, 0.5, 21)[1:], np.full(120, 0.5),
                             np.linspace(0.5, 0, 21)[1:], np.zeros(120)])
    return np.arange(1.0, 281.0), strain


def test_one_term_recovered_within_errors():
    rng = np.random.default_rng(0)
    t = np.arange(0, 120.0)
    noise = 0.01
    y = prony_series(t, 2.0, [3.0], [5.0]) + rng.normal(0, noise, t.size)
    f = fit_prony(t, y, 1)
    assert f.success
    for got, err, true in [(f.g_inf[0], f.g_inf_err[0], 2.0), (f.g[0, 0], f.g_err[0, 0], 3.0),
                           (f.tau[0, 0], f.tau_err[0, 0], 5.0),
                           (f.alpha[0, 0], f.alpha_err[0, 0], 0.6), (f.g0[0], f.g0_err[0], 5)]:
        assert abs(got - true) < 4 * err and err < 0.05 * abs(true)
    assert f.rms == pytest.approx(noise, rel=0.2)
    # with the known sigma the errors are the same size
    fs = fit_prony(t, y, 1, sigma=noise)
    assert fs.tau_err[0, 0] == pytest.approx(f.tau_err[0, 0], rel=0.2)


def test_two_terms_sorted_by_tau():
    rng = np.random.default_rng(1)
    t = np.arange(0, 200.0)
    y = prony_series(t, 1.0, [1.0, 2.0], [30.0, 2.0]) + rng.normal(0, 0.003, t.size)
    f = fit_prony(t, y, 2)
    np.testing.assert_allclose(f.tau[0], [2.0, 30.0], rtol=0.05)
    np.testing.assert_allclose(f.g[0], [2.0, 1.0], rtol=0.05)
    assert np.all(np.abs(f.tau[0] - [2.0, 30.0]) < 4 * f.tau_err[0])


def test_hold_segments_with_shared_and_separate_tau():
    """Stress-like relaxation in both holds of the paper's protocol (τ = 7 s)."""
    t, strain = paper_protocol()
    segs = constant_segments(t, strain)
    assert segs == [(20.0, 140.0), (160.0, 280.0)]
    rng = np.random.default_rng(2)
    y = np.where(t <= 140, prony_series(t, 5.0, [4.0], [7.0], 20.0),
                 prony_series(t, 1.0, [-2.0], [7.0], 160.0)) + rng.normal(0, 0.01, t.size)
    shared = fit_prony(t, y, 1, segments=segs)
    np.testing.assert_allclose(shared.g_inf, [5.0, 1.0], atol=4 * shared.g_inf_err.max())
    np.testing.assert_allclose(shared.g[:, 0], [4.0, -2.0], atol=4 * shared.g_err.max())
    assert shared.tau[0, 0] == shared.tau[1, 0]
    assert abs(shared.tau[0, 0] - 7.0) < 4 * shared.tau_err[0, 0]
    apart = fit_prony(t, y, 1, segments=segs, shared_tau=False)
    assert apart.tau[0, 0] != apart.tau[1, 0]
    np.testing.assert_allclose(apart.tau[:, 0], 7.0, rtol=0.02)
    np.testing.assert_allclose(shared.predict(t[t <= 140][19:], 0), y[t <= 140][19:],
                               atol=0.05)
    assert "term 1" in str(shared)


def test_bad_input_named():
    t = np.arange(10.0)
    with pytest.raises(ValueError, match="segment 0 .* 2 finite points"):
        fit_prony(t, np.exp(-t), 1, segments=[(0, 1)])
    with pytest.raises(ValueError, match="t has 10 values, y 9"):
        fit_prony(t, t[1:], 1)
    with pytest.raises(ValueError, match="n_terms"):
        fit_prony(t, t, 0)
