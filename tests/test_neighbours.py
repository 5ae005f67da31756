"""Neighbour list: cross-check against ase.neighborlist, images, exclusions, skin."""
import numpy as np
import pytest
from ase import Atoms
from ase.neighborlist import neighbor_list

from ase_vdwcomposite import AggregateError, GeometryError, NeighbourList
from ase_vdwcomposite.build import random_composite
from ase_vdwcomposite.neighbours import aggregate_images


def half(i, j, S):
    """ASE-style pair list → set of (i, j, S) with each unordered pair once."""
    out = set()
    for a, b, s in zip(i, j, S):
        s = tuple(int(x) for x in s)
        if a < b or (a == b and s > (0,) * len(s)):
            out.add((int(a), int(b), s))
    return out


CASES = {
    "3D orthorhombic": (3, np.diag([10.0, 12, 14]), (1, 1, 1), 3.0),
    "3D triclinic, rc > half cell": (3, [[10, 0, 0], [3, 9, 0], [1, 2, 8]], (1, 1, 1), 7.0),
    "3D triclinic, mixed pbc, many images": (3, [[10, 0, 0], [3, 9, 0], [1, 2, 8]], (1, 0, 1),
                                             12.0),
    "3D open": (3, np.diag([5.0, 5, 5]), (0, 0, 0), 2.0),
    "2D skewed, rc > cell": (2, [[10, 0, 0], [4, 9, 0], [0, 0, 1]], (1, 1, 0), 11.0),
    "2D orthorhombic": (2, np.diag([20.0, 15.0, 1.0]), (1, 1, 0), 4.0),
}


@pytest.mark.parametrize("name", CASES)
def test_matches_ase_neighbor_list(name):
    d, cell, pbc, rc = CASES[name]
    rng = np.random.default_rng(1)
    n = 40
    cell = np.array(cell, float)
    pos = rng.random((n, 3)) @ cell + rng.normal(size=(n, 3)) * 2  # not wrapped
    if d == 2:
        pos[:, 2] = 0
    atoms = Atoms(f"H{n}", positions=pos, cell=cell, pbc=pbc)
    ref = {(a, b, s[:d]) for a, b, s in half(*neighbor_list("ijS", atoms, rc))}
    for skin in (0.0, 0.7):
        nl = NeighbourList(rc - skin, skin, contact=1e-3)
        nl.update(pos[:, :d], cell[:d, :d], np.array(pbc, bool)[:d], np.arange(n))
        assert half(nl.i_p, nl.j_p, nl.S_p) == ref
        # offsets and CSR layout are consistent
        D = pos[nl.j_p, :d] + nl.offset_pc - pos[nl.i_p, :d]
        assert np.all(np.einsum("ij,ij->i", D, D) < rc**2)
        assert np.all(np.diff(nl.i_p) >= 0)
        assert np.array_equal(np.repeat(np.arange(n), np.diff(nl.indptr_n)), nl.i_p)


def test_intra_aggregate_pairs_excluded_also_across_boundary():
    atoms = random_composite([6] * 12, area_fraction=0.2, seed=4)
    atoms.wrap()  # aggregates straddle the boundaries
    pos, cell = atoms.positions[:, :2], atoms.cell[:2, :2]
    tags = atoms.get_tags()
    nl = NeighbourList(3000.0, 0.0, contact=1000.0)
    nl.update(pos, cell, np.array([True, True]), tags)
    ref = half(*neighbor_list("ijS", atoms, 3000.0))
    kept = {p for p in ref if tags[p[0]] != tags[p[1]]}
    intra = {p for p in ref if tags[p[0]] == tags[p[1]]}
    ours = half(nl.i_p, nl.j_p, nl.S_p)
    assert {(a, b, s + (0,)) for a, b, s in ours} == kept
    assert intra  # the test does exercise exclusions, some across the boundary
    assert any(any(p[2]) for p in intra)


def test_aggregate_interacts_with_its_own_image():
    # a 3-particle rod in a cell barely longer than it: the rod's ends meet their images
    R = 500.0
    pos = np.array([[0.0, 0, 0], [1000.0, 0, 0], [2000.0, 0, 0]])
    cell = np.diag([3000.5, 9000.0, 1000.0])
    nl = NeighbourList(1500.0, 0.0, contact=2 * R)
    nl.update(pos[:, :2], cell[:2, :2], np.array([True, True]), np.zeros(3, int))
    pairs = half(nl.i_p, nl.j_p, nl.S_p)
    assert pairs == {(0, 2, (-1, 0))}  # atom 2 and the image of atom 0, 1000.5 Å apart


def test_aggregate_longer_than_half_the_cell():
    R = 500.0
    n = 7  # a straight chain of length 6000 Å in a 8000 Å cell
    pos = np.column_stack([np.arange(n) * 2 * R + 7000.0, np.zeros(n)])
    cell = np.diag([8000.0, 8000.0])
    images = aggregate_images(pos, cell, np.array([True, True]), np.zeros(n, int), 2 * R)
    unwrapped = pos + images @ cell
    assert np.allclose(np.diff(unwrapped[:, 0]), 2 * R)
    nl = NeighbourList(2500.0, 0.0, contact=2 * R)
    wrapped = pos % 8000.0
    nl.update(wrapped, cell, np.array([True, True]), np.zeros(n, int))
    D = wrapped[nl.j_p] + nl.offset_pc - wrapped[nl.i_p]
    # only the chain's two ends meet, across the 2000 Å gap; nothing inside the chain
    assert nl.npairs == 1 and np.allclose(np.linalg.norm(D, axis=1), 2000.0)
    assert {nl.i_p[0], nl.j_p[0]} == {0, n - 1}


def test_disconnected_aggregate_is_an_error_naming_the_tag():
    atoms = random_composite([3, 3], lengths=[20000.0, 20000.0], seed=2)
    tags = atoms.get_tags()
    tags[:] = 0  # forgot to tag the aggregates
    with pytest.raises(AggregateError, match=r"tag 0: atom 3 is not in contact.*\[0, 1, 2, 3"):
        aggregate_images(atoms.positions[:, :2], atoms.cell[:2, :2], np.array([True, True]),
                         tags, 1000.0)


def test_skin_controls_rebuilds():
    atoms = random_composite([5] * 10, area_fraction=0.2, seed=3)
    pos, cell, pbc, tags = atoms.positions[:, :2], atoms.cell[:2, :2], [True, True], \
        atoms.get_tags()
    nl = NeighbourList(3000.0, 100.0, contact=1000.0)
    assert nl.update(pos, cell, pbc, tags) and nl.builds == 1
    moved = pos.copy()
    moved[tags == 3] += [30.0, 30.0]  # 42 Å < skin/2
    assert not nl.update(moved, cell, pbc, tags)
    moved[tags == 3] += [15.0, 0.0]  # 54 Å > skin/2
    assert nl.update(moved, cell, pbc, tags) and nl.builds == 2
    assert nl.update(moved, cell * 1.01, pbc, tags)  # cell changed
    tags2 = tags.copy()
    tags2[0] = 99
    with pytest.raises(AggregateError):  # aggregate 0 lost a member: still validated
        nl.update(moved, cell * 1.01, pbc, tags2)


def test_zero_length_periodic_cell_vector():
    with pytest.raises(GeometryError, match="cell vector 1 has zero length"):
        NeighbourList(10.0, 0.0, contact=1.0).update(
            np.zeros((2, 2)), np.array([[10.0, 0], [0, 0]]), np.array([True, True]),
            np.arange(2))


def test_aggregate_touching_its_own_image_is_an_error():
    # a 3-particle chain whose end meets the image of its start (review repro): before, the
    # overlap was taken for a contact and the energy came out as 1e26 eV
    e = 4e-7
    pos = np.array([[0.0, 0.0], [1000 * (1 + e), 0.0], [2000 * (1 + e), 0.0]])
    for lx in (2500.0, 3000 * (1 + e)):
        with pytest.raises(AggregateError, match="own periodic image"):
            aggregate_images(pos, np.diag([lx, 5000.0]), np.array([True, True]),
                             np.zeros(3, int), 1000.0)


def test_overlap_inside_one_aggregate_is_an_error():
    a = np.radians(150.0)  # atom 2 touches atom 1 but sits 518 Å from atom 0
    pos = np.array([[0.0, 0.0], [1000.0, 0.0], [1000 + 1000 * np.cos(a), 1000 * np.sin(a)]])
    with pytest.raises(AggregateError, match="atoms 0 and 2 overlap|atoms 2 and 0 overlap"):
        aggregate_images(pos, np.diag([9000.0, 9000.0]), np.array([True, True]),
                         np.zeros(3, int), 1000.0)


def test_single_particle_in_a_skewed_cell_is_accepted():
    # nearest image 2088 Å away although only 1680 Å lie between lattice planes
    cell = np.array([[2100.0, 0.0], [1500.0, 2000.0]])
    images = aggregate_images(np.zeros((1, 2)), cell, np.array([True, True]), np.zeros(1, int),
                              1000.0)
    assert images.shape == (1, 2)


def test_far_out_along_an_open_axis():
    pos = np.array([[0.0, 0.0, 0.0], [5000.0, 0.0, 1e25]])
    nl = NeighbourList(3000.0, 10.0, contact=1000.0)
    nl.update(pos, np.diag([9000.0, 9000.0, 1.0]), np.array([True, True, False]), np.arange(2))
    assert nl.npairs == 0
