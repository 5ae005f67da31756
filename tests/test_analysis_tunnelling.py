"""Conduction models: threshold strictness, Simmons units and monotonicity, callables, errors."""
import numpy as np
import pytest
from ase import units as u

from ase_vdwcomposite.analysis import Custom, GapError, Simmons, Threshold
from ase_vdwcomposite.analysis.tunnelling import as_conduction
from ase_vdwcomposite.errors import OverlapError


def test_threshold_is_strict_and_counts_overlaps():
    g = Threshold(30.0)([-1.0, 0.0, 29.999, 30.0, 31.0])
    assert g.tolist() == [1, 1, 1, 0, 0]
    assert Threshold().threshold == 30.0 and Threshold(6).label == "threshold_0.6nm"


@pytest.mark.parametrize("bad", [0.0, -1.0, np.inf, np.nan])
def test_threshold_rejects_bad_distance(bad):
    with pytest.raises(ValueError, match="Threshold distance"):
        Threshold(bad)


@pytest.mark.parametrize("barrier, nm_inv", [(1.0, 10.25), (4.0, 20.49)])
def test_simmons_decay_constant(barrier, nm_inv):
    # docs/model.md §8: 4π√(2mΔE)/h = 10.25 nm⁻¹ at 1 eV, 20.49 nm⁻¹ at 4 eV
    assert Simmons(barrier).decay * 10 == pytest.approx(nm_inv, abs=0.005)


def test_simmons_value_in_siemens():
    """g(d) = A e²√(2mΔE)/(h² d) exp(−4πd√(2mΔE)/h), evaluated independently in SI."""
    e, m, h = u._e, u._me, u._hplanck
    barrier, area, d = 1.0, 100.0, 10.0  # eV, Å², Å
    p = np.sqrt(2 * m * barrier * e)
    g_si = (area * 1e-20) * e**2 * p / (h**2 * d * 1e-10) * np.exp(-4 * np.pi * d * 1e-10 * p / h)
    assert Simmons(barrier, area=area)([d])[0] == pytest.approx(g_si, rel=1e-13)
    # 1 nm² at 1 nm and 1 eV: prefactor 3.2e-5 S × exp(−10.25) = 1.1e-9 S
    assert g_si == pytest.approx(1.12e-9, rel=0.01)


def test_simmons_monotone_and_scales_with_area():
    d = np.linspace(0.5, 29.5, 200)
    g = Simmons(1.0)(d)
    assert np.all(np.diff(g) < 0)
    # ratio of barriers: prefactor √(ΔE) and the decay constant √(ΔE)
    k1, k4 = Simmons(1.0).decay, Simmons(4.0).decay
    np.testing.assert_allclose(Simmons(4.0)(d) / g, 2 * np.exp(-(k4 - k1) * d), rtol=1e-12)
    np.testing.assert_allclose(Simmons(1.0, area=300.0)(d), 3 * g, rtol=1e-14)
    assert Simmons(1.0, threshold=10.0)([9.0, 10.0, 11.0]).tolist()[1:] == [0.0, 0.0]


@pytest.mark.parametrize("gap", [0.0, -0.5])
def test_simmons_rejects_touching_pairs(gap):
    with pytest.raises(GapError, match=r"gap 1 is") as info:
        Simmons(1.0)([1.0, gap])
    assert info.value.index == 1 and isinstance(info.value, OverlapError)


@pytest.mark.parametrize("name, value", [("barrier", 0.0), ("area", -1.0), ("threshold", 0.0)])
def test_simmons_rejects_bad_parameters(name, value):
    kw = dict(barrier=1.0, area=100.0, threshold=30.0)
    kw[name] = value
    with pytest.raises(ValueError, match=name):
        Simmons(**kw)


def test_callables_vectorised_and_scalar():
    def vec(d):
        return np.exp(-d)

    def scalar(d):
        return float(np.exp(-d))  # fails on arrays of more than one value

    d = np.array([0.5, 1.0, 40.0])
    for f in (vec, scalar):
        model = as_conduction(f)
        assert isinstance(model, Custom) and model.label == f.__name__
        np.testing.assert_allclose(model(d), [np.exp(-0.5), np.exp(-1), 0.0])
    assert as_conduction(None).threshold == 30.0
    m = Threshold(6)
    assert as_conduction(m) is m


def test_callable_bad_values_name_the_gap():
    with pytest.raises(GapError, match=r"returned -1.0; .* \(gap 2 Å\)"):
        Custom(lambda d: np.where(d > 1, -1.0, 1.0))(np.array([0.5, 2.0]))
    with pytest.raises(TypeError, match="callable"):
        Custom(3.0)
