"""CompositeCalculator: derivatives by finite differences, invariances, caching, bad input."""
from functools import partial

import numpy as np
import pytest
from ase import Atoms
from conftest import random_scene, skewed

from ase_vdwcomposite import AggregateError, CompositeCalculator, GeometryError, OverlapError
from ase_vdwcomposite.build import random_composite
from ase_vdwcomposite.testing import numerical_forces, numerical_hessian, numerical_stress

# Small but dense scenes with a short cutoff, so that near-contact pairs, the well and the
# switching zone are all exercised.
KW = dict(cutoff=2500.0, cutoff_mode="smooth")
scene = partial(random_scene, min_gap=1.0)  # scene(dim, seed=...)


@pytest.mark.parametrize("dim", [2, 3])
def test_triclinic_description_of_the_same_lattice(dim):
    atoms = scene(dim, seed=9)
    atoms.calc = CompositeCalculator(**KW)
    tri = skewed(atoms)
    tri.calc = CompositeCalculator(**KW)
    assert tri.get_potential_energy() == pytest.approx(atoms.get_potential_energy(), rel=1e-12)
    assert np.abs(tri.get_forces() - atoms.get_forces()).max() \
        < 1e-12 * np.abs(atoms.get_forces()).max()
    assert np.abs(tri.get_stress() - atoms.get_stress()).max() \
        < 1e-11 * np.abs(atoms.get_stress()).max()


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("tri", [False, True])
def test_forces_are_minus_energy_gradient(dim, tri):
    atoms = scene(dim)
    if tri:
        atoms = skewed(atoms)
    calc = CompositeCalculator(**KW)
    atoms.calc = calc
    f = atoms.get_forces()
    idx = list(range(0, len(atoms), 3))
    fd = numerical_forces(atoms, calc, idx, d=1e-3, dims=dim)
    scale = np.abs(f).max()
    assert scale > 1e-4
    assert np.abs(f[idx, :dim] - fd[:, :dim]).max() < 1e-6 * scale
    if dim == 2:
        assert np.all(f[:, 2] == 0.0)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("mode", ["truncate", "shift", "smooth"])
def test_stress_is_strain_derivative(dim, mode):
    atoms = skewed(scene(dim, seed=1))
    calc = CompositeCalculator(cutoff=2500.0, cutoff_mode=mode)
    atoms.calc = calc
    s = atoms.get_stress()
    comps = [0, 1, 5] if dim == 2 else range(6)
    fd = numerical_stress(atoms, calc, d=1e-7, components=comps)
    assert np.abs(s).max() > 0
    assert np.abs(s[list(comps)] - fd[list(comps)]).max() < 1e-5 * np.abs(s).max()
    if dim == 2:
        assert np.all(s[[2, 3, 4]] == 0.0)
        assert atoms.get_volume() == pytest.approx(
            abs(np.linalg.det(atoms.cell[:2, :2])) * atoms.cell[2, 2])


@pytest.mark.parametrize("dim", [2, 3])
def test_hessian_symmetric_and_equal_to_force_differences(dim):
    atoms = scene(dim, seed=2)
    calc = CompositeCalculator(**KW)
    atoms.calc = calc
    H = calc.get_property("hessian", atoms)
    assert H.shape == (3 * len(atoms),) * 2 and H.blocksize == (3, 3)
    Hd = H.toarray()
    assert np.abs(Hd - Hd.T).max() <= 1e-12 * np.abs(Hd).max()
    idx = [0, 5, len(atoms) - 1]
    fd = numerical_hessian(atoms, calc, idx, d=1e-4)
    cols = [3 * i + k for i in idx for k in range(3)]
    ks = [c for c in range(len(cols)) if cols[c] % 3 < dim]
    rows = [r for r in range(3 * len(atoms)) if r % 3 < dim]
    err = np.abs(Hd[np.ix_(rows, [cols[c] for c in ks])] - fd[np.ix_(rows, ks)]).max()
    assert err < 1e-5 * np.abs(Hd).max()
    # translation invariance: every row sums to zero over atoms
    assert np.abs(Hd.reshape(len(atoms), 3, len(atoms), 3).sum(axis=2)).max() \
        < 1e-10 * np.abs(Hd).max()
    if dim == 2:
        assert not Hd[2::3].any() and not Hd[:, 2::3].any()


def test_hessian_in_several_images():
    # a cell smaller than the cutoff: pairs appear in several images and with own images
    atoms = random_composite([3, 2, 1], lengths=[3600.0, 3300.0], seed=5, min_gap=1.0)
    calc = CompositeCalculator(cutoff=5000.0)
    atoms.calc = calc
    f = atoms.get_forces()
    fd = numerical_forces(atoms, calc, range(len(atoms)), dims=2)
    assert np.abs(f[:, :2] - fd[:, :2]).max() < 1e-6 * np.abs(f).max()
    Hd = calc.get_property("hessian", atoms).toarray()
    fdh = numerical_hessian(atoms, calc, [0], d=1e-4)
    assert np.abs(Hd[:, :2] - fdh[:, :2])[np.arange(3 * len(atoms)) % 3 < 2].max() \
        < 1e-5 * np.abs(Hd).max()


def test_translation_and_wrapping_invariance():
    atoms = scene(2, seed=3)
    atoms.calc = CompositeCalculator(**KW)
    e0, f0, s0 = atoms.get_potential_energy(), atoms.get_forces(), atoms.get_stress()
    moved = atoms.copy()
    moved.translate([1234.5, -777.0, 0.0])
    moved.wrap()  # aggregates now straddle the periodic boundaries
    moved.calc = CompositeCalculator(**KW)
    assert moved.get_potential_energy() == pytest.approx(e0, rel=1e-12)
    assert np.abs(moved.get_forces() - f0).max() < 1e-12 * np.abs(f0).max()
    assert np.abs(moved.get_stress() - s0).max() < 1e-11 * np.abs(s0).max()
    # one periodic image further away: nothing changes either
    moved.positions[moved.get_tags() == 2] += moved.cell[0]
    assert moved.get_potential_energy() == pytest.approx(e0, rel=1e-12)


def test_rotation_invariance_3d():
    atoms = scene(3, seed=4)
    atoms.pbc = False
    atoms.calc = CompositeCalculator(**KW)
    e0 = atoms.get_potential_energy()
    atoms.rotate(37.0, (1, 2, 3), center="COM")
    assert atoms.get_potential_energy() == pytest.approx(e0, rel=1e-12)


def test_only_inter_aggregate_pairs_and_energy_terms():
    # two touching dimers: only the two pairs across aggregates count
    R = 500.0
    pos = np.array([[0, 0, 0], [2 * R, 0, 0], [0, 2 * R + 5.0, 0], [2 * R, 2 * R + 5.0, 0]])
    atoms = Atoms("C4", positions=pos, cell=[10000, 10000, 1000], pbc=(1, 1, 0), tags=[0, 0, 1, 1])
    calc = CompositeCalculator(cutoff=2000.0, cutoff_mode="truncate")
    atoms.calc = calc
    pot = calc.terms[0].potential
    d2 = np.hypot(2 * R, 2 * R + 5.0)
    assert atoms.get_potential_energy() == pytest.approx(2 * pot.energy(2 * R + 5.0)
                                                         + 2 * pot.energy(d2), rel=1e-13)
    assert calc.get_energy_terms() == {"vdw": atoms.get_potential_energy()}
    assert calc.get_property("free_energy", atoms) == atoms.get_potential_energy()


def test_cache_notices_tags_and_parameters():
    atoms = scene(2, seed=6)
    calc = CompositeCalculator(**KW)
    atoms.calc = calc
    e0 = atoms.get_potential_energy()
    tags = atoms.get_tags()
    atoms.set_tags(np.where(tags == 1, 0, tags))  # merge two aggregates: AggregateError
    with pytest.raises(AggregateError):
        atoms.get_potential_energy()
    atoms.set_tags(tags)
    assert atoms.get_potential_energy() == e0
    calc.parameters["hamaker"] *= 2  # edited in place, not through set()
    assert atoms.get_potential_energy() == pytest.approx(2 * e0, rel=1e-12)
    calc.set(hamaker=calc.parameters["hamaker"] / 4)
    assert atoms.get_potential_energy() == pytest.approx(0.5 * e0, rel=1e-12)


def test_overlap_error_names_atoms_and_gap():
    atoms = scene(2, seed=7)
    tags = atoms.get_tags()
    a = int(np.flatnonzero(tags == 0)[0])
    b = int(np.flatnonzero(tags == 1)[0])
    atoms.positions[tags == 1] += atoms.positions[a] - atoms.positions[b] + [999.0, 0, 0]
    atoms.calc = CompositeCalculator(**KW)
    with pytest.raises(OverlapError) as err:
        atoms.get_potential_energy()
    assert {err.value.i, err.value.j} >= {a, b} or err.value.gap < 0
    assert err.value.gap <= -1.0 + 1e-9
    assert f"atoms {err.value.i} and {err.value.j}" in str(err.value)
    assert "overlap" in str(err.value)


@pytest.mark.parametrize("kw, exc, match", [
    (dict(radius=-500.0), ValueError, "radius must be a positive"),
    (dict(radius=0.0), ValueError, "radius must be a positive"),
    (dict(cutoff=900.0), ValueError, "must exceed the contact distance"),
    (dict(hamakr=1.0), TypeError, "unknown parameter 'hamakr'; did you mean 'hamaker'"),
    (dict(cutoff_mode="lammps"), ValueError, "unknown cutoff mode"),
])
def test_bad_parameters(kw, exc, match):
    with pytest.raises(exc, match=match):
        CompositeCalculator(**kw)
    calc = CompositeCalculator()
    with pytest.raises(exc, match=match):
        calc.set(**kw)


def _nan_position(atoms):
    atoms.positions[4, 1] = np.nan


def _zero_cell_vector(atoms):
    atoms.cell[1] = 0.0


def _untagged(atoms):
    atoms.set_tags(0)


@pytest.mark.parametrize("spoil, exc, match", [
    (_nan_position, GeometryError, "atom 4 has a non-finite position"),
    (_zero_cell_vector, GeometryError, "cell vector 1 has zero length"),
    (_untagged, AggregateError, r"tag 0: atom \d+ is not in contact with the others: its "
                                r"nearest member is atom \d+ at [\d.]+ Å"),
])
def test_bad_atoms_give_errors_naming_the_culprit(spoil, exc, match):
    atoms = scene(2)
    spoil(atoms)
    atoms.calc = CompositeCalculator(**KW)
    with pytest.raises(exc, match=match):
        atoms.get_potential_energy()


def test_2d_stress_needs_third_cell_vector():
    atoms = scene(2)
    atoms.cell[2] = 0.0
    atoms.calc = CompositeCalculator(**KW)
    atoms.get_forces()  # energy and forces need no volume
    with pytest.raises(GeometryError, match="third cell vector"):
        atoms.get_stress()


def test_2d_scene_out_of_plane_is_computed_in_3d():
    atoms = scene(2, seed=8)
    calc = CompositeCalculator(**KW)
    atoms.calc = calc
    e2 = atoms.get_potential_energy()
    atoms.positions[:, 2] += 1e-9  # no longer a 2D scene, but the same physics
    assert atoms.get_potential_energy() == pytest.approx(e2, rel=1e-12)


def test_a_held_hessian_is_not_changed_by_the_next_one():
    atoms = scene(2, seed=10)
    calc = CompositeCalculator(**KW)
    atoms.calc = calc
    held = calc.get_property("hessian", atoms)
    H1 = held.toarray()
    atoms.positions[0, 0] += 50.0
    H2 = calc.get_property("hessian", atoms)
    assert np.array_equal(held.toarray(), H1) and not np.array_equal(H2.toarray(), H1)


def test_parameters_edited_in_place_without_atoms_argument():
    atoms = scene(2, seed=11)
    calc = CompositeCalculator(**KW)
    atoms.calc = calc
    e0 = atoms.get_potential_energy()
    calc.parameters["hamaker"] *= 3
    assert calc.get_potential_energy() == pytest.approx(3 * e0, rel=1e-12)  # no atoms given
    calc.parameters["cutoff"] = 3000.0  # the public terms follow an in-place edit too
    assert [t.cutoff.cutoff for t in calc.terms if t.name == "vdw"] == [3000.0]


def test_builder_never_overlaps_an_aggregate_with_its_own_image():
    built = 0
    for seed in range(8):  # seeds 1, 3, 4 place a chain that could wrap onto its own image
        try:
            atoms = random_composite([12], lengths=[4200.0, 4200.0], seed=seed)
        except RuntimeError as err:  # a chain too long for this cell: said so, not built
            assert "found no free place" in str(err)
            continue
        built += 1
        atoms.calc = CompositeCalculator(cutoff=2000.0)
        assert np.isfinite(atoms.get_potential_energy())
    assert built >= 2
    with pytest.raises(ValueError, match="aggregate 1 has size 0"):
        random_composite([3, 0], lengths=[9000.0, 9000.0])


def test_check_state_names_what_changed():
    atoms = scene(2, seed=12)
    calc = CompositeCalculator(**KW)
    atoms.calc = calc
    atoms.get_potential_energy()
    assert calc.check_state(atoms) == []
    changed = atoms.copy()
    changed.positions[3, 0] += 1e-12
    changed.set_initial_charges(np.ones(len(atoms)))
    changed.cell[2, 2] += 1.0
    changed.set_tags(changed.get_tags()[::-1])
    assert set(calc.check_state(changed)) == {"positions", "initial_charges", "cell", "tags"}


def test_radius_follows_info_and_a_disagreeing_parameter_is_refused():
    """One source of truth: the structure's info['radius'] (what the builders write)."""
    small = random_composite([3, 3, 2], radius=300.0, area_fraction=0.3, seed=2, min_gap=1.0)
    assert small.info["radius"] == 300.0
    small.calc = CompositeCalculator(**KW)
    e = small.get_potential_energy()
    small.calc = CompositeCalculator(radius=300.0, **KW)
    assert small.get_potential_energy() == e  # the same as saying it
    assert small.calc.radius_for(small) == 300.0
    small.calc = CompositeCalculator(radius=500.0, **KW)  # the old default: silently wrong
    with pytest.raises(ValueError, match=r"radius=500.0 Å\) disagrees with atoms.info"):
        small.get_potential_energy()
    bare = small.copy()
    del bare.info["radius"]
    bare.calc = CompositeCalculator(**KW)
    assert bare.calc.radius_for(bare) == 500.0  # no info: the paper's 50 nm
    calc = CompositeCalculator(**KW)
    small.calc = calc
    small.get_potential_energy()
    small.info["radius"] = 310.0  # not an array: the cache must notice it anyway
    with pytest.raises(AggregateError, match="not in contact"):  # 600 Å apart, not 620 Å
        small.get_potential_energy()


def test_the_calculators_copy_of_the_atoms_is_its_own():
    """The calculator keeps its own copy of what it computed (no constraints): later in-place
    edits of the user's positions, cell, pbc or info are changes, also for arrays large enough
    to be compared word by word (> 4 kB), to the last bit."""
    from ase_vdwcomposite import RigidAggregates
    atoms = random_composite([3] * 80, area_fraction=0.2, seed=3, min_gap=1.0)  # 240 atoms
    assert atoms.positions.nbytes > 4096
    RigidAggregates.attach(atoms)
    calc = CompositeCalculator(**KW)
    atoms.calc = calc
    atoms.get_potential_energy()
    assert calc.atoms is not atoms and calc.atoms.constraints == [] and calc.atoms.calc is None
    assert calc.check_state(atoms) == []
    edits = {
        "positions": lambda a: a.positions.__setitem__((-1, 1), np.nextafter(a.positions[-1, 1],
                                                                             np.inf)),
        "cell": lambda a: a.cell.__setitem__((0, 0), a.cell[0, 0] + 1.0),
        "pbc": lambda a: a.pbc.__setitem__(0, False),
        "tags": lambda a: a.arrays["tags"].__setitem__(-1, 999),
        "radius": lambda a: a.info.__setitem__("radius", 400.0),
    }
    for name, edit in edits.items():
        edited = atoms.copy()
        edited.calc = fresh = CompositeCalculator(**KW)
        edited.get_potential_energy()
        edit(edited)
        assert name in fresh.check_state(edited), name


def test_equal_arrays_compares_bits():
    from ase_vdwcomposite.geometry import equal_arrays
    big = np.linspace(0.0, 1.0, 1001)  # 8008 bytes: compared as 64-bit words
    odd = np.zeros(5001, dtype=np.int8)  # not a whole number of words: bytes
    for a in (big, odd):
        b = a.copy()
        assert equal_arrays(a, b)
        b[-1] += 1
        assert not equal_arrays(a, b)
    nan = np.full(1000, np.nan)
    assert equal_arrays(nan, nan.copy())  # the same bits, as ASE's cache means it
    assert not equal_arrays(big, big.astype(np.float32))
    assert not equal_arrays(big, big[:-1])
    assert equal_arrays(None, None) and not equal_arrays(big, None)
    assert equal_arrays(big[::2], big[::2].copy())  # strided: compared by bytes


@pytest.mark.parametrize("cutoff", [2500.0, "auto"])
def test_the_terms_are_built_once_for_the_atoms_and_again_only_when_a_parameter_changes(
        cutoff, monkeypatch):
    """A calculator builds its van der Waals term (and neighbour list) for the first atoms it
    evaluates, not before; it keeps it while radius and cutoff stay, and builds a new one for
    new parameters (set, or an in-place edit), with the energy of a fresh calculator."""
    import ase_vdwcomposite.calculators.composite as composite

    built = []

    class Counted(composite.VdWTerm):
        def __init__(self, *args, **kw):
            built.append(args[1].cutoff)
            super().__init__(*args, **kw)

    monkeypatch.setattr(composite, "VdWTerm", Counted)
    atoms = scene(2, seed=6)
    calc = CompositeCalculator(cutoff=cutoff)
    assert built == []
    atoms.calc = calc
    e0 = atoms.get_potential_energy()
    first = calc.terms_for(atoms)[0]
    atoms.positions[atoms.get_tags() == 0] += [5.0, 0.0, 0.0]
    atoms.get_forces()
    assert len(built) == 1 and calc.terms_for(atoms)[0] is first
    atoms.positions[atoms.get_tags() == 0] -= [5.0, 0.0, 0.0]
    assert atoms.get_potential_energy() == e0
    calc.set(hamaker=2 * calc.parameters["hamaker"])
    e1 = atoms.get_potential_energy()
    assert len(built) == 2 and calc.terms_for(atoms)[0] is not first
    fresh = CompositeCalculator(cutoff=cutoff, hamaker=calc.parameters["hamaker"])
    assert e1 == fresh.get_potential_energy(atoms.copy())
    if cutoff != "auto":  # (the auto cutoff follows the Hamaker constant)
        assert e1 == pytest.approx(2 * e0, rel=1e-12)
    calc.parameters["hamaker"] /= 2  # in place
    assert atoms.get_potential_energy() == e0 and len(built) == 4
