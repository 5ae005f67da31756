"""Cutoff modes: continuity at r_c, switch derivatives, unchanged potential inside."""
import numpy as np
import pytest

from ase_vdwcomposite import Cutoff, Everaers
from ase_vdwcomposite.potentials.cutoff import apply_cutoff, switch

POT = Everaers(500.0, 3.4, 0.6241509)


def cut_values(cut, r):
    """(U, U', U'') of the truncated potential at r (Å)."""
    c = cut.vector(POT)
    u, g, d2u = POT.single(r)
    u, g_r, d2u = apply_cutoff(r * r, r, u, g / r, d2u, c)
    return np.array([u, g_r * r, d2u])


def test_switch_values_and_derivatives():
    assert switch(0.0) == (1.0, 0.0, 0.0) and switch(1.0) == (0.0, 0.0, 0.0)
    assert switch(-0.5) == (1.0, 0.0, 0.0) and switch(1.5) == (0.0, 0.0, 0.0)
    h = 1e-6
    for t in np.linspace(0.05, 0.95, 19):
        s, ds, d2s = switch(t)
        assert ds == pytest.approx((switch(t + h)[0] - switch(t - h)[0]) / (2 * h), rel=1e-7)
        assert d2s == pytest.approx((switch(t + h)[1] - switch(t - h)[1]) / (2 * h), rel=1e-6,
                                    abs=1e-9)
    # C2 at both ends
    for t in (1e-9, 1 - 1e-9):
        s, ds, d2s = switch(t)
        assert abs(ds) < 1e-12 and abs(d2s) < 1e-6


@pytest.mark.parametrize("mode, continuous", [("truncate", ()), ("shift", (0,)),
                                              ("smooth", (0, 1, 2))])
def test_continuity_at_cutoff(mode, continuous):
    rc = 8000.0
    cut = Cutoff(rc, mode)
    inside = cut_values(cut, rc * (1 - 1e-12))
    assert np.all(cut_values(cut, rc) == 0.0) and np.all(cut_values(cut, 2 * rc) == 0.0)
    raw = np.array(POT.single(rc))
    for k in range(3):
        if k in continuous:
            # 1e-12 r_c from the cutoff: U_c ~ δ³, U_c' ~ δ², U_c'' ~ δ (δ = 1e-12 r_c / width)
            assert abs(inside[k]) < 1e-6 * abs(raw[k])
        else:
            shift = POT.energy(rc) if (mode == "shift" and k == 0) else 0.0
            assert inside[k] == pytest.approx(raw[k] - shift, rel=1e-9)
            assert abs(inside[k]) > 0.5 * abs(raw[k])


def test_smooth_is_continuous_at_switch_start_and_unchanged_inside():
    cut = Cutoff(8000.0, "smooth")
    assert cut.width == 800.0
    ron = 7200.0
    for r in (1000.5, 1003.0, 3000.0, ron):
        assert np.array_equal(cut_values(cut, r), np.array(POT.single(r)))
    above = cut_values(cut, ron * (1 + 1e-12))
    assert np.allclose(above, POT.single(ron), rtol=1e-8)


def test_smooth_derivatives_by_finite_differences():
    cut = Cutoff(8000.0, "smooth", width=2000.0)
    h = 1e-2
    for r in np.linspace(6100.0, 7990.0, 12):
        u, du, d2u = cut_values(cut, r)
        up, dup, _ = cut_values(cut, r + h)
        um, dum, _ = cut_values(cut, r - h)
        assert du == pytest.approx((up - um) / (2 * h), rel=1e-6)
        assert d2u == pytest.approx((dup - dum) / (2 * h), rel=1e-5)


def test_bad_cutoff_arguments():
    with pytest.raises(ValueError, match="unknown cutoff mode 'cubic'"):
        Cutoff(8000.0, "cubic")
    with pytest.raises(ValueError, match="positive"):
        Cutoff(-1.0)
    with pytest.raises(ValueError, match="switching width"):
        Cutoff(8000.0, "smooth", width=9000.0)
