"""Rigid-body coordinates: rotations, fits, generalised forces, projections (d = 2 and 3)."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ase_vdwcomposite.build.simple import random_walk_aggregate
from ase_vdwcomposite.rigid.bodies import (RigidBodies, group, left_jacobian, rotation_angles,
                                           rotation_matrices)

R = 500.0


def bodies(dim, sizes=(5, 1, 3, 2, 8), seed=0):
    rng = np.random.default_rng(seed)
    parts = [random_walk_aggregate(k, R, dim, rng) for k in sizes]
    tags = np.concatenate([[10 * t + 3] * k for t, k in enumerate(sizes)])  # non-contiguous ids
    perm = rng.permutation(len(tags))  # particles of one body not adjacent
    pos = np.concatenate(parts)[perm]
    b, c = RigidBodies.from_positions(pos, tags[perm])
    return b, rng


def random_pose(b, rng):
    a = b.naggregates
    centres = rng.uniform(-3000, 3000, (a, b.dim))
    angles = rng.uniform(-np.pi, np.pi, a) if b.dim == 2 else rng.normal(size=(a, 3))
    return centres, rotation_matrices(angles, b.dim), angles


def test_group_numbers_aggregates_by_increasing_tag():
    agg, tags_a = group([7, 3, 7, 9, 3])
    assert agg.tolist() == [1, 0, 1, 2, 0] and tags_a.tolist() == [3, 7, 9]


def test_rotation_matrices_match_scipy_and_invert():
    rng = np.random.default_rng(1)
    phi = np.concatenate([rng.normal(size=(20, 3)), 1e-9 * rng.normal(size=(3, 3)),
                          np.zeros((1, 3)), [[np.pi - 1e-9, 0, 0], [0, 2.0, -2.2]]])
    rot = rotation_matrices(phi, 3)
    assert np.allclose(rot, Rotation.from_rotvec(phi).as_matrix(), atol=1e-15)
    back = rotation_matrices(rotation_angles(rot), 3)
    assert np.abs(back - rot).max() < 1e-8  # near π the axis is ill-conditioned (~1e-9)
    assert np.abs(back[:-2] - rot[:-2]).max() < 1e-14
    ang = rng.uniform(-np.pi, np.pi, 10)
    assert np.allclose(rotation_angles(rotation_matrices(ang, 2)), ang, atol=1e-15)


def test_left_jacobian_by_finite_differences():
    rng = np.random.default_rng(2)
    for phi in [rng.normal(size=3), 1e-5 * rng.normal(size=3), np.zeros(3)]:
        jac = left_jacobian(phi)[0]
        r0 = rotation_matrices(phi, 3)[0]
        h = 1e-6
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            d = (rotation_matrices(phi + e, 3)[0] - rotation_matrices(phi - e, 3)[0]) / (2 * h)
            w = d @ r0.T  # = [J e_k]×
            assert np.allclose([w[2, 1], w[0, 2], w[1, 0]], jac[:, k], atol=1e-8)


@pytest.mark.parametrize("dim", [2, 3])
def test_fit_recovers_pose_exactly_and_centres_are_centres_of_mass(dim):
    b, rng = bodies(dim)
    centres, rot, _ = random_pose(b, rng)
    pos = b.positions(centres, rot)
    c2, r2, rms = b.fit(pos)
    assert np.allclose(c2, centres, atol=1e-9)
    assert np.abs(b.positions(c2, r2) - pos).max() < 1e-9
    assert rms.max() < 1e-9
    assert np.allclose(b.centres(pos), centres, atol=1e-9)
    assert np.allclose(b.sum(b.body_n), 0, atol=1e-9)
    assert (np.abs(np.linalg.det(r2) - 1) < 1e-12).all()


def test_fit_is_least_squares_like_scipy_align_vectors():
    b, rng = bodies(3, sizes=(9,))
    centres, rot, _ = random_pose(b, rng)
    noisy = b.positions(centres, rot) + rng.normal(scale=30.0, size=(9, 3))
    c, r, rms = b.fit(noisy)
    ref, _ = Rotation.align_vectors(noisy - noisy.mean(0), b.body_n)
    assert np.allclose(r[0], ref.as_matrix(), atol=1e-10)
    assert rms[0] == pytest.approx(np.sqrt(((noisy - b.positions(c, r)) ** 2).sum() / 9))


def energy(u):
    """A test energy of particle positions with non-trivial forces and torques."""
    return float(np.sum(np.sin(u / 700.0)) + 1e-7 * np.sum(u**2 * np.arange(u.shape[1])))


def forces(u):
    return -(np.cos(u / 700.0) / 700.0 + 2e-7 * u * np.arange(u.shape[1]))


@pytest.mark.parametrize("dim", [2, 3])
def test_generalised_forces_are_minus_gradients_of_pose(dim):
    b, rng = bodies(dim)
    centres, _, angles = random_pose(b, rng)

    def e_of(c, ang):
        return energy(b.positions(c, rotation_matrices(ang, dim)))

    rot = rotation_matrices(angles, dim)
    u = b.positions(centres, rot)
    force, torque = b.generalised_forces(forces(u), b.arms(rot))
    h = 1e-3
    for a in range(b.naggregates):
        for k in range(dim):
            cp, cm = centres.copy(), centres.copy()
            cp[a, k] += h
            cm[a, k] -= h
            assert -(e_of(cp, angles) - e_of(cm, angles)) / (2 * h) == pytest.approx(
                force[a, k], rel=1e-6, abs=1e-12)
        nrot = 1 if dim == 2 else 3
        grad = np.zeros(nrot)
        for k in range(nrot):
            ap, am = angles.copy(), angles.copy()
            if dim == 2:
                ap[a] += 1e-6
                am[a] -= 1e-6
            else:
                ap[a, k] += 1e-6
                am[a, k] -= 1e-6
            grad[k] = (e_of(centres, ap) - e_of(centres, am)) / 2e-6
        expect = (-torque[a] if dim == 2
                  else -left_jacobian(angles[a])[0].T @ torque[a])
        assert np.allclose(grad, expect, rtol=1e-5, atol=1e-10)


@pytest.mark.parametrize("dim", [2, 3])
def test_projection_keeps_force_and_torque_and_is_a_projector(dim):
    b, rng = bodies(dim)
    _, rot, _ = random_pose(b, rng)
    arms = b.arms(rot)
    f = rng.normal(size=(b.natoms, dim))
    p = b.project(f, arms)
    for x, y in zip(b.generalised_forces(p, arms), b.generalised_forces(f, arms)):
        assert np.allclose(x, y, atol=1e-12)
    assert np.allclose(b.project(p, arms), p, atol=1e-12)
    # a rigid velocity field is left unchanged
    v = rng.normal(size=(b.naggregates, dim))
    if dim == 2:
        w = rng.normal(size=b.naggregates)
        field = v[b.agg_n] + w[b.agg_n][:, None] * np.stack([-arms[:, 1], arms[:, 0]], -1)
    else:
        w = rng.normal(size=(b.naggregates, 3))
        field = v[b.agg_n] + np.cross(w[b.agg_n], arms)
    single = b.count_a[b.agg_n] == 1
    proj = b.project(field, arms)
    assert np.allclose(proj[~single], field[~single], atol=1e-9)


def test_degrees_of_freedom_single_line_general():
    b, _ = bodies(3, sizes=(1, 2, 4))
    assert b.rotational_dof().tolist() == [0, 2, 3]
    b, _ = bodies(2, sizes=(1, 2, 4))
    assert b.rotational_dof().tolist() == [0, 1, 1]


def test_subset_keeps_shapes():
    b, rng = bodies(3)
    centres, rot, _ = random_pose(b, rng)
    pos = b.positions(centres, rot)
    idx = rng.permutation(b.natoms)[:10]
    s = b.subset(idx)
    c, r, rms = s.fit(pos[idx])
    assert rms.max() < 1e-9
