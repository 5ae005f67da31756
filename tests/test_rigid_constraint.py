"""RigidAggregates: ASE's constraint protocol, optimisers keep aggregates rigid."""
from functools import partial

import numpy as np
import pytest
from ase import Atoms
from ase.optimize import BFGS, FIRE
from conftest import intra_distances, random_scene

from ase_vdwcomposite import AggregateError, CompositeCalculator, RigidAggregates

R = 500.0
# scene(dim, seed=1, sizes=(5, 3, 1, 4)): random aggregates wrapped into the cell, straddling
# its boundaries
scene = partial(random_scene, seed=1, sizes=(5, 3, 1, 4), min_gap=6.0, wrap=True)


@pytest.mark.parametrize("dim", [2, 3])
def test_adjust_positions_gives_rigid_motion_closest_to_the_request(dim):
    atoms = scene(dim)
    con = RigidAggregates.attach(atoms)
    ref = intra_distances(atoms)
    rng = np.random.default_rng(0)
    old = atoms.get_positions()
    move = rng.normal(scale=50.0, size=old.shape)
    atoms.set_positions(old + move)
    new = atoms.get_positions()
    assert np.abs(intra_distances(atoms) - ref).max() < 1e-8
    if dim == 2:
        assert not new[:, 2].any()
    # a rigid move is kept as it is
    atoms.set_positions(new + [300.0, -200.0, 0.0])
    assert np.abs(atoms.get_positions() - new - [300.0, -200.0, 0.0]).max() < 1e-9
    assert "aggregates" in repr(con)


@pytest.mark.parametrize("dim", [2, 3])
def test_forces_projected_onto_rigid_modes_keep_force_and_torque(dim):
    atoms = scene(dim)
    con = RigidAggregates(atoms)
    atoms.calc = CompositeCalculator(cutoff=3000.0)
    raw = atoms.get_forces(apply_constraint=False)
    f = raw.copy()
    con.adjust_forces(atoms, f)
    arms = con.arms(atoms)
    b = con.bodies
    for x, y in zip(b.generalised_forces(f[:, :dim], arms), b.generalised_forces(raw[:, :dim],
                                                                                  arms)):
        assert np.allclose(x, y, atol=1e-12 * np.abs(raw).max() * 1e4)
    g = f.copy()
    con.adjust_forces(atoms, g)
    assert np.allclose(g, f, atol=1e-14)


@pytest.mark.parametrize("dim", [2, 3])
def test_removed_degrees_of_freedom(dim):
    atoms = scene(dim, sizes=(5, 2, 1))
    con = RigidAggregates(atoms)
    kept = {2: 3 + 3 + 2, 3: 6 + 5 + 3}[dim]
    assert con.get_removed_dof(atoms) == 3 * len(atoms) - kept


@pytest.mark.parametrize("opt", [FIRE, BFGS])
@pytest.mark.parametrize("dim", [2, 3])
def test_ase_optimisers_relax_and_keep_aggregates_rigid(opt, dim):
    # two trimers 3 Å apart straddling the periodic boundary, a single particle nearby
    pos = np.array([[-600, 0, 0], [400, 0, 0], [400, 1000, 0],
                    [1403, 0, 0], [2403, 0, 0], [2403, -1000, 0], [-1603, 0, 0]], float)
    if dim == 3:
        pos[:, 2] = [0, 0, 300, 0, 0, -400, 0]
    pos[:, 0] += 2550.0
    atoms = Atoms("C7", positions=pos, cell=[8000, 8000, 8000], tags=[0, 0, 0, 1, 1, 1, 2],
                  pbc=(True, True, dim == 3))
    if dim == 3:
        atoms.positions[:, 2] -= 0  # distances: make the trimers touch exactly
    atoms.info["radius"] = R
    if dim == 3:  # the z offsets above break contacts: rebuild touching trimers in 3D
        v = np.array([0.0, 600.0, 800.0])
        atoms.positions[2] = atoms.positions[1] + v
        atoms.positions[5] = atoms.positions[4] - v
    atoms.wrap()
    RigidAggregates.attach(atoms)
    ref = intra_distances(atoms)
    atoms.calc = CompositeCalculator(cutoff=3000.0)
    e0 = atoms.get_potential_energy()
    o = opt(atoms, logfile=None, maxstep=0.2)
    o.run(fmax=1e-3, steps=2000)
    assert np.sqrt((atoms.get_forces() ** 2).sum(axis=1)).max() < 1e-3
    assert atoms.get_potential_energy() < e0 - 1.0  # moved into the well (≈ −11 eV per pair)
    assert np.abs(intra_distances(atoms) - ref).max() < 1e-8
    if dim == 2:
        assert not atoms.positions[:, 2].any()


def test_wrapping_between_calls_is_followed():
    atoms = scene(2)
    RigidAggregates.attach(atoms)
    ref = intra_distances(atoms)
    atoms.positions += [1234.0, 777.0, 0.0]
    atoms.wrap()  # bypasses constraints, re-images particles
    atoms.set_positions(atoms.positions + 1.0)
    assert np.abs(intra_distances(atoms) - ref).max() < 1e-8


def test_distortion_behind_the_constraint_is_an_error_naming_the_aggregate():
    atoms = scene(2)
    RigidAggregates.attach(atoms)
    atoms.positions[0] += [0.0, 50.0, 0.0]  # bypasses the constraint: aggregate 0 distorted
    with pytest.raises(AggregateError, match="aggregate with tag 0|aggregate 0"):
        atoms.set_positions(atoms.positions)


@pytest.mark.parametrize("dim", [2, 3])
def test_set_cell_moves_centres_affinely_and_keeps_shapes(dim):
    atoms = scene(dim)
    con = RigidAggregates.attach(atoms)
    ref = intra_distances(atoms)
    centres = con.bodies.centres(con._unwrapped(atoms))
    cell = atoms.cell.array.copy()
    new = cell.copy()
    new[0] *= 1.5
    new[1] /= 1.5
    con.set_cell(atoms, new)
    assert np.allclose(atoms.cell.array, new)
    assert np.abs(intra_distances(atoms) - ref).max() < 1e-8
    after = con.bodies.centres(con._unwrapped(atoms))
    d = atoms.info["dimension"]
    frac0 = centres @ np.linalg.inv(cell[:d, :d])
    frac1 = after @ np.linalg.inv(new[:d, :d])
    assert np.allclose(frac0, frac1, atol=1e-12)


def test_index_shuffle_copy_repeat_and_no_todict():
    atoms = scene(3)
    con = RigidAggregates.attach(atoms)
    sub = atoms[[4, 0, 1, 2]]
    assert isinstance(sub.constraints[0], RigidAggregates)
    ref = intra_distances(sub)
    sub.set_positions(sub.positions + np.random.default_rng(3).normal(size=(4, 3)))
    assert np.abs(intra_distances(sub) - ref).max() < 1e-8
    c2 = con.copy()
    assert c2.bodies.natoms == len(atoms) and c2 is not con
    assert not hasattr(con, "todict")
    with pytest.raises(AttributeError, match="RigidAggregates.attach"):
        con.todict()
    with pytest.raises(NotImplementedError, match="share tags"):
        atoms.repeat((2, 1, 1))


def test_needs_a_radius_and_contacts():
    atoms = scene(2)
    del atoms.info["radius"]
    with pytest.raises(ValueError, match="radius"):
        RigidAggregates(atoms)
    atoms = scene(2)
    atoms.positions[0] += [0, 30, 0]
    with pytest.raises(AggregateError, match="not in contact"):
        RigidAggregates(atoms)


@pytest.mark.parametrize("dim", [2, 3])
def test_compiled_fit_and_projection_match_the_array_forms(dim):
    """The constraint's compiled paths (what atoms.get_forces() and set_positions() spend on
    it) give the array forms' fit, rigid positions and projection to rounding: single particles,
    linear bodies (a 2-particle aggregate in 3D turns about two axes only) and unequal masses."""
    atoms = scene(dim, seed=4, sizes=(6, 4, 2, 1, 1, 5))
    con = RigidAggregates.attach(atoms)
    b = con.bodies
    rng = np.random.default_rng(5)
    u = con._unwrapped(atoms) + rng.normal(0.0, 3.0, (len(atoms), dim))  # off-rigid
    centres, rot, rms = b.fit(u)
    np.testing.assert_allclose(b.fit_residual(u), rms, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.rigid_positions(u), b.positions(centres, rot), rtol=0,
                               atol=1e-9)
    rigid = b.positions(centres, rot)
    v = rng.standard_normal((len(atoms), dim))
    m = rng.uniform(1.0, 20.0, len(atoms))
    for masses in (None, m):
        for at in (rigid, u):  # off-rigid too: the pose is fitted with the bodies' own masses
            want = b.project(v, b.arms(b.fit(at)[1]), masses)
            got = b.project_at(at, v, masses)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    # and the projection keeps each aggregate's force and torque (the invariant itself)
    got = b.project_at(rigid, v)
    f0, t0 = b.generalised_forces(v, b.arms(b.fit(rigid)[1]))
    f1, t1 = b.generalised_forces(got, b.arms(b.fit(rigid)[1]))
    np.testing.assert_allclose(f1, f0, atol=1e-12)
    turns = b.rank_a > 0
    np.testing.assert_allclose(np.asarray(t1)[turns], np.asarray(t0)[turns], atol=1e-9)


def test_copies_share_the_bodies_and_keep_their_own_images():
    import copy
    atoms = scene(2)
    con = RigidAggregates.attach(atoms)
    twin = copy.deepcopy(con)  # what atoms.copy() and every ASE calculation do
    assert twin.bodies is con.bodies and twin.images_n is not con.images_n
    np.testing.assert_array_equal(twin.images_n, con.images_n)
    other = atoms.copy()
    f = np.random.default_rng(6).standard_normal((len(atoms), 3))
    g = f.copy()
    con.adjust_forces(atoms, f)
    other.constraints[0].adjust_forces(other, g)
    np.testing.assert_array_equal(f, g)


@pytest.mark.parametrize("dim", [2, 3])
def test_projection_at_the_remembered_pose_equals_the_fitted_one(dim):
    """After set_positions the constraint projects at the pose it just set (no refit); after a
    move past the constraint (a rigid shift written into atoms.positions) it fits again.  Both
    give the array form's projection, read and written in the (N, 3) array itself (2D: z = 0)."""
    atoms = scene(dim, seed=3, sizes=(6, 4, 2, 1, 5))
    con = RigidAggregates.attach(atoms)
    b = con.bodies
    rng = np.random.default_rng(8)
    p = atoms.get_positions()
    p[:, :dim] += rng.normal(0.0, 20.0, (len(atoms), dim))
    atoms.set_positions(p)  # projected onto rigid motions; the pose is remembered
    v = rng.standard_normal((len(atoms), 3))

    def want():
        return b.project(v[:, :dim], b.arms(b.fit(con._unwrapped(atoms))[1]))

    assert con._posed_rotations(atoms) is not None
    got = v.copy()
    con.adjust_forces(atoms, got)
    np.testing.assert_allclose(got[:, :dim], want(), rtol=0, atol=1e-12)
    if dim == 2:
        assert not got[:, 2].any()
    atoms.positions[:, 0] += 123.0  # past the constraint, still rigid: refitted
    assert con._posed_rotations(atoms) is None
    got = v.copy()
    con.adjust_momenta(atoms, got)
    np.testing.assert_allclose(got[:, :dim], want(), rtol=0, atol=1e-12)
    with pytest.raises(TypeError, match="float vectors"):
        con.adjust_forces(atoms, np.zeros((len(atoms), 3), dtype=int))


@pytest.mark.parametrize("dim", [2, 3])
def test_poses_are_the_fit_of_the_atoms_from_attach_on(dim):
    """The poses (what RigidSystem starts from) are the array form's fit to the bit, on the
    atoms as the constraint was built from them (taken as rigid) and after they moved past it
    (a rigid shift, and a wrap that re-images particles)."""
    atoms = scene(dim, seed=4, sizes=(6, 4, 2, 1, 1, 5))
    con = RigidAggregates.attach(atoms)
    b = con.bodies
    rng = np.random.default_rng(9)
    u = con._unwrapped(atoms) + rng.normal(0.0, 3.0, (len(atoms), dim))  # off-rigid
    for got, want in zip(b.pose(u), b.fit(u)[:2]):
        assert got.tobytes() == want.tobytes()
    for move in (None, "shift", "wrap"):
        if move == "shift":
            atoms.positions[:, :dim] += rng.normal(0.0, 40.0, dim)
        elif move == "wrap":
            atoms.wrap()
        centres, rotations = con.poses(atoms)
        want = b.fit(con._unwrapped(atoms))
        assert centres.tobytes() == want[0].tobytes()
        assert rotations.tobytes() == want[1].tobytes()
        assert want[2].max() < 1e-6 * con.radius
