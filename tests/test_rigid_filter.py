"""RigidBodyFilter: ASE's optimisers over rigid-body coordinates — consistent forces (finite
differences, 2D and 3D, large rotations), fmax as the largest aggregate force or torque/L,
rigid aggregates, full-particle trajectories, any calculator with forces."""
import numpy as np
import pytest
from ase.calculators.calculator import Calculator, all_changes
from ase.io import read
from ase.optimize import FIRE, LBFGS, BFGSLineSearch
from conftest import intra_distances, random_scene

from ase_vdwcomposite import CompositeCalculator, units
from ase_vdwcomposite.build import composite
from ase_vdwcomposite.rigid import RigidAggregates, RigidBodyFilter
from ase_vdwcomposite.rigid.bodies import cross

R = units.PAPER_RADIUS


def scene(dim, seed=3):
    return random_scene(dim, [4] * 6, seed, 0.3 if dim == 2 else 0.05, radius=R, cutoff=4000.0)


def moves(f, rng, centre=3.0, angle=0.3):
    """A random change of the filter coordinates: centres by ~``centre`` Å, rotations by
    ~``angle`` rad (in-plane only in 2D)."""
    d = np.zeros((f.naggregates, 2, 3))
    d[:, 0, :f.dim] = centre * rng.normal(size=(f.naggregates, f.dim))
    k = 1 if f.dim == 2 else 3
    d[:, 1, :k] = angle * f.length * rng.normal(size=(f.naggregates, k))
    return d.reshape(-1, 3)


def min_gap(atoms):
    """Smallest surface gap between particles of different aggregates (minimum image), Å."""
    d = atoms.get_all_distances(mic=True)
    other = atoms.get_tags()[:, None] != atoms.get_tags()[None, :]
    return float(d[other].min() - 2 * R)


@pytest.mark.parametrize("dim", [2, 3])
def test_forces_are_minus_the_gradient_of_the_energy(dim):
    atoms = scene(dim)
    f = RigidBodyFilter(atoms)
    rng = np.random.default_rng(0)
    x = f.get_positions() + moves(f, rng, angle=0.05)  # away from θ = 0: J_l matters in 3D
    f.set_positions(x)
    assert np.allclose(f.get_positions(), x, rtol=0, atol=1e-9)
    g = f.get_forces()
    for _ in range(3):
        d = moves(f, rng)
        d /= np.linalg.norm(d)
        h = 1e-3
        f.set_positions(x + h * d)
        ep = f.get_potential_energy()
        f.set_positions(x - h * d)
        em = f.get_potential_energy()
        f.set_positions(x)
        assert (ep - em) / (2 * h) == pytest.approx(-(g * d).sum(), rel=1e-5, abs=1e-9)


@pytest.mark.parametrize("dim", [2, 3])
def test_fmax_is_the_largest_aggregate_force_or_torque_over_length(dim):
    atoms = scene(dim)
    f = RigidBodyFilter(atoms)
    forces = atoms.get_forces(apply_constraint=False)[:, :dim]
    con = f.constraint
    agg = con.bodies.agg_n
    arms = con.arms(atoms)
    total = np.array([forces[agg == a].sum(axis=0) for a in range(f.naggregates)])
    tau = np.array([np.atleast_2d(cross(arms[agg == a], forces[agg == a])).reshape(
        -1, 1 if dim == 2 else 3).sum(axis=0) for a in range(f.naggregates)])
    fmax_force = np.linalg.norm(total, axis=1).max()
    fmax_torque = np.linalg.norm(tau, axis=1).max() / f.length
    assert f.aggregate_forces() == pytest.approx((fmax_force, fmax_torque), rel=1e-10)
    opt = FIRE(f, logfile=None)
    assert opt.optimizable.gradient_norm(opt.optimizable.get_gradient()) == pytest.approx(
        max(fmax_force, fmax_torque), rel=1e-10)
    assert len(f) == 2 * f.naggregates and opt.optimizable.ndofs() == 6 * f.naggregates


def test_set_positions_moves_aggregates_rigidly_across_the_boundary():
    atoms = scene(2)
    f = RigidBodyFilter(atoms)
    before = intra_distances(atoms)
    x = f.get_positions()
    x.reshape(-1, 2, 3)[:, 0, 0] += atoms.cell[0, 0] * 0.75  # most aggregates cross it
    x.reshape(-1, 2, 3)[:, 1, 0] += 2.0 * f.length           # and turn by 2 rad
    f.set_positions(x)
    assert np.abs(intra_distances(atoms) - before).max() < 1e-8
    assert np.allclose(f.get_positions(), x, atol=1e-8)      # the angle is not wrapped


class Springs(Calculator):
    """E = ½ k Σ |r_n − t_n|² (minimum image): forces, no Hessian."""
    implemented_properties = ["energy", "forces"]

    def __init__(self, targets, k=1e-3):
        super().__init__()
        self.targets, self.k = targets, k

    def calculate(self, atoms=None, properties=("energy",), system_changes=all_changes):
        super().calculate(atoms, properties, system_changes)
        d = atoms.positions - self.targets
        d[:, :2] -= np.round(d[:, :2] @ np.linalg.inv(atoms.cell.array[:2, :2])) @ \
            atoms.cell.array[:2, :2]
        self.results = {"energy": 0.5 * self.k * float((d * d).sum()), "forces": -self.k * d}


def test_a_calculator_with_forces_only_is_enough():
    """Springs to a rigid motion of the start: the optimiser recovers that pose exactly."""
    atoms = scene(2)
    atoms.calc = None
    f = RigidBodyFilter(atoms)
    x0 = f.get_positions()
    target = x0 + moves(f, np.random.default_rng(4), centre=50.0, angle=0.2)
    f.set_positions(target)
    atoms.calc = Springs(atoms.positions.copy())
    f.set_positions(x0)
    assert BFGSLineSearch(f, logfile=None).run(fmax=1e-8, steps=500)
    assert np.allclose(f.get_positions(), target, atol=1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("optimiser", [FIRE, LBFGS])
def test_ase_optimisers_reach_the_criterion_on_system1(optimiser, tmp_path):
    atoms = composite([(25, 15), (25, 5)], radius=R, cell=[39000.0, 39000.0], seed=1)
    atoms.calc = CompositeCalculator()
    f = RigidBodyFilter(atoms)
    before = intra_distances(atoms)
    opt = optimiser(f, logfile=None, trajectory=str(tmp_path / "relax.traj"))
    assert opt.run(fmax=0.05, steps=5000)
    assert max(f.aggregate_forces()) < 0.05
    assert np.abs(intra_distances(atoms) - before).max() < 1e-6
    assert min_gap(atoms) > 0
    frames = read(tmp_path / "relax.traj", ":")
    assert len(frames) == opt.nsteps + 1 and len(frames[-1]) == len(atoms)
    assert np.allclose(frames[-1].positions, atoms.positions)
    assert frames[-1].get_potential_energy() == pytest.approx(atoms.get_potential_energy())


def test_rotations_start_at_zero_and_a_bad_length_is_refused():
    atoms = scene(3)
    atoms.set_constraint()
    f = RigidBodyFilter(atoms)  # attaches RigidAggregates from the tags
    assert any(isinstance(c, RigidAggregates) for c in atoms.constraints)
    assert np.all(f.get_positions().reshape(-1, 2, 3)[:, 1] == 0.0)
    with pytest.raises(ValueError, match="length"):
        RigidBodyFilter(atoms, length=-1.0)
