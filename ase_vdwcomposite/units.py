"""Units: ASE's (Å, eV, s for quasi-static time) inside, SI helpers at the edges.

The paper's parameter set (Ritchie, Pahl & Anderson, System 1) is given here as named constants
in ASE units.  SI values go in through :func:`from_si` / come out through :func:`to_si`.
"""
from ase import units as _u

#: 1 nm in Å.
nm = _u.nm
#: 1 J in eV.
J = _u.J
#: 1 Pa in eV/Å³.
Pa = _u.Pascal
#: 1 MPa in eV/Å³.
MPa = 1e6 * _u.Pascal
#: 1 N in eV/Å.
N = _u.J / _u.m
#: 1 nN in eV/Å.
nN = 1e-9 * N

#: Primary particle radius R, Å (paper: 50 nm).
PAPER_RADIUS = 50.0 * nm
#: Hamaker constant A, eV (paper: 1e-19 J).
PAPER_HAMAKER = 1e-19 * J
#: Lennard-Jones length sigma of the Everaers potential, Å (not stated in the paper;
#: 0.34 nm for carbon, docs/model.md §3).
PAPER_SIGMA = 0.34 * nm
#: Centre-distance interaction cutoff, Å (paper: "maximum interaction distance 800 nm").
PAPER_CUTOFF = 800.0 * nm

_SI = {"length": _u.m, "energy": _u.J, "force": N, "stress": _u.Pascal, "time": 1.0}


def from_si(value, quantity):
    """Convert ``value`` given in SI (m, J, N, Pa, s) into ASE units (Å, eV, eV/Å, eV/Å³, s).

    ``quantity`` is one of ``"length"``, ``"energy"``, ``"force"``, ``"stress"``, ``"time"``.
    """
    try:
        return value * _SI[quantity]
    except KeyError:
        raise ValueError(f"unknown quantity {quantity!r}; expected one of {sorted(_SI)}") from None


def to_si(value, quantity):
    """Convert ``value`` in ASE units into SI; inverse of :func:`from_si`."""
    try:
        return value / _SI[quantity]
    except KeyError:
        raise ValueError(f"unknown quantity {quantity!r}; expected one of {sorted(_SI)}") from None
