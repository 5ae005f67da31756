"""Rigid-body minimisation through the front door (:func:`minimise`, :class:`RigidNewton`):
derivatives in rigid-body coordinates, every method to a verified minimum, safety, hard starts,
stops and errors, and any ASE calculator with a Hessian."""
import numpy as np
import pytest
from ase import Atoms
from ase.io import read
from conftest import R, reduced_gradient_norm, scene

from ase_vdwcomposite import (
    CompositeCalculator,
    OverlapError,
    RigidAggregates,
    RigidNewton,
    minimise,
)
from ase_vdwcomposite.build.simple import random_composite
from ase_vdwcomposite.rigid import METHODS, MinimiseResult, NewtonOptions
from ase_vdwcomposite.rigid.result import HistoryRow
from ase_vdwcomposite.rigid.system import RigidSystem

SIGMA = 3.4


def rigid_residual(atoms):
    """How far (Å) the atoms are from the rigid poses their constraint fits to them: the
    aggregates' shapes are those they were built with."""
    con = next(c for c in atoms.constraints if isinstance(c, RigidAggregates))
    d = con.dim
    centres, rotations = con.poses(atoms)
    cell = np.asarray(atoms.cell)[:d, :d]
    diff = con.bodies.positions(centres, rotations) - atoms.positions[:, :d]
    frac = diff @ np.linalg.inv(cell)
    return float(np.abs((frac - np.round(frac)) @ cell).max())


@pytest.mark.parametrize("dim", [2, 3])
def test_reduced_gradient_and_hessian_by_finite_differences(dim):
    atoms = scene(dim)
    system = RigidSystem(atoms)
    _, f, hess = system.evaluate(hessian=True)
    arms = system.arms()
    g = system.gradient(f, arms)
    h = system.hessian(hess, f, arms)
    hs = system.hessian(hess, f, arms, dense=False).toarray()
    assert np.allclose(h, hs, rtol=1e-12, atol=1e-12 * np.abs(h).max())
    assert np.allclose(h, h.T, atol=1e-10 * np.abs(h).max())

    def energy(q):
        return system.evaluate(*system.moved(q))[0]

    step = 1e-3
    n = system.ndof
    fd_g = np.array([(energy(step * e) - energy(-step * e)) / (2 * step) for e in np.eye(n)])
    assert np.allclose(g, fd_g, rtol=1e-6, atol=1e-7 * np.abs(g).max())
    rng = np.random.default_rng(0)
    for _ in range(6):  # directional second derivatives vᵀHw
        v, w = rng.normal(size=n), rng.normal(size=n)
        hh = 4e-3  # rotations of 8e-6 rad: larger steps see the wall's fourth derivative
        fd = (energy(hh * (v + w)) - energy(hh * (v - w)) - energy(hh * (w - v))
              + energy(-hh * (v + w))) / (4 * hh * hh)
        assert fd == pytest.approx(v @ h @ w, rel=1e-4, abs=1e-6 * np.abs(h).max())


def test_reduced_hessian_from_pairs_with_own_images_in_3d():
    # the pair kernels (dense, and COO for the sparse Hessian) sum per particle and per run of
    # partners in one aggregate: a rod
    # that sees its own periodic image (pairs within one aggregate's images), a bent body
    # and a single particle, against the reduction of the particle Hessian
    rod = [[x, 0.0, 0.0] for x in (0.0, 1000.0, 2000.0, 3000.0)]
    bent = [[1000.0, 1002.5, 0.0], [1000.0, 1002.5, 1000.0], [2000.0, 1002.5, 1000.0]]
    single = [[3000.0, -1002.2, 0.0]]  # contacts in the well: U'' ~ 20 eV/Å²
    atoms = Atoms("C8", positions=np.array(rod + bent + single) + 3000.0,
                  cell=[4500.0, 9000.0, 9000.0], pbc=True, tags=[0] * 4 + [1] * 3 + [2])
    atoms.info["radius"] = R
    atoms.calc = CompositeCalculator(cutoff=3000.0)
    system = RigidSystem(atoms)
    rng = np.random.default_rng(5)
    _, f, hess = system.evaluate(hessian=True)
    arms = system.arms()
    system.pivots = rng.normal(size=system.pivots.shape) * 300.0
    dense = system.hessian(hess, f, arms)
    sparse = system.hessian(hess, f, arms, dense=False).toarray()
    # the independent route: the particle Hessian (BSR), reduced block by block
    from ase_vdwcomposite.rigid.jacobian import rigid_hessian_coo
    (pair,) = hess
    bsr = pair.matrix(system.positions())
    levers = arms - system.pivots[system.bodies.agg_n]
    rows, cols, vals = rigid_hessian_coo(bsr.indptr, bsr.indices, bsr.data, arms,
                                         system.bodies.agg_n, system.dof_ak, system.length, f,
                                         True, levers)
    ref = np.zeros_like(dense)
    np.add.at(ref, (rows, cols), vals)
    assert np.abs(dense).max() > 1.0
    assert np.allclose(dense, ref, rtol=1e-12, atol=1e-12 * np.abs(dense).max())
    assert np.allclose(sparse, ref, rtol=1e-12, atol=1e-12 * np.abs(dense).max())


@pytest.mark.parametrize("method", [pytest.param(m, marks=pytest.mark.slow)
                                    if m == "trust-exact" else m for m in METHODS])
@pytest.mark.parametrize("dim", [2, 3])
def test_methods_converge_and_report_true_gradient_norm(method, dim):
    atoms = scene(dim)
    res = minimise(atoms, gtol=1e-3, method=method, maxiter=3000)
    assert isinstance(res, MinimiseResult)
    assert res.converged and res.status == "converged", str(res)
    assert res.gradient_norm <= 1e-3
    assert reduced_gradient_norm(atoms) == pytest.approx(res.gradient_norm, rel=1e-6, abs=1e-9)
    assert res.energy == pytest.approx(atoms.get_potential_energy(), rel=1e-12)
    # (a trial whose curved end point is not provably safe is rejected unevaluated)
    assert res.min_gap > 0 and res.nfev > len(res.history) > 0 and res.nit > 0
    # one shape of history for every method: (energy, ‖g‖, α, radius) per accepted step
    assert all(isinstance(row, HistoryRow) for row in res.history)
    assert res.history[-1].energy == pytest.approx(res.energy, rel=1e-12)
    assert res.history[-1].gradient_norm == pytest.approx(res.gradient_norm, rel=1e-6)
    assert all(row.energy <= res.history[0].energy for row in res.history)
    # the atoms stay rigid aggregates: the constraint still fits exactly
    assert rigid_residual(atoms) < 1e-8


def test_no_accepted_step_overlaps_or_passes_through():
    # a particle pulled toward a 5-particle aggregate from far: long steps are tempting
    pos = np.array([[0, 0, 0], [1000, 0, 0], [2000, 0, 0], [1000, 1000, 0], [1000, -1000, 0],
                    [1000, 2100, 0]], float)
    atoms = Atoms("C6", positions=pos, cell=[20000, 20000, 1000], pbc=(1, 1, 0),
                  tags=[0, 0, 0, 0, 0, 1])
    atoms.info["radius"] = R
    atoms.calc = CompositeCalculator(cutoff=6000.0)
    probe = atoms.copy()
    probe.calc = CompositeCalculator(cutoff=6000.0)
    well = RigidSystem(probe).well_gap
    seen = []

    def watch(system, res):
        p = system.positions()
        seen.append((p[5, 1] - p[3, 1], np.linalg.norm(p[:5] - p[5], axis=1).min()))

    for method in ("newton", "trust-exact"):
        seen.clear()
        start = atoms.copy()
        start.calc = CompositeCalculator(cutoff=6000.0)
        res = minimise(start, gtol=1e-5, method=method, callback=watch,
                       options=NewtonOptions(max_trust_radius=5000.0))
        assert res.converged, str(res)
        dy = np.array(seen)
        assert (dy[:, 0] > 0).all()  # stayed on its side of the aggregate
        assert (dy[:, 1] > 2 * R).all()  # never overlapped
        assert dy[-1, 1] - 2 * R == pytest.approx(well, abs=0.05)  # in the well


def test_overlapping_start_is_an_error_before_any_work():
    pos = np.array([[0, 0, 0], [999.0, 0, 0]])
    atoms = Atoms("C2", positions=pos, cell=[9000, 9000, 1000], pbc=(1, 1, 0), tags=[0, 1])
    atoms.info["radius"] = R
    atoms.calc = CompositeCalculator(cutoff=3000.0)
    with pytest.raises(OverlapError, match="atoms 0 and 1"):
        minimise(atoms)


@pytest.mark.parametrize("case", ["near contact", "far apart", "straddling", "thin cell"])
def test_hard_starts_converge(case):
    if case == "near contact":
        atoms = scene(2, gap=1e-3 * SIGMA, seed=4)
    elif case == "far apart":
        atoms = scene(2, gap=1000.0, seed=5, fraction=0.1, pull=1e-6)
    elif case == "straddling":
        atoms = scene(2, seed=6)
        atoms.positions += atoms.cell[0] * 0.5
        atoms.wrap()
        RigidAggregates.attach(atoms)
    else:
        cut = 3000.0
        atoms = random_composite([3, 1, 2], radius=R, lengths=[1.05 * cut, 1.05 * cut],
                                 seed=2, min_gap=5.0)
        RigidAggregates.attach(atoms)
        atoms.calc = CompositeCalculator(cutoff=cut)
    gtol = min(1e-3, 1e-3 * reduced_gradient_norm(atoms))  # far apart: only a weak tail
    res = minimise(atoms, gtol=gtol, maxiter=3000)
    assert res.converged, str(res)
    assert reduced_gradient_norm(atoms) <= gtol * (1 + 1e-9)


def test_stops_say_why_and_never_claim_convergence():
    atoms = scene(2, seed=7)
    res = minimise(atoms, gtol=1e-6, maxiter=2)
    assert not res.converged and res.status == "step limit" and "2 iterations" in res.message
    assert reduced_gradient_norm(atoms) > 1e-6
    with pytest.raises(ValueError, match="method"):
        minimise(atoms, method="bfgs")
    with pytest.raises(ValueError, match="gtol"):
        minimise(atoms, gtol=-1)
    with pytest.raises(TypeError, match="NewtonOptions"):
        minimise(atoms, options={"fraction": 0.2})
    with pytest.raises(ValueError, match="fraction"):
        NewtonOptions(fraction=1.0)


def test_tags_without_constraint_and_rotation_unit():
    atoms = scene(2, seed=8)
    atoms.set_constraint()
    res = minimise(atoms, gtol=1e-2)
    assert res.converged
    # the same state measured with another rotation length gives another norm
    assert reduced_gradient_norm(atoms, length=50.0) != pytest.approx(res.gradient_norm)


def test_ase_style_optimizer_with_trajectory_and_observers(tmp_path):
    atoms = scene(2, seed=9)
    calls = []
    with RigidNewton(atoms, trajectory=str(tmp_path / "relax.traj"),
                     logfile=str(tmp_path / "relax.log")) as opt:
        opt.attach(lambda: calls.append(opt.gradient_norm))
        assert opt.run(fmax=1e-2, steps=3000)
    assert opt.gradient_norm <= 1e-2
    frames = read(tmp_path / "relax.traj", index=":")
    assert len(frames) == opt.nsteps + 1 and len(calls) == opt.nsteps + 1
    assert frames[-1].get_potential_energy() < frames[0].get_potential_energy()
    assert "|g| (eV/Å)" in (tmp_path / "relax.log").read_text()
    assert reduced_gradient_norm(atoms) <= 1e-2 * (1 + 1e-9)


def test_pair_hessian_outlives_a_neighbour_list_rebuild():
    """The minimiser keeps a state's Hessian (pair values of the vdW term) while trial steps
    rebuild the neighbour list: the reduction must use the list the values belong to."""
    atoms = scene(2, seed=11)
    system = RigidSystem(atoms)
    _, f, hess = system.evaluate(hessian=True)
    held = system.hessian(hess, f, system.arms())
    builds = system.terms[0].neighbours.builds
    q = np.zeros(system.ndof)
    q[system.dof_ak[0, 0]] = 400.0  # far enough to rebuild the list (skin 150 Å)
    system.evaluate(*system.moved(q))
    assert system.terms[0].neighbours.builds > builds
    assert np.array_equal(system.hessian(hess, f, system.arms()), held)
    sparse = system.hessian(hess, f, system.arms(), dense=False).toarray()
    assert np.allclose(sparse, held, rtol=1e-12, atol=1e-12 * np.abs(held).max())


def test_any_ase_calculator_with_forces_and_a_hessian_minimises():
    """Through the calculator's public properties only (an ASE SumCalculator around ours):
    a verified minimum by the Newton method, checked with the calculator itself; one without
    a Hessian is told what to use instead."""
    from ase.calculators.lj import LennardJones
    from ase.calculators.mixing import SumCalculator

    from ase_vdwcomposite.rigid import RigidBodyFilter

    atoms = random_composite([4] * 4, radius=500.0, area_fraction=0.3, dim=2, seed=3)
    work = atoms.copy()
    work.calc = SumCalculator([CompositeCalculator(cutoff=4000.0)])
    res = minimise(work, gtol=1e-5)
    assert res.converged and res.verified and res.min_eigenvalue >= -1e-10
    check = work.copy()
    check.calc = CompositeCalculator(cutoff=4000.0)
    assert np.linalg.norm(RigidBodyFilter(check).get_forces()) <= 1e-5
    assert check.get_potential_energy() == pytest.approx(res.energy, rel=1e-12)
    plain = atoms.copy()
    plain.calc = LennardJones(sigma=900.0, epsilon=1e-3, rc=3000.0)
    with pytest.raises(TypeError, match="gives no Hessian.*RigidBodyFilter"):
        minimise(plain, method="newton")


