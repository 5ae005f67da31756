"""The far-field bound, the "auto" cutoff it chooses, and the paper's model on request."""
import numpy as np
import pytest

from ase_vdwcomposite import CompositeCalculator, units
from ase_vdwcomposite.build import composite
from ase_vdwcomposite.build.rsa import particle_measure
from ase_vdwcomposite.potentials.cutoff import Cutoff, auto_cutoff, far_field_bound, force_error
from ase_vdwcomposite.potentials.everaers import Everaers

R = units.PAPER_RADIUS
POT = Everaers(R, units.PAPER_SIGMA, units.PAPER_HAMAKER)


@pytest.mark.parametrize("dim", [2, 3])
def test_the_bound_of_a_plain_truncation_far_out_is_the_hamaker_tail(dim):
    # far from contact U → −(16/9) A R⁶/r⁶, so |U'| = (32/3) A R⁶/r⁷ and
    # ρ ∫ |U'| ω_d r^(d−1) dr = ρ ω_d (32/3) A R⁶ / ((8 − d − 1) r_c^(7−d))
    rc, rho = 40 * R, 1e-9
    omega = 2 * np.pi if dim == 2 else 4 * np.pi
    tail = rho * omega * (32 / 3) * units.PAPER_HAMAKER * R**6 / ((7 - dim) * rc**(7 - dim))
    got = far_field_bound(POT, Cutoff(rc, "truncate"), rho, dim)
    assert got == pytest.approx(tail, rel=0.02)


def test_the_smooth_switch_changes_the_forces_from_where_it_starts():
    cut = Cutoff(4000.0, "smooth")
    r = np.array([3500.0, 3700.0, 3900.0, 4100.0])
    err = force_error(POT, cut, r)
    assert err[0] == 0.0 and err[1] > 0 and err[2] > 0
    assert err[3] == pytest.approx(abs(POT.first_derivative(4100.0)), rel=1e-12)


@pytest.fixture(scope="module")
def scene():
    return composite([(25, 15), (25, 5)], radius=R, fraction=0.30, seed=1)


def _forces(atoms, **params):
    a = atoms.copy()
    a.calc = CompositeCalculator(**params)
    return a.get_forces()


@pytest.mark.parametrize("cutoff,mode", [(2000.0, "smooth"), (3000.0, "truncate")])
def test_the_bound_holds_on_a_built_scene_and_is_not_vacuous(scene, cutoff, mode):
    # reference: every pair within 15 000 Å (below half the 36 000 Å cell); its own far
    # field beyond that is < 1e-10 eV/Å
    ref = _forces(scene, cutoff=15000.0, cutoff_mode="truncate")
    err = np.linalg.norm(_forces(scene, cutoff=cutoff, cutoff_mode=mode) - ref, axis=1)
    density = len(scene) / abs(np.linalg.det(scene.cell.array[:2, :2]))
    bound = far_field_bound(POT, Cutoff(cutoff, mode), density, 2)
    assert err.max() <= bound
    assert err.max() >= 0.01 * bound  # (the bound sums without cancellation)


@pytest.mark.parametrize("dim,tol", [(2, 1e-6), (2, 1e-7), (3, 1e-6)])
def test_auto_cutoff_is_the_smallest_whole_nm_within_the_tolerance(dim, tol):
    rho = 0.3 / particle_measure(R, dim)
    rc = auto_cutoff(POT, rho, dim, tol)
    assert rc % 10.0 == 0.0
    assert far_field_bound(POT, Cutoff(rc), rho, dim) <= tol
    assert far_field_bound(POT, Cutoff(rc - 10.0), rho, dim) > tol


def test_a_denser_scene_or_a_tighter_tolerance_gets_a_longer_cutoff():
    rho = 0.3 / particle_measure(R, 2)
    base = auto_cutoff(POT, rho, 2, 1e-6)
    assert auto_cutoff(POT, 1.3 * rho, 2, 1e-6) > base
    assert auto_cutoff(POT, rho, 2, 1e-7) > base


def test_the_calculator_resolves_auto_per_scene_and_computes_as_with_that_number(scene):
    calc = CompositeCalculator()
    assert calc.parameters["cutoff"] == "auto"
    rc = calc.cutoff_for(scene)
    assert 3500.0 < rc < 4500.0
    a = scene.copy()
    a.calc = calc
    same = _forces(scene, cutoff=rc)
    assert np.array_equal(a.get_forces(), same)
    # a deformation at constant area keeps it, through rounding
    lam = 1.37
    b = scene.copy()
    b.set_cell(np.diag([lam, 1 / lam, 1.0]) @ b.cell.array, scale_atoms=True)
    assert calc.cutoff_for(b) == rc
    # a dilution (a larger cell, the same particles) shortens it
    c = scene.copy()
    c.set_cell(1.2 * c.cell.array, scale_atoms=True)
    assert calc.cutoff_for(c) < rc


def test_one_calculator_on_a_sparser_scene_uses_that_scenes_cutoff(scene):
    calc = CompositeCalculator()
    a = scene.copy()
    a.calc = calc
    a.get_forces()
    b = composite([(25, 15), (25, 5)], radius=R, fraction=0.22, seed=1)
    b.calc = calc
    rc = calc.cutoff_for(b)
    assert rc < calc.cutoff_for(a)
    assert np.array_equal(b.get_forces(), _forces(b, cutoff=rc))


def test_the_case_resolves_the_cutoff_its_structure_resolves():
    from ase_vdwcomposite.experiments.runs import StrainCase
    for fraction in (0.22, 0.38):
        case = StrainCase(fraction)
        atoms = composite([(25, 15), (25, 5)], radius=R, fraction=fraction, seed=2)
        assert case.cutoff_value() == CompositeCalculator(**case.calculator).cutoff_for(atoms)


def test_bad_auto_settings_are_refused_naming_them(scene):
    with pytest.raises(ValueError, match="far_field_tol"):
        CompositeCalculator(far_field_tol=0.0)
    with pytest.raises(ValueError, match="'auto'"):
        CompositeCalculator(cutoff="long")
    from ase import Atoms
    a = Atoms("C2", positions=[[0, 0, 0], [2 * R + 50.0, 0, 0]], tags=[0, 1])  # no cell
    a.calc = CompositeCalculator()
    with pytest.raises(ValueError, match="auto.*give the cutoff in Å"):
        a.get_potential_energy()
    a.calc = CompositeCalculator(cutoff=4000.0)  # a number needs no density
    assert np.isfinite(a.get_potential_energy())


def test_model_paper_on_the_command_line_is_the_papers_cutoff_and_refuses_another():
    from ase_vdwcomposite.cli import parser as build_parser
    from ase_vdwcomposite.cli.paper import experiment_from_args

    parser = build_parser()
    args = parser.parse_args(["paper", "strain", "--model", "paper", "-q"])
    case = experiment_from_args(args, "strain").cases()[0]
    assert (case.cutoff, case.cutoff_mode) == (units.PAPER_CUTOFF, "truncate")
    assert "cutoff 800 nm (truncate)" in case.describe()
    args = parser.parse_args(["paper", "strain", "-q"])
    case = experiment_from_args(args, "strain").cases()[0]
    assert case.cutoff == "auto" and "auto" in case.describe()
    args = parser.parse_args(["paper", "strain", "--model", "paper", "--cutoff", "4000", "-q"])
    with pytest.raises(ValueError, match="--model paper.*--cutoff"):
        experiment_from_args(args, "strain")
