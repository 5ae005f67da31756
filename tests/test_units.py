"""SI helpers and the paper's constants."""
import pytest

from ase_vdwcomposite import units


def test_paper_constants_in_ase_units():
    assert units.PAPER_RADIUS == 500.0
    assert units.PAPER_CUTOFF == 8000.0
    assert units.PAPER_SIGMA == pytest.approx(3.4)
    assert units.PAPER_HAMAKER == pytest.approx(0.62415, rel=1e-5)  # 1e-19 J in eV


@pytest.mark.parametrize("value, quantity, expected", [
    (1e-19, "energy", 0.6241509), (50e-9, "length", 500.0), (1e-9, "force", 0.6241509),
    (1e6, "stress", 6.241509e-6), (2.0, "time", 2.0),
])
def test_from_si_and_back(value, quantity, expected):
    assert units.from_si(value, quantity) == pytest.approx(expected, rel=1e-6)
    assert units.to_si(units.from_si(value, quantity), quantity) == pytest.approx(value)


def test_unknown_quantity_is_named():
    with pytest.raises(ValueError, match="unknown quantity 'mass'"):
        units.from_si(1.0, "mass")
