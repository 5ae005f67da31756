"""The particle radius of the rigid aggregates: from ``atoms.info['radius']``, else from the
attached CompositeCalculator, the same for RigidAggregates, RigidBodyFilter and minimise; two
radii that disagree are refused with both values named."""
import numpy as np
import pytest
from ase import Atoms
from ase.io import read, write

from ase_vdwcomposite import CompositeCalculator, RigidAggregates, minimise
from ase_vdwcomposite.build.simple import random_composite
from ase_vdwcomposite.rigid import RigidBodyFilter, RigidSystem

R = 300.0  # not the paper's 500 Å, so that a default cannot pass for the right radius


@pytest.fixture(scope="module")
def structure():
    return random_composite([3] * 4, radius=R, area_fraction=0.3, dim=2, seed=2)


def from_xyz(structure, tmp_path):
    """The structure as a script reads it from an xyz file: positions, cell and pbc, then the
    tags set by hand; no ``info['radius']``."""
    plain = Atoms(numbers=structure.numbers, positions=structure.positions,
                  cell=structure.cell, pbc=structure.pbc)
    write(tmp_path / "s.xyz", plain, format="extxyz")
    atoms = read(tmp_path / "s.xyz")
    atoms.set_tags(structure.get_tags())
    assert "radius" not in atoms.info
    return atoms


def test_the_filter_the_constraint_and_minimise_take_the_calculators_radius(structure,
                                                                           tmp_path):
    atoms = from_xyz(structure, tmp_path)
    atoms.calc = CompositeCalculator(radius=R, cutoff=3000.0)
    assert RigidAggregates(atoms).radius == R
    f = RigidBodyFilter(atoms)
    assert f.constraint.radius == R and f.length == R
    assert np.isfinite(f.get_forces()).all()
    atoms.set_constraint()
    assert RigidSystem(atoms).radius == R
    res = minimise(atoms, maxiter=3)
    assert res.nit >= 1 and np.isfinite(res.energy)


def test_a_calculator_without_a_radius_gives_its_default(structure, tmp_path):
    atoms = from_xyz(structure, tmp_path)
    atoms.positions *= 500.0 / R  # the same aggregates at the paper's radius, 500 Å
    atoms.cell = atoms.cell.array * 500.0 / R
    atoms.calc = CompositeCalculator(cutoff=5000.0)
    assert atoms.calc.radius_for(atoms) == 500.0
    assert RigidBodyFilter(atoms).constraint.radius == 500.0


def test_info_and_the_calculator_agreeing_is_no_mismatch(structure):
    atoms = structure.copy()
    atoms.calc = CompositeCalculator(radius=R, cutoff=3000.0)
    assert RigidBodyFilter(atoms).constraint.radius == R


def test_a_radius_given_against_info_is_refused_naming_both(structure):
    atoms = structure.copy()
    with pytest.raises(ValueError, match=r"400\.0 Å.*atoms\.info\['radius'\] = 300\.0 Å"):
        RigidAggregates(atoms, radius=400.0)


def test_a_radius_given_against_the_calculator_is_refused_naming_both(structure, tmp_path):
    atoms = from_xyz(structure, tmp_path)
    atoms.calc = CompositeCalculator(cutoff=3000.0)  # its energy uses 500 Å
    with pytest.raises(ValueError, match=r"300\.0 Å.*CompositeCalculator's 500\.0 Å"):
        RigidAggregates(atoms, radius=R)


def test_info_against_the_calculator_is_refused_naming_both(structure):
    atoms = structure.copy()
    atoms.calc = CompositeCalculator(radius=400.0, cutoff=3000.0)
    for make in (RigidAggregates, RigidBodyFilter, RigidSystem, minimise):
        with pytest.raises(ValueError, match=r"400\.0 Å.*300\.0 Å") as err:
            make(atoms)
        assert "disagrees" in str(err.value), make


def test_an_attached_constraint_against_the_calculator_is_refused(structure, tmp_path):
    atoms = from_xyz(structure, tmp_path)
    RigidAggregates.attach(atoms, radius=R)
    atoms.calc = CompositeCalculator(radius=400.0, cutoff=3000.0)
    for make in (RigidBodyFilter, RigidSystem, minimise):
        with pytest.raises(ValueError, match=r"300\.0 Å.*CompositeCalculator's 400\.0 Å"):
            make(atoms)


def test_no_radius_anywhere_says_how_to_give_one(structure, tmp_path):
    atoms = from_xyz(structure, tmp_path)
    with pytest.raises(ValueError, match=r"radius is unknown.*radius=.*info\['radius'\]"):
        RigidBodyFilter(atoms)
